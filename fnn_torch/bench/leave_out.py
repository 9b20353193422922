"""Leave one family out: train with a world family removed from the training and the validation worlds, then
fly fresh worlds of it with the result and with its expert rules (``python -m fnn_torch.bench.generalise
--leave-out``).

The runs are one Hydra multirun of ``train.py`` (``seed`` x ``closed_loop.hold_out``), launched through the
launcher the sweeps use (``hydra/launcher=joblib`` here, ``submitit_slurm`` on a cluster); each job is an
ordinary run directory. ``jobs_of`` reads a finished sweep directory back, so a sweep run elsewhere (or
earlier) is judged the same way (``bench.generalise.collect``).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from fnn_torch.bench import report

ROOT = Path(__file__).resolve().parents[2]  # the project's checkout: train.py and configs/


def default_job(overrides=()):
    """The ``TrainJob`` that ``python train.py`` (with ``overrides``) runs."""
    from hydra import compose, initialize_config_dir

    from fnn_torch.config import build_job, register

    register()
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return build_job(compose(config_name="train", overrides=list(overrides)))


def trained_families(overrides=()) -> list[str]:
    """The families the default run (with ``overrides``, e.g. ``closed_loop.families.arch=0``) trains on: those
    a leave-one-out sweep can hold out."""
    from fnn_torch.training.closed_loop.flights import trained_families as of

    return of(default_job(overrides).closed_loop)


def run_families(run_dir) -> list[str]:
    """The families a finished train.py run trained on (from its own config)."""
    from fnn_torch.config import build_job, saved_config
    from fnn_torch.training.closed_loop.flights import trained_families as of

    return of(build_job(saved_config(str(run_dir))).closed_loop)


def sweep_command(families, seeds, sweep_dir: Path, launcher: str = "joblib", jobs: int | None = None,
                  overrides=()) -> list[str]:
    """The ``train.py -m`` command line of the leave-one-out runs: every seed with every family held out."""
    train = ROOT / "train.py"
    if not train.is_file():
        raise FileNotFoundError(f"--leave-out runs train.py from the project's checkout; {train} is missing "
                                f"(run from a clone: pip install -e .)")
    cmd = [sys.executable, str(train), "-m", "seed=" + ",".join(str(s) for s in seeds),
           "closed_loop.hold_out=" + ",".join(f"[{f}]" for f in families), "evaluate=false", "plots=false",
           f"hydra/launcher={launcher}", f"hydra.sweep.dir={sweep_dir}"]
    if jobs and launcher == "joblib":
        cmd.append(f"hydra.launcher.n_jobs={jobs}")
    return cmd + list(overrides)


def launch(families, seeds, sweep_dir: Path, launcher: str = "joblib", jobs: int | None = None,
           overrides=()) -> None:
    if sweep_dir.exists() and any(sweep_dir.iterdir()):
        raise FileExistsError(f"{sweep_dir} holds files already: judge it with --sweep {sweep_dir}, or choose "
                              f"another -o")
    cmd = sweep_command(families, seeds, sweep_dir, launcher, jobs, overrides)
    print("leave-one-out:", " ".join(cmd), flush=True)
    done = subprocess.run(cmd, check=False)
    if done.returncode:
        raise RuntimeError(f"the leave-one-out sweep failed (exit code {done.returncode}); its runs are in "
                           f"{sweep_dir}")


def jobs_of(sweep_dir: Path) -> list[dict]:
    """Each finished job of a leave-one-out sweep: its directory, seed and held-out families."""
    out = []
    for cfg_file in sorted(Path(sweep_dir).glob("*/.hydra/config.yaml"), key=lambda p: int(p.parts[-3])
                           if p.parts[-3].isdigit() else 0):
        run = cfg_file.parents[1]
        cfg = yaml.safe_load(cfg_file.read_text())
        held = list(cfg["closed_loop"].get("hold_out") or [])
        if held and (run / "controller.onnx").is_file() and (run / "expert.onnx").is_file():
            out.append({"run": run, "seed": int(cfg["seed"]), "hold_out": held})
    if not out:
        raise FileNotFoundError(f"{sweep_dir}: no finished run with closed_loop.hold_out set")
    return out


def verdicts(rows: list[dict]) -> dict:
    """Per held-out family over its seeds: mean goals and collisions of trained and expert, and whether the
    trained controller meets the line (mean collisions at most the expert's, mean goals at least the expert's)."""
    import numpy as np

    out = {}
    for fam in dict.fromkeys(f for r in rows for f in r["hold_out"]):
        mine = [r["families"][fam] for r in rows if fam in r["hold_out"]]
        mean = {who: {what: float(np.mean([m[who][what] for m in mine])) for what in ("goals", "collisions",
                                                                                      "timeouts")}
                for who in ("controller", "expert")}
        out[fam] = {"seeds": len(mine), **mean,
                    "met": mean["controller"]["collisions"] <= mean["expert"]["collisions"]
                    and mean["controller"]["goals"] >= mean["expert"]["goals"]}
    return out


def table(rows: list[dict]) -> str:
    from fnn_torch.sim.families import FAMILIES

    lines = ["| held-out family | demands | seeds | flights | goals: trained | expert | collisions: trained | expert "
             "| timeouts: trained | expert | p5 clearance, m: trained | expert | line met |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    met = verdicts(rows)
    for fam, v in met.items():
        mine = [r["families"][fam] for r in rows if fam in r["hold_out"]]
        cells = [report.spread([round(m[who][what], 1) for m in mine]) for what in ("goals", "collisions",
                                                                                   "timeouts", "p5_clearance_m")
                 for who in ("controller", "expert")]
        lines.append(f"| {fam} | {', '.join(FAMILIES[fam].demands)} | {v['seeds']} | {mine[0]['expert']['flights']} | "
                     + " | ".join(cells) + f" | {'yes' if v['met'] else '**no**'} |")
    return "\n".join(lines)
