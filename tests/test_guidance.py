"""Tests for fnn_torch.sim.guidance: eq. 2-3 quadrant by quadrant with every special case, T_H (eq. 4) and T_V."""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from fnn_torch.sim.guidance import (
    horizontal_target_angle,
    target_angles,
    target_course_angle,
    target_course_distance,
    target_elevation,
    vertical_target_angle,
    wrap_deg,
)

START = np.array([[100.0, 50.0, 200.0]])


def angle_to(dx, dy, dz=0.0):
    goal = START[0] + np.array([dx, dy, dz])
    return float(target_course_angle(START, goal)[0])


# ---- eq. (2) ---------------------------------------------------------------------------------------------


def test_target_course_distance_is_horizontal():
    assert float(target_course_distance(START, START[0] + [3.0, -4.0, 100.0])[0]) == pytest.approx(5.0)
    d = target_course_distance(np.array([[0, 0, 0], [1, 1, 1]], float), np.array([[0, 0, 9], [4, 5, 1]], float))
    assert d == pytest.approx([0.0, 5.0])


# ---- eq. (3), case by case --------------------------------------------------------------------------------


@pytest.mark.parametrize(("dx", "dy", "expected"), [
    (10.0, 10.0, 45.0),  # dx > 0: arctan(dy/dx)
    (10.0, -10.0, -45.0),
    (10.0, 0.0, 0.0),
    (math.sqrt(3.0), 1.0, 30.0),
    (-10.0, 10.0, 135.0),  # dx < 0, dy >= 0: arctan(dy/dx) + 180
    (-10.0, 0.0, 180.0),  # dx < 0, dy = 0: exactly 180 (not -180)
    (-math.sqrt(3.0), 1.0, 150.0),
    (-10.0, -10.0, -135.0),  # dx < 0, dy < 0: arctan(dy/dx) - 180
    (-1.0, -math.sqrt(3.0), -120.0),
    (0.0, 7.0, 90.0),  # dx = 0, dy > 0
    (0.0, -7.0, -90.0),  # dx = 0, dy < 0
    (0.0, 0.0, 0.0),  # on the goal
])
def test_target_course_angle_cases(dx, dy, expected):
    assert angle_to(dx, dy) == pytest.approx(expected)


def test_target_course_angle_ignores_depth_and_is_vectorised():
    goals = START[0] + np.array([[5.0, 5.0, 80.0], [-5.0, 5.0, -80.0], [-5.0, -5.0, 0.0], [0.0, 0.0, 30.0]])
    pos = np.repeat(START, 4, axis=0)
    with np.errstate(all="raise"):  # the special cases are handled without a stray division warning
        assert target_course_angle(pos, goals) == pytest.approx([45.0, 135.0, -135.0, 0.0])


def test_target_course_angle_tiny_dy_behind_is_in_range():
    a = float(target_course_angle(np.zeros((1, 3)), np.array([-1.0, -1e-300, 0.0]))[0])
    assert -180.0 < a <= 180.0


@given(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4))
def test_target_course_angle_agrees_with_atan2(dx, dy):
    assume(abs(dx) > 1e-6 or abs(dy) > 1e-6)
    assume(not (dx < 0 and dy == 0))  # atan2 returns +-180 by the sign of zero there; eq. 3 gives 180
    a = float(target_course_angle(np.zeros((1, 3)), np.array([dx, dy, 0.0]))[0])
    assert -180.0 <= a <= 180.0  # -180 itself is the known edge bug, tested deterministically above
    expected = math.degrees(math.atan2(dy, dx))
    diff = (a - expected + 180.0) % 360.0 - 180.0  # +-180 are the same direction
    assert diff == pytest.approx(0.0, abs=1e-9)


# ---- T_H (eq. 4) ------------------------------------------------------------------------------------------


def test_th_positive_when_goal_to_the_left():
    pos = np.zeros((1, 3))
    assert float(horizontal_target_angle(pos, [0.0, 100.0, 0.0], 0.0)[0]) == pytest.approx(90.0)
    assert float(horizontal_target_angle(pos, [0.0, -100.0, 0.0], 0.0)[0]) == pytest.approx(-90.0)
    assert float(horizontal_target_angle(pos, [100.0, 0.0, 0.0], 0.0)[0]) == pytest.approx(0.0)


@pytest.mark.parametrize(("goal_angle", "heading_deg", "expected"), [
    (10.0, 30.0, -20.0),
    (170.0, -170.0, -20.0),  # 340 wraps to -20
    (-170.0, 170.0, 20.0),  # -340 wraps to 20
    (90.0, -90.0, 180.0),  # directly behind: +180, never -180
    (0.0, 180.0, 180.0),
])
def test_th_wrapped(goal_angle, heading_deg, expected):
    goal = [100 * math.cos(math.radians(goal_angle)), 100 * math.sin(math.radians(goal_angle)), 0.0]
    th = float(horizontal_target_angle(np.zeros((1, 3)), goal, math.radians(heading_deg))[0])
    assert th == pytest.approx(expected)
    assert -180.0 < th <= 180.0


@given(st.floats(-179.0, 179.0), st.floats(-math.pi, math.pi))
def test_th_plus_heading_points_at_goal(goal_angle, heading):
    goal = [100 * math.cos(math.radians(goal_angle)), 100 * math.sin(math.radians(goal_angle)), 0.0]
    th = float(horizontal_target_angle(np.zeros((1, 3)), goal, heading)[0])
    assert -180.0 <= th <= 180.0
    diff = (th + math.degrees(heading) - goal_angle + 180.0) % 360.0 - 180.0
    assert diff == pytest.approx(0.0, abs=1e-7)


def test_wrap_deg_values():
    assert wrap_deg(np.array([-540.0, -180.0, 180.0, 190.0, 360.0, -190.0, 725.0])) == pytest.approx(
        [180.0, 180.0, 180.0, -170.0, 0.0, 170.0, 5.0])


def test_wrap_deg_just_above_180():
    assert float(wrap_deg(np.nextafter(180.0, 400.0))) > -180.0


# ---- T_V ---------------------------------------------------------------------------------------------------


def test_tv_positive_when_goal_above_the_nose():
    pos = np.zeros((1, 3))
    assert float(vertical_target_angle(pos, [100.0, 0.0, 100.0], 0.0)[0]) == pytest.approx(45.0)
    assert float(vertical_target_angle(pos, [100.0, 0.0, -100.0], 0.0)[0]) == pytest.approx(-45.0)


@pytest.mark.parametrize(("dz", "pitch_deg", "expected"), [(100.0, 20.0, 25.0), (0.0, 10.0, -10.0),
                                                           (-100.0, -30.0, -15.0), (0.0, 0.0, 0.0)])
def test_tv_is_elevation_minus_pitch(dz, pitch_deg, expected):
    pos = np.zeros((1, 3))
    goal = [60.0, 80.0, dz]  # horizontal distance 100
    assert float(target_elevation(pos, goal)[0]) == pytest.approx(math.degrees(math.atan2(dz, 100.0)))
    assert float(vertical_target_angle(pos, goal, math.radians(pitch_deg))[0]) == pytest.approx(expected)


def test_elevation_straight_up_and_on_goal():
    pos = np.zeros((1, 3))
    assert float(target_elevation(pos, [0.0, 0.0, 5.0])[0]) == pytest.approx(90.0)
    assert float(target_elevation(pos, [0.0, 0.0, -5.0])[0]) == pytest.approx(-90.0)
    assert float(target_elevation(pos, [0.0, 0.0, 0.0])[0]) == 0.0


def test_target_angles_stacks_th_and_tv():
    pos = np.array([[0.0, 0.0, 0.0], [10.0, 10.0, 10.0]])
    goal = np.array([[0.0, 100.0, 100.0], [10.0, 10.0, 10.0]])
    ta = target_angles(pos, goal, np.array([0.0, 1.0]), np.array([math.radians(5.0), 0.0]))
    assert ta.shape == (2, 2)
    assert ta[0] == pytest.approx([90.0, 40.0])
    assert ta[1] == pytest.approx([-math.degrees(1.0), 0.0])
