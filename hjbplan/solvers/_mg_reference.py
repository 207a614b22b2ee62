"""NumPy twins of the numba kernels in :mod:`hjbplan.solvers._mg_kernels` (the reference).

One function per kernel, same name, same arguments, same results (``tests/test_mg_kernels.py``
compares every pair). Used instead of the numba kernels when numba is not installed (through
:func:`hjbplan.solvers.linalg.kernels`): the whole-array ones (validation, symmetry tests, CSR
assembly, products, vector updates, aggregation, Galerkin products) are vectorised; the
inherently sequential ones (Gauss–Seidel sweeps, topological orders) are written as plain loops
or triangular solves — correct, but slow on large grids, which is why the solve itself falls
back to pyamg without numba.

CSR conventions as in the kernels: ``indptr`` int64, ``indices`` int32, the diagonal stored
inside the rows and separately (``invdiag``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.sparse.linalg import spsolve_triangular

__all__: list[str] = []  # private module


def _csr(indptr, indices, data, n=None):
    n = indptr.shape[0] - 1 if n is None else n
    return sp.csr_matrix((data, indices, indptr), shape=(n, n))


def _rows(indptr):
    n = indptr.shape[0] - 1
    return np.repeat(np.arange(n), np.diff(indptr))


# --------------------------------------------------------------------------- stencil -> CSR
def stencil_is_symmetric(W, col, rtol):
    m, k = W.shape
    for d in range(k):
        j = col[:, d]
        ok = j >= 0
        a = W[ok, d]
        b = W[j[ok], d ^ 1]
        if np.any(np.abs(a - b) > rtol * np.maximum(np.abs(a), np.abs(b))):
            return False
    return True


def stencil_has_two_cycle(W, col):
    for d in range(W.shape[1]):
        j = col[:, d]
        ok = (j >= 0) & (W[:, d] != 0.0)
        if np.any(W[j[ok], d ^ 1] != 0.0):
            return True
    return False


def stencil_to_csr(diag, W, col):
    m, k = W.shape
    keep = (col >= 0) & (W != 0.0)
    counts = 1 + keep.sum(axis=1)
    indptr = np.zeros(m + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    # each row: the diagonal first, then the kept neighbours in column order
    idx = np.concatenate([np.arange(m)[:, None], np.where(keep, col, -1)], axis=1)
    val = np.concatenate([diag[:, None], -W], axis=1)
    sel = np.concatenate([np.ones((m, 1), bool), keep], axis=1)
    return indptr, idx[sel].astype(np.int32), val[sel].astype(np.float64)


def stencil_two_way_fraction(W, col):
    tot = two = 0
    for d in range(W.shape[1]):
        j = col[:, d]
        ok = (j >= 0) & (W[:, d] != 0.0)
        tot += int(ok.sum())
        two += int(np.count_nonzero(W[j[ok], d ^ 1] != 0.0))
    return two / tot if tot > 0 else 1.0


def validate_stencil(diag, W, col):
    """0 if valid, else the code of the first failing check (1 diag, 2 W, 3 col range, 4 self)."""
    m = diag.shape[0]
    inrange = (col >= 0) & (col < m)
    back = np.stack([col[np.where(inrange[:, c], col[:, c], 0), c ^ 1] for c in range(col.shape[1])],
                    axis=1)
    bad = (~((diag > 0.0) & np.isfinite(diag)) | ~np.all((W >= 0.0) & np.isfinite(W), axis=1)
           | np.any((col < -1) | (col >= m), axis=1) | np.any(col == np.arange(m)[:, None], axis=1)
           | np.any(inrange & (back != np.arange(m)[:, None]), axis=1))
    rows = np.flatnonzero(bad)
    if rows.size == 0:
        return 0
    i = rows[0]  # the kernel stops at the first bad row: diag, then column by column
    if not (diag[i] > 0.0) or not np.isfinite(diag[i]):
        return 1
    for c in range(W.shape[1]):
        w, j = W[i, c], col[i, c]
        if not (w >= 0.0) or not np.isfinite(w):
            return 2
        if j < -1 or j >= m:
            return 3
        if j == i:
            return 4
        if j >= 0 and col[j, c ^ 1] != i:
            return 5
    return 0  # pragma: no cover - unreachable


# --------------------------------------------------------------------------- products
def matvec(indptr, indices, data, x, y):
    y[:] = _csr(indptr, indices, data) @ x


# --------------------------------------------------------------------------- vector ops
def scatter_absmax(pos, v, g):
    g[pos] = v
    return absmax(v)


def gather(pos, g, v):
    v[:] = g[pos]


def dot(a, b):
    return float(np.dot(a, b))


def absmax(a):
    return float(np.max(np.abs(a), initial=0.0))


def axpy2_norm_max(x, r, p, q, alpha):
    x += alpha * p
    r -= alpha * q
    return float(np.dot(r, r)), absmax(r)


def bicg_p(r, beta, omega, v, p):
    p[:] = r + beta * (p - omega * v)


def axpy_to_norm(r, alpha, v, s):
    s[:] = r - alpha * v
    return float(np.dot(s, s))


def bicg_update(x, alpha, phat, omega, shat, s, t, r):
    x += alpha * phat + omega * shat
    r[:] = s - omega * t
    return float(np.dot(r, r))


def axpy(x, alpha, y):
    x += alpha * y


# --------------------------------------------------------------------------- smoothers
def _split(indptr, indices, data, invdiag):
    """(D + L, U) of a CSR matrix with D = 1/invdiag (the kernels' update x += s·invdiag)."""
    A = _csr(indptr, indices, data).tocoo()
    n = A.shape[0]
    Dm = sp.diags(1.0 / invdiag)
    off = A.row != A.col
    Aoff = sp.csr_matrix((A.data[off], (A.row[off], A.col[off])), shape=(n, n))
    Ad = sp.csr_matrix((A.data[~off], (A.row[~off], A.col[~off])), shape=(n, n))
    return Aoff, Ad, Dm


def gs_backward(indptr, indices, data, invdiag, x, b, sweeps):
    Aoff, Ad, Dm = _split(indptr, indices, data, invdiag)
    L = sp.tril(Aoff, -1, format="csr")
    U = sp.triu(Aoff, 1, format="csr")
    for _ in range(sweeps):
        rhs = b - L @ x - Ad @ x + Dm @ x
        x[:] = spsolve_triangular((Dm + U).tocsr(), rhs, lower=False)


def gs_forward_zero(indptr, indices, data, invdiag, x, b):
    Aoff, _, Dm = _split(indptr, indices, data, invdiag)
    L = sp.tril(Aoff, -1, format="csr")
    x[:] = spsolve_triangular((Dm + L).tocsr(), b, lower=True)


def ordered_substitution(indptr, indices, data, invdiag, order, x, b):
    for i in order:
        lo, hi = indptr[i], indptr[i + 1]
        s = b[i] - np.dot(data[lo:hi], x[indices[lo:hi]])
        x[i] += s * invdiag[i]


def ordered_sweep_zero(indptr, indices, data, invdiag, order, x, b):
    x[:] = 0.0
    ordered_substitution(indptr, indices, data, invdiag, order, x, b)


def _kahn(n, edges_from, edges_to, release_cycles):
    """Kahn's order; row i depends on j for each edge (j -> i), repeated edges counted."""
    indeg = np.bincount(edges_to, minlength=n)
    o = np.argsort(edges_from, kind="stable")
    ptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(edges_from, minlength=n), out=ptr[1:])
    dep = edges_to[o]
    order: list[int] = [int(i) for i in np.flatnonzero(indeg == 0)]
    placed = np.zeros(n, bool)
    placed[order] = True
    head, nxt = 0, 0
    while head < len(order) or (release_cycles and len(order) < n):
        if head == len(order):  # a cycle: release the lowest unplaced node
            while placed[nxt]:
                nxt += 1
            order.append(nxt)
            placed[nxt] = True
        j = order[head]
        head += 1
        for i in dep[ptr[j]:ptr[j + 1]]:
            indeg[i] -= 1
            if indeg[i] == 0 and not placed[i]:
                order.append(int(i))
                placed[i] = True
    return np.array(order, np.int32)


def topological_order(indptr, indices, data, n):
    rows = _rows(indptr)
    dep = (indices != rows) & (data != 0.0)
    order = _kahn(n, indices[dep].astype(np.int64), rows[dep], False)
    out = np.empty(n, np.int32)
    out[: order.size] = order
    return out, order.size


def upwind_order(indptr, indices, data, n):
    rows = _rows(indptr)
    A = sp.csr_matrix((np.abs(data), indices.copy(), indptr.copy()), shape=(n, n))
    A.sum_duplicates()
    live = (indices != rows) & (data != 0.0)
    a = np.abs(data)
    # |a_ji| summed over the stored entries of row j in column i (duplicates included)
    b = np.asarray(A[indices.astype(np.int64), rows]).ravel()
    keep = live & ((a > b) | ((a == b) & (rows > indices)))
    return _kahn(n, indices[keep].astype(np.int64), rows[keep], True)


# --------------------------------------------------------------------------- setup
def free_coords(free, shape):
    idx = np.unravel_index(np.flatnonzero(free), tuple(int(s) for s in shape))
    return np.ascontiguousarray(np.array(idx, dtype=np.int32).T.reshape(-1, len(shape)))


def box_aggregate(indptr, indices, data, coords, cshape):
    n, nd = coords.shape
    box = np.zeros(n, np.int64)
    for a in range(nd):
        box = box * cshape[a] + coords[:, a] // 2
    rows = _rows(indptr)
    link = (indices != rows) & (data != 0.0) & (box[indices] == box[rows])
    G = sp.csr_matrix((np.ones(int(link.sum())), (rows[link], indices[link])), shape=(n, n))
    _, lab = csgraph.connected_components(G, directed=True, connection="weak")
    # number the pieces by their first node, as the kernel's union–find does
    _, first = np.unique(lab, return_index=True)
    rank = np.empty(first.size, np.int32)
    rank[np.argsort(np.argsort(first))] = np.arange(first.size, dtype=np.int32)
    agg = rank[lab].astype(np.int32)
    nc = int(first.size)
    ccoords = (coords[np.sort(first)] // 2).astype(np.int32)
    return agg, nc, ccoords


def galerkin_aggregate(indptr, indices, data, agg, nc):
    n = indptr.shape[0] - 1
    P = sp.csr_matrix((np.ones(n), (np.arange(n), agg)), shape=(n, nc))
    Ac = (P.T @ _csr(indptr, indices, data) @ P).tocsr()
    Ac.sum_duplicates()
    Ac.sort_indices()
    return (Ac.indptr.astype(np.int64), Ac.indices.astype(np.int32), Ac.data.astype(np.float64),
            Ac.diagonal().astype(np.float64))


def residual_restrict_agg(indptr, indices, data, x, b, agg, rc):
    r = b - _csr(indptr, indices, data) @ x
    rc[:] = np.bincount(agg, weights=r, minlength=rc.shape[0])


def prolong_agg(agg, ec, x, alpha):
    x += alpha * ec[agg]


def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


# --------------------------------------------------------------------------- matrix-free fine level
def _stencil_matrix(diag, W, col):
    indptr, indices, data = stencil_to_csr(diag, W, col)
    return _csr(indptr, indices, data)


def stencil_residual_norm(diag, W, col, x, b, r):
    r[:] = b - _stencil_matrix(diag, W, col) @ x
    return float(np.dot(r, r))


def stencil_matvec_dot(diag, W, col, x, y):
    y[:] = _stencil_matrix(diag, W, col) @ x
    return float(np.dot(x, y))


def _stencil_gs_forward_zero(invdiag, W, col, x, b):
    indptr, indices, data = stencil_to_csr(1.0 / invdiag, W, col)  # (its diagonal is not read)
    gs_forward_zero(indptr, indices, data, invdiag, x, b)


def stencil_gs_backward(invdiag, W, col, x, b):
    indptr, indices, data = stencil_to_csr(1.0 / invdiag, W, col)
    gs_backward(indptr, indices, data, invdiag, x, b, 1)


def stencil_gs_backward_matvec(diag, invdiag, W, col, x, b, y):
    stencil_gs_backward(invdiag, W, col, x, b)
    y[:] = _stencil_matrix(diag, W, col) @ x


def krylov_direction(z, y, beta, p, q, r):
    p *= beta
    p += z
    q *= beta
    q += y
    return float(np.dot(p, q)), float(np.dot(r, p)), float(np.dot(q, q)), float(np.dot(r, q))


def stencil_gs_forward_restrict(invdiag, W, col, x, b, agg, rc):
    _stencil_gs_forward_zero(invdiag, W, col, x, b)
    stencil_residual_restrict(1.0 / invdiag, W, col, x, b, agg, rc)


def stencil_residual_restrict(diag, W, col, x, b, agg, rc):
    r = b - _stencil_matrix(diag, W, col) @ x
    rc[:] = np.bincount(agg, weights=r, minlength=rc.shape[0])


def stencil_to_coarse_csr(diag, W, col, agg, nc):
    indptr, indices, data = stencil_to_csr(diag, W, col)
    return galerkin_aggregate(indptr, indices, data, agg, nc)


def _positions(cip, cj, rows, cols):
    """Position of entry (rows[t], cols[t]) within its row of the CSR (cip, cj), or −1."""
    nc = cip.shape[0] - 1
    crow = _rows(cip)
    key = crow.astype(np.int64) * max(nc, 1) + cj
    o = np.argsort(key, kind="stable")
    want = rows.astype(np.int64) * max(nc, 1) + cols
    at = np.minimum(np.searchsorted(key[o], want), max(key.size - 1, 0))
    hit = key.size > 0
    found = o[at] if hit else np.zeros(want.size, np.int64)
    ok = (key[found] == want) if hit else np.zeros(want.size, bool)
    return np.where(ok, found - cip[rows], -1)


def _coarse_offsets(W, col, agg, cip, cj):
    m, k = W.shape
    off = np.zeros((m, k), np.uint8)
    if np.any(np.diff(cip) > 255):
        return False, off
    link = col >= 0
    if np.any(W[link] == 0.0):
        return False, off
    i, d = np.nonzero(link)
    q = _positions(cip, cj, agg[i], agg[col[i, d]])
    if np.any(q < 0):
        return False, off
    off[i, d] = q
    return True, off


def stencil_to_coarse_csr_kept(diag, W, col, agg, nc):
    cip, cj, cx, cdiag = stencil_to_coarse_csr(diag, W, col, agg, nc)
    # each row's diagonal first (as in the kernel's rows: coarse_values reads it there)
    crow = _rows(cip)
    o = np.lexsort((cj != crow, crow))
    cj, cx = cj[o], cx[o]
    ok, off = _coarse_offsets(W, col, agg, cip, cj)
    return cip, cj, cx, cdiag, ok, off


def coarse_values(diag, W, col, off, agg, cip):
    nc = cip.shape[0] - 1
    cx = np.full(cip[nc], -0.0)
    cx[cip[:-1]] = 0.0
    link = col >= 0
    if np.any(W[link] == 0.0):
        return False, cx, np.empty(nc)
    r0 = cip[agg].astype(np.int64)
    # per node: its diagonal (first in its coarse row), then its links in order (the kernel's
    # order of additions)
    tgt = np.concatenate([r0[:, None], np.where(link, r0[:, None] + off, -1)], axis=1).ravel()
    val = np.concatenate([diag[:, None], np.where(link, -W, 0.0)], axis=1).ravel()
    keep = tgt >= 0
    np.add.at(cx, tgt[keep], val[keep])
    return True, cx, cx[cip[:-1]].copy()


def galerkin_offsets(indptr, indices, agg, cip, cj):
    nc = cip.shape[0] - 1
    off = np.zeros(indptr[-1], np.uint8)
    dpos = np.full(nc, -1, np.int64)
    if np.any(np.diff(cip) > 255):
        return False, off, dpos
    crow = _rows(cip)
    d = np.flatnonzero(cj == crow)
    dpos[crow[d]] = d
    rows = _rows(indptr)
    off[:] = _positions(cip, cj, agg[rows], agg[indices])
    return True, off, dpos


def galerkin_values(indptr, data, agg, off, cip, dpos):
    nc = cip.shape[0] - 1
    cx = np.full(cip[nc], -0.0)
    rows = _rows(indptr)
    np.add.at(cx, cip[agg[rows]] + off, data)
    cdiag = np.where(dpos >= 0, cx[np.maximum(dpos, 0)] if cx.size else 0.0, 0.0)
    return cx, cdiag


def stencil_box_aggregate(W, col, coords, cshape):
    m = W.shape[0]
    indptr, indices, data = stencil_to_csr(np.ones(m), W, col)
    # a link counts when it carries weight in either direction, as in the kernel
    return box_aggregate(indptr, indices, data, coords, cshape)


# --------------------------------------------------------------------------- red–black grid level
def _rb_index(shape):
    """(colour, row, column) → column of the padded grid: J = 2h + (k + c) % 2."""
    _, ny2, n = shape
    c = np.arange(2)[:, None, None]
    k = np.arange(ny2)[None, :, None]
    h = np.arange(n)[None, None, :]
    return np.broadcast_to(k, shape), 2 * h + (k + c) % 2


def _rb_full(v):
    """The red–black array ``v`` (2, ny2, n) as the padded grid (ny2, 2n)."""
    K, J = _rb_index(v.shape)
    g = np.zeros((v.shape[1], 2 * v.shape[2]), v.dtype)
    g[K, J] = v
    return g


def _rb_nbsum(g):
    s = np.zeros_like(g)
    s[1:] += g[:-1]
    s[:-1] += g[1:]
    s[:, 1:] += g[:, :-1]
    s[:, :-1] += g[:, 1:]
    return s


def _rb_back(g, shape):
    K, J = _rb_index(shape)
    return g[K, J]


def _rb_colour(shape):
    """The black cells of the padded grid."""
    _, ny2, n = shape
    return (np.arange(ny2)[:, None] + np.arange(2 * n)[None, :]) % 2 == 1


def rb_forward_restrict(q, b, x, aggR, rc, tmp, d=4.0):
    G, B = _rb_full(q), _rb_full(b)
    black = _rb_colour(q.shape)
    X = np.where(black, 0.0, G * B)
    X = np.where(black, G * (B + _rb_nbsum(X)), X)
    x[...] = _rb_back(X, q.shape)
    r = d * q[0] * _rb_back(_rb_nbsum(np.where(black, X, 0.0)), q.shape)[0]
    rc[:] = 0.0
    np.add.at(rc, aggR.ravel(), r.ravel())


def rb_backward_matvec(q, b, x, aggR, xc, y, tmp, d=4.0):
    G, B = _rb_full(q), _rb_full(b)
    black = _rb_colour(q.shape)
    x[0] += d * q[0] * xc[aggR]
    X = _rb_full(x)
    X = np.where(black, G * (B + _rb_nbsum(X)), X)
    X = np.where(black, X, G * (B + _rb_nbsum(X)))
    x[...] = _rb_back(X, q.shape)
    y[...] = _rb_back(d * G * (d * X - _rb_nbsum(X)), q.shape)


def rb_backward(q, b, x, aggR, xc, tmp, d=4.0):
    y = np.zeros_like(x)
    rb_backward_matvec(q, b, x, aggR, xc, y, tmp, d)


def rb_residual_norm(q, b, x, r, tmp, d=4.0):
    G, B, X = _rb_full(q), _rb_full(b), _rb_full(x)
    r[...] = _rb_back(d * G * (B - d * X + _rb_nbsum(X)), q.shape)
    return float(np.sum(r * r))


def rb_layout(free, diag, W, col, agg, dg=4.0):
    ny, nx = free.shape
    m = diag.shape[0]
    ny2, n = ny + 2, (nx + 3) // 2
    bad = (False, np.zeros(0, np.int64), np.zeros((2, 0, 0)), np.zeros((0, 0), np.int32))
    idx = np.full((ny, nx), -1, np.int64)
    idx[free] = np.arange(np.count_nonzero(free))
    if np.count_nonzero(free) != m or W.shape[1] != 4 or np.any(diag != dg):
        return bad
    pad = np.pad(idx, 1, constant_values=-1)
    kk, jj = np.nonzero(free)
    expect = np.stack([pad[kk, jj + 1], pad[kk + 2, jj + 1], pad[kk + 1, jj], pad[kk + 1, jj + 2]], 1)
    if np.any(col != expect) or np.any(W[expect >= 0] != 1.0):
        return bad
    c = (kk + jj) % 2
    h = (jj + 1) // 2
    pos = (c * ny2 + kk + 1) * n + h
    q = np.zeros((2, ny2, n))
    q.ravel()[pos] = 1.0 / dg
    aggR = np.zeros((ny2, n), np.int32)
    red = c == 0
    aggR[kk[red] + 1, h[red]] = agg[red]
    return True, pos, q, aggR


# --------------------------------------------------------------------------- ELL coarse levels
def ell_from_csr(indptr, indices, data, width):
    n = indptr.shape[0] - 1
    rows = _rows(indptr)
    off = indices != rows
    cnt = np.bincount(rows[off], minlength=n)
    if n and cnt.max(initial=0) > width:
        return False, np.empty((0, width), np.int32), np.zeros((0, width), data.dtype), 0
    ecol = np.repeat(np.arange(n, dtype=np.int32)[:, None], width, axis=1)
    ea = np.zeros((n, width), data.dtype)
    r = rows[off]
    slot = np.arange(r.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)  # CSR order within the row
    ecol[r, slot] = indices[off]
    ea[r, slot] = data[off]
    band = int(np.max(indices[off].astype(np.int64) - r, initial=0))
    return True, ecol, ea, band


def ell_values(indptr, indices, data, ea):
    n = indptr.shape[0] - 1
    rows = _rows(indptr)
    off = indices != rows
    cnt = np.bincount(rows[off], minlength=n)
    r = rows[off]
    slot = np.arange(r.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    ea[:] = 0.0
    ea[r, slot] = data[off]


def _ell_csr(ecol, ea, diag):
    """The CSR (diagonal first in each row) of an ELL level."""
    n, w = ecol.shape
    indptr = np.arange(0, (w + 1) * n + 1, w + 1, dtype=np.int64)
    indices = np.concatenate([np.arange(n, dtype=np.int32)[:, None], ecol], axis=1).ravel()
    data = np.concatenate([diag[:, None].astype(ea.dtype), ea], axis=1).ravel()
    return indptr, indices.astype(np.int32), data


def ell_forward_zero_restrict(ecol, ea, band, invdiag, x, b, agg, rc):
    indptr, indices, data = _ell_csr(ecol, ea, 1.0 / invdiag)
    gs_forward_zero(indptr, indices, data, invdiag, x, b)
    rc[:] = 0.0
    np.add.at(rc, agg, b - _csr(indptr, indices, data) @ x)


def ell_backward_matvec(ecol, ea, diag, invdiag, x, b, y):
    indptr, indices, data = _ell_csr(ecol, ea, diag)
    gs_backward(indptr, indices, data, invdiag, x, b, 1)
    y[:] = _csr(indptr, indices, data) @ x


def hyb_from_csr(indptr, indices, data, width):
    n = indptr.shape[0] - 1
    rows = _rows(indptr)
    off = indices != rows
    r, c, v = rows[off], indices[off], data[off]
    cnt = np.bincount(r, minlength=n)
    slot = np.arange(r.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)  # CSR order within the row
    in_ell = slot < width
    ecol = np.repeat(np.arange(n, dtype=np.int32)[:, None], width, axis=1)
    ea = np.zeros((n, width), data.dtype)
    ecol[r[in_ell], slot[in_ell]] = c[in_ell]
    ea[r[in_ell], slot[in_ell]] = v[in_ell]
    optr = np.concatenate([[0], np.cumsum(np.maximum(cnt - width, 0))]).astype(np.int64)
    band = int(np.max(c.astype(np.int64) - r, initial=0))
    return ecol, ea, band, optr, c[~in_ell].astype(np.int32), v[~in_ell].astype(data.dtype)


def _hyb_csr(ecol, ea, optr, ocol, oa, diag):
    """The CSR (diagonal, ELL slots, overflow entries in each row) of a hybrid level."""
    n, w = ecol.shape
    over = np.diff(optr)
    indptr = np.concatenate([[0], np.cumsum(w + 1 + over)]).astype(np.int64)
    rows = np.concatenate([np.repeat(np.arange(n), w + 1), np.repeat(np.arange(n), over)])
    cols = np.concatenate([np.concatenate([np.arange(n)[:, None], ecol], axis=1).ravel(), ocol])
    vals = np.concatenate([np.concatenate([diag[:, None].astype(ea.dtype), ea], axis=1).ravel(),
                           oa])
    order = np.argsort(rows, kind="stable")
    return indptr, cols[order].astype(np.int32), vals[order]


def hyb_forward_zero_restrict(ecol, ea, band, optr, ocol, oa, invdiag, x, b, agg, rc):
    indptr, indices, data = _hyb_csr(ecol, ea, optr, ocol, oa, 1.0 / invdiag)
    gs_forward_zero(indptr, indices, data, invdiag, x, b)
    rc[:] = 0.0
    np.add.at(rc, agg, b - _csr(indptr, indices, data) @ x)


def hyb_backward_matvec(ecol, ea, optr, ocol, oa, diag, invdiag, x, b, y):
    indptr, indices, data = _hyb_csr(ecol, ea, optr, ocol, oa, diag)
    gs_backward(indptr, indices, data, invdiag, x, b, 1)
    y[:] = _csr(indptr, indices, data) @ x


# --------------------------------------------------------------------------- weighted red–black level
def _rbw_nbsum(wts, g):
    """Σ_d w_d · (neighbour d of each cell) on the padded grid (weights as full grids)."""
    s = np.zeros_like(g)
    s[1:] += wts[0][1:] * g[:-1]
    s[:-1] += wts[1][:-1] * g[1:]
    s[:, 1:] += wts[2][:, 1:] * g[:, :-1]
    s[:, :-1] += wts[3][:, :-1] * g[:, 1:]
    return s


def rbw_forward_restrict(wts, invd, b, x, agg, rc, tmp):
    Wf = [_rb_full(w) for w in wts]
    Q, B = _rb_full(invd), _rb_full(b)
    black = _rb_colour(invd.shape)
    X = np.where(black, 0, Q * B).astype(x.dtype)
    X = np.where(black, Q * (B + _rbw_nbsum(Wf, X)), X).astype(x.dtype)
    x[...] = _rb_back(X, invd.shape)
    r = _rb_back(_rbw_nbsum(Wf, np.where(black, X, 0).astype(x.dtype)), invd.shape)[0]
    rc[:] = 0.0
    np.add.at(rc, agg.ravel(), r.ravel())


def rbw_backward_matvec(wts, dg, invd, b, x, agg, xc, y, tmp):
    Wf = [_rb_full(w) for w in wts]
    Q, B, D = _rb_full(invd), _rb_full(b), _rb_full(dg)
    black = _rb_colour(invd.shape)
    x[0] += xc[agg]
    X = _rb_full(x)
    X = np.where(black, Q * (B + _rbw_nbsum(Wf, X)), X).astype(x.dtype)
    X = np.where(black, X, Q * (B + _rbw_nbsum(Wf, X))).astype(x.dtype)
    x[...] = _rb_back(X, invd.shape)
    y[...] = _rb_back(D * X - _rbw_nbsum(Wf, X), invd.shape)


def rbw_layout(coords, shape, agg, nc, indptr, indices, data, agg2):
    ny, nx = int(shape[0]), int(shape[1])
    by, bx = (ny + 1) // 2, (nx + 1) // 2
    ny2, n = by + 2, (bx + 3) // 2
    dt = data.dtype
    bad = (False, np.zeros(0, np.int64), np.zeros((4, 2, 0, 0), dt), np.zeros((2, 0, 0), dt),
           np.zeros((2, 0, 0), dt), np.zeros((0, 0), np.int32), np.zeros((0, 2), np.int32))
    kk, jj = coords[:, 0].astype(np.int64), coords[:, 1].astype(np.int64)
    boxflat = (kk // 2) * bx + jj // 2
    # every aggregate in one box, every box one aggregate
    first = np.full(nc, -1, np.int64)
    first[agg[::-1]] = boxflat[::-1]
    if np.any(first[agg] != boxflat):
        return bad
    owner = np.full(by * bx, -1, np.int64)
    owner[boxflat] = agg
    if np.any(owner[boxflat] != agg):
        return bad
    bk, bj = first // bx + 1, first % bx + 1
    c = (bk + bj) % 2
    h = bj // 2
    pos1 = (c * ny2 + bk) * n + h
    rows = _rows(indptr)
    dk, dj = bk[indices] - bk[rows], bj[indices] - bj[rows]
    d = np.select([(dk == -1) & (dj == 0), (dk == 1) & (dj == 0), (dk == 0) & (dj == -1),
                   (dk == 0) & (dj == 1), (dk == 0) & (dj == 0)], [0, 1, 2, 3, 4], -1)
    if np.any(d < 0) or np.any((d == 4) != (indices == rows)):
        return bad
    wts = np.zeros((4, 2, ny2, n), dt)
    dg = np.zeros((2, ny2, n), dt)
    off = d < 4
    np.add.at(wts, (d[off], c[rows[off]], bk[rows[off]], h[rows[off]]), -data[off])
    np.add.at(dg, (c[rows[~off]], bk[rows[~off]], h[rows[~off]]), data[~off])
    invd = np.zeros_like(dg)
    np.divide(1.0, dg, out=invd, where=dg > 0)
    aggR2 = np.zeros((ny2, n), np.int32)
    red = c == 0
    aggR2[bk[red], h[red]] = agg2[red]
    ccoords = np.stack([first // bx, first % bx], 1).astype(np.int32)
    return True, pos1, wts, dg, invd, aggR2, ccoords
