"""The fused multigrid kernels (a sweep and a product or a restriction in one pass) and the
one-pass harmonic kernels, each against its NumPy twin and against a naive loop written here.

Every fused kernel must equal the two separate steps it replaces: a Gauss–Seidel sweep written
as a plain Python loop, then ``A x`` or ``Pᵀ(b − A x)`` from a matrix assembled here.
"""

from __future__ import annotations

import numpy as np
import pytest

from hjbplan import World, solve_harmonic
from hjbplan.solvers import _mg_reference as R
from hjbplan.solvers import harmonic
from hjbplan.stencil import build_stencil, check_well_posed
from tests.test_multigrid import naive_csr, naive_stencil, thin_wall_mask

K = pytest.importorskip("hjbplan.solvers._mg_kernels", reason="numba (the 'fast' extra) not installed")


def _problem(kind, seed=0, shape=(19, 23), periodic=()):
    rng = np.random.default_rng(seed)
    free = thin_wall_mask(shape, rng)
    col, coords = naive_stencil(free, periodic)
    m = col.shape[0]
    if kind == "sym":
        W = np.where(col >= 0, 1.0, 0.0)
        diag = np.full(m, float(col.shape[1]))
    else:  # nonsymmetric, some one-way links (an advective part)
        W = np.where(col >= 0, rng.random(col.shape) * (rng.random(col.shape) > 0.2), 0.0)
        diag = W.sum(1) * 1.1 + 0.05
    return free, diag, W, col, coords, rng


def _naive_backward(A, x, b):
    """One backward Gauss–Seidel sweep, row by row (A dense)."""
    for i in range(len(b) - 1, -1, -1):
        x[i] += (b[i] - A[i] @ x) / A[i, i]


@pytest.mark.parametrize("kind", ["sym", "nonsym"])
@pytest.mark.parametrize("periodic", [(), (1,)])
def test_fine_backward_sweep_with_product(kind, periodic):
    _, diag, W, col, _, rng = _problem(kind, 1, periodic=periodic)
    m = diag.size
    A = naive_csr(diag, W, col).toarray()
    x0, b = rng.normal(size=m), rng.normal(size=m)
    ref = x0.copy()
    _naive_backward(A, ref, b)
    for M in (K, R):
        x, y = x0.copy(), np.full(m, np.nan)
        M.stencil_gs_backward_matvec(diag, 1.0 / diag, W, col, x, b, y)
        np.testing.assert_allclose(x, ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(y, A @ x, rtol=1e-12, atol=1e-12)  # the product of the swept x


def test_krylov_direction():
    rng = np.random.default_rng(2)
    z, y, p, q, r = (rng.normal(size=50) for _ in range(5))
    pe, qe = z - 0.3 * p, y - 0.3 * q
    for M in (K, R):
        pp, qq = p.copy(), q.copy()
        sums = M.krylov_direction(z, y, -0.3, pp, qq, r)
        np.testing.assert_allclose(pp, pe, rtol=1e-15)
        np.testing.assert_allclose(qq, qe, rtol=1e-15)
        np.testing.assert_allclose(sums, [pe @ qe, r @ pe, qe @ qe, r @ qe], rtol=1e-13)


def test_absmax():
    for a in (np.array([]), np.array([-3.0, 2.0]), np.array([1.0, np.nan, 5.0]), np.zeros(4)):
        ref = float(np.max(np.abs(a), initial=0.0))
        for M in (K, R):
            v = M.absmax(a)
            assert v == ref or (np.isnan(v) and np.isnan(ref))


@pytest.mark.parametrize("shape", [(13,), (9, 11), (5, 7, 6)])
def test_free_coords(shape):
    free = np.random.default_rng(5).random(shape) > 0.3
    ref = np.argwhere(free).astype(np.int32)
    for M in (K, R):
        c = M.free_coords(free.ravel(), np.array(shape, np.int64))
        assert c.dtype == np.int32
        np.testing.assert_array_equal(c, ref)


# ----------------------------------------------------------------------------- harmonic kernels
HK = pytest.importorskip("hjbplan.solvers._harmonic_kernels")


def _worlds():
    rng = np.random.default_rng(6)
    obst = rng.random((21, 17)) < 0.25
    goal = np.zeros_like(obst)
    goal[3, 4] = goal[15, 12] = True
    obst[goal] = False
    refl = obst & (rng.random(obst.shape) < 0.5)
    yield World(obst, goal, cost=np.where(goal, -1.0, np.where(obst, 2.0, 0.0)))
    yield World(obst, goal, reflecting=refl, periodic=(False, True))
    yield World(obst, goal, edge_reflecting=True)
    o3 = rng.random((6, 7, 8)) < 0.2
    g3 = np.zeros_like(o3)
    g3[1, 2, 3] = True
    o3[g3] = False
    yield World(o3, g3, periodic=True)


@pytest.mark.parametrize("world", list(_worlds()), ids=["costs", "reflect+periodic", "edge", "3d"])
def test_harmonic_system_and_policy_kernels(world):
    st = build_stencil(world)
    ext = st.extend(world.cost, world.edge_cost)
    d_k, W_k, r_k = HK.harmonic_system(st.free_flat, st.nbr, st.col, ext)
    d_n, W_n, r_n, _ = harmonic._system_numpy(st, ext)
    np.testing.assert_array_equal(d_k, d_n)
    np.testing.assert_array_equal(W_k, W_n)
    np.testing.assert_allclose(r_k, r_n, rtol=1e-15)
    value = solve_harmonic(world, linear_solver="direct").value
    # plant exactly flat spots (all differences zero) and a local minimum (no descent)
    flat = value.copy()
    flat[world.free] = np.round(flat[world.free], 1)
    for v in (value, flat):
        ext = st.extend(v, world.edge_cost)
        pk = np.zeros(world.shape + (world.ndim,))
        HK.harmonic_policy(st.free_flat, st.nbr, ext, pk.reshape(-1, world.ndim))
        pn = harmonic._policy_numpy(world, st, ext, np.zeros_like(pk))
        np.testing.assert_allclose(pk, pn, rtol=1e-15, atol=0)
        for chunks in (1, 3, 16, st.m + 5):  # the threaded pieces: bit for bit the serial one
            pc = np.zeros_like(pk)
            HK.harmonic_policy_chunks(st.free_flat, st.nbr, ext, pc.reshape(-1, world.ndim),
                                      chunks)
            np.testing.assert_array_equal(pc, pk)
    norms = np.linalg.norm(pk.reshape(-1, world.ndim)[st.free_flat], axis=1)
    assert np.all((np.abs(norms - 1) < 1e-12) | (norms == 0))


def test_well_posed_shortcut_keeps_the_check():
    obst = np.zeros((9, 9), bool)
    obst[2:7, 2] = obst[2:7, 6] = obst[2, 2:7] = obst[6, 2:7] = True
    goal = np.zeros_like(obst)
    goal[0, 0] = True
    # absorbing walls: the enclosed room touches them, well posed (the shortcut's case)
    check_well_posed(World(obst, goal), build_stencil(World(obst, goal)))
    w = World(obst, goal, reflecting=obst)  # a room closed by reflecting walls only
    with pytest.raises(ValueError, match="enclosed by reflecting walls"):
        check_well_posed(w, build_stencil(w))
