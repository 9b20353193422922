"""All benchmarks in one process: ``python -m fnn_torch.bench [--main-job] [--out bench]``.

Writes ``bench.json`` and ``bench.md`` into ``--out`` (a new folder under runs/ by default). Every figure
is measured here, next to its reference run in the same process.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import time
from pathlib import Path

from fnn_torch.bench.runtime import bench_runtime
from fnn_torch.bench.sim import bench_sim, machine
from fnn_torch.io import atomic_write_json, atomic_write_text, new_run_dir


def bench_training(epochs: int = 5) -> dict:
    """Seconds per epoch of each network (Adam, batch 1024) on a freshly generated small dataset."""
    import dataclasses

    import torch
    import yaml

    from fnn_torch.data.store import Dataset
    from fnn_torch.data.typical import TypicalConfig, generate
    from fnn_torch.models.auv import NETWORKS, AUVNetConfig
    from fnn_torch.sim.sonar import SonarConfig
    from fnn_torch.sim.vehicle import VehicleParams
    from fnn_torch.training.checkpoint import build_model, model_spec
    from fnn_torch.training.fit import FitConfig, fit

    rules = yaml.safe_load((Path(__file__).parents[2] / "configs/rule_base/expert.yaml").read_text())
    model = build_model(model_spec(VehicleParams(), SonarConfig(), AUVNetConfig(), rules))
    t0 = time.perf_counter()
    ds = Dataset.from_arrays(generate(dataclasses.replace(TypicalConfig(), worlds_per_kind=2)))
    gen_s = time.perf_counter() - t0
    t = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    feats = model.features(t(ds.sonar), t(ds.target_angle), t(ds.speed))
    out = {"samples": len(ds), "generate_s": gen_s}
    for name, (_, col) in NETWORKS.items():
        cfg = FitConfig(epochs=epochs, batch_size=1024, patience=None)
        r = fit(model.nets[name], feats[name], t(ds.command[:, col]), config=cfg)
        out[name] = {"seconds_per_epoch": r.seconds / r.epochs_run, "rules": model.nets[name].n_rules}
    return out


def bench_main_job() -> dict:
    """Wall time and peak memory of ``python train.py`` with its defaults (data already cached or not)."""
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "train.py"], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return {"returncode": proc.returncode, "wall_s": wall, "peak_rss_mb": peak_kb / 1024}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--main-job", action="store_true", help="also time `python train.py` end to end")
    ap.add_argument("--out", default=None, help="output folder (default: a new folder under runs/bench)")
    args = ap.parse_args(argv)
    if args.out and (Path(args.out) / "bench.json").exists():
        raise SystemExit(f"{Path(args.out) / 'bench.json'} exists; choose another --out (nothing was overwritten)")
    r = {"machine": machine(), "sim": bench_sim(), "runtime": bench_runtime(), "training": bench_training()}
    if args.main_job:
        r["main_job"] = bench_main_job()
    out = Path(args.out) if args.out else new_run_dir("runs/bench")
    atomic_write_json(out / "bench.json", r)
    atomic_write_text(out / "bench.md", table(r) + "\n")
    print(table(r))
    print(f"wrote {out}/bench.json")
    return r


def table(r: dict) -> str:
    s, lat, tput, tr = r["sim"], r["runtime"]["latency"], r["runtime"]["throughput"], r["training"]
    rows = [f"Machine: {r['machine']}", "", "| benchmark | measured | reference (same process) | ratio | goal |",
            "|---|---:|---:|---:|---|",
            f"| simulator, batched closed loop ({s['vehicles']} vehicles, 10 obstacles) | "
            f"{s['batched_vehicle_steps_per_s']:,.0f} vehicle-steps/s | one at a time: "
            f"{s['loop_vehicle_steps_per_s']:,.0f}/s | {s['ratio']:.0f}x | >= 50x, >= 300k/s |",
            f"| OnnxController.step, batch 1 | {lat['onnx_controller_step_us']:.1f} us | one-node ONNX: "
            f"{lat['one_node_onnx_us']:.1f} us | {lat['ratio_step_to_one_node']:.2f} | <= 1.5 |",
            f"| torch eager, batch 1 | {lat.get('torch_eager_us', float('nan')):.1f} us | OnnxController.step | "
            f"{lat.get('torch_eager_us', float('nan')) / lat['onnx_controller_step_us']:.1f}x slower | |"]
    for n, row in tput.items():
        rows.append(f"| ORT decisions/s, batch {n} | {row['ort_per_s']:,.0f} | numpy: {row['numpy_per_s']:,.0f} | "
                    f"{row['ratio']:.2f} | ORT >= numpy" + ("; >= 2M/s |" if n == "1024" else " |"))
    for name in ("heading", "pitch", "speed"):
        rows.append(f"| training, {name} ({tr[name]['rules']} rules, {tr['samples']} samples) | "
                    f"{tr[name]['seconds_per_epoch']:.2f} s/epoch | | | |")
    if "main_job" in r:
        m = r["main_job"]
        rows.append(f"| `python train.py` end to end | {m['wall_s']:.0f} s, peak {m['peak_rss_mb']:.0f} MB | | | "
                    f"<= 60 s |")
    return "\n".join(rows)


if __name__ == "__main__":
    main()
