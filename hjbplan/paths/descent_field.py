"""The field a path descends: a monotone transform of the value that keeps relative precision.

Descent follows the *direction* of −∇J, and the direction of an increasing function of J is the
same. The solver's fields, though, are kept with absolute precision against their ±1 boundary
values: at σ = 0 the value is ``J = C_goal · γ^T`` (T the travel time in units of the time step
δ), which falls to 1e-12 after ~530 cells at γ = 0.95 while the obstacle nodes beside the corridor
still hold +1, so every difference along the corridor is round-off *relative to that cell's
corners*. Φ of the harmonic planner equals +1 to the last bit deep in a long corridor. So the
library descends (:func:`descent_field`, the one rule used by :func:`~hjbplan.paths.descend` and
the command line):

* **HJB planner where no free J is positive** (always at σ = 0, usually at σ > 0): the
  travel-time transform ``T = ln(−J) / ln γ`` (exactly the travel time at σ = 0; an increasing
  function of J for any σ), continued where J underflowed (:func:`continue_field`). A value
  with positive free nodes (σ > 0 near walls: "waiting is safer than moving") is descended as
  it is, so that its local minima keep their basins. T grows by ~1 per cell
  wherever J is still a normal number, and neighbours differ by O(1) relative to the corner scale.
* **Harmonic planner with the default costs (goals −1, obstacles and edge +1):** ``ψ = −log h``,
  h the goals' harmonic measure solved with relative precision (:func:`log_goal_measure`;
  Φ = 1 − 2h). Larger maps than its sparse factorisation allows keep Φ.
* Anything else (a plain array, custom harmonic costs): the field itself.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..result import Solution
from ..stencil import build_stencil, check_well_posed
from ..world import World

__all__ = ["DescentField", "continue_field", "descent_field", "log_goal_measure", "travel_time"]


@dataclass(frozen=True)
class DescentField:
    """A node field to descend and the value beyond the array edge.

    Attributes
    ----------
    value : ndarray, shape ``world.shape``
        The field (an increasing transform of the solution's value on free nodes).
    edge_value : float
        Field value beyond a non-periodic edge.
    name : str
        ``"value"``, ``"travel_time"`` or ``"log_goal_measure"``.
    """

    value: NDArray[np.float64]
    edge_value: float
    name: str


def travel_time(value: NDArray[np.float64], gamma: float, edge_value: float,
                world: World | None = None) -> DescentField:
    """``T = ln(−J)/ln γ`` where J < 0, ``top + J`` where J ≥ 0 (an increasing map of J).

    Parameters
    ----------
    value : ndarray
        The HJB value J (any shape), finite.
    gamma : float
        Discount factor in (0, 1).
    edge_value : float
        J beyond the array edge (the world's ``edge_cost``); transformed the same way.
    world : World, optional
        With it, free nodes whose J underflowed to 0 (γ^T below 1e-308: T ≳ 745/ln(1/γ) steps,
        ~1,070 cells at γ = 0.5) but that are connected to a goal get T continued from the
        resolved nodes (:func:`continue_field`), so descent works in corridors of any length.

    Examples
    --------
    >>> import numpy as np
    >>> f = travel_time(-0.9 ** np.array([0.0, 1.0, 700.0]), 0.9, 1.0)
    >>> np.round(f.value, 6).tolist(), f.name
    ([0.0, 1.0, 700.0], 'travel_time')
    """
    if not 0.0 < gamma < 1.0:
        raise ValueError(f"travel_time needs 0 < gamma < 1; got {gamma!r}"[:120])
    J = np.asarray(value, dtype=float)
    lg = np.log(gamma)
    neg = J < 0
    T = np.full_like(J, np.nan)
    with np.errstate(divide="ignore"):
        T[neg] = np.log(-J[neg]) / lg + 0.0
    lost = np.abs(J) < 1e-300  # J underflowed (0, ±denormal): no information left
    T[lost] = np.nan
    if world is not None:
        T = continue_field(world, T)
    finite = T[np.isfinite(T)]
    hi = float(finite.max()) if finite.size else 0.0
    lo = float(finite.min()) if finite.size else 0.0
    top = hi + max(10.0, 0.1 * (hi - lo))
    rest = np.isnan(T)  # J >= 0 (resolved or not): above every T, increasing in J
    T[rest] = top + np.maximum(J[rest], 0.0)
    if edge_value < 0:
        edge = float(np.log(-edge_value) / lg)
    else:
        edge = top + float(edge_value)
    return DescentField(T, edge, "travel_time")


def continue_field(world: World, F: NDArray[np.float64]) -> NDArray[np.float64]:
    """Fill the free nodes where ``F`` is NaN (no information: the value underflowed) but that
    are connected to resolved free nodes, by a distance continuation.

    ``F_fill(x) = min_r (F(r) + w · d(r, x))`` over resolved free nodes r, with d the number of
    stencil steps through unresolved free nodes and w the largest difference of F across a
    resolved edge: a field without local minima in the filled region that descends towards the
    resolved nodes, along the corridor that holds them (where values underflow, the corridor is
    the only information left). Unconnected nodes stay NaN. Cost: one Dijkstra, only when some
    node needs it.

    Parameters
    ----------
    world : World
    F : ndarray, shape ``world.shape``
        Field, NaN where unresolved (its boundary nodes are not used).

    Returns
    -------
    ndarray, shape ``world.shape``
    """
    free = world.free
    need = free & np.isnan(F)
    if not need.any() or not (free & ~np.isnan(F)).any():
        return F
    from scipy import ndimage

    lab, _ = ndimage.label(free)
    has = np.zeros(int(lab.max()) + 1, bool)
    has[lab[free & ~np.isnan(F)]] = True
    has[0] = False
    need &= has[lab]
    if not need.any():
        return F
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    st = build_stencil(world)
    m, k = st.col.shape
    Ff = F.ravel()[st.free_flat]
    info = ~np.isnan(Ff)
    i = np.repeat(np.arange(m), k)
    j = st.col.ravel()
    keep = j >= 0
    i, j = i[keep], j[keep]
    both = info[i] & info[j]
    w = float(np.abs(Ff[i[both]] - Ff[j[both]]).max()) if both.any() else 1.0
    w = max(w, 1e-12)
    fmin = float(Ff[info].min())
    into = ~info[j]  # edges into unresolved nodes carry the distance
    src = np.flatnonzero(info)
    rows = np.r_[i[into], np.full(src.size, m)]
    cols = np.r_[j[into], src]
    vals = np.r_[np.full(int(into.sum()), w), Ff[src] - fmin + w]
    G = coo_matrix((vals, (rows, cols)), shape=(m + 1, m + 1)).tocsr()
    d = dijkstra(G, directed=True, indices=m)[:m]
    out = F.copy()
    fill = ~info & np.isfinite(d)
    out.ravel()[st.free_flat[fill]] = fmin - w + d[fill]
    return out


def log_goal_measure(world: World, *, max_fill: float = 2e8) -> tuple[NDArray[np.float64], float]:
    """``ψ = −log h`` with h the harmonic measure of the goals (h = 1 on goals, 0 on obstacles).

    For the default costs Φ = 1 − 2h, so descending ψ is harmonic control — but ψ keeps relative
    precision where Φ equals 1 to the last bit (deep in long corridors, behind narrow passages),
    so descent works there too. h is solved by sparse LU in natural order without pivoting: the
    factors of this M-matrix are M-matrices, so no step cancels and h is accurate componentwise
    (until it underflows below 1e-308).

    Where h underflows to 0 on a node connected to a goal (a 1-cell corridor loses a factor
    2 + √3 per cell: h < 1e-308 after ~540 cells), ψ is continued by :func:`continue_field`.

    Returns ``(psi, top)``: ψ on every node (0 on goals, ``top`` on obstacles and unconnected
    nodes) and the value to use beyond the array edge. Raises ValueError when the natural-order factors
    would exceed ``max_fill`` entries (about m × row length): use Φ on such large open maps.
    """
    from scipy.sparse.linalg import splu

    from ..solvers.harmonic import _system
    from ..solvers.linalg import stencil_csr

    st = build_stencil(world)
    check_well_posed(world, st)
    band = int(np.prod(world.shape[1:])) if world.ndim > 1 else 1
    if float(st.m) * band > max_fill:
        raise ValueError(
            f"log_goal_measure needs ~{st.m * band:.3g} LU entries on this {world.shape} grid "
            f"(limit {max_fill:.3g}); use solve_harmonic's Φ instead")
    diag, W, rhs, _ = _system(world, st, values=world.goal.astype(float), edge_value=0.0)
    A = stencil_csr(diag, W, st.col).tocsc()
    h_free = splu(A, permc_spec="NATURAL", diag_pivot_thresh=0.0).solve(rhs)
    h = np.where(world.goal, 1.0, 0.0)
    h.ravel()[st.free_flat] = np.maximum(h_free, 0.0)
    with np.errstate(divide="ignore"):
        psi = -np.log(h)
    psi[~np.isfinite(psi)] = np.nan
    psi = continue_field(world, psi)  # h underflowed (1-cell corridors beyond ~560 cells)
    finite = psi[np.isfinite(psi)]
    top = float(finite.max() + 10.0) if finite.size else 10.0
    psi[np.isnan(psi)] = top
    return psi, top


def _default_costs(world: World) -> bool:
    c = world.cost
    return bool(
        np.all(c[world.goal] == -1.0) and np.all(c[world.obstacle] == 1.0) and world.edge_cost == 1.0
    )


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def descent_field(solution: Solution) -> DescentField:
    """The field :func:`~hjbplan.paths.descend` follows for ``solution`` (see the module docs).

    Parameters
    ----------
    solution : Solution
        A solved HJB or harmonic value.

    Returns
    -------
    DescentField
        ``value`` has the world's shape; its descent directions are those of the solution's value.
    """
    hit = _CACHE.get(solution)
    if hit is not None:
        return hit
    world = solution.world
    value = np.asarray(solution.value, dtype=float)
    out = DescentField(value, float(world.edge_cost), "value")
    free = value[world.free]
    if (solution.planner == "hjb" and solution.gamma is not None and 0.0 < solution.gamma < 1.0
            and not (free >= 1e-300).any()):
        out = travel_time(value, float(solution.gamma), float(world.edge_cost), world)
    elif solution.planner == "harmonic" and _default_costs(world):
        try:
            psi, top = log_goal_measure(world)
        except ValueError:  # too large for the sparse factorisation: keep Φ
            pass
        else:
            out = DescentField(psi, top, "log_goal_measure")
    _CACHE[solution] = out
    return out
