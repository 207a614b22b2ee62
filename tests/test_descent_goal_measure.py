"""The goal-hitting measure G of the solved policy's chain and the descent of −log G (issue 10:
paths that always arrive at σ > 0, where the value J has local minima in dead ends).

G is checked against independent computations written here: a dense solve of the chain built
from eq. (7) by hand, the closed form of the linear recurrence in a 1-cell corridor (relative
precision down to 1e-80), and G = −J at σ = 0. The maps are generated here."""

from __future__ import annotations

import numpy as np
import pytest

from hjbplan.paths import Outcome, descend, descent_field, goal_measure
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World


def rooms(side: int = 7) -> World:
    """A main room with the goal on its left wall and a side room through a 1-cell door."""
    H, W = side + 2, 2 * side + 3
    ob = np.ones((H, W), bool)
    ob[1:-1, 1:side + 1] = False
    ob[1:-1, side + 2:-1] = False
    ob[H // 2, side + 1] = False
    goal = np.zeros_like(ob)
    goal[H // 2, 1] = True
    return World(ob, goal)


def _local_minima(world, J):
    """Free nodes strictly below all four neighbours (beyond the edge: the edge cost)."""
    V = np.pad(J, 1, constant_values=world.edge_cost)
    nb = np.minimum.reduce([V[:-2, 1:-1], V[2:, 1:-1], V[1:-1, :-2], V[1:-1, 2:]])
    return np.argwhere(world.free & (J < nb))


def dense_goal_measure(world: World, policy, sigma: float, gamma: float) -> np.ndarray:
    """G by a dense solve of ``G = γ^τ P G`` built node by node from eq. (7) (2-D, spacing δ):
    w(±e_i) = σ²/2 + δ·max(±u_i, 0), N = Σ w, τ = δ²/N; goal 1, obstacle and edge 0; periodic
    axes wrap, reflecting walls keep the chain in place."""
    free = np.argwhere(world.free)
    idx = -np.ones(world.shape, int)
    idx[tuple(free.T)] = np.arange(len(free))
    A = np.eye(len(free))
    b = np.zeros(len(free))
    d = world.spacing
    for k, node in enumerate(free):
        u = policy[tuple(node)]
        moves = []
        for i in range(2):
            for s in (-1, 1):
                moves.append((i, s, 0.5 * sigma**2 + d * max(s * u[i], 0.0)))
        N = sum(m[2] for m in moves)
        disc = gamma ** (d * d / N)
        for i, s, wt in moves:
            nb = node.copy()
            nb[i] += s
            if world.periodic[i]:
                nb[i] %= world.shape[i]
            if not (0 <= nb[i] < world.shape[i]):
                continue  # the edge absorbs with G = 0
            t = tuple(nb)
            p = disc * wt / N
            if world.goal[t]:
                b[k] += p
            elif world.reflecting[t]:
                A[k, k] -= p
            elif world.free[t]:
                A[k, idx[t]] -= p
    G = np.where(world.goal, 1.0, 0.0)
    G[tuple(free.T)] = np.linalg.solve(A, b)
    return G


@pytest.mark.parametrize("sigma, control", [(2.0, "paper"), (0.5, "exact")])
def test_goal_measure_matches_a_dense_solve_of_the_chain(sigma, control):
    w = rooms()
    sol = solve_hjb(w, sigma=sigma, gamma=0.9, control=control)
    G = goal_measure(sol)
    ref = dense_goal_measure(w, sol.policy, sigma, 0.9)
    np.testing.assert_allclose(G, ref, rtol=1e-13, atol=0)
    assert np.all(G[w.obstacle] == 0) and np.all(G[w.goal] == 1)


def test_goal_measure_with_periodic_axis_and_reflecting_walls():
    # random clutter, half of it reflecting; x wraps around; goal at row 4, column 5
    rng = np.random.default_rng(3)
    goal = np.arange(120).reshape(10, 12) == 4 * 12 + 5
    ob = (rng.random(goal.shape) < 0.2) & ~goal
    refl = ob & (rng.random(ob.shape) < 0.5)
    w = World(ob, goal, periodic=(False, True), reflecting=refl)
    sol = solve_hjb(w, sigma=0.7, gamma=0.95)
    np.testing.assert_allclose(goal_measure(sol), dense_goal_measure(w, sol.policy, 0.7, 0.95),
                               rtol=1e-13, atol=0)


def test_goal_measure_keeps_relative_precision_down_a_corridor():
    # 1-cell corridor: goal at column 0, free columns 1..L+1, the edge beyond; the side walls
    # absorb. With u_k = ±e_x the chain is the tridiagonal recurrence
    # N·G_k = γ^τ [(σ²/2 + δ[u_k = −e_x]) G_{k−1} + (σ²/2 + δ[u_k = +e_x]) G_{k+1}],
    # solved here by the Thomas algorithm in 60-digit decimal arithmetic
    from decimal import Decimal, getcontext

    getcontext().prec = 60
    L, sigma, gamma = 300, 1.0, 0.95
    ob = np.ones((3, L + 2), bool)
    ob[1] = False
    goal = np.zeros_like(ob)
    goal[1, 0] = True
    ob[1, 0] = False
    w = World(ob, goal)
    sol = solve_hjb(w, sigma=sigma, gamma=gamma)
    ux = sol.policy[1, 1:, 1]
    assert np.all(np.abs(ux) == 1) and np.all(sol.policy[1, 1:, 0] == 0)
    N = 2 * sigma**2 + 1.0
    disc = Decimal(gamma ** (1.0 / N))
    half = Decimal(0.5 * sigma**2)
    lo = [disc * (half + (1 if u < 0 else 0)) for u in ux]  # weight of G_{k-1}
    hi = [disc * (half + (1 if u > 0 else 0)) for u in ux]  # weight of G_{k+1}
    n = len(ux)
    c, d = [Decimal(0)] * n, [Decimal(0)] * n  # G_k = c_k G_{k+1} + d_k
    prev_c, prev_d = Decimal(0), Decimal(1)  # G_0 = 1 (the goal)
    for k in range(n):
        den = Decimal(N) - lo[k] * prev_c
        c[k] = hi[k] / den if k < n - 1 else Decimal(0)  # beyond the last cell: the edge, G = 0
        d[k] = lo[k] * prev_d / den
        prev_c, prev_d = c[k], d[k]
    ref = [Decimal(0)] * n
    nxt = Decimal(0)
    for k in range(n - 1, -1, -1):
        ref[k] = c[k] * nxt + d[k]
        nxt = ref[k]
    G = goal_measure(sol)[1, 1:]
    assert G[-1] < 1e-70  # tiny far away, still resolved
    np.testing.assert_allclose(G, np.array([float(r) for r in ref]), rtol=1e-13, atol=0)


def test_goal_measure_is_minus_j_at_sigma0():
    ob = np.zeros((12, 12), bool)
    ob[3:9, 6] = True
    goal = np.zeros_like(ob)
    goal[6, 10] = True
    w = World(ob, goal)
    sol = solve_hjb(w, sigma=0.0, gamma=0.9)
    G = goal_measure(sol)
    np.testing.assert_allclose(G[w.free], -sol.value[w.free], rtol=1e-13)


@pytest.mark.parametrize("sigma", [0.5, 2.0, 5.0])
def test_goal_measure_has_no_interior_maximum(sigma):
    # discrete maximum principle: every free node with G > 0 has a neighbour with a larger G
    w = rooms()
    sol = solve_hjb(w, sigma=sigma, gamma=0.9)
    G = goal_measure(sol)
    assert np.all(G[w.free] > 0)  # σ > 0: every neighbour has weight σ²/2
    P = np.pad(G, 1)
    nb = np.maximum.reduce([P[:-2, 1:-1], P[2:, 1:-1], P[1:-1, :-2], P[1:-1, 2:]])
    assert np.all(nb[w.free] > G[w.free])
    f = descent_field(sol)
    assert f.name == "log_goal_measure"
    assert len(_local_minima(w, f.value)) == 0


def test_descent_of_minus_log_g_arrives_where_j_stalls():
    # σ = 2, γ = 0.9: J has a local minimum in the side room (waiting there is worth more than
    # setting out); descending J stalls on it from half the map, −log G arrives from everywhere
    w = rooms()
    sol = solve_hjb(w, sigma=2.0, gamma=0.9)
    minima = _local_minima(w, sol.value)
    assert len(minima) >= 1 and np.all(sol.value[tuple(minima.T)] >= 0)  # J ≥ 0 at a minimum
    starts = w.to_world(np.argwhere(w.free).astype(float))
    old = descend(sol, starts, field="value")
    stalled = [e for o, e in zip(old.outcome, old.end, strict=True) if o is Outcome.STALLED]
    assert len(stalled) >= len(starts) // 3
    near = w.to_world(minima.astype(float))
    assert all(np.min(np.linalg.norm(near - e, axis=1)) < 1.0 for e in stalled)
    new = descend(sol, starts)
    assert all(o is Outcome.GOAL for o in new.outcome), new.counts()
    assert set(new.fields) == {"log_goal_measure"}
    same = descend(sol, starts, engine="numpy")
    assert same.labels == new.labels
    np.testing.assert_allclose(same.length, new.length, atol=1e-9)


def test_rule_keeps_travel_time_where_j_is_negative_and_h_for_harmonic():
    w = rooms()
    assert descent_field(solve_hjb(w, sigma=0.0, gamma=0.9)).name == "travel_time"
    # obstacles that pay less than nothing: J < 0 on every free node, so J has no local minimum
    cheap = World(w.obstacle, w.goal, obstacle_cost=-0.5, edge_cost=-0.5)
    sol = solve_hjb(cheap, sigma=2.0, gamma=0.9)
    assert np.all(sol.value[cheap.free] < 0)
    assert descent_field(sol).name == "travel_time"
    assert descent_field(solve_harmonic(w)).name == "log_goal_measure"
    with pytest.raises(ValueError, match="HJB solution"):
        goal_measure(solve_harmonic(w))


def test_monotone_rule_follows_the_value_itself():
    # field="monotone" (Figure 2): the value's own gradient through its precision transforms only
    w = rooms()
    sol0 = solve_hjb(w, sigma=0.0, gamma=0.9)
    assert descent_field(sol0, "monotone").name == "travel_time"
    sol = solve_hjb(w, sigma=2.0, gamma=0.9)
    assert descent_field(sol, "monotone").name == "value"
    assert descent_field(sol).name == "log_goal_measure"
    starts = w.to_world(np.argwhere(w.free).astype(float))
    mono, raw = descend(sol, starts, field="monotone"), descend(sol, starts, field="value")
    assert mono.labels == raw.labels and Outcome.STALLED in mono.outcome
    assert descent_field(solve_harmonic(w), "monotone").name == "log_goal_measure"
    with pytest.raises(ValueError, match="rule must be"):
        descent_field(sol, "travel")
    with pytest.raises(ValueError, match="field must be"):
        descend(sol, starts, field="travel")


def test_prepare_descent_caches_the_field_descend_uses():
    import importlib

    from hjbplan.paths import prepare_descent

    df = importlib.import_module("hjbplan.paths.descent_field")  # the module (the package
    # attribute of that name is the function)

    w = rooms()
    sol = solve_hjb(w, sigma=2.0, gamma=0.9)
    prepare_descent(sol)
    f = df._CACHE[sol]["auto"]
    assert f.name == "log_goal_measure" and descent_field(sol) is f
    starts = w.to_world(np.argwhere(w.free).astype(float))[::7]
    assert set(descend(sol, starts).fields) == {"log_goal_measure"}
    with pytest.raises(TypeError, match="needs a Solution"):
        prepare_descent(sol.value)


def test_goal_measure_refused_beyond_the_memory_budget_keeps_the_value(monkeypatch):
    # the LU factors' bound (16 B per natural-order fill entry) against the memory budget: over it,
    # goal_measure says so and the descent keeps J instead of running out of memory
    import hjbplan.memory as memory

    w = rooms()
    sol = solve_hjb(w, sigma=2.0, gamma=0.9)
    st_m = int(np.count_nonzero(w.free))
    monkeypatch.setattr(memory, "memory_budget", lambda cap=None: 8.0 * st_m * w.shape[1])
    with pytest.raises(ValueError, match="LU factors .* available; descend the value itself"):
        goal_measure(sol)
    assert descent_field(sol).name == "value"
    monkeypatch.setattr(memory, "memory_budget", lambda cap=None: 32.0 * st_m * w.shape[1])
    assert goal_measure(sol).shape == w.shape
