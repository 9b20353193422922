"""Tests for fnn_torch.runtime.TrapEscape: the state machine by hand, its limits on random readings, and
escapes from the dead end and the U-trap in closed loop."""

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from fnn_torch import contract
from fnn_torch.contract import CONTRACT_V2
from fnn_torch.runtime import HeldController, OnnxController, SonarHold, TrapEscape, flown

D = 50.0
STOP = {"max_speed_mps": 4.0, "accel_mps2": 0.5, "margin_m": 3.0}  # the kinematic vehicle's envelope


class Parked:
    """A controller that commands nothing (H = P = V = 0) and records the target angles it was given."""

    def __init__(self) -> None:
        self.seen = []

    def __call__(self, sonar, target_angle, speed):
        self.seen.append(np.array(target_angle))
        return np.zeros((len(sonar), 3))


def escape(**settings) -> TrapEscape:
    return TrapEscape(Parked(), 10.0, D, 1.0, **STOP, **settings)


def reading(s1=D, s2=D, s3=D) -> np.ndarray:
    return np.array([[s1, s2, s3, D, D]])


STILL, AHEAD = np.zeros((1, 1)), np.zeros((1, 2))  # at rest; the goal straight ahead


def test_hemmed_in_and_slow_it_follows_the_wall_with_the_farther_side_open():
    esc = escape()
    hemmed = reading(20.0, 15.0, 18.0)  # S1, S2, S3 all within 25 m; S1 (left) reads farther
    assert esc(hemmed, AHEAD, STILL).tolist() == [[0.0, 0.0, 0.0]]  # one period: the networks' own
    # the second: it follows, turning left (away from the wall on its right) at the full rate, since the echo
    # ahead (S3, 18 m) is within front_m; V = min(stop speed at 18 m = sqrt(0.25 + 15) - 0.5 = 3.41, 1 m/s)
    assert esc(hemmed, AHEAD, STILL).tolist() == [[10.0, 0.0, 1.0]]
    assert esc.mode.tolist() == [1] and esc.side.tolist() == [1.0] and esc.turned.tolist() == [10.0]
    # the wall on the right (S2) at 30 m, the way ahead open: steer towards it, 0.5 deg/m x (20 - 30) m, at 2 m/s
    assert esc(reading(s2=30.0), AHEAD, STILL).tolist() == [[-5.0, 0.0, 2.0]]
    assert esc(reading(s2=20.0), AHEAD, STILL).tolist() == [[0.0, 0.0, 2.0]]  # on the line: straight on
    assert esc(reading(s2=12.0), AHEAD, STILL).tolist() == [[4.0, 0.0, 2.0]]  # too close: away from it
    assert esc.turned.tolist() == [9.0]  # 10 - 5 + 0 + 4
    # the wall's end (S2 reads no echo): round it towards the wall at half the rate, until the count is back
    assert esc(reading(), AHEAD, STILL).tolist() == [[-5.0, 0.0, 2.0]]  # 9 -> 4
    assert esc(reading(), AHEAD, STILL).tolist() == [[-5.0, 0.0, 2.0]]  # 4 -> -1: turned back past the goal's way
    assert esc(reading(), AHEAD, STILL).tolist() == [[0.0, 0.0, 0.0]] and esc.mode.tolist() == [0]  # cruise
    esc.reset()
    assert esc.mode is None


def test_a_vehicle_that_turned_to_one_side_before_it_was_hemmed_in_follows_the_other_way():
    """T_H = -40: the goal lies 40 deg to the right, so the vehicle has turned left into what closed in; it
    follows with the wall on its left (S1) and turns right. Its count starts at the 40 deg it turned left, so
    it is not turned away from the goal to its following side: it leaves as soon as the way ahead is clear."""
    esc = escape(hemmed_periods=1)
    assert esc(reading(25.0 - 1e-9, 5.0, 18.0), np.array([[-40.0, 0.0]]), STILL).tolist() == [[-10.0, 0.0, 1.0]]
    assert esc.side.tolist() == [-1.0] and esc.turned.tolist() == [30.0]
    assert esc(reading(20.0, s3=30.0), AHEAD, STILL)[0].tolist() == [0.0, 0.0, 2.0]  # S1 is the wall, on the line
    assert esc(reading(30.0, s3=30.0), AHEAD, STILL)[0].tolist() == [5.0, 0.0, 2.0]  # towards it: left
    assert esc.mode.tolist() == [1]
    assert esc(reading(30.0), AHEAD, STILL).tolist() == [[0.0, 0.0, 0.0]] and esc.mode.tolist() == [0]


def test_it_leaves_as_soon_as_its_count_is_back_at_zero_with_the_way_clear():
    esc = escape(hemmed_periods=1)
    esc(reading(20.0, 15.0, 18.0), AHEAD, STILL)  # left at the full rate: 10 deg
    assert esc(reading(s2=40.0, s3=30.0), AHEAD, STILL)[0, 0] == -10.0  # towards the far wall: back to 0
    assert esc.turned.tolist() == [0.0] and esc.mode.tolist() == [1]
    assert esc(reading(s2=40.0), AHEAD, STILL).tolist() == [[0.0, 0.0, 0.0]]  # count 0, nothing in the way
    assert esc.mode.tolist() == [0]


def test_an_invalid_speed_is_never_slow_and_an_invalid_goal_bearing_reads_straight_ahead():
    esc = escape(hemmed_periods=1, stuck_periods=1)
    for bad in (np.nan, np.inf):
        esc(reading(20.0, 15.0, 18.0), AHEAD, np.array([[bad]]))
        assert esc.mode.tolist() == [0]
    esc(reading(20.0, 15.0, 18.0), np.array([[np.inf, 0.0]]), STILL)  # T_H read as 0: the farther side, left
    assert esc.mode.tolist() == [1] and esc.side.tolist() == [1.0] and esc.turned.tolist() == [10.0]


def test_it_leaves_when_it_has_lost_the_wall_for_lost_periods():
    esc = escape(hemmed_periods=1, lost_periods=3)
    for _ in range(3):  # hemmed, the echo ahead within front_m: 30 deg to the left
        esc(reading(20.0, 15.0, 18.0), AHEAD, STILL)
    assert esc.turned.tolist() == [30.0]
    esc(reading(), AHEAD, STILL)  # nothing in sight: towards the lost wall, 25 deg turned away
    esc(reading(), AHEAD, STILL)  # 20 deg
    assert esc.mode.tolist() == [1]
    esc(reading(), AHEAD, STILL)  # a third period without the wall: past it, or it was a phantom
    assert esc.mode.tolist() == [0] and esc.turned.tolist() == [20.0]


def test_stopped_with_an_echo_in_the_way_it_follows_too():
    esc = escape(stuck_periods=3)
    ahead_only = reading(s3=10.0)  # S1 and S2 open: not hemmed, but the networks do not move
    for _ in range(2):
        assert esc(ahead_only, AHEAD, STILL).tolist() == [[0.0, 0.0, 0.0]]
    assert esc(ahead_only, AHEAD, STILL)[0, 0] == 10.0 and esc.mode.tolist() == [1]


def test_a_vehicle_whose_commands_turned_it_a_full_circle_follows_on_the_way_it_circles():
    class Circling(Parked):
        def __call__(self, sonar, target_angle, speed):
            super().__call__(sonar, target_angle, speed)
            return np.tile([-9.0, 0.0, 3.0], (len(sonar), 1))  # right at 9 deg a period, at 3 m/s

    esc = TrapEscape(Circling(), 10.0, D, 1.0, **STOP)
    for _ in range(39):  # 351 deg
        assert esc(reading(s1=30.0), AHEAD, np.array([[3.0]])).tolist() == [[-9.0, 0.0, 3.0]]
    esc(reading(s1=30.0), AHEAD, np.array([[3.0]]))  # 360 deg: it follows the wall on its left, S1
    assert esc.mode.tolist() == [1] and esc.side.tolist() == [-1.0] and esc.circling.tolist() == [0.0]
    assert esc(reading(s1=30.0, s3=30.0), AHEAD, np.array([[3.0]]))[0].tolist() == [5.0, 0.0, 2.0]


def test_a_moving_vehicle_or_open_water_never_starts_it():
    esc = escape(hemmed_periods=1, stuck_periods=1)
    for _ in range(5):
        assert esc(reading(20.0, 15.0, 18.0), AHEAD, np.array([[3.0]]))[0, 0] == 0.0  # faster than slow_mps
        assert esc(reading(), AHEAD, STILL)[0, 0] == 0.0
    assert esc.mode.tolist() == [0]


def test_a_flight_held_in_its_vertical_plane_never_starts_it():
    esc = escape(hemmed_periods=1)
    esc.reset(SimpleNamespace(scenarios=[SimpleNamespace(plane="vertical"), SimpleNamespace(plane="free")]))
    hemmed = np.repeat(reading(20.0, 15.0, 18.0), 2, axis=0)
    command = esc(hemmed, np.zeros((2, 2)), np.zeros((2, 1)))
    assert esc.mode.tolist() == [0, 1] and command[:, 0].tolist() == [0.0, 10.0]


def test_every_command_keeps_the_limits_and_the_stop_envelope():
    """Random readings (NaN, inf, negative and beyond D included), speeds and target angles: while it follows,
    |H| <= the largest heading change and 0 <= V <= min(top speed, the stop envelope's speed)."""
    rng = np.random.default_rng(0)
    n = 4000
    esc = escape(hemmed_periods=1, stuck_periods=1)
    seen = 0
    for _ in range(6):
        sonar = rng.uniform(-5.0, 70.0, (n, 5))
        sonar[rng.random((n, 5)) < 0.05] = np.nan
        sonar[rng.random((n, 5)) < 0.05] = np.inf
        speed, target = rng.uniform(0.0, 3.0, (n, 1)), rng.uniform(-200.0, 200.0, (n, 2))
        command = esc(sonar, target, speed)
        following = esc.mode == 1
        seen += following.sum()
        cap = contract.stop_speed(contract.nearest_echo(sonar, D, "path", 30.0, 2.0), 0.5, 1.0, 3.0)[:, 0]
        assert np.all(np.abs(command[following, 0]) <= 10.0)
        assert np.all((command[following, 2] >= 0.0) & (command[following, 2] <= np.minimum(4.0, cap[following])))
    assert seen > n  # the law was tried on many following vehicles


class Pursuer:
    """A controller that turns towards the goal at the full rate (H = T_H within +-10 deg) and keeps its speed."""

    def __call__(self, sonar, target_angle, speed):
        return np.column_stack([np.clip(target_angle[:, 0], -10.0, 10.0), np.zeros(len(sonar)), speed[:, 0]])


def remembering() -> TrapEscape:
    """An escape with the memory of a lost side echo (a 3 m vehicle) around the ``Pursuer``."""
    return TrapEscape(Pursuer(), 10.0, D, 1.0, **STOP, length_m=3.0)


@pytest.mark.parametrize("side", [0, 1])  # S1 on the left, the goal left (T_H > 0); S2 on the right, mirrored
def test_it_does_not_turn_back_towards_a_side_echo_it_lost_until_the_echo_is_astern(side):
    """At 1 m/s, S_c = 1 / radians(10) + 3 = 8.73 m. S1 reads 4 m (within S_c), then every beam reads open water:
    the travel left until the echo is astern is 4 cos 30 + 3 = 6.46 m, 1 m less each period, so for six periods
    (5.46 ... 0.46 m left) the vehicle may not turn left towards the goal 70 deg off its nose; the seventh it turns."""
    esc, sign = remembering(), 1.0 if side == 0 else -1.0
    goal, speed = np.array([[70.0 * sign, 0.0]]), np.ones((1, 1))
    echo = reading(s1=4.0) if side == 0 else reading(s2=4.0)
    assert esc(echo, goal, speed)[0, 0] == 10.0 * sign  # the echo is seen: the controller's own command
    assert esc.memory[0, side] == pytest.approx(4.0 * math.cos(math.radians(30.0)) + 3.0)
    turns = [float(esc(reading(), goal, speed)[0, 0]) for _ in range(7)]
    assert turns == [0.0] * 6 + [10.0 * sign]
    assert esc.memory.tolist() == [[0.0, 0.0]]


def test_the_memory_keeps_only_an_echo_within_s_c_and_memory_m_and_bounds_only_open_water():
    """At 0.5 m/s S_c = 0.5 / radians(10) + 3 = 5.86 m: an echo at 6 m is not remembered, one at 5.8 m is, but while
    another beam reads an echo (S3 at 30 m) the controller sees the obstacle and is not bounded. At 2 m/s (S_c =
    14.5 m) ``memory_m`` (8 m) keeps an echo at 8 m and not one at 8.5 m. An invalid speed reads as the top speed:
    the travel closes 4 m a period."""
    goal, slow, fast = np.array([[70.0, 0.0]]), np.full((1, 1), 0.5), np.full((1, 1), 2.0)
    esc = remembering()
    esc(reading(s1=6.0), goal, slow)
    assert esc.memory.tolist() == [[0.0, 0.0]] and esc(reading(), goal, slow)[0, 0] == 10.0
    esc(reading(s1=5.8), goal, slow)
    assert esc(reading(s3=30.0), goal, slow)[0, 0] == 10.0  # an echo ahead: not open water
    assert esc(reading(), goal, slow)[0, 0] == 0.0  # open water, the echo at 5.8 m not yet astern
    for r, kept in ((8.5, False), (8.0, True)):
        esc = remembering()
        esc(reading(s1=r), goal, fast)
        assert (esc.memory[0, 0] > 0.0) == kept and (esc(reading(), goal, fast)[0, 0] == 0.0) == kept
    esc = remembering()
    esc(reading(s1=7.0), goal, np.full((1, 1), np.nan))
    assert esc.memory[0, 0] == pytest.approx(7.0 * math.cos(math.radians(30.0)) + 3.0)
    esc(reading(), goal, np.full((1, 1), np.nan))
    assert esc.memory[0, 0] == pytest.approx(7.0 * math.cos(math.radians(30.0)) - 1.0)
    assert TrapEscape(Pursuer(), 10.0, D, 1.0, **STOP).length is None  # without the length: no memory


@pytest.mark.parametrize(("s1", "s2", "s3", "h"), [
    (3.0, D, D, -10.0),  # S1 at 3 m, 1.5 m abeam: in the 2 m path, so the full turn right, away from it
    (D, 3.5, D, 10.0),  # S2: left
    (3.9, 3.5, D, 10.0),  # both in the path: away from the nearer, S2's
    (3.5, 3.9, D, -10.0),  # S1's the nearer
    (3.5, 3.5, D, 10.0),  # as near: left, the rule base's tie-break (hemmed in dead ahead, it turns left)
    (3.0, D, 20.0, 0.0),  # an echo ahead on S3: not this rule's (the networks' own, and the escape's hemmed count)
    (4.1, D, D, 0.0),  # 2.05 m abeam: outside the path
])
def test_stopped_by_a_side_echo_in_its_path_it_turns_away_from_it_at_the_full_rate(s1, s2, s3, h):
    """Contract 5: the controller commands a stop (Parked: H = V = 0) with an echo of S1 or S2 in the stop envelope's
    path (r sin 30 <= 2 m) and S3 clear; the escape turns away from the side echo at the full rate, 10 deg. A moving
    command (V above stuck_mps) is left alone, and an escape without the length (contracts 3 and 4) never turns."""
    esc = TrapEscape(Parked(), 10.0, D, 1.0, **STOP, length_m=3.0)
    assert esc(reading(s1, s2, s3), AHEAD, STILL).tolist() == [[h, 0.0, 0.0]]
    moving = TrapEscape(Pursuer(), 10.0, D, 1.0, **STOP, length_m=3.0)
    assert moving(reading(s1, s2, s3), AHEAD, np.ones((1, 1)))[0, 0] == 0.0  # the goal dead ahead, V = 1 m/s
    assert escape()(reading(s1, s2, s3), AHEAD, STILL)[0, 0] == 0.0


@pytest.mark.parametrize(("kw", "match"), [
    ({"hemmed_periods": 0}, "hemmed_periods"), ({"lost_periods": 1.5}, "lost_periods"),
    ({"follow_mps": float("nan")}, "follow_mps"), ({"hemmed_m": -1.0}, "hemmed_m"),
    ({"margin_m": -1.0}, "margin_m"), ({"leave_m": 50.0}, "unknown settings"), ({"beams": "left"}, "beams"),
    ({"hemmed_m": 60.0}, "hemmed_m must not exceed the sonar range"), ({"front_m": 51.0}, "front_m"),
    ({"side_angle_deg": 90.0}, "side_angle_deg"), ({"length_m": 0.0}, "length_m"),
    ({"length_m": float("inf")}, "length_m"), ({"memory_m": 60.0}, "memory_m must not exceed")])
def test_bad_settings_are_refused(kw, match):
    base = {"max_speed_mps": 4.0, "accel_mps2": 0.5, "margin_m": 3.0}
    with pytest.raises(ValueError, match=match):
        TrapEscape(Parked(), 10.0, D, 1.0, **(base | kw))


def test_reset_without_the_simulator_resets_a_hold_inside():
    held = HeldController(Parked(), SonarHold(D, 1.0))
    esc = TrapEscape(held, 10.0, D, 1.0, **STOP)
    esc(reading(s1=10.0), AHEAD, STILL)
    assert np.isfinite(held.hold._last).any()
    esc.reset()
    assert held.hold._last is None


@pytest.fixture(scope="module")
def enveloped(tmp_path_factory) -> Path:
    from fnn_torch.export.onnx import export_controller
    from fnn_torch.models.auv import AUVController
    from fnn_torch.rules import parse_rule_bases
    from fnn_torch.sim.vehicle import VehicleParams

    rules = yaml.safe_load((Path(__file__).parents[1] / "configs/rule_base/expert.yaml").read_text())
    model = AUVController(parse_rule_bases(rules, ("heading", "pitch", "speed")), VehicleParams(stop_envelope=True))
    path = tmp_path_factory.mktemp("escape") / "expert.onnx"
    export_controller(model, path, run="test-escape", contract=CONTRACT_V2)  # the networks alone: the numpy stages
    return path


def test_wrap_reads_the_file_and_goes_behind_the_hold(enveloped):
    held = HeldController.wrap(OnnxController.load(enveloped))
    wrapped = TrapEscape.wrap(held)
    assert isinstance(wrapped, HeldController) and wrapped.hold is not held.hold  # its own hold: no shared state
    assert vars(wrapped.hold) == vars(held.hold)  # of the same settings
    esc = wrapped.controller
    assert isinstance(esc, TrapEscape) and esc.controller is held.controller
    assert wrapped.unwrapped is held.controller  # the stateless map, for control-surface plots
    m = held.metadata
    assert (esc.max_turn, esc.range_m, esc.period_s, esc.max_speed, esc.accel, esc.margin) == (
        m.max_heading_change_deg, m.sonar_range_m, m.control_period_s, m.max_speed_mps, m.max_accel_mps2,
        m.stop_margin_m)
    assert esc.way == (m.stop_beams, m.sonar_side_angle_deg, m.stop_width_m, m.stop_height_m)
    # behind the hold, a lost echo is still an echo for the escape: hemmed in (the envelope holds V below
    # 1.8 m/s), one dropout, still hemmed
    sonar, at_rest = np.array([[12.0, 9.0, 8.0, D, D]], dtype=np.float32), np.zeros((1, 1), np.float32)
    altitude, target = np.full((1, 1), np.inf, np.float32), np.zeros((1, 2), np.float32)
    wrapped(sonar, target, at_rest, altitude)
    dropped = sonar.copy()
    dropped[0, 1] = D
    wrapped(dropped, target, at_rest, altitude)
    assert esc.mode.tolist() == [1]
    wrapped.reset()  # a program's reset between missions, without the simulator: the hold and the escape
    assert esc.mode is None and wrapped.hold._last is None
    # one vehicle's arrays (as HeldController.step takes them) fly as a batch of one
    batch = [wrapped(x[None], target, at_rest, altitude) for x in (sonar[0], dropped[0])]
    wrapped.reset()
    single = [wrapped.step(x, target[0], at_rest[0], altitude[0]) for x in (sonar[0], dropped[0])]
    assert [c.shape for c in single] == [(3,), (3,)]
    assert np.array_equal(np.stack(single), np.concatenate(batch)) and esc.mode.tolist() == [1]


def test_the_simulator_tells_it_which_flights_cannot_turn(enveloped):
    """Behind ``HeldController.reset(ctx)``, as the simulator calls it: the tall face, held in its vertical plane,
    stops hemmed in at the face and never follows; the U-trap in the same batch follows its walls out."""
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import tall_face, u_trap

    class Spy(TrapEscape):
        followed = None

        def _follow(self, d, ahead, v):
            now = self.mode == 1
            Spy.followed = now if Spy.followed is None else Spy.followed | now
            return super()._follow(d, ahead, v)

    flights = run_episodes([tall_face(), u_trap()], Spy.wrap(HeldController.wrap(OnnxController.load(enveloped))),
                           path_ratio=False)
    assert Spy.followed.tolist() == [False, True]
    assert flights.outcome(0).startswith("timeout") and flights.outcome(1).startswith("goal")


def test_the_expert_with_the_envelope_waits_in_the_dead_end_and_escapes_it_behind_trap_escape(enveloped):
    """The expert rules behind the stop envelope stop at the dead end's closed end and wait there until the
    time runs out; behind ``TrapEscape`` they follow a wall out of the passage and reach the goal."""
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import dead_end

    held = HeldController.wrap(OnnxController.load(enveloped))
    waits = run_episodes([dead_end()], held, path_ratio=False)
    assert waits.outcome(0) == "timeout, stalled"
    escapes = run_episodes([dead_end()], TrapEscape.wrap(held), path_ratio=False)
    assert escapes.outcome(0) == "goal"
    assert escapes.metrics["min_clearance_m"][0] > 2.0


@pytest.mark.slow
def test_the_shipped_controller_escapes_both_traps_in_a_cross_current(default_run):
    """The disturbed dead end and U-trap, five draws each: behind the hold alone the shipped controller stops
    in a corner and the 0.3 m/s cross current carries it onto a wall in some of them; behind ``TrapEscape``
    it follows a wall out, and none collides."""
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import dead_end, u_trap

    flights = [s.with_disturbance() for s in (dead_end(), u_trap())] * 5
    shipped = OnnxController.load(default_run / "controller.onnx")  # contract 3: the hold and the escape inside
    alone = run_episodes(flights, flown(shipped, escape=False), path_ratio=False).metrics
    escaping = run_episodes(flights, flown(shipped), path_ratio=False).metrics
    assert alone["collided"].any()
    assert not escaping["collided"].any()
    assert escaping["reached"].sum() > alone["reached"].sum()


@pytest.mark.slow
def test_the_shipped_controller_escapes_traps_it_was_not_tuned_on(default_run):
    """``trap_set()``: 16 U-traps and dead ends of other sizes and offsets than the edge set's (on which the
    escape's settings were chosen), calm and in currents of 0.2, -0.3 and 0.4 m/s across the track with the
    standard sonar faults, four draws of those faults: N = 256 flights. Claim: behind the escape the
    collision rate is <= 2 %, so at most k = 11 collisions (``binomial.bound``: a controller that meets
    the claim fails with probability <= 1 %; a true rate of 10 % passes with probability 0.0006). And paired
    by flight, the escape collides less often than the hold alone (sign test, 1 % level)."""
    from binomial import ALPHA, binomial_sf, bound, sign_test_worse

    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import trap_set

    shipped = OnnxController.load(default_run / "controller.onnx")  # contract 3: the hold and the escape inside
    flights = trap_set() * 4
    alone = run_episodes(flights, flown(shipped, escape=False), path_ratio=False, seed=3).metrics
    escaping = run_episodes(flights, flown(shipped), path_ratio=False, seed=3).metrics
    k = bound(len(flights), 0.02)
    assert k == 11 and 1.0 - binomial_sf(k, len(flights), 0.10) < 1e-3
    assert escaping["collided"].sum() <= k
    assert sign_test_worse(alone["collided"], escaping["collided"]) < ALPHA


def test_a_stopped_vehicle_that_cannot_turn_creeps_past_an_echo_off_its_nose_and_only_then():
    """Held in its vertical plane at the pitch limit over a sphere, S5 reads the sphere 3.2 m off (1.6 m abeam of the
    line of travel, inside the 2 m path) and the envelope stops it for good. After ``stuck_periods`` stopped, the
    escape lets it creep at ``creep_mps``; not with the forward beam short of ``front_m``, not with the echo nearer
    than ``creep_abeam_m`` abeam, not in a plane where it can turn (it follows a wall there)."""

    def stopped(_sonar, _target, speed, *_):
        return np.zeros((len(speed), 3))

    def fly(sonar, plane="vertical", periods=8):
        escape = TrapEscape(stopped, 10.0, 50.0, 1.0, 4.0, 0.5, 3.0)
        escape.reset(SimpleNamespace(scenarios=[SimpleNamespace(plane=plane)]))
        speeds = []
        for _ in range(periods):
            speeds.append(escape(np.array([sonar]), np.zeros((1, 2)), np.array([[0.0]]))[0, 2])
        return speeds, escape.mode[0]

    over_sphere = [50.0, 50.0, 50.0, 50.0, 3.2]
    speeds, mode = fly(over_sphere)
    assert speeds[:4] == [0.0] * 4 and speeds[4:] == [0.25] * 4 and mode == 0  # the 5th stopped period creeps
    assert fly([50.0, 50.0, 19.0, 50.0, 3.2])[0] == [0.0] * 8  # something on the nose within 20 m
    assert fly([50.0, 50.0, 50.0, 50.0, 2.8])[0] == [0.0] * 8  # 1.4 m abeam: too close to pass
    speeds, mode = fly(over_sphere, plane="free")
    assert mode == 1  # where it can turn, it follows a wall instead
