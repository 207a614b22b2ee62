"""Compiled descent of one 2-D path (numba): the scalar twin of the vectorised NumPy loop.

Every function here is a line-by-line scalar port of its NumPy twin in :mod:`._descent_moves`
and :mod:`._cells` (the reference): the same integrator, face sliding, escape at nodes, probes,
obstacle step halving and stall windows, on one path at a time and without temporaries, so a
path costs about a microsecond per step instead of the NumPy loop's per-call overheads.
``tests/test_descent_kernel.py`` compares the two on mazes, corridors and open fields.

Index space: a point is ``(p0, p1)`` in axis order (row, column); corner ``c`` of a cell has bit
``i`` set for the upper node along axis ``i``. Outcome codes: 0 goal, 1 obstacle, 2 stalled,
3 flat, 4 max_length (the order of :data:`hjbplan.paths.outcome.ORDER`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["AVAILABLE", "trace_2d", "values_2d"]

from ..chain._sweep import AVAILABLE, njit  # the package's optional-numba switch

_EPS = 2.220446049250313e-16


@njit(cache=True)
def _node(v, i0, i1, s0, s1, per0, per1, fill):
    if per0:
        i0 = i0 % s0
    if per1:
        i1 = i1 % s1
    if i0 < 0 or i0 >= s0 or i1 < 0 or i1 >= s1:
        return fill
    return v[i0, i1]


@njit(cache=True)
def _cell(p, s, per):
    """(lower node, fraction) along one axis, as ``cell_corners`` clamps it."""
    q = p
    if not per:
        q = min(max(p, -1.0), s - 0.0)
    lo = math.floor(q)
    if not per:
        lo = min(lo, s - 1.0)
    return int(lo), q - lo


@njit(cache=True)
def _corners(v, p0, p1, per0, per1, fill):
    s0, s1 = v.shape[0], v.shape[1]
    l0, f0 = _cell(p0, s0, per0)
    l1, f1 = _cell(p1, s1, per1)
    c0 = _node(v, l0, l1, s0, s1, per0, per1, fill)
    c1 = _node(v, l0 + 1, l1, s0, s1, per0, per1, fill)
    c2 = _node(v, l0, l1 + 1, s0, s1, per0, per1, fill)
    c3 = _node(v, l0 + 1, l1 + 1, s0, s1, per0, per1, fill)
    return c0, c1, c2, c3, f0, f1


@njit(cache=True)
def _value(v, p0, p1, per0, per1, fill):
    c0, c1, c2, c3, f0, f1 = _corners(v, p0, p1, per0, per1, fill)
    return (1 - f0) * (1 - f1) * c0 + f0 * (1 - f1) * c1 + (1 - f0) * f1 * c2 + f0 * f1 * c3


@njit(cache=True)
def _policy(pol, p0, p1, per0, per1):
    """Interpolated policy (fill 0 beyond the edge)."""
    s0, s1 = pol.shape[0], pol.shape[1]
    l0, f0 = _cell(p0, s0, per0)
    l1, f1 = _cell(p1, s1, per1)
    w0 = (1 - f0) * (1 - f1)
    w1 = f0 * (1 - f1)
    w2 = (1 - f0) * f1
    w3 = f0 * f1
    out0 = 0.0
    out1 = 0.0
    for c in range(4):
        i0 = l0 + (c & 1)
        i1 = l1 + ((c >> 1) & 1)
        if per0:
            i0 = i0 % s0
        if per1:
            i1 = i1 % s1
        if i0 < 0 or i0 >= s0 or i1 < 0 or i1 >= s1:
            continue
        w = w0 if c == 0 else (w1 if c == 1 else (w2 if c == 2 else w3))
        out0 += w * pol[i0, i1, 0]
        out1 += w * pol[i0, i1, 1]
    return out0, out1


@njit(cache=True)
def _field(v, pol, has_pol, source, p0, p1, per0, per1, fill, rtol):
    """Unit direction (d0, d1), ok, from_policy, unresolved (u0, u1): ``_Field.__call__``."""
    d0 = 0.0
    d1 = 0.0
    ok = False
    u0 = False
    u1 = False
    if source != 2:
        c0, c1, c2, c3, f0, f1 = _corners(v, p0, p1, per0, per1, fill)
        g0 = -(1 - f1) * c0 + (1 - f1) * c1 - f1 * c2 + f1 * c3
        g1 = -(1 - f0) * c0 - f0 * c1 + (1 - f0) * c2 + f0 * c3
        scale = max(max(abs(c0), abs(c1)), max(abs(c2), abs(c3)))
        r0 = max(abs(c1 - c0), abs(c3 - c2))
        r1 = max(abs(c2 - c0), abs(c3 - c1))
        u0 = not (r0 > rtol * scale)
        u1 = not (r1 > rtol * scale)
        if u0:
            g0 = 0.0
        if u1:
            g1 = 0.0
        gn = math.sqrt(g0 * g0 + g1 * g1)
        if gn > 0 and math.isfinite(gn):
            ok = True
            d0 = -g0 / gn
            d1 = -g1 / gn
    fp = False
    if has_pol and source != 1 and not ok:
        q0, q1 = _policy(pol, p0, p1, per0, per1)
        pn = math.sqrt(q0 * q0 + q1 * q1)
        if pn > 1e-9:
            d0 = q0 / pn
            d1 = q1 / pn
            ok = True
            fp = True
            u0 = False
            u1 = False
    return d0, d1, ok, fp, u0, u1


@njit(cache=True)
def _lookup(kind, labels, i0, i1, per0, per1):
    s0, s1 = kind.shape[0], kind.shape[1]
    if per0:
        i0 = i0 % s0
    if per1:
        i1 = i1 % s1
    if i0 < 0 or i0 >= s0 or i1 < 0 or i1 >= s1:
        return 1, 0
    return int(kind[i0, i1]), int(labels[i0, i1])


@njit(cache=True)
def _slab(a, d, cell):
    """Entry/exit parameter of a segment along one axis through the cell [cell ± 1/2]."""
    if d == 0:
        inside = (a >= cell - 0.5) and (a <= cell + 0.5)
        return (-np.inf, np.inf) if inside else (np.inf, -np.inf)
    t1 = (cell - 0.5 - a) / d
    t2 = (cell + 0.5 - a) / d
    return min(t1, t2), max(t1, t2)


@njit(cache=True)
def _first_hit(kind, labels, a0, a1, b0, b1, per0, per1):
    """First boundary cell entered by a→b: (t, kind, label); ``_first_hit`` of ``_cells``."""
    d0 = b0 - a0
    d1 = b1 - a1
    ca0 = math.floor(a0 + 0.5)
    ca1 = math.floor(a1 + 0.5)
    cb0 = math.floor(b0 + 0.5)
    cb1 = math.floor(b1 + 0.5)
    lo0 = min(ca0, cb0)
    lo1 = min(ca1, cb1)
    sp0 = ca0 != cb0
    sp1 = ca1 != cb1
    best_t = np.inf
    best_k = 0
    best_l = 0
    for c in range(4):
        o0 = c & 1
        o1 = (c >> 1) & 1
        if (o0 and not sp0) or (o1 and not sp1):
            continue
        cell0 = lo0 + o0
        cell1 = lo1 + o1
        k, lab = _lookup(kind, labels, int(cell0), int(cell1), per0, per1)
        if k == 0:
            continue
        lt0, ht0 = _slab(a0, d0, cell0)
        lt1, ht1 = _slab(a1, d1, cell1)
        te = max(max(lt0, lt1), 0.0)
        tx = min(min(ht0, ht1), 1.0)
        hit = (te < tx) or (te == tx and te > 0)
        if hit and (te < best_t or (te == best_t and k == 2)):
            best_t = te
            best_k = k
            best_l = lab
    return best_t, best_k, best_l


@njit(cache=True)
def _wrap(p, s, per):
    if not per:
        return p
    q = p + 0.5
    return q - s * math.floor(q / s) - 0.5


@njit(cache=True)
def _min_image(dx, s, per):
    if not per:
        return dx
    return dx - s * np.round(dx / s)


@njit(cache=True)
def _slide(v, pol, has_pol, src, per0, per1, fill, rtol, x0, x1, y0, y1, d0, d1, e0, e1, h, hmax):
    """``_slide`` for one point: (slid, end0, end1, stalled, flat, from_policy)."""
    c0 = (math.floor(x0) != math.floor(y0)) and (d0 * e0 < 0)
    c1 = (math.floor(x1) != math.floor(y1)) and (d1 * e1 < 0)
    if not (c0 or c1):
        return False, x0, x1, False, False, False
    s0 = x0
    s1 = x1
    if c0:
        s0 = math.floor(x0) if d0 < 0 else math.floor(x0) + 1.0
    if c1:
        s1 = math.floor(x1) if d1 < 0 else math.floor(x1) + 1.0
    snap = math.sqrt((s0 - x0) ** 2 + (s1 - x1) ** 2) > 0
    t0, t1, okt, polt, un0, un1 = _field(v, pol, has_pol, src, s0, s1, per0, per1, fill, rtol)
    a0 = 0.0 if c0 else t0
    a1 = 0.0 if c1 else t1
    tn = math.sqrt(a0 * a0 + a1 * a1)
    moving = okt and tn > 1e-13
    if moving:
        a0 /= tn
        a1 /= tn
    reach = 1.0 if ((c0 != c1) and (not polt) and h >= hmax * (1 - 1e-12)) else h
    st0 = reach * a0
    st1 = reach * a1
    line0 = math.floor(s0) + 1.0 if st0 > 0 else math.ceil(s0) - 1.0
    line1 = math.floor(s1) + 1.0 if st1 > 0 else math.ceil(s1) - 1.0
    tl0 = (line0 - s0) / st0 if st0 != 0 else np.inf
    tl1 = (line1 - s1) / st1 if st1 != 0 else np.inf
    tmin = min(tl0, tl1)
    jmin = 0 if tl0 <= tl1 else 1
    tt = min(tmin, 1.0)
    e_0 = s0 + tt * st0
    e_1 = s1 + tt * st1
    if tmin < 1.0:
        if jmin == 0:
            e_0 = line0
        else:
            e_1 = line1
    if snap:
        b0, b1 = s0, s1
    elif moving:
        b0, b1 = e_0, e_1
    else:
        b0, b1 = s0, s1
    vanish = (not snap) and (not moving)
    fl = vanish and ((not okt) or (un0 and not c0) or (un1 and not c1))
    return True, b0, b1, vanish and not fl, fl, polt and not snap


@njit(cache=True)
def _escape(v, pol, has_pol, src, per0, per1, fill, rtol, x0, x1, h):
    """``_escape`` for one point: (moved, end0, end1)."""
    f0 = x0 == np.round(x0)
    f1 = x1 == np.round(x1)
    j0 = _value(v, x0, x1, per0, per1, fill)
    best = j0 - 4 * _EPS * max(abs(j0), 1e-300)
    b0 = x0
    b1 = x1
    moved = False
    eps = 1e-9
    for c in range(4):
        g0 = 1.0 if c & 1 else -1.0
        g1 = 1.0 if (c >> 1) & 1 else -1.0
        d0, d1, ok, _, _, _ = _field(v, pol, has_pol, src, x0 + eps * g0, x1 + eps * g1, per0, per1,
                                     fill, rtol)
        in0 = (not f0) or d0 * g0 >= 0
        in1 = (not f1) or d1 * g1 >= 0
        for k in range(-1, 2):
            q0 = d0
            q1 = d1
            if k == 0:
                q0 = 0.0
                use = ok and f0 and in1
            elif k == 1:
                q1 = 0.0
                use = ok and f1 and in0
            else:
                use = ok and in0 and in1
            nc = math.sqrt(q0 * q0 + q1 * q1)
            if not (use and nc > 1e-13):
                continue
            e0 = x0 + h * q0 / nc
            e1 = x1 + h * q1 / nc
            je = _value(v, e0, e1, per0, per1, fill)
            if je < best:
                best = je
                b0 = e0
                b1 = e1
                moved = True
    return moved, b0, b1


@njit(cache=True)
def _probe(v, kind, labels, per0, per1, fill, x0, x1, ref, radii):
    """``_probe`` for one point: (found, end0, end1, segment length)."""
    best = ref - 16 * _EPS * max(abs(ref), 1e-300)
    b0 = x0
    b1 = x1
    blen = 0.0
    found = False
    r2 = 1.0 / math.sqrt(2.0)
    for r in radii:
        for q in range(9):
            if q == 4:
                continue
            u0 = float(q // 3 - 1)
            u1 = float(q % 3 - 1)
            if u0 != 0 and u1 != 0:
                u0 *= r2
                u1 *= r2
            e0 = x0 + r * u0
            e1 = x1 + r * u1
            _, k, _ = _first_hit(kind, labels, x0, x1, e0, e1, per0, per1)
            je = _value(v, e0, e1, per0, per1, fill)
            if k == 0 and je < best:
                best = je
                b0 = e0
                b1 = e1
                blen = r
                found = True
    return found, b0, b1, blen


@njit(cache=True)
def _push(buf, k, p0, p1):
    if k >= buf.shape[0]:
        nb = np.empty((2 * buf.shape[0], 2))
        nb[:k] = buf[:k]
        buf = nb
    buf[k, 0] = p0
    buf[k, 1] = p1
    return buf, k + 1


@njit(cache=True)
def trace_2d(v, fill, kind, labels, pol, has_pol, source, integrator, per0, per1, x0, x1,
             h_max, h_min, win, rad, max_length, max_iter, rtol, radii, sp, auto):
    """Follow one path from index point (x0, x1) to its end.

    Parameters are those of the NumPy loop in index units (``h_max``, ``h_min``, ``radii``) and
    metres (``win``, ``rad``, ``max_length``, ``sp`` the spacing); ``source`` 0 auto, 1 gradient,
    2 policy; ``integrator`` 0 rk2, 1 rk4, 2 euler; ``auto`` is ``direction == "auto"``.

    Returns (points (k, 2) in index space, length m, outcome code, goal label, policy steps).
    """
    # The body is the NumPy loop of trajectory.descend for one path, kept as one function so
    # that numba compiles the whole step without calls across the boundary (~150 lines).
    s0 = float(v.shape[0])
    s1 = float(v.shape[1])
    buf = np.empty((256, 2))
    buf, k = _push(buf, 0, x0, x1)
    length = 0.0
    pol_steps = 0
    i0 = int(math.floor(x0 + 0.5))
    i1 = int(math.floor(x1 + 0.5))
    k0, lab0 = _lookup(kind, labels, i0, i1, per0, per1)
    if k0 == 2:
        return buf[:k].copy(), 0.0, 0, lab0, 0
    h = h_max
    hmax = h_max
    hmin = h_min
    ck0 = x0
    ck1 = x1
    ck_len = 0.0
    ck_J = _value(v, x0, x1, per0, per1, fill)
    ck_pol = False
    probes = 0
    it = 0
    while True:
        it += 1
        d0, d1, ok0, pol0, _, _ = _field(v, pol, has_pol, source, x0, x1, per0, per1, fill, rtol)
        b0 = x0
        b1 = x1
        usedpol = pol0
        stuck = not ok0
        stuck_flat = not ok0
        if ok0:
            if integrator == 2:
                b0 = x0 + h * d0
                b1 = x1 + h * d1
            else:
                y0 = x0 + h * d0
                y1 = x1 + h * d1
                e0, e1, ok1, pol1, _, _ = _field(v, pol, has_pol, source, y0, y1, per0, per1, fill,
                                                 rtol)
                if not ok1:
                    e0, e1 = d0, d1
                if integrator == 0:
                    m0 = d0 + e0
                    m1 = d1 + e1
                    up = pol1 and ok1
                else:
                    k20, k21, ok2, p2, _, _ = _field(v, pol, has_pol, source, x0 + 0.5 * h * d0,
                                                     x1 + 0.5 * h * d1, per0, per1, fill, rtol)
                    if not ok2:
                        k20, k21 = d0, d1
                    k30, k31, ok3, p3, _, _ = _field(v, pol, has_pol, source, x0 + 0.5 * h * k20,
                                                     x1 + 0.5 * h * k21, per0, per1, fill, rtol)
                    if not ok3:
                        k30, k31 = k20, k21
                    k40, k41, ok4, p4, _, _ = _field(v, pol, has_pol, source, x0 + h * k30,
                                                     x1 + h * k31, per0, per1, fill, rtol)
                    if not ok4:
                        k40, k41 = k30, k31
                    m0 = d0 + 2 * k20 + 2 * k30 + k40
                    m1 = d1 + 2 * k21 + 2 * k31 + k41
                    up = (pol1 and ok1) or (p2 and ok2) or (p3 and ok3) or (p4 and ok4)
                mn = math.sqrt(m0 * m0 + m1 * m1)
                if mn > 1e-9:
                    m0 /= mn
                    m1 /= mn
                else:
                    m0, m1 = d0, d1
                slid, z0, z1, st_s, fl_s, pol_s = _slide(v, pol, has_pol, source, per0, per1, fill,
                                                         rtol, x0, x1, y0, y1, d0, d1, e0, e1, h,
                                                         hmax)
                if slid:
                    b0, b1 = z0, z1
                    usedpol = usedpol or pol_s
                else:
                    b0 = x0 + h * m0
                    b1 = x1 + h * m1
                    usedpol = usedpol or up
                if st_s or fl_s:
                    stuck = True
                    if fl_s:
                        stuck_flat = True
                    mv, z0, z1 = _escape(v, pol, has_pol, source, per0, per1, fill, rtol, x0, x1, h)
                    if mv:
                        b0, b1 = z0, z1
                        stuck = False
        if stuck:
            if probes < 3:
                okp, z0, z1, _ = _probe(v, kind, labels, per0, per1, fill, x0, x1,
                                        _value(v, x0, x1, per0, per1, fill), radii)
                if okp:
                    b0, b1 = z0, z1
                    stuck = False
                    probes += 1
            if stuck:
                return buf[:k].copy(), length, 3 if stuck_flat else 2, 0, pol_steps
        t, kd, lab = _first_hit(kind, labels, x0, x1, b0, b1, per0, per1)
        seg = math.sqrt((b0 - x0) ** 2 + (b1 - x1) ** 2)
        at_min = h <= hmin * (1 + 1e-12)
        if kd == 1 and not at_min:
            h = max(h * 0.5, hmin)
        elif kd != 0:
            z0 = _wrap(x0 + t * (b0 - x0), s0, per0)
            z1 = _wrap(x1 + t * (b1 - x1), s1, per1)
            buf, k = _push(buf, k, z0, z1)
            length += t * seg * sp
            if usedpol:
                pol_steps += 1
            if kd == 2:
                return buf[:k].copy(), length, 0, lab, pol_steps
            code = 3 if (usedpol and auto) else 1
            return buf[:k].copy(), length, code, 0, pol_steps
        else:
            x0 = _wrap(b0, s0, per0)
            x1 = _wrap(b1, s1, per1)
            length += seg * sp
            h = min(h * 2.0, hmax)
            if usedpol:
                pol_steps += 1
            ck_pol = ck_pol or usedpol
            buf, k = _push(buf, k, x0, x1)
            if length - ck_len >= win:
                q0 = _min_image(x0 - ck0, s0, per0)
                q1 = _min_image(x1 - ck1, s1, per1)
                disp = math.sqrt(q0 * q0 + q1 * q1) * sp
                Jn = _value(v, x0, x1, per0, per1, fill)
                idle = disp < rad or ((not ck_pol) and not (Jn < ck_J))
                if not idle:
                    probes = 0
                else:
                    found = False
                    if probes < 3:
                        okp, z0, z1, segp = _probe(v, kind, labels, per0, per1, fill, x0, x1,
                                                   min(Jn, ck_J), radii)
                        if okp:
                            x0 = _wrap(z0, s0, per0)
                            x1 = _wrap(z1, s1, per1)
                            length += segp * sp
                            probes += 1
                            buf, k = _push(buf, k, x0, x1)
                            found = True
                    if not found:
                        return buf[:k].copy(), length, 2, 0, pol_steps
                ck0 = x0
                ck1 = x1
                ck_len = length
                ck_J = _value(v, x0, x1, per0, per1, fill)
                ck_pol = False
            if length >= max_length - 1e-12 * max_length:
                return buf[:k].copy(), length, 4, 0, pol_steps
        if it >= max_iter:
            return buf[:k].copy(), length, 4, 0, pol_steps


@njit(cache=True)
def values_2d(v, pts, fill, per0, per1):
    """Bilinear values of ``v`` at index points ``pts`` (k, 2): ``interpolate``'s scalar twin."""
    out = np.empty(pts.shape[0])
    for i in range(pts.shape[0]):
        out[i] = _value(v, pts[i, 0], pts[i, 1], per0, per1, fill)
    return out
