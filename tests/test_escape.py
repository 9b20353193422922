"""Tests for fnn_torch.runtime.TrapEscape: the state machine by hand, and an escape from the dead end."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from fnn_torch.runtime import HeldController, OnnxController, TrapEscape

D = 50.0


class Parked:
    """A controller that never moves and records the target angles it was given."""

    def __init__(self) -> None:
        self.seen = []

    def __call__(self, sonar, target_angle, speed):
        self.seen.append(np.array(target_angle))
        return np.zeros((len(sonar), 3))


def test_a_stopped_vehicle_turns_to_the_open_side_then_leaves_without_turning_back():
    inner = Parked()
    esc = TrapEscape(inner, max_heading_change_deg=10.0, range_m=D, period_s=1.0, stuck_periods=3, leave_m=5.0)
    blocked = np.array([[10.0, 20.0, 5.0, D, D]])  # an echo ahead; the right side (S2) reads farther
    target, still = np.array([[30.0, 0.0]]), np.array([[0.0]])
    for _ in range(2):
        assert esc(blocked, target, still).tolist() == [[0.0, 0.0, 0.0]]  # the networks' own, until stuck
    assert esc(blocked, target, still).tolist() == [[-10.0, 0.0, 0.0]]  # third stuck period: turn right
    assert esc(blocked, target, still).tolist() == [[-10.0, 0.0, 0.0]]
    assert inner.seen[-1][0, 0] == 30.0  # turning: the networks still see the goal
    opened = np.array([[10.0, 20.0, D, D, D]])
    assert esc(opened, target, still).tolist() == [[0.0, 0.0, 0.0]]  # S3 reads no echo: leave
    esc(opened, target, np.array([[2.0]]))
    assert inner.seen[-1][0].tolist() == [0.0, 0.0]  # leaving: T_H = 0, T_V as it was
    esc(opened, target, np.array([[3.0]]))  # 2 m + 3 m travelled: the 5 m are flown
    esc(opened, target, still)
    assert inner.seen[-1][0, 0] == 30.0 and esc.mode.tolist() == [0]
    for _ in range(3):
        esc(blocked, target, still)
    assert esc.mode.tolist() == [1] and esc.escapes.tolist() == [1]
    esc(opened, target, still)
    assert esc.left_m.tolist() == [10.0]  # the second escape of the flight leaves twice as far
    esc.reset()
    assert esc(blocked, target, still).tolist() == [[0.0, 0.0, 0.0]]


def test_stuck_again_while_leaving_it_turns_again_and_a_side_echo_in_the_path_counts():
    inner = Parked()
    esc = TrapEscape(inner, 10.0, D, 1.0, stuck_periods=2, leave_m=50.0, beams="path", width_m=2.0)
    side = np.array([[3.0, 20.0, D, D, D]])  # S1's echo 1.5 m off the line of travel: in the way
    still, target = np.zeros((1, 1)), np.array([[30.0, 0.0]])
    esc(side, target, still)
    assert esc(side, target, still)[0].tolist() == [-10.0, 0.0, 0.0]  # stuck: it turns right, away from S1
    esc(np.full((1, 5), D), target, still)
    assert esc.mode.tolist() == [2]  # leaving, 50 m to go
    for _ in range(2):
        esc(side, target, still)
    assert esc.mode.tolist() == [1] and esc.escapes.tolist() == [1]  # stopped again while leaving: turns again


def test_reset_without_the_simulator_resets_the_hold_inside():
    from fnn_torch.runtime import SonarHold

    held = HeldController(Parked(), SonarHold(D, 1.0))
    esc = TrapEscape(held, 10.0, D, 1.0)
    esc(np.array([[10.0, D, D, D, D]]), np.zeros((1, 2)), np.zeros((1, 1)))
    assert np.isfinite(held.hold._last).any()
    esc.reset()
    assert held.hold._last is None


def test_a_moving_vehicle_or_open_water_never_triggers_it():
    inner = Parked()
    esc = TrapEscape(inner, 10.0, D, 1.0, stuck_periods=1)
    open_water = np.full((1, 5), D)
    for _ in range(5):
        assert esc(open_water, np.zeros((1, 2)), np.zeros((1, 1)))[0, 0] == 0.0
        assert esc(np.array([[D, D, 5.0, D, D]]), np.zeros((1, 2)), np.array([[1.0]]))[0, 0] == 0.0


@pytest.mark.parametrize(("kw", "match"), [({"leave_m": 0.0}, "leave_m"), ({"stuck_periods": 0}, "stuck_periods"),
                                           ({"stuck_speed_mps": float("nan")}, "stuck_speed_mps")])
def test_bad_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        TrapEscape(Parked(), 10.0, D, 1.0, **kw)


@pytest.fixture(scope="module")
def enveloped(tmp_path_factory) -> Path:
    from fnn_torch.export.onnx import export_controller
    from fnn_torch.models.auv import AUVController
    from fnn_torch.rules import parse_rule_bases
    from fnn_torch.sim.vehicle import VehicleParams

    rules = yaml.safe_load((Path(__file__).parents[1] / "configs/rule_base/expert.yaml").read_text())
    model = AUVController(parse_rule_bases(rules, ("heading", "pitch", "speed")), VehicleParams(stop_envelope=True))
    path = tmp_path_factory.mktemp("escape") / "expert.onnx"
    export_controller(model, path, run="test-escape")
    return path


def test_the_expert_with_the_envelope_waits_in_the_dead_end_and_escapes_it_with_trap_escape(enveloped):
    """The expert rules behind the stop envelope stop at the dead end's closed end and wait there until the
    time runs out; behind ``TrapEscape`` they turn, leave the passage and reach the goal, without a collision."""
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import dead_end

    held = HeldController.wrap(OnnxController.load(enveloped))
    waits = run_episodes([dead_end()], held, path_ratio=False)
    assert waits.outcome(0) == "timeout, stalled"
    escapes = run_episodes([dead_end()], TrapEscape.wrap(HeldController.wrap(OnnxController.load(enveloped))),
                           path_ratio=False)
    assert escapes.outcome(0).startswith("goal")  # after a stall: it waited before it turned
    assert escapes.metrics["min_clearance_m"][0] > 2.0
