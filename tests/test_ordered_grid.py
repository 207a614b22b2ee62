"""The padded-grid σ = 0 kernels (hjbplan.chain._ordered_grid): scalar 2-D twins, the pass, the check.

References written here or elsewhere in the package, never the kernels under test: the n-D local
updates the 2-D twins copy (bit for bit), the heapq twin of the pass, and the vectorised control
rule of hjbplan.chain.control for the residual and the policy of the returned field.
"""

import math

import numpy as np
import pytest

from hjbplan import World, solve_hjb
from hjbplan.chain import _ordered, _ordered_grid, _sweep
from hjbplan.experiments.paper_maze import paper_maze
from hjbplan.problems.mapgen import random_map, scaled
from hjbplan.stencil import build_stencil

from .test_ordered import _improve

pytestmark = pytest.mark.skipif(not _sweep.AVAILABLE, reason="numba not installed")


def _pairs(rng, lam, m=4000):
    """Lower-neighbour pairs as the pass sees them: −γ^T values, ties, +inf, underflowing values."""
    t = rng.uniform(0.0, 3000.0, m)
    dt = rng.uniform(0.0, 1.3, m)
    a = np.stack([-np.exp(-lam * t), -np.exp(-lam * (t + dt))], 1)
    swap = rng.random(m) < 0.5
    a[swap] = a[swap][:, ::-1]
    a[rng.random(m) < 0.05, 1] = np.inf
    a[rng.random(m) < 0.05, 0] = np.inf
    a[:50, 1] = a[:50, 0]  # ties
    a[50:80, 0] = -1e-300 * rng.random(30)  # γ^T below the normal range
    a[80:90] = np.inf
    a[90:120, 1] = rng.uniform(0.0, 1.0, 30)  # an obstacle-like neighbour above J
    return a


@pytest.mark.parametrize("c", [0.0, 0.004])
@pytest.mark.parametrize("gamma", [0.99, 0.5])
def test_scalar_2d_updates_are_bitwise_the_nd_ones(c, gamma):
    rng = np.random.default_rng(7)
    lam = -math.log(gamma)
    dl = 0.7
    e1, e2 = _ordered_grid._consts(lam, dl)
    eld = math.exp(-lam * dl)
    X = _ordered_grid.start_table(lam, dl)
    R = _ordered_grid.rho_table(lam, dl)
    for a0, a1 in _pairs(rng, lam):
        a = np.array([a0, a1])
        ref_p = _ordered_grid._local_paper(a, 2, c, lam, dl, e1, e2, X)
        ref_e = _ordered_grid._local_exact(a, 2, c, lam, dl, e1, e2, R)
        got_p = _ordered_grid.local_paper2(a0, a1, c, lam, dl, e1, e2, X)
        got_e = _ordered_grid.local_exact2(a0, a1, c, lam, dl, eld, R)
        assert got_p == ref_p or (math.isnan(got_p) and math.isnan(ref_p)), (a0, a1)
        assert got_e == ref_e or (math.isnan(got_e) and math.isnan(ref_e)), (a0, a1)


def _worlds():
    yield "maze", scaled(paper_maze(), 3)  # 180², the benchmark family
    yield "random", random_map(150, 0.3, seed=2)
    rng = np.random.default_rng(5)
    ob = rng.random((140, 97)) < 0.2
    goal = np.zeros_like(ob)
    goal[3, 4] = goal[120, 90] = True
    ob[goal] = False
    ob |= ~World(ob, goal).goal_reachable  # no pockets (a one-cell pocket has no σ = 0 fixed point at 0)
    cost = np.where(ob, 1.0, np.where(goal, -1.0, 0.0))
    cost[120, 90] = -0.4
    yield "two goals, spacing 0.5", World(ob, goal, cost=cost, spacing=0.5, edge_cost=2.0)


WORLDS = list(_worlds())


@pytest.mark.parametrize("rule", ["paper", "exact"])
@pytest.mark.parametrize("name, world", WORLDS, ids=[w[0] for w in WORLDS])
def test_grid_solve_is_the_fixed_point_of_the_vectorised_rule(name, world, rule):
    """On maps of 14k–32k free nodes: equal to the heapq pass, and BJ = J by control.improve."""
    lam = -np.log(0.97)
    st = build_stencil(world)
    exact = rule == "exact"
    value, policy, res = _ordered.solve_sigma0_grid(world, lam, None, exact)
    ref = _ordered.ordered_pass_numpy(world, st, lam, 0.0, exact)[st.free_flat]
    assert np.max(np.abs(value[world.free] - ref)) <= 2e-15
    assert np.array_equal(value[~world.free], world.cost[~world.free])
    ext = st.extend(value, world.edge_cost)
    u_ref, _, N, inc = _improve(st.differences(ext), ext[st.free_flat], rule, 0.0, lam,
                                world.spacing, 0.0)
    assert np.max(np.abs(inc)) < 1e-15  # the plain Bellman residual of the returned field
    assert res == pytest.approx(np.max(np.abs(inc) * N) / world.spacing, rel=1e-6, abs=1e-16)
    if exact:  # the argmin is only defined to round-off where two controls tie
        assert np.mean(np.all(np.abs(policy[world.free] - u_ref) < 1e-7, axis=1)) > 0.99
    else:
        np.testing.assert_allclose(policy[world.free], u_ref, rtol=0, atol=1e-15)
    assert np.all(policy[~world.free] == 0)


def test_grid_pass_with_a_running_cost_and_in_3d():
    rng = np.random.default_rng(11)
    ob = rng.random((18, 21, 16)) < 0.2
    goal = np.zeros_like(ob)
    goal[2, 3, 4] = True
    ob[goal] = False
    w = World(ob, goal)
    st = build_stencil(w)
    lam = -np.log(0.9)
    cost = np.where(w.free, rng.uniform(0.0, 0.01, w.shape), 0.0)
    value, policy, res = _ordered.solve_sigma0_grid(w, lam, cost, False)
    ref = _ordered.ordered_pass_numpy(w, st, lam, cost[w.free], False)[st.free_flat]
    assert np.max(np.abs(value[w.free] - ref)) <= 1e-15
    ext = st.extend(value, w.edge_cost)
    u_ref, _, _, inc = _improve(st.differences(ext), ext[st.free_flat], "paper", 0.0, lam, 1.0,
                                cost[w.free])
    assert np.max(np.abs(inc)) < 1e-15 and res < 1e-14
    np.testing.assert_allclose(policy[w.free], u_ref, atol=1e-15)
    assert _ordered.solve_sigma0_grid(w, lam, cost, True) is None  # exact rule: 2-D only


def test_solve_hjb_sigma0_on_a_benchmark_sized_maze_is_the_policy_iteration_answer():
    """The direct σ = 0 path (no policy evaluation) and policy iteration started elsewhere agree."""
    w = scaled(paper_maze(), 4)  # 240²
    direct = solve_hjb(w, sigma=0.0, gamma=0.99)
    assert direct.iterations == 0 and direct.residual <= 1e-10
    pi = solve_hjb(w, sigma=0.0, gamma=0.99, running_cost=np.zeros(w.shape), initial=np.full(w.shape, -0.5))
    assert pi.iterations > 0 and pi.residual <= 1e-10
    # policy iteration stops at a scaled Bellman residual r ≤ tol, not at the fixed point: there
    # max|BJ − J| ≤ r (N ≥ δ at σ = 0), and the chain contracts by e^(−λτ) ≤ e^(−λδ/√2) per step,
    # so J is within r / (1 − e^(−λδ/√2)) of the direct answer (from this all-tied start the
    # sweeps' order is the index order: 27 iterations, r = 2.5e-11, off by 2.9e-11; with
    # argsort's order of ties it had found the final policy, off by 1e-15)
    bound = pi.residual / -math.expm1(np.log(0.99) * w.spacing / math.sqrt(2.0))
    assert np.max(np.abs(direct.value - pi.value)) <= bound
    assert np.max(np.abs(direct.value - pi.value)) < 1e-9


@pytest.mark.parametrize("A, delta, lam", [(-0.011570725961840935, 3.277801724439061e-05, 0.01005),
                                           (-0.5, 0.2, 0.1), (-0.9, 1e-9, 0.01), (-1e-3, 1e-6, 1.0)])
def test_exact_rho0_is_the_minimiser(A, delta, lam):
    """_exact_rho0 against bisection on φ'(ρ), φ(ρ) = λδq(ρ) − log(−(A + ρΔ)) (convex on [0, ½]).

    The first case is a node of the 1020² maze where the old safeguard fell back to ~30 bisection
    steps after Newton had converged; the answer was right then too, this pins it.
    """
    dl = 1.0

    def dphi(r):
        return lam * dl * (2 * r - 1) / math.sqrt(1 - 2 * r + 2 * r * r) - delta / (A + r * delta)

    lo, hi = 0.0, 0.5
    if dphi(0.0) >= 0:
        ref = 0.0
    else:
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if dphi(mid) < 0 else (lo, mid)
        ref = 0.5 * (lo + hi)
    rho = _sweep._exact_rho0(A, delta, lam, dl)
    assert abs(rho - ref) < 1e-12


@pytest.mark.parametrize("rule", ["paper", "exact"])
def test_values_that_underflow_do_not_divide_by_zero(rule):
    """γ = 0.001, an open 90², goal in a corner: J = −γ^T falls below 1e-300 (J − a underflows to 0;
    the paper rule's local Newton divided by zero there)."""
    goal = np.zeros((90, 90), bool)
    goal[0, 0] = True
    w = World(np.zeros((90, 90), bool), goal)
    sol = solve_hjb(w, sigma=0.0, gamma=0.001, control=rule)
    assert sol.iterations == 0 and sol.residual <= 1e-10
    assert 0 < np.count_nonzero(np.abs(sol.value) < 1e-290) < w.free.sum()
    st = build_stencil(w)
    ref = _ordered.ordered_pass_numpy(w, st, -np.log(0.001), 0.0, rule == "exact")[st.free_flat]
    assert np.max(np.abs(sol.value[w.free] - ref)) <= 1e-300


@pytest.mark.parametrize("shape", [(7, 9), (4, 5, 6), (3, 2, 4, 5)])
def test_padded_grid_layout(shape):
    """V and where of the padded grid against a NumPy construction (pad, mask, count)."""
    rng = np.random.default_rng(len(shape))
    ob = rng.random(shape) < 0.3
    goal = (rng.random(shape) < 0.1) & ~ob
    w = World(ob, goal, cost=np.where(ob, rng.uniform(0, 2, shape), np.where(goal, -1.0, 0.0)),
              edge_cost=3.0)
    V, where, offs, cost, pshape, inner, nfree = _ordered_grid.padded(w, None)
    refV = np.pad(np.where(w.free, np.inf, w.cost), 1, constant_values=3.0)
    refW = np.pad(np.where(w.free, -1, -2), 1, constant_values=-2)
    assert np.array_equal(V.reshape(pshape), refV) and np.array_equal(where.reshape(pshape), refW)
    assert nfree == w.free.sum() and where.dtype == np.int32
    strides = np.array(refV.strides) // refV.itemsize
    assert np.array_equal(offs, np.ravel([(-s, s) for s in strides]))


@pytest.mark.parametrize("rule", ["paper", "exact"])
@pytest.mark.parametrize("with_cost", [False, True])
def test_scalar_2d_check_is_bitwise_the_nd_check(rule, with_cost):
    """The 2-D check loop (value, policy, residual) against the n-D one on the same field."""
    w = random_map(120, 0.3, seed=4)
    lam = -np.log(0.95)
    rc = np.random.default_rng(0).uniform(0, 0.003, w.shape) if with_cost else None
    exact = rule == "exact"
    V, where, offs, cost, pshape, inner, nfree = _ordered_grid.padded(w, rc)
    table = _ordered_grid.rho_table if exact else _ordered_grid.start_table
    _ordered_grid.grid_pass(V, where, offs, 2, lam, 1.0, cost, exact, nfree, table(lam, 1.0))
    value, policy, res = _ordered_grid.grid_check(V, where, offs, w, lam, cost, exact, pshape, inner)
    U = np.zeros((V.size, 2))
    ref = _ordered_grid._check(V, where, offs, 2, lam, 1.0, cost, exact, U)
    assert res == ref
    assert np.array_equal(policy, U.reshape(pshape + (2,))[inner])
    assert np.array_equal(value, V.reshape(pshape)[inner])


# ------------------------------------------------------------------ the start tables
def _paper_root(a0, a1, lam, dl):
    """The paper rule's two-axis local equation at c = 0 by bisection (written here, no Newton).

    J = e^(−λτ)·Σ g_i a_i / Σ g_i, g_i = J − a_i, τ = δ|g|/Σ g, on (max(a0, a1), 1-D value).
    """
    lo, hi = max(a0, a1), math.exp(-lam * dl) * min(a0, a1)

    def f(J):
        g0, g1 = J - a0, J - a1
        s = g0 + g1
        tau = dl * math.hypot(g0, g1) / s
        return J - math.exp(-lam * tau) * (g0 * a0 + g1 * a1) / s

    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("gamma, dl", [(0.99, 1.0), (0.9, 0.3), (0.5, 1.0)])
def test_paper_start_table_lands_next_to_the_root_and_one_step_finishes(gamma, dl):
    """The tabulated start is the root to ≲ 1e-8 (3e-10 at γ = 0.99; any scale: the equation is
    homogeneous at c = 0), and the update from it is the root to round-off, as without the table."""
    lam = -math.log(gamma)
    e1, e2 = _ordered_grid._consts(lam, dl)
    X = _ordered_grid.start_table(lam, dl)
    rng = np.random.default_rng(1)
    for _ in range(300):
        a0 = -math.exp(rng.uniform(-200.0, 0.0))  # −γ^T over many scales
        a1 = a0 * (1.0 + e1 * rng.uniform(0.0, 1.0))  # the second axis below the 1-D value
        if rng.random() < 0.5:
            a0, a1 = a1, a0
        ref = _paper_root(a0, a1, lam, dl)
        start = _ordered_grid._table_start(min(a0, a1), max(a0, a1), e1, X)
        assert abs(start - ref) <= 1e-8 * abs(ref)
        got = _ordered_grid.local_paper2(a0, a1, 0.0, lam, dl, e1, e2, X)
        old = _ordered_grid.local_paper2(a0, a1, 0.0, lam, dl, e1, e2, _ordered_grid.NO_TABLE)
        assert abs(got - ref) <= 1e-15 * abs(ref)  # a few ulp: f itself rounds at that level
        assert abs(got - old) <= 1e-15 * abs(ref)


def _exact_min(lo, hi, lam, dl):
    """min over ρ ∈ [0, ½] of e^(−λδq(ρ))·(lo + ρ(hi − lo)), q = √(1 − 2ρ + 2ρ²), by golden
    section (the objective is unimodal there), and the pure axis ρ = 0: written here."""
    def G(r):
        return math.exp(-lam * dl * math.sqrt(1 - 2 * r + 2 * r * r)) * (lo + r * (hi - lo))

    a, b = 0.0, 0.5
    k = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(120):
        c, d = b - k * (b - a), a + k * (b - a)
        if G(c) < G(d):
            b = d
        else:
            a = c
    return min(G(0.0), G(0.5 * (a + b)))


@pytest.mark.parametrize("gamma, dl", [(0.99, 1.0), (0.97, 0.5), (0.5, 1.0)])
def test_exact_rho_table_gives_the_minimum(gamma, dl):
    """The exact rule's value from the tabulated ρ is the minimum over θ to round-off (the value is
    flat in ρ at the minimiser), and equals the Newton solve of _sweep._exact_theta0 to 2 ulp."""
    lam = -math.log(gamma)
    R = _ordered_grid.rho_table(lam, dl)
    assert len(R) == _ordered_grid.RHO_INTERVALS + 1
    rng = np.random.default_rng(2)
    for _ in range(300):
        lo = -math.exp(rng.uniform(-200.0, 0.0))
        hi = lo + rng.uniform(0.0, 1.1) * lam * dl * -lo  # κ ∈ [0, 1.1): past 1 the pure axis
        got = _ordered_grid._theta0(lo, hi, lam, dl, 0.0, R)
        assert abs(got - _sweep._exact_theta0(lo, hi, lam, dl, 0.0)) <= 4.5e-16 * abs(lo)
        assert abs(got - _exact_min(lo, hi, lam, dl)) <= 4.5e-16 * abs(lo)


def test_rho_table_is_refused_where_interpolation_is_too_coarse():
    """At λδ ≈ 20 the quadratic table misses ρ by ~1e-8, too much for the value: no table, and
    the exact rule's update is then the Newton solve itself."""
    lam, dl = -math.log(0.001), 3.0
    assert len(_ordered_grid.rho_table(lam, dl)) == 0
    assert len(_ordered_grid.rho_table(-math.log(0.99), 1.0)) > 0
    lo, hi = -0.3, -0.3 + 0.4 * lam * dl * 0.3
    assert _ordered_grid._theta0(lo, hi, lam, dl, 0.0, _ordered_grid.rho_table(lam, dl)) == \
        _sweep._exact_theta0(lo, hi, lam, dl, 0.0)


@pytest.mark.parametrize("rule", ["paper", "exact"])
def test_pass_with_tables_agrees_with_the_pass_without(rule):
    """On the benchmark maze (240², γ = 0.99) the tables move no value by more than 1e-14 (the
    updates they start differ in the last bits only), and the result's Bellman residual under
    the vectorised rule stays at round-off."""
    w = scaled(paper_maze(), 4)
    lam = -np.log(0.99)
    exact = rule == "exact"
    out = []
    for table in ((_ordered_grid.rho_table if exact else _ordered_grid.start_table)(lam, 1.0),
                  _ordered_grid.NO_TABLE):
        V, where, offs, cost, pshape, inner, nfree = _ordered_grid.padded(w, None)
        _ordered_grid.grid_pass(V, where, offs, 2, lam, 1.0, cost, exact, nfree, table)
        out.append(V.reshape(pshape)[inner])
    assert np.max(np.abs(out[0] - out[1])) <= 1e-14
    st = build_stencil(w)
    ext = st.extend(out[0], w.edge_cost)
    _, _, _, inc = _improve(st.differences(ext), ext[st.free_flat], rule, 0.0, lam, 1.0, 0.0)
    assert np.max(np.abs(inc)) < 1e-15


def test_heap_pops_in_key_order_with_decreases():
    """The indexed 4-ary heap (push, lower a key, pop) against sorting, keys with ties."""
    rng = np.random.default_rng(4)
    m = 3000
    hv, hk = np.empty(m), np.empty(m, np.int32)
    where = np.full(m, -1, np.int32)
    key = np.round(rng.uniform(0, 50, m))  # many ties
    size = 0
    for k in range(m):
        size = _heap_push(hv, hk, where, size, k, key[k])
    low = rng.choice(m, 800, replace=False)
    key[low] -= rng.uniform(0, 30, 800)
    for k in low:
        size = _heap_push(hv, hk, where, size, int(k), key[k])
        size = _heap_push(hv, hk, where, size, int(k), key[k] + 1.0)  # a higher key: no change
    got = []
    while size:
        v, k, size = _heap_pop(hv, hk, where, size)
        assert v == key[k] and where[k] == -1
        got.append(v)
    assert len(got) == m and np.array_equal(got, np.sort(key))


@_sweep.njit
def _heap_push(hv, hk, where, size, k, v):
    return _ordered_grid.push(hv, hk, where, size, k, v)


@_sweep.njit
def _heap_pop(hv, hk, where, size):
    return _ordered_grid.pop(hv, hk, where, size)


def test_paper_rule_is_bitwise_the_same_in_all_three_passes():
    """Padded grid (numba), stencil tables (numba) and heapq: the same updates from the same
    tables in the same causal order, so the paper rule's values agree bit for bit."""
    w = scaled(paper_maze(), 3)
    st = build_stencil(w)
    lam = -np.log(0.99)
    grid = _ordered.solve_sigma0_grid(w, lam, None, False)[0][w.free]
    ext, known, pos, c = _ordered._prepare(w, st, 0.0)
    _ordered._ordered_kernel(ext, known, np.ascontiguousarray(st.nbr), np.ascontiguousarray(st.free_flat),
                             pos, 2, lam, 1.0, c, False, _ordered_grid.start_table(lam, 1.0))
    heap = _ordered.ordered_pass_numpy(w, st, lam, 0.0, False)[st.free_flat]
    assert np.array_equal(grid, ext[st.free_flat]) and np.array_equal(grid, heap)


def test_exact_check_with_the_table_is_the_check_without():
    """The exact rule's check reads ρ from the table: the controls move by ≲ 1e-9 and the scaled
    Bellman residual (at round-off) by far less than the residual itself; without a table it is
    bitwise the n-D check (test_scalar_2d_check_is_bitwise_the_nd_check)."""
    w = scaled(paper_maze(), 4)
    lam = -np.log(0.99)
    R = _ordered_grid.rho_table(lam, 1.0)
    V, where, offs, cost, pshape, inner, nfree = _ordered_grid.padded(w, None)
    _ordered_grid.grid_pass(V, where, offs, 2, lam, 1.0, cost, True, nfree, R)
    v1, p1, r1 = _ordered_grid.grid_check(V, where, offs, w, lam, cost, True, pshape, inner, R)
    v0, p0, r0 = _ordered_grid.grid_check(V, where, offs, w, lam, cost, True, pshape, inner)
    assert np.array_equal(v1, v0)
    assert np.max(np.abs(p1 - p0)) <= 1e-9 and np.max(np.abs(p1 - p0)) > 0  # the table was used
    assert r1 < 1e-15 and abs(r1 - r0) <= 2e-16
