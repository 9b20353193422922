"""Export an ``AUVController`` to one ONNX file holding the three networks and all preprocessing.

The contract ``fnn_torch.controller/2`` (README): inputs ``sonar`` [N, 5] m, ``target_angle`` [N, 2] deg,
``speed`` [N, 1] m/s, ``altitude`` [N, 1] m, output ``command`` [N, 3] (H deg, P deg, V m/s), float32,
dynamic batch N, and metadata_props describing the vehicle and sonar it was trained for.
``contract=CONTRACT_V1`` writes the first version, without the altimeter, for vehicles that have none.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
import torch

import fnn_torch
from fnn_torch.contract import CONTRACT, CONTRACT_V1, INPUTS
from fnn_torch.export.graph import CompactController
from fnn_torch.io import atomic_write_bytes
from fnn_torch.models.auv import AUVController

OUTPUT = "command"
OPSET = 17
PARITY_BATCHES = (1, 7, 1024)
PARITY_TOL = 1e-5
REFORMULATION_TOL = 1e-4


def metadata(model: AUVController, run: str = "", contract: str = CONTRACT) -> dict[str, str]:
    """The contract's metadata_props, all strings."""
    v, s = model.vehicle, model.sonar
    floor = {} if contract == CONTRACT_V1 else {"min_altitude_m": repr(v.min_altitude_m)}
    if v.stop_envelope:  # V never above what stops the vehicle stop_margin_m short of the nearest echo
        floor["stop_margin_m"] = repr(v.stop_margin_m)
        floor["stop_beams"] = v.stop_beams
        floor["stop_width_m"] = repr(v.stop_width_m)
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
        **floor,
        "package_version": fnn_torch.__version__,
        "run": str(run),
    }


def to_onnx_bytes(model: AUVController, run: str = "", contract: str = CONTRACT):
    """The ONNX ModelProto of ``model`` (checked) for ``contract``, metadata attached."""
    import onnx

    if contract not in INPUTS:
        raise ValueError(f"unknown contract {contract!r}; one of {sorted(INPUTS)}")
    model = model.eval()
    graph = CompactController(model) if model.net_config.order == 0 else model
    args = tuple(torch.zeros(2, width) for _, width in INPUTS[contract])
    buf = io.BytesIO()
    names = [n for n, _ in INPUTS[contract]]
    with warnings.catch_warnings():  # the TorchScript exporter is deprecated but gives the smallest graph here
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(graph, args, buf, input_names=names, output_names=[OUTPUT], opset_version=OPSET,
                          dynamic_axes={n: {0: "N"} for n in [*names, OUTPUT]}, dynamo=False, do_constant_folding=True)
    proto = onnx.load_from_string(buf.getvalue())
    present = [i.name for i in proto.graph.input]
    if present != names:
        # the exporter silently drops inputs the graph does not use; the contract needs all three
        raise RuntimeError(f"exported graph has inputs {present}; the contract needs {names} (a configuration "
                           f"that ignores an input must still consume it)")
    del proto.metadata_props[:]
    for k, v in metadata(model, run, contract).items():
        proto.metadata_props.add(key=k, value=v)
    onnx.checker.check_model(proto)
    return proto


def parity_check(model: AUVController, onnx_bytes: bytes, batches=PARITY_BATCHES, tol: float = PARITY_TOL,
                 seed: int = 0) -> dict:
    """Max |ORT - torch| over random inputs (invalid readings included) at each batch size; raises if > tol.

    Two comparisons: ORT against the torch module that was exported (``CompactController``: the same
    float32 operations, so ``tol``), and that module against the training module (the same math arranged
    differently, which float32 rounding alone moves by ~2e-5 on outputs of +-10: ``REFORMULATION_TOL``).
    """
    import onnxruntime as ort

    sess = ort.InferenceSession(onnx_bytes, providers=["CPUExecutionProvider"])
    with_altitude = len(sess.get_inputs()) == 4
    graph = CompactController(model) if model.net_config.order == 0 else model
    rng = np.random.default_rng(seed)
    worst = {"ort_vs_exported": 0.0, "exported_vs_training": 0.0}
    d = model.sonar.range_m
    for n in batches:
        sonar = rng.uniform(0.0, 1.2 * d, (n, 5)).astype(np.float32)
        sonar[rng.random((n, 5)) < 0.05] = d
        target = rng.uniform(-400.0, 400.0, (n, 2)).astype(np.float32)
        speed = rng.uniform(-1.0, 1.2 * model.vehicle.max_speed_mps, (n, 1)).astype(np.float32)
        speed[rng.random((n, 1)) < 0.05] = rng.choice([np.nan, np.inf, -np.inf])  # non-finite speeds too
        feeds = {"sonar": sonar, "target_angle": target, "speed": speed}
        if with_altitude:  # around the floor, with invalid readings
            altitude = rng.uniform(-1.0, 4.0 * model.vehicle.min_altitude_m + 1.0, (n, 1)).astype(np.float32)
            altitude[rng.random((n, 1)) < 0.05] = rng.choice([np.nan, np.inf, -np.inf])
            feeds["altitude"] = altitude
        got = sess.run([OUTPUT], feeds)[0]
        args = tuple(torch.from_numpy(a) for a in feeds.values())
        with torch.no_grad():
            exported, training = graph(*args).numpy(), model(*args).numpy()
        for key, err, limit in (("ort_vs_exported", np.max(np.abs(got - exported)), tol),
                                ("exported_vs_training", np.max(np.abs(exported - training)), REFORMULATION_TOL)):
            if not err <= limit:
                raise RuntimeError(f"ONNX parity check failed at batch {n}: {key} max abs error {err:.3g} > {limit:g}")
            worst[key] = max(worst[key], float(err))
    return worst


def export_controller(model: AUVController, path: str | Path, run: str = "", overwrite: bool = False,
                      contract: str = CONTRACT) -> dict:
    """Write ``path`` (atomically) after the parity check; returns {path, parity, nodes, compute_nodes, opset}
    (``nodes`` counts the graph's constants too)."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; choose another output path (nothing was overwritten)")
    proto = to_onnx_bytes(model, run, contract)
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
