"""Fast solver for the planners' linear systems in *stencil form*.

Every planner reduces to sparse M-matrix systems on the free nodes of the grid: the harmonic
(Laplace) system, and one policy-evaluation system per policy-iteration step of the HJB planner
(eq. 7–8 of the paper, the Kushner–Dupuis chain). They share one layout, the **stencil form**:

``shape``
    n-D grid shape (C order; the last axis cycles fastest).
``free``
    bool array of ``shape``; the unknowns are the free nodes in C order,
    ``free_flat = np.flatnonzero(free)``, ``m = len(free_flat)``.
``diag``
    float ``(m,)``, > 0.
``W``
    float ``(m, 2n)``, >= 0: weight of neighbour ``d``; column ``2*ax`` is ``node - e_ax``,
    column ``2*ax + 1`` is ``node + e_ax`` (axis order).
``nbcol``
    int ``(m, 2n)``: index (0..m-1) of that neighbour among the unknowns, or -1 when it is not an
    unknown (its contribution is already in the right-hand side). Periodic axes appear as
    wrap-around neighbours. A neighbour is never the row itself (reflecting walls are folded into
    ``diag`` by the caller).

and the operator is ``(A x)_i = diag_i x_i - sum_d W[i, d] x[nbcol[i, d]]`` (terms with
``nbcol == -1`` skipped).

Algorithm (numba backend)
-------------------------
* **σ = 0 shortcut.** When no link carries weight in both directions the dependency graph may be
  acyclic (pure upwind advection); a Kahn topological order is tried and, if it covers every
  unknown, one Gauss–Seidel sweep in that order is an exact forward substitution.
* **Advection-dominated operators** (most weighted links one-way, σ ≈ 0 with cycles): BiCGStab
  preconditioned by one Gauss–Seidel sweep in an approximate upwind order (Kahn's order after
  dropping the weaker direction of each two-way link); falls through to multigrid if it stalls.
* **Multigrid.** Aggregation multigrid on geometric boxes: level ℓ+1 groups the nodes of level ℓ
  by the 2×…×2 box of their (halved) grid coordinates, **split into connected pieces** of the
  matrix graph, so an aggregate never straddles a thin wall (which is what makes plain geometric
  multigrid fail on mazes). Interpolation is piecewise constant on the aggregates (operator
  dependent through the connectivity split) and the coarse operators are Galerkin,
  ``A_c = Pᵀ A P`` — for these stencils they stay (2n+1)-point-like, so setup is one cheap pass per
  level. The smoother is one forward Gauss–Seidel sweep before and one backward sweep after the
  coarse correction (the V-cycle is a symmetric preconditioner); the coarsest level (≤ 1500
  unknowns) is solved by sparse LU.
* **Krylov.** Preconditioned CG for symmetric operators, right-preconditioned BiCGStab otherwise.

Without numba the solve falls back to pyamg (Ruge–Stuben + CG/GMRES) and says so in
:attr:`SolveInfo.message`; without pyamg too, to a sparse direct solve.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from hjbplan.result import Status

try:  # numba is an optional extra
    from hjbplan.solvers import _mg_kernels as _K

    _HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised by monkeypatching in the tests
    _K = None
    _HAVE_NUMBA = False

__all__ = [
    "Hierarchy",
    "SolveInfo",
    "LinearSolveError",
    "solve_stencil",
    "setup_hierarchy",
    "stencil_matrix",
    "numba_available",
    "precompile",
]

_COARSE_SIZE = 1500  # solve directly below this many unknowns
_MAX_LEVELS = 40
_SMOOTH_LEVELS = 99


class LinearSolveError(RuntimeError):
    """:func:`solve_stencil` did not reach its tolerance. ``err.info`` holds the partial result."""

    def __init__(self, message: str, info: SolveInfo, x: NDArray[np.float64]):
        super().__init__(message)
        self.info = info
        self.x = x


@dataclass(frozen=True, eq=False)
class _Level:
    indptr: NDArray[np.int64]
    indices: NDArray[np.int32]
    data: NDArray[np.float64]
    diag: NDArray[np.float64]
    invdiag: NDArray[np.float64]
    # aggregate (node of the next coarser level) of each node; None on the coarsest level
    agg: NDArray[np.int32] | None = None
    work_x: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]
    work_b: NDArray[np.float64] = field(default=None)  # type: ignore[assignment]

    @property
    def n(self) -> int:
        return int(self.indptr.shape[0] - 1)

    @property
    def nbytes(self) -> int:
        arrs = [self.indptr, self.indices, self.data, self.diag, self.invdiag, self.agg,
                self.work_x, self.work_b]
        return int(sum(a.nbytes for a in arrs if a is not None))


@dataclass(frozen=True, eq=False)
class Hierarchy:
    """A multigrid hierarchy for one free-node pattern; reusable across solves.

    Pass ``info.hierarchy`` back into :func:`solve_stencil` (``hierarchy=``) when the operator
    changed only a little (policy iteration): with ``reuse="all"`` the coarse levels are kept and
    only the fine operator is new (no setup at all), with ``reuse="values"`` the aggregates are
    kept and the prolongators and Galerkin operators are recomputed from the new matrix.

    Attributes
    ----------
    shape : tuple of int
        Grid shape it was built for.
    m : int
        Number of unknowns (free nodes).
    backend : {"numba", "pyamg", "direct"}
        Which implementation built it.
    setup_time : float
        Seconds spent building it (s).
    """

    shape: tuple[int, ...]
    m: int
    backend: str
    setup_time: float
    levels: tuple[_Level, ...] = ()
    coarse_lu: Any = None
    pyamg_solver: Any = None
    symmetric: bool = True

    @property
    def n_levels(self) -> int:
        """Number of levels (1 for the non-multigrid backends)."""
        if self.backend == "pyamg":
            return len(self.pyamg_solver.levels)
        return max(len(self.levels), 1)

    @property
    def level_sizes(self) -> tuple[int, ...]:
        """Unknowns per level, finest first."""
        if self.backend == "pyamg":
            return tuple(int(lv.A.shape[0]) for lv in self.pyamg_solver.levels)
        return tuple(lv.n for lv in self.levels)

    @property
    def operator_complexity(self) -> float:
        """Total stored nonzeros of all levels over those of the finest."""
        if self.backend == "pyamg":
            return float(self.pyamg_solver.operator_complexity())
        if not self.levels:
            return 1.0
        return float(sum(lv.indptr[-1] for lv in self.levels) / self.levels[0].indptr[-1])

    @property
    def nbytes(self) -> int:
        """Bytes held by the hierarchy's arrays (coarse LU factors not counted)."""
        return int(sum(lv.nbytes for lv in self.levels))


@dataclass(frozen=True, eq=False)
class SolveInfo:
    """What :func:`solve_stencil` reports besides the solution.

    Attributes
    ----------
    iterations : int
        Outer iterations (CG or BiCGStab steps; 1 for the ordered substitution).
    residuals : tuple of float
        Relative residual ``||b - A x||₂ / ||b||₂`` after each iteration, the initial one first.
    status : Status
        ``CONVERGED``, ``MAX_ITERATIONS`` or ``STAGNATED`` (Krylov breakdown / no progress).
    method : str
        ``"cg+mg"``, ``"bicgstab+mg"``, ``"ordered-substitution"``, ``"pyamg-…"`` or ``"direct"``.
    backend : str
        ``"numba"``, ``"pyamg"`` or ``"direct"``.
    hierarchy : Hierarchy or None
        Reusable setup (``None`` for the ordered substitution and the direct solve).
    setup_time, solve_time : float
        Seconds (s) in setup (validation, matrix conversion, hierarchy) and in iterations.
    tol : float
        The requested relative residual.
    message : str
        Status in words, including why a fallback backend was used.
    """

    iterations: int
    residuals: tuple[float, ...]
    status: Status
    method: str
    backend: str
    hierarchy: Hierarchy | None
    setup_time: float
    solve_time: float
    tol: float
    message: str = ""

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def residual(self) -> float:
        """Final relative residual."""
        return self.residuals[-1] if self.residuals else float("nan")

    @property
    def convergence_factor(self) -> float:
        """Geometric-mean residual reduction per iteration."""
        r = [v for v in self.residuals if v > 0]
        if len(r) < 2 or self.iterations == 0:
            return 0.0
        return float((r[-1] / r[0]) ** (1.0 / (len(r) - 1)))


# ----------------------------------------------------------------------------- public helpers
def numba_available() -> bool:
    """True when the numba kernels can be used (numba installed)."""
    return _HAVE_NUMBA


def precompile() -> float:
    """Compile (or load from numba's cache) every kernel on a tiny problem; return seconds.

    Benchmarks call this first so that compile time is reported separately from solve time.
    Returns 0.0 when numba is not installed.
    """
    if not _HAVE_NUMBA:
        return 0.0
    t0 = time.perf_counter()
    shape = (12, 12)
    free = np.ones(shape, bool)
    free[5, 1:9] = False
    diag, W, nbcol = _laplace_stencil(shape, free)
    b = np.ones(diag.shape[0])
    for d, sym in ((diag, True), (diag * 1.1, False)):
        fine = _fine_level(d, W, nbcol)
        h = _build_numba(shape, free, fine, sym, coarse_size=8)
        h = _build_numba(shape, free, fine, sym, aggs=[lv.agg for lv in h.levels[:-1]],
                         coarse_size=8)
        if sym:
            _pcg(h, fine, b, np.zeros_like(b), 1e-10, 50, 1.0, [])
        else:
            _bicgstab(lambda r, z, h=h, f=fine: _vcycle(h, f, r, z), fine, b, np.zeros_like(b),
                      1e-10, 50,
                      1.0, [])
    _K.stencil_two_way_fraction(W, nbcol)
    order = _K.upwind_order(fine.indptr, fine.indices, fine.data, fine.n)
    _K.ordered_sweep_zero(fine.indptr, fine.indices, fine.data, fine.invdiag, order, b.copy(), b)
    _is_symmetric(W, nbcol)
    Wup = W.copy()
    Wup[:, 1::2] = 0.0
    solve_stencil(shape, free, diag, Wup, nbcol, b, symmetric=False)
    return time.perf_counter() - t0


def _laplace_stencil(shape, free):
    """Tiny 2n-point Laplace stencil (used by :func:`precompile` only)."""
    free_flat = np.flatnonzero(free)
    m = free_flat.size
    nd = len(shape)
    idx = np.full(int(np.prod(shape)), -1, np.int64)
    idx[free_flat] = np.arange(m)
    coords = np.array(np.unravel_index(free_flat, shape)).T
    nbcol = np.full((m, 2 * nd), -1, np.int64)
    for ax in range(nd):
        for s, col in ((-1, 2 * ax), (1, 2 * ax + 1)):
            c = coords.copy()
            c[:, ax] += s
            ok = (c[:, ax] >= 0) & (c[:, ax] < shape[ax])
            flat = np.ravel_multi_index(tuple(c[ok].T), shape)
            nbcol[np.flatnonzero(ok), col] = idx[flat]
    return np.full(m, 2.0 * nd), np.ones((m, 2 * nd)), nbcol


def stencil_matrix(
    shape: tuple[int, ...],
    free: ArrayLike,
    diag: ArrayLike,
    W: ArrayLike,
    nbcol: ArrayLike,
) -> sp.csr_matrix:
    """The operator of the stencil form as a SciPy CSR matrix ``(m, m)``.

    ``A[i, i] = diag[i]``, ``A[i, nbcol[i, d]] -= W[i, d]`` for ``nbcol[i, d] >= 0`` (repeated
    neighbours, e.g. a periodic axis of length 2, are summed).

    Examples
    --------
    >>> import numpy as np
    >>> free = np.ones((1, 3), bool)
    >>> nb = np.array([[-1, -1, -1, 1], [-1, -1, 0, 2], [-1, -1, 1, -1]])
    >>> A = stencil_matrix((1, 3), free, np.full(3, 2.0), np.ones((3, 4)), nb)
    >>> A.toarray()
    array([[ 2., -1.,  0.],
           [-1.,  2., -1.],
           [ 0., -1.,  2.]])
    """
    shape, free, diag, W, nbcol = _validate_operator(shape, free, diag, W, nbcol)
    m = diag.shape[0]
    rows = np.repeat(np.arange(m), W.shape[1])
    cols = nbcol.ravel()
    keep = cols >= 0
    r = np.concatenate([np.arange(m), rows[keep]])
    c = np.concatenate([np.arange(m), cols[keep]])
    v = np.concatenate([diag, -W.ravel()[keep]])
    return sp.csr_matrix(sp.coo_matrix((v, (r, c)), shape=(m, m)))


# ----------------------------------------------------------------------------- validation
def _validate_operator(shape, free, diag, W, nbcol, check: bool = True):
    try:
        shape = tuple(int(s) for s in shape)
    except TypeError:
        raise ValueError(f"shape must be a tuple of ints, got {shape!r}") from None
    if len(shape) == 0 or any(s < 1 for s in shape):
        raise ValueError(f"shape must have at least one axis and positive sizes, got {shape}")
    free = np.asarray(free)
    if free.shape != shape or free.dtype != bool:
        raise ValueError(
            f"free must be a bool array of shape {shape}, got dtype {free.dtype} shape {free.shape}"
        )
    nd = len(shape)
    diag = np.ascontiguousarray(diag, dtype=np.float64)
    W = np.ascontiguousarray(W, dtype=np.float64)
    nbcol_in = np.asarray(nbcol)
    if not np.issubdtype(nbcol_in.dtype, np.integer):
        raise ValueError(f"nbcol must be an integer array, got dtype {nbcol_in.dtype}")
    nbcol = np.ascontiguousarray(nbcol_in, dtype=np.int64)
    if check:
        m = int(np.count_nonzero(free))
    else:
        m = diag.shape[0]
    if diag.shape != (m,):
        raise ValueError(f"diag must have shape ({m},) (one entry per free node), got {diag.shape}")
    if W.shape != (m, 2 * nd) or nbcol.shape != (m, 2 * nd):
        raise ValueError(
            f"W and nbcol must have shape ({m}, {2 * nd}) (free nodes x 2n neighbours), "
            f"got {W.shape} and {nbcol.shape}"
        )
    if check and m and _HAVE_NUMBA:
        code = _K.validate_stencil(diag, W, nbcol)
        if code:
            raise ValueError(_INVALID[code].format(m_1=m - 1))
    elif check and m:
        if not np.all(diag > 0) or not np.all(np.isfinite(diag)):
            raise ValueError("diag must be finite and > 0 on every free node")
        if not (W.min() >= 0) or not np.all(np.isfinite(W)):
            raise ValueError("W must be finite and >= 0 (the operator is an M-matrix)")
        if nbcol.min() < -1 or nbcol.max() >= m:
            raise ValueError(f"nbcol entries must lie in -1..{m - 1} (-1 = not an unknown)")
        if np.any(nbcol == np.arange(m)[:, None]):
            raise ValueError(
                "nbcol points a row at itself; fold self-links (reflecting walls) into diag "
                "and give nbcol = -1, W = 0 there"
            )
    return shape, free, diag, W, nbcol


_INVALID = {
    1: "diag must be finite and > 0 on every free node",
    2: "W must be finite and >= 0 (the operator is an M-matrix)",
    3: "nbcol entries must lie in -1..{m_1} (-1 = not an unknown)",
    4: "nbcol points a row at itself; fold self-links (reflecting walls) into diag and give "
    "nbcol = -1, W = 0 there",
}


def _vector(name, v, m):
    v = np.ascontiguousarray(v, dtype=np.float64)
    if v.shape != (m,):
        raise ValueError(f"{name} must have shape ({m},) (one entry per free node), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite")
    return v


# ----------------------------------------------------------------------------- setup
def _make_level(indptr, indices, data, diag=None) -> _Level:
    if diag is None:
        diag = _K.extract_diag(indptr, indices, data)
    n = indptr.shape[0] - 1
    with np.errstate(divide="ignore"):
        invdiag = np.where(diag != 0, 1.0 / np.where(diag != 0, diag, 1.0), 0.0)
    return _Level(indptr, indices, data, diag, invdiag,
                  work_x=np.zeros(n), work_b=np.zeros(n))


def _fine_level(diag, W, nbcol) -> _Level:
    indptr, indices, data = _K.stencil_to_csr(diag, W, nbcol)
    return _make_level(indptr, indices, data, diag)


def _coarsen(lv: _Level, agg, nc):
    cp, cj, cx, cd = _K.galerkin_aggregate(lv.indptr, lv.indices, lv.data, agg, nc)
    fine = _Level(lv.indptr, lv.indices, lv.data, lv.diag, lv.invdiag, agg, lv.work_x, lv.work_b)
    return fine, _make_level(cp, cj, cx, cd)


def _coarse_factor(lv: _Level):
    A = sp.csr_matrix((lv.data, lv.indices, lv.indptr), shape=(lv.n, lv.n)).tocsc()
    try:
        return spla.splu(A)
    except RuntimeError as e:  # exactly singular
        raise ValueError(
            "the operator is singular: some connected group of free nodes touches no boundary "
            "node and has no absorption (e.g. a region closed by reflecting walls); give it a "
            f"Dirichlet node or absorption ({e})"
        ) from None


def _build_numba(shape, free, fine: _Level, symmetric: bool, aggs=None,
                 coarse_size: int = _COARSE_SIZE) -> Hierarchy:
    t0 = time.perf_counter()
    coords = None
    if aggs is None:
        coords = np.ascontiguousarray(
            np.array(np.unravel_index(np.flatnonzero(free), shape), dtype=np.int32).T
        )
        cshape = np.array(shape, np.int64)
    levels: list[_Level] = []
    lv = fine
    new_aggs: list[NDArray[np.int32]] = []
    for k in range(_MAX_LEVELS):
        if lv.n <= coarse_size:
            break
        if aggs is not None:
            if k >= len(aggs):
                break
            agg = aggs[k]
            nc = int(agg.max()) + 1 if agg.size else 0
        else:
            cshape = (cshape + 1) // 2
            agg, nc, coords = _K.box_aggregate(lv.indptr, lv.indices, lv.data, coords, cshape)
            if nc > 0.9 * lv.n and lv.n <= 40 * coarse_size:
                break  # coarsening stalled; the direct solve is still cheap here
        fine_lv, lv = _coarsen(lv, agg, nc)
        levels.append(fine_lv)
        new_aggs.append(agg)
    levels.append(lv)
    lu = _coarse_factor(lv)
    return Hierarchy(shape=tuple(shape), m=fine.n, backend="numba",
                     setup_time=time.perf_counter() - t0, levels=tuple(levels), coarse_lu=lu,
                     symmetric=symmetric)


def setup_hierarchy(
    shape: tuple[int, ...],
    free: ArrayLike,
    diag: ArrayLike,
    W: ArrayLike,
    nbcol: ArrayLike,
    *,
    symmetric: bool | None = None,
) -> Hierarchy:
    """Build the multigrid hierarchy for a stencil-form operator without solving.

    Same arguments as :func:`solve_stencil`; returns the object it would put in
    ``info.hierarchy``.
    """
    shape, free, diag, W, nbcol = _validate_operator(shape, free, diag, W, nbcol)
    if symmetric is None:
        symmetric = _is_symmetric(W, nbcol)
    if not _HAVE_NUMBA:
        return _build_pyamg(stencil_matrix(shape, free, diag, W, nbcol), shape, symmetric)
    return _build_numba(shape, free, _fine_level(diag, W, nbcol), symmetric)


def _is_symmetric(W, nbcol) -> bool:
    if _HAVE_NUMBA:
        return bool(_K.stencil_is_symmetric(W, nbcol, 1e-12))
    m, k = W.shape
    for d in range(k):
        j = nbcol[:, d]
        ok = j >= 0
        a = W[ok, d]
        b = W[j[ok], d ^ 1]
        if np.any(np.abs(a - b) > 1e-12 * np.maximum(np.abs(a), np.abs(b))):
            return False
    return True


# ----------------------------------------------------------------------------- cycle
#: Scale of the coarse-grid correction. With piecewise-constant interpolation the Galerkin
#: operator P^T A P of a 2×2 aggregate is twice as stiff as the re-discretised coarse Laplacian,
#: so the plain correction is about half the right size (Braess's over-correction for plain
#: aggregation). Measured on the 1020² scaled paper maze, harmonic, tol 1e-10: 55 PCG
#: iterations with 1.0, 30 with 1.5, 28 with 1.8, 31 with 2.0.
OVERCORRECTION = 1.8


def _vcycle(h: Hierarchy, fine: _Level, r: NDArray[np.float64], z: NDArray[np.float64]) -> None:
    """z = M r, one V(1,1)-cycle (forward GS down, backward GS up) from z = 0."""
    levels = h.levels
    L = len(levels)
    if L == 1:
        z[:] = h.coarse_lu.solve(r)
        return
    bs = [r] + [lv.work_b for lv in levels[1:]]
    xs = [z] + [lv.work_x for lv in levels[1:]]
    for k in range(L - 1):
        lv = fine if k == 0 else levels[k]
        P = levels[k]
        _K.gs_forward_zero(lv.indptr, lv.indices, lv.data, lv.invdiag, xs[k], bs[k])
        _K.residual_restrict_agg(lv.indptr, lv.indices, lv.data, xs[k], bs[k], P.agg, bs[k + 1])
    xs[L - 1][:] = h.coarse_lu.solve(bs[L - 1])
    for k in range(L - 2, -1, -1):
        lv = fine if k == 0 else levels[k]
        P = levels[k]
        _K.prolong_agg(P.agg, xs[k + 1], xs[k], OVERCORRECTION)
        _K.gs_backward(lv.indptr, lv.indices, lv.data, lv.invdiag, xs[k], bs[k], 1)


# ----------------------------------------------------------------------------- Krylov
# All vector updates are fused numba kernels working in place: no temporaries are allocated
# inside the iteration (fresh pages are expensive, and each numpy temporary is a memory pass).
def _pcg(h, fine, b, x, tol, maxiter, bnorm, res):
    A = fine
    r = np.empty_like(b)
    _K.residual(A.indptr, A.indices, A.data, x, b, r)
    res.append(np.sqrt(_K.dot(r, r)) / bnorm)
    if res[-1] <= tol:
        return Status.CONVERGED, 0
    z = np.empty_like(b)
    q = np.empty_like(b)
    _vcycle(h, fine, r, z)
    p = z.copy()
    rz = _K.dot(r, z)
    it = 0
    while it < maxiter:
        it += 1
        pq = _K.matvec_dot(A.indptr, A.indices, A.data, p, q)
        if not pq > 0 or not rz > 0:
            return Status.STAGNATED, it
        alpha = rz / pq
        res.append(np.sqrt(_K.axpy2_norm(x, r, p, q, alpha)) / bnorm)
        if res[-1] <= tol:
            _K.residual(A.indptr, A.indices, A.data, x, b, r)  # guard against drift
            res[-1] = np.sqrt(_K.dot(r, r)) / bnorm
            if res[-1] <= tol:
                return Status.CONVERGED, it
        _vcycle(h, fine, r, z)
        rz_new = _K.dot(r, z)
        beta = rz_new / rz
        rz = rz_new
        _K.xpby(z, beta, p)
    return Status.MAX_ITERATIONS, it


def _bicgstab(precond, fine, b, x, tol, maxiter, bnorm, res):
    A = fine
    r = np.empty_like(b)
    _K.residual(A.indptr, A.indices, A.data, x, b, r)
    res.append(np.sqrt(_K.dot(r, r)) / bnorm)
    if res[-1] <= tol:
        return Status.CONVERGED, 0
    rhat = r.copy()
    p = np.zeros_like(b)
    v = np.zeros_like(b)
    s = np.empty_like(b)
    phat = np.empty_like(b)
    shat = np.empty_like(b)
    t = np.empty_like(b)
    rho = alpha = omega = 1.0
    it = 0
    restarts = 0
    while it < maxiter:
        it += 1
        rho_new = _K.dot(rhat, r)
        if rho_new == 0.0 or omega == 0.0:
            if restarts > 5:
                return Status.STAGNATED, it
            restarts += 1
            rhat[:] = r
            p[:] = 0.0
            v[:] = 0.0
            rho = alpha = omega = 1.0
            rho_new = _K.dot(rhat, r)
        beta = (rho_new / rho) * (alpha / omega)
        _K.bicg_p(r, beta, omega, v, p)
        precond(p, phat)
        _K.matvec(A.indptr, A.indices, A.data, phat, v)
        rv = _K.dot(rhat, v)
        if rv == 0.0:
            return Status.STAGNATED, it
        alpha = rho_new / rv
        snorm = np.sqrt(_K.axpy_to_norm(r, alpha, v, s)) / bnorm
        if snorm <= tol:
            _K.axpy2_norm(x, s, phat, v, alpha)  # x += alpha phat (s is scratch here)
            res.append(snorm)
        else:
            precond(s, shat)
            _K.matvec(A.indptr, A.indices, A.data, shat, t)
            tt = _K.dot(t, t)
            omega = _K.dot(t, s) / tt if tt > 0 else 0.0
            res.append(np.sqrt(_K.bicg_update(x, alpha, phat, omega, shat, s, t, r)) / bnorm)
        rho = rho_new
        if res[-1] <= tol:
            _K.residual(A.indptr, A.indices, A.data, x, b, r)
            res[-1] = np.sqrt(_K.dot(r, r)) / bnorm
            if res[-1] <= tol:
                return Status.CONVERGED, it
    return Status.MAX_ITERATIONS, it


# ----------------------------------------------------------------------------- fallbacks
def _build_pyamg(A, shape, symmetric) -> Hierarchy:
    t0 = time.perf_counter()
    try:
        import pyamg
    except ImportError:
        return Hierarchy(shape=tuple(shape), m=A.shape[0], backend="direct", setup_time=0.0,
                         symmetric=symmetric)
    ml = pyamg.ruge_stuben_solver(A.tocsr())
    return Hierarchy(shape=tuple(shape), m=A.shape[0], backend="pyamg",
                     setup_time=time.perf_counter() - t0, pyamg_solver=ml, symmetric=symmetric)


def _solve_fallback(shape, free, diag, W, nbcol, b, x0, tol, maxiter, symmetric, hierarchy,
                    why):
    t0 = time.perf_counter()
    A = stencil_matrix(shape, free, diag, W, nbcol)
    bnorm = float(np.linalg.norm(b))
    if hierarchy is not None and hierarchy.backend == "pyamg" and hierarchy.m == A.shape[0]:
        h = hierarchy
        h.pyamg_solver.levels[0].A = A
    else:
        h = _build_pyamg(A, shape, symmetric)
    t1 = time.perf_counter()
    if h.backend == "direct":
        x = spla.spsolve(A.tocsc(), b)
        res = (1.0, float(np.linalg.norm(b - A @ x)) / bnorm)
        status = Status.CONVERGED if res[-1] <= tol else Status.STAGNATED
        return x, dict(iterations=1, residuals=res, status=status, method="direct",
                       backend="direct", hierarchy=None, setup_time=t1 - t0,
                       solve_time=time.perf_counter() - t1,
                       message=why + "; pyamg is not installed either, so a sparse direct solve "
                       "was used (install the 'fast' extra: numba)")
    resid: list[float] = []
    accel = "cg" if symmetric else "gmres"
    x = h.pyamg_solver.solve(b, x0=x0, tol=tol, maxiter=maxiter, accel=accel, residuals=resid)
    true = float(np.linalg.norm(b - A @ x)) / bnorm
    rel = [v / bnorm for v in resid] or [true]
    rel[-1] = true
    status = Status.CONVERGED if true <= tol else Status.MAX_ITERATIONS
    return x, dict(iterations=max(len(rel) - 1, 0), residuals=tuple(rel), status=status,
                   method=f"pyamg-rs+{accel}", backend="pyamg", hierarchy=h,
                   setup_time=t1 - t0, solve_time=time.perf_counter() - t1,
                   message=why + "; solved with pyamg (Ruge–Stuben) instead")


# ----------------------------------------------------------------------------- entry point
def solve_stencil(
    shape: tuple[int, ...],
    free: ArrayLike,
    diag: ArrayLike,
    W: ArrayLike,
    nbcol: ArrayLike,
    rhs: ArrayLike,
    *,
    x0: ArrayLike | None = None,
    tol: float = 1e-10,
    maxiter: int = 200,
    symmetric: bool | None = None,
    hierarchy: Hierarchy | None = None,
    reuse: Literal["all", "values"] = "all",
    throw: bool = True,
    check: bool = True,
) -> tuple[NDArray[np.float64], SolveInfo]:
    """Solve ``A x = rhs`` for a stencil-form M-matrix (see the module docstring).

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
    nbcol : int ndarray, shape (m, 2n)
        Unknown index of each neighbour, -1 when it is not an unknown (boundary; already in rhs).
    rhs : float ndarray, shape (m,)
        Right-hand side.
    x0 : float ndarray, shape (m,), optional
        Initial guess (a warm start in policy iteration). Default 0.
    tol : float
        Target relative residual ``||rhs - A x||₂ / ||rhs||₂``.
    maxiter : int
        Maximum outer (Krylov) iterations.
    symmetric : bool, optional
        Whether ``A`` is symmetric (CG) or not (BiCGStab). Detected from ``W`` when omitted.
    hierarchy : Hierarchy, optional
        ``info.hierarchy`` of an earlier solve on the same free pattern, to skip setup.
    reuse : {"all", "values"}
        With ``hierarchy``: keep its coarse levels as they are (``"all"``, no setup; the fine
        level always uses the new operator) or recompute them on its aggregates (``"values"``).
    throw : bool
        Raise :class:`LinearSolveError` when the tolerance is not reached (default); with
        ``False`` return the last iterate and report it in ``info.status``.
    check : bool
        Validate the inputs (one pass over each array). Callers that built the stencil
        themselves may pass ``False``.

    Returns
    -------
    x : float ndarray, shape (m,)
        Solution on the free nodes.
    info : SolveInfo
        Iterations, residual history, status, timings and the reusable hierarchy.

    Examples
    --------
    >>> import numpy as np
    >>> free = np.ones((1, 3), bool)
    >>> nb = np.array([[-1, -1, -1, 1], [-1, -1, 0, 2], [-1, -1, 1, -1]])
    >>> x, info = solve_stencil((1, 3), free, np.full(3, 2.0), np.ones((3, 4)), nb,
    ...                         np.array([1.0, 0.0, 1.0]))
    >>> np.round(x, 12)
    array([1., 1., 1.])
    >>> info.converged
    True
    """
    t0 = time.perf_counter()
    shape, free, diag, W, nbcol = _validate_operator(shape, free, diag, W, nbcol, check)
    m = diag.shape[0]
    b = _vector("rhs", rhs, m)
    x = np.zeros(m) if x0 is None else _vector("x0", x0, m).copy()
    if not (tol > 0):
        raise ValueError(f"tol must be > 0, got {tol}")
    if int(maxiter) < 1:
        raise ValueError(f"maxiter must be >= 1, got {maxiter}")
    maxiter = int(maxiter)
    if reuse not in ("all", "values"):
        raise ValueError(f"reuse must be 'all' or 'values', got {reuse!r}")
    if hierarchy is not None and (not isinstance(hierarchy, Hierarchy) or hierarchy.m != m
                                  or hierarchy.shape != shape):
        raise ValueError(
            "hierarchy was built for another problem (different shape or free nodes); "
            "pass hierarchy=None to build a new one"
        )
    bnorm = float(np.linalg.norm(b))

    def finish(x, status, iterations, res, method, backend, h, t_setup, t_solve, message=""):
        msg = message or status.message
        if status is Status.MAX_ITERATIONS:
            msg = (f"the residual {res[-1]:.3g} did not reach tol={tol:g} in {iterations} "
                   "iterations; raise maxiter or loosen tol")
        elif status is Status.STAGNATED and not message:
            msg = (f"the Krylov iteration broke down at residual {res[-1]:.3g} (tol={tol:g}); "
                   "check that the operator is an M-matrix, or loosen tol")
        info = SolveInfo(iterations=iterations, residuals=tuple(res), status=status,
                         method=method, backend=backend, hierarchy=h, setup_time=t_setup,
                         solve_time=t_solve, tol=float(tol), message=msg)
        if throw and status is not Status.CONVERGED:
            raise LinearSolveError(f"solve_stencil: {msg}", info, x)
        return x, info

    if m == 0 or bnorm == 0.0:
        return finish(np.zeros(m), Status.CONVERGED, 0, [0.0], "trivial", "none", hierarchy,
                      time.perf_counter() - t0, 0.0)

    if symmetric is None:
        symmetric = _is_symmetric(W, nbcol)

    if not _HAVE_NUMBA:
        x, d = _solve_fallback(shape, free, diag, W, nbcol, b, x0, tol, maxiter, symmetric,
                               hierarchy, "numba is not installed")
        d["setup_time"] += time.perf_counter() - t0 - d["setup_time"] - d["solve_time"]
        return finish(x, d.pop("status"), d.pop("iterations"), list(d.pop("residuals")),
                      d.pop("method"), d.pop("backend"), d.pop("hierarchy"), d["setup_time"],
                      d["solve_time"], d["message"])

    fine = _fine_level(diag, W, nbcol)

    # σ = 0: try an exact substitution in topological (upwind) order
    if not symmetric and not _K.stencil_has_two_cycle(W, nbcol):
        order, count = _K.topological_order(fine.indptr, fine.indices, fine.data, m)
        if count == m:
            t1 = time.perf_counter()
            res = [float(np.linalg.norm(_resid(fine, x, b))) / bnorm]
            it = 0
            status = Status.MAX_ITERATIONS
            while it < min(maxiter, 5):
                it += 1
                _K.ordered_substitution(fine.indptr, fine.indices, fine.data, fine.invdiag,
                                        order, x, b)
                res.append(float(np.linalg.norm(_resid(fine, x, b))) / bnorm)
                if res[-1] <= tol:
                    status = Status.CONVERGED
                    break
            if status is Status.CONVERGED:
                return finish(x, status, it, res, "ordered-substitution", "numba", hierarchy,
                              t1 - t0, time.perf_counter() - t1)
            x = np.zeros(m) if x0 is None else _vector("x0", x0, m).copy()

    # advection-dominated (most links one-way): Gauss–Seidel in upwind order is nearly exact
    if not symmetric and _K.stencil_two_way_fraction(W, nbcol) < 0.5:
        order = _K.upwind_order(fine.indptr, fine.indices, fine.data, m)
        t1 = time.perf_counter()
        res = []

        def sweep(r, z):
            _K.ordered_sweep_zero(fine.indptr, fine.indices, fine.data, fine.invdiag, order, z, r)

        status, it = _bicgstab(sweep, fine, b, x, tol, maxiter, bnorm, res)
        if status is Status.CONVERGED:
            return finish(x, status, it, res, "bicgstab+upwind-gs", "numba", hierarchy,
                          t1 - t0, time.perf_counter() - t1)
        x = np.zeros(m) if x0 is None else _vector("x0", x0, m).copy()

    if hierarchy is not None and hierarchy.backend == "numba":
        if reuse == "all":
            h = hierarchy
        else:
            aggs = [lv.agg for lv in hierarchy.levels[:-1]]
            h = _build_numba(shape, free, fine, symmetric, aggs=aggs)
    else:
        h = _build_numba(shape, free, fine, symmetric)
    t1 = time.perf_counter()
    res = []
    if symmetric:
        status, it = _pcg(h, fine, b, x, tol, maxiter, bnorm, res)
        method = "cg+mg"
    else:
        status, it = _bicgstab(lambda r, z: _vcycle(h, fine, r, z), fine, b, x, tol, maxiter,
                               bnorm, res)
        method = "bicgstab+mg"
    return finish(x, status, it, res, method, "numba", h, t1 - t0, time.perf_counter() - t1)


def _resid(lv: _Level, x, b):
    r = np.empty_like(b)
    _K.residual(lv.indptr, lv.indices, lv.data, x, b, r)
    return r
