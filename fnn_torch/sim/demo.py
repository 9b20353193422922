"""Fly the reference controllers through scenarios and save metrics and trajectory figures.

    python -m fnn_torch.sim.demo [--scenario paper] [--plane horizontal] [--out runs/demo]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fnn_torch.io import new_run_dir
from fnn_torch.sim.scenarios import Scenario, make_scenarios
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams


def fly_baselines(scenarios: list[Scenario], out_dir: str | Path, vehicle: VehicleParams | None = None,
                  sonar: SonarConfig | None = None, seed: int = 0, plots: bool = True) -> dict:
    """Fly the reference controllers in every scenario; metrics.json, table.md and figures in ``out_dir``."""
    from fnn_torch.evaluate import evaluate_controllers  # the app on top of the simulator, not part of it

    return evaluate_controllers({}, scenarios, out_dir, vehicle, sonar, seed=seed, plots=plots, baselines=True)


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
