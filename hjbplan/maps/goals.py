"""Points and discs in world coordinates (metres) → grid nodes.

Convention (as everywhere in hjbplan): a 2-D map array is ``array[row, col]`` with axis 0 = y,
row 0 at the **smallest** y, axis 1 = x. Node ``(row, col)`` sits at world point
``(origin[0] + col * resolution, origin[1] + row * resolution)`` — the centre of its cell. The map
covers the cells, i.e. x in ``[origin[0] - r/2, origin[0] + (width - 1/2) r]`` and likewise in y.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from .._validate import quote
from ..world import cell_index
from .errors import PointError


class MapData(Protocol):
    """What placing points needs of a map (:class:`hjbplan.maps.MapData` has it); a protocol, so
    that this module does not import ``base`` (which imports it)."""

    obstacle: NDArray[np.bool_]
    unknown: NDArray[np.bool_] | None
    resolution: float
    origin: tuple[float, float]
    source: str | None

__all__ = ["Goal", "GoalLike", "as_goal", "point_to_index", "goal_mask"]


@dataclass(frozen=True)
class Goal:
    """A goal: a point or a disc in world coordinates, with an optional terminal cost.

    Parameters
    ----------
    x, y : float
        Centre in metres (map frame).
    radius : float
        Disc radius in metres; 0 (default) means the single node nearest to ``(x, y)``. A disc
        always holds at least that nearest node.
    cost : float, optional
        Terminal cost C on this goal's cells (default: the world's ``goal_cost``, −1).
    label : int, optional
        Goal number ≥ 1 reported by :func:`goal_mask` (default: position in the list, from 1).
    """

    x: float
    y: float
    radius: float = 0.0
    cost: float | None = None
    label: int | None = None


GoalLike = Goal | Sequence[float]
"""A :class:`Goal`, or a tuple ``(x, y)``, ``(x, y, radius)`` or ``(x, y, radius, cost)``."""


def as_goal(g: GoalLike, *, name: str = "goal") -> Goal:
    """Validate one goal specification and return it as a :class:`Goal` (or raise PointError)."""
    if isinstance(g, Goal):
        vals: tuple[Any, ...] = (g.x, g.y, g.radius, g.cost)
        label = g.label
    else:
        try:
            vals = tuple(g)
        except TypeError:
            raise PointError(
                f"{name} must be (x, y), (x, y, radius) or (x, y, radius, cost); got {quote(g)}"
            ) from None
        if not 2 <= len(vals) <= 4:
            raise PointError(
                f"{name} must be (x, y), (x, y, radius) or (x, y, radius, cost); got {len(vals)} "
                f"numbers: {quote(g)}"
            )
        vals = vals + (0.0, None)[len(vals) - 2 :]
        label = None
    try:
        x, y, r = (float(v) for v in vals[:3])
        cost = None if vals[3] is None else float(vals[3])
    except (TypeError, ValueError):
        raise PointError(f"{name} must hold numbers; got {quote(g)}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise PointError(
            f"{name} position must be two finite numbers; got ({x}, {y})", point=(x, y)
        )
    if not math.isfinite(r) or r < 0:
        raise PointError(
            f"{name} radius must be a finite number >= 0 metres; got {r}", point=(x, y)
        )
    if cost is not None and not math.isfinite(cost):
        raise PointError(f"{name} cost must be a finite number; got {cost}", point=(x, y))
    if label is not None and (isinstance(label, bool) or int(label) != label or label < 1):
        raise PointError(f"{name} label must be an integer >= 1; got {quote(label)}", point=(x, y))
    return Goal(x, y, r, cost, None if label is None else int(label))


def _describe(map_: MapData) -> str:
    return f"the map {map_.source!r}" if map_.source else "the map"


def point_to_index(
    map_: MapData, point: Sequence[float], *, name: str = "point", require_free: bool = False
) -> tuple[int, int]:
    """The node nearest to a world point, as ``(row, col)``.

    Parameters
    ----------
    map_ : MapData
    point : (x, y)
        World coordinates in metres (map frame).
    name : str
        What the point is, for messages (``"start"``, ``"goal 2"``).
    require_free : bool
        Also refuse a point whose node is an obstacle (or an unknown cell read as an obstacle).

    Returns
    -------
    (row, col) : tuple of int
        Axis order: ``row`` along y (row 0 = smallest y), ``col`` along x.

    Raises
    ------
    PointError
        ``reason="outside"`` if the point lies beyond the map's cells, ``"obstacle"`` if
        ``require_free`` and the node is blocked, ``"invalid"`` if it is not two finite numbers.

    Examples
    --------
    >>> import numpy as np
    >>> from hjbplan.maps import MapData
    >>> m = MapData(np.zeros((3, 4), bool), resolution=0.5, origin=(1.0, 2.0))
    >>> point_to_index(m, (2.0, 2.4))    # x = 2.0 -> column 2, y = 2.4 -> row 1
    (1, 2)
    """
    g = as_goal(tuple(point)[:2] if not isinstance(point, Goal) else point, name=name)
    x, y = g.x, g.y
    res = map_.resolution
    x0, y0 = map_.origin
    ny, nx = map_.obstacle.shape
    tx, ty = (x - x0) / res, (y - y0) / res
    # the package's one rule (hjbplan.world.cell_index): the outer faces belong to the map
    (row, col), inside = cell_index((ty, tx), (ny, nx))
    row, col = int(row), int(col)
    if not inside:
        left, right = x0 - 0.5 * res, x0 + (nx - 0.5) * res
        bottom, top = y0 - 0.5 * res, y0 + (ny - 0.5) * res
        raise PointError(
            f"{name} ({x:g}, {y:g}) lies outside {_describe(map_)}, whose cells cover "
            f"x in [{left:g}, {right:g}] m and y in [{bottom:g}, {top:g}] m; give a point inside "
            "(coordinates are metres in the map frame)",
            point=(x, y),
            reason="outside",
        )
    if require_free and map_.obstacle[row, col]:
        what = (
            "an unknown cell (read as an obstacle)"
            if (map_.unknown is not None and map_.unknown[row, col])
            else "an obstacle"
        )
        raise PointError(
            f"{name} ({x:g}, {y:g}) lies on {what} in {_describe(map_)} (row {row}, column "
            f"{col}); move it onto a free cell",
            point=(x, y),
            reason="obstacle",
        )
    return row, col


def goal_mask(
    map_: MapData, goals: Iterable[GoalLike], *, name: str = "goal"
) -> tuple[NDArray[np.bool_], NDArray[np.int32]]:
    """Rasterise goals given in world coordinates onto the map's nodes.

    Parameters
    ----------
    map_ : MapData
    goals : iterable of Goal or (x, y[, radius[, cost]])
        Points and discs in metres. Radius 0 selects the node nearest to the point; a disc selects
        every node whose centre lies within ``radius`` of the point (and at least the nearest node).
    name : str
        Word used in messages (``"goal 2 (3, 4)"``).

    Returns
    -------
    mask : ndarray of bool, shape ``map_.shape``
        Goal nodes. Obstacle nodes are never goals: a disc that overlaps an obstacle keeps only its
        free nodes.
    labels : ndarray of int32, shape ``map_.shape``
        0 off the goals; on goal nodes the goal's ``label`` (default: its 1-based position in
        ``goals``). Where discs of different labels overlap, the earlier goal keeps the node.

    Raises
    ------
    PointError
        A goal's centre lies outside the map (``reason="outside"``), or a goal has no free node
        left (it lies entirely on obstacles or under earlier goals: ``reason="obstacle"``), or a
        goal is malformed (``reason="invalid"``). An empty ``goals`` is refused too.
    """
    shape = map_.obstacle.shape
    labels = np.zeros(shape, np.int32)
    res = map_.resolution
    x0, y0 = map_.origin
    ny, nx = shape
    count = 0
    for k, spec in enumerate(goals, start=1):
        count += 1
        g = as_goal(spec, name=f"{name} {k}")
        label = g.label if g.label is not None else k
        who = f"{name} {k} ({g.x:g}, {g.y:g})"
        row, col = point_to_index(map_, (g.x, g.y), name=who)
        sel = np.zeros(shape, bool)
        sel[row, col] = True
        if g.radius > 0:
            r_idx = g.radius / res
            tx, ty = (g.x - x0) / res, (g.y - y0) / res
            c_lo, c_hi = max(0, math.ceil(tx - r_idx)), min(nx - 1, math.floor(tx + r_idx))
            r_lo, r_hi = max(0, math.ceil(ty - r_idx)), min(ny - 1, math.floor(ty + r_idx))
            if c_lo <= c_hi and r_lo <= r_hi:
                cols = np.arange(c_lo, c_hi + 1)
                rows = np.arange(r_lo, r_hi + 1)
                dx = x0 + cols * res - g.x
                dy = y0 + rows * res - g.y
                inside = dy[:, None] ** 2 + dx[None, :] ** 2 <= g.radius**2 * (1 + 1e-12)
                sel[r_lo : r_hi + 1, c_lo : c_hi + 1] |= inside
        sel &= ~map_.obstacle
        sel &= (labels == 0) | (labels == label)
        if not sel.any():
            if map_.obstacle[row, col]:
                where = (
                    "radius 0 selects the nearest node, which"
                    if g.radius == 0
                    else f"its disc of radius {g.radius:g} m"
                )
                raise PointError(
                    f"{who} lies on an obstacle in {_describe(map_)}: {where} holds no free "
                    "cell; move the goal onto a free cell or enlarge its radius",
                    point=(g.x, g.y),
                    reason="obstacle",
                )
            raise PointError(
                f"{who} holds no free cell of its own: earlier goals already cover it; remove it "
                "or give it the same label",
                point=(g.x, g.y),
                reason="obstacle",
            )
        labels[sel] = label
    if count == 0:
        raise PointError(f"no {name} given; give at least one (x, y[, radius])")
    return labels > 0, labels
