"""Closed-loop evaluation: fly controllers and the reference baselines through scenarios; metrics and figures.

Works with any controller of the closed-loop signature (numpy only here; figures need matplotlib).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fnn_torch.io import atomic_write_json, atomic_write_text
from fnn_torch.sim.controllers import PotentialField, StraightToGoal, Teacher
from fnn_torch.sim.episode import EpisodeBatch, run_episodes
from fnn_torch.sim.scenarios import Scenario
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams

MAX_FIGURES = 12


def baselines(vehicle: VehicleParams, sonar: SonarConfig) -> dict:
    """The reference controllers by name."""
    return {"straight": StraightToGoal(vehicle, sonar), "apf": PotentialField(vehicle, sonar),
            "teacher": Teacher(vehicle, sonar)}


def evaluate_controllers(controllers: dict, scenarios: list[Scenario], out_dir: str | Path,
                         vehicle: VehicleParams | None = None, sonar: SonarConfig | None = None, seed: int = 0,
                         plots: bool = True, baselines: bool = True) -> dict:
    """Fly every controller (plus the baselines) in every scenario; write metrics.json, table.md, figures.

    Returns ``{controller: summary}`` (success, collision and timeout rates, ...).
    """
    vehicle, sonar = vehicle or VehicleParams(), sonar or SonarConfig()
    out_dir = Path(out_dir)
    everyone = dict(controllers)
    if baselines:
        everyone |= _baselines(vehicle, sonar)
    runs = {name: run_episodes(scenarios, ctrl, vehicle, sonar, seed=seed) for name, ctrl in everyone.items()}
    metrics = {name: {"summary": b.summary(),
                      "episodes": {s.name: {k: v[i] for k, v in b.metrics.items()}
                                   for i, s in enumerate(b.scenarios)}}
               for name, b in runs.items()}
    atomic_write_json(out_dir / "metrics.json", metrics)
    atomic_write_text(out_dir / "table.md", "# Closed-loop evaluation\n\n" + suite_table(runs) + "\n\n" + "\n\n".join(
        f"## {name}\n\n{b.table()}" for name, b in runs.items()) + "\n")
    if plots:
        from fnn_torch.viz.trajectories import plot_trajectories

        for i, s in enumerate(scenarios[:MAX_FIGURES]):
            plot_trajectories(runs, i, out_dir / f"trajectory_{i:02d}_{s.name}.png")
    return {name: m["summary"] for name, m in metrics.items()}


_baselines = baselines


def suite_table(runs: dict[str, EpisodeBatch]) -> str:
    """Markdown: one row per controller with goal / collision / timeout counts."""
    rows = ["| controller | episodes | goal | collision | timeout | mean min clearance m | mean path ratio |",
            "|---|---:|---:|---:|---:|---:|---:|"]
    for name, b in runs.items():
        m = b.metrics
        ratio = np.nanmean(m["path_ratio"]) if m["reached"].any() else float("nan")
        rows.append(f"| {name} | {len(b.scenarios)} | {int(m['reached'].sum())} | {int(m['collided'].sum())} | "
                    f"{int(m['timeout'].sum())} | {np.mean(m['min_clearance_m']):.1f} | {ratio:.2f} |")
    return "\n".join(rows)
