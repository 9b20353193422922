"""Fly the reference controllers through scenarios and save metrics and trajectory figures.

    python -m fnn_torch.sim.demo [--scenario paper] [--plane horizontal] [--out runs/demo]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fnn_torch.io import atomic_write_json, atomic_write_text, new_run_dir
from fnn_torch.sim.controllers import PotentialField, StraightToGoal, Teacher
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import Scenario, make_scenarios
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams

MAX_FIGURES = 12


def baselines(vehicle: VehicleParams, sonar: SonarConfig) -> dict:
    """The reference controllers by name."""
    return {
        "straight": StraightToGoal(vehicle),
        "apf": PotentialField(vehicle, sonar),
        "teacher": Teacher(vehicle, sonar),
    }


def fly_baselines(scenarios: list[Scenario], out_dir: str | Path, vehicle: VehicleParams | None = None,
                  sonar: SonarConfig | None = None, seed: int = 0, plots: bool = True) -> dict:
    """Fly every baseline in every scenario; write metrics.json, table.md and figures into ``out_dir``.

    Returns ``{controller: summary}`` (success, collision and timeout rates, ...).
    """
    vehicle, sonar = vehicle or VehicleParams(), sonar or SonarConfig()
    out_dir = Path(out_dir)
    runs = {name: run_episodes(scenarios, ctrl, vehicle, sonar, seed=seed)
            for name, ctrl in baselines(vehicle, sonar).items()}
    metrics = {name: {"summary": b.summary(),
                      "episodes": {s.name: {k: v[i] for k, v in b.metrics.items()} for i, s in enumerate(b.scenarios)}}
               for name, b in runs.items()}
    atomic_write_json(out_dir / "metrics.json", metrics)
    atomic_write_text(out_dir / "table.md", suite_table(runs) + "\n\n" + "\n\n".join(
        f"## {name}\n\n{b.table()}" for name, b in runs.items()) + "\n")
    if plots:
        from fnn_torch.viz.trajectories import plot_trajectories

        for i, s in enumerate(scenarios[:MAX_FIGURES]):
            plot_trajectories(runs, i, out_dir / f"trajectory_{i:02d}_{s.name}.png")
    return {name: m["summary"] for name, m in metrics.items()}


def suite_table(runs: dict) -> str:
    """Markdown: one row per controller with success / collision / timeout counts."""
    rows = ["| controller | episodes | goal | collision | timeout | mean min clearance m | mean path ratio |",
            "|---|---:|---:|---:|---:|---:|---:|"]
    for name, b in runs.items():
        m = b.metrics
        ratio = np.nanmean(m["path_ratio"]) if m["reached"].any() else float("nan")
        rows.append(f"| {name} | {len(b.scenarios)} | {int(m['reached'].sum())} | {int(m['collided'].sum())} | "
                    f"{int(m['timeout'].sum())} | {np.mean(m['min_clearance_m']):.1f} | {ratio:.2f} |")
    return "\n".join(rows)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper", help="a scenarios.make_scenarios name (paper, suite, ...)")
    ap.add_argument("--plane", default=None, help="plane for paper / sphere / seabed / open")
    ap.add_argument("--out", default="runs/demo", help="parent folder; a new dated folder is made inside")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    if args.scenario == "paper" and args.plane is None:
        scenarios = [s for p in ("horizontal", "vertical") for s in make_scenarios("paper", plane=p)]
    else:
        scenarios = make_scenarios(args.scenario, **({"plane": args.plane} if args.plane else {}))
    out = new_run_dir(args.out)
    summary = fly_baselines(scenarios, out, seed=args.seed, plots=not args.no_plots)
    for name, s in summary.items():
        print(f"{name:>9}: success {s['success_rate']:.0%}  collision {s['collision_rate']:.0%}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
