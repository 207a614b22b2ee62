"""Numba kernels for :mod:`hjbplan.solvers.multigrid` (private; imported only when numba is installed;
the σ ≈ 0 ordering kernels live in :mod:`._mg_order_kernels`, the matrix-free fine level in
:mod:`._mg_fine_kernels`; both are re-exported here).

Every matrix here is CSR with the diagonal stored inside the rows *and* separately
(``diag``), ``indptr`` int64, ``indices`` int32, ``data`` float64. All kernels are
``cache=True`` so the compile cost is paid once per machine, not once per process.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hjbplan.solvers._mg_fine_kernels import (  # noqa: F401 - the fine level, one namespace
    by_width,
    krylov_direction,
    rb_backward,
    rb_backward_matvec,
    rb_forward_restrict,
    rb_layout,
    rb_residual_norm,
    rbw_backward_matvec,
    rbw_forward_restrict,
    rbw_layout,
    stencil_gs_backward,
    stencil_gs_backward_matvec,
    stencil_gs_forward_restrict,
    stencil_matvec_dot,
    stencil_residual_norm,
    stencil_residual_restrict,
)
from hjbplan.solvers._mg_order_kernels import (  # noqa: F401 - the σ ≈ 0 kernels, one namespace
    ordered_substitution,
    ordered_sweep_zero,
    topological_order,
    upwind_order,
)

__all__: list[str] = []  # private module

_I32 = np.int32


# --------------------------------------------------------------------------- stencil -> CSR
@njit(cache=True)
def stencil_is_symmetric(W, col, rtol):  # pragma: no cover - compiled
    """True when W[i, d] == W[col[i, d], d ^ 1] (relative tolerance rtol) for all links."""
    m, k = W.shape
    for i in range(m):
        for d in range(k):
            j = col[i, d]
            if j < 0:
                continue
            a = W[i, d]
            b = W[j, d ^ 1]
            if abs(a - b) > rtol * max(abs(a), abs(b)):
                return False
    return True


@njit(cache=True)
def stencil_has_two_cycle(W, col):  # pragma: no cover - compiled
    """True when some link carries weight in both directions (so the graph is not a DAG)."""
    m, k = W.shape
    for i in range(m):
        for d in range(k):
            j = col[i, d]
            if j >= 0 and W[i, d] != 0.0 and W[j, d ^ 1] != 0.0:
                return True
    return False


@njit(cache=True)
def stencil_to_csr(diag, W, col):  # pragma: no cover - compiled
    """CSR of A = diag - sum W x[nb]; zero weights and boundary (-1) links dropped."""
    m, k = W.shape
    indptr = np.zeros(m + 1, np.int64)
    for i in range(m):
        c = 1
        for d in range(k):
            if col[i, d] >= 0 and W[i, d] != 0.0:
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
            j = col[i, d]
            if j >= 0 and W[i, d] != 0.0:
                indices[p] = j
                data[p] = -W[i, d]
                p += 1
    return indptr, indices, data


# --------------------------------------------------------------------------- products
@njit(cache=True)
def matvec(indptr, indices, data, x, y):  # pragma: no cover - compiled
    n = indptr.shape[0] - 1
    for i in range(n):
        s = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            s += data[p] * x[indices[p]]
        y[i] = s


# --------------------------------------------------------------------------- vector ops
@njit(cache=True)
def scatter_absmax(pos, v, g):  # pragma: no cover - compiled
    """g[pos] = v (a flat grid vector from one value per unknown; the other entries kept) and
    return max |v_i| (NaN when an entry is NaN): :func:`absmax` in the same pass (the Laplace
    preconditioner's scaling test reads it)."""
    s = 0.0
    nan = False
    for i in range(pos.shape[0]):
        x = v[i]
        g[pos[i]] = x
        a = abs(x)
        if a > s:
            s = a
        elif a != a:
            nan = True
    return math.nan if nan else s


@njit(cache=True)
def gather(pos, g, v):  # pragma: no cover - compiled
    """v = g[pos] (the unknowns' values of a flat grid vector)."""
    for i in range(pos.shape[0]):
        v[i] = g[pos[i]]


@njit(cache=True)
def dot(a, b):  # pragma: no cover - compiled
    """a . b with four running sums (a fixed order, so deterministic; not one long add chain)."""
    n = a.shape[0]
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    n4 = n - n % 4
    for i in range(0, n4, 4):
        s0 += a[i] * b[i]
        s1 += a[i + 1] * b[i + 1]
        s2 += a[i + 2] * b[i + 2]
        s3 += a[i + 3] * b[i + 3]
    for i in range(n4, n):
        s0 += a[i] * b[i]
    return (s0 + s1) + (s2 + s3)


@njit(cache=True)
def absmax(a):  # pragma: no cover - compiled
    """max |a_i| (0 for an empty array; NaN when an entry is NaN), one pass, no temporary."""
    s = 0.0
    for i in range(a.shape[0]):
        v = abs(a[i])
        if v != v:
            return v
        if v > s:
            s = v
    return s


@njit(cache=True)
def axpy2_norm_max(x, r, p, q, alpha):  # pragma: no cover - compiled
    """x += alpha p; r -= alpha q; return (||r||^2, max |r_i|) (the max: the preconditioner's
    scale check, so it needs no pass of its own)."""
    s = 0.0
    mx = 0.0
    for i in range(x.shape[0]):
        x[i] += alpha * p[i]
        ri = r[i] - alpha * q[i]
        r[i] = ri
        s += ri * ri
        a = abs(ri)
        if a > mx or a != a:
            mx = a
    return s, mx


@njit(cache=True)
def bicg_p(r, beta, omega, v, p):  # pragma: no cover - compiled
    """p = r + beta (p - omega v)."""
    for i in range(p.shape[0]):
        p[i] = r[i] + beta * (p[i] - omega * v[i])


@njit(cache=True)
def axpy_to_norm(r, alpha, v, s):  # pragma: no cover - compiled
    """s = r - alpha v; return ||s||^2."""
    acc = 0.0
    for i in range(r.shape[0]):
        si = r[i] - alpha * v[i]
        s[i] = si
        acc += si * si
    return acc


@njit(cache=True)
def bicg_update(x, alpha, phat, omega, shat, s, t, r):  # pragma: no cover - compiled
    """x += alpha phat + omega shat; r = s - omega t; return ||r||^2."""
    acc = 0.0
    for i in range(x.shape[0]):
        x[i] += alpha * phat[i] + omega * shat[i]
        ri = s[i] - omega * t[i]
        r[i] = ri
        acc += ri * ri
    return acc


# --------------------------------------------------------------------------- smoothers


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


@njit(cache=True, inline="always")
def _lower_residual(indptr, indices, data, x, b, i):  # pragma: no cover - compiled
    """b_i − Σ_{j < i} a_ij x_j (row i of a forward sweep from zero)."""
    s = b[i]
    for p in range(indptr[i], indptr[i + 1]):
        j = indices[p]
        if j < i:
            s -= data[p] * x[j]
    return s


@njit(cache=True)
def gs_forward_zero(indptr, indices, data, invdiag, x, b):  # pragma: no cover
    """One forward sweep from x = 0 (x is overwritten; entries above i are still zero)."""
    n = indptr.shape[0] - 1
    for i in range(n):
        x[i] = 0.0
    for i in range(n):
        x[i] = _lower_residual(indptr, indices, data, x, b, i) * invdiag[i]


# --------------------------------------------------------------------------- ELL coarse levels
# A coarse level whose rows have at most ``w`` off-diagonal entries (every level-1 operator of a
# 2-D 5-point stencil has at most 4: see hierarchy.py) is also stored as ELL: ``ecol[i, s]`` the
# column of slot s, ``ea[i, s]`` its entry a_ij; an unused slot points at the row itself with
# entry 0; ``band`` = max over the entries of j − i. The sweeps then have a fixed trip count and
# read no ``indptr``. The restriction and the product after a sweep gather each row's terms
# instead of scattering each new x_i into its neighbours' sums (the form before: branches on
# j < i that the CPU mispredicts where the slots below the diagonal vary from row to row, and
# read-modify-write chains). Level 1 of the 1024² maps (a sweep with its restriction, then a
# sweep with its product; ms, median of 15 calls with the caches flushed between them):
# random 5.8 + 5.5 → 3.1 + 2.6, long maze 3.7 + 3.3 → 2.5 + 2.2, maze 2.5 + 2.0 → 2.0 + 2.2.
@njit(cache=True, inline="always")
def _neg_if_less(a, b):  # pragma: no cover - compiled
    """−1 if a < b else 0 for indices with |a − b| < 2³¹ (ELL columns are int32): bit 31 and up
    of a − b. Not the sign bit (``>> 63``): LLVM recognises that as the compare a < b and the x86
    back end turns the select into a branch again (the upper-residual pass 1.4 → 4.6 ms on
    random's level 1)."""
    return (a - b) >> 31


@njit(cache=True)
def ell_from_csr(indptr, indices, data, width):  # pragma: no cover - compiled
    """(ok, ecol, ea, band) of a CSR level; ok is False (and the arrays empty) when some row has
    more than ``width`` off-diagonal entries. The slots keep the CSR order of the off-diagonal
    entries; ``band`` = max (j − i) over them (0 if none lies above the diagonal)."""
    n = indptr.shape[0] - 1
    ecol = np.empty((n, width), np.int32)
    ea = np.zeros((n, width), data.dtype)
    band = 0
    for i in range(n):
        s = 0
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i:
                continue
            if s == width:
                return False, ecol[:0], ea[:0], 0
            ecol[i, s] = j
            ea[i, s] = data[p]
            band = max(band, j - i)
            s += 1
        for t in range(s, width):
            ecol[i, t] = i
    return True, ecol, ea, band


@njit(cache=True)
def hyb_from_csr(indptr, indices, data, width):  # pragma: no cover - compiled
    """(ecol, ea, band, optr, ocol, oa) of a CSR level in the hybrid ELL + overflow form: each
    row's first ``width`` off-diagonal entries (CSR order) in the ELL slots, the rest in a CSR of
    overflow entries (``optr`` int64 (n + 1,), ``ocol`` int32, ``oa``); ``band`` = max (j − i) over
    all of them. The overflow form of a level that ``ell_from_csr`` refuses."""
    n = indptr.shape[0] - 1
    ecol = np.empty((n, width), np.int32)
    ea = np.zeros((n, width), data.dtype)
    optr = np.zeros(n + 1, np.int64)
    for i in range(n):
        s = 0
        for p in range(indptr[i], indptr[i + 1]):
            if indices[p] != i:
                s += 1
        optr[i + 1] = optr[i] + max(s - width, 0)
    ocol = np.empty(optr[n], np.int32)
    oa = np.empty(optr[n], data.dtype)
    band = 0
    for i in range(n):
        s = 0
        q = optr[i]
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i:
                continue
            if s < width:
                ecol[i, s] = j
                ea[i, s] = data[p]
                s += 1
            else:
                ocol[q] = j
                oa[q] = data[p]
                q += 1
            band = max(band, j - i)
        for t in range(s, width):
            ecol[i, t] = i
    return ecol, ea, band, optr, ocol, oa


# The ELL sweeps below are one body each with the overflow entries of the hybrid form
# (``hyb_from_csr``) behind the literal flag ``over``: the plain ELL entry points pass False (the
# overflow loops are compiled out; their arrays are placeholders of the right types), the
# hybrid ones True. Within a row the ELL slots are summed first, then the overflow entries.
@njit(cache=True, inline="always")
def _ell_forward_zero_restrict(ecol, ea, band, optr, ocol, oa, invdiag, x, b, agg, rc, w,
                               over):  # pragma: no cover - compiled
    n = ecol.shape[0]
    zero = x.dtype.type(0.0)
    for i in range(n):
        x[i] = zero
    rc[:] = 0.0
    for i in range(n + band):
        if i < n:
            s = b[i]
            for t in range(w):  # the entries above i (and the unused slots) meet x = 0
                s -= ea[i, t] * x[ecol[i, t]]
            if over:
                for p in range(optr[i], optr[i + 1]):
                    s -= oa[p] * x[ocol[p]]
            x[i] = s * invdiag[i]
        k = i - band
        if k >= 0:
            r = zero
            for t in range(w):
                j = ecol[k, t]
                r += x.dtype.type(_neg_if_less(k, j)) * ea[k, t] * x[j]
            if over:
                for p in range(optr[k], optr[k + 1]):
                    j = ocol[p]
                    r += x.dtype.type(_neg_if_less(k, j)) * oa[p] * x[j]
            rc[agg[k]] += r


@njit(cache=True)
def _ell_forward_zero_restrict4(ecol, ea, band, invdiag, x, b, agg, rc):  # pragma: no cover
    _ell_forward_zero_restrict(ecol, ea, band, agg, agg, invdiag, invdiag, x, b, agg, rc, 4, False)


@njit(cache=True)
def _ell_forward_zero_restrictn(ecol, ea, band, invdiag, x, b, agg, rc):  # pragma: no cover
    _ell_forward_zero_restrict(ecol, ea, band, agg, agg, invdiag, invdiag, x, b, agg, rc,
                               ecol.shape[1], False)


ell_forward_zero_restrict = by_width(
    _ell_forward_zero_restrict4, _ell_forward_zero_restrictn, 0, "ell_forward_zero_restrict",
    """x = one forward Gauss–Seidel sweep from x = 0 and rc = Pᵀ(b − A x) on an ELL level.

    After the sweep row k's residual is −Σ_{j > k} a_kj x_j (the rest of its sum is what the
    sweep solved), and every such x_j is final once row k + ``band`` is swept: row k's residual is
    gathered then, ``band`` rows behind the sweep (its entries still in cache), and added to its
    aggregate. (Compiled for ``ELL_WIDTH`` = 4 slots a row and for any width: ``by_width``.)""")


@njit(cache=True)
def hyb_forward_zero_restrict(ecol, ea, band, optr, ocol, oa, invdiag, x, b, agg,
                              rc):  # pragma: no cover - compiled
    """``ell_forward_zero_restrict`` on a level in the hybrid form (``hyb_from_csr``, 4 ELL slots
    a row and the overflow entries)."""
    if ecol.shape[1] != 4:
        raise ValueError("hybrid levels have 4 ELL slots a row (hierarchy.ELL_WIDTH)")
    _ell_forward_zero_restrict(ecol, ea, band, optr, ocol, oa, invdiag, x, b, agg, rc, 4, True)


@njit(cache=True, inline="always")
def _ell_backward_matvec(ecol, ea, optr, ocol, oa, diag, invdiag, x, b, y, w,
                         over):  # pragma: no cover - compiled
    n = ecol.shape[0]
    for t in range(n):
        i = n - 1 - t
        s = b[i]
        for u in range(w):
            s -= ea[i, u] * x[ecol[i, u]]
        if over:
            for p in range(optr[i], optr[i + 1]):
                s -= oa[p] * x[ocol[p]]
        x[i] = s * invdiag[i]
    for i in range(n):
        s = diag[i] * x[i]
        for u in range(w):
            s += ea[i, u] * x[ecol[i, u]]
        if over:
            for p in range(optr[i], optr[i + 1]):
                s += oa[p] * x[ocol[p]]
        y[i] = s


@njit(cache=True)
def _ell_backward_matvec4(ecol, ea, diag, invdiag, x, b, y):  # pragma: no cover - compiled
    _ell_backward_matvec(ecol, ea, ecol[:, 0], ecol[:, 0], diag, diag, invdiag, x, b, y, 4, False)


@njit(cache=True)
def _ell_backward_matvecn(ecol, ea, diag, invdiag, x, b, y):  # pragma: no cover - compiled
    _ell_backward_matvec(ecol, ea, ecol[:, 0], ecol[:, 0], diag, diag, invdiag, x, b, y,
                         ecol.shape[1], False)


ell_backward_matvec = by_width(
    _ell_backward_matvec4, _ell_backward_matvecn, 0, "ell_backward_matvec",
    """One backward Gauss–Seidel sweep on x (in place), then y = A x of the swept x (a gathered
    product, a second pass) on an ELL level; ``diag`` the diagonal (1 / invdiag).""")


@njit(cache=True)
def hyb_backward_matvec(ecol, ea, optr, ocol, oa, diag, invdiag, x, b,
                        y):  # pragma: no cover - compiled
    """``ell_backward_matvec`` on a level in the hybrid form (``hyb_from_csr``, 4 ELL slots a
    row)."""
    if ecol.shape[1] != 4:
        raise ValueError("hybrid levels have 4 ELL slots a row (hierarchy.ELL_WIDTH)")
    _ell_backward_matvec(ecol, ea, optr, ocol, oa, diag, invdiag, x, b, y, 4, True)


# --------------------------------------------------------------------------- setup
@njit(cache=True)
def _find(parent, i):  # pragma: no cover - compiled
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def free_coords(free, shape):  # pragma: no cover - compiled
    """(m, ndim) int32 grid coordinates of the True cells of ``free`` (flat bool, C order), in
    that order (an odometer over the grid: no integer divisions)."""
    nd = shape.shape[0]
    m = 0
    for f in range(free.shape[0]):
        if free[f]:
            m += 1
    out = np.empty((m, nd), np.int32)
    c = np.zeros(nd, np.int32)
    i = 0
    for f in range(free.shape[0]):
        if free[f]:
            for a in range(nd):
                out[i, a] = c[a]
            i += 1
        a = nd - 1
        c[a] += 1
        while a > 0 and c[a] == shape[a]:
            c[a] = 0
            a -= 1
            c[a] += 1
    return out


@njit(cache=True)
def _boxes(coords, cshape):  # pragma: no cover - compiled
    """Flat index of the 2^n box of each node (coordinates halved)."""
    n, nd = coords.shape
    box = np.empty(n, np.int64)
    for i in range(n):
        b = 0
        for a in range(nd):
            b = b * cshape[a] + coords[i, a] // 2
        box[i] = b
    return box


@njit(cache=True)
def _union(parent, i, j):  # pragma: no cover - compiled
    ri = _find(parent, i)
    rj = _find(parent, j)
    if ri != rj:
        if ri < rj:
            parent[rj] = ri
        else:
            parent[ri] = rj


@njit(cache=True)
def _number_pieces(parent, coords):  # pragma: no cover - compiled
    """Aggregates numbered by their first node; returns (agg, nc, coarse coordinates)."""
    n, nd = coords.shape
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
def box_aggregate(indptr, indices, data, coords, cshape):  # pragma: no cover - compiled
    """Aggregate nodes by the 2^n box of their coordinates, split into connected pieces.

    coords: (n, ndim) int32 box coordinates of this level; cshape: coarse box-grid shape.
    Returns (agg, nc, ccoords).
    """
    n = coords.shape[0]
    box = _boxes(coords, cshape)
    parent = np.arange(n).astype(np.int32)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j != i and data[p] != 0.0 and box[j] == box[i]:
                _union(parent, i, j)
    return _number_pieces(parent, coords)


@njit(cache=True)
def _members(agg, nc):  # pragma: no cover - compiled
    """The nodes of each aggregate: members[start[c]:start[c + 1]] (in node order)."""
    n = agg.shape[0]
    start = np.zeros(nc + 1, np.int64)
    for i in range(n):
        start[agg[i] + 1] += 1
    for c in range(nc):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(n, np.int32)
    for i in range(n):
        members[fill[agg[i]]] = i
        fill[agg[i]] += 1
    return start, members


@njit(cache=True)
def galerkin_aggregate(indptr, indices, data, agg, nc):  # pragma: no cover - compiled
    """A_c = P^T A P for the piecewise-constant P of ``agg`` (entries summed per aggregate pair).

    Returns (cip, cj, cx, cdiag); the coarse diagonal is also stored inside the rows.
    """
    n = indptr.shape[0] - 1
    start, members = _members(agg, nc)
    cap = indptr[n]
    cip = np.zeros(nc + 1, np.int64)
    cj = np.empty(cap, np.int32)
    cx = np.empty(cap, np.float64)
    cdiag = np.zeros(nc, np.float64)
    marker = np.full(nc, -1, np.int64)
    pos = 0
    for c in range(nc):
        row0 = pos
        for t in range(start[c], start[c + 1]):
            i = members[t]
            for p in range(indptr[i], indptr[i + 1]):
                J = agg[indices[p]]
                q = marker[J]
                if q < row0:
                    marker[J] = pos
                    cj[pos] = J
                    cx[pos] = data[p]
                    pos += 1
                else:
                    cx[q] += data[p]
        cip[c + 1] = pos
        q = marker[c]
        if q >= row0:
            cdiag[c] = cx[q]
    return cip, cj[:pos].copy(), cx[:pos].copy(), cdiag


@njit(cache=True)
def residual_restrict_agg(indptr, indices, data, x, b, agg, rc):  # pragma: no cover
    """rc = P^T (b - A x) for the piecewise-constant P of ``agg``."""
    n = indptr.shape[0] - 1
    rc[:] = 0.0
    for i in range(n):
        s = b[i]
        for p in range(indptr[i], indptr[i + 1]):
            s -= data[p] * x[indices[p]]
        rc[agg[i]] += s


@njit(cache=True)
def prolong_agg(agg, ec, x, alpha):  # pragma: no cover - compiled
    """x += alpha · P ec for the piecewise-constant P of ``agg`` (alpha: over-correction)."""
    for i in range(x.shape[0]):
        x[i] += alpha * ec[agg[i]]


@njit(cache=True)
def validate_stencil(diag, W, col):  # pragma: no cover - compiled
    """0 if valid, else a code: 1 diag, 2 W, 3 col range, 4 col self-link, 5 not a grid stencil
    (a neighbour ``j = col[i, c]`` whose opposite neighbour ``col[j, c ^ 1]`` is not ``i``)."""
    m, k = W.shape
    for i in range(m):
        d = diag[i]
        if not (d > 0.0) or not np.isfinite(d):
            return 1
        for c in range(k):
            w = W[i, c]
            if not (w >= 0.0) or not np.isfinite(w):
                return 2
            j = col[i, c]
            if j < -1 or j >= m:
                return 3
            if j == i:
                return 4
            if j >= 0 and col[j, c ^ 1] != i:
                return 5
    return 0


@njit(cache=True)
def stencil_two_way_fraction(W, col):  # pragma: no cover - compiled
    """Fraction of weighted links whose reverse link also carries weight (1 = pure diffusion)."""
    m, k = W.shape
    tot = 0
    two = 0
    for i in range(m):
        for d in range(k):
            j = col[i, d]
            if j >= 0 and W[i, d] != 0.0:
                tot += 1
                if W[j, d ^ 1] != 0.0:
                    two += 1
    return two / tot if tot > 0 else 1.0


@njit(cache=True, inline="always")
def _to_coarse_csr(diag, W, col, agg, nc, k, start, members, counted, off):  # pragma: no cover
    """(ok, cip, cj, cx, cdiag). With ``counted`` a first pass counts the coarse entries exactly;
    without, the buffers hold (k + 1) entries per coarse row on average (what aggregates that are
    pieces of boxes need: at most one neighbouring aggregate per side) and ok is False when they
    would overflow (the caller then counts). The fill pass is the same either way. Where ``off``
    has rows (m, k), the fill pass also writes each weighted link's position within its coarse
    row there (the low 8 bits: the caller checks the row lengths; see coarse_values)."""
    rec = off.shape[0] > 0
    marker = np.full(nc, -1, np.int64)
    cap = nc * (k + 1)
    if counted:  # the exact number of coarse entries (no m·(2n+1) worst-case buffers)
        cap = 0
        for c in range(nc):
            marker[c] = c
            cap += 1
            for t in range(start[c], start[c + 1]):
                i = members[t]
                for d in range(k):
                    j = col[i, d]
                    if j >= 0 and W[i, d] != 0.0 and marker[agg[j]] != c:
                        marker[agg[j]] = c
                        cap += 1
        marker[:] = -1
    cip = np.zeros(nc + 1, np.int64)
    cj = np.empty(cap, np.int32)
    cx = np.empty(cap, np.float64)
    cdiag = np.zeros(nc, np.float64)
    pos = 0
    for c in range(nc):
        row0 = pos
        if pos == cap:
            return False, cip, cj, cx, cdiag
        marker[c] = pos
        cj[pos] = c
        cx[pos] = 0.0
        pos += 1
        for t in range(start[c], start[c + 1]):
            i = members[t]
            cx[row0] += diag[i]
            for d in range(k):
                j = col[i, d]
                if j < 0 or W[i, d] == 0.0:
                    continue
                J = agg[j]
                q = marker[J]
                if q < row0:
                    if pos == cap:
                        return False, cip, cj, cx, cdiag
                    marker[J] = pos
                    cj[pos] = J
                    cx[pos] = -W[i, d]
                    if rec:
                        off[i, d] = (pos - row0) & 255
                    pos += 1
                else:
                    cx[q] -= W[i, d]
                    if rec:
                        off[i, d] = (q - row0) & 255
        cip[c + 1] = pos
        cdiag[c] = cx[row0]
    return True, cip, cj[:pos], cx[:pos], cdiag


@njit(cache=True, inline="always")
def _to_coarse_csr_either(diag, W, col, agg, nc, k, off):  # pragma: no cover - compiled
    start, members = _members(agg, nc)
    ok, cip, cj, cx, cdiag = _to_coarse_csr(diag, W, col, agg, nc, k, start, members, False, off)
    if not ok:
        ok, cip, cj, cx, cdiag = _to_coarse_csr(diag, W, col, agg, nc, k, start, members, True,
                                                off)
    return cip, cj, cx, cdiag


@njit(cache=True)
def _to_coarse_csr4(diag, W, col, agg, nc):  # pragma: no cover - compiled
    return _to_coarse_csr_either(diag, W, col, agg, nc, 4, np.zeros((0, 4), np.uint8))


@njit(cache=True)
def _to_coarse_csrn(diag, W, col, agg, nc):  # pragma: no cover - compiled
    return _to_coarse_csr_either(diag, W, col, agg, nc, W.shape[1],
                                 np.zeros((0, W.shape[1]), np.uint8))


@njit(cache=True, inline="always")
def _to_coarse_kept(diag, W, col, agg, nc, k):  # pragma: no cover - compiled
    m = W.shape[0]
    off = np.zeros((m, k), np.uint8)
    cip, cj, cx, cdiag = _to_coarse_csr_either(diag, W, col, agg, nc, k, off)
    ok = True
    for c in range(nc):
        if cip[c + 1] - cip[c] > 255:
            ok = False
    for i in range(m):
        for d in range(k):
            if col[i, d] >= 0 and W[i, d] == 0.0:
                ok = False
    return cip, cj, cx, cdiag, ok, off


@njit(cache=True)
def _to_coarse_kept4(diag, W, col, agg, nc):  # pragma: no cover - compiled
    return _to_coarse_kept(diag, W, col, agg, nc, 4)


@njit(cache=True)
def _to_coarse_keptn(diag, W, col, agg, nc):  # pragma: no cover - compiled
    return _to_coarse_kept(diag, W, col, agg, nc, W.shape[1])


#: (the link loops of a known width: see :func:`._mg_fine_kernels.by_width`; 1024² maze, a
#: σ = 0.5 evaluation system: 37.2 → 31.7 ms; the counting pass skipped where the entries fit
#: k + 1 a row on average, as box pieces do: the 1024² harmonic systems, median of 7 calls,
#: maze 39.0 → 27.7 ms, random 38.2 → 33.4 ms)
stencil_to_coarse_csr = by_width(
    _to_coarse_csr4, _to_coarse_csrn, 1, "stencil_to_coarse_csr",
    """A_c = P^T A P of a stencil-form A (see galerkin_aggregate); returns (cip, cj, cx, cdiag).""")
stencil_to_coarse_csr_kept = by_width(
    _to_coarse_kept4, _to_coarse_keptn, 1, "stencil_to_coarse_csr_kept",
    """stencil_to_coarse_csr's (cip, cj, cx, cdiag), then (ok, off): ``off[i, d]`` the position of
    link (i, d)'s coarse entry within row agg[i] (uint8), for every link with col ≥ 0; ok is
    False where coarse_values cannot refresh on that pattern (some such link carries no weight:
    the pattern then depends on the weights; or some coarse row has more than 255 entries).""")


# --------------------------------------------------------------------------- kept Galerkin patterns
# Policy iteration refreshes one hierarchy's Galerkin operators 3–10 times on the same aggregates
# and the same pattern (at σ > 0 every link carries weight). The offsets are each fine entry's
# position within its coarse row (uint8; rows of at most 255 entries), computed once with the
# hierarchy (stencil_to_coarse_csr_kept, galerkin_offsets); a refresh then adds every entry into
# its place in node order. Each coarse entry receives the same contributions in the same order
# as in stencil_to_coarse_csr / galerkin_aggregate (an aggregate's members are in node order),
# from −0.0 (the identity of IEEE addition, so the first contribution is an assignment there
# too): bit for bit their result (tests/test_mg_kernels.py, tests/test_multigrid.py).
@njit(cache=True, inline="always")
def _coarse_values(diag, W, col, off, agg, cip, k):  # pragma: no cover - compiled
    m = W.shape[0]
    nc = cip.shape[0] - 1
    cx = np.full(cip[nc], -0.0)
    cdiag = np.empty(nc, np.float64)
    for c in range(nc):
        cx[cip[c]] = 0.0
    for i in range(m):
        r0 = cip[agg[i]]
        cx[r0] += diag[i]
        for d in range(k):
            if col[i, d] >= 0:
                w = W[i, d]
                if w == 0.0:
                    return False, cx, cdiag
                cx[r0 + off[i, d]] -= w
    for c in range(nc):
        cdiag[c] = cx[cip[c]]
    return True, cx, cdiag


@njit(cache=True)
def _coarse_values4(diag, W, col, off, agg, cip):  # pragma: no cover - compiled
    return _coarse_values(diag, W, col, off, agg, cip, 4)


@njit(cache=True)
def _coarse_valuesn(diag, W, col, off, agg, cip):  # pragma: no cover - compiled
    return _coarse_values(diag, W, col, off, agg, cip, W.shape[1])


#: (1024² maze, a σ = 0.5 evaluation system, medians of 15 calls: 25.8 ms for
#: stencil_to_coarse_csr, 10.4 ms this)
coarse_values = by_width(
    _coarse_values4, _coarse_valuesn, 1, "coarse_values",
    """(ok, cx, cdiag): the values of stencil_to_coarse_csr's level-1 operator on its kept
    pattern (cip, stencil_to_coarse_csr_kept's ``off``); ok is False (the values unfinished) when a link with
    col ≥ 0 carries no weight.""")


@njit(cache=True)
def galerkin_offsets(indptr, indices, agg, cip, cj):  # pragma: no cover - compiled
    """(ok, off, dpos) of galerkin_aggregate's result (cip, cj) on ``agg``: ``off[p]`` the
    position of entry p's coarse entry within its coarse row, ``dpos[c]`` the position of row c's
    diagonal in ``cj`` (−1: none); ok is False when some coarse row has more than 255 entries."""
    n = indptr.shape[0] - 1
    nc = cip.shape[0] - 1
    off = np.zeros(indptr[n], np.uint8)
    dpos = np.full(nc, -1, np.int64)
    for c in range(nc):
        if cip[c + 1] - cip[c] > 255:
            return False, off, dpos
    start, members = _members(agg, nc)
    marker = np.full(nc, -1, np.int64)
    for c in range(nc):
        for p in range(cip[c], cip[c + 1]):
            marker[cj[p]] = p - cip[c]
            if cj[p] == c:
                dpos[c] = p
        for t in range(start[c], start[c + 1]):
            i = members[t]
            for p in range(indptr[i], indptr[i + 1]):
                off[p] = marker[agg[indices[p]]]
        for p in range(cip[c], cip[c + 1]):
            marker[cj[p]] = -1
    return True, off, dpos


@njit(cache=True)
def galerkin_values(indptr, data, agg, off, cip, dpos):  # pragma: no cover - compiled
    """(cx, cdiag): the values of galerkin_aggregate's result on its kept pattern (cip,
    galerkin_offsets' ``off`` and ``dpos``)."""
    n = indptr.shape[0] - 1
    nc = cip.shape[0] - 1
    cx = np.full(cip[nc], -0.0)
    cdiag = np.zeros(nc, np.float64)
    for i in range(n):
        r0 = cip[agg[i]]
        for p in range(indptr[i], indptr[i + 1]):
            cx[r0 + off[p]] += data[p]
    for c in range(nc):
        if dpos[c] >= 0:
            cdiag[c] = cx[dpos[c]]
    return cx, cdiag


@njit(cache=True)
def ell_values(indptr, indices, data, ea):  # pragma: no cover - compiled
    """ea[:] = the ELL entries of ell_from_csr for new ``data`` on the same pattern (its
    columns and bandwidth do not change)."""
    n = indptr.shape[0] - 1
    width = ea.shape[1]
    for i in range(n):
        s = 0
        for p in range(indptr[i], indptr[i + 1]):
            if indices[p] != i:
                ea[i, s] = data[p]
                s += 1
        for t in range(s, width):
            ea[i, t] = 0.0


@njit(cache=True)
def stencil_box_aggregate(W, col, coords, cshape):  # pragma: no cover - compiled
    """box_aggregate for a stencil-form operator (links with nonzero weight either way)."""
    n = coords.shape[0]
    k = W.shape[1]
    box = _boxes(coords, cshape)
    parent = np.arange(n).astype(np.int32)
    for i in range(n):
        for d in range(k):
            j = col[i, d]
            if j >= 0 and W[i, d] != 0.0 and box[j] == box[i]:
                _union(parent, i, j)
    return _number_pieces(parent, coords)


@njit(cache=True)
def axpy(x, alpha, y):  # pragma: no cover - compiled
    """x += alpha y."""
    for i in range(x.shape[0]):
        x[i] += alpha * y[i]
