"""The coarse levels of a multilevel start above the coarsest are solved loosely where the far
field is shallow (multilevel.SHALLOW_COARSE_TOL, their evaluations capped at
multilevel.SHALLOW_LIN_CAP), to COARSE_TOL where it is deep; the coarsest (a cold start) always
to COARSE_TOL. The fine fixed point is the direct solver's either way."""

import numpy as np
import pytest

from hjbplan.experiments.paper_maze import paper_maze
from hjbplan.problems import mapgen
from hjbplan.solvers import hjb
from hjbplan.solvers import multilevel as ml
from hjbplan.solvers.hjb import solve_hjb

TOL = 1e-10


@pytest.fixture
def policy_iterations(monkeypatch):
    """(unknowns, tolerance, linear_cap passed, [linear tolerance of each evaluation]) of every
    policy iteration of the solves that follow, in order."""
    seen: list = []
    pi = hjb._policy_iteration
    evaluate = hjb._Problem.evaluate

    def spy(prob, U, **kw):
        seen.append((prob.st.m, kw["tol"], kw.get("linear_cap"), []))
        return pi(prob, U, **kw)

    def spy_evaluate(self, U, system, linear_solver, lin_tol, *args, **kw):
        seen[-1][3].append(lin_tol)
        return evaluate(self, U, system, linear_solver, lin_tol, *args, **kw)

    monkeypatch.setattr(hjb, "_policy_iteration", spy)
    monkeypatch.setattr(hjb._Problem, "evaluate", spy_evaluate)
    return seen


def _coarse(seen, world):
    """The coarse levels' tolerances, coarsest first (the fine solve is the last call)."""
    assert seen[-1][0] == int(np.count_nonzero(world.free))
    return [t for _, t, _, _ in seen[:-1]]


@pytest.mark.parametrize("sigma", [0.5, 2.0])
def test_a_shallow_far_field_solves_the_coarse_levels_loosely(policy_iterations, sigma):
    seen = policy_iterations
    w = mapgen.scaled(paper_maze(), 4)  # 240², ~51,000 free nodes: multilevel by default
    got = solve_hjb(w, sigma=sigma, gamma=0.99, tol=TOL)
    assert got.converged and got.residuals[-1] <= TOL
    coarse = _coarse(seen, w)
    assert len(coarse) >= 2
    assert coarse[0] == ml.COARSE_TOL  # the coarsest: a cold start
    assert coarse[1:] == [ml.SHALLOW_COARSE_TOL] * (len(coarse) - 1)
    assert ml.SHALLOW_COARSE_TOL > ml.COARSE_TOL
    direct = solve_hjb(w, sigma=sigma, gamma=0.99, tol=1e-12, linear_solver="direct",
                       multilevel=False)
    np.testing.assert_allclose(got.value, direct.value, rtol=0, atol=1e-9)


def test_a_deep_far_field_keeps_the_coarse_tolerance(policy_iterations):
    seen = policy_iterations
    # γ = 0.95 on a 300² room: ~40 % of the free nodes with 1e-9 < |J| < 1e-5 (deep)
    w = mapgen.open_room(300, walls=3, seed=0)
    got = solve_hjb(w, sigma=1.0, gamma=0.95, tol=TOL)
    assert got.converged
    coarse = _coarse(seen, w)
    assert len(coarse) >= 2 and coarse == [ml.COARSE_TOL] * len(coarse)


def test_the_shallow_levels_evaluations_are_capped_loosely_and_the_answer_is_the_same(
        policy_iterations):
    """The shallow levels' evaluations take the factor rule up to SHALLOW_LIN_CAP (not
    LIN_TOL_CAP): the first evaluation of each, from a prolonged start with a residual of ~1e-2,
    asks for more than 1e-6; the coarsest and the fine level keep their caps; the fine answer is
    the direct solver's."""
    seen = policy_iterations
    w = mapgen.scaled(paper_maze(), 4)  # 240²: a shallow 11,480-node level above the coarsest
    got = solve_hjb(w, sigma=0.5, gamma=0.99, tol=TOL)
    assert got.converged and got.residuals[-1] <= TOL
    assert seen[-1][0] == int(np.count_nonzero(w.free))
    coarsest, *shallow, fine = seen
    assert coarsest[2] is None and fine[2] is None
    assert all(t <= hjb.LIN_TOL_CAP_SLOW for t in coarsest[3] + fine[3])  # their own caps
    assert fine[3][0] <= hjb.LIN_TOL_CAP  # a multilevel start is not a cold one
    assert len(shallow) >= 1
    assert ml.SHALLOW_LIN_CAP > hjb.LIN_TOL_CAP
    for _, _, cap, tols in shallow:
        assert cap == ml.SHALLOW_LIN_CAP
        assert tols and all(t <= ml.SHALLOW_LIN_CAP for t in tols)
        assert tols[0] > hjb.LIN_TOL_CAP  # looser than the cap it replaces
    direct = solve_hjb(w, sigma=0.5, gamma=0.99, tol=1e-12, linear_solver="direct",
                       multilevel=False)
    np.testing.assert_allclose(got.value, direct.value, rtol=0, atol=1e-9)
