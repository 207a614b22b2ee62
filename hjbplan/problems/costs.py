"""Terminal costs per obstacle region and per goal, and running costs c(x) ≥ 0 per cell.

The optimal-control planner minimises (eq. 2)

    J(x) = E[ ∫_0^τ γ^t c(x(t)) dt + γ^τ C(x(τ)) ],

so there are two kinds of cost a user sets: the **terminal cost** ``C`` of each boundary cell
(obstacle or goal; the paper's planning instance has C = +1 on obstacles and C = −1 on goals) and
the **running cost** ``c(x) ≥ 0`` paid per unit time on free cells. This module builds both as
arrays of the grid's shape, validated, ready for ``World(..., cost=...)`` and
``solve_hjb(..., running_cost=...)``.

Regions are **labelled connected components** (face connectivity, as
:meth:`hjbplan.world.World.goal_labels`: numbered 1, 2, ... in raster (C) order of each
component's first cell, i.e. the component touching the lowest row first) or labels the user
gives as an integer array (0 = not in any region).

A cheaper goal (more negative C) attracts more starts; a larger running cost on a cell makes
paths avoid it. With the defaults (every C at its default, c = 0) the results equal those of the
core solvers exactly (``tests/test_costs.py`` checks both).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from ..world import World
from .regions import label_regions  # re-exported here: its old home

__all__ = [
    "label_regions",
    "region_costs",
    "with_region_costs",
    "validate_running_cost",
    "running_cost_from_costmap",
    "running_cost_from_distance",
    "obstacle_distance",
]

CostSpec = float | Sequence[float] | Mapping[int, float] | ArrayLike


def _check_labels(name: str, labels: ArrayLike | None, mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    if labels is None:
        return label_regions(mask)[0].astype(np.int64)
    lab = np.asarray(labels)
    if lab.shape != mask.shape:
        raise ValueError(f"{name} must have the grid's shape {mask.shape}; got {lab.shape}")
    if lab.dtype.kind not in "iub":
        if lab.dtype.kind == "f" and np.all(np.isfinite(lab)) and np.all(lab == np.round(lab)):
            lab = lab.astype(np.int64)
        else:
            raise ValueError(f"{name} must hold integer labels (0 = none, 1, 2, ...); got {lab.dtype}")
    lab = lab.astype(np.int64)
    if (lab < 0).any():
        raise ValueError(f"{name} must be >= 0 (0 = no region); found {int(lab.min())}")
    if (lab[mask] == 0).any():
        first = tuple(int(i) for i in np.argwhere(mask & (lab == 0))[0])
        raise ValueError(
            f"{name} leaves {int((mask & (lab == 0)).sum())} cell(s) of the mask unlabelled (first at "
            f"index {first}); give every cell a label >= 1"
        )
    return np.where(mask, lab, 0)


def _cost_table(name: str, spec: CostSpec, k_max: int, default: float) -> NDArray[np.float64]:
    """Cost per label 0..k_max from a scalar, a sequence (label 1 first) or a {label: cost} map."""
    table = np.full(k_max + 1, float(default))
    if spec is None:
        return table
    if isinstance(spec, Mapping):
        for key, v in spec.items():
            try:
                k = int(key)
            except (TypeError, ValueError):
                raise ValueError(f"{name}: labels must be integers; got {key!r}") from None
            if not 1 <= k <= k_max:
                raise ValueError(
                    f"{name}: label {k} does not exist (labels are 1..{k_max}); see label_regions"
                )
            table[k] = float(v)
    else:
        arr = np.asarray(spec, dtype=float)
        if arr.ndim == 0:
            table[1:] = float(arr)
        elif arr.ndim == 1:
            if arr.size != k_max:
                raise ValueError(
                    f"{name}: got {arr.size} costs for {k_max} region(s); give one per region "
                    "(label 1 first), a scalar, or a {{label: cost}} mapping"
                )
            table[1:] = arr
        else:
            raise ValueError(f"{name} must be a scalar, a sequence or a mapping; got shape {arr.shape}")
    if not np.all(np.isfinite(table)):
        raise ValueError(f"{name} must be finite numbers; got {spec!r}")
    return table


def region_costs(
    obstacle: ArrayLike,
    goal: ArrayLike,
    *,
    obstacle_costs: CostSpec | None = None,
    goal_costs: CostSpec | None = None,
    obstacle_labels: ArrayLike | None = None,
    goal_labels: ArrayLike | None = None,
    obstacle_cost: float = 1.0,
    goal_cost: float = -1.0,
) -> NDArray[np.float64]:
    """Terminal cost C per cell from per-region costs.

    Parameters
    ----------
    obstacle, goal : array_like of bool, shape ``(n_0, ..., n_{n-1})``
        The masks of a :class:`~hjbplan.world.World`.
    obstacle_costs, goal_costs : float, sequence, or mapping {label: cost}, optional
        Cost of each region: a scalar for all, a sequence with one cost per region (label 1
        first), or a mapping for some regions (the others keep the default).
    obstacle_labels, goal_labels : int array of the grid's shape, optional
        Region labels (0 = none). Default: connected components (:func:`label_regions`).
    obstacle_cost, goal_cost : float
        Default cost of a region without its own cost (+1 and −1, the paper's instance).

    Returns
    -------
    float ndarray, the grid's shape
        C on obstacle and goal cells, 0 on free cells (pass it as ``World(..., cost=C)``).

    Examples
    --------
    >>> import numpy as np
    >>> ob = np.zeros((1, 5), bool); go = np.zeros((1, 5), bool); go[0, [0, 4]] = True
    >>> region_costs(ob, go, goal_costs=[-1.0, -2.0])
    array([[-1.,  0.,  0.,  0., -2.]])
    """
    ob = np.asarray(obstacle, dtype=bool)
    go = np.asarray(goal, dtype=bool)
    if ob.shape != go.shape:
        raise ValueError(f"obstacle and goal must have the same shape; got {ob.shape}, {go.shape}")
    ol = _check_labels("obstacle_labels", obstacle_labels, ob)
    gl = _check_labels("goal_labels", goal_labels, go)
    ot = _cost_table("obstacle_costs", obstacle_costs, int(ol.max(initial=0)), obstacle_cost)
    gt = _cost_table("goal_costs", goal_costs, int(gl.max(initial=0)), goal_cost)
    return np.where(ob, ot[ol], np.where(go, gt[gl], 0.0))


def with_region_costs(
    world: World,
    *,
    obstacle_costs: CostSpec | None = None,
    goal_costs: CostSpec | None = None,
    obstacle_labels: ArrayLike | None = None,
    goal_labels: ArrayLike | None = None,
) -> World:
    """A copy of ``world`` whose terminal costs are set per region (see :func:`region_costs`).

    Regions without their own cost keep the world's ``obstacle_cost`` / ``goal_cost``.
    Goal labels default to :meth:`World.goal_labels`, so goal k here is goal k in trajectories.
    """
    if not isinstance(world, World):
        raise TypeError(f"world must be a hjbplan World; got {type(world).__name__}")
    C = region_costs(
        world.obstacle, world.goal, obstacle_costs=obstacle_costs, goal_costs=goal_costs,
        obstacle_labels=obstacle_labels, goal_labels=goal_labels,
        obstacle_cost=world.obstacle_cost, goal_cost=world.goal_cost,
    )
    if obstacle_costs is None and obstacle_labels is None:
        C = np.where(world.obstacle, world.cost, C)
    if goal_costs is None and goal_labels is None:
        C = np.where(world.goal, world.cost, C)
    return world.replace(cost=C)


def validate_running_cost(world: World, running_cost: ArrayLike | float | None) -> NDArray[np.float64]:
    """A running cost c(x) as a validated array of the world's shape (0 on boundary cells).

    The same check as :meth:`hjbplan.world.World.check_running_cost` (the one validator): raises
    ``ValueError`` for a wrong shape, NaN/inf, huge or negative values on free cells. ``None`` gives
    zeros.
    """
    return world.check_running_cost(running_cost)


def running_cost_from_costmap(
    world: World,
    costmap: ArrayLike,
    *,
    scale: float = 1.0,
    lethal: float | None = 253.0,
    maximum: float = 252.0,
) -> NDArray[np.float64]:
    """Running cost from a costmap (e.g. a Nav2/ROS costmap with values 0..254).

    ``c(x) = scale · clip(costmap, 0, maximum) / maximum`` on free cells: 0 where the costmap is
    0, ``scale`` at ``maximum`` (Nav2's inscribed-obstacle cost 252 by default). Cells at or
    above ``lethal`` (Nav2: 253 inscribed, 254 lethal) are expected to be obstacles of the world;
    a free cell there raises, since a finite running cost would let paths cross it.

    Parameters
    ----------
    world : World
    costmap : array_like, the world's shape
        Non-negative costs; NaN (unknown) counts as ``maximum``.
    scale : float
        Running cost per unit time at ``maximum`` (units of C per second at unit speed).
    lethal : float or None
        Threshold of impassable costmap values; None disables the check.
    maximum : float
        Costmap value mapped to ``scale``.

    Returns
    -------
    float ndarray, the world's shape
    """
    cm = np.asarray(costmap, dtype=float)
    if cm.shape != world.shape:
        raise ValueError(f"costmap must have the grid's shape {world.shape}; got {cm.shape}")
    if not (np.isfinite(scale) and scale >= 0):
        raise ValueError(f"scale must be a finite number >= 0; got {scale!r}")
    if not (np.isfinite(maximum) and maximum > 0):
        raise ValueError(f"maximum must be a positive number; got {maximum!r}")
    cm = np.where(np.isnan(cm), maximum, cm)
    if (cm < 0).any():
        raise ValueError("costmap values must be >= 0")
    if lethal is not None:
        bad = (cm >= lethal) & world.free
        if bad.any():
            first = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(
                f"{int(bad.sum())} free cell(s) have a lethal costmap value >= {lethal:g} (first at "
                f"{first}); mark them as obstacles in the world (or pass lethal=None)"
            )
    c = scale * np.clip(cm, 0.0, maximum) / maximum
    return validate_running_cost(world, c)


def obstacle_distance(world: World) -> NDArray[np.float64]:
    """Euclidean distance in metres from each node to the nearest obstacle node.

    The array edge counts as an obstacle one node beyond the last node (unless the axis is
    periodic, where it is ignored; the distance is then the plain, non-wrapped one).
    Obstacle nodes read 0. If the world has no obstacle and no walled edge the result is +inf.
    """
    ob = np.asarray(world.obstacle)
    pad = [(0, 0) if p else (1, 1) for p in world.periodic]
    padded = np.pad(ob, pad, constant_values=True)
    if not padded.any():
        return np.full(world.shape, np.inf)
    d = ndimage.distance_transform_edt(~padded) * world.spacing
    sl = tuple(slice(0, None) if p else slice(1, -1) for p in world.periodic)
    return d[sl]


def running_cost_from_distance(
    world: World,
    *,
    weight: float,
    radius: float,
    power: float = 2.0,
) -> NDArray[np.float64]:
    """A running cost that grows near obstacles: ``c = weight · max(0, 1 − d/radius)^power``.

    ``d`` is the distance to the nearest obstacle in metres (:func:`obstacle_distance`); the cost
    is ``weight`` next to a wall and 0 beyond ``radius`` (a Nav2-style inflation layer).

    Parameters
    ----------
    world : World
    weight : float
        Cost per unit time at the wall, >= 0.
    radius : float
        Inflation radius in metres, > 0.
    power : float
        Shape of the decay (> 0; 1 = linear, 2 = quadratic).
    """
    for name, v, ok in (
        ("weight", weight, np.isfinite(weight) and weight >= 0),
        ("radius", radius, np.isfinite(radius) and radius > 0),
        ("power", power, np.isfinite(power) and power > 0),
    ):
        if not ok:
            bound = ">= 0" if name == "weight" else "> 0"
            raise ValueError(f"{name} must be a finite number {bound}; got {v!r}")
    d = obstacle_distance(world)
    c = weight * np.maximum(0.0, 1.0 - d / radius) ** power
    return validate_running_cost(world, c)
