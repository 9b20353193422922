"""Fault sweeps: success and collision rates of controllers against one fault at a time, and combined.

Faults: sonar noise sigma, dropouts, spurious short echoes, ocean current across the track (head-on in the
vertical plane, where the heading is held; the Doppler log reads the velocity over ground without fault), one
period of control latency, the combination (with the log's noise and losses of bottom lock, ``DVL_FAULTS``),
and (with ``plants``) plant mismatch: another vehicle flies the controller's commands while the controller
keeps its own limits. Flown on the suite's calm non-trap scenarios.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from fnn_torch.background import offloads
from fnn_torch.io import atomic_write_json, atomic_write_text
from fnn_torch.progress import Stepped, bar, max_periods
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.plant import Kinematic, Lagged, make_plant
from fnn_torch.sim.scenarios import DVL_FAULTS, Disturbance, Scenario, suite
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams

LEVELS = {
    "noise_std_m": (0.0, 0.5, 1.0, 2.0),
    "dropout_prob": (0.0, 0.1, 0.2, 0.3),
    "spurious_prob": (0.0, 0.02, 0.05),
    "current_mps": (0.0, 0.1, 0.3, 0.5),
    "latency_steps": (0, 1),
}
COMBINED = {"noise_std_m": 1.0, "dropout_prob": 0.1, "current_mps": 0.3, **DVL_FAULTS}  # the robustness target
#: plant mismatch: a REMUS 100 (fnn_torch.sim.remus), a first-order lag on the turn and pitch rates, half the
#: acceleration the controller's envelope assumes
PLANTS = ("remus100", "lag 0.5 s", "lag 1 s", "lag 2 s", "accel x0.5")


def mismatched_plant(label: str, vehicle: VehicleParams):
    """The plant of a ``PLANTS`` label, flying commands of a controller made for ``vehicle``."""
    if label == "remus100":
        return make_plant(vehicle.replace(dynamics="remus100"))
    if label.startswith("lag ") and label.endswith(" s"):
        return Lagged(vehicle, float(label[4:-2]))
    if label == "accel x0.5":
        return Kinematic(vehicle.replace(max_accel_mps2=vehicle.max_accel_mps2 / 2))
    raise ValueError(f"unknown plant mismatch {label!r}; known: {', '.join(PLANTS)}")


def disturbance(s: Scenario, noise_std_m=0.0, dropout_prob=0.0, spurious_prob=0.0, current_mps=0.0,
                velocity_noise_mps=0.0, bottom_lock_loss_prob=0.0) -> Disturbance:
    current = (-current_mps, 0.0, 0.0) if s.plane == "vertical" else (0.0, current_mps, 0.0)
    return Disturbance(noise_std_m=noise_std_m, dropout_prob=dropout_prob, spurious_prob=spurious_prob,
                       current_mps=current, velocity_noise_mps=velocity_noise_mps,
                       bottom_lock_loss_prob=bottom_lock_loss_prob)


def fault_sweep(controllers: dict, scenarios: list[Scenario] | None = None, vehicle: VehicleParams | None = None,
                sonar: SonarConfig | None = None, seed: int = 0, levels: dict | None = None,
                repeats: int = 1, guidance=None, plants=(), background=None) -> list[dict]:
    """Rows {controller, fault, level, success, collision, timeout, episodes, missed}, one per fault level;
    ``missed`` names each flight of the row that did not reach its goal and how it ended
    (``"clutter_3|combined=...: collision"``, a flight flown ``repeats`` times named once per miss).

    ``repeats`` flies every scenario that many times per level, each with its own fault draws; ``guidance``
    (a ``track.Guidance``) is how every flight gets its target angles (default: the paper's); ``plants``
    (labels of ``PLANTS``) adds one row of fault "plant" per mismatched plant, flown fault-free.
    ``background`` (a ``fnn_torch.background.Background``) sweeps every second controller meanwhile (an ONNX
    controller travels as its file's bytes); the rows are the same.
    """
    if int(repeats) != repeats or repeats < 1:
        raise ValueError(f"fault_sweep: repeats must be an integer >= 1, got {repeats!r}")
    vehicle, sonar = vehicle or VehicleParams(), sonar or SonarConfig()
    base = [s for s in (scenarios or [s for s in suite(disturbed=False) if not s.trap]) for _ in range(repeats)]
    levels = levels or LEVELS
    settings = [(f, lv) for f, lvs in levels.items() if f != "latency_steps" for lv in lvs]
    settings.append(("combined", "noise 1 m + 10 % dropout + 0.3 m/s + log 0.05 m/s, 10 % unlocked"))
    batch, tags = [], []
    for fault, level in settings:
        kw = COMBINED if fault == "combined" else {fault: level}
        for s in base:
            batch.append(replace(s, name=f"{s.name}|{fault}={level}", disturbance=disturbance(s, **kw)))
            tags.append((fault, level))
    # a fault-free level of the sweep is the same flight as latency 0 (no draw touches it): not flown twice
    clean = next(((f, lv) for f, lv in settings if f != "combined" and not lv), None)
    latencies = [lat for lat in levels.get("latency_steps", ()) if lat or clean is None]
    for label in plants:
        mismatched_plant(label, vehicle)  # an unknown label fails before any flight
    jobs = (batch, tags, base, clean, latencies, levels, plants, vehicle, sonar, seed, guidance)
    names = list(controllers)
    there = {name: background.submit(sweep_one, name, controllers[name], *jobs, False)
             for name in names[1::2]} if offloads(background) else {}  # every second controller, meanwhile
    here = {name: sweep_one(name, controllers[name], *jobs) for name in names if name not in there}
    return [row for name in names for row in (here[name] if name in here else there[name].result())]


def sweep_one(name, ctrl, batch, tags, base, clean, latencies, levels, plants, vehicle, sonar, seed, guidance,
              progress_bar: bool = True) -> list[dict]:
    """``fault_sweep``'s rows of one controller (a module-level function, so a ``Background`` can run it)."""
    periods = max_periods(base, vehicle.dt_s)
    with bar(periods * (1 + len(latencies) + len(plants)), f"fault sweep {name}", unit="period",
             draw=progress_bar) as progress:
        ctrl = Stepped(ctrl, progress)
        runs = [(run_episodes(batch, ctrl, vehicle, sonar, seed=seed, guidance=guidance).metrics, tags,
                 [s.name for s in batch])]
        for lat in levels.get("latency_steps", ()):
            names = [f"{s.name}|latency_steps={lat}" for s in base]
            if lat == 0 and clean is not None:  # the clean level's flights: base, in order
                sel = np.array([t == clean for t in tags])
                runs.append(({k: v[sel] for k, v in runs[0][0].items()}, [("latency_steps", 0)] * len(base),
                             names))
                continue
            runs.append((run_episodes(base, ctrl, vehicle, sonar, seed=seed, latency_steps=lat,
                                      guidance=guidance).metrics, [("latency_steps", lat)] * len(base), names))
        for label in plants:
            flown = run_episodes(base, ctrl, vehicle, sonar, seed=seed, guidance=guidance,
                                 plant=mismatched_plant(label, vehicle))
            runs.append((flown.metrics, [("plant", label)] * len(base), [f"{s.name}|plant={label}" for s in base]))
    rows = []
    for m, tg, flight in runs:
        tg = np.array([f"{f}\0{lv}" for f, lv in tg])
        for key in dict.fromkeys(tg):
            sel = tg == key
            fault, level = key.split("\0")
            rows.append({"controller": name, "fault": fault, "level": level, "episodes": int(sel.sum()),
                         "success": float(m["reached"][sel].mean()), "collision": float(m["collided"][sel].mean()),
                         "timeout": float(m["timeout"][sel].mean()), "missed": missed(flight, m, sel)})
    return rows


def missed(names, metrics: dict, among=None) -> list[str]:
    """``"<name>: collision"`` or ``": timeout"`` for each flight (of ``among``, a mask) that did not reach its
    goal, ``names`` and ``metrics`` (``run_episodes``' reached and collided) in the batch's order."""
    lost = ~metrics["reached"] if among is None else among & ~metrics["reached"]
    return [f"{names[i]}: {'collision' if metrics['collided'][i] else 'timeout'}" for i in np.flatnonzero(lost)]


def write_report(rows: list[dict], out_dir: str | Path, plots: bool = True) -> Path:
    """faults.json, faults.md (a table) and faults.png (success and collision against each fault level)."""
    out = Path(out_dir)
    atomic_write_json(out / "faults.json", rows)
    lines = ["| controller | fault | level | success | collision | timeout |", "|---|---|---|---:|---:|---:|"]
    lines += [f"| {r['controller']} | {r['fault']} | {r['level']} | {r['success']:.2f} | {r['collision']:.2f} | "
              f"{r['timeout']:.2f} |" for r in rows]
    path = atomic_write_text(out / "faults.md", "\n".join(lines) + "\n")
    if plots:
        from fnn_torch.viz import require_matplotlib
        from fnn_torch.viz.trajectories import save_figure

        plt = require_matplotlib()
        faults = [f for f in dict.fromkeys(r["fault"] for r in rows) if f not in ("combined", "plant")]
        fig, axes = plt.subplots(2, len(faults), figsize=(3.3 * len(faults), 5.5), squeeze=False)
        for j, fault in enumerate(faults):
            for k, name in enumerate(dict.fromkeys(r["controller"] for r in rows)):
                mine = [r for r in rows if r["fault"] == fault and r["controller"] == name]
                x = [float(r["level"]) for r in mine]
                style = {"marker": "os^D"[k % 4], "linestyle": ("-", "--", ":", "-.")[k % 4], "label": name,
                         "alpha": 0.85}
                axes[0, j].plot(x, [r["success"] for r in mine], **style)
                axes[1, j].plot(x, [r["collision"] for r in mine], **style)
            axes[0, j].set_title(fault)
            axes[1, j].set_xlabel(fault)
            axes[0, j].set_ylim(-0.05, 1.05)
            axes[1, j].set_ylim(-0.05, 1.05)
        axes[0, 0].set_ylabel("success rate")
        axes[1, 0].set_ylabel("collision rate")
        axes[0, 0].legend(fontsize=8)
        fig.tight_layout()
        save_figure(fig, out / "faults.png")
    return path
