"""The end game of the inexact evaluations at σ² >= LAPLACE_SIGMA2·δ: an evaluation whose
tolerance (LIN_TOL_FACTOR × the outer residual) falls below LIN_TOL_FINISH·tol is solved to
LIN_TOL_LAST·tol instead, so that the check after it can pass. Below that σ the rule is off
(tests/test_lin_tol_slow.py checks every tolerance there). The answer is the direct solver's."""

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


def _rule(res, k, tol, sigma2, end_game=True):
    """Evaluation k's tolerance after the outer residuals ``res[:k + 1]`` (σ² >= 50δ, δ = 1)."""
    floor = min(hjb.LIN_TOL_FLOOR, hjb.LIN_TOL_BELOW * tol)
    cap = max(hjb.LIN_TOL_CAP, min(hjb.LIN_TOL_CAP_LOOSE, 1.0 / sigma2))
    t = min(cap, max(floor, hjb.LIN_TOL_FACTOR * res[k]))
    if end_game and t < hjb.LIN_TOL_FINISH * tol:
        t = max(floor, min(t, hjb.LIN_TOL_LAST * tol))
    return t


@pytest.mark.parametrize("linear_solver", SOLVERS)
def test_the_last_evaluation_is_solved_to_the_outer_tolerance(evaluation_tolerances, monkeypatch,
                                                               linear_solver):
    spy = evaluation_tolerances
    w = mapgen.random_map(240, 0.2, 3)  # ~46,000 free cells: not the direct solver's path
    tol, sigma = 1e-10, 1e6
    got = solve_hjb(w, sigma=sigma, gamma=0.99, tol=tol, linear_solver=linear_solver)
    tols = list(spy)
    res = got.residuals
    assert got.converged and res[-1] <= tol
    assert len(tols) == len(res) - 1
    assert tols == pytest.approx([_rule(res, k, tol, sigma**2) for k in range(len(tols))],
                                 rel=1e-12)
    # the rule acted: some evaluation got the outer tolerance, not 1e-3 of its residual
    hit = [k for k in range(len(tols)) if hjb.LIN_TOL_FACTOR * res[k] < hjb.LIN_TOL_FINISH * tol
           and hjb.LIN_TOL_FACTOR * res[k] > hjb.LIN_TOL_LAST * tol]
    assert hit and all(tols[k] == pytest.approx(hjb.LIN_TOL_LAST * tol, rel=1e-12) for k in hit)
    # without it (the old rule) the same map takes an evaluation more on the multigrid path
    # (numba: 3 against 2 at σ = 10⁶), and both are the direct solver's fixed point
    spy.clear()
    monkeypatch.setattr(hjb, "LIN_TOL_FINISH", 0.0)
    old = solve_hjb(w, sigma=sigma, gamma=0.99, tol=tol, linear_solver=linear_solver)
    old_tols = list(spy)
    assert old_tols == pytest.approx(
        [_rule(old.residuals, k, tol, sigma**2, end_game=False) for k in range(len(old_tols))],
        rel=1e-12)
    if linear_solver == "multigrid":
        assert got.iterations < old.iterations
    direct = solve_hjb(w, sigma=sigma, gamma=0.99, tol=1e-12, linear_solver="direct")
    scale = np.max(np.abs(direct.deviation))
    for sol in (got, old):
        np.testing.assert_allclose(sol.value, direct.value, rtol=0, atol=1e-9)
        if sol.deviation is not None:
            np.testing.assert_allclose(sol.deviation, direct.deviation, rtol=0,
                                       atol=1e-9 * scale)


def test_below_the_laplace_regime_the_end_game_is_off(evaluation_tolerances):
    spy = evaluation_tolerances
    # σ = 2 (σ² = 4δ): policy iteration cuts the residual only ~100× per step there, and every
    # tolerance stays the old rule's (tests/test_lin_tol_slow.py), also where the end game would
    # have set it to tol
    w = mapgen.random_map(120, 0.2, 7)  # its fourth residual: 3.6e-7 (seed 1's before round 22's sweeps)
    tol = 1e-10
    got = solve_hjb(w, sigma=2.0, gamma=0.99, tol=tol, multilevel=False)
    assert got.converged
    res = got.residuals
    floor = min(hjb.LIN_TOL_FLOOR, hjb.LIN_TOL_BELOW * tol)

    def old(k):
        slow = k == 0 or res[k] > hjb.LIN_TOL_SLOW * res[k - 1]  # a cold start
        cap = hjb.LIN_TOL_CAP_SLOW if slow else hjb.LIN_TOL_CAP
        return min(cap, max(floor, hjb.LIN_TOL_FACTOR * res[k]))

    assert list(spy) == pytest.approx([old(k) for k in range(len(spy))], rel=1e-12)
    assert any(hjb.LIN_TOL_LAST * tol < old(k) < hjb.LIN_TOL_FINISH * tol
               for k in range(len(spy)))  # where the end game would have acted
