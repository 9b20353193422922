"""World families: named, seeded, parameterised generators of scenarios, each tagged with its plane and what
it demands of a controller. Numpy only.

A family is one function ``build(rng, k) -> Scenario`` (the k-th world of a draw, its parameters drawn from
``rng``) registered under a name with ``@family(name, plane, demands, doc)``; ``draw(name, seed, n)`` gives
``n`` fresh worlds, the same for the same seed. Adding a kind of world is one decorated function here.

| demand | what passing the world asks |
|---|---|
| ``fly_on`` | hold the course to the goal with nothing in range |
| ``turn`` | steer round an obstacle in the horizontal plane |
| ``climb_over`` | climb over an obstacle or a rising seabed |
| ``pass_under`` | dive under an obstacle that blocks the track from above |
| ``thread_gap`` | pass through an opening: a gap, a hole, a canyon |
| ``escape_trap`` | leave a dead end or a U that reactive rules stop in |

The closed-loop stage trains on the families of ``TRAINING`` (the typical kinds of ``sim.typical``, clutter,
passages, climbs, traps: each with a count setting of its own) and on the ``ADDED`` ones it is given in
``closed_loop.families`` (configs/closed_loop/cmaes.yaml gives each one world a generation), and validates on
every family, less those it holds out (``closed_loop.hold_out``: ``training.closed_loop.flights``).
``python -m fnn_torch.bench.generalise --leave-out`` holds each out in turn, to judge what learning carries to
a kind of world it never flew.
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fnn_torch.sim.scenarios import (
    PAPER_BOX,
    START,
    Scenario,
    block,
    clutter,
    corridor,
    overhang,
    wall_gap,
)
from fnn_torch.sim.typical import KINDS, typical_worlds
from fnn_torch.sim.world import Box, Cylinder, Environment, Seabed, Sphere

DEMANDS = ("fly_on", "turn", "climb_over", "pass_under", "thread_gap", "escape_trap")
PLANES = ("horizontal", "vertical", "free", "either")  # either: each world draws its plane
WIDE = (PAPER_BOX.lo[1], PAPER_BOX.hi[1])  # across the track, as wide as the paper's box (y, m)


@dataclass(frozen=True)
class Family:
    """A registered world family (``FAMILIES[name]``)."""

    name: str
    plane: str  # the plane of motion of its worlds (of PLANES)
    demands: tuple[str, ...]  # of DEMANDS
    build: Callable[[np.random.Generator, int], Scenario]
    doc: str


FAMILIES: dict[str, Family] = {}


def family(name: str, plane: str, demands: tuple[str, ...], doc: str):
    """Register ``build(rng, k) -> Scenario`` as the family ``name``."""
    if plane not in PLANES or not demands or any(d not in DEMANDS for d in demands):
        raise ValueError(f"family {name!r}: plane must be one of {PLANES} and demands of {DEMANDS}, got "
                         f"{plane!r} and {demands}")

    def register(build):
        if name in FAMILIES:
            raise ValueError(f"family {name!r} is registered already")
        FAMILIES[name] = Family(name, plane, tuple(demands), build, doc)
        return build
    return register


def draw(name: str, seed: int, n: int) -> list[Scenario]:
    """``n`` fresh worlds of family ``name``, the same for the same ``seed`` (each family its own stream)."""
    if name not in FAMILIES:
        raise ValueError(f"unknown world family {name!r}; the families are {sorted(FAMILIES)}")
    fam = FAMILIES[name]
    rng = np.random.default_rng((int(seed), zlib.crc32(name.encode())))
    worlds = [fam.build(rng, k) for k in range(n)]
    named = (w.name if w.name.startswith(f"{name} {k}:") else f"{name} {k}: {w.name}" for k, w in enumerate(worlds))
    return [dataclasses.replace(w, name=n, family=name, plane=w.plane if fam.plane == "either" else fam.plane)
            for n, w in zip(named, worlds, strict=True)]


# --- the kinds the training flies ----------------------------------------------------------------------------

TYPICAL = {"open": ("either", ("fly_on",), "open water, in either plane"),
           "ahead": ("horizontal", ("turn",), "a cylinder, sphere or box 8-30 m in size up to 20 m off the track"),
           "side": ("horizontal", ("turn",), "the same 20-45 m beside the track"),
           "wall": ("horizontal", ("turn",), "a wall across the track, 60-240 m wide"),
           "corner": ("horizontal", ("turn",), "a wall across the track and one along it: an inside corner"),
           "gap": ("horizontal", ("thread_gap",), "a wall across the track with a gap 20-40 m wide"),
           "vertical": ("vertical", ("climb_over", "pass_under"),
                        "a sphere or a box up to 15 m above or below the track, in the vertical plane"),
           "seabed": ("vertical", ("climb_over",), "a seabed ridge whose crest is near or above the cruise depth")}


def _typical(kind: str):
    def build(rng, k: int) -> Scenario:
        return dataclasses.replace(typical_worlds((kind,), 1, 1, 160.0, rng)[0], name=kind)
    return build


for _kind in KINDS:  # the typical kinds of sim.typical, each a family (one start per world)
    family(_kind, TYPICAL[_kind][0], TYPICAL[_kind][1], TYPICAL[_kind][2])(_typical(_kind))

@family("passage", "horizontal", ("thread_gap",), "a narrowing corridor or a wall with a gap, exit off the track")
def random_passage(rng, k: int) -> Scenario:
    """A narrowing corridor (even ``k``) or a wall with a gap (odd ``k``), its exit 0-35 m either side of the
    track and 24-40 m wide: the suite's and the validation set's kinds of passage at parameters of its own."""
    centre, width = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.0, 35.0)), float(rng.uniform(24.0, 40.0))
    if k % 2 == 0:
        world = corridor(n_steps=int(rng.integers(3, 9)), exit_centre_m=centre, exit_width_m=width)
    else:
        world = wall_gap(gap_centre_m=centre, gap_width_m=width)
    return dataclasses.replace(world, name=f"passage {k}: {world.name} {centre:+.0f} m, {width:.0f} m wide")


@family("climb", "vertical", ("climb_over",), "a tall sphere or box on the track, to climb over near the limit")
def random_climb(rng, k: int) -> Scenario:
    """A tall obstacle on the track in the vertical plane, to climb over near the pitch limit: a sphere (even
    ``k``) 18-30 m in radius centred up to 8 m below the cruise depth, or a box like the paper's (odd ``k``)
    20-100 m long with its top 8-20 m above the cruise depth, 180-300 m from the start. The typical worlds'
    vertical spheres reach 25 m in radius; the suite's sphere lies at that edge."""
    x = float(rng.uniform(180.0, 300.0))
    if k % 2 == 0:
        radius, dz = float(rng.uniform(18.0, 30.0)), float(rng.uniform(-8.0, 0.0))
        world = Scenario(name="", env=Environment(obstacles=(Sphere((x, START[1], START[2] + dz), radius),)),
                         plane="vertical")
        return dataclasses.replace(world, name=f"climb {k}: sphere {radius:.0f} m, {dz:+.0f} m")
    length, top = float(rng.uniform(20.0, 100.0)), float(rng.uniform(8.0, 20.0))
    return dataclasses.replace(block("vertical", x, length, top), name=f"climb {k}: box {length:.0f} m, +{top:.0f} m")


@family("trap", "horizontal", ("escape_trap",), "a passage closed at its far end (a dead end or a U)")
def random_trap(rng, k: int) -> Scenario:
    """A passage closed at its far end across the track, 40-110 m wide inside and 60-150 m long, its end
    260-340 m from the start and its centre up to 10 m off the track: the dead end's and the U-trap's kind of
    world (``scenarios.dead_end``, ``scenarios.u_trap``) at dimensions of its own. The goal lies behind it; in
    a current, a vehicle that stops inside drifts onto a wall unless it keeps clear of them."""
    width, length = float(rng.uniform(40.0, 110.0)), float(rng.uniform(60.0, 150.0))
    end, centre = float(rng.uniform(260.0, 340.0)), float(START[1] + rng.uniform(-10.0, 10.0))
    z, wall = (120.0, 280.0), 5.0
    left, right = centre + width / 2.0, centre - width / 2.0
    return Scenario(name=f"trap {k}: {width:.0f} m wide, {length:.0f} m long", trap=True, env=Environment(obstacles=(
        Box((end - length, right - wall, z[0]), (end + wall, right, z[1])),  # right wall
        Box((end - length, left, z[0]), (end + wall, left + wall, z[1])),  # left wall
        Box((end, right - wall, z[0]), (end + wall, left + wall, z[1])),  # the closed end
    )))


@family("clutter", "horizontal", ("turn",), "6-14 seeded cylinders, spheres and boxes, one on the track")
def random_clutter(rng, k: int) -> Scenario:
    world = clutter(int(rng.integers(10_000_000, 20_000_000)), int(rng.integers(6, 15)))
    return dataclasses.replace(world, name=f"clutter {k}: {world.name}")


# --- kinds no training, validation or suite set holds --------------------------------------------------------

@family("overhang", "vertical", ("pass_under",), "a ledge 20-120 m long, its bottom 6-14 m below the cruise depth")
def random_overhang(rng, k: int) -> Scenario:
    """A ledge to pass under (``scenarios.overhang``), 180-300 m from the start, 20-120 m long, its bottom
    6-14 m below the cruise depth."""
    x, length, below = float(rng.uniform(180.0, 300.0)), float(rng.uniform(20.0, 120.0)), float(rng.uniform(6.0, 14.0))
    return dataclasses.replace(overhang(x, length, below), name=f"overhang {k}: {length:.0f} m, bottom -{below:.0f} m")


@family("ceiling", "vertical", ("pass_under",), "a ceiling 150-250 m long, its bottom 4-12 m below the cruise depth")
def random_ceiling(rng, k: int) -> Scenario:
    x, length, below = float(rng.uniform(120.0, 200.0)), float(rng.uniform(150.0, 250.0)), float(rng.uniform(4.0, 12.0))
    return dataclasses.replace(overhang(x, length, below), name=f"ceiling {length:.0f} m, bottom -{below:.0f} m")


@family("ledge", "free", ("pass_under", "turn"), "a block 60-140 m across the track, its bottom below the cruise depth")
def random_ledge(rng, k: int) -> Scenario:
    """A block in the free plane, 60-140 m across and centred up to 20 m off the track, 30-80 m long, from
    6-14 m below the cruise depth to 60 m above: under it or round it."""
    x, length = float(rng.uniform(180.0, 300.0)), float(rng.uniform(30.0, 80.0))
    across = float(rng.uniform(60.0, 140.0))
    centre, below = float(START[1] + rng.uniform(-20.0, 20.0)), float(rng.uniform(6.0, 14.0))
    box = Box((x, centre - across / 2.0, START[2] - below), (x + length, centre + across / 2.0, START[2] + 60.0))
    return Scenario(name=f"ledge {across:.0f} m across, bottom -{below:.0f} m", env=Environment(obstacles=(box,)))


@family("arch", "free", ("thread_gap",), "a wall across the track with a hole 22-34 m wide and 16-26 m high")
def random_arch(rng, k: int) -> Scenario:
    """A wall as wide as the paper's box and 160 m high, 180-280 m from the start and 5-15 m thick, with a
    rectangular hole (an arch, or a tunnel when thick) 22-34 m wide and 16-26 m high, its centre up to 6 m
    beside and 4 m above or below the track."""
    x, thick = float(rng.uniform(180.0, 280.0)), float(rng.uniform(5.0, 15.0))
    w, h = float(rng.uniform(22.0, 34.0)), float(rng.uniform(16.0, 26.0))
    cy, cz = float(START[1] + rng.uniform(-6.0, 6.0)), float(START[2] + rng.uniform(-4.0, 4.0))
    y0, y1, z0, z1 = cy - w / 2.0, cy + w / 2.0, cz - h / 2.0, cz + h / 2.0
    lo, hi = (x, WIDE[0], 120.0), (x + thick, WIDE[1], 280.0)
    parts = (Box(lo, (hi[0], y0, hi[2])), Box((x, y1, lo[2]), hi),  # beside the hole
             Box((x, y0, lo[2]), (hi[0], y1, z0)), Box((x, y0, z1), (hi[0], y1, hi[2])))  # below and above it
    return Scenario(name=f"arch {w:.0f} x {h:.0f} m, {thick:.0f} m thick", env=Environment(obstacles=parts))


@family("canyon", "horizontal", ("thread_gap", "turn"), "walls on both sides and a floor, entered off the track")
def random_canyon(rng, k: int) -> Scenario:
    """Two walls 30-50 m apart and 150-250 m long with a floor 8-15 m below the cruise depth, entered
    120-180 m from the start, beside the track by half its width and 1-5 m more, so that the track meets the
    near wall's end."""
    x, length = float(rng.uniform(120.0, 180.0)), float(rng.uniform(150.0, 250.0))
    width = float(rng.uniform(30.0, 50.0))
    side = float(rng.choice([-1.0, 1.0]))
    centre = START[1] + side * (width / 2.0 + float(rng.uniform(1.0, 5.0)))
    floor = START[2] - float(rng.uniform(8.0, 15.0))
    wall = 6.0
    left, right = centre + width / 2.0, centre - width / 2.0
    parts = (Box((x, right - wall, 120.0), (x + length, right, 280.0)),  # the walls
             Box((x, left, 120.0), (x + length, left + wall, 280.0)),
             Box((x, right, 120.0), (x + length, left, floor)))  # the floor between them
    return Scenario(name=f"canyon {width:.0f} m wide, {length:.0f} m long, {centre - START[1]:+.0f} m",
                    env=Environment(obstacles=parts))


@family("slope", "vertical", ("climb_over",), "a seabed rising into a plateau 3-12 m above the cruise depth")
def random_slope(rng, k: int) -> Scenario:
    """A seabed 30 m below the cruise depth that rises over 30-70 m, from 130-200 m from the start, into a
    plateau 50-110 m long whose top stands 3-12 m above the cruise depth, and falls back as steeply: a climb
    over a rise of the seabed, which the forward-down sonar and the altimeter see coming."""
    x, run, length = float(rng.uniform(130.0, 200.0)), float(rng.uniform(30.0, 70.0)), float(rng.uniform(50.0, 110.0))
    top = START[2] + float(rng.uniform(3.0, 12.0))
    xs = np.arange(-60.0, 561.0, 5.0)
    rise = np.clip((xs - x) / run, 0.0, 1.0) * np.clip((x + 2.0 * run + length - xs) / run, 0.0, 1.0)
    profile = START[2] - 30.0 + (top - START[2] + 30.0) * rise
    heights = np.broadcast_to(profile, (11, len(xs)))
    return Scenario(name=f"slope over {run:.0f} m to a {length:.0f} m plateau at {top - START[2]:+.0f} m",
                    env=Environment(seabed=Seabed.heightfield(xs[0], 0.0, 5.0, 50.0, heights)))


@family("pillars", "free", ("turn", "climb_over"), "8-16 pillars of mixed heights, some below the cruise depth")
def random_pillars(rng, k: int) -> Scenario:
    """8-16 cylinders 4-10 m in radius between 120 and 380 m from the start and up to 60 m beside the track
    (the first on it), standing from the floor at 120 m to 10 m below up to 30 m above the cruise depth."""
    n = int(rng.integers(8, 17))
    obstacles = []
    for i in range(n):
        y = START[1] + (rng.uniform(-4.0, 4.0) if i == 0 else rng.uniform(-60.0, 60.0))
        top = START[2] + float(rng.uniform(-10.0, 30.0))
        obstacles.append(Cylinder(x=float(rng.uniform(120.0, 380.0)), y=float(y), radius=float(rng.uniform(4.0, 10.0)),
                                  z_min=120.0, z_max=top))
    return Scenario(name=f"{n} pillars", env=Environment(obstacles=tuple(obstacles)))


@family("under_ice", "vertical", ("pass_under",), "a rough ceiling from 100 to 450 m over a flat seabed")
def random_under_ice(rng, k: int) -> Scenario:
    """A survey under ice: a ceiling of 10-30 m keels from 100 to 450 m, their bottoms from 8 m below to 10 m
    above the cruise depth, over a flat seabed 25-35 m below it."""
    keels, x = [], 100.0
    while x < 450.0:
        length = float(rng.uniform(10.0, 30.0))
        bottom = START[2] + float(rng.uniform(-8.0, 10.0))
        keels.append(Box((x, WIDE[0], bottom), (x + length, WIDE[1], START[2] + 60.0)))
        x += length
    seabed = Seabed.flat(START[2] - float(rng.uniform(25.0, 35.0)))
    return Scenario(name=f"under ice, {len(keels)} keels", env=Environment(obstacles=tuple(keels), seabed=seabed))


@family("pair", "free", ("turn", "climb_over"), "a pillar to steer round, then a block to climb, in the other plane")
def random_pair(rng, k: int) -> Scenario:
    """A tall cylinder 8-14 m in radius on the track 150-220 m from the start, then, 50-90 m after it, a block
    as wide as the paper's box topping 8-16 m above the cruise depth: a turn, then a climb."""
    x, r = float(rng.uniform(150.0, 220.0)), float(rng.uniform(8.0, 14.0))
    gap, top = float(rng.uniform(50.0, 90.0)), START[2] + float(rng.uniform(8.0, 16.0))
    pillar = Cylinder(x=x, y=START[1] + float(rng.uniform(-3.0, 3.0)), radius=r, z_min=120.0, z_max=280.0)
    box = Box((x + r + gap, WIDE[0], 120.0), (x + r + gap + 30.0, WIDE[1], top))
    return Scenario(name=f"pair: pillar {r:.0f} m, block +{top - START[2]:.0f} m after {gap:.0f} m",
                    env=Environment(obstacles=(pillar, box)))


TRAINING = (*KINDS, "clutter", "passage", "climb", "trap")
"""The families with a count setting of their own in the closed-loop stage (``closed_loop.worlds_per_kind`` and
the per-generation counts; ``traps_per_generation`` is 0 in the default run)."""
ADDED = tuple(name for name in FAMILIES if name not in TRAINING)
"""The families the stage trains on only when ``closed_loop.families`` names them."""
