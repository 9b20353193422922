"""Controller decision latency and throughput: OnnxController against onnxruntime's floor and numpy.

    python -m fnn_torch.bench.runtime [controller.onnx]

- latency at batch 1: ``OnnxController.step`` vs a one-node ONNX model (Identity on the same inputs, so
  the same feeds are bound) run by the same onnxruntime in the same process, vs torch eager;
- throughput at batch 1, 64, 1024, 16384: onnxruntime (one intra-op thread per core) vs a numpy
  implementation of the same math (numpy's BLAS uses every core too).
Without a path it exports the untrained expert controller of ``python train.py``'s defaults (its network
structure, mirror blocks included) to a temporary file first.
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
    from fnn_torch.export.graph import CompactController
    from fnn_torch.export.reference import NumpyGraph
    from fnn_torch.runtime import HeldController, OnnxController, TrapEscape
    from fnn_torch.training.checkpoint import build_model, model_spec

    tmp = Path(tempfile.mkdtemp(prefix="fnn_bench_"))
    if onnx_path is None:
        from fnn_torch.bench.leave_out import default_job
        from fnn_torch.export.onnx import export_controller

        job = default_job()  # python train.py's vehicle, sonar, rules and network structure (net.mirror included)
        model = build_model(model_spec(job.vehicle, job.sonar, job.net, job.rule_base))
        onnx_path = export_controller(model, tmp / "controller.onnx")["path"]
    else:
        from fnn_torch.training.checkpoint import load_checkpoint

        ckpt = Path(onnx_path).with_name("model.pt")
        model = load_checkpoint(ckpt)[0] if ckpt.is_file() else None
    ctrl = OnnxController.load(onnx_path)
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    floor = ort.InferenceSession(str(_one_node_model(tmp / "floor.onnx", ctrl.inputs)), opts,
                                 providers=["CPUExecutionProvider"])
    one = (np.full(5, 30.0, np.float32), np.zeros(2, np.float32), np.array([3.0], np.float32),
           np.array([40.0], np.float32))[: len(ctrl.inputs)]  # the altitude only for a contract-2 file
    feeds1 = {name: a[None] for (name, _), a in zip(ctrl.inputs, one, strict=True)}
    held = HeldController.wrap(ctrl)  # behind the 2-period SonarHold
    escaping = TrapEscape.wrap(held)  # as python train.py's evaluation flies it: the hold and the escape
    lat = {f"{k}_us": 1e6 * t for k, t in best_interleaved({
        "onnx_controller_step": lambda: ctrl.step(*one),
        "one_node_onnx": lambda: floor.run(["command"], feeds1),
        "held_step": lambda: held.step(*one),
        "escape_step": lambda: escaping.step(*one),
    }, 1000).items()}
    if model is not None:
        torch.set_num_threads(1)
        ts = [torch.from_numpy(a[None]) for a in one]
        with torch.no_grad():
            lat["torch_eager_us"] = 1e6 * best_per_call(lambda: model(*ts), 300)
    lat["ratio_step_to_one_node"] = lat["onnx_controller_step_us"] / lat["one_node_onnx_us"]
    ref = NumpyGraph(CompactController(model), dtype=np.float32) if model is not None else None
    batched = OnnxController.load(onnx_path, threads=os.cpu_count() or 1)  # throughput: every core
    rng = np.random.default_rng(0)
    tput = {}
    for n in BATCHES:
        s = rng.uniform(0, 50, (n, 5)).astype(np.float32)
        t = rng.uniform(-180, 180, (n, 2)).astype(np.float32)
        v = rng.uniform(0, 4, (n, 1)).astype(np.float32)
        a = rng.uniform(0, 10, (n, 1)).astype(np.float32)  # around the floor
        args = (s, t, v, a)[: len(ctrl.inputs)]
        calls = min(max(20, 200_000 // n), 5000)  # a long enough loop for a warm onnxruntime thread pool
        for _ in range(10):
            batched.step(*args)
        row = {"ort_per_s": n / best_per_call(lambda args=args: batched.step(*args), calls, 5)}
        if ref is not None:
            row["numpy_per_s"] = n / best_per_call(lambda args=args: ref(*args), calls, 5)
            row["ratio"] = row["ort_per_s"] / row["numpy_per_s"]
            row["max_abs_diff"] = float(np.abs(batched.step(*args) - ref(*args)).max())
        tput[str(n)] = row
    return {"machine": machine(), "onnx": str(onnx_path), "latency": lat, "throughput": tput}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("onnx", nargs="?", help="controller.onnx (default: export the expert controller)")
    r = bench_runtime(ap.parse_args(argv).onnx)
    lat = r["latency"]
    print(f"machine: {r['machine']}")
    print(f"latency, batch 1: OnnxController.step {lat['onnx_controller_step_us']:.1f} us, one-node ONNX "
          f"{lat['one_node_onnx_us']:.1f} us (ratio {lat['ratio_step_to_one_node']:.2f}, target <= 3)"
          + (f", torch eager {lat['torch_eager_us']:.1f} us" if "torch_eager_us" in lat else ""))
    print(f"behind SonarHold {lat['held_step_us']:.1f} us, behind SonarHold and TrapEscape "
          f"{lat['escape_step_us']:.1f} us ({lat['escape_step_us'] / lat['onnx_controller_step_us']:.2f}x "
          f"OnnxController.step)")
    for n, row in r["throughput"].items():
        extra = f", numpy {row['numpy_per_s']:,.0f}/s (ORT/numpy {row['ratio']:.2f})" if "numpy_per_s" in row else ""
        print(f"batch {n:>5}: ORT {row['ort_per_s']:,.0f} decisions/s{extra}")
    return r


if __name__ == "__main__":
    main()
