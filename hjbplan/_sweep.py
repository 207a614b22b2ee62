"""Upwind-ordered Gauss–Seidel value-iteration sweeps (numba kernels; optional).

A sweep visits the free nodes in increasing order of the current J (from the goals outward, the
direction in which information flows at small σ) and replaces J(x) at each node by the Bellman
update of eq. (8) under the control rule, using the freshest neighbour values — a few local
iterations per node, so that the node's own value is consistent with its control. At σ = 0 the
scheme is causal and one sweep in this order is a Dijkstra-like ordered upwind solve; at small σ a
few sweeps move the basin boundaries across the whole map, which policy iteration alone does one
front per iteration. Policy iteration calls this between evaluations (``hjb.py``); the sweeps
never decide convergence, the Bellman residual does.

The arithmetic is the same as :mod:`hjbplan.control` in scalar form (tests compare a sweep with
the vectorised Jacobi update). Without numba, :data:`AVAILABLE` is False and callers skip sweeps.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["AVAILABLE", "upwind_sweeps"]

try:  # pragma: no cover - exercised when numba is installed
    from numba import njit

    AVAILABLE = True
except ImportError:  # pragma: no cover
    AVAILABLE = False

    def njit(*a, **k):
        def wrap(f):
            return f

        return wrap(a[0]) if a and callable(a[0]) else wrap


@njit(cache=True)
def _obj2(theta, dc1, dc2, L, J0, sig2, lam, dl, c):
    ct = math.cos(theta)
    st = math.sin(theta)
    N = 2.0 * sig2 + dl * (ct + st)
    x = lam * dl * dl / N
    em1 = math.expm1(-x)
    q = L + dl * (dc1 * ct + dc2 * st)
    return c * dl * dl / N + em1 * J0 + (1.0 + em1) * q / N


@njit(cache=True)
def _exact_theta(dc1, dc2, L, J0, sig2, lam, dl, c):
    """Minimise the 2-D objective over θ ∈ [0, π/4]: scan, then golden section (scalar)."""
    q4 = 0.25 * math.pi
    best = 0.0
    fb = _obj2(0.0, dc1, dc2, L, J0, sig2, lam, dl, c)
    for j in range(1, 9):
        t = q4 * j / 8.0
        f = _obj2(t, dc1, dc2, L, J0, sig2, lam, dl, c)
        if f < fb:
            fb = f
            best = t
    lo = max(best - q4 / 8.0, 0.0)
    hi = min(best + q4 / 8.0, q4)
    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1 = hi - g * (hi - lo)
    x2 = lo + g * (hi - lo)
    f1 = _obj2(x1, dc1, dc2, L, J0, sig2, lam, dl, c)
    f2 = _obj2(x2, dc1, dc2, L, J0, sig2, lam, dl, c)
    for _ in range(40):
        if f1 <= f2:
            hi = x2
            x2 = x1
            f2 = f1
            x1 = hi - g * (hi - lo)
            f1 = _obj2(x1, dc1, dc2, L, J0, sig2, lam, dl, c)
        else:
            lo = x1
            x1 = x2
            f1 = f2
            x2 = lo + g * (hi - lo)
            f2 = _obj2(x2, dc1, dc2, L, J0, sig2, lam, dl, c)
    t = 0.5 * (lo + hi)
    if _obj2(t, dc1, dc2, L, J0, sig2, lam, dl, c) <= fb:
        return t
    return best


@njit(cache=True)
def _node_increment(k, ext, nbr, free_flat, n, sig2, lam, dl, cost, exact, a, sgn, d):
    """BJ − J at free node k (scalar version of control.improve)."""
    J0 = ext[free_flat[k]]
    s = 0.0
    for j in range(2 * n):
        d[j] = ext[nbr[k, j]] - J0
        s += d[j]
    for i in range(n):
        if d[2 * i + 1] <= d[2 * i]:
            a[i] = d[2 * i + 1]
            sgn[i] = 1.0
        else:
            a[i] = d[2 * i]
            sgn[i] = -1.0
    c = cost[k]
    L = 0.5 * sig2 * s
    # controls u_i >= 0 towards the lower neighbour of axis i (stored in a, reusing sgn for sign)
    if exact and n == 2:
        if a[0] <= a[1]:
            t = _exact_theta(a[0], a[1], L, J0, sig2, lam, dl, c)
            u0, u1 = math.cos(t), math.sin(t)
        else:
            t = _exact_theta(a[1], a[0], L, J0, sig2, lam, dl, c)
            u1, u0 = math.cos(t), math.sin(t)
        flow = dl * (u0 * a[0] + u1 * a[1])
        usum = u0 + u1
    else:
        norm2 = 0.0
        for i in range(n):
            gi = -a[i] if a[i] < 0.0 else 0.0
            norm2 += gi * gi
        flow = 0.0
        usum = 0.0
        if norm2 > 0.0:
            nrm = math.sqrt(norm2)
            for i in range(n):
                gi = -a[i] if a[i] < 0.0 else 0.0
                ui = gi / nrm
                flow += dl * ui * a[i]
                usum += ui
        else:
            im = 0
            for i in range(1, n):
                if a[i] < a[im]:
                    im = i
            flow = dl * a[im]
            usum = 1.0
    N = n * sig2 + dl * usum
    tau = dl * dl / N
    em1 = math.expm1(-lam * tau)
    return c * tau + em1 * J0 + (1.0 + em1) * (L + flow) / N


@njit(cache=True)
def _sweeps(ext, order, nbr, free_flat, n, sig2, lam, dl, cost, exact, nsweeps, local):
    a = np.empty(n)
    sgn = np.empty(n)
    d = np.empty(2 * n)
    for _ in range(nsweeps):
        for kk in range(order.size):
            k = order[kk]
            for _l in range(local):
                inc = _node_increment(k, ext, nbr, free_flat, n, sig2, lam, dl, cost, exact, a,
                                      sgn, d)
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
