"""Does learning pay? Trained controllers against the expert rules they started from, on worlds never trained on.

    python -m fnn_torch.bench.learning runs/<seed 0 run> runs/<seed 1 run> ... [-o out_dir]

Each run directory holds ``controller.onnx`` (what shipped) and ``expert.onnx``. Both fly through the ONNX
path behind the 2-period ``SonarHold`` and ``TrapEscape`` (``--no-escape``: the hold alone), on the same
seeds: the validation set, the evaluation suite and the edge scenarios (each calm once and disturbed
``--draws`` times, 3 by default, each flight with faults of its own), and the whole fault sweep with 3 draws
per level. Reported per run and as mean and spread (min-max) over the runs: collisions, success, mean time
to goal on suite flights that both reached, and the 5th percentile of the minimum clearance over the suite
(both over the flights as flown, so a disturbed scenario counts ``--draws`` times), each run's fault levels
where the trained controller reached fewer goals than the expert rules, the levels where it did so on average
over the runs (the acceptance's mean over seeds), and what the escape costs in time:
each controller's suite flown again behind the hold alone, the change of its mean time to goal on the
flights that both reach. Writes ``learning.json`` and ``learning.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fnn_torch.background import Background, offloads
from fnn_torch.bench import report
from fnn_torch.io import new_run_dir
from fnn_torch.sim.scenarios import Scenario


def compare(run_dir: str | Path, repeats: int = 3, escape: bool = True, draws: int = 3,
            noise_every_reading: bool = False, background=None) -> dict:
    """Trained against expert for one run directory; each disturbed scenario flies ``draws`` times. Every
    count comes with the flights that missed their goal (``missed``: name and how it ended). ``background``
    (a ``fnn_torch.background.Background``) flies the expert's meanwhile.
    ``noise_every_reading`` flies the sonar noise on beams without an echo too (as training draws it)."""
    from fnn_torch.faults import fault_sweep, missed
    from fnn_torch.runtime import OnnxController, flown
    from fnn_torch.sim.scenarios import edge_set, suite, validation_set
    from fnn_torch.sim.sonar import SonarConfig

    run_dir = Path(run_dir)
    files = {k: OnnxController.load(run_dir / f"{f}.onnx")
             for k, f in (("trained", "controller"), ("expert", "expert"))}
    held = {k: flown(c, escape=False) for k, c in files.items()}  # the hold alone
    ctrls = {k: flown(c) for k, c in files.items()} if escape else held
    sonar = SonarConfig(noise_without_echo=noise_every_reading)
    out = {"run": str(run_dir), "escape": escape, "draws": draws, "noise_every_reading": noise_every_reading}
    for set_name, scenarios in (("validation", validation_set()), ("suite", suite()), ("edge", edge_set())):
        scenarios = with_draws(scenarios, draws)
        there = background.submit(_metrics, scenarios, ctrls["expert"], sonar) if offloads(background) else None
        m = {"trained": _metrics(scenarios, ctrls["trained"], sonar)}
        m["expert"] = there.result() if there else _metrics(scenarios, ctrls["expert"], sonar)
        both = m["trained"]["reached"] & m["expert"]["reached"]
        for k, mk in m.items():
            out[f"{set_name}_{k}"] = {"success": int(mk["reached"].sum()), "collision": int(mk["collided"].sum()),
                                      "flights": len(scenarios),
                                      "mean_time_s": float(np.mean(mk["time_s"][both])) if both.any() else None,
                                      "p5_clearance_m": float(np.percentile(mk["min_clearance_m"], 5)),
                                      "missed": missed([s.name for s in scenarios], mk)}
            if escape and set_name == "suite":  # what the escape costs in time: the same flights, the hold alone
                alone = _metrics(scenarios, held[k], sonar)
                common = mk["reached"] & alone["reached"]
                out[f"{set_name}_{k}"]["escape_time_change"] = (
                    float(np.mean(mk["time_s"][common]) / np.mean(alone["time_s"][common]) - 1.0) if common.any()
                    else None)
    rows = fault_sweep(ctrls, sonar=sonar, repeats=repeats, seed=0, background=background)
    for k in ctrls:
        mine = [r for r in rows if r["controller"] == k]
        out[f"faults_{k}"] = {"collision": round(sum(r["collision"] * r["episodes"] for r in mine)),
                              "success": round(sum(r["success"] * r["episodes"] for r in mine)),
                              "flights": int(sum(r["episodes"] for r in mine)),
                              "worst_level_success": min(r["success"] for r in mine),
                              "missed": [flight for r in mine for flight in r["missed"]]}
    out["faults_short_levels"] = short_levels(rows)
    out["faults_success_never_lower"] = not out["faults_short_levels"]
    out["faults_level_goals"] = level_goals(rows)
    return out


def _metrics(scenarios, controller, sonar) -> dict:
    from fnn_torch.sim.episode import run_episodes

    return run_episodes(scenarios, controller, sonar=sonar, path_ratio=False, seed=0).metrics


def short_levels(rows: list[dict]) -> list[str]:
    """The fault sweep's levels (``"<fault> <level>"``) where the trained controller reached fewer goals than
    the expert rules, in the sweep's order."""
    return [g["level"] for g in level_goals(rows) if g["trained"] < g["expert"]]


def level_goals(rows: list[dict]) -> list[dict]:
    """Goals of the trained controller and of the expert rules at each of the fault sweep's levels, in its
    order: [{"level": "<fault> <level>", "trained": goals, "expert": goals}, ...]."""
    trained = [r for r in rows if r["controller"] == "trained"]
    expert = [r for r in rows if r["controller"] == "expert"]
    return [{"level": f"{t['fault']} {t['level']}", "trained": round(t["success"] * t["episodes"]),
             "expert": round(e["success"] * e["episodes"])} for t, e in zip(trained, expert, strict=True)]


def short_on_average(results: list[dict]) -> list[str] | None:
    """The levels where the trained controllers' goals, averaged over the runs, fall below the expert rules'
    average (the acceptance's mean over seeds); None if a run lacks its per-level goals."""
    if not all(r.get("faults_level_goals") for r in results):
        return None
    per_run = [{level["level"]: level["trained"] - level["expert"] for level in r["faults_level_goals"]}
               for r in results]
    if any(set(run) != set(per_run[0]) for run in per_run):
        raise ValueError("short_on_average: the runs were swept at different fault levels: "
                         f"{sorted(set().union(*per_run) - set.intersection(*map(set, per_run)))}")
    return [level for level in per_run[0] if np.mean([run[level] for run in per_run]) < -1e-9]


def with_draws(scenarios: Sequence[Scenario], draws: int) -> list[Scenario]:
    """The calm scenarios once (they fly the same every time) and the disturbed ones ``draws`` times; each
    copy flies with sonar noise, dropouts and spurious echoes drawn for it (a disturbance of current alone
    flies the same every time). With one draw per flight, whether a close pass in a current collides is a
    matter of that draw, and of what else flies in the batch, which shifts the draws."""
    if isinstance(draws, bool) or not isinstance(draws, (int, np.integer)) or draws < 1:
        raise ValueError(f"draws must be an integer >= 1, got {draws!r}")
    return [s for s in scenarios if not s.disturbed] + [s for s in scenarios if s.disturbed] * int(draws)


def table(results: list[dict]) -> str:
    lines = ["| measure | trained | expert |", "|---|---:|---:|"]
    for key, label in (("validation", "validation set"), ("suite", "suite"), ("edge", "edge scenarios"),
                       ("faults", "fault sweep")):
        for what in ("collision", "success"):
            noun = "collisions" if what == "collision" else "goals"
            lines.append(f"| {label}: {noun} (of {results[0][f'{key}_trained']['flights']}) | "
                         f"{report.spread([r[f'{key}_trained'][what] for r in results])} | "
                         f"{report.spread([r[f'{key}_expert'][what] for r in results])} |")
    for what, label in (("mean_time_s", "suite: mean time to goal, s"),
                        ("p5_clearance_m", "suite: 5th pct clearance, m")):
        lines.append(f"| {label} | {report.spread([round(r['suite_trained'][what], 1) for r in results])} | "
                     f"{report.spread([round(r['suite_expert'][what], 1) for r in results])} |")
    if all(r["suite_trained"].get("escape_time_change") is not None for r in results):
        cost = {k: report.spread([round(100 * r[f"suite_{k}"]["escape_time_change"], 1) for r in results])
                for k in ("trained", "expert")}
        lines.append(f"| suite: time to goal with the escape against the hold alone, on flights both reach, % | "
                     f"{cost['trained']} | {cost['expert']} |")
    lines.append(f"| fault sweep: success never lower at any level | "
                 f"{sum(r['faults_success_never_lower'] for r in results)} of {len(results)} runs | |")
    on_average = short_on_average(results)
    if on_average is not None:
        lines.append(f"| fault sweep: mean goals over the runs not lower at any level | "
                     f"{'yes' if not on_average else 'no: ' + ', '.join(on_average)} | |")
    short = [f"{Path(r['run']).name}: {', '.join(r['faults_short_levels'])}" for r in results
             if r.get("faults_short_levels")]
    if short:
        lines += ["", "Fault levels where the trained controller reached fewer goals: " + "; ".join(short) + "."]
    return "\n".join(lines)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="train.py run directories (one per seed)")
    ap.add_argument("-o", "--out", default=None,
                    help="where to write learning.json / .md (default: a new folder runs/learning/<date>_<time>)")
    ap.add_argument("--escape", action=argparse.BooleanOptionalAction, default=True,
                    help="fly behind runtime.TrapEscape, as python train.py flies it (default; --no-escape: without)")
    ap.add_argument("--draws", type=int, default=3, help="flights of each disturbed scenario (default 3)")
    ap.add_argument("--noise-every-reading", action="store_true",
                    help="sonar noise on beams without an echo too, as training draws it (default: echoes only)")
    args = ap.parse_args(argv)
    try:
        for warning in report.check_runs(args.runs):
            print(warning, file=sys.stderr)
    except ValueError as err:
        ap.error(str(err))
    out = Path(args.out) if args.out else new_run_dir("runs/learning")

    t0 = time.perf_counter()
    with Background() as background:  # the expert's flights on the second core
        results = [compare(r, escape=args.escape, draws=args.draws, noise_every_reading=args.noise_every_reading,
                           background=background) for r in args.runs]
    report.write(out, "learning", {"results": results}, table(results), t0)
    return {"results": results}


if __name__ == "__main__":
    main()
