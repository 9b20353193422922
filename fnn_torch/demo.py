"""Fly the reference controllers (straight-to-goal, potential field, teacher) through scenarios; metrics and
trajectory figures in a new folder.

    python -m fnn_torch.demo [--scenario paper_horizontal] [--out runs/demo]
"""

from __future__ import annotations

import argparse

from fnn_torch.evaluate import add_scenario_argument, evaluate_controllers
from fnn_torch.io import new_run_dir
from fnn_torch.sim.episode import outcome_text
from fnn_torch.sim.scenarios import make_scenarios


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    add_scenario_argument(ap, "paper_horizontal")
    ap.add_argument("--out", default="runs/demo", help="parent folder; a new dated folder is made inside "
                    "(default: runs/demo/<date>/<time>/)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    scenarios = make_scenarios(args.scenario)
    out = new_run_dir(args.out)
    summary = evaluate_controllers({}, scenarios, out, seed=args.seed, plots=not args.no_plots, baselines=True)
    for name, s in summary.items():
        print(f"{name:>9}: {outcome_text(s)}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
