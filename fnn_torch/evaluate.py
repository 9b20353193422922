"""Closed-loop evaluation: fly controllers and the reference baselines through scenarios; metrics and figures.

Works with any controller of the closed-loop signature (numpy only here; figures need matplotlib).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fnn_torch.background import offloads
from fnn_torch.io import atomic_write_json, atomic_write_text
from fnn_torch.progress import Stepped, bar, max_periods
from fnn_torch.sim.controllers import PotentialField, StraightToGoal, Teacher
from fnn_torch.sim.episode import STALL_PERIODS, STALL_SPEED_MPS, EpisodeBatch, outcome_text, run_episodes
from fnn_torch.sim.scenarios import Scenario
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams
from fnn_torch.spec import DYNAMICS
from fnn_torch.track import GUIDANCE, Guidance

MAX_FIGURES = 12


def reference_controllers(vehicle: VehicleParams, sonar: SonarConfig) -> dict:
    """The reference controllers by name."""
    return {"straight": StraightToGoal(vehicle, sonar), "apf": PotentialField(vehicle, sonar),
            "teacher": Teacher(vehicle, sonar)}


def evaluate_controllers(controllers: dict, scenarios: list[Scenario], out_dir: str | Path,
                         vehicle: VehicleParams | None = None, sonar: SonarConfig | None = None, seed: int = 0,
                         plots: bool = True, baselines: bool = True, guidance: Guidance | None = None,
                         background=None) -> dict:
    """Fly every controller (plus the baselines) in every scenario; write metrics.json, table.md, figures.

    ``guidance`` turns each scenario's track into target angles (default: the paper's, ``Guidance()``).
    ``background`` (a ``fnn_torch.background.Background``) flies the baselines and draws half the trajectory
    figures meanwhile; the flights and figures are the same.

    Returns ``{controller: summary}`` (success, collision and timeout rates, ...).
    """
    vehicle, sonar = vehicle or VehicleParams(), sonar or SonarConfig()
    out_dir = Path(out_dir)
    baseline = reference_controllers(vehicle, sonar) if baselines else {}
    later = {name: background.submit(fly, scenarios, ctrl, vehicle, sonar, seed, guidance)
             for name, ctrl in baseline.items()} if offloads(background) else {}
    runs = {}
    for name, ctrl in (controllers | baseline).items():
        if name in later:
            continue
        with bar(max_periods(scenarios, vehicle.dt_s), f"evaluate {name}", unit="period") as progress:
            runs[name] = fly(scenarios, Stepped(ctrl, progress), vehicle, sonar, seed, guidance)
    runs = {name: runs[name] if name in runs else later[name].result() for name in controllers | baseline}
    metrics = {name: {"summary": b.summary(),
                      "episodes": {s.name: {k: v[i] for k, v in b.metrics.items()}
                                   for i, s in enumerate(b.scenarios)}}
               for name, b in runs.items()}
    atomic_write_json(out_dir / "metrics.json", metrics)
    atomic_write_text(out_dir / "table.md", "# Closed-loop evaluation\n\n" + suite_table(runs) + "\n\n" + "\n\n".join(
        f"## {name}\n\n{b.table()}" for name, b in runs.items()) + "\n")
    if plots:
        paper_figures(runs, out_dir, controllers, background)
    return {name: m["summary"] for name, m in metrics.items()}


def fly(scenarios, controller, vehicle, sonar, seed, guidance) -> EpisodeBatch:
    """One controller through the scenarios (``run_episodes``); a module-level function, for a ``Background``."""
    return run_episodes(scenarios, controller, vehicle, sonar, seed=seed, guidance=guidance)


def paper_figures(runs: dict, out_dir: Path, controllers: dict, background=None) -> None:
    """Trajectories (Fig. 7), V/P and V/H against time (Figs. 8-11), 3-D, and control surfaces; with an
    enabled ``background``, every second trajectory figure is drawn there meanwhile."""
    from fnn_torch.viz.paper import plot_3d, plot_control_surfaces, plot_time_series

    scenarios = next(iter(runs.values())).scenarios
    figures = list(enumerate(s.name for s in scenarios[:MAX_FIGURES]))
    there = None
    if offloads(background) and len(figures) > 1:
        there = background.submit(trajectory_figures, runs, figures[1::2], out_dir)
        figures = figures[::2]
    trajectory_figures(runs, figures, out_dir)
    names = [s.name for s in scenarios]
    shown = {k: v for k, v in runs.items() if k != "straight"}
    if "paper_vertical" in names:
        plot_time_series(shown, names.index("paper_vertical"), "P", out_dir / "fig8_9_vertical_V_P.png",
                         "vertical plane: speed V and pitch angle against time (Figs. 8-9)")
    if "paper_horizontal" in names:
        plot_time_series(shown, names.index("paper_horizontal"), "H", out_dir / "fig10_11_horizontal_V_H.png",
                         "horizontal plane: speed V and heading angle against time (Figs. 10-11)")
    if "paper_free" in names:
        plot_3d(shown, names.index("paper_free"), out_dir / "trajectory_3d_paper_free.png")
    for name, ctrl in controllers.items():  # the stateless map: a SonarHold would carry echoes across panels
        plot_control_surfaces(getattr(ctrl, "unwrapped", ctrl), out_dir / f"control_surfaces_{name}.png")
    if there is not None:
        there.result()


def trajectory_figures(runs: dict, shown: list[tuple[int, str]], out_dir: Path) -> None:
    """Fig. 7 for each (index, name) of ``shown``: ``trajectory_<index>_<name>.png``."""
    from fnn_torch.viz.trajectories import plot_trajectories

    for i, name in shown:
        plot_trajectories(runs, i, out_dir / f"trajectory_{i:02d}_{name}.png")


def vehicle_figures(controller, vehicle: VehicleParams, sonar: SonarConfig, out_dir: Path,
                    guidance: Guidance | None = None) -> list[Path]:
    """The paper's Figs. 7-11 of ``controller`` on ``vehicle`` (a REMUS 100) next to the kinematic vehicle with
    the same limits, and its fin angles and shaft speed against time, in both paper planes."""
    from fnn_torch.sim.scenarios import make_scenarios
    from fnn_torch.viz.paper import plot_actuators, plot_time_series
    from fnn_torch.viz.trajectories import plot_trajectories

    scenarios = make_scenarios("paper_horizontal") + make_scenarios("paper_vertical")
    kinematic = vehicle.replace(dynamics="kinematic", hull=None)
    runs = {name: run_episodes(scenarios, controller, v, sonar, guidance=guidance)
            for name, v in ((vehicle.dynamics, vehicle), ("kinematic", kinematic))}
    written = []
    for i, (s, angle) in enumerate(zip(scenarios, ("H", "P"), strict=True)):
        written.append(plot_trajectories(runs, i, out_dir / f"vehicles_{s.name}.png",
                                         f"{s.name}: the same controller on both vehicles"))
        what = "heading" if angle == "H" else "pitch"
        written.append(plot_time_series(runs, i, angle, out_dir / f"vehicles_{s.name}_V_{angle}.png",
                                        f"{s.name}: speed and {what} angle on both vehicles"))
        written.append(plot_actuators(runs, i, out_dir / f"actuators_{s.name}.png",
                                      f"{s.name}: fins and shaft of the {vehicle.dynamics}"))
    return written


def metadata_vehicle(m, dynamics: str = "kinematic") -> VehicleParams:
    """The vehicle a controller file states (its ``ControllerMetadata``), flown as ``dynamics``."""
    return VehicleParams(max_speed_mps=m.max_speed_mps, max_accel_mps2=m.max_accel_mps2,
                         brake_mps2=m.max_brake_mps2, min_steerage_mps=m.steerage_mps,
                         max_heading_rate_dps=m.max_heading_change_deg / m.control_period_s,
                         max_pitch_rate_dps=m.max_pitch_change_deg / m.control_period_s,
                         max_pitch_deg=m.max_pitch_deg, length_m=m.vehicle_length_m, dt_s=m.control_period_s,
                         dynamics=dynamics)


def add_scenario_argument(ap, default: str) -> None:
    """``--scenario NAME`` for a CLI: a name of ``scenarios.SCENARIOS``, all of them listed in ``--help``."""
    from fnn_torch.sim.scenarios import SCENARIOS

    ap.add_argument("--scenario", default=default, choices=sorted(SCENARIOS), metavar="NAME",
                    help=f"what to fly (default: {default}), one of: {', '.join(sorted(SCENARIOS))}")


def main(argv=None) -> None:
    """``python -m fnn_torch.evaluate <controller.onnx> [--expert expert.onnx] [--scenario suite] [--out DIR]``."""
    import argparse

    from fnn_torch.background import Background
    from fnn_torch.io import new_run_dir
    from fnn_torch.runtime import OnnxController, flown
    from fnn_torch.sim.scenarios import make_scenarios

    ap = argparse.ArgumentParser(description="Fly an ONNX controller through scenarios next to the baselines.")
    ap.add_argument("onnx", help="a controller.onnx (contract fnn_torch.controller/5, /4, /3, /2 or /1)")
    ap.add_argument("--expert", help="another ONNX controller to fly alongside (e.g. the run's expert.onnx)")
    add_scenario_argument(ap, "suite")
    ap.add_argument("--out", default="runs/eval", help="parent folder; a new dated folder is made inside "
                    "(default: runs/eval/<date>/<time>/)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3, metavar="K",
                    help="with --faults: fly each scenario K times per fault level, each with its own draws")
    ap.add_argument("--hold", type=int, metavar="N",
                    help="hold a lost sonar echo for up to N control periods (runtime.SonarHold; 0 = off; default: "
                    "a contract-3 file's own hold, 2 for another file, as python train.py flies it)")
    ap.add_argument("--guidance", choices=GUIDANCE, default="point",
                    help="target angles: point (the paper's eq. 2-6 towards the next waypoint, default) or los "
                    "(line of sight along each scenario's track)")
    ap.add_argument("--lookahead", type=float, default=Guidance.lookahead_m, metavar="M",
                    help=f"with --guidance los: the lookahead distance in metres (default {Guidance.lookahead_m:g})")
    ap.add_argument("--escape", action=argparse.BooleanOptionalAction, default=True,
                    help="fly behind runtime.TrapEscape, as python train.py flies it (default): a vehicle hemmed in "
                    "or stopped in front of an obstacle follows its wall out; --no-escape flies without it")
    ap.add_argument("--velocity", action=argparse.BooleanOptionalAction, default=False,
                    help="give the controllers the Doppler log's velocity over ground: the drift correction "
                    "points the course, not the nose, at the goal (in a contract-4 or -5 file; numpy's DriftCorrection "
                    "in front of another). Default --no-velocity: as python train.py trains and flies them")
    ap.add_argument("--vehicle", choices=DYNAMICS, default="kinematic",
                    help="what flies the commands: kinematic (the rate-limited point, default) or remus100 (a 6-DOF "
                    "REMUS 100 with autopilots); the controller keeps the limits of its metadata")
    ap.add_argument("--brake", type=float, metavar="A",
                    help="fly a vehicle that brakes at A m/s^2 (default: the braking the file states): a file made for "
                    "another vehicle's braking, flown on this one")
    ap.add_argument("--steerage", type=float, metavar="V",
                    help="fly a vehicle that cannot turn or pitch below V m/s (default: the file's steerage speed)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--one-process", action="store_true",
                    help="fly everything in this process (default: the baselines, every second trajectory figure "
                    "and every second controller of the fault sweep in a second one; the same results)")
    ap.add_argument("--faults", action="store_true", help="also sweep sonar noise, dropouts, spurious echoes, "
                    "current, latency and plant mismatch (faults.md / faults.png)")
    ap.add_argument("--noise-every-reading", action="store_true",
                    help="sonar noise moves every reading, a beam without an echo too, as training draws it "
                    "(default: echoes only; a beam without a return reads the range: sonar.noise_without_echo)")
    args = ap.parse_args(argv)
    if args.hold is not None and args.hold < 0:
        ap.error(f"--hold must be >= 0 control periods, got {args.hold}")
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    try:
        guidance = Guidance(args.guidance, args.lookahead)
    except ValueError as err:
        ap.error(str(err))
    try:  # a user's mistake (missing file, not a controller) is one line, not a traceback
        ctrl = OnnxController.load(args.onnx)
        expert = OnnxController.load(args.expert) if args.expert else None
    except (FileNotFoundError, ValueError) as err:
        ap.exit(2, f"{ap.prog}: error: {err}\n")
    m = ctrl.metadata
    vehicle = metadata_vehicle(m, args.vehicle)
    changes = {k: v for k, v in (("brake_mps2", args.brake), ("min_steerage_mps", args.steerage)) if v is not None}
    if changes:  # another vehicle than the file's: plant mismatch in its braking or its steerage
        if args.vehicle != "kinematic":
            ap.error("--brake and --steerage change the kinematic vehicle; the remus100 brakes and steers as its "
                     "model does")
        try:
            vehicle = vehicle.replace(**changes)
        except ValueError as err:
            ap.error(str(err))
    sonar = SonarConfig(range_m=m.sonar_range_m, side_angle_deg=m.sonar_side_angle_deg,
                        noise_without_echo=args.noise_every_reading)
    raw = {"controller": ctrl} | ({"expert": expert} if expert else {})
    try:  # a contract-3 file holds its own hold: another --hold is refused in one line
        controllers = {name: flown(c, args.hold, args.escape, args.velocity) for name, c in raw.items()}
    except ValueError as err:
        ap.exit(2, f"{ap.prog}: error: {err}\n")
    scenarios = make_scenarios(args.scenario)  # a bad name fails here, before any folder is made
    out = new_run_dir(args.out)
    with Background(enabled=not args.one_process) as background:
        summary = evaluate_controllers(controllers, scenarios, out, vehicle, sonar, seed=args.seed,
                                       plots=not args.no_plots, guidance=guidance, background=background)
        for name, s in summary.items():
            print(f"{name:>9}: {outcome_text(s)}")
        if args.vehicle != "kinematic" and not args.no_plots:
            vehicle_figures(controllers["controller"], vehicle, sonar, out, guidance)
        if args.faults:
            from fnn_torch.faults import PLANTS, fault_sweep, write_report
            unheld = {"controller, no hold": ctrl} if args.hold != 0 and not ctrl.stateful else {}  # /3: inside
            references = {k: c for k, c in reference_controllers(vehicle, sonar).items() if k != "straight"}
            rows = fault_sweep(controllers | unheld | references, vehicle=vehicle,
                               sonar=sonar, seed=args.seed, repeats=args.repeats, guidance=guidance,
                               plants=PLANTS if args.vehicle == "kinematic" else (), background=background)
            print(f"fault sweep: {write_report(rows, out, plots=not args.no_plots)}")
    print(f"wrote {out}")



def suite_table(runs: dict[str, EpisodeBatch]) -> str:
    """Markdown: one row per controller with goal / collision / timeout counts."""
    rows = [f"| controller | episodes | goal | collision | timeout | stalled (< {STALL_SPEED_MPS:g} m/s for > "
            f"{STALL_PERIODS} periods) | mean min clearance m | mean path ratio | mean cross-track m | "
            f"mean depth error m |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, b in runs.items():
        m = b.metrics
        ratio = np.nanmean(m["path_ratio"]) if np.isfinite(m["path_ratio"]).any() else float("nan")
        counts = " | ".join(str(int(m[k].sum())) for k in ("reached", "collided", "timeout", "stalled"))
        rows.append(f"| {name} | {len(b.scenarios)} | {counts} | {np.mean(m['min_clearance_m']):.1f} | {ratio:.2f} | "
                    f"{np.mean(m['cross_track_m']):.1f} | {np.mean(m['depth_error_m']):.1f} |")
    return "\n".join(rows)


if __name__ == "__main__":
    main()
