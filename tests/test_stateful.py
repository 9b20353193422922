"""Contracts 3 and 5: the sonar hold and the trap escape inside the ONNX file, with state in and state out.

The numpy stages (``runtime.hold``, ``runtime.escape``) are the reference: the file must give their commands on
any sequence of readings, and fly the same flights. The module's files are the current contract's (5: the escape
remembers a lost side echo), flown without the velocity over ground (contract 4's input, ``tests/test_velocity.py``);
a contract-3 file keeps the escape it was written with, without that memory."""

import pickle
from types import SimpleNamespace

import numpy as np
import onnx
import pytest
import torch
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fnn_torch.contract import CONTRACT_V2, CONTRACT_V3, CONTRACT_V5, STATE, STATE_INITIAL, STATE_V3
from fnn_torch.export.onnx import export_controller
from fnn_torch.models.auv import AUVController
from fnn_torch.rules import parse_rule_bases
from fnn_torch.runtime import ContractError, HeldController, OnnxController, SonarHold, TrapEscape, flown
from fnn_torch.runtime.controller import ControllerMetadata
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import edge_set, suite, trap_set
from fnn_torch.sim.vehicle import VehicleParams
from tests.test_export_runtime import ROOT

RULES = yaml.safe_load((ROOT / "configs/rule_base/expert.yaml").read_text())
D = 50.0  # the sonar range (m)


def moved(vehicle: VehicleParams | None = None) -> AUVController:
    """The expert rules with every parameter moved a little: parity off the expert's special points."""
    m = AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), vehicle or VehicleParams())
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=g) * p.abs().mean())
    return m


def pair(folder, vehicle=None, contract=CONTRACT_V5):
    """(contract-2 file, stateful file of ``contract``) of the same networks."""
    model = moved(vehicle)
    return (export_controller(model, folder / "c2.onnx", contract=CONTRACT_V2)["path"],
            export_controller(model, folder / f"c{contract[-1]}.onnx", contract=contract)["path"])


def whole_file(path) -> OnnxController:
    """A stateful file as the numpy stack of a contract-2 file flies: without the velocity over ground."""
    return OnnxController.load(path, velocity=False)


def numpy_stack(path, memory: bool = True):
    """``TrapEscape.wrap(HeldController.wrap(file/2))``, with the escape's memory of a lost side echo or without
    it (as a contract-3 or -4 file's escape is)."""
    return TrapEscape.wrap(HeldController.wrap(OnnxController.load(path)), memory=memory)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return pair(tmp_path_factory.mktemp("stateful"))


@pytest.fixture(scope="module")
def v3_files(tmp_path_factory):
    """The pair with a contract-3 file: its escape has no memory of a lost side echo."""
    return pair(tmp_path_factory.mktemp("stateful3"), contract=CONTRACT_V3)


@pytest.fixture(scope="module")
def finned_files(tmp_path_factory):
    """The pair for a vehicle that brakes at 0.2 m/s^2 and cannot turn below 0.5 m/s (its escape's own rules)."""
    return pair(tmp_path_factory.mktemp("finned"), VehicleParams(brake_mps2=0.2, min_steerage_mps=0.5))


def assert_same_flights(a: dict, b: dict) -> None:
    """Two runs' metrics: the same outcome of every flight, at the same time."""
    for key in ("reached", "collided", "timeout"):
        assert a[key].tolist() == b[key].tolist(), key
    assert np.allclose(a["time_s"], b["time_s"], equal_nan=True)


def readings(rng, n: int, steps: int, dropout: float, nan: float, slow_share: float):
    """A random walk of sonar echoes that drift, vanish (no return, +inf), turn invalid (NaN) or too close (-inf),
    with target angles all round, speeds slow for stretches (so the escape starts) and NaN speeds."""
    sonar = rng.uniform(0.0, 50.0, (n, 5))
    for t in range(steps):
        sonar = np.clip(sonar + rng.normal(0.0, 2.0, (n, 5)), 0.0, 60.0)
        raw = sonar.copy()
        raw[rng.random((n, 5)) < dropout] = 50.0
        raw[rng.random((n, 5)) < dropout / 3] = np.inf
        raw[rng.random((n, 5)) < nan] = np.nan
        raw[rng.random((n, 5)) < nan / 2] = -np.inf
        slow = (t % 200) < 200 * slow_share
        speed = rng.uniform(0.0, 0.5 if slow else 4.0, (n, 1))
        speed[rng.random((n, 1)) < nan] = np.nan
        yield tuple(a.astype(np.float32) for a in (raw, rng.uniform(-400.0, 400.0, (n, 2)), speed,
                                                    rng.uniform(-1.0, 20.0, (n, 1))))


@pytest.mark.parametrize("batch, vehicle", [(1, "files"), (64, "files"), (64, "finned_files"), (64, "vertical"),
                                            (64, "v3_files")])
@settings(max_examples=1, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), dropout=st.floats(0.0, 0.4), nan=st.floats(0.0, 0.05),
       slow_share=st.floats(0.2, 0.8), reset_every=st.integers(500, 5000))
def test_the_file_gives_the_numpy_stacks_commands_on_any_sequence(request, batch, vehicle, seed, dropout, nan,
                                                                  slow_share, reset_every):
    """10,000 periods of readings with dropouts, NaN, +-inf, echoes appearing and vanishing and resets in the
    middle: the stateful file through onnxruntime commands what ``TrapEscape.wrap(HeldController.wrap(file/2))``
    commands, to 1e-4 in every component, and the escape did follow walls along the way (for the fin-steered
    vehicle too, whose escape does not turn at rest and picks its side by its braking); the escape's memory of a
    lost side echo was held too (a contract-3 file's, without the memory, against the stack without it)."""
    files = request.getfixturevalue("files" if vehicle == "vertical" else vehicle)
    memory = vehicle != "v3_files"
    stack = numpy_stack(files[0], memory)
    whole = whole_file(files[1])
    # "vertical": every second vehicle held in its vertical plane, as the simulator tells it (no escape, a creep)
    ctx = SimpleNamespace(scenarios=[SimpleNamespace(plane="vertical" if k % 2 else "free") for k in range(batch)]) \
        if vehicle == "vertical" else None
    stack.reset(ctx)
    whole.reset(ctx)
    rng, worst, followed, remembered = np.random.default_rng(seed), 0.0, 0, 0
    for t, (sonar, target, speed, altitude) in enumerate(readings(rng, batch, 10_000, dropout, nan, slow_share)):
        if t and t % reset_every == 0:
            stack.reset(ctx)
            whole.reset(ctx)
        args = (sonar, target, speed, altitude) if batch > 1 else (sonar[0], target[0], speed[0], altitude[0])
        worst = max(worst, float(np.abs(np.asarray(stack(*args)) - whole.step(*args)).max()))
        followed += int((stack.controller.mode == 1).sum())
        if memory:  # the file's memory is the numpy escape's, period by period
            kept = stack.controller.memory
            worst = max(worst, float(np.abs(whole.state[:, -2:] - kept).max()))
            remembered += int((kept > 0.0).sum())
    assert worst <= 1e-4
    assert followed > 100 * batch  # the escape's rules were exercised, not only the cruise
    if memory:
        assert remembered > 100 * batch  # and the memory of lost side echoes
    else:
        assert whole.state.shape[1] == 24 and stack.controller.length is None


def test_the_file_states_its_state_and_its_stages(files):
    proto = onnx.load(files[1])
    assert [i.name for i in proto.graph.input] == ["sonar", "target_angle", "speed", "altitude", "state", "velocity"]
    assert [o.name for o in proto.graph.output] == ["command", "state_out"]
    dims = [[d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim] for i in proto.graph.input]
    assert dims[4] == ["N", len(STATE)] == ["N", 26]
    m = OnnxController.load(files[1]).metadata
    assert m.contract == CONTRACT_V5 and m.state_layout.split(",") == list(STATE)
    assert m.state_layout.split(",")[-2:] == ["memory_S1", "memory_S2"]
    assert m.initial_state().tolist() == list(STATE_INITIAL)
    assert (m.hold_periods, m.hold_confirm) == (2, 1)
    assert [m.hold_settings()[k] for k in ("stopped_periods", "stopped_mps", "stopped_confirm")] == [10, 0.25, 3]
    assert m.escape_settings() == TrapEscape.wrap(OnnxController.load(files[0])).settings


def test_a_contract_3_file_states_its_state_without_the_memory(v3_files):
    proto = onnx.load(v3_files[1])
    assert [i.name for i in proto.graph.input] == ["sonar", "target_angle", "speed", "altitude", "state"]
    dims = [[d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim] for i in proto.graph.input]
    assert dims[4] == ["N", len(STATE_V3)] == ["N", 24]
    m = OnnxController.load(v3_files[1]).metadata
    assert m.contract == CONTRACT_V3 and m.state_layout.split(",") == list(STATE_V3) == list(STATE[:24])
    assert len(m.initial_state()) == 24 and "memory_m" not in m.escape_settings()  # a setting it does not have


@pytest.fixture(scope="module")
def expert_files(tmp_path_factory):
    """The expert rules as a contract-5 file and as a contract-3 file."""
    folder = tmp_path_factory.mktemp("expert")
    model = AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")))
    return tuple(export_controller(model, folder / f"c{c[-1]}.onnx", contract=c)["path"]
                 for c in (CONTRACT_V5, CONTRACT_V3))


def test_a_contract_5_file_does_not_turn_back_into_a_side_echo_it_has_lost(expert_files):
    """At 1 m/s the file reads S1 at 4 m once (within S_c = 8.73 m), then open water on every beam. Its hold keeps the
    echo two periods (3 m, 2 m: the travel closes it), so the memory is 2 cos 30 + 3 = 4.73 m of travel in the last
    held period and 3.73 m when the beams first read open water; it closes 1 m a period, so for four periods the
    vehicle does not turn left towards the goal 70 deg off its nose, and the fifth it turns as in open water. The
    contract-3 file, whose escape has no memory, turns back as soon as the hold lets the echo go; with the echo on
    S2 and the goal on the right, the file keeps off the right alike."""
    new, old = (OnnxController.load(p) for p in expert_files)
    one = np.ones(1, np.float32)
    for sign, beam in ((1.0, 0), (-1.0, 1)):
        new.reset(), old.reset()
        echo = np.full(5, D, np.float32)
        echo[beam] = 4.0
        goal, lost = np.array([70.0 * sign, 0.0], np.float32), np.full(5, D, np.float32)
        for c in (new, old):
            c.step(echo, goal, one, 30.0 * one)
        turns = {k: [float(c.step(lost, goal, one, 30.0 * one)[0]) for _ in range(7)] for k, c in
                 (("new", new), ("old", old))}
        assert np.sign(turns["new"][:2]).tolist() == [-sign] * 2  # the held echo: turning away from it
        pursuit = turns["old"][-1]  # the rules' open-water turn towards the goal (9.7 deg)
        assert sign * pursuit > 9.0 and turns["old"][2:] == pytest.approx([pursuit] * 5, abs=1e-4)
        assert turns["new"][2:] == pytest.approx([0.0] * 4 + [pursuit], abs=1e-4)
        assert new.state[0, -2:].tolist() == [0.0, 0.0]


def test_a_file_written_before_the_hold_at_rest_holds_as_long_at_rest_as_under_way(files):
    """Its metadata has no hold_stopped_* keys, and its graph holds hold_periods at any speed: the numpy stack
    the runtime and the parity check build from that metadata must hold the same."""
    props = {p.key: p.value for p in onnx.load(files[1]).metadata_props}
    old = {k: v for k, v in props.items() if not k.startswith("hold_stopped")}
    m = ControllerMetadata.from_props(old, "an older file")
    hold = SonarHold(**m.hold_settings())
    assert (hold.hold_periods, hold.stopped_periods) == (2, 2)
    assert [float(hold(np.array([D, D, r, D, D]), 0.0)[2]) for r in (8.0,) * 3 + (D,) * 3] == [8.0] * 5 + [D]


def test_the_parity_check_passes_a_file_written_before_the_hold_at_rest(monkeypatch):
    """Such a file, made as the export made it then (a hold that never rests, its streak counted up to confirm)
    with the hold_stopped_* keys taken out: the parity check rebuilds its stages from that metadata, and its graph
    and state agree with the file's."""
    import fnn_torch.runtime.hold as hold_module
    from fnn_torch.export.onnx import parity_check, to_onnx_bytes

    model = moved()
    monkeypatch.setattr(hold_module, "STOPPED_PERIODS", 2)
    proto = to_onnx_bytes(model, contract=CONTRACT_V3)
    monkeypatch.undo()
    keep = [p for p in proto.metadata_props if not p.key.startswith("hold_stopped")]
    del proto.metadata_props[:]
    proto.metadata_props.extend(keep)
    assert parity_check(model, proto.SerializeToString(), steps=60)["ort_vs_exported"] <= 1e-4


def test_reset_starts_a_new_mission_and_a_batch_keeps_each_vehicles_state(files):
    whole = OnnxController.load(files[1])
    echo, lost = np.array([20.0, 50, 50, 50, 50], np.float32), np.full(5, 50.0, np.float32)
    target, speed, altitude = np.zeros(2, np.float32), np.array([2.0], np.float32), np.array([30.0], np.float32)
    whole.step(echo, target, speed, altitude)
    assert whole.state[0, 0] == 20.0  # S1's echo is held
    held = whole.step(lost, target, speed, altitude)  # lost: held at 20 - 2 m, an obstacle on the left still
    whole.reset()
    fresh = whole.step(lost, target, speed, altitude)  # a new mission: open water
    assert whole.state[0, :5].tolist() == [-1.0] * 5
    assert held[0] < fresh[0] - 1.0  # turning away from the held echo on the left (right is negative H)
    # a batch: each vehicle its own state; vehicle 1 saw no echo, so its lost reading is open water
    two = np.stack([echo, lost])
    whole.step(two, np.zeros((2, 2), np.float32), np.full((2, 1), 2.0, np.float32), np.full((2, 1), 30.0, np.float32))
    out = whole.step(np.stack([lost, lost]), np.zeros((2, 2), np.float32), np.full((2, 1), 2.0, np.float32),
                     np.full((2, 1), 30.0, np.float32))
    assert out[0] == pytest.approx(held, abs=1e-5) and out[1] == pytest.approx(fresh, abs=1e-5)
    copy = pickle.loads(pickle.dumps(whole))  # the file's bytes travel, with a new mission's state
    assert copy.stateful and copy.state is None


def test_a_file_flown_with_its_escape_off_never_follows_a_wall_and_flown_refuses_another_hold(files):
    whole = whole_file(files[1])
    assert flown(whole, velocity=False) is whole
    with pytest.raises(ValueError, match="holds a sonar hold of 2 periods, not 3"):
        flown(whole, hold_periods=3)
    off = flown(whole, escape=False, velocity=False)
    hemmed = np.array([10.0, 10.0, 8.0, 50.0, 50.0], np.float32)  # closing ahead and on both sides, slow
    for _ in range(10):
        cmd = off.step(hemmed, np.zeros(2, np.float32), np.array([0.1], np.float32), np.array([30.0], np.float32))
    assert off.state[0, STATE.index("escape_mode")] == 0.0 and off.state[0, STATE.index("escape_on")] == 0.0
    for _ in range(10):
        on = whole.step(hemmed, np.zeros(2, np.float32), np.array([0.1], np.float32), np.array([30.0], np.float32))
    assert whole.state[0, STATE.index("escape_mode")] == 1.0  # hemmed in: it follows a wall
    assert abs(on[0]) == pytest.approx(10.0) and abs(cmd[0]) < 10.0


def test_a_file_whose_state_layout_is_not_the_contracts_is_refused(files, tmp_path):
    proto = onnx.load(files[1])
    for p in proto.metadata_props:
        if p.key == "state_layout":
            p.value = p.value.replace("escape_mode", "mode")
    bad = tmp_path / "bad.onnx"
    onnx.save(proto, bad)
    with pytest.raises(ContractError, match="state_layout"):
        OnnxController.load(bad)


@pytest.mark.parametrize("name, scenarios", [("suite", suite), ("edge", edge_set), ("traps", trap_set)])
@pytest.mark.parametrize("pair_of", ["files", "v3_files"])
def test_the_raw_file_flies_the_same_flights_as_the_numpy_stack(request, pair_of, name, scenarios):
    """The simulator flies the stateful file alone (it resets the file's state per batch, and tells it which
    flights are held in their vertical plane) and the contract-2 file behind the numpy stages (both without the
    velocity over ground; a contract-3 file's stages without the escape's memory): same outcomes, same times, the
    same closest approach."""
    files, flights = request.getfixturevalue(pair_of), scenarios()
    stack = numpy_stack(files[0], memory=pair_of == "files")
    a = run_episodes(flights, stack, path_ratio=False).metrics
    b = run_episodes(flights, whole_file(files[1]), path_ratio=False).metrics
    assert_same_flights(a, b)
    assert np.allclose(a["min_clearance_m"], b["min_clearance_m"], atol=0.05)


def test_a_vehicle_held_in_its_plane_creeps_in_the_file_as_in_the_numpy_stack(files):
    """Over the top of a sphere at its pitch limit (S5 3.2 m away, nothing on the nose), held in its vertical plane:
    the file and the numpy stack stop it, count it stuck, and let it creep at 0.25 m/s, period by period alike."""
    ctx = SimpleNamespace(scenarios=[SimpleNamespace(plane="vertical")])
    stack = numpy_stack(files[0])
    whole = whole_file(files[1])
    stack.reset(ctx)
    whole.reset(ctx)
    sonar, target = np.array([50.0, 50.0, 50.0, 50.0, 3.2], np.float32), np.array([0.0, -34.0], np.float32)
    speed, speeds = 0.0, []
    for _ in range(12):
        args = (sonar, target, np.array([speed], np.float32), np.array([3.2], np.float32))
        a, b = np.asarray(stack(*args)), whole.step(*args)
        assert np.abs(a - b).max() <= 1e-4
        speed = float(b[2])  # the vehicle flies what it was told (within the period)
        speeds.append(round(speed, 4))
    assert speeds[0] == 0.0 and speeds[-1] == 0.25 and whole.state[0, STATE.index("can_turn")] == 0.0


def test_the_control_surfaces_of_a_stateful_file_start_each_panel_from_a_new_mission(files, tmp_path):
    """A contract-3 file flown before (an echo held on every beam) draws the same surfaces as a new one: the
    figure resets the file before each panel, so no held echo or escape count leaks into it."""
    pytest.importorskip("matplotlib")
    from fnn_torch.viz.paper import plot_control_surfaces

    calls = []

    class Recorder:
        resets_alone, reads_altitude = True, True

        def __init__(self, ctrl):
            self.ctrl = ctrl

        def reset(self, ctx=None):
            self.ctrl.reset(ctx)

        def __call__(self, *args):
            out = self.ctrl.step(*args)
            calls.append(out)
            return out

    used = OnnxController.load(files[1])
    for _ in range(3):  # every beam echoes at 12 m: held, should the next readings lose it
        used.step(np.full((3660, 5), 12.0, np.float32), np.zeros((3660, 2), np.float32),
                  np.full((3660, 1), 4.0, np.float32), np.full((3660, 1), 50.0, np.float32))
    plot_control_surfaces(Recorder(used), tmp_path / "used.png")
    plot_control_surfaces(Recorder(OnnxController.load(files[1])), tmp_path / "new.png")
    assert len(calls) == 6 and all(np.array_equal(a, b) for a, b in zip(calls[:3], calls[3:], strict=True))


def test_a_file_flown_without_its_escape_never_creeps_either(files):
    """``escape=False`` is the hold alone, as ``flown(file/2, escape=False)``: a vehicle held in its plane and stopped
    over an echo off its nose does not creep."""
    ctx = SimpleNamespace(scenarios=[SimpleNamespace(plane="vertical")])
    alone = flown(OnnxController.load(files[1]), escape=False)
    numpy_alone = flown(OnnxController.load(files[0]), escape=False)
    alone.reset(ctx)
    numpy_alone.reset(ctx)
    sonar, target = np.array([50.0, 50.0, 50.0, 50.0, 3.2], np.float32), np.array([0.0, -34.0], np.float32)
    for _ in range(10):
        args = (sonar, target, np.array([0.0], np.float32), np.array([3.2], np.float32))
        a, b = alone.step(*args), np.asarray(numpy_alone(*args))
        assert np.abs(a - b).max() <= 1e-4 and a[2] == 0.0


def test_first_order_networks_export_to_contract_2_by_default(tmp_path):
    from fnn_torch.models.auv import AUVNetConfig

    m = AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), VehicleParams(),
                      net=AUVNetConfig(order=1, monotone_speed=False))
    assert OnnxController.load(export_controller(m, tmp_path / "c.onnx")["path"]).metadata.contract == CONTRACT_V2
