"""Numba kernels for :mod:`hjbplan.multigrid` (private; imported only when numba is installed).

Every matrix here is CSR with the diagonal stored inside the rows *and* separately
(``diag``), ``indptr`` int64, ``indices`` int32, ``data`` float64. All kernels are
``cache=True`` so the compile cost is paid once per machine, not once per process.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__: list[str] = []  # private module

_I32 = np.int32


# --------------------------------------------------------------------------- stencil -> CSR
@njit(cache=True)
def stencil_is_symmetric(W, nbcol, rtol):  # pragma: no cover - compiled
    """True when W[i, d] == W[nbcol[i, d], d ^ 1] (relative tolerance rtol) for all links."""
    m, k = W.shape
    for i in range(m):
        for d in range(k):
            j = nbcol[i, d]
            if j < 0:
                continue
            a = W[i, d]
            b = W[j, d ^ 1]
            if abs(a - b) > rtol * max(abs(a), abs(b)):
                return False
    return True


@njit(cache=True)
def stencil_has_two_cycle(W, nbcol):  # pragma: no cover - compiled
    """True when some link carries weight in both directions (so the graph is not a DAG)."""
    m, k = W.shape
    for i in range(m):
        for d in range(k):
            j = nbcol[i, d]
            if j >= 0 and W[i, d] != 0.0 and W[j, d ^ 1] != 0.0:
                return True
    return False


@njit(cache=True)
def stencil_to_csr(diag, W, nbcol):  # pragma: no cover - compiled
    """CSR of A = diag - sum W x[nb]; zero weights and boundary (-1) links dropped."""
    m, k = W.shape
    indptr = np.zeros(m + 1, np.int64)
    for i in range(m):
        c = 1
        for d in range(k):
            if nbcol[i, d] >= 0 and W[i, d] != 0.0:
                c += 1
        indptr[i + 1] = indptr[i] + c
    nnz = indptr[m]
    indices = np.empty(nnz, np.int32)
    data = np.empty(nnz, np.float64)
    for i in range(m):
        p = indptr[i]
        indices[p] = i
        data[p] = diag[i]
        p += 1
        for d in range(k):
            j = nbcol[i, d]
            if j >= 0 and W[i, d] != 0.0:
                indices[p] = j
                data[p] = -W[i, d]
                p += 1
    return indptr, indices, data


# --------------------------------------------------------------------------- products
@njit(cache=True, parallel=True)
def matvec(indptr, indices, data, x, y):  # pragma: no cover - compiled
    n = indptr.shape[0] - 1
    for i in prange(n):
        s = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            s += data[p] * x[indices[p]]
        y[i] = s


@njit(cache=True, parallel=True)
def residual(indptr, indices, data, x, b, r):  # pragma: no cover - compiled
    n = indptr.shape[0] - 1
    for i in prange(n):
        s = b[i]
        for p in range(indptr[i], indptr[i + 1]):
            s -= data[p] * x[indices[p]]
        r[i] = s


@njit(cache=True)
def residual_restrict(indptr, indices, data, x, b, pip, pj, px, rc):  # pragma: no cover
    """rc = P^T (b - A x), fused (no fine residual vector is stored)."""
    n = indptr.shape[0] - 1
    rc[:] = 0.0
    for i in range(n):
        s = b[i]
        for p in range(indptr[i], indptr[i + 1]):
            s -= data[p] * x[indices[p]]
        for q in range(pip[i], pip[i + 1]):
            rc[pj[q]] += px[q] * s


@njit(cache=True, parallel=True)
def prolong_add(pip, pj, px, ec, x):  # pragma: no cover - compiled
    n = pip.shape[0] - 1
    for i in prange(n):
        s = 0.0
        for q in range(pip[i], pip[i + 1]):
            s += px[q] * ec[pj[q]]
        x[i] += s


# --------------------------------------------------------------------------- vector ops
@njit(cache=True, parallel=True)
def dot(a, b):  # pragma: no cover - compiled
    s = 0.0
    for i in prange(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit(cache=True, parallel=True)
def axpy2_norm(x, r, p, q, alpha):  # pragma: no cover - compiled
    """x += alpha p; r -= alpha q; return ||r||^2."""
    s = 0.0
    for i in prange(x.shape[0]):
        x[i] += alpha * p[i]
        ri = r[i] - alpha * q[i]
        r[i] = ri
        s += ri * ri
    return s


@njit(cache=True, parallel=True)
def xpby(z, beta, p):  # pragma: no cover - compiled
    """p = z + beta p."""
    for i in prange(p.shape[0]):
        p[i] = z[i] + beta * p[i]


@njit(cache=True, parallel=True)
def bicg_p(r, beta, omega, v, p):  # pragma: no cover - compiled
    """p = r + beta (p - omega v)."""
    for i in prange(p.shape[0]):
        p[i] = r[i] + beta * (p[i] - omega * v[i])


@njit(cache=True, parallel=True)
def axpy_to_norm(r, alpha, v, s):  # pragma: no cover - compiled
    """s = r - alpha v; return ||s||^2."""
    acc = 0.0
    for i in prange(r.shape[0]):
        si = r[i] - alpha * v[i]
        s[i] = si
        acc += si * si
    return acc


@njit(cache=True, parallel=True)
def bicg_update(x, alpha, phat, omega, shat, s, t, r):  # pragma: no cover - compiled
    """x += alpha phat + omega shat; r = s - omega t; return ||r||^2."""
    acc = 0.0
    for i in prange(x.shape[0]):
        x[i] += alpha * phat[i] + omega * shat[i]
        ri = s[i] - omega * t[i]
        r[i] = ri
        acc += ri * ri
    return acc


# --------------------------------------------------------------------------- smoothers
@njit(cache=True)
def gs_forward(indptr, indices, data, invdiag, x, b, sweeps):  # pragma: no cover
    n = indptr.shape[0] - 1
    for _ in range(sweeps):
        for i in range(n):
            s = b[i]
            for p in range(indptr[i], indptr[i + 1]):
                s -= data[p] * x[indices[p]]
            x[i] += s * invdiag[i]


@njit(cache=True)
def gs_backward(indptr, indices, data, invdiag, x, b, sweeps):  # pragma: no cover
    n = indptr.shape[0] - 1
    for _ in range(sweeps):
        for t in range(n):
            i = n - 1 - t
            s = b[i]
            for p in range(indptr[i], indptr[i + 1]):
                s -= data[p] * x[indices[p]]
            x[i] += s * invdiag[i]


@njit(cache=True)
def gs_forward_zero(indptr, indices, data, invdiag, x, b):  # pragma: no cover
    """One forward sweep from x = 0 (x is overwritten; entries above i are still zero)."""
    n = indptr.shape[0] - 1
    for i in range(n):
        x[i] = 0.0
    for i in range(n):
        s = b[i]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j < i:
                s -= data[p] * x[j]
        x[i] = s * invdiag[i]


@njit(cache=True)
def ordered_substitution(indptr, indices, data, invdiag, order, x, b):  # pragma: no cover
    """One Gauss–Seidel sweep in the given order (exact when the order is topological)."""
    for t in range(order.shape[0]):
        i = order[t]
        s = b[i]
        for p in range(indptr[i], indptr[i + 1]):
            s -= data[p] * x[indices[p]]
        x[i] += s * invdiag[i]


@njit(cache=True)
def topological_order(indptr, indices, data, n):  # pragma: no cover - compiled
    """Kahn order of the dependency graph (row i depends on j when a_ij != 0, j != i).

    Returns (order, count); count < n when the graph has a cycle (order[:count] is valid).
    """
    indeg = np.zeros(n, np.int32)
    cnt = np.zeros(n + 1, np.int64)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j != i and data[p] != 0.0:
                indeg[i] += 1
                cnt[j + 1] += 1
    for j in range(n):
        cnt[j + 1] += cnt[j]
    dep = np.empty(cnt[n], np.int32)  # dep[cnt[j]:cnt[j+1]] = rows depending on j
    fill = cnt[:-1].copy()
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j != i and data[p] != 0.0:
                dep[fill[j]] = i
                fill[j] += 1
    order = np.empty(n, np.int32)
    head = 0
    tail = 0
    for i in range(n):
        if indeg[i] == 0:
            order[tail] = i
            tail += 1
    while head < tail:
        j = order[head]
        head += 1
        for q in range(cnt[j], cnt[j + 1]):
            i = dep[q]
            indeg[i] -= 1
            if indeg[i] == 0:
                order[tail] = i
                tail += 1
    return order, tail


# --------------------------------------------------------------------------- setup
@njit(cache=True)
def _find(parent, i):  # pragma: no cover - compiled
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def box_aggregate(indptr, indices, data, coords, cshape):  # pragma: no cover - compiled
    """Aggregate nodes by the 2^n box of their coordinates, split into connected pieces.

    coords: (n, ndim) int32 box coordinates of this level; cshape: coarse box-grid shape.
    Returns (agg, nc, ccoords).
    """
    n, nd = coords.shape
    box = np.empty(n, np.int64)
    for i in range(n):
        b = 0
        for a in range(nd):
            b = b * cshape[a] + coords[i, a] // 2
        box[i] = b
    parent = np.arange(n).astype(np.int32)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j != i and data[p] != 0.0 and box[j] == box[i]:
                ri = _find(parent, i)
                rj = _find(parent, j)
                if ri != rj:
                    if ri < rj:
                        parent[rj] = ri
                    else:
                        parent[ri] = rj
    cid = np.full(n, -1, np.int32)
    agg = np.empty(n, np.int32)
    ccoords = np.empty((n, nd), np.int32)
    nc = 0
    for i in range(n):
        r = _find(parent, i)
        if cid[r] < 0:
            cid[r] = nc
            for a in range(nd):
                ccoords[nc, a] = coords[i, a] // 2
            nc += 1
        agg[i] = cid[r]
    return agg, nc, ccoords[:nc].copy()


@njit(cache=True)
def smoothed_prolongator(indptr, indices, data, invdiag, agg, omega):  # pragma: no cover
    """P = (I - omega D^-1 A) P_tent with the piecewise-constant P_tent of ``agg``."""
    n = indptr.shape[0] - 1
    cap = indptr[n] + n
    pip = np.zeros(n + 1, np.int64)
    pj = np.empty(cap, np.int32)
    px = np.empty(cap, np.float64)
    c = 0
    for i in range(n):
        start = c
        pj[c] = agg[i]
        px[c] = 1.0
        c += 1
        w = omega * invdiag[i]
        for p in range(indptr[i], indptr[i + 1]):
            J = agg[indices[p]]
            v = -w * data[p]
            found = False
            for t in range(start, c):
                if pj[t] == J:
                    px[t] += v
                    found = True
                    break
            if not found:
                pj[c] = J
                px[c] = v
                c += 1
        pip[i + 1] = c
    return pip, pj[:c].copy(), px[:c].copy()


@njit(cache=True)
def tentative_prolongator(agg):  # pragma: no cover - compiled
    n = agg.shape[0]
    pip = np.arange(n + 1).astype(np.int64)
    return pip, agg.copy(), np.ones(n, np.float64)


@njit(cache=True)
def transpose(indptr, indices, data, ncols):  # pragma: no cover - compiled
    n = indptr.shape[0] - 1
    nnz = indptr[n]
    tp = np.zeros(ncols + 1, np.int64)
    for p in range(nnz):
        tp[indices[p] + 1] += 1
    for j in range(ncols):
        tp[j + 1] += tp[j]
    fill = tp[:-1].copy()
    ti = np.empty(nnz, np.int32)
    tx = np.empty(nnz, np.float64)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            q = fill[j]
            ti[q] = i
            tx[q] = data[p]
            fill[j] = q + 1
    return tp, ti, tx


@njit(cache=True)
def spgemm(aip, aj, ax, bip, bj, bx, ncols):  # pragma: no cover - compiled
    """C = A B for CSR A (n x k), B (k x ncols); two passes with a marker array."""
    n = aip.shape[0] - 1
    marker = np.full(ncols, -1, np.int64)
    cip = np.zeros(n + 1, np.int64)
    for i in range(n):
        c = 0
        for p in range(aip[i], aip[i + 1]):
            k = aj[p]
            for q in range(bip[k], bip[k + 1]):
                col = bj[q]
                if marker[col] != i:
                    marker[col] = i
                    c += 1
        cip[i + 1] = cip[i] + c
    nnz = cip[n]
    cj = np.empty(nnz, np.int32)
    cx = np.empty(nnz, np.float64)
    marker[:] = -1
    for i in range(n):
        start = cip[i]
        pos = start
        for p in range(aip[i], aip[i + 1]):
            k = aj[p]
            a = ax[p]
            for q in range(bip[k], bip[k + 1]):
                col = bj[q]
                m = marker[col]
                if m < start:
                    marker[col] = pos
                    cj[pos] = col
                    cx[pos] = a * bx[q]
                    pos += 1
                else:
                    cx[m] += a * bx[q]
    return cip, cj, cx


@njit(cache=True)
def extract_diag(indptr, indices, data):  # pragma: no cover - compiled
    n = indptr.shape[0] - 1
    d = np.zeros(n, np.float64)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            if indices[p] == i:
                d[i] += data[p]
    return d


@njit(cache=True)
def gershgorin_dinv(indptr, indices, data, invdiag):  # pragma: no cover - compiled
    """Upper bound on the spectral radius of D^-1 A (max absolute row sum)."""
    n = indptr.shape[0] - 1
    best = 0.0
    for i in range(n):
        s = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            s += abs(data[p])
        s *= abs(invdiag[i])
        if s > best:
            best = s
    return best
