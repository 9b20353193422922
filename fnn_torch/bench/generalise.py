"""Does learning carry to kinds of world it never flew? Trained against expert on every world family.

    python -m fnn_torch.bench.generalise runs/<seed 0 run> runs/<seed 1 run> ... [--worlds 20] [--draws 1] [-o out_dir]
    python -m fnn_torch.bench.generalise --leave-out [FAMILY ...] [--seeds 0 1 2] [--jobs 2] -o out_dir
    python -m fnn_torch.bench.generalise --sweep out_dir/leave_out     # judge a finished leave-one-out sweep

For every family of ``sim.families`` (tagged in the table as held out when the runs never trained on it) it
draws ``--worlds`` fresh worlds (a seed stream no training, validation or suite set uses) and flies each calm
and ``--draws`` times disturbed by the combined fault (1 m sonar noise, 10 % dropouts, a 0.3 m/s current
across the track, head-on in the vertical plane; each flight draws its own sonar faults), with each run's
``controller.onnx`` and ``expert.onnx`` behind the 2-period ``SonarHold`` and the ``TrapEscape``, as
``evaluate`` does, on the same seeds, on the kinematic vehicle with the limits and the sonar range the
controller file states. Per family and run: goals, collisions, timeouts, the mean time to goal on the flights
both reach, and the 5th percentile of the minimum clearance; then mean and spread over the runs. Writes
``generalise.json`` and ``generalise.md``.

``--leave-out`` trains first: one ``train.py`` multirun (``bench.leave_out``) over ``--seeds`` with each
family held out of the training and the validation worlds in turn (every family the default run trains on
when none is named), then flies each run's held-out family the same way, and tables it per family over the
seeds, with whether the trained controller's mean collisions are at most the expert's and its mean goals at
least the expert's.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from fnn_torch.bench import leave_out, report
from fnn_torch.io import new_run_dir

SEED = 31_000_007  # the families' worlds here: apart from every training, validation and suite seed


def family_flights(name: str, worlds: int, draws: int = 1, seed: int = SEED) -> list:
    """``worlds`` fresh worlds of family ``name``, calm, then each disturbed by the combined fault ``draws``
    times (each flight draws its own sonar faults: ``bench.learning.with_draws``)."""
    from fnn_torch.bench.learning import with_draws
    from fnn_torch.faults import COMBINED, disturbance
    from fnn_torch.sim.families import draw

    calm = draw(name, seed, worlds)
    return with_draws(calm + [dataclasses.replace(s, name=f"{s.name}+disturbed", disturbance=disturbance(s, **COMBINED))
                              for s in calm], draws)


def outcomes(batch, reached_by_both=None, range_m: float = 50.0) -> dict:
    """Goals, collisions, timeouts, the mean time to goal on ``reached_by_both`` (default: the flights that
    reached) and the 5th percentile of the minimum clearance (capped at the sonar range)."""
    m = batch.metrics
    reached = m["reached"].astype(bool)
    both = reached if reached_by_both is None else reached_by_both
    t = batch.n_steps[both] * batch.dt_s
    return {"flights": len(reached), "goals": int(reached.sum()), "collisions": int(m["collided"].sum()),
            "timeouts": int(m["timeout"].sum()), "mean_time_s": float(t.mean()) if len(t) else None,
            "p5_clearance_m": float(np.percentile(np.minimum(m["min_clearance_m"], range_m), 5))}


def compare_run(run_dir: str | Path, worlds: int, families=None, draws: int = 1) -> dict:
    """Per family: the run's shipped controller and its expert rules on the same flights and seeds."""
    from fnn_torch.evaluate import metadata_vehicle
    from fnn_torch.runtime import OnnxController, flown
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.sim.families import FAMILIES
    from fnn_torch.sim.sonar import SonarConfig

    run_dir = Path(run_dir)
    files = {name: OnnxController.load(run_dir / f"{name}.onnx") for name in ("controller", "expert")}
    stacks = {name: flown(f) for name, f in files.items()}
    meta = files["controller"].metadata  # the kinematic vehicle with the limits and the sonar the file states
    vehicle, sonar = metadata_vehicle(meta), SonarConfig(range_m=meta.sonar_range_m)
    out = {}
    for fam in families or FAMILIES:
        flights = family_flights(fam, worlds, draws)
        batches = {name: run_episodes(flights, c, vehicle, sonar, seed=SEED, path_ratio=False)
                   for name, c in stacks.items()}
        both = batches["controller"].metrics["reached"].astype(bool) & batches["expert"].metrics["reached"].astype(bool)
        out[fam] = {name: outcomes(b, both, sonar.range_m) for name, b in batches.items()}
    return {"run": str(run_dir), "trained_on": leave_out.run_families(run_dir), "families": out}


def collect(sweep_dir: Path, worlds: int, draws: int = 1) -> list[dict]:
    """Per job of a leave-one-out sweep (``leave_out.jobs_of``): its held-out families' fresh worlds flown with
    its shipped controller and its expert rules."""
    return [{"seed": job["seed"], "hold_out": job["hold_out"], "run": str(job["run"]),
             "families": compare_run(job["run"], worlds, job["hold_out"], draws)["families"]}
            for job in leave_out.jobs_of(sweep_dir)]


def never_trained(results: list[dict]) -> dict:
    """``leave_out.verdicts`` of the families that runs of ``results`` never trained on, over those runs: the
    same line as a held-out family's (mean collisions at most the expert's, mean goals at least the expert's)."""
    return leave_out.verdicts([{"hold_out": [f for f in r["families"] if f not in r["trained_on"]],
                                "families": r["families"]} for r in results])


def table(results: list[dict]) -> str:
    """Per family: trained against expert over the runs; "held out" when no run trained on it ("k of n" when
    some did), and then whether the line is met over the runs that never trained on it."""
    from fnn_torch.sim.families import FAMILIES

    lines = ["| family | demands | held out | flights | goals: trained | expert | collisions: trained | expert "
             "| timeouts: trained | expert | mean time to goal, s: trained | expert | p5 clearance, m: trained "
             "| expert | line met |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    verdicts = never_trained(results)
    for fam in results[0]["families"]:
        cells = []
        for what in ("goals", "collisions", "timeouts", "mean_time_s", "p5_clearance_m"):
            for who in ("controller", "expert"):
                vals = [r["families"][fam][who][what] for r in results]
                cells.append(report.spread([None if v is None else round(v, 1) for v in vals]))
        flights = results[0]["families"][fam]["expert"]["flights"]
        held = sum(fam not in r["trained_on"] for r in results)
        held = "yes" if held == len(results) else "no" if held == 0 else f"{held} of {len(results)}"
        met = "" if fam not in verdicts else "yes" if verdicts[fam]["met"] else "**no**"
        lines.append(f"| {fam} | {', '.join(FAMILIES[fam].demands)} | {held} | "
                     f"{flights} | " + " | ".join(cells) + f" | {met} |")
    return "\n".join(lines)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="*", help="train.py run directories (one per seed)")
    ap.add_argument("--worlds", type=int, default=20, help="fresh worlds per family, each flown calm and "
                                                           "disturbed (default 20)")
    ap.add_argument("--draws", type=int, default=1, help="fault draws of each disturbed world (default 1)")
    ap.add_argument("--families", nargs="+", default=None, help="only these families (default: all)")
    ap.add_argument("--leave-out", nargs="*", default=None, metavar="FAMILY",
                    help="train with each of these families held out, then fly it (none named: every family the "
                         "default run trains on)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="seeds of the leave-out runs")
    ap.add_argument("--launcher", default="joblib", help="Hydra launcher of the leave-out runs (default joblib)")
    ap.add_argument("--jobs", type=int, default=None, help="joblib: runs at a time (default: the launcher's)")
    ap.add_argument("--override", action="append", default=[], help="a train.py override for the leave-out runs "
                                                                    "(repeatable)")
    ap.add_argument("--sweep", default=None, help="judge this finished leave-out sweep directory instead")
    ap.add_argument("-o", "--out", default=None, help="where to write generalise.json / .md (default: a new folder "
                                                         "runs/generalise/<date>_<time>)")
    args = ap.parse_args(argv)
    from fnn_torch.sim.families import FAMILIES

    if args.worlds < 1:
        ap.error(f"--worlds must be >= 1, got {args.worlds}")
    unknown = [f for f in (args.families or []) + (args.leave_out or []) if f not in FAMILIES]
    if unknown:
        ap.error(f"unknown families {unknown}; the families are {sorted(FAMILIES)}")
    if not args.runs and args.leave_out is None and args.sweep is None:
        ap.error("give run directories, --leave-out or --sweep")
    if args.leave_out is not None and not args.out:
        ap.error("--leave-out needs -o: the directory its runs and tables go to")
    missing = [str(Path(r) / f) for r in args.runs for f in ("controller.onnx", "expert.onnx")
               if not (Path(r) / f).is_file()]
    if missing:
        ap.error(f"not a train.py run (missing {', '.join(missing)})")
    try:
        for warning in report.check_runs(args.runs):
            print(warning, file=sys.stderr)
    except ValueError as err:
        ap.error(str(err))
    t0 = time.perf_counter()
    out = Path(args.out or args.sweep or new_run_dir("runs/generalise"))
    payload, text = {"worlds": args.worlds, "draws": args.draws, "seed": SEED}, []
    if args.runs:
        results = [compare_run(r, args.worlds, args.families, args.draws) for r in args.runs]
        payload["results"] = results
        payload["never_trained_verdicts"] = never_trained(results)
        text.append(table(results))
    if args.leave_out is not None or args.sweep:
        sweep = Path(args.sweep) if args.sweep else out / "leave_out"
        if args.sweep is None:
            held = args.leave_out or leave_out.trained_families(args.override)
            payload["leave_out_command"] = leave_out.sweep_command(held, args.seeds, sweep, args.launcher, args.jobs,
                                                                   args.override)
            try:
                leave_out.launch(held, args.seeds, sweep, args.launcher, args.jobs, args.override)
            except (FileExistsError, FileNotFoundError, RuntimeError) as err:
                ap.exit(2, f"{ap.prog}: error: {err}\n")
            payload["leave_out_train_s"] = time.perf_counter() - t0
        rows = collect(sweep, args.worlds, args.draws)
        payload.update(leave_out=rows, leave_out_verdicts=leave_out.verdicts(rows), sweep=str(sweep))
        text.append(leave_out.table(rows))
    report.write(out, "generalise", payload, "\n\n".join(text), t0)
    return payload


if __name__ == "__main__":
    main()
