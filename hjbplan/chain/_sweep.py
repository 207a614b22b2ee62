"""Upwind-ordered Gauss–Seidel value-iteration sweeps (numba kernels; optional).

A sweep visits the free nodes in increasing order of the current J (from the goals outward, the
direction in which information flows at small σ) and replaces J(x) at each node by the Bellman
update of eq. (8) under the control rule, using the freshest neighbour values — a few local
iterations per node, so that the node's own value is consistent with its control. At σ = 0 the
scheme is causal and one sweep in this order is a Dijkstra-like ordered upwind solve; at small σ a
few sweeps move the basin boundaries across the whole map, which policy iteration alone does one
front per iteration. Policy iteration calls this between evaluations (``hjb.py``); the sweeps
never decide convergence, the Bellman residual does.

The arithmetic is the same as :mod:`hjbplan.chain.control` in scalar form (tests compare the
kernels with the vectorised update). Without numba, :data:`AVAILABLE` is False and callers skip
sweeps. The σ = 0 ordered pass is in :mod:`hjbplan.chain._ordered` (with a NumPy twin).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["AVAILABLE", "upwind_sweeps", "ordered_upwind", "improve_all"]

try:  # pragma: no cover - exercised when numba is installed
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover
    AVAILABLE = False

    def njit(*a, **k):
        def wrap(f):
            return f

        return wrap(a[0]) if a and callable(a[0]) else wrap


#: the coarse scan of control._exact_2d: 5 angles on [0, π/4] (cosines and sines precomputed)
_SCAN_T = np.linspace(0.0, 0.25 * np.pi, 5)
_SCAN_C = np.cos(_SCAN_T)
_SCAN_S = np.sin(_SCAN_T)


@njit(cache=True)
def _obj2cs(ct, st, dc1, dc2, L, J0, sig2, lam, dl, c):
    """The 2-D objective G = BJ − J for u = (cos θ, sin θ) = (ct, st) (as control._objective_2d)."""
    N = 2.0 * sig2 + dl * (ct + st)
    x = lam * dl * dl / N
    em1 = math.expm1(-x)
    q = L + dl * (dc1 * ct + dc2 * st)
    return c * dl * dl / N + em1 * J0 + (1.0 + em1) * q / N


@njit(cache=True)
def _obj2_d(theta, dc1, dc2, L, J0, sig2, lam, dl, c):
    """First and second θ-derivatives of the objective (as control._objective_2d)."""
    ct = math.cos(theta)
    st = math.sin(theta)
    N = 2.0 * sig2 + dl * (ct + st)
    iN = 1.0 / N
    mm = lam * dl * dl
    h = c * dl * dl
    E = math.exp(-mm * iN)
    qt = L + dl * (dc1 * ct + dc2 * st)
    Np = dl * (ct - st)
    Npp = -dl * (ct + st)
    qp = dl * (-dc1 * st + dc2 * ct)
    qpp = -dl * (dc1 * ct + dc2 * st)
    iN2 = iN * iN
    iN3 = iN2 * iN
    Pp = J0 * E * mm * iN2 - h * iN2
    Ppp = J0 * E * (mm * mm * iN2 * iN2 - 2.0 * mm * iN3) + 2.0 * h * iN3
    g1 = E * (mm * iN3 - iN2)
    g2 = E * (mm * mm * iN3 * iN2 - 4.0 * mm * iN2 * iN2 + 2.0 * iN3)
    g0 = E * iN
    F1 = Pp * Np + g1 * Np * qt + g0 * qp
    F2 = Ppp * Np * Np + Pp * Npp + g2 * Np * Np * qt + g1 * Npp * qt + 2.0 * g1 * Np * qp + g0 * qpp
    return F1, F2


@njit(cache=True)
def _exact_theta(dc1, dc2, L, J0, sig2, lam, dl, c, paper):
    """Minimise the 2-D objective over θ ∈ [0, π/4] (``dc1 <= dc2``): ``(cos θ, sin θ, G(θ))``.

    ``dc1, dc2`` are the lower differences per axis, ``L`` the diffusion term σ²/2·Σd; ``paper``
    adds the paper's direction as a candidate (it needs the differences to J(x) itself).

    The scalar twin of control._exact_2d: a 5-point scan, safeguarded Newton steps inside the
    best bracket, then the best of the Newton point, the scan's best and the paper's direction.
    """
    q4 = 0.25 * math.pi
    jb = 0
    fb = _obj2cs(_SCAN_C[0], _SCAN_S[0], dc1, dc2, L, J0, sig2, lam, dl, c)
    for j in range(1, 5):
        f = _obj2cs(_SCAN_C[j], _SCAN_S[j], dc1, dc2, L, J0, sig2, lam, dl, c)
        if f < fb:
            fb = f
            jb = j
    best = _SCAN_T[jb]
    h = _SCAN_T[1]
    lo = max(best - h, 0.0)
    hi = min(best + h, q4)
    t = best
    for _ in range(12):
        F1, F2 = _obj2_d(t, dc1, dc2, L, J0, sig2, lam, dl, c)
        if F1 > 0:
            hi = t
        else:
            lo = t
        tn = t - F1 / F2 if F2 > 0 else -1.0
        if not (lo <= tn <= hi):
            tn = 0.5 * (lo + hi)
            if hi - lo < 1e-15:
                t = tn
                break
        elif abs(tn - t) < 1e-9:  # a Newton step this small leaves an error below round-off
            t = tn
            break
        t = tn
    ct, st = math.cos(t), math.sin(t)
    ft = _obj2cs(ct, st, dc1, dc2, L, J0, sig2, lam, dl, c)
    if not ft <= fb:
        ct, st, ft = _SCAN_C[jb], _SCAN_S[jb], fb
    if paper and dc1 < 0.0:  # the paper's direction u ∝ (−dc1, max(−dc2, 0)); at dc1 >= 0 it is θ = 0,
        g2 = -dc2 if dc2 < 0.0 else 0.0  # never better than the scan's best
        gn = math.sqrt(dc1 * dc1 + g2 * g2)
        fp = _obj2cs(-dc1 / gn, g2 / gn, dc1, dc2, L, J0, sig2, lam, dl, c)
        if fp < ft:
            ct, st, ft = -dc1 / gn, g2 / gn, fp
    return ct, st, ft


@njit(cache=True)
def _exact_rho0(A, delta, lam, dl):
    """σ = 0, c = 0, A < 0: the exact rule's share ρ = sin θ/(cos θ + sin θ) ∈ [0, 1/2].

    In ρ the objective is ``G + J(x) = e^(−λδq(ρ)) (A + ρΔ)`` with ``q = √(1 − 2ρ + 2ρ²)``
    (τ = δq), A the lower neighbour's value and Δ ≥ 0 the other axis' excess. Where it is below
    zero, ``φ = λδq − log(−(A + ρΔ))`` is convex (q convex, log of an affine function concave),
    so the minimiser is unique and Newton's method on φ' finds it — no scan, no trigonometry.
    It is the minimiser that control._exact_2d brackets by its scan (tests compare the two).
    """
    if delta + lam * dl * A >= 0.0:
        return 0.0  # φ'(0) >= 0: the pure axis
    # start from the minimiser with A + ρΔ frozen at A: (1 − 2ρ)/q = κ = Δ/(λδ|A|) < 1
    kap = delta / (lam * dl * -A)
    rho = 0.5 * (1.0 - kap / math.sqrt(2.0 - kap * kap))
    lo = 0.0
    hi = 0.5
    for _ in range(60):
        P = A + rho * delta
        if not P < 0.0:
            hi = rho
            rho = 0.5 * (lo + hi)
            continue
        q2 = 1.0 - 2.0 * rho + 2.0 * rho * rho
        q = math.sqrt(q2)
        g = lam * dl * (2.0 * rho - 1.0) / q - delta / P
        if g > 0.0:
            hi = rho
        elif g < 0.0:
            lo = rho
        else:
            return rho
        h = lam * dl / (q2 * q) + (delta / P) ** 2
        rn = rho - g / h
        if abs(rn - rho) <= 1e-10 and lo <= rn <= hi:
            # quadratic convergence: the next step is below round-off. (Tested before the bracket:
            # a step that rounds to 0 lands on the end lo or hi just set to rho, and bisecting
            # from there cost ~30 more iterations on 7 % of the nodes of a maze.)
            return rn
        if not (lo < rn < hi):
            rn = 0.5 * (lo + hi)
            if hi - lo <= 1e-15:
                return rn
        rho = rn
    return rho


@njit(cache=True)
def _exact_theta0(lo, hi, lam, dl, c):
    """σ = 0: the exact rule's value min_θ c·τ + e^(−λτ)(lo·cos θ + hi·sin θ)/(cos θ + sin θ).

    The objective in absolute values (at σ = 0 it does not depend on J(x)): by
    :func:`_exact_rho0` where it applies (c = 0, lo < 0), else by :func:`_exact_theta` (the paper's
    direction needs J(x) and is not a candidate here).
    """
    if c == 0.0 and lo < 0.0:
        rho = _exact_rho0(lo, hi - lo, lam, dl)
        if rho == 0.0:
            return math.exp(-lam * dl) * lo  # the pure axis: the 1-D value
        q = math.sqrt(1.0 - 2.0 * rho + 2.0 * rho * rho)
        return math.exp(-lam * dl * q) * (lo + rho * (hi - lo))
    return _exact_theta(lo, hi, 0.0, 0.0, 0.0, lam, dl, c, False)[2]


@njit(cache=True)
def _node_update(d, s, J0, n, sig2, lam, dl, c, exact, a, sgn, uabs):
    """Control and BJ − J at one node from its differences ``d`` (2n) and diffusion sum ``s``.

    Scalar form of :func:`hjbplan.chain.control.improve`: writes the control magnitudes ``uabs`` (n,
    towards the lower neighbour of each axis) and their signs ``sgn``; returns ``(inc, N)``.
    """
    for i in range(n):
        if d[2 * i + 1] <= d[2 * i]:
            a[i] = d[2 * i + 1]
            sgn[i] = 1.0
        else:
            a[i] = d[2 * i]
            sgn[i] = -1.0
        uabs[i] = 0.0
    L = 0.5 * sig2 * s
    if exact and n == 2:
        i1 = 0 if a[0] <= a[1] else 1  # the axis with the lower neighbour first
        dc1, dc2 = a[i1], a[1 - i1]
        if sig2 == 0.0 and c == 0.0 and J0 + dc1 < 0.0:
            rho = _exact_rho0(J0 + dc1, dc2 - dc1, lam, dl)
            q = math.sqrt(1.0 - 2.0 * rho + 2.0 * rho * rho)
            uabs[i1], uabs[1 - i1] = (1.0 - rho) / q, rho / q
        else:
            ct, st, _ = _exact_theta(dc1, dc2, L, J0, sig2, lam, dl, c, True)
            uabs[i1], uabs[1 - i1] = ct, st
    else:
        norm2 = 0.0
        for i in range(n):
            gi = -a[i] if a[i] < 0.0 else 0.0
            norm2 += gi * gi
        if norm2 > 0.0:
            nrm = math.sqrt(norm2)
            for i in range(n):
                uabs[i] = (-a[i] if a[i] < 0.0 else 0.0) / nrm
        else:
            im = 0
            for i in range(1, n):
                if a[i] < a[im]:
                    im = i
            uabs[im] = 1.0
    flow = 0.0
    usum = 0.0
    for i in range(n):
        flow += dl * uabs[i] * a[i]
        usum += uabs[i]
    N = n * sig2 + dl * usum
    tau = dl * dl / N
    em1 = math.expm1(-lam * tau)
    return c * tau + em1 * J0 + (1.0 + em1) * (L + flow) / N, N


@njit(cache=True)
def _node_increment(k, ext, nbr, free_flat, n, sig2, lam, dl, cost, exact, a, sgn, d, uabs):
    """BJ − J at free node k of the field ``ext`` (used by the sweeps)."""
    J0 = ext[free_flat[k]]
    s = 0.0
    for j in range(2 * n):
        d[j] = ext[nbr[k, j]] - J0
        s += d[j]
    inc, _ = _node_update(d, s, J0, n, sig2, lam, dl, cost[k], exact, a, sgn, uabs)
    return inc


@njit(cache=True)
def _improve_all(base_ext, u_ext, nbr, free_flat, n, sig2, lam, dl, cost, exact, deviation,
                 u_out, adv_out, N_out, inc_out):
    """The control rule and BJ − J at every free node of J = base + U (difference form).

    In the deviation formulation the diffusion sum is that of U alone (see ``hjb.py``).
    """
    m = free_flat.size
    a = np.empty(n)
    sgn = np.empty(n)
    uabs = np.empty(n)
    d = np.empty(2 * n)
    for k in range(m):
        x = free_flat[k]
        b0 = base_ext[x]
        v0 = u_ext[x]
        s = 0.0
        sd = 0.0
        for j in range(2 * n):
            q = nbr[k, j]
            du = u_ext[q] - v0
            d[j] = (base_ext[q] - b0) + du
            s += du
            sd += d[j]
        inc, N = _node_update(d, s if deviation else sd, b0 + v0, n, sig2, lam, dl, cost[k],
                              exact, a, sgn, uabs)
        for i in range(n):
            u_out[k, i] = sgn[i] * uabs[i]
            if sgn[i] > 0:
                adv_out[k, 2 * i] = 0.0
                adv_out[k, 2 * i + 1] = dl * uabs[i]
            else:
                adv_out[k, 2 * i] = dl * uabs[i]
                adv_out[k, 2 * i + 1] = 0.0
        N_out[k] = N
        inc_out[k] = inc


def improve_all(base_ext, u_ext, st, sigma, lam, spacing, cost, exact: bool, deviation: bool):
    """numba fast path of ``_Problem.step`` (all nodes): returns ``(u, adv, N, inc)``."""
    m, n = st.m, st.ndim
    u = np.empty((m, n))
    adv = np.empty((m, 2 * n))
    N = np.empty(m)
    inc = np.empty(m)
    c = np.broadcast_to(np.asarray(cost, float), (m,))
    _improve_all(base_ext, u_ext, st.nbr, st.free_flat, n, float(sigma) ** 2, float(lam),
                 float(spacing), np.ascontiguousarray(c), bool(exact), bool(deviation), u, adv, N, inc)
    return u, adv, N, inc


@njit(cache=True)
def _sweeps(ext, order, nbr, free_flat, n, sig2, lam, dl, cost, exact, nsweeps, local):
    a = np.empty(n)
    sgn = np.empty(n)
    d = np.empty(2 * n)
    uabs = np.empty(n)
    for _ in range(nsweeps):
        for kk in range(order.size):
            k = order[kk]
            for _l in range(local):
                inc = _node_increment(k, ext, nbr, free_flat, n, sig2, lam, dl, cost, exact, a,
                                      sgn, d, uabs)
                ext[free_flat[k]] += inc
                if abs(inc) < 1e-16:
                    break


def upwind_sweeps(ext, st, sigma, lam, spacing, cost, exact: bool, nsweeps: int = 2,
                  local: int = 4) -> None:
    """Run ``nsweeps`` upwind-ordered Gauss–Seidel sweeps in place on the extended vector ``ext``.

    ``ext`` holds J on every node plus the edge slot (see :class:`hjbplan.stencil.Stencil`);
    ``cost`` is the running cost per free node (m,). Standard formulation only (small σ).
    """
    order = np.argsort(ext[st.free_flat], kind="stable").astype(np.int64)
    c = np.broadcast_to(np.asarray(cost, float), (st.m,)).copy()
    _sweeps(ext, order, np.ascontiguousarray(st.nbr), np.ascontiguousarray(st.free_flat),
            st.ndim, float(sigma) ** 2, float(lam), float(spacing), c, bool(exact) and st.ndim == 2,
            int(nsweeps), int(local))


def ordered_upwind(world, st, lam: float, cost, exact: bool):
    """σ = 0 value on the free nodes (m,): see :func:`hjbplan.chain._ordered.ordered_upwind`."""
    from ._ordered import ordered_upwind as _ou

    return _ou(world, st, lam, cost, exact)
