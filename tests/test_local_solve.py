"""Local window solves (hjbplan.solvers.local): a box solved with the current values on its ring
reproduces the global solution inside it, the boxes around a localized residual are found, and
policy iteration's front correction removes a local error without moving the fixed point."""

import numpy as np
import pytest

from hjbplan.experiments.paper_maze import paper_maze
from hjbplan.problems import mapgen
from hjbplan.solvers import hjb, local
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World


def _direct(world, sigma, gamma, **kw):
    return solve_hjb(world, sigma=sigma, gamma=gamma, tol=1e-13, linear_solver="direct",
                     multilevel=False, **kw)


def _inner(world, win):
    """The free cells of ``win`` off its one-cell ring (where the ring is not the grid's edge)."""
    keep = np.zeros(world.shape, bool)
    keep[tuple(slice(w.start + (w.start > 0), w.stop - (w.stop < n))
               for w, n in zip(win, world.shape, strict=True))] = True
    return keep & world.free


@pytest.mark.parametrize("sigma,control,cost", [(0.5, "paper", None), (2.0, "exact", None),
                                                (1.0, "paper", "field"), (0.0, "paper", 0.2)])
def test_a_box_with_the_solution_on_its_ring_reproduces_the_solution(sigma, control, cost):
    w = mapgen.scaled(paper_maze(), 1)  # 60², walls one cell thick
    rc = None
    if cost == "field":
        rc = 0.05 + 0.1 * np.random.default_rng(1).random(w.shape)
    elif cost is not None:
        rc = cost
    gamma = 0.97
    ref = _direct(w, sigma, gamma, control=control, running_cost=rc).value
    win = (slice(12, 41), slice(5, 33))
    inner = _inner(w, win)
    start = ref.copy()
    start[inner] += 0.3 * np.random.default_rng(0).random(int(inner.sum()))  # a wrong interior
    got = local.crop_solve(w, start, win, sigma=sigma, gamma=gamma, running_cost=rc, tol=1e-13,
                           control=control, linear_solver="direct")
    assert got is not None
    value, iters = got
    assert iters >= 1
    np.testing.assert_allclose(value[inner], ref[inner], rtol=0, atol=1e-10)
    np.testing.assert_array_equal(value[~inner], start[~inner])  # nothing outside the box moves


def test_a_box_at_the_grid_edge_keeps_the_absorbing_edge():
    w = mapgen.scaled(paper_maze(), 1)
    ref = _direct(w, 0.5, 0.97).value
    win = (slice(0, 25), slice(35, 60))  # the top right corner: two sides on the grid's edge
    inner = _inner(w, win)
    start = ref.copy()
    start[inner] = 0.0
    got = local.crop_solve(w, start, win, sigma=0.5, gamma=0.97, running_cost=None, tol=1e-13)
    np.testing.assert_allclose(got[0][inner], ref[inner], rtol=0, atol=1e-10)


def test_a_box_that_cannot_be_posed_is_refused():
    ob = np.zeros((20, 20), bool)
    go = np.zeros((20, 20), bool)
    go[0, 0] = True
    w = World(ob, go, periodic=(True, False))
    assert local.crop_solve(w, np.zeros(w.shape), (slice(5, 10), slice(5, 10)), sigma=0.5,
                            gamma=0.9, running_cost=None, tol=1e-10) is None  # periodic axes
    # γ = 1, no running cost, a box whose ring is all obstacle: its chain never stops
    ob2 = np.zeros((20, 20), bool)
    ob2[4, 4:12] = ob2[11, 4:12] = ob2[4:12, 4] = ob2[4:12, 11] = True
    w2 = World(ob2, go)
    assert local.crop_solve(w2, np.zeros(w2.shape), (slice(4, 12), slice(4, 12)), sigma=0.5,
                            gamma=1.0, running_cost=None, tol=1e-10) is None


def test_hot_windows_box_each_group_and_refuse_a_spread_residual():
    w = World(np.zeros((400, 400), bool), _corner(400))
    ff = np.flatnonzero(w.free.ravel())
    scaled = np.zeros(ff.size)
    where = {(100, 120): 1.0, (103, 125): 0.5, (300, 310): 0.2, (50, 350): 1e-5}
    for (k, j), v in where.items():
        scaled[np.searchsorted(ff, k * 400 + j)] = v
    wins = local.hot_windows(w, ff, scaled, 1.0)
    assert wins is not None and len(wins) == 2  # (50, 350) is below HOT × the maximum
    for k, j in [(100, 120), (103, 125), (300, 310)]:
        box = [b for b in wins if b[0].start <= k < b[0].stop and b[1].start <= j < b[1].stop]
        assert len(box) == 1
        b = box[0]
        assert (k - b[0].start >= local.MARGIN and b[0].stop - k > local.MARGIN
                and j - b[1].start >= local.MARGIN and b[1].stop - j > local.MARGIN)
    spread = np.ones(ff.size)
    assert local.hot_windows(w, ff, spread, 1.0) is None  # the whole grid: not local
    many = np.zeros(ff.size)  # more groups than MAX_WINDOWS
    for i in range(local.MAX_WINDOWS + 1):
        k, j = 8 + 96 * (i // 4), 8 + 96 * (i % 4)
        many[np.searchsorted(ff, k * 400 + j)] = 1.0
    assert local.hot_windows(w, ff, many, 1.0) is None


def _corner(n):
    g = np.zeros((n, n), bool)
    g[0, 0] = True
    return g


def test_front_correction_removes_a_local_error():
    w = mapgen.scaled(paper_maze(), 4)  # 240², ~51,000 free nodes (>= local.MIN_NODES)
    assert int(w.free.sum()) >= local.MIN_NODES
    sigma, gamma = 2.0, 0.99
    ref = _direct(w, sigma, gamma).value
    prob = hjb._prepare(w, sigma, gamma, "paper", None, "standard", None)
    U = ref.ravel()[prob.st.free_flat] - prob.base0
    bump = np.zeros(w.shape)
    bump[161:165, 66:69] = 1e-3  # inside one BLOCK: the box (5 × 5 blocks) fits MAX_SHARE
    U = U + bump.ravel()[prob.st.free_flat]
    _, _, N, inc = prob.step(U)
    res = prob.residual(N, inc)
    fixed = local.front_correction(prob, U, N, inc, res, 1e-10)
    assert fixed is not None
    _, _, N2, inc2 = prob.step(fixed)
    assert prob.residual(N2, inc2) < 1e-3 * res
    # the box is solved to local.SUB_TOL × the residual: the 1e-3 error is gone to ~1e-6
    np.testing.assert_allclose(fixed + prob.base0, ref.ravel()[prob.st.free_flat], rtol=0,
                               atol=1e-5)
    # a residual spread over the whole map is no front: nothing to do
    spread = U + 1e-3 * np.random.default_rng(0).random(U.size)
    _, _, N3, inc3 = prob.step(spread)
    assert local.front_correction(prob, spread, N3, inc3, prob.residual(N3, inc3), 1e-10) is None


@pytest.fixture
def fine_counts(monkeypatch):
    """(unknowns, evaluations, front corrections) of every policy iteration that follows."""
    seen: list = []
    pi = hjb._policy_iteration

    def spy(prob, U, **kw):
        out = pi(prob, U, **kw)
        seen.append((prob.st.m, out.iterations, out.local_solves))
        return out

    monkeypatch.setattr(hjb, "_policy_iteration", spy)
    return seen


def test_policy_iteration_with_front_corrections_reaches_the_direct_solution(fine_counts,
                                                                             monkeypatch):
    from hjbplan.chain import _sweep

    # 300² maze at σ = 1 (multilevel by default): its fine policy iteration stalls on one front
    w = mapgen.scaled(paper_maze(), 5)
    m = int(w.free.sum())
    got = solve_hjb(w, sigma=1.0, gamma=0.99, tol=1e-10)
    assert got.converged and got.residuals[-1] <= 1e-10
    fine = [c for c in fine_counts if c[0] == m]
    assert len(fine) == 1
    direct = _direct(w, 1.0, 0.99)
    np.testing.assert_allclose(got.value, direct.value, rtol=0, atol=1e-9)
    if not _sweep.AVAILABLE:
        return  # the plain install: its iteration differs (no sweeps); the answer is the same
    assert fine[0][2] >= 1  # a front correction was kept
    monkeypatch.setattr(local, "MIN_NODES", 10**12)  # off
    fine_counts.clear()
    off = solve_hjb(w, sigma=1.0, gamma=0.99, tol=1e-10)
    fine_off = [c for c in fine_counts if c[0] == m]
    np.testing.assert_allclose(off.value, direct.value, rtol=0, atol=1e-9)
    assert fine_off[0][2] == 0 and fine_off[0][1] > fine[0][1]  # 9 evaluations against 4


def test_no_front_correction_in_the_diffusion_dominated_regime(fine_counts):
    # σ² > SWEEP_SIGMA2·δ: the residual of a stall is not local in effect (1020² maze, σ = 6:
    # 8 windows tried, the same 8 evaluations, 1.2 s more), so none is tried
    w = mapgen.scaled(paper_maze(), 4)
    sigma = 1.01 * np.sqrt(hjb.SWEEP_SIGMA2 * w.spacing)
    got = solve_hjb(w, sigma=sigma, gamma=0.99, tol=1e-10)
    assert got.converged
    assert fine_counts and all(c[2] == 0 for c in fine_counts)


def test_a_rejected_front_correction_leaves_the_course_as_it_was(monkeypatch):
    # a correction whose residual is higher is dropped, and policy iteration goes on from U with
    # U's step made again (the first one is freed for the correction's): the same residuals and
    # the same answer, bit for bit, as a solve whose corrections all came back empty
    w = mapgen.scaled(paper_maze(), 5)  # 300² maze at σ = 1: its fine level stalls on a front
    calls = []
    real = local.front_correction

    def worse(prob, U, N, inc, res, tol):
        fixed = real(prob, U, N, inc, res, tol)
        calls.append(fixed is not None)
        return None if fixed is None else U + 1e-3  # a start whose residual is far higher

    monkeypatch.setattr(local, "front_correction", worse)
    rejected = solve_hjb(w, sigma=1.0, gamma=0.99, tol=1e-10)
    assert any(calls)  # some correction was offered, and dropped
    monkeypatch.setattr(local, "front_correction", lambda *a: None)
    none = solve_hjb(w, sigma=1.0, gamma=0.99, tol=1e-10)
    assert rejected.converged and none.converged
    assert rejected.residuals == none.residuals
    np.testing.assert_array_equal(rejected.value, none.value)
