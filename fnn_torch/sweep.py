"""Hydra callbacks (configured in configs/hydra/default.yaml): a fresh directory for every run, and after
``python train.py -m ...`` one table of every job's overrides and results and one figure overlaying their
learning curves."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from fnn_torch.io import atomic_write_text

try:  # the callback base class is only needed when Hydra is installed (training extras)
    from hydra.experimental.callback import Callback
except ImportError:  # pragma: no cover
    Callback = object


def summarise(sweep_dir: str | Path, plots: bool = True) -> Path:
    """Write ``summary.md``, ``summary.csv`` and ``learning_curves.png`` into ``sweep_dir``; returns the table."""
    sweep_dir = Path(sweep_dir)
    jobs = []
    for job in sorted((p for p in sweep_dir.iterdir() if p.is_dir() and (p / ".hydra").is_dir()),
                      key=lambda p: int(p.name) if p.name.isdigit() else p.name):
        overrides = _overrides(job)
        result = json.loads((job / "result.json").read_text()) if (job / "result.json").is_file() else None
        row = {"job": job.name, "overrides": " ".join(overrides), "status": "ok" if result else "failed"}
        if result:
            row["objective"] = f"{result['objective']:.4f}"
            row["seconds"] = f"{result['seconds']:.0f}"
            for net, f in result["fit"].items():
                row[f"{net}_val_loss"] = f"{f['val_loss']:.4g}"
            for name, s in result.get("eval", {}).items():
                row[f"{name}_success"] = f"{s['success_rate']:.2f}"
        jobs.append((job, row))
    keys = list(dict.fromkeys(k for _, r in jobs for k in r))
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r.get(k, "")) for k in keys) + " |" for _, r in jobs]
    table = atomic_write_text(sweep_dir / "summary.md", f"# Sweep {sweep_dir}\n\n" + "\n".join(lines) + "\n")
    with open(sweep_dir / ".summary.csv.tmp", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(r for _, r in jobs)
    (sweep_dir / ".summary.csv.tmp").replace(sweep_dir / "summary.csv")
    if plots and jobs:
        _overlay(jobs, sweep_dir / "learning_curves.png")
    return table


def _overrides(job: Path) -> list[str]:
    path = job / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return []
    import yaml

    return [str(o) for o in (yaml.safe_load(path.read_text()) or [])]


def job_labels(jobs: list[Path]) -> dict[Path, str]:
    """Each job's number and the overrides that tell it apart from the others ("2: optim.lr_c=0.01")."""
    overrides = {job: _overrides(job) for job in jobs}
    shared = set.intersection(*(set(o) for o in overrides.values())) if len(jobs) > 1 else set()
    return {job: " ".join([f"{job.name}:", *(o for o in ov if o not in shared)]) for job, ov in overrides.items()}


def _overlay(jobs, path: Path) -> None:
    from matplotlib.ticker import MaxNLocator

    from fnn_torch.viz import require_matplotlib
    from fnn_torch.viz.trajectories import save_figure

    plt = require_matplotlib()
    labels = job_labels([job for job, _ in jobs])
    curves = {}
    for job, _ in jobs:
        if not (job / "metrics.csv").is_file():
            continue
        with open(job / "metrics.csv") as f:
            for r in csv.DictReader(f):
                curves.setdefault(r["network"], {}).setdefault(labels[job], []).append(float(r["val_loss"]))
    if not curves:
        return
    fig, axes = plt.subplots(1, len(curves), figsize=(4.5 * len(curves), 3.6), squeeze=False)
    for ax, (net, by_job) in zip(axes[0], curves.items(), strict=True):
        for label, ys in by_job.items():
            ax.semilogy(range(1, len(ys) + 1), ys, label=label)
        ax.set_title(f"{net}: validation loss")
        ax.set_xlabel("epoch (all rounds)")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


class FreshRunDir(Callback):
    """Hydra callback: never let a run or sweep write into a directory that already holds files.

    The default directories are new for every run (a timestamp to the microsecond). When
    ``hydra.run.dir=...`` or ``hydra.sweep.dir=...`` points at an old run, this moves the new run to a fresh
    sibling (``<dir>-1``, ``<dir>-2``, ...) before Hydra writes anything, so the old run's files and its
    ``.hydra`` record stay as they were. (Hydra turns exceptions in callbacks into warnings, so refusing
    is not an option here.)
    """

    @staticmethod
    def _fresh(config, key: str) -> None:
        from omegaconf import read_write

        node = config.hydra.run if key == "run" else config.hydra.sweep
        path = Path(str(node.dir))
        if not (path.is_dir() and any(path.iterdir())):
            return
        k = 1
        while Path(f"{path}-{k}").exists():
            k += 1
        with read_write(node):
            node.dir = f"{path}-{k}"
        print(f"{path} already holds another run's files; writing this {key} to {node.dir} instead")

    def on_run_start(self, config, **kwargs) -> None:
        self._fresh(config, "run")

    def on_multirun_start(self, config, **kwargs) -> None:
        self._fresh(config, "sweep")


class SweepSummary(Callback):
    """Hydra callback: ``summarise`` the sweep directory when a multirun ends."""

    def on_multirun_end(self, config, **kwargs) -> None:
        table = summarise(config.hydra.sweep.dir, plots=bool(config.get("plots", True)))
        print(f"sweep summary: {table}")
