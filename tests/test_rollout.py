"""Monte Carlo rollouts: the chain against exact solves, the SDE against a closed form."""

import ast
import inspect

import numpy as np
import pytest

import hjbplan.paths.rollout as rollout_module
from hjbplan.paths.rollout import MonteCarlo, simulate_chain, simulate_sde
from hjbplan.result import Solution, Status
from hjbplan.solvers import hjb
from hjbplan.world import World


def _hand_solution(world, policy, sigma, gamma, planner="hjb"):
    return Solution(world, planner, np.zeros(world.shape), policy, 0, (), Status.CONVERGED,
                    "hand", sigma=sigma, gamma=gamma)


def _naive_chain_value(world, policy, sigma, gamma, running=0.0):
    """Reference: J = c τ + γ^τ Σ p J(nb) solved densely, neighbours enumerated by hand."""
    shape = world.shape
    nodes = [tuple(i) for i in np.argwhere(world.free)]
    pos = {v: k for k, v in enumerate(nodes)}
    m = len(nodes)
    A = np.eye(m)
    b = np.zeros(m)
    d = world.spacing
    for k, x in enumerate(nodes):
        u = policy[x]
        ws = []
        for i in range(world.ndim):
            for sgn in (-1, 1):
                w = sigma**2 / 2 + d * max(sgn * u[i], 0.0)
                y = list(x)
                y[i] += sgn
                if world.periodic[i]:
                    y[i] %= shape[i]
                ws.append((w, tuple(y)))
        N = sum(w for w, _ in ws)
        tau = d * d / N
        disc = gamma**tau
        b[k] += running * tau
        for w, y in ws:
            p = w / N
            inside = all(0 <= y[i] < shape[i] for i in range(world.ndim))
            if not inside:
                b[k] += disc * p * world.edge_cost
            elif world.reflecting[y]:
                A[k, k] -= disc * p
            elif world.free[y]:
                A[k, pos[y]] -= disc * p
            else:
                b[k] += disc * p * world.cost[y]
    J = np.array(world.cost, dtype=float)
    J[world.free] = np.linalg.solve(A, b)
    return J


def test_chain_matches_a_naive_dense_solve_with_reflection_periodic_and_running_cost():
    ob = np.zeros((6, 7), bool)
    go = np.zeros((6, 7), bool)
    ob[3, 1:5] = True
    go[5, 6] = True
    refl = np.zeros_like(ob)
    refl[3, 2:4] = True
    w = World(ob, go, reflecting=refl, periodic=(False, True), spacing=0.5)
    rng = np.random.default_rng(5)
    u = rng.normal(size=(6, 7, 2))
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    u[~w.free] = 0.0
    sigma, gamma, c = 0.7, 0.9, 0.3
    J = _naive_chain_value(w, u, sigma, gamma, running=c)
    starts = np.array([[0, 0], [2, 3], [4, 1], [1, 6]])
    mc = simulate_chain(_hand_solution(w, u, sigma, gamma), w.to_world(starts), 4000, seed=11,
                        running_cost=c)
    assert isinstance(mc, MonteCarlo)
    assert mc.contains(J[tuple(starts.T)]).all(), (mc.estimate, J[tuple(starts.T)], mc.stderr)
    assert np.all(mc.probability["timeout"] == 0) and np.all(mc.bias_bound == 0)


def test_sigma0_chain_is_deterministic():
    ob = np.zeros(6, bool)
    go = np.zeros(6, bool)
    go[5] = True
    w = World(ob, go, spacing=2.0)
    pol = np.where(w.free, 1.0, 0.0)[:, None]
    mc = simulate_chain(_hand_solution(w, pol, 0.0, 0.8), [[0.0], [8.0], [10.0]], 50, seed=0)
    # τ = δ²/(δ|u|) = δ per step: J = −γ^(δ·steps)
    np.testing.assert_allclose(mc.estimate, [-(0.8**10), -(0.8**2), -1.0], rtol=1e-12)
    np.testing.assert_allclose(mc.stderr, 0.0, atol=1e-15)
    np.testing.assert_allclose(mc.mean_exit_time, [10.0, 2.0, 0.0])


def test_outcome_probabilities_timeouts_and_seeds():
    ob = np.zeros((9, 9), bool)
    go = np.zeros((9, 9), bool)
    go[0, 0] = True
    go[8, 8] = True
    w = World(ob, go)
    u = np.zeros((9, 9, 2))
    u[..., 1] = 1.0
    u[~w.free] = 0
    sol = _hand_solution(w, u, 1.0, 0.95)
    mc = simulate_chain(sol, [[4.0, 4.0]], 1000, seed=3)
    total = sum(mc.probability.values())
    np.testing.assert_allclose(total, 1.0)
    assert set(mc.probability) == {"goal 1", "goal 2", "obstacle", "timeout"}
    assert set(np.unique(mc.exit_label)) <= {0, 1, 2}
    # same seed, same runs; a Generator works too
    again = simulate_chain(sol, [[4.0, 4.0]], 1000, seed=3)
    np.testing.assert_array_equal(mc.payoff, again.payoff)
    other = simulate_chain(sol, [[4.0, 4.0]], 1000, seed=np.random.default_rng(4))
    assert not np.array_equal(mc.payoff, other.payoff)
    # a step cap: timeouts are counted, and their possible contribution is bounded
    short = simulate_chain(sol, [[4.0, 4.0]], 1000, seed=3, max_steps=3)
    assert short.probability["timeout"][0] > 0.5
    assert 0 < short.bias_bound[0] <= short.probability["timeout"][0] * 1.0 + 1e-12


def test_validation_errors():
    ob = np.zeros((4, 4), bool)
    go = np.zeros((4, 4), bool)
    ob[1, 1] = True
    go[3, 3] = True
    w = World(ob, go)
    sol = _hand_solution(w, np.zeros((4, 4, 2)), 1.0, 0.9)
    with pytest.raises(ValueError, match="obstacle node"):
        simulate_chain(sol, [[1.2, 0.9]], 10)  # world point (x, y): nearest node (1, 1)
    with pytest.raises(ValueError, match="outside the grid"):
        simulate_chain(sol, [[0.0, 3.5]], 10)  # y = 3.5 rounds to row 4
    with pytest.raises(ValueError, match="finite world points"):
        simulate_chain(sol, [[np.nan, 0.0]], 10)
    # the deprecated node-index form still works for one release
    with pytest.warns(DeprecationWarning, match="nodes="):
        with pytest.raises(ValueError, match="integer node indices"):
            simulate_chain(sol, n_runs=10, nodes=[[0.5, 1]])
    with pytest.warns(DeprecationWarning):
        old = simulate_chain(sol, n_runs=50, seed=1, nodes=[[2, 0]])
    new = simulate_chain(sol, [[0.0, 2.0]], 50, seed=1)  # node (row 2, col 0) is x = 0, y = 2
    np.testing.assert_array_equal(old.payoff, new.payoff)
    with pytest.raises(ValueError, match="level"):
        simulate_chain(sol, [[0, 0]], 10, level=99)
    with pytest.raises(ValueError, match="n_runs"):
        simulate_chain(sol, [[0, 0]], 1)
    harm = _hand_solution(w, np.zeros((4, 4, 2)), None, None, planner="harmonic")
    with pytest.raises(ValueError, match="sigma=... and gamma"):
        simulate_chain(harm, [[0, 0]], 10)
    with pytest.raises(ValueError, match="obstacle cell"):
        simulate_sde(sol, [[1.2, 0.9]], 10, 0.01)
    with pytest.raises(ValueError, match="dt"):
        simulate_sde(sol, [[0.0, 0.0]], 10, 0.0)


def test_rollout_shares_no_code_with_the_solvers():
    tree = ast.parse(inspect.getsource(rollout_module))
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            imported.add((node.module or "").split(".")[-1])
        elif isinstance(node, ast.Import):
            imported.update(a.name.split(".")[-1] for a in node.names)
    assert not imported & {"control", "stencil", "hjb", "harmonic", "linalg"}


# --------------------------------------------------------------------------- the SDE
def _drift_diffusion_exact(x, sigma, gamma, a, b, ca, cb):
    """E[γ^τ C(x_τ)] for dx = dt + σ dw on (a, b): (σ²/2) f'' + f' − λ f = 0."""
    lam = -np.log(gamma)
    s2 = sigma**2
    r = np.array([(-1 + np.sqrt(1 + 2 * lam * s2)) / s2, (-1 - np.sqrt(1 + 2 * lam * s2)) / s2])
    M = np.exp(np.outer([a, b], r))
    coef = np.linalg.solve(M, [ca, cb])
    return np.exp(np.outer(x, r)) @ coef


@pytest.mark.parametrize("sigma", [0.5, 1.0])
def test_sde_matches_drift_diffusion_in_1d(sigma):
    L = 8
    ob = np.zeros(L, bool)
    go = np.zeros(L, bool)
    go[-1] = True
    w = World(ob, go)
    pol = np.where(w.free, 1.0, 0.0)[:, None]
    sol = _hand_solution(w, pol, sigma, 0.9)
    xs = np.array([1.0, 4.0])
    # exit where the nearest node is the edge (x < −½) or the goal (x ≥ L − 1.5)
    exact = _drift_diffusion_exact(xs, sigma, 0.9, -0.5, L - 1.5, w.edge_cost, -1.0)
    dt = 5e-3
    mc = simulate_sde(sol, xs[:, None], 2000, dt, seed=7)
    # Euler–Maruyama with discrete exit monitoring exits late: the boundary is effectively moved
    # out by ≈ 0.5826 σ√dt (Broadie–Glasserman–Kou), a value bias of about that times max|f'|
    grid = np.linspace(-0.5, L - 1.5, 400)
    fmax = np.abs(np.gradient(_drift_diffusion_exact(grid, sigma, 0.9, -0.5, L - 1.5, 1.0, -1.0),
                              grid)).max()
    bias = 0.5826 * sigma * np.sqrt(dt) * fmax
    err = np.abs(mc.estimate - exact)
    assert np.all(err < 4 * mc.stderr + bias), (mc.estimate, exact, mc.stderr, bias)


def test_sde_gradient_and_policy_controls_agree_on_a_ramp():
    L = 8
    ob = np.zeros(L, bool)
    go = np.zeros(L, bool)
    go[-1] = True
    w = World(ob, go)
    pol = np.where(w.free, 1.0, 0.0)[:, None]
    J = np.linspace(0.0, -1.0, L)          # −∇J = +x everywhere, like the policy
    sol = Solution(w, "hjb", J, pol, 0, (), Status.CONVERGED, "hand", sigma=1.0, gamma=0.9)
    a = simulate_sde(sol, [[2.0]], 200, 1e-2, seed=7, direction="policy")
    b = simulate_sde(sol, [[2.0]], 200, 1e-2, seed=7, direction="gradient")
    np.testing.assert_allclose(a.payoff, b.payoff)


def test_sde_small_noise_2d_travel_time():
    ob = np.zeros((11, 11), bool)
    go = np.zeros((11, 11), bool)
    go[5, 10] = True
    w = World(ob, go, spacing=0.5)
    u = np.zeros((11, 11, 2))
    u[..., 1] = 1.0       # +x in axis order (axis 1)
    u[~w.free] = 0.0
    sol = _hand_solution(w, u, 1e-3, 0.9)
    mc = simulate_sde(sol, [[0.0, 2.5]], 100, 1e-2, seed=1)
    # straight along y = 2.5 to the goal cell's face x = 4.75: τ ≈ 4.75
    assert mc.probability["goal 1"][0] == 1.0
    assert mc.estimate[0] == pytest.approx(-(0.9**4.75), abs=2e-3)


# --------------------------------------------------------------------------- against the solver


def _walled_world():
    ob = np.zeros((15, 15), bool)
    go = np.zeros((15, 15), bool)
    ob[7, 2:13] = True
    go[12, 3] = True
    go[2, 12] = True
    return World(ob, go)


@pytest.mark.parametrize(
    "sigma,control", [(0.5, "paper"), (1.0, "paper"), (5.0, "paper"), (1.0, "exact")])
def test_chain_estimate_agrees_with_the_solved_value(sigma, control):
    w = _walled_world()
    sol = hjb.solve_hjb(w, sigma=sigma, gamma=0.95, control=control)
    starts = np.array([[2, 2], [7, 0], [10, 10], [4, 8], [13, 13]])
    mc = simulate_chain(sol, w.to_world(starts), 4000, seed=int(10 * sigma), level=0.99)
    J = sol.value[tuple(starts.T)]
    assert mc.contains(J).all(), (mc.estimate, mc.ci, J)
    # the z-scores look like standard normals (not only inside the interval)
    z = (mc.estimate - J) / mc.stderr
    assert np.mean(z**2) < 4.0
    assert np.all(mc.probability["timeout"] == 0)


def test_chain_in_3d_matches_the_naive_solve():
    ob = np.zeros((4, 5, 4), bool)
    go = np.zeros((4, 5, 4), bool)
    ob[2, 1:4, 1:3] = True
    go[3, 4, 3] = True
    w = World(ob, go, cost=np.where(ob, 0.5, np.where(go, -2.0, 0.0)))
    rng = np.random.default_rng(8)
    u = rng.normal(size=(4, 5, 4, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    u[~w.free] = 0.0
    J = _naive_chain_value(w, u, 0.8, 0.9)
    starts = np.array([[0, 0, 0], [3, 2, 1], [1, 4, 3]])
    mc = simulate_chain(_hand_solution(w, u, 0.8, 0.9), w.to_world(starts), 3000, seed=2)
    assert mc.contains(J[tuple(starts.T)]).all(), (mc.estimate, J[tuple(starts.T)], mc.stderr)
