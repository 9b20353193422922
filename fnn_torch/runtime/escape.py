"""``TrapEscape``: a vehicle hemmed in by an obstacle follows its wall out (the Pledge algorithm). Numpy only.

A reactive controller that meets a dead end, or the bottom of a U, slows there and stops (the stop envelope
will not let it close), and its networks see no better way: it waits until the mission times out. In a
cross current it does worse: stopped, it cannot hold its place, and the current carries it onto a wall it
does not see. ``TrapEscape`` wraps such a controller with a small state machine per vehicle:

``cruise``  the controller's own command. It starts to ``follow`` when, for ``hemmed_periods`` periods in a row,
            the three forward beams S1, S2 and S3 all read an echo within ``hemmed_m`` while the commanded and
            the measured speed are at most ``slow_mps`` (the vehicle is slowing in front of something that
            closes ahead and on both sides); when, for ``stuck_periods`` periods in a row, both speeds are at
            most ``stuck_mps`` with an echo in the way (the stop envelope's own reading: ``contract.nearest_echo``
            with the file's ``stop_beams``, ``stop_width_m`` and ``stop_height_m``); or when its commands have
            turned it a full circle, net, since the mission began or it last followed a wall (its networks
            circle inside a trap).
            An invalid measured speed (NaN, inf) is never slow, as the contract reads it as the top speed.
``follow``  it keeps the obstacle on one side and follows its wall, counting its turns (Pledge's algorithm,
            as in Abelson and diSessa, *Turtle Geometry*, 1980):

            - the side: a circling vehicle follows on the way it circles (turning right, the wall on its left);
              a vehicle that has already turned more than ``tried_deg`` away from the goal (|T_H|) has tried that
              side and found it closing, so it follows the wall the other way; otherwise it turns towards the
              side beam (S1 left, S2 right) that reads the farther echo. A vehicle that cannot turn at rest
              (``steerage_mps`` > 0) never turns towards a side beam's echo nearer than it needs to stop
              (this period at its speed, braking at ``accel_mps2``, and the margin): it turns to the farther;
            - H: the full rate away from the wall while an echo in the way is within ``front_m``; half the rate
              towards the wall while its side beam reads no echo (rounding the wall's end); otherwise the wall
              beam's range is steered to ``follow_m / sin(side angle)`` (an echo at range r on a beam 30 degrees
              off the nose lies r sin 30 = r / 2 abeam: 20 m for 10 m), ``gain`` degrees per metre;
            - below the steerage speed (``steerage_mps``, the file's ``min_steerage_mps``: a fin-steered vehicle
              has no steerage at rest) H is 0: it gains way before it turns, never turning at rest;
            - V: at most ``follow_mps``, ``turn_mps`` while turning away, and within the stop envelope
              (``contract.stop_speed`` of the echo in the way, with the file's margin and deceleration): the
              vehicle keeps steerage and outruns a current instead of waiting in it;
            - P: the controller's own, with the file's altitude floor.

            The count is how far the vehicle is turned from the goal's direction, to the left: it starts at
            -T_H and adds every H, unwrapped, so a full circle counts 360 deg and a spiral does not fool it. The
            vehicle goes back to ``cruise`` when nothing is in the way and it is not turned away from the goal
            towards the side it follows (count <= 0 following to the left, >= 0 to the right: it has turned back
            at least as far as it turned away), or when neither the wall's beam nor the way ahead has had an
            echo for ``lost_periods`` periods (the wall is behind it, or it was a phantom).

An escape given the vehicle's length (``length_m``; a contract-5 file's) also keeps **close quarters**, two rules on
the controller's command before its own (a follower steers by those):

- it **remembers a lost side echo** (``contract.remember_lost_echo``), every period: the travel left before the last
  echo that S1 or S2 read within the limit distance S_c(V) and within ``memory_m`` is astern. While every beam reads
  open water and that travel is not done, H never turns towards the remembered side (``contract.keep_off_lost_echo``).
  A slow vehicle turning away from an obstacle beside it loses the obstacle from the side beam within a period or
  two; with every beam at D its networks turn back towards the goal at the full rate, and the hull sweeps into the
  obstacle the beams no longer see. ``memory_m`` (8 m: 4 m abeam on a 30 degree beam) keeps the memory to that
  close quarter: held for every echo within S_c(V) (24 m at 3.7 m/s), it kept fast vehicles from turning back to
  the goal for 20 m of travel after an echo far abeam, straight into a pillar in the blind cone between the beams
  (docs/embedding.md);
- where the command stops the vehicle (V at most ``stuck_mps``) with S3 clear and an echo of S1 or S2 in the stop
  envelope's path, it **turns away from the side echo** at the full rate (``contract.turn_off_side_echo``):
  stopped, the vehicle leaves only by turning, and at the half turn its networks gave, a cross current carried it
  onto the echo (the fault sweep's last collision).

Every command it gives is within the contract's limits: 0 <= V <= the file's top speed and within its stop
envelope (but for the creep below, which passes an echo off the nose that the envelope counts), |H| at most the
file's largest heading change. The escape decides on the readings it is given:
``TrapEscape.wrap(held)`` of a ``HeldController`` places it behind the hold, so that a lost echo is not an open
way for it either. A flight that the simulator holds in its vertical plane (``Scenario.plane == "vertical"``,
told by ``reset(ctx)``) cannot turn, and never starts to follow. It **creeps** instead where it would have
started for being stopped: with the forward beam S3 clear to ``front_m`` and every other beam's echo at least
``creep_abeam_m`` abeam of the line of travel (r sin 30 deg; within the file's path, by default 2 m either side
and 4.5 m above and below: an echo off the nose in the path, not on it), it flies at ``creep_mps``, within
``stuck_mps`` so that it stays stopped in the count. (At its pitch limit over the top of a sphere, the echo of S5
3.2 m away stops it, pitching can lift it no further, and it waits out the mission; creeping, it passes 1.6 m
from that echo and goes over.) State per
vehicle: call ``reset()`` between episodes.
"""

from __future__ import annotations

import math

import numpy as np

from fnn_torch import contract
from fnn_torch.runtime.hold import HeldController, SonarHold, Stage, reset_wrapped

CRUISE, FOLLOW = 0, 1

#: the settings and their defaults (``TrapEscape(..., **settings)``); each must be a positive number
SETTINGS = {"hemmed_m": 25.0, "slow_mps": 2.5, "stuck_mps": 0.25, "follow_m": 10.0, "front_m": 20.0,
            "gain": 0.5, "follow_mps": 2.0, "turn_mps": 1.0, "tried_deg": 10.0, "creep_mps": 0.25,
            "creep_abeam_m": 1.5, "memory_m": 8.0}
#: the counts of periods and their defaults; each must be an integer >= 1
PERIODS = {"hemmed_periods": 2, "stuck_periods": 5, "lost_periods": 5}


class TrapEscape(Stage):
    """``command = escape(sonar, target_angle, speed[, altitude])``, the wrapped controller's signature."""

    resets_alone = True  # ``reset()`` needs no simulator context

    def __init__(self, controller, max_heading_change_deg: float, range_m: float, period_s: float,
                 max_speed_mps: float, accel_mps2: float, margin_m: float, beams: str = "path",
                 side_angle_deg: float = 30.0, width_m: float = 2.0, steerage_mps: float = 0.0,
                 height_m: float | None = None, length_m: float | None = None, **settings) -> None:
        unknown = sorted(set(settings) - set(SETTINGS) - set(PERIODS))
        if unknown:
            raise ValueError(f"TrapEscape: unknown settings {unknown}; known: {sorted(SETTINGS | PERIODS)}")
        values = SETTINGS | PERIODS | settings
        limits = {"max_heading_change_deg": max_heading_change_deg, "range_m": range_m, "period_s": period_s,
                  "max_speed_mps": max_speed_mps, "accel_mps2": accel_mps2, "side_angle_deg": side_angle_deg}
        for name, value in (limits | {k: values[k] for k in SETTINGS}).items():
            if isinstance(value, bool) or not (np.isfinite(value) and value > 0):
                raise ValueError(f"TrapEscape: {name} must be a positive number, got {value!r}")
        for name in PERIODS:
            if isinstance(values[name], bool) or int(values[name]) != values[name] or values[name] < 1:
                raise ValueError(f"TrapEscape: {name} must be an integer >= 1, got {values[name]!r}")
        height_m = width_m if height_m is None else height_m  # None: S4 and S5 within width_m (older files)
        if beams not in contract.STOP_BEAMS or not all(np.isfinite(w) and w >= 0 for w in (width_m, height_m)):
            raise ValueError(f"TrapEscape: beams must be one of {contract.STOP_BEAMS} and width_m, height_m >= 0, "
                             f"got {beams!r}, {width_m!r}, {height_m!r}")
        if not (np.isfinite(margin_m) and margin_m >= 0):
            raise ValueError(f"TrapEscape: margin_m must be a number >= 0, got {margin_m!r}")
        if isinstance(steerage_mps, bool) or not (np.isfinite(steerage_mps) and 0 <= steerage_mps < max_speed_mps):
            raise ValueError(f"TrapEscape: steerage_mps must be a speed >= 0 below max_speed_mps, got {steerage_mps!r}")
        for name in ("hemmed_m", "front_m", "memory_m"):  # an echo beyond the sonar's range is never read
            if values[name] > range_m:
                raise ValueError(f"TrapEscape: {name} must not exceed the sonar range {range_m!r} m, got "
                                 f"{values[name]!r}")
        if not side_angle_deg < 90.0:
            raise ValueError(f"TrapEscape: side_angle_deg must be below 90, got {side_angle_deg!r}")
        if length_m is not None and (isinstance(length_m, bool) or not (np.isfinite(length_m) and length_m > 0)):
            raise ValueError(f"TrapEscape: length_m must be a positive number of metres or None, got {length_m!r}")
        self.controller = controller
        self.max_turn, self.range_m, self.period_s = float(max_heading_change_deg), float(range_m), float(period_s)
        self.max_speed, self.accel, self.margin = float(max_speed_mps), float(accel_mps2), float(margin_m)
        self.steerage = float(steerage_mps)
        self.length = None if length_m is None else float(length_m)  # None: no close quarters (contracts 3, 4)
        self.way = (beams, float(side_angle_deg), float(width_m), float(height_m))
        self.side_within = contract.stop_beams(*self.way)[1][:2]  # the ranges up to which S1, S2 are in the way
        self.settings = {k: (int(v) if k in PERIODS else float(v)) for k, v in values.items()}
        # the side beam's range with the wall follow_m abeam (rounded: 1 / sin 30 deg is 2 only to 1e-16)
        self.abeam_range = round(self.settings["follow_m"] / math.sin(math.radians(side_angle_deg)), 9)
        self.reset()

    @classmethod
    def wrap(cls, controller, **settings):
        """An escape matched to an ``OnnxController``'s metadata (its limits and stop envelope; a file without
        the envelope gets its rule with the vehicle's length as the margin). Given a ``HeldController``, the
        escape goes behind its hold: the result is a hold of the same settings (a new one: the two never share a
        state) around the escape around the wrapped controller."""
        if isinstance(controller, HeldController):
            hold = SonarHold(**controller.hold.settings())
            return HeldController(cls.wrap(controller.controller, **settings), hold)
        return cls.for_metadata(controller, controller.metadata, **settings)

    @classmethod
    def for_metadata(cls, controller, m, memory: bool | None = None, **settings):
        """An escape around ``controller`` with the limits, braking, steerage and stop envelope of metadata ``m``
        (a ``ControllerMetadata``; a file without the envelope gets its rule with the vehicle's length as the
        margin), with the close quarters (the memory of a lost side echo and the turn off one in the way) if
        ``memory`` (None: unless ``m`` is a contract-3 or -4 file's, whose escape has none; a contract-1 or -2 file's
        numpy stages are this version's)."""
        margin = m.stop_margin_m if m.stop_margin_m is not None else m.vehicle_length_m
        way = {"beams": m.stop_beams or "path", "side_angle_deg": m.sonar_side_angle_deg,
               "width_m": m.stop_width_m if m.stop_width_m is not None else 2.0, "height_m": m.stop_height_m}
        if memory is None:
            memory = m.contract not in (contract.CONTRACT_V3, contract.CONTRACT_V4)
        return cls(controller, m.max_heading_change_deg, m.sonar_range_m, m.control_period_s, m.max_speed_mps,
                   m.braking_mps2, margin, **way, steerage_mps=m.steerage_mps,
                   length_m=m.vehicle_length_m if memory else None, **settings)

    def reset(self, ctx=None) -> None:
        """Every vehicle back to ``cruise``, and the wrapped controller reset: with the simulator's ``ctx`` when
        given (which also says which flights are held in their vertical plane), else a wrapped hold or escape
        (``resets_alone``)."""
        self.mode = self.side = self.turned = self.hemmed = self.stuck = self.lost = self.circling = None
        self.memory = None  # (N, 2) the travel left before the lost side echo of S1, S2 is astern (m)
        # per flight, from the simulator's ctx: False where the flight is held in its vertical plane
        self.planes_can_turn = None if ctx is None else np.array([s.plane != "vertical" for s in ctx.scenarios])
        reset_wrapped(self.controller, ctx)

    def _state(self, n: int) -> None:
        if self.mode is None or len(self.mode) != n:
            self.mode = np.full(n, CRUISE)
            self.side, self.turned = np.ones(n), np.zeros(n)
            self.hemmed, self.stuck, self.lost = (np.zeros(n, dtype=int) for _ in range(3))
            self.circling = np.zeros(n)  # the net turn in cruise since the mission's start or the last escape
            self.memory = np.zeros((n, 2))

    def __call__(self, sonar, target_angle, speed, *altitude, **velocity) -> np.ndarray:
        """Commands (N, 3) for N vehicles, or (3,) for one vehicle's sonar (5,) (then each input is one
        vehicle's: target_angle (2,), speed (1,) or a number, altitude (1,)); the wrapped controller is called
        with the inputs as given (``velocity`` only reaches a wrapped controller that reads it: the escape's own
        rules read the target angles as given, so ``DriftCorrection`` goes in front of the escape)."""
        raw = np.asarray(sonar)
        one = raw.shape == (5,)
        if not one and (raw.ndim != 2 or raw.shape[1] != 5):
            raise ValueError(f"TrapEscape: sonar must have shape (N, 5) or (5,), got {raw.shape}")
        command = np.array(self.controller(sonar, target_angle, speed, *altitude, **velocity), dtype=float)
        raw = raw.reshape(-1, 5).astype(float)
        command = command.reshape(len(raw), 3)
        self._state(len(raw))
        v = np.abs(np.asarray(speed, dtype=float).reshape(-1))
        v = np.where(np.isfinite(v), v, np.inf)  # as the contract reads it: an invalid speed is not slow
        d = contract.clean_sonar(raw, self.range_m)  # NaN: 0 m, no echo: D
        ahead = contract.nearest_echo(d, self.range_m, *self.way)[:, 0]  # d is clean already: cleaning is idempotent
        t_h = np.asarray(target_angle, dtype=float).reshape(-1, 2)[:, 0]
        t_h = contract.wrap_deg(np.where(np.isfinite(t_h), t_h, 0.0))
        if self.length is not None:  # contract 5: the close quarters bound the controller's command first
            command[:] = self._close_quarters(command, d, v)
        self._stop_following(d, ahead)
        self._start_following(command, v, d, ahead, t_h)
        self._creep(command, d)
        following = self.mode == FOLLOW
        if following.any():
            h, speed_cap = self._follow(d, ahead, v)
            command[following, 0] = h[following]
            command[following, 2] = speed_cap[following]
            self.turned = np.where(following, self.turned + h, self.turned)
        return command[0] if one else command

    def _close_quarters(self, command, d, v) -> np.ndarray:
        """The command under the close quarters (the module's docstring): the memory of a lost side echo, at the
        clean speed (an invalid one is the top), then the turn off a side echo in the way."""
        speed = np.minimum(v, self.max_speed)[:, None]
        self.memory = contract.remember_lost_echo(self.memory, d, speed, self.max_turn / self.period_s, self.length,
                                                  self.period_s, self.way[1], self.settings["memory_m"])
        h = contract.keep_off_lost_echo(command[:, :1], self.memory, d, self.range_m)
        return contract.turn_off_side_echo(np.concatenate([h, command[:, 1:]], axis=1), d, self.range_m,
                                           self.side_within, self.settings["stuck_mps"], self.max_turn)

    def _wall(self, d) -> np.ndarray:
        return np.where(self.side > 0, d[:, 1], d[:, 0])  # following with the wall on the right reads S2

    def _stop_following(self, d, ahead) -> None:
        following = self.mode == FOLLOW
        if not following.any():  # every vehicle cruising (most periods): nothing to stop
            self.lost[:] = 0
            return
        clear = ahead >= self.range_m
        self.lost = np.where(following & clear & (self._wall(d) >= self.range_m), self.lost + 1, 0)
        back = (self.side * self.turned <= 0.0) & clear
        self.mode = np.where(following & (back | (self.lost >= self.settings["lost_periods"])), CRUISE, self.mode)

    def _start_following(self, command, v, d, ahead, t_h) -> None:
        s = self.settings
        cruising = self.mode == CRUISE
        slow = (command[:, 2] <= s["slow_mps"]) & (v <= s["slow_mps"])
        closed = (d[:, :3] < s["hemmed_m"]).all(axis=1)
        stopped = (command[:, 2] <= s["stuck_mps"]) & (v <= s["stuck_mps"]) & (ahead < self.range_m)
        self.hemmed = np.where(cruising & slow & closed, self.hemmed + 1, 0)
        self.stuck = np.where(cruising & stopped, self.stuck + 1, 0)
        h = command[:, 0]
        self.circling = self.circling + np.where(cruising & np.isfinite(h), h, 0.0)
        circled = np.abs(self.circling) >= 360.0
        start = (self.hemmed >= s["hemmed_periods"]) | (self.stuck >= s["stuck_periods"]) | circled
        if self.planes_can_turn is not None and len(self.planes_can_turn) == len(start):
            start &= self.planes_can_turn  # (a batch of another size than the ctx told: every vehicle can turn)
        if not start.any():  # most periods: no vehicle starts
            return
        farther = np.where(d[:, 0] >= d[:, 1], 1.0, -1.0)  # +1: turn left, the wall on the right
        side = np.where(np.abs(t_h) > s["tried_deg"], np.sign(t_h), farther)  # T_H < 0: it turned left
        side = np.where(circled, np.sign(self.circling), side)  # circling: on the way it circles
        if self.steerage > 0:  # no turn at rest: never towards a side beam's echo nearer than it can stop
            toward = np.where(side > 0, d[:, 0], d[:, 1])
            side = np.where(toward < self._reach(v), farther, side)
        self.side = np.where(start, side, self.side)
        self.turned = np.where(start, -t_h, self.turned)
        self.mode = np.where(start, FOLLOW, self.mode)
        self.hemmed = np.where(start, 0, self.hemmed)
        self.stuck = np.where(start, 0, self.stuck)
        self.circling = np.where(start, 0.0, self.circling)

    def _creep(self, command, d) -> None:
        """A stopped vehicle that cannot turn creeps past an echo off its nose (the module's docstring)."""
        if self.planes_can_turn is None or len(self.planes_can_turn) != len(command):
            return
        s = self.settings
        abeam = np.delete(d, 2, axis=1).min(axis=1) * math.sin(math.radians(self.way[1]))
        creep = (~self.planes_can_turn & (self.mode == CRUISE) & (self.stuck >= s["stuck_periods"])
                 & (d[:, 2] >= s["front_m"]) & (abeam >= s["creep_abeam_m"]))
        command[:, 2] = np.where(creep, np.maximum(command[:, 2], s["creep_mps"]), command[:, 2])

    def _reach(self, v):
        """How far a vehicle at speed ``v`` travels before it stops short by the margin: this period at v, then
        braking at ``accel``."""
        return v * self.period_s + v * v / (2.0 * self.accel) + self.margin

    def _follow(self, d, ahead, v) -> tuple[np.ndarray, np.ndarray]:
        s = self.settings
        wall = self._wall(d)
        h = np.minimum(np.maximum(self.side * s["gain"] * (self.abeam_range - wall), -self.max_turn), self.max_turn)
        h = np.where(wall >= self.range_m, -0.5 * self.side * self.max_turn, h)
        blocked = ahead < s["front_m"]
        h = np.where(blocked, self.side * self.max_turn, h)
        h = np.where(v < self.steerage, 0.0, h)  # no steerage way: it gains way before it turns
        cap = contract.stop_speed(ahead[:, None], self.accel, self.period_s, self.margin)[:, 0]
        cap = np.minimum(cap, np.where(blocked, s["turn_mps"], s["follow_mps"]))
        return h, np.minimum(np.maximum(cap, 0.0), self.max_speed)
