"""Multilevel (nested, coarse-to-fine) policy iteration for :func:`hjbplan.solve_hjb`.

On a large map policy iteration spends most of its evaluations moving the boundaries between
the basins of the goals a few cells per iteration. Nested iteration removes that: the world is
coarsened by 2 per axis, recursively, each coarse level is solved (to a loose tolerance) from the
prolonged solution of the level below it, and fine policy iteration starts from the prolonged
coarse solution. The fine fixed point is untouched — the coarse levels only choose the start.

The scheme (the evidence is in ``docs/architecture.md``, "Multilevel policy iteration"):

* **Coarsening** (:func:`coarsen`): a coarse cell is a goal if any of its fine cells is one
  (cost: the mean of their goal costs), else an obstacle if at least half of its fine cells are
  obstacles (cost: the mean of their obstacle costs), else free (running cost: the mean over its
  free cells). An odd side is padded with obstacle cells of the edge cost (the same as the
  absorbing edge). Walls one cell thick stay closed; a corridor one cell wide may close, so a
  coarse level is **kept only if it keeps the topology**: no coarse free region may be cut off from
  the goals while its fine cells reach one, and at most ``MAX_LOST`` of the goal-reaching fine
  cells may fall into coarse obstacles. The first level that fails ends the hierarchy.
* **Reduced noise per level**: the chain adds numerical diffusion ~δ|u| per axis, so a coarse
  grid at the same σ is effectively noisier and puts its basin boundaries elsewhere. Level ℓ
  (step δ_ℓ = 2^ℓ δ) is solved at ``σ_ℓ² = max((SIGMA_FLOOR·σ)², σ² − BETA·(δ_ℓ − δ))``: the
  correction only models the diffusion along the motion, and a level without noise (what the
  plain correction gives every coarse level of σ = 0.5) starts the fine level from the σ = 0
  basins, which stalled it at 2040². γ (per unit time) is the same at every level. With γ = 1 a
  level whose σ_ℓ would be 0 (σ = 0) ends the hierarchy (σ = 0, γ = 1 is ill-posed).
* **Prolongation** (:func:`prolong`): (multi)linear interpolation between coarse node centres
  over the coarse free and goal nodes only (obstacle nodes carry no weight; a fine node with no
  such coarse neighbour takes the nearest one). In the large-σ (deviation) formulation the
  deviation U = J − Φ is prolonged, not J, so that the start keeps its relative precision.
* Coarse levels are solved to a scaled Bellman residual of ``COARSE_TOL`` (never tighter than the
  fine tolerance asks), with throw=False: an unconverged coarse level is still a start. The
  residual is absolute, and far from the goals J is tiny (γ^T: ~10⁻⁶ at 1400 steps of γ = 0.99),
  so a loose coarse tolerance leaves the far regions of a large map unresolved. Where the far
  field is shallow (no such tiny region) the coarse levels above the coarsest are solved only to
  ``SHALLOW_COARSE_TOL``: the fine level's residuals come out the same.

Multilevel runs by default (``solve_hjb(multilevel=None)``) on maps of at least ``MIN_CELLS`` free
nodes, for 0 < σ² < ``MAX_SIGMA2``·δ (below the Laplace-preconditioned regime of
``hjb.LAPLACE_SIGMA2``), and for σ = 0 when the ordered σ = 0 pass is not available (it is exact for the
paper's rule); ``solve_hjb(multilevel=True)`` forces it on any map (tests do), ``False`` turns it
off. Worlds with periodic axes or reflecting walls are solved single-level.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from ..result import ConvergenceError
from ..world import World

__all__ = ["MIN_CELLS", "BETA", "SIGMA_FLOOR", "COARSE_TOL", "SHALLOW_COARSE_TOL", "SHALLOW_LIN_CAP",
           "coarsen", "prolong", "level_sigma", "wanted", "hierarchy", "coarse_start"]

#: Default threshold: multilevel when the map has at least this many free nodes (see the
#: measurements in docs/architecture.md: below it the single-level solve is already short).
MIN_CELLS = 40_000
#: ... and when σ² < MAX_SIGMA2·δ (= hjb.LAPLACE_SIGMA2: from there the evaluations take the
#: Laplace preconditioner, and the coarse levels save about what they cost: 1020² maze σ = 7.5 /
#: 10 / 15, 4 fine evaluations against 7 / 6 / 5, 3.0–3.2 / 2.5 / 1.8–2.0 s against 3.3–4.1 / 2.5 /
#: 1.9–2.1 s). Below it single-level policy iteration takes 7–8 evaluations at σ = 5.5–7, the
#: multilevel start 6–7 in the standard form (hjb.DEVIATION_SIGMA2): 1020² maze σ = 6 4.9–5.0 →
#: 3.4 s, room σ = 6 5.7–6.2 → 3.7–3.8 s.
MAX_SIGMA2 = 50.0
#: The coarsest level has at most about this many free nodes (its cold solve is cheap).
COARSEST_CELLS = 4_000
#: σ_ℓ² = max(0, σ² − BETA·(δ_ℓ − δ)): the numerical diffusion of a coarser step.
BETA = 0.36
#: ... but never below SIGMA_FLOOR·σ: the correction models the numerical diffusion along the
#: motion (δ_ℓ|u_i| per axis), while across it the chain diffuses by σ² alone at every step, and
#: that lateral noise (how often a path brushes a wall) is what places the basin boundaries. With
#: σ_ℓ = 0 (β(δ_ℓ − δ) ≥ σ², every coarse level of σ = 0.5) the fine level started from the
#: σ = 0 basins and stalled at 2040² (> 300 s); with the floor it takes 4–7 evaluations.
SIGMA_FLOOR = 0.5
#: Scaled Bellman residual to which the coarse levels are solved (the fine tolerance asked, if
#: looser). It was 1e-6: the largest residuals of the fine start were then at nodes with
#: J ~ −10⁻⁶ (γ^T deep in the maze), where 1e-6 is no precision at all, and the fine level paid a
#: linear tail of policy iterations to resolve them — maze, σ = 0.5: 7 fine evaluations at 2048²,
#: 16 at 4096² (σ = 1: 17). At 1e-10 the same 2048² solve takes 4, and the coarse levels did not
#: cost more (each starts from a better prolonged start); at 1024² both take 4.
COARSE_TOL = 1e-10
#: Coarse levels of at least this many free nodes solve their evaluations by the multigrid even
#: below ``linalg.DIRECT_LIMIT`` (the 12,401-node level of the 1020² maze: 7 sparse LU
#: factorisations of ~30 ms each; 1024² maze, whole solve, best of 3: σ = 1 3.28 → 2.84 s,
#: σ = 0.5 3.15 → 3.03 s).
COARSE_MULTIGRID_MIN = 5_000
#: The control rule of the coarse levels (they make only the fine level's start): the exact rule's
#: coarse levels use the paper rule, whose improvement and sweeps cost a third of the exact
#: rule's angle search (1024² maze, process time: exact σ = 0.5 6.77 → 5.88 s, σ = 1 7.02 → 6.39 s;
#: 4 fine evaluations either way, values within 1.3e-12).
COARSE_CONTROL = {"exact": "paper"}
#: Largest fraction of goal-reaching fine cells that may fall into coarse obstacles.
MAX_LOST = 0.25
#: Every coarse level but the coarsest (each starts from the prolongation of the level below it)
#: is solved only to this scaled Bellman residual where the far field is shallow
#: (``hjb._deep_far_field`` false on that level's prolonged start: the gate of the fine level's
#: absolute evaluation tolerances, closed) and σ > 0. There the fine level's first residual is the
#: difference of the two discretisations (2e-2 on the 1020² maze at σ = 0.5), and the fine
#: evaluations follow the same residuals to the digit whether the coarse levels were solved to
#: 1e-10 or to 1e-4 (the largest: 4 evaluations or 1). 1020² maze, one process, off → on,
#: σ = 0.5 / 1 / 2 / 5: 3.10–3.43 → 2.61–2.62, 3.06–3.28 → 2.77–2.95, 5.67–5.87 → 5.30–5.35,
#: 5.12–5.26 → 4.16–4.22 s; fine evaluations 4 / 4 / 7 / 7 → 4 / 4 / 7 / 6 (docs/multilevel.md,
#: "The largest coarse level, and the others"). Where the far field is deep a coarse level's
#: far-field precision is what the fine start needs (2048² maze with its 1024² level at 1e-4:
#: 4 → 5 fine evaluations at σ = 0.5, 3 → 6 at σ = 1), so they keep ``COARSE_TOL`` (the gate is
#: open on every level there, as on the 1024² room at σ ≤ 2).
SHALLOW_COARSE_TOL = 1e-4
#: ... and the evaluations of such a level are solved to at most this relative tolerance (the
#: factor rule, ``hjb.LIN_TOL_FACTOR`` × the residual, below it) instead of ``hjb.LIN_TOL_CAP``
#: (1e-6): a level solved to 1e-4 as a start gains nothing from evaluations solved to 1e-6.
#: One process against the cap of 1e-6, the 1024² maze, paper rule, σ = 0.25 / 0.5 / 1 / 2 / 3
#: / 5 / 7: BiCGStab iterations 43 / 44 / 53 / 63 / 60 / 49 / 46 → 34 / 38 / 49 / 57 / 54 / 42 /
#: 41 (on the shallow levels: σ = 0.5, 205,774 nodes 5 → 3, 50,659 nodes 9 → 7), the
#: same fine evaluations but at σ = 3, whose fine iteration takes another course: 6 → 4. Exact
#: rule σ = 0.5 / 1 / 3: 4 / 4 / 6 → 4 / 4 / 4 evaluations; 512² maze σ = 0.5 / 1 / 3: the same
#: counts, 43 / 67 / 72 → 37 / 62 / 65 iterations; room σ = 5: 7 → 6 evaluations. No count
#: rose. Levels with a deep far field (the 1024² room at σ ≤ 3, the 2048² maze) keep COARSE_TOL
#: and this cap does not reach them (benchmarks/analysis.md, "Round 25").
SHALLOW_LIN_CAP = 1e-4


def level_sigma(sigma: float, spacing: float, coarse_spacing: float, beta: float | None = None,
                floor: float | None = None) -> float:
    """σ_ℓ = sqrt(max((floor·σ)², σ² − β(δ_ℓ − δ))) for a level of step ``coarse_spacing``.

    β defaults to :data:`BETA`, the floor to :data:`SIGMA_FLOOR` (σ_ℓ ≥ σ/2).

    Examples
    --------
    >>> level_sigma(1.0, 1.0, 2.0), level_sigma(0.5, 1.0, 2.0), level_sigma(0.0, 1.0, 4.0)
    (0.8, 0.25, 0.0)
    """
    beta = BETA if beta is None else beta
    floor = SIGMA_FLOOR if floor is None else floor
    s2 = sigma * sigma
    return float(np.sqrt(max(floor * floor * s2, s2 - beta * (coarse_spacing - spacing))))


def supported(world: World) -> bool:
    """Worlds the coarsening handles: no periodic axes, no reflecting walls or edge."""
    return not (any(world.periodic) or world.reflecting.any() or world.edge_reflecting)


def wanted(world: World, sigma: float) -> bool:
    """The default of ``solve_hjb(multilevel=None)`` for ``world`` at noise ``sigma``."""
    from .hjb import _ordered_ok

    if int(np.count_nonzero(world.free)) < MIN_CELLS or not supported(world):
        return False
    if sigma**2 >= MAX_SIGMA2 * world.spacing:
        return False
    return not (sigma == 0.0 and _ordered_ok(world))


def _pad_even(a: NDArray, fill) -> NDArray:
    """``a`` padded to even sides with ``fill`` (no copy when they are even already)."""
    pad = [(0, s % 2) for s in a.shape]
    return np.pad(a, pad, constant_values=fill) if any(p for _, p in pad) else a


def _block_sum(a: NDArray) -> NDArray:
    """Sum over each 2^n block of an even-sided array ``a`` (shape halved): the 2^n strided views
    added, in a fixed order (no transposed copy of ``a``)."""
    out = None
    for off in np.ndindex(*(2,) * a.ndim):
        part = a[tuple(slice(o, None, 2) for o in off)]
        out = part.astype(float) if out is None else out + part
    return out


def _block_mean(values: NDArray, mask: NDArray) -> NDArray:
    """Mean of ``values`` over the ``mask`` cells of each 2^n block (0 where none); even sides."""
    cnt = _block_sum(mask)
    return np.where(cnt > 0, _block_sum(np.where(mask, values, 0.0)) / np.maximum(cnt, 1), 0.0)


def coarsen(world: World, running_cost: NDArray[np.float64]) -> tuple[World, NDArray[np.float64]]:
    """The world coarsened by 2 per axis and its running cost (both of the coarse shape).

    Parameters
    ----------
    world : World
        Without periodic axes or reflecting walls (see :func:`supported`).
    running_cost : ndarray, shape ``world.shape``
        c ≥ 0 per cell (read on free cells).

    Returns
    -------
    (World, ndarray)
        The coarse world (spacing 2δ, same origin and edge cost) and its running cost.

    Examples
    --------
    >>> import numpy as np
    >>> from hjbplan import World
    >>> ob = np.zeros((6, 6), bool); ob[:, 2] = True; g = np.zeros((6, 6), bool); g[0, 0] = True
    >>> w2, _ = coarsen(World(ob, g), np.zeros((6, 6)))
    >>> w2.shape, bool(w2.goal[0, 0]), int(w2.obstacle.sum())
    ((3, 3), True, 3)
    """
    edge = float(world.edge_cost)
    pad_ob = _pad_even(world.obstacle, True)
    pad_goal = _pad_even(world.goal, False)
    ob = _block_sum(pad_ob) >= 0.5 * 2**world.ndim  # at least half of the block
    goal = _block_sum(pad_goal) > 0
    ob &= ~goal
    pad_cost = _pad_even(world.cost, edge)
    pad_free = ~(pad_ob | pad_goal)
    pad_c = _pad_even(np.where(world.free, running_cost, 0.0), 0.0)
    cost = np.where(goal, _block_mean(pad_cost, pad_goal),
                    np.where(ob, _block_mean(pad_cost, pad_ob), 0.0))
    coarse = World(ob, goal, spacing=2.0 * world.spacing, origin=world.origin, cost=cost,
                   edge_cost=edge)
    return coarse, _block_mean(pad_c, pad_free)


def _reaching(world: World) -> NDArray[np.bool_]:
    """Free cells whose (face-connected) free region has a goal neighbour."""
    lab, n = ndimage.label(world.free)
    if n == 0:
        return np.zeros(world.shape, bool)
    near_goal = ndimage.binary_dilation(world.goal) & world.free
    good = np.zeros(n + 1, bool)
    good[np.unique(lab[near_goal])] = True
    good[0] = False
    return good[lab]


def _upsample(a: NDArray, shape: tuple[int, ...]) -> NDArray:
    for ax in range(a.ndim):
        a = np.repeat(a, 2, axis=ax)
    return a[tuple(slice(0, s) for s in shape)]


def keeps_topology(fine: World, coarse: World) -> bool:
    """No coarse region cut off from the goals where the fine one reaches them, and at most
    ``MAX_LOST`` of the goal-reaching fine cells under coarse obstacles."""
    return _keeps(_reaching(fine), coarse)[0]


def _keeps(rf: NDArray[np.bool_], coarse: World) -> tuple[bool, NDArray[np.bool_] | None]:
    """:func:`keeps_topology` from the fine world's :func:`_reaching` cells ``rf``; also returns
    the coarse world's (the next level's ``rf``: each level's is computed once)."""
    if not rf.any():
        return False, None
    rc = _reaching(coarse)
    cut = _upsample(coarse.free & ~rc, rf.shape) & rf
    if cut.any():
        return False, rc
    lost = _upsample(coarse.obstacle, rf.shape) & rf
    return bool(lost.sum() <= MAX_LOST * rf.sum()), rc


def _up2(a: NDArray, n: int, axis: int) -> NDArray:
    """Linear interpolation of ``a`` along ``axis`` to ``n`` ≤ 2·len nodes, fine node i at coarse
    coordinate (i − ½)/2: weights ¾ and ¼ of the two nearest coarse nodes, the end nodes
    repeated beyond the edges (``ndimage.map_coordinates(order=1, mode="nearest")``)."""
    a = np.moveaxis(a, axis, 0)
    e = np.pad(a, [(1, 1)] + [(0, 0)] * (a.ndim - 1), mode="edge")  # the end nodes repeated
    out = np.empty((2 * a.shape[0],) + a.shape[1:])
    out[0::2] = 0.25 * e[:-2] + 0.75 * a  # with the coarse node below
    out[1::2] = 0.75 * a + 0.25 * e[2:]  # with the coarse node above
    return np.moveaxis(out[:n], 0, axis)


def prolong(coarse: World, field: NDArray[np.float64], fine: World) -> NDArray[np.float64]:
    """Interpolate a coarse field to the fine world's free nodes, shape (number of free cells,).

    Multilinear between coarse node centres (fine node i sits at coarse coordinate (i − ½)/2),
    weighted over the coarse free and goal nodes only; a fine node with no such coarse neighbour
    takes the value of the nearest one. Free nodes are in the order of ``fine.free.ravel()``.
    """
    num = np.where(coarse.obstacle, 0.0, field)
    den = (~coarse.obstacle).astype(float)
    for ax, n in enumerate(fine.shape):  # the multilinear weights are separable
        num, den = _up2(num, n, ax), _up2(den, n, ax)
    num, den = num[fine.free], den[fine.free]
    out = np.empty(num.size)
    ok = den > 1e-12
    out[ok] = num[ok] / den[ok]
    if not ok.all():
        idx = np.nonzero(fine.free)
        _, near = ndimage.distance_transform_edt(coarse.obstacle, return_indices=True)
        cells = tuple(np.minimum(i[~ok] // 2, s - 1) for i, s in zip(idx, coarse.shape, strict=True))
        src = tuple(near[k][cells] for k in range(coarse.ndim))
        out[~ok] = field[src]
    return out


def hierarchy(world: World, running_cost: NDArray[np.float64] | None, sigma: float,
              gamma: float) -> list[tuple[World, NDArray[np.float64], float]]:
    """[(world_ℓ, running cost_ℓ, σ_ℓ)] for ℓ = 1, 2, ... (coarsest last); empty if none.

    ``running_cost``: c per cell, shape ``world.shape`` (read on free cells), or None (zero).
    Worlds that :func:`supported` refuses get none.
    """
    if not supported(world):
        return []
    c = np.zeros(world.shape) if running_cost is None else np.where(world.free, running_cost, 0.0)
    levels = []
    cur = world
    reach = None  # _reaching(cur), carried from the level before
    while int(cur.free.sum()) > COARSEST_CELLS and min(cur.shape) >= 8:
        nxt, c = coarsen(cur, c)
        ok, reach = _keeps(_reaching(cur) if reach is None else reach, nxt)
        if not ok:
            break
        sig = level_sigma(sigma, world.spacing, nxt.spacing)
        if sig == 0.0 and gamma == 1.0:
            break
        levels.append((nxt, c, sig))
        cur = nxt
    return levels


def _to_U(prob, coarse: World, field, deviation_field: bool) -> NDArray[np.float64]:
    """The fine problem's unknown U from a prolonged coarse U (deviation) or J."""
    v = prolong(coarse, field, prob.world)
    if deviation_field:
        # a coarse U: the fine level is a deviation problem too (σ ≥ σ_ℓ and δ < δ_ℓ, or the
        # formulation was forced for every level), or the standard form on the harmonic base
        # Φ̃ ≈ Φ (hjb.HARMONIC_BASE_TOL: U then starts off by Φ − Φ̃, which it solves away)
        return v
    return v - prob.base0  # a coarse J: against the fine Φ (deviation) or the zero base (standard)


def _level_solver(lp, linear_solver):
    """The linear solver of a coarse level: with the default, the multigrid from
    ``COARSE_MULTIGRID_MIN`` free nodes (with numba) instead of sparse LU up to
    ``linalg.DIRECT_LIMIT``: a coarse level solves 4–7 evaluations of one sparsity pattern, which
    the multigrid's kept hierarchy serves with no setup while LU refactors each time."""
    from . import linalg

    if ((linear_solver or "auto") == "auto" and linalg.numba_available()
            and COARSE_MULTIGRID_MIN <= lp.st.m <= linalg.DIRECT_LIMIT):
        return "multigrid"
    return linear_solver


def coarse_start(prob, *, tol: float, linear_solver, levels=None) -> NDArray[np.float64] | None:
    """Solve the hierarchy coarse-to-fine; return the fine start U, or None (no usable level).

    ``levels``: the :func:`hierarchy` of ``prob``'s world, if already built.
    """
    from .hjb import _deep_far_field, _policy_iteration, _prepare, _start

    if levels is None:
        levels = hierarchy(prob.world, prob.running_cost_grid(), prob.sigma, prob.gamma)
    if not levels:
        return None
    formulation = getattr(prob, "formulation", "auto")
    ctol = max(COARSE_TOL, tol)
    prev = None  # (world, field, is_deviation)
    try:
        for world, c, sig in reversed(levels):
            lp = _prepare(world, sig, prob.gamma, COARSE_CONTROL.get(prob.control, prob.control),
                          c, formulation, None)
            ltol, shallow = ctol, False
            if prev is None:
                U, ordered = _start(lp, None, levels=None, tol=ctol, linear_solver=linear_solver)
            else:
                U, ordered = _to_U(lp, *prev), False
                shallow = prob.sigma > 0 and not _deep_far_field(lp, U, tol)
                if shallow:
                    ltol = max(SHALLOW_COARSE_TOL, ctol)
            out = _policy_iteration(lp, U, ordered=ordered, tol=ltol, cap=100,
                                    linear_solver=_level_solver(lp, linear_solver), callback=None,
                                    cold=prev is None, final=False,
                                    linear_cap=SHALLOW_LIN_CAP if shallow else None)
            if not np.all(np.isfinite(out.U)):
                return None
            field = np.zeros(world.shape)
            if lp.deviation:
                field.ravel()[lp.st.free_flat] = out.U
            else:
                field = lp.full(out.U)
            prev = (world, field, lp.deviation)
    except (ValueError, ConvergenceError):  # a coarse level refused (ill-posed, inaccurate Φ)
        return None
    prob.coarse_levels = len(levels)
    return _to_U(prob, *prev)
