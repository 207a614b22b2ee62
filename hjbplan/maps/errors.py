"""The two error types of the map layer.

* :class:`MapError` — a map file is unreadable or invalid (the CLI's exit code 3). The message
  names the file and, where it applies, the line or the field, and says what to fix.
* :class:`PointError` — a start or goal given in world coordinates lies outside the map or inside
  an obstacle (the CLI's exit code 4).

Both derive from :class:`ValueError`, so ``except ValueError`` still catches them.
"""

from __future__ import annotations

import os

__all__ = ["MapError", "PointError"]


class MapError(ValueError):
    """A map file cannot be read or is invalid.

    Parameters
    ----------
    path : str or os.PathLike
        The file at fault (named first in the message).
    problem : str
        What is wrong and what to do about it, e.g. ``"resolution must be a positive number; got
        -1 (set 'resolution:' to the cell size in metres)"``.
    line : int, optional
        1-based line number in the file.
    field : str, optional
        The header field or key at fault (``"resolution"``, ``"width"``, ``"obstacle"``, ...).

    Attributes
    ----------
    path, problem, line, field
        As given, so that callers can build their own messages.

    Examples
    --------
    >>> str(MapError("office.yaml", "resolution must be positive; got -1", field="resolution"))
    "map file 'office.yaml', field 'resolution': resolution must be positive; got -1"
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        problem: str,
        *,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.path = os.fspath(path)
        self.problem = problem
        self.line = line
        self.field = field
        where = f"map file {self.path!r}"
        if line is not None:
            where += f", line {line}"
        if field is not None:
            where += f", field {field!r}"
        super().__init__(f"{where}: {problem}")


class PointError(ValueError):
    """A world point (start or goal) cannot be placed on the map.

    Attributes
    ----------
    point : tuple of float
        The point in world coordinates ``(x, y)`` (metres).
    reason : {"outside", "obstacle", "invalid"}
        ``"outside"``: beyond the map's extent; ``"obstacle"``: on an obstacle (or unknown) cell;
        ``"invalid"``: not two finite numbers, or a negative radius.
    """

    def __init__(self, message: str, *, point: tuple[float, ...] = (), reason: str = "invalid"):
        self.point = tuple(point)
        self.reason = reason
        super().__init__(message)
