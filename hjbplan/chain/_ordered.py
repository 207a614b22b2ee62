"""σ = 0: the ordered (Dijkstra-like) upwind pass, in numba and in plain Python (heapq).

At σ = 0 the chain of eq. (7)–(8) moves to one neighbour per axis and its Bellman right-hand side
depends on the node's own value only through the control rule, so J can be computed front by
front from the goals outward, like a shortest path:

* the paper's rule uses only neighbours lower than J(x) (``u_i ∝ (J − a_i)^+``), so the local
  equation — solved for J(x) by Newton's method on ``J − F(J) = 0`` over the active axes, from a
  tabulated start (:func:`hjbplan.chain._ordered_grid.start_table`) — is
  *causal*: one pass in increasing order of J is the exact fixed point;
* the exact rule minimises over θ a right-hand side that does not contain J(x) at all, but may
  draw on a neighbour slightly *above* J(x) (a diagonal step saves time, worth more than the
  difference when ``a_hi − a_lo < λδ|a_lo|``). The pass is then label-correcting: when a node's
  value falls, its finished neighbours are re-evaluated and re-queued if they fall too. Values
  only decrease from +∞, every one an upper bound of the fixed point, and the pass ends when no
  node can fall by more than round-off: the σ = 0 fixed point of the exact rule.

``a_i`` is the lower of the two neighbours along axis i among the *known* nodes (boundary nodes
and finished free nodes). Nodes that reach no goal get 0 (circling forever is worth γ^∞ = 0);
policy iteration verifies the result either way.

The numba kernels (:func:`ordered_pass`) use an indexed 4-ary heap, on the grid padded by one
edge cell per side where the world allows (no periodic axis, no reflection:
:mod:`hjbplan.chain._ordered_grid`, which also holds the local updates), else on the stencil's
neighbour tables; :func:`ordered_pass_numpy` is the same algorithm with :mod:`heapq` and the
*same* local-update functions (their Python source), for installs without numba.
:func:`solve_sigma0_grid` and :func:`solve_sigma0` add the policy and the Bellman-residual check
that the solver needs (``solve_hjb`` returns the former's result when it is the fixed point).
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from . import _sweep
from ._ordered_grid import REOPEN_RTOL as _REOPEN_RTOL
from ._ordered_grid import (
    _consts,
    _local_exact,
    _local_paper,
    fits,
    grid_check,
    grid_ok,
    grid_pass,
    padded,
    rho_table,
    start_table,
)
from ._ordered_grid import pop as _pop
from ._ordered_grid import push as _push
from ._sweep import _node_update, njit

__all__ = ["ordered_pass", "ordered_pass_numpy", "ordered_upwind", "solve_sigma0", "solve_sigma0_grid",
           "grid_ok"]

#: a finished node is re-queued (exact rule) only if its value falls by more than this, relatively


def _py(f):
    """The plain-Python source of a numba kernel (the function itself without numba)."""
    return getattr(f, "py_func", f)


@njit(cache=True)
def _gather(k, ext, known, nbr, n, a):
    """Per-axis lower known neighbour of free node k into ``a`` (n,)."""
    for i in range(n):
        ai = math.inf
        for s in range(2):
            j = nbr[k, 2 * i + s]
            if known[j] and ext[j] < ai:
                ai = ext[j]
        a[i] = ai


@njit(cache=True, inline="always")
def _local(k, ext, known, nbr, n, lam, dl, c, exact, a, e1, e2, X):
    _gather(k, ext, known, nbr, n, a)
    if exact:
        return _local_exact(a, n, c, lam, dl, e1, e2, X)
    return _local_paper(a, n, c, lam, dl, e1, e2, X)


def _table(lam, dl, exact):
    """The rule's table: :func:`hjbplan.chain._ordered_grid.rho_table` or ``start_table``."""
    return rho_table(lam, dl) if exact else start_table(lam, dl)


@njit(cache=True)
def _axis_changed(q, x, ext, known, nbr, n):
    """Does the new value at extended node x change the per-axis lower known neighbour of q?"""
    for j in range(2 * n):
        if nbr[q, j] == x:
            o = nbr[q, j ^ 1]  # the other neighbour on the same axis
            return o == x or not (known[o] and ext[o] <= ext[x])
    return True


@njit(cache=True)
def _ordered_kernel(ext, known, nbr, free_flat, pos, n, lam, dl, cost, exact, X):
    e1, e2 = _consts(lam, dl)
    m = free_flat.size
    hv = np.empty(m)
    hk = np.empty(m, np.int64)
    where = np.full(m, -1, np.int64)  # heap slot of each free node; -1 not queued
    done = np.zeros(m, np.bool_)
    size = 0
    a = np.empty(n)
    for k in range(m):
        for j in range(2 * n):
            q = nbr[k, j]
            if known[q] and ext[q] < 0.0:
                size = _push(hv, hk, where, size, k, _local(k, ext, known, nbr, n, lam, dl, cost[k],
                                                            exact, a, e1, e2, X))
                break
    while size > 0:
        v, k, size = _pop(hv, hk, where, size)
        x = free_flat[k]
        ext[x] = v
        known[x] = True
        done[k] = True
        for j in range(2 * n):
            q = pos[nbr[k, j]]
            if q < 0 or q == k or (done[q] and not exact):
                continue
            if not _axis_changed(q, x, ext, known, nbr, n):
                continue
            vq = _local(q, ext, known, nbr, n, lam, dl, cost[q], exact, a, e1, e2, X)
            if done[q]:  # exact rule only: re-queue a finished node whose value falls
                if vq < ext[free_flat[q]] - _REOPEN_RTOL * abs(ext[free_flat[q]]):
                    size = _push(hv, hk, where, size, q, vq)
            else:
                size = _push(hv, hk, where, size, q, vq)
    for k in range(m):
        if not done[k]:
            ext[free_flat[k]] = 0.0  # no goal reachable: circling forever is worth γ^∞ = 0


def _prepare(world, st, cost):
    ext = st.extend(np.where(world.free, np.inf, world.cost), world.edge_cost)
    known = np.ones(st.size + 1, np.bool_)
    known[st.free_flat] = False
    pos = np.full(st.size + 1, -1, np.int64)
    pos[st.free_flat] = np.arange(st.m)
    c = np.ascontiguousarray(np.broadcast_to(np.asarray(cost, float), (st.m,)), dtype=float)
    return ext, known, pos, c


def ordered_pass(world, st, lam: float, cost, exact: bool):
    """The σ = 0 value by the ordered upwind pass (numba); returns the extended vector ``ext``.

    Parameters
    ----------
    world : World
        Goal costs < 0 ≤ obstacle and edge costs (the order starts at the goals).
    st : Stencil
        ``build_stencil(world)``.
    lam : float
        λ = −ln γ > 0.
    cost : float or ndarray (m,)
        Running cost c ≥ 0 per free node.
    exact : bool
        The exact control rule (label-correcting pass) instead of the paper's (one causal pass).

    Returns
    -------
    ndarray, shape (size + 1,)
        J on every node plus the edge slot (see :class:`hjbplan.stencil.Stencil`).
    """
    if not _sweep.AVAILABLE:  # read at call time (tests switch it off)
        return ordered_pass_numpy(world, st, lam, cost, exact)
    if grid_ok(world) and fits(world):  # the padded-grid kernel (no neighbour tables)
        full = None
        if np.ndim(cost) != 0:
            full = np.zeros(world.shape)
            full.ravel()[st.free_flat] = cost
        V, where, offs, cpad, pshape, inner, _ = padded(world, full if full is not None else float(cost))
        grid_pass(V, where, offs, st.ndim, float(lam), float(world.spacing), cpad, bool(exact), st.m,
                  _table(lam, world.spacing, exact))
        return st.extend(V.reshape(pshape)[inner], world.edge_cost)
    ext, known, pos, c = _prepare(world, st, cost)
    _ordered_kernel(ext, known, np.ascontiguousarray(st.nbr), np.ascontiguousarray(st.free_flat),
                    pos, st.ndim, float(lam), float(world.spacing), c, bool(exact),
                    _table(lam, world.spacing, exact))
    return ext


def ordered_pass_numpy(world, st, lam: float, cost, exact: bool):
    """:func:`ordered_pass` without numba: the same algorithm and local updates, with heapq.

    Same arguments and result as :func:`ordered_pass` (values equal to round-off). About
    10 µs per free node in CPython.
    """
    ext_a, known_a, pos_a, c_a = _prepare(world, st, cost)
    ext, known, pos, cost_l = ext_a.tolist(), known_a.tolist(), pos_a.tolist(), c_a.tolist()
    nbr = st.nbr.tolist()
    free = st.free_flat.tolist()
    n, lam, dl = st.ndim, float(lam), float(world.spacing)
    e1, e2 = _consts(lam, dl)
    X = _table(lam, dl, exact)
    rule = _py(_local_exact) if exact else _py(_local_paper)
    axes = [(2 * i, 2 * i + 1) for i in range(n)]
    a = [0.0] * n
    inf = math.inf

    def local(k):
        nb = nbr[k]
        for i, (jm, jp) in enumerate(axes):
            p, q = nb[jm], nb[jp]
            vp = ext[p] if known[p] else inf
            vq = ext[q] if known[q] else inf
            a[i] = vp if vp < vq else vq
        return rule(a, n, cost_l[k], lam, dl, e1, e2, X)

    m = len(free)
    key = [inf] * m  # current heap key of each free node (inf: not queued)
    done = [False] * m
    heap: list[tuple[float, int]] = []
    for k in range(m):
        if any(known[q] and ext[q] < 0.0 for q in nbr[k]):
            key[k] = local(k)
            heap.append((key[k], k))
    heapq.heapify(heap)
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        v, k = pop(heap)
        if v != key[k]:
            continue  # a stale entry (the key was lowered since)
        key[k] = inf
        x = free[k]
        ext[x] = v
        known[x] = True
        done[k] = True
        for y in nbr[k]:
            q = pos[y]
            if q < 0 or q == k or (done[q] and not exact):
                continue
            o = nbr[q][(nbr[q].index(x)) ^ 1]
            if o != x and known[o] and ext[o] <= v:
                continue  # x does not change q's lower neighbour along this axis
            vq = local(q)
            if done[q]:
                xq = ext[free[q]]
                if vq < xq - _REOPEN_RTOL * abs(xq) and vq < key[q]:
                    key[q] = vq
                    push(heap, (vq, q))
            elif vq < key[q]:
                key[q] = vq
                push(heap, (vq, q))
    out = np.asarray(ext)
    out[st.free_flat[~np.asarray(done, bool)]] = 0.0
    return out


def ordered_upwind(world, st, lam: float, cost, exact: bool):
    """σ = 0 value on the free nodes (m,) by the ordered pass (numba if installed, else heapq)."""
    return ordered_pass(world, st, lam, cost, exact)[st.free_flat]


def solve_sigma0_grid(world, lam: float, running_cost, exact: bool):
    """σ = 0 on the padded grid, without a stencil: ``(value, policy, residual)`` or None.

    Parameters
    ----------
    world : World
        Needs :func:`grid_ok` and goal costs < 0 ≤ obstacle and edge costs.
    lam : float
        λ = −ln γ > 0.
    running_cost : None, float or ndarray of the world's shape
        c ≥ 0 (already validated by the caller).
    exact : bool
        The exact control rule (2-D; elsewhere the pass is a starting guess only).

    Returns
    -------
    (value, policy, residual) or None
        ``value`` J of the world's shape (boundary nodes hold C), ``policy`` the unit controls
        (shape + (n,), zero off the free nodes), ``residual`` the scaled Bellman residual
        max|BJ − J|·N/δ of that J under the rule (what ``solve_hjb`` compares with ``tol``),
        computed on the final field by a separate loop. None where the kernels do not apply (no
        numba, periodic or reflecting worlds, the exact rule outside 2-D, over 2³¹ padded cells):
        use :func:`solve_sigma0` then.
    """
    n = world.ndim
    if not _sweep.AVAILABLE or not grid_ok(world) or (exact and n != 2) or not fits(world):
        return None
    V, where, offs, cost, pshape, inner, nfree = padded(world, running_cost)
    table = _table(lam, world.spacing, exact)
    grid_pass(V, where, offs, n, float(lam), float(world.spacing), cost, bool(exact), nfree, table)
    return grid_check(V, where, offs, world, lam, cost, exact, pshape, inner, table)


@njit(cache=True)
def _verify_kernel(ext, nbr, free_flat, n, lam, dl, cost, exact, u_out):
    """Controls (into ``u_out``, m × n) and the scaled Bellman residual max|BJ − J|·N/δ at σ = 0."""
    a = np.empty(n)
    sgn = np.empty(n)
    uabs = np.empty(n)
    d = np.empty(2 * n)
    res = 0.0
    for k in range(free_flat.size):
        J0 = ext[free_flat[k]]
        s = 0.0
        for j in range(2 * n):
            d[j] = ext[nbr[k, j]] - J0
            s += d[j]
        inc, N = _node_update(d, s, J0, n, 0.0, lam, dl, cost[k], exact, a, sgn, uabs)
        for i in range(n):
            u_out[k, i] = sgn[i] * uabs[i]
        r = abs(inc) * N
        if not r <= res:  # NaN propagates
            res = r
    return res / dl


def solve_sigma0(world, st, lam: float, cost, exact: bool):
    """The σ = 0 pass with its policy and its check: returns ``(J (m,), u (m, n), residual)``.

    ``residual`` is the scaled Bellman residual max|BJ − J|·N/δ of J under the same rule (the
    quantity ``solve_hjb`` compares with ``tol``), and ``u`` the unit controls of that rule. The
    exact rule's controls come from the numba kernel (2-D) or :func:`hjbplan.chain.control.improve`.
    """
    ext = ordered_pass(world, st, lam, cost, exact)
    m, n = st.m, st.ndim
    c = np.ascontiguousarray(np.broadcast_to(np.asarray(cost, float), (m,)), dtype=float)
    if _sweep.AVAILABLE and (not exact or n == 2):
        u = np.empty((m, n))
        res = _verify_kernel(ext, np.ascontiguousarray(st.nbr), np.ascontiguousarray(st.free_flat),
                             n, float(lam), float(world.spacing), c, bool(exact), u)
        return ext[st.free_flat], u, float(res)
    from .control import improve

    u, _, N, inc = _improve_ref(improve, st.differences(ext), ext[st.free_flat], exact, lam,
                                float(world.spacing), c)
    return ext[st.free_flat], u, float(np.max(np.abs(inc) * N, initial=0.0)) / world.spacing


def _improve_ref(improve, d, J0, exact, lam, dl, c):
    """``control.improve`` at σ = 0 (with either of its signatures: plain numbers or ChainParams)."""
    rule = "exact" if exact else "paper"
    try:
        from .params import ChainParams  # type: ignore[import-not-found]
    except ImportError:
        return improve(d, J0, rule, 0.0, lam, dl, c)
    return improve(d, J0, rule, ChainParams(0.0, lam, dl, c))
