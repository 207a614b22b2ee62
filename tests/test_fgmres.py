"""Flexible GMRES in the multigrid solver (hjbplan.solvers.multigrid.cycle.fgmres) and the
nonsymmetric path's rescue: a BiCGStab that diverged, or stalled far above its tolerance, hands over
to FGMRES."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from hjbplan.result import Status
from hjbplan.solvers import linalg
from hjbplan.solvers import multigrid as mg
from hjbplan.solvers.multigrid import cycle, hierarchy, setup_hierarchy, solve_stencil
from tests.test_multigrid import hjb_system, naive_csr, thin_wall_mask

pytestmark = pytest.mark.skipif(not mg.numba_available(), reason="the multigrid cycle needs numba")


def _system(sigma, n=96, seed=3):
    rng = np.random.default_rng(seed)
    free = thin_wall_mask((n, n), rng, n_walls=n // 6)
    diag, W, col, rhs = hjb_system(free, sigma, rng=rng, gamma=0.99)
    return free, diag, W, col, rhs


def _fgmres(free, diag, W, col, rhs, tol, x=None):
    K = linalg.kernels()
    h = setup_hierarchy(free.shape, free, diag, W, col, symmetric=False)
    assert h.levels  # a real multigrid cycle as the preconditioner, not a single LU
    fine = (diag, W, hierarchy.compact_col(col, h), 1.0 / diag)
    x = np.zeros(diag.size) if x is None else x
    res: list[float] = []
    bnorm = float(np.linalg.norm(rhs))
    status, it = cycle.fgmres(K, lambda r, z, y: cycle.precondition(K, h, fine, r, z, y), fine,
                              rhs, x, tol, 200, bnorm, res)
    return x, status, it, res


@pytest.mark.parametrize("sigma", [0.5, 3.0])
def test_fgmres_reaches_the_direct_solution(sigma):
    free, diag, W, col, rhs = _system(sigma)
    A = naive_csr(diag, W, col)
    ref = spla.spsolve(A.tocsc(), rhs)
    x, status, it, res = _fgmres(free, diag, W, col, rhs, 1e-12)
    assert status is Status.CONVERGED and it > 1
    assert np.linalg.norm(rhs - A @ x) <= 1e-12 * np.linalg.norm(rhs)
    assert np.max(np.abs(x - ref)) <= 1e-10 * max(1.0, np.max(np.abs(ref)))
    # GMRES minimises the residual over a growing space: its estimates never rise (the true
    # residual after a restart matches the estimate to round-off)
    assert all(b <= a * (1 + 1e-4) for a, b in zip(res, res[1:], strict=False))
    # the last entry is the recomputed residual, which the estimate matches
    assert res[-1] == pytest.approx(np.linalg.norm(rhs - A @ x) / np.linalg.norm(rhs), rel=1e-6)


def test_restarted_fgmres_reaches_the_same_solution(monkeypatch):
    free, diag, W, col, rhs = _system(1.0)
    full, status, it_full, _ = _fgmres(free, diag, W, col, rhs, 1e-12)
    assert status is Status.CONVERGED
    monkeypatch.setattr(cycle, "FGMRES_BYTES", 0)
    monkeypatch.setattr(cycle, "FGMRES_MIN_K", 2)  # restarts after every second application
    short, status, it, res = _fgmres(free, diag, W, col, rhs, 1e-12)
    assert status is Status.CONVERGED and it > it_full // 2 and it >= 4
    np.testing.assert_allclose(short, full, rtol=0, atol=1e-9 * np.max(np.abs(full)))


def test_a_converged_start_costs_nothing():
    free, diag, W, col, rhs = _system(1.0)
    x, *_ = _fgmres(free, diag, W, col, rhs, 1e-12)
    again, status, it, res = _fgmres(free, diag, W, col, rhs, 1e-10, x=x.copy())
    assert status is Status.CONVERGED and it == 0 and len(res) == 1
    np.testing.assert_array_equal(again, x)


def _spiking_bicgstab(spike_calls, eps=1e-3):
    """BiCGStab on the σ = 1 system with a preconditioner that, on the given calls, makes
    r̂ · A p̂ small (shrunk 1/eps-fold): α large, a residual jump of roughly 1/eps from the
    lowest (eps = 1e-3: ~750×, below DIVERGENCE). r̂ is rhs on the third call (the second
    iteration's p̂); after a restart it is the residual, which the restarted iteration's first
    call receives as p."""
    free, diag, W, col, rhs = _system(1.0)
    A = naive_csr(diag, W, col)
    K = linalg.kernels()
    h = setup_hierarchy(free.shape, free, diag, W, col, symmetric=False)
    fine = (diag, W, hierarchy.compact_col(col, h), 1.0 / diag)
    e = np.random.default_rng(0).standard_normal(diag.size)
    calls = [0]

    def bad(r, z, y):
        calls[0] += 1
        cycle.precondition(K, h, fine, r, z)
        if calls[0] in spike_calls:
            hat = rhs if calls[0] == 3 else r
            z -= (1 - eps) * (hat @ (A @ z)) / (hat @ (A @ e)) * e
        return False

    res: list[float] = []
    x = np.zeros(diag.size)
    status, it = cycle.bicgstab(K, bad, fine, rhs, x, 1e-12, 100, float(np.linalg.norm(rhs)), res)
    return A, rhs, x, status, it, res


def test_bicgstab_stops_at_once_when_it_diverges():
    """A preconditioned direction nearly orthogonal to the shadow residual makes BiCGStab's step
    α huge (α = ρ / (r̂ · A p̂)): the residual jumps, and BiCGStab stops there."""
    # the second iteration's p̂: r̂ · A p̂ shrunk 10⁶-fold (r̂ = rhs)
    *_, status, it, res = _spiking_bicgstab({3}, eps=1e-6)
    assert status is Status.STAGNATED
    assert it == 2  # stopped at the jump, not STAGNATION_WINDOW iterations later
    assert res[-1] > cycle.DIVERGENCE * min(res)


def test_a_bicgstab_step_that_jumps_from_the_lowest_residual_is_undone(monkeypatch):
    # without the rule the second iteration's residual jumps 750× and BiCGStab needs two more
    # iterations to recover; with it the step is undone (the entry is the restored iterate's)
    # and the recurrence restarts from the lowest iterate
    with monkeypatch.context() as m:
        m.setattr(cycle, "SPIKE", np.inf)
        _, _, x0, status0, it0, res0 = _spiking_bicgstab({3})
    assert status0 is Status.CONVERGED and res0[2] > 100 * res0[1]
    assert res0[2] < cycle.DIVERGENCE * res0[1]  # a spike, not a divergence
    A, rhs, x, status, it, res = _spiking_bicgstab({3})
    assert status is Status.CONVERGED and it < it0
    assert res[2] == pytest.approx(res[1], rel=1e-8)  # the iterate before the step, restored
    assert all(b <= cycle.SPIKE * min(res[:k + 1]) for k, b in enumerate(res[1:]))
    ref = spla.spsolve(A.tocsc(), rhs)
    assert np.linalg.norm(rhs - A @ x) <= 1e-12 * np.linalg.norm(rhs)
    assert np.max(np.abs(x - ref)) <= 1e-10 * np.max(np.abs(ref))


def test_bicgstab_undoes_at_most_spike_restarts_steps():
    # a spike after every restart (each restart's first iteration calls the preconditioner
    # twice): the first SPIKE_RESTARTS are undone, the next one is left to BiCGStab itself
    spikes = {3 + 2 * k for k in range(cycle.SPIKE_RESTARTS + 1)}
    A, rhs, x, status, it, res = _spiking_bicgstab(spikes)
    restored = [k for k in range(2, len(res)) if res[k] == pytest.approx(res[k - 1], rel=1e-8)]
    assert restored == list(range(2, 2 + cycle.SPIKE_RESTARTS))
    jump = 2 + cycle.SPIKE_RESTARTS
    assert res[jump] > cycle.SPIKE * res[jump - 1]  # the fourth is not undone
    assert status is Status.CONVERGED
    assert np.linalg.norm(rhs - A @ x) <= 1e-12 * np.linalg.norm(rhs)


def test_a_bicgstab_that_stalled_near_its_tolerance_is_returned_as_it_is(monkeypatch):
    """No hand-over for a BiCGStab that stalled within RESCUE_FAR × its tolerance: policy
    iteration takes such an evaluation as progress."""
    from hjbplan.solvers.multigrid import solve as mg_solve

    free, diag, W, col, rhs = _system(3.0)
    real = cycle.bicgstab
    calls = []

    def near(K, precond, fine, b, x, tol, max_iter, bnorm, res, work=None):
        status, it = real(K, precond, fine, b, x, 10 * tol, max_iter, bnorm, res, work)
        assert status is Status.CONVERGED and tol < res[-1] <= 10 * tol
        return Status.STAGNATED, it

    monkeypatch.setattr(cycle, "bicgstab", near)
    monkeypatch.setattr(cycle, "fgmres", lambda *a, **k: calls.append(a))
    x, info = solve_stencil(free.shape, free, diag, W, col, rhs, tol=1e-11, symmetric=False,
                            throw=False)
    assert 10 < mg_solve.RESCUE_FAR
    assert not calls and info.method == "bicgstab+mg" and info.status is Status.STAGNATED


def test_a_bicgstab_that_stalled_far_above_its_tolerance_is_handed_to_fgmres(monkeypatch):
    free, diag, W, col, rhs = _system(3.0)
    A = naive_csr(diag, W, col)
    ref = spla.spsolve(A.tocsc(), rhs)
    real = cycle.bicgstab

    def far(K, precond, fine, b, x, tol, max_iter, bnorm, res, work=None):
        status, it = real(K, precond, fine, b, x, tol, 1, bnorm, res, work)  # one iteration only
        assert status is not Status.CONVERGED and res[-1] < res[0]
        return Status.STAGNATED, it

    monkeypatch.setattr(cycle, "bicgstab", far)
    x, info = solve_stencil(free.shape, free, diag, W, col, rhs, tol=1e-11, symmetric=False)
    assert info.method == "bicgstab+mg, then fgmres+mg" and info.converged
    assert np.linalg.norm(rhs - A @ x) <= 1e-11 * np.linalg.norm(rhs)
    assert np.max(np.abs(x - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref)))


def _wreck_bicgstab_and_spy_fgmres(monkeypatch, A):
    """BiCGStab replaced by one that wrecks its iterate (its residual then far above DIVERGENCE ×
    its start's); FGMRES spied on: the returned list gets the relative residual it starts from."""
    seen = []

    def ruins(K, precond, fine, b, x, tol, max_iter, bnorm, res, work=None):
        res.append(float(np.linalg.norm(b - A @ x)) / bnorm)
        x += 1e6  # a wrecked iterate
        res.append(float(np.linalg.norm(b - A @ x)) / bnorm)
        assert res[-1] > cycle.DIVERGENCE * res[0]
        return Status.STAGNATED, 1

    orig_fgmres = cycle.fgmres

    def spy(K, precond, fine, b, x, tol, max_iter, bnorm, res, work=None):
        seen.append(float(np.linalg.norm(b - A @ x)) / bnorm)
        return orig_fgmres(K, precond, fine, b, x, tol, max_iter, bnorm, res, work)

    monkeypatch.setattr(cycle, "bicgstab", ruins)
    monkeypatch.setattr(cycle, "fgmres", spy)
    return seen


def test_a_diverged_bicgstab_is_handed_to_fgmres_from_its_start(monkeypatch):
    """A BiCGStab whose residual rose above DIVERGENCE × its lowest, and ended worse than it
    began, leaves FGMRES its starting iterate; the answer is the direct solver's."""
    free, diag, W, col, rhs = _system(3.0)
    A = naive_csr(diag, W, col)
    ref = spla.spsolve(A.tocsc(), rhs)
    seen = _wreck_bicgstab_and_spy_fgmres(monkeypatch, A)
    x, info = solve_stencil(free.shape, free, diag, W, col, rhs, tol=1e-11, symmetric=False)
    assert seen == [pytest.approx(1.0)]  # from x = 0 (the start), not from the wrecked one
    assert info.converged and info.method == "bicgstab+mg, then fgmres+mg"
    assert info.iterations > 2
    assert np.linalg.norm(rhs - A @ x) <= 1e-11 * np.linalg.norm(rhs)
    assert np.max(np.abs(x - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref)))


def test_a_diverged_bicgstab_leaves_fgmres_the_given_initial(monkeypatch):
    """The same hand-over from a caller's ``initial`` (held as it was, not copied): FGMRES starts
    from that vector, and the caller's array is left untouched."""
    free, diag, W, col, rhs = _system(3.0)
    A = naive_csr(diag, W, col)
    ref = spla.spsolve(A.tocsc(), rhs)
    x_start = 0.5 * ref + 0.01
    given = x_start.copy()
    start_res = float(np.linalg.norm(rhs - A @ x_start)) / np.linalg.norm(rhs)
    seen = _wreck_bicgstab_and_spy_fgmres(monkeypatch, A)
    x, info = solve_stencil(free.shape, free, diag, W, col, rhs, initial=given, tol=1e-11,
                            symmetric=False)
    assert seen == [pytest.approx(start_res)]
    assert np.array_equal(given, x_start)
    assert info.converged and np.max(np.abs(x - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref)))
