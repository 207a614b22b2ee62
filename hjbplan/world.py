"""The world model: a grid of nodes, obstacles, goals and terminal costs.

Conventions (written once, repeated where they bite)
----------------------------------------------------
* **Cells are grid nodes.** Node ``index = (i_0, ..., i_{n-1})`` of an array of shape
  ``(n_0, ..., n_{n-1})`` sits at a point of the world; neighbouring nodes are ``spacing`` (the
  paper's δ) apart along each axis.
* **Axis order vs. coordinate order.** Arrays are indexed like images and volumes: in 2-D,
  ``array[row, col]`` with **axis 0 = y (rows) and axis 1 = x (columns)**; in 3-D
  ``array[z, y, x]``. World points are written in coordinate order ``(x, y[, z, ...])``, so
  coordinate ``k`` runs along array axis ``n - 1 - k``. **Row 0 is the smallest y** (plot with
  ``imshow(..., origin="lower")``).
* **Positions.** Node ``index`` is at ``x_k = origin[k] + index[n-1-k] * spacing``. Map readers
  that use cell centres (ROS, Nav2) pass ``origin + 0.5 * resolution`` so that node = cell centre.
* **Boundary.** Obstacle and goal cells form the Dirichlet boundary ∂Ω = O ∪ G and carry the
  terminal cost C (default +1 on obstacles, −1 on goals). Whatever lies beyond the array's edge is
  an obstacle with cost ``edge_cost`` (default +1), unless the axis is ``periodic``. Arrays are
  never padded: every result has the world's shape.
* **Control vectors** (policies) are stored in *axis order*, shape ``(*shape, n)``; use
  :meth:`World.axis_to_coords` to turn them into ``(x, y, ...)`` components.
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from ._validate import quote

__all__ = ["World", "as_mask", "cell_index", "MAX_ABS_COST", "SPACING_RANGE"]


MAX_ABS_COST = 1e100
"""Largest terminal or running cost magnitude a World accepts. Costs are relative (the paper uses
±1) and the solvers' tolerances are absolute, so costs far from 1 lose precision long before
this; beyond it, sums and squares in the solvers would overflow to inf/NaN."""

SPACING_RANGE = (1e-100, 1e100)
"""Grid steps δ a World accepts: δ² and σ²/δ² must stay finite and non-zero in double precision."""


def as_mask(name: str, a: ArrayLike) -> NDArray[np.bool_]:
    """The one mask validator: a boolean (or 0/1 numeric) array of at least one axis, as a fresh
    C-ordered bool array; ValueError naming ``name``, the first bad index and value otherwise.

    >>> as_mask("obstacle", [[0, 1]]).tolist()
    [[False, True]]
    """
    arr = np.asarray(a)
    if arr.dtype != np.bool_:
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"{name} must be a boolean array (True = {name} cell); got dtype "
                             f"{quote(arr.dtype)}")
        with np.errstate(invalid="ignore"):
            ok = (arr == 0) | (arr == 1)
        if arr.size and not ok.all():
            bad = tuple(int(i) for i in np.argwhere(~ok)[0])
            raise ValueError(f"{name} must be a boolean mask of 0/1 values; it holds "
                             f"{quote(arr[bad].item())} at index {bad}")
        arr = arr != 0
    if arr.ndim < 1:
        raise ValueError(f"{name} must be an array with at least one axis; got a scalar")
    return np.array(arr, dtype=bool, order="C", copy=True)


def cell_index(frac: ArrayLike, shape: tuple[int, ...]) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """The one rule for "which node's cell holds this point", on fractional indices ``(..., n)``.

    A node's cell spans ``[i - 1/2, i + 1/2]``; a point half-way between two nodes belongs to the
    upper one (``floor(i + 1/2)``, as :meth:`World.nearest_node`), and **both outer faces belong
    to the map** (``i = n - 1/2`` is in the last cell, like ``i = -1/2`` in the first).

    Returns ``(index, inside)``: the node (clipped onto the grid) and whether the point lies on
    the map's cells at all.

    >>> idx, inside = cell_index([[-0.5, 3.5], [0.49, 3.51]], (4, 4))
    >>> idx.tolist(), inside.tolist()
    ([[0, 3], [0, 3]], [True, False])
    """
    f = np.asarray(frac, dtype=float)
    n = np.asarray(shape)
    inside = np.all((f >= -0.5) & (f <= n - 0.5), axis=-1)
    with np.errstate(invalid="ignore"):
        idx = np.floor(np.nan_to_num(f, nan=-1.0, posinf=-1.0, neginf=-1.0) + 0.5)
    idx = np.clip(idx, 0, n - 1).astype(np.int64)
    return idx, inside


@dataclass(frozen=True, eq=False)
class World:
    """A planning domain on a regular grid of any dimension ``n >= 1``.

    Parameters
    ----------
    obstacle, goal : array_like of bool, shape ``(n_0, ..., n_{n-1})``
        Obstacle cells and goal cells (the Dirichlet boundary). They must not overlap and at least
        one cell must be free. Axis convention: see the module docstring (2-D: rows = y, row 0 at
        the smallest y; columns = x).
    spacing : float, keyword-only
        The grid step δ in world units (metres), > 0.
    origin : sequence of float, keyword-only
        World coordinates ``(x, y, ...)`` of node ``(0, ..., 0)``; default all zeros.
    cost : array_like of float, optional, keyword-only
        Terminal cost C per cell. Only obstacle and goal cells are read (free cells are ignored);
        those values must be finite. Default: ``obstacle_cost`` on obstacles, ``goal_cost`` on goals.
    obstacle_cost, goal_cost : float, keyword-only
        Default terminal costs, +1 and −1 (the paper's planning instance, eq. 6).
    edge_cost : float, keyword-only
        Cost of the implicit obstacle beyond the array's edge (default +1).
    periodic : bool or sequence of bool, keyword-only
        Axes (in axis order) that wrap around, e.g. joint angles of an arm.
    reflecting : array_like of bool, optional, keyword-only
        Obstacle cells that reflect instead of absorb (Neumann walls; Kushner–Dupuis reflection:
        a move into such a cell stays in place). Default: none.
    edge_reflecting : bool, keyword-only
        Whether the implicit wall beyond the array's edge reflects (default False: it absorbs).

    Examples
    --------
    >>> import numpy as np
    >>> from hjbplan import World
    >>> obstacle = np.zeros((3, 4), bool); goal = np.zeros((3, 4), bool); goal[1, 3] = True
    >>> w = World(obstacle, goal, spacing=0.5)
    >>> w.shape, w.ndim, int(w.free.sum())
    ((3, 4), 2, 11)
    >>> w.to_world([1, 3])        # node at row 1, column 3 -> (x, y)
    array([1.5, 0.5])
    """

    obstacle: NDArray[np.bool_]
    goal: NDArray[np.bool_]
    _: KW_ONLY
    spacing: float = 1.0
    origin: tuple[float, ...] | None = None
    cost: NDArray[np.float64] | None = None
    obstacle_cost: float = 1.0
    goal_cost: float = -1.0
    edge_cost: float = 1.0
    periodic: Any = False
    reflecting: NDArray[np.bool_] | None = None
    edge_reflecting: bool = False
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        obstacle = as_mask("obstacle", self.obstacle)
        goal = as_mask("goal", self.goal)
        if obstacle.shape != goal.shape:
            raise ValueError(
                f"obstacle and goal masks must have the same shape; got {obstacle.shape} and "
                f"{goal.shape}"
            )
        if 0 in obstacle.shape:
            raise ValueError(f"the grid is empty (shape {obstacle.shape}); give at least one cell")
        both = obstacle & goal
        if both.any():
            first = tuple(int(i) for i in np.argwhere(both)[0])
            raise ValueError(
                f"{int(both.sum())} cell(s) are both goal and obstacle (first at index {first}); "
                "a cell is one or the other: clear it in one of the masks"
            )
        if not (~obstacle & ~goal).any():
            raise ValueError("the world has no free cell: every cell is an obstacle or a goal")
        if not goal.any():
            raise ValueError(
                "the world has no goal cell; mark at least one goal (a planner needs somewhere to go)"
            )
        try:
            spacing = float(self.spacing)
        except (TypeError, ValueError, OverflowError):
            spacing = float("nan")
        lo, hi = SPACING_RANGE
        if not (lo <= spacing <= hi):
            raise ValueError(f"spacing must be a number in [{lo:g}, {hi:g}] (the grid step δ in world "
                             f"units); got {quote(self.spacing)}; rescale the units (metres, km, ...)")
        n = obstacle.ndim
        origin = (0.0,) * n if self.origin is None else tuple(float(v) for v in self.origin)
        if len(origin) != n or not all(np.isfinite(origin)):
            raise ValueError(f"origin must be {n} finite numbers (x, y, ...); got {self.origin!r}")
        for name in ("obstacle_cost", "goal_cost", "edge_cost"):
            try:
                v = float(getattr(self, name))
            except (TypeError, ValueError, OverflowError):
                v = float("nan")
            if not abs(v) <= MAX_ABS_COST:
                raise ValueError(f"{name} must be a finite number of magnitude <= {MAX_ABS_COST:g}; got "
                                 f"{quote(getattr(self, name))} (costs are relative: the paper uses ±1)")
            set_(self, name, v)
        periodic = self.periodic
        if isinstance(periodic, bool | np.bool_):
            periodic = (bool(periodic),) * n
        periodic = tuple(bool(p) for p in periodic)
        if len(periodic) != n:
            raise ValueError(f"periodic must be one bool or {n} bools (one per axis); got {self.periodic!r}")
        # terminal costs
        if self.cost is None:
            cost = np.where(obstacle, self.obstacle_cost, np.where(goal, self.goal_cost, 0.0))
        else:
            cost = np.array(self.cost, dtype=float)
            if cost.shape != obstacle.shape:
                raise ValueError(f"cost must have the grid's shape {obstacle.shape}; got {cost.shape}")
            with np.errstate(invalid="ignore"):
                bad = ~(np.abs(cost) <= MAX_ABS_COST) & (obstacle | goal)
            if bad.any():
                first = tuple(int(i) for i in np.argwhere(bad)[0])
                raise ValueError(
                    f"terminal cost is NaN, infinite or larger than {MAX_ABS_COST:g} in magnitude on "
                    f"{int(bad.sum())} boundary cell(s) (first at index {first}: "
                    f"{quote(float(cost[first]))}); give a finite cost of moderate size (the paper "
                    "uses ±1) on every obstacle and goal cell"
                )
            cost = np.where(obstacle | goal, cost, 0.0)
        if self.reflecting is None:
            reflecting = np.zeros_like(obstacle)
        else:
            reflecting = as_mask("reflecting", self.reflecting)
            if reflecting.shape != obstacle.shape:
                raise ValueError(
                    f"reflecting must have the grid's shape {obstacle.shape}; got {reflecting.shape}"
                )
            if (reflecting & ~obstacle).any():
                raise ValueError(
                    "reflecting marks cells that are not obstacles; only obstacle cells can reflect"
                )
        for a in (obstacle, goal, cost, reflecting):
            a.setflags(write=False)
        set_(self, "obstacle", obstacle)
        set_(self, "goal", goal)
        set_(self, "cost", cost)
        set_(self, "reflecting", reflecting)
        set_(self, "spacing", spacing)
        set_(self, "origin", origin)
        set_(self, "periodic", periodic)
        set_(self, "edge_reflecting", bool(self.edge_reflecting))

    # ------------------------------------------------------------------ shape and masks
    @property
    def shape(self) -> tuple[int, ...]:
        """Grid shape in axis order."""
        return self.obstacle.shape

    @property
    def ndim(self) -> int:
        """Dimension n of the state space."""
        return self.obstacle.ndim

    @property
    def free(self) -> NDArray[np.bool_]:
        """Cells that are neither obstacle nor goal (the interior Ω)."""
        if "free" not in self._cache:
            f = ~self.obstacle & ~self.goal
            f.setflags(write=False)
            self._cache["free"] = f
        return self._cache["free"]

    @property
    def boundary(self) -> NDArray[np.bool_]:
        """Obstacle or goal cells (the Dirichlet boundary ∂Ω = O ∪ G)."""
        return self.obstacle | self.goal

    def goal_labels(self) -> tuple[NDArray[np.int32], int]:
        """Goals numbered as connected components (face connectivity, periodic axes ignored).

        Returns ``(labels, k)``: ``labels`` has the grid's shape, 0 off goals and ``1..k`` on goal
        cells. Numbering follows the raster (C) order of each component's first cell, i.e. the
        component touching the lowest row (smallest y) first, then the lowest column.
        """
        if "goal_labels" not in self._cache:
            labels, k = ndimage.label(self.goal)
            self._cache["goal_labels"] = (labels.astype(np.int32), int(k))
        return self._cache["goal_labels"]

    @property
    def goal_reachable(self) -> NDArray[np.bool_]:
        """Cells connected to a goal through non-obstacle cells (face connectivity, periodic axes
        ignored; cached): the one test of "can a start here reach any goal at all"."""
        if "goal_reachable" not in self._cache:
            lab, _ = ndimage.label(~self.obstacle)
            hit = np.unique(lab[self.goal])
            self._cache["goal_reachable"] = np.isin(lab, hit[hit > 0])
        return self._cache["goal_reachable"]

    # ------------------------------------------------------------------ coordinates
    def to_index(self, points: ArrayLike) -> NDArray[np.float64]:
        """World points ``(..., n)`` in ``(x, y, ...)`` order to fractional node indices in axis order."""
        p = np.asarray(points, dtype=float)
        if p.shape[-1:] != (self.ndim,):
            raise ValueError(f"points must have a last axis of length {self.ndim}; got shape {p.shape}")
        return ((p - np.asarray(self.origin)) / self.spacing)[..., ::-1]

    def nearest_node(self, points: ArrayLike) -> NDArray[np.int64]:
        """World points ``(..., n)`` to the index (axis order) of the nearest node: the one rule of
        the package for "which cell is this point in" (``floor(i + 0.5)``: a point half-way
        between two nodes belongs to the upper one). Points off the grid give indices outside
        ``[0, shape)``; test them with :meth:`on_grid` (periodic callers wrap them themselves).

        >>> import numpy as np
        >>> w = World(np.zeros((3, 4), bool), np.eye(3, 4, dtype=bool), spacing=0.5)
        >>> w.nearest_node([[0.74, 0.25], [0.75, 0.0]]).tolist()
        [[1, 1], [0, 2]]
        """
        return np.floor(self.to_index(points) + 0.5).astype(np.int64)

    def on_grid(self, index: ArrayLike) -> NDArray[np.bool_]:
        """Whether node indices ``(..., n)`` (axis order) lie on the grid."""
        i = np.asarray(index)
        return np.all((i >= 0) & (i < np.asarray(self.shape)), axis=-1)

    def locate(self, points: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """World points ``(..., n)`` to ``(index, inside)`` by :func:`cell_index`: the node whose cell
        holds each point (outer faces included) and whether the point lies on the map at all.
        Use it to place starts and goals given by a user.

        >>> import numpy as np
        >>> w = World(np.zeros((3, 4), bool), np.eye(3, 4, dtype=bool))
        >>> idx, inside = w.locate([[3.5, 2.5], [3.6, 0.0]])   # the top-right outer corner, and off
        >>> idx.tolist(), inside.tolist()
        ([[2, 3], [0, 3]], [True, False])
        """
        return cell_index(self.to_index(points), self.shape)

    def check_running_cost(self, running_cost: ArrayLike | float | None) -> NDArray[np.float64]:
        """The one running-cost validator: c(x) as an array of the world's shape, 0 on boundary cells.

        ``None`` gives zeros; a scalar is broadcast. Raises ``ValueError`` (saying what to fix) for a
        wrong shape, or NaN, infinite, negative (eq. 2 needs c >= 0) or huge (> ``MAX_ABS_COST``)
        values on free cells. Every solver and the Monte Carlo checks call it.

        >>> import numpy as np
        >>> w = World(np.zeros((1, 3), bool), np.array([[0, 0, 1]], bool))
        >>> w.check_running_cost(2.0).tolist()
        [[2.0, 2.0, 0.0]]
        """
        if running_cost is None:
            return np.zeros(self.shape)
        try:
            c = np.asarray(running_cost, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"running cost must be numbers; got {quote(running_cost)}") from None
        if c.ndim == 0:
            c = np.full(self.shape, float(c))
        if c.shape != self.shape:
            raise ValueError(
                f"running cost must be a scalar or have the grid's shape {self.shape}; got {c.shape}")
        free = self.free
        with np.errstate(invalid="ignore"):
            bad = ~(np.abs(c) <= MAX_ABS_COST) & free
        if bad.any():
            first = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"running cost is NaN, infinite or larger than {MAX_ABS_COST:g} on {int(bad.sum())} free "
                f"cell(s) (first at {first}: {quote(float(c[first]))}); mark impassable cells as "
                "obstacles instead of giving them a huge cost")
        neg = (c < 0) & free
        if neg.any():
            first = tuple(int(i) for i in np.argwhere(neg)[0])
            raise ValueError(
                f"running cost must be >= 0 (c(x) >= 0 in eq. 2); {int(neg.sum())} free cell(s) are "
                f"negative (first at {first}, value {quote(float(c[first]))}); shift or clip the costmap")
        return np.where(free, c, 0.0)

    def to_world(self, index: ArrayLike) -> NDArray[np.float64]:
        """Node indices ``(..., n)`` in axis order (fractional allowed) to world points ``(x, y, ...)``."""
        i = np.asarray(index, dtype=float)
        if i.shape[-1:] != (self.ndim,):
            raise ValueError(f"index must have a last axis of length {self.ndim}; got shape {i.shape}")
        return i[..., ::-1] * self.spacing + np.asarray(self.origin)

    @staticmethod
    def axis_to_coords(vectors: ArrayLike) -> NDArray[np.float64]:
        """Vectors ``(..., n)`` in axis order (as stored in policies) to ``(x, y, ...)`` components."""
        return np.asarray(vectors, dtype=float)[..., ::-1]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """2-D only: ``(left, right, bottom, top)`` of the node positions, for ``imshow(origin="lower")``
        (half a cell added on each side so that pixel centres fall on the nodes)."""
        if self.ndim != 2:
            raise ValueError("extent is defined for 2-D worlds only")
        h = 0.5 * self.spacing
        x0, y0 = self.origin
        ny, nx = self.shape
        return (x0 - h, x0 + (nx - 1) * self.spacing + h, y0 - h, y0 + (ny - 1) * self.spacing + h)

    def replace(self, **changes: Any) -> World:
        """A copy with some fields changed (validated again).

        Per-cell terminal costs are kept on cells that stay boundary cells of the same kind, unless
        ``cost`` is given, or that kind's default is changed: ``replace(obstacle_cost=5)`` puts 5 on
        every obstacle cell (and ``goal_cost`` likewise on every goal cell).

        >>> import numpy as np
        >>> w = World(np.array([[1, 0, 0]], bool), np.array([[0, 0, 1]], bool))
        >>> float(w.replace(obstacle_cost=5).cost[0, 0])
        5.0
        """
        kw = dict(
            obstacle=self.obstacle, goal=self.goal, spacing=self.spacing, origin=self.origin,
            cost=None, obstacle_cost=self.obstacle_cost, goal_cost=self.goal_cost,
            edge_cost=self.edge_cost, periodic=self.periodic, reflecting=self.reflecting,
            edge_reflecting=self.edge_reflecting,
        )
        unknown = set(changes) - set(kw)
        if unknown:
            raise TypeError(f"World.replace got unknown field(s) {sorted(unknown)}; it takes {sorted(kw)}")
        kw.update(changes)
        if "cost" not in changes:
            ob, go = as_mask("obstacle", kw["obstacle"]), as_mask("goal", kw["goal"])
            if ob.shape == self.shape:
                c = np.where(ob, float(kw["obstacle_cost"]), np.where(go, float(kw["goal_cost"]), 0.0))
                keep_o = ob & self.obstacle if "obstacle_cost" not in changes else np.zeros_like(ob)
                keep_g = go & self.goal if "goal_cost" not in changes else np.zeros_like(go)
                kw["cost"] = np.where(keep_o | keep_g, self.cost, c)
        if kw["reflecting"] is not None and "obstacle" in changes and "reflecting" not in changes:
            kw["reflecting"] = np.asarray(kw["reflecting"]) & as_mask("obstacle", kw["obstacle"])
        obstacle, goal = kw.pop("obstacle"), kw.pop("goal")
        return World(obstacle, goal, **kw)
