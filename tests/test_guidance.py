"""Tests for fnn_torch.track: eq. 2-3 quadrant by quadrant with every special case, T_H (eq. 4) and T_V."""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from fnn_torch.track import (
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


# ---- tracks: point and line-of-sight guidance (fnn_torch.track) ----------------------------------------------

LINE = [[0.0, 0.0, 200.0], [500.0, 0.0, 200.0]]


def los(points=LINE, **kw):
    from fnn_torch.track import Track

    return Track(points, "los", **kw)


def test_on_the_line_the_target_is_the_lines_direction():
    t = los()
    assert t([[100.0, 0.0, 200.0]], 0.0, 0.0)[0] == pytest.approx([0.0, 0.0])
    assert t([[100.0, 0.0, 200.0]], math.radians(30.0), math.radians(-10.0))[0] == pytest.approx([-30.0, 10.0])
    sloped = los([[0.0, 0.0, 200.0], [400.0, 0.0, 240.0]])  # 40 m up over 400 m: a 5.71 deg slope
    assert sloped([[200.0, 0.0, 220.0]], 0.0, 0.0)[0] == pytest.approx([0.0, math.degrees(math.atan(0.1))])


def test_off_the_line_the_course_turns_back_by_atan_of_error_over_lookahead():
    # 40 m left of the line with a 40 m lookahead: course -45 deg; 30 m above it: elevation -atan(30/40)
    assert los(lookahead_m=40.0)([[100.0, 40.0, 230.0]], 0.0, 0.0)[0] == pytest.approx(
        [-45.0, -math.degrees(math.atan(30.0 / math.hypot(40.0, 40.0)))])
    far = los()([[100.0, -4000.0, 200.0], [100.0, 0.0, -3800.0]], 0.0, 0.0)  # far right; far below
    assert far[0, 0] == pytest.approx(90.0, abs=0.6)  # close to perpendicular, back towards the line
    assert far[1, 1] == pytest.approx(90.0, abs=0.6)


def test_the_next_segment_begins_within_the_acceptance_distance():
    t = los([[0.0, 0.0, 200.0], [100.0, 0.0, 200.0], [100.0, 100.0, 200.0]], lookahead_m=40.0, acceptance_m=10.0)
    assert t([[85.0, 0.0, 200.0]], 0.0, 0.0)[0, 0] == pytest.approx(0.0) and t.segment.tolist() == [0]
    # at x = 95 the first segment's end is 5 m ahead: on the second, 5 m left of its line (heading north), the
    # aim point (100, 40) lies atan2(40, 5) = 82.87 deg to the left of a vehicle heading east
    assert t([[95.0, 0.0, 200.0]], 0.0, 0.0)[0, 0] == pytest.approx(math.degrees(math.atan2(40.0, 5.0)))
    assert t.segment.tolist() == [1]
    t.reset()
    assert t.segment.tolist() == [0]


def test_on_the_last_segment_the_aim_stops_at_the_goal():
    t = los(lookahead_m=40.0)
    got = t([[490.0, 20.0, 200.0]], 0.0, 0.0)[0]
    assert got == pytest.approx(target_angles(np.array([[490.0, 20.0, 200.0]]), np.array(LINE[1]), 0.0, 0.0)[0])


def test_point_guidance_without_waypoints_is_the_papers():
    from fnn_torch.track import Track

    rng = np.random.default_rng(0)
    pos = rng.uniform([-50, 0, 150], [550, 500, 250], (64, 3))
    heading, pitch = rng.uniform(-3, 3, 64), rng.uniform(-0.5, 0.5, 64)
    goal = np.array([500.0, 250.0, 200.0])
    t = Track([[0.0, 250.0, 200.0], goal], "point")
    assert np.array_equal(t(pos, heading, pitch), target_angles(pos, goal, heading, pitch))


def test_a_batch_flies_tracks_of_different_lengths_and_measures_errors():
    from fnn_torch.track import Track

    t = Track([LINE, [[0.0, 0.0, 200.0], [100.0, 0.0, 200.0], [100.0, 100.0, 190.0]]], "los")
    assert t.n_seg.tolist() == [1, 2]
    cross, depth = t.errors(np.array([[300.0, -7.0, 203.0], [104.0, 50.0, 190.0]]))
    assert cross == pytest.approx([7.0, 4.0])  # the second: 4 m from the leg x = 100
    assert depth == pytest.approx([3.0, -5.0])  # that leg falls from 200 to 190 m: at y = 50 it is at 195 m
    assert t(np.array([[300.0, 0.0, 200.0], [50.0, 0.0, 200.0]]), 0.0, 0.0)[:, 0] == pytest.approx([0.0, 0.0])


@pytest.mark.parametrize(("points", "kw", "match"), [
    ([[0.0, 0.0, 0.0]], {}, "at least 2 waypoints"),
    ([[0.0, 0.0], [1.0, 1.0]], {}, "at least 2 waypoints"),
    ([[0.0, 0.0, 0.0], [math.nan, 0.0, 0.0]], {}, "finite"),
    ([[0.0, 0.0, 0.0], [0.0, 0.0, 50.0]], {}, "differ horizontally"),
    (LINE, {"lookahead_m": 0.0}, "lookahead_m must be a positive"),
    (LINE, {"acceptance_m": -1.0}, "acceptance_m must be a positive"),
])
def test_bad_tracks_are_refused(points, kw, match):
    with pytest.raises(ValueError, match=match):
        los(points, **kw)
    from fnn_torch.track import Guidance

    with pytest.raises(ValueError, match="guidance must be one of"):
        Guidance("pure")


def test_the_runtime_computes_target_angles_with_the_simulators_track():
    from fnn_torch import runtime, track
    from fnn_torch.sim import controllers

    assert runtime.Track is track.Track is controllers.Track
