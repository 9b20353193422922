"""``TrapEscape``: a vehicle that has stopped in front of an obstacle turns until its way is open. Numpy only.

A reactive controller that meets a dead end, or the bottom of a U, stops there (the stop envelope will not
let it close, and its networks see no better way), and waits until the mission times out. ``TrapEscape``
wraps such a controller with a small state machine per vehicle:

``cruise``  the controller's own command. After ``stuck_periods`` periods in a row with the commanded and
            the measured speed at most ``stuck_speed_mps`` while an echo is in the way, it turns. "In the
            way" is the stop envelope's own reading (``contract.nearest_echo`` with the file's
            ``stop_beams`` and ``stop_width_m``; S3 alone for a file without the envelope) below D.
``turn``    H = the largest heading change, towards the side whose side beam (S1 left, S2 right) read the
            farther echo when it stopped, and V = 0, until nothing is in the way.
``leave``   the controller flies on, but with T_H = 0: it keeps avoiding what its sonars see, without turning
            back to the goal, for ``leave_m`` metres of travel, doubled at each escape of the same flight
            (50, 100, 200 m, ...), so that a trap deeper than the first try is left too. Then ``cruise``.
            A vehicle that gets stuck again while leaving turns again.

Every command it gives is within the contract's limits: V = 0 while turning, and the controller's own
command (its graph's limits and stop envelope included) otherwise. A vehicle that cannot turn (a flight held
in the vertical plane) stays in ``turn``. State per vehicle: call ``reset()`` between episodes.
"""

from __future__ import annotations

import numpy as np

from fnn_torch import contract
from fnn_torch.runtime.hold import HeldController

CRUISE, TURN, LEAVE = 0, 1, 2


class TrapEscape:
    """``command = escape(sonar, target_angle, speed[, altitude])``, the wrapped controller's signature."""

    def __init__(self, controller, max_heading_change_deg: float, range_m: float, period_s: float,
                 stuck_periods: int = 5, stuck_speed_mps: float = 0.25, leave_m: float = 50.0,
                 beams: str = "forward", side_angle_deg: float = 30.0, width_m: float = 0.0) -> None:
        for name, value in (("max_heading_change_deg", max_heading_change_deg), ("range_m", range_m),
                            ("period_s", period_s), ("stuck_speed_mps", stuck_speed_mps), ("leave_m", leave_m),
                            ("side_angle_deg", side_angle_deg)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"TrapEscape: {name} must be a positive number, got {value!r}")
        if int(stuck_periods) != stuck_periods or stuck_periods < 1:
            raise ValueError(f"TrapEscape: stuck_periods must be an integer >= 1, got {stuck_periods!r}")
        if beams not in contract.STOP_BEAMS or not (np.isfinite(width_m) and width_m >= 0):
            raise ValueError(f"TrapEscape: beams must be one of {contract.STOP_BEAMS} and width_m >= 0, got "
                             f"{beams!r}, {width_m!r}")
        self.controller = controller
        self.max_turn, self.range_m, self.period_s = float(max_heading_change_deg), float(range_m), float(period_s)
        self.stuck_periods, self.stuck_speed = int(stuck_periods), float(stuck_speed_mps)
        self.leave_m = float(leave_m)
        self.way = (beams, float(side_angle_deg), float(width_m))
        self.reset()

    @classmethod
    def wrap(cls, controller, **kw) -> TrapEscape:
        """An escape matched to an ``OnnxController``'s (or a held one's) metadata, its stop envelope included."""
        m = controller.metadata
        way = {"beams": m.stop_beams or "forward", "side_angle_deg": m.sonar_side_angle_deg,
               "width_m": m.stop_width_m or 0.0}
        return cls(controller, m.max_heading_change_deg, m.sonar_range_m, m.control_period_s, **(way | kw))

    @property
    def reads_altitude(self) -> bool:
        return bool(getattr(self.controller, "reads_altitude", False))

    def reset(self, ctx=None) -> None:
        """Every vehicle back to ``cruise``, and the wrapped controller reset: with the simulator's ``ctx`` when
        given, else a wrapped hold or escape (whose ``reset`` needs none)."""
        self.mode = self.side = self.stuck = self.escapes = self.left_m = None
        inner = getattr(self.controller, "reset", None)
        if inner is not None and ctx is not None:
            inner(ctx)
        elif isinstance(self.controller, (TrapEscape, HeldController)):
            inner()

    def _state(self, n: int) -> None:
        if self.mode is None or len(self.mode) != n:
            self.mode = np.full(n, CRUISE)
            self.side = np.ones(n)
            self.stuck = np.zeros(n, dtype=int)
            self.escapes = np.zeros(n, dtype=int)
            self.left_m = np.zeros(n)

    def __call__(self, sonar, target_angle, speed, *altitude) -> np.ndarray:
        raw = np.asarray(sonar)
        if raw.ndim != 2 or raw.shape[1] != 5:
            raise ValueError(f"TrapEscape: sonar must have shape (N, 5), got {raw.shape}")
        v = np.asarray(speed, dtype=float).reshape(-1)
        v = np.where(np.isfinite(v), np.abs(v), 0.0)
        self._state(len(raw))
        sonar = raw.astype(float)
        blocked = contract.nearest_echo(sonar, self.range_m, *self.way)[:, 0] < self.range_m  # NaN: 0 m
        self._leave(v)
        self._stop_turning(blocked)
        target = np.array(target_angle)  # a copy: T_H is replaced while leaving
        target[self.mode == LEAVE, 0] = 0.0
        command = np.array(self.controller(raw, target, speed, *altitude), dtype=float)
        self._start_turning(command, v, blocked, sonar)
        turning = self.mode == TURN
        command[turning, 0] = self.side[turning] * self.max_turn
        command[turning, 2] = 0.0
        return command

    def _leave(self, v) -> None:
        leaving = self.mode == LEAVE
        self.left_m = np.where(leaving, self.left_m - v * self.period_s, self.left_m)
        self.mode = np.where(leaving & (self.left_m <= 0.0), CRUISE, self.mode)

    def _stop_turning(self, blocked) -> None:
        opened = (self.mode == TURN) & ~blocked
        self.left_m = np.where(opened, self.leave_m * 2.0 ** self.escapes, self.left_m)
        self.escapes = self.escapes + opened
        self.mode = np.where(opened, LEAVE, self.mode)

    def _start_turning(self, command, v, blocked, sonar) -> None:
        slow = (command[:, 2] <= self.stuck_speed) & (v <= self.stuck_speed)
        self.stuck = np.where((self.mode != TURN) & slow & blocked, self.stuck + 1, 0)
        start = self.stuck >= self.stuck_periods
        left, right = np.nan_to_num(sonar[:, 0], nan=0.0), np.nan_to_num(sonar[:, 1], nan=0.0)
        self.side = np.where(start, np.where(left >= right, 1.0, -1.0), self.side)
        self.mode = np.where(start, TURN, self.mode)
        self.stuck = np.where(start, 0, self.stuck)

    def __getattr__(self, name):  # metadata, path, session: those of the wrapped controller
        try:
            inner = self.__dict__["controller"]
        except KeyError:
            raise AttributeError(name) from None
        return getattr(inner, name)

