import re

import numpy as np
import pytest

import hjbplan
from hjbplan import ConvergenceError, World, bellman_residual, solve_harmonic, solve_hjb

from .conftest import wall_world


def fitted_order(Ms, errs):
    return -np.polyfit(np.log(Ms), np.log(errs), 1)[0]


# ---------------------------------------------------------------- analytic solutions
def disc_error(M, control, R=0.3, g=0.5):
    """σ = 0 around a disc goal on an open square: J = −γ^(|x| − R) (exact data on the goal cells)."""
    h = 3.0 / M
    y, x = np.mgrid[0 : M + 1, 0 : M + 1] * h - 1.5
    r = np.hypot(x, y)
    goal = r <= R + 1e-12
    exact = -(g ** (r - R))
    w = World(np.zeros_like(goal), goal, spacing=h, cost=np.where(goal, exact, 0.0))
    J = solve_hjb(w, sigma=0.0, gamma=g, control=control).value
    return np.max(np.abs(J - exact)[w.free])


@pytest.mark.parametrize("control", ["paper", "exact"])
def test_sigma_zero_is_discounted_euclidean_distance_first_order(control):
    Ms = [30, 60, 120]
    errs = [disc_error(M, control) for M in Ms]
    assert errs[-1] < 0.01
    assert 0.85 < fitted_order(Ms, errs) < 1.15, errs


def interval_error(M, sigma=0.5, g=0.9, Lx=2.0):
    """1-D minimum discounted exit time from (0, Lx), goals at both ends.

    HJB: −λJ − |J'| + σ²/2 J'' = 0, J(0) = J(Lx) = −1. On the left half J' > 0 and u = −1, so
    J = A e^(r1 x) + B e^(r2 x) with σ²/2 r² − r − λ = 0, J(0) = −1, J'(Lx/2) = 0; mirror on the right.
    """
    h = Lx / M
    x = np.arange(M + 1) * h
    goal = np.zeros(M + 1, bool)
    goal[[0, M]] = True
    w = World(np.zeros_like(goal), goal, spacing=h)
    J = solve_hjb(w, sigma=sigma, gamma=g).value
    lam = -np.log(g)
    q = np.sqrt(1 + 2 * sigma**2 * lam)
    r1, r2 = (1 + q) / sigma**2, (1 - q) / sigma**2
    A, B = np.linalg.solve([[1, 1], [r1 * np.exp(r1 * Lx / 2), r2 * np.exp(r2 * Lx / 2)]], [-1, 0])
    xs = np.minimum(x, Lx - x)
    exact = A * np.exp(r1 * xs) + B * np.exp(r2 * xs)
    assert np.all(np.diff(exact[: M // 2 + 1]) > 0)  # the assumed sign of J' holds
    return np.max(np.abs(J - exact))


def test_one_dimensional_exit_problem_first_order():
    Ms = [80, 160, 320, 640]
    errs = [interval_error(M) for M in Ms]
    assert errs[-1] < 2e-4
    assert 0.9 < fitted_order(Ms, errs) < 1.1, errs


# ---------------------------------------------------------------- solvers agree
@pytest.mark.parametrize("control", ["paper", "exact"])
@pytest.mark.parametrize("sigma", [0.0, 0.5, 5.0, 50.0])
def test_value_iteration_and_policy_iteration_agree(sigma, control):
    w = wall_world()
    pi = solve_hjb(w, sigma=sigma, gamma=0.95, control=control, tol=1e-13)
    assert pi.converged and bellman_residual(pi) < 1e-13
    for method in ("jacobi", "gauss-seidel"):
        vi = solve_hjb(w, sigma=sigma, gamma=0.95, control=control, iteration=method, tol=1e-13)
        assert np.max(np.abs(vi.value - pi.value)) < 1e-12, method   # measured ≤ 2.0e-13


@pytest.mark.parametrize("sigma", [0.0, 0.5, 1.0, 5.0])
def test_exact_rule_never_worse_than_paper_rule(sigma):
    for shape in [(12, 12), (15, 9)]:
        w = wall_world(shape)
        paper = solve_hjb(w, sigma=sigma, gamma=0.9, control="paper").value
        exact = solve_hjb(w, sigma=sigma, gamma=0.9, control="exact").value
        assert np.all(exact <= paper + 1e-14)                          # measured ≤ 1.1e-16
    if sigma == 0.0:
        assert np.max(paper - exact) > 1e-5  # the rules differ (3.2e-5 here): the test can fail


def test_policy_iteration_is_fast_on_a_maze():
    w = wall_world((40, 40))
    for sigma in (0.0, 0.5, 1.0, 50.0, 1e6):
        sol = solve_hjb(w, sigma=sigma, gamma=0.95)
        assert sol.iterations <= 15, (sigma, sol.residuals)


def test_linear_solvers_agree():
    w = wall_world((20, 20))
    for sigma in (0.5, 5.0):
        # at the default tol 1e-10: the pyamg path's Bellman residual stagnates near 1e-11 on the
        # NumPy path (no numba), so a tighter tol is not reachable there yet
        ref = solve_hjb(w, sigma=sigma, gamma=0.95, linear_solver="direct", tol=1e-13).value
        amg = solve_hjb(w, sigma=sigma, gamma=0.95, linear_solver="amg").value
        assert np.max(np.abs(amg - ref)) < 5e-11                  # measured ≤ 2.2e-11 (both paths)


# ---------------------------------------------------------------- Theorem 3.2
def dense_harmonic(w):
    """Φ^δ by a dense solve written out here: each free node is the mean of its 4 neighbours, the
    terminal cost on obstacle/goal nodes and ``edge_cost`` beyond the array edge (2-D, no periodic
    axes, no reflecting walls)."""
    free, C = w.free, np.asarray(w.cost, float)
    idx = -np.ones(w.shape, int)
    idx[free] = np.arange(int(free.sum()))
    A = 4.0 * np.eye(int(free.sum()))
    b = np.zeros(len(A))
    for (i, j) in np.argwhere(free):
        for a, c in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if not (0 <= a < w.shape[0] and 0 <= c < w.shape[1]):
                b[idx[i, j]] += w.edge_cost
            elif free[a, c]:
                A[idx[i, j], idx[a, c]] -= 1.0
            else:
                b[idx[i, j]] += C[a, c]
    phi = C.copy()
    phi[free] = np.linalg.solve(A, b)
    return phi


def test_deviation_equals_an_independent_subtraction_at_moderate_sigma():
    # U = J − Φ from the deviation formulation against J from the standard formulation minus Φ from
    # a dense solve: at σ ≤ 300 the subtraction still resolves U (|U| ≥ 3e-5) to ~1e-15
    w = wall_world((20, 20))
    phi = dense_harmonic(w)
    assert np.max(np.abs(solve_harmonic(w).value - phi)) < 1e-14          # measured 1.2e-15
    for s in (30.0, 100.0, 300.0):
        U = solve_hjb(w, sigma=s, gamma=0.95, formulation="deviation").deviation
        J = solve_hjb(w, sigma=s, gamma=0.95, formulation="standard", tol=1e-10).value
        assert np.max(np.abs(U)) > 1e-5
        assert np.max(np.abs((J - phi) - U)) < 1e-14, s                   # measured ≤ 2.9e-15


def test_theorem_3_2_deviation_falls_like_sigma_minus_two():
    w = wall_world((20, 20))
    sigmas = np.logspace(2, 8, 7)
    dev = np.array([np.max(np.abs(solve_hjb(w, sigma=s, gamma=0.95).deviation)) for s in sigmas])
    slope = -np.polyfit(np.log(sigmas), np.log(dev), 1)[0]
    assert abs(slope - 2.0) < 1e-5                                         # measured 3.9e-7
    # resolved, not rounding noise: σ²·max|U| = C·(1 + a·σ⁻² + ...). The O(σ⁻²) correction itself
    # is resolved up to σ = 10⁵ (a ≈ 0.0827 here, the same at every σ to < 1%), and from σ = 10⁶ on
    # the constant agrees with σ = 10⁸ to round-off, although U there is ~1e-16, below what J − Φ by
    # subtraction could hold at all
    const = dev * sigmas**2
    a = (const[:4] / const[-1] - 1) * sigmas[:4] ** 2
    assert np.ptp(a) < 0.01 * a.mean() and 0.08 < a.mean() < 0.085, a
    assert np.all(np.abs(const[4:] / const[-1] - 1) < 3e-13), const       # measured ≤ 8.1e-14
    assert dev[-1] < 3e-16


def test_large_sigma_standard_and_deviation_formulations_agree():
    w = wall_world()
    a = solve_hjb(w, sigma=3.0, gamma=0.95, formulation="standard", tol=1e-13).value
    b = solve_hjb(w, sigma=3.0, gamma=0.95, formulation="deviation", tol=1e-13).value
    assert np.max(np.abs(a - b)) < 1e-14                                  # measured 6.7e-16


# ---------------------------------------------------------------- invariants
@pytest.mark.parametrize("sigma", [0.0, 0.7, 20.0])
def test_discrete_maximum_principle(sigma):
    w = wall_world()
    J = solve_hjb(w, sigma=sigma, gamma=0.9).value[w.free]
    # J is a discounted average of terminal costs in [−1, 1]: strictly inside (−1, 1)
    assert J.max() < 1 and J.min() > -1


@pytest.mark.parametrize("control", ["exact", "paper"])
@pytest.mark.parametrize("sigma", [0.0, 0.7, 5.0])
def test_adding_obstacles_never_lowers_the_value(sigma, control):
    rng = np.random.default_rng(7)
    w = wall_world((14, 14))
    J0 = solve_hjb(w, sigma=sigma, gamma=0.9, control=control).value
    for _ in range(3):
        ob = w.obstacle.copy()
        free = np.argwhere(w.free)
        extra = free[rng.choice(len(free), 6, replace=False)]
        ob[tuple(extra.T)] = True
        w2 = World(ob, w.goal)
        J1 = solve_hjb(w2, sigma=sigma, gamma=0.9, control=control).value
        assert np.all(J1[w2.free] >= J0[w2.free] - 1e-12)


@pytest.mark.parametrize("sigma", [0.0, 0.5, 50.0])
def test_mirror_symmetric_map_gives_mirror_symmetric_values(sigma):
    ob = np.zeros((13, 14), bool)
    ob[6, 3:11] = True
    ob[9:11, 2] = ob[9:11, 11] = True
    goal = np.zeros_like(ob)
    goal[1, 6:8] = True
    w = World(ob, goal)
    for control in ("paper", "exact"):
        J = solve_hjb(w, sigma=sigma, gamma=0.9, control=control, tol=1e-13).value
        assert np.max(np.abs(J - J[:, ::-1])) < 1e-13                      # measured ≤ 3.1e-14
    phi = solve_harmonic(w).value
    assert np.max(np.abs(phi - phi[:, ::-1])) < 1e-14                      # measured 1.1e-16


def test_three_dimensional_worlds_run_through_the_same_code():
    w2 = wall_world((10, 10))
    # a 3-D world constant along a periodic z axis reduces to the 2-D problem
    w3 = World(np.repeat(w2.obstacle[None], 4, 0), np.repeat(w2.goal[None], 4, 0),
               periodic=(True, False, False))
    for sigma in (0.0,):
        J2 = solve_hjb(w2, sigma=sigma, gamma=0.9, tol=1e-14).value
        J3 = solve_hjb(w3, sigma=sigma, gamma=0.9, tol=1e-14).value
        assert np.max(np.abs(J3 - J2[None])) < 1e-14                      # measured 2.2e-16
    np.testing.assert_allclose(solve_harmonic(w3).value, solve_harmonic(w2).value[None] * np.ones((4, 1, 1)),
                               atol=1e-14, rtol=0)                         # measured 5.6e-16
    # a genuinely 3-D box: policy and value iteration agree for both rules
    ob = np.zeros((6, 7, 8), bool)
    ob[3, 1:6, 2:7] = True
    goal = np.zeros_like(ob)
    goal[5, 5, 6] = True
    w = World(ob, goal)
    for control in ("paper", "exact"):
        for sigma in (0.0, 0.6):
            pi = solve_hjb(w, sigma=sigma, gamma=0.9, control=control, tol=1e-13)
            vi = solve_hjb(w, sigma=sigma, gamma=0.9, control=control, iteration="gauss-seidel",
                           tol=1e-13)
            assert np.max(np.abs(pi.value - vi.value)) < 1e-12               # measured ≤ 2.5e-13
            assert pi.policy.shape == (6, 7, 8, 3)


# ---------------------------------------------------------------- results and errors
def test_result_object(small_world):
    sol = solve_hjb(small_world, sigma=0.5, gamma=0.9)
    assert sol.converged and sol.value.shape == small_world.shape
    assert np.all(sol.value[small_world.obstacle] == 1) and np.all(sol.value[small_world.goal] == -1)
    f = small_world.free
    np.testing.assert_allclose(np.linalg.norm(sol.policy[f], axis=-1), 1.0)
    assert np.all(sol.policy[~f] == 0)
    assert sol.theta.shape == small_world.shape and np.isnan(sol.theta[~f]).all()
    assert sol.residuals[-1] <= 1e-10 and len(sol.residuals) == sol.iterations + 1
    seen = []
    solve_hjb(small_world, sigma=0.5, gamma=0.9, callback=seen.append)
    assert [i.iteration for i in seen] == list(range(len(seen))) and seen[-1].residual <= 1e-10


def test_non_convergence_raises_with_advice(small_world):
    with pytest.raises(ConvergenceError, match="did not converge.*raise max_iter") as e:
        solve_hjb(small_world, sigma=0.5, gamma=0.9, iteration="jacobi", max_iter=5)
    assert e.value.solution.iterations == 5
    sol = solve_hjb(small_world, sigma=0.5, gamma=0.9, iteration="jacobi", max_iter=5, throw=False)
    assert sol.status is hjbplan.Status.MAX_ITERATIONS


@pytest.mark.parametrize(
    "kw, msg",
    [
        (dict(sigma=-1.0, gamma=0.9), "sigma must be >= 0"),
        (dict(sigma=np.nan, gamma=0.9), "sigma must be >= 0"),
        (dict(sigma=np.inf, gamma=0.9), "solve_harmonic"),
        (dict(sigma=1.0, gamma=0.0), r"gamma must lie in \(0, 1\]"),
        (dict(sigma=1.0, gamma=1.5), r"gamma must lie in \(0, 1\]"),
        (dict(sigma=0.0, gamma=1.0), "use gamma < 1"),
        (dict(sigma=1.0, gamma=0.9, control="best"), "control must be"),
        (dict(sigma=1.0, gamma=0.9, iteration="newton"), "iteration must be"),
        (dict(sigma=1.0, gamma=0.9, tol=0.0), "tol must be"),
        (dict(sigma=1.0, gamma=0.9, running_cost=-1.0), r"running cost must be >= 0 \(c\(x\)"),
        (dict(sigma=1.0, gamma=0.9, running_cost=np.ones((2, 2))), "running cost must be a scalar or have"),
    ],
)
def test_parameter_validation(small_world, kw, msg):
    with pytest.raises(ValueError, match=msg):
        solve_hjb(small_world, **kw)


def test_gamma_one_with_noise_is_allowed(small_world):
    sol = solve_hjb(small_world, sigma=1.0, gamma=1.0)
    # undiscounted: J = P(obstacle) − P(goal) ∈ (−1, 1), and the harmonic limit still holds
    assert sol.converged and np.all(np.abs(sol.value[small_world.free]) < 1)
    assert bellman_residual(sol) < 1e-10
    phi = dense_harmonic(small_world)
    const = [s**2 * np.max(np.abs(solve_hjb(small_world, sigma=s, gamma=1.0).value - phi))
             for s in (1e3, 1e4)]
    # J_σ → Φ like σ⁻²: σ²·max|J − Φ| ≈ 2.00637 at both σ (agreeing to 1.1e-7, the O(σ⁻²) term)
    assert 2.0 < const[0] < 2.01 and abs(const[1] / const[0] - 1) < 2e-7, const


def test_a_grid_too_large_for_memory_is_refused_before_allocation(monkeypatch):
    import hjbplan.memory as memory

    monkeypatch.setattr(memory, "available_bytes", lambda: 10 * 2**20)  # 10 MiB free
    ob = np.zeros((200, 200), bool)
    goal = np.zeros_like(ob)
    goal[0, 0] = True
    w = World(ob, goal)
    need = memory.bytes_per_cell("hjb") * 200**2 / 2**20  # 350 B (numba) or 1100 B (plain) x 200²
    msg = rf"needs about {re.escape(f'{need:.1f}')} MiB .* only 10\.0 MiB is available; coarsen the map"
    with pytest.raises(MemoryError, match=msg):
        solve_hjb(w, sigma=0.5, gamma=0.9)
    with pytest.raises(MemoryError, match="harmonic"):
        solve_harmonic(w)


def test_bellman_residual_with_running_cost(small_world):
    c = np.full(small_world.shape, 0.2)
    sol = solve_hjb(small_world, sigma=0.5, gamma=0.9, running_cost=c, tol=1e-12)
    assert bellman_residual(sol, running_cost=c) < 1e-12
    assert bellman_residual(sol) > 1e-3  # without the cost the same J is far from a fixed point


def test_large_sigma_refuses_an_inaccurate_harmonic_potential(small_world, monkeypatch):
    # U = J − Φ is defined against the exact Φ^δ: a Φ solve that stopped early must not pass silently
    import hjbplan.solvers.hjb as hjb_mod

    real = hjb_mod.linear_potential
    monkeypatch.setattr(hjb_mod, "linear_potential", lambda w, st, **kw: real(
        w, st, **{**kw, "linear_solver": "amg", "max_iter": 1}))
    with pytest.raises(ConvergenceError, match="harmonic potential"):
        solve_hjb(small_world, sigma=10.0, gamma=0.9)
