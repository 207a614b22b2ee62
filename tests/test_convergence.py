import numpy as np

from hjbplan.experiments.convergence import h1_distance, refinement_study, sigma_sweep
from hjbplan.experiments.paper_maze import paper_maze


def test_h1_distance_against_naive_loop():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 6)), rng.normal(size=(5, 6))
    e = a - b
    h = 0.3
    s = sum(e[i, j] ** 2 for i in range(5) for j in range(6))
    s += sum(((e[i + 1, j] - e[i, j]) / h) ** 2 for i in range(4) for j in range(6))
    s += sum(((e[i, j + 1] - e[i, j]) / h) ** 2 for i in range(5) for j in range(5))
    assert abs(h1_distance(a, b, h) - np.sqrt(h * h * s)) < 1e-12


def test_theorem_3_2_on_paper_maze():
    sw = sigma_sweep(paper_maze(), np.logspace(2, 8, 7))
    assert abs(sw.slope_max - 2) < 0.01 and abs(sw.slope_h1 - 2) < 0.01
    # σ²·max|J − Φ| converges: the last constants agree to 1e-7 relative
    assert abs(sw.constant[-1] / sw.constant[-2] - 1) < 1e-7


def test_theorem_3_1_refinement():
    st = refinement_study((16, 32), sigmas=(1.0, 3.0, 10.0, 30.0))
    # at every δ the distance to Φ falls with σ, like σ⁻² at large σ
    assert np.all(np.diff(st.h1_dev, axis=1) < 0)
    assert np.all(np.abs(st.slope_sigma_h1 - 2) < 0.05)
    # and the H¹ distances at the two resolutions agree to 10 % (δ → 0 limit being approached)
    assert np.all(np.abs(st.h1_dev[1] / st.h1_dev[0] - 1) < 0.1)
