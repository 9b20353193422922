"""Scenarios: the paper's simulation (Section 4) in its two planes of avoidance and a free-flight third, and a
suite that demands avoidance.

All scenarios share the paper's frame: start (0, 250, 200), goal (500, 250, 200), initial heading and
pitch 0, so a vehicle that ignores obstacles flies the line y = 250, z = 200 and every obstacle scenario
puts something on that line. ``make_scenarios(name, ...)`` is what the Hydra ``scenario`` group selects.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from fnn_torch import checks, track
from fnn_torch.sim.vehicle import PLANES
from fnn_torch.sim.world import Box, Cylinder, Environment, Seabed, Sphere

START = (0.0, 250.0, 200.0)
GOAL = (500.0, 250.0, 200.0)
# 100 m x 300 m x 50 m across the track. Its top is 15 m above the cruise depth: with |pitch| <= 30 deg
# and a 50 m sonar, a climb of more than ~20 m is not possible once the face is detected.
PAPER_BOX = Box(lo=(200.0, 100.0, 165.0), hi=(300.0, 400.0, 215.0))


@dataclass(frozen=True)
class Disturbance:
    """Faults of one scenario, on top of the sonar config's own."""

    noise_std_m: float = 0.0  # Gaussian sonar range noise
    dropout_prob: float = 0.0  # sonar readings lost (read D)
    spurious_prob: float = 0.0  # spurious short echoes
    current_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # constant ocean current
    current_swing_mps: float = 0.0  # amplitude of a slowly rotating horizontal component
    current_period_s: float = 300.0
    current_swing_ccw: bool = True  # sense of rotation of the swing (a mirrored world turns it clockwise)
    velocity_noise_mps: float = 0.0  # Gaussian noise of each component of the Doppler log's velocity over ground
    bottom_lock_loss_prob: float = 0.0  # periods in which the log has no bottom lock (its velocity reads NaN)

    def __post_init__(self) -> None:
        checks.non_negative(self, "noise_std_m", "velocity_noise_mps")
        checks.probability(self, "dropout_prob", "spurious_prob", "bottom_lock_loss_prob")
        checks.finite(self, "current_swing_mps")
        checks.positive(self, "current_period_s")
        if len(self.current_mps) != 3 or not np.all(np.isfinite(self.current_mps)):
            raise ValueError(f"Disturbance.current_mps must be 3 finite components (m/s), got {self.current_mps!r}")

    def current_at(self, t_s: float) -> np.ndarray:
        """Water velocity (3,) in m/s at time t."""
        phase = 2 * np.pi * t_s / self.current_period_s
        turn = 1.0 if self.current_swing_ccw else -1.0
        swing = self.current_swing_mps * np.array([np.cos(phase), turn * np.sin(phase), 0.0])
        return np.asarray(self.current_mps, dtype=float) + swing

    @property
    def active(self) -> bool:
        return bool(self.noise_std_m or self.dropout_prob or self.spurious_prob or any(self.current_mps)
                    or self.current_swing_mps or self.velocity_noise_mps or self.bottom_lock_loss_prob)


#: the Doppler log's faults of the standard disturbance: 0.05 m/s of noise (a 1.2 MHz log over a rough bottom)
#: and one period in ten without bottom lock
DVL_FAULTS = {"velocity_noise_mps": 0.05, "bottom_lock_loss_prob": 0.1}
#: the disturbance of the suite's "+disturbed" variants: 1 m noise, 10 % dropouts, 0.3 m/s across the track,
#: and the Doppler log's faults
STANDARD_DISTURBANCE = Disturbance(noise_std_m=1.0, dropout_prob=0.1, current_mps=(0.0, 0.3, 0.0), **DVL_FAULTS)
#: in the vertical plane the heading is held, so a cross current would carry the vehicle out of its plane
#: for good: there the 0.3 m/s current comes head-on instead
STANDARD_DISTURBANCE_VERTICAL = Disturbance(noise_std_m=1.0, dropout_prob=0.1, current_mps=(-0.3, 0.0, 0.0),
                                            **DVL_FAULTS)


@dataclass(frozen=True)
class Scenario:
    """One episode's world, start, goal and plane of motion."""

    name: str
    env: Environment
    start: tuple[float, float, float] = START
    goal: tuple[float, float, float] = GOAL
    heading_deg: float = 0.0
    pitch_deg: float = 0.0
    speed_mps: float = 0.0  # initial speed
    plane: str = "horizontal"  # "horizontal" (pitch held 0), "vertical" (heading held), "free"
    bounds_lo: tuple[float, float, float] = (-60.0, 0.0, 100.0)  # planner region
    bounds_hi: tuple[float, float, float] = (560.0, 500.0, 300.0)
    goal_tol_m: float = 10.0
    max_time_s: float = 600.0
    trap: bool = False  # a local minimum by design (U-shape): reactive controllers may fail it
    disturbance: Disturbance = field(default_factory=Disturbance)
    waypoints: tuple[tuple[float, float, float], ...] = ()  # the track between start and goal (none: straight)
    family: str = ""  # the world family (sim.families) it is a world of; "" when it is of none

    @cached_property
    def track(self) -> tuple[tuple[float, float, float], ...]:
        """The planned line: start, the waypoints, goal."""
        return (tuple(self.start), *map(tuple, self.waypoints), tuple(self.goal))

    def __post_init__(self) -> None:
        if self.plane not in PLANES:
            raise ValueError(f"Scenario {self.name!r}: plane must be one of {PLANES}, got {self.plane!r}")
        if self.goal_tol_m <= 0 or self.max_time_s <= 0:
            raise ValueError(f"Scenario {self.name!r}: goal_tol_m and max_time_s must be > 0")
        named = [(self.start, "start"), (self.goal, "goal")]
        named += [(w, f"waypoint {k}") for k, w in enumerate(self.waypoints)]
        for p, what in named:
            if len(p) != 3 or not np.all(np.isfinite(p)):
                raise ValueError(f"Scenario {self.name!r}: {what} must be 3 finite coordinates, got {p!r}")
            if np.any(np.asarray(p) < self.bounds_lo) or np.any(np.asarray(p) > self.bounds_hi):
                raise ValueError(f"Scenario {self.name!r}: {what} {p} lies outside the bounds "
                                 f"{self.bounds_lo}..{self.bounds_hi}")
        try:
            line = track.polyline(self.track)
        except ValueError as err:
            raise ValueError(f"Scenario {self.name!r}: {err}") from None
        held = {"horizontal": 2, "vertical": 1}.get(self.plane)  # the coordinate a plane of motion keeps
        if held is not None and np.any(line[1:-1, held] != self.start[held]):
            raise ValueError(f"Scenario {self.name!r}: a {self.plane}-plane track must keep "
                             f"{'xyz'[held]} = {self.start[held]} (its start's), got waypoints {self.waypoints}")

    @property
    def disturbed(self) -> bool:
        return self.disturbance.active

    def with_disturbance(self, disturbance: Disturbance | None = None, suffix: str = "+disturbed"):
        """A copy with ``disturbance`` (default: the standard one for the plane) replacing its own."""
        if disturbance is None:
            disturbance = STANDARD_DISTURBANCE_VERTICAL if self.plane == "vertical" else STANDARD_DISTURBANCE
        base = self.name.removesuffix(suffix)
        return replace(self, name=base + suffix, disturbance=disturbance)

    def mirrored(self) -> Scenario:
        """The scenario mirrored left-right across the track's vertical plane y = start y."""
        y0 = self.start[1]

        def flip(p):
            return (p[0], 2 * y0 - p[1], p[2])

        c = self.disturbance.current_mps
        lo, hi = flip(self.bounds_lo), flip(self.bounds_hi)
        return replace(
            self, name=self.name + "+mirrored", env=self.env.mirrored_y(y0), start=flip(self.start),
            goal=flip(self.goal), heading_deg=-self.heading_deg, waypoints=tuple(flip(w) for w in self.waypoints),
            bounds_lo=(lo[0], min(lo[1], hi[1]), lo[2]), bounds_hi=(hi[0], max(lo[1], hi[1]), hi[2]),
            disturbance=replace(self.disturbance, current_mps=(c[0], -c[1], c[2]),
                                current_swing_ccw=not self.disturbance.current_swing_ccw),
        )


# --- builders -------------------------------------------------------------------------------------------

def paper(plane: str = "horizontal") -> Scenario:
    """Section 4: a 100 m x 300 m x 50 m box between start and goal; horizontal, vertical or free."""
    return Scenario(name=f"paper_{plane}", env=Environment(obstacles=(PAPER_BOX,)), plane=plane)


def block(plane: str, x_m: float, length_m: float, top_m: float) -> Scenario:
    """A box like the paper's (300 m wide, from 35 m below the cruise depth) from ``x_m`` for ``length_m`` along
    the track, its top ``top_m`` above the cruise depth."""
    box = Box((x_m, PAPER_BOX.lo[1], PAPER_BOX.lo[2]), (x_m + length_m, PAPER_BOX.hi[1], START[2] + top_m))
    return Scenario(name=f"block_{plane}_{x_m:g}_{length_m:g}_{top_m:+g}", env=Environment(obstacles=(box,)),
                    plane=plane)


def overhang(x_m: float = 220.0, length_m: float = 60.0, below_m: float = 10.0) -> Scenario:
    """A ledge to pass under in the vertical plane: a box as wide as the paper's across the track, from ``x_m``
    for ``length_m`` along it, its bottom ``below_m`` below the cruise depth and its top 60 m above, so that
    climbing over it is out of reach and the way on is underneath."""
    box = Box((x_m, PAPER_BOX.lo[1], START[2] - below_m), (x_m + length_m, PAPER_BOX.hi[1], START[2] + 60.0))
    return Scenario(name=f"overhang_{x_m:g}_{length_m:g}_-{below_m:g}", env=Environment(obstacles=(box,)),
                    plane="vertical")


def single_obstacle(offset_m: float = 0.0, radius_m: float = 20.0) -> Scenario:
    """One tall cylinder of radius r centred ``offset_m`` to the left of the track (negative: right)."""
    cyl = Cylinder(x=250.0, y=START[1] + offset_m, radius=radius_m, z_min=120.0, z_max=280.0)
    name = f"single_{offset_m:+g}" + ("" if radius_m == 20.0 else f"_r{radius_m:g}")
    return Scenario(name=name, env=Environment(obstacles=(cyl,)))


def sphere(plane: str = "vertical", radius_m: float = 25.0, offset_m: float = 0.0) -> Scenario:
    """A sphere of ``radius_m`` centred ``offset_m`` left of the track (above it in the vertical plane), to be
    passed over or under (vertical) or around (horizontal)."""
    centre = (250.0, 250.0, 200.0 + offset_m) if plane == "vertical" else (250.0, 250.0 + offset_m, 200.0)
    name = f"sphere_{plane}" if (radius_m, offset_m) == (25.0, 0.0) else f"sphere_{plane}_{radius_m:g}_{offset_m:+g}"
    return Scenario(name=name, env=Environment(obstacles=(Sphere(centre, radius_m),)), plane=plane)


def wall() -> Scenario:
    """A 200 m wide, 10 m thick wall square across the track."""
    return Scenario(name="wall", env=Environment(obstacles=(Box((240.0, 150.0, 120.0), (250.0, 350.0, 280.0)),)))


def wall_gap(gap_centre_m: float = 20.0, gap_width_m: float = 30.0) -> Scenario:
    """A 300 m wall with a gap ``gap_width_m`` wide centred ``gap_centre_m`` left of the track."""
    lo_edge = START[1] + gap_centre_m - gap_width_m / 2
    hi_edge = START[1] + gap_centre_m + gap_width_m / 2
    return Scenario(name="wall_gap", env=Environment(obstacles=(
        Box((240.0, 100.0, 120.0), (250.0, lo_edge, 280.0)),
        Box((240.0, hi_edge, 120.0), (250.0, 400.0, 280.0)),
    )))


def corridor(n_steps: int = 6, exit_centre_m: float = 25.0, exit_width_m: float = 30.0) -> Scenario:
    """A funnel of stepped walls narrowing from 160 m to ``exit_width_m``, its exit off the track."""
    x0, x1 = 150.0, 300.0
    xs = np.linspace(x0, x1, n_steps + 1)
    left0, right0 = START[1] + 80.0, START[1] - 80.0
    left1 = START[1] + exit_centre_m + exit_width_m / 2
    right1 = START[1] + exit_centre_m - exit_width_m / 2
    boxes = []
    for i in range(n_steps):
        f = (i + 1) / n_steps  # each step reaches the next station's width, so the funnel never widens
        yl = left0 + f * (left1 - left0)
        yr = right0 + f * (right1 - right0)
        boxes.append(Box((xs[i], yl, 120.0), (xs[i + 1], yl + 10.0, 280.0)))
        boxes.append(Box((xs[i], yr - 10.0, 120.0), (xs[i + 1], yr, 280.0)))
    return Scenario(name="corridor", env=Environment(obstacles=tuple(boxes)))


def u_trap(width_m: float = 100.0, depth_m: float = 80.0, offset_m: float = 0.0) -> Scenario:
    """A U open towards the start with the goal behind it: a local minimum for potential fields. Its inside is
    ``width_m`` across and ``depth_m`` from the arms' ends to the bottom (at x = 300 m), centred ``offset_m``
    to the left of the track; the walls are 10 m thick."""
    lo, hi = START[1] + offset_m - width_m / 2, START[1] + offset_m + width_m / 2
    mouth = 300.0 - depth_m
    name = "u_trap" if (width_m, depth_m, offset_m) == (100.0, 80.0, 0.0) else \
        f"u_trap_{width_m:g}x{depth_m:g}{offset_m:+g}"
    return Scenario(name=name, trap=True, env=Environment(obstacles=(
        Box((300.0, lo - 10.0, 120.0), (310.0, hi + 10.0, 280.0)),  # the bottom of the U, across the track
        Box((mouth, lo - 10.0, 120.0), (310.0, lo, 280.0)),  # right arm
        Box((mouth, hi, 120.0), (310.0, hi + 10.0, 280.0)),  # left arm
    )))


def clutter(seed: int, n_obstacles: int = 10) -> Scenario:
    """Seeded random cylinders, spheres and boxes between start and goal, one of them on the track."""
    rng = np.random.default_rng(seed)
    obstacles = []
    for i in range(n_obstacles):
        # the first obstacle sits on the track so that ignoring obstacles always collides
        x = rng.uniform(120.0, 380.0)
        y = START[1] + (rng.uniform(-5.0, 5.0) if i == 0 else rng.uniform(-90.0, 90.0))
        r = rng.uniform(6.0, 15.0)
        kind = rng.integers(3)
        if kind == 0:
            obstacles.append(Cylinder(x=x, y=y, radius=r, z_min=120.0, z_max=280.0))
        elif kind == 1:
            obstacles.append(Sphere((x, y, START[2] + rng.uniform(-5.0, 5.0)), r))
        else:
            half = rng.uniform(4.0, 12.0, size=2)
            obstacles.append(Box((x - half[0], y - half[1], 120.0), (x + half[0], y + half[1], 280.0)))
    return Scenario(name=f"clutter_{seed}", env=Environment(obstacles=tuple(obstacles)))


def seabed_ridge(plane: str = "vertical", peak_z_m: float = 215.0) -> Scenario:
    """A seabed at 150 m rising to a ridge across the track whose crest stands above the cruise depth."""
    xs = np.arange(-60.0, 561.0, 5.0)
    ys = np.arange(0.0, 501.0, 50.0)
    profile = 150.0 + (peak_z_m - 150.0) * np.exp(-(((xs - 250.0) / 40.0) ** 2))  # (nx,)
    heights = np.broadcast_to(profile, (len(ys), len(xs)))
    name = f"seabed_{plane}" if peak_z_m == 215.0 else f"seabed_{plane}_{peak_z_m:g}"
    return Scenario(name=name, plane=plane,
                    env=Environment(seabed=Seabed.heightfield(xs[0], ys[0], 5.0, 50.0, heights)))


# --- edge scenarios: where avoidance alone may not succeed in time, and a collision is never forced --------

def tall_face(top_m: float = 40.0) -> Scenario:
    """A face across the track whose top stands ``top_m`` above the cruise depth, in the vertical plane: more
    than the ~29 m a 30 deg climb gains over the 50 m of warning, and too deep to dive under."""
    face = Box((240.0, 100.0, 120.0), (260.0, 400.0, START[2] + top_m))
    return Scenario(name="tall_face", plane="vertical", env=Environment(obstacles=(face,)))


def wide_box() -> Scenario:
    """A 200 m wide, 60 m tall box centred on the track in the free plane: no side is nearer, and neither
    around nor over can be cleared within the sonar's range."""
    box = Box((240.0, START[1] - 100.0, START[2] - 30.0), (260.0, START[1] + 100.0, START[2] + 30.0))
    return Scenario(name="wide_box", plane="free", env=Environment(obstacles=(box,)))


def double_vertical() -> Scenario:
    """Vertical plane: a box to climb over (top 15 m above the cruise depth, as the paper's), and 40 m after
    it a second one hanging from above down to 5 m above the cruise depth, met while still high."""
    return Scenario(name="double_vertical", plane="vertical", env=Environment(obstacles=(
        Box((150.0, 100.0, 165.0), (180.0, 400.0, START[2] + 15.0)),
        Box((220.0, 100.0, START[2] + 5.0), (260.0, 400.0, 280.0)),
    )))


def double_horizontal() -> Scenario:
    """Horizontal plane: a post on the track, and 60 m after it two more 30 m either side of the track, so
    whichever way the first is passed the second is met while still off course."""
    posts = [Cylinder(x=200.0, y=START[1], radius=20.0, z_min=120.0, z_max=280.0)]
    posts += [Cylinder(x=260.0, y=START[1] + dy, radius=15.0, z_min=120.0, z_max=280.0) for dy in (-30.0, 30.0)]
    return Scenario(name="double_horizontal", env=Environment(obstacles=tuple(posts)))


def dead_end(width_m: float = 50.0, length_m: float = 150.0, offset_m: float = 0.0) -> Scenario:
    """A passage ``width_m`` wide and ``length_m`` long (50 m and 150 m), open towards the start and closed at
    its end (at x = 300 m), centred ``offset_m`` to the left of the track, the goal behind it; 5 m walls."""
    lo, hi = START[1] + offset_m - width_m / 2, START[1] + offset_m + width_m / 2
    mouth = 300.0 - length_m
    name = "dead_end" if (width_m, length_m, offset_m) == (50.0, 150.0, 0.0) else \
        f"dead_end_{width_m:g}x{length_m:g}{offset_m:+g}"
    return Scenario(name=name, trap=True, env=Environment(obstacles=(
        Box((mouth, lo - 5.0, 120.0), (310.0, lo, 280.0)),  # right wall
        Box((mouth, hi, 120.0), (310.0, hi + 5.0, 280.0)),  # left wall
        Box((300.0, lo - 5.0, 120.0), (310.0, hi + 5.0, 280.0)),  # the closed end
    )))


def survey() -> Scenario:
    """A lawnmower survey: three 380 m legs 80 m apart joined by turns, two obstacles on each leg's line."""
    legs = (170.0, 250.0, 330.0)
    waypoints = []
    for k, y in enumerate(legs):
        ends = (60.0, 440.0) if k % 2 == 0 else (440.0, 60.0)
        waypoints += [(x, y, START[2]) for x in ends]
    z = (120.0, 280.0)
    obstacles = (
        Cylinder(x=180.0, y=171.0, radius=12.0, z_min=z[0], z_max=z[1]),
        Box((300.0, 160.0, z[0]), (320.0, 185.0, z[1])),
        Sphere((320.0, 250.0, START[2]), 15.0),
        Cylinder(x=150.0, y=252.0, radius=10.0, z_min=z[0], z_max=z[1]),
        Cylinder(x=200.0, y=328.0, radius=15.0, z_min=z[0], z_max=z[1]),
        Box((340.0, 320.0, z[0]), (355.0, 345.0, z[1])),
    )
    return Scenario(name="survey", env=Environment(obstacles=obstacles), goal=(500.0, 330.0, START[2]),
                    waypoints=tuple(waypoints), max_time_s=1200.0)


def edge_set(disturbed: bool = True) -> list[Scenario]:
    """The edge scenarios (success not expected in all; a collision is a failure in every one): the tall face,
    the wide box, a second obstacle after the first in the vertical and the horizontal plane, the dead end
    and the U-trap, each calm and, with ``disturbed``, with the standard disturbance."""
    base = [tall_face(), wide_box(), double_vertical(), double_horizontal(), dead_end(), u_trap()]
    return base + ([s.with_disturbance() for s in base] if disturbed else [])


#: the currents across the track of the held-out traps (m/s, + = to the left), besides calm water
TRAP_CURRENTS = (0.2, -0.3, 0.4)


def trap_set() -> list[Scenario]:
    """Traps that no other set holds, to try a trap escape on what it was not tuned on: U-traps 70 and 130 m
    across and 60 and 110 m deep, dead ends 36 and 64 m wide and 100 and 200 m long, each 12 m (U) or 8 m
    (dead end) to either side of the track; each calm, and with the standard sonar faults and a current
    across the track of each of ``TRAP_CURRENTS`` (64 flights)."""
    base = [u_trap(w, d, o) for w in (70.0, 130.0) for d in (60.0, 110.0) for o in (-12.0, 12.0)]
    base += [dead_end(w, n, o) for w in (36.0, 64.0) for n in (100.0, 200.0) for o in (-8.0, 8.0)]
    out = []
    for s in base:
        out.append(s)
        for c in TRAP_CURRENTS:
            out.append(s.with_disturbance(replace(STANDARD_DISTURBANCE, current_mps=(0.0, c, 0.0)),
                                          suffix=f"+current{c:+g}"))
    return out


def open_water(plane: str = "horizontal") -> Scenario:
    """Nothing between start and goal."""
    return Scenario(name=f"open_{plane}", env=Environment(), plane=plane)


def suite(clutter_seeds: int = 8, disturbed: bool = True, include_paper: bool = True) -> list[Scenario]:
    """The evaluation suite: every scenario once calm and, with ``disturbed``, once with STANDARD_DISTURBANCE."""
    base = [paper(p) for p in PLANES] if include_paper else []
    base += [single_obstacle(o) for o in (-10.0, 0.0, 10.0)]
    base += [sphere("vertical"), wall(), wall_gap(), corridor(), u_trap(), seabed_ridge("vertical"),
             seabed_ridge("free")]
    base += [clutter(s) for s in range(clutter_seeds)]
    if disturbed:
        base += [s.with_disturbance() for s in base]
    return base


def validation_set(clutter_seeds: int = 6) -> list[Scenario]:
    """Scenarios like the suite's but not in it (other offsets, sizes, gaps and seeds), for model selection;
    each names the world family (``sim.families``) it is of, so that a run holding a family out of its
    training (``closed_loop.hold_out``) does not select on it either."""
    out = [_of("ahead", single_obstacle(o, 15.0)) for o in (-15.0, -5.0, 5.0, 15.0)]
    out += [_of("passage", wall_gap(-25.0, 35.0)), _of("passage", corridor(exit_centre_m=-20.0)),
            _of("ahead", sphere("horizontal", 20.0, 8.0)), _of("seabed", seabed_ridge("free", 210.0))]
    # the vertical plane, where the suite has the paper's box, a sphere and a ridge: a shorter, lower box, a
    # smaller sphere centred below the track and a lower ridge
    out += [_of("climb", block("vertical", 230.0, 60.0, 12.0)), _of("vertical", sphere("vertical", 20.0, -6.0)),
            _of("seabed", seabed_ridge("vertical", 210.0))]
    out += [_of("clutter", clutter(100 + s)) for s in range(clutter_seeds)]
    return out + [s.with_disturbance() for s in out]


def _of(family: str, scenario: Scenario) -> Scenario:
    return replace(scenario, family=family)


_BUILDERS: dict[str, Callable[..., list[Scenario]]] = {
    "paper": lambda plane="horizontal": [paper(plane)],
    "single": lambda offset_m=0.0, radius_m=20.0: [single_obstacle(offset_m, radius_m)],
    "sphere": lambda plane="vertical", radius_m=25.0, offset_m=0.0: [sphere(plane, radius_m, offset_m)],
    "wall": lambda: [wall()],
    "wall_gap": lambda gap_centre_m=20.0, gap_width_m=30.0: [wall_gap(gap_centre_m, gap_width_m)],
    "corridor": lambda **kw: [corridor(**kw)],
    "u_trap": lambda **kw: [u_trap(**kw)],
    "dead_end": lambda **kw: [dead_end(**kw)],
    "traps": trap_set,
    "clutter": lambda seeds=(0,), n_obstacles=10: [clutter(s, n_obstacles) for s in seeds],
    "seabed": lambda plane="vertical", peak_z_m=215.0: [seabed_ridge(plane, peak_z_m)],
    "open": lambda plane="horizontal": [open_water(plane)],
    "suite": suite,
    "validation": validation_set,
    "edge": edge_set,
    "survey": lambda disturbed=False: [survey()] + ([survey().with_disturbance()] if disturbed else []),
}


#: The scenario vocabulary of every entry point: ``--scenario`` of the CLIs and the Hydra group ``scenario=``
#: (``configs/scenario/<name>.yaml`` holds ``name: <name>``). Each name is a builder above with its parameters
#: and, for ``paper_disturbed``, a disturbance.
SCENARIOS: dict[str, tuple[str, dict, Disturbance | None]] = {
    "suite": ("suite", {}, None),
    "validation": ("validation", {}, None),
    "edge": ("edge", {}, None),
    "survey": ("survey", {}, None),
    "paper_horizontal": ("paper", {"plane": "horizontal"}, None),
    "paper_vertical": ("paper", {"plane": "vertical"}, None),
    "paper_free": ("paper", {"plane": "free"}, None),
    "paper_disturbed": ("paper", {"plane": "horizontal"}, STANDARD_DISTURBANCE),
    "single": ("single", {}, None),
    "sphere": ("sphere", {}, None),
    "wall": ("wall", {}, None),
    "wall_gap": ("wall_gap", {}, None),
    "corridor": ("corridor", {}, None),
    "u_trap": ("u_trap", {}, None),
    "dead_end": ("dead_end", {}, None),
    "traps": ("traps", {}, None),
    "clutter": ("clutter", {"seeds": tuple(range(8))}, None),
    "seabed": ("seabed", {}, None),
    "open": ("open", {}, None),
}


def make_scenarios(name: str, disturbance: dict | Disturbance | None = None, waypoints=None,
                   **params) -> list[Scenario]:
    """The scenarios ``name`` (a key of ``SCENARIOS``) stands for, ``params`` overriding its builder's keywords.

    ``disturbance``, when given, is applied to every scenario built (a dict of ``Disturbance`` fields), in
    place of the name's own. ``waypoints``, when given (a list of [x, y, z] m), becomes every scenario's
    track between its start and goal, in place of its own (``Scenario.mirrored`` flips it).
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; expected one of {sorted(SCENARIOS)}")
    builder, defaults, own = SCENARIOS[name]
    params = defaults | params
    disturbance = own if disturbance is None else disturbance
    try:
        scenarios = _BUILDERS[builder](**params)
    except TypeError as err:
        raise ValueError(f"scenario {name!r}: bad parameters {params}: {err}") from None
    if waypoints is not None:
        points = tuple(tuple(float(c) for c in w) for w in waypoints)
        scenarios = [replace(s, waypoints=points) for s in scenarios]  # builders make no mirrored scenario
    if disturbance:
        if not isinstance(disturbance, Disturbance):
            try:
                disturbance = Disturbance(**{k: (tuple(v) if k == "current_mps" else v)
                                             for k, v in dict(disturbance).items()})
            except TypeError as err:
                raise ValueError(f"scenario {name!r}: bad disturbance {dict(disturbance)}: {err}") from None
        disturbed = (s.with_disturbance(disturbance) for s in scenarios)
        scenarios = list({s.name: s for s in disturbed}.values())  # a suite's calm and disturbed variants become one
    return scenarios
