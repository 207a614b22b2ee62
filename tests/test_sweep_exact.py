"""The pieces of the exact rule's 2-D angle search (hjbplan.chain._sweep) against naive references
written here: the Taylor-polynomial expm1, the division-free stationarity polynomial ψ̂ and its
derivative, the per-angle scan constants, and the one-step Newton with the corrected minimum.

(The search as a whole is compared with a dense scan over θ in tests/test_sweep2d.py.)
"""

import math

import numpy as np
import pytest

from hjbplan.chain import _sweep

pytestmark = pytest.mark.skipif(not _sweep.AVAILABLE, reason="numba not installed")


def _objective(theta, dc1, dc2, L, J0, sig2, lam, dl, c):
    """BJ − J for u = (cos θ, sin θ) towards the lower neighbours (eq. 8 in difference form)."""
    ct, st = np.cos(theta), np.sin(theta)
    N = 2.0 * sig2 + dl * (ct + st)
    tau = dl * dl / N
    return c * tau + np.expm1(-lam * tau) * J0 + np.exp(-lam * tau) * (L + dl * (dc1 * ct + dc2 * st)) / N


def _dobjective(theta, dc1, dc2, L, J0, sig2, lam, dl, c):
    """dG/dθ of :func:`_objective` by the chain rule, written out."""
    ct, st = math.cos(theta), math.sin(theta)
    N = 2.0 * sig2 + dl * (ct + st)
    Nt = dl * (ct - st)
    tau = dl * dl / N
    taut = -dl * dl * Nt / (N * N)
    E = math.exp(-lam * tau)
    Q = L + dl * (dc1 * ct + dc2 * st)
    Qt = dl * (dc2 * ct - dc1 * st)
    return c * taut - lam * taut * E * J0 + E * (-lam * taut * Q / N + Qt / N - Q * Nt / (N * N))


def _cases(rng, k, c0=True):
    out = []
    for _ in range(k):
        lu = lambda a, b: 10 ** rng.uniform(a, b)  # noqa: E731
        d = rng.normal(size=4) * lu(-3, 0)
        a = np.minimum(d[0::2], d[1::2])
        sig2 = lu(-2, 1)
        c = 0.0 if c0 else lu(-3, 0)
        out.append((float(a.min()), float(a.max()), 0.5 * sig2 * float(d.sum()),
                    float(rng.normal()), sig2, lu(-3, 0), lu(-1, 0.3), c))
    return out


def test_expm1_polynomial_matches_the_library_to_2_ulp():
    x = np.concatenate([np.linspace(-0.07, 0.07, 20001), -np.logspace(-12, -1, 500),
                        np.logspace(-12, -1, 500), [0.0, 0.0625, -0.0625]])
    for v in x:
        ref = math.expm1(v)
        assert abs(_sweep._expm1(v) - ref) <= 2 * np.spacing(abs(ref)) + 0.0, v


def test_psi_polynomial_is_q_D2_times_the_scaled_derivative_of_G():
    """ψ̂(t) = q·D²·ψ with G_θ = δ·M·E·ψ (G_θ by central differences of the naive objective), and
    dψ̂/dt by central differences of ψ̂ itself."""
    rng = np.random.default_rng(3)
    for args in _cases(rng, 200):
        dc1, dc2, L, J0, sig2, lam, dl, c = args
        t = rng.uniform(0.0, math.tan(math.pi / 8))
        th = 2.0 * math.atan(t)
        h = 1e-5
        Gth = (_objective(th + h, *args) - _objective(th - h, *args)) / (2 * h)
        q = 1.0 + t * t
        D = 2.0 * sig2 * q + dl * (1.0 - t * t + 2.0 * t)
        M = q / D
        E = math.exp(-lam * dl * dl * M)
        want = q * D * D * Gth / (dl * M * E)
        F, Ft = _sweep._psi2t(t, dc1, dc2, L, J0, sig2, lam * dl * dl, dl)
        scale = q * D * D * (abs(dc1) + abs(dc2) + abs(L) + lam * dl * dl * abs(J0)) * (1 + dl)
        assert F == pytest.approx(want, abs=1e-7 * scale)
        g = 1e-6
        Fp = _sweep._psi2t(t + g, dc1, dc2, L, J0, sig2, lam * dl * dl, dl)[0]
        Fm = _sweep._psi2t(t - g, dc1, dc2, L, J0, sig2, lam * dl * dl, dl)[0]
        assert Ft == pytest.approx((Fp - Fm) / (2 * g), abs=1e-6 * scale)


@pytest.mark.parametrize("c0", [True, False])
def test_scan_rows_give_psi_and_its_derivative_at_the_scan_angles(c0):
    """_scan_psi / _scan_dpsi from the per-angle rows equal _psi2 (the general form) there."""
    rng = np.random.default_rng(5)
    for args in _cases(rng, 100, c0):
        dc1, dc2, L, J0, sig2, lam, dl, c = args
        tab = _sweep._scan_table(sig2, lam, dl, c > 0.0)
        nK = -(lam * dl * dl) * J0
        for j in range(5):
            th = j * math.pi / 16
            p, dp = _sweep._psi2(math.cos(th), math.sin(th), *args)
            scale = (abs(dc1) + abs(dc2) + abs(L) + abs(nK)) * (1.0 + dl) + c * dl * dl * 3
            assert _sweep._scan_psi(tab[j], dc1, dc2, L, nK, dl, c) == pytest.approx(p, abs=1e-13 * scale)
            assert _sweep._scan_dpsi(tab[j], dc1, dc2, L, nK, dl, c) == pytest.approx(dp, abs=1e-13 * scale)


def test_newton_g_gives_the_root_and_the_minimum_there():
    """From a start near the minimiser: one step lands on the root of G_θ (to the accuracy of a
    Newton step; the root also by bisection on the naive dG/dθ), and the corrected G equals G
    at the root evaluated directly (to round-off); a start too far for the correction is
    refused (ok False)."""
    rng = np.random.default_rng(11)
    n_ok = 0
    for args in _cases(rng, 300):
        dc1, dc2, L, J0, sig2, lam, dl, c = args
        th = np.linspace(0.0, math.pi / 4, 4001)
        G = _objective(th, *args)
        j = int(np.argmin(G))
        if j in (0, th.size - 1) or not (G[j] < G[j - 1] and G[j] < G[j + 1]):
            continue
        # the root by bisection on the sign of the naive derivative
        lo, hi = th[j - 1], th[j + 1]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if _dobjective(mid, *args) > 0.0:
                hi = mid
            else:
                lo = mid
        ts = math.tan(0.25 * (lo + hi))
        Gs = _objective(0.5 * (lo + hi), *args)
        scale = abs(J0) + abs(L) + dl * (abs(dc1) + abs(dc2))
        a, b = math.tan(th[j - 1] / 2), math.tan(th[j + 1] / 2)
        t0 = ts + rng.uniform(-3e-6, 3e-6)
        t, Gt, ok = _sweep._newton_g(t0, a, b, dc1, dc2, L, J0, sig2, lam, dl)
        if ok:
            n_ok += 1
            assert abs(t - ts) < 1e-9
            F, Ft = _sweep._psi2t(t, dc1, dc2, L, J0, sig2, lam * dl * dl, dl)
            assert abs(F) <= 1e-10 * Ft  # the distance to the root of ψ̂ by the next step
            Gd = _objective(2.0 * math.atan(t), *args)
            assert Gt == pytest.approx(Gd, abs=2e-15 * scale)
            assert Gt <= Gs + 2e-15 * scale
        t, Gt, ok = _sweep._newton_g(ts + 0.05 * (b - a) + 1e-4, a, b, dc1, dc2, L, J0, sig2, lam, dl)
        assert not ok
    assert n_ok > 100
