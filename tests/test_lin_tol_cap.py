"""The cap of the inexact evaluation tolerance follows σ: at σ² >= LAPLACE_SIGMA2·δ it is
max(LIN_TOL_CAP, min(LIN_TOL_CAP_LOOSE, δ/σ²)) (the policy's share of the system is ~2δ/σ²),
below it LIN_TOL_CAP, or LIN_TOL_CAP_SLOW from a cold start and after a slow step
(tests/test_lin_tol_slow.py). The answer is the same fixed point either way."""

import numpy as np
import pytest

from hjbplan.problems import mapgen
from hjbplan.solvers import hjb
from hjbplan.solvers.hjb import solve_hjb

try:
    import numba  # noqa: F401

    SOLVERS = ["multigrid", "amg"]
except ImportError:  # the plain install: pyamg only
    SOLVERS = ["amg"]


def _first(sol, cap):
    """The first evaluation's tolerance the rule gives for this ``cap``."""
    floor = min(hjb.LIN_TOL_FLOOR, hjb.LIN_TOL_BELOW * 1e-10)
    return min(cap, max(floor, hjb.LIN_TOL_FACTOR * sol.residuals[0]))


# σ = 1 and 2 (σ² < 50δ) start cold here: their first evaluation gets LIN_TOL_CAP_SLOW
@pytest.mark.parametrize(("sigma", "cap"), [(1.0, 1e-4), (2.0, 1e-4), (20.0, 2.5e-3), (100.0, 1e-4),
                                            (1e6, 1e-6)])
def test_the_first_evaluation_is_solved_to_the_cap_of_its_sigma(evaluation_tolerances, sigma, cap):
    seen = evaluation_tolerances
    w = mapgen.random_map(60, 0.2, 1)  # spacing 1: δ/σ² = 1/σ²
    sol = solve_hjb(w, sigma=sigma, gamma=0.99, multilevel=False)
    assert sol.converged
    assert seen[0] == pytest.approx(_first(sol, cap), rel=1e-12)
    if cap > hjb.LIN_TOL_CAP:  # the loose cap is what set it, not the old one
        assert seen[0] > 10 * hjb.LIN_TOL_CAP


def test_the_cap_scales_with_the_spacing(evaluation_tolerances):
    # σ² = 100δ at δ = 0.25 (σ = 5): the cap is δ/σ² = 0.01 → LIN_TOL_CAP_LOOSE
    seen = evaluation_tolerances
    w = mapgen.random_map(60, 0.2, 1).replace(spacing=0.25)
    sol = solve_hjb(w, sigma=5.0, gamma=0.99, multilevel=False)
    assert seen[0] == pytest.approx(_first(sol, hjb.LIN_TOL_CAP_LOOSE), rel=1e-12)
    assert seen[0] > 10 * hjb.LIN_TOL_CAP


@pytest.mark.parametrize("linear_solver", SOLVERS)
@pytest.mark.parametrize("sigma", [10.0, 50.0])
def test_the_loose_cap_reaches_the_same_fixed_point(monkeypatch, linear_solver, sigma):
    w = mapgen.random_map(240, 0.2, 3)
    # the deviation form (auto takes the harmonic base here: tests/test_harmonic_base.py)
    kw = dict(sigma=sigma, gamma=0.99, formulation="deviation")
    got = solve_hjb(w, linear_solver=linear_solver, **kw)
    monkeypatch.setattr(hjb, "LIN_TOL_CAP_LOOSE", hjb.LIN_TOL_CAP)  # the cap of every σ
    ref = solve_hjb(w, linear_solver=linear_solver, **kw)
    direct = solve_hjb(w, linear_solver="direct", tol=1e-12, **kw)
    assert got.converged and got.residuals[-1] <= 1e-10
    scale = np.max(np.abs(direct.deviation))
    np.testing.assert_allclose(got.deviation, direct.deviation, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(ref.deviation, direct.deviation, rtol=0, atol=1e-9 * scale)
