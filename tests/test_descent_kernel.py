"""The compiled 2-D descent kernel against its reference, the vectorised NumPy loop: the same
rules on one path at a time must give the same outcomes, lengths and points (to round-off)."""

from __future__ import annotations

import numpy as np
import pytest

from hjbplan.paths import Outcome, descend
from hjbplan.problems.mapgen import long_maze, random_map
from hjbplan.solvers.harmonic import solve_harmonic
from hjbplan.solvers.hjb import solve_hjb
from hjbplan.world import World

pytest.importorskip("numba")


def _same(a, b, tol=1e-9):
    assert a.labels == b.labels
    np.testing.assert_allclose(a.length, b.length, rtol=0, atol=tol)
    np.testing.assert_array_equal(a.policy_steps, b.policy_steps)
    for p, q in zip(a.points, b.points, strict=True):
        assert p.shape == q.shape
        np.testing.assert_allclose(p, q, rtol=0, atol=tol)


def _starts(w, every):
    return w.to_world(np.argwhere(w.free)[::every].astype(float) + 0.3)


@pytest.mark.parametrize("integrator", ["rk2", "rk4", "euler"])
@pytest.mark.parametrize("seed", [0, 1])
def test_kernel_matches_numpy_on_random_maps(integrator, seed):
    w = random_map(24, 0.3, seed)
    sol = solve_hjb(w, sigma=0.0, gamma=0.95)
    s = _starts(w, 7)
    a = descend(sol, s, integrator=integrator, engine="numpy")
    b = descend(sol, s, integrator=integrator, engine="numba")
    _same(a, b)
    if integrator != "euler":  # Euler has no face sliding: it zig-zags and stalls in valleys
        assert a.reached.mean() > 0.9


@pytest.mark.parametrize("sigma", [0.5, 5.0])
def test_kernel_matches_numpy_at_positive_sigma_with_stalls(sigma):
    w = long_maze(25, corridor_width=3, seed=2)
    sol = solve_hjb(w, sigma=sigma, gamma=0.95)
    s = _starts(w, 5)
    _same(descend(sol, s, engine="numpy"), descend(sol, s, engine="numba"))  # −log G: arrives
    # J itself has local minima in the dead ends at σ > 0: the stalls on them agree too
    a, b = descend(sol, s, field="value", engine="numpy"), descend(sol, s, field="value", engine="numba")
    assert Outcome.STALLED in a.outcome
    _same(a, b)


@pytest.mark.parametrize("direction", ["policy", "gradient"])
def test_kernel_matches_numpy_for_harmonic_and_each_direction(direction):
    w = long_maze(25, corridor_width=2, seed=3)
    sol = solve_harmonic(w)
    s = _starts(w, 6)
    _same(descend(sol, s, direction=direction, engine="numpy"),
          descend(sol, s, direction=direction, engine="numba"))


def test_kernel_matches_numpy_on_a_periodic_array_field():
    n = 20
    ob = np.zeros((n, n), bool)
    ob[5:15, 8] = True
    goal = np.zeros((n, n), bool)
    goal[10, 2] = True
    w = World(ob, goal, periodic=(False, True))
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    dx = np.minimum(np.abs(xx - 2), n - np.abs(xx - 2))  # distance around the periodic axis
    J = -(0.9 ** np.hypot(dx, yy - 10))
    J[ob] = 1.0
    s = _starts(w, 9)
    a = descend(J, s, world=w, engine="numpy", step=0.4)
    b = descend(J, s, world=w, engine="numba", step=0.4)
    _same(a, b)
    assert a.reached.sum() >= len(s) // 2


def test_engine_option_is_checked():
    w = random_map(12, 0.2, 0)
    with pytest.raises(ValueError, match="engine must be"):
        descend(np.zeros(w.shape), [[1.0, 1.0]], world=w, engine="fortran")
