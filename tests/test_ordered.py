"""The σ = 0 ordered pass (hjbplan.chain._ordered): numba kernels, the heapq twin, a naive reference.

The reference is written here: plain value iteration J ← BJ with the vectorised control rule of
hjbplan.chain.control (Jacobi, from J = 0, to a fixed point), which knows nothing of orderings.
"""

import numpy as np
import pytest

from hjbplan import World, solve_hjb
from hjbplan.chain import _ordered, _sweep
from hjbplan.chain.control import improve
from hjbplan.stencil import build_stencil


def _improve(d, J0, rule, sigma, lam, dl, cost):
    """control.improve with either of its signatures (plain numbers, or a ChainParams)."""
    try:
        from hjbplan.chain.params import ChainParams
    except ImportError:
        return improve(d, J0, rule, sigma, lam, dl, cost)
    return improve(d, J0, rule, ChainParams(sigma, lam, dl, cost))


def naive_sigma0(world, gamma, rule, cost=0.0, sweeps=20000):
    """J at σ = 0 by Jacobi value iteration with the vectorised rule (the slow, obvious way)."""
    st = build_stencil(world)
    lam = -np.log(gamma)
    ext = st.extend(np.where(world.free, 0.0, world.cost), world.edge_cost)
    for _ in range(sweeps):
        _, _, _, inc = _improve(st.differences(ext), ext[st.free_flat], rule, 0.0, lam,
                                world.spacing, cost)
        ext[st.free_flat] += inc
        if np.max(np.abs(inc)) < 1e-15:  # round-off cycles at ~1.5e-16
            break
    else:  # pragma: no cover - the reference itself must converge
        raise AssertionError("the naive reference did not converge")
    return ext[st.free_flat]


def _maps():
    rng = np.random.default_rng(3)
    ob = rng.uniform(size=(13, 17)) < 0.25
    goal = np.zeros_like(ob)
    goal[2, 3] = goal[10, 14] = True
    ob[goal] = False
    cost = np.where(ob, rng.uniform(0.0, 1.0, ob.shape), np.where(goal, [[-1.0]], 0.0))
    cost[10, 14] = -0.6
    yield "random", World(ob, goal, cost=cost, spacing=0.7)
    ob = np.zeros((12, 14), bool)
    ob[3:9, 6] = True
    goal = np.zeros_like(ob)
    goal[6, 12] = True
    yield "wall", World(ob, goal)
    yield "periodic", World(ob, goal, periodic=(False, True))  # the general (stencil) kernel


MAPS = list(_maps())


@pytest.mark.parametrize("rule", ["paper", "exact"])
@pytest.mark.parametrize("name, world", MAPS, ids=[m[0] for m in MAPS])
def test_numpy_pass_equals_the_naive_fixed_point(name, world, rule):
    st = build_stencil(world)
    lam = -np.log(0.9)
    ref = naive_sigma0(world, 0.9, rule)
    J = _ordered.ordered_pass_numpy(world, st, lam, 0.0, rule == "exact")[st.free_flat]
    assert np.max(np.abs(J - ref)) < 1e-13


@pytest.mark.skipif(not _sweep.AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("rule", ["paper", "exact"])
@pytest.mark.parametrize("name, world", MAPS, ids=[m[0] for m in MAPS])
def test_numba_kernels_equal_the_numpy_pass(name, world, rule):
    st = build_stencil(world)
    lam = -np.log(0.9)
    exact = rule == "exact"
    Jp = _ordered.ordered_pass_numpy(world, st, lam, 0.0, exact)[st.free_flat]
    Jn = _ordered.ordered_pass(world, st, lam, 0.0, exact)[st.free_flat]
    assert np.max(np.abs(Jn - Jp)) <= 1e-12
    J, u, res = _ordered.solve_sigma0(world, st, lam, 0.0, exact)
    assert res < 1e-14
    grid = _ordered.solve_sigma0_grid(world, lam, None, exact)
    if name == "periodic":
        assert grid is None  # the padded grid has no wrap-around: the stencil kernel serves it
        return
    value, policy, gres = grid
    assert np.max(np.abs(value[world.free] - Jp)) <= 1e-12
    assert np.array_equal(value[~world.free], world.cost[~world.free])
    # the policy is the rule's control at the fixed point (as control.improve computes it)
    ext = st.extend(value, world.edge_cost)
    u_ref, _, N, inc = _improve(st.differences(ext), ext[st.free_flat], rule, 0.0, lam,
                                world.spacing, 0.0)
    np.testing.assert_allclose(policy[world.free], u_ref, atol=1e-7 if exact else 1e-14)
    assert np.all(policy[~world.free] == 0)
    assert gres == pytest.approx(np.max(np.abs(inc) * N) / world.spacing, abs=1e-15)
    assert gres < 1e-14


@pytest.mark.skipif(not _sweep.AVAILABLE, reason="numba not installed")
def test_running_cost_and_far_from_the_goal():
    """A running cost (array) and values that span many orders of magnitude (γ^T → 1e-9)."""
    ob = np.zeros((40, 60), bool)
    ob[5:35:6, 10:58] = True
    goal = np.zeros_like(ob)
    goal[0, 0] = True
    w = World(ob, goal)
    st = build_stencil(w)
    rng = np.random.default_rng(1)
    cost = rng.uniform(0, 0.002, st.m)
    lam = -np.log(0.98)
    for rule in ("paper", "exact"):
        ref = naive_sigma0(w, 0.98, rule, cost)
        Jp = _ordered.ordered_pass_numpy(w, st, lam, cost, rule == "exact")[st.free_flat]
        Jn = _ordered.ordered_pass(w, st, lam, cost, rule == "exact")[st.free_flat]
        assert np.max(np.abs(Jp - ref)) < 1e-14
        assert np.max(np.abs(Jn - Jp)) <= 1e-12
        full = np.zeros(w.shape)
        full[w.free] = cost
        value, _, res = _ordered.solve_sigma0_grid(w, lam, full, rule == "exact")
        assert np.max(np.abs(value[w.free] - ref)) < 1e-14
        assert res < 1e-13


def test_unreachable_region_gets_zero_and_solve_hjb_verifies():
    ob = np.zeros((9, 12), bool)
    ob[:, 5] = True  # the right part reaches no goal
    goal = np.zeros_like(ob)
    goal[4, 1] = True
    w = World(ob, goal)
    st = build_stencil(w)
    J = _ordered.ordered_pass_numpy(w, st, -np.log(0.9), 0.0, False)[:-1].reshape(w.shape)
    assert np.all(J[:, 6:] == 0) and np.all(J[:, :5][w.free[:, :5]] < 0)
    for rule in ("paper", "exact"):
        sol = solve_hjb(w, sigma=0.0, gamma=0.9, control=rule, tol=1e-12)
        ref = solve_hjb(w, sigma=0.0, gamma=0.9, control=rule, iteration="gauss-seidel", tol=1e-14)
        assert np.max(np.abs(sol.value - ref.value)) < 1e-12
        if _sweep.AVAILABLE:
            assert sol.iterations == 0  # the pass is the verified fixed point


@pytest.mark.skipif(not _sweep.AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("rule", ["paper", "exact"])
def test_solve_hjb_sigma0_direct_path_matches_policy_iteration(rule):
    from tests.conftest import wall_world

    w = wall_world((24, 31))
    direct = solve_hjb(w, sigma=0.0, gamma=0.95, control=rule)
    assert direct.iterations == 0 and direct.converged and direct.linear_solver is None
    # a running cost takes the stencil path (ordered pass, then policy iteration verifies)
    other = solve_hjb(World(w.obstacle, w.goal), sigma=0.0, gamma=0.95, control=rule,
                      running_cost=np.zeros(w.shape))
    assert np.max(np.abs(direct.value - other.value)) < 1e-14
    np.testing.assert_allclose(direct.policy, other.policy, atol=1e-7 if rule == "exact" else 0)
    ref = solve_hjb(w, sigma=0.0, gamma=0.95, control=rule, iteration="gauss-seidel", tol=1e-14)
    assert np.max(np.abs(direct.value - ref.value)) < 1e-12


def test_without_numba_the_heapq_pass_serves(monkeypatch):
    """With numba switched off the entry points take the heapq twin, and agree with the kernels."""
    w = MAPS[0][1]
    st = build_stencil(w)
    lam = -np.log(0.9)
    fast = _ordered.solve_sigma0(w, st, lam, 0.0, False)
    monkeypatch.setattr(_sweep, "AVAILABLE", False)
    assert _ordered.solve_sigma0_grid(w, lam, None, False) is None
    J, u, res = _ordered.solve_sigma0(w, st, lam, 0.0, False)
    assert res < 1e-14
    assert np.max(np.abs(J - fast[0])) <= 1e-12
    np.testing.assert_allclose(u, fast[1], atol=1e-14)
    assert np.array_equal(_ordered.ordered_upwind(w, st, lam, 0.0, False),
                          _ordered.ordered_pass_numpy(w, st, lam, 0.0, False)[st.free_flat])
