"""The field a path descends: a monotone transform of the value, or the goal-hitting measure of
its chain, kept with relative precision.

Descent follows the *direction* of −∇J, and the direction of an increasing function of J is the
same. The solver's fields, though, are kept with absolute precision against their ±1 boundary
values: at σ = 0 the value is ``J = C_goal · γ^T`` (T the travel time in units of the time step
δ), which falls to 1e-12 after ~530 cells at γ = 0.95 while the obstacle nodes beside the corridor
still hold +1, so every difference along the corridor is round-off *relative to that cell's
corners*. Φ of the harmonic planner equals +1 to the last bit deep in a long corridor. So the
library descends (:func:`descent_field`, the one rule used by :func:`~hjbplan.paths.descend`,
hence by ``hjbplan plan``, the viewer and ``hjbplan scen``):

* **HJB planner where no free J is positive** (always at σ = 0 with the default costs): the
  travel-time transform ``T = ln(−J) / ln γ`` (exactly the travel time at σ = 0; an increasing
  function of J for any σ), continued where J underflowed (:func:`continue_field`). Such a J has
  no node-wise local minimum: at a free node x whose neighbours all have J ≥ J(x),
  ``J(x) = c·τ + e^(−λτ) Σ p·J(nb) ≥ c·τ + e^(−λτ)·J(x)`` gives ``J(x) ≥ 0``.
* **HJB planner at σ > 0 with positive free nodes** (J ≥ 0 near walls: "waiting is safer than
  moving", where the obstacle term dominates; with the default +1 walls that is nearly every
  σ > 0 solve): there J *can* have node-wise local minima (σ = 5 on the Moving AI ``arena``: half
  the paths stalled in side rooms), so the library descends ``ψ = −log G`` instead, with
  ``G(x) = E[γ^τ · w(goal hit); a goal is hit first]`` the discounted goal-hitting measure of the
  chain under the solved policy (:func:`goal_measure`; w = −C of the goal hit, 1 by default).
  G solves one linear system with the final policy's transition weights (eq. 7):
  ``G(x) = e^(−λτ(x)) Σ_j p_j(x)·G(nb_j)``, G = w on goals and 0 on obstacles and beyond the edge;
  with ``e^(−λτ) < 1`` and ``Σ p = 1`` every free node with G > 0 has a neighbour with a larger G
  (the discrete maximum principle), so ψ has no node-wise local minimum and node-wise descent
  always arrives. At σ > 0 every neighbour has weight σ²/2 > 0, so G > 0 on every node connected
  to a goal and a zero is underflow only (continued as above). It generalises both other rules:
  at σ = 0 with the default costs G = −J (ψ = T·ln(1/γ)); for the harmonic planner G = h.
  Maps too large for its sparse factorisation keep J.
* **Harmonic planner with the default costs (goals −1, obstacles and edge +1):** ``ψ = −log h``,
  h the goals' harmonic measure solved with relative precision (:func:`log_goal_measure`;
  Φ = 1 − 2h). Larger maps than its sparse factorisation allows keep Φ.
* Anything else (a plain array, custom harmonic costs, σ = 0 with positive free J, where the
  policy's chain may not reach a goal at all): the field itself.

``rule="monotone"`` (``descend(..., field="monotone")``) keeps the increasing transforms and
never switches to G: descent along the value's own gradient, the paper's controller, which
stalls on the local minima of J ("staying away from obstacles is safer than moving"); the
Figure 2 experiment uses it. :func:`~hjbplan.paths.prepare_descent` computes and caches the
default field once per solution (``hjbplan scen`` counts it in the solve time).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..result import Solution
from ..stencil import build_stencil, check_well_posed
from ..world import World

__all__ = ["DescentField", "continue_field", "descent_field", "goal_measure", "log_goal_measure",
           "travel_time"]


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
        ``"value"``, ``"travel_time"`` or ``"log_goal_measure"`` (−log of the goal-hitting measure:
        h for the harmonic planner, G of :func:`goal_measure` for the HJB planner).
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


def _check_fill(world: World, st, max_fill: float, what: str) -> None:
    """Refuse a natural-order factorisation whose fill (about m × row length) exceeds ``max_fill``
    or, at 16 bytes per entry (value and index, L and U), the memory budget
    (:func:`hjbplan.memory.memory_budget`): an upper bound, the fill-reducing order needs less."""
    from ..memory import human_bytes, memory_budget

    band = int(np.prod(world.shape[1:])) if world.ndim > 1 else 1
    fill = float(st.m) * band
    if fill > max_fill:
        raise ValueError(
            f"{what} needs ~{fill:.3g} LU entries on this {world.shape} grid "
            f"(limit {max_fill:.3g}); descend the value itself instead")
    have = memory_budget()
    if have is not None and 16.0 * fill > have:
        raise ValueError(
            f"{what} may need ~{human_bytes(16.0 * fill)} for its LU factors on this {world.shape} "
            f"grid but only {human_bytes(have)} is available; descend the value itself instead")


def _solve_m_matrix(world: World, st, diag, W, rhs, goal_values) -> NDArray[np.float64]:
    """The nonnegative solution of the M-matrix system ``A g = rhs`` on the free nodes (A from
    the stencil form; rhs ≥ 0), on every node: ``goal_values`` on goals, 0 on obstacles.

    Sparse LU without pivoting after a symmetric fill-reducing permutation (COLAMD in SuperLU's
    symmetric mode: ``P A Pᵀ`` is again an M-matrix; ~5× less fill than natural order on a 512²
    maze): the factors of an M-matrix are M-matrices, so the substitutions only add nonnegative
    terms and g keeps relative precision componentwise (until it underflows below 1e-308). Should
    SuperLU not keep the permutation symmetric, natural order is used.
    """
    from scipy.sparse.linalg import splu

    from ..solvers.linalg import stencil_csr

    A = stencil_csr(diag, W, st.col).tocsc()
    lu = splu(A, permc_spec="COLAMD", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    if not np.array_equal(lu.perm_r, lu.perm_c):  # a row pivot: not P A Pᵀ
        lu = splu(A, permc_spec="NATURAL", diag_pivot_thresh=0.0)
    g = lu.solve(rhs)
    out = np.where(world.goal, goal_values, 0.0)
    out.ravel()[st.free_flat] = np.maximum(g, 0.0)
    return out


def _neg_log(world: World, G: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """``(−log G continued where G underflowed, top)``: ``top`` on obstacles, unconnected nodes
    and beyond the edge."""
    with np.errstate(divide="ignore"):
        psi = -np.log(G)
    psi[~np.isfinite(psi)] = np.nan
    psi = continue_field(world, psi)  # G underflowed (1-cell corridors beyond a few hundred cells)
    finite = psi[np.isfinite(psi)]
    top = float(finite.max() + 10.0) if finite.size else 10.0
    psi[np.isnan(psi)] = top
    return psi, top


def log_goal_measure(world: World, *, max_fill: float = 2e8) -> tuple[NDArray[np.float64], float]:
    """``ψ = −log h`` with h the harmonic measure of the goals (h = 1 on goals, 0 on obstacles).

    For the default costs Φ = 1 − 2h, so descending ψ is harmonic control — but ψ keeps relative
    precision where Φ equals 1 to the last bit (deep in long corridors, behind narrow passages),
    so descent works there too. h is solved by sparse LU without pivoting (after a symmetric
    permutation): the factors of this M-matrix are M-matrices, so no step cancels and h is
    accurate componentwise (until it underflows below 1e-308).

    Where h underflows to 0 on a node connected to a goal (a 1-cell corridor loses a factor
    2 + √3 per cell: h < 1e-308 after ~540 cells), ψ is continued by :func:`continue_field`.

    Returns ``(psi, top)``: ψ on every node (0 on goals, ``top`` on obstacles and unconnected
    nodes) and the value to use beyond the array edge. Raises ValueError when natural-order factors
    would exceed ``max_fill`` entries (about m × row length, the bound on the fill): use Φ on such
    large open maps.
    """
    from ..solvers.harmonic import _system

    st = build_stencil(world)
    check_well_posed(world, st)
    _check_fill(world, st, max_fill, "log_goal_measure")
    diag, W, rhs, _ = _system(world, st, values=world.goal.astype(float), edge_value=0.0)
    h = _solve_m_matrix(world, st, diag, W, rhs, 1.0)
    return _neg_log(world, h)


def goal_measure(solution: Solution, *, max_fill: float = 2e8) -> NDArray[np.float64]:
    """The discounted goal-hitting measure ``G = E[γ^τ · w(goal); a goal is hit first]`` of the
    chain of eq. (7) under the solution's policy, on every node.

    ``G(x) = e^(−λτ(x)) Σ_j p_j(x) G(nb_j)`` on free nodes with the weights of the final policy u
    (``w_j = σ²/2 + δ·max(±u_i, 0)``, ``N = Σ w``, ``p = w/N``, ``τ = δ²/N``, λ = −ln γ), written
    as ``(N·e^(λτ) − w_self) G(x) − Σ_free w_j G(nb_j) = Σ_goal w_j·w(goal)``: an M-matrix
    (row excess ``N·expm1(λτ)`` plus the boundary weights, formed without cancellation), solved
    by sparse LU without pivoting (after a symmetric permutation), so G keeps relative precision
    far from the goals. Boundary data: ``w = −C`` on goal nodes with a negative cost (1 with the defaults),
    0 on other goals, obstacles and beyond the edge.

    Parameters
    ----------
    solution : Solution
        An HJB solution (``planner == "hjb"``, 0 < γ < 1).
    max_fill : float
        Largest natural-order factorisation allowed (free nodes × row length, a bound on the
        fill); ValueError beyond it.

    Returns
    -------
    ndarray, shape ``world.shape``
        G ∈ [0, 1] (for the default costs); at σ = 0 with the default costs, G = −J.

    Examples
    --------
    >>> import numpy as np
    >>> from hjbplan.solvers.hjb import solve_hjb
    >>> from hjbplan.world import World
    >>> ob = np.zeros((1, 6), bool); go = np.zeros((1, 6), bool); go[0, 0] = True
    >>> sol = solve_hjb(World(ob, go), sigma=0.0, gamma=0.9)
    >>> bool(np.allclose(goal_measure(sol), -sol.value * World(ob, go).free + go))
    True
    """
    from ..chain.control import chain_weights, evaluation_system

    if solution.planner != "hjb" or solution.gamma is None or not 0.0 < solution.gamma < 1.0:
        raise ValueError("goal_measure needs an HJB solution with 0 < gamma < 1; got planner "
                         f"{solution.planner!r:.20}, gamma {solution.gamma!r:.20}")
    world = solution.world
    st = build_stencil(world)
    _check_fill(world, st, max_fill, "goal_measure")
    sigma = float(solution.sigma or 0.0)
    u = solution.policy.reshape(-1, world.ndim)[st.free_flat]
    adv, N = chain_weights(u, sigma, world.spacing)
    if not np.all(N > 0):
        raise ValueError("goal_measure needs a unit control on every free node (sigma = 0 and "
                         "a zero policy vector gives the chain no move)")
    w, _, diag, W = evaluation_system(st, adv, N, sigma, float(-np.log(solution.gamma)), world.spacing)
    wgoal = np.where(world.goal, np.maximum(-np.asarray(world.cost, float), 0.0), 0.0)
    ext = st.extend(wgoal, 0.0)
    rhs = np.where((st.col < 0) & ~st.is_self, w * ext[st.nbr], 0.0).sum(axis=1)
    return _solve_m_matrix(world, st, diag, W, rhs, wgoal)


def _default_costs(world: World) -> bool:
    c = world.cost
    return bool(
        np.all(c[world.goal] == -1.0) and np.all(c[world.obstacle] == 1.0) and world.edge_cost == 1.0
    )


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def descent_field(solution: Solution, rule: str = "auto") -> DescentField:
    """The field :func:`~hjbplan.paths.descend` follows for ``solution`` (see the module docs).

    Parameters
    ----------
    solution : Solution
        A solved HJB or harmonic value.
    rule : {"auto", "monotone"}
        ``"auto"``: the library's rule (module docs). ``"monotone"``: increasing transforms of
        the value only (travel time, −log h), never the goal-hitting measure G: descent along the
        value's own gradient, the paper's controller, which stalls where J has local minima
        (Figure 2 at σ = 1 and 50 shows exactly that).

    Returns
    -------
    DescentField
        ``value`` has the world's shape; its descent directions are those of the solution's value
        (travel time, log goal measure of a harmonic solution) or of its goal-hitting measure G
        (an HJB solution at σ > 0 with positive free values); cached per solution.
    """
    if rule not in ("auto", "monotone"):
        raise ValueError(f"rule must be 'auto' or 'monotone'; got {rule!r:.80}")
    cache = _CACHE.setdefault(solution, {})
    hit = cache.get(rule)
    if hit is not None:
        return hit
    world = solution.world
    value = np.asarray(solution.value, dtype=float)
    out = DescentField(value, float(world.edge_cost), "value")
    if solution.planner == "hjb" and solution.gamma is not None and 0.0 < solution.gamma < 1.0:
        if not (value[world.free] >= 1e-300).any():  # no local minima (module docs)
            out = travel_time(value, float(solution.gamma), float(world.edge_cost), world)
        elif rule == "auto" and (solution.sigma or 0.0) > 0.0:  # J may have local minima; G not
            try:
                psi, top = _neg_log(world, goal_measure(solution))
            except ValueError:  # too large for the sparse factorisation: keep J
                pass
            else:
                out = DescentField(psi, top, "log_goal_measure")
    elif solution.planner == "harmonic" and _default_costs(world):  # both rules: −log h
        other = cache.get("monotone" if rule == "auto" else "auto")
        if other is not None:
            out = other
        else:
            try:
                psi, top = log_goal_measure(world)
            except ValueError:  # too large for the sparse factorisation: keep Φ
                pass
            else:
                out = DescentField(psi, top, "log_goal_measure")
    cache[rule] = out
    return out
