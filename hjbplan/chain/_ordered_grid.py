"""σ = 0 on the padded grid: the ordered pass and its check without neighbour tables (numba).

The fast path of :func:`hjbplan.chain._ordered.solve_sigma0_grid` (worlds without periodic axes
or reflection): the grid is padded by one edge cell per side, so a neighbour is ``p ± stride``
and needs no bounds test, and the pass keeps two arrays per padded cell:

* ``V`` (float64): the value of every *known* node (boundary nodes hold C, finished nodes their
  value) and ``+inf`` on every free node not finished yet, so the per-axis lower known neighbour
  is ``min(V[p − s], V[p + s])`` with no state test;
* ``where`` (int32): the node's slot in the heap, ``-1`` for a free node not queued, ``-2`` for a
  boundary node (the exact rule re-evaluates finished free nodes, never boundary ones).

The queue is an indexed 4-ary heap (keys float64, node ids int32): the front of a maze is small
(~1,600 nodes at 1020²), and a 4-ary heap halves the depth of the binary one. New keys arrive in
increasing order and lowered ones barely move, so nearly all of the queue's work is the pop; it
refills the root bottom-up (Floyd). In 2-D the local updates are scalar twins of
:func:`_local_paper` and :func:`_local_exact`
(the same operations in the same order, so the same bits; tests compare them), and the check of
the result (controls and the scaled Bellman residual, either rule) is one scalar loop that writes
the value and the policy straight into the arrays of the world's shape.

**Start tables.** At c = 0 both rules' two-axis local problems are homogeneous of degree one in
the neighbour values, so their solutions are one function of one ratio per λδ, tabulated once
(:func:`start_table`, :func:`rho_table`; cached). The paper rule's root is interpolated to
~1e-10 and one Newton step of the same safeguarded iteration finishes it (before: 2.5 steps per
update from the eikonal start); the exact rule's minimiser ρ is interpolated to ~1e-10, and the
value at it is the minimum to below round-off, since the value is flat in ρ there (before: ~3
Newton steps in ρ); the check reads the exact rule's controls from the same table. On the
1020² maze at γ = 0.99 the pass moves no value by more than 1.7e-15 against the untabulated
updates, and the Bellman residual stays at 2–3e-16.
"""

from __future__ import annotations

import math

import numpy as np

from ._sweep import _exact_rho0, _exact_theta, _exact_theta0, _lower, _node_update, njit

__all__ = ["grid_ok", "padded", "grid_pass", "grid_check", "fits"]

#: a finished node is re-queued (exact rule) only if its value falls by more than this, relatively
REOPEN_RTOL = 4e-16
_BOUNDARY = -2


def grid_ok(world) -> bool:
    """The padded-grid kernels apply: no periodic axis, no reflecting cell or edge."""
    return not (any(world.periodic) or world.edge_reflecting or world.reflecting.any())


def fits(world) -> bool:
    """The padded grid's node ids fit the kernels' int32 (fewer than 2³¹ − 1 padded cells)."""
    return float(np.prod([s + 2 for s in world.shape])) < 2**31 - 1


def padded(world, running_cost):
    """``V``, ``where``, offsets, costs, padded shape and the inner slice (see the module doc).

    ``running_cost``: None, a float, or an array of the world's shape (read on free cells only).
    Returns ``(V, where, offs, cost, pshape, inner, nfree)``, ``V`` and ``where`` flat (C order).
    """
    pshape = tuple(s + 2 for s in world.shape)
    inner = tuple(slice(1, -1) for _ in world.shape)
    V = np.full(int(np.prod(pshape)), float(world.edge_cost))
    where = np.full(V.size, _BOUNDARY, np.int32)
    nfree = _fill(np.ascontiguousarray(world.free).ravel(), np.ascontiguousarray(world.cost, float).ravel(),
                  np.array(world.shape, np.int64), V, where)
    strides = [int(np.prod(pshape[i + 1:])) for i in range(world.ndim)]
    offs = np.array([o for s in strides for o in (-s, s)], np.int64)
    if running_cost is None or np.ndim(running_cost) == 0:
        cost = np.full(1, 0.0 if running_cost is None else float(running_cost))
    else:
        cost = np.zeros(pshape)
        cost[inner] = np.where(world.free, running_cost, 0.0)
    return V, where, offs, cost.ravel(), pshape, inner, nfree


@njit(cache=True)
def _fill(free, cost, shape, V, where):
    """Inner cells into the padded ``V`` / ``where`` (free: +inf / −1, boundary: C / −2); nfree."""
    n = shape.size
    ps = np.ones(n, np.int64)  # strides of the padded grid
    for i in range(n - 2, -1, -1):
        ps[i] = ps[i + 1] * (shape[i + 1] + 2)
    idx = np.zeros(n, np.int64)
    p = 0
    for i in range(n):
        p += ps[i]  # padded index of inner cell (0, ..., 0)
    nfree = 0
    for k in range(free.size):
        if free[k]:
            V[p] = math.inf
            where[p] = -1
            nfree += 1
        else:
            V[p] = cost[k]
        i = n - 1  # next inner cell in C order
        idx[i] += 1
        p += 1
        while i > 0 and idx[i] == shape[i]:
            idx[i] = 0
            p += ps[i - 1] - shape[i] * ps[i]  # back to index 0 on axis i, one up on axis i − 1
            i -= 1
            idx[i] += 1
    return nfree


# ------------------------------------------------------------------ local updates (any n)
@njit(cache=True)
def _consts(lam, dl):
    """``expm1(−λδ)`` and ``expm1(−λδ/√2)``: the 1-D step and the diagonal start of Newton."""
    return math.expm1(-lam * dl), math.expm1(-lam * dl / math.sqrt(2.0))


#: intervals of the paper rule's start table (:func:`start_table`); with 2048 the tabulated start
#: is within ~1e-11 of the root on the benchmark maze and one Newton step finishes every update
START_INTERVALS = 2048
#: intervals of the exact rule's table of ρ (:func:`rho_table`): 16 kB, interpolation error ≲ 1e-10
RHO_INTERVALS = 2048
NO_TABLE = np.empty(0)  # no table (read-only like the tables: one compiled signature)
NO_TABLE.flags.writeable = False


@njit(cache=True, inline="always")
def _table_start(amin, a2nd, e1, X):
    """The tabulated start of the two-axis update (c = 0, amin < 0), or NaN (see :func:`start_table`).

    ``u = (a2nd − amin) / (|amin|·(−e1))`` ∈ [0, 1) is where the second axis lies between the lowest
    and the 1-D value; the root is ``amin + |amin|·x(u)``, x interpolated linearly in the table.
    """
    nt = len(X) - 1
    u = (a2nd - amin) * nt / (amin * e1)
    if not (u >= 0.0 and u < nt):  # NaN (underflow) or out of range: no table start
        return math.nan
    j = int(u)
    x = X[j] + (u - j) * (X[j + 1] - X[j])
    return amin - amin * x


@njit(cache=True)
def _start_table(lam, dl, e1, e2, nt):
    """``X[j] = 1 + J*`` of the two-axis update at ``a = (−1, −1 + t_j)``, ``t_j = −e1·j/nt``."""
    X = np.empty(nt + 1)
    for j in range(nt + 1):
        t = -e1 * j / nt
        X[j] = local_paper2(-1.0, -1.0 + t, 0.0, lam, dl, e1, e2, NO_TABLE) + 1.0
    return X


_TABLES: dict = {}


def start_table(lam: float, dl: float):
    """The start table of the paper rule's two-axis update for λ, δ (cached; ``START_INTERVALS`` + 1).

    At c = 0 the local equation is homogeneous of degree one in (a, J) (τ depends on the ratios of
    the J − a_i only, the average is linear), so its root is ``amin + |amin|·x(u)`` with x a function
    of ``u = (a2nd − amin)/(|amin|·(1 − e^(−λδ)))`` alone. The table holds x on a uniform grid of u,
    each entry solved by the update itself from its eikonal start; interpolated linearly it starts
    Newton within ~1e-11 of the root, so one step (whose size the stopping test still checks)
    finishes. Built by the numba kernel where numba is installed, else by the same source in
    Python: both do the same operations in the same order (the same bits).
    """
    key = ("paper", float(lam), float(dl))
    X = _TABLES.get(key)
    if X is None:
        e1, e2 = _consts(key[1], key[2])
        X = _start_table(key[1], key[2], e1, e2, START_INTERVALS)
        X.flags.writeable = False
        _cache(key, X)
    return X


def _cache(key, X):
    if len(_TABLES) >= 16:
        _TABLES.clear()
    _TABLES[key] = X


@njit(cache=True)
def _newton_start(J, lo, k, sa, sa2, amin, a2nd, c, lam, dl, e1, e2, X):
    """The start of the paper rule's Newton loop in (lo, J), or ``J`` (the 1-D value) itself.

    ``k`` axes are active at the 1-D value J, ``sa``/``sa2`` the sum of their a and a².
    With two active axes and c = 0 the table's root (:func:`_table_start`); else the eikonal form
    of the fixed point, |J − a|_active = δc + avg·expm1(−λτ)δ/τ, with avg and τ frozen at the
    axes active at the 1-D value. Shared by :func:`_local_paper` and :func:`_paper2_loop`.
    """
    J0 = math.nan
    if k == 2 and c == 0.0 and amin < 0.0 and len(X) > 1:
        J0 = _table_start(amin, a2nd, e1, X)
    if not lo < J0 < J:
        if k == 2:
            R = dl * c + 0.5 * sa * e2 * math.sqrt(2.0)
        else:
            t0 = dl / math.sqrt(k)
            R = dl * c + (sa / k) * math.expm1(-lam * t0) * dl / t0
        disc = sa * sa - k * (sa2 - R * R)
        if disc > 0.0:
            J0 = (sa + math.sqrt(disc)) / k
    return J0 if lo < J0 < J else J


@njit(cache=True)
def _local_paper(a, n, c, lam, dl, e1, e2, X):
    """J(x) at σ = 0 under the paper's rule from the per-axis lower known neighbours ``a`` (n,).

    ``a[i] = +inf`` where axis i has no known neighbour; ``e1, e2 = expm1(−λδ), expm1(−λδ/√2)``
    (:func:`_consts`); ``X`` the start table of λ, δ (:func:`start_table`) or an empty array.
    Solves ``f(J) = J − F(J) = 0`` with
    ``F(J) = c τ + e^(−λτ) Σ u_i a_i / Σ u_i``, ``u ∝ (J − a)^+``, ``τ = δ/Σ u_i`` (eq. 8 at σ = 0):
    the 1-D value along the lowest axis if no other axis lies below it, else Newton steps
    safeguarded by bisection above the second-lowest a (where f < 0), started from the table
    where two axes are active and c = 0 (one step then), else from the eikonal form below.
    """
    amin = math.inf
    a2nd = math.inf
    for i in range(n):
        if a[i] < amin:
            a2nd = amin
            amin = a[i]
        elif a[i] < a2nd:
            a2nd = a[i]
    if not amin < math.inf:
        return math.inf
    J = c * dl + e1 * amin + amin  # the 1-D update along the lowest axis
    if not a2nd < J:
        return J  # one active axis: the 1-D value is exact
    lo = a2nd  # f(lo) = lo − (1-D value) < 0
    hi = math.inf
    k = 0
    sa = 0.0
    sa2 = 0.0
    for i in range(n):
        if a[i] < J:
            k += 1
            sa += a[i]
            sa2 += a[i] * a[i]
    J = _newton_start(J, lo, k, sa, sa2, amin, a2nd, c, lam, dl, e1, e2, X)
    for _ in range(100):
        k = 0
        s = 0.0
        r2 = 0.0
        num = 0.0
        sa = 0.0
        for i in range(n):
            if a[i] < J:
                g = J - a[i]
                k += 1
                s += g
                r2 += g * g
                num += g * a[i]
                sa += a[i]
        if not r2 > 0.0:
            return J  # J − a underflows (|J| ~ 1e-160): J is the value to far below round-off
        r = math.sqrt(r2)
        inv_s = 1.0 / s
        tau = dl * r * inv_s
        avg = num * inv_s
        E = math.exp(-lam * tau)
        f = J - (c * tau + E * avg)
        if f > 0.0:
            hi = J
        elif f < 0.0:
            lo = J
        else:
            return J
        # f'(J) = 1 − dF/dJ: dτ/dJ = δ(1/r − r·k/s²), d(avg)/dJ = (Σa − k·avg)/s
        dtau = dl * (1.0 / r - r * k * inv_s * inv_s)
        den = 1.0 - (c * dtau + E * ((sa - k * avg) * inv_s - lam * dtau * avg))
        Jn = J - f / den if den > 0.0 else -math.inf
        if lo < Jn < hi:  # a Newton step (quadratic: after a step of 1e-9·|J|, round-off is left)
            if abs(Jn - J) <= 1e-9 * abs(Jn):
                return Jn
        elif hi < math.inf:
            Jn = 0.5 * (lo + hi)  # bisection
            if hi - lo <= 4e-16 * abs(Jn):
                return Jn
        else:
            Jn = J + (J - lo)  # f < 0 and no upper bracket yet: move up
        J = Jn
    return J


@njit(cache=True)
def _local_exact(a, n, c, lam, dl, e1, e2, X):
    """J(x) at σ = 0 under the exact rule (2-D: min over θ; other dimensions: the 1-D value).

    The arguments of :func:`_local_paper`, ``X`` the exact rule's table (:func:`rho_table`) or
    an empty array.
    """
    amin = math.inf
    for i in range(n):
        if a[i] < amin:
            amin = a[i]
    if not amin < math.inf:
        return math.inf
    J = c * dl + math.exp(-lam * dl) * amin
    if n == 2 and a[0] < math.inf and a[1] < math.inf:
        lo, hi = (a[0], a[1]) if a[0] <= a[1] else (a[1], a[0])
        Jt = _theta0(lo, hi, lam, dl, c, X)
        if Jt < J:
            return Jt
    return J


@njit(cache=True, inline="always")
def _theta0(lo, hi, lam, dl, c, X):
    """:func:`hjbplan.chain._sweep._exact_theta0` with ρ by :func:`_rho0` (the table ``X``).

    The same operations as that function, with :func:`_rho0` for its ``_exact_rho0``: the same
    bits without a table.
    """
    if c == 0.0 and lo < 0.0:
        rho = _rho0(lo, hi - lo, lam, dl, X)
        if rho == 0.0:
            return math.exp(-lam * dl) * lo  # the pure axis: the 1-D value
        q = math.sqrt(1.0 - 2.0 * rho + 2.0 * rho * rho)
        return math.exp(-lam * dl * q) * (lo + rho * (hi - lo))
    return _exact_theta0(lo, hi, lam, dl, c)


@njit(cache=True, inline="always")
def _rho0(A, delta, lam, dl, X):
    """:func:`hjbplan.chain._sweep._exact_rho0` (A < 0) read from the table ``X`` where it has one.

    At c = 0 the exact rule minimises ``e^(−λδq(ρ))·(A + ρΔ)`` over ρ, and the minimiser is a
    function of ``κ = Δ/(λδ|A|)`` ∈ [0, 1) alone (:func:`rho_table`; κ ≥ 1: the pure axis, ρ = 0,
    decided as _exact_rho0 decides it). The value at a minimiser is insensitive to it to first
    order: ρ off by ε moves the value by ~φ''·ε²/2 relative (φ = λδq − log(−(A + ρΔ))), and the
    table is kept only where that is below 2⁻⁶⁰, so the value is the minimum to below round-off
    without Newton steps; the controls (1 − ρ, ρ)/q are off by ≲ 1e-10. Without a table, or κ out
    of its range: _exact_rho0 itself.
    """
    if len(X) > 1:
        if delta + lam * dl * A >= 0.0:
            return 0.0
        nt = len(X) - 1
        u = delta / (lam * dl * -A) * nt
        if u >= 0.0 and u < nt:
            return _quadratic(X, u)
    return _exact_rho0(A, delta, lam, dl)


@njit(cache=True, inline="always")
def _quadratic(X, u):
    """The table X (nodes 0 … nt) at u ∈ [0, nt): the parabola through the nodes j, j + 1, j + 2
    (j = ⌊u⌋, at most nt − 2: no node past κ = 1, where ρ has a kink)."""
    j = min(int(u), len(X) - 3)
    t = u - j
    x0 = X[j]
    x1 = X[j + 1]
    return x0 + t * (x1 - x0) + 0.5 * t * (t - 1.0) * (X[j + 2] - 2.0 * x1 + x0)


@njit(cache=True)
def _rho_table(lam, dl, nt):
    """``X[j]`` = the exact rule's ρ at ``κ = j/nt`` (A = −1, Δ = κλδ), and the largest error of
    the interpolation (:func:`_quadratic`) at the quarter points of every interval."""
    X = np.empty(nt + 1)
    for j in range(nt + 1):
        X[j] = _exact_rho0(-1.0, lam * dl * j / nt, lam, dl)
    err = 0.0
    for j in range(nt):
        for k in range(1, 4):
            u = j + 0.25 * k
            err = max(err, abs(_quadratic(X, u) - _exact_rho0(-1.0, lam * dl * u / nt, lam, dl)))
    return X, err


def rho_table(lam: float, dl: float):
    """The exact rule's table of ρ(κ) for λ, δ (cached; ``RHO_INTERVALS`` + 1), or :data:`NO_TABLE`.

    Used only where the value it gives is the minimum to below round-off: with ε the largest
    interpolation error of ρ (at the midpoints), the value is off by at most
    ``ε²/2·(2.83·λδ + 4·(λδ)²)`` relative (φ'' = λδq'' + (Δ/P)², q'' ≤ 2√2, Δ/|P| ≤ 2λδ), and the
    table is kept if that is ≤ 2⁻⁶⁰; else :func:`_theta0` takes the Newton solve every time.
    """
    key = ("exact", float(lam), float(dl))
    X = _TABLES.get(key)
    if X is None:
        X, err = _rho_table(key[1], key[2], RHO_INTERVALS)
        ld = key[1] * key[2]
        if not 0.5 * err * err * (2.83 * ld + 4.0 * ld * ld) <= 2.0**-60:
            X = NO_TABLE
        X.flags.writeable = False
        _cache(key, X)
    return X



# ------------------------------------------------------------------ the indexed 4-ary heap
@njit(cache=True, inline="always")
def _sift_up(hv, hk, where, i):
    v = hv[i]
    k = hk[i]
    while i > 0:
        p = (i - 1) >> 2
        if hv[p] <= v:
            break
        hv[i] = hv[p]
        hk[i] = hk[p]
        where[hk[i]] = i
        i = p
    hv[i] = v
    hk[i] = k
    where[k] = i


@njit(cache=True, inline="always")
def _sift_down_hole(hv, hk, where, size):
    """Refill the hole at the root: the smallest child moves up level by level down to a leaf, and
    the last element, which the hole is then for, sifts up from there (Floyd's bottom-up order:
    the last element is a late, large key that belongs near the leaves, so the usual comparison
    with it on the way down is saved)."""
    v = hv[size]
    k = hk[size]
    i = 0
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        m = c
        mv = hv[c]
        e = c + 4 if c + 4 <= size else size
        for cc in range(c + 1, e):
            x = hv[cc]
            if x < mv:
                mv = x
                m = cc
        hv[i] = mv
        hk[i] = hk[m]
        where[hk[i]] = i
        i = m
    hv[i] = v
    hk[i] = k
    _sift_up(hv, hk, where, i)


@njit(cache=True, inline="always")
def push(hv, hk, where, size, k, v):
    """Insert node k with key v, or lower its key; returns the new heap size."""
    slot = where[k]
    if slot < 0:
        hv[size] = v
        hk[size] = k
        _sift_up(hv, hk, where, size)
        return size + 1
    if v < hv[slot]:
        hv[slot] = v
        _sift_up(hv, hk, where, slot)
    return size


@njit(cache=True, inline="always")
def pop(hv, hk, where, size):
    """Remove the smallest key: returns ``(key, node, new size)``."""
    v = hv[0]
    x = hk[0]
    where[x] = -1
    size -= 1
    if size > 0:
        _sift_down_hole(hv, hk, where, size)
    return v, x, size


# ------------------------------------------------------------------ 2-D local updates (scalar)
@njit(cache=True, inline="always")
def _active(J, a0, a1):
    """Count, Σg, Σg², Σg·a and Σa over the axes with a_i < J (g = J − a_i), in axis order."""
    k = 0
    s = 0.0
    r2 = 0.0
    num = 0.0
    sa = 0.0
    if a0 < J:
        g = J - a0
        k += 1
        s += g
        r2 += g * g
        num += g * a0
        sa += a0
    if a1 < J:
        g = J - a1
        k += 1
        s += g
        r2 += g * g
        num += g * a1
        sa += a1
    return k, s, r2, num, sa


@njit(cache=True, inline="always")
def local_paper2(a0, a1, c, lam, dl, e1, e2, X):
    """:func:`_local_paper` for n = 2 with scalar arguments (same bits).

    A deliberate twin (reason for the repeat): with two scalars numba keeps the update in
    registers, ~15 % faster per Newton solve than the array form, which is most of the σ = 0
    pass; tests/test_ordered_grid.py checks the two agree bit for bit. The common case (two
    axes, c = 0, the tabulated start, one Newton step) is written out first, without the loop's
    bracket bookkeeping: it is that loop's first iteration, operation for operation, and returns
    only where the loop would return after it; everything else goes to :func:`_paper2_loop`.
    """
    if a1 < a0:
        amin, a2nd = a1, a0
    else:
        amin, a2nd = a0, a1
    J = c * dl + e1 * amin + amin  # the 1-D update along the lowest axis (NaN for amin = inf)
    if a2nd < J and c == 0.0 and amin < 0.0 and len(X) > 1:
        J0 = _table_start(amin, a2nd, e1, X)
        if a2nd < J0 < J:
            g0 = J0 - a0
            g1 = J0 - a1
            r2 = 0.0 + g0 * g0 + g1 * g1
            if r2 > 0.0:
                s = 0.0 + g0 + g1
                r = math.sqrt(r2)
                inv_s = 1.0 / s
                tau = dl * r * inv_s
                avg = (0.0 + g0 * a0 + g1 * a1) * inv_s
                E = math.exp(-lam * tau)
                f = J0 - (c * tau + E * avg)
                if f == 0.0:
                    return J0
                dtau = dl * (1.0 / r - r * 2 * inv_s * inv_s)
                den = 1.0 - (c * dtau + E * ((0.0 + a0 + a1 - 2 * avg) * inv_s - lam * dtau * avg))
                if den > 0.0:
                    Jn = J0 - f / den
                    if (a2nd < Jn < J0 if f > 0.0 else J0 < Jn < math.inf) and abs(Jn - J0) <= 1e-9 * abs(Jn):
                        return Jn
    return _paper2_loop(a0, a1, c, lam, dl, e1, e2, X)


@njit(cache=True)
def _paper2_loop(a0, a1, c, lam, dl, e1, e2, X):
    """:func:`local_paper2` in full: the 1-D value, the start, the safeguarded Newton loop."""
    if a1 < a0:
        amin, a2nd = a1, a0
    else:
        amin, a2nd = a0, a1
    if not amin < math.inf:
        return math.inf
    J = c * dl + e1 * amin + amin  # the 1-D update along the lowest axis
    if not a2nd < J:
        return J  # one active axis: the 1-D value is exact
    lo = a2nd
    hi = math.inf
    k = 0
    sa = 0.0
    sa2 = 0.0
    if a0 < J:
        k += 1
        sa += a0
        sa2 += a0 * a0
    if a1 < J:
        k += 1
        sa += a1
        sa2 += a1 * a1
    J = _newton_start(J, lo, k, sa, sa2, amin, a2nd, c, lam, dl, e1, e2, X)
    for _ in range(100):
        k, s, r2, num, sa = _active(J, a0, a1)
        if not r2 > 0.0:
            return J  # J − a underflows (|J| ~ 1e-160): J is the value to far below round-off
        r = math.sqrt(r2)
        inv_s = 1.0 / s
        tau = dl * r * inv_s
        avg = num * inv_s
        E = math.exp(-lam * tau)
        f = J - (c * tau + E * avg)
        if f > 0.0:
            hi = J
        elif f < 0.0:
            lo = J
        else:
            return J
        dtau = dl * (1.0 / r - r * k * inv_s * inv_s)
        den = 1.0 - (c * dtau + E * ((sa - k * avg) * inv_s - lam * dtau * avg))
        Jn = J - f / den if den > 0.0 else -math.inf
        if lo < Jn < hi:
            if abs(Jn - J) <= 1e-9 * abs(Jn):
                return Jn
        elif hi < math.inf:
            Jn = 0.5 * (lo + hi)
            if hi - lo <= 4e-16 * abs(Jn):
                return Jn
        else:
            Jn = J + (J - lo)
        J = Jn
    return J


@njit(cache=True)
def local_exact2(a0, a1, c, lam, dl, eld, X):
    """:func:`_local_exact` for n = 2 (``eld = exp(−λδ)``; same bits; a twin like :func:`local_paper2`)."""
    amin = a1 if a1 < a0 else a0
    if not amin < math.inf:
        return math.inf
    J = c * dl + eld * amin
    if a0 < math.inf and a1 < math.inf:
        lo, hi = (a0, a1) if a0 <= a1 else (a1, a0)
        Jt = _theta0(lo, hi, lam, dl, c, X)
        if Jt < J:
            return Jt
    return J




# ------------------------------------------------------------------ the pass
@njit(cache=True, inline="always")
def _glocal(p, V, offs, n, lam, dl, c, exact, a, e1, e2, eld, X):
    """The local update at free node p from its known neighbours (unknown ones hold +inf).

    Inlined into the pass (a call per update cost ~20 % of the pass at 1020²).
    """
    if n == 2:
        v1 = V[p + offs[0]]
        v2 = V[p + offs[1]]
        a0 = v1 if v1 < v2 else v2
        v1 = V[p + offs[2]]
        v2 = V[p + offs[3]]
        a1 = v1 if v1 < v2 else v2
        if exact:
            return local_exact2(a0, a1, c, lam, dl, eld, X)
        return local_paper2(a0, a1, c, lam, dl, e1, e2, X)
    for i in range(n):
        v1 = V[p + offs[2 * i]]
        v2 = V[p + offs[2 * i + 1]]
        a[i] = v1 if v1 < v2 else v2
    if exact:
        return _local_exact(a, n, c, lam, dl, e1, e2, X)
    return _local_paper(a, n, c, lam, dl, e1, e2, X)


@njit(cache=True)
def grid_pass(V, where, offs, n, lam, dl, cost, exact, nfree, X):
    """The ordered pass in place on ``V`` (see the module docstring); nodes reaching no goal get 0.

    ``X``: the rule's table (:func:`start_table`, :func:`rho_table`), or :data:`NO_TABLE`.

    The same algorithm as :func:`hjbplan.chain._ordered._ordered_kernel`: a node is finished
    when it leaves the heap; its unfinished neighbours (and, for the exact rule, its finished
    free neighbours, re-queued if they fall by more than round-off) are re-evaluated unless the
    new value does not change their lower neighbour along that axis. The body is compiled once
    per rule for 2-D grids with one running cost (the rule, n and the cost a constant there: the
    branches on them cost ~10 % of the pass) and once in general.
    """
    scalar = cost.size == 1
    if n == 2 and scalar:
        if exact:
            _pass(V, where, offs, 2, lam, dl, cost, True, True, nfree, X)
        else:
            _pass(V, where, offs, 2, lam, dl, cost, False, True, nfree, X)
    else:
        _pass(V, where, offs, n, lam, dl, cost, exact, scalar, nfree, X)


@njit(cache=True, inline="always")
def _pass(V, where, offs, n, lam, dl, cost, exact, scalar, nfree, X):
    """The body of :func:`grid_pass` (inlined there with constant n, rule and cost kind)."""
    e1, e2 = _consts(lam, dl)
    eld = math.exp(-lam * dl)
    hv = np.empty(nfree)
    hk = np.empty(nfree, np.int32)
    inf = math.inf
    size = 0
    a = np.empty(n)
    for p in range(V.size):
        if where[p] != -1:
            continue
        for j in range(2 * n):
            if V[p + offs[j]] < 0.0:  # next to a goal (unknown nodes hold +inf)
                c = cost[0] if scalar else cost[p]
                size = push(hv, hk, where, size, p,
                            _glocal(p, V, offs, n, lam, dl, c, exact, a, e1, e2, eld, X))
                break
    while size > 0:
        v, x, size = pop(hv, hk, where, size)
        V[x] = v
        for j in range(2 * n):
            q = x + offs[j]
            if exact:
                if where[q] == _BOUNDARY:
                    continue
            elif V[q] < inf:
                continue  # known: a boundary node or a finished one
            if V[q + offs[j]] <= v:
                continue  # x does not change q's lower neighbour along this axis
            vq = _glocal(q, V, offs, n, lam, dl, cost[0] if scalar else cost[q], exact, a, e1, e2, eld, X)
            if V[q] < inf:  # exact rule only: re-queue a finished node whose value falls
                if vq < V[q] - REOPEN_RTOL * abs(V[q]):
                    size = push(hv, hk, where, size, q, vq)
            else:
                size = push(hv, hk, where, size, q, vq)
    for p in range(V.size):
        if V[p] == inf:
            V[p] = 0.0  # no goal reachable: circling forever is worth γ^∞ = 0


# ------------------------------------------------------------------ the check
@njit(cache=True)
def _check2(V, where, offs, lam, dl, cost, exact, value, policy, X):
    """2-D: J into ``value``, the rule's controls into ``policy``, and max|BJ − J|·N/δ.

    The scalar form of :func:`hjbplan.chain._sweep._node_update` at σ = 0 (the same operations
    in the same order; the exact rule's ρ by :func:`_rho0` from the table ``X``, the same bits
    with :data:`NO_TABLE`), on the final field: an independent check of the pass, not a by-product.
    """
    H, W = value.shape
    W2 = W + 2
    scalar = cost.size == 1
    res = 0.0
    for r in range(H):
        for cc in range(W):
            p = (r + 1) * W2 + cc + 1
            J0 = V[p]
            value[r, cc] = J0
            if where[p] == _BOUNDARY:
                continue
            d0 = V[p + offs[0]] - J0
            d1 = V[p + offs[1]] - J0
            d2 = V[p + offs[2]] - J0
            d3 = V[p + offs[3]] - J0
            a0, s0 = _lower(d0, d1)
            a1, s1 = _lower(d2, d3)
            c = cost[0] if scalar else cost[p]
            if exact:
                lo_first = a0 <= a1  # the axis with the lower neighbour first
                dc1, dc2 = (a0, a1) if lo_first else (a1, a0)
                if c == 0.0 and J0 + dc1 < 0.0:
                    rho = _rho0(J0 + dc1, dc2 - dc1, lam, dl, X)
                    q = math.sqrt(1.0 - 2.0 * rho + 2.0 * rho * rho)
                    ua, ub = (1.0 - rho) / q, rho / q
                else:
                    ua, ub, _ = _exact_theta(dc1, dc2, 0.0, J0, 0.0, lam, dl, c, True)
                u0, u1 = (ua, ub) if lo_first else (ub, ua)
            else:
                g0 = -a0 if a0 < 0.0 else 0.0
                g1 = -a1 if a1 < 0.0 else 0.0
                norm2 = 0.0 + g0 * g0 + g1 * g1
                if norm2 > 0.0:
                    nrm = math.sqrt(norm2)
                    u0 = g0 / nrm
                    u1 = g1 / nrm
                elif a1 < a0:
                    u0, u1 = 0.0, 1.0
                else:
                    u0, u1 = 1.0, 0.0
            policy[r, cc, 0] = s0 * u0
            policy[r, cc, 1] = s1 * u1
            flow = 0.0 + dl * u0 * a0 + dl * u1 * a1
            N = 0.0 + dl * (0.0 + u0 + u1)
            tau = dl * dl / N
            em1 = math.expm1(-lam * tau)
            inc = c * tau + em1 * J0 + (1.0 + em1) * flow / N
            rr = abs(inc) * N
            if not rr <= res:  # NaN propagates
                res = rr
    return res / dl


@njit(cache=True)
def _check(V, where, offs, n, lam, dl, cost, exact, U):
    """Controls (into ``U``, P × n) and max|BJ − J|·N/δ over the free nodes of the padded grid."""
    a = np.empty(n)
    sgn = np.empty(n)
    uabs = np.empty(n)
    d = np.empty(2 * n)
    scalar = cost.size == 1
    res = 0.0
    for p in range(V.size):
        if where[p] == _BOUNDARY:
            continue
        J0 = V[p]
        s = 0.0
        for j in range(2 * n):
            d[j] = V[p + offs[j]] - J0
            s += d[j]
        inc, N = _node_update(d, s, J0, n, 0.0, lam, dl, cost[0] if scalar else cost[p], exact, a,
                              sgn, uabs)
        for i in range(n):
            U[p, i] = sgn[i] * uabs[i]
        r = abs(inc) * N
        if not r <= res:  # NaN propagates
            res = r
    return res / dl


def grid_check(V, where, offs, world, lam: float, cost, exact: bool, pshape, inner, X=NO_TABLE):
    """``(value, policy, residual)`` of the finished pass (value and policy of the world's shape).

    ``X``: the exact rule's :func:`rho_table` for its controls (2-D), or :data:`NO_TABLE`.
    """
    n = world.ndim
    if n == 2:
        value = np.empty(world.shape)
        policy = np.zeros(world.shape + (2,))
        res = _check2(V, where, offs, float(lam), float(world.spacing), cost, bool(exact), value, policy,
                      X if exact else NO_TABLE)
        return value, policy, float(res)
    U = np.zeros((V.size, n))
    res = _check(V, where, offs, n, float(lam), float(world.spacing), cost, bool(exact), U)
    return V.reshape(pshape)[inner].copy(), U.reshape(pshape + (n,))[inner].copy(), float(res)
