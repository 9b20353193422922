"""A vehicle that cannot brake hard or turn at rest: its braking and its steerage speed in the file's metadata,
the stop envelope braking with the stated deceleration, and a trap escape that never turns without way on."""

import numpy as np
import pytest
import yaml

from fnn_torch import contract
from fnn_torch.contract import CONTRACT_V2
from fnn_torch.export.onnx import export_controller
from fnn_torch.models.auv import AUVController
from fnn_torch.rules import parse_rule_bases
from fnn_torch.runtime import HeldController, OnnxController, TrapEscape, flown
from fnn_torch.runtime.escape import FOLLOW
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import trap_set
from fnn_torch.sim.vehicle import VehicleParams, VehicleState, step
from tests.test_export_runtime import ROOT

RULES = yaml.safe_load((ROOT / "configs/rule_base/expert.yaml").read_text())
FINNED = VehicleParams(brake_mps2=0.2, min_steerage_mps=0.5)  # slows by drag alone, no steerage at rest


def expert(vehicle: VehicleParams) -> AUVController:
    return AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), vehicle)


def test_the_kinematic_plant_brakes_at_its_braking_and_turns_only_with_way_on():
    state = VehicleState.create(np.zeros((2, 3)), speed=np.array([2.0, 0.4]))
    after = step(state, np.array([[10.0, 10.0, 0.0], [10.0, 10.0, 0.0]]), FINNED)
    assert after.speed.tolist() == pytest.approx([1.8, 0.2])  # 0.2 m/s^2 for 1 s, not the 0.5 of max_accel_mps2
    assert after.heading[0] == pytest.approx(np.radians(10.0)) and after.heading[1] == 0.0  # 0.4 < 0.5 m/s
    assert after.pitch[1] == 0.0
    nominal = step(state, np.array([[10.0, 10.0, 0.0]] * 2), VehicleParams())
    assert nominal.speed.tolist() == pytest.approx([1.5, 0.0]) and nominal.heading[1] == pytest.approx(np.radians(10))


@pytest.mark.parametrize("bad, match", [({"brake_mps2": 0.0}, "brake_mps2"), ({"min_steerage_mps": -1.0},
                                                                                "min_steerage_mps"),
                                        ({"min_steerage_mps": 4.0}, "min_steerage_mps must be below")])
def test_a_braking_or_steerage_that_cannot_be_is_refused_by_name(bad, match):
    with pytest.raises(ValueError, match=match):
        VehicleParams(**bad)


@pytest.mark.parametrize("assumed, margin_kept", [(0.5, False), (0.2, True)])
def test_the_envelope_keeps_its_margin_only_with_the_braking_the_vehicle_has(assumed, margin_kept):
    """Straight at a wall 60 m ahead at full speed, each period at the envelope's speed (``contract.stop_speed``)
    of the wall's range, on a vehicle that brakes at 0.2 m/s^2: an envelope that assumes 0.5 m/s^2 runs it into
    the wall, one that assumes the 0.2 it has stops it 3 m or more short."""
    state = VehicleState.create(np.array([[0.0, 0.0, 0.0]]), speed=4.0)
    closest = np.inf
    for _ in range(200):
        d = 60.0 - state.pos[0, 0]
        v = contract.stop_speed(np.array([[d]]), assumed, 1.0, 3.0)[0, 0]
        state = step(state, np.array([[0.0, 0.0, min(v, 4.0)]]), FINNED)
        closest = min(closest, 60.0 - state.pos[0, 0])
    assert (closest >= 3.0 - 1e-9) == margin_kept
    assert (closest < 0.0) != margin_kept  # without the margin it does not stop short at all


def test_a_file_states_the_braking_and_the_steerage_it_was_made_for(tmp_path):
    finned = OnnxController.load(export_controller(expert(FINNED), tmp_path / "f.onnx")["path"])
    assert (finned.metadata.braking_mps2, finned.metadata.steerage_mps) == (0.2, 0.5)
    escape = TrapEscape.wrap(finned)
    assert (escape.accel, escape.steerage) == (0.2, 0.5)
    plain = OnnxController.load(export_controller(expert(VehicleParams()), tmp_path / "p.onnx",
                                                  contract=CONTRACT_V2)["path"])
    assert (plain.metadata.braking_mps2, plain.metadata.steerage_mps) == (0.5, 0.0)  # max_accel_mps2, turns at rest


def test_the_escape_never_turns_without_steerage_way_and_the_file_does_as_the_numpy_stack(tmp_path):
    """The trap set on the fin-steered vehicle: wherever the numpy escape follows a wall at a measured speed below
    the steerage speed its H is 0; and the file of the same networks (its stages inside, fed no velocity) flies the same
    flights."""

    log = []

    class Spy(TrapEscape):
        def __call__(self, sonar, target_angle, speed, *altitude):
            command = super().__call__(sonar, target_angle, speed, *altitude)
            log.append((self.mode == FOLLOW, np.abs(np.asarray(speed)).reshape(-1), command[:, 0]))
            return command

    model = expert(FINNED)
    stateless = OnnxController.load(export_controller(model, tmp_path / "c2.onnx", contract=CONTRACT_V2)["path"])
    flights = trap_set()
    a = run_episodes(flights, Spy.wrap(HeldController.wrap(stateless)), vehicle=FINNED, path_ratio=False).metrics
    following = np.concatenate([f for f, _, _ in log])
    slow = np.concatenate([v for _, v, _ in log]) < FINNED.min_steerage_mps
    turn = np.concatenate([h for _, _, h in log])
    assert (following & slow).sum() > 20  # the rule was put to the test
    assert (turn[following & slow] == 0.0).all() and (np.abs(turn[following & ~slow]) > 0).any()
    whole = OnnxController.load(export_controller(model, tmp_path / "c3.onnx")["path"])
    b = run_episodes(flights, flown(whole, velocity=False), vehicle=FINNED, path_ratio=False).metrics
    for key in ("reached", "collided", "timeout"):
        assert a[key].tolist() == b[key].tolist(), key
