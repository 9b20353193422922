"""The bad-input catalogue: each user mistake and the answer it gets (a clear error from our code, or a fail-safe).

Every error names the problem and what was expected; none is a traceback from deep inside numpy, torch
or onnxruntime. Entry -> answer:

 1. wrong shapes / dtypes
    OnnxController.step (one vehicle or a batch): 4 sonar values, a scalar or 3-D sonar, mismatched batch
    sizes, a (N,) speed, strings / objects                                  -> ValueError naming input and shape
    (each on a contract-2 and a contract-1 file); a contract-2 file without an altitude, a contract-1 file
    given one, an altitude of the wrong shape                               -> ValueError naming what to pass
    AUVController (torch): the same shape mistakes, incl. a (N,) speed that would broadcast silently
                                                                            -> ValueError naming input and shape
    simulator: vehicle.step with a (N, 2) command, a controller returning (N, 2) to run_episodes, a baseline
    controller given 4 sonar values                                         -> ValueError naming the shape
 2. sonar NaN / -inf / negative -> an obstacle at 0 m (the 0 m command: slows and turns, never open water);
    +inf and anything beyond D -> no return (the command for a reading of D)         (fail safe, by value)
    altitude NaN / -inf -> below the floor (P >= 0: never nose down)                 (fail safe, by value)
 3. target angles 725, -355, -1e6 deg -> wrapped (5, 5, 80 deg); NaN / +-inf -> 0 deg (hold the course);
    speed < 0 -> 0 m/s, above the top speed -> the top speed, NaN / +-inf -> the top speed (the most
    cautious S_c)                                                                    (documented, by value)
 4. OnnxController.load: a missing path or a folder -> FileNotFoundError; empty, truncated, junk bytes, a
    text file -> ContractError "not a readable ONNX model"; a valid ONNX without our metadata, another
    contract version, the wrong inputs, a metadata value that is not a number, a missing metadata key
                                                                            -> ContractError naming path + want
 5. Hydra: a typo in a key (optim.lr_cc, vehicle.max_sped_mps, sedd) -> "Could not override", the cause
    names the schema; a wrong type (optim.epochs=abc, seed=1.5, sonar.range_m=far) -> "Error merging
    override", the cause "could not be converted to Integer/Float"; an unknown option (optim=adamm)
    -> "Could not find 'optim/adamm'" with the available options; a forced new key (+optim.lr_ww)
    -> ValueError from build_job naming the key and the options             -> ConfigCompositionException
 6. rule tables: unknown label / input / output level, a duplicate, a shadowed rule, an unreadable rule,
    a missing combination                                                   -> RuleError naming the rule
 7. dataset: a missing file -> FileNotFoundError; an empty, text, truncated file -> ValueError "empty or
    corrupt ... delete it to regenerate"; a damaged cached dataset -> ValueError "does not match its
    manifest"; the file's bytes are left unchanged and nothing is regenerated
 8. FitConfig: lr_w / lr_c / lr_sigma <= 0, epochs <= 0, batch_size <= 0     -> ValueError naming the field
 9. zero MFs: a rule-base input without labels (RuleError), AUVNetConfig with no centres, FNNConfig with a
    0 in n_mfs or no inputs                                                 -> ValueError naming the field
10. run_episodes: a start inside (or within the vehicle radius of) an obstacle -> ValueError naming the
    scenario, before the controller is ever called; a goal outside the bounds -> ValueError from Scenario.
    A goal inside an obstacle -> ValueError naming the scenario, also before any flight.
11. SonarConfig range_m <= 0 or NaN, VehicleParams max_speed_mps < 0, dt_s <= 0, min_speed_mps < 0
    -> ValueError naming the field; a sonar range inside the top-speed limit distance -> ValueError
12. python export.py <missing checkpoint> -> exit 2, one line "checkpoint not found", no traceback;
    python -m fnn_torch.evaluate <missing onnx> -> exit 2, one line naming the file, no traceback;
    --scenario <not a name> of evaluate and demo -> exit 2, argparse's line listing the names
13. python train.py: a typo (optim.lr_ww=1), a wrong type (optim.epochs=abc) or an unknown option (scenario=nope):
    one line naming the key or option and the closest valid ones; a forced unknown key (+optim.lr_ww=1), a bad
    value (optim.lr_c=-1), resume= a folder that is not a run, resume= a
    finished run -> exit 2, the error on stderr without a traceback, and no run directory left behind
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException
from onnx import TensorProto, helper

from fnn_torch.contract import CONTRACT_V1, CONTRACT_V2
from fnn_torch.data.store import Dataset, load_or_generate
from fnn_torch.export.onnx import export_controller
from fnn_torch.models.auv import AUVController, AUVNetConfig
from fnn_torch.models.fnn import FNNConfig
from fnn_torch.rules import RuleError, parse_rule_base, parse_rule_bases
from fnn_torch.runtime import ContractError, OnnxController
from fnn_torch.sim.controllers import StraightToGoal
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import Scenario
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams, VehicleState, step
from fnn_torch.sim.world import Box, Environment
from fnn_torch.training.fit import FitConfig

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
NETS = ("heading", "pitch", "speed")
D = 50.0  # the default sonar range
TOP = np.array([4.0])  # the default top speed
AHEAD = np.zeros(2)  # goal straight ahead


@pytest.fixture(scope="module")
def rules():
    return parse_rule_bases(yaml.safe_load((CONFIGS / "rule_base/expert.yaml").read_text()), NETS, name="expert")


@pytest.fixture(scope="module")
def model(rules) -> AUVController:
    return AUVController(rules).eval()


@pytest.fixture(scope="module")
def onnx_file(tmp_path_factory, model) -> Path:
    path = tmp_path_factory.mktemp("onnx") / "controller.onnx"
    export_controller(model, path, run="bad-input", contract=CONTRACT_V2)
    return path


class HighAbove:
    """A contract-2 controller called as a contract-1 one: the altimeter reads 40 m (the floor never acts),
    so every sonar, angle and speed rule below is checked on both contracts' files."""

    def __init__(self, ctrl: OnnxController) -> None:
        self.ctrl = ctrl

    def step(self, sonar, target_angle, speed):
        n = np.shape(sonar)[0] if np.ndim(sonar) == 2 else None
        return self.ctrl.step(sonar, target_angle, speed, np.full((n, 1) if n else (1,), 40.0))


@pytest.fixture(scope="module", params=["contract 2", "contract 1"])
def ctrl(request, tmp_path_factory, model, onnx_file):
    if request.param == "contract 2":
        return HighAbove(OnnxController.load(onnx_file))
    path = tmp_path_factory.mktemp("onnx1") / "controller.onnx"
    export_controller(model, path, run="bad-input", contract=CONTRACT_V1)
    return OnnxController.load(path)


# --- 1. wrong shapes and dtypes ----------------------------------------------------------------------------------

Z = np.zeros


@pytest.mark.parametrize(("args", "match"), [
    ((Z(4), Z(2), Z(1)), r"sonar must have shape \(5,\) for one vehicle, got \(4,\)"),
    ((Z(5), Z(3), Z(1)), r"target_angle must have shape \(2,\) for one vehicle, got \(3,\)"),
    ((Z(5), Z((1, 2)), Z(1)), r"target_angle must have shape \(2,\) for one vehicle, got \(1, 2\)"),
    ((Z(5), Z(2), Z(2)), r"speed must have shape \(1,\) for one vehicle, got \(2,\)"),
    ((5.0, Z(2), Z(1)), r"sonar must have shape \(5,\) for one vehicle or \(N, 5\) for a batch, got \(\)"),
    ((Z((2, 3, 5)), Z(2), Z(1)), r"sonar must have shape \(5,\) .* got \(2, 3, 5\)"),
    ((Z((3, 4)), Z((3, 2)), Z((3, 1))), r"sonar must have shape \(3, 5\) for a batch of 3, got \(3, 4\)"),
    ((Z((3, 5)), Z((2, 2)), Z((3, 1))), r"target_angle must have shape \(3, 2\) for a batch of 3, got \(2, 2\)"),
    ((Z((3, 5)), Z((3, 2)), Z((4, 1))), r"speed must have shape \(3, 1\) for a batch of 3, got \(4, 1\)"),
    ((Z((3, 5)), Z((3, 2)), Z(3)), r"speed must have shape \(3, 1\) for a batch of 3, got \(3,\)"),
    ((np.array(["50"] * 5), Z(2), Z(1)), r"sonar must hold real numbers \(float32 preferred\), got dtype <U2"),
    ((Z(5), ["a", "b"], Z(1)), r"target_angle must hold real numbers .* got dtype <U1"),
    ((Z(5), Z(2), None), r"speed must hold real numbers .* got dtype object"),
    ((np.array([[1, None, 2, 3, 4]] * 2, dtype=object), Z((2, 2)), Z((2, 1))),
     r"sonar must hold real numbers .* got dtype object"),
], ids=["single-sonar-4", "single-target-3", "single-target-1x2", "single-speed-2", "scalar-sonar", "3d-sonar",
        "batch-sonar-4", "batch-target-N-mismatch", "batch-speed-N-mismatch", "batch-speed-flat", "str-sonar",
        "str-target", "none-speed", "object-batch"])
def test_onnx_step_names_the_input_and_the_expected_shape(ctrl, args, match):
    with pytest.raises(ValueError, match=match):
        ctrl.step(*args)


def test_the_altitude_input_is_asked_for_by_name(onnx_file, tmp_path, model):
    v2 = OnnxController.load(onnx_file)
    one = (np.full(5, D), np.zeros(2), np.array([2.0]))
    with pytest.raises(ValueError, match=r"controller\.onnx is a fnn_torch\.controller/2 file: pass the altimeter"):
        v2.step(*one)
    with pytest.raises(ValueError, match=r"altitude must have shape \(3, 1\) for a batch of 3, got \(3,\)"):
        v2.step(np.full((3, 5), D), np.zeros((3, 2)), np.ones((3, 1)), np.ones(3))
    with pytest.raises(ValueError, match=r"altitude must hold real numbers"):
        v2.step(*one, np.array(["deep"]))
    v1 = OnnxController.load(export_controller(model, tmp_path / "v1.onnx", contract=CONTRACT_V1)["path"])
    with pytest.raises(ValueError, match=r"fnn_torch\.controller/1 file, which has no altitude input"):
        v1.step(*one, np.array([10.0]))


def test_an_invalid_altitude_counts_as_below_the_floor(onnx_file):
    v2 = OnnxController.load(onnx_file)
    dive = (np.full(5, D), np.array([0.0, -60.0]), np.array([2.0]))  # the goal far below: the rules dive
    assert v2.step(*dive, np.array([40.0]))[1] < -5.0
    for bad in (np.nan, -np.inf, 0.0):
        assert v2.step(*dive, np.array([bad]))[1] == pytest.approx(0.0, abs=1e-6)


T = torch.zeros


@pytest.mark.parametrize(("args", "match"), [
    ((T(3, 4), T(3, 2), T(3, 1)), r"AUVController: sonar must have shape \(3, 5\), got \(3, 4\)"),
    ((T(3, 5), T(2, 2), T(3, 1)), r"AUVController: target_angle must have shape \(3, 2\), got \(2, 2\)"),
    ((T(5, 5), T(5, 2), T(5)), r"AUVController: speed must have shape \(5, 1\), got \(5,\)"),  # would broadcast
    ((T(5), T(2), T(1)), r"AUVController: sonar must have shape \(N, 5\), got \(5,\)"),
], ids=["sonar-4", "target-N-mismatch", "speed-flat-would-broadcast", "unbatched"])
def test_torch_model_names_the_input_and_the_expected_shape(model, args, match):
    with pytest.raises(ValueError, match=match):
        model(*args)


def mini(name, *obstacles, **kw) -> Scenario:
    """A small scenario along +x from the paper's start (a cheap planner grid)."""
    return Scenario(name=name, env=Environment(tuple(obstacles)), start=(0.0, 250.0, 200.0),
                    goal=(120.0, 250.0, 200.0), bounds_lo=(-20.0, 200.0, 150.0), bounds_hi=(140.0, 300.0, 250.0),
                    **kw)


def test_simulator_entry_points_name_the_expected_shape():
    with pytest.raises(ValueError, match=r"command must have shape \(2, 3\) \(H deg, P deg, V m/s\), got \(2, 2\)"):
        step(VehicleState.create(np.zeros((2, 3))), np.zeros((2, 2)), VehicleParams())
    with pytest.raises(ValueError, match=r"controller returned shape \(1, 2\); expected \(1, 3\)"):
        run_episodes([mini("a")], lambda s, t, v: np.zeros((len(s), 2)))
    with pytest.raises(ValueError, match=r"sonar must have shape \(N, 5\), got \(2, 4\)"):
        StraightToGoal()(np.zeros((2, 4)), np.zeros((2, 2)), np.zeros((2, 1)))


# --- 2. invalid sonar readings: fail safe ------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.nan, -np.inf, -5.0, -1e-3], ids=["nan", "-inf", "negative", "slightly-negative"])
def test_invalid_sonar_reads_as_an_obstacle_at_0_m(ctrl, bad):
    open_water = ctrl.step(np.full(5, D), AHEAD, TOP)
    for beam in range(5):
        sonar = np.full(5, D)
        sonar[beam] = bad
        got = ctrl.step(sonar, AHEAD, TOP)
        sonar[beam] = 0.0
        assert got == pytest.approx(ctrl.step(sonar, AHEAD, TOP), abs=1e-6), f"S{beam + 1}"
        assert got[2] < open_water[2] - 1.0, f"S{beam + 1}: must slow down"
        assert np.abs(got[:2] - open_water[:2]).max() > 4.0, f"S{beam + 1}: must turn"
    batch = np.full((5, 5), D)
    np.fill_diagonal(batch, bad)  # the batch path: one bad beam per vehicle
    zero = np.full((5, 5), D)
    np.fill_diagonal(zero, 0.0)
    assert ctrl.step(batch, np.zeros((5, 2)), np.full((5, 1), 4.0)) == \
        pytest.approx(ctrl.step(zero, np.zeros((5, 2)), np.full((5, 1), 4.0)), abs=1e-6)


@pytest.mark.parametrize("far", [np.inf, 1e9, D + 1.0], ids=["+inf", "1e9", "beyond-D"])
def test_no_return_reads_as_the_sonar_range(ctrl, far):
    at_d = ctrl.step(np.full(5, D), AHEAD, TOP)
    for beam in range(5):
        sonar = np.full(5, D)
        sonar[beam] = far
        assert ctrl.step(sonar, AHEAD, TOP) == pytest.approx(at_d, abs=1e-6), f"S{beam + 1}"


# --- 3. angles and speeds out of range ----------------------------------------------------------------------------


@pytest.mark.parametrize(("angle", "same_as"), [
    (725.0, 5.0), (-355.0, 5.0), (-1e6, 80.0), (np.nan, 0.0), (np.inf, 0.0), (-np.inf, 0.0),
], ids=["725", "-355", "-1e6", "nan", "+inf", "-inf"])
def test_target_angles_wrap_and_non_finite_holds_the_course(ctrl, angle, same_as):
    def cmd(a):
        return ctrl.step(np.full(5, D), np.array([a, a]), TOP)

    assert cmd(angle) == pytest.approx(cmd(same_as), abs=1e-4)
    assert np.isfinite(cmd(angle)).all()
    others = [a for a in (0.0, 5.0, 80.0) if a != same_as]
    assert all(np.abs(cmd(same_as) - cmd(a)).max() > 1.0 for a in others)  # the reference is a distinct command


@pytest.mark.parametrize(("speed", "same_as"), [
    (-3.0, 0.0), (9.0, 4.0), (1e9, 4.0), (np.nan, 4.0), (np.inf, 4.0), (-np.inf, 4.0),
], ids=["negative", "above-max", "1e9", "nan", "+inf", "-inf"])
def test_speed_is_clamped_and_non_finite_counts_as_top_speed(ctrl, model, speed, same_as):
    sonar = np.array([D, D, 20.0, D, D])  # 20 m ahead: outside S_c(0) = 3 m, inside S_c(4) = 25.9 m

    def cmd(v):
        return ctrl.step(sonar, AHEAD, np.array([v]))

    assert abs(cmd(0.0)[2] - cmd(4.0)[2]) > 1.0  # the speed matters here, so the clamp is visible
    assert cmd(speed) == pytest.approx(cmd(same_as), abs=1e-5)
    s_c = model.limit_distance(torch.tensor([[speed]], dtype=torch.float32)).item()  # the torch model agrees
    assert s_c == pytest.approx(same_as / math.radians(10.0) + 3.0, rel=1e-6)


# --- 4. files that are not our controller -------------------------------------------------------------------------


def tiny_onnx(path: Path, **metadata) -> Path:
    """A valid ONNX model (Identity x -> y) that is not ours, with the given metadata_props."""
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 5])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, ["N", 5])
    proto = helper.make_model(helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y]),
                              opset_imports=[helper.make_opsetid("", 17)])
    for k, v in metadata.items():
        proto.metadata_props.add(key=k, value=v)
    onnx.save(proto, path)
    return path


def edited(onnx_file: Path, path: Path, drop: str = "", **changes) -> Path:
    """Our controller with metadata values changed (or one key dropped)."""
    proto = onnx.load(onnx_file)
    props = {p.key: p.value for p in proto.metadata_props if p.key != drop} | changes
    del proto.metadata_props[:]
    for k, v in props.items():
        proto.metadata_props.add(key=k, value=v)
    onnx.save(proto, path)
    return path


def test_missing_controller_file_or_a_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"controller file not found: .*missing\.onnx"):
        OnnxController.load(tmp_path / "missing.onnx")
    (tmp_path / "folder.onnx").mkdir()
    with pytest.raises(FileNotFoundError, match=r"controller file not found: .*folder\.onnx"):
        OnnxController.load(tmp_path / "folder.onnx")


@pytest.mark.parametrize("kind", ["empty", "truncated", "junk", "text"])
def test_unreadable_onnx_is_a_contract_error_naming_the_file(tmp_path, onnx_file, kind):
    raw = onnx_file.read_bytes()
    content = {"empty": b"", "truncated": raw[: len(raw) // 2], "junk": bytes(range(256)) * 4,
               "text": b"this is a text file, not a controller\n"}[kind]
    path = tmp_path / f"{kind}.onnx"
    path.write_bytes(content)
    with pytest.raises(ContractError, match=rf"{kind}\.onnx is not a readable ONNX model \("):
        OnnxController.load(path)
    assert path.read_bytes() == content


@pytest.mark.parametrize(("make", "match"), [
    (lambda p, f: tiny_onnx(p), r"plain\.onnx: contract is None, expected one of \['fnn_torch\.controller/1', "
                                r"'fnn_torch\.controller/2', 'fnn_torch\.controller/3', 'fnn_torch\.controller/4', "
                                r"'fnn_torch\.controller/5'\]"),
    (lambda p, f: tiny_onnx(p, contract="fnn_torch.controller/1"),
     r"plain\.onnx: inputs are \['x'\], expected \['sonar', 'target_angle', 'speed'\]"),
    (lambda p, f: edited(f, p, contract="fnn_torch.controller/6"),
     r"plain\.onnx: contract is 'fnn_torch\.controller/6', expected one of"),
    (lambda p, f: edited(f, p, contract="fnn_torch.controller/1"),  # a version-2 graph labelled version 1
     r"plain\.onnx: inputs are \['sonar', 'target_angle', 'speed', 'altitude'\], expected \['sonar', "
     r"'target_angle', 'speed'\]"),
    (lambda p, f: edited(f, p, sonar_range_m="far"), r"plain\.onnx: metadata sonar_range_m='far' is not a number"),
    (lambda p, f: edited(f, p, drop="max_speed_mps"),
     r"plain\.onnx: metadata_props lack \['max_speed_mps'\] \(contract fnn_torch\.controller/2\)"),
    (lambda p, f: edited(f, p, drop="min_altitude_m"),
     r"plain\.onnx: metadata_props lack \['min_altitude_m'\] \(contract fnn_torch\.controller/2\)"),
], ids=["no-metadata", "our-contract-other-graph", "other-contract-version", "version-2-graph-labelled-1",
        "non-numeric-metadata", "missing-metadata-key", "missing-altitude-floor"])
def test_onnx_of_another_contract_is_refused(tmp_path, onnx_file, make, match):
    with pytest.raises(ContractError, match=match):
        OnnxController.load(make(tmp_path / "plain.onnx", onnx_file))


# --- 5. Hydra overrides ---------------------------------------------------------------------------------------------


def make_cfg(overrides):
    from fnn_torch.config import register

    register()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
            return compose(config_name="train", overrides=list(overrides))
    finally:
        GlobalHydra.instance().clear()


@pytest.mark.parametrize(("override", "match", "why"), [
    ("optim.lr_cc=0.1", r"Could not override 'optim\.lr_cc'", r"Key 'lr_cc' not in 'FitConfigSchema'"),
    ("vehicle.max_sped_mps=3", r"Could not override 'vehicle\.max_sped_mps'", r"Key 'max_sped_mps' not in"),
    ("sedd=1", r"Could not override 'sedd'", r"Key 'sedd' not in 'TrainSchema'"),
    ("optim.epochs=abc", r"Error merging override optim\.epochs=abc",
     r"Value 'abc' of type 'str' could not be converted to Integer"),
    ("seed=1.5", r"Error merging override seed=1\.5",
     r"Value '1\.5' of type 'float' could not be converted to Integer"),
    ("sonar.range_m=far", r"Error merging override sonar\.range_m=far", r"'far' .* could not be converted to Float"),
    ("optim=adamm", r"Could not find 'optim/adamm'", r"Available options in 'optim':\s+adam\s+gd\s+hybrid"),
], ids=["typo-optim.lr_cc", "typo-vehicle.max_sped_mps", "typo-top-level", "type-epochs=abc", "type-seed=1.5",
        "type-range=far", "unknown-option-optim=adamm"])
def test_hydra_typos_wrong_types_and_unknown_options_fail_at_compose_time(override, match, why):
    with pytest.raises(ConfigCompositionException, match=match) as info:
        make_cfg([override])
    full = f"{info.value}\n{info.value.__cause__}"  # Hydra's CLI prints the cause under the message
    assert re.search(why, full), full


def test_forced_new_key_fails_in_build_job():
    from fnn_torch.config import build_job

    cfg = make_cfg(["+optim.lr_ww=1"])  # '+' forces a key past the schema
    with pytest.raises(ValueError, match=r"optim\.lr_ww: no such option; the options of optim are method, lr_w"):
        build_job(cfg)


# --- 6. rule tables -----------------------------------------------------------------------------------------------


def small(rules, **changes) -> dict:
    """A two-input rule base A, B in {L, H} -> y in {lo: 0, hi: 1}: 4 combinations."""
    return {"inputs": {"A": ["L", "H"], "B": ["L", "H"]}, "output": "y", "levels": {"lo": 0.0, "hi": 1.0},
            "rules": list(rules)} | changes


@pytest.mark.parametrize(("rules", "match"), [
    (["A is X -> lo", "always -> hi"], r"rule 1 \('A is X -> lo'\): unknown label 'X' for A; expected one of "
                                       r"\['L', 'H'\]"),
    (["A is L -> lo", "C is L -> hi", "always -> hi"],
     r"rule 2 \('C is L -> hi'\): unknown input 'C'; expected one of \['A', 'B'\]"),
    (["A is L -> mid", "always -> hi"],
     r"rule 1 \('A is L -> mid'\): unknown output label 'mid'; expected one of \['lo', 'hi'\]"),
    (["A is L and B is L -> lo", "B is L and A is L -> hi", "always -> hi"],
     r"rule 2 \('B is L and A is L -> hi'\): duplicate of rule 1 \('A is L and B is L -> lo'\)"),
    (["A is L -> lo", "A is L and B is H -> hi", "always -> hi"], r"rule 2 .*: never used, every case it covers"),
    (["A L -> lo", "always -> hi"], r"rule 1 .*: cannot read 'A L'; expected '<input> is <label>"),
    (["A is L -> lo", "A is H and B is H -> hi"],
     r"missing rule\(s\): 1 combination\(s\) are not covered, e.g. 'A is H and B is L'"),
], ids=["unknown-label", "unknown-input", "unknown-output-level", "duplicate", "shadowed", "unreadable",
        "missing-combination"])
def test_rule_table_errors_name_the_rule(rules, match):
    with pytest.raises(RuleError, match=r"rule base 'bad'.*" + match):
        parse_rule_base(small(rules), name="bad")


# --- 7. datasets ----------------------------------------------------------------------------------------------------


def arrays(n: int = 4) -> dict:
    rng = np.random.default_rng(0)
    return {"sonar": rng.uniform(0, D, (n, 5)), "target_angle": rng.uniform(-90, 90, (n, 2)),
            "speed": rng.uniform(0, 4, (n, 1)), "command": rng.uniform(-5, 5, (n, 3)),
            "episode": np.arange(n) // 2, "plane": np.zeros(n, dtype=int)}


@pytest.mark.parametrize("kind", ["empty", "text", "zip-header-only", "truncated"])
def test_corrupt_dataset_names_the_file_and_is_left_alone(tmp_path, kind):
    path = tmp_path / "samples.npz"
    Dataset.from_arrays(arrays()).save(path)
    content = {"empty": b"", "text": b"sonar,target\n1,2\n", "zip-header-only": b"PK\x03\x04 truncated zip",
               "truncated": path.read_bytes()[:-40]}[kind]
    path.write_bytes(content)
    with pytest.raises(ValueError, match=r"dataset .*samples\.npz is empty or corrupt .*delete it to regenerate"):
        Dataset.load(path)
    assert path.read_bytes() == content


def test_missing_dataset_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"dataset file not found: .*nope\.npz"):
        Dataset.load(tmp_path / "nope.npz")


def test_damaged_cached_dataset_is_an_error_not_regenerated(tmp_path):
    calls = []

    def make():
        calls.append(1)
        return arrays()

    _, folder = load_or_generate({"seed": 1}, make, tmp_path, log=lambda *_: None)
    samples = folder / "samples.npz"
    samples.write_bytes(samples.read_bytes()[:50])
    before = samples.read_bytes()
    with pytest.raises(ValueError, match=r"dataset .*samples\.npz does not match its manifest .*delete .* to "
                                         r"regenerate"):
        load_or_generate({"seed": 1}, make, tmp_path, log=lambda *_: None)
    assert samples.read_bytes() == before and len(calls) == 1


# --- 8. FitConfig -----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("value", [0.0, -0.1], ids=["zero", "negative"])
@pytest.mark.parametrize("name", ["lr_w", "lr_c", "lr_sigma"])
def test_learning_rates_must_be_positive(name, value):
    got = re.escape(repr(value))
    with pytest.raises(ValueError, match=rf"FitConfig\.{name} must be a finite number > 0, got {got}"):
        FitConfig(**{name: value})


@pytest.mark.parametrize(("name", "value", "match"), [
    ("epochs", 0, r"FitConfig\.epochs must be an int >= 1, got 0"),
    ("epochs", -5, r"FitConfig\.epochs must be an int >= 1, got -5"),
    ("batch_size", 0, r"FitConfig\.batch_size must be None or an int >= 1, got 0"),
    ("batch_size", -4, r"FitConfig\.batch_size must be None or an int >= 1, got -4"),
], ids=["epochs-0", "epochs-negative", "batch-0", "batch-negative"])
def test_epochs_and_batch_size_must_be_positive(name, value, match):
    with pytest.raises(ValueError, match=match):
        FitConfig(**{name: value})


# --- 9. zero membership functions ---------------------------------------------------------------------------------


def test_zero_mfs_are_refused():
    with pytest.raises(RuleError, match=r"rule base 'bad': input B needs distinct labels, got \[\]"):
        parse_rule_base(small(["always -> hi"], inputs={"A": ["L", "H"], "B": []}), name="bad")
    with pytest.raises(ValueError, match=r"AUVNetConfig: distance_centres and distance_sigmas need the same number "
                                         r"\(>= 1\) of MFs, got 0 and 0"):
        AUVNetConfig(distance_centres=(), distance_sigmas=())
    with pytest.raises(ValueError, match=r"FNNConfig: n_mfs\[1\] must be an int >= 1, got 0"):
        FNNConfig(n_mfs=(3, 0), ranges=((0.0, 1.0), (0.0, 1.0)))
    with pytest.raises(ValueError, match="FNNConfig: n_mfs must name at least one input"):
        FNNConfig(n_mfs=(), ranges=())


# --- 10. scenarios ----------------------------------------------------------------------------------------------------


def test_start_inside_an_obstacle_names_the_scenario_before_any_work():
    calls = []

    def controller(sonar, target, speed):
        calls.append(1)
        return np.zeros((len(sonar), 3))

    buried = mini("buried", Box((-5.0, 245.0, 195.0), (5.0, 255.0, 205.0)))
    with pytest.raises(ValueError, match=r"scenario 'buried': the start \(0\.0, 250\.0, 200\.0\) lies inside or "
                                         r"within the vehicle radius \(1\.0 m\) of an obstacle \(clearance -5\.00 m\)"):
        run_episodes([mini("fine"), buried], controller)
    close = mini("close", Box((0.5, 245.0, 195.0), (5.0, 255.0, 205.0)))  # 0.5 m: inside the 1 m radius
    with pytest.raises(ValueError, match=r"scenario 'close': the start .* \(clearance 0\.50 m\)"):
        run_episodes([close], controller)
    assert not calls


def test_goal_inside_an_obstacle_names_the_scenario():
    walled = mini("walled", Box((115.0, 245.0, 195.0), (125.0, 255.0, 205.0)))
    with pytest.raises(ValueError, match=r"scenario 'walled': the goal \(120\.0, 250\.0, 200\.0\) lies inside an "
                                         r"obstacle \(5\.00 m deep\)"):
        run_episodes([walled], lambda s, t, v: np.zeros((len(s), 3)))


def test_goal_outside_the_bounds_names_the_scenario():
    with pytest.raises(ValueError, match=r"Scenario 'far': goal \(1000\.0, 250\.0, 200\.0\) lies outside the bounds"):
        Scenario(name="far", env=Environment(), goal=(1000.0, 250.0, 200.0))


# --- 11. sonar and vehicle parameters ---------------------------------------------------------------------------------


@pytest.mark.parametrize(("make", "match"), [
    (lambda: SonarConfig(range_m=-5), r"SonarConfig\.range_m must be a finite number > 0, got -5"),
    (lambda: SonarConfig(range_m=0), r"SonarConfig\.range_m must be a finite number > 0, got 0"),
    (lambda: SonarConfig(range_m=float("nan")), r"SonarConfig\.range_m must be a finite number > 0, got nan"),
    (lambda: VehicleParams(max_speed_mps=-1), r"VehicleParams\.max_speed_mps must be a finite number > 0, got -1"),
    (lambda: VehicleParams(dt_s=0), r"VehicleParams\.dt_s must be a finite number > 0, got 0"),
    (lambda: VehicleParams(dt_s=-0.5), r"VehicleParams\.dt_s must be a finite number > 0, got -0\.5"),
    (lambda: VehicleParams(min_speed_mps=-1), r"VehicleParams: need 0 <= min_speed_mps <= max_speed_mps, got -1"),
], ids=["sonar-range-negative", "sonar-range-zero", "sonar-range-nan", "max-speed-negative", "dt-zero",
        "dt-negative", "min-speed-negative"])
def test_sonar_and_vehicle_parameters_name_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_sonar_range_inside_the_limit_distance_is_refused(rules):
    with pytest.raises(ValueError, match=r"S_c\(4 m/s\) = 25\.9 m reaches the sonar range D = 20 m"):
        AUVController(rules, sonar=SonarConfig(range_m=20.0))


# --- 12. the command-line entry points ----------------------------------------------------------------------------


def run_cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_export_with_a_missing_checkpoint_is_one_clear_line(tmp_path):
    r = run_cli("export.py", str(tmp_path / "missing.pt"))
    assert r.returncode == 2
    assert re.fullmatch(r"export\.py: checkpoint not found: .*missing\.pt\n", r.stderr), r.stderr
    assert "Traceback" not in r.stderr and not list(tmp_path.iterdir())


def test_evaluate_with_a_missing_onnx_is_one_clear_line(tmp_path):
    r = run_cli("-m", "fnn_torch.evaluate", str(tmp_path / "missing.onnx"), "--out", str(tmp_path / "eval"),
                "--no-plots")
    assert r.returncode == 2
    assert "controller file not found" in r.stderr and "missing.onnx" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("module", ["fnn_torch.evaluate", "fnn_torch.demo"])
def test_an_unknown_scenario_name_lists_the_names(tmp_path, module):
    args = [str(tmp_path / "any.onnx")] if module == "fnn_torch.evaluate" else []
    r = run_cli("-m", module, *args, "--scenario", "paper", "--out", str(tmp_path / "out"))
    assert r.returncode == 2
    assert "argument --scenario: invalid choice: 'paper'" in r.stderr and "'paper_horizontal'" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "out").exists()


# --- 13. python train.py --------------------------------------------------------------------------------------------


def finished_run(folder: Path) -> Path:
    (folder / ".hydra").mkdir(parents=True)
    (folder / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (folder / "result.json").write_text("{}")
    return folder


@pytest.mark.parametrize(("override", "message"), [
    ("optim.lr_ww=1", r"train\.py: optim\.lr_ww: optim has no key 'lr_ww'; the closest: lr_w, lr_c\n"),
    ("+optim.lr_ww=1", r"train\.py: optim\.lr_ww: no such option; the options of optim are method, lr_w, .*\n"),
    ("optim.lr_c=-1", r"train\.py: FitConfig\.lr_c must be a finite number > 0, got -1\.0\n"),
    ("closed_loop.method=sgd", r"train\.py: ClosedLoopConfig\.method must be one of .*\n"),
    ("scenario=nope", r"train\.py: scenario=nope: no option 'nope' in scenario; the closest: open\n"),
    ("resume={tmp}/nope", r"train\.py: cannot resume .*nope: .*config\.yaml not found .*\n"),
    ("resume={tmp}/done", r"train\.py: .*done has finished \(result\.json exists\): nothing to resume\n"),
], ids=["typo", "forced-key", "bad-value", "bad-method", "unknown-option", "resume-not-a-run", "resume-finished"])
def test_train_bad_input_is_exit_2_and_leaves_nothing(tmp_path, override, message, capsys):
    """Checked in this process through train.py's own entry (``cli``): the exit code and stderr the command
    line gets (``test_train_bad_input_exits_2_from_the_command_line`` runs one in a process of its own)."""
    finished_run(tmp_path / "done")
    before = (tmp_path / "done" / "result.json").read_bytes()
    run_dir = tmp_path / "runs" / "new"
    code = train_cli(["experiment=smoke", override.format(tmp=tmp_path), f"hydra.run.dir={run_dir}",
                      f"data.root={tmp_path / 'data'}"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert re.search(message, err), err
    assert "Traceback" not in err
    if message.startswith("train"):  # our own errors are one line (Hydra's own add their cause below)
        assert err.count("\n") == 1, err
    assert not run_dir.exists() and not (tmp_path / "data").exists()  # nothing was started, nothing left behind
    assert (tmp_path / "done" / "result.json").read_bytes() == before


def test_train_bad_input_exits_2_from_the_command_line(tmp_path):
    run_dir = tmp_path / "runs" / "new"
    r = run_cli("train.py", "experiment=smoke", "optim.lr_ww=1", f"hydra.run.dir={run_dir}",
                f"data.root={tmp_path / 'data'}")
    assert r.returncode == 2, r.stderr
    assert r.stderr == "train.py: optim.lr_ww: optim has no key 'lr_ww'; the closest: lr_w, lr_c\n", r.stderr
    assert not run_dir.exists()


@pytest.mark.parametrize(("overrides", "line"), [
    (["optim.lr=abc"], "optim.lr: optim has no key 'lr'; the closest: lr_w, lr_c"),  # not Hydra's "+optim.lr"
    (["scenario=paper_vertikal"],
     "scenario=paper_vertikal: no option 'paper_vertikal' in scenario; the closest: paper_vertical, paper_horizontal"),
    (["optim.epochs=abc"], "optim.epochs=abc: optim.epochs takes an integer, got 'abc' (default: 10)"),
    (["sedd=1"], "sedd: train.py's config has no key 'sedd'; the closest: seed"),
    (["vehicle=remus100", "vehicle.hull.fin_max_dg=20"],  # a key of an option chosen on the same line
     "vehicle.hull.fin_max_dg: vehicle.hull has no key 'fin_max_dg'; the closest: fin_max_deg, fin_rate_dps, "
     "fin_lag_s"),
    (["-m", "optim.lr_c=0.001,0.01", "optim=adamm"], "optim=adamm: no option 'adamm' in optim; the closest: adam"),
    (["optim.lr_c=0.001,0.01", "vehicle=remus100", "vehicle.hull.fin_max_deg=20"], None),  # a sweep's first point
    (["net.caution=[heading,pitch,speed]", "net.mf={heading: gbell}"], None),  # a list and a dict are one value
], ids=["lr=abc", "scenario-typo", "type", "top-level", "nested-after-option", "option-in-a-sweep", "fine",
        "list-and-dict"])
def test_a_typo_is_one_line_naming_the_key_and_the_closest(overrides, line):
    from fnn_torch.config import override_error, register

    register()  # the schemas, as train.py registers them (alone, this test would compose the bare YAML)
    assert override_error([o for o in overrides if o != "-m"]) == line


def train_cli(argv: list[str]) -> int:
    """train.py's ``cli`` (the module loaded from its file once), with Hydra's one-line errors."""
    import os

    from hydra.core.global_hydra import GlobalHydra
    from scripts import load_script

    GlobalHydra.instance().clear()
    saved = os.environ.get("HYDRA_FULL_ERROR")
    os.environ["HYDRA_FULL_ERROR"] = "0"
    try:
        return load_script("train").cli(argv)
    finally:
        if saved is None:
            os.environ.pop("HYDRA_FULL_ERROR")
        else:
            os.environ["HYDRA_FULL_ERROR"] = saved
