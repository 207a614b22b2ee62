"""The red–black grid finest level and the ELL coarse levels of the multigrid, each kernel against
its NumPy twin and against a naive loop written here, and the solve that uses them against an
independently assembled Laplace system.

The red–black sweep written here is the textbook one: every free cell of one colour (index sum
even: red) from the assembled matrix, then every cell of the other colour.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from hjbplan.solvers import _mg_reference as R
from tests.test_multigrid import laplace_system, naive_csr, naive_stencil, thin_wall_mask

K = pytest.importorskip("hjbplan.solvers._mg_kernels", reason="numba (the 'fast' extra) not installed")


def _unit_laplacian(shape, seed):
    rng = np.random.default_rng(seed)
    free = thin_wall_mask(shape, rng)
    diag, W, col, rhs = laplace_system(free, rng=rng)
    return free, diag, W, col, rhs, rng


def _aggregates(free, m, rng):
    """Some aggregate map of the unknowns (any map: the kernels must not assume the boxes)."""
    nc = max(1, m // 3)
    return rng.integers(0, nc, size=m).astype(np.int32), nc


def _rb_sweep(A, x, b, colours, order):
    """Gauss–Seidel over the unknowns of each colour in ``order``, one colour at a time."""
    A = A.toarray()
    for c in order:
        for i in np.flatnonzero(colours == c):
            x[i] += (b[i] - A[i] @ x) / A[i, i]


@pytest.mark.parametrize("shift", [0.0, 0.37])  # the unit Laplacian and a screened one (d = 4.37)
@pytest.mark.parametrize("shape", [(17, 22), (20, 15)])  # an odd width pads one column more
def test_red_black_kernels_against_naive_sweeps(shape, shift):
    free, diag, W, col, _, rng = _unit_laplacian(shape, 1)
    diag = diag + shift
    d = 4.0 + shift
    m = diag.size
    A = naive_csr(diag, W, col)
    agg, nc = _aggregates(free, m, rng)
    ok, pos, q, aggR = K.rb_layout(free, diag, W, col.astype(np.int32), agg, d)
    assert ok and set(np.unique(q)) == {0.0, 1.0 / d}
    kk, jj = np.nonzero(free)
    colours = (kk + jj) % 2
    b = rng.normal(size=m)
    xc = rng.normal(size=nc)
    # naive: red then black from zero, the restricted residual; then prolongation, black, red
    x1 = np.zeros(m)
    _rb_sweep(A, x1, b, colours, (0, 1))
    rc_ref = np.bincount(agg, weights=b - A @ x1, minlength=nc)
    x2 = x1 + xc[agg]
    _rb_sweep(A, x2, b, colours, (1, 0))
    for M in (K, R):
        bg = np.zeros(q.size)
        bg[pos] = b
        bg = bg.reshape(q.shape)
        xg = np.zeros(q.shape)
        rc = np.full(nc, np.nan)
        tmp = np.zeros(q.shape[2])
        M.rb_forward_restrict(q, bg, xg, aggR, rc, tmp, d)
        np.testing.assert_allclose(xg.ravel()[pos], x1, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(rc, rc_ref, rtol=1e-12, atol=1e-12)
        assert np.count_nonzero(xg) == np.count_nonzero(xg.ravel()[pos])  # 0 off the free cells
        y = np.zeros(q.shape)
        xg_np = xg.copy()
        M.rb_backward(q, bg, xg_np, aggR, xc, tmp, d)  # the same sweep without the product
        M.rb_backward_matvec(q, bg, xg, aggR, xc, y, tmp, d)
        np.testing.assert_array_equal(xg_np, xg)  # bit for bit
        np.testing.assert_allclose(xg.ravel()[pos], x2, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(y.ravel()[pos], A @ x2, rtol=1e-12, atol=1e-12)
        assert np.count_nonzero(y) == np.count_nonzero(y.ravel()[pos])
        r = np.full(q.shape, np.nan)
        r[:, 0], r[:, -1] = 0.0, 0.0  # the padding rows are never written (the callers zero them)
        rr = M.rb_residual_norm(q, bg, xg, r, tmp, d)
        np.testing.assert_allclose(r.ravel()[pos], b - A @ x2, rtol=1e-12, atol=1e-12)
        assert rr == pytest.approx(np.sum((b - A @ x2) ** 2), rel=1e-12)


def test_red_black_layout_only_for_the_unit_laplacian():
    free, diag, W, col, _, rng = _unit_laplacian((12, 14), 2)
    agg = np.zeros(diag.size, np.int32)
    for M in (K, R):
        ok, pos, q, aggR = M.rb_layout(free, diag, W, col, agg)
        assert ok
        kk, jj = np.nonzero(free)
        # the position of unknown i is its padded cell (k + 1, j + 1) in its colour's array
        c, rem = np.divmod(pos, q.shape[1] * q.shape[2])
        k, h = np.divmod(rem, q.shape[2])
        np.testing.assert_array_equal(c, (kk + jj) % 2)
        np.testing.assert_array_equal(k, kk + 1)
        np.testing.assert_array_equal(2 * h + (k + c) % 2, jj + 1)
        assert np.count_nonzero(q) == diag.size and set(np.unique(q)) == {0.0, 0.25}
        d2 = diag.copy()
        d2[3] = 3.0  # a reflecting wall next to one cell
        assert not M.rb_layout(free, d2, W, col, agg)[0]
        # a screened Laplacian: one diagonal d on every cell (q = 1/d), and only that d
        assert M.rb_layout(free, diag + 0.5, W, col, agg, 4.5)[0]
        assert not M.rb_layout(free, diag + 0.5, W, col, agg)[0]
        d3 = diag + 0.5
        d3[5] = 4.6
        assert not M.rb_layout(free, d3, W, col, agg, 4.5)[0]
        W2 = W.copy()
        W2[np.flatnonzero(col[:, 3] >= 0)[0], 3] = 0.5  # a weighted link
        assert not M.rb_layout(free, diag, W2, col, agg)[0]
        colp, _ = naive_stencil(free, periodic=(1,))  # the wrap is not a grid neighbour
        assert not M.rb_layout(free, diag, W, colp, agg)[0]


def _ell_level(seed, symmetric):
    """A coarse CSR level (float32, as the hierarchy stores it) of a 2-D problem, its ELL form."""
    from hjbplan.solvers.multigrid import setup_hierarchy
    from tests.test_multigrid import hjb_system

    rng = np.random.default_rng(seed)
    free = thin_wall_mask((90, 100), rng)
    if symmetric:
        diag, W, col, _ = laplace_system(free, rng=rng)
    else:
        diag, W, col, _ = hjb_system(free, 0.7, rng=rng)
    h = setup_hierarchy(free.shape, free, diag, W, col, symmetric=symmetric)
    lv = h.levels[0]
    assert lv.ell is not None  # level 1 of a 2-D 5-point stencil: at most 4 neighbours a row
    return h, lv, rng


def _one_way(lv, rng):
    """``lv`` with a third of its off-diagonal entries dropped: a structurally nonsymmetric level
    (a Level whose ELL form is rebuilt from the remaining entries)."""
    from hjbplan.solvers.multigrid.hierarchy import Level

    rows = np.repeat(np.arange(lv.n), np.diff(lv.indptr))
    keep = (lv.indices == rows) | (rng.random(rows.size) > 0.3)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows[keep], minlength=lv.n))])
    indices, data = lv.indices[keep], lv.data[keep]
    S = sp.csr_matrix((np.ones(indices.size), indices, indptr), shape=(lv.n, lv.n))
    assert (S != S.T).nnz > 0  # some entry has no transposed one
    ok, ecol, ea, band = K.ell_from_csr(indptr, indices, data, 4)
    assert ok
    return Level(indptr, indices, data, lv.invdiag, ell=(ecol, ea, lv.ell[2], int(band)))


@pytest.mark.parametrize("symmetric", [True, False])
@pytest.mark.parametrize("pattern", ["galerkin", "one-way"])
def test_ell_sweeps_against_csr_and_twin(symmetric, pattern):
    # the ELL kernels take any pattern of at most 4 off-diagonal entries a row: hierarchy._level
    # gives a level its ELL form whether or not its pattern is symmetric
    h, lv, rng = _ell_level(3, symmetric)
    if pattern == "one-way":
        lv = _one_way(lv, rng)
    ecol, ea, dg, band = lv.ell
    n = lv.n
    A = naive_csr_from(lv)
    for M in (K, R):
        ok, c2, a2, b2 = M.ell_from_csr(lv.indptr, lv.indices, lv.data, 4)
        assert ok
        np.testing.assert_array_equal(c2, ecol)
        np.testing.assert_array_equal(a2, ea)
        assert b2 == band
    # the ELL form is the level: A[i, ecol[i, s]] = ea[i, s] off the diagonal, dg on it
    r = np.repeat(np.arange(n), ecol.shape[1])
    E = sp.csr_matrix((ea.ravel().astype(float), (r, ecol.ravel())), shape=(n, n))
    E = E - sp.diags(E.diagonal()) + sp.diags(dg.astype(float))
    assert abs(E - A).max() == 0
    assert band == max(int(j) - i for i in range(n) for j in A.indices[A.indptr[i]:A.indptr[i + 1]])
    assert band > 0
    agg = h.aggs[1]
    nc = int(agg.max()) + 1
    b = rng.normal(size=n)
    Ad = A.toarray()
    x0 = rng.normal(size=n)
    xf, rc_ref, xb = _naive_sweeps(Ad, b, x0, agg, nc)
    for M in (K, R):
        x = np.full(n, np.nan, np.float32)
        rc = np.full(nc, np.nan, np.float32)
        M.ell_forward_zero_restrict(ecol, ea, band, lv.invdiag, x, b.astype(np.float32), agg, rc)
        np.testing.assert_allclose(x, xf, rtol=2e-5, atol=2e-5)
        np.testing.assert_allclose(rc, rc_ref, rtol=2e-4, atol=2e-4)
        x = x0.astype(np.float32)
        y = np.full(n, np.nan, np.float32)
        M.ell_backward_matvec(ecol, ea, dg, lv.invdiag, x, b.astype(np.float32), y)
        np.testing.assert_allclose(x, xb, rtol=2e-4, atol=2e-4)
        np.testing.assert_allclose(y, Ad @ x.astype(float), rtol=2e-4, atol=2e-4)
    # the kernels compiled for 4 slots a row (by_width) are the generic ones, bit for bit
    runs = {}
    for tag in ("k4", "kn"):
        x, rc = np.zeros(n, np.float32), np.zeros(nc, np.float32)
        getattr(K.ell_forward_zero_restrict, tag)(ecol, ea, band, lv.invdiag, x,
                                                   b.astype(np.float32), agg, rc)
        xb4, y = x0.astype(np.float32), np.zeros(n, np.float32)
        getattr(K.ell_backward_matvec, tag)(ecol, ea, dg, lv.invdiag, xb4, b.astype(np.float32), y)
        runs[tag] = (x, rc, xb4, y)
    for a, c in zip(runs["k4"], runs["kn"], strict=True):
        np.testing.assert_array_equal(a, c)


def _naive_sweeps(Ad, b, x0, agg, nc):
    """A forward Gauss–Seidel sweep from zero and its restricted residual, and a backward sweep
    from ``x0``, on the dense matrix ``Ad``."""
    n = Ad.shape[0]
    D = np.diag(Ad)
    xf = np.zeros(n)
    for i in range(n):
        xf[i] = (b[i] - Ad[i, :i] @ xf[:i]) / D[i]
    rc_ref = np.bincount(agg, weights=b - Ad @ xf, minlength=nc)
    xb = x0.copy()
    for i in range(n - 1, -1, -1):
        xb[i] += (b[i] - Ad[i] @ xb) / D[i]
    return xf, rc_ref, xb


def _random_map_hierarchy(symmetric, seed=5):
    """The hierarchy of a 30 % random-obstacle map: its coarse aggregates touch up to ~10 others."""
    from hjbplan.solvers.multigrid import setup_hierarchy
    from tests.test_multigrid import hjb_system

    rng = np.random.default_rng(seed)
    free = rng.random((120, 120)) > 0.3
    if symmetric:
        diag, W, col, _ = laplace_system(free, rng=rng)
    else:
        diag, W, col, _ = hjb_system(free, 0.7, rng=rng)
    return setup_hierarchy(free.shape, free, diag, W, col, symmetric=symmetric), rng


@pytest.mark.parametrize("symmetric", [True, False])
def test_hybrid_sweeps_against_naive_and_twin(symmetric):
    # a level with rows of more than 4 off-diagonal entries is stored as 4 ELL slots a row plus
    # the overflow entries (hyb_from_csr); its sweeps are the ELL sweeps with an overflow loop
    h, rng = _random_map_hierarchy(symmetric)
    lvl = next(k for k, lv in enumerate(h.levels[:-1]) if lv.over is not None)
    lv = h.levels[lvl]
    ecol, ea, dg, band = lv.ell
    optr, ocol, oa = lv.over
    n = lv.n
    A = naive_csr_from(lv)
    wide = np.diff(A.indptr) - 1 > 4
    assert wide.any() and ocol.size == (np.diff(A.indptr) - 1 - 4)[wide].sum()
    for M in (K, R):
        got = M.hyb_from_csr(lv.indptr, lv.indices, lv.data, 4)
        for a, c in zip(got, (ecol, ea, band, optr, ocol, oa), strict=True):
            np.testing.assert_array_equal(a, c)
    # the hybrid form is the level, and band is the largest j − i of its entries
    r = np.repeat(np.arange(n), 4)
    E = sp.csr_matrix((ea.ravel().astype(float), (r, ecol.ravel())), shape=(n, n))
    E = E - sp.diags(E.diagonal()) + sp.diags(dg.astype(float))
    E = E + sp.csr_matrix((oa.astype(float), ocol, optr), shape=(n, n))
    assert abs(E - A).max() == 0
    assert band == max(int(j) - i for i in range(n) for j in A.indices[A.indptr[i]:A.indptr[i + 1]])
    agg = h.aggs[lvl + 1]
    nc = int(agg.max()) + 1
    b, x0 = rng.normal(size=n), rng.normal(size=n)
    Ad = A.toarray()
    xf, rc_ref, xb = _naive_sweeps(Ad, b, x0, agg, nc)
    for M in (K, R):
        x = np.full(n, np.nan, np.float32)
        rc = np.full(nc, np.nan, np.float32)
        M.hyb_forward_zero_restrict(ecol, ea, band, optr, ocol, oa, lv.invdiag, x,
                                    b.astype(np.float32), agg, rc)
        np.testing.assert_allclose(x, xf, rtol=2e-5, atol=2e-5)
        np.testing.assert_allclose(rc, rc_ref, rtol=2e-4, atol=2e-4)
        x = x0.astype(np.float32)
        y = np.full(n, np.nan, np.float32)
        M.hyb_backward_matvec(ecol, ea, optr, ocol, oa, dg, lv.invdiag, x, b.astype(np.float32), y)
        np.testing.assert_allclose(x, xb, rtol=2e-4, atol=2e-4)
        np.testing.assert_allclose(y, Ad @ x.astype(float), rtol=2e-4, atol=2e-4)


@pytest.mark.parametrize("symmetric", [True, False])
def test_hybrid_sweeps_without_overflow_are_the_ell_ones(symmetric):
    # the same body: with no overflow entry the hybrid kernels are the ELL ones, bit for bit
    h, lv, rng = _ell_level(4, symmetric)
    ecol, ea, dg, band = lv.ell
    he, ha, hband, optr, ocol, oa = K.hyb_from_csr(lv.indptr, lv.indices, lv.data, 4)
    np.testing.assert_array_equal(he, ecol)
    np.testing.assert_array_equal(ha, ea)
    assert hband == band and ocol.size == 0 and not optr.any()
    agg = h.aggs[1]
    nc = int(agg.max()) + 1
    b = rng.normal(size=lv.n).astype(np.float32)
    x0 = rng.normal(size=lv.n).astype(np.float32)
    runs = []
    for hyb in (False, True):
        x, rc = np.zeros(lv.n, np.float32), np.zeros(nc, np.float32)
        xb, y = x0.copy(), np.zeros(lv.n, np.float32)
        if hyb:
            K.hyb_forward_zero_restrict(ecol, ea, band, optr, ocol, oa, lv.invdiag, x, b, agg, rc)
            K.hyb_backward_matvec(ecol, ea, optr, ocol, oa, dg, lv.invdiag, xb, b, y)
        else:
            K.ell_forward_zero_restrict(ecol, ea, band, lv.invdiag, x, b, agg, rc)
            K.ell_backward_matvec(ecol, ea, dg, lv.invdiag, xb, b, y)
        runs.append((x, rc, xb, y))
    for a, c in zip(*runs, strict=True):
        np.testing.assert_array_equal(a, c)


def naive_csr_from(lv):
    import scipy.sparse as sp

    return sp.csr_matrix((lv.data.astype(float), lv.indices, lv.indptr), shape=(lv.n, lv.n))


def test_ell_rejects_a_wide_row():
    indptr = np.array([0, 6, 8, 10, 12, 14, 16], np.int64)  # row 0 has 5 off-diagonal entries
    indices = np.array([0, 1, 2, 3, 4, 5, 1, 0, 2, 0, 3, 0, 4, 0, 5, 0], np.int32)
    data = np.ones(16, np.float32)
    for M in (K, R):
        assert not M.ell_from_csr(indptr, indices, data, 4)[0]
        assert M.ell_from_csr(indptr, indices, data, 5)[0]


def test_harmonic_solve_on_the_red_black_grid(monkeypatch):
    """A map large enough for the multigrid path takes the red–black grids and the ELL levels,
    and meets 1e-10 against a Laplace system assembled by the benchmark's own code."""
    from benchmarks.bench import build_world
    from benchmarks.bench import laplace_system as assembled
    from hjbplan import solve_harmonic
    from hjbplan.solvers.multigrid import grid, solve

    taken = []
    real = grid.red_black_fine

    def spy(*a, **k):
        out = real(*a, **k)
        taken.append(out is not None)
        return out

    monkeypatch.setattr(solve.grid, "red_black_fine", spy)
    real_coarse = grid.red_black_coarse

    def spy_coarse(*a, **k):
        out = real_coarse(*a, **k)
        taken.append(out is not None)
        return out

    monkeypatch.setattr(solve.grid, "red_black_coarse", spy_coarse)
    world = build_world("maze", 240)[0]
    sol = solve_harmonic(world, tol=1e-10, linear_solver="multigrid")
    assert taken == [True, True]  # the finest level and level 1 on red–black grids
    A, b, ff = assembled(world)
    x = sol.value.ravel()[ff]
    assert np.linalg.norm(b - A @ x) <= 1e-10 * np.linalg.norm(b)
    ref = spla.spsolve(A.tocsc(), b)
    assert np.max(np.abs(x - ref)) <= 1e-8 * np.max(np.abs(ref))


def _blocky(shape, seed):
    """A free mask of whole 2×2 blocks (no box can split): its level 1 is a box grid."""
    rng = np.random.default_rng(seed)
    blocks = rng.random(((shape[0] + 1) // 2, (shape[1] + 1) // 2)) > 0.25
    return np.kron(blocks, np.ones((2, 2), bool))[: shape[0], : shape[1]]


def test_weighted_red_black_level_against_naive_sweeps():
    """Level 1 of a map with no split box on its red–black box grid: the layout holds the CSR
    level's entries, and the sweeps equal a naive red–black sweep of that matrix."""
    from hjbplan.solvers.multigrid import setup_hierarchy

    free = _blocky((90, 101), 4)
    diag, W, col, _ = laplace_system(free)
    h = setup_hierarchy(free.shape, free, diag, W, col, symmetric=True)
    assert len(h.levels) >= 2
    lv = h.levels[0]
    A1 = naive_csr_from(lv).toarray()
    n1 = lv.n
    coords = np.argwhere(free).astype(np.int32)  # C order: the unknowns' order
    shape = np.array(free.shape, np.int64)
    outs = [M.rbw_layout(coords, shape, h.aggs[0], n1, lv.indptr, lv.indices, lv.data, h.aggs[1])
            for M in (K, R)]
    assert outs[0][0] and outs[1][0]
    for a, b in zip(outs[0][1:], outs[1][1:], strict=True):
        np.testing.assert_array_equal(a, b)
    _, pos1, wts, dg, invd, aggR2, ccoords = outs[0]
    np.testing.assert_array_equal(ccoords[h.aggs[0]], coords // 2)  # each node's box
    # the grid's operator is the CSR level: rebuild A1 from the layout
    shp = invd.shape
    c, rem = np.divmod(pos1, shp[1] * shp[2])
    k, hh = np.divmod(rem, shp[2])
    np.testing.assert_allclose(dg[c, k, hh], np.diag(A1), rtol=1e-6)
    assert np.count_nonzero(dg) == n1
    colours = c
    agg2 = h.aggs[1]
    nc2 = int(agg2.max()) + 1
    rng = np.random.default_rng(5)
    b = rng.normal(size=n1)
    xc = rng.normal(size=nc2)
    x1 = np.zeros(n1)
    _rb_sweep_dense(A1, x1, b, colours, (0, 1))
    rc_ref = np.bincount(agg2, weights=b - A1 @ x1, minlength=nc2)
    x2 = x1 + xc[agg2]
    _rb_sweep_dense(A1, x2, b, colours, (1, 0))
    for M in (K, R):
        bg = np.zeros(invd.size, np.float32)
        bg[pos1] = b
        bg = bg.reshape(shp)
        xg = np.zeros(shp, np.float32)
        rc = np.full(nc2, np.nan, np.float32)
        tmp = np.zeros(shp[2], np.float32)
        M.rbw_forward_restrict(wts, invd, bg, xg, aggR2, rc, tmp)
        np.testing.assert_allclose(xg.ravel()[pos1], x1, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(rc, rc_ref, rtol=1e-4, atol=1e-4)
        y = np.zeros(shp, np.float32)
        M.rbw_backward_matvec(wts, dg, invd, bg, xg, aggR2, xc.astype(np.float32), y, tmp)
        np.testing.assert_allclose(xg.ravel()[pos1], x2, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(y.ravel()[pos1], A1 @ x2, rtol=1e-4, atol=1e-4)
        assert np.count_nonzero(xg) == np.count_nonzero(xg.ravel()[pos1])  # empty boxes stay 0


def _rb_sweep_dense(A, x, b, colours, order):
    for c in order:
        for i in np.flatnonzero(colours == c):
            x[i] += (b[i] - A[i] @ x) / A[i, i]


def test_weighted_layout_refuses_split_boxes():
    from hjbplan.solvers.multigrid import setup_hierarchy

    free = _blocky((90, 101), 6)
    free[10:12, 10:12] = [[True, False], [False, True]]  # one box split into a diagonal pair
    free[9, 10:12] = free[12, 10:12] = True
    diag, W, col, _ = laplace_system(free)
    h = setup_hierarchy(free.shape, free, diag, W, col, symmetric=True)
    lv = h.levels[0]
    coords = np.argwhere(free).astype(np.int32)
    for M in (K, R):
        assert not M.rbw_layout(coords, np.array(free.shape, np.int64), h.aggs[0], lv.n,
                                lv.indptr, lv.indices, lv.data, h.aggs[1])[0]
    assert h.boxes_whole is False


@pytest.mark.parametrize("kind", ["blocky", "split", "walls", "random"])
def test_boxes_whole_flag_is_the_layouts_verdict(kind):
    """``Hierarchy.boxes_whole`` (which lets ``red_black_coarse_layout`` return at once) says
    whether some 2×2 box holds two aggregates, counted here box by box, and agrees with the
    layout kernel's own check of level 1."""
    from hjbplan.problems import mapgen
    from hjbplan.solvers.multigrid import grid, setup_hierarchy

    free = {"blocky": lambda: _blocky((90, 101), 6),
            "split": lambda: _blocky((90, 101), 6) & ~np.eye(90, 101, dtype=bool),
            "walls": lambda: thin_wall_mask((96, 110), np.random.default_rng(3), n_walls=12),
            "random": lambda: mapgen.random_map(120, 0.3, seed=1).free}[kind]()
    diag, W, col, _ = laplace_system(free)
    h = setup_hierarchy(free.shape, free, diag, W, col, symmetric=True)
    ys, xs = np.nonzero(free)
    box = (ys // 2) * ((free.shape[1] + 1) // 2) + xs // 2
    pairs = np.unique(np.stack([box, h.aggs[0]]), axis=1)  # distinct (box, aggregate) pairs
    split = np.unique(pairs[0]).size < pairs.shape[1]
    assert h.boxes_whole is (not split)
    lv = h.levels[0]
    ok = K.rbw_layout(np.argwhere(free).astype(np.int32), np.array(free.shape, np.int64),
                      h.aggs[0], lv.n, lv.indptr, lv.indices, lv.data, h.aggs[1])[0]
    assert ok == (not split)
    if split:
        assert grid.red_black_coarse_layout(K, h, None, free.shape, free) is None
    expect = {"blocky": True, "split": False, "random": False}.get(kind)  # walls: either
    assert expect is None or h.boxes_whole is expect


@pytest.mark.parametrize("family", ["room", "longmaze", "random"])
def test_harmonic_on_odd_maps_with_and_without_box_grids(family):
    """Odd-sized maps (one padding column more), with coarse box grids on some levels (room,
    long_maze) or none (random_map's clutter splits boxes): 1e-10 against the assembled system."""
    from benchmarks.bench import laplace_system as assembled
    from hjbplan import solve_harmonic
    from hjbplan.problems import mapgen

    world = {"room": lambda: mapgen.open_room(201, walls=3, seed=0),
             "longmaze": lambda: mapgen.long_maze(203, 3, seed=0),
             "random": lambda: mapgen.random_map(199, 0.3, seed=0)}[family]()
    sol = solve_harmonic(world, tol=1e-10, linear_solver="multigrid")
    A, b, ff = assembled(world)
    x = sol.value.ravel()[ff]
    assert np.linalg.norm(b - A @ x) <= 1e-10 * np.linalg.norm(b)
    ref = spla.spsolve(A.tocsc(), b)
    assert np.max(np.abs(x - ref)) <= 1e-8 * np.max(np.abs(ref))


@pytest.mark.parametrize("sigma", [None, 0.5, 50.0])
def test_solve_with_hybrid_levels_against_direct(sigma):
    # a 30 % random-obstacle map: its coarse levels past the first are hybrid; the multigrid
    # solve (CG for the Laplacian, BiCGStab for a policy system) agrees with sparse LU
    from tests.test_multigrid import check_against_direct, hjb_system

    rng = np.random.default_rng(11)
    free = rng.random((150, 150)) > 0.3
    if sigma is None:
        diag, W, col, rhs = laplace_system(free, rng=rng)
    else:
        diag, W, col, rhs = hjb_system(free, sigma, rng=rng)
    x, info = check_against_direct(free.shape, free, diag, W, col, rhs)
    assert info.method == ("cr+mg" if sigma is None else "bicgstab+mg")
    assert any(lv.over is not None for lv in info.hierarchy.levels)
    assert info.convergence_factor < 0.3


def test_hybrid_kernels_refuse_another_width():
    ecol = np.zeros((3, 5), np.int32)
    ea = np.zeros((3, 5), np.float32)
    optr, ocol, oa = np.zeros(4, np.int64), np.zeros(0, np.int32), np.zeros(0, np.float32)
    v = np.ones(3, np.float32)
    with pytest.raises(ValueError, match="4 ELL slots"):
        K.hyb_forward_zero_restrict(ecol, ea, 0, optr, ocol, oa, v, v.copy(), v, np.zeros(3, np.int32),
                                    np.zeros(1, np.float32))
    with pytest.raises(ValueError, match="4 ELL slots"):
        K.hyb_backward_matvec(ecol, ea, optr, ocol, oa, v, v, v.copy(), v, v.copy())
