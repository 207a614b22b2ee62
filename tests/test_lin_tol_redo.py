"""Inexact policy evaluation must make progress: an evaluation at the floor of the linear
tolerance whose warm start already (nearly) met it is continued tighter (hjb.LIN_TOL_REDO), so a
floor that is loose against the outer (max-norm, scaled Bellman) residual cannot stall PI."""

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


@pytest.fixture
def loose_evaluations(monkeypatch):
    # the floor of the linear tolerance raised to min(1e-4, 1e6·tol) (every evaluation is at it): after the
    # first few the warm start meets it, and only the redo can bring the Bellman residual to 1e-11
    monkeypatch.setattr(hjb, "LIN_TOL_CAP", 1e-4)
    monkeypatch.setattr(hjb, "LIN_TOL_FLOOR", 1e-4)
    monkeypatch.setattr(hjb, "LIN_TOL_BELOW", 1e6)


@pytest.mark.parametrize("linear_solver", SOLVERS)
def test_a_met_warm_start_is_redone_until_the_bellman_residual_converges(loose_evaluations,
                                                                         linear_solver):
    w = mapgen.random_map(100, 0.3, 0)
    ref = solve_hjb(w, sigma=0.5, gamma=0.99, linear_solver="direct", multilevel=False,
                    tol=1e-12)
    got = solve_hjb(w, sigma=0.5, gamma=0.99, linear_solver=linear_solver, multilevel=False,
                    max_iter=40, tol=1e-11)
    assert got.converged and got.residuals[-1] <= 1e-11
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)


@pytest.mark.parametrize("linear_solver", SOLVERS)
def test_a_redo_near_the_tolerance_aims_only_as_far_as_the_outer_test_needs(loose_evaluations,
                                                                           monkeypatch,
                                                                           linear_solver):
    # the last continuation starts from a Bellman residual 5–7× the tolerance: it is solved to
    # LIN_TOL_REDO_AIM·tol/residual of its start (0.04–0.06×), not LIN_TOL_REDO (0.01×), in fewer
    # Krylov iterations than the old rule took, and the solve still converges to the same answer
    w = mapgen.random_map(100, 0.3, 0)
    kw = dict(sigma=0.5, gamma=0.99, linear_solver=linear_solver, multilevel=False,
              max_iter=40, tol=1e-11)
    evaluate = hjb._Problem.evaluate

    def runs(aim):
        monkeypatch.setattr(hjb, "LIN_TOL_REDO_AIM", aim)
        redos = []

        def spy(self, U, system, ls, tol, cache=None, max_iter=100):
            out = evaluate(self, U, system, ls, tol, cache, max_iter)
            if max_iter == hjb.LIN_TOL_REDO_ITERS:
                redos.append((tol, out[1].residuals[0], out[1].iterations))
            return out

        monkeypatch.setattr(hjb._Problem, "evaluate", spy)
        got = solve_hjb(w, **kw)
        monkeypatch.setattr(hjb._Problem, "evaluate", evaluate)
        return got, redos

    got, redos = runs(hjb.LIN_TOL_REDO_AIM)
    old, old_redos = runs(0.0)
    assert got.converged and got.residuals[-1] <= 1e-11
    (tol, start, its), (old_tol, old_start, old_its) = redos[-1], old_redos[-1]
    assert start == old_start and tol > 3 * hjb.LIN_TOL_REDO * start  # the aim applied there
    assert old_tol == pytest.approx(hjb.LIN_TOL_REDO * start)
    assert its < old_its
    ref = solve_hjb(w, sigma=0.5, gamma=0.99, linear_solver="direct", multilevel=False,
                    tol=1e-12)
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)


@pytest.mark.parametrize("linear_solver", SOLVERS)
def test_without_the_redo_the_same_solve_stalls(loose_evaluations, monkeypatch, linear_solver):
    # the control experiment: the redo switched off, the loose evaluations leave PI stuck
    monkeypatch.setattr(hjb, "LIN_TOL_MIN", np.inf)
    w = mapgen.random_map(100, 0.3, 0)
    got = solve_hjb(w, sigma=0.5, gamma=0.99, linear_solver=linear_solver, multilevel=False,
                    max_iter=40, tol=1e-10, throw=False)
    assert not got.converged and got.residuals[-1] > 1e-8


@pytest.mark.skipif("multigrid" not in SOLVERS, reason="the Laplace-preconditioned path needs numba")
def test_the_standard_form_at_large_sigma_does_not_stall_on_met_warm_starts():
    # σ² ≥ LAPLACE_SIGMA2·δ in the standard formulation: the right-hand side carries the boundary
    # costs, so a relative linear residual at the cap (1e-6 or δ/σ²) still leaves a scaled
    # Bellman residual of ~1e-3 to 1, and the next evaluation's warm start meets its tolerance.
    # Before the continuation applied above the floor too, PI repeated zero-iteration
    # evaluations there (1020² maze: stalled at 4.0e-3 with the cap 1e-6, at 1.2 with δ/σ²;
    # this map: at 1.9). Its iterative floor stays above the deviation form's: 1.2e-9 here
    # (tol 1e-10 stagnates).
    w = mapgen.random_map(120, 0.3, 0)
    kw = dict(sigma=50.0, gamma=0.99, formulation="standard", multilevel=False)
    ref = solve_hjb(w, linear_solver="direct", tol=1e-10, **kw)
    got = solve_hjb(w, linear_solver="multigrid", tol=1e-8, max_iter=30, throw=False, **kw)
    assert got.linear_solver.startswith("bicgstab+laplace-mg")
    assert got.converged and got.residuals[-1] <= 1e-8, got.residuals
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)


def test_a_standard_form_stuck_at_its_floor_says_to_use_the_deviation_form():
    # the standard form at σ = 1000 cannot reach 1e-10 even with sparse LU (it stagnates at
    # 4.4e-10 to 5.6e-10 on this map); the error names the remedy, and the deviation form
    # reaches the tolerance
    w = mapgen.random_map(60, 0.3, 1)
    kw = dict(sigma=1000.0, gamma=0.99, linear_solver="direct", max_iter=30)
    with pytest.raises(hjb.ConvergenceError, match="formulation='auto'"):
        solve_hjb(w, formulation="standard", **kw)
    assert solve_hjb(w, formulation="auto", **kw).converged


@pytest.mark.parametrize("linear_solver", SOLVERS)
def test_missed_evaluations_are_redone_once_they_stop_helping(linear_solver):
    # σ = 0.1 without discount: the evaluation systems are nearly singular transport, BiCGStab
    # stalls at ~1e-2 relative in most of them, and those inexact evaluations (each still cut its
    # residual 10×) left the Bellman residual wandering: STAGNATED at 8e-2 after 24 iterations
    # (30.8 s). Once a miss is not followed by a lower outer residual, misses are redone by LU.
    w = mapgen.random_map(100, 0.3, 0)
    kw = dict(sigma=0.1, gamma=1.0, multilevel=False)
    ref = solve_hjb(w, linear_solver="direct", **kw)
    got = solve_hjb(w, linear_solver=linear_solver, max_iter=40, throw=False, **kw)
    assert got.converged, got.residuals
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)


def test_a_met_warm_start_just_below_1e_12_is_continued(monkeypatch):
    # the plain install's path (pyamg, no upwind sweeps) on the 180² maze at σ = 3, tol = 1e-11:
    # the fine level's evaluations met their floor 1e-12 from the warm start (6e-13, zero
    # iterations) while the Bellman residual stayed at 2e-11, and the continuation was skipped
    # because 1e-2 × 6e-13 is below LIN_TOL_MIN: STAGNATED after 24 iterations. It now continues
    # to LIN_TOL_MIN (60× below the start) and converges.
    from hjbplan.chain import _sweep
    from hjbplan.experiments.paper_maze import paper_maze

    monkeypatch.setattr(_sweep, "AVAILABLE", False)
    w = mapgen.scaled(paper_maze(), 3)
    got = solve_hjb(w, sigma=3.0, gamma=0.99, multilevel=True, tol=1e-11, linear_solver="amg",
                    throw=False)
    assert got.converged, got.residuals
    ref = solve_hjb(w, sigma=3.0, gamma=0.99, multilevel=False, tol=1e-12,
                    linear_solver="direct")
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)


def test_without_the_sweeps_a_failure_at_small_sigma_names_numba(monkeypatch):
    # the plain install has no upwind sweeps: where policy iteration then fails at small σ, the
    # error says that numba's sweeps are what it lacks (a long corridor at σ = 0.1, γ = 0.99
    # stalls without them even with sparse LU, and converges with them)
    from hjbplan.chain import _sweep

    w = mapgen.long_maze(60, 3, seed=1)
    kw = dict(sigma=0.1, gamma=0.99, linear_solver="direct", max_iter=2)
    monkeypatch.setattr(_sweep, "AVAILABLE", False)
    with pytest.raises(hjb.ConvergenceError, match=r"hjbplan\[fast\]"):
        solve_hjb(w, **kw)
    with pytest.raises(hjb.ConvergenceError) as e:  # σ = 50: sweeps would not run anyway
        solve_hjb(w, **{**kw, "sigma": 50.0, "max_iter": 0})
    assert "hjbplan[fast]" not in str(e.value)
