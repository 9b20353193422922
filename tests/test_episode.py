"""Tests for fnn_torch.sim.episode: seeded determinism, hand-checked metrics, collisions, latency, mirror symmetry."""

import math

import numpy as np
import pytest

from fnn_torch.sim.controllers import PotentialField, StraightToGoal, Teacher
from fnn_torch.sim.episode import EpisodeBatch, outcome_text, run_episodes, shortest_path_length
from fnn_torch.sim.scenarios import Disturbance, Scenario, open_water, single_obstacle
from fnn_torch.sim.sonar import Shape
from fnn_torch.sim.vehicle import VehicleParams, VehicleState, step
from fnn_torch.sim.world import Box, Cylinder, Environment, World

START = (0.0, 250.0, 200.0)


def mini(name, *obstacles, goal=(120.0, 250.0, 200.0), **kw) -> Scenario:
    """A small scenario (a cheap planner grid) along +x from the paper's start."""
    return Scenario(name=name, env=Environment(tuple(obstacles)), start=START, goal=goal,
                    bounds_lo=(-20.0, 200.0, 150.0), bounds_hi=(140.0, 300.0, 250.0), **kw)


def ramp_x(k: int) -> float:
    """x after k periods of pure pursuit from rest along +x: speed 0.5 k up to 4 m/s."""
    return sum(min(0.5 * i, 4.0) for i in range(1, k + 1))


class Scripted:
    """Plays back a list of commands (the last one repeated), identical for every vehicle."""

    def __init__(self, commands):
        self.commands = [np.asarray(c, float) for c in commands]
        self.calls = 0

    def __call__(self, sonar, target_angle, speed):
        c = self.commands[min(self.calls, len(self.commands) - 1)]
        self.calls += 1
        return np.tile(c, (len(sonar), 1))


# ---- open water, hand-checked ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def open_run() -> EpisodeBatch:
    return run_episodes([open_water("horizontal")], StraightToGoal())


def test_open_water_straight_flight_by_hand(open_run):
    b, m = open_run, open_run.metrics
    # 0.5, 1.0, ... 4.0 m/s then 4 m/s: x = 18 + 4 (k - 8); within 10 m of the goal at x = 490, k = 126
    assert b.n_steps[0] == 126
    assert b.pos[:, 0, 0] == pytest.approx([ramp_x(k) for k in range(127)])
    assert b.pos[:, 0, 1:] == pytest.approx(np.tile([250.0, 200.0], (127, 1)))
    assert m["reached"][0] and not m["collided"][0] and not m["timeout"][0]
    assert m["time_s"][0] == pytest.approx(126.0)
    assert m["path_length_m"][0] == pytest.approx(490.0)
    assert m["shortest_path_m"][0] == pytest.approx(490.0, rel=0.03, abs=2.0)
    assert m["path_ratio"][0] == pytest.approx(1.0, abs=0.03)
    assert m["heading_change_deg"][0] == 0.0 and m["pitch_change_deg"][0] == 0.0
    assert m["min_clearance_m"][0] == math.inf
    assert m["time_inside_sc_s"][0] == 0.0
    assert math.isnan(m["avoidance_start_m"][0])
    assert not m["stalled"][0] and m["longest_stall_s"][0] == 0.0  # 0.5 m/s after the first period
    assert b.trajectory(0).shape == (127, 3)
    assert np.all(b.sonar == 50.0)
    assert b.target_angle[:, 0] == pytest.approx(np.zeros((126, 2)))
    assert b.command[:, 0] == pytest.approx(np.tile([0.0, 0.0, 4.0], (126, 1)))


def test_summary_and_table(open_run):
    s = open_run.summary()
    assert s["episodes"] == 1 and s["success_rate"] == 1.0 and s["collision_rate"] == 0.0
    assert s["timeout_rate"] == 0.0 and s["mean_path_ratio"] == pytest.approx(1.0, abs=0.03)
    table = open_run.table().splitlines()
    assert len(table) == 3 and table[2].startswith("| open_horizontal | goal |")


def test_goal_reached_when_the_segment_passes_it():
    """Samples 2 m either side of the goal; the move between them passes through it (tolerance 1 m)."""
    x = ramp_x(28)  # 98 m
    s = mini("pass", goal=(x + 2.0, 250.0, 200.0), goal_tol_m=1.0)
    b = run_episodes([s], StraightToGoal())
    assert b.metrics["reached"][0]
    assert b.n_steps[0] == 29
    assert b.pos[29, 0, 0] == pytest.approx(x + 4.0)


def test_metrics_of_a_scripted_flight_by_hand():
    """Parked 2.5 m from a wall (inside S_c(0) = 3 m), turning 10 deg/s for 9 s, pitching +20 then -10 deg."""
    s = mini("parked", Box((2.5, 240.0, 190.0), (3.5, 260.0, 210.0)), plane="free", max_time_s=10.0)
    ctrl = Scripted([[10.0, 5.0, 0.0]] * 4 + [[10.0, -5.0, 0.0]] * 2 + [[10.0, 0.0, 0.0]] * 3 + [[0.0, 0.0, 0.0]])
    b = run_episodes([s], ctrl)
    m = b.metrics
    assert b.n_steps[0] == 10
    assert m["timeout"][0] and not m["reached"][0] and not m["collided"][0]
    assert math.isnan(m["time_s"][0]) and math.isnan(m["path_ratio"][0])
    assert m["path_length_m"][0] == 0.0
    assert np.all(b.pos[:, 0] == START)
    assert m["heading_change_deg"][0] == pytest.approx(90.0)
    assert m["pitch_change_deg"][0] == pytest.approx(30.0)
    assert math.degrees(b.heading[-1, 0]) == pytest.approx(90.0)
    assert math.degrees(b.pitch[-1, 0]) == pytest.approx(10.0)
    assert m["min_clearance_m"][0] == pytest.approx(2.5)
    assert m["time_inside_sc_s"][0] == pytest.approx(10.0)
    # the first command left pure pursuit (T_H = 0) by 10 deg while S3 read the wall at 2.5 m
    assert m["avoidance_start_m"][0] == pytest.approx(2.5)
    # S1, S3, S2 all on the wall's square face: eq. (1) holds on both sides
    assert m["avoidance_shape"][0] == Shape.PLANAR and b.table().endswith("| 2.5 | planar | 0.0 (0) | 0.0 |")
    assert m["shortest_path_m"][0] > 120.0 - s.goal_tol_m  # the wall is in the way
    # 10 periods at 0 m/s: a stall needs more than STALL_PERIODS = 10
    assert m["longest_stall_s"][0] == pytest.approx(10.0) and not m["stalled"][0]


def test_a_stall_is_counted_and_named():
    """Parked for 11 periods (> STALL_PERIODS) then 1 m/s: a stall, in the metrics, summary and table; a
    vehicle held at 0.3 m/s (above STALL_SPEED_MPS) never stalls."""
    s = mini("parked", max_time_s=14.0)
    b = run_episodes([s], Scripted([[0.0, 0.0, 0.0]] * 11 + [[0.0, 0.0, 1.0]]))
    assert b.metrics["stalled"][0] and b.metrics["longest_stall_s"][0] == pytest.approx(11.0)
    assert b.summary()["stalled"] == 1 and b.summary()["stall_rate"] == 1.0
    assert "| parked | timeout, stalled |" in b.table()
    assert outcome_text(b.summary()) == "0 goal, 0 collision, 1 timeout of 1 (1 stalled)"
    slow = run_episodes([s], Scripted([[0.0, 0.0, 0.3]]))
    assert not slow.metrics["stalled"][0] and slow.metrics["longest_stall_s"][0] == 0.0
    assert outcome_text(slow.summary()) == "0 goal, 0 collision, 1 timeout of 1"


def test_pure_pursuit_never_counts_as_avoidance_with_a_slower_pitch_rate():
    """StraightToGoal climbing at its 5 deg/s pitch limit with the seabed in S5's view is not avoiding."""
    s = mini("climb", Box((-20.0, 200.0, 150.0), (140.0, 300.0, 180.0)), goal=(120.0, 250.0, 240.0), plane="vertical")
    p = VehicleParams(max_pitch_rate_dps=5.0)
    b = run_episodes([s], StraightToGoal(p), vehicle=p, max_time_s=5.0)
    assert b.command[0, 0, 1] == pytest.approx(5.0)  # P = clip(T_V = 18.4 deg, 5)
    assert b.sonar[0, 0, 4] < 50.0  # an echo in view, so the avoidance detector is armed
    assert math.isnan(b.metrics["avoidance_start_m"][0])
    assert b.metrics["avoidance_shape"][0] == -1 and b.table().endswith("| nan | - | 0.0 (0) | 0.2 |")


def test_max_time_override_and_timeout():
    b = run_episodes([open_water()], StraightToGoal(), max_time_s=20.0)
    assert b.n_steps[0] == 20
    assert b.metrics["timeout"][0]
    assert b.pos.shape == (21, 1, 3)
    assert b.pos[-1, 0, 0] == pytest.approx(ramp_x(20))


# ---- collisions --------------------------------------------------------------------------------------------


def test_thin_wall_cannot_be_jumped():
    """A 1 m wall between the samples x = 98 and x = 102: both are 1.5 m clear, the move crosses it."""
    s = mini("thin", Box((99.5, 200.0, 150.0), (100.5, 300.0, 250.0)))
    b = run_episodes([s], StraightToGoal())
    m = b.metrics
    assert m["collided"][0] and not m["reached"][0]
    assert b.n_steps[0] == 29
    # both sampled states are 1.5 m clear, but the swept check finds the move through the wall
    assert m["min_clearance_m"][0] < 0.0
    assert math.isnan(m["avoidance_start_m"][0])  # pure pursuit never counts as avoidance


def test_collision_when_clearance_below_radius():
    # a post whose surface passes 0.5 m from the sampled state x = 62 (k = 19); the centre line misses it
    s = mini("graze", Cylinder(x=ramp_x(19), y=251.5, radius=1.0, z_min=150.0, z_max=250.0))
    b = run_episodes([s], StraightToGoal())
    assert b.metrics["collided"][0]
    assert b.n_steps[0] == 19
    assert b.metrics["min_clearance_m"][0] == pytest.approx(0.5)


def test_passing_within_the_radius_between_samples_is_a_collision():
    s = mini("post", Cylinder(x=100.0, y=250.5, radius=0.2, z_min=150.0, z_max=250.0))
    b = run_episodes([s], StraightToGoal())
    assert b.metrics["collided"][0]


def test_finished_vehicles_stay_frozen():
    wall = mini("wall", Box((60.0, 200.0, 150.0), (61.0, 300.0, 250.0)))
    goal = mini("near", goal=(40.0, 250.0, 200.0))
    b = run_episodes([wall, goal, mini("free")], StraightToGoal())
    n = b.n_steps
    assert b.metrics["collided"][0] and b.metrics["reached"][1] and b.metrics["reached"][2]
    assert n[1] < n[0] < n[2]
    for i in (0, 1):
        for arr in (b.pos, b.heading, b.pitch, b.speed):
            frozen = arr[n[i]:, i]
            assert np.all(frozen == frozen[0])
    assert len(b.pos) == n.max() + 1


def test_recorded_clearance_of_frozen_vehicle_matches_its_position():
    wall = mini("wall", Box((60.0, 200.0, 150.0), (61.0, 300.0, 250.0)))
    b = run_episodes([wall, mini("free")], StraightToGoal())
    w = World.single(wall.env)
    expected = w.clearance(0, b.pos[:, 0])
    assert b.clearance[:, 0] == pytest.approx(expected)



def test_a_finished_vehicle_is_not_cast_again_and_each_flight_is_as_if_flown_alone(monkeypatch):
    import fnn_torch.sim.episode as episode

    sensed, real = [], episode.read_sonars

    def counting(world, env, pos, *args, **kw):
        sensed.append(len(pos))
        return real(world, env, pos, *args, **kw)

    monkeypatch.setattr(episode, "read_sonars", counting)
    scenarios = [mini("wall", Box((60.0, 200.0, 150.0), (61.0, 300.0, 250.0))),
                 mini("near", goal=(40.0, 250.0, 200.0)), mini("free")]
    b = run_episodes(scenarios, StraightToGoal())
    n = b.n_steps
    assert len(set(n)) == 3  # they end one after another
    assert sensed == [3] + [int((n > t).sum()) for t in range(n.max())]  # the start, then each period's movers
    monkeypatch.setattr(episode, "read_sonars", real)
    for i, s in enumerate(scenarios):
        alone = run_episodes([s], StraightToGoal())
        assert alone.n_steps[0] == n[i]
        for got, want in ((b.pos, alone.pos), (b.sonar, alone.sonar), (b.clearance, alone.clearance)):
            assert np.array_equal(got[: len(want), i], want[:, 0])

# ---- errors ------------------------------------------------------------------------------------------------


def test_wrong_command_shape_raises():
    with pytest.raises(ValueError, match=r"controller returned shape \(1, 2\); expected \(1, 3\)"):
        run_episodes([mini("a")], lambda s, t, v: np.zeros((len(s), 2)))
    with pytest.raises(ValueError, match="controller returned shape"):
        run_episodes([mini("a"), mini("b")], lambda s, t, v: np.zeros((1, 3)))


def test_start_inside_an_obstacle_raises_naming_the_scenario():
    bad = mini("buried", Box((-5.0, 245.0, 195.0), (5.0, 255.0, 205.0)))
    with pytest.raises(ValueError, match=r"scenario 'buried': the start .* lies inside .* \(clearance -5.00 m\)"):
        run_episodes([mini("fine"), bad], StraightToGoal())
    close = mini("close", Box((0.5, 245.0, 195.0), (5.0, 255.0, 205.0)))  # 0.5 m < radius
    with pytest.raises(ValueError, match="scenario 'close'"):
        run_episodes([close], StraightToGoal())


def test_start_error_prints_plain_coordinates():
    bad = mini("buried", Box((-5.0, 245.0, 195.0), (5.0, 255.0, 205.0)))
    with pytest.raises(ValueError, match=r"the start \(0.0, 250.0, 200.0\) lies inside"):
        run_episodes([bad], StraightToGoal())


def test_no_scenarios_raises():
    with pytest.raises(ValueError, match="at least one scenario"):
        run_episodes([], StraightToGoal())


# ---- latency -----------------------------------------------------------------------------------------------


def replay(b: EpisodeBatch, applied: np.ndarray, params: VehicleParams, plane="horizontal") -> None:
    """Check that every recorded state is one vehicle step of the previous one under ``applied``."""
    for t in range(b.n_steps[0]):
        s = VehicleState.create(b.pos[t, :1], b.heading[t, :1], b.pitch[t, :1], b.speed[t, :1])
        new = step(s, applied[t][None], params, plane=plane)
        assert b.pos[t + 1, 0] == pytest.approx(new.pos[0])
        assert b.heading[t + 1, 0] == pytest.approx(new.heading[0])
        assert b.speed[t + 1, 0] == pytest.approx(new.speed[0])


def test_latency_one_step_delays_the_command():
    s = mini("turn", goal=(100.0, 290.0, 200.0), heading_deg=-30.0)
    p = VehicleParams()
    b0 = run_episodes([s], StraightToGoal())
    b1 = run_episodes([s], StraightToGoal(), latency_steps=1)
    replay(b0, b0.command[:, 0], p)
    # the first period holds course and speed (rest), then the command of step t - 1 is flown
    assert np.all(b1.pos[1, 0] == START) and b1.speed[1, 0] == 0.0
    assert math.degrees(b1.heading[1, 0]) == pytest.approx(-30.0)
    applied = np.vstack([[0.0, 0.0, 0.0], b1.command[:-1, 0]])
    replay(b1, applied, p)
    assert b0.metrics["reached"][0] and b1.metrics["reached"][0]
    assert b1.n_steps[0] > b0.n_steps[0]


# ---- determinism -------------------------------------------------------------------------------------------


NOISY = Disturbance(noise_std_m=1.0, dropout_prob=0.1, spurious_prob=0.05, current_mps=(0.0, 0.2, 0.0),
                    current_swing_mps=0.1, current_period_s=60.0)


@pytest.fixture(scope="module")
def noisy_scenarios():
    obstacle = Cylinder(x=70.0, y=252.0, radius=8.0, z_min=150.0, z_max=250.0)
    return [mini("apf", obstacle, disturbance=NOISY), mini("apf2", obstacle, disturbance=NOISY)]


def test_same_seed_same_rollout(noisy_scenarios):
    a = run_episodes(noisy_scenarios, PotentialField(), seed=5)
    b = run_episodes(noisy_scenarios, PotentialField(), seed=5)
    for name in ("pos", "heading", "pitch", "speed", "sonar", "command", "clearance"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    for k in a.metrics:
        assert np.array_equal(a.metrics[k], b.metrics[k], equal_nan=True), k


def test_different_seeds_differ_under_noise(noisy_scenarios):
    a = run_episodes(noisy_scenarios, PotentialField(), seed=5)
    c = run_episodes(noisy_scenarios, PotentialField(), seed=6)
    t = min(len(a.sonar), len(c.sonar))
    assert not np.array_equal(a.sonar[:t], c.sonar[:t])
    t = min(len(a.pos), len(c.pos))
    assert not np.allclose(a.pos[:t], c.pos[:t])
    # the two vehicles of one run see different noise on the same geometry
    assert not np.array_equal(a.sonar[:, 0], a.sonar[:, 1])


def test_noise_only_in_the_disturbed_scenario():
    obstacle = Cylinder(x=70.0, y=252.0, radius=8.0, z_min=150.0, z_max=250.0)
    calm, noisy = mini("calm", obstacle), mini("noisy", obstacle, disturbance=Disturbance(noise_std_m=2.0))
    b = run_episodes([calm, noisy], StraightToGoal(), max_time_s=15.0)
    w = World.single(calm.env)
    from fnn_torch.sim.sonar import SonarConfig, read_sonars

    clean, _ = read_sonars(w, np.zeros(15, int), b.pos[:15, 0], b.heading[:15, 0], b.pitch[:15, 0], SonarConfig())
    assert b.sonar[:, 0] == pytest.approx(clean)  # the calm vehicle reads true ranges
    assert np.any(b.sonar[:, 1] != b.sonar[:, 0])  # same track (straight ignores the sonars), noisy readings
    assert b.pos[:, 0] == pytest.approx(b.pos[:, 1])


def test_constant_current_drifts_the_track():
    d = Disturbance(current_mps=(0.0, 0.5, 0.0))
    b = run_episodes([mini("drift", disturbance=d, plane="vertical")], StraightToGoal(), max_time_s=10.0)
    # heading is held in the vertical plane: the drift is 0.5 m/s across, every period
    assert b.pos[:, 0, 1] == pytest.approx(250.0 + 0.5 * np.arange(11))
    assert b.heading[:, 0] == pytest.approx(np.zeros(11))


# ---- mirror symmetry of the closed loop --------------------------------------------------------------------


def assert_mirrored(a: EpisodeBatch, m: EpisodeBatch, y0: float = 250.0, tol: float = 1e-6) -> None:
    assert m.n_steps.tolist() == a.n_steps.tolist()
    mp = m.pos.copy()
    mp[..., 1] = 2 * y0 - mp[..., 1]
    assert mp == pytest.approx(a.pos, abs=tol)
    assert m.heading == pytest.approx(-a.heading, abs=tol)
    assert m.speed == pytest.approx(a.speed, abs=tol)
    assert m.sonar[..., 0] == pytest.approx(a.sonar[..., 1], abs=tol)
    assert m.sonar[..., 1] == pytest.approx(a.sonar[..., 0], abs=tol)
    assert m.sonar[..., 2:] == pytest.approx(a.sonar[..., 2:], abs=tol)
    assert m.target_angle[..., 0] == pytest.approx(-a.target_angle[..., 0], abs=tol)
    assert m.target_angle[..., 1] == pytest.approx(a.target_angle[..., 1], abs=tol)
    assert m.command[..., 0] == pytest.approx(-a.command[..., 0], abs=tol)
    for k in ("reached", "collided", "timeout"):
        assert m.metrics[k].tolist() == a.metrics[k].tolist()
    assert m.metrics["path_length_m"] == pytest.approx(a.metrics["path_length_m"], abs=tol)


def test_mirror_symmetry_potential_field():
    base = [single_obstacle(10.0), single_obstacle(10.0).with_disturbance(Disturbance(current_mps=(0.0, 0.2, 0.0)))]
    a = run_episodes(base, PotentialField())
    m = run_episodes([s.mirrored() for s in base], PotentialField())
    assert np.all(a.metrics["reached"])
    assert np.any(np.abs(a.pos[..., 1] - 250.0) > 5.0)  # the flight is not trivially on the mirror plane
    assert_mirrored(a, m)


def test_mirror_symmetry_teacher():
    base = [single_obstacle(10.0)]
    a = run_episodes(base, Teacher())
    m = run_episodes([s.mirrored() for s in base], Teacher())
    assert a.metrics["reached"][0]
    assert_mirrored(a, m, tol=1e-5)


# ---- shortest path ----------------------------------------------------------------------------------------


def test_shortest_path_around_a_wall():
    """A wall across y 230..270 at x = 50: the shortest path bends round an end (+ radius margin)."""
    s = mini("around", Box((49.0, 230.0, 150.0), (51.0, 270.0, 250.0)), goal=(100.0, 250.0, 200.0), goal_tol_m=1.0)
    r = 1.0 + 1.0  # vehicle radius plus half a 2 m cell, as the planner grows obstacles
    corner = math.hypot(49.0 - r, 20.0 + r)  # start -> near corner of the grown wall
    exact = corner + (51.0 + r - (49.0 - r)) + math.hypot(100.0 - (51.0 + r), 20.0 + r) - s.goal_tol_m
    got = shortest_path_length(s)
    assert got == pytest.approx(exact, rel=0.03, abs=2.0)
    assert got > 100.0 - s.goal_tol_m + 5.0


def test_shortest_path_free_plane_takes_the_shorter_plane():
    # a wide but low wall: going over it (vertical plane) is shorter than going round it
    low = Box((49.0, 200.0, 150.0), (51.0, 300.0, 205.0))
    free = mini("free", low, goal=(100.0, 250.0, 200.0), plane="free")
    vert = mini("vert", low, goal=(100.0, 250.0, 200.0), plane="vertical")
    horiz = mini("horiz", low, goal=(100.0, 250.0, 200.0), plane="horizontal")
    assert math.isnan(shortest_path_length(horiz))  # no way round inside the bounds
    assert shortest_path_length(free) == pytest.approx(shortest_path_length(vert))
    assert shortest_path_length(vert) < 100.0


def test_line_of_sight_holds_the_line_in_a_cross_current_where_pursuit_drifts_off_it():
    """A 0.8 m/s current across the track: pursuit of the goal (eq. 2-6) is carried 38 m off the line before it
    crabs back to the goal; line of sight (40 m lookahead) settles where the crab angle atan(e / 40) holds
    the current, about 8 m off. A waypoint dog-leg is flown through both waypoints' lines."""
    import dataclasses

    from fnn_torch.sim.controllers import StraightToGoal
    from fnn_torch.sim.scenarios import Disturbance, open_water
    from fnn_torch.track import Guidance

    crossed = open_water().with_disturbance(Disturbance(current_mps=(0.0, 0.8, 0.0)))
    dogleg = dataclasses.replace(open_water(), waypoints=((250.0, 350.0, 200.0),))
    runs = {g: run_episodes([crossed, dogleg], StraightToGoal(), guidance=Guidance(g)).metrics
            for g in ("point", "los")}
    for m in runs.values():
        assert m["reached"].all()
        assert m["max_cross_track_m"][1] < 2.0  # the dog-leg: on its two lines throughout
    assert runs["point"]["max_cross_track_m"][0] > 30.0
    assert runs["los"]["max_cross_track_m"][0] < 10.0
    # the steady crab: speed 4 m/s, current 0.8 m/s across: sin(atan(e / 40)) = 0.8 / 4
    assert runs["los"]["max_cross_track_m"][0] == pytest.approx(40.0 * np.tan(np.arcsin(0.2)), abs=0.5)


def test_a_track_that_passes_the_goal_early_is_flown_to_its_end():
    """Waypoints out and back past the goal: the flight ends at the goal only on the track's last segment."""
    import dataclasses

    from fnn_torch.sim.controllers import StraightToGoal
    from fnn_torch.sim.scenarios import open_water

    out_and_back = dataclasses.replace(open_water(), waypoints=((540.0, 250.0, 200.0), (540.0, 300.0, 200.0),
                                                                (450.0, 300.0, 200.0)), max_time_s=900.0)
    b = run_episodes([out_and_back], StraightToGoal())
    assert b.outcome(0) == "goal"
    assert b.metrics["path_length_m"][0] > 540.0 + 50.0 + 90.0  # not the 490 m straight to the goal
    assert np.isnan(b.metrics["path_ratio"][0])  # the start-to-goal planner knows no waypoints


def test_flights_run_numpys_blas_on_one_thread_and_give_the_callers_setting_back():
    """During ``run_episodes`` the controller's matrix products run on ``BLAS_THREADS`` BLAS thread; the
    caller's own limit holds again afterwards (a library must not change its caller's process)."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from fnn_torch.sim.episode import BLAS_THREADS

    def blas_threads():
        return sorted({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})

    if not blas_threads():
        pytest.skip("numpy's BLAS is not one that threadpoolctl controls")
    seen = []

    def pursue(sonar, target_angle, speed):
        seen.append(blas_threads())
        return np.column_stack([np.zeros((len(sonar), 2)), np.full(len(sonar), 4.0)])

    with threadpool_limits(limits=2, user_api="blas"):
        outside = blas_threads()
        run_episodes([mini("open")], pursue, path_ratio=False)
        assert blas_threads() == outside
    assert seen and all(s == [BLAS_THREADS] for s in seen) and outside == [2]
