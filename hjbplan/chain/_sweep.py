"""Upwind-ordered Gauss–Seidel value-iteration sweeps (numba kernels; optional).

A sweep visits the free nodes in increasing order of the current J (from the goals outward, the
direction in which information flows at small σ) and replaces J(x) at each node by the Bellman
update of eq. (8) under the control rule, using the freshest neighbour values — a few local
iterations per node, so that the node's own value is consistent with its control. At σ = 0 the
scheme is causal and one sweep in this order is a Dijkstra-like ordered upwind solve; at small σ a
few sweeps move the basin boundaries across the whole map, which policy iteration alone does one
front per iteration. Policy iteration calls this between evaluations (``hjb.py``); the sweeps
never decide convergence, the Bellman residual does.

The arithmetic is the same as :mod:`hjbplan.chain.control` in scalar form (tests compare a sweep with
the vectorised Jacobi update). Without numba, :data:`AVAILABLE` is False and callers skip sweeps.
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
def _obj2_d(theta, dc1, dc2, L, J0, sig2, lam, dl, c):
    """First and second θ-derivatives of :func:`_obj2` (as in control._objective_2d)."""
    ct = math.cos(theta)
    st = math.sin(theta)
    N = 2.0 * sig2 + dl * (ct + st)
    mm = lam * dl * dl
    h = c * dl * dl
    E = math.exp(-mm / N)
    qt = L + dl * (dc1 * ct + dc2 * st)
    Np = dl * (ct - st)
    Npp = -dl * (ct + st)
    qp = dl * (-dc1 * st + dc2 * ct)
    qpp = -dl * (dc1 * ct + dc2 * st)
    N2 = N * N
    N3 = N2 * N
    Pp = J0 * E * mm / N2 - h / N2
    Ppp = J0 * E * (mm * mm / (N2 * N2) - 2.0 * mm / N3) + 2.0 * h / N3
    g1 = E * (mm / N3 - 1.0 / N2)
    g2 = E * (mm * mm / (N3 * N2) - 4.0 * mm / (N2 * N2) + 2.0 / N3)
    g0 = E / N
    F1 = Pp * Np + g1 * Np * qt + g0 * qp
    F2 = Ppp * Np * Np + Pp * Npp + g2 * Np * Np * qt + g1 * Npp * qt + 2.0 * g1 * Np * qp + g0 * qpp
    return F1, F2


@njit(cache=True)
def _exact_theta(dc1, dc2, L, J0, sig2, lam, dl, c):
    """Minimise the 2-D objective over θ ∈ [0, π/4]: a 5-point scan, then safeguarded Newton
    steps inside the best bracket (the scalar twin of control._exact_2d)."""
    q4 = 0.25 * math.pi
    best = 0.0
    fb = _obj2(0.0, dc1, dc2, L, J0, sig2, lam, dl, c)
    for j in range(1, 5):
        t = q4 * j / 4.0
        f = _obj2(t, dc1, dc2, L, J0, sig2, lam, dl, c)
        if f < fb:
            fb = f
            best = t
    lo = max(best - q4 / 4.0, 0.0)
    hi = min(best + q4 / 4.0, q4)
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
        if abs(tn - t) < 1e-15:
            t = tn
            break
        t = tn
    if _obj2(t, dc1, dc2, L, J0, sig2, lam, dl, c) <= fb:
        return t
    return best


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
        if a[0] <= a[1]:
            t = _exact_theta(a[0], a[1], L, J0, sig2, lam, dl, c)
            uabs[0], uabs[1] = math.cos(t), math.sin(t)
        else:
            t = _exact_theta(a[1], a[0], L, J0, sig2, lam, dl, c)
            uabs[1], uabs[0] = math.cos(t), math.sin(t)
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


# ----------------------------------------------------------------------------- σ = 0: ordered upwind
@njit(cache=True)
def _local_sigma0(k, ext, known, nbr, free_flat, n, lam, dl, c, exact, a, d):
    """Tentative J at node k from its known neighbours only (σ = 0, eq. 8 solved locally).

    Unknown neighbours are excluded (+inf). The paper's rule makes the control depend on J(x)
    itself, so its local equation is iterated to its fixed point; the exact rule is explicit.
    """
    best_any = np.inf
    for i in range(n):
        ai = np.inf
        for s in range(2):
            j = nbr[k, 2 * i + s]
            if known[j] and ext[j] < ai:
                ai = ext[j]
        a[i] = ai
        if ai < best_any:
            best_any = ai
    if not np.isfinite(best_any):
        return np.inf
    gam_d = math.exp(-lam * dl)
    J = c * dl + gam_d * best_any  # the 1-D update along the best axis
    if n == 2 and exact and np.isfinite(a[0]) and np.isfinite(a[1]):
        lo, hi = (a[0], a[1]) if a[0] <= a[1] else (a[1], a[0])
        # objective in absolute values: use differences to J0 = 0 (σ = 0: no diffusion term)
        t = _exact_theta(lo, hi, 0.0, 0.0, 0.0, lam, dl, c)
        ct, st = math.cos(t), math.sin(t)
        N = dl * (ct + st)
        tau = dl * dl / N
        Jt = c * tau + math.exp(-lam * tau) * dl * (lo * ct + hi * st) / N
        return min(J, Jt)
    if exact:
        return J
    for _ in range(30):
        norm2 = 0.0
        for i in range(n):
            gi = J - a[i] if np.isfinite(a[i]) and J > a[i] else 0.0
            d[i] = gi
            norm2 += gi * gi
        if norm2 == 0.0:
            return J
        nrm = math.sqrt(norm2)
        usum = 0.0
        flow = 0.0
        for i in range(n):
            if d[i] > 0.0:
                ui = d[i] / nrm
                usum += ui
                flow += ui * a[i]
        N = dl * usum
        tau = dl * dl / N
        Jn = c * tau + math.exp(-lam * tau) * dl * flow / N
        if abs(Jn - J) <= 1e-16 * (1.0 + abs(J)):
            return Jn
        J = Jn
    return J


@njit(cache=True)
def _sift_up(hv, hk, where, i):
    v = hv[i]
    k = hk[i]
    while i > 0:
        p = (i - 1) >> 1
        if hv[p] <= v:
            break
        hv[i] = hv[p]
        hk[i] = hk[p]
        where[hk[i]] = i
        i = p
    hv[i] = v
    hk[i] = k
    where[k] = i


@njit(cache=True)
def _sift_down(hv, hk, where, i, size):
    v = hv[i]
    k = hk[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and hv[c + 1] < hv[c]:
            c += 1
        if hv[c] >= v:
            break
        hv[i] = hv[c]
        hk[i] = hk[c]
        where[hk[i]] = i
        i = c
    hv[i] = v
    hk[i] = k
    where[k] = i


@njit(cache=True)
def _ordered_upwind(ext, known, nbr, free_flat, pos, n, lam, dl, cost, exact):
    """Dijkstra-like pass with an indexed binary heap (decrease-key in place)."""
    m = free_flat.size
    hv = np.empty(m)
    hk = np.empty(m, np.int64)
    where = np.full(m, -1, np.int64)  # heap slot of each node; -1 not queued, -2 done
    size = 0
    a = np.empty(n)
    d = np.empty(n)
    for k in range(m):
        for j in range(2 * n):
            if known[nbr[k, j]] and ext[nbr[k, j]] < 0.0:
                hv[size] = _local_sigma0(k, ext, known, nbr, free_flat, n, lam, dl, cost[k], exact,
                                         a, d)
                hk[size] = k
                where[k] = size
                _sift_up(hv, hk, where, size)
                size += 1
                break
    while size > 0:
        v = hv[0]
        k = hk[0]
        where[k] = -2
        size -= 1
        if size > 0:
            hv[0] = hv[size]
            hk[0] = hk[size]
            where[hk[0]] = 0
            _sift_down(hv, hk, where, 0, size)
        node = free_flat[k]
        ext[node] = v
        known[node] = True
        for j in range(2 * n):
            q = pos[nbr[k, j]]
            if q < 0 or where[q] == -2:
                continue
            vq = _local_sigma0(q, ext, known, nbr, free_flat, n, lam, dl, cost[q], exact, a, d)
            slot = where[q]
            if slot == -1:
                hv[size] = vq
                hk[size] = q
                where[q] = size
                _sift_up(hv, hk, where, size)
                size += 1
            elif vq < hv[slot]:
                hv[slot] = vq
                _sift_up(hv, hk, where, slot)
    for k in range(m):
        if where[k] != -2:
            ext[free_flat[k]] = 0.0  # no goal reachable: circling forever is worth γ^∞ = 0


def ordered_upwind(world, st, lam: float, cost, exact: bool):
    """σ = 0 value by an ordered (Dijkstra-like) upwind pass; returns J on the free nodes (m,).

    Exact where the local updates are causal (each node depends only on smaller values); policy
    iteration then verifies (and, where needed, corrects) it. Needs goal costs < 0 ≤ obstacle costs.
    """
    ext = st.extend(np.where(world.free, np.inf, world.cost), world.edge_cost)
    known = np.ones(st.size + 1, np.bool_)
    known[st.free_flat] = False
    pos = np.full(st.size + 1, -1, np.int64)
    pos[st.free_flat] = np.arange(st.m)
    c = np.broadcast_to(np.asarray(cost, float), (st.m,)).copy()
    _ordered_upwind(ext, known, np.ascontiguousarray(st.nbr), np.ascontiguousarray(st.free_flat),
                    pos, st.ndim, float(lam), float(world.spacing), c, bool(exact))
    return ext[st.free_flat]
