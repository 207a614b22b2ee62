"""The entry point of the multigrid solver: :func:`solve_stencil`, :func:`setup_hierarchy`,
:func:`precompile` (see the package docstring for the algorithm)."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hjbplan.result import Status

from .. import linalg
from ..linalg import LinearInfo, LinearSolveError, as_vector, failure_message, validate_stencil
from . import cycle, grid
from . import hierarchy as hierarchy_module
from .hierarchy import Hierarchy

__all__ = ["solve_stencil", "setup_hierarchy", "precompile", "LaplacePreconditioner"]

#: Krylov iterations allowed to a solve preconditioned by a :class:`LaplacePreconditioner` before
#: the operator's own hierarchy takes over (from the iterate reached, where it is better). On the
#: 1020² maze policy evaluations at σ² ≥ 50δ take 3–11; at σ = 5 (σ² = 25δ) 18–38.
LAPLACE_MAX_ITER = 30
#: A Laplace-preconditioned solve that stagnates (``cycle.STAGNATION_WINDOW``) after reaching
#: this relative residual has met the round-off floor, not a weak preconditioner: it is returned
#: as it is (STAGNATED) instead of being handed to the operator's own hierarchy.
LAPLACE_ROUNDOFF = 1e-8
#: The nonsymmetric multigrid path hands a BiCGStab that stopped with its lowest residual above
#: this multiple of its tolerance to flexible GMRES (as it does one that diverged,
#: ``cycle.DIVERGENCE``). 4096² maze, σ = 0.5, exact rule: an evaluation stalled at 6.1e-7 for
#: 1.3e-9 was taken as it was and policy iteration then crawled at ~3e-9 (30 fine evaluations,
#: 500 s); handed over, 8 evaluations, 193 s (under load).
RESCUE_FAR = 100.0


def _is_symmetric(W, col) -> bool:
    return bool(linalg.kernels().stencil_is_symmetric(W, col, 1e-12))


def setup_hierarchy(shape, free, diag, W, col, *, symmetric: bool | None = None) -> Hierarchy:
    """Build the multigrid hierarchy for a stencil-form operator without solving.

    Same arguments as :func:`solve_stencil`; returns the object it would put in
    ``info.hierarchy``. Raises ImportError without numba (the pyamg fallback keeps its own).
    """
    shape, free, diag, W, col = validate_stencil(shape, free, diag, W, col)
    if not linalg.numba_available():
        raise ImportError("the multigrid hierarchy needs numba: install the 'fast' extra "
                          "(pip install 'hjbplan[fast]')")
    sym = _is_symmetric(W, col) if symmetric is None else bool(symmetric)
    return hierarchy_module.build(shape, free, diag, W, col, sym)


#: ``info.method`` of a symmetric multigrid solve by what its Krylov iteration minimises
_SYMMETRIC_METHOD = {"residual": "cr+mg", "energy": "cg+mg"}


def solve_stencil(
    shape: tuple[int, ...],
    free: ArrayLike,
    diag: ArrayLike,
    W: ArrayLike,
    col: ArrayLike,
    rhs: ArrayLike,
    *,
    initial: ArrayLike | None = None,
    tol: float = 1e-10,
    max_iter: int = 200,
    symmetric: bool | None = None,
    hierarchy: Hierarchy | None = None,
    reuse: Literal["all", "values"] = "all",
    throw: bool = True,
    check: bool = True,
    preconditioner: LaplacePreconditioner | None = None,
    work: dict | None = None,
    minimise: Literal["residual", "energy"] = "residual",
) -> tuple[NDArray[np.float64], LinearInfo]:
    """Solve ``A x = rhs`` for a stencil-form M-matrix (see :mod:`hjbplan.solvers.linalg`).

    Parameters
    ----------
    shape : tuple of int
        Grid shape (n axes, C order).
    free : bool ndarray, shape ``shape``
        The unknowns are ``np.flatnonzero(free)`` in that order; ``m`` of them.
    diag : float ndarray, shape (m,)
        Diagonal, > 0.
    W : float ndarray, shape (m, 2n)
        Neighbour weights >= 0; column ``2*ax`` is ``node - e_ax``, ``2*ax + 1`` is ``node + e_ax``.
    col : int ndarray, shape (m, 2n)
        Unknown index of each neighbour, -1 when it is not an unknown (boundary; already in rhs).
    rhs : float ndarray, shape (m,)
        Right-hand side.
    initial : float ndarray, shape (m,), optional
        Initial guess (a warm start in policy iteration). Default 0.
    tol : float
        Target relative residual ``||rhs − A x||₂ / ||rhs||₂`` (float64, whatever the
        preconditioner's precision).
    max_iter : int
        Maximum outer (Krylov) iterations.
    symmetric : bool, optional
        Whether ``A`` is symmetric (CG) or not (BiCGStab). Detected from ``W`` when omitted.
    hierarchy : Hierarchy, optional
        ``info.hierarchy`` of an earlier solve on the same free pattern, to skip setup.
    reuse : {"all", "values"}
        With ``hierarchy``: keep its coarse levels as they are (``"all"``, no setup; the fine
        level always uses the new operator) or recompute them on its aggregates (``"values"``).
    throw : bool
        Raise :class:`~hjbplan.solvers.linalg.LinearSolveError` when the tolerance is not
        reached (default); with ``False`` return the last iterate and report it in ``info.status``.
    check : bool
        Validate the inputs (one pass over each array). Callers that built the stencil
        themselves may pass ``False``.
    preconditioner : LaplacePreconditioner, optional
        Nonsymmetric operators only: try BiCGStab preconditioned by it first (no setup; up to
        :data:`LAPLACE_MAX_ITER` iterations), and build or refresh ``hierarchy`` only when that
        does not converge. For operators close to a multiple of the Laplacian (policy
        evaluation at σ² ≫ δ).
    work : dict, optional
        Keeps BiCGStab's work vectors between calls on systems of the same size (the caller
        holds it; policy iteration passes one per solve).
    minimise : {"residual", "energy"}
        Symmetric operators: flexible conjugate residuals (default; each step minimises
        ``‖rhs − A x‖₂``, what ``tol`` bounds) or flexible CG (each step minimises the A-norm
        of the error: for a loosely solved start of another iteration, whose smooth error it
        leaves smaller). ``info.method`` says which (``"cr+mg"``, ``"cg+mg"``).

    Returns
    -------
    x : float ndarray, shape (m,)
        Solution on the free nodes.
    info : LinearInfo
        Iterations, residual history, status, timings and the reusable hierarchy.

    Examples
    --------
    >>> import numpy as np
    >>> free = np.ones((1, 3), bool)
    >>> col = np.array([[-1, -1, -1, 1], [-1, -1, 0, 2], [-1, -1, 1, -1]])
    >>> x, info = solve_stencil((1, 3), free, np.full(3, 2.0), np.ones((3, 4)), col,
    ...                         np.array([1.0, 0.0, 1.0]))
    >>> np.round(x, 12)
    array([1., 1., 1.])
    >>> info.converged
    True
    """
    t0 = time.perf_counter()
    shape, free, diag, W, col = validate_stencil(shape, free, diag, W, col, check)
    m = diag.shape[0]
    b = as_vector("rhs", rhs, m)
    x_init = None if initial is None else as_vector("initial", initial, m)
    x = np.zeros(m) if x_init is None else x_init.copy()
    if not (isinstance(tol, (int, float)) and tol > 0):
        raise ValueError(f"tol must be a number > 0, got {repr(tol)[:80]}")
    if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 1):
        raise ValueError(f"max_iter must be an integer >= 1, got {repr(max_iter)[:80]}")
    max_iter = int(max_iter)
    if reuse not in ("all", "values"):
        raise ValueError(f"reuse must be 'all' or 'values', got {repr(reuse)[:80]}")
    if minimise not in ("residual", "energy"):
        raise ValueError(f"minimise must be 'residual' or 'energy', got {repr(minimise)[:80]}")
    if hierarchy is not None and (not isinstance(hierarchy, Hierarchy) or hierarchy.m != m
                                  or hierarchy.shape != shape):
        raise ValueError(
            "hierarchy was built for another problem (different shape or free nodes); "
            "pass hierarchy=None to build a new one"
        )
    bnorm = float(np.linalg.norm(b))
    lead_it, lead_res = 0, []  # a Laplace-preconditioned attempt that handed over
    moved = False  # ... and whether x is its iterate now (else x still holds `initial`, or 0)

    def finish(x, status, iterations, res, method, backend, h, t_setup, t_solve, message=""):
        iterations += lead_it
        res = lead_res + list(res)
        msg = message or failure_message(status, res[-1], tol, iterations)
        info = LinearInfo(method, iterations, tuple(float(v) for v in res), status, backend, h,
                          t_setup, t_solve, float(tol), msg)
        if throw and status is not Status.CONVERGED:
            raise LinearSolveError(f"solve_stencil: {msg}", info, x)
        return x, info

    if m == 0 or bnorm == 0.0:
        return finish(np.zeros(m), Status.CONVERGED, 0, [0.0], "trivial", "none", hierarchy,
                      time.perf_counter() - t0, 0.0)
    symmetric = _is_symmetric(W, col) if symmetric is None else bool(symmetric)

    if not linalg.numba_available():
        x, info = linalg.solve_amg(linalg.stencil_csr(diag, W, col), b, initial=x, tol=tol,
                                   max_iter=max_iter, symmetric=symmetric,
                                   hierarchy=getattr(hierarchy, "pyamg_solver", None),
                                   why="numba is not installed")
        h = None
        if info.backend == "pyamg":
            h = Hierarchy(shape=shape, m=m, backend="pyamg", setup_time=info.setup_time,
                          pyamg_solver=info.hierarchy, symmetric=symmetric)
        return finish(x, info.status, info.iterations, list(info.residuals), info.method,
                      info.backend, h, time.perf_counter() - t0 - info.solve_time, info.solve_time,
                      info.message)

    K = linalg.kernels()
    # 1 / diag only where a stencil-form sweep needs it (not on the red–black grid path)
    fine = (diag, W, hierarchy_module.compact_col(col, hierarchy), None if symmetric else 1.0 / diag)
    if preconditioner is not None and not symmetric:
        if preconditioner.m != m:
            raise ValueError(f"preconditioner was built for {preconditioner.m} unknowns, not {m}")
        x1, lres = x.copy(), []
        t1 = time.perf_counter()
        status, it = cycle.bicgstab(K, preconditioner, fine, b, x1, tol,
                                    min(max_iter, LAPLACE_MAX_ITER), bnorm, lres, work)
        if status is Status.CONVERGED or (status is Status.STAGNATED
                                          and min(lres) <= LAPLACE_ROUNDOFF):
            # converged, or stalled at the attainable accuracy (no other cycle goes below it)
            return finish(x1, status, it, lres, "bicgstab+laplace-mg", "numba", hierarchy,
                          t1 - t0, time.perf_counter() - t1)
        if lres[-1] < lres[0]:  # keep the progress; the operator's own hierarchy goes on
            x = x1
            moved = True
        lead_it, lead_res = it, lres
        max_iter = max(1, max_iter - it)
    old = hierarchy if (hierarchy is not None and hierarchy.backend == "numba") else None
    h = None
    if not symmetric and reuse == "values" and old is not None and old.kept is not None:
        # the refresh on the kept Galerkin pattern first: where it takes, every link carries
        # weight both ways now, so the σ ≈ 0 paths below (for mostly one-way links) are not
        # checked (a pass over the operator, ~5 ms at 1024²)
        h = hierarchy_build(shape, free, diag, W, col, symmetric, old.aggs, fine[2], old=old)
    if not symmetric and not (h is not None and h.kept is old.kept):
        out = _advection_paths(K, fine, b, x, initial, tol, max_iter, bnorm)
        if out is not None:
            x1, status, it, res, method, t1 = out
            if status is Status.CONVERGED:
                return finish(x1, status, it, res, method, "numba", hierarchy, t1 - t0,
                              time.perf_counter() - t1)

    if h is None:  # (not refreshed above)
        h = old if (old is not None and reuse == "all") else hierarchy_build(
            shape, free, diag, W, col, symmetric, getattr(old, "aggs", None), fine[2], old=old)
    if h.symmetric != symmetric or h.col_src is not col:
        # (a kept Galerkin pattern belongs to the col it was built on: not carried over)
        h = Hierarchy(**{**h.__dict__, "symmetric": symmetric, "col32": fine[2], "col_src": col,
                         "kept": h.kept if h.col_src is col else None})
    rb = grid.red_black_fine(K, shape, free, diag, W, fine[2], h.aggs[0]) if (
        symmetric and h.levels) else None
    t1 = time.perf_counter()
    res: list[float] = []
    if rb is not None:  # the unit 5-point Laplacian: the finest level on its red–black grid
        hc, rbc = grid.red_black_coarse(K, h, rb, shape, free) or (h, rb)
        xg = rbc.scatter(x, K)
        status, it = cycle.fcr(K, hc, rbc, rbc.scatter(b, K), xg, tol, max_iter, bnorm, res,
                               minimise=minimise)
        x = rb.gather(xg, K)
        method = _SYMMETRIC_METHOD[minimise]
        h = replace(h, grid_form=(hc, rbc))
    elif symmetric:
        fine = fine[:3] + (1.0 / diag,)
        status, it = cycle.fcr(K, h, fine, b, x, tol, max_iter, bnorm, res, minimise=minimise)
        method = _SYMMETRIC_METHOD[minimise]
    else:
        pre = lambda r, z, y: cycle.precondition(K, h, fine, r, z, y)  # noqa: E731
        # BiCGStab's start, for the hand-over below: `initial` itself (None: 0), copied only
        # where the Laplace-preconditioned attempt moved x
        x0 = x_init
        if moved:
            (x0,) = cycle._work_vectors(b, work, ("x0",))
            x0[:] = x
        status, it = cycle.bicgstab(K, pre, fine, b, x, tol, max_iter, bnorm, res, work)
        method = "bicgstab+mg"
        if (status is not Status.CONVERGED and it < max_iter
                and (res[-1] > cycle.DIVERGENCE * min(res) or min(res) > RESCUE_FAR * tol)):
            # BiCGStab diverged, or stalled far above its tolerance (its short recurrences assume
            # a fixed preconditioner; the K-cycle is not one): flexible GMRES goes on from the
            # better of its start and its last iterate, with the preconditioner applications
            # left (two per iteration). A BiCGStab that only wandered near its tolerance is
            # returned as it is (policy iteration takes such an evaluation as progress: 4096²
            # maze, σ = 0.5, FGMRES finishing two of them, 1.4× and 2.2× above their
            # tolerance, cost one more fine evaluation, 94 → 121 s)
            if not res[-1] < res[0]:
                x[:] = 0.0 if x0 is None else x0
            more: list[float] = []
            status, it2 = cycle.fgmres(K, pre, fine, b, x, tol, 2 * (max_iter - it), bnorm, more,
                                       work)
            res += more[1:]
            it += it2
            method = "bicgstab+mg, then fgmres+mg"  # iterations: BiCGStab's + FGMRES's
    return finish(x, status, it, res, method, "numba", h, t1 - t0, time.perf_counter() - t1)


class LaplacePreconditioner:
    """z = M r, one K-cycle of the multigrid of a symmetric operator L (the harmonic system of
    the same grid), as the preconditioner of nonsymmetric systems A close to a multiple of L.

    A policy-evaluation system at σ² ≫ δ is σ²/2 times the Laplacian plus the advective weights
    δ·u^± and the discount, a relative perturbation ~2δ/σ²: BiCGStab preconditioned by the
    Laplacian's cycle converges in as few iterations as with A's own hierarchy (1020² maze,
    σ = 50: 3–6 per evaluation against 3–7; σ = 10⁶: 4–6 against 3–8), with no setup per
    evaluation and the cheaper cycle of the red–black grid levels (docs/architecture.md).

    ``hierarchy``: L's hierarchy from its own solve (``info.hierarchy``), or None to build it.
    The arrays of L are read here and not kept where L is the unit 2-D Laplacian (its
    red–black grid form needs none of them).
    """

    def __init__(self, shape, free, diag, W, col, hierarchy: Hierarchy | None = None):
        K = linalg.kernels()
        shape, free, diag, W, col = validate_stencil(shape, free, diag, W, col, False)
        h = hierarchy
        if h is None or h.backend != "numba" or h.m != diag.shape[0]:
            h = hierarchy_build(shape, free, diag, W, col, True)
        col32 = hierarchy_module.compact_col(col, h)
        self.K, self.m = K, int(diag.shape[0])
        rb = grid.red_black_fine(K, shape, free, diag, W, col32, h.aggs[0]) if h.levels else None
        if rb is not None:
            self._grid(*(grid.red_black_coarse(K, h, rb, shape, free) or (h, rb)))
        else:
            self.fine = (diag, W, col32, 1.0 / diag)
            self.h = h

    @classmethod
    def from_grid_form(cls, hierarchy: Hierarchy | None) -> LaplacePreconditioner | None:
        """The preconditioner on the red–black grid form that L's own solve ran on and kept
        (``hierarchy.grid_form``: nothing is built), or None where there is none."""
        form = None if hierarchy is None else hierarchy.grid_form  # set on the numba path only
        if form is None:
            return None
        self = cls.__new__(cls)
        self.K, self.m = linalg.kernels(), int(hierarchy.m)
        self._grid(*form)
        return self

    def _grid(self, h: Hierarchy, rb) -> None:
        # the levels on their box grids need none of their CSR/ELL form (~35 B per fine cell)
        self.h = Hierarchy(**{**h.__dict__, "grid_form": None, "levels": tuple(
            lv if lv.grid is None else replace(
                lv, indices=np.empty(0, lv.indices.dtype), data=np.empty(0, lv.data.dtype),
                ell=None, over=None)
            for lv in h.levels)})
        self.fine = rb
        self._r, self._z = np.zeros(rb.size), np.zeros(rb.size)

    def __call__(self, r, z, y=None) -> bool:
        """z = M r (z overwritten); never fills ``y`` (returns False: the caller multiplies by
        its own operator)."""
        if isinstance(self.fine, grid.RedBlackFine):
            pos = self.fine.pos  # int32 (grid.red_black_fine)
            rmax = self.K.scatter_absmax(pos, r, self._r)
            # no y: the fine sweep skips the Laplacian product (BiCGStab multiplies by A)
            cycle.precondition(self.K, self.h, self.fine, self._r, self._z, None, rmax)
            self.K.gather(pos, self._z, z)
        else:
            cycle.precondition(self.K, self.h, self.fine, r, z)
        return False


def hierarchy_build(shape, free, diag, W, col, symmetric, aggs=None, col32=None,
                    old=None) -> Hierarchy:
    return hierarchy_module.build(shape, free, diag, W, col, symmetric, aggs=aggs, col32=col32,
                                  old=old)


def _advection_paths(K, fine, b, x, initial, tol, max_iter, bnorm):
    """σ ≈ 0: an exact ordered substitution (acyclic links) or BiCGStab + upwind-ordered GS.

    Returns ``(x, status, iterations, residuals, method, t_start)`` or None when neither applies.
    """
    diag, W, col, invdiag = fine
    m = diag.shape[0]
    two_cycle = K.stencil_has_two_cycle(W, col)
    if two_cycle and K.stencil_two_way_fraction(W, col) >= 0.5:
        return None
    indptr, indices, data = K.stencil_to_csr(diag, W, col)
    t1 = time.perf_counter()
    r = np.empty(m)
    if not two_cycle:
        order, count = K.topological_order(indptr, indices, data, m)
        if count == m:
            xs = x.copy()
            res = [np.sqrt(K.stencil_residual_norm(diag, W, col, xs, b, r)) / bnorm]
            for it in range(1, min(max_iter, 5) + 1):
                K.ordered_substitution(indptr, indices, data, invdiag, order, xs, b)
                res.append(np.sqrt(K.stencil_residual_norm(diag, W, col, xs, b, r)) / bnorm)
                if res[-1] <= tol:
                    return xs, Status.CONVERGED, it, res, "ordered-substitution", t1
    if K.stencil_two_way_fraction(W, col) >= 0.5:
        return None
    order = K.upwind_order(indptr, indices, data, m)

    def sweep(r, z, y):
        K.ordered_sweep_zero(indptr, indices, data, invdiag, order, z, r)
        return False

    xs = x.copy()
    res: list[float] = []
    status, it = cycle.bicgstab(K, sweep, fine, b, xs, tol, max_iter, bnorm, res)
    return xs, status, it, res, "bicgstab+upwind-gs", t1


def precompile() -> float:
    """Compile (or load from numba's cache) every kernel on a tiny problem; return seconds.

    Benchmarks call this first so that compile time is reported separately from solve time.
    Returns 0.0 when numba is not installed.
    """
    if not linalg.numba_available():
        return 0.0
    t0 = time.perf_counter()
    # large enough for two coarse CSR levels (every level kernel), with read-only free and col
    # as a Stencil hands them over (numba compiles a read-only array type separately)
    shape = (90, 90)
    free = np.ones(shape, bool)
    free[45, 1:70] = False
    col = _grid_col(shape, free)
    free.setflags(write=False)
    col.setflags(write=False)
    m = col.shape[0]
    W = np.where(col >= 0, 1.0, 0.0)
    b = np.where(col < 0, 1.0, 0.0).sum(1)
    diag = np.full(m, 4.0)
    solve_stencil(shape, free, diag, W, col, b, symmetric=True, throw=False)
    _refreshed(shape, free, diag, W, col, b)
    Wup = W.copy()
    Wup[:, 1::2] = 0.0
    solve_stencil(shape, free, diag, Wup, col, b, symmetric=False, throw=False)
    Wup[:5, 1] = 1.0
    solve_stencil(shape, free, diag, Wup, col, b, symmetric=False, throw=False)
    # the stencil kernels' entry point for widths other than 4 (_mg_fine_kernels.by_width)
    shape = (14, 14, 14)
    free = np.ones(shape, bool)
    col = _grid_col(shape, free)
    free.setflags(write=False)
    col.setflags(write=False)
    W = np.where(col >= 0, 1.0, 0.0)
    b = np.where(col < 0, 1.0, 0.0).sum(1)
    diag = np.full(col.shape[0], 6.0)
    solve_stencil(shape, free, diag, W, col, b, symmetric=True, throw=False)
    _refreshed(shape, free, diag, W, col, b)
    return time.perf_counter() - t0


def _refreshed(shape, free, diag, W, col, b) -> None:
    """A nonsymmetric solve, then one on its hierarchy refreshed for new weights (the kernels of
    the kept Galerkin pattern: :func:`.hierarchy.build` with ``old=``)."""
    _, info = solve_stencil(shape, free, diag * 1.1, W, col, b, symmetric=False, throw=False)
    solve_stencil(shape, free, diag * 1.2, W, col, b, symmetric=False, throw=False,
                  hierarchy=info.hierarchy, reuse="values")


def _grid_col(shape, free) -> NDArray[np.int64]:
    """The ``col`` array of the 2n-point stencil on ``free`` (used by :func:`precompile`)."""
    free_flat = np.flatnonzero(free)
    m = free_flat.size
    nd = len(shape)
    idx = np.full(int(np.prod(shape)), -1, np.int64)
    idx[free_flat] = np.arange(m)
    coords = np.array(np.unravel_index(free_flat, shape)).T
    col = np.full((m, 2 * nd), -1, np.int64)
    for ax in range(nd):
        for s, c_ in ((-1, 2 * ax), (1, 2 * ax + 1)):
            c = coords.copy()
            c[:, ax] += s
            ok = (c[:, ax] >= 0) & (c[:, ax] < shape[ax])
            col[np.flatnonzero(ok), c_] = idx[np.ravel_multi_index(tuple(c[ok].T), shape)]
    return col
