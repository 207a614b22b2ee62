"""The persistent harmonic state of incremental planning (hjbplan.solvers.persistent).

Maps here have more free cells than ``linalg.DIRECT_LIMIT`` (else the cold solver goes direct and
the persistent path does not apply, which ``test_maps_take_the_persistent_path`` asserts), so
every warm solve runs on the kept multigrid hierarchy. References are written in the tests: the
red–black layout from its formula, the Galerkin levels from scipy products of the aggregates,
the converged answer from a cold ``solve_harmonic`` / ``solve_hjb`` of a fresh copy of the map.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hjbplan.problems.incremental import IncrementalPlanner
from hjbplan.solvers import linalg
from hjbplan.solvers.harmonic import _policy_numpy, _system_numpy, relative_residual, solve_harmonic
from hjbplan.solvers.hjb import bellman_residual, solve_hjb
from hjbplan.solvers.persistent import HarmonicState, boundary_rhs, from_red_black, rb_shape, to_red_black
from hjbplan.stencil import build_stencil
from hjbplan.world import World

needs_numba = pytest.mark.skipif(not linalg.numba_available(), reason="the persistent path needs numba")


def walls_map(n: int, seed: int = 0) -> World:
    """Random wall segments and one goal block (the benchmark's map family)."""
    rng = np.random.default_rng(seed)
    ob = np.zeros((n, n), bool)
    go = np.zeros((n, n), bool)
    L, t = max(4, n // 20), 2
    for _ in range(max(4, n // 25)):
        y, x = rng.integers(0, n - L, 2)
        if rng.random() < 0.5:
            ob[y:y + L, x:x + t] = True
        else:
            ob[y:y + t, x:x + L] = True
    go[n - 12:n - 6, n - 12:n - 6] = True
    ob[go] = False
    return World(ob, go)


def block(shape, k, j, s):
    m = np.zeros(shape, bool)
    m[k:k + s, j:j + s] = True
    return m


# ----------------------------------------------------------------------------- layout (no numba)
def test_red_black_layout_matches_its_formula():
    rng = np.random.default_rng(1)
    ny, nx = 9, 12
    g = rng.random((ny, nx))
    v = np.zeros(rb_shape((ny, nx)))
    to_red_black(g, v)
    for k in range(ny):
        for j in range(nx):  # cell (k, j) at v[(k + j) % 2, k + 1, (j + 1) // 2]
            assert v[(k + j) % 2, k + 1, (j + 1) // 2] == g[k, j]
    assert np.count_nonzero(v) == ny * nx  # nothing else written
    for k0, j0, hk, hj in [(0, 0, ny, nx), (3, 5, 4, 6), (2, 1, 1, 1), (5, 4, 3, 7)]:
        np.testing.assert_array_equal(from_red_black(v, (hk, hj), k0, j0),
                                      g[k0:k0 + hk, j0:j0 + hj])
    w = np.zeros_like(v)
    to_red_black(g[2:7, 3:11], w, 2, 3)
    np.testing.assert_array_equal(from_red_black(w, (5, 8), 2, 3), g[2:7, 3:11])


def test_boundary_rhs_is_the_stencil_rhs():
    rng = np.random.default_rng(2)
    ob = rng.random((13, 17)) < 0.3
    go = np.zeros_like(ob)
    go[6, 8] = True
    ob[go] = False
    cost = np.where(go, -1.0, rng.random(ob.shape) + 0.5)
    w = World(ob, go, cost=cost, edge_cost=2.5)
    st = build_stencil(w)
    _, _, rhs, _ = _system_numpy(st, st.extend(w.cost, w.edge_cost))
    ref = np.zeros(w.shape)
    ref.ravel()[st.free_flat] = rhs
    np.testing.assert_allclose(boundary_rhs(w, 0, 13, 0, 17), ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(boundary_rhs(w, 3, 9, 0, 5), ref[3:9, 0:5], rtol=0, atol=1e-15)


# ----------------------------------------------------------------------------- kernels
@needs_numba
def test_grid_policy_is_the_stencil_policy_bit_for_bit():
    from hjbplan.solvers import _persistent_kernels as PK

    w = walls_map(60, seed=3)
    value = solve_harmonic(w).value
    value[20, 20:30] = value[20, 19]  # a flat stretch: exact zeros
    for k, j in ((30, 30), (40, 12)):  # equal descents both ways along an axis: a tie
        assert w.free[k, j - 1:j + 2].all()
        value[k, j + 1] = value[k, j - 1]
        value[k, j] = value[k, j - 1] + 1e-3
    st = build_stencil(w)
    ref = _policy_numpy(w, st, st.extend(value, w.edge_cost), np.zeros(w.shape + (2,)))
    pol = np.empty(w.shape + (2,))
    PK.grid_policy(value, float(w.edge_cost), w.free, pol)
    np.testing.assert_array_equal(pol, ref)
    for chunks in (1, 3, 16, w.shape[0] + 5):  # the threaded bands: the same bits
        par = np.full(w.shape + (2,), np.nan)
        PK.grid_policy_chunks(value, float(w.edge_cost), w.free, par, chunks)
        np.testing.assert_array_equal(par, ref)


# ----------------------------------------------------------------------------- the kept hierarchy
def _stored_matrix(state, lvl):
    """Level ``lvl`` (1-based) of the state's hierarchy as the cycle reads it."""
    lv = state.hc.levels[lvl - 1]
    n = lv.n
    if lv.grid is not None:
        wts, dg = lv.grid[0], lv.grid[1]
        _, ny2, nn = dg.shape
        pos = state.positions[lvl - 1]
        node = {int(p): a for a, p in enumerate(pos)}
        rows, cols, vals = [], [], []
        for a, p in enumerate(pos.tolist()):
            c, kk, h = p // (ny2 * nn), (p // nn) % ny2, p % nn
            jj = 2 * h + (kk + c) % 2
            rows.append(a)
            cols.append(a)
            vals.append(float(dg[c, kk, h]))
            for d, (dk, dj) in enumerate(((-1, 0), (1, 0), (0, -1), (0, 1))):
                wv = float(wts[d, c, kk, h])
                if wv == 0.0:
                    continue
                k2, j2 = kk + dk, jj + dj
                b = node[((k2 + j2) % 2 * ny2 + k2) * nn + j2 // 2]
                rows.append(a)
                cols.append(b)
                vals.append(-wv)
        return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    if lv.ell is not None:  # ELL, or hybrid: the overflow entries beyond each row's slots
        ecol, ea, dg, _ = lv.ell
        r = np.repeat(np.arange(n), ecol.shape[1])
        M = sp.csr_matrix((ea.ravel().astype(float), (r, ecol.ravel())), shape=(n, n))
        M = M - sp.diags(M.diagonal()) + sp.diags(dg.astype(float))
        if lv.over is not None:
            optr, ocol, oa = lv.over
            M = M + sp.csr_matrix((oa.astype(float), ocol, optr), shape=(n, n))
        return M
    return sp.csr_matrix((lv.data.astype(float), lv.indices, lv.indptr), shape=(n, n))


def _galerkin_levels(state, world):
    """Pᵀ A P level by level from scratch: A the unit 5-point Laplacian on the world's free
    cells, P the state's aggregates (fixed on its support) restricted to them."""
    free = world.free
    idx = -np.ones(free.shape, np.int64)
    idx[free] = np.arange(free.sum())
    m = int(free.sum())
    rows, cols = [np.arange(m)], [np.arange(m)]
    vals = [np.full(m, 4.0)]
    for a, b in ((idx[:, :-1], idx[:, 1:]), (idx[:-1, :], idx[1:, :])):
        e = (a >= 0) & (b >= 0)
        rows += [a[e], b[e]]
        cols += [b[e], a[e]]
        vals += [-np.ones(e.sum())] * 2
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(m, m))
    agg = state.agg_grid[free]
    out = []
    for lvl in range(1, len(state.hc.levels) + 1):
        nc = state.hc.levels[lvl - 1].n
        P = sp.csr_matrix((np.ones(agg.size), (np.arange(agg.size), agg)), shape=(agg.size, nc))
        A = (P.T @ A @ P).tocsr()
        out.append(A)
        if lvl < len(state.hc.levels):
            agg = np.asarray(state.hc.aggs[lvl])
    return out


@needs_numba
@pytest.mark.parametrize("n", [160, 192])  # coarse levels as grid+grid+ELL, grid+hybrid+hybrid
def test_kept_hierarchy_is_the_galerkin_hierarchy_of_the_edited_map(n):
    w = walls_map(n)
    state = HarmonicState.build(w)
    assert state is not None and len(state.hc.levels) >= 3
    kinds = {("grid" if lv.grid is not None else "csr" if lv.ell is None
              else "ell" if lv.over is None else "hybrid") for lv in state.hc.levels}
    assert "grid" in kinds and len(kinds) >= 2
    assert n != 192 or "hybrid" in kinds  # the overflow entries are edited in place too
    edits = [w.replace(obstacle=w.obstacle | block(w.shape, n // 2, n // 3, 12)),
             w.replace(obstacle=w.obstacle | block(w.shape, 5, 7, 9) | block(w.shape, 70, 90, 3)),
             w]  # and back
    for world in edits:
        state.update(world)
        for lvl, ref in enumerate(_galerkin_levels(state, world), start=1):
            got = _stored_matrix(state, lvl)
            assert abs(got - ref).max() == 0, f"level {lvl}"
            lv = state.hc.levels[lvl - 1]
            d = ref.diagonal()
            inv = lv.grid[2][lv.grid[1] != 0] if lv.grid is not None else lv.invdiag[d != 0]
            assert np.allclose(np.sort(inv), np.sort(1.0 / d[d != 0]), rtol=1e-6)
        last = ref.toarray()
        e = np.random.default_rng(0).random(last.shape[0]) * (np.diag(last) != 0)
        np.testing.assert_allclose(state.hc.coarse_lu.solve(last @ e), e, atol=1e-8)


# ----------------------------------------------------------------------------- the planner
def _check_harmonic(p: IncrementalPlanner, tol=1e-12):
    warm = p.solution
    world = p.world
    st = build_stencil(world)
    assert relative_residual(world, st, warm.value) <= tol * 1.01
    cold = solve_harmonic(world.replace(), tol=tol)  # a fresh copy: no cache shared
    assert np.max(np.abs(warm.value - cold.value)) <= 1e-10
    np.testing.assert_array_equal(warm.value[~world.free], world.cost[~world.free])
    ref = _policy_numpy(world, st, st.extend(warm.value, world.edge_cost),
                        np.zeros(world.shape + (2,)))
    np.testing.assert_array_equal(warm.policy, ref)
    return warm


@needs_numba
def test_maps_take_the_persistent_path():
    w = walls_map(160)
    assert w.free.sum() > linalg.DIRECT_LIMIT
    p = IncrementalPlanner(w)
    p.solve()
    assert p._state is not None and p.solution.linear_solver == "cr+mg"


@needs_numba
def test_warm_path_agrees_with_cold_over_edit_sequences():
    w = walls_map(160)
    p = IncrementalPlanner(w)
    _check_harmonic(p)
    state = p._state
    b1 = block(w.shape, 80, 50, 12) & ~w.goal
    p.add_obstacle(b1)
    _check_harmonic(p)
    p.remove_obstacle(b1)
    _check_harmonic(p)
    p.add_goal(block(w.shape, 30, 30, 3), cost=-0.5)
    _check_harmonic(p)
    C = np.array(p.world.cost)
    C[p.world.obstacle & (np.arange(160)[:, None] < 60)] = 3.0
    p.set_costs(C)
    _check_harmonic(p)
    p.add_obstacle(block(w.shape, 100, 120, 5), cost=0.25)
    _check_harmonic(p)
    assert p._state is state  # every edit above stayed inside the support: no rebuild
    assert all(r.iterations < p.history[0].iterations for r in p.history[1:])
    # freeing cells that were never free rebuilds the state, with the same answer
    p.remove_obstacle(w.obstacle)
    _check_harmonic(p)
    assert p._state is not state
    p.remove_goal(block(w.shape, 30, 30, 3))
    _check_harmonic(p)


@needs_numba
def test_deviation_formulation_keeps_its_potential_warm(monkeypatch):
    from hjbplan.solvers import hjb as hjb_mod
    from hjbplan.solvers.persistent import LaplaceOnState

    given = []  # the preconditioner each evaluation system got
    orig = hjb_mod._Problem.laplace_preconditioner
    monkeypatch.setattr(hjb_mod._Problem, "laplace_preconditioner",
                        lambda self, ls: given.append(orig(self, ls)) or given[-1])
    w = walls_map(160)
    # tol 1e-11 < HARMONIC_BASE_ROUNDOFF·σ²/δ: solve_hjb keeps the deviation form (no base path)
    p = IncrementalPlanner(w, planner="hjb", sigma=50.0, gamma=0.95, tol=1e-11)
    assert not hjb_mod.takes_harmonic_base(w, 50.0, tol=1e-11)
    p.solve()
    b1 = block(w.shape, 80, 50, 12) & ~w.goal
    for edit in (lambda: p.add_obstacle(b1), lambda: p.remove_obstacle(b1)):
        given.clear()
        edit()
        warm = p.solution
        assert warm.deviation is not None and p._phi_state is not None
        # the warm evaluations were preconditioned by the kept Φ state's hierarchy
        assert given and all(isinstance(g, LaplaceOnState) for g in given)
        assert warm.linear_solver == "bicgstab+laplace-mg"
        cold = solve_hjb(p.world.replace(), sigma=50.0, gamma=0.95, tol=1e-11)
        assert bellman_residual(warm) <= 1e-11
        assert np.max(np.abs(warm.value - cold.value)) <= 1e-10


@needs_numba
def test_where_solve_hjb_takes_the_harmonic_base_the_re_solve_is_cold():
    # σ = 50 at the default tol: solve_hjb's standard form on the screened base; a warm start
    # from the previous J was slower there (round 23), so the planner solves cold: the very
    # answer of a fresh solve_hjb, and no Φ state is kept
    from hjbplan.solvers import hjb as hjb_mod

    w = walls_map(160)
    assert hjb_mod.takes_harmonic_base(w, 50.0)
    p = IncrementalPlanner(w, planner="hjb", sigma=50.0, gamma=0.95)
    p.solve()
    b1 = block(w.shape, 80, 50, 12) & ~w.goal
    for edit in (lambda: p.add_obstacle(b1), lambda: p.remove_obstacle(b1)):
        edit()
        warm = p.solution
        cold = solve_hjb(p.world.replace(), sigma=50.0, gamma=0.95)
        assert warm.deviation is None and p._phi_state is None
        np.testing.assert_array_equal(warm.value, cold.value)
        assert warm.iterations == cold.iterations and bellman_residual(warm) <= 1e-10


def test_without_numba_the_planner_falls_back_with_the_same_answer(monkeypatch):
    w = walls_map(160)
    b1 = block(w.shape, 80, 50, 12) & ~w.goal
    ref = None
    if linalg.numba_available():
        p = IncrementalPlanner(w)
        p.solve()
        ref = p.add_obstacle(b1).solution.value
    monkeypatch.setattr(linalg, "numba_available", lambda: False)
    assert not HarmonicState.applies(w)
    p = IncrementalPlanner(w)
    p.solve()
    warm = p.add_obstacle(b1).solution
    assert p._state is None
    assert relative_residual(p.world, build_stencil(p.world), warm.value) <= 1e-11
    if ref is not None:
        assert np.max(np.abs(warm.value - ref)) <= 1e-10


# ----------------------------------------------------------------------------- σ² < δ: the window
def _check_hjb(p: IncrementalPlanner, running_cost=None):
    warm = p.solution
    assert bellman_residual(warm, running_cost=running_cost) <= 1e-10
    cold = solve_hjb(p.world.replace(), sigma=p.sigma, gamma=p.gamma, running_cost=running_cost)
    assert np.max(np.abs(warm.value - cold.value)) <= 1e-8
    return warm


@pytest.mark.parametrize("costmap", [False, True])
def test_window_solve_makes_the_warm_start_converged(costmap):
    w = walls_map(160)
    rc = np.random.default_rng(4).random(w.shape) * 0.01 if costmap else None
    p = IncrementalPlanner(w, planner="hjb", sigma=0.5, gamma=0.95, running_cost=rc)
    prev = p.solve()
    b1 = block(w.shape, 80, 50, 12) & ~w.goal
    p.add_obstacle(b1)
    warm = _check_hjb(p, rc)
    # the windowed start needs fewer global evaluations than the plain warm start (4 here; 2 or
    # 3 after the window, as the last linear solve lands just below or above the tolerance)
    plain = solve_hjb(p.world, sigma=0.5, gamma=0.95, running_cost=rc,
                      initial=p._warm_field(prev.world, prev.value, p.world))
    assert p.history[-1].iterations > warm.iterations  # the window's evaluations are counted
    assert warm.iterations < plain.iterations
    p.remove_obstacle(b1)
    _check_hjb(p, rc)
    p.add_goal(block(w.shape, 30, 30, 3))
    _check_hjb(p, rc)
    C = np.array(p.world.cost)
    C[p.world.obstacle & (np.arange(160)[:, None] < 60)] = 3.0
    p.set_costs(C)  # a large edit: no window (the global iteration does it)
    _check_hjb(p, rc)


@needs_numba
def test_a_solve_over_the_iteration_limit_rebuilds_the_state(monkeypatch):
    import hjbplan.problems.incremental as inc

    w = walls_map(160)
    p = IncrementalPlanner(w)
    p.solve()
    state = p._state
    monkeypatch.setattr(inc, "REBUILD_ITERATIONS", 1)
    state.first_iterations = 1  # any warm solve now counts as "too many iterations"
    b1 = block(w.shape, 80, 50, 12) & ~w.goal
    p.add_obstacle(b1)
    _check_harmonic(p)
    assert p._state is state and state.rebuild  # flagged, rebuilt before the next solve
    p.remove_obstacle(b1)
    _check_harmonic(p)
    assert p._state is not state and not p._state.rebuild


# ----------------------------------------------------------------------------- as a preconditioner
@needs_numba
@pytest.mark.parametrize("sigma", [10.0, 50.0, 1e6])
def test_kept_hierarchy_preconditions_evaluation_systems_of_the_edited_map(sigma):
    from hjbplan.solvers import multigrid as mg
    from tests.test_multigrid import check_against_direct, hjb_system, laplace_system

    w = walls_map(160)
    state = HarmonicState.build(w)
    # an edit inside the support (the hierarchy updated in place, not rebuilt)
    w2 = w.replace(obstacle=w.obstacle | (block(w.shape, 80, 50, 12) & ~w.goal))
    state.solution(w2)
    prec = state.laplace_preconditioner()
    free = w2.free
    assert prec.m == int(free.sum()) < int(w.free.sum())
    diag, W, col, rhs = hjb_system(free, sigma)
    x, info = check_against_direct(w2.shape, free, diag, W, col, rhs, symmetric=False,
                                   preconditioner=prec)
    assert info.method == "bicgstab+laplace-mg"
    # about as good as the Laplacian's own hierarchy built for the edited map
    Ld, LW, _, _ = laplace_system(free)
    fresh = mg.LaplacePreconditioner(w2.shape, free, Ld, LW, col)
    _, ref = check_against_direct(w2.shape, free, diag, W, col, rhs, symmetric=False,
                                  preconditioner=fresh)
    assert info.iterations <= ref.iterations + 2
