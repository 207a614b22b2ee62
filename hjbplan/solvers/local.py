"""Local window solves: the Bellman equation solved exactly in boxes of the grid, with the
current values outside each box held as Dirichlet data.

A box's free cells are solved by :func:`~hjbplan.solvers.hjb.solve_hjb` on the cropped world
whose one-cell ring outside the box holds the current field: the free ring cells become goals
with terminal cost = the current value (a chain that leaves the box pays what the field says
there). The result is only ever a start: the caller's global iteration decides convergence on
the whole map, so a window solve changes the iterations, never the fixed point.

Two users:

* **Policy iteration** (:func:`front_correction`, called by ``hjb._policy_iteration``). Where an
  evaluation cut the Bellman residual less than 1/``SLOW``-fold and the nodes whose residual
  exceeds ``HOT`` × its maximum lie in a few small boxes, policy iteration is moving one switching
  front (a basin boundary, the point where two routes around an obstacle tie) a few cells per
  global evaluation: 1020² maze, σ = 2, the residual 1.3e-3, 5.5e-4, 1.2e-4 with its maximum at
  columns 363, 370, 374, 375 of row 917 and every node above 10 % of it inside one 40 × 110
  box. Solving those boxes (dilated by ``MARGIN`` cells) exactly moves the front to where the
  surrounding values put it, in one step (there 1.2e-3 → 3.5e-6). The corrected iterate is kept
  only where its residual is lower.
* The incremental planner's window around an edit
  (:meth:`hjbplan.problems.incremental.IncrementalPlanner._window_solve`).

Worlds with periodic axes are not cropped (a box would cut the wrap-around); reflecting walls are
cropped with the box.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from ..result import ConvergenceError
from ..world import World

#: Front correction only on grids of at least this many free nodes (below it an evaluation is
#: cheap and a stall costs little).
MIN_NODES = 40_000
#: ... after an evaluation that cut the residual less than 1/SLOW-fold (20: the exact rule's tail
#: on the 1024² room at σ = 1 falls 14×, 27×, 12×, 9× per evaluation with its residual in two
#: boxes at the map's edge; at 10 no correction fired there, 6 fine evaluations; at 20 two
#: corrections, 4 evaluations, 7.3 → 5.6 s; the paper rule 5 → 4; no other case of a 1024²
#: scan of four families and σ ∈ {0.5, 1, 2, 3, 5} changed: benchmarks/analysis.md "Round 17"),
SLOW = 0.05
#: ... on the nodes whose scaled residual exceeds HOT × the maximum,
HOT = 0.01
#: ... each connected group of them boxed on a grid of BLOCK-cell blocks, dilated by MARGIN cells,
BLOCK = 16
MARGIN = 32
#: ... when the boxes cover at most MAX_SHARE of the grid's cells and are at most MAX_WINDOWS.
MAX_SHARE = 1.0 / 8.0
MAX_WINDOWS = 4
#: A box is solved to max(0.1·tol, SUB_TOL × the residual that called for it): the global
#: iteration after it needs a start, not the box's exact fixed point.
SUB_TOL = 1e-3


def crop_solve(world: World, value: NDArray[np.float64], win: tuple[slice, ...], *, sigma: float,
               gamma: float, running_cost: NDArray[np.float64] | None, tol: float,
               **options) -> tuple[NDArray[np.float64], int] | None:
    """``value`` (J on ``world.shape``) with the Bellman equation solved exactly on the free
    cells of the box ``win`` (its ring held at ``value``), and the sub-solve's iterations; None
    when the cropped problem cannot be posed or solved (no goal and no ring, ill-posed, not
    finite). ``running_cost``: a number, per cell on ``world.shape``, or None. ``options`` go to
    :func:`~hjbplan.solvers.hjb.solve_hjb` (control, linear solver, ...)."""
    from .hjb import solve_hjb

    if any(world.periodic):
        return None
    ring = np.zeros(tuple(w.stop - w.start for w in win), bool)
    for ax, (w, n) in enumerate(zip(win, world.shape, strict=True)):
        idx: list = [slice(None)] * world.ndim
        if w.start > 0:
            idx[ax] = 0
            ring[tuple(idx)] = True
        if w.stop < n:
            idx[ax] = -1
            ring[tuple(idx)] = True
    ob, go = world.obstacle[win], np.array(world.goal[win])
    cost = np.array(world.cost[win], dtype=float)
    edge = ring & ~ob & ~go
    go |= edge
    cost[edge] = value[win][edge]
    rc = running_cost
    if rc is not None and np.ndim(rc) > 0:
        rc = np.asarray(rc, dtype=float)[win]
    try:
        sub_world = World(ob, go, spacing=world.spacing, cost=cost, edge_cost=world.edge_cost,
                          reflecting=np.asarray(world.reflecting)[win],
                          edge_reflecting=world.edge_reflecting)
        sub = solve_hjb(sub_world, sigma=sigma, gamma=gamma, running_cost=rc,
                        initial=value[win], throw=False, tol=tol, **options)
    except (ValueError, ConvergenceError, MemoryError):
        return None
    if not np.all(np.isfinite(sub.value)):
        return None
    out = np.array(value, dtype=float)
    inner = ~ring & sub_world.free
    out[win][inner] = sub.value[inner]
    return out, int(sub.iterations)


def hot_windows(world: World, free_flat: NDArray[np.int64], scaled: NDArray[np.float64],
                res: float) -> list[tuple[slice, ...]] | None:
    """The boxes around the groups of free nodes whose scaled residual ``scaled`` (per free node,
    in ``free_flat`` order) exceeds ``HOT``·``res``: the nodes marked on a grid of ``BLOCK``-cell
    blocks, dilated by ``MARGIN`` cells, one box per connected group. None when they cover more
    than ``MAX_SHARE`` of the grid or are more than ``MAX_WINDOWS``."""
    hot = np.unravel_index(free_flat[scaled > HOT * res], world.shape)
    if hot[0].size == 0:
        return None
    blocks = np.zeros(tuple(-(-n // BLOCK) for n in world.shape), bool)
    blocks[tuple(h // BLOCK for h in hot)] = True
    blocks = ndimage.binary_dilation(blocks, iterations=-(-MARGIN // BLOCK),
                                     structure=np.ones((3,) * world.ndim, bool))
    lab, count = ndimage.label(blocks)
    if count > MAX_WINDOWS:
        return None
    wins = [tuple(slice(s.start * BLOCK, min(s.stop * BLOCK, n))
                  for s, n in zip(sl, world.shape, strict=True))
            for sl in ndimage.find_objects(lab)]
    cells = sum(int(np.prod([w.stop - w.start for w in win])) for win in wins)
    return wins if cells <= MAX_SHARE * world.free.size else None


def front_correction(prob, U: NDArray[np.float64], N: NDArray[np.float64],
                     inc: NDArray[np.float64], res: float,
                     tol: float) -> NDArray[np.float64] | None:
    """Policy iteration's U with the boxes of :func:`hot_windows` solved exactly (see the module
    docstring), or None when none applies. ``N``, ``inc``: the last step's normaliser and BJ − J
    per free node; ``res`` its scaled residual; ``tol`` the iteration's tolerance."""
    world, st = prob.world, prob.st
    if st.m < MIN_NODES or any(world.periodic):
        return None
    wins = hot_windows(world, st.free_flat, np.abs(inc) * N / prob.delta, res)
    if wins is None:
        return None
    rc = prob.running_cost_grid()
    J = prob.full(U)
    done = False
    for win in wins:
        got = crop_solve(world, J, win, sigma=prob.sigma, gamma=prob.gamma, running_cost=rc,
                         tol=max(0.1 * tol, SUB_TOL * res), control=prob.control,
                         formulation="standard")  # σ² ≤ 25δ: J itself, no Φ of the box to solve
        if got is not None:
            J, done = got[0], True
    if not done:
        return None
    return J.ravel()[st.free_flat] - prob.base0
