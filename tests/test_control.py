"""Control rules against deliberately naive implementations written here."""

import numpy as np
import pytest

from hjbplan.chain.control import bellman_increment, chain_weights, exact_control, paper_control
from hjbplan.chain.params import ChainParams


def naive_bellman(dvec, J0, u, sigma, gamma, delta, c=0.0):
    """eq. (8) for one node, written from the paper: γ^τ Σ p J(nb) + c τ, minus J0."""
    n = len(u)
    w = []
    for i in range(n):
        w += [sigma**2 / 2 + delta * max(-u[i], 0), sigma**2 / 2 + delta * max(u[i], 0)]
    N = sum(w)
    tau = delta**2 / N
    Jnb = J0 + np.asarray(dvec)
    return c * tau + gamma**tau * sum(wi / N * Ji for wi, Ji in zip(w, Jnb, strict=True)) - J0


def test_bellman_increment_matches_naive():
    rng = np.random.default_rng(1)
    for _ in range(50):
        n = rng.integers(1, 4)
        d = rng.normal(size=2 * n) * 0.1
        J0 = rng.uniform(-1, 1)
        u = rng.normal(size=n)
        u /= np.linalg.norm(u)
        s, g, dl, c = rng.uniform(0, 3), rng.uniform(0.5, 0.99), rng.uniform(0.1, 2), rng.uniform(0, 1)
        adv, N = chain_weights(u[None], s, dl)
        inc = bellman_increment(d[None], np.array([J0]), adv, N, ChainParams(s, -np.log(g), dl, c))
        assert inc[0] == pytest.approx(naive_bellman(d, J0, u, s, g, dl, c), abs=1e-14)


def test_paper_rule_is_upwind_steepest_descent():
    # for J linear in x, the upwind differences are exact: u = −∇J/|∇J|
    rng = np.random.default_rng(2)
    grad = rng.normal(size=(20, 2))
    d = np.empty((20, 4))
    d[:, 0], d[:, 1] = -grad[:, 0], grad[:, 0]      # x − e0, x + e0
    d[:, 2], d[:, 3] = -grad[:, 1], grad[:, 1]
    u = paper_control(d)
    np.testing.assert_allclose(u, -grad / np.linalg.norm(grad, axis=1, keepdims=True), atol=1e-14)


def test_paper_rule_at_a_local_minimum_points_least_uphill():
    d = np.array([[0.3, 0.2, 0.5, 0.1]])
    np.testing.assert_array_equal(paper_control(d), [[0.0, 1.0]])


def dense_min(d, J0, sigma, gamma, delta, c, n, samples):
    lam = -np.log(gamma)
    adv, N = chain_weights(samples, sigma, delta)
    m = samples.shape[0]
    inc = bellman_increment(np.repeat(d[None], m, 0), np.full(m, J0), adv, N,
                            ChainParams(sigma, lam, delta, c))
    return inc.min()


@pytest.mark.parametrize("sigma", [0.0, 0.3, 1.0, 10.0])
def test_exact_rule_beats_dense_sampling_2d(sigma):
    rng = np.random.default_rng(3)
    th = np.linspace(0, 2 * np.pi, 20001)
    samples = np.stack([np.cos(th), np.sin(th)], 1)
    m = 60
    d = rng.normal(size=(m, 4)) * rng.uniform(0.01, 1, size=(m, 1))
    J0 = rng.uniform(-1, 1, m)
    c = rng.uniform(0, 0.5, m) * (rng.uniform(size=m) < 0.5)
    g, dl = 0.9, 0.7
    p = ChainParams(sigma, -np.log(g), dl, c)
    u = exact_control(d, J0, p)
    adv, N = chain_weights(u, sigma, dl)
    got = bellman_increment(d, J0, adv, N, p)
    for k in range(m):
        best = dense_min(d[k], J0[k], sigma, g, dl, c[k], 2, samples)
        assert got[k] <= best + 1e-13, (k, got[k], best)
        assert got[k] >= best - 1e-6  # the dense grid is within ~1e-8 rad of the optimum
    assert np.allclose(np.linalg.norm(u, axis=1), 1.0)


@pytest.mark.parametrize("n", [1, 3])
def test_exact_rule_beats_dense_sampling_nd(n):
    rng = np.random.default_rng(4)
    samples = rng.normal(size=(60000, n))
    samples /= np.linalg.norm(samples, axis=1, keepdims=True)
    if n == 1:
        samples = np.array([[1.0], [-1.0]])
    m = 30
    d = rng.normal(size=(m, 2 * n)) * 0.2
    J0 = rng.uniform(-1, 1, m)
    for sigma in (0.0, 0.8):
        p = ChainParams(sigma, -np.log(0.9), 1.0)
        u = exact_control(d, J0, p)
        adv, N = chain_weights(u, sigma, 1.0)
        got = bellman_increment(d, J0, adv, N, p)
        for k in range(m):
            best = dense_min(d[k], J0[k], sigma, 0.9, 1.0, 0.0, n, samples)
            assert got[k] <= best + 1e-12


def test_exact_rule_is_not_the_gradient_at_sigma_zero():
    # τ depends on θ, so the exact minimiser differs from the paper's direction
    d = np.array([[0.0, -0.1, 0.0, -0.03]])
    J0 = np.array([-0.5])
    ue = exact_control(d, J0, ChainParams(0.0, -np.log(0.9), 1.0))
    up = paper_control(d)
    assert np.linalg.norm(ue - up) > 1e-3
