"""Tests for fnn_torch.sim.controllers: hand-computed commands, symmetry, and closed-loop outcomes on the suite.

The suite is flown once per controller (module fixtures); the grid planner is cached per process.
"""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from fnn_torch.sim.controllers import PotentialField, StraightToGoal, Teacher, beam_body_vectors
from fnn_torch.sim.episode import EpisodeBatch, run_episodes
from fnn_torch.sim.scenarios import suite
from fnn_torch.sim.vehicle import VehicleParams, limit_distance

SUITE = suite()
BY_NAME = {s.name: i for i, s in enumerate(SUITE)}
CALM = [s.name for s in SUITE if not s.disturbed]
DISTURBED = [s.name for s in SUITE if s.disturbed]
NON_TRAP = [s.name for s in SUITE if not s.trap]

# pure pursuit, crabbing under the 0.3 m/s cross current, slips past these obstacles untouched: the disturbed
# variants test robustness, the calm ones that avoidance is needed
STRAIGHT_MISSES = {"single_-10+disturbed", "wall_gap+disturbed", "corridor+disturbed", "clutter_5+disturbed"}


@pytest.fixture(scope="module")
def straight() -> EpisodeBatch:
    return run_episodes(SUITE, StraightToGoal())


@pytest.fixture(scope="module")
def teacher() -> EpisodeBatch:
    # every successful teacher flight of the suite takes < 200 s; the cap keeps the timeouts cheap
    return run_episodes(SUITE, Teacher(), max_time_s=250.0)


@pytest.fixture(scope="module")
def apf() -> EpisodeBatch:
    return run_episodes([s for s in SUITE if s.plane == "horizontal" and (not s.disturbed or s.trap)],
                        PotentialField())


def outcome(batch: EpisodeBatch, name: str) -> dict:
    i = [s.name for s in batch.scenarios].index(name)
    return {k: v[i] for k, v in batch.metrics.items()} | {"i": i}


# ---- StraightToGoal ----------------------------------------------------------------------------------------


def test_straight_to_goal_command_by_hand():
    c = StraightToGoal()(np.full((3, 5), 50.0), np.array([[4.0, -3.0], [45.0, -20.0], [-180.0, 180.0]]),
                         np.ones((3, 1)))
    assert c == pytest.approx(np.array([[4.0, -3.0, 4.0], [10.0, -10.0, 4.0], [-10.0, 10.0, 4.0]]))
    slow = StraightToGoal(VehicleParams(max_speed_mps=2.0, max_heading_rate_dps=5.0))
    assert slow(np.full((1, 5), 1.0), np.array([[30.0, 2.0]]), np.zeros((1, 1)))[0] == pytest.approx([5.0, 2.0, 2.0])


@pytest.mark.parametrize("name", CALM)
def test_straight_to_goal_collides_in_every_calm_scenario(straight, name):
    """Every suite scenario demands avoidance: ignoring the sonars ends in a collision."""
    o = outcome(straight, name)
    assert o["collided"] and not o["reached"]
    assert math.isnan(o["avoidance_start_m"])  # it never leaves pure pursuit


def test_straight_to_goal_misses_only_where_the_cross_current_carries_it_past(straight):
    missed = {n for n in DISTURBED if not outcome(straight, n)["collided"]}
    assert missed <= STRAIGHT_MISSES


# ---- Teacher -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [n for n in NON_TRAP if n in CALM])
def test_teacher_reaches_the_goal_in_every_calm_non_trap_scenario(teacher, name):
    o = outcome(teacher, name)
    assert o["reached"] and not o["collided"]
    assert o["min_clearance_m"] > 2.0
    assert 1.0 - 0.03 <= o["path_ratio"] < 1.5


@pytest.mark.parametrize("name", [n for n in NON_TRAP if n in DISTURBED])
def test_teacher_reaches_the_goal_in_every_disturbed_non_trap_scenario(teacher, name):
    o = outcome(teacher, name)
    assert o["reached"] and not o["collided"]


def test_teacher_reaches_every_goal_trap_included(teacher):
    assert teacher.metrics["reached"].all()


def test_teacher_escapes_the_u_trap(teacher):
    o = outcome(teacher, "u_trap")
    assert o["reached"] and o["path_ratio"] > 1.1  # a real detour out of the U


def test_teacher_begins_avoiding_when_the_obstacle_enters_sonar_range(teacher):
    o = outcome(teacher, "paper_horizontal")
    assert 40.0 < o["avoidance_start_m"] <= 50.0
    # before that it flew pure pursuit down the track
    i, first = o["i"], int(np.argmax(teacher.command[:, o["i"], 0] != 0.0))
    assert np.all(teacher.pos[:first + 1, i, 1] == 250.0)
    assert teacher.sonar[:first, i].min() > 40.0


def test_teacher_slows_near_the_obstacle_and_recovers(teacher):
    o = outcome(teacher, "paper_horizontal")
    i, n = o["i"], teacher.n_steps[o["i"]]
    speed, clear = teacher.speed[: n + 1, i], teacher.clearance[: n + 1, i]
    vmax = VehicleParams().max_speed_mps
    assert speed[8:40] == pytest.approx(np.full(32, vmax))  # cruising, obstacle out of range
    slowest = 8 + int(np.argmin(speed[8:]))
    assert speed[slowest] <= vmax - 0.5
    assert clear[slowest] < float(limit_distance(vmax, VehicleParams()))  # it slowed because it was close
    assert speed[-1] == vmax  # back to full speed after the obstacle


def test_teacher_needs_the_hooks():
    with pytest.raises(RuntimeError, match="privileged"):
        Teacher()(np.full((1, 5), 50.0), np.zeros((1, 2)), np.zeros((1, 1)))


# ---- PotentialField ----------------------------------------------------------------------------------------


def test_potential_field_open_water_is_pure_pursuit():
    c = PotentialField()(np.full((2, 5), 50.0), np.array([[6.0, -4.0], [-60.0, 25.0]]), np.ones((2, 1)))
    assert c[:, :2] == pytest.approx(np.array([[6.0, -4.0], [-10.0, 10.0]]))
    assert c[:, 2] == pytest.approx([4.0, 4.0])


def test_potential_field_repulsion_by_hand():
    """S1 (front-left) echo at 10 m, goal dead ahead: the nose turns right, speed keeps S_c inside the range."""
    sonar = np.array([[10.0, 50.0, 50.0, 50.0, 50.0]])
    c = PotentialField()(sonar, np.zeros((1, 2)), np.ones((1, 1)))
    mag = 400.0 * (1 / 10 - 1 / 50) / 100  # k_rep (1/d - 1/rho0) / d^2
    c30, s30 = math.cos(math.radians(30)), math.sin(math.radians(30))
    h = math.degrees(math.atan2(-mag * s30, 1 - mag * c30))
    assert h == pytest.approx(-12.5, abs=0.1)
    assert c[0, 0] == pytest.approx(max(h, -10.0))
    assert c[0, 1] == pytest.approx(0.0)
    assert c[0, 2] == pytest.approx(math.radians(10.0) * (10.0 - 3.0 - 3.0))  # omega (d - l - margin)
    # at 20 m the turn is inside the 10 deg limit, so the field's own angle is the command, unclipped
    far = PotentialField()(np.array([[20.0, 50.0, 50.0, 50.0, 50.0]]), np.zeros((1, 2)), np.ones((1, 1)))
    mag = 400.0 * (1 / 20 - 1 / 50) / 400
    assert far[0, 0] == pytest.approx(math.degrees(math.atan2(-mag * s30, 1 - mag * c30)), rel=1e-9)
    assert -1.0 < far[0, 0] < -0.8  # -0.88 deg
    assert far[0, 2] == pytest.approx(math.radians(10.0) * (20.0 - 3.0 - 3.0))


def test_potential_field_nan_reading_is_an_obstacle():
    c = PotentialField()(np.array([[50.0, 50.0, np.nan, 50.0, 50.0]]), np.zeros((1, 2)), np.ones((1, 1)))
    assert c[0, 2] == pytest.approx(0.5)  # minimum speed: something at 0 m


@pytest.mark.parametrize("name", [n for n in CALM if SUITE[BY_NAME[n]].plane == "horizontal" and n != "u_trap"])
def test_potential_field_avoids_in_the_horizontal_plane(apf, name):
    o = outcome(apf, name)
    assert o["reached"]


@pytest.mark.parametrize("name", ["u_trap", "u_trap+disturbed"])
def test_potential_field_is_caught_by_the_u_trap(apf, name):
    o = outcome(apf, name)
    assert not o["reached"]
    # it stays inside the U: never past the bottom of the U
    pos = apf.trajectory(o["i"])
    assert pos[:, 0].max() < 300.0


# ---- shared signature and symmetry -------------------------------------------------------------------------


@pytest.mark.parametrize("ctrl", [StraightToGoal(), PotentialField()], ids=["straight", "apf"])
def test_signature_validated(ctrl):
    with pytest.raises(ValueError, match=r"sonar must have shape \(N, 5\)"):
        ctrl(np.zeros((2, 4)), np.zeros((2, 2)), np.zeros((2, 1)))
    with pytest.raises(ValueError, match=r"target_angle must have shape \(2, 2\)"):
        ctrl(np.zeros((2, 5)), np.zeros((2,)), np.zeros((2, 1)))
    with pytest.raises(ValueError, match=r"speed must have shape \(2, 1\)"):
        ctrl(np.zeros((2, 5)), np.zeros((2, 2)), np.zeros(2))


readings = st.lists(st.floats(0.0, 50.0), min_size=5, max_size=5)


@given(readings, st.floats(-180.0, 180.0), st.floats(-60.0, 60.0), st.floats(0.0, 4.0))
def test_mirroring_mirrors_the_command(sonar, th, tv, v):
    """Swapping S1 / S2 and negating T_H negates H and leaves P and V unchanged."""
    # a (nearly) mirror-symmetric input is its own mirror image: when the field points straight back the turn
    # direction is decided by rounding noise in the lateral force
    assume(abs(max(sonar[0], 0.5) - max(sonar[1], 0.5)) > 1e-6 or abs(th) > 1e-3)  # ranges clip at 0.5 m
    s = np.array([sonar])
    m = s[:, [1, 0, 2, 3, 4]]
    for ctrl in (StraightToGoal(), PotentialField()):
        c = ctrl(s, np.array([[th, tv]]), np.array([[v]]))
        cm = ctrl(m, np.array([[-th, tv]]), np.array([[v]]))
        assert np.isfinite(c).all()
        if abs(th) < 180.0:
            assert cm[0, 0] == pytest.approx(-c[0, 0], abs=1e-9)
        assert cm[0, 1:] == pytest.approx(c[0, 1:], abs=1e-9)


@given(readings, st.floats(-180.0, 180.0), st.floats(-60.0, 60.0))
def test_commands_within_vehicle_limits(sonar, th, tv):
    p = VehicleParams()
    for ctrl in (StraightToGoal(p), PotentialField(p)):
        c = ctrl(np.array([sonar]), np.array([[th, tv]]), np.ones((1, 1)))
        assert abs(c[0, 0]) <= p.max_heading_change_deg and abs(c[0, 1]) <= p.max_pitch_change_deg
        assert 0.0 <= c[0, 2] <= p.max_speed_mps


def test_beam_body_vectors():
    b = beam_body_vectors(30.0)
    assert b.shape == (5, 3)
    assert np.linalg.norm(b, axis=1) == pytest.approx(np.ones(5))
    assert b[0] == pytest.approx([math.cos(math.radians(30)), 0.5, 0.0])  # S1 to the left (+y body)
    assert b[3] == pytest.approx([math.cos(math.radians(30)), 0.0, 0.5])  # S4 up


def test_the_teacher_follows_a_track_segment_by_segment():
    """On the survey (waypoints, two obstacles on each leg) the privileged teacher plans each segment to its
    waypoint, as the simulator's guidance passes them, and reaches the goal without a collision."""
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import survey

    b = run_episodes([survey()], Teacher())
    assert b.outcome(0).startswith("goal")
    assert b.metrics["path_length_m"][0] > 1300.0  # the three legs, not the straight 500 m to the goal
