"""The paper's result figures: V and P against time (Figs. 8-9), V and H against time (Figs. 10-11),
a 3-D trajectory, and control surfaces of the networks (e.g. H over S3 x T_H)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fnn_torch.sim.episode import reads_altitude
from fnn_torch.viz import drawing_order, require_matplotlib, style
from fnn_torch.viz.trajectories import save_figure


def plot_time_series(runs: dict, index: int, angle: str, path: str | Path, title: str = "") -> Path:
    """Speed V and the heading (``angle="H"``) or pitch (``"P"``) angle against time, one line per controller."""
    plt = require_matplotlib()
    fig, (ax_v, ax_a) = plt.subplots(1, 2, figsize=(11, 3.6))
    for k, name in enumerate(drawing_order(runs)):
        b, st = runs[name], style(name, k)
        n = b.n_steps[index]
        t = np.arange(n + 1) * b.dt_s
        ax_v.plot(t, b.speed[: n + 1, index], label=f"{name}: {b.outcome(index)}", **st)
        series = b.heading if angle == "H" else b.pitch
        ax_a.plot(t, np.rad2deg(series[: n + 1, index]), **st)
    ax_v.set_xlabel("time (s)")
    ax_v.set_ylabel("speed V (m/s)")
    ax_a.set_xlabel("time (s)")
    ax_a.set_ylabel("heading angle (deg)" if angle == "H" else "pitch angle (deg)")
    ax_v.legend(fontsize=8)
    fig.suptitle(title or runs[next(iter(runs))].scenarios[index].name)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_actuators(runs: dict, index: int, path: str | Path, title: str = "") -> Path:
    """Rudder and stern-plane angles and the shaft speed against time, one line per run that recorded them
    (``EpisodeBatch.actuators``: flights on the REMUS 100)."""
    plt = require_matplotlib()
    fig, (ax_r, ax_s, ax_n) = plt.subplots(1, 3, figsize=(14, 3.6))
    for k, name in enumerate(drawing_order(runs)):
        b, st = runs[name], style(name, k)
        if b.actuators is None:
            continue
        n = b.n_steps[index]
        t = np.arange(n + 1) * b.dt_s
        a = b.actuators[: n + 1, index]
        ax_r.plot(t, a[:, 0], label=f"{name}: {b.outcome(index)}", **st)
        ax_s.plot(t, a[:, 1], **st)
        ax_n.plot(t, a[:, 2], **st)
    for ax, label in ((ax_r, "rudder (deg, + turns to port)"), (ax_s, "stern planes (deg, + pitches down)"),
                      (ax_n, "shaft speed (rpm)")):
        ax.set_xlabel("time (s)")
        ax.set_ylabel(label)
    ax_r.legend(fontsize=8)
    fig.suptitle(title or runs[next(iter(runs))].scenarios[index].name)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_3d(runs: dict, index: int, path: str | Path) -> Path:
    """Trajectories of episode ``index`` in 3-D, obstacles as their bounding boxes' edges."""
    plt = require_matplotlib()
    from fnn_torch.sim.world import Box, Cylinder, Sphere

    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    scenario = runs[next(iter(runs))].scenarios[index]
    for ob in scenario.env.obstacles:
        if isinstance(ob, Box):
            lo, hi = np.array(ob.lo), np.array(ob.hi)
        elif isinstance(ob, Cylinder):
            lo = np.array([ob.x - ob.radius, ob.y - ob.radius, ob.z_min])
            hi = np.array([ob.x + ob.radius, ob.y + ob.radius, ob.z_max])
        elif isinstance(ob, Sphere):
            lo, hi = np.array(ob.center) - ob.radius, np.array(ob.center) + ob.radius
        else:  # pragma: no cover
            continue
        for a in range(3):  # the 12 edges of the box
            for b_ in (lo, hi):
                for c_ in (lo, hi):
                    p, q = lo.copy(), hi.copy()
                    others = [k for k in range(3) if k != a]
                    p[others[0]] = q[others[0]] = b_[others[0]]
                    p[others[1]] = q[others[1]] = c_[others[1]]
                    ax.plot(*zip(p, q, strict=True), color="0.5", lw=0.6)
    for k, name in enumerate(drawing_order(runs)):
        b, st = runs[name], style(name, k)
        traj = b.trajectory(index)
        ax.plot(traj[:, 0], traj[:, 1], traj[:, 2], label=f"{name}: {b.outcome(index)}", **st)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=8)
    ax.set_title(scenario.name)
    return save_figure(fig, path)


def plot_control_surfaces(controller, path: str | Path, range_m: float = 50.0, speed_mps: float = 4.0) -> Path:
    """Control surfaces of a closed-loop controller: H over (S3, T_H), P over (S3, T_V), V over (S3, S1).

    Other sonars read D (no echo), the speed is ``speed_mps`` and the altimeter (for a controller that reads
    it) reads D too, far above the altitude floor, so each panel shows one network's answer to one obstacle
    ahead.
    """
    plt = require_matplotlib()
    s3 = np.linspace(0.0, range_m, 60)
    ang = np.linspace(-90.0, 90.0, 61)
    g_s, g_a = np.meshgrid(s3, ang, indexing="ij")
    n = g_s.size
    panels = []
    for col, label, which in ((0, "H (deg)", 0), (1, "P (deg)", 1), (2, "V (m/s)", None)):
        sonar = np.full((n, 5), range_m, dtype=np.float32)
        sonar[:, 2] = g_s.ravel()
        target = np.zeros((n, 2), dtype=np.float32)
        if which is None:  # speed: S1 along the second axis instead of an angle
            sonar[:, 0] = np.interp(g_a.ravel(), [-90, 90], [0, range_m])
        else:
            target[:, which] = g_a.ravel()
        extra = (np.full((n, 1), range_m, dtype=np.float32),) if reads_altitude(controller) else ()
        if getattr(controller, "resets_alone", False):  # a stateful controller (a contract-3 file, a hold): each
            controller.reset()  # panel is a mission's first period, whatever an earlier panel left in its state
        out = np.asarray(controller(sonar, target, np.full((n, 1), speed_mps, dtype=np.float32), *extra))[:, col]
        panels.append((label, out.reshape(g_s.shape), "T_H (deg)" if which == 0 else "T_V (deg)" if which == 1
                       else "S1 (m)"))
    turn_top = max(max(float(np.abs(z).max()) for label, z, _ in panels if not label.startswith("V")), 1e-6)
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for ax, (label, z, ylab) in zip(axes, panels, strict=True):
        extent_y = (0, range_m) if ylab == "S1 (m)" else (-90, 90)
        if label.startswith("V"):  # a speed: sequential, from 0
            colours = {"cmap": "viridis", "vmin": 0.0}
        else:  # a turn: diverging, white at 0, one scale either way and for H and P alike (both degrees)
            colours = {"cmap": "coolwarm", "vmin": -turn_top, "vmax": turn_top}
        im = ax.imshow(z.T, origin="lower", aspect="auto", extent=(0, range_m, *extent_y), **colours)
        fig.colorbar(im, ax=ax, label=label)
        ax.set_xlabel("S3 forward range (m)")
        ax.set_ylabel(ylab)
        ax.set_title(label.split()[0])
    fig.suptitle(f"control surfaces (other sonars at D, speed {speed_mps:g} m/s)")
    fig.tight_layout()
    return save_figure(fig, path)
