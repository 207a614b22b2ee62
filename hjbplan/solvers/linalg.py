"""The one linear-solve layer: systems of the planners in *stencil form*.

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
``col``
    int ``(m, 2n)``: index (0..m-1) of that neighbour among the unknowns, or -1 when it is not an
    unknown (its contribution is already in the right-hand side). Periodic axes appear as
    wrap-around neighbours. A neighbour is never the row itself (reflecting walls are folded into
    ``diag`` by the caller).

and the operator is ``(A x)_i = diag_i x_i − Σ_d W[i, d] · x[col[i, d]]`` (terms with
``col == -1`` skipped). A is an M-matrix (weakly diagonally dominant).

``linear_solver`` chooses how to solve it:

* ``"direct"``: sparse LU (SuperLU) with one step of iterative refinement — exact to round-off,
  for small and medium grids;
* ``"amg"``: pyamg's Ruge–Stuben hierarchy as a preconditioner for CG (symmetric) or GMRES,
  restarted from the float64 residual until the tolerance is reached (iterative refinement:
  a single Krylov run leaves a floor near 1e-9 on the policy systems);
* ``"multigrid"``: the project's aggregation multigrid on the grid (:mod:`hjbplan.solvers.multigrid`;
  numba kernels — without numba it falls back to ``"amg"`` and says so);
* ``"auto"``: direct up to ``DIRECT_LIMIT`` unknowns (20,000: measured, the multigrid is faster
  above), multigrid above when numba is available, else amg.

Every solve returns one result type, :class:`LinearInfo`; a solve that misses its tolerance
says so in ``info.status`` (or raises :class:`LinearSolveError` where ``throw=True``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from hjbplan.result import Converging, Status

__all__ = [
    "LinearMethod",
    "LinearInfo",
    "LinearSolveError",
    "stencil_csr",
    "solve_stencil_system",
    "validate_stencil",
    "numba_available",
    "DIRECT_LIMIT",
]

LinearMethod = Literal["auto", "direct", "amg", "multigrid"]
DIRECT_LIMIT = 20_000

try:  # numba is an optional extra ([fast]); the NumPy twins are the reference without it
    from hjbplan.solvers import _mg_kernels as _NUMBA_KERNELS

    _HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised by a subprocess test
    _NUMBA_KERNELS = None
    _HAVE_NUMBA = False


def numba_available() -> bool:
    """True when the numba kernels can be used (numba installed)."""
    return _HAVE_NUMBA


def kernels():
    """The kernel module: :mod:`._mg_kernels` (numba) or its NumPy twin :mod:`._mg_reference`."""
    if _HAVE_NUMBA:
        return _NUMBA_KERNELS
    from hjbplan.solvers import _mg_reference

    return _mg_reference


# ----------------------------------------------------------------------------- result types
@dataclass(frozen=True, eq=False)
class LinearInfo(Converging):
    """What a linear solve reports besides the solution (every solver of this layer).

    Attributes
    ----------
    method : str
        The solver actually used (never ``"auto"``): ``"direct"``, ``"cr+mg"`` (``"cg+mg"``
        with ``minimise="energy"``), ``"bicgstab+mg"``, ``"ordered-substitution"``, ``"bicgstab+upwind-gs"``,
        ``"pyamg-rs+cg"``, ``"pyamg-rs+gmres"`` or ``"trivial"``.
    iterations : int
        Outer iterations (Krylov steps; 1 for the direct solve and the ordered substitution).
    residuals : tuple of float
        Relative residual ``||b − A x||₂ / ||b||₂`` after each iteration, the initial one first.
    status : Status
        ``CONVERGED``, ``MAX_ITERATIONS`` or ``STAGNATED`` (Krylov breakdown / no progress).
    backend : str
        ``"numba"``, ``"pyamg"``, ``"direct"`` or ``"none"``.
    hierarchy : object or None
        Reusable setup (a multigrid ``Hierarchy`` or a pyamg solver), for ``hierarchy=``.
    setup_time, solve_time : float
        Seconds (s) in setup (validation, matrix conversion, hierarchy) and in iterations.
    tol : float
        The requested relative residual.
    message : str
        Status in words, including why a fallback backend was used.
    """

    method: str
    iterations: int = 0
    residuals: tuple[float, ...] = ()
    status: Status = Status.CONVERGED
    backend: str = ""
    hierarchy: Any = None
    setup_time: float = 0.0
    solve_time: float = 0.0
    tol: float = math.nan
    message: str = ""

    @property
    def convergence_factor(self) -> float:
        """Geometric-mean residual reduction per iteration (0 when nothing was iterated)."""
        r = [v for v in self.residuals if v > 0]
        if len(r) < 2 or self.iterations == 0:
            return 0.0
        return float((r[-1] / r[0]) ** (1.0 / (len(r) - 1)))


class LinearSolveError(RuntimeError):
    """A linear solve did not reach its tolerance. ``err.info`` and ``err.x`` hold the partial result."""

    def __init__(self, message: str, info: LinearInfo, x: NDArray[np.float64]):
        super().__init__(message)
        self.info = info
        self.x = x


def failure_message(status: Status, residual: float, tol: float, iterations: int) -> str:
    """The words for a solve that stopped at ``status``."""
    if status is Status.MAX_ITERATIONS:
        return (f"the residual {residual:.3g} did not reach tol={tol:g} in {iterations} "
                "iterations; raise max_iter or loosen tol")
    if status is Status.STAGNATED:
        return (f"the iteration stopped making progress at residual {residual:.3g} (tol={tol:g}); "
                "check that the operator is an M-matrix, or loosen tol")
    return status.message


# ----------------------------------------------------------------------------- the matrix
def stencil_csr(diag: ArrayLike, W: ArrayLike, col: ArrayLike) -> sp.csr_matrix:
    """The operator of the stencil form as a SciPy CSR matrix ``(m, m)`` (the one builder).

    ``A[i, i] = diag[i]``, ``A[i, col[i, d]] −= W[i, d]`` for ``col[i, d] >= 0`` (repeated
    neighbours, e.g. a periodic axis of length 2, are summed).

    Examples
    --------
    >>> import numpy as np
    >>> col = np.array([[-1, -1, -1, 1], [-1, -1, 0, 2], [-1, -1, 1, -1]])
    >>> stencil_csr(np.full(3, 2.0), np.ones((3, 4)), col).toarray()
    array([[ 2., -1.,  0.],
           [-1.,  2., -1.],
           [ 0., -1.,  2.]])
    """
    diag = np.asarray(diag, dtype=np.float64)
    W = np.asarray(W, dtype=np.float64)
    col = np.asarray(col)
    m = diag.shape[0]
    keep = col >= 0
    rows = np.broadcast_to(np.arange(m)[:, None], col.shape)[keep]
    r = np.concatenate([np.arange(m), rows])
    c = np.concatenate([np.arange(m), col[keep]])
    v = np.concatenate([diag, -W[keep]])
    A = sp.csr_matrix(sp.coo_matrix((v, (r, c)), shape=(m, m)))
    A.sum_duplicates()
    return A


# ----------------------------------------------------------------------------- validation
_INVALID = {
    1: "diag must be finite and > 0 on every free node",
    2: "W must be finite and >= 0 (the operator is an M-matrix)",
    3: "col entries must lie in -1..{m_1} (-1 = not an unknown)",
    4: "col points a row at itself; fold self-links (reflecting walls) into diag and give "
    "col = -1, W = 0 there",
    5: "col is not a grid stencil: a neighbour j = col[i, c] must have col[j, c ^ 1] == i "
    "(column 2·ax is node − e_ax, 2·ax + 1 is node + e_ax)",
}


def validate_stencil(shape, free, diag, W, col, check: bool = True):
    """Check a stencil-form operator (see the module docstring); return it as contiguous arrays.

    Returns ``(shape, free, diag, W, col)`` with ``diag``, ``W`` float64 and ``col`` int64 (int32 kept).
    ``check=False`` checks only the shapes (callers that built the stencil themselves).
    Raises ValueError naming what is wrong.
    """
    try:
        shape = tuple(int(s) for s in shape)
    except (TypeError, ValueError):
        raise ValueError(f"shape must be a tuple of ints, got {repr(shape)[:80]}") from None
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
    col_in = np.asarray(col)
    if not np.issubdtype(col_in.dtype, np.integer):
        raise ValueError(f"col must be an integer array, got dtype {col_in.dtype}")
    col = np.ascontiguousarray(col_in, dtype=np.int32 if col_in.dtype == np.int32 else np.int64)
    m = int(np.count_nonzero(free)) if check else diag.shape[0]
    if diag.shape != (m,):
        raise ValueError(f"diag must have shape ({m},) (one entry per free node), got {diag.shape}")
    if W.shape != (m, 2 * nd) or col.shape != (m, 2 * nd):
        raise ValueError(
            f"W and col must have shape ({m}, {2 * nd}) (free nodes x 2n neighbours), "
            f"got {W.shape} and {col.shape}"
        )
    if check and m:
        code = kernels().validate_stencil(diag, W, col)
        if code:
            raise ValueError(_INVALID[code].format(m_1=m - 1))
    return shape, free, diag, W, col


def as_vector(name: str, v: ArrayLike, m: int) -> NDArray[np.float64]:
    """``v`` as a contiguous finite float64 vector of length ``m`` (ValueError otherwise)."""
    v = np.ascontiguousarray(v, dtype=np.float64)
    if v.shape != (m,):
        raise ValueError(f"{name} must have shape ({m},) (one entry per free node), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be finite")
    return v


def _relres(A, x, b, bnorm) -> float:
    r = float(np.linalg.norm(b - A @ x))
    return r / bnorm if bnorm > 0 else r


# ----------------------------------------------------------------------------- direct and pyamg
def solve_direct(A: sp.spmatrix, b: NDArray[np.float64], why: str = "") -> tuple[NDArray, LinearInfo]:
    """Sparse LU with one step of iterative refinement (exact to round-off)."""
    t0 = time.perf_counter()
    try:
        lu = spla.splu(A.tocsc())
    except RuntimeError as e:  # exactly singular
        raise ValueError(
            "the operator is singular: some connected group of free nodes touches no boundary "
            f"node and has no absorption; give it a Dirichlet node or absorption ({e})") from None
    t1 = time.perf_counter()
    x = lu.solve(b)
    x = x + lu.solve(b - A @ x)
    bnorm = float(np.linalg.norm(b))
    return x, LinearInfo("direct", 1, (1.0, _relres(A, x, b, bnorm)), Status.CONVERGED, "direct",
                         None, t1 - t0, time.perf_counter() - t1, math.nan, why)


def solve_amg(
    A: sp.csr_matrix,
    b: NDArray[np.float64],
    *,
    initial: NDArray[np.float64] | None = None,
    tol: float = 1e-10,
    max_iter: int = 500,
    symmetric: bool = False,
    hierarchy: Any = None,
    why: str = "",
) -> tuple[NDArray[np.float64], LinearInfo]:
    """pyamg Ruge–Stuben + CG/GMRES to ``tol`` (relative residual), with iterative refinement.

    The one pyamg fallback. Each round solves ``A e = r`` for the float64 residual ``r`` of the
    current iterate and adds ``e``; rounds stop at ``tol``, at ``max_iter`` Krylov steps in all
    (``MAX_ITERATIONS``), or when a round reduces the residual by less than 2×
    (``STAGNATED``). ``hierarchy``: a pyamg solver of an earlier call on the same pattern (its
    fine operator is replaced by ``A``; the coarse levels are reused as a preconditioner).
    Without pyamg, a sparse direct solve.
    """
    t0 = time.perf_counter()
    m = A.shape[0]
    try:
        import pyamg
    except ImportError:
        x, info = solve_direct(A, b)
        msg = (why + "; " if why else "") + ("pyamg is not installed either, so a sparse direct "
                                             "solve was used (install the 'fast' extra: numba)")
        return x, LinearInfo(**{**info.__dict__, "message": msg, "tol": float(tol)})
    levels = getattr(hierarchy, "levels", None)
    if levels and levels[0].A.shape == A.shape:
        ml = hierarchy
        ml.levels[0].A = A
    else:
        ml = pyamg.ruge_stuben_solver(A.tocsr())
    t1 = time.perf_counter()
    accel = "cg" if symmetric else "gmres"
    bnorm = float(np.linalg.norm(b))
    x = np.zeros(m) if initial is None else np.array(initial, dtype=np.float64)
    hist = [_relres(A, x, b, bnorm)]
    status = Status.CONVERGED
    used = 0
    while hist[-1] > tol:
        if used >= max_iter:
            status = Status.MAX_ITERATIONS
            break
        prev = hist[-1]
        # inner target: what is left to gain, but not below pyamg's own floor (~1e-9 relative);
        # at most 100 Krylov vectors per round (GMRES memory), the rounds restart it
        inner = min(0.5, max(tol / prev, 1e-8))
        res: list[float] = []
        e = ml.solve(b - A @ x, tol=inner, maxiter=max(1, min(max_iter - used, m, 100)),
                     accel=accel, residuals=res)
        used += max(len(res) - 1, 1)
        x_new = x + e
        new = _relres(A, x_new, b, bnorm)
        if res and res[0] > 0:  # the inner history, scaled to the outer relative residual
            hist.extend(v * prev / res[0] for v in res[1:-1])
        if not new < 0.5 * prev:  # a whole round gained less than 2x: the Krylov floor
            if new < prev:
                x = x_new
            hist.append(min(new, prev))
            if hist[-1] > tol:
                status = Status.STAGNATED
            break
        x = x_new
        hist.append(new)
    msg = why + (f"; solved with pyamg (Ruge–Stuben + {accel})" if why else "")
    if status is not Status.CONVERGED:
        msg = (msg + "; " if msg else "") + failure_message(status, hist[-1], tol, used)
    return x, LinearInfo(f"pyamg-rs+{accel}", used, tuple(hist), status, "pyamg", ml, t1 - t0,
                         time.perf_counter() - t1, float(tol), msg)


# ----------------------------------------------------------------------------- entry point
def _pop_alias(kw: dict, old: str, new: str, value):
    if old in kw:
        import warnings

        warnings.warn(f"solve_stencil_system: {old}= is deprecated; use {new}=", DeprecationWarning,
                      stacklevel=3)
        v = kw.pop(old)
        return v if value is None else value
    return value


def solve_stencil_system(
    shape: tuple[int, ...],
    free: NDArray[np.bool_],
    diag: NDArray[np.float64],
    W: NDArray[np.float64],
    col: NDArray[np.int64],
    rhs: NDArray[np.float64],
    *,
    initial: NDArray[np.float64] | None = None,
    tol: float = 1e-12,
    linear_solver: LinearMethod | None = None,
    symmetric: bool = False,
    max_iter: int | None = None,
    cache: dict | None = None,
    minimise: Literal["residual", "energy"] = "residual",
    **deprecated: Any,
) -> tuple[NDArray[np.float64], LinearInfo]:
    """Solve ``A x = rhs`` for a stencil-form system (see the module docstring).

    Parameters
    ----------
    shape, free, diag, W, col
        The operator in stencil form; the caller built it (only shapes are checked here).
    rhs : float ndarray, shape (m,)
    initial : float ndarray, shape (m,), optional
        Initial guess (a warm start in policy iteration). Default 0.
    tol : float
        Target relative residual ``||rhs − A x||₂ / ||rhs||₂``.
    linear_solver : {"auto", "direct", "amg", "multigrid"}
        Default ``"auto"``.
    symmetric : bool
        Whether ``A`` is symmetric (CG) or not (BiCGStab/GMRES).
    max_iter : int, optional
        Cap on Krylov iterations (default 500).
    cache : dict, optional
        A dict the caller keeps between calls on the same grid (e.g. across policy
        iterations): the multigrid keeps its aggregates there and refreshes only the weights.
        A :class:`~hjbplan.solvers.multigrid.LaplacePreconditioner` the caller puts under
        ``"laplace"`` is tried first on nonsymmetric systems (multigrid path only).
    minimise : {"residual", "energy"}
        Symmetric systems on the multigrid path: conjugate residuals (default) or CG (for a
        loosely solved start); see :func:`~hjbplan.solvers.multigrid.solve_stencil`.

    Returns
    -------
    x : float ndarray, shape (m,)
    info : LinearInfo
        A solve that misses ``tol`` returns with ``info.converged`` False (callers decide).

    The old keywords ``x0=``, ``maxiter=`` and ``method=`` are accepted one release with a
    DeprecationWarning.
    """
    initial = _pop_alias(deprecated, "x0", "initial", initial)
    max_iter = _pop_alias(deprecated, "maxiter", "max_iter", max_iter)
    linear_solver = _pop_alias(deprecated, "method", "linear_solver", linear_solver)
    if deprecated:
        raise TypeError(f"solve_stencil_system got unexpected keywords {sorted(deprecated)!r}"[:200])
    if minimise not in ("residual", "energy"):
        raise ValueError(f"minimise must be 'residual' or 'energy'; got {repr(minimise)[:80]}")
    method = linear_solver or "auto"
    max_iter = 500 if max_iter is None else int(max_iter)
    m = diag.size
    if method == "auto":
        if m <= DIRECT_LIMIT:
            method = "direct"
        elif _HAVE_NUMBA:
            method = "multigrid"
        else:
            method = "amg"
    if method == "multigrid":
        from . import multigrid

        hier = cache.get("hierarchy") if cache is not None else None
        x, info = multigrid.solve_stencil(
            shape, free, diag, W, col, rhs, initial=initial, tol=tol, max_iter=max_iter,
            symmetric=symmetric, hierarchy=hier, reuse="values", throw=False, check=False,
            preconditioner=cache.get("laplace") if cache is not None else None,
            work=cache.setdefault("work", {}) if cache is not None else None,
            minimise=minimise,
        )
        if cache is not None:
            cache["hierarchy"] = info.hierarchy
        return x, info
    if method not in ("direct", "amg"):
        raise ValueError(
            f"linear_solver must be 'auto', 'direct', 'amg' or 'multigrid'; got {repr(method)[:80]}")
    A = stencil_csr(diag, W, col)
    if method == "direct":
        return solve_direct(A, np.asarray(rhs, dtype=np.float64))
    hier = cache.get("pyamg") if cache is not None else None
    x, info = solve_amg(A, np.asarray(rhs, dtype=np.float64), initial=initial, tol=tol,
                        max_iter=max_iter, symmetric=symmetric, hierarchy=hier)
    if cache is not None:
        cache["pyamg"] = info.hierarchy
    return x, info
