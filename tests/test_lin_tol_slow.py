"""While policy iteration is slow (a cold start, or a step that cut the Bellman residual less than
1/LIN_TOL_SLOW-fold) its evaluations at σ² < LAPLACE_SIGMA2·δ are solved only to
LIN_TOL_CAP_SLOW: the policy limits the next residual there, not the evaluation. Once the residual
falls fast the cap is LIN_TOL_CAP again, and the answer is the direct solver's fixed point."""

import numpy as np
import pytest

from hjbplan.experiments.paper_maze import paper_maze
from hjbplan.problems import mapgen
from hjbplan.solvers import hjb
from hjbplan.solvers.hjb import solve_hjb

try:
    import numba  # noqa: F401

    SOLVERS = ["multigrid", "amg"]
except ImportError:  # the plain install: pyamg only
    SOLVERS = ["amg"]
    numba = None


@pytest.fixture
def spy(monkeypatch):
    """Every evaluation: (world shape, tolerance, Krylov iterations)."""
    seen: list[tuple] = []
    evaluate = hjb._Problem.evaluate

    def wrapped(self, U, system, linear_solver, tol, *args, **kw):
        out = evaluate(self, U, system, linear_solver, tol, *args, **kw)
        seen.append((self.world.shape, tol, out[1].iterations))
        return out

    monkeypatch.setattr(hjb._Problem, "evaluate", wrapped)
    return seen


def _rule(res, k, cold):
    """The tolerance of evaluation k after the outer residuals ``res[:k + 1]`` (tol = 1e-10)."""
    floor = min(hjb.LIN_TOL_FLOOR, hjb.LIN_TOL_BELOW * 1e-10)
    slow = cold if k == 0 else res[k] > hjb.LIN_TOL_SLOW * res[k - 1]
    cap = hjb.LIN_TOL_CAP_SLOW if slow else hjb.LIN_TOL_CAP
    return min(cap, max(floor, hjb.LIN_TOL_FACTOR * res[k]))


@pytest.mark.parametrize("linear_solver", SOLVERS)
def test_slow_steps_are_evaluated_loosely_and_the_answer_is_the_direct_one(spy, linear_solver):
    # 200², ~28,000 free cells: the multigrid (or pyamg) path, not the direct one
    w = mapgen.random_map(200, 0.3, 0)
    got = solve_hjb(w, sigma=0.25, gamma=0.99, multilevel=False, linear_solver=linear_solver)
    tols = [t for _, t, _ in spy]
    spy.clear()
    ref = solve_hjb(w, sigma=0.25, gamma=0.99, multilevel=False, linear_solver="direct",
                    tol=1e-12)
    assert got.converged and got.residual <= 1e-10
    res = got.residuals
    assert len(tols) == len(res) - 1
    assert tols == pytest.approx([_rule(res, k, True) for k in range(len(tols))], rel=1e-12)
    # loose after the cold start and after slow steps (residuals 1.2e-1 → 1.1 → 0.64 → ...; the
    # tight cap binds only on a fast step above 1e-3: test_a_multilevel_start_is_not_a_cold_one)
    assert tols[0] > 10 * hjb.LIN_TOL_CAP
    assert sum(t > 10 * hjb.LIN_TOL_CAP for t in tols[1:]) >= 3
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-8)


@pytest.mark.skipif(numba is None, reason="the multigrid path needs numba")
def test_the_loose_cap_saves_krylov_iterations_not_policy_iterations(spy, monkeypatch):
    w = mapgen.random_map(200, 0.3, 0)
    new = solve_hjb(w, sigma=0.25, gamma=0.99, multilevel=False, linear_solver="multigrid")
    k_new = sum(k for _, _, k in spy)
    spy.clear()
    monkeypatch.setattr(hjb, "LIN_TOL_CAP_SLOW", hjb.LIN_TOL_CAP)  # the rule before it
    old = solve_hjb(w, sigma=0.25, gamma=0.99, multilevel=False, linear_solver="multigrid")
    k_old = sum(k for _, _, k in spy)
    assert new.converged and old.converged
    assert new.iterations <= old.iterations
    assert k_new <= 0.75 * k_old  # measured: 105 against 194
    np.testing.assert_allclose(new.value, old.value, rtol=0, atol=1e-8)


def test_a_multilevel_start_is_not_a_cold_one(spy):
    # the fine level starts from the prolonged coarse solution: its first evaluation keeps the
    # tight cap (a loose one there cost policy iterations on the room and maze maps)
    w = mapgen.scaled(paper_maze(), 3)
    sol = solve_hjb(w, sigma=0.5, gamma=0.99, multilevel=True)
    fine = [t for shape, t, _ in spy if shape == w.shape]
    coarse = [t for shape, t, _ in spy if shape != w.shape]
    assert sol.converged and coarse  # the multilevel start ran
    assert fine[0] == pytest.approx(_rule(sol.residuals, 0, False), rel=1e-12)
    assert fine[0] <= hjb.LIN_TOL_CAP < hjb.LIN_TOL_FACTOR * sol.residuals[0]
    # the coarsest level started cold
    assert coarse[0] > hjb.LIN_TOL_CAP
