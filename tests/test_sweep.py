"""The scalar numba sweep kernel against the vectorised Bellman update of hjbplan.chain.control."""

import numpy as np
import pytest

from hjbplan import World, solve_hjb
from hjbplan.chain import _sweep
from hjbplan.stencil import build_stencil

from .test_ordered import _improve

pytestmark = pytest.mark.skipif(not _sweep.AVAILABLE, reason="numba not installed")


@pytest.mark.parametrize("shape, rule", [((9, 11), "paper"), ((9, 11), "exact"), ((5, 6, 4), "paper"),
                                         ((30,), "paper")])
@pytest.mark.parametrize("sigma", [0.0, 0.7])
@pytest.mark.parametrize("costly", [True, False])
def test_node_update_equals_vectorised_update(shape, rule, sigma, costly):
    rng = np.random.default_rng(0)
    ob = rng.uniform(size=shape) < 0.15
    goal = np.zeros(shape, bool)
    goal.flat[0] = True
    ob.flat[0] = False
    w = World(ob, goal, spacing=0.8)
    st = build_stencil(w)
    J = np.where(w.free, rng.uniform(-1, 0.5, size=shape), w.cost)
    ext = st.extend(J, w.edge_cost)
    # c = 0 at σ = 0 takes the exact rule's Newton-in-ρ branch, c > 0 the scan (both vs control)
    cost = rng.uniform(0, 0.3, st.m) if costly else np.zeros(st.m)
    lam = -np.log(0.9)
    _, _, _, inc = _improve(st.differences(ext), ext[st.free_flat], rule, sigma, lam, 0.8, cost)
    a, sgn, d, ua = np.empty(w.ndim), np.empty(w.ndim), np.empty(2 * w.ndim), np.empty(w.ndim)
    scalar = np.array([
        _sweep._node_increment(k, ext, st.nbr, st.free_flat, w.ndim, sigma**2, lam, 0.8, cost,
                               rule == "exact", a, sgn, d, ua) for k in range(st.m)])
    np.testing.assert_allclose(scalar, inc, atol=1e-13, rtol=0)
    # the all-nodes kernel of policy iteration gives the same controls, weights and increments
    u, adv, N, inc2 = _sweep.improve_all(ext, np.zeros(st.size + 1), st, sigma, lam, 0.8, cost,
                                         rule == "exact", False)
    u_ref, adv_ref, N_ref, _ = _improve(st.differences(ext), ext[st.free_flat], rule, sigma, lam,
                                        0.8, cost)
    np.testing.assert_allclose(inc2, inc, atol=1e-14, rtol=0)
    np.testing.assert_allclose(u, u_ref, atol=1e-7 if rule == "exact" else 1e-14)
    np.testing.assert_allclose(adv, adv_ref, atol=1e-7 if rule == "exact" else 1e-14)
    np.testing.assert_allclose(N, N_ref, rtol=1e-7 if rule == "exact" else 1e-14)


def test_sweeps_do_not_change_the_fixed_point():
    from tests.conftest import wall_world

    w = wall_world((16, 16))
    for control in ("paper", "exact"):
        ref = solve_hjb(w, sigma=0.3, gamma=0.9, control=control, iteration="gauss-seidel", tol=1e-13)
        pi = solve_hjb(w, sigma=0.3, gamma=0.9, control=control, tol=1e-13)
        assert np.max(np.abs(pi.value - ref.value)) < 1e-10


def test_ordered_upwind_is_the_sigma_zero_fixed_point_for_the_papers_rule():
    from hjbplan.chain._sweep import ordered_upwind
    from tests.conftest import wall_world

    w = wall_world((30, 25))
    st = build_stencil(w)
    lam = -np.log(0.9)
    J = ordered_upwind(w, st, lam, 0.0, exact=False)
    ref = solve_hjb(w, sigma=0.0, gamma=0.9, iteration="gauss-seidel", tol=1e-14).value[w.free]
    assert np.max(np.abs(J - ref)) < 1e-13
    # the exact rule's pass is only a starting guess (its local updates are not all causal);
    # policy iteration finishes the job
    Je = ordered_upwind(w, st, lam, 0.0, exact=True)
    refe = solve_hjb(w, sigma=0.0, gamma=0.9, control="exact", iteration="gauss-seidel", tol=1e-14)
    assert np.max(np.abs(Je - refe.value[w.free])) < 1e-3
    assert solve_hjb(w, sigma=0.0, gamma=0.9).iterations == 0


@pytest.mark.parametrize("sigma", [0.0, 0.5, 5.0])
def test_numpy_path_without_numba_gives_the_same_solution(monkeypatch, sigma):
    from tests.conftest import wall_world

    w = wall_world((20, 18))
    fast = {c: solve_hjb(w, sigma=sigma, gamma=0.9, control=c, tol=1e-12).value for c in ("paper", "exact")}
    monkeypatch.setattr(_sweep, "AVAILABLE", False)
    for c in ("paper", "exact"):
        slow = solve_hjb(World(w.obstacle, w.goal), sigma=sigma, gamma=0.9, control=c, tol=1e-12)
        assert np.max(np.abs(slow.value - fast[c])) < 1e-10


def test_exact_rule_at_sigma_zero_is_the_global_minimum():
    """_exact_rho0 against a brute-force minimisation over θ of the σ = 0 objective."""
    from scipy.optimize import minimize_scalar

    rng = np.random.default_rng(5)
    lam, dl = 0.05, 0.7
    theta = np.linspace(0.0, np.pi / 4, 20001)
    for _ in range(200):
        A = -rng.uniform(1e-3, 2.0)
        delta = abs(A) * lam * dl * rng.choice([rng.uniform(0, 1.2), 0.0, 1e-9])
        G = lambda t, A=A, delta=delta: (  # noqa: E731
            np.exp(-lam * dl / (np.cos(t) + np.sin(t)))
            * (A * np.cos(t) + (A + delta) * np.sin(t)) / (np.cos(t) + np.sin(t)))
        j = int(np.argmin(G(theta)))
        lo, hi = theta[max(j - 1, 0)], theta[min(j + 1, theta.size - 1)]
        ref = min(G(theta[j]), minimize_scalar(G, bounds=(lo, hi), method="bounded",
                                               options={"xatol": 1e-12}).fun)
        rho = _sweep._exact_rho0(A, delta, lam, dl)
        got = G(np.arctan2(rho, 1.0 - rho))
        assert got <= ref + 1e-15 * abs(ref)
        assert _sweep._exact_theta0(A, A + delta, lam, dl, 0.0) == pytest.approx(got, rel=1e-14)
