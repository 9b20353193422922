"""Tests for fnn_torch.sim.vehicle: hand-computed kinematics, rate / pitch / acceleration limits, plane modes,
current, fail-safe commands, R(V) and S_c(V) (eq. 7), wrap_angle and parameter validation."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fnn_torch.sim.vehicle import (
    PLANES,
    VehicleParams,
    VehicleState,
    direction,
    limit_distance,
    plane_codes,
    step,
    turning_radius,
    wrap_angle,
)

P = VehicleParams()
D = math.radians


def one(pos=(0.0, 0.0, 0.0), heading_deg=0.0, pitch_deg=0.0, speed=0.0):
    return VehicleState.create([pos], D(heading_deg), D(pitch_deg), speed)


def cmd(h, p, v):
    return np.array([[h, p, v]], dtype=float)


# ---- one step by hand --------------------------------------------------------------------------------------


def test_one_step_uses_new_heading_pitch_and_speed():
    s = one(pos=(10.0, -5.0, 200.0), heading_deg=20.0, pitch_deg=-4.0, speed=2.0)
    new = step(s, cmd(5.0, 3.0, 4.0), P)
    h, p, v = D(25.0), D(-1.0), 2.5  # 20 + 5, -4 + 3, 2 + 0.5 (acceleration limit)
    assert new.heading[0] == pytest.approx(h)
    assert new.pitch[0] == pytest.approx(p)
    assert new.speed[0] == pytest.approx(v)
    expected = (10.0 + v * math.cos(p) * math.cos(h), -5.0 + v * math.cos(p) * math.sin(h), 200.0 + v * math.sin(p))
    assert new.pos[0] == pytest.approx(expected)
    # the input state is not modified (a pure step)
    assert s.pos[0] == pytest.approx((10.0, -5.0, 200.0)) and s.speed[0] == 2.0


def test_one_step_dt_scales_limits_and_motion():
    params = VehicleParams(dt_s=0.5)
    assert params.max_heading_change_deg == pytest.approx(5.0)
    assert params.max_pitch_change_deg == pytest.approx(5.0)
    new = step(one(speed=3.0), cmd(30.0, 0.0, 4.0), params.replace(max_pitch_deg=30.0))
    assert math.degrees(new.heading[0]) == pytest.approx(5.0)
    assert new.speed[0] == pytest.approx(3.25)  # 0.5 m/s^2 * 0.5 s
    assert new.pos[0] == pytest.approx((3.25 * 0.5 * math.cos(D(5)), 3.25 * 0.5 * math.sin(D(5)), 0.0))


@pytest.mark.parametrize(("h_cmd", "h_expected"), [(25.0, 10.0), (-25.0, -10.0), (7.5, 7.5), (-10.0, -10.0)])
def test_heading_change_clipped_to_10_deg_per_period(h_cmd, h_expected):
    new = step(one(heading_deg=30.0), cmd(h_cmd, 0.0, 0.0), P)
    assert math.degrees(new.heading[0]) == pytest.approx(30.0 + h_expected)


@pytest.mark.parametrize(("p_cmd", "p_expected"), [(15.0, 10.0), (-40.0, -10.0), (4.0, 4.0)])
def test_pitch_change_clipped_to_10_deg_per_period(p_cmd, p_expected):
    new = step(one(pitch_deg=5.0), cmd(0.0, p_cmd, 0.0), P)
    assert math.degrees(new.pitch[0]) == pytest.approx(5.0 + p_expected)


@pytest.mark.parametrize(("pitch0", "p_cmd", "expected"), [(25.0, 10.0, 30.0), (-25.0, -10.0, -30.0),
                                                           (30.0, 10.0, 30.0), (29.0, -3.0, 26.0)])
def test_pitch_limited_to_30_deg(pitch0, p_cmd, expected):
    new = step(one(pitch_deg=pitch0), cmd(0.0, p_cmd, 0.0), P)
    assert math.degrees(new.pitch[0]) == pytest.approx(expected)


def test_pitch_never_exceeds_limit_when_climbing_for_long():
    s = one()
    for _ in range(10):
        s = step(s, cmd(0.0, 10.0, 0.0), P)
    assert math.degrees(s.pitch[0]) == pytest.approx(30.0)


def test_speed_ramps_0_to_4_in_8_periods_and_back():
    s = one()
    speeds = []
    for _ in range(10):
        s = step(s, cmd(0.0, 0.0, 4.0), P)
        speeds.append(s.speed[0])
    assert speeds == pytest.approx([0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.0, 4.0])
    # distance flown while ramping is the sum of the new speeds (new speed used for the motion)
    assert s.pos[0, 0] == pytest.approx(sum(speeds))
    for expected in (3.5, 3.0):
        s = step(s, cmd(0.0, 0.0, 0.0), P)
        assert s.speed[0] == pytest.approx(expected)


@pytest.mark.parametrize(("v_cmd", "expected"), [(10.0, 4.0), (-3.0, 3.5), (3.8, 3.8)])
def test_speed_command_clipped_to_speed_range(v_cmd, expected):
    new = step(one(speed=4.0), cmd(0.0, 0.0, v_cmd), P)
    assert new.speed[0] == pytest.approx(expected)
    assert 0.0 <= new.speed[0] <= P.max_speed_mps


def test_min_speed_respected():
    params = VehicleParams(min_speed_mps=1.0)
    new = step(one(speed=1.2), cmd(0.0, 0.0, 0.0), params)
    assert new.speed[0] == pytest.approx(1.0)


def test_heading_wraps_through_180():
    new = step(one(heading_deg=175.0), cmd(10.0, 0.0, 0.0), P)
    assert math.degrees(new.heading[0]) == pytest.approx(-175.0)
    new = step(one(heading_deg=-175.0), cmd(-10.0, 0.0, 0.0), P)
    assert math.degrees(new.heading[0]) == pytest.approx(175.0)


def test_batched_step_equals_one_at_a_time():
    rng = np.random.default_rng(3)
    n = 7
    s = VehicleState.create(rng.uniform(-10, 10, (n, 3)), rng.uniform(-3, 3, n), rng.uniform(-0.4, 0.4, n),
                            rng.uniform(0, 4, n))
    c = np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.uniform(-1, 5, n)])
    cur = rng.uniform(-0.5, 0.5, (n, 3))
    planes = np.array(["free", "horizontal", "vertical", "free", "vertical", "horizontal", "free"])
    batch = step(s, c, P, current=cur, plane=planes)
    for i in range(n):
        si = VehicleState.create(s.pos[i:i + 1], s.heading[i], s.pitch[i], s.speed[i])
        ni = step(si, c[i:i + 1], P, current=cur[i], plane=str(planes[i]))
        assert batch.pos[i] == pytest.approx(ni.pos[0])
        assert batch.heading[i] == pytest.approx(ni.heading[0])
        assert batch.pitch[i] == pytest.approx(ni.pitch[0])
        assert batch.speed[i] == pytest.approx(ni.speed[0])


# ---- planes of motion --------------------------------------------------------------------------------------


def test_horizontal_plane_holds_pitch_zero():
    s = one(speed=4.0)
    for _ in range(5):
        s = step(s, cmd(3.0, 10.0, 4.0), P, plane="horizontal")
    assert s.pitch[0] == 0.0
    assert s.pos[0, 2] == 0.0
    assert math.degrees(s.heading[0]) == pytest.approx(15.0)


def test_vertical_plane_holds_heading():
    s = one(heading_deg=30.0, speed=4.0)
    for _ in range(5):
        s = step(s, cmd(10.0, 2.0, 4.0), P, plane="vertical")
    assert math.degrees(s.heading[0]) == pytest.approx(30.0)
    assert math.degrees(s.pitch[0]) == pytest.approx(10.0)
    # the track stays in the vertical plane through the start along heading 30 deg
    assert s.pos[0, 1] / s.pos[0, 0] == pytest.approx(math.tan(D(30.0)))


def test_vertical_plane_hold_heading_argument_and_integer_codes():
    s = VehicleState.create([[0, 0, 0], [0, 0, 0]], [D(10.0), D(10.0)], 0.0, 2.0)
    codes = plane_codes(["vertical", "free"], 2)
    assert codes.tolist() == [PLANES.index("vertical"), PLANES.index("free")]
    new = step(s, np.array([[5.0, 1.0, 2.0], [5.0, 1.0, 2.0]]), P, plane=codes, hold_heading=[D(-20.0), 0.0])
    assert math.degrees(new.heading[0]) == pytest.approx(-20.0)  # held at the given heading
    assert math.degrees(new.heading[1]) == pytest.approx(15.0)  # free: 10 + 5
    assert math.degrees(new.pitch[0]) == pytest.approx(1.0)


def test_unknown_plane_rejected():
    with pytest.raises(ValueError, match="plane must be one of"):
        step(one(), cmd(0, 0, 0), P, plane="diagonal")


# ---- current and fail safe ---------------------------------------------------------------------------------


def test_current_adds_drift():
    s = one(pos=(1.0, 2.0, 3.0), speed=0.0)
    new = step(s, cmd(0.0, 0.0, 0.0), P, current=(0.2, -0.3, 0.1))
    assert new.pos[0] == pytest.approx((1.2, 1.7, 3.1))
    moving = step(one(speed=4.0), cmd(0.0, 0.0, 4.0), P, current=np.array([[0.0, 0.3, 0.0]]))
    assert moving.pos[0] == pytest.approx((4.0, 0.3, 0.0))
    assert moving.heading[0] == 0.0  # the current carries the vehicle, it does not turn it


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_command_fails_safe(bad):
    s = one(heading_deg=40.0, pitch_deg=5.0, speed=3.0)
    new = step(s, cmd(bad, bad, bad), P)
    assert math.degrees(new.heading[0]) == pytest.approx(40.0)  # H -> 0
    assert math.degrees(new.pitch[0]) == pytest.approx(5.0)  # P -> 0
    assert new.speed[0] == pytest.approx(2.5)  # V -> stop, within the deceleration limit
    assert np.isfinite(new.pos).all()


def test_non_finite_speed_only_keeps_valid_angles():
    new = step(one(speed=1.0), cmd(4.0, -3.0, np.nan), P)
    assert math.degrees(new.heading[0]) == pytest.approx(4.0)
    assert math.degrees(new.pitch[0]) == pytest.approx(-3.0)
    assert new.speed[0] == pytest.approx(0.5)


def test_command_shape_checked():
    with pytest.raises(ValueError, match=r"command must have shape \(1, 3\)"):
        step(one(), np.zeros((1, 2)), P)
    with pytest.raises(ValueError, match="command must have shape"):
        step(one(), np.zeros(3), P)


# ---- turning radius and limit distance ---------------------------------------------------------------------


def test_turning_radius_and_limit_distance_at_full_speed():
    assert float(turning_radius(4.0, P)) == pytest.approx(22.918, abs=1e-3)
    assert float(limit_distance(4.0, P)) == pytest.approx(25.918, abs=1e-3)
    assert float(turning_radius(4.0, P)) == pytest.approx(4.0 / math.radians(10.0))


def test_turning_radius_is_vectorised_and_linear():
    v = np.array([0.0, 1.0, 2.0, 4.0])
    r = turning_radius(v, P)
    assert r == pytest.approx(v / math.radians(10.0))
    assert limit_distance(v, P) == pytest.approx(r + P.length_m)
    assert float(limit_distance(0.0, P)) == pytest.approx(3.0)  # S_c(0) = l


def test_turning_radius_matches_flown_circle():
    """Flying at 4 m/s with H = 10 deg every second traces a 36-gon inscribed in a circle of radius ~R."""
    s = one(speed=4.0)
    pts = []
    for _ in range(36):
        s = step(s, cmd(10.0, 0.0, 4.0), P)
        pts.append(s.pos[0, :2])
    pts = np.array(pts)
    centre = pts.mean(axis=0)
    radii = np.linalg.norm(pts - centre, axis=1)
    assert radii.std() < 1e-9
    # chord 4 m subtending 10 deg: circumradius 2 / sin(5 deg), within 0.2 % of R = V / omega
    assert radii.mean() == pytest.approx(2.0 / math.sin(D(5.0)))
    assert radii.mean() == pytest.approx(float(turning_radius(4.0, P)), rel=2e-3)


def test_turning_radius_uses_rate_limit():
    assert float(turning_radius(2.0, VehicleParams(max_heading_rate_dps=5.0))) == pytest.approx(2.0 / D(5.0))


# ---- angles and state helpers ------------------------------------------------------------------------------


@pytest.mark.parametrize(("a", "expected"), [(0.0, 0.0), (math.pi, math.pi), (-math.pi, math.pi),
                                             (3 * math.pi, math.pi), (1.5 * math.pi, -0.5 * math.pi),
                                             (-1.5 * math.pi, 0.5 * math.pi), (2 * math.pi, 0.0),
                                             (7.0, 7.0 - 2 * math.pi)])
def test_wrap_angle_values(a, expected):
    assert float(wrap_angle(a)) == pytest.approx(expected, abs=1e-12)


@given(st.floats(min_value=-1e4, max_value=1e4, allow_nan=False))
def test_wrap_angle_range_and_congruence(a):
    w = float(wrap_angle(a))
    assert -math.pi <= w <= math.pi
    k = (a - w) / (2 * math.pi)
    assert k == pytest.approx(round(k), abs=1e-9)


def test_wrap_angle_just_above_pi_stays_in_half_open_range():
    a = np.nextafter(math.pi, 4.0)
    assert float(wrap_angle(a)) > -math.pi


def test_wrap_angle_vectorised():
    a = np.array([-4.0, 0.5, 4.0])
    assert wrap_angle(a) == pytest.approx([-4.0 + 2 * math.pi, 0.5, 4.0 - 2 * math.pi])


def test_direction_and_forward():
    d = direction(D(90.0), D(30.0))
    assert d == pytest.approx([0.0, math.cos(D(30)), 0.5], abs=1e-12)
    s = VehicleState.create([[0, 0, 0], [1, 1, 1]], [0.0, math.pi], [0.0, -math.pi / 2], [1.0, 2.0])
    assert s.forward() == pytest.approx(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]), abs=1e-12)
    assert np.linalg.norm(s.forward(), axis=1) == pytest.approx([1.0, 1.0])


def test_state_create_broadcasts_and_copy_is_independent():
    s = VehicleState.create(np.zeros((3, 3)), heading=0.5, speed=2.0)
    assert len(s) == 3
    assert s.heading.tolist() == [0.5, 0.5, 0.5]
    assert s.pitch.tolist() == [0.0, 0.0, 0.0]
    c = s.copy()
    c.pos[0, 0] = 9.0
    c.speed[1] = 0.0
    assert s.pos[0, 0] == 0.0 and s.speed[1] == 2.0


# ---- parameter validation ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("field", "value"), [
    ("max_speed_mps", 0.0), ("max_accel_mps2", -1.0), ("max_heading_rate_dps", np.nan),
    ("max_pitch_rate_dps", np.inf), ("max_pitch_deg", 0.0), ("length_m", -3.0), ("radius_m", 0.0), ("dt_s", 0.0),
])
def test_params_must_be_finite_positive(field, value):
    with pytest.raises(ValueError, match=f"VehicleParams.{field} must be a finite number > 0"):
        VehicleParams(**{field: value})


def test_params_speed_range_and_pitch_limit():
    with pytest.raises(ValueError, match="min_speed_mps <= max_speed_mps"):
        VehicleParams(min_speed_mps=5.0)
    with pytest.raises(ValueError, match="min_speed_mps <= max_speed_mps"):
        VehicleParams(min_speed_mps=-1.0)
    with pytest.raises(ValueError, match="max_pitch_deg must be < 90"):
        VehicleParams(max_pitch_deg=90.0)
    with pytest.raises(ValueError, match="max_speed_mps"):
        P.replace(max_speed_mps=-2.0)


def test_default_speed_range_is_the_papers():
    """Section 4: "speed range ... [0 m/s, 4 m/s]". The other defaults are assumptions, listed with their
    reasons in the provenance table of docs/paper.md (checked against configs/ by test_repository)."""
    assert (P.min_speed_mps, P.max_speed_mps) == (0.0, 4.0)
