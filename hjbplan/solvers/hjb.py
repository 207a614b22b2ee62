"""The optimal-control planner: J_σ^δ of the Kushner–Dupuis chain, eq. (7)–(8), any σ ≥ 0.

The equation on every free node x (n-D form, λ = −ln γ, running cost c ≥ 0):

    J(x) = min-or-rule_u  c(x)·τ(u) + γ^τ(u) Σ_j p_j(u) J(nb_j),   J = C on obstacle and goal nodes,

solved either by **policy iteration** (Howard: evaluate the policy by one sparse linear solve, then
apply the control rule; on large maps started from the solution of coarsened worlds, see
:mod:`hjbplan.solvers.multilevel`) or by **value iteration** — the paper's relaxation — in Jacobi or
red–black Gauss–Seidel form. The solve reads validate → prepare (:class:`_Problem`) → start →
:func:`_policy_iteration` or :func:`_value_iteration` → assemble. Each policy-evaluation system is
assembled in generator form,

    N γ^(−τ) J(x) − Σ_j w_j J(nb_j) = c δ² γ^(−τ),     γ^(−τ) = 1 + expm1(λ δ²/N),

an M-matrix (never ``1 − γ^τ`` by subtraction). For σ² ≥ δ (``formulation="auto"``; with a
multilevel start only for σ² > 50δ, see ``DEVIATION_SIGMA2``) the unknown is the deviation
``U = J − Φ`` from the harmonic potential Φ^δ: since Φ^δ satisfies the σ²/2-weighted Laplacian
part exactly, the right-hand side for U has no σ² term,

    N γ^(−τ) U(x) − Σ_j w_j U(nb_j) = c δ² γ^(−τ) − N expm1(λτ) Φ(x) + δ Σ_j u_j^± (Φ(nb_j) − Φ(x)),

so ``max|J_σ − Φ|`` ~ σ⁻² is resolved with relative precision up to σ = 10¹⁰ and beyond.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import csgraph, csr_matrix

from .._deprecate import renamed_keywords
from .._validate import check_count, check_positive, check_world
from ..chain.control import ControlRule, evaluation_system, improve
from ..chain.params import ChainParams
from ..memory import check_memory
from ..result import ConvergenceError, IterationInfo, Progress, Solution, Status
from ..stencil import Stencil, build_stencil, check_well_posed
from ..world import World
from .harmonic import check_potential, linear_potential, red_black
from .linalg import LinearMethod, solve_stencil_system

try:  # numba (the 'fast' extra): the evaluation system in one pass; system_numpy is its twin
    from . import _hjb_kernels as _SK
except ImportError:  # pragma: no cover - the plain install
    _SK = None

__all__ = ["solve_hjb", "bellman_residual", "HJBIteration"]

HJBIteration = Literal["policy", "jacobi", "gauss-seidel"]

#: Upwind sweeps run between policy evaluations while σ² <= SWEEP_SIGMA2·δ (transport-dominated;
#: above it diffusion couples everything and the linear solve does the work).
SWEEP_SIGMA2 = 25.0
#: Upwind sweeps per call, before the first evaluation and after each (1 doubles the evaluations
#: of 2040² σ = 0.5 from a coarse start, docs/multilevel.md).
NSWEEPS = 2
#: An evaluation of the final level (not a coarse level: its sweeps improve the next level's
#: start) that starts from a scaled Bellman residual within SWEEP_CHECK × tol is likely the
#: last one (policy iteration cuts ~100× a step in its tail): its result is checked before the
#: sweeps, which are skipped where it has met the tolerance (the check is the next step, made
#: once either way). Elsewhere the course is the same, the sweeps applied as before; the saving
#: is one sweep call of the finest level (1024²: ~90 ms of 2.4–8 s at σ ≤ 1), the cost where the
#: check fails one step (~40 ms). The four benchmark families at 1024², σ = 0.5 and 1: taken in
#: 4 of the 8 solves (their last sweeps had cut the residual 1.2–5×), no count changed; 4096²
#: maze σ = 0.5: it failed twice (the evaluations alone stalled at 1.9e-10 there).
SWEEP_CHECK = 100.0
#: Policy evaluations at σ² >= LAPLACE_SIGMA2·δ are preconditioned by the multigrid of the
#: Laplace system (Φ's, kept from its solve) instead of a hierarchy built per evaluation: the
#: system is σ²/2 times the Laplacian up to a relative ~2δ/σ². On the 1020² maze it wins from
#: σ = 10 (σ² = 100δ: 5–11 BiCGStab iterations, 0.21–0.44 s per evaluation against 0.36–0.73 s)
#: and loses at σ = 5 (18–38 iterations); a solve it does not finish in LAPLACE_MAX_ITER
#: iterations goes on with the evaluation system's own hierarchy.
LAPLACE_SIGMA2 = 50.0
#: ``formulation="auto"`` takes the deviation U = J − Φ for σ² ≥ δ, except where the multilevel
#: start runs and σ² <= DEVIATION_SIGMA2·δ: there J − Φ is not small against J (the deviation buys
#: no precision), the coarse solution replaces Φ as the start, and Φ would cost a Laplace solve to
#: 1e-12 (at 1020², σ = 1 a quarter of the whole solve; at σ = 6, 1020² maze, the standard form
#: from the coarse start takes 7 evaluations against the deviation's 4, yet 3.4 against 4.2 s).
#: Single-level, Φ stays: it is the better start (512² random_map σ = 1: 6 evaluations from Φ, 28
#: from the shortest-path guess).
DEVIATION_SIGMA2 = 50.0
#: ``formulation="auto"`` at σ² >= LAPLACE_SIGMA2·δ on the Laplace-preconditioned path, when the
#: round-off of the standard form lies far below ``tol`` (HARMONIC_BASE_ROUNDOFF·σ²/δ <= tol):
#: the standard form on the base Φ̃ = Φ solved only to relative residual HARMONIC_BASE_TOL,
#: instead of the deviation from Φ solved to 1e-12. Its equation keeps Φ̃'s own Laplacian, so
#: Φ̃ is a start, not a definition, and need not be exact; the deviation form drops that
#: Laplacian and needs Φ to round-off, which costs as much as the harmonic planner's own solve
#: (1024² maze, σ = 50: 18 FCG iterations against 9 at 1e-6, 0.54 s of a 1.8 s solve). There
#: the base saves ~0.25 s with the same 4 evaluations and the same fixed point (|ΔJ| 2e-12).
#: Its floor: the scaled Bellman residual of J ~ 1 stalls at ~3e-17·σ²/δ (512² maze: 2.8e-10
#: at σ = 3000, 2.6e-9 at σ = 10⁴), so the gate keeps a factor ~300 (σ = 50: tol >= 2.5e-11;
#: σ = 100: tol >= 1e-10).
HARMONIC_BASE_TOL = 1e-6
HARMONIC_BASE_ROUNDOFF = 1e-14


def base_shift(sigma: float, lam: float, spacing: float, ndim: int) -> float:
    """The diagonal shift that makes the harmonic base's system the chain's without advection.

    A node's evaluation row without the advective weights is e^(λτ)·J = the mean of its 2n
    neighbours, τ = δ²/(nσ²): on the unit Laplacian (diag 2n) that is the diagonal shifted by
    ``2n·expm1(λδ²/(nσ²))``. The base then carries the discount, which over the screening length
    √(σ²/2λ) (1024² maps, γ = 0.99, σ = 50: ~350 cells) moves J far from Φ, and the first
    evaluation starts from a right-hand side that is mostly the advective part. Its hierarchy
    (the shift in every Galerkin level) preconditions the evaluations
    (``laplace_preconditioner``), the discount included. 1024², γ = 0.99, σ = 10 / 20 / 50 /
    100, the unscreened base Φ̃ → this one, evaluations (BiCGStab iterations): maze 6 / 5 / 4 / 3
    → 4 / 4 / 3 / 3 (32 / 18 / 14 / 13 → 24 / 13 / 11 / 10), room 6 / 5 / 4 / 4 → 5 / 4 / 3 / 3
    (32 / 19 / 15 / 15 → 25 / 14 / 12 / 11), random 4 / 4 / 3 / 4 → 3 / 4 / 3 / 4 (9 / 9 / 9 / 9
    → 7 / 8 / 8 / 8), longmaze 4 / 4 / 3 / 3 → 3 / 3 / 3 / 3 (9 / 9 / 8 / 8 → 7 / 7 / 6 / 7).
    """
    return 2.0 * ndim * math.expm1(lam * spacing**2 / (ndim * sigma**2))


#: Largest σ (and δ) accepted: σ² must stay far from float64 overflow (σ ≈ 1.3e154).
MAX_SIGMA = 1e150
#: A policy evaluation whose linear solve misses its tolerance is redone by sparse LU when the
#: grid has at most this many free nodes (a 2-D LU of 4·10⁵ unknowns takes seconds).
DIRECT_FALLBACK_LIMIT = 400_000
#: Inexact policy evaluation: each linear solve to relative residual min(LIN_TOL_CAP,
#: LIN_TOL_FACTOR × the current scaled Bellman residual), never below the floor
#: min(LIN_TOL_FLOOR, LIN_TOL_BELOW·tol):
#: an evaluation is solved one digit past the outer tolerance and no further. Without the tol
#: term a fixed 1e-13 floor ran BiCGStab to its 100-iteration cap at the default tol = 1e-10
#: (540² maze, σ = 50: 1.9 s for one evaluation against 0.1 s), while a fixed 1e-11 floor leaves
#: the pyamg path (no numba) just above a requested tol = 1e-11.
LIN_TOL_CAP = 1e-6
LIN_TOL_FACTOR = 1e-3
#: ... where σ² >= LAPLACE_SIGMA2·δ the cap is max(LIN_TOL_CAP, min(LIN_TOL_CAP_LOOSE, δ/σ²)):
#: there the policy's effect on the system is the advective part, a relative ~2δ/σ², and the
#: residual after an evaluation from a far start is policy-limited at about that fraction of the
#: residual before it (1020² maze, σ = 50: 0.26 → 1.1e-3 whether the first evaluation is solved
#: to 1e-6 in 6 BiCGStab iterations or to 2.6e-4 in 4). Whole solve, 1024² maze, γ = 0.99,
#: best of 3: σ = 10 / 20 / 50 / 100 / 300 2.61 → 2.39, 1.83 → 1.69, 1.54 → 1.43, 1.52 → 1.45,
#: 1.35 → 1.23 s; σ = 10⁶ keeps the cap 1e-6 (its first evaluation solved to 1e-6 is nearly
#: exact: 2 evaluations, 3 with a looser one).
LIN_TOL_CAP_LOOSE = 1e-3
#: ... and where σ² < LAPLACE_SIGMA2·δ the cap is LIN_TOL_CAP_SLOW while policy iteration is
#: slow: for the first evaluation from a cold start (no multilevel start, no ``initial``) and for
#: one after a step that cut the Bellman residual less than 1/LIN_TOL_SLOW-fold. There the policy,
#: not the evaluation, limits the next residual (cluttered maps at small σ spend 5–10 such steps
#: at 1e-1..1e-3). 512² maps, γ = 0.99, σ = 0.25 / 0.5: BiCGStab iterations random 197 → 102,
#: 76 → 41; longmaze 351 → 182, 89 → 55; the same policy iterations (±1); maze and room (multilevel
#: starts, whose fine residuals fall 100× per step) unchanged. A cap of 1e-4 on every evaluation
#: cost policy iterations there (room σ = 2: 4 → 8). σ = 0 keeps LIN_TOL_CAP: its evaluations are
#: upwind passes that cost the same either way, and PI there ends on the ordered pass to round-off.
LIN_TOL_CAP_SLOW = 1e-4
LIN_TOL_SLOW = 0.1
LIN_TOL_FLOOR = 1e-11
LIN_TOL_BELOW = 0.1
#: ... and where σ² >= LAPLACE_SIGMA2·δ an evaluation whose tolerance falls below
#: LIN_TOL_FINISH·tol is solved to LIN_TOL_LAST·tol (not below the floor): there the policy is
#: nearly final after the first evaluations, and an evaluation solved to 1e-3 of the residual
#: can stop just above the outer tolerance and cost one more (room 1024², σ = 10⁶: 1.8e-10 after
#: the second). Benchmark maps, γ = 0.99, evaluations (BiCGStab iterations) before → after:
#: 1024² room σ = 10⁶ 3 (8 2 2) → 2 (8 3), longmaze σ = 10⁶ 3 (4 2 1) → 2 (4 2), random σ = 50
#: 4 (3 3 2 1) → 3 (3 3 3); 512² room σ = 10⁶ 3 → 2; every other case of the four families at
#: 512², 1024² (and the maze at 2048²) at σ = 50 and 10⁶ unchanged, none worse. LIN_TOL_LAST =
#: 0.5 cost the maze at σ = 10⁶ one iteration (6 3 → 6 4) and saved nothing more there. Below
#: that σ policy iteration cuts the residual only ~100× per step: a tighter evaluation is wasted.
LIN_TOL_FINISH = 10.0
LIN_TOL_LAST = 1.0
#: ... but an evaluation whose warm start already met its tolerance (zero Krylov iterations)
#: changes nothing, so it is continued to LIN_TOL_REDO × its starting residual (not below
#: LIN_TOL_MIN, and only from ≥ 10·LIN_TOL_MIN: from 6e-13, 1e-14 is 60× and within reach, and
#: the 180² maze at σ = 3, tol = 1e-11 on the pyamg path without sweeps stalled at 2e-11 without
#: it; for at most LIN_TOL_REDO_ITERS iterations: near the attainable accuracy
#: BiCGStab stalls — a continuation after one iteration ran 100 iterations at 3e-12 on the
#: incremental benchmark's σ = 50 map, 7 s): the relative 2-norm floor does not bound the
#: max-norm Bellman residual, and without this random_map(512, 0.3) at σ = 0.5 spent 12 of its
#: 20 evaluations at zero iterations, the residual creeping from 1.4e-10 to 9.7e-11 by the
#: sweeps alone. Above the floor as well: in the standard formulation at σ² ≥ LAPLACE_SIGMA2·δ the
#: right-hand side carries the boundary costs, so an evaluation at the cap leaves a scaled Bellman
#: residual of 1e-3 to 1 and the next warm start meets its tolerance (1020² maze, σ = 50: PI
#: stalled at 4.0e-3 with the cap 1e-6, at 1.2 with δ/σ²; continued, it converges).
#: ... and on the fine level of a multilevel start whose far field is deep (at least DEEP_SHARE of
#: the start's free nodes with DEEP_LOW·tol < |J| < DEEP_J·max|J|: small enough for the relative
#: criterion's error to swamp them, not so small that the tolerance ignores them — a loose tol
#: closes the gate), the evaluations' tolerance is absolute in the 2-norm:
#: ‖r‖₂ ≤ min(cap, LIN_TOL_FACTOR·residual), i.e. the relative tolerance divided by ‖rhs‖₂ (the
#: floor kept). The relative criterion is dominated by the near field (every node
#: next to a wall or goal is in ‖rhs‖₂), and where J is tiny the error it allows swamps J: the
#: basin boundaries there come out wrong and policy iteration crawls, the far field moving a
#: little per step. Maze, γ = 0.99, fine evaluations (time, one process), relative → absolute:
#: 4096², σ = 0.5, 27 (469 s) → 5 (120 s); 2048² σ = 1 7 (23.0 s) → 3 (18.1 s), σ = 0.5 4 (15.5 s)
#: → 4 (18.2 s: 1–2 more BiCGStab iterations per evaluation); room 1024² σ = 1 7 → 5 (5.9 → 5.5 s).
#: Hence the gate: where the far field is shallow (the 1024² maze has no free node below 1e-5) the
#: absolute rule changed no count and only cost (maze 1024² σ = 1: 4 → 4 evaluations, 3.6 → 4.0 s).
#: Every level absolute (coarse levels too) gave 4096² σ = 0.5 9 evaluations (253 s), and
#: single-level cold starts absolute (random, longmaze 1024²) were 15–45 % slower. (A first gate,
#: |J| < 1e5·tol alone, opened the wider the looser the tol, where no tail comes before the stop.)
DEEP_J = 1e-5
DEEP_LOW = 10.0
DEEP_SHARE = 0.05
LIN_TOL_REDO = 1e-2
#: ... or only to max(LIN_TOL_REDO, LIN_TOL_REDO_AIM·tol/residual) × its start where the scaled
#: Bellman residual is already within tol/LIN_TOL_REDO·LIN_TOL_REDO_AIM of the tolerance: there
#: the outer residual falls in proportion to the linear one (the paper rule on the 1024²
#: longmaze at σ = 0.5: 3.4× on the linear, 5× on the outer), and a cut to ~0.3·tol is all the
#: last evaluation needs. Five of 26 solves of the families at 1024² (σ = 0.5 to 3, both rules)
#: ended on such a continuation from 1.1e-10 to 3.4e-10, each 3–8 BiCGStab iterations to 1e-2 of
#: its start (0.28–0.81 s).
LIN_TOL_REDO_AIM = 0.3
LIN_TOL_MIN = 1e-14
LIN_TOL_REDO_ITERS = 30
Formulation = Literal["auto", "standard", "deviation"]


def _validate(world, sigma, gamma, control, iteration, tol, formulation):
    check_world("solve_hjb", world)
    try:
        sigma = float(sigma)
        gamma = float(gamma)
    except (TypeError, ValueError):
        raise ValueError(f"sigma and gamma must be numbers; got {sigma!r:.80}, {gamma!r:.80}") from None
    if np.isnan(sigma) or sigma < 0:
        raise ValueError(f"sigma must be >= 0 (the noise level); got {sigma!r}")
    if not np.isfinite(sigma):
        raise ValueError("sigma = inf is the harmonic planner: call hjbplan.solve_harmonic(world)")
    if sigma > MAX_SIGMA or world.spacing > MAX_SIGMA:
        raise ValueError(
            f"sigma = {sigma!r} (spacing {world.spacing!r}) is too large: sigma**2 overflows "
            f"float64 above ~1e154 (limit {MAX_SIGMA:g}); for sigma this large the planner is the "
            "harmonic one: call hjbplan.solve_harmonic(world)")
    if not (0.0 < gamma <= 1.0):
        raise ValueError(f"gamma must lie in (0, 1] (the discount factor); got {gamma!r}")
    if gamma == 1.0 and sigma == 0.0:
        raise ValueError(
            "gamma = 1 with sigma = 0 leaves the problem without a unique solution (every path that "
            "reaches a goal costs the same and a vehicle may circle forever); use gamma < 1"
        )
    if control not in ("paper", "exact"):
        raise ValueError(f"control must be 'paper' or 'exact'; got {control!r:.80}")
    if iteration not in ("policy", "jacobi", "gauss-seidel"):
        raise ValueError(f"iteration must be 'policy', 'jacobi' or 'gauss-seidel'; got {iteration!r:.80}")
    check_positive("tol", tol)
    if formulation not in ("auto", "standard", "deviation"):
        raise ValueError(f"formulation must be 'auto', 'standard' or 'deviation'; got {formulation!r:.80}")
    return sigma, gamma


def _running_cost(world: World, st: Stencil, running_cost) -> NDArray[np.float64] | float:
    if running_cost is None:
        return 0.0
    return world.check_running_cost(running_cost).ravel()[st.free_flat]


def _initial_guess(world: World, st: Stencil, gamma: float) -> NDArray[np.float64]:
    """A warm start for the standard formulation: J ≈ −max_g |C_g| γ^(path length to g).

    A shortest-path search over the free nodes from every goal (with the goal's cost folded into
    the source distance), so that the first greedy policy already leads to a goal. Positive goal
    costs and nodes that reach no goal start at 0.
    """
    ext_goal = np.append(world.goal.ravel(), False)
    ext_cost = st.extend(world.cost, world.edge_cost)
    to_goal = ext_goal[st.nbr] & (st.col < 0) & ~st.is_self
    gcost = np.where(to_goal, ext_cost[st.nbr], np.inf).min(axis=1)
    src = np.flatnonzero(np.isfinite(gcost) & (gcost < 0))
    if src.size == 0:
        return np.zeros(st.m)
    delta = world.spacing
    lam = -np.log(gamma)
    logc = np.log(-gcost[src])
    K = float(logc.max())
    extra = (K - logc) / lam if lam > 0 else np.zeros(src.size)
    m = st.m
    mask = st.col >= 0
    rows = np.broadcast_to(np.arange(m)[:, None], st.col.shape)[mask]
    r = np.concatenate([rows, np.full(src.size, m)])
    c = np.concatenate([st.col[mask], src])
    wts = np.concatenate([np.full(rows.size, delta), delta + extra])
    G = csr_matrix((wts, (r, c)), shape=(m + 1, m + 1))
    dist = csgraph.dijkstra(G, directed=True, indices=m)[:m]
    ok = np.isfinite(dist)
    return np.where(ok, -np.exp(K) * gamma ** np.where(ok, dist, 0.0), 0.0)


def _stagnated(hist: list[float], window: int = 12) -> bool:
    """No 10 % progress of the last ``window`` iterations over the ``window`` before them.

    A round-off floor (the residual flat) or policy cycling (the same values coming back) is
    stagnation; a residual falling slowly but steadily is not: on large maps without the upwind
    sweeps, policy iteration moves the boundaries between basins a few cells per iteration, and
    the residual falls ~10 % per iteration for dozens of iterations. The initial residual (that
    of the warm start, before the first evaluation) is never compared against: a start better
    than the first policy is not a floor.
    """
    if len(hist) <= 2 * window:
        return False
    return min(hist[-window:]) > 0.9 * min(hist[-2 * window:-window])


def _ordered_ok(world: World) -> bool:
    """The ordered σ = 0 pass (numba, or its heapq twin without numba) needs goal costs < 0 and
    obstacle/edge costs >= 0."""
    if world.edge_cost < 0:
        return False
    return bool(np.all(world.cost[world.goal] < 0) and np.all(world.cost[world.obstacle] >= 0))


class _Problem:
    """The solve's fixed data: stencil, chain parameters, base field (boundary costs or Φ)."""

    def __init__(self, world, st, sigma, gamma, control, running_cost, deviation, phi=None,
                 base_tol=None):
        self.world, self.st = world, st
        self.sigma, self.gamma = sigma, gamma
        self.control, self.c, self.deviation = control, running_cost, deviation
        self.delta = world.spacing
        self.p = ChainParams(sigma, -np.log(gamma), world.spacing, running_cost)
        self._laplace_h = None  # the hierarchy of Φ's system (see laplace_preconditioner)
        self.laplace_given = None  # a caller's Laplace preconditioner (solve_hjb(_laplace=))
        if deviation:
            if phi is None:
                phi, info = self._potential(1e-12)
                if not info.converged:  # U is defined against Φ
                    check_potential(world, st, phi, source="the computed harmonic potential Φ")
            else:
                check_potential(world, st, phi, source="harmonic")
            base = phi
        elif base_tol is not None:  # the standard form on a harmonic base (HARMONIC_BASE_TOL)
            # only a start (its own Laplacian stays in the equation): flexible CG, whose
            # iterate at 1e-6 keeps less smooth error than conjugate residuals' (2048² maze,
            # σ = 50: the same 4 evaluations, but 4 + 8 BiCGStab iterations in the first two
            # from the conjugate-residual base against 5 + 4: 6.2–6.6 against 5.2 s)
            base, _ = self._potential(base_tol, minimise="energy",
                                      shift=base_shift(sigma, self.p.lam, self.delta, world.ndim))
            if not np.all(np.isfinite(base)):
                base = np.where(world.free, 0.0, world.cost)
        else:
            base = np.where(world.free, 0.0, world.cost).astype(float)
        self.harmonic_base = base_tol is not None
        ext = st.extend(base, world.edge_cost)
        del base
        self.base_ext = ext
        self.base = ext[: st.size].reshape(world.shape)  # a view: one copy of the base field
        self.base0 = ext[st.free_flat]
        self._lap_base = None  # the standard form's Σ_j (base_j − base_0): see lap_base
        self._uext = np.zeros(st.size + 1)
        self._lap_phi = None  # the deviation form's _dbase_sum (Φ's), made for its sweeps
        self.coarse_levels = 0  # set by multilevel.coarse_start when its start is used

    def _potential(self, tol, minimise="residual", shift=0.0):
        """Φ solved to ``tol`` as a full field (boundary cells hold C) and its LinearInfo; its
        hierarchy is kept for :meth:`laplace_preconditioner`. ``shift``: see
        :func:`base_shift` (the screened system; 0: Φ itself)."""
        world, st = self.world, self.st
        cache: dict = {}
        x, info = linear_potential(world, st, tol=tol, cache=cache, minimise=minimise,
                                   shift=shift)
        self._laplace_h = cache.get("hierarchy")
        phi = np.array(world.cost, dtype=float)
        phi.ravel()[st.free_flat] = x
        return phi, info

    def laplace_preconditioner(self, linear_solver):
        """The preconditioner of this solve's evaluations by the Laplace system's multigrid
        (:class:`~hjbplan.solvers.multigrid.LaplacePreconditioner`, reusing Φ's hierarchy), or
        None where it does not apply: σ² < ``LAPLACE_SIGMA2``·δ, no numba, or a system that
        the linear solver does not give to the multigrid (small grids go to the direct solver)."""
        h, self._laplace_h = self._laplace_h, None
        if not _laplace_path(self.sigma, self.delta, self.st.m, linear_solver):
            return None
        given = self.laplace_given
        if given is not None and given.m == self.st.m:
            return given
        from .multigrid import LaplacePreconditioner

        pre = LaplacePreconditioner.from_grid_form(h) if h is not None and h.m == self.st.m else None
        if pre is not None:  # Φ's solve ran on the red–black grid form: take it as it is
            return pre
        from .harmonic import _system

        diag, W, _, _ = _system(self.world, self.st)
        return LaplacePreconditioner(self.world.shape, self.world.free, diag, W, self.st.col, h)

    @property
    def lap_base(self):
        """Σ_j (base_j − base_0) per node, the standard form's (the deviation form drops Φ's
        Laplacian, see :meth:`diffs`): made on first use, by the NumPy paths only (the numba
        system kernel sums it per row; the (m, 2n) differences of the base are never kept: at
        4096² they are 0.4 GB)."""
        if self._lap_base is None:
            self._lap_base = np.zeros(0) if self.deviation else self._dbase_sum()
        return self._lap_base

    def _dbase(self, j):
        """Column ``j`` of the base differences ``base_ext[nbr[:, j]] − base0``, shape (m,)."""
        return self.base_ext[self.st.nbr[:, j]] - self.base0

    def _dbase_sum(self):
        """Σ_j (base_j − base_0) per node, shape (m,), one neighbour column at a time."""
        out = np.zeros(self.st.m)
        for j in range(2 * self.st.ndim):
            out += self._dbase(j)
        return out

    def diffs(self, U):
        """Differences d (m, 2n), values J0 (m,) and diffusion sums of J = base + U.

        In the deviation formulation the diffusion sum is that of U alone: U is defined against
        the exact discrete Φ^δ, whose σ²/2-weighted Laplacian vanishes (its round-off is dropped).
        """
        st = self.st
        self._uext[st.free_flat] = U
        dU = self._uext[st.nbr] - U[:, None]
        d = self.st.differences(self.base_ext) + dU
        dsum = dU.sum(axis=1) if self.deviation else d.sum(axis=1)
        return d, self.base0 + U, dsum

    def step(self, U, rows=None):
        """Apply the control rule at ``rows``: returns (u, adv, N, BJ − J) there."""
        from ..chain import _sweep

        if rows is None and _sweep.AVAILABLE and (self.control == "paper" or self.st.ndim == 2):
            # numba kernel, same arithmetic as control.improve (tests/test_sweep.py compares)
            self._uext[self.st.free_flat] = U
            return _sweep.improve_all(self.base_ext, self._uext, self.st, self.sigma, self.p.lam,
                                      self.delta, self.c, self.control == "exact", self.deviation)
        d, J0, dsum = self.diffs(U)
        p = self.p
        if rows is not None:
            d, J0, dsum, p = d[rows], J0[rows], dsum[rows], p.at(rows)
        return improve(d, J0, self.control, p, dsum)

    def residual(self, N, inc) -> float:
        """Scaled Bellman residual max|BJ − J|·N/δ (= δ × the HJB residual; ≥ max|BJ − J|)."""
        return float(np.max(np.abs(inc) * N, initial=0.0)) / self.delta

    def system(self, adv, N):
        """The policy-evaluation system (generator form) for fixed weights, scaled by
        ``σ²/2 + δ``: ``(diag, W, rhs)``. With numba W is the caller's ``adv``, overwritten
        (one pass, no (m, 2n) array made); without, W is the only (m, 2n) array made beside
        ``adv`` (the base flow is summed one neighbour column at a time; at 4096² each (m, 2n)
        float64 temporary is 0.4 GB).
        """
        if _SK is not None:  # one pass; W is written over adv (tests/test_hjb_system_kernel.py)
            st = self.st
            c = np.atleast_1d(np.asarray(self.c, dtype=np.float64))
            diag, rhs = _SK.scaled_system(adv, N, st.nbr, st.col, st.is_self, self.base_ext,
                                          self.base0, c, float(self.sigma),
                                          float(self.p.lam), float(self.delta), self.deviation)
            return diag, adv, rhs
        return self.system_numpy(adv, N)

    def system_numpy(self, adv, N):
        """The NumPy twin of :meth:`system` (``adv`` is left as it is)."""
        half = 0.5 * self.sigma**2
        _, e1, diag, W = evaluation_system(self.st, adv, N, self.sigma, self.p.lam, self.delta,
                                           weights=False)
        flow = np.zeros(self.st.m)
        for j in range(adv.shape[1]):
            flow += adv[:, j] * self._dbase(j)
        if not self.deviation:
            flow += half * self.lap_base
        rhs = self.c * self.delta**2 * (1.0 + e1) - N * e1 * self.base0 + flow
        del flow, e1
        scale = half + self.delta
        diag /= scale
        W /= scale
        rhs /= scale
        return diag, W, rhs

    def evaluate(self, U, system, linear_solver, tol, cache=None, max_iter=100):
        """Solve a policy-evaluation ``system`` (from :meth:`system`) for U, warm from ``U``."""
        diag, W, rhs = system
        return solve_stencil_system(
            self.st.shape, self.world.free, diag, W, self.st.col, rhs, initial=U,
            tol=tol, linear_solver=linear_solver, cache=cache, max_iter=max_iter,
        )

    def sweep(self, U, nsweeps):
        """Upwind-ordered Gauss–Seidel sweeps on J = base + U (see :mod:`hjbplan.chain._sweep`).

        In the deviation formulation the diffusion term is U's alone, as in the evaluations:
        the sweeps get Φ's own difference sum per node to take out (without it they re-add Φ's
        round-off Laplacian × σ²/2 and have another fixed point: random 180²–200² maps at σ = 5
        stalled at 1.2e-10 to 4.7e-10)."""
        from ..chain._sweep import upwind_sweeps

        lap = None
        if self.deviation:
            if self._lap_phi is None:
                self._lap_phi = self._dbase_sum()
            lap = self._lap_phi
        ext = self.st.extend(self.full(U), self.world.edge_cost)
        upwind_sweeps(ext, self.st, self.sigma, self.p.lam, self.delta, self.c,
                      self.control == "exact", nsweeps, local=1, lap=lap)
        return ext[self.st.free_flat] - self.base0

    def full(self, U):
        value = np.array(self.base, dtype=float)
        value.ravel()[self.st.free_flat] += U
        return value

    def running_cost_grid(self) -> NDArray[np.float64] | None:
        """The running cost c per cell of the world's shape (its free cells), or None when it is
        zero everywhere (what :func:`~hjbplan.solvers.multilevel.hierarchy` and
        :func:`~hjbplan.solvers.local.crop_solve` take for "no running cost")."""
        if np.ndim(self.c) == 0 and self.c == 0:
            return None
        grid = np.zeros(self.world.shape)
        grid.ravel()[self.st.free_flat] = self.c
        return grid


@dataclass
class _Outcome:
    """What an outer iteration returns to the assembly."""

    U: NDArray[np.float64]
    u: NDArray[np.float64]
    hist: list[float]
    status: Status
    iterations: int
    linear_solver: str | None = None
    linear_misses: int = 0
    notes: list[str] = field(default_factory=list)
    #: policy iteration: steps whose iterate a front correction replaced (local.py)
    local_solves: int = 0


def _record(out: _Outcome, res: float, it: int, tol: float, cap: int, label: str, callback) -> bool:
    """Append a residual, report it; True when the iteration must stop (converged or NaN/inf)."""
    out.hist.append(res)
    if callback is not None:
        callback(IterationInfo(it, res, tol, cap, label))
    if not np.isfinite(res):
        out.status = Status.STAGNATED
        out.notes.append("non-finite")
        return True
    if res <= tol:
        out.status = Status.CONVERGED
        return True
    return False


def _laplace_path(sigma, delta, m, linear_solver) -> bool:
    """Whether the evaluations of a solve are preconditioned by the Laplace system's multigrid:
    σ² >= ``LAPLACE_SIGMA2``·δ, numba, and a system the linear solver gives to the multigrid
    (small grids go to the direct solver)."""
    from . import linalg

    method = linear_solver or "auto"
    return (sigma**2 >= LAPLACE_SIGMA2 * delta and method in ("auto", "multigrid")
            and linalg.numba_available() and not (method == "auto" and m <= linalg.DIRECT_LIMIT))


def _sweeps_apply(prob: _Problem) -> bool:
    """Whether policy iteration runs upwind sweeps between its evaluations where numba is there:
    transport-dominated σ, the paper's rule or 2-D, and the deviation form in 2-D only."""
    world = prob.world
    return (prob.sigma**2 <= SWEEP_SIGMA2 * world.spacing
            and (prob.control == "paper" or world.ndim == 2)
            and (world.ndim == 2 or not prob.deviation))


def _deep_far_field(prob: _Problem, U, tol: float) -> bool:
    """Whether at least DEEP_SHARE of the free nodes of J = base + U have
    DEEP_LOW·tol < |J| < DEEP_J·max|J| (see DEEP_J)."""
    J = np.abs(np.asarray(prob.base0, dtype=float) + U)
    hi, lo = DEEP_J * float(np.max(J, initial=0.0)), DEEP_LOW * tol
    if not lo < hi:
        return False
    return bool(np.count_nonzero((J > lo) & (J < hi)) >= DEEP_SHARE * J.size)


def _policy_iteration(prob: _Problem, U, *, ordered: bool, tol: float, cap: int, linear_solver,
                      callback, cold: bool = False, absolute: bool = False,
                      final: bool = True, linear_cap: float | None = None) -> _Outcome:
    """Howard's policy iteration with inexact evaluations and (numba) upwind sweeps between them.

    Each evaluation is solved to min(cap, max(floor, LIN_TOL_FACTOR·residual)); the cap is looser
    (LIN_TOL_CAP_SLOW) while the iteration is slow: after a ``cold`` start (not a multilevel or
    user-given one) and after a step that cut the residual less than 1/LIN_TOL_SLOW-fold. With
    ``absolute`` that tolerance bounds ‖r‖₂ itself, not ‖r‖₂/‖rhs‖₂ (see DEEP_J).

    The linear solve's convergence flag is acted on: an evaluation that misses its tolerance is
    redone once by sparse LU when the grid is small enough (``DIRECT_FALLBACK_LIMIT``), and the
    count of misses is recorded either way (``_Outcome.linear_misses``).

    Where 0 < σ² ≤ SWEEP_SIGMA2·δ (transport-dominated), a step that cut the residual less than
    1/``local.SLOW``-fold and whose residual sits in a few small boxes has those boxes solved
    exactly before its evaluation (:func:`hjbplan.solvers.local.front_correction`: a switching
    front that policy iteration moves a few cells per evaluation); the corrected iterate is kept
    where its residual is lower (``_Outcome.local_solves`` counts them). A correction that did
    not cut the residual 1/``local.SLOW``-fold is the last one tried (that stall was not a
    front: a slow linear tail).

    With ``final`` (the solve whose answer is returned, not a coarse level's start) an evaluation
    that starts within SWEEP_CHECK·tol is checked before its sweeps, which are skipped where it
    met the tolerance.

    ``linear_cap``: where given, the cap of every evaluation's tolerance, slow step or not, in
    place of LIN_TOL_CAP and LIN_TOL_CAP_SLOW (a coarse level solved loosely, only as a start:
    ``multilevel.SHALLOW_LIN_CAP``).
    """
    from ..chain import _sweep
    from . import local as _local

    world, st = prob.world, prob.st
    nsweeps = NSWEEPS if _sweep.AVAILABLE and _sweeps_apply(prob) else 0
    fronts = 0 < prob.sigma**2 <= SWEEP_SIGMA2 * world.spacing
    if nsweeps and not ordered:
        U = prob.sweep(U, nsweeps)
    out = _Outcome(U, np.zeros((0, world.ndim)), [], Status.MAX_ITERATIONS, 0)  # u set below
    lin_cache: dict = {}
    lin_cap = slow_cap = LIN_TOL_CAP
    large = prob.sigma**2 >= LAPLACE_SIGMA2 * world.spacing
    if large:
        lin_cap = slow_cap = max(LIN_TOL_CAP, min(LIN_TOL_CAP_LOOSE, world.spacing / prob.sigma**2))
    elif prob.sigma > 0:
        slow_cap = LIN_TOL_CAP_SLOW
    if linear_cap is not None:
        lin_cap = slow_cap = linear_cap
    miss_res = None  # the outer residual before the last evaluation that missed, if it did
    misses_hurt = False  # ... and the outer residual did not fall after it: redo misses directly
    checked = None  # (step, residual) of U made already (the end-game check before the sweeps)
    for it in range(cap + 1):
        if checked is not None:
            ((u, w, N, inc), res), checked = checked, None
        else:
            u, w, N, inc = prob.step(U)
            res = prob.residual(N, inc)
        if fronts and it > 0 and tol < res and res > _local.SLOW * out.hist[-1]:
            # a stall: if its residual sits in a few small boxes, solve them exactly (local.py)
            fixed = _local.front_correction(prob, U, N, inc, res, tol)
            if fixed is not None:
                # U's step is freed for fixed's (never two alive: at 4096² a step's arrays are
                # ~64 B per free cell) and made again if fixed is not kept (the same arrays)
                u = w = N = inc = None
                again = prob.step(fixed)
                res2 = prob.residual(again[2], again[3])
                fronts = res2 <= _local.SLOW * res  # one that did not cut it 1/SLOW×: the last
                if res2 < res:
                    U, (u, w, N, inc), res = fixed, again, res2
                    out.local_solves += 1
                del again
                if u is None:  # fixed not kept: U's step again
                    u, w, N, inc = prob.step(U)
        del inc
        if miss_res is not None and not res < miss_res:
            misses_hurt = True
        miss_res = None
        if _record(out, res, it, tol, cap, "policy", callback):
            break
        if _stagnated(out.hist):
            out.status = Status.STAGNATED
            break
        if it == cap:
            break
        # inexact (optimistic) policy evaluation: solve only as far as the outer residual needs
        floor = min(LIN_TOL_FLOOR, LIN_TOL_BELOW * tol)
        slow = cold if it == 0 else res > LIN_TOL_SLOW * out.hist[-2]
        lin_tol = min(slow_cap if slow else lin_cap, max(floor, LIN_TOL_FACTOR * res))
        if large and lin_tol < LIN_TOL_FINISH * tol:
            # the end game at large σ: this evaluation may be the last, so solve it to the outer
            # tolerance itself, not only to 1e-3 of the residual, for the next check to pass
            lin_tol = max(floor, min(lin_tol, LIN_TOL_LAST * tol))
        if "laplace" not in lin_cache:
            lin_cache["laplace"] = prob.laplace_preconditioner(linear_solver)
        system = prob.system(w, N)
        if absolute:
            lin_tol = max(floor, lin_tol / max(float(np.linalg.norm(system[2])), 1.0))
        # the weights live on in the system; free the rest for the solve (the policy u is kept
        # from the last step only: every exit from this loop comes right after a step)
        u = w = N = None
        U_new, info = prob.evaluate(U, system, linear_solver, lin_tol, lin_cache)
        if (info.converged and info.iterations == 0
                and info.method != "direct" and info.residuals
                and info.residuals[0] >= 10 * LIN_TOL_MIN):
            # the warm start already met the tolerance: continue (its info stands: it met its
            # tolerance; the continuation, capped, is kept where it lowered the residual)
            redo = max(LIN_TOL_REDO, LIN_TOL_REDO_AIM * tol / res) * info.residuals[0]
            U_more, more = prob.evaluate(U_new, system, linear_solver, max(redo, LIN_TOL_MIN),
                                         lin_cache, max_iter=LIN_TOL_REDO_ITERS)
            if more.residuals and more.residuals[-1] < info.residuals[-1]:
                U_new = U_more
        out.linear_solver = out.linear_solver or info.method
        if not info.converged:
            out.linear_misses += 1
            # an inexact evaluation that still cut its residual 10× is progress for PI (the outer
            # Bellman residual decides convergence); one that did not is redone directly, and so
            # is every miss once one was not followed by a lower outer residual
            stalled = misses_hurt or not (info.residuals
                                          and info.residuals[-1] <= 0.1 * info.residuals[0])
            if stalled and info.method != "direct" and st.m <= DIRECT_FALLBACK_LIMIT:
                U_new, _ = prob.evaluate(U, system, "direct", lin_tol)
                if "direct" not in out.linear_solver:
                    out.linear_solver += " (direct where it missed)"
            elif not stalled:
                miss_res = res
        U = U_new
        del system, U_new
        if nsweeps:
            if final and res <= SWEEP_CHECK * tol:
                # likely the last evaluation: if it met the tolerance by itself, no sweeps (the
                # step is the next iteration's, which records the convergence)
                step = prob.step(U)
                checked = (step, prob.residual(step[2], step[3]))
                del step
                if checked[1] <= tol:
                    continue
                checked = None
            U = prob.sweep(U, nsweeps)
    out.U, out.u, out.iterations = U, u, len(out.hist) - 1
    return out


def _value_iteration(prob: _Problem, U, *, gauss_seidel: bool, tol: float, cap: int,
                     callback) -> _Outcome:
    """The paper's relaxation: Jacobi, or red–black Gauss–Seidel (one colour at a time)."""
    label = "gauss-seidel" if gauss_seidel else "jacobi"
    groups = red_black(prob.st) if gauss_seidel else None
    out = _Outcome(U, np.zeros((prob.st.m, prob.world.ndim)), [], Status.MAX_ITERATIONS, 0)
    for it in range(1, cap + 1):
        if groups is None:
            _, _, N, inc = prob.step(U)
            U = U + inc
            res = prob.residual(N, inc)
        else:
            parts = []
            for g in groups:
                _, _, N, inc = prob.step(U, rows=g)
                U[g] += inc
                parts.append(prob.residual(N, inc))
            res = float(np.max(parts))  # NaN-propagating (the builtin max would drop a NaN)
        if _record(out, res, it, tol, cap, label, callback):
            break
    out.U, out.u, out.iterations = U, prob.step(U)[0], len(out.hist)
    return out


def _base_gate(world, sigma, tol, linear_solver, m=None) -> bool:
    """Whether a deviation-form solve at this σ and ``tol`` (policy iteration's; None for value
    iteration) takes the standard form on the harmonic base instead (``HARMONIC_BASE_TOL``).
    ``m``: the number of free nodes, when the caller has it."""
    if m is None:
        m = int(np.count_nonzero(world.free))
    return (tol is not None and HARMONIC_BASE_ROUNDOFF * sigma**2 / world.spacing <= tol
            and _laplace_path(sigma, world.spacing, m, linear_solver))


def takes_harmonic_base(world, sigma, *, tol=1e-10, formulation="auto", iteration="policy",
                        linear_solver=None) -> bool:
    """Whether :func:`solve_hjb` with these arguments (and no ``harmonic=``) solves the standard
    form on the screened harmonic base (:func:`base_shift`), not the deviation from Φ: the
    incremental planner then re-solves cold, since a warm start from the previous J is slower
    there (:mod:`hjbplan.problems.incremental`)."""
    return (formulation == "auto" and iteration == "policy" and sigma**2 >= world.spacing
            and _base_gate(world, sigma, tol, linear_solver))


def _prepare(world, sigma, gamma, control, running_cost, formulation, harmonic, *, tol=None,
             linear_solver=None):
    """Stencil, running cost, formulation and the fixed problem data of a solve. With ``tol``
    (policy iteration): ``formulation="auto"`` may take the harmonic base
    (``HARMONIC_BASE_TOL``) instead of the deviation."""
    check_memory(world, "hjb")
    st = build_stencil(world)
    if (sigma > 0 or gamma == 1.0) and (any(world.periodic) or world.reflecting.any()
                                        or world.edge_reflecting):
        # without periodic axes or reflecting walls every free region touches an absorbing node
        # (an obstacle, a goal or the absorbing edge), so only those worlds need the check
        check_well_posed(world, st)
    c = _running_cost(world, st, running_cost)
    deviation = formulation == "deviation" or (formulation == "auto" and sigma**2 >= world.spacing)
    phi = base_tol = None
    if harmonic is not None and deviation:
        phi = harmonic.value if isinstance(harmonic, Solution) else np.asarray(harmonic, float)
    elif deviation and formulation == "auto" and _base_gate(world, sigma, tol, linear_solver,
                                                            st.m):
        deviation, base_tol = False, HARMONIC_BASE_TOL
    prob = _Problem(world, st, sigma, gamma, control, c, deviation, phi, base_tol)
    prob.formulation = formulation
    return prob


def _start(prob: _Problem, initial, *, levels, tol, linear_solver):
    """The initial U (and whether it is the exact σ = 0 ordered pass of the paper's rule).

    ``levels``: the multilevel hierarchy (:func:`~hjbplan.solvers.multilevel.hierarchy`) to
    start from, or None for the single-level start (also taken when the hierarchy is empty).
    """
    world, st = prob.world, prob.st
    if initial is not None:
        init = np.asarray(initial, dtype=float)
        if init.shape != world.shape or not np.all(np.isfinite(init.ravel()[st.free_flat])):
            raise ValueError(f"initial must be a finite array of shape {world.shape}")
        return init.ravel()[st.free_flat] - prob.base0, False
    ordered_ok = prob.sigma == 0.0 and _ordered_ok(world)
    if levels is not None:  # multilevel asked for ([] when no coarse level is usable)
        from . import multilevel as ml

        U = ml.coarse_start(prob, tol=tol, linear_solver=linear_solver, levels=levels)
        if U is not None:
            return U, False
    if prob.deviation or prob.harmonic_base:
        return np.zeros(st.m), False
    if ordered_ok:
        from ..chain._sweep import ordered_upwind

        # σ = 0 is causal: one ordered (Dijkstra-like) upwind pass, then PI verifies/corrects it
        U = ordered_upwind(world, st, prob.p.lam, prob.c, prob.control == "exact")
        # the pass is the fixed point for the paper's rule, and for the exact rule in 2-D (it
        # re-opens nodes whose value can still fall); elsewhere it is a starting guess
        return U, prob.control == "paper" or world.ndim == 2
    return _initial_guess(world, st, prob.gamma), False


def _assemble(prob: _Problem, out: _Outcome, *, iteration, tol, t0) -> Solution:
    world, st = prob.world, prob.st
    policy = np.zeros(world.shape + (world.ndim,))
    policy.reshape(-1, world.ndim)[st.free_flat] = out.u
    dev = None
    if prob.deviation:
        dev = np.zeros(world.shape)
        dev.ravel()[st.free_flat] = out.U
    return Solution(
        world=world, planner="hjb", value=prob.full(out.U), policy=policy,
        iterations=out.iterations, residuals=tuple(out.hist), status=out.status,
        iteration=iteration, linear_solver=out.linear_solver,
        solve_time=time.perf_counter() - t0, sigma=prob.sigma, gamma=prob.gamma,
        control=prob.control, deviation=dev, tol=tol,
    )


def _sigma0_direct(world, gamma, control, tol, max_iter, callback, t0) -> Solution | None:
    """σ = 0 by the ordered pass on the padded grid, verified (Bellman residual ≤ tol), or None."""
    from ..chain._ordered import solve_sigma0_grid

    if not _ordered_ok(world):
        return None
    check_memory(world, "sigma0")
    fast = solve_sigma0_grid(world, -np.log(gamma), None, control == "exact")
    if fast is None or not fast[2] <= tol:
        return None  # not applicable, or not the fixed point: policy iteration takes over
    value, policy, res = fast
    if callback is not None:
        callback(IterationInfo(0, res, tol, 100 if max_iter is None else int(max_iter), "policy"))
    return Solution(
        world=world, planner="hjb", value=value, policy=policy, iterations=0, residuals=(res,),
        status=Status.CONVERGED, iteration="policy", linear_solver=None,
        solve_time=time.perf_counter() - t0, sigma=0.0, gamma=gamma, control=control,
        deviation=None, tol=tol,
    )


@renamed_keywords(method="iteration")
def solve_hjb(
    world: World,
    *,
    sigma: float,
    gamma: float,
    control: ControlRule = "paper",
    iteration: HJBIteration = "policy",
    tol: float = 1e-10,
    max_iter: int | None = None,
    running_cost: ArrayLike | None = None,
    formulation: Formulation = "auto",
    linear_solver: LinearMethod = "auto",
    initial: ArrayLike | None = None,
    harmonic: Solution | ArrayLike | None = None,
    callback: Progress | None = None,
    throw: bool = True,
    multilevel: bool | None = None,
    _laplace=None,
) -> Solution:
    """Solve for the optimal-control value function J_σ^δ of eq. (7)–(8).

    Parameters
    ----------
    world : World
    sigma : float, keyword-only
        Noise level σ ≥ 0 (σ = 0: shortest paths; use :func:`solve_harmonic` for σ = ∞).
    gamma : float, keyword-only
        Discount γ ∈ (0, 1] (γ = 1 needs σ > 0).
    control : {"paper", "exact"}
        ``"paper"``: θ = steepest-descent direction of the piecewise-linear interpolation of J
        (eq. 8 as stated); ``"exact"``: θ minimises the Bellman right-hand side (see
        :mod:`hjbplan.chain.control`).
    iteration : {"policy", "jacobi", "gauss-seidel"}
        The outer iteration: policy iteration (default) or the paper's value iteration
        (relaxation). (``method=`` is its deprecated name.)
    tol : float
        Stop when the scaled Bellman residual ``max|BJ − J|·N/δ`` is at most ``tol`` (for
        Gauss–Seidel: the largest scaled update of a sweep). N/δ ≥ 1, so this bounds the plain
        residual ``max|BJ − J|`` (see :func:`bellman_residual`) and, unlike it, does not vanish
        like σ⁻² at large σ: it is δ times the residual of the discrete HJB equation, so J − Φ
        is resolved to relative precision ~tol at every σ. ``Solution.residuals`` records it.
    max_iter : int, optional
        Cap on policy evaluations (default 100) or sweeps (default 1,000,000).
    running_cost : float or array of the world's shape, optional
        c(x) ≥ 0 per free cell, paid per unit time (eq. 2); default 0.
    formulation : {"auto", "standard", "deviation"}
        Unknown J (standard) or U = J − Φ (deviation, default for σ² ≥ δ; with a multilevel start
        only for σ² > 50δ, see ``DEVIATION_SIGMA2``). Where the evaluations take the Laplace
        preconditioner (σ² ≥ 50δ, numba, the multigrid) and ``tol`` lies far above the standard
        form's round-off (``HARMONIC_BASE_ROUNDOFF``·σ²/δ ≤ tol: at the default tol up to
        σ = 100·√δ), ``"auto"`` takes the standard form on the base Φ̃, Φ solved to
        ``HARMONIC_BASE_TOL`` only (its Laplacian stays in the equation; ``deviation`` is then
        None): the same fixed point without a Laplace solve to round-off. The standard form on
        the zero base (``"standard"``) at σ² ≫ δ loses digits with the iterative solvers: the
        Krylov solve's relative floor (~1e-13) times the boundary costs in its right-hand side
        bounds the scaled residual (~1e-9 on a 120² map at σ = 50).
    linear_solver : {"auto", "direct", "amg", "multigrid"}
        Solver of the policy-evaluation systems (see :mod:`hjbplan.solvers.linalg`).
    initial : array of the world's shape, optional
        Initial guess for J on free cells (warm start).
    harmonic : Solution or array of the world's shape, optional
        Φ^δ of this same world, reused by the deviation formulation instead of solving for it
        (e.g. across a sweep of σ values). Its relative residual in this world's harmonic system
        is checked (≤ 1e-9, as for a Φ computed here): another world's Φ, or one from a few
        relaxation sweeps, raises ValueError / ConvergenceError.
    callback : callable, optional
        Called with :class:`~hjbplan.result.IterationInfo` after every iteration.
    throw : bool
        Raise :class:`~hjbplan.result.ConvergenceError` when the tolerance is not reached. A
        NaN or infinite residual raises whatever ``throw`` says.
    multilevel : bool, optional
        Policy iteration only: start it from the solution of a hierarchy of coarsened worlds
        (nested iteration, :mod:`hjbplan.solvers.multilevel`). Default (None): on maps of at
        least :data:`hjbplan.solvers.multilevel.MIN_CELLS` free cells with σ² < 50δ (there
        policy iteration is otherwise slow: 10–50 evaluations on 500²–1000² mazes at σ ≤ 1, 7–8
        at σ = 5.5–7). The fixed
        point is the same; only the number of fine policy evaluations changes.
    _laplace : private
        A preconditioner of the Laplacian on this world's free cells (the interface of
        :class:`~hjbplan.solvers.multigrid.LaplacePreconditioner`) for the evaluations at
        σ² ≥ ``LAPLACE_SIGMA2``·δ instead of one built here: the incremental planner passes its
        kept Φ state's (:class:`~hjbplan.solvers.persistent.LaplaceOnState`).

    Returns
    -------
    Solution
        ``value`` J (boundary nodes hold C), ``policy`` unit controls in axis order, ``deviation``
        J − Φ in the deviation formulation, the residual history and the status.

    Examples
    --------
    >>> import numpy as np, hjbplan
    >>> obstacle = np.zeros((5, 5), bool); goal = np.zeros((5, 5), bool); goal[2, 4] = True
    >>> w = hjbplan.World(obstacle, goal)
    >>> sol = hjbplan.solve_hjb(w, sigma=0.0, gamma=0.9)
    >>> bool(sol.value[2, 3] < sol.value[2, 0] < 0)
    True
    """
    sigma, gamma = _validate(world, sigma, gamma, control, iteration, tol, formulation)
    max_iter = None if max_iter is None else check_count("max_iter", max_iter, minimum=0)
    t0 = time.perf_counter()
    if (sigma == 0.0 and iteration == "policy" and initial is None and running_cost is None
            and formulation != "deviation"):
        sol = _sigma0_direct(world, gamma, control, tol, max_iter, callback, t0)
        if sol is not None:
            return sol
    levels = None
    if iteration == "policy" and initial is None:
        from . import multilevel as ml

        if ml.wanted(world, sigma) if multilevel is None else bool(multilevel):
            levels = ml.hierarchy(world, None if running_cost is None
                                  else world.check_running_cost(running_cost), sigma, gamma)
    form = formulation
    if form == "auto" and levels and sigma**2 <= DEVIATION_SIGMA2 * world.spacing:
        form = "standard"  # the coarse start replaces Φ as the start, and Φ costs a Laplace solve
    prob = _prepare(world, sigma, gamma, control, running_cost, form, harmonic,
                    tol=tol if iteration == "policy" else None, linear_solver=linear_solver)
    prob.laplace_given = _laplace
    if iteration == "policy":
        U, ordered = _start(prob, initial, levels=levels, tol=tol, linear_solver=linear_solver)
        levels = None  # the coarse worlds and their stencils: not needed by the fine solve
        cap = 100 if max_iter is None else int(max_iter)
        absolute = bool(prob.coarse_levels) and sigma > 0 and _deep_far_field(prob, U, tol)
        out = _policy_iteration(prob, U, ordered=ordered, tol=tol, cap=cap,
                                linear_solver=linear_solver, callback=callback,
                                cold=initial is None and not prob.coarse_levels,
                                absolute=absolute)
    else:
        U, _ = _start(prob, initial, levels=None, tol=tol, linear_solver=linear_solver)
        cap = 1_000_000 if max_iter is None else int(max_iter)
        out = _value_iteration(prob, U, gauss_seidel=iteration == "gauss-seidel", tol=tol, cap=cap,
                               callback=callback)
    sol = _assemble(prob, out, iteration=iteration, tol=tol, t0=t0)
    head = f"solve_hjb(sigma={sigma:g}, gamma={gamma:g}, control={control!r}, iteration={iteration!r})"
    if "non-finite" in out.notes or not np.all(np.isfinite(sol.value)):
        raise ConvergenceError(  # whatever `throw` says: a NaN field is never a result
            f"{head} produced a NaN or infinite Bellman residual after {out.iterations} iterations: "
            "the arithmetic overflowed float64; rescale the costs or lower sigma", sol)
    if throw and out.status is not Status.CONVERGED:
        extra = (f"; {out.linear_misses} linear solve(s) missed their tolerance"
                 if out.linear_misses else "")
        if gamma == 1.0 and not np.any(np.asarray(prob.c)):
            extra += ("; with γ = 1 and no running cost, time costs nothing: a policy that keeps "
                      "the vehicle off the walls for astronomically long is as good as any, and "
                      "its evaluation system is numerically singular; use gamma < 1 or a "
                      "running_cost > 0")
        from ..chain import _sweep

        if iteration == "policy" and not _sweep.AVAILABLE and sigma > 0 and _sweeps_apply(prob):
            extra += ("; without numba, policy iteration runs no upwind sweeps between its "
                      "evaluations, and at small σ on long corridors it can stall where they "
                      "converge (long_maze(200, 3, 1) at σ = 0.1, γ = 0.99: 46 iterations with "
                      "numba, stalled at 4e-3 without, even with sparse LU): install the JIT "
                      "kernels, pip install 'hjbplan[fast]'")
        if prob.harmonic_base:
            extra += ("; formulation='auto' took the standard form on a harmonic base here "
                      f"(tol >= {HARMONIC_BASE_ROUNDOFF:g}·σ²/δ), whose round-off floor grows "
                      "like σ²: formulation='deviation' has none")
        if formulation == "standard" and sigma**2 >= world.spacing:
            extra += ("; formulation='standard' at σ² >= δ carries σ² times the boundary costs, "
                      "so its round-off floor can lie above tol: use formulation='auto' (the "
                      "deviation from Φ) or a looser tol")
        raise ConvergenceError(
            f"{head} did not converge: Bellman residual {sol.residual:.3g} > tol {tol:.3g} after "
            f"{out.iterations} iterations ({out.status.message}){extra}.", sol)
    return sol


def bellman_residual(solution: Solution, *, control: ControlRule | None = None,
                     running_cost: ArrayLike | None = None) -> float:
    """``max|BJ − J|`` of a solution's value (plain, unscaled) under a control rule.

    ``control`` defaults to the solution's rule; pass the ``running_cost`` the solve used, if any.
    """
    if solution.planner != "hjb":
        raise ValueError("bellman_residual needs a solve_hjb solution")
    world = solution.world
    st = build_stencil(world)
    ext = st.extend(solution.value, world.edge_cost)
    c = _running_cost(world, st, running_cost)
    p = ChainParams.from_gamma(sigma=solution.sigma, gamma=solution.gamma, spacing=world.spacing,
                               running_cost=c)
    _, _, _, inc = improve(st.differences(ext), ext[st.free_flat], control or solution.control, p)
    return float(np.max(np.abs(inc)))
