"""``SonarHold``: a lost echo is not open water. Numpy only.

A real sonar that loses an echo reports no return, which reads exactly like open water, and a memoryless
controller turns back into the obstacle it was avoiding (the fault sweep's main failure). ``SonarHold``
keeps each beam's last echo through up to ``hold_periods`` missing returns, closing it by the distance the
vehicle travels meanwhile (``speed * period``, the fastest a static obstacle can approach along a beam). So
for a static obstacle and the speed over ground the held reading is never farther than the truth; a
current across the beam or a turn can close a side beam faster, which the hold does not model (pass the
speed over ground where the vehicle knows it). A beam that stays silent longer than that is believed,
except by a vehicle at rest: at a speed of at most ``stopped_mps`` an echo seen in at least ``stopped_confirm``
periods of one run (3; at rest a hold bridges the run, it does not break it) is held up to ``stopped_periods``
(10). A vehicle
stopped in front of an obstacle by the stop envelope closes nothing, so its echo is as true after ten periods
as after two, while believing a run of dropouts there means accelerating into the obstacle (the fault sweep's
last collisions: three dropouts in a row at 30 %). A spurious echo, a glimpse of one period, is held no longer
at rest than under way: held ten periods, spurious echoes kept vehicles that start at rest waiting.
With ``confirm`` > 1 only an echo seen that many periods in a row is held, so that a spurious short
echo or noise on an open-water reading (D minus a metre, once) never becomes a phantom obstacle. The
default is 1: confirm = 2 leaves single glimpses of an obstacle at the edge of the range unheld, so in a
cross current the avoidance begins too late, while confirm = 1 holds a spurious echo for two periods too
(the fault sweep measures both; docs/results.md).

NaN readings pass through untouched: the controller treats them as an obstacle at 0 m (fail-safe). For the
hold a NaN counts as a lost echo, so an echo before it is still held after it (echo 10 m, NaN, no return
reads 10 m, NaN, 10 m minus the travel). The filter is stateful: call ``reset()`` between episodes or
vehicles.
"""

from __future__ import annotations

import numpy as np

STOPPED_PERIODS = 10  # the hold of a vehicle at rest (periods), ...
STOPPED_MPS = 0.25  # ... at a speed of at most this (m/s; the trap escape's stuck_mps), ...
STOPPED_CONFIRM = 3  # ... of an echo seen at least this many periods in a row


class SonarHold:
    """``held = hold(sonar, speed)``: sonar (5,) or (N, 5) metres, speed scalar, (N,) or (N, 1) m/s."""

    def __init__(self, range_m: float, period_s: float, hold_periods: int = 2, confirm: int = 1,
                 stopped_periods: int | None = None, stopped_mps: float = STOPPED_MPS,
                 stopped_confirm: int = STOPPED_CONFIRM) -> None:
        if not (np.isfinite(range_m) and range_m > 0):
            raise ValueError(f"SonarHold: range_m must be a positive number of metres, got {range_m!r}")
        if not (np.isfinite(period_s) and period_s > 0):
            raise ValueError(f"SonarHold: period_s must be a positive number of seconds, got {period_s!r}")
        if int(hold_periods) != hold_periods or hold_periods < 0:
            raise ValueError(f"SonarHold: hold_periods must be an integer >= 0, got {hold_periods!r}")
        if int(confirm) != confirm or confirm < 1:
            raise ValueError(f"SonarHold: confirm must be an integer >= 1 (periods), got {confirm!r}")
        if stopped_periods is None:  # a hold that is off stays off at rest
            stopped_periods = max(STOPPED_PERIODS, hold_periods) if hold_periods > 0 else 0
        if int(stopped_periods) != stopped_periods or stopped_periods < hold_periods:
            raise ValueError(f"SonarHold: stopped_periods must be an integer >= hold_periods ({hold_periods}), got "
                             f"{stopped_periods!r}")
        if isinstance(stopped_mps, bool) or not (np.isfinite(stopped_mps) and stopped_mps >= 0):
            raise ValueError(f"SonarHold: stopped_mps must be a speed >= 0 m/s, got {stopped_mps!r}")
        if int(stopped_confirm) != stopped_confirm or stopped_confirm < 1:
            raise ValueError(f"SonarHold: stopped_confirm must be an integer >= 1 (periods), got {stopped_confirm!r}")
        self.range_m, self.period_s, self.hold_periods = float(range_m), float(period_s), int(hold_periods)
        self.confirm, self.stopped_periods, self.stopped_mps = int(confirm), int(stopped_periods), float(stopped_mps)
        self.stopped_confirm = int(stopped_confirm)
        self.reset()

    def settings(self) -> dict:
        """The keywords that make an equal hold (with a fresh state): ``SonarHold(**hold.settings())``."""
        return {"range_m": self.range_m, "period_s": self.period_s, "hold_periods": self.hold_periods,
                "confirm": self.confirm, "stopped_periods": self.stopped_periods, "stopped_mps": self.stopped_mps,
                "stopped_confirm": self.stopped_confirm}

    @property
    def rests(self) -> bool:
        """Whether it holds longer at rest (a hold written before that, or one set so, holds alike)."""
        return self.stopped_periods > self.hold_periods

    @classmethod
    def for_controller(cls, controller, hold_periods: int = 2) -> SonarHold:
        """A hold matched to an ``OnnxController``'s sonar range and control period (its metadata), with the hold
        at rest that a stateful file (contract 3 to 5) states (one written before it holds as long at rest as under
        way); a contract-1 or -2 file, which holds no hold, gets this version's (``STOPPED_PERIODS``)."""
        meta = controller.metadata
        if meta.hold_periods is None:
            return cls(meta.sonar_range_m, meta.control_period_s, hold_periods)
        own = meta.hold_settings()
        rests = own["stopped_periods"] > own["hold_periods"]
        own["stopped_periods"] = max(own["stopped_periods"], hold_periods) if rests else hold_periods
        return cls(**own | {"hold_periods": hold_periods})

    def limit(self, v, streak):
        """The periods an echo is held at speed ``v`` (m/s, >= 0) after ``streak`` periods in a row with it:
        ``stopped_periods`` at rest after ``stopped_confirm``."""
        rest = (v <= self.stopped_mps) & (streak >= self.stopped_confirm)
        return np.where(rest, self.stopped_periods, self.hold_periods)

    def reset(self) -> None:
        """Forget every held echo (a new episode, or a new set of vehicles)."""
        self._last = None  # (N, 5) last echo, closed by the travel since; inf = nothing held
        self._age = None  # (N, 5) periods the echo has been held
        self._streak = None  # (N, 5) periods in a row with an echo

    def __call__(self, sonar, speed) -> np.ndarray:
        raw = np.asarray(sonar)
        if raw.ndim not in (1, 2) or raw.shape[-1] != 5:
            raise ValueError(f"SonarHold: sonar must have shape (5,) or (N, 5), got {raw.shape}")
        if raw.dtype.kind not in "fiu":
            raise ValueError(f"SonarHold: sonar must hold real numbers, got dtype {raw.dtype}")
        v = np.asarray(speed, dtype=float).reshape(-1)
        n = 1 if raw.ndim == 1 else len(raw)
        if v.size not in (1, n):
            raise ValueError(f"SonarHold: speed must be one value or one per vehicle ({n}), got shape "
                             f"{np.shape(speed)}")
        # a speed that is not a number closes a held echo to 0 m: fail-safe, like the controller's own rule
        v = np.where(np.isfinite(v), np.abs(v), np.inf)
        if raw.ndim == 1:
            return self._one(raw, float(v[0]))
        return self._batch(raw, v[:, None] if v.size == n else v[None, :1])

    def _state(self, shape) -> None:
        if self._last is None or self._last.shape != shape:
            self._last = np.full(shape, np.inf)
            self._age = np.zeros(shape, dtype=int)
            self._streak = np.zeros(shape, dtype=int)

    def _batch(self, raw: np.ndarray, v: np.ndarray) -> np.ndarray:
        x = raw.astype(float, copy=False)
        self._state(x.shape)
        invalid = np.isnan(x)
        silent = x >= self.range_m  # no return (reads D or +inf); NaN compares False
        with np.errstate(invalid="ignore"):  # inf - inf when a NaN speed closes an unheld beam
            held = np.maximum(self._last - v * self.period_s, 0.0)
        hold = (silent | invalid) & np.isfinite(self._last) & (self._age < self.limit(v, self._streak))
        out = np.where(hold & ~invalid, held, x)  # NaN stays NaN (0 m to the controller)
        self._age = np.where(hold, self._age + 1, 0)
        echo = ~silent & ~invalid
        # at rest the streak of a held echo lives on through its hold (the rest hold reads it); under way, or for a
        # hold that never rests, a lost echo ends it
        self._streak = np.where(echo, self._streak + 1, np.where(hold & (v <= self.stopped_mps) & self.rests,
                                                                 self._streak, 0))
        confirmed = echo & (self._streak >= self.confirm)
        self._last = np.where(hold, held, np.where(confirmed, np.maximum(x, 0.0), np.inf))
        return out.astype(raw.dtype if raw.dtype.kind == "f" else float, copy=False)

    def _one(self, raw: np.ndarray, v: float) -> np.ndarray:
        """The same rule for one vehicle in plain floats (a control loop's path: a few microseconds)."""
        self._state((5,))
        last, age, streak = self._last, self._age, self._streak
        out = raw.astype(raw.dtype if raw.dtype.kind == "f" else float)  # a copy
        closing = v * self.period_s
        at_rest = v <= self.stopped_mps
        for k, x in enumerate(raw.tolist()):
            invalid = x != x  # NaN
            if x >= self.range_m or invalid:  # no return, or no valid one: a lost echo for the hold
                rest = at_rest and streak[k] >= self.stopped_confirm
                limit = self.stopped_periods if rest else self.hold_periods
                if last[k] != np.inf and age[k] < limit:
                    if not (self.rests and at_rest):
                        streak[k] = 0
                    held = max(last[k] - closing, 0.0)
                    last[k], age[k] = held, age[k] + 1
                    if not invalid:  # NaN stays NaN (0 m to the controller)
                        out[k] = held
                    continue
                last[k], age[k], streak[k] = np.inf, 0, 0
            else:
                age[k] = 0
                streak[k] += 1
                last[k] = max(x, 0.0) if streak[k] >= self.confirm else np.inf
        return out


def reset_wrapped(controller, ctx=None) -> None:
    """Reset what a runtime stage wraps: with the simulator's ``ctx`` when given, else only a stage whose
    ``reset`` needs none (``resets_alone``: a hold or an escape; a simulator controller may need the ctx)."""
    inner = getattr(controller, "reset", None)
    if inner is not None and ctx is not None:
        inner(ctx)
    elif getattr(controller, "resets_alone", False):
        inner()


class Stage:
    """A runtime stage around ``self.controller``: what the stage does not define itself (metadata, path,
    session, ...) is the wrapped controller's; ``unwrapped`` is the stateless controller inside every stage."""

    @property
    def unwrapped(self):
        return getattr(self.controller, "unwrapped", self.controller)

    @property
    def reads_altitude(self) -> bool:
        return bool(getattr(self.controller, "reads_altitude", False))

    def __getattr__(self, name):
        try:
            inner = self.__dict__["controller"]
        except KeyError:  # not initialised yet (copy, pickle): no recursion, a plain AttributeError
            raise AttributeError(name) from None
        return getattr(inner, name)


class HeldController(Stage):
    """A controller whose sonar readings pass through a ``SonarHold`` first (same call signature).

    ``reset(ctx=None)`` clears the hold; given the simulator's ``ctx`` (it calls ``reset(ctx)`` before each
    batch of episodes) it also resets the wrapped controller, if that has a ``reset``, and without one a wrapped
    runtime stage (``resets_alone``, e.g. a ``TrapEscape``).
    """

    resets_alone = True  # ``reset()`` needs no simulator context (a wrapping stage may call it)

    def __init__(self, controller, hold: SonarHold) -> None:
        self.controller, self.hold = controller, hold

    @classmethod
    def wrap(cls, controller, hold_periods: int = 2) -> HeldController:
        return cls(controller, SonarHold.for_controller(controller, hold_periods))

    def reset(self, ctx=None) -> None:
        self.hold.reset()
        reset_wrapped(self.controller, ctx)

    def __call__(self, sonar, target_angle, speed, *altitude, **velocity) -> np.ndarray:
        return self.step(sonar, target_angle, speed, *altitude, **velocity)

    def step(self, sonar, target_angle, speed, *altitude, **velocity) -> np.ndarray:
        """The wrapped controller's command for the held sonar; ``altitude`` (and ``velocity``, to a wrapped
        controller that reads it) passes through unchanged."""
        return self.controller(self.hold(sonar, speed), target_angle, speed, *altitude, **velocity)
