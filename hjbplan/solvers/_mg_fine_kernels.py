"""Numba kernels of the matrix-free finest level of :mod:`hjbplan.solvers.multigrid` (the
operator applied straight from the stencil form, its sweeps fused with a restriction or a
product) and the direction update of the symmetric Krylov iterations.

Private; re-exported by :mod:`hjbplan.solvers._mg_kernels` (NumPy twins in
:mod:`hjbplan.solvers._mg_reference`). ``W`` and ``col`` are (m, 2n); a -1 in ``col`` is not an
unknown; ``col`` may be int32.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__: list[str] = []  # private module


# --------------------------------------------------------------------------- matrix-free fine level
# The finest operator is applied straight from the stencil form (diag, W, col): no CSR copy of
# it is ever stored. ``W`` and ``col`` are (m, 2n); a -1 in ``col`` is not an unknown.
#
# Link loops of a known width. Each stencil-form kernel below (and stencil_to_coarse_csr, the
# ELL sweeps and hjb's scaled_system) is an inline body that loops over a row's ``k`` links,
# compiled twice: with k = 4 (2-D grids: the link loops unrolled, so the
# row's loads are scheduled ahead of the sweep's dependency chain) and with k = W.shape[1] (any
# dimension); the public name (:func:`by_width`) picks one by the width of ``W``. The same
# operations in the same order: bit for bit the generic kernel's result
# (tests/test_mg_kernels.py). 1024² maze, a σ = 0.5 evaluation system, medians of 20 calls
# alternating with the generic kernel, caches flushed: forward sweep with its restriction
# 7.5–8.0 → 5.6–5.8 ms, backward sweep with its product 7.7 → 6.3 ms, product 4.8 → 3.6 ms.
def by_width(k4, kn, w_arg: int, name: str, doc: str):
    """The kernel ``name``: ``k4`` where the (m, k) array at argument ``w_arg`` has k = 4 links per
    row, ``kn`` otherwise (both compiled entry points are kept as ``.k4`` and ``.kn``)."""

    def kernel(*args):
        return (k4 if args[w_arg].shape[1] == 4 else kn)(*args)

    kernel.__name__ = kernel.__qualname__ = name
    kernel.__doc__ = doc
    kernel.k4, kernel.kn = k4, kn
    return kernel


@njit(cache=True, inline="always")
def _row_residual(diag, W, col, x, b, i, k):  # pragma: no cover - compiled
    """(b − A x)_i of the stencil form (``k`` links per row)."""
    s = b[i] - diag[i] * x[i]
    for d in range(k):
        j = col[i, d]
        if j >= 0:
            s += W[i, d] * x[j]
    return s


@njit(cache=True, inline="always")
def _residual_norm(diag, W, col, x, b, r, k):  # pragma: no cover - compiled
    acc = 0.0
    for i in range(W.shape[0]):
        s = _row_residual(diag, W, col, x, b, i, k)
        r[i] = s
        acc += s * s
    return acc


@njit(cache=True)
def _residual_norm4(diag, W, col, x, b, r):  # pragma: no cover - compiled
    return _residual_norm(diag, W, col, x, b, r, 4)


@njit(cache=True)
def _residual_normn(diag, W, col, x, b, r):  # pragma: no cover - compiled
    return _residual_norm(diag, W, col, x, b, r, W.shape[1])


stencil_residual_norm = by_width(_residual_norm4, _residual_normn, 1, "stencil_residual_norm",
                                 """r = b - A x; return ||r||^2.""")


@njit(cache=True, inline="always")
def _matvec_dot(diag, W, col, x, y, k):  # pragma: no cover - compiled
    acc = 0.0
    for i in range(W.shape[0]):
        s = diag[i] * x[i]
        for d in range(k):
            j = col[i, d]
            if j >= 0:
                s -= W[i, d] * x[j]
        y[i] = s
        acc += s * x[i]
    return acc


@njit(cache=True)
def _matvec_dot4(diag, W, col, x, y):  # pragma: no cover - compiled
    return _matvec_dot(diag, W, col, x, y, 4)


@njit(cache=True)
def _matvec_dotn(diag, W, col, x, y):  # pragma: no cover - compiled
    return _matvec_dot(diag, W, col, x, y, W.shape[1])


stencil_matvec_dot = by_width(_matvec_dot4, _matvec_dotn, 1, "stencil_matvec_dot",
                              """y = A x; return x . y.""")


@njit(cache=True, inline="always")
def _gs_backward(invdiag, W, col, x, b, k):  # pragma: no cover - compiled
    m = W.shape[0]
    for t in range(m):
        i = m - 1 - t
        s = b[i]
        for d in range(k):
            j = col[i, d]
            if j >= 0:
                s += W[i, d] * x[j]
        x[i] = s * invdiag[i]


@njit(cache=True)
def _gs_backward4(invdiag, W, col, x, b):  # pragma: no cover - compiled
    _gs_backward(invdiag, W, col, x, b, 4)


@njit(cache=True)
def _gs_backwardn(invdiag, W, col, x, b):  # pragma: no cover - compiled
    _gs_backward(invdiag, W, col, x, b, W.shape[1])


stencil_gs_backward = by_width(_gs_backward4, _gs_backwardn, 1, "stencil_gs_backward",
                               """One backward Gauss–Seidel sweep on x (in place); ``invdiag`` =
    1 / diag (a product, not a division, on the sweep's dependency chain).""")


@njit(cache=True, inline="always")
def _gs_backward_matvec(diag, invdiag, W, col, x, b, y, k):  # pragma: no cover - compiled
    m = W.shape[0]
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
def _gs_backward_matvec4(diag, invdiag, W, col, x, b, y):  # pragma: no cover - compiled
    _gs_backward_matvec(diag, invdiag, W, col, x, b, y, 4)


@njit(cache=True)
def _gs_backward_matvecn(diag, invdiag, W, col, x, b, y):  # pragma: no cover - compiled
    _gs_backward_matvec(diag, invdiag, W, col, x, b, y, W.shape[1])


stencil_gs_backward_matvec = by_width(
    _gs_backward_matvec4, _gs_backward_matvecn, 2, "stencil_gs_backward_matvec",
    """One backward Gauss–Seidel sweep on x (in place) and y = A x of the swept x, in one pass.

    Row i's product takes its upper neighbours (final when i is swept) at once and each lower
    neighbour j < i as soon as x_j is final, through the reverse link ``W[j, d ^ 1]`` (grid-stencil
    pattern, :func:`validate_stencil` code 5): the same terms as :func:`stencil_matvec_dot`, no
    cancellation against the sweep's own sum. Saves the Krylov iteration's separate product.
    """)


@njit(cache=True)
def krylov_direction(z, y, beta, p, q, r):  # pragma: no cover - compiled
    """p = z + beta p; q = y + beta q (= A p when y = A z, q = A p); return (p . q, r . p, q . q,
    r . q): the step-length sums of flexible CG (the first two) and of flexible conjugate
    residuals (the last two), in the one pass (it is bound by memory, not by the sums)."""
    pq = 0.0
    rp = 0.0
    qq = 0.0
    rq = 0.0
    for i in range(p.shape[0]):
        pi = z[i] + beta * p[i]
        qi = y[i] + beta * q[i]
        p[i] = pi
        q[i] = qi
        ri = r[i]
        pq += pi * qi
        rp += ri * pi
        qq += qi * qi
        rq += ri * qi
    return pq, rp, qq, rq


@njit(cache=True, inline="always")
def _gs_forward_restrict(invdiag, W, col, x, b, agg, rc, k):  # pragma: no cover - compiled
    rc[:] = 0.0
    for i in range(W.shape[0]):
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
def _gs_forward_restrict4(invdiag, W, col, x, b, agg, rc):  # pragma: no cover - compiled
    _gs_forward_restrict(invdiag, W, col, x, b, agg, rc, 4)


@njit(cache=True)
def _gs_forward_restrictn(invdiag, W, col, x, b, agg, rc):  # pragma: no cover - compiled
    _gs_forward_restrict(invdiag, W, col, x, b, agg, rc, W.shape[1])


stencil_gs_forward_restrict = by_width(
    _gs_forward_restrict4, _gs_forward_restrictn, 1, "stencil_gs_forward_restrict",
    """x = one forward Gauss–Seidel sweep from x = 0 and rc = P^T (b - A x), in one pass.

    After the sweep the residual of row j is the part of its sum over later rows,
    r_j = Σ_{col[j, d] > j} W[j, d] x[col[j, d]]; each x_i is added to the earlier neighbours'
    aggregates as soon as it is final. Needs the grid-stencil pattern col[col[i, d], d ^ 1] == i
    (:func:`validate_stencil` code 5). ``invdiag`` = 1 / diag.
    """)


@njit(cache=True, inline="always")
def _residual_restrict(diag, W, col, x, b, agg, rc, k):  # pragma: no cover - compiled
    rc[:] = 0.0
    for i in range(W.shape[0]):
        rc[agg[i]] += _row_residual(diag, W, col, x, b, i, k)


@njit(cache=True)
def _residual_restrict4(diag, W, col, x, b, agg, rc):  # pragma: no cover - compiled
    _residual_restrict(diag, W, col, x, b, agg, rc, 4)


@njit(cache=True)
def _residual_restrictn(diag, W, col, x, b, agg, rc):  # pragma: no cover - compiled
    _residual_restrict(diag, W, col, x, b, agg, rc, W.shape[1])


stencil_residual_restrict = by_width(
    _residual_restrict4, _residual_restrictn, 1, "stencil_residual_restrict",
    """rc = P^T (b - A x) for the piecewise-constant P of ``agg``.""")


# --------------------------------------------------------------------------- red–black grid level
# The finest level of the unit 5-point Laplacian (the harmonic system: diag 4, weight 1 on every
# link between free cells, no periodic wrap) on its padded grid, the two colours stored apart:
# ``v[c, k, h]`` is cell (k, j = 2h + (k + c) % 2) of the grid padded by one cell on each side
# (c = 0 red, 1 black; rows 0 and ny + 1 and the cells off the grid hold 0 in every vector). Each
# row of one colour then reads its four neighbours at unit stride in the other colour, so a
# half-sweep is a straight vectorised loop with no dependency chain and no branch: no ``col``,
# ``W`` or ``diag`` is read at all. ``q`` (same layout) is 1/4 on the free cells, 0 elsewhere,
# so ``q · (b + Σ neighbours)`` keeps every non-free cell at 0. The kernels take the diagonal
# ``d`` (4 by default) and then ``q`` = 1/d: the screened Laplacian dI − Σ neighbours (d > 4) of
# the harmonic base of large-σ policy iteration (``hjb.base_shift``). Only the red cells of the
# aggregate map ``aggR[k, h]`` are used (see :func:`rb_forward_restrict`).
@njit(cache=True, inline="always")
def _rb_update(out, q, b, c, up, dn, left, n):  # pragma: no cover - compiled
    """out = q (b + the four neighbours); ``left``: the row's west/east neighbours in the other
    colour are c[h - 1], c[h] (else c[h], c[h + 1])."""
    if left:
        for h in range(1, n):
            out[h] = q[h] * (b[h] + c[h - 1] + c[h] + up[h] + dn[h])
    else:
        for h in range(n - 1):
            out[h] = q[h] * (b[h] + c[h] + c[h + 1] + up[h] + dn[h])


@njit(cache=True, inline="always")
def _rb_nsum(out, c, up, dn, left, n):  # pragma: no cover - compiled
    """out = the sum of the four neighbours (in the other colour; see :func:`_rb_update`)."""
    if left:
        for h in range(1, n):
            out[h] = c[h - 1] + c[h] + up[h] + dn[h]
    else:
        for h in range(n - 1):
            out[h] = c[h] + c[h + 1] + up[h] + dn[h]


@njit(cache=True)
def rb_forward_restrict(q, b, x, aggR, rc, tmp, d=4.0):  # pragma: no cover - compiled
    """x = one red–black Gauss–Seidel sweep from x = 0 (red, then black) and rc = Pᵀ(b − A x).

    After it the black residual is 0 and the red one is the sum of the black neighbours (b − dx
    is 0 on a red cell: x = b/d), so only red cells are restricted. One pass down the
    rows: red row k, black row k − 1 (its red neighbours are final), restriction of red row k − 2
    (its black neighbours are final). ``tmp``: a work row of ``q.shape[2]``.
    """
    ny2, n = q.shape[1], q.shape[2]
    rc[:] = 0.0
    xr, xb = x[0], x[1]
    for k in range(1, ny2 + 1):
        if k <= ny2 - 2:
            qk, bk, xk = q[0, k], b[0, k], xr[k]
            for h in range(n):
                xk[h] = qk[h] * bk[h]
        kb = k - 1
        if 1 <= kb <= ny2 - 2:
            _rb_update(xb[kb], q[1, kb], b[1, kb], xr[kb], xr[kb - 1], xr[kb + 1], kb % 2 == 1, n)
        kr = k - 2
        if 1 <= kr <= ny2 - 2:
            _rb_nsum(tmp, xb[kr], xb[kr - 1], xb[kr + 1], kr % 2 == 0, n)
            qk, ak = q[0, kr], aggR[kr]
            for h in range(n):
                rc[ak[h]] += (d * qk[h]) * tmp[h]


@njit(cache=True, inline="always")
def _rb_backward(q, b, x, aggR, xc, y, tmp, with_y, d):  # pragma: no cover - compiled
    """x += P xc, then one red–black sweep in the reverse colour order (black, then red), and
    with ``with_y`` y = A x, in one pass down the rows.

    The black half-sweep overwrites every black cell from its red neighbours, so the coarse
    correction is added to the red cells only (the result is the same). Row k: prolongation to
    red row k, black row k − 1, red row k − 2 with its product, the product of black row k − 3.
    """
    ny2, n = q.shape[1], q.shape[2]
    xr, xb = x[0], x[1]
    for k in range(1, ny2 + 2):
        if k <= ny2 - 2:
            qk, ak, xk = q[0, k], aggR[k], xr[k]
            for h in range(n):
                xk[h] += (d * qk[h]) * xc[ak[h]]
        kb = k - 1
        if 1 <= kb <= ny2 - 2:
            _rb_update(xb[kb], q[1, kb], b[1, kb], xr[kb], xr[kb - 1], xr[kb + 1], kb % 2 == 1, n)
        kr = k - 2
        if 1 <= kr <= ny2 - 2:
            _rb_nsum(tmp, xb[kr], xb[kr - 1], xb[kr + 1], kr % 2 == 0, n)
            qk, bk, xk = q[0, kr], b[0, kr], xr[kr]
            if with_y:
                yk = y[0, kr]
                for h in range(n):
                    xi = qk[h] * (bk[h] + tmp[h])
                    xk[h] = xi
                    yk[h] = (d * qk[h]) * (d * xi - tmp[h])
            else:
                for h in range(n):
                    xk[h] = qk[h] * (bk[h] + tmp[h])
        ky = k - 3
        if with_y and 1 <= ky <= ny2 - 2:
            _rb_nsum(tmp, xr[ky], xr[ky - 1], xr[ky + 1], ky % 2 == 1, n)
            qk, xk, yk = q[1, ky], xb[ky], y[1, ky]
            for h in range(n):
                yk[h] = (d * qk[h]) * (d * xk[h] - tmp[h])


@njit(cache=True)
def rb_backward_matvec(q, b, x, aggR, xc, y, tmp, d=4.0):  # pragma: no cover - compiled
    """x += P xc, one red–black sweep (black, then red) and y = A x, in one pass down the rows
    (:func:`_rb_backward`)."""
    _rb_backward(q, b, x, aggR, xc, y, tmp, True, d)


@njit(cache=True)
def rb_backward(q, b, x, aggR, xc, tmp, d=4.0):  # pragma: no cover - compiled
    """:func:`rb_backward_matvec` without the product ``y = A x`` (the Laplace preconditioners of
    nonsymmetric systems multiply by their own operator and drop it): the same x bit for bit."""
    _rb_backward(q, b, x, aggR, xc, x, tmp, False, d)


@njit(cache=True)
def rb_residual_norm(q, b, x, r, tmp, d=4.0):  # pragma: no cover - compiled
    """r = b − A x on the red–black grid (0 off the free cells); return ||r||²."""
    ny2, n = q.shape[1], q.shape[2]
    acc = 0.0
    for c in range(2):
        xo = x[1 - c]
        for k in range(1, ny2 - 1):
            _rb_nsum(tmp, xo[k], xo[k - 1], xo[k + 1], (k + c) % 2 == 0, n)
            qk, bk, xk, rk = q[c, k], b[c, k], x[c, k], r[c, k]
            for h in range(n):
                v = (d * qk[h]) * (bk[h] - d * xk[h] + tmp[h])
                rk[h] = v
                acc += v * v
    return acc


@njit(cache=True)
def rb_layout(free, diag, W, col, agg, dg=4.0):  # pragma: no cover - compiled
    """The red–black grid of a stencil-form operator on the 2-D grid ``free`` (ny, nx), if it is
    the unit 5-point Laplacian: diag ``dg`` (4; more for a screened one), ``col`` the plain
    (non-periodic) grid neighbours among the free cells, weight 1 on each. Returns
    ``(ok, pos, q, aggR)``: the flat red–black position of each unknown, q = 1/dg on the free
    cells (else 0), ``agg`` (level 0 → 1) on the red cells
    (aggregate 0 elsewhere, where q = 0 multiplies it away); empty arrays when not ``ok``.
    """
    ny, nx = free.shape
    m = diag.shape[0]
    ny2 = ny + 2
    qd = 1.0 / dg
    n = (nx + 3) // 2
    bad = (np.zeros(0, np.int64), np.zeros((2, 0, 0)), np.zeros((0, 0), np.int32))
    if m >= 2**31 - 1:  # int32 unknown indices (col is int32 here anyway)
        return (False,) + bad
    idx = np.full(ny * nx, -1, np.int32)
    i = 0
    for k in range(ny):
        for j in range(nx):
            if free[k, j]:
                idx[k * nx + j] = i
                i += 1
    if i != m or W.shape[1] != 4:
        return (False,) + bad
    pos = np.empty(m, np.int64)
    q = np.zeros((2, ny2, n))
    aggR = np.zeros((ny2, n), np.int32)
    for k in range(ny):
        for j in range(nx):
            i = idx[k * nx + j]
            if i < 0:
                continue
            if diag[i] != dg:
                return (False,) + bad
            for d in range(4):
                kk = k + (d == 1) - (d == 0)
                jj = j + (d == 3) - (d == 2)
                e = -1
                if 0 <= kk < ny and 0 <= jj < nx:
                    e = idx[kk * nx + jj]
                if col[i, d] != e or (e >= 0 and W[i, d] != 1.0):
                    return (False,) + bad
            c = (k + j) % 2  # padded (k + 1, j + 1): the same parity
            h = (j + 1) // 2
            pos[i] = (c * ny2 + k + 1) * n + h
            q[c, k + 1, h] = qd
            if c == 0:
                aggR[k + 1, h] = agg[i]
    return True, pos, q, aggR


# --------------------------------------------------------------------------- weighted red–black level
# Level 1 of the unit Laplacian when no 2×2 box splits (the aggregates are the boxes): a 5-point
# operator with weights on the coarse grid, in the same red–black layout (float32, as every
# coarse level). ``wts[d, c, k, h]``: the weight −a_IJ of the link to the neighbour above, below,
# left, right (d = 0..3); ``dg`` the diagonal, ``invd`` 1/dg (0 on empty boxes, whose weights
# are 0 too, so they stay 0 and read as 0). ``agg[k, h]``: the level-2 aggregate of red cell
# (k, h). Same passes as the unit-weight kernels above.
@njit(cache=True, inline="always")
def _rbw_nsum(out, wn, ws, ww, we, c, up, dn, left, n):  # pragma: no cover - compiled
    """out = the weighted sum of the four neighbours; the end cell the loop skips (padding) gets
    0 (no q = 0 masks it here)."""
    if left:
        out[0] = 0.0
        for h in range(1, n):
            out[h] = wn[h] * up[h] + ws[h] * dn[h] + ww[h] * c[h - 1] + we[h] * c[h]
    else:
        out[n - 1] = 0.0
        for h in range(n - 1):
            out[h] = wn[h] * up[h] + ws[h] * dn[h] + ww[h] * c[h] + we[h] * c[h + 1]


@njit(cache=True, inline="always")
def _rbw_row_sum(out, wts, colour, k, xo, n):  # pragma: no cover - compiled
    """:func:`_rbw_nsum` for row k of ``colour`` (1 black, 0 red) over the other colour ``xo``."""
    _rbw_nsum(out, wts[0, colour, k], wts[1, colour, k], wts[2, colour, k], wts[3, colour, k],
              xo[k], xo[k - 1], xo[k + 1], (k + colour) % 2 == 0, n)


@njit(cache=True, inline="always")
def _rbw_black(tmp, wts, invd, b, xr, xb, kb, n):  # pragma: no cover - compiled
    """The weighted Gauss–Seidel update of black row kb from the red rows (tmp: their sum)."""
    _rbw_row_sum(tmp, wts, 1, kb, xr, n)
    qk, bk, xk = invd[1, kb], b[1, kb], xb[kb]
    for h in range(n):
        xk[h] = qk[h] * (bk[h] + tmp[h])


@njit(cache=True)
def rbw_forward_restrict(wts, invd, b, x, agg, rc, tmp):  # pragma: no cover - compiled
    """:func:`rb_forward_restrict` with weights (the black residual, rounding only, is dropped)."""
    ny2, n = invd.shape[1], invd.shape[2]
    rc[:] = 0.0
    xr, xb = x[0], x[1]
    for k in range(1, ny2 + 1):
        if k <= ny2 - 2:
            qk, bk, xk = invd[0, k], b[0, k], xr[k]
            for h in range(n):
                xk[h] = qk[h] * bk[h]
        kb = k - 1
        if 1 <= kb <= ny2 - 2:
            _rbw_black(tmp, wts, invd, b, xr, xb, kb, n)
        kr = k - 2
        if 1 <= kr <= ny2 - 2:
            _rbw_row_sum(tmp, wts, 0, kr, xb, n)
            ak = agg[kr]
            for h in range(n):
                rc[ak[h]] += tmp[h]


@njit(cache=True)
def rbw_backward_matvec(wts, dg, invd, b, x, agg, xc, y, tmp):  # pragma: no cover - compiled
    """:func:`rb_backward_matvec` with weights: x += P xc (red cells), black then red, y = A x."""
    ny2, n = invd.shape[1], invd.shape[2]
    xr, xb = x[0], x[1]
    for k in range(1, ny2 + 2):
        if k <= ny2 - 2:
            ak, xk = agg[k], xr[k]
            for h in range(n):
                xk[h] += xc[ak[h]]
        kb = k - 1
        if 1 <= kb <= ny2 - 2:
            _rbw_black(tmp, wts, invd, b, xr, xb, kb, n)
        kr = k - 2
        if 1 <= kr <= ny2 - 2:
            _rbw_row_sum(tmp, wts, 0, kr, xb, n)
            qk, dk, bk, xk, yk = invd[0, kr], dg[0, kr], b[0, kr], xr[kr], y[0, kr]
            for h in range(n):
                xi = qk[h] * (bk[h] + tmp[h])
                xk[h] = xi
                yk[h] = dk[h] * xi - tmp[h]
        ky = k - 3
        if 1 <= ky <= ny2 - 2:
            _rbw_row_sum(tmp, wts, 1, ky, xr, n)
            dk, xk, yk = dg[1, ky], xb[ky], y[1, ky]
            for h in range(n):
                yk[h] = dk[h] * xk[h] - tmp[h]


@njit(cache=True)
def rbw_layout(coords, shape, agg, nc, indptr, indices, data, agg2):  # pragma: no cover - compiled
    """Level ℓ + 1 (CSR ``indptr, indices, data`` over the aggregates ``agg`` of the nodes of
    level ℓ, whose grid coordinates are ``coords`` (n, 2) on a grid of ``shape``) on its red–black
    box grid, if every aggregate is one whole 2×2 box (no box split) and every link joins side
    neighbours. Returns ``(ok, pos1, wts, dg, invd, aggR2, ccoords)``: the flat red–black position
    of each node of level ℓ + 1, the weights, the diagonal and its inverse, ``agg2`` (level
    ℓ + 1 → ℓ + 2) on the red cells, and the box coordinates of the level-(ℓ + 1) nodes."""
    ny, nx = shape[0], shape[1]
    by, bx = (ny + 1) // 2, (nx + 1) // 2
    ny2, n = by + 2, (bx + 3) // 2
    dt = data.dtype
    bad = (np.zeros(0, np.int64), np.zeros((4, 2, 0, 0), dt), np.zeros((2, 0, 0), dt),
           np.zeros((2, 0, 0), dt), np.zeros((0, 0), np.int32), np.zeros((0, 2), np.int32))
    box = np.full((by, bx), -1, np.int64)
    ccoords = np.full((nc, 2), -1, np.int32)
    for i in range(coords.shape[0]):
        a = agg[i]
        bk, bj = coords[i, 0] // 2, coords[i, 1] // 2
        if box[bk, bj] < 0:
            if ccoords[a, 0] >= 0:  # one aggregate over two boxes: not the box aggregation
                return (False,) + bad
            box[bk, bj] = a
            ccoords[a, 0] = bk
            ccoords[a, 1] = bj
        elif box[bk, bj] != a:  # a split box
            return (False,) + bad
    bk_of, bj_of = ccoords[:, 0], ccoords[:, 1]
    pos1 = np.empty(nc, np.int64)
    wts = np.zeros((4, 2, ny2, n), dt)
    dg = np.zeros((2, ny2, n), dt)
    invd = np.zeros((2, ny2, n), dt)
    aggR2 = np.zeros((ny2, n), np.int32)
    for a in range(nc):
        kk, jj = bk_of[a] + 1, bj_of[a] + 1
        c = (kk + jj) % 2
        h = jj // 2
        pos1[a] = (c * ny2 + kk) * n + h
        if c == 0:
            aggR2[kk, h] = agg2[a]
        for p in range(indptr[a], indptr[a + 1]):
            b2 = indices[p]
            if b2 == a:
                dg[c, kk, h] += data[p]
                continue
            dk, dj = bk_of[b2] - bk_of[a], bj_of[b2] - bj_of[a]
            d = -1
            if dk == -1 and dj == 0:
                d = 0
            elif dk == 1 and dj == 0:
                d = 1
            elif dk == 0 and dj == -1:
                d = 2
            elif dk == 0 and dj == 1:
                d = 3
            if d < 0:
                return (False,) + bad
            wts[d, c, kk, h] -= data[p]
        if dg[c, kk, h] > 0:
            invd[c, kk, h] = 1.0 / dg[c, kk, h]
    return True, pos1, wts, dg, invd, aggR2, ccoords
