"""Numba kernels of the matrix-free finest level of :mod:`hjbplan.solvers.multigrid` (the
operator applied straight from the stencil form, its sweeps fused with a restriction or a
product) and the FCG direction update.

Private; re-exported by :mod:`hjbplan.solvers._mg_kernels` (NumPy twins in
:mod:`hjbplan.solvers._mg_reference`). ``W`` and ``col`` are (m, 2n); a -1 in ``col`` is not an
unknown; ``col`` may be int32.
"""

from __future__ import annotations

from numba import njit

__all__: list[str] = []  # private module


# --------------------------------------------------------------------------- matrix-free fine level
# The finest operator is applied straight from the stencil form (diag, W, col): no CSR copy of
# it is ever stored. ``W`` and ``col`` are (m, 2n); a -1 in ``col`` is not an unknown.
@njit(cache=True, inline="always")
def _row_residual(diag, W, col, x, b, i):  # pragma: no cover - compiled
    """(b − A x)_i of the stencil form."""
    s = b[i] - diag[i] * x[i]
    for d in range(W.shape[1]):
        j = col[i, d]
        if j >= 0:
            s += W[i, d] * x[j]
    return s


@njit(cache=True)
def stencil_residual_norm(diag, W, col, x, b, r):  # pragma: no cover - compiled
    """r = b - A x; return ||r||^2."""
    acc = 0.0
    for i in range(W.shape[0]):
        s = _row_residual(diag, W, col, x, b, i)
        r[i] = s
        acc += s * s
    return acc


@njit(cache=True)
def stencil_matvec_dot(diag, W, col, x, y):  # pragma: no cover - compiled
    """y = A x; return x . y."""
    m, k = W.shape
    acc = 0.0
    for i in range(m):
        s = diag[i] * x[i]
        for d in range(k):
            j = col[i, d]
            if j >= 0:
                s -= W[i, d] * x[j]
        y[i] = s
        acc += s * x[i]
    return acc


@njit(cache=True)
def stencil_gs_backward(invdiag, W, col, x, b):  # pragma: no cover - compiled
    """One backward Gauss–Seidel sweep on x (in place); ``invdiag`` = 1 / diag (a product, not a
    division, on the sweep's dependency chain)."""
    m, k = W.shape
    for t in range(m):
        i = m - 1 - t
        s = b[i]
        for d in range(k):
            j = col[i, d]
            if j >= 0:
                s += W[i, d] * x[j]
        x[i] = s * invdiag[i]


@njit(cache=True)
def stencil_gs_backward_matvec(diag, invdiag, W, col, x, b, y):  # pragma: no cover - compiled
    """One backward Gauss–Seidel sweep on x (in place) and y = A x of the swept x, in one pass.

    Row i's product takes its upper neighbours (final when i is swept) at once and each lower
    neighbour j < i as soon as x_j is final, through the reverse link ``W[j, d ^ 1]`` (grid-stencil
    pattern, :func:`validate_stencil` code 5): the same terms as :func:`stencil_matvec_dot`, no
    cancellation against the sweep's own sum. Saves the Krylov iteration's separate product.
    """
    m, k = W.shape
    for t in range(m):
        i = m - 1 - t
        s = b[i]
        part = 0.0
        for d in range(k):
            j = col[i, d]
            if j >= 0:
                wx = W[i, d] * x[j]
                s += wx
                if j > i:
                    part += wx
        xi = s * invdiag[i]
        x[i] = xi
        y[i] = diag[i] * xi - part
        for d in range(k):
            j = col[i, d]
            if j > i:
                y[j] -= W[j, d ^ 1] * xi


@njit(cache=True)
def fcg_direction(z, y, beta, p, q, r):  # pragma: no cover - compiled
    """p = z + beta p; q = y + beta q (= A p when y = A z, q = A p); return (p . q, r . p)."""
    pq = 0.0
    rp = 0.0
    for i in range(p.shape[0]):
        pi = z[i] + beta * p[i]
        qi = y[i] + beta * q[i]
        p[i] = pi
        q[i] = qi
        pq += pi * qi
        rp += r[i] * pi
    return pq, rp


@njit(cache=True)
def stencil_gs_forward_restrict(invdiag, W, col, x, b, agg, rc):  # pragma: no cover - compiled
    """x = one forward Gauss–Seidel sweep from x = 0 and rc = P^T (b - A x), in one pass.

    After the sweep the residual of row j is the part of its sum over later rows,
    r_j = Σ_{col[j, d] > j} W[j, d] x[col[j, d]]; each x_i is added to the earlier neighbours'
    aggregates as soon as it is final. Needs the grid-stencil pattern col[col[i, d], d ^ 1] == i
    (:func:`validate_stencil` code 5). ``invdiag`` = 1 / diag.
    """
    m, k = W.shape
    rc[:] = 0.0
    for i in range(m):
        s = b[i]
        for d in range(k):
            j = col[i, d]
            if 0 <= j < i:
                s += W[i, d] * x[j]
        xi = s * invdiag[i]
        x[i] = xi
        for d in range(k):
            j = col[i, d]
            if 0 <= j < i:
                rc[agg[j]] += W[j, d ^ 1] * xi


@njit(cache=True)
def stencil_residual_restrict(diag, W, col, x, b, agg, rc):  # pragma: no cover - compiled
    """rc = P^T (b - A x) for the piecewise-constant P of ``agg``."""
    rc[:] = 0.0
    for i in range(W.shape[0]):
        rc[agg[i]] += _row_residual(diag, W, col, x, b, i)
