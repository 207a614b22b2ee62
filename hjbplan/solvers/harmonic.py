"""The harmonic planner: Φ^δ, the discrete harmonic function with Φ = C on the boundary.

Discretely (the (2n+1)-point average of section III):

    Φ(x) = (1/k(x)) Σ_{nb not reflecting} Φ(nb)   on free nodes,   Φ = C on obstacle and goal nodes,

where k(x) counts the non-reflecting neighbours (2n without reflecting walls). A reflecting
neighbour (Neumann wall) is the node itself and drops out. Harmonic control descends ∇Φ
(Connolly 1990, Akishita 1990); Theorem 3.2: J_σ^δ → Φ^δ as σ → ∞.
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .._deprecate import renamed_keywords
from .._validate import check_count, check_positive, check_world
from ..chain.control import paper_control
from ..memory import check_memory
from ..result import ConvergenceError, IterationInfo, Progress, Solution, Status
from ..stencil import Stencil, build_stencil, check_well_posed
from ..world import World
from .linalg import LinearMethod, solve_stencil_system

try:  # numba (the 'fast' extra): one-pass kernels; the NumPy forms below are their twins
    from . import _harmonic_kernels as _HK
except ImportError:  # pragma: no cover - the plain install
    _HK = None

__all__ = ["solve_harmonic", "HarmonicIteration", "check_potential", "red_black"]

HarmonicIteration = Literal["linear", "jacobi", "gauss-seidel"]

def red_black(st: Stencil) -> list[NDArray[np.intp]]:
    """The two colours of the free nodes (index sum even, odd): the red–black Gauss–Seidel order.

    Nodes of one colour are not stencil neighbours of each other (away from periodic wrap of an
    odd axis), so a whole colour is updated at once.
    """
    idx = np.unravel_index(st.free_flat, st.shape)
    colour = (np.sum(idx, axis=0) % 2).astype(bool)
    return [np.flatnonzero(~colour), np.flatnonzero(colour)]


def relative_residual(world: World, st: Stencil, value: NDArray[np.float64]) -> float:
    """``‖b − AΦ‖₂/‖b‖₂`` of a full field ``value`` in this world's harmonic system (NaN-safe:
    a non-finite field gives ``inf``)."""
    diag, W, rhs, _ = _system(world, st)
    x = np.append(np.asarray(value, dtype=float).ravel()[st.free_flat], 0.0)
    if not np.all(np.isfinite(x)):
        return float("inf")
    r = rhs + np.einsum("ij,ij->i", W, x[st.col]) - diag * x[:-1]
    nb = float(np.linalg.norm(rhs))
    return float(np.linalg.norm(r)) / (nb if nb > 0 else 1.0)


def check_potential(world: World, st: Stencil, value: NDArray[np.float64], *, tol: float = 1e-9,
                    source: str = "harmonic") -> None:
    """Refuse a Φ that is not this world's discrete harmonic potential to relative residual ``tol``.

    The one check of every Φ the large-σ formulation stands on, whether computed here or passed
    in (a Φ of another world or from a few relaxation sweeps gives a wrong J otherwise).
    """
    value = np.asarray(value, dtype=float)
    if value.shape != world.shape:
        raise ValueError(f"{source} must have the world's shape {world.shape}; got {value.shape}")
    bnd = world.obstacle | world.goal
    if not np.array_equal(value[bnd], world.cost[bnd]):
        raise ValueError(
            f"{source} does not hold this world's terminal costs C on its obstacle and goal cells: "
            "it is the potential of another world; pass solve_harmonic(world) of this world")
    rel = relative_residual(world, st, value)
    if not rel <= tol:
        raise ConvergenceError(
            f"{source} is not this world's harmonic potential: its relative residual is "
            f"{rel:.3g} (need {tol:g}); solve it with solve_harmonic(world, tol=1e-12) or pass "
            "formulation='standard'", None)


def _split_method(method: str) -> dict:
    """The deprecated ``method=`` of 0.1 named both the relaxation and the linear solver."""
    return {"iteration": method} if method in ("jacobi", "gauss-seidel") else {"linear_solver": method}


def _system(world: World, st: Stencil, values=None, edge_value=None):
    """diag, W, rhs of the harmonic system on the free nodes, with Dirichlet data ``values`` on
    the boundary nodes (default the terminal costs C) and ``edge_value`` beyond the edge; the
    fourth item is the (m, 2n) mask of the boundary links on the NumPy path, None on the numba one
    (no caller uses it)."""
    values = world.cost if values is None else values
    edge_value = world.edge_cost if edge_value is None else edge_value
    ext = st.extend(values, edge_value)
    if _HK is not None:
        diag, W, rhs = _HK.harmonic_system(st.free_flat, st.nbr, st.col, ext)
        return diag, W, rhs, None
    return _system_numpy(st, ext)


def _system_numpy(st: Stencil, ext):
    """The NumPy twin of ``_harmonic_kernels.harmonic_system`` (and its reference)."""
    active = ~st.is_self
    diag = active.sum(axis=1).astype(float)
    W = np.where(st.col >= 0, 1.0, 0.0)
    bnd = active & (st.col < 0)
    rhs = np.where(bnd, ext[st.nbr], 0.0).sum(axis=1)
    return diag, W, rhs, bnd


def _relax(st, diag, W, rhs, x, tol, max_iter, gauss_seidel, callback):
    """Jacobi or red–black Gauss–Seidel relaxation of the harmonic average."""
    col = st.col
    if gauss_seidel:
        groups = red_black(st)
    res_hist: list[float] = []
    xe = np.append(x, 0.0)  # slot −1 reads 0 (non-unknown neighbours are in rhs)
    for it in range(1, max_iter + 1):
        if gauss_seidel:
            parts = []
            for g in groups:
                new = (rhs[g] + np.einsum("ij,ij->i", W[g], xe[col[g]])) / diag[g]
                parts.append(float(np.max(np.abs(new - xe[g]), initial=0.0)))
                xe[g] = new
            delta = float(np.max(parts))  # NaN-propagating, unlike the builtin max
        else:
            new = (rhs + np.einsum("ij,ij->i", W, xe[col])) / diag
            delta = float(np.max(np.abs(new - xe[:-1])))
            xe[:-1] = new
        res_hist.append(delta)
        if not np.isfinite(delta):
            return xe[:-1], res_hist, Status.STAGNATED
        if callback is not None:
            callback(IterationInfo(it, delta, tol, max_iter, "harmonic"))
        if delta <= tol:
            return xe[:-1], res_hist, Status.CONVERGED
    return xe[:-1], res_hist, Status.MAX_ITERATIONS


@renamed_keywords(method=_split_method)
def solve_harmonic(
    world: World,
    *,
    tol: float = 1e-12,
    iteration: HarmonicIteration = "linear",
    linear_solver: LinearMethod = "auto",
    max_iter: int | None = None,
    initial: NDArray[np.float64] | None = None,
    callback: Progress | None = None,
    throw: bool = True,
) -> Solution:
    """Solve for the discrete harmonic potential Φ^δ of ``world``.

    Parameters
    ----------
    world : World
    tol : float
        Linear solvers: relative residual ``‖b − AΦ‖₂/‖b‖₂``. Relaxation (``"jacobi"``,
        ``"gauss-seidel"``, the paper's method): max change per sweep.
    iteration : {"linear", "jacobi", "gauss-seidel"}
        ``"linear"`` (default): one linear solve by ``linear_solver``; ``"jacobi"`` and
        ``"gauss-seidel"``: the paper's relaxation (slow; for reference and teaching).
    linear_solver : {"auto", "direct", "amg", "multigrid"}
        Solver of the linear system (see :mod:`hjbplan.solvers.linalg`), as in
        :func:`~hjbplan.solve_hjb`. (``method=`` is the deprecated name of both options.)
    max_iter : int, optional
        Iteration cap (relaxation sweeps or Krylov iterations).
    initial : array of the world's shape, optional
        Warm start for the iterative methods (e.g. the previous Φ after a map update).
    callback : callable, optional
        Called with an :class:`~hjbplan.result.IterationInfo` after each relaxation sweep.
    throw : bool
        Raise :class:`~hjbplan.result.ConvergenceError` if the tolerance is not reached (default);
        with ``throw=False`` the result carries the status instead.

    Returns
    -------
    Solution
        ``planner="harmonic"``; ``value`` is Φ (boundary nodes hold C), ``policy`` the unit
        steepest-descent direction of Φ (zero where all neighbour differences of Φ are exactly
        zero: Φ flat to round-off, e.g. deep in a long corridor).

    Examples
    --------
    >>> import numpy as np, hjbplan
    >>> obstacle = np.zeros((1, 5), bool); goal = np.zeros((1, 5), bool); goal[0, 4] = True
    >>> w = hjbplan.World(obstacle, goal, edge_cost=1.0)
    >>> phi = hjbplan.solve_harmonic(w).value     # 1-D rows see the top and bottom edge too
    >>> bool(phi[0, 3] < phi[0, 0])
    True
    """
    check_world("solve_harmonic", world)
    tol = check_positive("tol", tol)
    max_iter = None if max_iter is None else check_count("max_iter", max_iter)
    t0 = time.perf_counter()
    check_memory(world, "harmonic")
    st = build_stencil(world)
    check_well_posed(world, st)
    x0 = np.zeros(st.m)
    if initial is not None:
        init = np.asarray(initial, dtype=float)
        if init.shape != world.shape:
            raise ValueError(f"initial must have the world's shape {world.shape}; got {init.shape}")
        x0 = np.nan_to_num(init.ravel()[st.free_flat])
    used_linear = None
    if iteration not in ("linear", "jacobi", "gauss-seidel"):
        raise ValueError(f"iteration must be 'linear', 'jacobi' or 'gauss-seidel'; got {iteration!r}")
    if iteration != "linear":
        cap = max_iter if max_iter is not None else 1_000_000
        diag, W, rhs, _ = _system(world, st)
        x, hist, status = _relax(st, diag, W, rhs, x0, tol, cap, iteration == "gauss-seidel", callback)
        iters = len(hist)
    else:
        x, info = linear_potential(world, st, tol=tol, initial=x0, linear_solver=linear_solver,
                                   max_iter=max_iter or 500)
        hist = info.residuals
        iters = info.iterations
        used_linear = info.method
        status = Status.CONVERGED if hist[-1] <= max(tol, 1e-15) or info.method == "direct" else (
            Status.MAX_ITERATIONS)
        if not (np.isfinite(hist[-1]) and np.all(np.isfinite(x))):
            status = Status.STAGNATED
        if callback is not None:
            callback(IterationInfo(iters, hist[-1], tol, max_iter or 500, "harmonic"))
    value = np.array(world.cost, dtype=float)
    value.ravel()[st.free_flat] = x
    policy = _policy(world, st, value)
    sol = Solution(
        world=world, planner="harmonic", value=value, policy=policy, iterations=iters,
        residuals=tuple(float(r) for r in hist), status=status, iteration=iteration,
        linear_solver=used_linear, solve_time=time.perf_counter() - t0, tol=tol,
    )
    return checked(sol, bool(np.all(np.isfinite(x))), throw)


def linear_potential(world: World, st: Stencil, *, tol: float, initial=None,
                     linear_solver: LinearMethod = "auto", max_iter: int = 500, cache=None,
                     minimise="residual", shift: float = 0.0):
    """Φ^δ on the free nodes by one linear solve of the harmonic system, and its LinearInfo
    (no validation: ``solve_harmonic`` and the deviation formulation of ``solve_hjb`` call it).
    ``cache``: a dict that receives the multigrid hierarchy of the system (``"hierarchy"``),
    which ``solve_hjb`` reuses as the preconditioner of its evaluations at large σ.
    ``minimise``: see :func:`~hjbplan.solvers.linalg.solve_stencil_system` (``"energy"`` for
    ``solve_hjb``'s loosely solved harmonic base). ``shift`` ≥ 0 is added to the diagonal: the
    screened system (the discounted base of ``solve_hjb``, ``hjb.base_shift``)."""
    diag, W, rhs, _ = _system(world, st)
    if shift:
        diag = diag + shift
    return solve_stencil_system(world.shape, world.free, diag, W, st.col, rhs, initial=initial,
                                tol=tol, linear_solver=linear_solver, symmetric=True,
                                max_iter=max_iter, cache=cache, minimise=minimise)


def checked(sol: Solution, finite: bool, throw: bool) -> Solution:
    """``sol``, or the :class:`ConvergenceError` a harmonic solve raises: always for a NaN or
    infinite residual or value (``finite`` False), and with ``throw`` when it did not converge.
    The one copy of those messages (``solve_harmonic`` and the persistent state of
    :mod:`hjbplan.solvers.persistent`)."""
    if not (np.isfinite(sol.residual) and finite):
        raise ConvergenceError(  # whatever `throw` says: a NaN field is never a result
            f"harmonic solve produced a NaN or infinite residual/value ({sol.residual!r:.80}): the "
            "system overflowed float64; rescale the costs", sol)
    if throw and sol.status is not Status.CONVERGED:
        raise ConvergenceError(
            f"harmonic solve did not converge: {sol.message}. Residual reached "
            f"{sol.residual:.3g} > tol {sol.tol:.3g}.", sol)
    return sol


def _policy(world: World, st: Stencil, value: NDArray[np.float64]) -> NDArray[np.float64]:
    """The unit steepest-descent direction of ``value`` (paper rule), zero where it is flat."""
    ext = st.extend(value, world.edge_cost)
    policy = np.zeros(world.shape + (world.ndim,))
    if _HK is not None:
        from ..chain._sweep import PARALLEL_CHUNKS, PARALLEL_MIN

        if st.m >= PARALLEL_MIN:  # in numba's threads, bit for bit the serial kernel
            _HK.harmonic_policy_chunks(st.free_flat, st.nbr, ext, policy.reshape(-1, world.ndim),
                                       PARALLEL_CHUNKS)
        else:
            _HK.harmonic_policy(st.free_flat, st.nbr, ext, policy.reshape(-1, world.ndim))
        return policy
    return _policy_numpy(world, st, ext, policy)


def _policy_numpy(world: World, st: Stencil, ext, policy):
    """The NumPy twin of ``_harmonic_kernels.harmonic_policy``."""
    d = st.differences(ext)
    u = paper_control(d)
    u[np.all(d == 0.0, axis=1)] = 0.0  # Φ flat to the last bit here: no direction (not a wall)
    policy.reshape(-1, world.ndim)[st.free_flat] = u
    return policy


def harmonic_residual(world: World, value: NDArray[np.float64]) -> float:
    """Max-norm residual of the discrete harmonic equations for a full field ``value``."""
    st = build_stencil(world)
    ext = st.extend(value, world.edge_cost)
    return float(np.max(np.abs(st.differences(ext).sum(axis=1))))


def __getattr__(name: str):
    if name == "log_goal_measure":  # moved to hjbplan.paths.descent_field (kept one release)
        import warnings

        from ..paths.descent_field import log_goal_measure

        warnings.warn("hjbplan.solvers.harmonic.log_goal_measure moved to "
                      "hjbplan.paths.descent_field.log_goal_measure", DeprecationWarning, stacklevel=2)
        return log_goal_measure
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
