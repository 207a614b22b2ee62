"""The vectorised descent loop over all starts (the NumPy reference engine of
:func:`hjbplan.paths.descend`): state → step → hits → stalls, one iteration for every running
path at once. :mod:`._descent_kernel` is its compiled scalar twin."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..world import World
from ._cells import _first_hit, _min_image, _wrap, cells_of
from ._descent_moves import _escape, _Field, _normalise, _probe, _slide
from .interpolate import interpolate
from .outcome import ORDER, Outcome

_CODE = {o: i for i, o in enumerate(ORDER)}
_MAX_PROBES = 3


@dataclass(frozen=True, eq=False)
class _Setup:
    """Validated inputs of one descent, in index units where it says so."""

    world: World
    value: NDArray[np.float64]  # the field descended
    edge: float
    policy: NDArray[np.float64] | None
    direction: str
    integrator: str
    h_max: float  # index units
    h_min: float
    max_length: float  # metres
    win: float
    rad: float
    flat_rtol: float
    x: NDArray[np.float64]  # (m, n) start indices
    kind0: NDArray[np.int64]
    lab0: NDArray[np.int64]

    @property
    def radii(self) -> list[float]:
        hs, sp = self.h_max, self.world.spacing
        return [r for r in (hs, 2 * hs, 4 * hs) if r * sp <= max(self.rad, hs * sp) * (1 + 1e-12)]

    @property
    def max_iter(self) -> int:
        return int(np.ceil(8 * self.max_length / (self.h_max * self.world.spacing))) + 1000

    def value_at(self, q):
        return interpolate(self.value, q, fill=self.edge, periodic=self.world.periodic)


# --------------------------------------------------------------------------- the NumPy loop
@dataclass(eq=False)
class _State:
    """Per-path state of the vectorised loop (every array has one row per start)."""

    x: NDArray[np.float64]
    h: NDArray[np.float64]
    length: NDArray[np.float64]
    outcome: NDArray[np.int64]  # code into ORDER, −1 running
    goal: NDArray[np.int64]
    pol_steps: NDArray[np.int64]
    ck_x: NDArray[np.float64]  # stall window checkpoint: position, length, value, policy used
    ck_len: NDArray[np.float64]
    ck_J: NDArray[np.float64]
    ck_pol: NDArray[np.bool_]
    probes: NDArray[np.int64]
    rec_i: list
    rec_x: list

    @classmethod
    def start(cls, S: _Setup) -> _State:
        m = S.x.shape[0]
        st = cls(
            x=S.x.copy(), h=np.full(m, S.h_max), length=np.zeros(m), outcome=np.full(m, -1, np.int64),
            goal=np.zeros(m, np.int64), pol_steps=np.zeros(m, np.int64), ck_x=S.x.copy(),
            ck_len=np.zeros(m), ck_J=S.value_at(S.x), ck_pol=np.zeros(m, bool),
            probes=np.zeros(m, np.int64), rec_i=[np.arange(m)], rec_x=[S.x.copy()],
        )
        at_goal = S.kind0 == 2
        st.outcome[at_goal] = _CODE[Outcome.GOAL]
        st.goal[at_goal] = S.lab0[at_goal]
        return st

    def record(self, i, x):
        self.rec_i.append(i)
        self.rec_x.append(x)


def _step(S: _Setup, st: _State, field, cells, act):
    """One integrator step of the active paths ``act``: the proposed end points.

    Returns (act, xa, ha, xb, usedpol) for the paths still running: those whose direction
    vanished and whose probe found nothing lower are labelled FLAT / STALLED and dropped.
    """
    xa, ha = st.x[act], st.h[act]
    d0, ok0, pol0, _ = field(xa)
    xb = xa.copy()
    usedpol = pol0.copy()
    stuck = ~ok0  # no step direction found (yet)
    stuck_flat = ~ok0  # ... because the field is round-off flat (else: stalled)
    g = np.flatnonzero(ok0)
    if g.size:
        xg, hg, dg = xa[g], ha[g], d0[g]
        if S.integrator == "euler":
            xb[g] = xg + hg[:, None] * dg
        else:
            x1 = xg + hg[:, None] * dg
            d1, ok1, pol1, _ = field(x1)
            d1 = np.where(ok1[:, None], d1, dg)
            if S.integrator == "rk2":
                smooth = _normalise(dg + d1, dg)
                up = pol1 & ok1
            else:  # rk4, stages normalised to unit speed
                k2, ok2, p2, _ = field(xg + 0.5 * hg[:, None] * dg)
                k2 = np.where(ok2[:, None], k2, dg)
                k3, ok3, p3, _ = field(xg + 0.5 * hg[:, None] * k2)
                k3 = np.where(ok3[:, None], k3, k2)
                k4, ok4, p4, _ = field(xg + hg[:, None] * k3)
                k4 = np.where(ok4[:, None], k4, k3)
                smooth = _normalise(dg + 2 * k2 + 2 * k3 + k4, dg)
                up = (pol1 & ok1) | (p2 & ok2) | (p3 & ok3) | (p4 & ok4)
            slid, xs, st_s, fl_s, pol_s = _slide(field, xg, x1, dg, d1, hg, S.h_max)
            xb[g] = np.where(slid[:, None], xs, xg + hg[:, None] * smooth)
            usedpol[g] |= np.where(slid, pol_s, up)
            vanish = st_s | fl_s
            stuck[g[vanish]] = True
            stuck_flat[g[fl_s]] = True
            if vanish.any():
                # the sliding direction vanished, typically on a node where several faces
                # meet: pick the best move among the cells and faces around the point
                r = g[vanish]
                mv, xe = _escape(field, S.value_at, xa[r], ha[r])
                xb[r[mv]] = xe[mv]
                stuck[r[mv]] = False
    if stuck.any():
        # nothing lowers J along the cells and faces here (a valley floor level between two
        # equal nodes, a tie, a saddle): probe the neighbourhood as for a stall window
        r = np.flatnonzero(stuck)
        r = r[st.probes[act[r]] < _MAX_PROBES]
        if r.size:
            ok_p, xp, _ = _probe(cells, S.value_at, xa[r], S.value_at(xa[r]), S.radii)
            xb[r[ok_p]] = xp[ok_p]
            stuck[r[ok_p]] = False
            st.probes[act[r[ok_p]]] += 1
        # still stuck: a local minimum of the interpolant (stalled) or round-off (flat)
        st.outcome[act[stuck & stuck_flat]] = _CODE[Outcome.FLAT]
        st.outcome[act[stuck & ~stuck_flat]] = _CODE[Outcome.STALLED]
        keep = ~stuck
        act, xa, ha, xb, usedpol = act[keep], xa[keep], ha[keep], xb[keep], usedpol[keep]
    return act, xa, ha, xb, usedpol


def _hits(S: _Setup, st: _State, cells, act, xa, ha, xb, usedpol):
    """Segment test of the proposed steps: halve into obstacles, end on goal / obstacle cells,
    accept the rest. Returns the accepted paths (indices into ``st``)."""
    sp = S.world.spacing
    shape = np.asarray(S.world.shape, dtype=float)
    per = np.asarray(S.world.periodic)
    t, kind, lab = _first_hit(cells, xa, xb)
    seg = np.linalg.norm(xb - xa, axis=1)
    hit_obs = kind == 1
    at_min = ha <= S.h_min * (1 + 1e-12)
    retry = hit_obs & ~at_min
    st.h[act[retry]] = np.maximum(ha[retry] * 0.5, S.h_min)
    stop_obs = hit_obs & at_min
    hit_goal = kind == 2
    end = stop_obs | hit_goal
    if end.any():
        xe = xa[end] + t[end, None] * (xb[end] - xa[end])
        st.record(act[end], _wrap(xe, shape, per))
        st.length[act[end]] += t[end] * seg[end] * sp
        # a policy-fallback step into a wall from a flat cell: the field said nothing there
        flat_wall = stop_obs & usedpol & (S.direction == "auto")
        st.outcome[act[stop_obs & ~flat_wall]] = _CODE[Outcome.OBSTACLE]
        st.outcome[act[flat_wall]] = _CODE[Outcome.FLAT]
        st.outcome[act[hit_goal]] = _CODE[Outcome.GOAL]
        st.goal[act[hit_goal]] = lab[hit_goal]
        st.pol_steps[act[end]] += usedpol[end]
    acc = kind == 0
    ia = act[acc]
    if ia.size:
        xn = _wrap(xb[acc], shape, per)
        st.x[ia] = xn
        st.length[ia] += seg[acc] * sp
        st.h[ia] = np.minimum(ha[acc] * 2.0, S.h_max)
        st.pol_steps[ia] += usedpol[acc]
        st.ck_pol[ia] |= usedpol[acc]
        st.record(ia, xn)
    return ia


def _stalls(S: _Setup, st: _State, cells, ia):
    """Stall windows of the paths that just moved, then the length limit."""
    sp = S.world.spacing
    shape = np.asarray(S.world.shape, dtype=float)
    per = np.asarray(S.world.periodic)
    due = st.length[ia] - st.ck_len[ia] >= S.win
    if due.any():
        j = ia[due]
        disp = np.linalg.norm(_min_image(st.x[j] - st.ck_x[j], shape, per), axis=1) * sp
        Jn = S.value_at(st.x[j])
        no_descent = ~st.ck_pol[j] & ~(Jn < st.ck_J[j])
        idle = (disp < S.rad) | no_descent
        st.probes[j[~idle]] = 0
        # an idle window: a local minimum, or a trap of the interpolant such as its saddle
        # inside a cell. Probe the neighbourhood (radius <= stall_radius) for a clearly lower
        # point reachable in a straight segment; jump there (at most _MAX_PROBES times in a
        # row), else the path has stalled
        ji = j[idle]
        if ji.size:
            can = st.probes[ji] < _MAX_PROBES
            jp = ji[can]
            found = np.zeros(ji.size, bool)
            if jp.size:
                ref = np.minimum(Jn[idle][can], st.ck_J[ji][can])
                ok_p, xp, seg_p = _probe(cells, S.value_at, st.x[jp], ref, S.radii)
                moved = jp[ok_p]
                xn = _wrap(xp[ok_p], shape, per)
                st.x[moved] = xn
                st.length[moved] += seg_p[ok_p] * sp
                st.probes[moved] += 1
                st.record(moved, xn)
                found[np.flatnonzero(can)[ok_p]] = True
            st.outcome[ji[~found]] = _CODE[Outcome.STALLED]
        st.ck_x[j], st.ck_len[j], st.ck_J[j], st.ck_pol[j] = st.x[j], st.length[j], S.value_at(
            st.x[j]), False
    long = st.length[ia] >= S.max_length - 1e-12 * S.max_length
    st.outcome[ia[long & (st.outcome[ia] < 0)]] = _CODE[Outcome.MAX_LENGTH]


def _run_numpy(S: _Setup):
    """The vectorised loop over all starts: (index points per path, length, codes, goal, policy
    steps)."""
    cells = cells_of(S.world)
    field = _Field(S.world, S.value, S.policy, S.direction, S.edge, S.flat_rtol)
    st = _State.start(S)
    m = S.x.shape[0]
    it = 0
    active = np.flatnonzero(st.outcome < 0)
    while active.size:
        it += 1
        act, xa, ha, xb, usedpol = _step(S, st, field, cells, active)
        if act.size:
            ia = _hits(S, st, cells, act, xa, ha, xb, usedpol)
            if ia.size:
                _stalls(S, st, cells, ia)
        if it >= S.max_iter:
            st.outcome[st.outcome < 0] = _CODE[Outcome.MAX_LENGTH]
        active = np.flatnonzero(st.outcome < 0)
    ri = np.concatenate(st.rec_i)
    rx = np.concatenate(st.rec_x)
    perm = np.argsort(ri, kind="stable")
    ri, rx = ri[perm], rx[perm]
    pts = np.split(rx, np.searchsorted(ri, np.arange(1, m)))
    return pts, st.length, st.outcome, st.goal, st.pol_steps


