"""ONNX export and the runtime controller: parity, the contract, fail-safe inputs, no torch on the vehicle."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from fnn_torch.contract import CONTRACT_V1, CONTRACT_V2
from fnn_torch.export.onnx import export_controller, parity_check, to_onnx_bytes
from fnn_torch.models.auv import AUVController, AUVNetConfig
from fnn_torch.rules import parse_rule_bases
from fnn_torch.runtime import ContractError, OnnxController
from fnn_torch.sim.vehicle import VehicleParams

ROOT = Path(__file__).parents[1]
RULES = yaml.safe_load((ROOT / "configs/rule_base/expert.yaml").read_text())


def expert(**vehicle) -> AUVController:
    return AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), VehicleParams(**vehicle))


def perturbed() -> AUVController:
    """An expert controller with every parameter moved, so parity is not checked on a special point only (and
    without the stop envelope, as a file of an earlier release)."""
    m = expert(stop_envelope=False)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g) * p.abs().mean())
    return m


@pytest.fixture(scope="module")
def onnx_file(tmp_path_factory) -> Path:
    """A contract-1 file (no altimeter): what earlier releases wrote, which every loader keeps flying."""
    path = tmp_path_factory.mktemp("onnx") / "controller.onnx"
    export_controller(perturbed(), path, run="test-run", contract=CONTRACT_V1)
    return path


@pytest.fixture(scope="module")
def ctrl(onnx_file) -> OnnxController:
    return OnnxController.load(onnx_file)


@pytest.mark.parametrize("batch", [1, 7, 1024])
def test_parity_with_torch_at_batch_1_and_above(ctrl, batch):
    model = perturbed()
    rng = np.random.default_rng(batch)
    sonar = rng.uniform(0, 60, (batch, 5)).astype(np.float32)
    target = rng.uniform(-300, 300, (batch, 2)).astype(np.float32)
    speed = rng.uniform(0, 4, (batch, 1)).astype(np.float32)
    with torch.no_grad():
        want = model(torch.from_numpy(sonar), torch.from_numpy(target), torch.from_numpy(speed)).numpy()
    assert np.abs(ctrl.step(sonar, target, speed) - want).max() <= 1e-4  # see parity_check for the two tolerances
    worst = parity_check(model, to_onnx_bytes(model, contract=CONTRACT_V1).SerializeToString())
    assert worst["ort_vs_exported"] <= 1e-5


def test_contract_names_shapes_and_metadata(onnx_file, ctrl):
    proto = onnx.load(onnx_file)
    assert [i.name for i in proto.graph.input] == ["sonar", "target_angle", "speed"]
    assert [o.name for o in proto.graph.output] == ["command"]
    dims = [[d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim] for i in proto.graph.input]
    assert dims == [["N", 5], ["N", 2], ["N", 1]]
    assert all(i.type.tensor_type.elem_type == onnx.TensorProto.FLOAT for i in proto.graph.input)
    assert proto.opset_import[0].version >= 17
    onnx.checker.check_model(proto)
    m = ctrl.metadata
    assert m.contract == CONTRACT_V1 and m.run == "test-run" and m.min_altitude_m is None
    assert (m.sonar_range_m, m.sonar_side_angle_deg, m.vehicle_length_m, m.control_period_s) == (50.0, 30.0, 3.0, 1.0)
    assert (m.max_heading_change_deg, m.max_pitch_change_deg, m.max_pitch_deg) == (10.0, 10.0, 30.0)
    assert (m.max_speed_mps, m.max_accel_mps2) == (4.0, 0.5)
    assert not any(n.op_type == "Gather" for n in proto.graph.node)  # built for speed: no large Gather


def test_all_three_inputs_stay_in_the_graph_even_if_unused(tmp_path):
    """The exporter drops unused inputs silently; export must refuse a graph without all of them."""

    class IgnoresTarget(AUVController):
        def forward(self, sonar, target_angle, speed, altitude=None):
            return super().forward(sonar, torch.zeros(sonar.shape[0], 2), speed, altitude)

    m = IgnoresTarget(parse_rule_bases(RULES, ("heading", "pitch", "speed")),
                      net=AUVNetConfig(order=1, monotone_speed=False))
    with pytest.raises(RuntimeError, match="inputs"):
        export_controller(m, tmp_path / "c.onnx", contract=CONTRACT_V2)
    assert not (tmp_path / "c.onnx").exists()


def test_fail_safe_nan_and_inf(ctrl):
    clear = ctrl.step(np.full(5, 50.0), np.zeros(2), np.array([4.0]))
    assert clear[2] > 3.5  # open water: full speed
    for bad in (np.nan, -np.inf):
        c = ctrl.step(np.array([50.0, 50.0, bad, 50.0, 50.0]), np.zeros(2), np.array([4.0]))
        zero = ctrl.step(np.array([50.0, 50.0, 0.0, 50.0, 50.0]), np.zeros(2), np.array([4.0]))
        assert c == pytest.approx(zero, abs=1e-6)  # an invalid / too-close reading is an obstacle at 0 m
        assert c[2] < 1.5 and abs(c[0]) > 5.0  # slows and turns away: never treated as open water
    no_return = ctrl.step(np.array([50.0, 50.0, np.inf, 50.0, 50.0]), np.zeros(2), np.array([4.0]))
    assert no_return == pytest.approx(clear, abs=1e-6)  # +inf is no echo (reads D)
    far = ctrl.step(np.array([50.0, 50.0, 1e9, 50.0, 50.0]), np.zeros(2), np.array([4.0]))
    assert far == pytest.approx(clear, abs=1e-6)  # larger than D counts as D
    wrapped = ctrl.step(np.full(5, 50.0), np.array([350.0, -370.0]), np.array([4.0]))
    assert wrapped == pytest.approx(ctrl.step(np.full(5, 50.0), np.array([-10.0, -10.0]), np.array([4.0])), abs=1e-4)
    extreme = ctrl.step(np.full((4, 5), 1e30), np.array([[1e30, -1e30]] * 4), np.array([[1e9], [-1e9], [np.nan], [0]]))
    assert np.isfinite(extreme).all()
    assert np.all(np.abs(extreme[:, :2]) <= 10.0) and np.all((extreme[:, 2] >= 0) & (extreme[:, 2] <= 4.0))


def test_single_and_batch_agree(ctrl):
    rng = np.random.default_rng(3)
    s, t, v = rng.uniform(0, 50, (5, 5)), rng.uniform(-90, 90, (5, 2)), rng.uniform(0, 4, (5, 1))
    batch = ctrl.step(s, t, v)
    for i in range(5):
        assert ctrl.step(s[i], t[i], v[i]) == pytest.approx(batch[i], abs=1e-6)
    assert ctrl.step(s[0], t[0], float(v[0, 0])) == pytest.approx(batch[0], abs=1e-6)  # a scalar speed
    # float32 rows take the unchecked path; a row whose last input is not float32 is copied in again, whole
    f32 = [a.astype(np.float32) for a in (s, t, v)]
    first = ctrl.step(f32[0][0], f32[1][0], f32[2][0])
    assert first == pytest.approx(batch[0], abs=1e-6)
    assert ctrl.step(f32[0][1], f32[1][1], v[1]) == pytest.approx(batch[1], abs=1e-6)
    assert ctrl.step(f32[0][2], f32[1][2], f32[2][2]) == pytest.approx(batch[2], abs=1e-6)
    assert first == pytest.approx(batch[0], abs=1e-6)  # a returned command is the caller's, not the buffer


def test_a_session_without_its_compiled_core_runs_through_the_public_method(ctrl):
    """The single-vehicle path calls onnxruntime's compiled session where it is exposed (``_sess``) and
    the public ``run_with_iobinding`` where it is not: both command the same."""

    class Public:  # the session's public interface only
        def __init__(self, session):
            self._session, self.calls = session, 0

        def io_binding(self):
            return self._session.io_binding()

        def run_with_iobinding(self, binding, options=None):
            self.calls += 1
            return self._session.run_with_iobinding(binding, options)

    public = Public(ctrl.session)
    plain = OnnxController(public, ctrl.metadata, ctrl.path)
    one = (np.full(5, 20.0, np.float32), np.array([30.0, -5.0], np.float32), np.array([2.0], np.float32))
    assert np.array_equal(plain.step(*one), ctrl.step(*one)) and public.calls == 1
    direct = OnnxController.load(ctrl.path)  # a real session: the compiled core, never the public method
    direct.session.run_with_iobinding = lambda *_: pytest.fail("the public method was called")
    assert np.array_equal(direct.step(*one), ctrl.step(*one))


@pytest.mark.parametrize(("args", "match"), [
    ((np.zeros(4), np.zeros(2), np.zeros(1)), r"sonar must have shape \(5,\)"),
    ((np.zeros((3, 5)), np.zeros((3, 1)), np.zeros((3, 1))), r"target_angle must have shape \(3, 2\)"),
    ((np.zeros((3, 5)), np.zeros((3, 2)), np.zeros(3)), r"speed must have shape \(3, 1\)"),
    ((np.array(["a"] * 5), np.zeros(2), np.zeros(1)), "real numbers"),
])
def test_bad_shapes_and_dtypes_name_the_expected_shape(ctrl, args, match):
    with pytest.raises(ValueError, match=match):
        ctrl.step(*args)


def test_bad_files(tmp_path, onnx_file):
    with pytest.raises(FileNotFoundError, match="not found"):
        OnnxController.load(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not an onnx file")
    with pytest.raises(ContractError, match="not a readable ONNX"):
        OnnxController.load(tmp_path / "junk.onnx")
    (tmp_path / "half.onnx").write_bytes(onnx_file.read_bytes()[:1000])
    with pytest.raises(ContractError):
        OnnxController.load(tmp_path / "half.onnx")
    proto = onnx.load(onnx_file)
    proto.metadata_props[0].value = "someone.else/2"
    onnx.save(proto, tmp_path / "other.onnx")
    with pytest.raises(ContractError, match="contract"):
        OnnxController.load(tmp_path / "other.onnx")


def test_a_pickled_controller_loads_its_file_again_and_commands_the_same(ctrl, v2_file):
    import pickle

    from fnn_torch.contract import CONTRACT_V1

    rng = np.random.default_rng(0)
    for c in (ctrl, OnnxController.load(v2_file)):
        copy = pickle.loads(pickle.dumps(c))
        assert copy.metadata == c.metadata and copy.path == c.path
        args = [rng.uniform(0, 50, (9, 5)), rng.uniform(-180, 180, (9, 2)), rng.uniform(0, 4, (9, 1))]
        if c.metadata.contract != CONTRACT_V1:
            args.append(rng.uniform(0, 100, (9, 1)))
        assert np.array_equal(copy(*args), c(*args))
    with pytest.raises(TypeError, match=r"OnnxController\.load"):
        pickle.dumps(OnnxController(ctrl.session, ctrl.metadata))


def test_export_never_overwrites(tmp_path):
    path = tmp_path / "controller.onnx"
    path.write_bytes(b"user's file")
    with pytest.raises(FileExistsError):
        export_controller(expert(), path, contract=CONTRACT_V2)
    assert path.read_bytes() == b"user's file"


def test_runtime_and_sim_never_import_torch_hydra_or_matplotlib(onnx_file):
    code = ("import sys, numpy as np\n"
            "import fnn_torch.runtime, fnn_torch.sim.episode, fnn_torch.sim.controllers, fnn_torch.evaluate\n"
            f"c = fnn_torch.runtime.OnnxController.load({str(onnx_file)!r})\n"
            "c.step(np.full(5, 50.0), np.zeros(2), np.ones(1))\n"
            "bad = [m for m in ('torch', 'hydra', 'matplotlib') if m in sys.modules]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_non_finite_speed_counts_as_top_speed_in_the_graph_as_in_torch(ctrl):
    model = perturbed()
    sonar = np.array([[50.0, 50.0, 20.0, 50.0, 50.0]] * 3, dtype=np.float32)
    speed = np.array([[np.nan], [np.inf], [-np.inf]], dtype=np.float32)
    with torch.no_grad():
        want = model(torch.from_numpy(sonar), torch.zeros(3, 2), torch.from_numpy(speed)).numpy()
    got = ctrl.step(sonar, np.zeros((3, 2)), speed)
    assert np.abs(got - want).max() <= 1e-4
    top = ctrl.step(sonar[:1], np.zeros((1, 2)), np.array([[4.0]]))
    assert got == pytest.approx(np.repeat(top, 3, axis=0), abs=1e-5)  # the most cautious S_c


def test_a_sonar_range_inside_the_limit_distance_is_refused_before_any_work():
    from fnn_torch.sim.sonar import SonarConfig

    with pytest.raises(ValueError, match="limit distance at top speed"):
        AUVController(parse_rule_bases(RULES, ("heading", "pitch", "speed")), sonar=SonarConfig(range_m=20.0))


def test_scalar_sonar_is_a_clear_error(ctrl):
    with pytest.raises(ValueError, match=r"sonar must have shape \(5,\) for one vehicle or \(N, 5\)"):
        ctrl.step(5.0, np.zeros(2), np.ones(1))


# ---- contract 2: the altimeter and the altitude floor -------------------------------------------------------


@pytest.fixture(scope="module")
def v2_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("onnx2") / "controller.onnx"
    export_controller(expert(stop_envelope=False), path, run="test-run", contract=CONTRACT_V2)  # no envelope
    return path


def test_contract_2_adds_the_altitude_input_and_states_the_floor(v2_file):
    proto = onnx.load(v2_file)
    assert [i.name for i in proto.graph.input] == ["sonar", "target_angle", "speed", "altitude"]
    dims = [[d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim] for i in proto.graph.input]
    assert dims[3] == ["N", 1]
    ctrl = OnnxController.load(v2_file)
    assert ctrl.metadata.contract == CONTRACT_V2 and ctrl.reads_altitude
    assert ctrl.metadata.min_altitude_m == VehicleParams().min_altitude_m == 3.0


def test_the_graph_keeps_its_node_budget(v2_file, onnx_file, stop_file):
    """Each onnxruntime node costs about a microsecond per call on one vehicle: without the stop envelope the
    contract-2 graph has 24 compute nodes (12 for the inputs: the wrap's turns, one cleaning of all ten
    columns, one Gemm and the clipped quotients, ``CompactController.features``; 8 for the three networks
    side by side; 4 for the altitude floor and the limits), contract 1 two fewer (the floor's GreaterOrEqual
    and Where). The envelope (the default) adds 5: 2 for the nearest echo in the path (a Max and a
    ReduceMin), 2 for the root of the stopping speed, 1 Gemm for the ceiling. No Softmax, no Gather, no Einsum."""
    protos = [onnx.load(f) for f in (v2_file, onnx_file, stop_file)]
    assert [sum(n.op_type != "Constant" for n in p.graph.node) for p in protos] == [24, 22, 29]
    ops = [n.op_type for n in protos[2].graph.node]
    assert ops.count("Gemm") == 2 and not {"Softmax", "Gather", "Einsum"} & set(ops)


def test_each_contract_asks_for_exactly_its_inputs(v2_file, ctrl):
    v2 = OnnxController.load(v2_file)
    sonar, target, speed = np.full(5, 50.0), np.zeros(2), np.array([2.0])
    with pytest.raises(ValueError, match="pass the altimeter's range as altitude"):
        v2.step(sonar, target, speed)
    with pytest.raises(ValueError, match="no altitude input"):
        ctrl.step(sonar, target, speed, np.array([10.0]))
    with pytest.raises(ValueError, match=r"altitude must have shape \(1,\)"):
        v2.step(sonar, target, speed, np.array([10.0, 1.0]))
    # the same vehicle, high above the bottom: contract 2 flies what contract 1 flies
    one = OnnxController.load(export_controller(expert(), v2_file.parent / "v1.onnx", contract=CONTRACT_V1)["path"])
    assert v2.step(sonar, target, speed, np.array([30.0])) == pytest.approx(one.step(sonar, target, speed), abs=1e-6)


def test_a_low_vehicle_never_pitches_down_and_a_nan_altitude_counts_as_low(v2_file):
    v2 = OnnxController.load(v2_file)
    sonar, speed = np.full((4, 5), 50.0), np.full((4, 1), 2.0)
    target = np.array([[0.0, -60.0]] * 4)  # the goal well below the nose: the rules pitch down hard
    altitude = np.array([[30.0], [2.0], [np.nan], [-np.inf]])
    p = v2.step(sonar, target, speed, altitude)[:, 1]
    assert p[0] == pytest.approx(-10.0, abs=0.5)  # high: TDD
    assert p[1:] == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)  # low or unknown: level at most


def test_the_simulator_flies_both_contracts_alike_far_from_the_bottom(v2_file, onnx_file):
    """The simulator passes the altimeter to a contract-2 file only; in the paper's horizontal scenario (the
    bottom out of reach) the expert of either contract flies the same flight to the goal."""
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import paper

    one = OnnxController.load(export_controller(expert(), v2_file.parent / "v1-sim.onnx", contract=CONTRACT_V1)["path"])
    b1, b2 = (run_episodes([paper("horizontal")], c, path_ratio=False) for c in (one, OnnxController.load(v2_file)))
    assert b1.metrics["reached"][0] and b2.metrics["reached"][0]
    assert np.array_equal(b1.pos, b2.pos)
    assert OnnxController.load(onnx_file).reads_altitude is False


@settings(max_examples=8, deadline=None)
@given(peak=st.floats(150.0, 215.0), plane=st.sampled_from(["vertical", "free"]), start_alt=st.floats(1.2, 2.9),
       hold=st.sampled_from([0, 2]))
def test_the_altitude_law_over_seabed_scenarios(v2_file, peak, plane, start_alt, hold):
    """Started below the floor over the seabed (150 m) with the goal just above it, at every period the
    altimeter reads below the floor the command's P is >= 0 (the start makes the law bite)."""
    import dataclasses

    from fnn_torch.runtime import HeldController
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import seabed_ridge

    s = dataclasses.replace(seabed_ridge(plane, peak), start=(0.0, 250.0, 150.0 + start_alt),
                            goal=(500.0, 250.0, 150.5), max_time_s=150.0)
    ctrl = HeldController.wrap(OnnxController.load(v2_file), hold)
    b = run_episodes([s], ctrl, path_ratio=False)
    alive = np.arange(len(b.altitude)) < b.n_steps[0]
    low = alive & (b.altitude[:, 0] < ctrl.metadata.min_altitude_m)
    assert low[0]
    assert (b.command[low, 0, 1] >= 0.0).all()


@pytest.fixture(scope="module")
def stop_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("onnx_stop") / "controller.onnx"
    export_controller(expert(stop_envelope=True, stop_margin_m=4.0), path, run="test-run", contract=CONTRACT_V2)
    return path


@settings(max_examples=40)
@given(st.tuples(st.integers(1, 64), st.integers(0, 2**32 - 1)))
def test_the_stop_envelope_is_in_the_exported_graph(stop_file, case):
    """A file trained with the stop envelope states its margin and its beams, and onnxruntime's V never
    exceeds ``contract.stop_speed`` of the nearest echo in the path (``contract.nearest_echo``) on random
    inputs (NaN, +-inf, ranges past D and side echoes at the path's edge and one float32 step beyond it
    among them): V is the rules' own speed capped there, and H and P are the rules' own."""
    from fnn_torch import contract

    n, seed = case
    ctrl = OnnxController.load(stop_file)
    m = ctrl.metadata
    assert (m.stop_margin_m, m.stop_beams, m.stop_width_m, m.stop_height_m) == (4.0, "path", 2.0, 4.5)
    rng = np.random.default_rng(seed)
    sonar = rng.uniform(-5.0, 70.0, (n, 5)).astype(np.float32)
    sonar[rng.random((n, 5)) < 0.1] = rng.choice([np.nan, np.inf, -np.inf])
    reach = np.float32(contract.stop_beams("path", 30.0, 2.0, 4.5)[1])[[0, 3]]  # echoes at the path's edges
    sonar[rng.random((n, 5)) < 0.1] = rng.choice(np.concatenate([reach, np.nextafter(reach, np.float32(np.inf))]))
    target = rng.uniform(-200, 200, (n, 2)).astype(np.float32)
    speed = rng.uniform(0, 4, (n, 1)).astype(np.float32)
    altitude = np.full((n, 1), 40.0, np.float32)
    out = ctrl.step(sonar, target, speed, altitude)
    nearest = contract.nearest_echo(sonar.astype(float), m.sonar_range_m, "path", m.sonar_side_angle_deg,
                                    m.stop_width_m, m.stop_height_m)
    stop = contract.stop_speed(nearest, m.max_accel_mps2, m.control_period_s, m.stop_margin_m)[:, 0]
    assert (out[:, 2] <= stop + 1e-5).all()
    with torch.no_grad():
        free = expert()(*(torch.from_numpy(a) for a in (sonar, target, speed, altitude))).numpy()
    assert np.abs(out[:, :2] - free[:, :2]).max() <= 1e-4
    assert np.abs(out[:, 2] - np.minimum(free[:, 2], stop)).max() <= 1e-4


def test_the_paths_height_keeps_a_vehicle_at_its_pitch_limit_off_an_overhangs_edge(tmp_path):
    """Diving under an overhang at its pitch limit, the vehicle cannot steer its path further down, and the
    overhang's lower edge lies in the blind cone between S3 and S4. With a path as high as it is wide (2 m) the
    envelope ignores S4's echo of the face 2.8-4.2 m above the line, and the expert rules fly into the edge in
    some of the twenty calm overhang worlds; with the default height (4.5 m) they collide in none, stopping
    short instead, and with the same rules and the same worlds."""
    from fnn_torch.bench.generalise import SEED
    from fnn_torch.runtime import flown
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.families import draw

    worlds = draw("overhang", SEED, 20)
    hits = {}
    for height in (2.0, VehicleParams().stop_height_m):
        path = export_controller(expert(stop_height_m=height), tmp_path / f"h{height}.onnx",
                                 contract=CONTRACT_V2)["path"]
        flights = run_episodes(worlds, flown(OnnxController.load(path)), seed=SEED, path_ratio=False)
        hits[height] = int(flights.metrics["collided"].sum())
    assert VehicleParams().stop_height_m == 4.5
    assert hits[2.0] >= 3 and hits[4.5] == 0, hits


def test_the_default_vehicle_has_the_envelope_and_a_file_without_it_has_no_margin(v2_file):
    assert VehicleParams().stop_envelope and VehicleParams().stop_beams == "path"
    assert OnnxController.load(v2_file).metadata.stop_margin_m is None
    keys = {p.key for p in onnx.load(v2_file).metadata_props}
    assert not {"stop_margin_m", "stop_beams", "stop_width_m", "stop_height_m"} & keys


def test_files_and_checkpoints_from_before_the_envelopes_rule_keep_their_meaning(tmp_path):
    """A file that states only ``stop_margin_m`` read S3 alone; one without ``stop_height_m`` read S4 and S5
    within the path's width, and so does its escape; a checkpoint without ``stop_envelope`` had none, one without
    ``stop_height_m`` keeps its width for S4 and S5."""
    from fnn_torch.runtime.controller import ControllerMetadata
    from fnn_torch.runtime.escape import TrapEscape
    from fnn_torch.training.checkpoint import build_model, model_spec

    props = {p.key: p.value for p in onnx.load(export_controller(expert(), tmp_path / "c.onnx",
                                                                 contract=CONTRACT_V2)["path"]).metadata_props}
    old = {k: v for k, v in props.items() if k not in ("stop_beams", "stop_width_m")}
    meta = ControllerMetadata.from_props(old, "old.onnx")
    assert (meta.stop_margin_m, meta.stop_beams, meta.stop_width_m) == (3.0, "forward", 0.0)
    no_height = ControllerMetadata.from_props({k: v for k, v in props.items() if k != "stop_height_m"}, "h.onnx")
    assert (no_height.stop_beams, no_height.stop_width_m, no_height.stop_height_m) == ("path", 2.0, None)
    assert TrapEscape.for_metadata(None, no_height).way == ("path", 30.0, 2.0, 2.0)
    now = ControllerMetadata.from_props(props, "c.onnx")
    assert TrapEscape.for_metadata(None, now).way == ("path", 30.0, 2.0, 4.5)
    spec = model_spec(VehicleParams(), expert().sonar, AUVNetConfig(), RULES)
    del spec["vehicle"]["stop_envelope"], spec["vehicle"]["stop_beams"]
    assert build_model(spec).vehicle.stop_envelope is False
    spec["vehicle"]["stop_envelope"] = True
    assert build_model(spec).vehicle.stop_beams == "forward"
    spec = model_spec(VehicleParams(stop_width_m=2.5), expert().sonar, AUVNetConfig(), RULES)
    del spec["vehicle"]["stop_height_m"]
    assert build_model(spec).vehicle.stop_height_m == 2.5
