"""Linear solves for the systems of the planners, in stencil form.

A system on the m free nodes is given as ``diag`` (m,), neighbour weights ``W`` (m, 2n) and the
stencil's ``col`` (m, 2n) (−1: not an unknown, its contribution is in the right-hand side):

    (A x)_i = diag_i x_i − Σ_j W[i, j] · x[col[i, j]]

A is an M-matrix (weakly diagonally dominant). ``method`` (the public keyword is ``linear_solver``)
chooses how to solve it:

* ``"direct"``: sparse LU (SuperLU) with one step of iterative refinement — exact to round-off,
  for small and medium grids;
* ``"amg"``: pyamg's Ruge–Stuben hierarchy as a preconditioner for CG (symmetric) or GMRES;
* ``"multigrid"``: the project's aggregation multigrid on the grid (:mod:`hjbplan.solvers.multigrid`, numba);
* ``"auto"``: direct up to ``DIRECT_LIMIT`` unknowns (20,000: measured, the multigrid is faster
  above), multigrid above when numba is available, else amg.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

__all__ = ["LinearMethod", "LinearInfo", "stencil_csr", "solve_stencil_system", "DIRECT_LIMIT"]

LinearMethod = Literal["auto", "direct", "amg", "multigrid"]
DIRECT_LIMIT = 20_000


@dataclass
class LinearInfo:
    """What a linear solve reports: the solver actually used (e.g. ``"direct"``, ``"cg+mg"``,
    ``"pyamg-rs+gmres"``; never ``"auto"``), iterations and relative residuals."""

    method: str
    iterations: int = 0
    residuals: list[float] = field(default_factory=list)
    converged: bool = True


def stencil_csr(diag: NDArray, W: NDArray, col: NDArray) -> sp.csr_matrix:
    """The CSR matrix of a stencil-form system."""
    m = diag.size
    mask = col >= 0
    rows = np.broadcast_to(np.arange(m)[:, None], col.shape)[mask]
    A = sp.coo_matrix((-W[mask], (rows, col[mask])), shape=(m, m))
    A = (A + sp.diags(diag)).tocsr()
    A.sum_duplicates()
    return A


def _relres(A, x, b) -> float:
    nb = float(np.linalg.norm(b))
    r = float(np.linalg.norm(b - A @ x))
    return r / nb if nb > 0 else r


def _multigrid_available() -> bool:
    from . import multigrid

    return multigrid.numba_available()


def solve_stencil_system(
    shape: tuple[int, ...],
    free: NDArray[np.bool_],
    diag: NDArray[np.float64],
    W: NDArray[np.float64],
    col: NDArray[np.int64],
    rhs: NDArray[np.float64],
    *,
    x0: NDArray[np.float64] | None = None,
    tol: float = 1e-12,
    method: LinearMethod = "auto",
    symmetric: bool = False,
    maxiter: int = 500,
    cache: dict | None = None,
) -> tuple[NDArray[np.float64], LinearInfo]:
    """Solve ``A x = rhs`` for a stencil-form system; see the module docstring.

    ``cache`` (a dict the caller keeps between calls on the same grid, e.g. across policy
    iterations) lets the multigrid reuse its aggregates and only refresh the coarse operators.
    A solve that misses ``tol`` returns with ``converged=False`` (callers decide what to do).
    """
    m = diag.size
    if method == "auto":
        if m <= DIRECT_LIMIT:
            method = "direct"
        elif _multigrid_available():
            method = "multigrid"
        else:
            method = "amg"
    if method == "multigrid":
        from . import multigrid

        hier = cache.get("hierarchy") if cache is not None else None
        x, info = multigrid.solve_stencil(
            shape, free, diag, W, col, rhs, x0=x0, tol=tol, maxiter=maxiter,
            symmetric=symmetric, hierarchy=hier, reuse="values", throw=False, check=False,
        )
        if cache is not None:
            cache["hierarchy"] = info.hierarchy
        return x, LinearInfo(str(info.method), int(info.iterations), list(info.residuals),
                             bool(info.converged))
    A = stencil_csr(diag, W, col)
    if method == "direct":
        lu = spla.splu(A.tocsc())
        x = lu.solve(rhs)
        x = x + lu.solve(rhs - A @ x)  # one step of iterative refinement
        return x, LinearInfo("direct", 1, [_relres(A, x, rhs)])
    if method == "amg":
        import pyamg

        ml = pyamg.ruge_stuben_solver(A)
        res: list[float] = []
        x = ml.solve(rhs, x0=x0, tol=tol, maxiter=min(maxiter, m), accel="cg" if symmetric else "gmres",
                     residuals=res)
        rel = _relres(A, x, rhs)
        nb = float(np.linalg.norm(rhs)) or 1.0
        hist = [r / nb for r in res] or [rel]
        return x, LinearInfo("pyamg-rs+" + ("cg" if symmetric else "gmres"), max(len(res) - 1, 1), hist,
                             rel <= 10 * tol)
    raise ValueError(f"linear_solver must be 'auto', 'direct', 'amg' or 'multigrid'; got {method!r}")
