"""Incremental planning: keep a solution and re-solve warm after map changes (section IV).

The paper notes that relaxation lets newly detected obstacles and goals enter during the
computation. :class:`IncrementalPlanner` holds a world and its solution; obstacles and goals can
be added or removed (and costs changed), and the next :meth:`~IncrementalPlanner.solve` starts
from the previous value instead of from scratch:

* cells that stay free start from their previous value;
* cells that became free (a removed obstacle or goal) start from the value of the nearest
  previously free cell (their old boundary cost C would be a poor guess);
* the harmonic planner keeps a :class:`~hjbplan.solvers.persistent.HarmonicState` (2-D maps
  without reflecting walls or periodic axes, above the direct solver's size, numba installed):
  every cell an unknown on a fixed red–black layout (obstacle and goal cells are identity rows),
  one multigrid hierarchy built once and updated in place for the edited cells (its Galerkin
  levels on the same aggregates), a local exact solve in a window around the edit, then flexible
  CG on the kept hierarchy from the previous Φ. No stencil, system or hierarchy is built per
  solve. Freeing a cell that was not free when the hierarchy was built, or a warm solve that
  needs more than ``REBUILD_ITERATIONS`` Krylov iterations, rebuilds it. Elsewhere it passes
  the warm field as ``solve_harmonic(initial=...)``;
* the optimal-control planner passes the warm field as ``solve_hjb(initial=...)``; in the
  deviation formulation (σ² ≥ δ) the harmonic potential Φ^δ is re-solved on its own kept
  :class:`~hjbplan.solvers.persistent.HarmonicState` (tolerance 1e-12) and handed to
  ``solve_hjb(harmonic=...)``. Where ``solve_hjb`` would take the standard form on its screened
  harmonic base instead (:func:`~hjbplan.solvers.hjb.takes_harmonic_base`: σ² ≥ 50δ at the
  default tolerance up to σ = 100√δ), the re-solve is a cold solve: it is faster there than
  every warm start measured (round 23).

The result is the same fixed point as a cold solve of the final map, to the solver's tolerance
(the warm start and the kept hierarchy change the iterations, not the equations: the Krylov
iteration stops on the true float64 residual of the current map; ``tests/test_incremental.py``
and ``tests/test_incremental_persistent.py`` check this over update sequences). What it saves:
measured by ``benchmarks/bench_incremental.py`` at 1024² (a 12 × 12 block added), the harmonic
warm re-solve is 6 flexible-CG iterations and no set-up, 0.16–0.26× a cold solve over the
rounds' runs (0.23×, the median of 5 repetitions, in round 14's); at σ = 0.5 the window solve
leaves the global policy iteration nothing to do (~0.1×); at σ = 50 the re-solve is a cold
solve (1×: above; what would change that is in ``docs/incremental.md``), and the deviation
form's warm path, with the kept Φ state's hierarchy as the evaluations' preconditioner
(:meth:`~hjbplan.solvers.persistent.HarmonicState.laplace_preconditioner`), serves σ above the
base's gate.

Updates are validated at once (a cell cannot be goal and obstacle; the world must keep a goal);
an invalid update raises ``ValueError`` and leaves the planner unchanged.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from ..result import Solution
from ..solvers.harmonic import solve_harmonic
from ..solvers.hjb import LAPLACE_SIGMA2, solve_hjb, takes_harmonic_base
from ..solvers.local import crop_solve
from ..solvers.persistent import HarmonicState
from ..world import World

__all__ = ["IncrementalPlanner", "SolveRecord"]

#: A warm solve on a kept hierarchy that needs more Krylov iterations than this (and than the
#: state's first solve) rebuilds the hierarchy for the current free cells before the next solve.
REBUILD_ITERATIONS = 12
#: Cells added on each side of an edit's bounding box for the window solve of the
#: optimal-control planner at σ² < δ (:meth:`IncrementalPlanner._window_solve`).
WINDOW = 32


@dataclass(frozen=True)
class SolveRecord:
    """One solve of an :class:`IncrementalPlanner`: whether it was warm, iterations (Krylov
    iterations for the harmonic planner; policy evaluations for the optimal-control planner, those
    of the window solve around the edit included), seconds."""

    warm: bool
    iterations: int
    seconds: float
    changed_cells: int


def _mask(name: str, world: World, mask: ArrayLike) -> NDArray[np.bool_]:
    m = np.asarray(mask)
    if m.shape != world.shape:
        raise ValueError(f"{name} must be a bool mask of the grid's shape {world.shape}; got {m.shape}")
    if m.dtype != np.bool_:
        if m.dtype.kind not in "biuf" or (m.size and not np.all((m == 0) | (m == 1))):
            raise ValueError(f"{name} must be a boolean mask (True = changed cell)")
        m = m.astype(bool)
    return m


class IncrementalPlanner:
    """A planner that keeps its solution and re-solves warm-started after map updates.

    Parameters
    ----------
    world : World
    planner : {"harmonic", "hjb"}
    sigma, gamma : float
        For ``planner="hjb"`` (required there).
    running_cost : float or array, optional
        c(x) ≥ 0 for the optimal-control planner (see :mod:`hjbplan.problems.costs`).
    **options
        Passed to :func:`~hjbplan.solvers.harmonic.solve_harmonic` or :func:`~hjbplan.solvers.hjb.solve_hjb`
        (``tol``, ``method``, ``control``, ...).

    Examples
    --------
    >>> import numpy as np
    >>> from hjbplan.world import World
    >>> ob = np.zeros((8, 8), bool); go = np.zeros((8, 8), bool); go[7, 7] = True
    >>> p = IncrementalPlanner(World(ob, go), planner="harmonic")
    >>> v0 = p.solution.value
    >>> wall = np.zeros((8, 8), bool); wall[4, 2:6] = True
    >>> float(p.add_obstacle(wall).solution.value[4, 3])   # re-solved warm on access
    1.0
    """

    def __init__(
        self,
        world: World,
        *,
        planner: Literal["harmonic", "hjb"] = "harmonic",
        sigma: float | None = None,
        gamma: float | None = None,
        running_cost: ArrayLike | float | None = None,
        **options: Any,
    ):
        if not isinstance(world, World):
            raise TypeError(f"world must be a hjbplan World; got {type(world).__name__}")
        if planner not in ("harmonic", "hjb"):
            raise ValueError(f"planner must be 'harmonic' or 'hjb'; got {planner!r}")
        if planner == "hjb" and (sigma is None or gamma is None):
            raise ValueError("planner='hjb' needs sigma=... and gamma=...")
        if planner == "harmonic" and (sigma is not None or running_cost is not None):
            raise ValueError("the harmonic planner takes no sigma or running_cost; use planner='hjb'")
        self._world = world
        self.planner = planner
        self.sigma = None if sigma is None else float(sigma)
        self.gamma = None if gamma is None else float(gamma)
        self._running_cost = running_cost
        self.options = dict(options)
        self._solution: Solution | None = None
        self._solved_world: World | None = None
        self._solved_running_cost = running_cost
        self._state: HarmonicState | None = None  # the persistent harmonic solver (Φ or J)
        self._phi_state: HarmonicState | None = None  # Φ of the deviation formulation
        self.history: list[SolveRecord] = []

    # ------------------------------------------------------------------ state
    @property
    def world(self) -> World:
        """The current world (with every update applied)."""
        return self._world

    @property
    def stale(self) -> bool:
        """Whether the world changed since the last solve."""
        return self._solution is None or self._solved_world is not self._world

    @property
    def solution(self) -> Solution:
        """The solution of the current world (solved, warm, on first access after a change)."""
        if self.stale:
            self.solve()
        return self._solution

    @property
    def running_cost(self):
        return self._running_cost

    # ------------------------------------------------------------------ updates
    def _set(self, world: World) -> IncrementalPlanner:
        self._world = world
        return self

    def _cost_with(self, mask, cost, default):
        C = np.array(self._world.cost, dtype=float)
        if cost is None:
            C[mask] = default
        else:
            c = np.asarray(cost, dtype=float)
            if not np.all(np.isfinite(c)):
                raise ValueError("cost must be finite")
            C[mask] = c if c.ndim == 0 else c[mask]
        return C

    def add_obstacle(self, mask: ArrayLike, *, cost: float | ArrayLike | None = None,
                     reflecting: bool = False) -> IncrementalPlanner:
        """Mark cells as obstacles (free or goal cells alike), terminal cost ``cost``
        (default ``world.obstacle_cost``); ``reflecting=True`` makes them Neumann walls."""
        w = self._world
        m = _mask("mask", w, mask)
        C = self._cost_with(m, cost, w.obstacle_cost)
        refl = np.asarray(w.reflecting) & ~m
        if reflecting:
            refl = refl | m
        return self._set(w.replace(obstacle=w.obstacle | m, goal=w.goal & ~m, cost=C, reflecting=refl))

    def remove_obstacle(self, mask: ArrayLike) -> IncrementalPlanner:
        """Make obstacle cells free (cells of ``mask`` that are not obstacles are ignored)."""
        w = self._world
        m = _mask("mask", w, mask) & w.obstacle
        return self._set(w.replace(obstacle=w.obstacle & ~m, cost=np.array(w.cost),
                                   reflecting=np.asarray(w.reflecting) & ~m))

    def add_goal(self, mask: ArrayLike, *, cost: float | ArrayLike | None = None) -> IncrementalPlanner:
        """Mark cells as goals (free or obstacle cells alike), terminal cost ``cost``
        (default ``world.goal_cost``)."""
        w = self._world
        m = _mask("mask", w, mask)
        C = self._cost_with(m, cost, w.goal_cost)
        return self._set(w.replace(obstacle=w.obstacle & ~m, goal=w.goal | m, cost=C,
                                   reflecting=np.asarray(w.reflecting) & ~m))

    def remove_goal(self, mask: ArrayLike) -> IncrementalPlanner:
        """Make goal cells free. Raises if no goal would be left."""
        w = self._world
        m = _mask("mask", w, mask) & w.goal
        return self._set(w.replace(goal=w.goal & ~m, cost=np.array(w.cost)))

    def set_costs(self, cost: ArrayLike) -> IncrementalPlanner:
        """Replace the terminal costs C (array of the grid's shape; read on boundary cells)."""
        return self._set(self._world.replace(cost=np.asarray(cost, dtype=float)))

    def set_running_cost(self, running_cost: ArrayLike | float | None) -> IncrementalPlanner:
        """Replace the running cost c(x) (optimal-control planner only)."""
        if self.planner != "hjb":
            raise ValueError("only the optimal-control planner (planner='hjb') has a running cost")
        self._running_cost = running_cost
        # force a re-solve: same world object would otherwise count as up to date
        self._world = self._world.replace()
        return self

    # ------------------------------------------------------------------ solving
    @staticmethod
    def _warm_field(old: World, value: NDArray[np.float64], new: World) -> NDArray[np.float64] | None:
        """The previous field on the new world: kept on cells free in both, nearest old free
        value on newly freed cells, the new terminal costs on boundary cells."""
        value = np.asarray(value, dtype=float)
        was_free = np.asarray(old.free)
        if not was_free.any():
            return None
        newly = new.free & ~was_free
        init = np.where(was_free, value, 0.0)
        if newly.any():
            _, idx = ndimage.distance_transform_edt(~was_free, return_indices=True)
            nearest = value[tuple(idx)]
            init = np.where(newly, nearest, init)
        return np.where(new.free, init, new.cost)

    @staticmethod
    def _edited(old: World, new: World) -> NDArray[np.bool_]:
        """The cells whose role, terminal cost (on boundary cells) or reflection changed."""
        return ((old.obstacle != new.obstacle) | (old.goal != new.goal)
                | ((old.cost != new.cost) & new.boundary)
                | (np.asarray(old.reflecting) != np.asarray(new.reflecting)))

    def _changed(self, new: World) -> int:
        if self._solved_world is None:
            return int(np.prod(new.shape))
        return int(self._edited(self._solved_world, new).sum())

    def solve(self) -> Solution:
        """Solve the current world, warm-started from the previous solution if there is one."""
        world = self._world
        warm = self._solution is not None
        changed = self._changed(world)
        t0 = time.perf_counter()
        iters = 0
        if self.planner == "harmonic":
            prev = self._solution
            opts = self._persistent_options()
            sol = None
            if opts is not None:
                sol = self._persistent_solve("_state", world, prev, lambda p: p.value, **opts)
            if sol is None:
                init = None if prev is None else self._warm_field(prev.world, prev.value, world)
                sol = solve_harmonic(world, initial=init, **self.options)
            iters = sol.iterations
        else:
            # Deviation formulation (σ² ≥ δ): warm-start Φ^δ too, from the previous Φ = J − U
            phi = init = None
            prev = self._solution
            o = self.options
            cold = takes_harmonic_base(world, self.sigma, tol=o.get("tol", 1e-10),
                                       formulation=o.get("formulation", "auto"),
                                       iteration=o.get("iteration", "policy"),
                                       linear_solver=o.get("linear_solver", "auto"))
            if cold:
                # a cold solve on the screened harmonic base (hjb.base_shift): every warm start
                # measured was slower. The benchmark's 1024² map, σ = 50, γ = 0.95, a 12 × 12
                # block added: the deviation form on the kept Φ state 1.00–1.33 s and the base
                # path from the previous J 1.07–1.17 s (4 evaluations each: the old J's residual
                # at the block, 4.1e2, costs one), the cold solve 0.91–0.99 s (3)
                prev = None
            if prev is not None:
                init = self._warm_field(prev.world, prev.value, world)
                if init is not None and self.sigma**2 < world.spacing:
                    init, iters = self._window_solve(prev.world, world, init)
                if prev.deviation is not None:
                    phi = self._persistent_solve("_phi_state", world, prev,
                                                 lambda p: p.value - p.deviation, tol=1e-12,
                                                 throw=False)
                    if phi is None:
                        phi_init = self._warm_field(prev.world, prev.value - prev.deviation, world)
                        phi = solve_harmonic(world, initial=phi_init, tol=1e-12, throw=False)
            # Φ from the kept state: its hierarchy also preconditions the evaluations (σ² ≥ 50δ)
            kept = self._phi_state if (phi is not None and self._phi_state is not None
                                       and self._phi_state.world is world) else None
            opts = dict(self.options)
            if self.sigma**2 >= LAPLACE_SIGMA2 * world.spacing and not cold:
                # the deviation form, whose Φ the next re-solve warm-starts on its kept state
                # (where auto would take the harmonic base, the re-solve is cold: above)
                if opts.get("formulation", "auto") == "auto":
                    opts["formulation"] = "deviation"
            sol = solve_hjb(world, sigma=self.sigma, gamma=self.gamma,
                            running_cost=self._running_cost, initial=init, harmonic=phi,
                            _laplace=None if kept is None else kept.laplace_preconditioner(),
                            **opts)
            iters += sol.iterations
            if sol.deviation is not None and self._phi_state is None:
                # keep Φ's solver state from now on (built once, here, not in the next re-solve)
                st = HarmonicState.build(world) if HarmonicState.applies(world) else None
                if st is not None:
                    st.set_field(sol.value - sol.deviation)
                self._phi_state = st
        self._solution = sol
        self._solved_world = world
        self._solved_running_cost = self._running_cost
        self.history.append(SolveRecord(warm, iters, time.perf_counter() - t0, changed))
        return sol

    def _edit_box(self, old: World, new: World) -> tuple[slice, ...] | None:
        """Slices of the bounding box of the cells whose role, terminal cost or reflection
        changed between ``old`` and ``new``; None when none did or the edit is not local (edge,
        spacing or running cost changed)."""
        if (old.shape != new.shape or old.edge_cost != new.edge_cost
                or old.edge_reflecting != new.edge_reflecting or old.spacing != new.spacing
                or self._running_cost is not self._solved_running_cost):
            return None
        diff = self._edited(old, new)
        if not diff.any():
            return None
        box = []
        for ax in range(new.ndim):
            hit = np.flatnonzero(diff.any(axis=tuple(a for a in range(new.ndim) if a != ax)))
            box.append(slice(int(hit[0]), int(hit[-1]) + 1))
        return tuple(box)

    def _window_solve(self, old: World, new: World,
                      init: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
        """The warm field with the Bellman equation solved exactly in a window around the edit,
        and the policy evaluations that took (0 when skipped).

        The window is the edited cells' bounding box widened by ``WINDOW`` cells; its free cells
        are solved by :func:`hjbplan.solvers.local.crop_solve` (the cropped world whose one-cell
        ring outside the window holds the warm field as Dirichlet data: a chain that leaves the
        window pays what the warm field says there). Where σ² < δ the value change of a local
        edit stays within a few tens of cells (γ = 0.95, 1024² benchmark map: the global policy
        iteration then needs 0 evaluations instead of 4), so the global solve that follows only
        checks the Bellman residual. Only a start: the global solve decides convergence, on the
        whole map. Skipped (the warm field returned unchanged) for non-local edits, periodic
        axes, windows over a quarter of the map, or when the cropped problem cannot be posed or
        solved.
        """
        if any(new.periodic):
            return init, 0
        box = self._edit_box(old, new)
        if box is None:
            return init, 0
        win = tuple(slice(max(b.start - WINDOW - 1, 0), min(b.stop + WINDOW + 1, n))
                    for b, n in zip(box, new.shape, strict=True))
        cells = int(np.prod([w.stop - w.start for w in win]))
        if cells * 4 > int(np.prod(new.shape)):
            return init, 0
        opts = {k: v for k, v in self.options.items() if k not in ("callback", "throw", "tol")}
        got = crop_solve(new, init, win, sigma=self.sigma, gamma=self.gamma,
                         running_cost=self._running_cost,
                         tol=0.1 * self.options.get("tol", 1e-10), **opts)
        return (init, 0) if got is None else got

    def _persistent_options(self) -> dict | None:
        """The options of the persistent harmonic path, or None when ``self.options`` asks for
        something it does not do (relaxation, another linear solver): then solve cold."""
        o = self.options
        if set(o) - {"tol", "max_iter", "throw", "callback", "linear_solver", "iteration"}:
            return None
        if o.get("iteration", "linear") != "linear" or o.get("linear_solver", "auto") not in (
                "auto", "multigrid"):
            return None
        return {k: o[k] for k in ("tol", "max_iter", "throw", "callback") if k in o}

    def _persistent_solve(self, attr: str, world: World, prev: Solution | None, field,
                          **opts) -> Solution | None:
        """Solve the harmonic system of ``world`` on the kept :class:`HarmonicState` in
        ``self.<attr>`` (built, or rebuilt for the current free cells, when it does not cover
        ``world`` or its last solve needed more iterations than its first); None where the
        persistent path does not apply. ``field(prev)``: the previous harmonic field, the warm
        start of a new state."""
        st: HarmonicState | None = getattr(self, attr, None)
        if st is None or st.rebuild or not st.covers(world):
            st = HarmonicState.build(world) if HarmonicState.applies(world) else None
            setattr(self, attr, st)
            if st is None:
                return None
            if prev is not None:
                init = self._warm_field(prev.world, field(prev), world)
                if init is not None:
                    st.set_field(init)
        try:
            sol = st.solution(world, **opts)
        except Exception:
            setattr(self, attr, None)  # its field is not a solution: start the next one afresh
            raise
        if st.first_iterations == 0:
            st.first_iterations = max(sol.iterations, 1)
        elif sol.iterations > max(st.first_iterations, REBUILD_ITERATIONS):
            st.rebuild = True  # the kept aggregates fit the map badly now: rebuild next time
        return sol

    def cold_solve(self) -> Solution:
        """Solve the current world from scratch (no warm start); the planner's state is unchanged."""
        world = self._world
        if self.planner == "harmonic":
            return solve_harmonic(world, **self.options)
        return solve_hjb(world, sigma=self.sigma, gamma=self.gamma,
                         running_cost=self._running_cost, **self.options)
