"""The map record shared by every format, and the guards every reader uses.

Convention (written once, repeated where it bites): a map is a 2-D array ``array[row, col]``,
**axis 0 = y (rows), row 0 = the smallest y** (the *bottom* of the picture; plot with
``imshow(..., origin="lower")``), axis 1 = x. Node ``(row, col)`` is the centre of its cell, at
world point ``(origin[0] + col * resolution, origin[1] + row * resolution)`` in metres. Image-like
files store their top row first; every reader flips them so that the file's top row becomes the
last grid row.
"""

from __future__ import annotations

import math
import os
import stat
import types
from collections.abc import Mapping, Sequence
from dataclasses import KW_ONLY, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..memory import ENV_CAP, human_bytes, memory_budget
from ..world import as_mask
from .errors import MapError
from .goals import Goal, GoalLike, goal_mask

__all__ = ["MapData", "DEFAULT_MAX_BYTES", "UnknownPolicy"]

DEFAULT_MAX_BYTES = 2 * 1024**3
"""Default memory budget of a reader (2 GiB): a map that would need more is refused unread."""

UnknownPolicy = Literal["obstacle", "free"]

MAX_CELLS_TEXT = 10**9  # hard cap on width * height written in a header, before any budget


def _readonly(a: NDArray) -> NDArray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class MapData:
    """A 2-D occupancy map in world units, as read from (or written to) a map file.

    Parameters
    ----------
    obstacle : array_like of bool, shape ``(height, width)``
        Blocked cells, **row 0 = smallest y**, column 0 = smallest x. Unknown cells are already
        included here when the reader's ``unknown="obstacle"`` (the default).
    resolution : float, keyword-only
        Cell size in metres (becomes :attr:`hjbplan.world.World.spacing`), finite and > 0.
    origin : (float, float), keyword-only
        World point ``(x, y)`` of node ``(0, 0)``, i.e. the **centre of the lower-left cell**
        (for a Nav2 YAML: its ``origin`` + ``resolution / 2``).
    unknown : array_like of bool, optional, keyword-only
        Cells the file marks as unknown (Nav2 unknown shade); None when the format has no such
        notion.
    goal_labels : array_like of int, optional, keyword-only
        Goal cells marked in the file (text format, ``.npz`` ``goal`` key): 0 = not a goal,
        ``k >= 1`` = goal number k. Never on obstacles.
    goals : tuple of Goal, keyword-only
        Goal points carried by the file (Moving AI ``.scen``), in metres.
    starts : tuple of (x, y), keyword-only
        Start points carried by the file (text format ``S``, ``.scen``), in metres. For a
        ``.scen``, ``starts[i]`` pairs with ``goals[i]``.
    source : str, optional, keyword-only
        The file it came from.
    meta : mapping, keyword-only
        Format-specific extras (Nav2 thresholds and mode, Moving AI type, ...), read-only.

    Examples
    --------
    >>> import numpy as np
    >>> ob = np.zeros((3, 4), bool); ob[0, :] = True          # a wall along the bottom (y = 0)
    >>> m = MapData(ob, resolution=0.5, origin=(0.25, 0.25))
    >>> m.shape, m.extent
    ((3, 4), (0.0, 2.0, 0.0, 1.5))
    >>> w = m.to_world([(1.75, 1.25)])                        # goal at the top-right node
    >>> bool(w.goal[2, 3]), w.spacing
    (True, 0.5)
    """

    obstacle: NDArray[np.bool_]
    _: KW_ONLY
    resolution: float = 1.0
    origin: tuple[float, float] = (0.0, 0.0)
    unknown: NDArray[np.bool_] | None = None
    goal_labels: NDArray[np.int32] | None = None
    goals: tuple[Goal, ...] = ()
    starts: tuple[tuple[float, float], ...] = ()
    source: str | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        ob = as_mask("obstacle", self.obstacle)
        if ob.ndim != 2:
            raise ValueError(
                f"obstacle must be a 2-D array (rows = y, columns = x); got {ob.ndim}-D"
            )
        if 0 in ob.shape:
            raise ValueError(f"the map is empty (shape {ob.shape}); it needs at least one cell")
        set_(self, "obstacle", _readonly(ob))
        res = float(self.resolution)
        if not (math.isfinite(res) and res > 0):
            raise ValueError(
                f"resolution must be a finite number > 0 (metres per cell); got {res!r}"
            )
        set_(self, "resolution", res)
        origin = tuple(float(v) for v in self.origin)
        if len(origin) != 2 or not all(math.isfinite(v) for v in origin):
            raise ValueError(
                f"origin must be two finite numbers (x, y) in metres; got {self.origin!r}"
            )
        set_(self, "origin", origin)
        if self.unknown is not None:
            un = as_mask("unknown", self.unknown)
            if un.shape != ob.shape:
                raise ValueError(f"unknown must be a boolean array of shape {ob.shape}; got {un.shape}")
            set_(self, "unknown", _readonly(un))
        if self.goal_labels is not None:
            gl = np.asarray(self.goal_labels)
            if gl.shape != ob.shape or gl.dtype.kind not in "iu":
                raise ValueError(f"goal_labels must be an integer array of shape {ob.shape}")
            if (gl < 0).any():
                raise ValueError("goal_labels must be >= 0 (0 = not a goal)")
            if (ob & (gl > 0)).any():
                raise ValueError(
                    "goal_labels marks obstacle cells; a cell is a goal or an obstacle"
                )
            set_(self, "goal_labels", _readonly(gl.astype(np.int32)))
        set_(self, "goals", tuple(self.goals))
        set_(self, "starts", tuple((float(x), float(y)) for x, y in self.starts))
        set_(self, "source", None if self.source is None else os.fspath(self.source))
        set_(self, "meta", types.MappingProxyType(dict(self.meta)))

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` in cells (axis order: rows = y, columns = x)."""
        return self.obstacle.shape  # type: ignore[return-value]

    @property
    def height(self) -> int:
        """Number of rows (cells along y)."""
        return self.obstacle.shape[0]

    @property
    def width(self) -> int:
        """Number of columns (cells along x)."""
        return self.obstacle.shape[1]

    @property
    def free(self) -> NDArray[np.bool_]:
        """Cells that are not obstacles."""
        return ~self.obstacle

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(left, right, bottom, top)`` of the cells in metres, for ``imshow(origin="lower")``."""
        h = 0.5 * self.resolution
        x0, y0 = self.origin
        return (
            x0 - h,
            x0 + (self.width - 1) * self.resolution + h,
            y0 - h,
            y0 + (self.height - 1) * self.resolution + h,
        )

    def node_xy(self, row: int | ArrayLike, col: int | ArrayLike) -> NDArray[np.float64]:
        """World point(s) ``(..., 2)`` = ``(x, y)`` in metres of node(s) ``(row, col)``."""
        r = np.asarray(row, dtype=float)
        c = np.asarray(col, dtype=float)
        return np.stack(
            [self.origin[0] + c * self.resolution, self.origin[1] + r * self.resolution], -1
        )

    def replace(self, **changes: Any) -> MapData:
        """A copy with some fields changed (validated again)."""
        kw = {
            f: getattr(self, f)
            for f in (
                "obstacle",
                "resolution",
                "origin",
                "unknown",
                "goal_labels",
                "goals",
                "starts",
                "source",
                "meta",
            )
        }
        kw.update(changes)
        ob = kw.pop("obstacle")
        return MapData(ob, **kw)

    # ------------------------------------------------------------------ to the numerical core
    def to_world(
        self,
        goals: ArrayLike | Sequence[GoalLike] | None = None,
        *,
        goal_cost: float = -1.0,
        obstacle_cost: float = 1.0,
        **world_kw: Any,
    ):
        """Build a :class:`hjbplan.world.World` on this map's nodes.

        Parameters
        ----------
        goals : None, array, or sequence of Goal / (x, y[, radius[, cost]])
            * ``None`` — use the goals the file marks (:attr:`goal_labels`, else :attr:`goals`);
            * a boolean or integer array of the map's shape — goal cells (integers: labels);
            * a sequence (or a float array of rows) of goal specifications in metres, rasterised by
              :func:`hjbplan.maps.goal_mask` (a per-goal ``cost`` sets C on that goal's cells).
        goal_cost, obstacle_cost : float
            Default terminal costs C on goal and obstacle cells (paper: −1 and +1).
        **world_kw
            Passed on to :class:`~hjbplan.world.World` (``edge_cost``, ``periodic``,
            ``reflecting``, ...).

        Returns
        -------
        World
            ``spacing = resolution``, ``origin`` = this map's origin (cell centres).

        Raises
        ------
        PointError
            A goal lies outside the map or on obstacles.
        ValueError
            No goal is given and the file marks none, or the array has the wrong shape.
        """
        from ..world import World

        costs: dict[int, float] = {}
        if goals is None:
            if self.goal_labels is not None and (self.goal_labels > 0).any():
                labels = np.asarray(self.goal_labels)
            elif self.goals:
                goals = self.goals
            else:
                raise ValueError(
                    f"{'the map ' + repr(self.source) if self.source else 'this map'} marks no "
                    "goal; pass goals=[(x, y[, radius]), ...] in metres"
                )
        if goals is not None:
            arr = None
            if isinstance(goals, np.ndarray):
                if goals.shape == self.shape and goals.dtype.kind in "biu":
                    arr = goals  # a mask or a label raster
                elif goals.ndim == 2 and goals.shape[1] in (2, 3, 4) and goals.dtype.kind in "iuf":
                    goals = [tuple(row) for row in goals.tolist()]  # rows of (x, y[, r[, cost]])
                else:
                    arr = goals
            if arr is not None and arr.shape == self.shape:
                if arr.dtype == np.bool_:
                    labels = arr.astype(np.int32)
                elif arr.dtype.kind in "iu":
                    labels = arr.astype(np.int32)
                else:
                    raise ValueError(
                        f"a goal array must be boolean or integer; got dtype {arr.dtype}"
                    )
                if (labels < 0).any():
                    raise ValueError("goal labels must be >= 0 (0 = not a goal)")
                labels = np.where(self.obstacle, 0, labels)
            elif arr is not None:
                raise ValueError(
                    f"a goal array must have the map's shape {self.shape}; got {arr.shape}"
                )
            else:
                seq = list(goals)  # type: ignore[arg-type]
                _, labels = goal_mask(self, seq)
                for k, spec in enumerate(seq, start=1):
                    if isinstance(spec, Goal):
                        c, lab = spec.cost, spec.label if spec.label is not None else k
                    else:
                        c = spec[3] if len(spec) > 3 else None  # type: ignore[index]
                        lab = k
                    if c is not None:
                        costs.setdefault(lab, float(c))
        goal = labels > 0
        cost = np.where(self.obstacle, float(obstacle_cost), np.where(goal, float(goal_cost), 0.0))
        for lab, c in costs.items():
            cost[labels == lab] = c
        return World(
            self.obstacle,
            goal,
            spacing=self.resolution,
            origin=self.origin,
            cost=cost,
            obstacle_cost=obstacle_cost,
            goal_cost=goal_cost,
            **world_kw,
        )


# ---------------------------------------------------------------------- reader guards
def check_options(
    unknown: str, max_bytes: int, resolution: float | None, origin: Sequence[float] | None
) -> None:
    """Validate the options every reader shares (a bad option is the caller's error: ValueError)."""
    if unknown not in ("obstacle", "free"):
        raise ValueError(f"unknown must be 'obstacle' or 'free'; got {unknown!r}")
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, int | np.integer) or max_bytes <= 0:
        raise ValueError(f"max_bytes must be a positive integer (bytes); got {max_bytes!r}")
    if resolution is not None:
        r = float(resolution)
        if not (math.isfinite(r) and r > 0):
            raise ValueError(f"resolution must be a finite number > 0 (metres); got {resolution!r}")
    if origin is not None:
        o = tuple(float(v) for v in origin)
        if len(o) != 2 or not all(math.isfinite(v) for v in o):
            raise ValueError(f"origin must be two finite numbers (x, y) in metres; got {origin!r}")


def regular_file_size(path: Path) -> int:
    """Size of ``path`` in bytes, after checking it is a readable regular file (no FIFO, device)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise MapError(path, "no such file; check the path") from None
    except OSError as e:
        raise MapError(path, f"cannot be read ({e.strerror or e})") from None
    if stat.S_ISDIR(st.st_mode):
        raise MapError(path, "is a folder, not a map file; name the map file itself")
    if not stat.S_ISREG(st.st_mode):
        raise MapError(path, "is not a regular file (a pipe or a device?); give a map file")
    return st.st_size


def read_bounded(path: Path, limit: int, what: str) -> bytes:
    """All bytes of a small file, refusing files over ``limit`` bytes before reading them."""
    size = regular_file_size(path)
    if size > limit:
        raise MapError(
            path,
            f"is {size} bytes, more than the {limit} bytes allowed for {what}; is this the "
            "right file?",
        )
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except OSError as e:
        raise MapError(path, f"cannot be read ({e.strerror or e})") from None
    if len(data) > limit:  # grew while we looked
        raise MapError(path, f"is more than the {limit} bytes allowed for {what}")
    return data


def check_budget(
    path: Path,
    height: int,
    width: int,
    bytes_per_cell: int,
    max_bytes: int,
    *,
    line: int | None = None,
    field: str | None = None,
) -> None:
    """Refuse a ``height × width`` map that would need more than the budget to load (before any
    cell is decoded): ``max_bytes``, or less where :func:`hjbplan.memory.memory_budget` (free
    memory, ``ulimit -v``, the cgroup limit, ``HJBPLAN_MAX_BYTES``) is smaller."""
    need = int(height) * int(width) * int(bytes_per_cell)
    limit = effective_budget(max_bytes)
    if need > limit:
        raise MapError(
            path,
            f"a {height} x {width} map needs about {human_bytes(need)} of memory to load "
            f"({bytes_per_cell} bytes per cell), more than the budget of {human_bytes(limit)} "
            f"(max_bytes, free memory, ulimit -v, cgroup limit or {ENV_CAP}); crop or downsample "
            "the map, or raise the limit",
            line=line,
            field=field,
        )


def effective_budget(max_bytes: int) -> int:
    """``max_bytes`` lowered to what the process may still allocate (:func:`memory_budget`)."""
    have = memory_budget()
    return int(max_bytes) if have is None else min(int(max_bytes), have)


def apply_unknown(
    occupied: NDArray[np.bool_], unknown: NDArray[np.bool_] | None, policy: str
) -> NDArray[np.bool_]:
    """Obstacle mask from occupied and unknown cells under the ``unknown`` policy."""
    if unknown is None or policy == "free":
        return occupied
    return occupied | unknown


def override(
    resolution: float | None,
    origin: Sequence[float] | None,
    file_res: float,
    file_origin: Sequence[float],
) -> tuple[float, tuple[float, float]]:
    """The resolution and origin to use: explicit options win over what the file says."""
    res = float(file_res) if resolution is None else float(resolution)
    org = tuple(float(v) for v in (file_origin if origin is None else origin))
    return res, org  # type: ignore[return-value]
