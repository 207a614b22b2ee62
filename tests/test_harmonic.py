import numpy as np
import pytest

from hjbplan import World, solve_harmonic
from hjbplan.solvers.harmonic import harmonic_residual


def ring_world(M, func, spacing=None, hole=False):
    """Square of (M+1)² nodes on [0, 1]²; the outer ring is the Dirichlet boundary with C = func."""
    h = 1.0 / M if spacing is None else spacing
    n = M + 1
    y, x = np.mgrid[0:n, 0:n] * h
    ring = np.zeros((n, n), bool)
    ring[0, :] = ring[-1, :] = ring[:, 0] = ring[:, -1] = True
    if hole:
        ring[n // 3 : n // 2, n // 3 : 2 * n // 3] = True
    goal = np.zeros_like(ring)
    goal[0, :] = True
    ob = ring & ~goal
    return World(ob, goal, spacing=h, cost=func(x, y)), func(x, y)


@pytest.mark.parametrize("func", [lambda x, y: x**2 - y**2, lambda x, y: x**3 - 3 * x * y**2])
@pytest.mark.parametrize("hole", [False, True])
def test_harmonic_polynomials_are_reproduced(func, hole):
    # the 5-point Laplacian of these polynomials vanishes exactly, so Φ^δ = the polynomial
    w, exact = ring_world(24, func, hole=hole)
    phi = solve_harmonic(w, tol=1e-13).value
    assert np.max(np.abs(phi - exact)) < 1e-12


def test_smooth_harmonic_second_order():
    func = lambda x, y: np.exp(np.pi * x) * np.sin(np.pi * y) / np.exp(np.pi)  # noqa: E731
    Ms = [8, 16, 32, 64]
    errs = []
    for M in Ms:
        w, exact = ring_world(M, func)
        errs.append(np.max(np.abs(solve_harmonic(w).value - exact)))
    slope = -np.polyfit(np.log(Ms), np.log(errs), 1)[0]
    assert 1.9 < slope < 2.1, (errs, slope)


def test_methods_agree_and_residual_small(small_world):
    ref = solve_harmonic(small_world, linear_solver="direct").value
    for kw in (dict(linear_solver="amg"), dict(iteration="gauss-seidel"), dict(iteration="jacobi")):
        phi = solve_harmonic(small_world, tol=1e-13, **kw).value
        assert np.max(np.abs(phi - ref)) < 1e-10, kw
    assert harmonic_residual(small_world, ref) < 1e-14


def test_maximum_principle_and_no_interior_extremum(small_world):
    sol = solve_harmonic(small_world)
    phi = sol.value
    assert phi[small_world.free].max() < 1 and phi[small_world.free].min() > -1
    # every free node lies strictly inside the range of its four neighbours (no local extremum)
    pad = np.pad(phi, 1, constant_values=small_world.edge_cost)
    nb = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
    f = small_world.free
    assert np.all(nb.min(0)[f] < phi[f]) and np.all(phi[f] < nb.max(0)[f])
    # harmonic control: the policy points to the lowest neighbour's side (descent)
    assert np.allclose(np.linalg.norm(sol.policy[f], axis=-1), 1.0)


def test_relaxation_non_convergence_raises(small_world):
    from hjbplan import ConvergenceError

    with pytest.raises(ConvergenceError, match="did not converge"):
        solve_harmonic(small_world, iteration="jacobi", max_iter=3)
    sol = solve_harmonic(small_world, iteration="jacobi", max_iter=3, throw=False)
    assert not sol.converged and sol.iterations == 3 and len(sol.residuals) == 3


def test_enclosed_reflecting_region_is_refused():
    ob = np.zeros((7, 7), bool)
    ob[2:5, 2] = ob[2:5, 4] = ob[2, 2:5] = ob[4, 2:5] = True   # a box around (3, 3)
    goal = np.zeros_like(ob)
    goal[0, 0] = True
    w = World(ob, goal, reflecting=ob)
    with pytest.raises(ValueError, match="enclosed by reflecting walls"):
        solve_harmonic(w)


def test_log_goal_measure_descends_a_long_corridor():
    from hjbplan.paths.trajectory import descend
    from hjbplan.solvers.harmonic import log_goal_measure

    ob = np.zeros((3, 400), bool)
    goal = np.zeros_like(ob)
    goal[1, 0] = True
    w = World(ob, goal)
    phi = solve_harmonic(w).value
    assert np.all(phi[1, 200:] == 1.0)  # Φ is flat to the last bit far down the corridor
    psi, top = log_goal_measure(w)
    assert np.all(np.diff(psi[1, 1:]) > 0)  # ψ = −log h keeps increasing: resolved everywhere
    # against the closed form of the 3-wide strip: h decays like r^k with r the root of
    # the transfer equation, so ψ grows linearly far from the goal
    slope = np.diff(psi[1, 100:300])
    assert np.ptp(slope) < 1e-8 * slope.mean()
    tr = descend(psi, w.to_world(np.array([[1.0, 399.0], [1.0, 200.0]])), world=w, edge_value=top)
    assert tr.labels == ("goal 1", "goal 1")
    np.testing.assert_allclose(tr.length, [398.5, 199.5], atol=1e-6)
