"""Progress bars for the long stages, drawn by tqdm on a terminal only.

Off a terminal (a CI log, a sweep job's file) nothing is drawn: the stages' own log lines tell the story.
Without tqdm installed (the vehicle-side install) every bar is a no-op.
"""

from __future__ import annotations

import math

from fnn_torch.sim.episode import PassesAltitude


class _NoBar:
    """What ``bar`` returns without tqdm: accepts the calls the project makes, draws nothing."""

    n = 0

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix_str(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def bar(total: int | None = None, desc: str = "", unit: str = "it", draw: bool = True):
    """A tqdm bar on a terminal; disabled elsewhere, or with ``draw=False`` (a process beside the one
    drawing). Use as a context manager, or ``close()`` it."""
    if not draw:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, desc=desc, unit=unit, disable=None, leave=False, dynamic_ncols=True)


class Stepped(PassesAltitude):
    """``controller`` advancing ``progress`` (a ``bar``) by one on every control period it is asked for.

    A closed-loop run calls its controller once per period for the whole batch, so a bar of
    ``ceil(max_time / dt)`` steps shows how far the batch has flown. ``reset`` and ``observe`` pass through.
    """

    def __init__(self, controller, progress) -> None:
        self.controller, self.progress = controller, progress

    def reset(self, ctx=None) -> None:
        if hasattr(self.controller, "reset"):
            self.controller.reset(ctx)

    def observe(self, state, t_s: float) -> None:
        if hasattr(self.controller, "observe"):
            self.controller.observe(state, t_s)

    def __call__(self, sonar, target_angle, speed, *altitude, **velocity):
        command = self.controller(sonar, target_angle, speed, *altitude, **velocity)
        self.progress.update(1)
        return command


def max_periods(scenarios, dt_s: float) -> int:
    """Control periods of the longest flight in ``scenarios``: the length of a ``Stepped`` bar."""
    return math.ceil(max(s.max_time_s for s in scenarios) / dt_s)
