"""Tests for hjbplan.solvers.linalg: the one linear-solve layer (CSR builder, pyamg fallback with
refinement, the dispatcher) and the multigrid path forced on maps above DIRECT_LIMIT."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from hjbplan.problems.mapgen import long_maze
from hjbplan.result import Status
from hjbplan.solvers import linalg
from hjbplan.solvers.linalg import DIRECT_LIMIT, solve_stencil_system, stencil_csr
from tests.test_multigrid import hjb_system, laplace_system, naive_csr, naive_stencil, thin_wall_mask


def test_stencil_csr_matches_naive_loop_with_periodic_duplicates():
    free = np.ones((2, 7), bool)  # a periodic axis of length 2: both neighbours are the same node
    col, _ = naive_stencil(free, periodic=(0,))
    rng = np.random.default_rng(0)
    W = rng.random(col.shape)
    diag = W.sum(1) + 1.0
    A = stencil_csr(diag, W, col)
    assert abs(A - naive_csr(diag, W, col)).max() <= 1e-15
    assert A.has_canonical_format


def _policy_system(n=120, sigma=50.0, seed=0):
    rng = np.random.default_rng(seed)
    free = thin_wall_mask((n, n), rng, n_walls=n // 6)
    diag, W, col, rhs = hjb_system(free, sigma, rng=rng, gamma=0.99)
    return free, diag, W, col, rhs


def _paper_policy_system(monkeypatch):
    """The last policy-evaluation system of solve_hjb on the 120² scaled paper maze, σ = 50."""
    from hjbplan.experiments.paper_maze import paper_maze
    from hjbplan.problems.mapgen import scaled
    from hjbplan.solvers import hjb

    caught = []

    def spy(*args, **kw):
        caught.append(args)
        return solve_stencil_system(*args, **kw)

    monkeypatch.setattr(hjb, "solve_stencil_system", spy)
    hjb.solve_hjb(scaled(paper_maze(), 2), sigma=50.0, gamma=0.99, tol=1e-10, linear_solver="direct")
    assert caught, "solve_hjb no longer calls linalg.solve_stencil_system"
    return caught[-1]


def test_amg_reaches_the_requested_tolerance_where_one_gmres_run_stops_short(monkeypatch):
    """issue 11: one pyamg GMRES run stops on its preconditioned residual, above tol in the true
    one (the floor that stalled policy iteration without numba); the refined fallback must
    reach tol in the float64 residual and say CONVERGED."""
    import pyamg

    shape, free, diag, W, col, rhs = _paper_policy_system(monkeypatch)
    A = stencil_csr(diag, W, col)
    bn = np.linalg.norm(rhs)
    tol = 1e-11
    x1 = pyamg.ruge_stuben_solver(A).solve(rhs, tol=tol, maxiter=100, accel="gmres")
    single = np.linalg.norm(rhs - A @ x1) / bn
    assert single > 2 * tol  # the floor the fix removes (measured 3.3e-11)
    x, info = solve_stencil_system(shape, free, diag, W, col, rhs, tol=tol, linear_solver="amg",
                                   max_iter=100)
    true = np.linalg.norm(rhs - A @ x) / bn
    assert info.converged and info.status is Status.CONVERGED
    assert true <= tol
    assert info.residual == pytest.approx(true, rel=1e-6)
    assert info.method == "pyamg-rs+gmres" and info.backend == "pyamg"
    ref = spla.spsolve(A.tocsc(), rhs)
    assert np.max(np.abs(x - ref)) <= 1e-9 * np.max(np.abs(ref))


def test_amg_reports_the_iteration_cap_truthfully():
    free, diag, W, col, rhs = _policy_system(80)
    x, info = solve_stencil_system(free.shape, free, diag, W, col, rhs, tol=1e-14,
                                   linear_solver="amg", max_iter=1)
    A = stencil_csr(diag, W, col)
    true = np.linalg.norm(rhs - A @ x) / np.linalg.norm(rhs)
    assert not info.converged and info.status is Status.MAX_ITERATIONS
    assert true > 1e-14 and info.residual == pytest.approx(true, rel=1e-6)
    assert "max_iter" in info.message


def test_auto_takes_direct_below_and_multigrid_or_amg_above_the_limit():
    small = np.ones((20, 20), bool)
    d, W, col, r = laplace_system(small)
    _, info = solve_stencil_system(small.shape, small, d, W, col, r, symmetric=True)
    assert info.method == "direct"
    n = int(np.ceil(np.sqrt(DIRECT_LIMIT))) + 8
    big = np.ones((n, n), bool)
    d, W, col, r = laplace_system(big)
    assert d.size > DIRECT_LIMIT
    _, info = solve_stencil_system(big.shape, big, d, W, col, r, symmetric=True, tol=1e-10)
    assert info.method == ("cr+mg" if linalg.numba_available() else "pyamg-rs+cg")
    assert info.converged


def test_old_keywords_warn_and_still_work():
    free = np.ones((6, 6), bool)
    d, W, col, r = laplace_system(free)
    with pytest.warns(DeprecationWarning, match="x0= is deprecated"):
        x, info = solve_stencil_system(free.shape, free, d, W, col, r, x0=np.zeros(d.size),
                                       method="direct", maxiter=3)
    assert info.method == "direct"
    with pytest.raises(TypeError, match="unexpected keywords"):
        solve_stencil_system(free.shape, free, d, W, col, r, bogus=1)
    with pytest.raises(ValueError, match="linear_solver must be"):
        solve_stencil_system(free.shape, free, d, W, col, r, linear_solver="lu")
    with pytest.raises(ValueError, match="minimise must be"):  # on every path, direct included
        solve_stencil_system(free.shape, free, d, W, col, r, minimise="error")


@pytest.mark.parametrize("numba", [True, False])
@pytest.mark.parametrize("sigma", [None, 0.5, 50.0])
def test_large_maze_multigrid_path_agrees_with_direct(monkeypatch, numba, sigma):
    """The default path above DIRECT_LIMIT (multigrid with numba, refined pyamg without) on a
    240² maze — symmetric (harmonic) and nonsymmetric (policy evaluation) — against SuperLU."""
    if numba and not linalg.numba_available():
        pytest.skip("numba not installed")
    monkeypatch.setattr(linalg, "_HAVE_NUMBA", numba and linalg.numba_available())
    world = long_maze(240, 3, seed=1)
    free = world.free
    assert free.sum() > DIRECT_LIMIT
    col, _ = naive_stencil(free)
    rng = np.random.default_rng(2)
    if sigma is None:
        d, W, col, r = laplace_system(free, rng=rng)
    else:
        d, W, col, r = hjb_system(free, sigma, rng=rng, gamma=0.99)
    A = stencil_csr(d, W, col)
    ref = spla.spsolve(A.tocsc(), r)
    cache: dict = {}
    x, info = solve_stencil_system(free.shape, free, d, W, col, r, tol=1e-12, symmetric=sigma is None,
                                   cache=cache)
    expect = ("cr+mg" if sigma is None else "bicgstab+mg") if numba else None
    if expect:
        assert info.method == expect
    else:
        assert info.backend == "pyamg"
    assert info.converged
    assert np.linalg.norm(r - A @ x) <= 1e-12 * np.linalg.norm(r)
    assert np.max(np.abs(x - ref)) <= 1e-10 * max(1.0, np.max(np.abs(ref)))
    # a second solve with slightly changed weights reuses the cached hierarchy / pyamg solver
    d2 = d * 1.01
    A2 = stencil_csr(d2, W, col)
    x2, info2 = solve_stencil_system(free.shape, free, d2, W, col, r, tol=1e-12,
                                     symmetric=sigma is None, cache=cache, initial=x)
    assert info2.converged and np.linalg.norm(r - A2 @ x2) <= 1e-12 * np.linalg.norm(r)


def test_deprecated_multigrid_names_still_work():
    from hjbplan.solvers import multigrid

    free = np.ones((3, 4), bool)
    d, W, col, _ = laplace_system(free)
    with pytest.warns(DeprecationWarning, match="stencil_csr"):
        A = multigrid.stencil_matrix(free.shape, free, d, W, col)
    assert abs(A - naive_csr(d, W, col)).max() == 0.0
    assert multigrid.SolveInfo is linalg.LinearInfo
