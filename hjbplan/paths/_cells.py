"""Cell kinds and the exact segment test of the descent (index space; the vectorised reference
of the compiled kernel in :mod:`._descent_kernel`).

A point's cell is its nearest node, ``floor(i + 0.5)``: :meth:`World.nearest_node` in index space.
"""

from __future__ import annotations

import weakref

import numpy as np

from ..world import World

_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def cells_of(world: World) -> _Cells:
    """The (cached) cell kinds of ``world``: worlds are immutable, their goal labels are not
    recomputed for every descent."""
    c = _CACHE.get(world)
    if c is None:
        c = _CACHE[world] = _Cells(world)
    return c


class _Cells:
    """Cell kinds for the segment test: 0 free, 1 obstacle (or beyond a non-periodic edge), 2 goal."""

    def __init__(self, world: World):
        self.shape = np.asarray(world.shape)
        self.periodic = np.asarray(world.periodic)
        kind = np.zeros(world.shape, np.int8)
        kind[world.obstacle] = 1
        kind[world.goal] = 2
        self.kind = kind
        self.labels = world.goal_labels()[0]
        self._kernel = None

    @property
    def kernel_arrays(self):
        """(kind int8, labels int64), C-contiguous: the compiled kernel's inputs, made once."""
        if self._kernel is None:
            self._kernel = (np.ascontiguousarray(self.kind),
                            np.ascontiguousarray(self.labels, dtype=np.int64))
        return self._kernel

    def lookup(self, cell):
        """kind (a,), goal label (a,) of integer cells (a, n)."""
        c = np.where(self.periodic, np.mod(cell, self.shape), cell)
        inside = np.all((c >= 0) & (c < self.shape), axis=1)
        safe = tuple(np.where(inside[:, None], c, 0).T)
        kind = np.where(inside, self.kind[safe], 1)
        lab = np.where(inside, self.labels[safe], 0)
        return kind, lab


def _nearest(x):
    return np.floor(x + 0.5)


def _first_hit(cells: _Cells, a, b):
    """First boundary cell entered by each segment a→b (index space, |b − a|∞ ≤ 1).

    Returns t (a,) (inf if none), kind (a,) 0/1/2, goal label (a,).
    """
    m, n = a.shape
    d = b - a
    ca, cb = _nearest(a), _nearest(b)
    lo = np.minimum(ca, cb)
    span = ca != cb
    best_t = np.full(m, np.inf)
    best_kind = np.zeros(m, np.int8)
    best_lab = np.zeros(m, np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        for c in range(2**n):
            off = np.array([(c >> i) & 1 for i in range(n)], bool)
            use = np.all(~off | span, axis=1)
            if not use.any():
                continue
            cell = lo + off
            kind, lab = cells.lookup(cell.astype(np.int64))
            cand = use & (kind > 0)
            if not cand.any():
                continue
            t1 = (cell - 0.5 - a) / d
            t2 = (cell + 0.5 - a) / d
            lo_t = np.minimum(t1, t2)
            hi_t = np.maximum(t1, t2)
            zero = d == 0
            inside = (a >= cell - 0.5) & (a <= cell + 0.5)
            lo_t = np.where(zero, np.where(inside, -np.inf, np.inf), lo_t)
            hi_t = np.where(zero, np.where(inside, np.inf, -np.inf), hi_t)
            te = np.maximum(lo_t.max(axis=1), 0.0)
            tx = np.minimum(hi_t.min(axis=1), 1.0)
            hit = cand & ((te < tx) | ((te == tx) & (te > 0)))
            better = hit & ((te < best_t) | ((te == best_t) & (kind == 2)))
            best_t = np.where(better, te, best_t)
            best_kind = np.where(better, kind, best_kind)
            best_lab = np.where(better, lab, best_lab)
    return best_t, best_kind, best_lab


def _wrap(x, shape, periodic):
    return np.where(periodic, np.mod(x + 0.5, shape) - 0.5, x)


def _min_image(dx, shape, periodic):
    return np.where(periodic, dx - shape * np.round(dx / shape), dx)

