"""Export an ``AUVController`` to one ONNX file holding the three networks and all preprocessing.

The contract ``fnn_torch.controller/5`` (README): inputs ``sonar`` [N, 5] m, ``target_angle`` [N, 2] deg,
``speed`` [N, 1] m/s, ``altitude`` [N, 1] m, ``state`` [N, 26] and ``velocity`` [N, 3] m/s (over ground, body
frame; NaN: unknown), outputs ``command`` [N, 3] (H deg, P deg, V m/s) and ``state_out`` [N, 26], float32,
dynamic batch N, and metadata_props describing the vehicle and sonar it was trained for, the state's layout
and initial value, and the settings of the drift correction, the sonar hold and the trap escape that the
file holds (``export.stages``). ``contract=CONTRACT_V4`` writes the file without the escape's memory of a lost
side echo (a state of 24 columns), ``CONTRACT_V3`` that without the velocity input,
``CONTRACT_V2`` the stateless file of the networks alone (the hold and the escape are then the runtime's
numpy stages), ``CONTRACT_V1`` that without the altimeter, for vehicles that have none.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
import torch

import fnn_torch
from fnn_torch import contract as rules
from fnn_torch.contract import (
    CONTRACT,
    CONTRACT_V1,
    CONTRACT_V2,
    CONTRACT_V5,
    INPUTS,
    OUTPUTS,
    STATEFUL,
    STATES_INITIAL,
    VELOCITY,
)
from fnn_torch.export.graph import CompactController
from fnn_torch.export.stages import StatefulGraph, stages_metadata
from fnn_torch.io import atomic_write_bytes
from fnn_torch.models.auv import AUVController

OUTPUT = "command"
OPSET = 17
#: the sonar hold's periods that python train.py flies (``job.sonar_hold``) and a contract-3 file holds by default
HOLD_PERIODS = 2
PARITY_BATCHES = (1, 7, 64, 1024)
#: a stateful file's parity check flies ``steps`` periods per batch, but no more than this many vehicle-periods
#: at a batch size: the batches up to 64 fly the whole ``steps`` (40: long enough for the escape's full turn at
#: 10 deg a period), the batch of 1,024 flies 10 periods
PARITY_STATE_SAMPLES = 10_240
PARITY_TOL = 1e-5
REFORMULATION_TOL = 1e-4
#: a file of cautious networks (``net.caution``): the bound's ramp multiplies the shortfall of a command by |e| / 1
#: deg (0.1 m/s), so onnxruntime's float32 rounding of the rules' evasion e (a firing strength exp(-z^2) rounds to
#: a few 1e-6 of itself) moves a shortfall of 20 deg by up to 1e-4 or so: measured 1.8e-4 on a trained run
CAUTION_TOL = 1e-3


def metadata(model: AUVController, run: str = "", contract: str = CONTRACT) -> dict[str, str]:
    """The contract's metadata_props, all strings."""
    v, s = model.vehicle, model.sonar
    floor = {} if contract == CONTRACT_V1 else {"min_altitude_m": repr(v.min_altitude_m)}
    if v.stop_envelope:  # V never above what stops the vehicle stop_margin_m short of the nearest echo
        floor["stop_margin_m"] = repr(v.stop_margin_m)
        floor["stop_beams"] = v.stop_beams
        floor["stop_width_m"] = repr(v.stop_width_m)
        floor["stop_height_m"] = repr(v.stop_height_m)
    return {
        "contract": contract,
        "sonar_range_m": repr(s.range_m),
        "sonar_side_angle_deg": repr(s.side_angle_deg),
        "vehicle_length_m": repr(v.length_m),
        "control_period_s": repr(v.dt_s),
        "max_heading_change_deg": repr(v.max_heading_change_deg),
        "max_pitch_change_deg": repr(v.max_pitch_change_deg),
        "max_pitch_deg": repr(v.max_pitch_deg),
        "max_speed_mps": repr(v.max_speed_mps),
        "max_accel_mps2": repr(v.max_accel_mps2),
        "max_brake_mps2": repr(v.braking_mps2),
        "min_steerage_mps": repr(v.min_steerage_mps),
        **floor,
        "package_version": fnn_torch.__version__,
        "run": str(run),
    }


def stages(meta, hold_periods: int, escape: dict | None = None, hold: dict | None = None,
           memory: bool | None = None):
    """(SonarHold, TrapEscape) of a file's ``ControllerMetadata``, made as the runtime makes its numpy stages from
    a file's metadata (``TrapEscape.wrap``): a hold of ``hold_periods`` (and of ``hold``'s other settings, e.g. a
    written file's ``meta.hold_settings()``; default: ``SonarHold``'s), an escape of ``escape``'s settings, with the
    close quarters if ``memory`` (None: as ``TrapEscape.for_metadata`` reads ``meta``'s contract)."""
    from fnn_torch.runtime.escape import TrapEscape
    from fnn_torch.runtime.hold import SonarHold

    hold = {"range_m": meta.sonar_range_m, "period_s": meta.control_period_s, **(hold or {}),
            "hold_periods": hold_periods}
    return SonarHold(**hold), TrapEscape.for_metadata(None, meta, memory, **(escape or {}))


def model_stages(model: AUVController, hold_periods: int = HOLD_PERIODS, escape: dict | None = None,
                 memory: bool = True):
    """``stages`` of a stateful file of ``model``, from the metadata the export writes for it (``memory``: with the
    escape's close quarters, as contract 5 holds them)."""
    from fnn_torch.runtime.controller import ControllerMetadata

    return stages(ControllerMetadata.from_props(metadata(model, contract=CONTRACT_V2), "the model"), hold_periods,
                  escape, memory=memory)


def default_contract(model: AUVController) -> str:
    """The newest contract ``model`` can be written to: contracts 3 to 5 hold the compact graph of zero-order
    networks; first-order networks go to contract 2 (the stages are then the runtime's numpy ones)."""
    return CONTRACT if model.net_config.order == 0 else CONTRACT_V2


def exported_graph(model: AUVController, held=None, drift: bool = False):
    """The torch module a file of ``model`` computes: the compact graph, inside the stages ``held`` (a
    ``stages`` pair) for contracts 3 to 5 (``drift``: with contract 4's drift correction in front)."""
    graph = CompactController(model) if model.net_config.order == 0 else model
    if held is None:
        return graph
    if model.net_config.order != 0:
        raise ValueError(f"{' and '.join(STATEFUL)} hold the compact graph of zero-order networks; export "
                         f"contract 2")
    return StatefulGraph(graph, *held, drift=drift)


def to_onnx_bytes(model: AUVController, run: str = "", contract: str | None = None,
                  hold_periods: int = HOLD_PERIODS, escape: dict | None = None):
    """The ONNX ModelProto of ``model`` (checked) for ``contract`` (default: ``default_contract``), metadata
    attached; contracts 3 to 5 hold a sonar hold of ``hold_periods`` and a trap escape of ``escape``'s settings
    (``runtime.TrapEscape``; its defaults), contracts 4 and 5 the drift correction too, contract 5 the escape's
    memory of a lost side echo."""
    import onnx

    contract = contract or default_contract(model)
    if contract not in INPUTS:
        raise ValueError(f"unknown contract {contract!r}; one of {sorted(INPUTS)}")
    model = model.eval()
    held = model_stages(model, hold_periods, escape, contract == CONTRACT_V5) if contract in STATEFUL else None
    graph = exported_graph(model, held, drift=contract in VELOCITY)
    args = tuple(torch.zeros(2, width) for _, width in INPUTS[contract])
    if contract in STATEFUL:
        args = (*args[:4], torch.tensor([STATES_INITIAL[contract]] * 2), *args[5:])
    buf = io.BytesIO()
    names = [n for n, _ in INPUTS[contract]]
    outputs = [n for n, _ in OUTPUTS[contract]]
    with warnings.catch_warnings():  # the TorchScript exporter is deprecated but gives the smallest graph here
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(graph, args, buf, input_names=names, output_names=outputs, opset_version=OPSET,
                          dynamic_axes={n: {0: "N"} for n in [*names, *outputs]}, dynamo=False,
                          do_constant_folding=True)
    proto = onnx.load_from_string(buf.getvalue())
    present = [i.name for i in proto.graph.input]
    if present != names:
        # the exporter silently drops inputs the graph does not use; the contract needs all three
        raise RuntimeError(f"exported graph has inputs {present}; the contract needs {names} (a configuration "
                           f"that ignores an input must still consume it)")
    del proto.metadata_props[:]
    props = metadata(model, run, contract)
    if contract in STATEFUL:
        props |= stages_metadata(*held)
    if contract in VELOCITY:
        props |= {"drift_min_mps": repr(rules.DRIFT_MIN_MPS), "drift_max_deg": repr(rules.DRIFT_MAX_DEG)}
    for k, v in props.items():
        proto.metadata_props.add(key=k, value=v)
    onnx.checker.check_model(proto)
    return proto


def parity_check(model: AUVController, onnx_bytes: bytes, batches=PARITY_BATCHES, tol: float = PARITY_TOL,
                 seed: int = 0, steps: int = 40) -> dict:
    """Max |ORT - torch| over random inputs (invalid readings included) at each batch size; raises if > tol.

    Two comparisons: ORT against the torch module that was exported (``CompactController``: the same
    float32 operations, so ``tol``), and that module against the training module (the same math arranged
    differently, which float32 rounding alone moves by ~2e-5 on outputs of +-10: ``REFORMULATION_TOL``).
    A stateful file (contract 3 to 5) flies ``steps`` periods per batch (at most ``PARITY_STATE_SAMPLES``
    vehicle-periods each), its ``state_out`` fed back to both, and its state is compared too (within ``tol`` times
    the size of each value, at least 1: the escape's turn counts grow); a contract-4 or -5 file is fed velocities
    over ground around the drift correction's limits, NaN among them, and is held to ``REFORMULATION_TOL``:
    onnxruntime's Atan and torch's differ by an ulp of the drift angle, which a target angle of 400 deg rounds to
    3e-5 deg before the networks read it. A file of cautious networks (``net.caution``) is held to
    ``CAUTION_TOL``: the bound's ramp amplifies float32 rounding (see there).
    """
    import onnxruntime as ort

    sess = ort.InferenceSession(onnx_bytes, providers=["CPUExecutionProvider"])
    names = [i.name for i in sess.get_inputs()]
    stateful = "state" in names
    if "velocity" in names:
        tol = max(tol, REFORMULATION_TOL)
    reformulation = REFORMULATION_TOL
    if model.reference:
        tol, reformulation = max(tol, CAUTION_TOL), CAUTION_TOL
    graph = exported_graph(model)
    outer = None
    if stateful:  # the stages as the file's metadata states them, read as the runtime reads them
        from fnn_torch.runtime.controller import ControllerMetadata

        meta = ControllerMetadata.from_props(sess.get_modelmeta().custom_metadata_map, "the exported file")
        outer = exported_graph(model, stages(meta, int(meta.hold_periods), meta.escape_settings(),
                                             meta.hold_settings()),
                               drift="velocity" in names)
    rng = np.random.default_rng(seed)
    velocity_rng = np.random.default_rng([seed, 4])  # its own draws: the other inputs are contract 3's
    worst = {"ort_vs_exported": 0.0, "exported_vs_training": 0.0}
    d = model.sonar.range_m
    for n in batches:
        state = np.tile(meta.initial_state(), (n, 1)) if stateful else None
        for _ in range(max(1, min(steps, PARITY_STATE_SAMPLES // n)) if stateful else 1):
            sonar = rng.uniform(0.0, 1.2 * d, (n, 5)).astype(np.float32)
            sonar[rng.random((n, 5)) < 0.05] = d
            target = rng.uniform(-400.0, 400.0, (n, 2)).astype(np.float32)
            speed = rng.uniform(-1.0, 1.2 * model.vehicle.max_speed_mps, (n, 1)).astype(np.float32)
            speed[rng.random((n, 1)) < 0.05] = rng.choice([np.nan, np.inf, -np.inf])  # non-finite speeds too
            feeds = {"sonar": sonar, "target_angle": target, "speed": speed}
            if "altitude" in names:  # around the floor, with invalid readings
                altitude = rng.uniform(-1.0, 4.0 * model.vehicle.min_altitude_m + 1.0, (n, 1)).astype(np.float32)
                altitude[rng.random((n, 1)) < 0.05] = rng.choice([np.nan, np.inf, -np.inf])
                feeds["altitude"] = altitude
            args = tuple(torch.from_numpy(a) for a in feeds.values())
            with torch.no_grad():
                exported, training = graph(*args).numpy(), model(*args).numpy()
            extra = {}
            if "velocity" in names:  # over ground: forward around the correction's floor, across up to its limit
                velocity = velocity_rng.uniform([-1.0, -3.0, -1.0], [5.0, 3.0, 1.0], (n, 3)).astype(np.float32)
                velocity[velocity_rng.random((n, 3)) < 0.05] = np.nan
                extra["velocity"] = velocity
            errors = [("exported_vs_training", np.max(np.abs(exported - training)), reformulation)]
            if stateful:
                got, state_out = sess.run(None, feeds | {"state": state} | extra)
                with torch.no_grad():
                    want, want_state = (t.numpy() for t in outer(*args, torch.from_numpy(state),
                                                                 *map(torch.from_numpy, extra.values())))
                size = np.maximum(np.abs(want_state), 1.0)
                errors.append(("ort_vs_exported", max(np.max(np.abs(got - want)),
                                                      np.max(np.abs(state_out - want_state) / size)), tol))
                state = state_out
            else:
                got = sess.run([OUTPUT], feeds)[0]
                errors.append(("ort_vs_exported", np.max(np.abs(got - exported)), tol))
            for key, err, limit in errors:
                if not err <= limit:
                    raise RuntimeError(f"ONNX parity check failed at batch {n}: {key} max abs error {err:.3g} > "
                                       f"{limit:g}")
                worst[key] = max(worst[key], float(err))
    return worst


def export_controller(model: AUVController, path: str | Path, run: str = "", overwrite: bool = False,
                      contract: str | None = None, hold_periods: int = HOLD_PERIODS,
                      escape: dict | None = None) -> dict:
    """Write ``path`` (atomically) after the parity check; returns {path, parity, nodes, compute_nodes, opset}
    (``nodes`` counts the graph's constants too). ``contract``: ``default_contract`` of the model when None;
    ``hold_periods`` and ``escape``: contract 3's stages."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; choose another output path (nothing was overwritten)")
    proto = to_onnx_bytes(model, run, contract, hold_periods, escape)
    data = proto.SerializeToString()
    err = parity_check(model, data)
    atomic_write_bytes(path, data)
    return {"path": str(path), "parity": err, "nodes": len(proto.graph.node),
            "compute_nodes": sum(n.op_type != "Constant" for n in proto.graph.node), "opset": OPSET}


def export_networks(model: AUVController, folder: str | Path) -> list[Path]:
    """One ONNX file per network (``heading.onnx`` ...): input ``x`` [N, n_in] features, output ``y`` [N, 1]."""
    import onnx

    out = []
    for name, net in model.nets.items():
        path = Path(folder) / f"{name}.onnx"
        if path.exists():
            raise FileExistsError(f"{path} exists; nothing was overwritten")
        buf = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(net.eval(), (torch.zeros(2, net.n_in),), buf, input_names=["x"], output_names=["y"],
                              opset_version=OPSET, dynamic_axes={"x": {0: "N"}, "y": {0: "N"}}, dynamo=False)
        proto = onnx.load_from_string(buf.getvalue())
        onnx.checker.check_model(proto)
        out.append(atomic_write_bytes(path, proto.SerializeToString()))
    return out
