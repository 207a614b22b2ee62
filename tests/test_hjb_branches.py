"""solve_hjb's failure branches: stagnation, the iteration cap, missed linear solves, a given Φ,
NaN and overflow — each asserted with its message."""

import numpy as np
import pytest

import hjbplan.solvers.hjb as hjb
from hjbplan import ConvergenceError, Status, World, solve_harmonic, solve_hjb
from hjbplan.solvers import linalg
from hjbplan.solvers.harmonic import relative_residual
from hjbplan.stencil import build_stencil
from tests.conftest import wall_world


def test_stagnation_rule_on_histories():
    steady = [0.004] + [0.06 * 0.9**k for k in range(40)]  # a good start, then 10 %/iteration
    assert not any(hjb._stagnated(steady[:n]) for n in range(1, len(steady) + 1))
    floor = [1.0, 1e-3, 1e-6, 1e-9] + [8.3e-10] * 30
    assert hjb._stagnated(floor)
    assert not hjb._stagnated(floor[:24])  # two full windows are needed to call it
    cycle = [1.0] + [0.2, 0.3] * 20
    assert hjb._stagnated(cycle)


def test_policy_iteration_stagnates_when_evaluations_make_no_progress(monkeypatch):
    # evaluations that return the iterate unchanged: the residual is flat, so PI must stop
    monkeypatch.setattr(hjb._Problem, "evaluate",
                        lambda self, U, *a, **k: (U, linalg.LinearInfo("none")))
    w = wall_world((20, 20))
    kw = dict(sigma=6.0, gamma=0.95, formulation="standard", multilevel=False)  # σ² > 25δ: no sweeps
    sol = solve_hjb(w, throw=False, **kw)
    assert sol.status is Status.STAGNATED
    assert sol.iterations == 24 and len(set(sol.residuals)) == 1
    with pytest.raises(ConvergenceError, match="stopped decreasing"):
        solve_hjb(w, **kw)


def test_policy_iteration_cap():
    w = wall_world((20, 20))
    full = solve_hjb(w, sigma=0.7, gamma=0.95, multilevel=False)
    assert full.iterations >= 3
    sol = solve_hjb(w, sigma=0.7, gamma=0.95, max_iter=1, throw=False, multilevel=False)
    assert sol.status is Status.MAX_ITERATIONS and sol.iterations == 1
    assert sol.residual > 1e-10
    with pytest.raises(ConvergenceError, match="after 1 iterations"):
        solve_hjb(w, sigma=0.7, gamma=0.95, max_iter=1, multilevel=False)


def test_a_missed_linear_solve_is_redone_directly(monkeypatch):
    calls = []
    orig = hjb.solve_stencil_system

    def sloppy(*args, linear_solver="auto", **kw):
        calls.append(linear_solver)
        if linear_solver == "direct":
            return orig(*args, linear_solver="direct", **kw)
        x, _ = orig(*args, linear_solver="direct", **kw)
        return 0.5 * (x + kw["initial"]), linalg.LinearInfo("fake", 1, (1.0,), linalg.Status.MAX_ITERATIONS)

    monkeypatch.setattr(hjb, "solve_stencil_system", sloppy)
    w = wall_world((20, 20))
    sol = solve_hjb(w, sigma=0.7, gamma=0.95, linear_solver="amg", multilevel=False)
    ref = solve_hjb(w, sigma=0.7, gamma=0.95, linear_solver="direct", multilevel=False)
    monkeypatch.undo()
    assert "direct" in calls and sol.converged
    assert sol.linear_solver == "fake (direct where it missed)"
    np.testing.assert_allclose(sol.value, ref.value, rtol=0, atol=1e-12)


def test_a_given_potential_is_checked_whatever_its_source():
    w = wall_world((24, 24))
    good = solve_harmonic(w)
    rough = solve_harmonic(w, iteration="jacobi", max_iter=2, throw=False)
    ref = solve_hjb(w, sigma=30.0, gamma=0.99)
    same = solve_hjb(w, sigma=30.0, gamma=0.99, harmonic=good)
    np.testing.assert_array_equal(same.value, ref.value)
    with pytest.raises(ConvergenceError, match="not this world's harmonic potential"):
        solve_hjb(w, sigma=30.0, gamma=0.99, harmonic=rough)
    other = wall_world((24, 24), edge_cost=0.5)  # same masks, another edge cost: another Φ
    with pytest.raises(ConvergenceError, match="relative residual"):
        solve_hjb(w, sigma=30.0, gamma=0.99, harmonic=solve_harmonic(other).value)
    ob = w.obstacle.copy()
    ob[3:6, 3:6] = True  # another obstacle: its Φ holds C there, but is not harmonic in w
    with pytest.raises(ConvergenceError, match="relative residual"):
        solve_hjb(w, sigma=30.0, gamma=0.99, harmonic=solve_harmonic(World(ob, w.goal)))
    with pytest.raises(ValueError, match="another world"):
        solve_hjb(w, sigma=30.0, gamma=0.99, harmonic=solve_harmonic(World(w.obstacle, w.goal, goal_cost=-2)))
    with pytest.raises(ValueError, match="shape"):
        solve_hjb(w, sigma=30.0, gamma=0.99, harmonic=np.zeros((3, 3)))
    # the residual check itself, against a naive 5-point average
    st = build_stencil(w)
    assert relative_residual(w, st, good.value) <= 1e-12
    assert relative_residual(w, st, rough.value) > 1e-3


def test_huge_costs_and_sigma_are_clear_errors():
    w = wall_world((12, 12))

    def big():  # refused by the World itself where it checks cost magnitudes, else by the solvers
        return World(w.obstacle, w.goal, cost=np.where(w.goal, -1e200, 1.0))

    for call in (lambda: solve_hjb(big(), sigma=0.3, gamma=0.9), lambda: solve_harmonic(big()),
                 lambda: solve_hjb(big(), sigma=0.0, gamma=0.9)):
        with pytest.raises(ValueError, match="too large for float64|magnitude|larger than"):
            call()
    with pytest.raises(ValueError, match="running"):
        solve_hjb(w, sigma=0.3, gamma=0.9, running_cost=-1.0)
    for sigma in (1e155, 1e300):
        with pytest.raises(ValueError, match="sigma\\*\\*2 overflows"):
            solve_hjb(w, sigma=sigma, gamma=0.9)
    sol = solve_hjb(w, sigma=1e10, gamma=0.9)  # far below the limit: still solved
    assert sol.converged and np.all(np.isfinite(sol.deviation))


def test_nan_is_never_converged(monkeypatch):
    w = wall_world((12, 12))
    monkeypatch.setattr(hjb._Problem, "residual", lambda self, N, inc: float("nan"))
    for it in ("policy", "jacobi", "gauss-seidel"):
        with pytest.raises(ConvergenceError, match="NaN or infinite"):
            solve_hjb(w, sigma=0.3, gamma=0.9, iteration=it, throw=False)
    monkeypatch.undo()
    import hjbplan.solvers.harmonic as harmonic

    monkeypatch.setattr(harmonic, "solve_stencil_system",
                        lambda *a, **k: (np.full(a[2].size, np.nan), linalg.LinearInfo("x", 1, [np.nan])))
    with pytest.raises(ConvergenceError, match="NaN or infinite"):
        solve_harmonic(w, throw=False)
    orig = harmonic._system

    def nan_rhs(*a, **k):
        diag, W, rhs, bnd = orig(*a, **k)
        return diag, W, np.where(rhs != 0, np.nan, rhs), bnd

    monkeypatch.setattr(harmonic, "_system", nan_rhs)
    for it in ("jacobi", "gauss-seidel"):  # the relaxations too (a NaN must not vanish in a max)
        with pytest.raises(ConvergenceError, match="NaN or infinite"):
            solve_harmonic(w, iteration=it, throw=False)
