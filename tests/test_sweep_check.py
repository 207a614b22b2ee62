"""The end-game check before the sweeps (hjb.SWEEP_CHECK): an evaluation that starts within
SWEEP_CHECK × tol of the tolerance is checked before its upwind sweeps, which are skipped where
it has met the tolerance by itself. Everywhere else the course is the one without the check (the
same residuals, bit for bit), and the answer is still the direct solver's."""

import numpy as np
import pytest

from hjbplan.chain import _sweep
from hjbplan.problems import mapgen
from hjbplan.solvers import hjb
from hjbplan.solvers.hjb import bellman_residual, solve_hjb

pytestmark = pytest.mark.skipif(not _sweep.AVAILABLE, reason="the sweeps need numba")


def _solve(monkeypatch, w, check, **kw):
    """The solve with SWEEP_CHECK = ``check`` and the number of sweep calls it made."""
    calls = []
    sweep = hjb._Problem.sweep

    def spy(self, U, nsweeps):
        calls.append(self.st.m)
        return sweep(self, U, nsweeps)

    monkeypatch.setattr(hjb, "SWEEP_CHECK", check)
    monkeypatch.setattr(hjb._Problem, "sweep", spy)
    sol = solve_hjb(w, gamma=0.99, multilevel=False, **kw)
    monkeypatch.undo()
    return sol, len(calls)


@pytest.mark.parametrize("sigma", [0.5, 1.0])
def test_the_last_sweeps_are_skipped_where_the_evaluation_met_the_tolerance(monkeypatch, sigma):
    w = mapgen.random_map(90, 0.2, 2)
    tol = 1e-10
    off, n_off = _solve(monkeypatch, w, 0.0, sigma=sigma, tol=tol)
    on, n_on = _solve(monkeypatch, w, hjb.SWEEP_CHECK, sigma=sigma, tol=tol)
    # a check at every evaluation: it fails (sweeps as before) until the last one passes
    every, n_every = _solve(monkeypatch, w, 1e300, sigma=sigma, tol=tol)
    assert off.converged and on.converged and every.converged
    e = off.iterations
    assert e >= 3
    # without the check: the sweeps before the first evaluation and after each one
    assert n_off == e + 1
    # the default SWEEP_CHECK checks only an evaluation that starts within 100 × tol: here the
    # last one at σ = 0.5 (from 1.1e-9), not at σ = 1 (from 1.4e-8: its sweeps ran, as before)
    within = off.residuals[-2] <= hjb.SWEEP_CHECK * tol
    assert within == (sigma == 0.5)
    if not within:
        assert on.residuals == off.residuals and n_on == n_off
        np.testing.assert_array_equal(on.value, off.value)
    for sol, n in ((on, n_on), (every, n_every)) if within else ((every, n_every),):
        assert sol.iterations == e and n == e  # the last evaluation's sweeps skipped
        # the course is the same to the last evaluation (bit for bit), its result unswept
        assert sol.residuals[:-1] == off.residuals[:-1]
        assert sol.residuals[-1] <= tol
        assert sol.residuals[-1] >= off.residuals[-1]  # the sweeps would have cut it further
        assert bellman_residual(sol) <= tol
    if within:
        np.testing.assert_array_equal(on.value, every.value)
    ref = solve_hjb(w, sigma=sigma, gamma=0.99, tol=1e-13, linear_solver="direct",
                    multilevel=False)
    np.testing.assert_allclose(every.value, ref.value, rtol=0, atol=1e-8)


def test_a_check_that_fails_keeps_the_sweeps(monkeypatch):
    # a tolerance no single evaluation reaches from its start: every check fails, the sweeps run
    # after every evaluation, and the course is the one without the check to the last residual
    w = mapgen.random_map(90, 0.2, 2)
    off, n_off = _solve(monkeypatch, w, 0.0, sigma=0.5, tol=1e-3, max_iter=2, throw=False)
    every, n_every = _solve(monkeypatch, w, 1e300, sigma=0.5, tol=1e-3, max_iter=2, throw=False)
    assert off.residuals[-1] > 1e-3  # not converged in 2 evaluations
    assert every.residuals == off.residuals and n_every == n_off
    np.testing.assert_array_equal(every.value, off.value)
