"""Argument validators shared by the library's public functions and the command line.

Every message quotes the bad value with :func:`quote` (``repr`` bounded to 80 characters, and never
expanded past that: a hostile value cannot make the message huge or slow).

>>> check_count("max_iter", 5)
5
>>> check_count("max_iter", -1)
Traceback (most recent call last):
    ...
ValueError: max_iter must be an integer >= 1; got -1
"""

from __future__ import annotations

import math
import numbers
import reprlib
from typing import Any

__all__ = ["quote", "check_count", "check_positive", "check_probability", "check_world"]

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxstring = 60
_REPR.maxother = 60
for _k in ("maxlist", "maxtuple", "maxdict", "maxset", "maxfrozenset", "maxdeque", "maxarray"):
    setattr(_REPR, _k, 6)


def quote(value: Any, limit: int = 80) -> str:
    """``repr(value)`` truncated to ``limit`` characters, computed without expanding big values.

    Nested containers (a YAML alias bomb, a huge list) are abbreviated by :mod:`reprlib` before the
    text is cut, so the cost is bounded whatever the value.

    >>> quote("abc")
    "'abc'"
    >>> len(quote(list(range(10**6)))) <= 80
    True
    """
    try:
        text = _REPR.repr(value)
    except Exception:  # noqa: BLE001 - a __repr__ that raises must not hide the real error
        text = f"<{type(value).__name__} object>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_count(name: str, value: Any, *, minimum: int = 1) -> int:
    """An integer option (``max_iter``, ``stride``) >= ``minimum``; bools and floats are refused."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {quote(value)}")
    return int(value)


def check_positive(name: str, value: Any) -> float:
    """A finite number > 0 (``tol``, ``spacing``)."""
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        v = math.nan
    if isinstance(value, bool) or not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0; got {quote(value)}")
    return v


def check_probability(name: str, value: Any) -> float:
    """A discount factor γ in (0, 1]."""
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        v = math.nan
    if isinstance(value, bool) or not (0.0 < v <= 1.0):
        raise ValueError(f"{name} must be a number in (0, 1]; got {quote(value)}")
    return v


def check_world(name: str, world: Any) -> None:
    """Refuse anything but a :class:`~hjbplan.world.World` with a TypeError that says what to pass.

    Solvers call this first, so ``solve_harmonic(ndarray)`` fails with a clear message instead of
    an AttributeError deep inside.
    """
    from .world import World

    if not isinstance(world, World):
        raise TypeError(
            f"{name} needs a World (hjbplan.World(obstacle, goal, spacing=...)); got "
            f"{type(world).__name__} {quote(world, 40)}")
