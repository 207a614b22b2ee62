"""Policy evaluations at large σ preconditioned by the Laplace system's multigrid
(hjbplan.solvers.multigrid.LaplacePreconditioner, hjb.LAPLACE_SIGMA2): the same answers as a
sparse direct solve, and a hand-over to the operator's own hierarchy when it does not finish."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from hjbplan.experiments.paper_maze import paper_maze  # noqa: E402
from hjbplan.problems import mapgen  # noqa: E402
from hjbplan.solvers import hjb, linalg  # noqa: E402
from hjbplan.solvers import multigrid as mg  # noqa: E402
from hjbplan.solvers.harmonic import solve_harmonic  # noqa: E402
from hjbplan.solvers.hjb import bellman_residual, solve_hjb  # noqa: E402
from hjbplan.solvers.multigrid import grid as mg_grid  # noqa: E402
from hjbplan.solvers.multigrid import solve as mg_solve  # noqa: E402
from tests.test_multigrid import check_against_direct, hjb_system, laplace_system, thin_wall_mask  # noqa: E402


@pytest.mark.parametrize("sigma", [10.0, 50.0, 1e6])
@pytest.mark.parametrize("shape", [(70, 64), (14, 12, 10)])
def test_preconditioned_solve_matches_the_direct_solver(sigma, shape):
    free = thin_wall_mask(shape, np.random.default_rng(3))
    diag, W, col, rhs = hjb_system(free, sigma)
    Ld, LW, _, _ = laplace_system(free)
    prec = mg.LaplacePreconditioner(shape, free, Ld, LW, col)
    # 2-D: the red–black grid form of the unit Laplacian; 3-D: the stencil-form fine level
    assert isinstance(prec.fine, mg_grid.RedBlackFine) == (len(shape) == 2)
    x, info = check_against_direct(shape, free, diag, W, col, rhs, symmetric=False,
                                   preconditioner=prec)
    assert info.method == "bicgstab+laplace-mg"
    assert info.iterations <= mg_solve.LAPLACE_MAX_ITER


def test_an_unfinished_preconditioned_solve_hands_over(monkeypatch):
    shape = (70, 64)
    free = thin_wall_mask(shape, np.random.default_rng(4))
    diag, W, col, rhs = hjb_system(free, 0.3)  # advection-dominated: far from the Laplacian
    Ld, LW, _, _ = laplace_system(free)
    prec = mg.LaplacePreconditioner(shape, free, Ld, LW, col)
    monkeypatch.setattr(mg_solve, "LAPLACE_MAX_ITER", 1)
    x, info = check_against_direct(shape, free, diag, W, col, rhs, symmetric=False,
                                   preconditioner=prec)
    assert info.method != "bicgstab+laplace-mg"
    # the one Laplace-preconditioned iteration is counted and its two residuals lead the
    # history (then the hierarchy's solve: its starting residual and one per iteration)
    assert info.residuals[0] == pytest.approx(1.0)  # from x = 0
    assert info.iterations == len(info.residuals) - 2 >= 3


def test_a_solve_stalled_at_round_off_is_not_handed_over():
    # below the attainable accuracy the Laplace-preconditioned solve stagnates near round-off:
    # returned as it is (no hierarchy of the operator built), not handed over
    shape = (70, 64)
    free = thin_wall_mask(shape, np.random.default_rng(6))
    diag, W, col, rhs = hjb_system(free, 50.0)
    Ld, LW, _, _ = laplace_system(free)
    prec = mg.LaplacePreconditioner(shape, free, Ld, LW, col)
    x, info = mg.solve_stencil(shape, free, diag, W, col, rhs, tol=1e-17, symmetric=False,
                               preconditioner=prec, throw=False)
    assert info.method == "bicgstab+laplace-mg" and info.hierarchy is None
    assert info.status.name == "STAGNATED" and info.iterations < mg_solve.LAPLACE_MAX_ITER
    assert info.residual <= 1e-13


def test_a_preconditioner_of_another_size_is_refused():
    free = thin_wall_mask((40, 40), np.random.default_rng(5))
    diag, W, col, rhs = hjb_system(free, 50.0)
    other = free.copy()
    other[np.argwhere(free)[0][0], np.argwhere(free)[0][1]] = False
    oc = laplace_system(other)
    prec = mg.LaplacePreconditioner(other.shape, other, oc[0], oc[1], oc[2])
    with pytest.raises(ValueError, match="preconditioner was built for"):
        mg.solve_stencil(free.shape, free, diag, W, col, rhs, symmetric=False, preconditioner=prec)


@pytest.fixture(scope="module")
def maze():
    w = mapgen.scaled(paper_maze(), 3)  # 180², ~24,000 free nodes: above the direct limit
    assert w.free.sum() > linalg.DIRECT_LIMIT
    return w


@pytest.mark.parametrize("sigma, control", [(50.0, "paper"), (50.0, "exact"), (1e6, "paper")])
def test_solve_hjb_takes_it_and_keeps_its_answer(maze, sigma, control):
    ref = solve_hjb(maze, sigma=sigma, gamma=0.99, control=control, linear_solver="direct",
                    tol=1e-11)
    got = solve_hjb(maze, sigma=sigma, gamma=0.99, control=control, tol=1e-11)
    assert got.linear_solver == "bicgstab+laplace-mg"
    assert got.converged and bellman_residual(got) <= 1e-11
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.deviation, ref.deviation, rtol=0,
                               atol=1e-9 * np.max(np.abs(ref.deviation)))


def test_below_the_threshold_and_with_a_given_potential(maze):
    low = np.sqrt(0.5 * hjb.LAPLACE_SIGMA2 * maze.spacing)
    assert solve_hjb(maze, sigma=low, gamma=0.99).linear_solver == "bicgstab+mg"
    # a Φ handed in: no hierarchy comes with it, so the preconditioner builds its own
    phi = solve_harmonic(maze, tol=1e-12).value
    ref = solve_hjb(maze, sigma=50.0, gamma=0.99, linear_solver="direct", tol=1e-11)
    got = solve_hjb(maze, sigma=50.0, gamma=0.99, harmonic=phi, tol=1e-11)
    assert got.linear_solver == "bicgstab+laplace-mg"
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)
