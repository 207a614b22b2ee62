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
kernels with the vectorised update). 2-D grids take kernels in scalar locals (:func:`_node2`,
:func:`_improve2`, :func:`_sweeps2`; the paper rule bit-identical to the generic n-D kernels,
which serve the other dimensions); the sweeps prefetch the data of the nodes a few places ahead
in the value order, whose jumps across the map otherwise cost a cache miss per neighbour. The
exact rule's angle search (:func:`_exact_theta`) finds the minimiser of the vectorised form's
scan without trigonometry (see there); the kernels make its per-angle constants once per call
and inline it (:func:`_exact_theta_t`); on its common path (one minimum inside the scan's
range, no running cost) a node costs arithmetic only: no library call, 8 divisions, 1 root.
Without numba, :data:`AVAILABLE` is False and callers skip sweeps. The σ = 0 ordered pass is in
:mod:`hjbplan.chain._ordered` (with a NumPy twin).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["AVAILABLE", "upwind_sweeps", "sweep_order", "ordered_upwind", "improve_all"]

try:  # pragma: no cover - exercised when numba is installed
    from numba import njit, prange

    AVAILABLE = True
except ImportError:  # pragma: no cover
    AVAILABLE = False
    prange = range

    def njit(*a, **k):
        def wrap(f):
            return f

        return wrap(a[0]) if a and callable(a[0]) else wrap


def _make_prefetch():
    """``prefetch(a, i)``: a hint to the CPU to fetch the cache line of ``a[i]`` (a 2-D ``a``:
    the start of row i), as LLVM's ``llvm.prefetch`` intrinsic; it never faults and has no effect
    on any result. Without numba a no-op."""
    if not AVAILABLE:  # pragma: no cover
        return lambda a, i: None
    from llvmlite import ir
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def prefetch(typingctx, arr, idx):
        if not isinstance(arr, types.Array) or not isinstance(idx, types.Integer):
            return None

        def codegen(context, builder, signature, args):
            aryty = signature.args[0]
            ary = context.make_array(aryty)(context, builder, args[0])
            ptr = cgutils.get_item_pointer(context, builder, aryty, ary,
                                           [args[1]] + [ir.Constant(args[1].type, 0)] * (aryty.ndim - 1),
                                           wraparound=False)
            i8p, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
            fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]), "llvm.prefetch.p0i8")
            # read, high temporal locality, data cache
            builder.call(fn, [builder.bitcast(ptr, i8p), i32(0), i32(3), i32(1)])
            return context.get_dummy_value()

        return types.void(arr, idx), codegen

    return prefetch


_prefetch = _make_prefetch()
#: the sweeps in value order jump across the map: they prefetch the data of the node this many
#: places ahead in the order (its row of ``nbr`` twice as far ahead), which hides most of the
#: cache misses (1024² maze: 0.30 → 0.18 s for 2 sweeps, memory order 0.15 s)
PREFETCH_AHEAD = 8


#: the coarse scan of control._exact_2d: 5 angles θ_j = jπ/16 on [0, π/4] (cosines and sines
#: precomputed), and their half-angle tangents t_j = tan(θ_j/2), the variable of the Newton steps
_SCAN_T = np.linspace(0.0, 0.25 * np.pi, 5)
_SCAN_C = np.cos(_SCAN_T)
_SCAN_S = np.sin(_SCAN_T)
_SCAN_H = np.tan(0.5 * _SCAN_T)
_SCAN_W2 = 2.0 / (1.0 + _SCAN_H**2)  # dθ/dt there
#: Newton steps in t stop once a step is below this: convergence is quadratic, so the error left
#: is ~ (ψ''/2ψ')·step² ~ 1e-10, below the round-off of the minimiser itself (~1e-8: G is flat
#: there; 1024² maze, σ = 0.5 and 1: the controls agree with a 1e-13 stop to 2e-8, G to 4e-17).
#: From the inverse-Hermite start this is one step at almost every node.
_NEWTON_TOL = 1e-5
#: at most this many Newton (or bisection) steps
_NEWTON_MAX = 12
#: :func:`_newton_g` takes G at the root from G at the start where its step is below this (the
#: error left is O(step³·G‴) ~ 1e-17; 1024² maze, σ = 0.5 and 1: every step is below 4e-6)
_TAYLOR_STEP = 5e-6


@njit(cache=True)
def _obj2cs(ct, st, dc1, dc2, L, J0, sig2, lam, dl, c):
    """The 2-D objective G = BJ − J for u = (cos θ, sin θ) = (ct, st) (as control._objective_2d)."""
    N = 2.0 * sig2 + dl * (ct + st)
    x = lam * dl * dl / N
    em1 = math.expm1(-x)
    q = L + dl * (dc1 * ct + dc2 * st)
    return c * dl * dl / N + em1 * J0 + (1.0 + em1) * q / N


@njit(cache=True)
def _psi2(ct, st, dc1, dc2, L, J0, sig2, lam, dl, c):
    """The stationarity function of the 2-D objective and its θ-derivative at u = (ct, st).

    With S = u_1 + u_2, T = dc1·u_1 + dc2·u_2, M = 1/N = 1/(2σ² + δS) and E = e^(−λδ²M), the
    objective G = cδ²M + (E − 1)J0 + EM(L + δT) has G_θ = δME·ψ with ``ψ = T_θ − M·S_θ·P``,
    ``P = cδ²/E − λδ²J0 + (L + δT)(1 − λδ²M)``: ψ has the sign of G_θ and the same roots, and
    without a running cost (c = 0) no exponential at all. Returns ``(ψ, dψ/dθ)``.
    """
    S = ct + st
    R = ct - st  # S_θ (and R_θ = −S)
    T = dc1 * ct + dc2 * st
    V = dc2 * ct - dc1 * st  # T_θ (and T_θθ = −T)
    M = 1.0 / (2.0 * sig2 + dl * S)
    ld2 = lam * dl * dl
    A = L + dl * T
    B = 1.0 - ld2 * M
    H = c * dl * dl * math.exp(ld2 * M) if c > 0.0 else 0.0
    P = H - ld2 * J0 + A * B
    Mt = -dl * M * M * R
    Pt = (H - A) * ld2 * Mt + dl * V * B
    return V - M * R * P, -T - Mt * R * P + M * S * P - M * R * Pt


@njit(cache=True)
def _newton_t(t, lo, hi, dc1, dc2, L, J0, sig2, lam, dl, c):
    """Safeguarded Newton steps on ψ in t = tan(θ/2) inside the bracket [lo, hi] from ``t``.

    u = ((1 − t²), 2t)/(1 + t²) is rational in t (no cos/sin) and dθ/dt = 2/(1 + t²). A step
    that leaves the bracket, or one where dψ/dt <= 0, is replaced by bisection; the bracket
    keeps ψ(lo) <= 0 < ψ(hi), so the iteration ends at a minimum of G, not a maximum.
    """
    for _ in range(_NEWTON_MAX):
        w = 1.0 / (1.0 + t * t)
        F1, F2 = _psi2((1.0 - t * t) * w, 2.0 * t * w, dc1, dc2, L, J0, sig2, lam, dl, c)
        if F1 > 0:
            hi = t
        else:
            lo = t
        F2 *= 2.0 * w
        tn = t - F1 / F2 if F2 > 0 else -1.0
        if not (lo <= tn <= hi):
            tn = 0.5 * (lo + hi)
            if hi - lo < 1e-15:
                return tn
        elif abs(tn - t) < _NEWTON_TOL:
            return tn
        t = tn
    return t


@njit(cache=True)
def _scan_g(dc1, dc2, L, J0, sig2, lam, dl, c):
    """The vectorised form's scan: G at the 5 angles; returns the best index j, G there, and the
    Newton start in t: the vertex of the parabola through the best point and its neighbours
    (where it is convex and inside the bracket t_j−1 .. t_j+1, else t_j)."""
    f0 = _obj2cs(_SCAN_C[0], _SCAN_S[0], dc1, dc2, L, J0, sig2, lam, dl, c)
    f1 = _obj2cs(_SCAN_C[1], _SCAN_S[1], dc1, dc2, L, J0, sig2, lam, dl, c)
    f2 = _obj2cs(_SCAN_C[2], _SCAN_S[2], dc1, dc2, L, J0, sig2, lam, dl, c)
    f3 = _obj2cs(_SCAN_C[3], _SCAN_S[3], dc1, dc2, L, J0, sig2, lam, dl, c)
    f4 = _obj2cs(_SCAN_C[4], _SCAN_S[4], dc1, dc2, L, J0, sig2, lam, dl, c)
    fs = (f0, f1, f2, f3, f4)
    jb = 0
    fb = f0
    for j in range(1, 5):
        if fs[j] < fb:
            fb = fs[j]
            jb = j
    lo = _SCAN_H[jb - 1] if jb > 0 else 0.0
    hi = _SCAN_H[jb + 1] if jb < 4 else _SCAN_H[4]
    jm = min(max(jb, 1), 3)
    x0, x1, x2 = _SCAN_H[jm - 1], _SCAN_H[jm], _SCAN_H[jm + 1]
    y0, y1, y2 = fs[jm - 1], fs[jm], fs[jm + 1]
    num = (x1 - x0) * (x1 - x0) * (y1 - y2) - (x1 - x2) * (x1 - x2) * (y1 - y0)
    den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
    t = _SCAN_H[jb]
    if den < 0.0:  # den = −(x1 − x0)(x2 − x1)(x2 − x0)·curvature: a convex parabola
        tv = x1 - 0.5 * num / den
        if lo <= tv <= hi:
            t = tv
    return jb, fb, t


@njit(cache=True)
def _inverse_hermite(x0, x1, y0, y1, g0, g1):
    """The root of ψ on [x0, x1] (ψ(x0) = y0 <= 0 < y1 = ψ(x1), slopes g0, g1 there) by cubic
    Hermite interpolation of the inverse function x(ψ) at ψ = 0; the secant root where a slope
    is not positive (the inverse is not monotone there)."""
    dy = y1 - y0
    s = -y0 / dy
    if not (g0 > 0.0 and g1 > 0.0):
        return x0 + s * (x1 - x0)
    s2 = s * s
    s3 = s2 * s
    x = ((2.0 * s3 - 3.0 * s2 + 1.0) * x0 + (s3 - 2.0 * s2 + s) * dy / g0
         + (3.0 * s2 - 2.0 * s3) * x1 + (s3 - s2) * dy / g1)
    return min(max(x, x0), x1)


@njit(cache=True)
def _scan_row(j, sig2, lam, dl, with_x):
    """The constants of :func:`_psi2` at the scan angle θ_j, the same at every node of a kernel
    call: ``(cos, sin, B, M·R, M·S − M_θ·R, λδ²·M_θ, δB, δ²e^(λδ²M))`` (the last 0 unless
    ``with_x``: only a running cost reads it). With them ψ (:func:`_scan_psi`) is 10
    operations and ψ_θ (:func:`_scan_dpsi`, needed only at the two ends of the bracket) 8 more."""
    ct, st = _SCAN_C[j], _SCAN_S[j]
    S = ct + st
    R = ct - st
    M = 1.0 / (2.0 * sig2 + dl * S)
    ld2 = lam * dl * dl
    B = 1.0 - ld2 * M
    Mt = -dl * M * M * R
    X2 = dl * dl * math.exp(ld2 * M) if with_x else 0.0
    return (ct, st, B, M * R, M * S - Mt * R, ld2 * Mt, dl * B, X2)


@njit(cache=True)
def _scan_table(sig2, lam, dl, with_x):
    """The rows of :func:`_scan_row` at the 5 scan angles (made once per kernel call)."""
    return (_scan_row(0, sig2, lam, dl, with_x), _scan_row(1, sig2, lam, dl, with_x),
            _scan_row(2, sig2, lam, dl, with_x), _scan_row(3, sig2, lam, dl, with_x),
            _scan_row(4, sig2, lam, dl, with_x))


@njit(cache=True)
def _scan_psi(r, dc1, dc2, L, nK, dl, c):
    """ψ of :func:`_psi2` at a scan angle from its row ``r`` (``nK`` = −λδ²J0)."""
    V = dc2 * r[0] - dc1 * r[1]
    A = L + dl * (dc1 * r[0] + dc2 * r[1])
    P = (c * r[7] if c > 0.0 else 0.0) + nK + A * r[2]
    return V - r[3] * P


@njit(cache=True)
def _scan_dpsi(r, dc1, dc2, L, nK, dl, c):
    """ψ_θ of :func:`_psi2` at a scan angle from its row ``r``: −T + P(MS − M_θR) − MR·P_θ with
    P_θ = (H − A)λδ²M_θ + δBV."""
    T = dc1 * r[0] + dc2 * r[1]
    V = dc2 * r[0] - dc1 * r[1]
    A = L + dl * T
    H = c * r[7] if c > 0.0 else 0.0
    P = H + nK + A * r[2]
    return -T + r[4] * P - r[3] * ((H - A) * r[5] + r[6] * V)


#: |x| up to which :func:`_expm1` sums the Taylor polynomial (degree 9: truncation below 4e-18
#: relative there); beyond it math.expm1
_EXPM1_POLY = 0.0625


@njit(cache=True)
def _expm1(x):
    """e^x − 1: for |x| <= :data:`_EXPM1_POLY` its Taylor polynomial by Horner's rule (the exact
    rule's τ is small at fine spacing: λτ ~ 1e-2 on the benchmarks; a few times cheaper than the
    library call, and within 2 ulp of it — tests compare), else math.expm1."""
    if -_EXPM1_POLY <= x <= _EXPM1_POLY:
        return x * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (
            1.0 / 120.0 + x * (1.0 / 720.0 + x * (1.0 / 5040.0 + x * (
                1.0 / 40320.0 + x * (1.0 / 362880.0)))))))))
    return math.expm1(x)


@njit(cache=True, error_model="numpy")
def _psi2t(t, dc1, dc2, L, J0, sig2, K, dl):
    """Without a running cost: ``ψ̂ = q·D²·ψ`` (:func:`_psi2`) as a polynomial in t = tan(θ/2),
    and dψ̂/dt — no division at all.

    With c' = 1 − t², s' = 2t, q = 1 + t² (so u = (c', s')/q) and D = 2σ²q + δ(c' + s') (so
    M = q/D), ψ = V − M·R·P turns into ``ψ̂ = V'D² + R'(KJ0·qD − (Lq + δT')(D − Kq))`` with
    K = λδ² and V', R', T' the numerators of V, R, T over q. qD² > 0: ψ̂ has the sign and the
    roots of ψ (and of G_θ).
    """
    t2 = t * t
    q = 1.0 + t2
    cp = 1.0 - t2
    sp = 2.0 * t
    R = cp - sp
    T = dc1 * cp + dc2 * sp
    V = dc2 * cp - dc1 * sp
    D = 2.0 * sig2 * q + dl * (cp + sp)
    Rt = -2.0 * (t + 1.0)
    Tt = 2.0 * (dc2 - dc1 * t)
    Vt = -2.0 * (dc1 + dc2 * t)
    Dt = 4.0 * sig2 * t + 2.0 * dl * (1.0 - t)
    X = L * q + dl * T
    Xt = 2.0 * t * L + dl * Tt
    Y = D - K * q
    Yt = Dt - 2.0 * K * t
    KJ = K * J0
    W = KJ * q * D - X * Y
    Wt = KJ * (2.0 * t * D + q * Dt) - Xt * Y - X * Yt
    D2 = D * D
    return V * D2 + R * W, Vt * D2 + 2.0 * V * D * Dt + Rt * W + R * Wt


@njit(cache=True, error_model="numpy")
def _obj2t(t, dc1, dc2, L, J0, sig2, lam, dl, c):
    """``(cos θ, sin θ, G)`` at t = tan(θ/2), G as :func:`_obj2cs` with one division for G:
    1/N = q/D, (L + δT)/N = (Lq + δT')/D (notation of :func:`_psi2t`)."""
    t2 = t * t
    q = 1.0 + t2
    cp = 1.0 - t2
    sp = 2.0 * t
    iD = 1.0 / (2.0 * sig2 * q + dl * (cp + sp))
    qd = q * iD
    em1 = _expm1(-lam * dl * dl * qd)
    G = c * dl * dl * qd + em1 * J0 + (1.0 + em1) * (L * q + dl * (dc1 * cp + dc2 * sp)) * iD
    iq = 1.0 / q
    return cp * iq, sp * iq, G


@njit(cache=True, error_model="numpy")
def _newton_g(t0, lo, hi, dc1, dc2, L, J0, sig2, lam, dl):
    """Without a running cost: one Newton step on ψ̂ (:func:`_psi2t`) from ``t0`` inside the
    bracket [lo, hi] (ψ(lo) <= 0 < ψ(hi)), and the minimum value G there.

    Returns ``(t, G, ok)``; ``ok`` is False (and the caller takes :func:`_newton_t`) unless the
    step stays inside the bracket (as shrunk by the sign of ψ̂(t0)) and is below
    :data:`_TAYLOR_STEP`. G is not evaluated at the new point but corrected from G(t0), which is
    computed alongside the step instead of after it (the serial chain per node is one evaluation
    shorter): with e = t0 − t* and f = G_t/ψ̂ = 2δE/(qD³), ``G(t0) − ½·f·ψ̂²/ψ̂'`` = G(t*) +
    O(e³·G‴) (the e² and the f'e³ terms cancel), below round-off for e < 4e-6.
    """
    F, Ft = _psi2t(t0, dc1, dc2, L, J0, sig2, lam * dl * dl, dl)
    t2 = t0 * t0
    q = 1.0 + t2
    cp = 1.0 - t2
    sp = 2.0 * t0
    iD = 1.0 / (2.0 * sig2 * q + dl * (cp + sp))
    em1 = _expm1(-lam * dl * dl * q * iD)
    G0 = em1 * J0 + (1.0 + em1) * (L * q + dl * (dc1 * cp + dc2 * sp)) * iD
    if not Ft > 0.0:
        return t0, G0, False
    step = F / Ft
    tn = t0 - step
    inside = (lo <= tn <= t0) if F > 0.0 else (t0 <= tn <= hi)
    if not (inside and abs(step) < _TAYLOR_STEP):
        return t0, G0, False
    return tn, G0 - dl * (1.0 + em1) * F * step * (iD * iD * iD) / q, True


@njit(cache=True)
def _exact_theta(dc1, dc2, L, J0, sig2, lam, dl, c, paper):
    """Minimise the 2-D objective over θ ∈ [0, π/4] (``dc1 <= dc2``): ``(cos θ, sin θ, G(θ))``.

    ``dc1, dc2`` are the lower differences per axis, ``L`` the diffusion term σ²/2·Σd; ``paper``
    adds the paper's direction as a candidate (it needs the differences to J(x) itself).

    The scalar twin of control._exact_2d (tests compare them, and both with dense scans over θ),
    on the same 5 scan angles θ_j = jπ/16, cheaper in four ways:

    * the scan reads the sign of G_θ (of :func:`_psi2`, rational without a running cost) at the
      5 angles instead of G itself. Where it shows one minimum (G_θ > 0 at θ = 0, or one change
      from − to +, or G_θ <= 0 at π/4) that is the bracket: the minimum itself at an end, else
      the interval [θ_k, θ_k+1] of the change. Elsewhere (several minima) it takes the
      vectorised form's path: the best of 5 values of G and the bracket θ_j ± π/16 around it.
    * Newton steps in the half-angle tangent t = tan(θ/2), whose roots are those of G_θ, start at
      the root of the cubic Hermite interpolant of the inverse of ψ on the bracket (from ψ and ψ'
      at its ends; multi-minimum path: the vertex of the parabola through the 3 best values),
      close enough that one step meets the stopping rule at almost every node.
    * without a running cost that one step is :func:`_newton_g`: on the division-free ψ̂, with
      G at the minimiser corrected from G at the start, which is computed alongside the step
      (the work per node is a chain of dependent operations: this shortens it); elsewhere, or
      where that step does not meet its rule, :func:`_newton_t` on ψ, then G at its result.
    * the minimiser, the scan's best (multi-minimum path) and the paper's direction are then
      compared by G as in the vectorised form; the paper's G (one division) is computed first,
      beside the scan.

    The kernels call :func:`_exact_theta_t` with the scan's constants made once.
    """
    return _exact_theta_t(_scan_table(sig2, lam, dl, c > 0.0), dc1, dc2, L, J0, sig2, lam, dl, c,
                          paper)


@njit(cache=True, error_model="numpy", inline="always")
def _exact_theta_t(tab, dc1, dc2, L, J0, sig2, lam, dl, c, paper):
    """:func:`_exact_theta` given the scan's constants ``tab`` (:func:`_scan_table`)."""
    havep = paper and dc1 < 0.0  # the paper's direction u ∝ (−dc1, max(−dc2, 0)); at dc1 >= 0 it
    g2 = -dc2 if dc2 < 0.0 else 0.0  # is θ = 0, never better than the scan's best
    gn = 1.0
    fp = 0.0
    if havep:
        gn = math.sqrt(dc1 * dc1 + g2 * g2)
        iDp = 1.0 / (2.0 * sig2 * gn + dl * (g2 - dc1))  # 1/N = gn/Dp
        gd = gn * iDp
        em1p = _expm1(-lam * dl * dl * gd)
        fp = (c * dl * dl * gd + em1p * J0
              + (1.0 + em1p) * (L * gn + dl * (dc2 * g2 - dc1 * dc1)) * iDp)
    nK = -(lam * dl * dl) * J0
    p0 = _scan_psi(tab[0], dc1, dc2, L, nK, dl, c)
    p1 = _scan_psi(tab[1], dc1, dc2, L, nK, dl, c)
    p2 = _scan_psi(tab[2], dc1, dc2, L, nK, dl, c)
    p3 = _scan_psi(tab[3], dc1, dc2, L, nK, dl, c)
    p4 = _scan_psi(tab[4], dc1, dc2, L, nK, dl, c)
    ps = (p0, p1, p2, p3, p4)
    nmin = 0
    k = -1
    if p0 > 0.0:
        nmin += 1
    if p4 <= 0.0:
        nmin += 1
        k = 4
    for j in range(4):
        if ps[j] <= 0.0 < ps[j + 1]:
            nmin += 1
            k = j
    if nmin == 1 and (p0 > 0.0 or k == 4):  # the minimum at an end
        ct, st, ft = _obj2t(0.0 if p0 > 0.0 else _SCAN_H[4], dc1, dc2, L, J0, sig2, lam, dl, c)
    elif nmin == 1:  # in [θ_k, θ_k+1]
        lo, hi = _SCAN_H[k], _SCAN_H[k + 1]
        t0 = _inverse_hermite(lo, hi, ps[k], ps[k + 1],
                              _scan_dpsi(tab[k], dc1, dc2, L, nK, dl, c) * _SCAN_W2[k],
                              _scan_dpsi(tab[k + 1], dc1, dc2, L, nK, dl, c) * _SCAN_W2[k + 1])
        ok = False
        if c == 0.0:
            t, ft, ok = _newton_g(t0, lo, hi, dc1, dc2, L, J0, sig2, lam, dl)
        if ok:
            w = 1.0 / (1.0 + t * t)
            ct, st = (1.0 - t * t) * w, 2.0 * t * w
        else:
            t = _newton_t(t0, lo, hi, dc1, dc2, L, J0, sig2, lam, dl, c)
            ct, st, ft = _obj2t(t, dc1, dc2, L, J0, sig2, lam, dl, c)
    else:
        jb, fb, t0 = _scan_g(dc1, dc2, L, J0, sig2, lam, dl, c)
        t = _newton_t(t0, _SCAN_H[jb - 1] if jb > 0 else 0.0,
                      _SCAN_H[jb + 1] if jb < 4 else _SCAN_H[4], dc1, dc2, L, J0, sig2, lam, dl, c)
        ct, st, ft = _obj2t(t, dc1, dc2, L, J0, sig2, lam, dl, c)
        if not ft <= fb:
            ct, st, ft = _SCAN_C[jb], _SCAN_S[jb], fb
    if havep and fp < ft:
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


@njit(cache=True, inline="always")
def _lower(dm, dp):  # pragma: no cover - compiled
    """Along one axis: the lower of the differences to x − e and x + e and the direction towards
    it (+1 for x + e, which wins a tie) — the upwind choice of every 2-D kernel (the sweeps and
    the improvement here, the σ = 0 grid pass, the persistent state's policy)."""
    if dp <= dm:
        return dp, 1.0
    return dm, -1.0


@njit(cache=True, inline="always")
def _paper_u2(a0, a1):  # pragma: no cover - compiled
    """The paper rule's |u| in 2-D from the lower differences ``a0``, ``a1`` along each axis: the
    normalised descent direction (−a_i)⁺ / |(−a)⁺|, or the axis of the lower difference (axis 0
    on a tie) where no difference is negative."""
    g0 = -a0 if a0 < 0.0 else 0.0
    g1 = -a1 if a1 < 0.0 else 0.0
    norm2 = g0 * g0 + g1 * g1
    if norm2 > 0.0:
        nrm = math.sqrt(norm2)
        u0, u1 = g0 / nrm, g1 / nrm
    elif a1 < a0:
        u0, u1 = 0.0, 1.0
    else:
        u0, u1 = 1.0, 0.0
    return u0, u1


@njit(cache=True, inline="always")
def _node2(dm0, dp0, dm1, dp1, J0, L, sig2, lam, dl, c, exact, tab):
    """2-D form of :func:`_node_update` in scalar locals: the differences to x ∓ e_0, x ∓ e_1 and
    the diffusion term ``L`` = σ²/2·Σd; ``tab`` the exact rule's scan constants
    (:func:`_scan_table`). Returns ``(|u_0|, |u_1|, sign_0, sign_1, BJ − J, N)``.

    The paper's rule is the generic update's arithmetic operation for operation (bit-identical);
    the exact rule returns the objective value of :func:`_exact_theta` at its minimiser as BJ − J.
    """
    a0, s0 = _lower(dm0, dp0)
    a1, s1 = _lower(dm1, dp1)
    if exact:
        first = a0 <= a1  # the axis with the lower neighbour first
        dc1, dc2 = (a0, a1) if first else (a1, a0)
        if sig2 == 0.0 and c == 0.0 and J0 + dc1 < 0.0:
            rho = _exact_rho0(J0 + dc1, dc2 - dc1, lam, dl)
            q = math.sqrt(1.0 - 2.0 * rho + 2.0 * rho * rho)
            v1, v2 = (1.0 - rho) / q, rho / q
        else:
            v1, v2, G = _exact_theta_t(tab, dc1, dc2, L, J0, sig2, lam, dl, c, True)
            u0, u1 = (v1, v2) if first else (v2, v1)
            return u0, u1, s0, s1, G, 2.0 * sig2 + dl * (v1 + v2)
        u0, u1 = (v1, v2) if first else (v2, v1)
    else:
        u0, u1 = _paper_u2(a0, a1)
    flow = dl * u0 * a0 + dl * u1 * a1
    N = 2.0 * sig2 + dl * (u0 + u1)
    tau = dl * dl / N
    em1 = math.expm1(-lam * tau)
    return u0, u1, s0, s1, c * tau + em1 * J0 + (1.0 + em1) * (L + flow) / N, N


@njit(cache=True, inline="always")
def _advect(adv_out, k, j, sign, w):
    """Advective weight ``w`` = δ|u_i| on the column of the neighbour u points to (j = 2i: x − e_i
    when sign < 0, j + 1 = x + e_i when sign > 0), 0 on the other."""
    if sign > 0:
        adv_out[k, j] = 0.0
        adv_out[k, j + 1] = w
    else:
        adv_out[k, j] = w
        adv_out[k, j + 1] = 0.0


@njit(cache=True)
def _improve2(base_ext, u_ext, nbr, free_flat, sig2, lam, dl, cost, cstride, exact, deviation,
              u_out, adv_out, N_out, inc_out):
    """2-D :func:`_improve_all` (scalar locals; the running cost is ``cost[k·cstride]``)."""
    tab = _scan_table(sig2, lam, dl, True)
    for k in range(free_flat.size):
        x = free_flat[k]
        b0 = base_ext[x]
        v0 = u_ext[x]
        q0, q1, q2, q3 = nbr[k, 0], nbr[k, 1], nbr[k, 2], nbr[k, 3]
        e0 = u_ext[q0] - v0
        e1 = u_ext[q1] - v0
        e2 = u_ext[q2] - v0
        e3 = u_ext[q3] - v0
        d0 = (base_ext[q0] - b0) + e0
        d1 = (base_ext[q1] - b0) + e1
        d2 = (base_ext[q2] - b0) + e2
        d3 = (base_ext[q3] - b0) + e3
        s = (e0 + e1 + e2 + e3) if deviation else (d0 + d1 + d2 + d3)
        ua0, ua1, s0, s1, inc, N = _node2(d0, d1, d2, d3, b0 + v0, 0.5 * sig2 * s, sig2, lam, dl,
                                          cost[k * cstride], exact, tab)
        u_out[k, 0] = s0 * ua0
        u_out[k, 1] = s1 * ua1
        _advect(adv_out, k, 0, s0, dl * ua0)
        _advect(adv_out, k, 2, s1, dl * ua1)
        N_out[k] = N
        inc_out[k] = inc


#: :func:`improve_all` on 2-D grids of at least this many free nodes runs :func:`_improve2` on
#: PARALLEL_CHUNKS pieces of the node list in numba's threads (the nodes are independent, so the
#: result is the serial kernel's, bit for bit). The kernel alone (1024² maze, σ = 50, median of
#: 15 interleaved): paper rule 33 → 17 ms, exact rule 101 → 70 ms per call on 2 cores; whole
#: solves, interleaved in one process on this shared machine: σ = 50 0.94× (paired medians of 8
#: and 10), 512² σ = 1 1.00×, 1024² σ = 0.5 0.96–1.04×. It is compute-bound; the memory-bound
#: products, smoothers and the evaluation system stay serial (threaded, they were no faster:
#: docs/architecture.md), and the sweeps are sequential. Below PARALLEL_MIN a thread's start-up
#: would cost more than it saves.
PARALLEL_MIN = 100_000
PARALLEL_CHUNKS = 16


@njit(cache=True, inline="always")
def chunk_bounds(ch, m, chunks):
    """The ``ch``-th of ``chunks`` consecutive pieces of ``range(m)``: ``(a, b)``, maybe empty
    (the threaded kernels' split: here, and the harmonic planner's policy kernels)."""
    step = (m + chunks - 1) // chunks
    a = ch * step
    return a, min(m, a + step)


@njit(cache=True, parallel=True)
def _improve2_chunks(base_ext, u_ext, nbr, free_flat, sig2, lam, dl, cost, cstride, exact,
                     deviation, u_out, adv_out, N_out, inc_out, chunks):
    """:func:`_improve2` on ``chunks`` consecutive pieces of the nodes, in parallel."""
    m = free_flat.size
    for ch in prange(chunks):
        a, b = chunk_bounds(ch, m, chunks)
        if a < b:
            _improve2(base_ext, u_ext, nbr[a:b], free_flat[a:b], sig2, lam, dl,
                      cost[a * cstride:], cstride, exact, deviation, u_out[a:b], adv_out[a:b],
                      N_out[a:b], inc_out[a:b])


def _cost_array(cost, m):
    """The running cost as ``(array, stride)``: a scalar is one element read at stride 0."""
    c = np.asarray(cost, dtype=float)
    if c.ndim == 0:
        return c.reshape(1), 0
    return np.ascontiguousarray(np.broadcast_to(c, (m,))), 1


def improve_all(base_ext, u_ext, st, sigma, lam, spacing, cost, exact: bool, deviation: bool):
    """numba fast path of ``_Problem.step`` (all nodes): returns ``(u, adv, N, inc)``.

    2-D grids take the scalar kernel :func:`_improve2`, other dimensions the generic one.
    """
    m, n = st.m, st.ndim
    u = np.empty((m, n))
    adv = np.empty((m, 2 * n))
    N = np.empty(m)
    inc = np.empty(m)
    if n == 2:
        c, cstride = _cost_array(cost, m)
        args = (base_ext, u_ext, st.nbr, st.free_flat, float(sigma) ** 2, float(lam),
                float(spacing), c, cstride, bool(exact), bool(deviation), u, adv, N, inc)
        if m >= PARALLEL_MIN:
            _improve2_chunks(*args, PARALLEL_CHUNKS)
        else:
            _improve2(*args)
        return u, adv, N, inc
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


#: The sweeps' paper-rule update takes ``expm1(−λτ)`` (τ = δ²/N) from its Taylor polynomial of
#: degree 9 (:func:`_em1_poly`) when every node's |λτ| is at most EM1_POLY_MAX (λδ²/(2σ² + δ) ≤
#: EM1_POLY_MAX, checked once per call; γ = 0.99 on a unit grid: 0.0067 at σ = 0.5): the
#: truncation is below 3·10⁻¹⁷ of the value there, and the library call was ~15 % of a node's
#: cost (1024² maze, σ = 0.5, 2 sweeps, the best of 15 interleaved calls: 73–81 → 67–69 ms).
#: Elsewhere it calls ``math.expm1``. The
#: sweeps only move the iterate towards the fixed point (the Bellman residual, by
#: :func:`improve_all`'s exact arithmetic, decides convergence), so a last-bit difference from
#: :func:`_node2` changes no answer beyond the solve's tolerance.
EM1_POLY_MAX = 0.08


@njit(cache=True, inline="always")
def _em1_poly(t):  # pragma: no cover - compiled
    """``expm1(t)`` by Horner's rule on its Taylor polynomial of degree 9 (|t| ≤ EM1_POLY_MAX)."""
    return t * (1.0 + t * (1.0 / 2.0 + t * (1.0 / 6.0 + t * (1.0 / 24.0 + t * (
        1.0 / 120.0 + t * (1.0 / 720.0 + t * (1.0 / 5040.0 + t * (1.0 / 40320.0 + t * (
            1.0 / 362880.0)))))))))


@njit(cache=True, inline="always")
def _paper2_inc(d0, d1, d2, d3, J0, lp, half, two, dl, dd, lam, c, poly):  # pragma: no cover
    """BJ − J of the paper's rule at a 2-D node (:func:`_node2`'s arithmetic; ``half`` = σ²/2,
    ``two`` = 2σ², ``dd`` = δ², ``lp`` the base's difference sum taken out of the diffusion)."""
    L = half * ((d0 + d1 + d2 + d3) - lp)
    a0 = d1 if d1 <= d0 else d0  # _lower's value, without its direction
    a1 = d3 if d3 <= d2 else d2
    u0, u1 = _paper_u2(a0, a1)
    flow = dl * u0 * a0 + dl * u1 * a1
    N = two + dl * (u0 + u1)
    tau = dd / N
    em1 = _em1_poly(-lam * tau) if poly else math.expm1(-lam * tau)
    return c * tau + em1 * J0 + (1.0 + em1) * (L + flow) / N


@njit(cache=True, inline="always")
def _exact2_inc(d0, d1, d2, d3, J0, L, sig2, lam, dl, c, tab):  # pragma: no cover - compiled
    """BJ − J of the exact rule at a 2-D node for the sweeps: :func:`_node2`'s value without the
    paper's direction as a candidate (σ > 0). That candidate guards the improvement step's
    minimiser; it never won by more than round-off in a sweep (1024² room, σ = 1: the swept
    fields agree to 1.1e-16 after 2 sweeps) and cost ~10 % of the kernel (its square root,
    division and exponential)."""
    if sig2 == 0.0:
        return _node2(d0, d1, d2, d3, J0, L, sig2, lam, dl, c, True, tab)[4]
    a0 = d1 if d1 <= d0 else d0
    a1 = d3 if d3 <= d2 else d2
    dc1, dc2 = (a0, a1) if a0 <= a1 else (a1, a0)
    return _exact_theta_t(tab, dc1, dc2, L, J0, sig2, lam, dl, c, False)[2]


@njit(cache=True)
def _sweeps2_run(ext, order, nbr, free_flat, sig2, lam, dl, cost, cstride, exact, nsweeps, local,
                 lap, lstride, poly):  # pragma: no cover - compiled
    """The loop of :func:`_sweeps2`: the paper rule by :func:`_paper2_inc` (``expm1`` from
    :func:`_em1_poly` where ``poly``, else ``math.expm1``: bit for bit :func:`_node2` then), the
    exact rule by :func:`_exact2_inc`."""
    m = order.size
    D = PREFETCH_AHEAD
    half = 0.5 * sig2
    two = 2.0 * sig2
    dd = dl * dl
    tab = _scan_table(sig2, lam, dl, True)
    for _ in range(nsweeps):
        for kk in range(m):
            if kk + 2 * D < m:
                k2 = order[kk + 2 * D]
                _prefetch(nbr, k2)
                _prefetch(free_flat, k2)
            if kk + D < m:
                k1 = order[kk + D]
                _prefetch(ext, free_flat[k1])
                _prefetch(ext, nbr[k1, 0])
                _prefetch(ext, nbr[k1, 1])
            k = order[kk]
            x = free_flat[k]
            q0, q1, q2, q3 = nbr[k, 0], nbr[k, 1], nbr[k, 2], nbr[k, 3]
            c = cost[k * cstride]
            lp = lap[kk * lstride]
            J0 = ext[x]
            for _l in range(local):
                d0 = ext[q0] - J0
                d1 = ext[q1] - J0
                d2 = ext[q2] - J0
                d3 = ext[q3] - J0
                if exact:
                    inc = _exact2_inc(d0, d1, d2, d3, J0, half * ((d0 + d1 + d2 + d3) - lp),
                                      sig2, lam, dl, c, tab)
                else:
                    inc = _paper2_inc(d0, d1, d2, d3, J0, lp, half, two, dl, dd, lam, c, poly)
                J0 += inc
                ext[x] = J0  # at once: a reflecting link is a neighbour that is x itself
                if abs(inc) < 1e-16:
                    break


@njit(cache=True)
def _sweeps2_paper(ext, order, nbr, free_flat, sig2, lam, dl, cost, cstride, nsweeps, local,
                   lap, lstride, poly):  # pragma: no cover - compiled
    """:func:`_sweeps2_run` for the paper's rule with ``poly`` given (tests pin it)."""
    _sweeps2_run(ext, order, nbr, free_flat, sig2, lam, dl, cost, cstride, False, nsweeps, local,
                 lap, lstride, poly)


@njit(cache=True)
def _sweeps2(ext, order, nbr, free_flat, sig2, lam, dl, cost, cstride, exact, nsweeps, local,
             lap, lstride):
    """2-D :func:`_sweeps` (scalar locals; the running cost is ``cost[k·cstride]``). The
    diffusion term is σ²/2·(Σ_j d_j − ``lap[kk·lstride]``) at the kk-th node of ``order``: 0 in
    the standard form; in the deviation form the base Φ's own difference sum Σ_j (Φ_j − Φ_0) of
    node ``order[kk]`` (given in sweep order: read in the node's order it cost 20 % more), so
    that the term is U's alone, as in :func:`_improve2` (the evaluations' fixed point).
    The paper's rule takes ``expm1`` by polynomial where EM1_POLY_MAX allows."""
    poly = (not exact) and lam * dl * dl <= EM1_POLY_MAX * (2.0 * sig2 + dl)
    _sweeps2_run(ext, order, nbr, free_flat, sig2, lam, dl, cost, cstride, exact, nsweeps, local,
                 lap, lstride, poly)


@njit(cache=True)
def _pack_order_keys(raw, bits, keys):  # pragma: no cover - compiled
    """``keys[k]``: the order-preserving unsigned image of the float64 whose bits are ``raw[k]``
    (sign bit flipped for x ≥ 0, every bit for x < 0), its lowest ``bits`` bits replaced by k."""
    low = (np.uint64(1) << np.uint64(bits)) - np.uint64(1)
    top = np.uint64(1) << np.uint64(63)
    for k in range(raw.size):
        b = raw[k]
        b = ~b if b & top else b | top
        keys[k] = (b & ~low) | np.uint64(k)


def sweep_order(values) -> np.ndarray:
    """The nodes in increasing order of ``values`` (m,), as int64 — the sweeps' order.

    One sort of 64-bit keys (:func:`_pack_order_keys`: the value's order-preserving image with
    the node index in its lowest ⌈log₂ m⌉ bits; NumPy's ``sort`` of integers, vectorised) instead
    of ``argsort`` (1024² maze, 829,430 nodes: 12–15 ms against 28–33 ms). Values that agree in all
    but those low bits (relative 2^(⌈log₂ m⌉ − 52): 2·10⁻¹⁰ at a million nodes) come in index
    order; the order is a heuristic of the sweeps (upwind first), not part of any answer.
    """
    v = np.ascontiguousarray(values, dtype=np.float64)
    m = v.size
    bits = max(1, int(m - 1).bit_length())
    keys = np.empty(m, dtype=np.uint64)
    _pack_order_keys(v.view(np.uint64), bits, keys)
    keys.sort()
    keys &= np.uint64((1 << bits) - 1)
    return keys.view(np.int64)


def upwind_sweeps(ext, st, sigma, lam, spacing, cost, exact: bool, nsweeps: int = 2,
                  local: int = 4, lap=None) -> None:
    """Run ``nsweeps`` upwind-ordered Gauss–Seidel sweeps in place on the extended vector ``ext``.

    ``ext`` holds J on every node plus the edge slot (see :class:`hjbplan.stencil.Stencil`);
    ``cost`` is the running cost, a number or one per free node (m,). 2-D grids take the scalar
    kernel :func:`_sweeps2`, other dimensions the generic one (standard formulation only).
    ``lap`` (m,), 2-D only: the deviation form's Σ_j (Φ_j − Φ_0) per node (see :func:`_sweeps2`).
    """
    order = sweep_order(ext[st.free_flat])
    if st.ndim == 2:
        c, cstride = _cost_array(cost, st.m)
        lp, lstride = (np.zeros(1), 0) if lap is None else (np.asarray(lap, float)[order], 1)
        _sweeps2(ext, order, st.nbr, st.free_flat, float(sigma) ** 2, float(lam), float(spacing),
                 c, cstride, bool(exact), int(nsweeps), int(local), lp, lstride)
        return
    if lap is not None:
        raise ValueError("deviation-form sweeps (lap=) are 2-D only")
    c = np.broadcast_to(np.asarray(cost, float), (st.m,)).copy()
    _sweeps(ext, order, np.ascontiguousarray(st.nbr), np.ascontiguousarray(st.free_flat),
            st.ndim, float(sigma) ** 2, float(lam), float(spacing), c, False, int(nsweeps),
            int(local))  # the exact rule outside 2-D sweeps with the paper's (callers skip it)


def ordered_upwind(world, st, lam: float, cost, exact: bool):
    """σ = 0 value on the free nodes (m,): see :func:`hjbplan.chain._ordered.ordered_upwind`."""
    from ._ordered import ordered_upwind as _ou

    return _ou(world, st, lam, cost, exact)
