"""Trajectories in the horizontal (x-y) and vertical (x-z) projection with the obstacles drawn (paper Fig. 7)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fnn_torch.viz import OUTCOME_MARKERS, drawing_order, require_matplotlib, style


def draw_obstacles(ax, env, plane: str, at: float) -> None:
    """Draw the obstacles of ``env`` cut or projected onto ``plane`` ("horizontal": x-y, "vertical": x-z)."""
    from matplotlib.patches import Circle, Rectangle

    from fnn_torch.sim.world import Box, Cylinder, Sphere

    style = {"facecolor": "0.75", "edgecolor": "0.3", "lw": 0.8}
    for ob in env.obstacles:
        if isinstance(ob, Box):
            j = 1 if plane == "horizontal" else 2
            ax.add_patch(Rectangle((ob.lo[0], ob.lo[j]), ob.hi[0] - ob.lo[0], ob.hi[j] - ob.lo[j], **style))
        elif isinstance(ob, Cylinder):
            if plane == "horizontal":
                ax.add_patch(Circle((ob.x, ob.y), ob.radius, **style))
            else:
                ax.add_patch(Rectangle((ob.x - ob.radius, ob.z_min), 2 * ob.radius, ob.z_max - ob.z_min, **style))
        elif isinstance(ob, Sphere):
            c = ob.center
            ax.add_patch(Circle((c[0], c[1] if plane == "horizontal" else c[2]), ob.radius, **style))
    if env.seabed is not None and plane == "vertical":
        x = np.linspace(*ax.get_xlim(), 400)
        z = env.seabed.height(x, np.full_like(x, at))
        ax.fill_between(x, np.minimum(z.min(), ax.get_ylim()[0]), z, color="tan", alpha=0.7, lw=0)


def plot_trajectories(runs: dict, index: int, path: str | Path, title: str | None = None) -> Path:
    """Save one figure: episode ``index`` of every run (``{label: EpisodeBatch}``) in both projections.

    Dots mark each control period, so their spacing shows the speed as in the paper's Fig. 7. The end of
    each trajectory is marked by its outcome (o goal, X collision, square timeout), also in the legend, which
    serves both panels. A projection in which every trajectory stays on one line (the horizontal view of a
    flight held in the vertical plane) says so: the lines there lie on top of each other.
    """
    from matplotlib.lines import Line2D

    plt = require_matplotlib()
    first = next(iter(runs.values()))
    scenario = first.scenarios[index]
    lo, hi = scenario.bounds_lo, scenario.bounds_hi
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for ax, plane, j, label in ((axes[0], "horizontal", 1, "y (m)"), (axes[1], "vertical", 2, "z (m)")):
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[j], hi[j])
        draw_obstacles(ax, scenario.env, plane, scenario.start[1])
        line = np.array(scenario.track)
        ax.plot(line[:, 0], line[:, j], "--", color="0.45", lw=0.9, label="planned line", zorder=1)
        handles, spans = [], []
        for k, name in enumerate(drawing_order(runs)):
            batch, st = runs[name], style(name, k)
            traj, end = batch.trajectory(index), batch.outcome(index)
            marker = OUTCOME_MARKERS[end.split(",")[0]]
            ax.plot(traj[:, 0], traj[:, j], ".-", ms=2.5, **st)
            ax.plot(traj[-1, 0], traj[-1, j], marker, ms=7, mec="k", mew=0.6, color=st["color"],
                    zorder=st["zorder"] + 1)
            handles.append(Line2D([], [], color=st["color"], lw=st["lw"], marker=marker, ms=7, mec="k", mew=0.6,
                                  label=f"{name}: {end}"))
            spans.append(float(np.ptp(traj[:, j])))
        if spans and max(spans) < 1e-6:
            ax.text(0.5, 0.04, f"every trajectory on {label.split()[0]} = {traj[0, j]:g} m: the lines lie on top of "
                    "each other", transform=ax.transAxes, ha="center", fontsize=8, color="0.3")
        if plane == "horizontal":
            legend = [Line2D([], [], ls="--", color="0.45", lw=0.9, label="planned line"), *handles,
                      Line2D([], [], ls="none", marker="^", color="k", ms=7, label="start"),
                      Line2D([], [], ls="none", marker="*", color="k", ms=10, label="goal")]
        ax.plot(scenario.start[0], scenario.start[j], "k^", ms=7, label="start", zorder=7)
        ax.plot(scenario.goal[0], scenario.goal[j], "k*", ms=10, label="goal", zorder=7)
        ax.set_xlabel("x (m)")
        ax.set_ylabel(label)
        ax.set_title(f"{plane} projection")
        ax.set_aspect("equal", adjustable="box")
    fig.suptitle(title or scenario.name)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.legend(handles=legend, loc="lower center", ncol=min(len(legend), 5), fontsize=8, frameon=False)
    return save_figure(fig, path)


def save_figure(fig, path: str | Path) -> Path:
    """Write a figure atomically (temp file + rename) and close it."""
    import os

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    fig.savefig(tmp, dpi=120, format=path.suffix.lstrip(".") or "png")
    os.replace(tmp, path)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
