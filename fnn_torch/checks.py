"""Field checks of the configuration dataclasses, one wording for every config.

Each check reads fields of a dataclass instance in its ``__post_init__`` and raises a ValueError that names
the class, the field, what was expected and what was given: ``SonarConfig.range_m must be a finite number
> 0, got -5``. Booleans are not numbers here (``True`` is no range). This module imports nothing of the
package, so every room may use it.
"""

from __future__ import annotations

import math
import numbers


def _fail(obj, name: str, want: str) -> None:
    raise ValueError(f"{type(obj).__name__}.{name} must be {want}, got {getattr(obj, name)!r}")


def _number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def finite(obj, *names: str) -> None:
    """Each field a finite real number."""
    for name in names:
        if not _number(getattr(obj, name)):
            _fail(obj, name, "a finite number")


def positive(obj, *names: str) -> None:
    """Each field a finite number > 0."""
    for name in names:
        v = getattr(obj, name)
        if not (_number(v) and v > 0):
            _fail(obj, name, "a finite number > 0")


def non_negative(obj, *names: str) -> None:
    """Each field a finite number >= 0."""
    for name in names:
        v = getattr(obj, name)
        if not (_number(v) and v >= 0):
            _fail(obj, name, "a finite number >= 0")


def probability(obj, *names: str) -> None:
    """Each field a probability in [0, 1]."""
    for name in names:
        v = getattr(obj, name)
        if not (_number(v) and 0 <= v <= 1):
            _fail(obj, name, "a probability in [0, 1]")


def integer(obj, *names: str, low: int = 1, none: bool = False) -> None:
    """Each field an int >= ``low``; with ``none``, None is allowed too."""
    for name in names:
        v = getattr(obj, name)
        if v is None and none:
            continue
        if not (isinstance(v, numbers.Integral) and not isinstance(v, bool) and v >= low):
            _fail(obj, name, ("None or " if none else "") + f"an int >= {low}")


def boolean(obj, *names: str) -> None:
    """Each field True or False."""
    for name in names:
        if not isinstance(getattr(obj, name), bool):
            _fail(obj, name, "true or false")


def one_of(obj, name: str, options) -> None:
    """The field one of ``options``."""
    if getattr(obj, name) not in options:
        _fail(obj, name, f"one of {tuple(options)}")
