"""Boundary variants: Dirichlet, Neumann (reflecting) and mixed walls, for both planners.

* **Dirichlet** (the default): an obstacle cell absorbs, with terminal cost C (+1). The harmonic
  flow is orthogonal to walls and keeps away from them (safe, long paths).
* **Neumann** (reflecting): an obstacle cell reflects — zero normal derivative of Φ at the wall,
  so the flow runs tangent to walls (short, riskier paths). In the optimal-control planner this is
  Kushner–Dupuis reflection: a move of the chain into a reflecting cell stays in place (time
  passes). Both planners read the same ``World.reflecting`` mask, so the choice is shared.
* **Mixed, per region**: some obstacle regions reflect, others absorb (:func:`reflecting_mask`
  with a list of labels).
* **Mixed, weighted** (Connolly & Grupen 1993): ``Φ_α = α Φ_D + (1 − α) Φ_N`` with
  ``α ∈ [0, 1]``. Away from reflecting walls both potentials are discrete harmonic, so Φ_α is
  too; at a wall it blends the two wall conditions (``∂_n Φ_α = α ∂_n Φ_D``). α trades the
  Dirichlet field's safety margin for the Neumann field's short, wall-hugging paths
  continuously (the tests measure the wall distance as α varies).

Goals stay Dirichlet. The Neumann problem is well posed only if every free region touches an
absorbing cell — at least one goal (or absorbing wall) per region; otherwise Φ is determined up to
a constant and the solvers raise. :func:`with_reflecting` checks that up front.

**Which walls reflect by default.** With *every* wall and the array edge reflecting and a single
goal cost, the harmonic Φ_N is the constant C_goal (the only Dirichlet data): no direction at
all. Connolly & Grupen keep a source (the start) at high potential; a start-independent planner
keeps the *outer* boundary absorbing instead. So :func:`neumann` makes the obstacle cells reflect
and leaves the array edge absorbing (``edge=True`` asks for a reflecting edge too), and
``check_boundary(world, planner="harmonic")`` rejects the degenerate case. The optimal-control
planner is not degenerate with all walls reflecting: the discount γ < 1 still prices the time to
the goal.

Trajectories on a Neumann field: the solvers keep the wall's cost C in reflecting cells (the
stencil never reads them), so the n-linear interpolant used by :mod:`hjbplan.paths.trajectory` still
rises within the last half cell before a wall; tangential flow decides everything further out.
Replacing the wall values by a zero-slope continuation makes descents graze wall cells and end
as "obstacle", so it is not done.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace as _dc_replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._deprecate import renamed_keywords
from ..chain.control import paper_control
from ..result import Solution
from ..solvers.harmonic import solve_harmonic
from ..stencil import build_stencil, check_well_posed
from ..world import World
from .regions import label_regions

__all__ = [
    "reflecting_mask",
    "with_reflecting",
    "neumann",
    "check_boundary",
    "mixed_harmonic",
]


def reflecting_mask(
    world: World,
    regions: Literal["all"] | Sequence[int] | ArrayLike = "all",
    *,
    obstacle_labels: ArrayLike | None = None,
) -> NDArray[np.bool_]:
    """Which obstacle cells reflect.

    Parameters
    ----------
    world : World
    regions : "all", sequence of int, or bool array of the grid's shape
        ``"all"``: every obstacle cell; a sequence: the obstacle regions with these labels
        (connected components numbered by :func:`hjbplan.problems.costs.label_regions`, or
        ``obstacle_labels``); a mask: those cells (must be obstacle cells).
    obstacle_labels : int array, optional
        User-given region labels of the obstacle cells (0 = none).

    Returns
    -------
    bool ndarray, the grid's shape
    """
    ob = np.asarray(world.obstacle)
    if isinstance(regions, str):
        if regions != "all":
            raise ValueError(f"regions must be 'all', a list of labels or a mask; got {regions!r}")
        return ob.copy()
    arr = np.asarray(regions)
    if arr.shape == ob.shape and arr.dtype == np.bool_:
        if (arr & ~ob).any():
            raise ValueError("the reflecting mask marks cells that are not obstacles; only walls reflect")
        return arr.copy()
    if arr.ndim != 1 or (arr.size and arr.dtype.kind not in "iu"):
        raise ValueError(
            "regions must be 'all', a sequence of integer region labels, or a bool mask of the "
            f"grid's shape {ob.shape}; got an array of shape {arr.shape} and dtype {arr.dtype}"
        )
    if obstacle_labels is None:
        labels, k = label_regions(ob)
    else:
        labels = np.asarray(obstacle_labels)
        if labels.shape != ob.shape:
            raise ValueError(f"obstacle_labels must have the grid's shape {ob.shape}")
        labels = np.where(ob, labels, 0)
        k = int(labels.max(initial=0))
    bad = [int(r) for r in arr if not 1 <= int(r) <= k]
    if bad:
        raise ValueError(f"obstacle region label(s) {bad} do not exist (labels are 1..{k})")
    return ob & np.isin(labels, arr)


def check_boundary(world: World, *, planner: Literal["hjb", "harmonic"] = "hjb") -> None:
    """Raise ``ValueError`` unless every free region touches an absorbing (Dirichlet) cell.

    A free region walled in by reflecting cells only has no unique value (Φ and J are defined up
    to a constant, and the chain never exits): it needs a goal (or an absorbing wall). With
    ``planner="harmonic"`` also reject Dirichlet data of a single value in a region that
    reflects somewhere (Φ would be that constant, with no gradient to follow).
    """
    if planner not in ("hjb", "harmonic"):
        raise ValueError(f"planner must be 'hjb' or 'harmonic'; got {planner!r}")
    st = build_stencil(world)
    check_well_posed(world, st)
    if planner == "harmonic" and st.is_self.any():
        ext = st.extend(world.cost, world.edge_cost)
        absorbing = ~st.is_self & (st.col < 0)
        vals = ext[st.nbr][absorbing]
        if vals.size and np.ptp(vals) == 0:
            raise ValueError(
                "with these reflecting walls the only absorbing cells all have the cost "
                f"{float(vals[0]):g}, so the harmonic potential is that constant and gives no "
                "direction; keep some walls absorbing (e.g. the array edge: edge=False) or give "
                "goals different costs"
            )


def with_reflecting(
    world: World,
    regions: Literal["all"] | Sequence[int] | ArrayLike = "all",
    *,
    edge: bool | None = None,
    obstacle_labels: ArrayLike | None = None,
    planner: Literal["hjb", "harmonic"] = "hjb",
) -> World:
    """A copy of ``world`` whose chosen obstacle regions reflect (Neumann walls).

    Parameters
    ----------
    world : World
    regions : see :func:`reflecting_mask`
    edge : bool, optional
        Whether the array edge reflects too; default: unchanged (absorbing unless the world says
        otherwise).
    obstacle_labels : int array, optional
    planner : {"hjb", "harmonic"}
        Which well-posedness check to apply (see :func:`check_boundary`).

    Raises
    ------
    ValueError
        If a free region is left without an absorbing cell (the Neumann problem needs at least
        one Dirichlet goal per region).
    """
    mask = reflecting_mask(world, regions, obstacle_labels=obstacle_labels)
    if edge is None:
        edge = world.edge_reflecting
    out = world.replace(reflecting=mask, edge_reflecting=bool(edge))
    try:
        check_boundary(out, planner=planner)
    except ValueError as e:
        raise ValueError(
            f"with reflecting walls the problem is not well posed: {e}. The Neumann problem needs "
            "at least one Dirichlet goal in every free region"
        ) from None
    return out


def neumann(world: World, *, edge: bool = False,
            planner: Literal["hjb", "harmonic"] = "hjb") -> World:
    """Every obstacle cell reflects; goals stay Dirichlet; the array edge reflects only if ``edge``.

    See :func:`with_reflecting` (and the module docs for why the edge stays absorbing).
    """
    return with_reflecting(world, "all", edge=edge, planner=planner)


@renamed_keywords(method="linear_solver")
def mixed_harmonic(
    world: World,
    alpha: float,
    *,
    regions: Literal["all"] | Sequence[int] | ArrayLike = "all",
    edge: bool | None = None,
    tol: float = 1e-12,
    linear_solver: str = "auto",
) -> Solution:
    """Connolly–Grupen weighted combination ``Φ_α = α Φ_D + (1 − α) Φ_N``.

    Parameters
    ----------
    world : World
        Its own reflecting mask is ignored: Φ_D has all walls absorbing, Φ_N the walls chosen by
        ``regions`` (and ``edge``) reflecting.
    alpha : float in [0, 1]
        1 = pure Dirichlet (safest), 0 = pure Neumann (shortest).
    regions, edge : see :func:`with_reflecting`
    tol, linear_solver : passed to :func:`~hjbplan.solvers.harmonic.solve_harmonic`.

    Returns
    -------
    Solution
        ``planner="harmonic"``, ``iteration="mixed(alpha=...)"``, on the **Dirichlet** world (so the
        obstacle nodes hold C and trajectories keep off walls by the α share); ``value`` Φ_α and
        ``policy`` its steepest-descent direction.
    """
    a = float(alpha)
    if not (np.isfinite(a) and 0.0 <= a <= 1.0):
        raise ValueError(f"alpha must be in [0, 1] (1 = Dirichlet, 0 = Neumann); got {alpha!r}")
    dirichlet = world.replace(reflecting=None, edge_reflecting=False)
    reflect = with_reflecting(dirichlet, regions, edge=edge, planner="harmonic")
    phi_d = solve_harmonic(dirichlet, tol=tol, linear_solver=linear_solver)
    phi_n = solve_harmonic(reflect, tol=tol, linear_solver=linear_solver)
    value = a * phi_d.value + (1.0 - a) * phi_n.value
    value = np.where(dirichlet.free, value, dirichlet.cost)
    st = build_stencil(dirichlet)
    ext = st.extend(value, dirichlet.edge_cost)
    policy = np.zeros(world.shape + (world.ndim,))
    policy.reshape(-1, world.ndim)[st.free_flat] = paper_control(st.differences(ext))
    return _dc_replace(
        phi_d, value=value, policy=policy, iteration=f"mixed(alpha={a:g})",
        iterations=phi_d.iterations + phi_n.iterations,
        residuals=phi_d.residuals + phi_n.residuals,
        solve_time=phi_d.solve_time + phi_n.solve_time,
    )
