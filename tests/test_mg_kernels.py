"""Every numba kernel of hjbplan.solvers._mg_kernels against its NumPy twin in _mg_reference.

The twins are the reference (and what runs without numba); each pair is called on the same
inputs — a random thin-walled grid, a symmetric and a nonsymmetric stencil, a periodic axis — and
must agree: integer results exactly, floating results to round-off.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hjbplan.solvers import _mg_reference as R

K = pytest.importorskip("hjbplan.solvers._mg_kernels", reason="numba (the 'fast' extra) not installed")


def _col(free, periodic=()):
    shape = free.shape
    idx = -np.ones(shape, np.int64)
    idx[free] = np.arange(int(free.sum()))
    pts = np.argwhere(free)
    col = -np.ones((len(pts), 2 * free.ndim), np.int64)
    for ax in range(free.ndim):
        for s, d in ((-1, 2 * ax), (1, 2 * ax + 1)):
            q = pts.copy()
            q[:, ax] += s
            if ax in periodic:
                q[:, ax] %= shape[ax]
            ok = (q[:, ax] >= 0) & (q[:, ax] < shape[ax])
            col[ok, d] = idx[tuple(q[ok].T)]
    return col


def _problem(kind, seed=0, shape=(23, 31), periodic=()):
    rng = np.random.default_rng(seed)
    free = rng.random(shape) > 0.15
    free[shape[0] // 2, 2:-3] = False  # a thin wall
    col = _col(free, periodic)
    m = col.shape[0]
    if kind == "sym":
        W = np.where(col >= 0, 1.0, 0.0)
        diag = np.full(m, float(col.shape[1]))
    elif kind == "upwind":  # one-way links: a DAG
        W = np.zeros(col.shape)
        W[:, 0::2] = rng.random((m, col.shape[1] // 2)) + 0.1
        diag = W.sum(1) * 1.05 + 0.01
    else:
        W = rng.random(col.shape) * (rng.random(col.shape) > 0.2)
        diag = W.sum(1) * 1.1 + 0.05
    W = np.where(col >= 0, W, 0.0)
    coords = np.argwhere(free).astype(np.int32)
    return free, diag, W, col, coords, rng


def _csr_args(diag, W, col):
    return K.stencil_to_csr(diag, W, col)


def _same_csr(a, b, n):
    A = sp.csr_matrix((a[2], a[1], a[0]), shape=(n, n))
    B = sp.csr_matrix((b[2], b[1], b[0]), shape=(n, n))
    assert abs(A - B).max() <= 1e-13 * max(1.0, abs(A).max())


KINDS = ["sym", "nonsym", "upwind"]


@pytest.mark.parametrize("kind", KINDS)
def test_stencil_predicates_and_csr(kind):
    free, diag, W, col, _, _ = _problem(kind, periodic=(1,))
    assert K.stencil_is_symmetric(W, col, 1e-12) == R.stencil_is_symmetric(W, col, 1e-12)
    assert K.stencil_has_two_cycle(W, col) == R.stencil_has_two_cycle(W, col)
    assert K.stencil_two_way_fraction(W, col) == pytest.approx(R.stencil_two_way_fraction(W, col))
    a, b = K.stencil_to_csr(diag, W, col), R.stencil_to_csr(diag, W, col)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)  # the same arrays: diagonal first, zeros dropped
    assert K.validate_stencil(diag, W, col) == R.validate_stencil(diag, W, col) == 0
    if kind == "sym":
        assert K.stencil_is_symmetric(W, col, 1e-12) and not K.stencil_has_two_cycle(W * 0, col)
    if kind == "upwind":
        assert not K.stencil_has_two_cycle(W, col) and K.stencil_two_way_fraction(W, col) == 0.0


@pytest.mark.parametrize("code, mutate", [
    (1, lambda d, W, c: d.__setitem__(5, -1.0)),
    (1, lambda d, W, c: d.__setitem__(0, np.nan)),
    (2, lambda d, W, c: W.__setitem__((7, 1), -0.5)),
    (2, lambda d, W, c: W.__setitem__((3, 0), np.inf)),
    (3, lambda d, W, c: c.__setitem__((4, 3), 10**6)),
    (3, lambda d, W, c: c.__setitem__((4, 3), -2)),
    (4, lambda d, W, c: c.__setitem__((6, 0), 6)),
    (5, lambda d, W, c: c.__setitem__((4, 2), 40)),
])
def test_validate_codes_agree(code, mutate):
    _, diag, W, col, _, _ = _problem("nonsym", 1)
    mutate(diag, W, col)
    assert K.validate_stencil(diag, W, col) == R.validate_stencil(diag, W, col) == code


@pytest.mark.parametrize("kind", KINDS)
def test_products_and_vector_ops(kind):
    _, diag, W, col, _, rng = _problem(kind, 2)
    m = diag.size
    x, b, p, q, v = (rng.normal(size=m) for _ in range(5))
    ip, ix, dt = _csr_args(diag, W, col)
    out = {}
    for M in (K, R):
        y, r = np.empty(m), np.empty(m)
        M.matvec(ip, ix, dt, x, y)
        n2 = M.stencil_residual_norm(diag, W, col, x, b, r)
        y2 = np.empty(m)
        xd = M.stencil_matvec_dot(diag, W, col, x, y2)
        out[M] = (y, r, n2, y2, xd, M.dot(x, b))
    for a, c in zip(out[K], out[R], strict=True):
        np.testing.assert_allclose(a, c, rtol=1e-13, atol=1e-12)
    np.testing.assert_allclose(out[K][0], out[K][3], rtol=1e-14, atol=1e-13)  # CSR = stencil
    # the fused vector updates, on copies
    for name, args, outs in [
        ("axpy2_norm_max", (x, b, p, q, 0.3), (0, 1)),
        ("bicg_p", (x, 0.4, 0.9, v, p), (4,)),
        ("axpy_to_norm", (x, 0.6, v, q), (3,)),
        ("bicg_update", (x, 0.2, p, 0.5, q, v, b, np.zeros(m)), (0, 7)),
        ("axpy", (x, -1.3, p), (0,)),
        ("scatter_absmax", (np.sort(rng.choice(3 * m, m, replace=False)), x,
                            np.full(3 * m, 7.0)), (2,)),
        ("gather", (np.sort(rng.choice(3 * m, m, replace=False)), rng.normal(size=3 * m),
                    np.zeros(m)), (2,)),
    ]:
        ka = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
        ra = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
        kv, rv = getattr(K, name)(*ka), getattr(R, name)(*ra)
        if kv is not None or rv is not None:
            assert kv == pytest.approx(rv, rel=1e-12)
        for i in outs:
            np.testing.assert_allclose(ka[i], ra[i], rtol=1e-13, atol=1e-13)
    # the fused scatter's max is absmax's, NaN included
    pos = np.arange(m)
    for M in (K, R):
        assert M.scatter_absmax(pos, -np.abs(x), np.zeros(m)) == np.abs(x).max()
        bad = x.copy()
        bad[m // 2] = np.nan
        assert np.isnan(M.scatter_absmax(pos, bad, np.zeros(m)))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_smoothers(kind, dtype):
    _, diag, W, col, _, rng = _problem(kind, 3)
    m = diag.size
    ip, ix, dt = _csr_args(diag, W, col)
    dt = dt.astype(dtype)
    inv = (1.0 / diag).astype(dtype)
    b = rng.normal(size=m).astype(dtype)
    x0 = rng.normal(size=m).astype(dtype)
    tol = 1e-12 if dtype == np.float64 else 2e-5
    res = {}
    for M in (K, R):
        xf = np.empty(m, dtype)
        M.gs_forward_zero(ip, ix, dt, inv, xf, b)
        xb = x0.copy()
        M.gs_backward(ip, ix, dt, inv, xb, b, 2)
        s0 = np.empty(m)
        M.stencil_gs_forward_restrict(1.0 / diag, W, col, s0, b.astype(np.float64),
                                      np.zeros(m, np.int32), np.empty(1))
        s1 = x0.astype(np.float64)
        M.stencil_gs_backward(1.0 / diag, W, col, s1, b.astype(np.float64))
        res[M] = (xf, xb, s0, s1)
    for a, c in zip(res[K], res[R], strict=True):
        np.testing.assert_allclose(a, c, rtol=tol, atol=tol * np.abs(c).max())
    # the stencil sweeps are the CSR sweeps (float64)
    np.testing.assert_allclose(res[R][2], res[R][0], rtol=tol, atol=tol * np.abs(res[R][0]).max())


@pytest.mark.parametrize("kind", ["nonsym", "upwind"])
def test_orders_and_ordered_sweeps(kind):
    _, diag, W, col, _, rng = _problem(kind, 4)
    m = diag.size
    ip, ix, dt = _csr_args(diag, W, col)
    ok, ck = K.topological_order(ip, ix, dt, m)
    orr, cr = R.topological_order(ip, ix, dt, m)
    assert ck == cr
    np.testing.assert_array_equal(ok[:ck], orr[:cr])
    if kind == "upwind":
        assert ck == m  # a DAG: every node ordered
    uk, ur = K.upwind_order(ip, ix, dt, m), R.upwind_order(ip, ix, dt, m)
    np.testing.assert_array_equal(uk, ur)
    assert np.array_equal(np.sort(uk), np.arange(m))  # a permutation
    b = rng.normal(size=m)
    inv = 1.0 / diag
    xk, xr = np.empty(m), np.empty(m)
    K.ordered_sweep_zero(ip, ix, dt, inv, uk, xk, b)
    R.ordered_sweep_zero(ip, ix, dt, inv, ur, xr, b)
    np.testing.assert_allclose(xk, xr, rtol=1e-13, atol=1e-13)
    x1, x2 = rng.normal(size=m), None
    x2 = x1.copy()
    K.ordered_substitution(ip, ix, dt, inv, uk, x1, b)
    R.ordered_substitution(ip, ix, dt, inv, ur, x2, b)
    np.testing.assert_allclose(x1, x2, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("kind", KINDS)
def test_aggregation_galerkin_transfer(kind):
    free, diag, W, col, coords, rng = _problem(kind, 5, periodic=(0,))
    m = diag.size
    cshape = (np.array(free.shape, np.int64) + 1) // 2
    ak, nk, ck = K.stencil_box_aggregate(W, col, coords, cshape)
    ar, nr, cr = R.stencil_box_aggregate(W, col, coords, cshape)
    assert nk == nr
    np.testing.assert_array_equal(ak, ar)
    np.testing.assert_array_equal(ck, cr)
    ip, ix, dt = _csr_args(diag, W, col)
    a2, n2, c2 = K.box_aggregate(ip, ix, dt, coords, cshape)
    np.testing.assert_array_equal(a2, ak)  # the CSR and stencil forms aggregate alike
    b2 = R.box_aggregate(ip, ix, dt, coords, cshape)
    np.testing.assert_array_equal(b2[0], a2)
    # aggregates never straddle a box: all members share the halved coordinates
    assert np.all(ck[ak] == coords // 2)
    gk = K.stencil_to_coarse_csr(diag, W, col, ak, nk)
    gr = R.stencil_to_coarse_csr(diag, W, col, ar, nr)
    _same_csr(gk, gr, nk)
    np.testing.assert_allclose(gk[3], gr[3], rtol=1e-13)
    hk = K.galerkin_aggregate(ip, ix, dt, ak, nk)
    _same_csr(hk, gk, nk)
    # independent: P^T A P with P the aggregate indicator, written out here
    P = sp.csr_matrix((np.ones(m), (np.arange(m), ak)), shape=(m, nk))
    A = sp.csr_matrix((dt, ix, ip), shape=(m, m))
    ref = (P.T @ A @ P).toarray()
    np.testing.assert_allclose(sp.csr_matrix((gk[2], gk[1], gk[0]), shape=(nk, nk)).toarray(), ref,
                               rtol=1e-13, atol=1e-13)
    x, b, ec = rng.normal(size=m), rng.normal(size=m), rng.normal(size=nk)
    out = {}
    for M in (K, R):
        rc1, rc2, rc3, xf = np.empty(nk), np.empty(nk), np.empty(nk), np.empty(m)
        M.residual_restrict_agg(ip, ix, dt, x, b, ak, rc1)
        M.stencil_residual_restrict(diag, W, col, x, b, ak, rc2)
        M.stencil_gs_forward_restrict(1.0 / diag, W, col, xf, b, ak, rc3)
        xp = x.copy()
        M.prolong_agg(ak, ec, xp, 1.5)
        out[M] = (rc1, rc2, xp, rc3, xf)
    for a, c in zip(out[K], out[R], strict=True):
        np.testing.assert_allclose(a, c, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out[R][0], P.T @ (b - A @ x), rtol=1e-12, atol=1e-12)
    # the fused sweep + restriction: the residual of its own sweep, restricted
    np.testing.assert_allclose(out[K][3], P.T @ (b - A @ out[K][4]), rtol=1e-12, atol=1e-12)


def _compiled(f):
    """The Python function of a numba kernel, or of a width-dispatched one's entry points."""
    if hasattr(f, "py_func"):
        return f.py_func
    if hasattr(f, "k4") and hasattr(f, "kn"):
        return f.k4.py_func
    return None


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("aggregates", ["boxes", "scattered"])
def test_coarse_csr_with_and_without_the_counting_pass(kind, aggregates):
    # stencil_to_coarse_csr fills buffers of (k + 1) entries per coarse row first and counts the
    # entries exactly only when they would overflow: box pieces fit; aggregates of nodes scattered
    # over the grid (each touching ~4·3 others) do not. Either way A_c = Pᵀ A P, written out here.
    free, diag, W, col, coords, rng = _problem(kind, seed=4)
    m = diag.size
    if aggregates == "boxes":
        cshape = (np.array(free.shape, np.int64) + 1) // 2
        agg, nc, _ = K.stencil_box_aggregate(W, col, coords, cshape)
    else:
        nc = m // 3
        agg = rng.permutation(np.arange(m) % nc).astype(np.int32)
    P = sp.csr_matrix((np.ones(m), (np.arange(m), agg)), shape=(m, nc))
    ip, ix, dt = K.stencil_to_csr(diag, W, col)
    ref = P.T @ sp.csr_matrix((dt, ix, ip), shape=(m, m)) @ P
    for k in (K.stencil_to_coarse_csr.k4, K.stencil_to_coarse_csr.kn):
        cip, cj, cx, cd = k(diag, W, col, agg, nc)
        nnz_per_row = np.diff(cip)
        assert (nnz_per_row.mean() > 5) == (aggregates == "scattered")
        assert cj.size == cx.size == cip[-1]
        got = sp.csr_matrix((cx, cj, cip), shape=(nc, nc))
        np.testing.assert_allclose(got.toarray(), ref.toarray(), rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(cd, ref.diagonal(), rtol=1e-13, atol=1e-13)


def test_every_kernel_has_a_twin():
    import inspect

    numba_names = {n for n, f in vars(K).items() if _compiled(f) is not None and not n.startswith("_")}
    twins = {n for n, f in vars(R).items() if inspect.isfunction(f) and f.__module__ == R.__name__}
    assert numba_names and numba_names <= twins, sorted(numba_names - twins)
    assert {n for n in numba_names if hasattr(getattr(K, n), "k4")} >= {
        "stencil_gs_forward_restrict", "stencil_gs_backward_matvec", "stencil_to_coarse_csr"}
    for n in numba_names:  # same arguments
        assert (inspect.signature(_compiled(getattr(K, n))).parameters.keys()
                == inspect.signature(getattr(R, n)).parameters.keys()), n


def _width_kernel_calls(diag, W, col, rng):
    """(name, argument builder) of every width-dispatched stencil kernel; each builder returns
    fresh arrays (the kernels write into theirs), the same values on every call."""
    m = diag.size
    x0, b = rng.normal(size=m), rng.normal(size=m)
    agg = (np.arange(m) // 3).astype(np.int32)
    nc = int(agg[-1]) + 1
    inv = 1.0 / diag
    return {
        "stencil_residual_norm": lambda: (diag, W, col, x0.copy(), b, np.zeros(m)),
        "stencil_matvec_dot": lambda: (diag, W, col, x0.copy(), np.zeros(m)),
        "stencil_gs_backward": lambda: (inv, W, col, x0.copy(), b),
        "stencil_gs_backward_matvec": lambda: (diag, inv, W, col, x0.copy(), b, np.zeros(m)),
        "stencil_gs_forward_restrict": lambda: (inv, W, col, np.zeros(m), b, agg,
                                                np.zeros(nc, np.float32)),
        "stencil_residual_restrict": lambda: (diag, W, col, x0.copy(), b, agg, np.zeros(nc)),
        "stencil_to_coarse_csr": lambda: (diag, W, col, agg, nc),
    }


def _outputs(f, args):
    """What a kernel call leaves: its return value(s) and every array argument after the call."""
    ret = f(*args)
    ret = () if ret is None else ret if isinstance(ret, tuple) else (ret,)
    return [np.asarray(v) for v in ret] + [np.array(a) for a in args if isinstance(a, np.ndarray)]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("periodic", [(), (1,)])
@pytest.mark.parametrize("int32", [False, True])
def test_width_specialised_kernels_are_the_generic_ones_bit_for_bit(kind, periodic, int32):
    """_mg_fine_kernels.by_width: on 2-D stencils (4 links per row) the kernel compiled for width 4
    gives exactly the generic kernel's result (same operations, same order); on a 3-D stencil the
    public name takes the generic one and agrees with the NumPy twin."""
    _, diag, W, col, _, rng = _problem(kind, 7, periodic=periodic)
    col = col.astype(np.int32) if int32 else col
    calls = _width_kernel_calls(diag, W, col, rng)
    for name, args in calls.items():
        f = getattr(K, name)
        assert W.shape[1] == 4
        ref = _outputs(f.kn, args())
        for got in (_outputs(f.k4, args()), _outputs(f, args())):
            assert len(got) == len(ref)
            for a, c in zip(got, ref, strict=True):
                assert a.dtype == c.dtype and np.array_equal(a, c), name
    free3 = rng.random((7, 8, 9)) > 0.2
    col3 = _col(free3, periodic)
    col3 = col3.astype(np.int32) if int32 else col3
    W3 = np.where(col3 >= 0, rng.random(col3.shape), 0.0)
    diag3 = W3.sum(1) * 1.1 + 0.05
    for name, args in _width_kernel_calls(diag3, W3, col3, rng).items():
        got, twin = _outputs(getattr(K, name), args()), _outputs(getattr(R, name), args())
        if name == "stencil_to_coarse_csr":  # the twin orders each row's entries its own way
            _same_csr(got[:3], twin[:3], got[3].size)
            got, twin = got[3:], twin[3:]
        for a, c in zip(got, twin, strict=True):  # float32 sums (the restrictions) in their order
            tol = 1e-5 if np.float32 in (a.dtype, c.dtype) else 1e-12
            np.testing.assert_allclose(a, c, rtol=tol, atol=tol, err_msg=name)


def _kept_weights(col, rng):
    """Weights on every link (col ≥ 0): the pattern a kept Galerkin hierarchy needs."""
    W = np.where(col >= 0, rng.random(col.shape) + 0.05, 0.0)
    return W.sum(1) * 1.1 + 0.05, W


@pytest.mark.parametrize("dims", [2, 3])
@pytest.mark.parametrize("aggregates", ["boxes", "scattered"])
def test_kept_pattern_refresh_is_the_galerkin_product_bit_for_bit(dims, aggregates):
    # hierarchy.build keeps the Galerkin pattern of a nonsymmetric operator whose every link
    # carries weight; a refresh adds the new weights into it in node order. Every coarse entry gets
    # the same contributions in the same order as stencil_to_coarse_csr / galerkin_aggregate, so
    # the values are theirs bit for bit (and their CSR arrays, the pattern, unchanged)
    rng = np.random.default_rng(11)
    free = rng.random((23, 31) if dims == 2 else (7, 8, 9)) > 0.2
    col = _col(free, (1,))
    m = col.shape[0]
    coords = np.argwhere(free).astype(np.int32)
    diag, W = _kept_weights(col, rng)
    if aggregates == "boxes":
        agg, nc, ccoords = K.stencil_box_aggregate(W, col, coords,
                                                   (np.array(free.shape, np.int64) + 1) // 2)
    else:
        nc = m // 3
        agg = rng.permutation(np.arange(m) % nc).astype(np.int32)
    kept = K.stencil_to_coarse_csr_kept(diag, W, col, agg, nc)
    for a, b in zip(kept[:4], K.stencil_to_coarse_csr(diag, W, col, agg, nc), strict=True):
        assert np.array_equal(a, b)
    cip, cj, _, _, ok, off = kept
    assert ok and off.dtype == np.uint8
    # the offsets point at the coarse entry of each link
    i, d = np.nonzero(col >= 0)
    assert np.array_equal(cj[cip[agg[i]] + off[i, d]], agg[col[i, d]])
    diag2, W2 = _kept_weights(col, rng)
    ref = K.stencil_to_coarse_csr(diag2, W2, col, agg, nc)
    for f in ((K.coarse_values.k4, K.coarse_values.kn) if dims == 2 else (K.coarse_values,)):
        ok2, cx2, cd2 = f(diag2, W2, col, off, agg, cip)
        assert ok2 and np.array_equal(cx2, ref[2]) and np.array_equal(cd2, ref[3])
    # a link without weight: the pattern would change, the refresh refuses
    W0 = W2.copy()
    W0[i[5], d[5]] = 0.0
    assert not K.coarse_values(diag2, W0, col, off, agg, cip)[0]
    assert not K.stencil_to_coarse_csr_kept(diag2, W0, col, agg, nc)[4]
    # the NumPy twin on its own pattern (it orders each row its own way): the same matrix
    rk = R.stencil_to_coarse_csr_kept(diag, W, col, agg, nc)
    assert rk[4]
    okr, cxr, cdr = R.coarse_values(diag2, W2, col, rk[5], agg, rk[0])
    assert okr
    _same_csr((rk[0], rk[1], cxr), ref[:3], nc)
    np.testing.assert_allclose(cdr, ref[3], rtol=1e-13)
    assert not R.coarse_values(diag2, W0, col, rk[5], agg, rk[0])[0]
    # the next level: galerkin_aggregate on a kept pattern
    nc2 = max(1, nc // 3)
    agg2 = rng.permutation(np.arange(nc) % nc2).astype(np.int32)
    lvl2 = K.galerkin_aggregate(cip, cj, ref[2], agg2, nc2)
    for M, pat in ((K, (cip, cj)), (R, (cip, cj))):
        ok3, goff, dpos = M.galerkin_offsets(pat[0], pat[1], agg2, lvl2[0], lvl2[1])
        assert ok3
        cx3, cd3 = M.galerkin_values(cip, ref[2], agg2, goff, lvl2[0], dpos)
        if M is K:
            assert np.array_equal(cx3, lvl2[2]) and np.array_equal(cd3, lvl2[3])
        else:
            np.testing.assert_allclose(cx3, lvl2[2], rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(cd3, lvl2[3], rtol=1e-13, atol=1e-15)
    # the ELL entries of new values on the same pattern
    okl, ecol, ea, band = K.ell_from_csr(*lvl2[:3], 40)
    assert okl
    for M in (K, R):
        ea2 = np.full_like(ea, np.nan)
        vals = rng.random(lvl2[2].size)
        M.ell_values(lvl2[0], lvl2[1], vals, ea2)
        assert np.array_equal(ea2, K.ell_from_csr(lvl2[0], lvl2[1], vals, 40)[2])
