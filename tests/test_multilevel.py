"""Multilevel (nested) policy iteration: coarsening, prolongation and the unchanged fixed point."""

import numpy as np
import pytest

from hjbplan import World, bellman_residual, solve_harmonic, solve_hjb
from hjbplan.experiments.paper_maze import paper_maze
from hjbplan.problems import mapgen
from hjbplan.solvers import hjb, multigrid
from hjbplan.solvers import multilevel as ml


def naive_coarsen(world, c):
    """Cell by cell, from the rule as the docstring states it (odd sides padded with obstacles)."""
    ny, nx = world.shape
    out_ob = np.zeros(((ny + 1) // 2, (nx + 1) // 2), bool)
    out_goal = np.zeros_like(out_ob)
    out_cost = np.zeros(out_ob.shape)
    out_c = np.zeros(out_ob.shape)
    for I in range(out_ob.shape[0]):
        for K in range(out_ob.shape[1]):
            ob, goal, costs_g, costs_o, cs = 0, False, [], [], []
            for i in (2 * I, 2 * I + 1):
                for k in (2 * K, 2 * K + 1):
                    if i >= ny or k >= nx:
                        ob += 1
                        costs_o.append(world.edge_cost)
                    elif world.goal[i, k]:
                        goal = True
                        costs_g.append(world.cost[i, k])
                    elif world.obstacle[i, k]:
                        ob += 1
                        costs_o.append(world.cost[i, k])
                    else:
                        cs.append(c[i, k])
            out_goal[I, K] = goal
            out_ob[I, K] = not goal and ob >= 2
            if goal:
                out_cost[I, K] = np.mean(costs_g)
            elif out_ob[I, K]:
                out_cost[I, K] = np.mean(costs_o)
            out_c[I, K] = np.mean(cs) if cs else 0.0
    return out_ob, out_goal, out_cost, out_c


@pytest.mark.parametrize("shape", [(10, 14), (11, 9)])
def test_coarsen_matches_the_rule_cell_by_cell(shape):
    rng = np.random.default_rng(5)
    ob = rng.uniform(size=shape) < 0.4
    goal = (rng.uniform(size=shape) < 0.05) & ~ob
    cost = np.where(ob, rng.uniform(0.5, 2, shape), np.where(goal, rng.uniform(-2, -0.5, shape), 0))
    w = World(ob, goal, cost=cost, edge_cost=1.5)
    c = rng.uniform(0, 1, shape)
    cw, cc = ml.coarsen(w, c)
    n_ob, n_goal, n_cost, n_c = naive_coarsen(w, c)
    np.testing.assert_array_equal(cw.obstacle, n_ob)
    np.testing.assert_array_equal(cw.goal, n_goal)
    np.testing.assert_allclose(cw.cost, n_cost, rtol=0, atol=1e-15)
    free = cw.free
    np.testing.assert_allclose(cc[free], n_c[free], rtol=0, atol=1e-15)
    assert cw.spacing == 2 * w.spacing and cw.edge_cost == 1.5


def corridor_world(width, offset=0, n=64):
    """A wall across the map with one door of ``width`` cells; the goal beyond it."""
    ob = np.zeros((n, n), bool)
    ob[n // 2 : n // 2 + 2, :] = True
    ob[n // 2 : n // 2 + 2, 10 + offset : 10 + offset + width] = False
    goal = np.zeros_like(ob)
    goal[n - 3 : n - 1, n - 3 : n - 1] = True
    return World(ob, goal)


def test_a_level_that_closes_a_one_cell_door_is_refused():
    w = corridor_world(1, offset=1)
    cw, _ = ml.coarsen(w, np.zeros(w.shape))
    assert not ml.keeps_topology(w, cw)
    # a 4-cell door survives the coarsening at any offset, and the level is kept
    for off in (0, 1):
        w4 = corridor_world(4, offset=off)
        assert ml.keeps_topology(w4, ml.coarsen(w4, np.zeros(w4.shape))[0])


def test_prolongation_reproduces_linear_fields_away_from_obstacles():
    n = 24
    ob = np.zeros((n, n), bool)
    ob[:, 0] = True
    goal = np.zeros_like(ob)
    goal[n - 1, n - 1] = True
    fine = World(ob, goal)
    coarse, _ = ml.coarsen(fine, np.zeros(fine.shape))
    # a linear function of the node centres (fine node i at coordinate i, coarse node I at 2I + 1/2)
    yc, xc = np.meshgrid(2 * np.arange(coarse.shape[0]) + 0.5, 2 * np.arange(coarse.shape[1]) + 0.5,
                         indexing="ij")
    field = 0.3 * yc - 0.7 * xc + 2.0
    got = ml.prolong(coarse, field, fine)
    yi, xi = np.nonzero(fine.free)
    want = 0.3 * yi - 0.7 * xi + 2.0
    inner = (yi >= 1) & (yi <= n - 2) & (xi >= 3) & (xi <= n - 2)  # all 4 coarse neighbours free
    np.testing.assert_allclose(got[inner], want[inner], rtol=0, atol=1e-12)
    assert np.all(np.isfinite(got))


def _prolong_by_map_coordinates(coarse, field, fine):
    """The prolongation written with scipy's generic interpolation (the form before round 14):
    fine node i at coarse coordinate (i − ½)/2, order 1, edges clamped, weighted over the coarse
    non-obstacle nodes (only where such a node carries weight)."""
    from scipy import ndimage

    idx = np.nonzero(fine.free)
    coords = np.stack([(i - 0.5) / 2.0 for i in idx]).astype(float)
    num = ndimage.map_coordinates(np.where(coarse.obstacle, 0.0, field), coords, order=1,
                                  mode="nearest")
    den = ndimage.map_coordinates((~coarse.obstacle).astype(float), coords, order=1,
                                  mode="nearest")
    return num, den


@pytest.mark.parametrize("shape", [(37,), (24, 31), (9, 14, 11), (2, 40)])
def test_prolongation_equals_scipy_multilinear_interpolation(shape):
    rng = np.random.default_rng(len(shape) + shape[-1])
    ob = rng.random(shape) < 0.3
    goal = np.zeros(shape, bool)
    goal.flat[int(np.flatnonzero(~ob)[0])] = True
    fine = World(ob, goal)
    coarse, _ = ml.coarsen(fine, np.zeros(shape))
    field = rng.standard_normal(coarse.shape)
    got = ml.prolong(coarse, field, fine)
    num, den = _prolong_by_map_coordinates(coarse, field, fine)
    ok = den > 1e-12
    assert ok.any()
    np.testing.assert_allclose(got[ok], num[ok] / den[ok], rtol=0, atol=1e-14)
    assert np.all(np.isfinite(got))


def test_prolongation_ignores_obstacle_values():
    fine = corridor_world(4)
    coarse, _ = ml.coarsen(fine, np.zeros(fine.shape))
    field = np.where(coarse.obstacle, 1e6, 1.0)  # obstacle nodes must carry no weight
    np.testing.assert_allclose(ml.prolong(coarse, field, fine), 1.0, rtol=0, atol=1e-12)


def test_level_sigma():
    assert ml.level_sigma(1.0, 1.0, 2.0, beta=0.36) == pytest.approx(0.8, abs=1e-15)
    assert ml.level_sigma(1.0, 1.0, 8.0, beta=0.36, floor=0.0) == 0.0
    # the floor: σ_ℓ never below SIGMA_FLOOR·σ (σ_ℓ = 0 only for σ = 0)
    assert ml.level_sigma(1.0, 1.0, 8.0, beta=0.36) == pytest.approx(ml.SIGMA_FLOOR, abs=1e-15)
    assert ml.level_sigma(0.5, 1.0, 2.0, beta=0.36, floor=0.5) == pytest.approx(0.25, abs=1e-15)
    assert ml.level_sigma(0.0, 1.0, 2.0) == 0.0
    assert ml.level_sigma(1e6, 1.0, 4.0, beta=0.36) == pytest.approx(1e6, rel=1e-12)


@pytest.fixture
def spy(monkeypatch):
    """Records the number of coarse levels each multilevel start used."""
    used = []
    orig = ml.coarse_start

    def wrapped(prob, **kw):
        U = orig(prob, **kw)
        used.append(getattr(prob, "coarse_levels", 0) if U is not None else 0)
        return U

    monkeypatch.setattr(ml, "coarse_start", wrapped)
    return used


CASES = [(0.3, "paper"), (1.0, "paper"), (1.0, "exact"), (50.0, "paper"), (50.0, "exact"),
         (1e6, "paper")]


@pytest.mark.parametrize("sigma, control", CASES)
def test_same_fixed_point_as_the_single_level_solve(sigma, control, spy):
    # 180² (about 24,000 free nodes: the evaluations take the multigrid path), 2 coarse levels;
    # both solved to 1e-11 (the multigrid's floor is ~1e-12): a scaled residual r bounds the
    # value error by about r × (horizon in steps), here ~1e-9
    w = mapgen.scaled(paper_maze(), 3)
    ref = solve_hjb(w, sigma=sigma, gamma=0.99, control=control, multilevel=False, tol=1e-11)
    got = solve_hjb(w, sigma=sigma, gamma=0.99, control=control, multilevel=True, tol=1e-11)
    assert spy and spy[-1] >= 1  # the multilevel start really ran
    assert got.converged and got.residual <= 1e-11
    assert bellman_residual(got) <= 1e-11
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)
    if sigma >= 1e3:  # the deviation form keeps its relative precision
        np.testing.assert_allclose(got.deviation, ref.deviation, rtol=0,
                                   atol=1e-10 * np.max(np.abs(ref.deviation)))


@pytest.mark.parametrize("family", ["room", "random", "longmaze"])
def test_other_map_families_against_the_direct_solver(family, spy):
    w = {"room": lambda: mapgen.open_room(128, walls=3, seed=0),
         "random": lambda: mapgen.random_map(128, 0.3, seed=0, block=4),
         "longmaze": lambda: mapgen.long_maze(128, 6, seed=0, wall_width=2)}[family]()
    for sigma in (0.7,):
        ref = solve_hjb(w, sigma=sigma, gamma=0.99, multilevel=False, linear_solver="direct", tol=1e-11)
        got = solve_hjb(w, sigma=sigma, gamma=0.99, multilevel=True, tol=1e-11,
                        linear_solver="multigrid" if multigrid.numba_available() else "amg")
        assert bellman_residual(got) <= 1e-11
        np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)
    assert spy and min(spy) >= 1


def test_the_default_threshold_turns_it_on(monkeypatch, spy):
    w = mapgen.scaled(paper_maze(), 2)
    monkeypatch.setattr(ml, "MIN_CELLS", 10**9)
    solve_hjb(w, sigma=1.0, gamma=0.99)
    assert spy == []
    monkeypatch.setattr(ml, "MIN_CELLS", 1000)
    solve_hjb(w, sigma=1.0, gamma=0.99)
    assert spy and spy[-1] >= 1


@pytest.mark.parametrize("sigma2, on", [(36.0, True), (49.0, True), (50.0, False), (64.0, False)])
def test_the_default_runs_below_the_laplace_preconditioned_regime(sigma2, on, spy, monkeypatch):
    # 240² maze (~46,000 free nodes ≥ MIN_CELLS): multilevel by default while σ² < 50δ, where the
    # fine level then solves for J itself (no Φ); from σ² = 50δ single-level, on Φ (the deviation
    # or the harmonic base). The answer is the direct solver's either way.
    assert ml.MAX_SIGMA2 == hjb.LAPLACE_SIGMA2
    w = mapgen.scaled(paper_maze(), 4)
    assert int(w.free.sum()) >= ml.MIN_CELLS and w.spacing == 1.0
    sigma = float(np.sqrt(sigma2))
    forms = []
    pi = hjb._policy_iteration

    def record(prob, U, **kw):
        forms.append((prob.st.m, prob.deviation or prob.harmonic_base))
        return pi(prob, U, **kw)

    monkeypatch.setattr(hjb, "_policy_iteration", record)
    got = solve_hjb(w, sigma=sigma, gamma=0.99, tol=1e-10)
    assert got.converged
    assert ml.wanted(w, sigma) is on
    assert (bool(spy) and spy[-1] >= 1) is on
    fine = [d for m, d in forms if m == int(w.free.sum())]
    assert fine == [not on]  # with a coarse start the fine level solves for J on no Φ
    ref = solve_hjb(w, sigma=sigma, gamma=0.99, tol=1e-12, multilevel=False,
                    linear_solver="direct")
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)


def test_an_unusable_hierarchy_falls_back_to_the_single_level_start(spy):
    # a maze of one-cell corridors: the first coarsening closes them, so no level is kept
    w = mapgen.long_maze(64, 1, seed=0)
    sol = solve_hjb(w, sigma=0.5, gamma=0.99, multilevel=True)
    assert spy == [0] and sol.converged


def test_a_given_harmonic_potential_is_used_by_the_fine_level(spy):
    w = mapgen.scaled(paper_maze(), 2)
    phi = solve_harmonic(w)
    a = solve_hjb(w, sigma=1e4, gamma=0.99, harmonic=phi, multilevel=True)
    b = solve_hjb(w, sigma=1e4, gamma=0.99, multilevel=False)
    np.testing.assert_allclose(a.deviation, b.deviation, rtol=0, atol=1e-10 * np.abs(b.deviation).max())


def test_coarse_levels_above_the_lu_size_take_the_multigrid(monkeypatch):
    # 180² maze: its 90² level (~6,000 free nodes) is below linalg.DIRECT_LIMIT but above
    # COARSE_MULTIGRID_MIN, so its evaluations go to the multigrid; the 45² level to LU
    from hjbplan.solvers import hjb as hjb_mod
    from hjbplan.solvers import linalg

    if not linalg.numba_available():
        pytest.skip("numba not installed")
    seen = []
    orig = hjb_mod._policy_iteration

    def spy_pi(prob, U, **kw):
        out = orig(prob, U, **kw)
        seen.append((prob.st.m, kw["linear_solver"], out.linear_solver))
        return out

    monkeypatch.setattr(hjb_mod, "_policy_iteration", spy_pi)
    w = mapgen.scaled(paper_maze(), 3)
    got = solve_hjb(w, sigma=1.0, gamma=0.99, multilevel=True, tol=1e-11)
    ref = solve_hjb(w, sigma=1.0, gamma=0.99, multilevel=False, linear_solver="direct", tol=1e-11)
    coarse = seen[:-2]  # the two fine solves come last
    assert any(ml.COARSE_MULTIGRID_MIN <= m <= linalg.DIRECT_LIMIT and ls == "multigrid"
               and used.startswith("bicgstab") for m, ls, used in coarse)
    assert all(ls == "auto" or ls is None for m, ls, _ in coarse if m < ml.COARSE_MULTIGRID_MIN)
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)
