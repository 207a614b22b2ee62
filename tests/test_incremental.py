"""Incremental planner: after any update sequence the warm value equals a cold solve."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hjbplan.problems.incremental import IncrementalPlanner
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World

N = 9
OPS = ("add_obstacle", "remove_obstacle", "add_goal", "remove_goal", "goal_cost")


def _base():
    ob = np.zeros((N, N), bool)
    ob[4, 1:6] = True
    go = np.zeros((N, N), bool)
    go[7, 7] = True
    go[1, 1] = True
    return World(ob, go)


rect = st.tuples(st.integers(0, N - 1), st.integers(0, N - 1), st.integers(1, 3), st.integers(1, 3))
op = st.tuples(st.sampled_from(OPS), rect, st.floats(-3.0, -0.5))


def _rect(r):
    i, j, h, w = r
    m = np.zeros((N, N), bool)
    m[i : i + h, j : j + w] = True
    return m


def _apply(p, name, r, cost):
    m = _rect(r)
    if name == "add_obstacle":
        p.add_obstacle(m)
    elif name == "remove_obstacle":
        p.remove_obstacle(m)
    elif name == "add_goal":
        p.add_goal(m, cost=cost)
    elif name == "remove_goal":
        p.remove_goal(m)
    else:
        C = np.array(p.world.cost)
        C[m & p.world.goal] = cost
        p.set_costs(C)


CONFIGS = [
    dict(planner="harmonic"),
    dict(planner="hjb", sigma=0.5, gamma=0.95),
    dict(planner="hjb", sigma=3.0, gamma=0.95),   # deviation formulation, Φ kept warm too
]


@pytest.mark.parametrize("cfg", CONFIGS, ids=["harmonic", "sigma0.5", "sigma3"])
@settings(max_examples=12, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=st.lists(op, min_size=1, max_size=5))
def test_any_update_sequence_equals_a_cold_solve(cfg, ops):
    p = IncrementalPlanner(_base(), **cfg)
    p.solve()
    for name, r, cost in ops:
        before = p.world
        if name in ("remove_goal", "add_obstacle") and not (p.world.goal & ~_rect(r)).any():
            # the one invalid update these ops can make: no goal left (every other is valid)
            with pytest.raises(ValueError, match=r"^the world has no goal cell; mark at least one goal"):
                _apply(p, name, r, cost)
            assert p.world is before          # an invalid update leaves the planner unchanged
            continue
        _apply(p, name, r, cost)
        if np.random.default_rng(len(p.history)).random() < 0.5:
            p.solve()                          # sometimes several updates between solves
    warm = p.solution
    w = p.world
    if cfg["planner"] == "harmonic":
        cold = solve_harmonic(w)
        atol = 1e-14                           # measured 0 (the same direct solve)
    else:
        cold = solve_hjb(w, sigma=cfg["sigma"], gamma=cfg["gamma"])
        atol = 2e-10                           # 2 × the solve's tol; measured ≤ 5.0e-11
    np.testing.assert_allclose(warm.value, cold.value, atol=atol, rtol=0)
    assert all(rec.warm for rec in p.history[1:])


def test_updates_change_the_world_as_stated():
    p = IncrementalPlanner(_base(), planner="hjb", sigma=0.5, gamma=0.9)
    m = np.zeros((N, N), bool)
    m[1, 1] = True
    p.add_obstacle(m, cost=2.0, reflecting=True)
    assert p.world.obstacle[1, 1] and not p.world.goal[1, 1]
    assert p.world.cost[1, 1] == 2.0 and p.world.reflecting[1, 1]
    p.remove_obstacle(m)
    assert p.world.free[1, 1] and not p.world.reflecting[1, 1]
    p.add_goal(m, cost=-4.0)
    assert p.world.goal[1, 1] and p.world.cost[1, 1] == -4.0
    sol = p.solution
    assert not p.stale and sol.world is p.world
    p.set_running_cost(0.5)
    assert p.stale
    np.testing.assert_allclose(
        p.solution.value,
        solve_hjb(p.world, sigma=0.5, gamma=0.9, running_cost=0.5).value, atol=1e-8)


def test_removing_the_last_goal_is_refused():
    p = IncrementalPlanner(_base())
    with pytest.raises(ValueError, match="no goal"):
        p.remove_goal(np.ones((N, N), bool))
    assert p.world.goal.sum() == 2
    with pytest.raises(ValueError, match="shape"):
        p.add_obstacle(np.ones((3, 3), bool))
    with pytest.raises(ValueError, match="sigma"):
        IncrementalPlanner(_base(), planner="hjb")


def test_warm_start_needs_fewer_policy_iterations_after_a_local_change():
    n = 40
    ob = np.zeros((n, n), bool)
    ob[20, 5:30] = True
    go = np.zeros((n, n), bool)
    go[35, 35] = True
    p = IncrementalPlanner(World(ob, go), planner="hjb", sigma=0.5, gamma=0.95)
    p.solve()
    m = np.zeros((n, n), bool)
    m[10:12, 10:12] = True
    warm = p.add_obstacle(m).solve()
    cold = p.cold_solve()
    assert warm.iterations < cold.iterations
    np.testing.assert_allclose(warm.value, cold.value, atol=1e-8)
