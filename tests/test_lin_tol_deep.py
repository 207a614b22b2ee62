"""Absolute evaluation tolerances where the far field is deep (hjb.DEEP_J, DEEP_LOW, DEEP_SHARE).

On the fine level of a multilevel start whose start has at least DEEP_SHARE of its free nodes
with DEEP_LOW·tol < |J| < DEEP_J·max|J|, each evaluation's tolerance bounds ‖r‖₂ itself: the relative rule's
tolerance divided by ‖rhs‖₂ (the floor kept). Elsewhere the relative rule stands. The answer
is the direct solver's either way."""

import types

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

TOL = 1e-10


def _relative(res, k, cold=False):
    """The relative rule's tolerance of fine evaluation k (σ² < 50δ) after a multilevel start,
    or with ``cold`` after a cold one (whose first evaluation takes the loose cap too)."""
    floor = min(hjb.LIN_TOL_FLOOR, hjb.LIN_TOL_BELOW * TOL)
    slow = (cold if k == 0 else res[k] > hjb.LIN_TOL_SLOW * res[k - 1])
    cap = hjb.LIN_TOL_CAP_SLOW if slow else hjb.LIN_TOL_CAP
    return min(cap, max(floor, hjb.LIN_TOL_FACTOR * res[k])), floor


def _fine(seen, world):
    m = int(np.count_nonzero(world.free))
    return [(t, n) for mm, t, n in seen if mm == m]


def test_the_gate_counts_the_nodes_between_its_bounds():
    prob = types.SimpleNamespace(base0=np.zeros(100))
    U = np.full(100, -0.5)  # max|J| = 0.5: the band is (DEEP_LOW·tol, 0.5·DEEP_J)
    tiny = -np.sqrt(hjb.DEEP_LOW * TOL * 0.5 * hjb.DEEP_J)  # inside the band
    U[:4] = tiny  # 4 % of the nodes
    assert not hjb._deep_far_field(prob, U, TOL)
    U[4] = tiny  # 5 %
    assert hjb._deep_far_field(prob, U, TOL) == (hjb.DEEP_SHARE <= 0.05)
    U[:5] = -0.5 * hjb.DEEP_LOW * TOL  # below the band: the tolerance ignores them
    assert not hjb._deep_far_field(prob, U, TOL)
    U[:50] = tiny  # half the map in the band, but a loose tolerance closes the gate
    assert hjb._deep_far_field(prob, U, TOL)
    assert not hjb._deep_far_field(prob, U, 0.5 * hjb.DEEP_J / hjb.DEEP_LOW)
    prob.base0 = np.full(100, -1.0)  # J = base0 + U: nothing tiny left
    assert not hjb._deep_far_field(prob, U, TOL)


@pytest.mark.parametrize("linear_solver", SOLVERS)
def test_deep_far_field_takes_absolute_tolerances(evaluation_records, monkeypatch, linear_solver):
    seen = evaluation_records
    # 88,695 free cells (the multilevel start runs); at γ = 0.95 many have 1e-9 < |J| < 1e-5
    w = mapgen.open_room(300, walls=3, seed=0)
    got = solve_hjb(w, sigma=1.0, gamma=0.95, tol=TOL, linear_solver=linear_solver)
    assert got.converged and got.residuals[-1] <= TOL
    fine = _fine(seen, w)
    assert len(fine) == got.iterations
    res = got.residuals
    for k, (t, norm) in enumerate(fine):
        rel, floor = _relative(res, k)
        assert norm > 1.0
        assert t == pytest.approx(max(floor, rel / norm), rel=1e-12)
    assert any(t < _relative(res, k)[0] for k, (t, _) in enumerate(fine))  # the rule acted
    # without it (the gate closed) the relative rule, and on the multigrid path two evaluations
    # more (7 against 5: the far field's basin boundaries come out wrong and creep)
    seen.clear()
    monkeypatch.setattr(hjb, "DEEP_SHARE", 2.0)
    old = solve_hjb(w, sigma=1.0, gamma=0.95, tol=TOL, linear_solver=linear_solver)
    old_fine = _fine(seen, w)
    assert [t for t, _ in old_fine] == pytest.approx(
        [_relative(old.residuals, k)[0] for k in range(len(old_fine))], rel=1e-12)
    if linear_solver == "multigrid":
        assert got.iterations < old.iterations
    direct = solve_hjb(w, sigma=1.0, gamma=0.95, tol=1e-12, linear_solver="direct")
    for sol in (got, old):
        np.testing.assert_allclose(sol.value, direct.value, rtol=0, atol=1e-9)


def test_shallow_far_field_keeps_relative_tolerances(evaluation_records):
    seen = evaluation_records
    w = mapgen.open_room(300, walls=3, seed=0)  # at γ = 0.99: 0.003 % of the nodes below 1e-5
    got = solve_hjb(w, sigma=1.0, gamma=0.99, tol=TOL)
    assert got.converged
    fine = _fine(seen, w)
    assert len(fine) == got.iterations
    assert [t for t, _ in fine] == pytest.approx(
        [_relative(got.residuals, k)[0] for k in range(len(fine))], rel=1e-12)


def test_single_level_solves_keep_relative_tolerances(evaluation_records):
    seen = evaluation_records
    w = mapgen.open_room(300, walls=3, seed=0)
    got = solve_hjb(w, sigma=1.0, gamma=0.95, tol=TOL, multilevel=False)
    assert got.converged
    fine = _fine(seen, w)
    assert [t for t, _ in fine] == pytest.approx(
        [_relative(got.residuals, k, cold=True)[0] for k in range(len(fine))], rel=1e-12)
