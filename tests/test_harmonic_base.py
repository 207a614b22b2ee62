"""``formulation="auto"`` at moderate σ on the Laplace-preconditioned path: the standard form on a
harmonic base Φ̃ solved only to ``hjb.HARMONIC_BASE_TOL`` (its equation keeps Φ̃'s Laplacian), with
the same fixed point as the deviation form and a sparse direct solve; and the gate that keeps the
deviation form where the standard form's round-off would come near ``tol``."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from hjbplan.experiments.paper_maze import paper_maze  # noqa: E402
from hjbplan.problems import mapgen  # noqa: E402
from hjbplan.solvers import hjb, linalg  # noqa: E402
from hjbplan.solvers.harmonic import solve_harmonic  # noqa: E402
from hjbplan.solvers.hjb import bellman_residual, solve_hjb  # noqa: E402


@pytest.fixture(scope="module")
def maze():
    w = mapgen.scaled(paper_maze(), 3)  # 180², ~24,000 free nodes: above the direct limit
    assert w.free.sum() > linalg.DIRECT_LIMIT
    return w


@pytest.fixture
def potential_tols(monkeypatch):
    """The tolerances of the Laplace solves made for Φ (deviation) or Φ̃ (harmonic base)."""
    seen: list[float] = []
    real = hjb.linear_potential

    def spy(world, st, *, tol, **kw):
        seen.append(tol)
        return real(world, st, tol=tol, **kw)

    monkeypatch.setattr(hjb, "linear_potential", spy)
    return seen


@pytest.mark.parametrize("control", ["paper", "exact"])
def test_the_harmonic_base_keeps_the_fixed_point(maze, potential_tols, control):
    got = solve_hjb(maze, sigma=50.0, gamma=0.99, control=control)
    # taken: one loose Laplace solve, no deviation field, the Laplace-preconditioned evaluations
    assert potential_tols == [hjb.HARMONIC_BASE_TOL]
    assert got.deviation is None and got.linear_solver == "bicgstab+laplace-mg"
    assert got.converged and got.residuals[-1] <= 1e-10
    assert bellman_residual(got) <= 1e-10
    potential_tols.clear()
    dev = solve_hjb(maze, sigma=50.0, gamma=0.99, control=control, formulation="deviation")
    assert potential_tols == [1e-12] and dev.deviation is not None
    ref = solve_hjb(maze, sigma=50.0, gamma=0.99, control=control, linear_solver="direct",
                    formulation="deviation", tol=1e-12)
    # the scaled residual 1e-10 bounds |J − J*| by ~tol × the horizon 1/(1 − γ) / (N/δ)
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-9)
    np.testing.assert_allclose(dev.value, ref.value, rtol=0, atol=1e-9)
    # the base is a start, not a definition: a Φ̃ of 1e-3 gives the same answer
    hjb_tol = hjb.HARMONIC_BASE_TOL
    try:
        hjb.HARMONIC_BASE_TOL = 1e-3
        rough = solve_hjb(maze, sigma=50.0, gamma=0.99, control=control)
    finally:
        hjb.HARMONIC_BASE_TOL = hjb_tol
    assert rough.converged
    np.testing.assert_allclose(rough.value, ref.value, rtol=0, atol=1e-9)


def test_the_gate_keeps_the_deviation_form(maze, potential_tols):
    # tol within HARMONIC_BASE_ROUNDOFF·σ²/δ of the floor, large σ, a given Φ, the direct solver,
    # value iteration's path, an explicit formulation: each keeps the form it had
    cases = [
        dict(sigma=50.0, tol=1e-11),  # 2.5e-11 > 1e-11
        dict(sigma=1e6, tol=1e-10),
        dict(sigma=50.0, linear_solver="direct"),
        dict(sigma=5.0, multilevel=False),  # σ² < LAPLACE_SIGMA2·δ: no Laplace path
    ]
    for kw in cases:
        potential_tols.clear()
        sol = solve_hjb(maze, gamma=0.99, **kw)
        assert sol.converged and sol.deviation is not None, kw
        assert potential_tols == [1e-12], kw
    phi = solve_harmonic(maze, tol=1e-12)
    potential_tols.clear()
    sol = solve_hjb(maze, sigma=50.0, gamma=0.99, harmonic=phi)
    assert sol.deviation is not None and potential_tols == []
    sol = solve_hjb(maze, sigma=50.0, gamma=0.99, formulation="standard")
    assert sol.deviation is None and potential_tols == []  # the zero base, as asked
    # just inside the gate: σ = 100 at tol = HARMONIC_BASE_ROUNDOFF·σ²/δ = 1e-10
    sol = solve_hjb(maze, sigma=100.0, gamma=0.99, tol=hjb.HARMONIC_BASE_ROUNDOFF * 100.0**2)
    assert sol.deviation is None and potential_tols == [hjb.HARMONIC_BASE_TOL]
    assert sol.converged


def test_a_warm_start_on_the_harmonic_base(maze):
    # initial= is J: on the base it becomes U = J − Φ̃, and the solve ends where a cold one does
    cold = solve_hjb(maze, sigma=50.0, gamma=0.99)
    warm = solve_hjb(maze, sigma=50.0, gamma=0.99, initial=cold.value)
    assert warm.deviation is None and warm.converged
    assert warm.iterations <= 1
    np.testing.assert_allclose(warm.value, cold.value, rtol=0, atol=1e-10)


def test_a_failure_names_the_deviation_form(maze):
    from hjbplan.result import ConvergenceError

    with pytest.raises(ConvergenceError, match="formulation='deviation' has none"):
        solve_hjb(maze, sigma=50.0, gamma=0.99, max_iter=1)
    with pytest.raises(ConvergenceError) as err:  # the deviation form itself: no such hint
        solve_hjb(maze, sigma=50.0, gamma=0.99, max_iter=1, formulation="deviation")
    assert "harmonic base" not in str(err.value)


def test_the_base_is_solved_by_cg_and_phi_by_conjugate_residuals(maze, monkeypatch):
    """The loose harmonic base is only a start: its Laplace solve minimises the energy norm of
    the error (flexible CG); the deviation form's Φ, a definition solved to 1e-12, the residual
    (conjugate residuals). Both reach the same fixed point (the test above)."""
    calls: list[tuple[float, str]] = []
    real = hjb.linear_potential

    def spy(world, st, *, tol, **kw):
        x, info = real(world, st, tol=tol, **kw)
        calls.append((tol, info.method))
        return x, info

    monkeypatch.setattr(hjb, "linear_potential", spy)
    solve_hjb(maze, sigma=50.0, gamma=0.99)
    solve_hjb(maze, sigma=50.0, gamma=0.99, formulation="deviation")
    assert calls == [(hjb.HARMONIC_BASE_TOL, "cg+mg"), (1e-12, "cr+mg")]


def test_the_base_is_the_screened_laplacian_on_its_red_black_grid(maze, monkeypatch):
    """The base carries the discount: its system is the unit Laplacian with the diagonal shifted by
    ``hjb.base_shift`` (the chain's rows without the advective weights), solved on the red–black
    grid form like Φ (its hierarchy, the shift included, then preconditions the evaluations). It
    lies closer to J than Φ does, and the solve needs fewer evaluations from it (γ = 0.9: the
    screening length √(σ²/2λ) ≈ 109 cells is within this 180² map)."""
    import math

    import scipy.sparse.linalg as spla

    from hjbplan.solvers import harmonic
    from hjbplan.stencil import build_stencil

    calls = []
    real = hjb.linear_potential

    def spy(world, st, *, tol, **kw):
        x, info = real(world, st, tol=tol, **kw)
        calls.append((kw.get("shift", 0.0), x, info))
        return x, info

    monkeypatch.setattr(hjb, "linear_potential", spy)
    kw = dict(sigma=50.0, gamma=0.9)
    got = solve_hjb(maze, **kw)
    (shift, base, info), = calls
    lam = -math.log(0.9)
    assert shift == hjb.base_shift(50.0, lam, 1.0, 2)
    assert shift == pytest.approx(4 * math.expm1(lam / (2 * 50.0**2)), rel=1e-15) and shift > 0
    assert info.hierarchy.grid_form is not None  # the red–black path, not the stencil form
    st = build_stencil(maze)
    diag, W, rhs, _ = harmonic._system(maze, st)
    A = linalg.stencil_csr(diag + shift, W, st.col)
    assert np.linalg.norm(rhs - A @ base) <= hjb.HARMONIC_BASE_TOL * np.linalg.norm(rhs)
    exact = spla.spsolve(A.tocsc(), rhs)
    phi = solve_harmonic(maze, tol=1e-12).value.ravel()[st.free_flat]
    J = got.value.ravel()[st.free_flat]
    assert np.linalg.norm(J - exact) < 0.25 * np.linalg.norm(J - phi)
    monkeypatch.setattr(hjb, "base_shift", lambda *a: 0.0)  # the unscreened base Φ̃ of round 22
    old = solve_hjb(maze, **kw)
    assert got.converged and old.converged and got.iterations < old.iterations
    np.testing.assert_allclose(got.value, old.value, rtol=0, atol=1e-9)
