"""How cost grows: ONNX latency / throughput / size against the rule count (81 to 3125 rules), and simulator
throughput against the obstacle count (1 to 100).

    python -m fnn_torch.bench.scaling [--out DIR]
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

import numpy as np

RULE_GRIDS = ((3, 3, 3, 3), (4, 4, 4, 4), (3, 3, 3, 3, 3), (4, 4, 4, 4, 4), (5, 5, 5, 5, 5))  # 81 .. 3125 rules
OBSTACLES = (1, 3, 10, 30, 100)


def bench_rules() -> list[dict]:
    """A zero-order FuzzyNeuralNetwork per grid, exported to ONNX and run by onnxruntime."""
    import warnings

    import onnxruntime as ort
    import torch

    from fnn_torch.bench.runtime import best_per_call
    from fnn_torch.models import FuzzyNeuralNetwork

    rows = []
    for grid in RULE_GRIDS:
        net = FuzzyNeuralNetwork(n_mfs=grid, ranges=tuple((0.0, 1.0) for _ in grid)).eval()
        buf = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(net, (torch.zeros(2, len(grid)),), buf, input_names=["x"], output_names=["y"],
                              opset_version=17, dynamic_axes={"x": {0: "N"}, "y": {0: "N"}}, dynamo=False)
        data = buf.getvalue()
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        sess = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
        x1 = np.random.default_rng(0).random((1, len(grid)), dtype=np.float32)
        xb = np.random.default_rng(1).random((1024, len(grid)), dtype=np.float32)
        lat = best_per_call(lambda x1=x1, sess=sess: sess.run(None, {"x": x1}), 2000, 3)
        tput = 1024 / best_per_call(lambda xb=xb, sess=sess: sess.run(None, {"x": xb}), 30, 3)
        rows.append({"rules": net.n_rules, "inputs": len(grid), "mfs": grid[0], "latency_us": 1e6 * lat,
                     "batch1024_per_s": tput, "onnx_bytes": len(data)})
    return rows


def bench_obstacles(vehicles: int = 1024, steps: int = 30) -> list[dict]:
    from fnn_torch.sim.controllers import PotentialField
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.scenarios import clutter

    rows = []
    for k in OBSTACLES:
        worlds = [clutter(seed, n_obstacles=k) for seed in range(16)]
        scenarios = [worlds[i % 16] for i in range(vehicles)]
        run_episodes(scenarios[:16], PotentialField(), max_time_s=2)  # warm the planner cache
        t0 = time.perf_counter()
        b = run_episodes(scenarios, PotentialField(), max_time_s=steps)
        rows.append({"obstacles": k, "vehicle_steps_per_s": int(b.n_steps.sum()) / (time.perf_counter() - t0)})
    return rows


def main(argv=None) -> dict:
    from fnn_torch.bench.sim import machine
    from fnn_torch.io import atomic_write_json, new_run_dir

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    r = {"machine": machine(), "rules": bench_rules(), "obstacles": bench_obstacles()}
    out = Path(args.out) if args.out else new_run_dir("runs/bench", prefix="scaling-")
    atomic_write_json(out / "scaling.json", r)
    print(f"machine: {r['machine']}")
    for row in r["rules"]:
        print(f"{row['rules']:>5} rules: latency {row['latency_us']:.1f} us, batch 1024 "
              f"{row['batch1024_per_s']:,.0f}/s, ONNX {row['onnx_bytes'] / 1024:.0f} KiB")
    for row in r["obstacles"]:
        print(f"{row['obstacles']:>4} obstacles: {row['vehicle_steps_per_s']:,.0f} vehicle-steps/s")
    try:
        from fnn_torch.viz import require_matplotlib
        from fnn_torch.viz.trajectories import save_figure

        plt = require_matplotlib()
        fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
        rules = [row["rules"] for row in r["rules"]]
        a.loglog(rules, [row["latency_us"] for row in r["rules"]], "o-", label="latency, batch 1 (us)")
        a.loglog(rules, [row["onnx_bytes"] / 1024 for row in r["rules"]], "s-", label="ONNX size (KiB)")
        a.set_xlabel("rules")
        a.legend(fontsize=8)
        obs = [row["obstacles"] for row in r["obstacles"]]
        b.loglog(obs, [row["vehicle_steps_per_s"] for row in r["obstacles"]], "o-")
        b.set_xlabel("obstacles per world")
        b.set_ylabel("vehicle-steps/s (1024 vehicles)")
        fig.tight_layout()
        print(f"wrote {save_figure(fig, out / 'scaling.png')}")
    except ImportError:
        pass
    return r


if __name__ == "__main__":
    main()
