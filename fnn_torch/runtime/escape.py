"""``TrapEscape``: a vehicle that has stopped in front of an obstacle turns until its way is open. Numpy only.

A reactive controller that meets a dead end, or the bottom of a U, stops there (the stop envelope will not
let it close, and its networks see no better way), and waits until the mission times out. ``TrapEscape``
wraps such a controller with a small state machine per vehicle:

``cruise``  the controller's own command. After ``stuck_periods`` periods in a row with the commanded and
            the measured speed at most ``stuck_speed_mps`` while an echo is ahead (S3 < D), it turns.
``turn``    H = the largest heading change, towards the side whose side beam (S1 left, S2 right) read the
            farther echo when it stopped, and V = 0, until the forward beam reads no echo (S3 >= D).
``leave``   the controller flies on, but with T_H = 0: it keeps avoiding what its sonars see, without turning
            back to the goal, for ``leave_m`` metres of travel, doubled at each escape of the same flight
            (50, 100, 200 m, ...), so that a trap deeper than the first try is left too. Then ``cruise``.

Every command it gives is within the contract's limits: V = 0 while turning, and the controller's own
command (its graph's limits and stop envelope included) otherwise. A vehicle that cannot turn (a flight held
in the vertical plane) stays in ``turn``. State per vehicle: call ``reset()`` between episodes.
"""

from __future__ import annotations

import numpy as np

CRUISE, TURN, LEAVE = 0, 1, 2


class TrapEscape:
    """``command = escape(sonar, target_angle, speed[, altitude])``, the wrapped controller's signature."""

    def __init__(self, controller, max_heading_change_deg: float, range_m: float, period_s: float,
                 stuck_periods: int = 5, stuck_speed_mps: float = 0.25, leave_m: float = 50.0) -> None:
        for name, value in (("max_heading_change_deg", max_heading_change_deg), ("range_m", range_m),
                            ("period_s", period_s), ("stuck_speed_mps", stuck_speed_mps), ("leave_m", leave_m)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"TrapEscape: {name} must be a positive number, got {value!r}")
        if int(stuck_periods) != stuck_periods or stuck_periods < 1:
            raise ValueError(f"TrapEscape: stuck_periods must be an integer >= 1, got {stuck_periods!r}")
        self.controller = controller
        self.max_turn, self.range_m, self.period_s = float(max_heading_change_deg), float(range_m), float(period_s)
        self.stuck_periods, self.stuck_speed = int(stuck_periods), float(stuck_speed_mps)
        self.leave_m = float(leave_m)
        self.reset()

    @classmethod
    def wrap(cls, controller, **kw) -> TrapEscape:
        """An escape matched to an ``OnnxController``'s (or a held one's) metadata."""
        m = controller.metadata
        return cls(controller, m.max_heading_change_deg, m.sonar_range_m, m.control_period_s, **kw)

    @property
    def reads_altitude(self) -> bool:
        return bool(getattr(self.controller, "reads_altitude", False))

    def reset(self, ctx=None) -> None:
        """Every vehicle back to ``cruise`` (and the wrapped controller reset, given the simulator's ``ctx``)."""
        self.mode = self.side = self.stuck = self.escapes = None
        self.left_m = None
        inner = getattr(self.controller, "reset", None)
        if inner is not None and ctx is not None:
            inner(ctx)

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
        target = np.array(target_angle)  # a copy: T_H is replaced while leaving
        v = np.asarray(speed, dtype=float).reshape(-1)
        self._state(len(raw))
        target[self.mode == LEAVE, 0] = 0.0
        command = np.array(self.controller(raw, target, speed, *altitude), dtype=float)
        sonar = raw.astype(float)
        ahead = np.nan_to_num(sonar[:, 2], nan=0.0) < self.range_m  # an echo ahead (NaN: fail safe)
        self._leave(v)
        self._stop_turning(ahead)
        self._start_turning(command, v, ahead, sonar)
        turning = self.mode == TURN
        command[turning, 0] = self.side[turning] * self.max_turn
        command[turning, 2] = 0.0
        return command

    def _leave(self, v) -> None:
        leaving = self.mode == LEAVE
        self.left_m = np.where(leaving, self.left_m - np.where(np.isfinite(v), np.abs(v), 0.0) * self.period_s,
                               self.left_m)
        self.mode = np.where(leaving & (self.left_m <= 0.0), CRUISE, self.mode)

    def _stop_turning(self, ahead) -> None:
        opened = (self.mode == TURN) & ~ahead
        self.left_m = np.where(opened, self.leave_m * 2.0 ** self.escapes, self.left_m)
        self.escapes = self.escapes + opened
        self.mode = np.where(opened, LEAVE, self.mode)

    def _start_turning(self, command, v, ahead, sonar) -> None:
        slow = (command[:, 2] <= self.stuck_speed) & (np.where(np.isfinite(v), np.abs(v), 0.0) <= self.stuck_speed)
        cruising = self.mode == CRUISE
        self.stuck = np.where(cruising & slow & ahead, self.stuck + 1, 0)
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

