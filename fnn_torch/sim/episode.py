"""Batched closed-loop episodes: many vehicles and scenarios stepped together as arrays, with metrics.

A controller is any callable ``command = controller(sonar, target_angle, speed)``:

=============  =======  ======  ======================================================================
argument       shape    unit    meaning
=============  =======  ======  ======================================================================
sonar          (N, 5)   m       S1 front-left, S2 front-right, S3 forward, S4 forward-up, S5 forward-down
target_angle   (N, 2)   deg     T_H (eq. 4, + = goal to the left), T_V (+ = goal above the nose)
speed          (N, 1)   m/s     current speed
command        (N, 3)   deg,    H heading change, P pitch change over the next period; V commanded speed
                        m/s
=============  =======  ======  ======================================================================

A controller whose ``reads_altitude`` is True is called ``controller(sonar, target_angle, speed, altitude)``
with the altimeter's range (N, 1) m as well (a contract-2 ONNX controller). One whose ``reads_velocity`` is
True is also given ``velocity=`` (N, 3) m/s, the velocity over ground in the body frame (forward, left, up)
that a Doppler velocity log measures at the end of the last period (the plant's velocity through the water
along the vehicle's axes, plus the current), with each flight's log faults (``Disturbance.velocity_noise_mps``,
``bottom_lock_loss_prob``: NaN without bottom lock); NaN in the first period, before the log has a fix. Its
draws come from a generator of their own, so a controller that reads the velocity meets the same sonar faults
as one that does not.

Optional hooks: ``controller.reset(ctx: SimContext)`` before the first step and
``controller.observe(state: VehicleState, t_s: float)`` before each call (privileged controllers only).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from threadpoolctl import threadpool_limits

from fnn_torch.sim import planner
from fnn_torch.sim.plant import make_plant
from fnn_torch.sim.scenarios import Scenario
from fnn_torch.sim.sonar import Shape, SonarConfig, apply_faults, body_axes, plane_shape, read_sonars, shape_name
from fnn_torch.sim.vehicle import PLANES, VehicleParams, VehicleState, limit_distance, wrap_angle
from fnn_torch.sim.world import World
from fnn_torch.track import Guidance

AVOIDANCE_THRESHOLD_DEG = 2.0  # a command this far from pure pursuit of the goal counts as avoidance
#: a stall: slower than STALL_SPEED_MPS for more than STALL_PERIODS control periods in a row. A torpedo AUV
#: has no control authority there, whatever the kinematic model allows.
STALL_SPEED_MPS = 0.25
STALL_PERIODS = 10


def reads_altitude(controller) -> bool:
    """Whether ``controller`` is called with the altimeter too (its ``reads_altitude``, False if it has none)."""
    return bool(getattr(controller, "reads_altitude", False))


def reads_velocity(controller) -> bool:
    """Whether ``controller`` is called with ``velocity=`` too (its ``reads_velocity``, False if it has none)."""
    return bool(getattr(controller, "reads_velocity", False))


class PassesAltitude:
    """Mixin of a controller that wraps ``self.controller`` (faults, latency, recording, progress): it reads
    the altimeter and the velocity exactly when the wrapped controller does, and passes them on (its
    ``__call__`` takes ``**velocity``)."""

    @property
    def reads_altitude(self) -> bool:
        return reads_altitude(self.controller)

    @property
    def reads_velocity(self) -> bool:
        return reads_velocity(self.controller)


@dataclass(frozen=True)
class SimContext:
    """What a controller's ``reset`` hook is told about the batch it will fly."""

    scenarios: tuple[Scenario, ...]  # one per vehicle
    world: World  # environment i is scenarios[i].env
    vehicle: VehicleParams
    sonar: SonarConfig
    guidance: Guidance = field(default_factory=Guidance)  # how the flights follow their tracks


@dataclass
class EpisodeBatch:
    """Trajectories (time first) and per-episode metrics of one batched run."""

    scenarios: tuple[Scenario, ...]
    dt_s: float
    pos: np.ndarray  # (T+1, N, 3) m
    heading: np.ndarray  # (T+1, N) rad
    pitch: np.ndarray  # (T+1, N) rad
    speed: np.ndarray  # (T+1, N) m/s
    clearance: np.ndarray  # (T+1, N) m, true distance to the nearest obstacle
    sonar: np.ndarray  # (T, N, 5) m, what the controller saw
    altitude: np.ndarray  # (T, N) m
    target_angle: np.ndarray  # (T, N, 2) deg
    command: np.ndarray  # (T, N, 3) as returned by the controller
    n_steps: np.ndarray  # (N,) control periods flown before the episode ended
    metrics: dict[str, np.ndarray] = field(default_factory=dict)
    actuators: np.ndarray | None = None  # (T+1, N, 3) rudder deg, stern planes deg, shaft rpm, if the plant has them

    def trajectory(self, i: int) -> np.ndarray:
        """Positions (n_steps + 1, 3) of episode i up to its end."""
        return self.pos[: self.n_steps[i] + 1, i]

    def summary(self) -> dict[str, float]:
        """Rates and means over the batch."""
        m = self.metrics
        return {
            "episodes": len(self.scenarios),
            "success_rate": float(np.mean(m["reached"])),
            "collision_rate": float(np.mean(m["collided"])),
            "timeout_rate": float(np.mean(m["timeout"])),
            "stall_rate": float(np.mean(m["stalled"])),
            "goal": int(np.sum(m["reached"])),
            "collision": int(np.sum(m["collided"])),
            "timeout": int(np.sum(m["timeout"])),
            "stalled": int(np.sum(m["stalled"])),
            "mean_min_clearance_m": float(np.mean(m["min_clearance_m"])),
            "mean_path_ratio": float(np.nanmean(m["path_ratio"])) if np.isfinite(m["path_ratio"]).any() else np.nan,
        }

    def outcome(self, i: int) -> str:
        """Episode ``i``'s end: "goal", "collision" or "timeout", with ", stalled" after a stall."""
        m = self.metrics
        end = "goal" if m["reached"][i] else "collision" if m["collided"][i] else "timeout"
        return end + (", stalled" if m["stalled"][i] else "")

    def table(self) -> str:
        """A markdown table, one row per episode."""
        m = self.metrics
        rows = ["| scenario | outcome | min clearance m | path ratio | time s | heading chg deg | "
                "pitch chg deg | avoid from m | shape seen | cross-track m (max) | depth error m |",
                "|---|---|---:|---:|---:|---:|---:|---:|---|---:|---:|"]
        for i, s in enumerate(self.scenarios):
            outcome = self.outcome(i)
            rows.append(
                f"| {s.name} | {outcome} | {m['min_clearance_m'][i]:.1f} | {m['path_ratio'][i]:.2f} | "
                f"{m['time_s'][i]:.0f} | {m['heading_change_deg'][i]:.0f} | {m['pitch_change_deg'][i]:.0f} | "
                f"{m['avoidance_start_m'][i]:.1f} | {shape_name(m['avoidance_shape'][i])} | "
                f"{m['cross_track_m'][i]:.1f} ({m['max_cross_track_m'][i]:.0f}) | {m['depth_error_m'][i]:.1f} |"
            )
        return "\n".join(rows)


#: a flight's matrix products are small (a few hundred vehicles by a few hundred rules): one BLAS thread runs
#: them without waking and waiting for others, which on a 2-core machine also contend with torch's threads
BLAS_THREADS = 1


@threadpool_limits.wrap(limits=BLAS_THREADS, user_api="blas")
def run_episodes(scenarios: Sequence[Scenario], controller, vehicle: VehicleParams | None = None,
                 sonar: SonarConfig | None = None, seed: int = 0, max_time_s: float | None = None,
                 latency_steps: int = 0, world: World | None = None, path_ratio: bool = True,
                 guidance: Guidance | None = None, plant=None) -> EpisodeBatch:
    """Fly ``controller`` once in each scenario, all vehicles stepped together (numpy's BLAS on
    ``BLAS_THREADS`` thread meanwhile, as threadpoolctl sets it; the caller's setting is restored after).

    Parameters
    ----------
    scenarios : one per vehicle (repeat a scenario to fly it several times, e.g. with noise)
    controller : see the module docstring
    vehicle, sonar : vehicle limits and sonar layout/faults (defaults: ``VehicleParams()``, ``SonarConfig()``)
    seed : seeds every random draw of the run (sonar faults); same seed, same rollout
    max_time_s : overrides each scenario's own time limit
    latency_steps : the command computed at step t is applied at step t + latency_steps (control latency);
        until then the vehicle holds its course and speed
    world : a prebuilt ``World.from_environments([s.env for s in scenarios])`` to skip the packing
    path_ratio : False skips the grid shortest path of each new world plane and the distances from the
        planned line (shortest_path_m, path_ratio and the track metrics are then NaN): a loop that flies
        fresh worlds needs only the outcomes
    guidance : how each scenario's track (start, waypoints, goal) becomes the target angles (default
        ``Guidance()``: eq. 2-6 towards the next waypoint, the paper's guidance)
    plant : what flies the commands (``fnn_torch.sim.plant``; default ``make_plant(vehicle)``, the dynamics
        ``vehicle`` names); one whose physics differ from ``vehicle``'s limits is plant mismatch

    Returns
    -------
    EpisodeBatch with trajectories and ``metrics``: reached, collided, timeout (bool); time_s (to the goal,
    NaN if not reached); stalled (see ``STALL_SPEED_MPS``) and longest_stall_s; min_clearance_m;
    time_inside_sc_s (true clearance below S_c(V)); path_length_m; shortest_path_m (grid planner in the
    plane of motion; NaN for a track with waypoints); path_ratio; heading_change_deg and
    pitch_change_deg (total absolute); cross_track_m and depth_error_m (mean absolute distance from the
    planned line, horizontally and vertically) and max_cross_track_m; avoidance_start_m (nearest sonar
    range when the command first left pure pursuit of the goal by more than 2 deg, NaN if never).
    """
    scenarios = tuple(scenarios)
    if not scenarios:
        raise ValueError("run_episodes needs at least one scenario")
    flight = Flight(scenarios, vehicle, sonar, seed, max_time_s, latency_steps, world, guidance, plant,
                    velocity=reads_velocity(controller))
    if hasattr(controller, "reset"):
        controller.reset(flight.context)
    with_altitude = reads_altitude(controller)
    for t in range(flight.max_steps):
        r = flight.readings()
        if hasattr(controller, "observe"):
            controller.observe(flight.state, t * flight.vehicle.dt_s)
        velocity = {} if r.velocity is None else {"velocity": r.velocity}
        flight.advance(_command(controller, r.sonar, r.target_angle, r.speed,
                                r.altitude if with_altitude else None, velocity))
        if flight.done.all():
            break
    return flight.result(path_ratio)


@dataclass(frozen=True)
class Readings:
    """What the vehicles read at the start of a control period (``Flight.readings``), the controller's inputs."""

    sonar: np.ndarray  # (N, 5) m, with each flight's faults
    target_angle: np.ndarray  # (N, 2) deg, T_H and T_V
    speed: np.ndarray  # (N,) m/s
    altitude: np.ndarray  # (N,) m, the altimeter's range
    velocity: np.ndarray | None  # (N, 3) m/s over ground in the body frame; None unless the flight keeps a log


class Flight:
    """``run_episodes``' closed loop one control period at a time, for a caller that computes the commands
    itself (a ``gymnasium`` environment): ``readings()`` once per period, then ``advance(command)``, until every
    vehicle is ``done``; ``result()`` is the ``EpisodeBatch`` with its metrics.

    ``velocity``: keep the Doppler log (``Readings.velocity``). ``record=False`` keeps no trajectories (no
    ``result()``) and allows ``restart``, which starts new flights on some vehicles while the others fly on.
    The arguments are ``run_episodes``'.
    """

    def __init__(self, scenarios: Sequence[Scenario], vehicle: VehicleParams | None = None,
                 sonar: SonarConfig | None = None, seed: int = 0, max_time_s: float | None = None,
                 latency_steps: int = 0, world: World | None = None, guidance: Guidance | None = None, plant=None,
                 velocity: bool = False, record: bool = True) -> None:
        scenarios = tuple(scenarios)
        if not scenarios:
            raise ValueError("Flight needs at least one scenario")
        self.vehicle = vehicle = vehicle or VehicleParams()
        self.sonar = sonar = sonar or SonarConfig()
        world = world or World.from_environments([s.env for s in scenarios])
        self.guidance = guidance = guidance or Guidance()
        self.seed = seed
        self.batch = batch = _Batch(scenarios, world, vehicle, sonar, max_time_s, seed, guidance)
        self.state = batch.initial_state()
        self.plant = plant or make_plant(vehicle)
        self.plant.reset(self.state)
        self.rec = _Recorder(batch.max_steps, batch.n, hasattr(self.plant, "actuators")) if record else None
        self.ranges, self.altitude, self.clearance = batch.sense(self.state)
        if self.rec is not None:
            self.rec.put_state(0, self.state, self.clearance, self.plant)
        self.ends = _Ends(batch.n, self.clearance)
        self.delayed = _Delay(latency_steps, self.state.speed)
        self.log = _VelocityLog(batch, seed) if velocity else None
        self.t = 0  # control periods flown by the batch
        self._target = self._velocity = self._segment = None  # this period's readings, once read
        self._restarts = 0

    @property
    def scenarios(self) -> tuple[Scenario, ...]:
        return self.batch.scenarios

    @property
    def max_steps(self) -> int:
        """The longest flight's time limit in control periods."""
        return self.batch.max_steps

    @property
    def context(self) -> SimContext:
        """What a controller's ``reset`` hook is told."""
        b = self.batch
        return SimContext(b.scenarios, b.world, self.vehicle, self.sonar, self.guidance)

    @property
    def done(self) -> np.ndarray:
        """(N,) bool: the vehicles whose flight has ended (goal, collision or time limit)."""
        return self.ends.done

    def readings(self) -> Readings:
        """This period's readings (call once per period: the guidance advances along each track)."""
        state = self.state
        self._target = self.batch.track(state.pos, state.heading, state.pitch)
        self._segment = self.batch.track.segment.copy()  # where the guidance left each vehicle this period
        self._velocity = None if self.log is None else self.log.read(state, self.t, self.plant)
        return self._readings()

    def _readings(self) -> Readings:
        return Readings(self.ranges, self._target, self.state.speed, self.altitude, self._velocity)

    def advance(self, command: np.ndarray) -> None:
        """Fly one control period under ``command`` (N, 3) H deg, P deg, V m/s; vehicles that are done stay."""
        if self._target is None:
            raise RuntimeError("Flight.advance: call readings() first, once per period")
        batch, state, ends, t = self.batch, self.state, self.ends, self.t
        if self.rec is not None:
            self.rec.put_obs(t, self.ranges, self.altitude, self._target, command)
        new = self.plant.step(state, self.delayed(command), current=batch.current_at(t), plane=batch.planes,
                              hold_heading=batch.hold_heading)
        new = _frozen(state, new, ~ends.done)  # finished vehicles stay where they ended
        ranges, altitude, clearance = batch.sense(new, still=ends.done)  # the next period's readings, and the
        # clearance here (a finished vehicle's pose has not moved: its clean readings are reused)
        swept = _swept_clearance(batch.world, batch.env, state.pos, new.pos, self.clearance, clearance,
                                 self.vehicle.radius_m, ~ends.done)
        ends.update(state.pos, new.pos, swept, batch)
        self.state, self.ranges, self.altitude, self.clearance = new, ranges, altitude, clearance
        self.t, self._target = t + 1, None
        if self.rec is not None:
            self.rec.put_state(t + 1, new, clearance, self.plant)

    def restart(self, which: np.ndarray, scenarios: Sequence[Scenario], world: World | None = None,
                env: np.ndarray | None = None) -> Readings | None:
        """New flights on the vehicles ``which`` ((N,) bool), each in its scenario of ``scenarios`` (one per
        vehicle of ``which``), from its start; the others fly on as they were. ``world`` and ``env`` (N,): a
        world that holds every vehicle's environment, vehicle i's at ``env[i]`` (default: the N environments
        packed again). The new flights' first readings draw their faults from a stream of their own, so the
        others' draws stay those of an unbroken flight. Called after ``readings()``, it returns this period's
        readings with the new flights' in them. Only without recording (``record=False``) and without the
        velocity log."""
        which = np.asarray(which, dtype=bool)
        if self.rec is not None or self.log is not None:
            raise ValueError("Flight.restart needs a flight made with record=False and velocity=False")
        idx = np.flatnonzero(which)
        new = tuple(scenarios)
        if len(new) != len(idx):
            raise ValueError(f"Flight.restart: {len(idx)} vehicles restart, but {len(new)} scenarios were given")
        if len(idx):
            if world is None:
                merged = list(self.batch.scenarios)
                for i, s in zip(idx, new, strict=True):
                    merged[i] = s
                world, env = World.from_environments([s.env for s in merged]), np.arange(len(merged))
            self._restart(idx, new, world, env)
        return None if self._target is None else self._readings()

    def _restart(self, idx, new, world, env) -> None:
        self.batch.restart(idx, new, world, env, self.t)
        start = self.batch.initial_state()
        for name in ("pos", "heading", "pitch", "speed"):
            getattr(self.state, name)[idx] = getattr(start, name)[idx]
        which = np.zeros(len(self.state), dtype=bool)
        which[idx] = True
        _reset_rows(self.plant, self.state, which)
        self._restarts += 1
        rng = np.random.default_rng([self.seed, 0x7E57, self._restarts])
        ranges, altitude, clearance = self.batch.sense_rows(self.state, idx, rng)
        self.ranges[idx], self.altitude[idx], self.clearance[idx] = ranges, altitude, clearance
        self.ends.restart(idx, clearance)
        self.delayed.restart(idx, self.state.speed)
        if self._target is not None:  # this period's target angles of the new flights, from their start
            track = self.batch.track
            self._target[idx] = track(self.state.pos, self.state.heading, self.state.pitch)[idx]
            track.segment[~which] = self._segment[~which]  # the others were guided this period already

    def result(self, path_ratio: bool = True) -> EpisodeBatch:
        """The flights as an ``EpisodeBatch`` with ``run_episodes``' metrics (only with recording)."""
        if self.rec is None:
            raise ValueError("Flight.result needs a flight made with record=True")
        b, v = self.batch, self.vehicle
        out = self.rec.finish(b.scenarios, v.dt_s, self.ends.n_steps)
        out.metrics = _metrics(out, self.ends.reached, self.ends.collided, self.ends.min_swept, v, self.sonar,
                               path_ratio)
        out.metrics |= (_track_errors(out, b.track) if path_ratio
                        else {k: np.full(len(b.scenarios), np.nan) for k in TRACK_METRICS})
        return out


def _splice_track(track, rows: np.ndarray, own) -> None:
    """``track``'s vehicles ``rows`` on the polylines of ``own`` (a ``track.Track`` of len(rows) vehicles), from
    their first segment on; the other vehicles keep their polylines and segments. Both pad their polylines by
    repeating the goal, so the wider one's width serves both."""
    width = max(track.points.shape[1], own.points.shape[1])

    def padded(points):
        return np.concatenate([points, np.repeat(points[:, -1:], width - points.shape[1], axis=1)], axis=1)

    points = padded(track.points) if len(track.points) == len(track.segment) else padded(
        np.repeat(track.points, len(track.segment), axis=0))  # a Track of one shared polyline: one row each
    points[rows] = padded(own.points)
    track.points, track.n_seg = points, np.broadcast_to(track.n_seg, (len(points),)).copy()
    track.n_seg[rows] = own.n_seg
    track.segment[rows] = own.segment
    track._straight = bool((track.n_seg == 1).all())


def _reset_rows(plant, state: VehicleState, which: np.ndarray) -> None:
    """``plant.reset`` for the vehicles ``which`` alone: a plant's per-vehicle state is the arrays among its
    attributes whose first axis is the batch; the other vehicles' rows are put back after the reset (an array
    that only happens to be as long, and that the reset does not change, is put back as it was)."""
    n = len(state)
    kept = {k: v.copy() for k, v in vars(plant).items() if isinstance(v, np.ndarray) and v.ndim and len(v) == n}
    plant.reset(state)
    for k, old in kept.items():
        now = getattr(plant, k)
        if isinstance(now, np.ndarray) and now.shape == old.shape:
            now[~which] = old[~which]


class _Batch:
    """What stays fixed while a batch flies: starts, goals, planes, time limits, sonar faults and currents."""

    def __init__(self, scenarios, world: World, vehicle: VehicleParams, sonar: SonarConfig, max_time_s, seed,
                 guidance: Guidance) -> None:
        self.vehicle, self.sonar, self.max_time_s, self.guidance = vehicle, sonar, max_time_s, guidance
        self.scenarios, self.world = scenarios, world
        self.n = len(scenarios)
        self.env = np.arange(self.n)  # vehicle i flies the world's environment env[i]
        self.rng = np.random.default_rng(seed)
        self.clean_sonar = dataclasses.replace(sonar, noise_std_m=0.0, dropout_prob=0.0, spurious_prob=0.0)
        self.t0 = np.zeros(self.n, dtype=int)  # the period each vehicle's flight began (``restart``)
        for name, value in self._per_vehicle(scenarios).items():
            setattr(self, name, value)
        _check_starts(scenarios, world, self.env, self.start, self.goal, vehicle)
        self.max_steps = int(self.step_limit.max())
        self.swinging: dict = {}
        self._swinging(range(self.n), scenarios)
        self.track = guidance.track([s.track for s in scenarios])

    def _per_vehicle(self, scenarios) -> dict[str, np.ndarray]:
        """The arrays, one row per vehicle, that follow from each vehicle's scenario."""
        limits = np.array([self.max_time_s or s.max_time_s for s in scenarios])
        noise, dropout, spurious = fault_levels(scenarios, self.sonar)
        steady = np.array([bool(any(s.disturbance.current_mps)) and not s.disturbance.current_swing_mps
                           for s in scenarios], dtype=bool)  # a constant current (m/s): steady_current
        return {"start": np.array([s.start for s in scenarios]), "goal": np.array([s.goal for s in scenarios]),
                "planes": np.array([PLANES.index(s.plane) for s in scenarios]),
                "tol": np.array([s.goal_tol_m for s in scenarios]),
                "step_limit": np.ceil(limits / self.vehicle.dt_s).astype(int),
                "noise": noise, "dropout": dropout, "spurious": spurious,
                "hold_heading": np.deg2rad([s.heading_deg for s in scenarios]),  # a vertical-plane flight keeps it
                "steady": steady, "steady_current": np.array([s.disturbance.current_at(0.0) if on else np.zeros(3)
                                                              for s, on in zip(scenarios, steady, strict=True)])}

    def _swinging(self, rows, scenarios) -> None:
        """The currents of ``rows`` (their ``scenarios``) that swing: ``current_at(t)`` changes with t."""
        for i, sc in zip(rows, scenarios, strict=True):
            self.swinging.pop(i, None)
            if sc.disturbance.current_swing_mps:
                self.swinging[i] = sc.disturbance

    @property
    def faulty(self) -> bool:
        """Whether any flight's sonar has faults to draw."""
        return bool(np.any(self.noise > 0) or np.any(self.dropout > 0) or np.any(self.spurious > 0))

    def restart(self, rows: np.ndarray, scenarios, world: World, env: np.ndarray, t: int) -> None:
        """The vehicles ``rows`` fly ``scenarios`` (one each) from period ``t`` on, in ``world``, where vehicle i
        flies environment ``env[i]`` (the others' environments the same as before); the others fly on."""
        self.world, self.env = world, np.asarray(env, dtype=np.intp)
        merged = list(self.scenarios)
        for i, s in zip(rows, scenarios, strict=True):
            merged[i] = s
        self.scenarios = tuple(merged)
        for name, value in self._per_vehicle(scenarios).items():
            getattr(self, name)[rows] = value
        _check_starts(scenarios, world, self.env[rows], self.start[rows], self.goal[rows], self.vehicle)
        self.max_steps = max(self.max_steps, int(self.step_limit[rows].max()))
        self._swinging(rows, scenarios)
        _splice_track(self.track, rows, self.guidance.track([s.track for s in scenarios]))
        self.t0[rows] = t

    def sense_rows(self, state: VehicleState, rows: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``sense`` for the vehicles ``rows`` alone, their faults drawn from ``rng``; the clean readings of the
        other vehicles and the batch's own fault stream stay as they were."""
        cast = read_sonars(self.world, self.env[rows], state.pos[rows], state.heading[rows], state.pitch[rows],
                           self.clean_sonar, clearance=True)
        for whole, part in zip(self.clean, cast, strict=True):
            whole[rows] = part
        ranges, altitude, clearance = (a.copy() for a in cast)
        if self.faulty:
            ranges = apply_faults(ranges, self.sonar.range_m, rng, self.noise[rows], self.dropout[rows],
                                  self.spurious[rows], self.sonar.spurious_max_m, self.sonar.noise_without_echo)
        return ranges, altitude, clearance

    def initial_state(self) -> VehicleState:
        v, sc = self.vehicle, self.scenarios
        return VehicleState.create(self.start, self.hold_heading, np.deg2rad([s.pitch_deg for s in sc]),
                                   np.clip([s.speed_mps for s in sc], v.min_speed_mps, v.max_speed_mps))

    def sense(self, state: VehicleState, still: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The five sonars (with each flight's faults), the altimeter and the clearance, (N, 5), (N,), (N,) m.

        ``still`` (N,) marks the vehicles whose pose is the one of the last call: a pose reads the same, so
        their clean readings are the last ones, and only the others are cast (the fault draws stay whole).
        """
        if still is None or not still.any():
            self.clean = read_sonars(self.world, self.env, state.pos, state.heading, state.pitch, self.clean_sonar,
                                     clearance=True)
        else:
            moved = np.flatnonzero(~still)
            if moved.size:
                cast = read_sonars(self.world, self.env[moved], state.pos[moved], state.heading[moved],
                                   state.pitch[moved], self.clean_sonar, clearance=True)
                for whole, part in zip(self.clean, cast, strict=True):
                    whole[moved] = part
        ranges, altitude, clearance = (a.copy() for a in self.clean)  # the caller's to change
        if self.faulty:
            ranges = apply_faults(ranges, self.sonar.range_m, self.rng, self.noise, self.dropout, self.spurious,
                                  self.sonar.spurious_max_m, self.sonar.noise_without_echo)
        return ranges, altitude, clearance

    def current_at(self, t: int) -> np.ndarray | None:
        """Water current (N, 3) m/s during period ``t``; None when no flight has one."""
        if not self.swinging and not self.steady.any():
            return None
        current = self.steady_current.copy()  # 0 where the current is none or swings
        for i, d in self.swinging.items():  # each at its own flight's time
            current[i] = d.current_at((t - self.t0[i]) * self.vehicle.dt_s)
        return current


class _Ends:
    """How each flight ended, updated period by period: reached, collided, done, periods flown, and the
    smallest clearance swept along the path (between samples too)."""

    def __init__(self, n: int, clearance0: np.ndarray) -> None:
        self.done = np.zeros(n, dtype=bool)
        self.reached = np.zeros(n, dtype=bool)
        self.collided = np.zeros(n, dtype=bool)
        self.n_steps = np.zeros(n, dtype=int)
        self.min_swept = clearance0.copy()

    def update(self, before, after, swept, batch: _Batch) -> None:
        active = ~self.done
        self.n_steps += active
        now_collided = active & (swept < batch.vehicle.radius_m)
        near_goal = _segment_goal_distance(before, after, batch.goal) <= batch.tol
        now_reached = active & ~now_collided & near_goal & batch.track.on_last_segment  # every waypoint passed
        self.collided |= now_collided
        self.reached |= now_reached
        self.done |= now_collided | now_reached | (self.n_steps >= batch.step_limit)
        self.min_swept = np.where(active, np.minimum(self.min_swept, swept), self.min_swept)

    def restart(self, rows: np.ndarray, clearance: np.ndarray) -> None:
        """New flights on ``rows``, starting at ``clearance`` (len(rows),) m."""
        self.done[rows] = self.reached[rows] = self.collided[rows] = False
        self.n_steps[rows] = 0
        self.min_swept[rows] = clearance


class _Delay:
    """``latency_steps`` periods of control latency: each command is applied that many periods later; until
    then the vehicle holds its course and speed."""

    def __init__(self, latency_steps: int, speed: np.ndarray) -> None:
        self.pending = [np.column_stack([np.zeros((len(speed), 2)), speed])] * latency_steps

    def __call__(self, command: np.ndarray) -> np.ndarray:
        if not self.pending:
            return command
        self.pending.append(command)
        return self.pending.pop(0)

    def restart(self, rows: np.ndarray, speed: np.ndarray) -> None:
        """New flights on ``rows``: until their first command arrives they hold their course and speed."""
        hold = np.column_stack([np.zeros((len(speed), 2)), speed])
        mask = np.isin(np.arange(len(speed)), rows)[:, None]
        self.pending = [np.where(mask, hold, pending) for pending in self.pending]  # new arrays: never the caller's


class _VelocityLog:
    """The Doppler velocity log: the velocity over ground (N, 3) m/s in the body frame (forward, left, up) at the
    end of the last period, with each flight's noise and losses of bottom lock. Through the water a kinematic
    vehicle moves along its nose at its speed; a plant with body velocities (``nu``: u, v, w along the forward,
    starboard and down axes, the REMUS 100's) moves as they say; the current adds to either."""

    def __init__(self, batch: _Batch, seed: int) -> None:
        self.batch = batch
        dist = [s.disturbance for s in batch.scenarios]
        self.noise = np.array([d.velocity_noise_mps for d in dist])[:, None]
        self.loss = np.array([d.bottom_lock_loss_prob for d in dist])[:, None]
        self.faulty = bool(self.noise.any() or self.loss.any())
        self.rng = np.random.default_rng([seed, 0x0D71])  # its own draws: the sonar's stay as they were

    def read(self, state: VehicleState, t: int, plant) -> np.ndarray:
        """The reading at the start of period ``t`` (the state the plant reached in period t - 1)."""
        n = len(state.pos)
        if t == 0:  # the first period: no fix yet
            return np.full((n, 3), np.nan)
        nu = getattr(plant, "nu", None)
        water = (np.column_stack([nu[:, 0], -nu[:, 1], -nu[:, 2]]) if nu is not None and len(nu) == n
                 else np.column_stack([state.speed, np.zeros(n), np.zeros(n)]))
        current = self.batch.current_at(t - 1)
        if current is None:
            body = water
        else:  # the current along the body's axes (sim.sonar.body_axes)
            body = water + np.stack([(current * axis).sum(axis=1) for axis in body_axes(state.heading, state.pitch)],
                                    axis=1)
        if self.faulty:
            body = body + self.noise * self.rng.standard_normal(body.shape)
            body = np.where(self.rng.random((len(body), 1)) < self.loss, np.nan, body)
        return body


def _command(controller, ranges, target, speed, altitude, velocity=None) -> np.ndarray:
    """The controller's (N, 3) command, the altimeter passed when it reads it (and ``velocity``, a keyword
    dict, empty unless it reads the velocity); a wrong shape is refused."""
    extra = () if altitude is None else (altitude[:, None],)
    command = np.asarray(controller(ranges, target, speed[:, None], *extra, **(velocity or {})), dtype=float)
    n = len(ranges)
    if command.shape != (n, 3):
        raise ValueError(f"controller returned shape {command.shape}; expected ({n}, 3) (H deg, P deg, V m/s)")
    return command


def _frozen(old: VehicleState, new: VehicleState, active: np.ndarray) -> VehicleState:
    """``new`` for the active vehicles, ``old`` for those whose flight has ended."""
    for name in ("pos", "heading", "pitch", "speed"):
        was, upd = getattr(old, name), getattr(new, name)
        setattr(new, name, np.where(active[:, None] if upd.ndim == 2 else active, upd, was))
    return new


def fault_levels(scenarios: Sequence[Scenario], sonar: SonarConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sonar noise std (m), dropout and spurious-echo probabilities (N,) of each scenario's disturbance on top
    of the sonar config's own: independent noises add in quadrature, independent faults combine."""
    dist = [s.disturbance for s in scenarios]
    noise = np.array([np.hypot(d.noise_std_m, sonar.noise_std_m) for d in dist])
    dropout = np.array([1 - (1 - d.dropout_prob) * (1 - sonar.dropout_prob) for d in dist])
    spurious = np.array([1 - (1 - d.spurious_prob) * (1 - sonar.spurious_prob) for d in dist])
    return noise, dropout, spurious


def _check_starts(scenarios, world, env, start, goal, vehicle) -> None:
    clearance = world.clearance(env, start)
    for i in np.flatnonzero(clearance < vehicle.radius_m):
        raise ValueError(f"scenario {scenarios[i].name!r}: the start {tuple(start[i].tolist())} lies inside or within "
                         f"the vehicle radius ({vehicle.radius_m} m) of an obstacle (clearance {clearance[i]:.2f} m)")
    inside = world.clearance(env, goal)
    for i in np.flatnonzero(inside < 0):
        raise ValueError(f"scenario {scenarios[i].name!r}: the goal {tuple(goal[i].tolist())} lies inside an obstacle "
                         f"({-inside[i]:.2f} m deep); no flight can reach it")


def _swept_clearance(world, env, a, b, clear_a, clear_b, radius, moving=True) -> np.ndarray:
    """Smallest clearance along each move a -> b (so neither a thin wall nor a thin post can be jumped).

    Clearance is 1-Lipschitz, so along a segment of length L it stays >= (clear_a + clear_b - L) / 2: only
    the moves where that bound drops below ``radius`` are sampled, every radius / 2, which finds the
    minimum to within radius / 4; and only those of the ``moving`` vehicles (elsewhere it is the lower of
    the two ends' clearances).
    """
    length = np.linalg.norm(b - a, axis=1)
    out = np.minimum(clear_a, clear_b)
    idx = np.flatnonzero(moving & ((clear_a + clear_b - length) / 2 < radius))
    if idx.size:
        k = max(int(np.ceil(length[idx].max() / (0.5 * radius))), 1)
        s = np.arange(1, k) / k  # (k-1,) interior points
        pts = a[idx, None, :] + s[None, :, None] * (b[idx] - a[idx])[:, None, :]  # (M, k-1, 3)
        if len(s):
            inner = world.clearance(np.repeat(env[idx], len(s)), pts.reshape(-1, 3)).reshape(len(idx), -1)
            out[idx] = np.minimum(out[idx], inner.min(axis=1))
    return out


def _segment_goal_distance(a, b, goal) -> np.ndarray:
    """Closest approach of the segment a -> b to the goal, so a fast vehicle cannot step over it."""
    d = b - a
    dd = np.einsum("ij,ij->i", d, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.clip(np.einsum("ij,ij->i", goal - a, d) / dd, 0.0, 1.0)
    s = np.where(dd > 0, s, 1.0)
    return np.linalg.norm(a + s[:, None] * d - goal, axis=1)


class _Recorder:
    """Preallocated trajectory arrays (no growing lists in the loop)."""

    def __init__(self, max_steps: int, n: int, actuators: bool = False) -> None:
        t1 = max_steps + 1
        self.actuators = np.full((t1, n, 3), np.nan) if actuators else None
        self.pos = np.full((t1, n, 3), np.nan)
        self.heading, self.pitch, self.speed, self.clearance = (np.full((t1, n), np.nan) for _ in range(4))
        self.sonar = np.full((max_steps, n, 5), np.nan)
        self.altitude = np.full((max_steps, n), np.nan)
        self.target = np.full((max_steps, n, 2), np.nan)
        self.command = np.full((max_steps, n, 3), np.nan)
        self.last = 0

    def put_state(self, t, state: VehicleState, clearance, plant) -> None:
        self.pos[t], self.heading[t], self.pitch[t], self.speed[t] = state.pos, state.heading, state.pitch, state.speed
        self.clearance[t] = clearance
        if self.actuators is not None:  # after a flight's end they are not read (n_steps)
            self.actuators[t] = plant.actuators()
        self.last = t

    def put_obs(self, t, sonar, altitude, target, command) -> None:
        self.sonar[t], self.altitude[t], self.target[t], self.command[t] = sonar, altitude, target, command

    def finish(self, scenarios, dt_s, n_steps) -> EpisodeBatch:
        t = self.last
        return EpisodeBatch(scenarios, dt_s, self.pos[: t + 1], self.heading[: t + 1], self.pitch[: t + 1],
                            self.speed[: t + 1], self.clearance[: t + 1], self.sonar[:t], self.altitude[:t],
                            self.target[:t], self.command[:t], n_steps.copy(),
                            actuators=None if self.actuators is None else self.actuators[: t + 1])


def _metrics(b: EpisodeBatch, reached, collided, min_clearance, vehicle: VehicleParams, sonar: SonarConfig,
             path_ratio: bool = True) -> dict:
    n = len(b.scenarios)
    t_len = len(b.sonar)
    steps = np.arange(t_len)[:, None]  # (T, 1)
    alive = steps < b.n_steps[None, :]  # (T, N): periods each episode actually flew
    seg = np.linalg.norm(np.diff(b.pos, axis=0), axis=2)  # (T, N)
    path = np.where(alive, seg, 0.0).sum(axis=0)
    dh = np.abs(np.rad2deg(wrap_angle(np.diff(b.heading, axis=0))))
    dp = np.abs(np.rad2deg(np.diff(b.pitch, axis=0)))
    inside = (b.clearance[1:] < limit_distance(b.speed[1:], vehicle)) & alive
    lim = np.array([vehicle.max_heading_change_deg, vehicle.max_pitch_change_deg])
    pursuit = np.clip(b.target_angle, -lim, lim)
    planes = np.array([PLANES.index(s.plane) for s in b.scenarios])
    dev_h = np.where(planes == PLANES.index("vertical"), 0.0, np.abs(b.command[..., 0] - pursuit[..., 0]))
    dev_p = np.where(planes == PLANES.index("horizontal"), 0.0, np.abs(b.command[..., 1] - pursuit[..., 1]))
    avoiding = (np.maximum(dev_h, dev_p) > AVOIDANCE_THRESHOLD_DEG) & alive & (b.sonar.min(axis=2) < sonar.range_m)
    first = np.where(avoiding.any(axis=0), avoiding.argmax(axis=0), -1)
    avoid_from = np.where(first >= 0, b.sonar.min(axis=2)[np.maximum(first, 0), np.arange(n)], np.nan)
    avoid_shape = _avoidance_shape(b.sonar, first, alive, dev_h, dev_p, sonar)
    slow = (b.speed[1:] < STALL_SPEED_MPS) & alive
    longest_slow = _longest_run(slow)
    shortest = (np.array([np.nan if s.waypoints else shortest_path_length(s, vehicle.radius_m)
                          for s in b.scenarios]) if path_ratio else np.full(n, np.nan))
    return {
        "reached": reached.copy(),
        "collided": collided.copy(),
        "timeout": ~(reached | collided),
        "time_s": np.where(reached, b.n_steps * b.dt_s, np.nan),
        "stalled": longest_slow > STALL_PERIODS,
        "longest_stall_s": longest_slow * b.dt_s,
        "min_clearance_m": min_clearance,
        "time_inside_sc_s": inside.sum(axis=0) * b.dt_s,
        "path_length_m": path,
        "shortest_path_m": shortest,
        "path_ratio": np.where(reached, path / shortest, np.nan),
        "heading_change_deg": np.where(alive, dh, 0.0).sum(axis=0),
        "pitch_change_deg": np.where(alive, dp, 0.0).sum(axis=0),
        "avoidance_start_m": avoid_from,
        "avoidance_shape": avoid_shape,
    }


TRACK_METRICS = ("cross_track_m", "max_cross_track_m", "depth_error_m")


def _track_errors(b: EpisodeBatch, track) -> dict:
    """Mean and largest horizontal distance from the planned line, and the mean depth error, over each flight."""
    alive = np.arange(len(b.pos))[:, None] <= b.n_steps[None, :]  # (T+1, N)
    cross, depth = track.errors(b.pos)
    count = alive.sum(axis=0)
    return {"cross_track_m": np.where(alive, cross, 0.0).sum(axis=0) / count,
            "max_cross_track_m": np.where(alive, cross, 0.0).max(axis=0),
            "depth_error_m": np.where(alive, np.abs(depth), 0.0).sum(axis=0) / count}


def _avoidance_shape(ranges, first, alive, dev_h, dev_p, sonar: SonarConfig) -> np.ndarray:
    """The eq. (1) ``Shape`` code (N,) of the obstacle avoided: the first shape other than NONE that the
    sonars of the avoiding plane saw from the first avoiding command on (the horizontal triple S1, S3, S2
    when that command left the pursuit course more in heading, else the vertical S4, S3, S5); -1 where the
    episode never avoided, NONE where that plane never had two echoes at once.

    A triple's shape is NONE exactly when fewer than two of its sonars echo, so the period of that first
    shape is found from the echoes alone and ``plane_shape`` runs once per flight, at that period."""
    n = ranges.shape[1]
    if len(ranges) == 0:
        return np.full(n, -1)
    cols = np.arange(n)
    t0 = np.maximum(first, 0)
    heading_plane = dev_h[t0, cols] >= dev_p[t0, cols]  # (N,)
    triples = np.where(heading_plane[:, None], [0, 2, 1], [3, 2, 4])  # (N, 3) sonars
    echo = (ranges < sonar.range_m).view(np.int8)  # (T, N, 5)
    centre = echo[..., 2]
    echoes = np.where(heading_plane, echo[..., 0] + echo[..., 1] + centre, echo[..., 3] + echo[..., 4] + centre)
    seen = (echoes >= 2) & alive & (np.arange(len(ranges))[:, None] >= t0[None, :])
    at = ranges[seen.argmax(axis=0)[:, None], cols[:, None], triples]  # (N, 3): the triple at that period
    code = plane_shape(at[:, 0], at[:, 1], at[:, 2], theta_deg=sonar.side_angle_deg, range_m=sonar.range_m)[0]
    code = np.where(seen.any(axis=0), code, Shape.NONE)
    return np.where(first >= 0, code, -1)


def outcome_text(summary: dict) -> str:
    """``EpisodeBatch.summary()`` as one line: "40 goal, 2 collision, 0 timeout of 42 (1 stalled)"."""
    text = f"{summary['goal']} goal, {summary['collision']} collision, {summary['timeout']} timeout of " \
           f"{summary['episodes']}"
    return text + (f" ({summary['stalled']} stalled)" if summary["stalled"] else "")


def _longest_run(flags: np.ndarray) -> np.ndarray:
    """Per column of ``flags`` (T, N), the length of its longest run of True."""
    count = np.cumsum(flags, axis=0)
    at_last_false = np.maximum.accumulate(np.where(flags, 0, count), axis=0)
    return (count - at_last_false).max(axis=0, initial=0)


def shortest_path_length(scenario: Scenario, radius_m: float = 1.0, res_m: float = 2.0) -> float:
    """Shortest collision-free path start -> within goal tolerance, in the scenario's plane of motion (m).

    Computed on a grid (16-neighbour stencil, error < 3 % + a cell) with obstacles grown by the vehicle
    radius. A free-plane scenario takes the shorter of the horizontal and the vertical plane through the
    start, which bounds the 3-D shortest path from above.
    """
    planes = ("horizontal", "vertical") if scenario.plane == "free" else (scenario.plane,)
    best = np.inf
    for plane in planes:
        grid, cost = plane_cost(scenario, plane, radius_m + 0.5 * res_m, res_m=res_m)
        best = min(best, float(planner.sample(grid, cost, np.array([scenario.start]))[0]))
    return max(best - scenario.goal_tol_m, 0.0) if np.isfinite(best) else np.nan


def plane_cost(scenario: Scenario, plane: str, hard_m: float, res_m: float = 2.0, soft_m: float = 0.0,
               soft_weight: float = 0.0):
    """Grid and cost-to-go field of ``scenario`` in ``plane`` through its start (see ``planner``).

    Cached on the geometry (not the name or the disturbance), so every controller and metric of a
    process shares one computation per scenario.
    """
    fixed = scenario.start[2] if plane == "horizontal" else scenario.start[1]
    return _plane_cost(scenario.env, float(fixed), scenario.goal, scenario.bounds_lo, scenario.bounds_hi,
                       plane, float(hard_m), float(res_m), float(soft_m), float(soft_weight))


@lru_cache(maxsize=512)
def _plane_cost(env, fixed, goal, lo, hi, plane, hard_m, res_m, soft_m, soft_weight):
    grid = planner.PlaneGrid.covering(plane, lo, hi, fixed, res_m)
    pts = grid.points()
    clearance = World.single(env).clearance(np.zeros(pts.shape[0] * pts.shape[1], dtype=np.intp),
                                            pts.reshape(-1, 3)).reshape(grid.shape)
    cost = planner.cost_to_go(grid, clearance, goal, hard_m, soft_m, soft_weight)
    cost.flags.writeable = False  # shared by every caller of the cache
    return grid, cost
