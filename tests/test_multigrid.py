"""Tests for hjbplan.solvers.multigrid: the stencil-form solver against a naive sparse direct reference."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from hjbplan.result import Status
from hjbplan.solvers import linalg
from hjbplan.solvers import multigrid as mg
from hjbplan.solvers.linalg import LinearSolveError, stencil_csr
from hjbplan.solvers.multigrid import solve_stencil


# ----------------------------------------------------------------------------- naive builders
def naive_stencil(free: np.ndarray, periodic=()) -> tuple[np.ndarray, np.ndarray]:
    """col (m, 2n) by plain loops, and the C-order coordinates of the unknowns."""
    shape = free.shape
    nd = len(shape)
    index = -np.ones(shape, dtype=np.int64)
    coords = [c for c in np.ndindex(shape) if free[c]]
    for k, c in enumerate(coords):
        index[c] = k
    col = -np.ones((len(coords), 2 * nd), dtype=np.int64)
    for k, c in enumerate(coords):
        for ax in range(nd):
            for s, d in ((-1, 2 * ax), (1, 2 * ax + 1)):
                q = list(c)
                q[ax] += s
                if ax in periodic:
                    q[ax] %= shape[ax]
                elif not 0 <= q[ax] < shape[ax]:
                    continue
                col[k, d] = index[tuple(q)]
    return col, np.array(coords)


def naive_csr(diag, W, col) -> sp.csr_matrix:
    """Reference A with a plain loop over rows and neighbours."""
    m = len(diag)
    A = sp.lil_matrix((m, m))
    for i in range(m):
        A[i, i] += diag[i]
        for d in range(W.shape[1]):
            j = col[i, d]
            if j >= 0:
                A[i, j] -= W[i, d]
    return A.tocsr()


def thin_wall_mask(shape, rng, n_walls=None) -> np.ndarray:
    """Random free mask with 1-cell-thick straight walls (with gaps) and a few point obstacles."""
    free = np.ones(shape, bool)
    nd = len(shape)
    n_walls = n_walls or max(2, shape[0] // 6)
    for _ in range(n_walls):
        ax = rng.integers(nd)
        pos = rng.integers(1, shape[ax] - 1)
        sl = [slice(None)] * nd
        sl[ax] = pos
        wall = np.ones([s for a, s in enumerate(shape) if a != ax], bool)
        gap = tuple(rng.integers(0, s) for s in wall.shape)
        wall[gap] = False
        free[tuple(sl)] &= ~wall
    free[tuple(rng.integers(0, s, size=max(1, free.size // 200)) for s in shape)] = False
    return free


def laplace_system(free, periodic=(), rng=None):
    """The harmonic planner's system: W = 1, diag = 2n, Dirichlet data C = ±1 in the rhs."""
    col, _ = naive_stencil(free, periodic)
    m, k = col.shape
    W = np.ones((m, k))
    diag = np.full(m, float(k))
    rng = rng or np.random.default_rng(0)
    C = rng.choice([-1.0, 1.0], size=(m, k))
    rhs = np.where(col < 0, W * C, 0.0).sum(1)
    return diag, W, col, rhs


def hjb_system(free, sigma, periodic=(), rng=None, gamma=0.95, delta=1.0):
    """A policy-evaluation system of the paper's chain (eq. 7) for a random unit control field."""
    rng = rng or np.random.default_rng(1)
    col, _ = naive_stencil(free, periodic)
    m, k = col.shape
    nd = k // 2
    u = rng.normal(size=(m, nd))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    W = np.empty((m, k))
    for ax in range(nd):
        W[:, 2 * ax] = sigma**2 / 2 + delta * np.maximum(-u[:, ax], 0)
        W[:, 2 * ax + 1] = sigma**2 / 2 + delta * np.maximum(u[:, ax], 0)
    N = W.sum(1)
    diag = N * (1 + np.expm1(-np.log(gamma) * delta**2 / N))
    C = rng.choice([-1.0, 1.0], size=(m, k))
    rhs = np.where(col < 0, W * C, 0.0).sum(1)
    return diag, W, col, rhs


def check_against_direct(shape, free, diag, W, col, rhs, tol=1e-10, **kw):
    A = naive_csr(diag, W, col)
    ref = spla.spsolve(A.tocsc(), rhs)
    x, info = solve_stencil(shape, free, diag, W, col, rhs, tol=tol, **kw)
    rel = np.linalg.norm(rhs - A @ x) / np.linalg.norm(rhs)
    assert info.converged
    assert rel <= tol * 1.01
    assert info.residual == pytest.approx(rel, rel=1e-3, abs=1e-16)
    # forward error bounded by the condition number times the residual; these are tiny grids
    assert np.max(np.abs(x - ref)) <= 1e-6 * max(1.0, np.max(np.abs(ref)))
    return x, info


# ----------------------------------------------------------------------------- the matrix
def test_stencil_matrix_matches_naive_loop():
    rng = np.random.default_rng(3)
    free = thin_wall_mask((9, 11), rng)
    diag, W, col, _ = hjb_system(free, 0.7, periodic=(1,), rng=rng)
    A = stencil_csr(diag, W, col)
    assert sp.isspmatrix_csr(A)
    assert abs(A - naive_csr(diag, W, col)).max() == 0.0


def test_stencil_matrix_is_m_matrix_symmetric_for_laplace():
    free = thin_wall_mask((12, 12), np.random.default_rng(4))
    diag, W, col, _ = laplace_system(free)
    A = stencil_csr(diag, W, col)
    assert abs(A - A.T).max() == 0.0
    off = A - sp.diags(A.diagonal())
    assert off.max() <= 0.0


# ----------------------------------------------------------------------------- symmetric
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_laplace_thin_walls_2d(seed):
    rng = np.random.default_rng(seed)
    free = thin_wall_mask((96, 128), rng, n_walls=20)
    diag, W, col, rhs = laplace_system(free, rng=rng)
    x, info = check_against_direct(free.shape, free, diag, W, col, rhs)
    if mg.numba_available():
        assert info.method == "cr+mg"
        assert info.hierarchy.n_levels >= 3
        assert info.convergence_factor < 0.3


@pytest.mark.skipif(not mg.numba_available(), reason="the multigrid cycle needs numba")
@pytest.mark.parametrize("start", ["zero", "ring"])
def test_conjugate_residuals_never_raise_the_residual(start):
    """The symmetric outer iteration is flexible conjugate residuals: each step minimises ‖r‖₂
    along its new direction, so the recorded residuals never rise — also from the incremental
    planner's kind of warm start, whose residual sits on a thin ring (the solution of the map
    before a block of obstacle was added, then solved exactly in a window around the block with
    the field outside held: there flexible CG's first step left 0.85 of ‖r‖₂, this one 0.42,
    measured; at the incremental planner's 1024² ring 0.93 against 0.33) — and the result meets
    the direct solution."""
    from hjbplan import World
    from hjbplan.solvers.harmonic import _system
    from hjbplan.stencil import build_stencil

    def system(obstacle):
        w = World(obstacle, goal)
        st = build_stencil(w)
        diag, W, rhs, _ = _system(w, st)
        return w, st, diag, W, st.col, rhs

    obstacle = np.zeros((160, 176), bool)
    obstacle[40:44, 20:120] = obstacle[100:140, 130:134] = obstacle[120:124, 10:90] = True
    goal = np.zeros(obstacle.shape, bool)
    goal[20:24, 150:156] = True
    edited = obstacle.copy()
    edited[70:82, 80:92] = True  # the edit (Φ changes by up to 0.02, at 93 % of the cells)
    w, st, diag, W, col, rhs = system(edited)
    free = w.free
    A = naive_csr(diag, W, col).tocsc()
    ref = spla.spsolve(A, rhs)
    x0 = None
    if start == "ring":
        w0, st0, d0, W0, c0, b0 = system(obstacle)
        old = np.array(w0.cost, dtype=float)
        old.ravel()[st0.free_flat] = spla.spsolve(naive_csr(d0, W0, c0).tocsc(), b0)
        x0 = old.ravel()[st.free_flat]  # the old field on the new free cells
        inner = np.zeros(free.shape, bool)
        inner[54:98, 64:108] = True
        win = np.flatnonzero(inner.ravel()[st.free_flat])
        rest = np.setdiff1d(np.arange(x0.size), win)  # the window solved given the rest
        x0[win] = spla.spsolve(A[win][:, win].tocsc(), rhs[win] - A[win][:, rest] @ x0[rest])
    x, info = solve_stencil(free.shape, free, diag, W, col, rhs, tol=1e-10, initial=x0,
                            symmetric=True)
    assert info.method == "cr+mg" and info.converged and info.hierarchy.n_levels >= 3
    res = np.array(info.residuals)
    assert np.all(res[1:-1] <= res[:-2] * (1 + 1e-12))  # the recurrence ones (the last: recomputed)
    assert res[-1] <= 1e-10 and res[1] < 0.7 * res[0]
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-8 * np.max(np.abs(ref)))


@pytest.mark.skipif(not mg.numba_available(), reason="the multigrid cycle needs numba")
def test_cg_on_request_meets_the_direct_solution():
    """``minimise="energy"``: flexible CG (the harmonic base's solve) instead of conjugate
    residuals: the same tolerance on the same residual, the direct solution; a bad value is
    refused."""
    rng = np.random.default_rng(11)
    free = thin_wall_mask((150, 170), rng, n_walls=25)
    diag, W, col, rhs = laplace_system(free, rng=rng)
    for minimise, label in (("energy", "cg+mg"), ("residual", "cr+mg")):
        x, info = check_against_direct(free.shape, free, diag, W, col, rhs, minimise=minimise)
        assert info.method == label and info.hierarchy.n_levels >= 3
    with pytest.raises(ValueError, match="minimise"):
        solve_stencil(free.shape, free, diag, W, col, rhs, minimise="error")


def test_maximum_principle_and_exact_constant():
    """With C = 1 on every boundary node the harmonic solution is exactly 1."""
    free = thin_wall_mask((64, 64), np.random.default_rng(5))
    diag, W, col, _ = laplace_system(free)
    rhs = np.where(col < 0, W, 0.0).sum(1)
    x, info = solve_stencil(free.shape, free, diag, W, col, rhs, tol=1e-12)
    assert np.max(np.abs(x - 1.0)) < 1e-9


def test_periodic_axes_2d():
    rng = np.random.default_rng(6)
    free = thin_wall_mask((48, 33), rng)  # odd periodic length: wrap couples equal parities
    diag, W, col, rhs = laplace_system(free, periodic=(1,), rng=rng)
    assert (col[:, 3] >= 0).any() and np.any(col[:, 2] > np.arange(len(diag)))  # wraps
    x, info = check_against_direct(free.shape, free, diag, W, col, rhs)
    assert info.convergence_factor < 0.3


def test_one_dimensional():
    free = np.ones(300, bool)
    free[[50, 51, 170]] = False
    diag, W, col, rhs = laplace_system(free)
    check_against_direct(free.shape, free, diag, W, col, rhs)
    d, Wh, nb, r = hjb_system(free, 0.5)
    check_against_direct(free.shape, free, d, Wh, nb, r)


def test_three_dimensional_periodic():
    rng = np.random.default_rng(7)
    free = thin_wall_mask((14, 13, 12), rng, n_walls=4)
    diag, W, col, rhs = laplace_system(free, periodic=(2,), rng=rng)
    x, info = check_against_direct(free.shape, free, diag, W, col, rhs)
    assert info.convergence_factor < 0.3
    d, Wh, nb, r = hjb_system(free, 1.0, periodic=(2,), rng=rng)
    check_against_direct(free.shape, free, d, Wh, nb, r, symmetric=False)


# ----------------------------------------------------------------------------- nonsymmetric
@pytest.mark.parametrize("sigma", [0.0, 0.5, 1.0, 50.0, 1e6])
def test_hjb_policy_systems(sigma):
    rng = np.random.default_rng(8)
    free = thin_wall_mask((64, 80), rng, n_walls=12)
    diag, W, col, rhs = hjb_system(free, sigma, rng=rng)
    diag, W = diag * 3.0, W * 3.0  # rows may be scaled by the caller
    x, info = check_against_direct(free.shape, free, diag, W, col, rhs)
    if sigma > 0:
        assert info.method in ("bicgstab+mg", "pyamg-rs+gmres")
    elif mg.numba_available():  # random controls make cycles: the upwind-ordered GS path
        assert info.method == "bicgstab+upwind-gs"
        assert info.iterations <= 60
    if mg.numba_available() and sigma > 0:
        assert info.convergence_factor < 0.3


def test_upwind_dag_is_one_substitution():
    """Pure upwind advection along a field without cycles: one ordered sweep is exact."""
    free = thin_wall_mask((40, 40), np.random.default_rng(9))
    col, coords = naive_stencil(free)
    m = len(col)
    W = np.zeros((m, 4))
    # flow towards the corner (0, 0): weight on the -e0 and -e1 neighbours only
    W[:, 0] = 0.6
    W[:, 2] = 0.8
    diag = W.sum(1) * 1.02
    rhs = np.where(col < 0, W, 0.0).sum(1)
    x, info = check_against_direct(free.shape, free, diag, W, col, rhs, tol=1e-12)
    if mg.numba_available():
        assert info.method == "ordered-substitution"
        assert info.iterations == 1


# ----------------------------------------------------------------------------- reuse
@pytest.mark.parametrize("reuse", ["all", "values"])
def test_hierarchy_reuse_for_a_changed_operator(reuse):
    rng = np.random.default_rng(10)
    free = thin_wall_mask((64, 64), rng)
    diag, W, col, rhs = hjb_system(free, 1.0, rng=rng)
    x1, info1 = solve_stencil(free.shape, free, diag, W, col, rhs)
    d2, W2, _, rhs2 = hjb_system(free, 1.1, rng=np.random.default_rng(11))
    x2, info2 = solve_stencil(free.shape, free, d2, W2, col, rhs2, initial=x1,
                              hierarchy=info1.hierarchy, reuse=reuse)
    A2 = naive_csr(d2, W2, col)
    assert np.linalg.norm(rhs2 - A2 @ x2) <= 1.01e-10 * np.linalg.norm(rhs2)
    if reuse == "all" and mg.numba_available():
        assert info2.hierarchy is info1.hierarchy


@pytest.mark.skipif(not mg.numba_available(), reason="the numba hierarchy")
def test_values_refresh_on_the_kept_pattern_is_the_rebuild_bit_for_bit():
    # a nonsymmetric operator whose every link carries weight (policy evaluation at σ > 0) keeps
    # its Galerkin pattern: the refresh of policy iteration (reuse="values") adds the new weights
    # into it. The refreshed hierarchy, and the solve on it, are the rebuild's bit for bit
    import dataclasses

    from hjbplan.solvers.multigrid import hierarchy as H

    rng = np.random.default_rng(21)
    free = thin_wall_mask((96, 80), rng)
    diag, W, col, rhs = hjb_system(free, 0.7, rng=rng)
    x1, info1 = solve_stencil(free.shape, free, diag, W, col, rhs)
    h = info1.hierarchy
    assert info1.method == "bicgstab+mg" and h.kept is not None and len(h.levels) >= 2
    d2, W2, _, rhs2 = hjb_system(free, 0.6, rng=np.random.default_rng(22))
    kept = H.build(free.shape, free, d2, W2, col, False, aggs=h.aggs, col32=h.col32, old=h)
    plain = H.build(free.shape, free, d2, W2, col, False, aggs=h.aggs, col32=h.col32)
    assert kept.kept is h.kept and len(kept.levels) == len(plain.levels)
    for a, b in zip(kept.levels, plain.levels, strict=True):
        for u, v in [(a.indptr, b.indptr), (a.indices, b.indices), (a.data, b.data),
                     (a.invdiag, b.invdiag), *zip(a.ell, b.ell, strict=True)]:
            assert np.array_equal(u, v)
    xs = {}
    for name, old in (("kept", h), ("rebuilt", dataclasses.replace(h, kept=None))):
        xs[name] = solve_stencil(free.shape, free, d2, W2, col, rhs2, initial=x1, hierarchy=old,
                                 reuse="values", tol=1e-11)
    assert xs["kept"][1].converged
    assert np.array_equal(xs["kept"][0], xs["rebuilt"][0])
    assert xs["kept"][1].residuals == xs["rebuilt"][1].residuals
    assert xs["kept"][1].hierarchy.kept is h.kept
    # a link without weight now (the pattern would change): rebuilt, the same answer again
    W0 = W2.copy()
    i = int(np.flatnonzero(col[:, 1] >= 0)[7])
    W0[i, 1] = 0.0
    got = H.build(free.shape, free, d2, W0, col, False, aggs=h.aggs, col32=h.col32, old=h)
    ref = H.build(free.shape, free, d2, W0, col, False, aggs=h.aggs, col32=h.col32)
    assert got.kept is None and ref.kept is None  # no pattern kept for such an operator
    for a, b in zip(got.levels, ref.levels, strict=True):
        assert np.array_equal(a.data, b.data) and np.array_equal(a.indices, b.indices)
    # symmetric operators (one solve each) keep none
    dl, Wl, cl, rl = laplace_system(free)
    assert solve_stencil(free.shape, free, dl, Wl, cl, rl)[1].hierarchy.kept is None


def test_hierarchy_from_another_problem_is_refused():
    free = np.ones((20, 20), bool)
    diag, W, col, rhs = laplace_system(free)
    _, info = solve_stencil(free.shape, free, diag, W, col, rhs)
    free2 = free.copy()
    free2[3, 3] = False
    d2, W2, nb2, r2 = laplace_system(free2)
    with pytest.raises(ValueError, match="hierarchy was built for another problem"):
        solve_stencil(free2.shape, free2, d2, W2, nb2, r2, hierarchy=info.hierarchy)


# ----------------------------------------------------------------------------- failure modes
def test_non_convergence_is_reported():
    free = thin_wall_mask((64, 64), np.random.default_rng(12))
    diag, W, col, rhs = laplace_system(free)
    x, info = solve_stencil(free.shape, free, diag, W, col, rhs, tol=1e-14, max_iter=2,
                            throw=False)
    assert info.status is Status.MAX_ITERATIONS
    assert not info.converged
    assert "max_iter" in info.message
    assert info.residual > 1e-14
    with pytest.raises(LinearSolveError, match="did not reach") as err:
        solve_stencil(free.shape, free, diag, W, col, rhs, tol=1e-14, max_iter=2)
    assert err.value.info.iterations == 2


def test_a_tolerance_below_round_off_stops_as_stagnated():
    # BiCGStab below its attainable accuracy: stopped after cycle.STAGNATION_WINDOW iterations
    # without a new lowest residual, not after max_iter
    from hjbplan.solvers.multigrid import cycle

    free = thin_wall_mask((64, 64), np.random.default_rng(13))
    diag, W, col, rhs = hjb_system(free, 0.7)
    x, info = solve_stencil(free.shape, free, diag, W, col, rhs, tol=1e-17, max_iter=400,
                            symmetric=False, throw=False)
    assert info.status is Status.STAGNATED and not info.converged
    assert info.iterations < 400 - cycle.STAGNATION_WINDOW
    assert info.residual <= 1e-13  # it got to round-off before it stopped
    A = naive_csr(diag, W, col)
    assert np.linalg.norm(rhs - A @ x) <= 1e-12 * np.linalg.norm(rhs)


def test_singular_operator_is_a_clear_error():
    """A region closed by reflecting walls with no Dirichlet node and no absorption."""
    free = np.ones((40, 40), bool)
    col, _ = naive_stencil(free)
    W = np.where(col >= 0, 1.0, 0.0)
    diag = W.sum(1)  # reflecting everywhere: rows sum to zero
    with pytest.raises((ValueError, LinearSolveError)):
        solve_stencil(free.shape, free, diag, W, col, np.ones(len(diag)) * 0 + 1.0)


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d, W, nb, r: (-d, W, nb, r), "diag must be"),
        (lambda d, W, nb, r: (d, -W, nb, r), "W must be"),
        (lambda d, W, nb, r: (d, W, nb + 10**6, r), "col entries"),
        (lambda d, W, nb, r: (d, W, nb.astype(float), r), "integer"),
        (lambda d, W, nb, r: (d[:-1], W, nb, r), "diag must have shape"),
        (lambda d, W, nb, r: (d, W[:, :2], nb, r), "W and col"),
        (lambda d, W, nb, r: (d, W, nb, r[:-1]), "rhs must have shape"),
    ],
)
def test_bad_input_gives_clear_errors(mutate, match):
    free = np.ones((6, 7), bool)
    args = laplace_system(free)
    d, W, nb, r = mutate(*args)
    with pytest.raises(ValueError, match=match):
        solve_stencil(free.shape, free, d, W, nb, r)


def test_self_link_is_refused():
    free = np.ones((4, 4), bool)
    d, W, nb, r = laplace_system(free)
    nb[5, 1] = 5  # the +e0 neighbour (a later row): the first bad row is 5
    with pytest.raises(ValueError, match="fold self-links"):
        solve_stencil(free.shape, free, d, W, nb, r)


def test_zero_rhs_gives_zero():
    free = np.ones((5, 5), bool)
    d, W, nb, _ = laplace_system(free)
    x, info = solve_stencil(free.shape, free, d, W, nb, np.zeros(len(d)))
    assert np.all(x == 0) and info.converged and info.iterations == 0


# ----------------------------------------------------------------------------- without numba
def test_fallback_without_numba(monkeypatch):
    monkeypatch.setattr(linalg, "_HAVE_NUMBA", False)
    rng = np.random.default_rng(13)
    free = thin_wall_mask((40, 48), rng)
    diag, W, col, rhs = laplace_system(free, rng=rng)
    x, info = check_against_direct(free.shape, free, diag, W, col, rhs)
    assert info.backend == "pyamg"
    assert "numba is not installed" in info.message
    d, Wh, nb, r = hjb_system(free, 0.5, rng=rng)
    x, info = check_against_direct(free.shape, free, d, Wh, nb, r)
    assert info.backend == "pyamg"
    assert mg.precompile() == 0.0


def test_module_imports_without_numba():
    """A subprocess where `import numba` fails still imports and solves."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np\n"
        "from hjbplan.solvers import multigrid as mg\n"
        "assert not mg.numba_available()\n"
        "nb = np.array([[-1, -1, -1, 1], [-1, -1, 0, 2], [-1, -1, 1, -1]])\n"
        "x, info = mg.solve_stencil((1, 3), np.ones((1, 3), bool), np.full(3, 2.0),"
        " np.ones((3, 4)), nb, np.array([1.0, 0.0, 1.0]))\n"
        "assert np.allclose(x, 1.0) and info.backend in ('pyamg', 'direct'), info\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# ----------------------------------------------------------------------------- cycle quality
# pyamg style: the quality of the cycle is asserted as a convergence factor per iteration (the
# geometric-mean residual reduction), and its growth with grid size, never as wall time.
def _factor(free, system, rng, **kw):
    d, W, col, r = system(free, rng=rng, **kw)
    x, info = solve_stencil(free.shape, free, d, W, col, r, tol=1e-10)
    A = naive_csr(d, W, col) if free.size <= 64 * 64 else stencil_csr(d, W, col)
    assert np.linalg.norm(r - A @ x) <= 1.01e-10 * np.linalg.norm(r)
    return info


@pytest.mark.skipif(not mg.numba_available(), reason="the multigrid cycle needs numba")
@pytest.mark.parametrize("maps, bound", [("walls", 0.23), ("maze", 0.125)])
def test_laplace_convergence_factor_is_flat_with_size(maps, bound):
    from hjbplan.problems.mapgen import long_maze

    facs = []
    for n in (96, 384):
        rng = np.random.default_rng(0)
        free = (thin_wall_mask((n, n), rng, n_walls=n // 4) if maps == "walls"
                else long_maze(n, 3, seed=1).free)
        info = _factor(free, laplace_system, rng)
        assert info.method == "cr+mg" and info.hierarchy.n_levels >= 3
        facs.append(info.convergence_factor)
    # measured with conjugate residuals (round 21) 0.158 / 0.176 (walls: level 1 on its
    # red–black box grid at 96², where no 2×2 box is split, CSR/ELL at 384²), 0.109 / 0.112
    # (long_maze, 3-cell corridors); with flexible CG before: 0.163 / 0.210 and the same
    # 0.109 / 0.112 (and 0.180 / 0.172, 0.079 / 0.083 with the lexicographic fine sweep of the
    # stencil form: the red–black fine sweep is a slightly weaker smoother next to 1-cell walls)
    assert max(facs) <= bound
    assert facs[1] <= facs[0] + 0.05  # 16x the unknowns, about the same factor


@pytest.mark.skipif(not mg.numba_available(), reason="the multigrid cycle needs numba")
@pytest.mark.parametrize("sigma, bound", [(0.5, 0.25), (1.0, 0.07), (50.0, 0.025)])
def test_policy_system_convergence_factor(sigma, bound):
    from hjbplan.problems.mapgen import long_maze

    rng = np.random.default_rng(0)
    free = long_maze(256, 3, seed=1).free
    info = _factor(free, lambda f, rng: hjb_system(f, sigma, rng=rng, gamma=0.99), rng)
    assert info.method == "bicgstab+mg"
    assert info.convergence_factor <= bound  # measured 0.215, 0.051, 0.016


@pytest.mark.skipif(not mg.numba_available(), reason="the multigrid cycle needs numba")
def test_hierarchy_is_float32_and_holds_no_copy_of_the_fine_operator():
    free = thin_wall_mask((128, 128), np.random.default_rng(1))
    d, W, col, r = laplace_system(free)
    _, info = solve_stencil(free.shape, free, d, W, col, r)
    h = info.hierarchy
    assert all(lv.data.dtype == np.float32 for lv in h.levels)
    assert h.level_sizes[0] == d.size and h.level_sizes[1] < d.size / 3
    # the coarse levels and aggregates only: far less than one CSR copy of A (12 B/nonzero)
    assert h.nbytes < 0.8 * (d.size * 5 * 12)
