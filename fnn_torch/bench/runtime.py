"""Controller decision latency and throughput: OnnxController against onnxruntime's floor and numpy.

    python -m fnn_torch.bench.runtime [controller.onnx]

- latency at batch 1: ``OnnxController.step`` of the stateful file (the whole controller, its state fed
  back) and of the contract-2 file of the same networks, alone and behind the numpy stack (``SonarHold`` and
  ``TrapEscape``), vs a one-node ONNX model (Identity on the same inputs, so the same feeds are bound) run by
  the same onnxruntime in the same process, vs torch eager;
- throughput at batch 1, 64, 1024, 16384: onnxruntime (one intra-op thread per core) for each file, the
  numpy stack, and a numpy implementation of the networks' math (numpy's BLAS uses every core too).
Without a path it exports the untrained expert controller of ``python train.py``'s defaults (its network
structure, mirror blocks included) to temporary files first; given a stateful file, the contract-2 file
comes from the ``model.pt`` beside it.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

BATCHES = (1, 64, 1024, 16384)


def _one_node_model(path: Path, inputs) -> Path:
    import onnx
    from onnx import TensorProto, helper

    ins = [helper.make_tensor_value_info(n, TensorProto.FLOAT, ["N", w]) for n, w in inputs]
    out = helper.make_tensor_value_info("command", TensorProto.FLOAT, ["N", 5])
    node = helper.make_node("Identity", ["sonar"], ["command"])
    graph = helper.make_graph([node], "floor", ins, [out])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    onnx.save(model, path)
    return path


def best_interleaved(fns: dict, n_calls: int, rounds: int = 15) -> dict:
    """Best seconds per call of each of ``fns`` over ``rounds`` rounds that time each in turn: a machine
    whose speed drifts during the run moves every entry alike, so their ratios hold."""
    best = dict.fromkeys(fns, np.inf)
    for _ in range(rounds):
        for key, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(n_calls):
                fn()
            best[key] = min(best[key], (time.perf_counter() - t0) / n_calls)
    return best


def best_per_call(fn, n_calls: int, repeats: int = 5) -> float:
    """Best seconds per call of ``fn`` over ``repeats`` timed loops of ``n_calls``."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n_calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / n_calls)
    return best


def bench_runtime(onnx_path: str | Path | None = None) -> dict:
    import onnxruntime as ort
    import torch

    from fnn_torch.bench.sim import machine
    from fnn_torch.contract import CONTRACT_V2
    from fnn_torch.export.graph import CompactController
    from fnn_torch.export.onnx import export_controller
    from fnn_torch.export.reference import NumpyGraph
    from fnn_torch.runtime import DriftCorrection, HeldController, OnnxController, TrapEscape
    from fnn_torch.training.checkpoint import build_model, model_spec

    tmp = Path(tempfile.mkdtemp(prefix="fnn_bench_"))
    if onnx_path is None:
        from fnn_torch.bench.leave_out import default_job

        job = default_job()  # python train.py's vehicle, sonar, rules and network structure (net.mirror included)
        model = build_model(model_spec(job.vehicle, job.sonar, job.net, job.rule_base))
        onnx_path = export_controller(model, tmp / "controller.onnx")["path"]
    else:
        from fnn_torch.training.checkpoint import load_checkpoint

        ckpt = Path(onnx_path).with_name("model.pt")
        model = load_checkpoint(ckpt)[0] if ckpt.is_file() else None
    ctrl = OnnxController.load(onnx_path)
    stateful = ctrl if ctrl.stateful else None
    if stateful is not None:  # today's numpy stack flies the stateless file of the same networks
        ctrl = OnnxController.load(export_controller(model, tmp / "stateless.onnx", contract=CONTRACT_V2)["path"]) \
            if model is not None else None
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    one = (np.full(5, 30.0, np.float32), np.zeros(2, np.float32), np.array([3.0], np.float32),
           np.array([40.0], np.float32))
    lat_fns = {}
    # the stateful file and its numpy stack are fed the velocity over ground (in a cross current)
    drift = stateful is not None and stateful.has_velocity
    kw1 = {"velocity": np.array([3.0, 0.3, 0.0], np.float32)} if drift else {}
    if ctrl is not None:
        one = one[: len(ctrl.inputs)]  # the altitude only for a contract-2 file
        held = HeldController.wrap(ctrl)  # behind the 2-period SonarHold
        escaping = TrapEscape.wrap(held)  # the numpy stack: the hold and the escape (and the drift correction)
        lat_fns |= {"onnx_controller_step": lambda: ctrl.step(*one), "held_step": lambda: held.step(*one),
                    "escape_step": lambda: escaping.step(*one)}
        if drift:
            drifting = DriftCorrection(escaping)
            lat_fns["drift_step"] = lambda: drifting(*one, **kw1)
    if stateful is not None:
        lat_fns["stateful_step"] = lambda: stateful.step(*one, **kw1)
    inputs = (stateful or ctrl).session.get_inputs()  # the floor binds the same feeds (the state too)
    floor = ort.InferenceSession(str(_one_node_model(tmp / "floor.onnx", [(i.name, i.shape[1]) for i in inputs])),
                                 opts, providers=["CPUExecutionProvider"])
    feeds1 = {i.name: np.zeros((1, i.shape[1]), np.float32) for i in inputs}  # the state: zeros, bound the same
    feeds1 |= {i.name: a[None] for i, a in zip(inputs, one, strict=False)}  # the readings
    lat_fns["one_node_onnx"] = lambda: floor.run(["command"], feeds1)
    lat = {f"{k}_us": 1e6 * t for k, t in best_interleaved(lat_fns, 1000).items()}
    if model is not None:
        torch.set_num_threads(1)
        ts = [torch.from_numpy(a[None]) for a in one]
        with torch.no_grad():
            lat["torch_eager_us"] = 1e6 * best_per_call(lambda: model(*ts), 300)
    if ctrl is not None:
        lat["ratio_step_to_one_node"] = lat["onnx_controller_step_us"] / lat["one_node_onnx_us"]
    if stateful is not None:
        lat["ratio_stateful_to_one_node"] = lat["stateful_step_us"] / lat["one_node_onnx_us"]
        if ctrl is not None:
            stack_us = lat["drift_step_us" if drift else "escape_step_us"]
            lat["ratio_stateful_to_stack"] = lat["stateful_step_us"] / stack_us
    ref = NumpyGraph(CompactController(model), dtype=np.float32) if model is not None else None
    threads = os.cpu_count() or 1  # throughput: every core
    batched = OnnxController.load(ctrl.path, threads=threads) if ctrl is not None else None
    stack = TrapEscape.wrap(HeldController.wrap(batched)) if batched is not None else None
    stack = DriftCorrection(stack) if drift and stack is not None else stack
    whole = OnnxController.load(stateful.path, threads=threads) if stateful is not None else None
    rng = np.random.default_rng(0)
    tput = {}
    for n in BATCHES:
        s = rng.uniform(0, 50, (n, 5)).astype(np.float32)
        t = rng.uniform(-180, 180, (n, 2)).astype(np.float32)
        v = rng.uniform(0, 4, (n, 1)).astype(np.float32)
        a = rng.uniform(0, 10, (n, 1)).astype(np.float32)  # around the floor
        args = (s, t, v, a)[: len(one)]
        over_ground = np.column_stack([v[:, 0], rng.uniform(-0.5, 0.5, (n, 2))]).astype(np.float32)
        kw = {"velocity": over_ground} if drift else {}
        calls = min(max(20, 200_000 // n), 5000)  # a long enough loop for a warm onnxruntime thread pool
        row = {}
        for key, c, k in (("ort", batched, {}), ("stack", stack, kw), ("stateful", whole, kw)):
            if c is None:
                continue
            for _ in range(10):
                c(*args, **k)
            row[f"{key}_per_s"] = n / best_per_call(lambda c=c, args=args, k=k: c(*args, **k), calls, 5)
        if ref is not None and batched is not None:
            row["numpy_per_s"] = n / best_per_call(lambda args=args: ref(*args), calls, 5)
            row["ratio"] = row["ort_per_s"] / row["numpy_per_s"]
            row["max_abs_diff"] = float(np.abs(batched.step(*args) - ref(*args)).max())
        if "stateful_per_s" in row and "stack_per_s" in row:
            row["stateful_to_stack"] = row["stateful_per_s"] / row["stack_per_s"]
        tput[str(n)] = row
    contract = (stateful or ctrl).metadata.contract if (stateful or ctrl) is not None else ""
    return {"machine": machine(), "onnx": str(onnx_path), "contract": contract, "latency": lat, "throughput": tput}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("onnx", nargs="?", help="controller.onnx (default: export the expert controller)")
    r = bench_runtime(ap.parse_args(argv).onnx)
    lat = r["latency"]
    print(f"machine: {r['machine']}")
    if "onnx_controller_step_us" in lat:
        print(f"latency, batch 1: OnnxController.step (contract 2) {lat['onnx_controller_step_us']:.1f} us, one-node "
              f"ONNX {lat['one_node_onnx_us']:.1f} us (ratio {lat['ratio_step_to_one_node']:.2f}, target <= 3)"
              + (f", torch eager {lat['torch_eager_us']:.1f} us" if "torch_eager_us" in lat else ""))
        print(f"behind SonarHold {lat['held_step_us']:.1f} us, behind SonarHold and TrapEscape (the numpy stack) "
              f"{lat['escape_step_us']:.1f} us ({lat['escape_step_us'] / lat['one_node_onnx_us']:.1f}x the one-node)")
    if "drift_step_us" in lat:
        print(f"behind the drift correction too (the numpy stack of contracts 4 and 5) {lat['drift_step_us']:.1f} us")
    if "stateful_step_us" in lat:
        print(f"{r['contract']} (the stack in the file): {lat['stateful_step_us']:.1f} us "
              f"({lat['ratio_stateful_to_one_node']:.1f}x the one-node ONNX, target <= 4)")
    for n, row in r["throughput"].items():
        parts = [f"{k[:-6]} {v:,.0f}/s" for k, v in row.items() if k.endswith("_per_s")]
        print(f"batch {n:>5}: " + ", ".join(parts))
    return r


if __name__ == "__main__":
    main()
