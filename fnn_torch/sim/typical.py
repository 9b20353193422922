"""The typical kinds of world: the template situations of the paper's typical-environment training (an obstacle
ahead, beside, a wall, a corner, a gap, the vertical plane, a seabed ridge, open water), seeded and randomised,
each with many starts. Numpy only; ``data.typical`` labels them, ``sim.families`` registers each kind.
"""

from __future__ import annotations

import numpy as np

from fnn_torch.sim.scenarios import Disturbance, Scenario
from fnn_torch.sim.world import Box, Cylinder, Environment, Seabed, Sphere, World

KINDS = ("open", "ahead", "side", "wall", "corner", "gap", "vertical", "seabed")
_Y, _Z = 250.0, 200.0  # track of the template worlds, as in the paper's frame


def typical_world(kind: str, rng: np.random.Generator) -> tuple[Environment, str]:
    """One randomised environment of ``kind`` and its plane of motion; obstacles start ~60-140 m ahead."""
    x = rng.uniform(50.0, 110.0)
    if kind == "open":
        return Environment(), str(rng.choice(["horizontal", "vertical"]))
    if kind in ("ahead", "side"):
        off = rng.uniform(-20.0, 20.0) if kind == "ahead" else rng.choice([-1, 1]) * rng.uniform(20.0, 45.0)
        r = rng.uniform(8.0, 30.0)
        shape = rng.integers(3)
        if shape == 0:
            ob = Cylinder(x=x, y=_Y + off, radius=r, z_min=_Z - 80, z_max=_Z + 80)
        elif shape == 1:
            ob = Sphere((x, _Y + off, _Z), r)
        else:
            ob = Box((x - r, _Y + off - r, _Z - 80), (x + r, _Y + off + r, _Z + 80))
        return Environment(obstacles=(ob,)), "horizontal"
    if kind == "wall":
        lo, hi = _Y - rng.uniform(30.0, 120.0), _Y + rng.uniform(30.0, 120.0)
        return Environment(obstacles=(Box((x, lo, _Z - 80), (x + rng.uniform(5, 20), hi, _Z + 80)),)), "horizontal"
    if kind == "corner":
        side = rng.choice([-1.0, 1.0])
        y_edge = _Y + side * rng.uniform(0.0, 40.0)
        across = Box((x, min(y_edge, _Y - side * 120), _Z - 80), (x + 10, max(y_edge, _Y - side * 120), _Z + 80))
        along_y = (y_edge, y_edge + side * 10)
        x0 = min(max(x - rng.uniform(40, 90), 70.0), x - 5)
        along = Box((x0, min(along_y), _Z - 80), (x + 10, max(along_y), _Z + 80))
        return Environment(obstacles=(across, along)), "horizontal"
    if kind == "gap":
        centre, width = _Y + rng.uniform(-30.0, 30.0), rng.uniform(20.0, 40.0)
        return Environment(obstacles=(
            Box((x, _Y - 150, _Z - 80), (x + 10, centre - width / 2, _Z + 80)),
            Box((x, centre + width / 2, _Z - 80), (x + 10, _Y + 150, _Z + 80)),
        )), "horizontal"
    if kind == "vertical":
        dz = rng.uniform(-15.0, 15.0)  # obstacle ahead, above or below the track
        r = rng.uniform(8.0, 25.0)
        if rng.random() < 0.5:
            ob = Sphere((x, _Y, _Z + dz), r)
        else:
            top = _Z + dz + rng.uniform(0.0, 12.0)
            ob = Box((x, _Y - 150, top - rng.uniform(20, 60)), (x + rng.uniform(10, 60), _Y + 150, top))
        return Environment(obstacles=(ob,)), "vertical"
    # seabed: a ridge across the track whose crest is near or above the cruise depth
    xs = np.arange(-80.0, 401.0, 5.0)
    crest = _Z + rng.uniform(-20.0, 15.0)
    width = rng.uniform(20.0, 60.0)
    profile = (_Z - 50) + (crest - (_Z - 50)) * np.exp(-(((xs - x) / width) ** 2))
    heights = np.broadcast_to(profile, (3, len(xs)))
    return Environment(seabed=Seabed.heightfield(xs[0], _Y - 250, 5.0, 250.0, heights)), "vertical"


def typical_worlds(kinds, worlds_per_kind: int, vehicles_per_world: int, episode_time_s: float,
                   rng: np.random.Generator, noisy: Disturbance | None = None) -> list[Scenario]:
    """``worlds_per_kind`` worlds of each of ``kinds`` (``typical_world``), each flown from
    ``vehicles_per_world`` random starts (offset, heading, pitch, speed), drawn from ``rng`` in that order;
    every third world of a kind carries ``noisy`` when it is active."""
    noisy = noisy or Disturbance()
    out = []
    for kind in kinds:
        for w in range(worlds_per_kind):
            env, plane = typical_world(kind, rng)
            goal = (360.0, _Y + (rng.uniform(-80, 80) if plane != "vertical" else 0.0),
                    _Z + (rng.uniform(-25, 25) if plane != "horizontal" else 0.0))
            disturbance = noisy if (w % 3 == 2 and noisy.active) else Disturbance()
            base = dict(env=env, goal=goal, plane=plane, bounds_lo=(-80.0, _Y - 160, _Z - 80),
                        bounds_hi=(400.0, _Y + 160, _Z + 80), max_time_s=episode_time_s, disturbance=disturbance)
            world = World.single(env)
            for v in range(vehicles_per_world):
                while True:  # starts well clear of the obstacles (the template puts them >= 50 m ahead)
                    start = (rng.uniform(-40.0, 40.0),
                             _Y + (rng.uniform(-40, 40) if plane != "vertical" else 0.0),
                             _Z + (rng.uniform(-12, 12) if plane != "horizontal" else 0.0))
                    if world.clearance(0, np.array([start]))[0] > 10.0:
                        break
                heading = rng.uniform(-70, 70) if plane != "vertical" else 0.0
                pitch = rng.uniform(-20, 20) if plane != "horizontal" else 0.0
                out.append(Scenario(name=f"{kind}_{w}_{v}", family=kind, start=start, heading_deg=heading,
                                    pitch_deg=pitch, speed_mps=float(rng.uniform(0.0, 4.0)), **base))
    return out
