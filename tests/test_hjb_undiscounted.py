"""γ = 1 without a running cost: time costs nothing, so a policy may keep the vehicle off the
walls for astronomically long, and its evaluation system is numerically singular (on the 128²
benchmark maze at σ = 0.5 the evaluations' J leaves [−1, 1], the range of the costs, up to −8.5
and 5.1 with a relative linear residual of 1e-14, and policy iteration wanders). The solve must
say so and name the remedy; a running cost or γ < 1 makes the same map converge."""

import pytest

from benchmarks.bench import build_world
from hjbplan.result import ConvergenceError
from hjbplan.solvers.hjb import solve_hjb


@pytest.fixture(scope="module")
def maze():
    return build_world("maze", 128)[0]


def test_the_error_names_the_undiscounted_cause_and_the_remedy(maze):
    with pytest.raises(ConvergenceError, match=r"gamma < 1 or a running_cost > 0"):
        solve_hjb(maze, sigma=0.5, gamma=1.0)


@pytest.mark.parametrize("kw", [dict(gamma=1.0, running_cost=0.1), dict(gamma=0.999)])
def test_a_running_cost_or_a_discount_converges_on_the_same_map(maze, kw):
    sol = solve_hjb(maze, sigma=0.5, **kw)
    assert sol.converged and sol.residuals[-1] <= 1e-10
