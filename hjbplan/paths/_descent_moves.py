"""The moves of the vectorised descent (the NumPy reference of :mod:`._descent_kernel`): the
direction field with its round-off test, face sliding, the escape at nodes and the probe."""

from __future__ import annotations

import numpy as np

from ._cells import _first_hit
from .interpolate import _weights, cell_corners, interpolate, unresolved_axes


class _Field:
    """Direction field of the descent: −∇J/|∇J| with a policy fallback (internal)."""

    def __init__(self, world, value, policy, source, edge_value, flat_rtol):
        self.world = world
        self.value = value
        self.policy = policy
        self.source = source
        self.edge_value = edge_value
        self.flat_rtol = flat_rtol
        self.periodic = world.periodic

    def __call__(self, x):
        """Unit directions (a, n) in index space, ok (a,), from_policy (a,), unresolved (a, n).

        A gradient component is *unresolved* (set to 0) where the corner differences along its
        axis are below ``flat_rtol`` times the largest corner magnitude: round-off only.
        """
        a, n = x.shape
        d = np.zeros((a, n))
        ok = np.zeros(a, bool)
        unres = np.zeros((a, n), bool)
        if self.source != "policy":
            corners, frac = cell_corners(self.value, x, fill=self.edge_value, periodic=self.periodic)
            _, dw = _weights(frac)
            g = np.einsum("mcj,mc->mj", dw, corners)
            unres = unresolved_axes(corners, self.flat_rtol)
            g = np.where(unres, 0.0, g)
            gn = np.linalg.norm(g, axis=1)
            ok = (gn > 0) & np.isfinite(gn)
            d[ok] = -g[ok] / gn[ok, None]
        from_policy = np.zeros(a, bool)
        if self.policy is not None and self.source != "gradient":
            need = ~ok
            if need.any():
                pv = interpolate(self.policy, x[need], fill=0.0, periodic=self.periodic)
                pn = np.linalg.norm(pv, axis=1)
                good = pn > 1e-9
                sel = np.flatnonzero(need)[good]
                d[sel] = pv[good] / pn[good, None]
                ok[sel] = True
                from_policy[sel] = True
                unres[sel] = False
        return d, ok, from_policy, unres


def _normalise(v, fallback, tiny=1e-9):
    nv = np.linalg.norm(v, axis=1)
    good = nv > tiny
    out = np.where(good[:, None], v / np.where(good, nv, 1.0)[:, None], fallback)
    return out


def _slide(field, x0, x1, d0, d1, h, h_max):
    """Filippov sliding where the predictor crossed a cell face into a region pointing back.

    The n-linear gradient jumps across a face; where both sides point into it (a valley of the
    interpolant) the descent slides along the face. The step first moves onto the face (snap,
    straight along the face normal, at most ``h``); on the face it follows the tangential part of
    −∇J, which is the same from both sides (the interpolant is continuous across the face).

    A slide along a single axis (the face is a line: an edge of the cells, in 2-D every face) of
    the gradient, at full step ``h_max``, runs to the next grid line in one step: J is linear
    along a cell edge, so its direction is constant up to the next node and the path is the one
    the ``h``-steps would trace (in 1-cell corridors that is the whole path: one step per cell
    instead of ``1/h``). After a step halving (``h < h_max``) the slide keeps length ``h``.

    Returns
    -------
    slid : (a,) bool, rows handled here
    xb : (a, n) end of the step for those rows
    stalled : (a,) bool, tangential direction vanishes with resolved values (Filippov
        equilibrium: a local minimum of J on the face)
    flat : (a,) bool, tangential direction vanishes because it is round-off only
    from_policy : (a,) bool
    """
    crossed = np.floor(x0) != np.floor(x1)
    conflict = crossed & (d0 * d1 < 0)
    slid = conflict.any(axis=1)
    a = x0.shape[0]
    xb = x0.copy()
    stalled = np.zeros(a, bool)
    flat = np.zeros(a, bool)
    from_policy = np.zeros(a, bool)
    if not slid.any():
        return slid, xb, stalled, flat, from_policy
    r = np.flatnonzero(slid)
    xs0, c, dd = x0[r], conflict[r], d0[r]
    face = np.where(dd < 0, np.floor(xs0), np.floor(xs0) + 1.0)
    xs = np.where(c, face, xs0)
    snap = np.linalg.norm(xs - xs0, axis=1) > 0
    dt, okt, polt, unt = field(xs)
    tan = np.where(c, 0.0, dt)
    tn = np.linalg.norm(tan, axis=1)
    # unit directions carry ~1e-16 absolute error: a tangential part of 1e-13 is still signal
    moving = okt & (tn > 1e-13)
    that = tan / np.where(moving, tn, 1.0)[:, None]
    hr = h[r][:, None]
    edge = (c.sum(axis=1) == c.shape[1] - 1) & ~polt & (h[r] >= h_max * (1 - 1e-12))
    step = np.where(edge[:, None], 1.0, hr) * that
    # stop a slide on the next grid line it meets (a node in 2-D): the slope along the face may
    # turn there, and the escape at the node then looks at every cell around it
    with np.errstate(divide="ignore", invalid="ignore"):
        line = np.where(step > 0, np.floor(xs) + 1.0, np.ceil(xs) - 1.0)
        tl = np.where(step != 0, (line - xs) / step, np.inf)
    tmin = tl.min(axis=1)
    cut = tmin < 1.0
    jmin = np.argmin(tl, axis=1)
    slide_end = xs + np.minimum(tmin, 1.0)[:, None] * step
    rows = np.flatnonzero(cut)
    slide_end[rows, jmin[rows]] = line[rows, jmin[rows]]
    xb[r] = np.where(snap[:, None], xs, np.where(moving[:, None], slide_end, xs))
    vanish = ~snap & ~moving
    fl = vanish & (~okt | (unt & ~c).any(axis=1))
    flat[r] = fl
    stalled[r] = vanish & ~fl
    from_policy[r] = polt & ~snap
    return slid, xb, stalled, flat, from_policy


def _escape(field, value_at, x, h):
    """Where the sliding direction vanishes (typically on a node, where several faces meet),
    look at every cell around the point and every face between them: the candidate moves are the
    descent directions of the cells that lead into their own cell and their slides along the
    faces. Take the one whose step lowers the interpolated J most.

    Returns (moved (a,) bool, end points (a, n)); rows that cannot lower J stay put (stalled).
    """
    a, n = x.shape
    on_face = x == np.round(x)
    j0 = value_at(x)
    best_j = j0 - 4 * np.finfo(float).eps * np.maximum(np.abs(j0), 1e-300)
    best_x = x.copy()
    moved = np.zeros(a, bool)
    eps = 1e-9
    for c in range(2**n):
        sgn = np.array([1.0 if (c >> i) & 1 else -1.0 for i in range(n)])
        d, ok, _, _ = field(x + eps * sgn)
        into = ~on_face | (d * sgn >= 0)
        for k in range(-1, n):
            cand = d.copy()
            if k >= 0:
                cand[:, k] = 0.0
                use = ok & on_face[:, k] & np.all(into | (np.arange(n) == k), axis=1)
            else:
                use = ok & np.all(into, axis=1)
            nc = np.linalg.norm(cand, axis=1)
            use &= nc > 1e-13
            if not use.any():
                continue
            xe = x + h[:, None] * cand / np.where(nc > 0, nc, 1.0)[:, None]
            je = value_at(xe)
            better = use & (je < best_j)
            best_j = np.where(better, je, best_j)
            best_x = np.where(better[:, None], xe, best_x)
            moved |= better
    return moved, best_x


def _probe(cells, value_at, x, ref, radii):
    """Lowest point of J among short straight moves (the 3^n − 1 grid directions × radii) that
    touch no boundary cell; found where it is below ``ref`` by more than round-off.

    Returns found (a,), the point (a, n) and the segment length (a,) (index units).
    """
    a, n = x.shape
    dirs = np.array(
        [d for d in np.ndindex(*(3,) * n) if any(v != 1 for v in d)], dtype=float) - 1.0
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    best = ref - 16 * np.finfo(float).eps * np.maximum(np.abs(ref), 1e-300)
    best_x = x.copy()
    best_len = np.zeros(a)
    found = np.zeros(a, bool)
    for r in radii:
        for d in dirs:
            xe = x + r * d
            _, kind, _ = _first_hit(cells, x, xe)
            je = value_at(xe)
            better = (kind == 0) & (je < best)
            best = np.where(better, je, best)
            best_x = np.where(better[:, None], xe, best_x)
            best_len = np.where(better, r, best_len)
            found |= better
    return found, best_x, best_len

