"""The red–black grid form of the finest level (the unit 5-point Laplacian of the harmonic system).

When the stencil-form operator is the plain 2-D 5-point Laplacian on the free cells (diag 4,
weight 1 on every link between free cells, no periodic wrap: what
:func:`hjbplan.solvers.harmonic.solve_harmonic` builds without reflecting walls), the finest
level needs none of ``diag``, ``W`` or ``col``: the operator is the grid itself. The Krylov
vectors then live on the grid padded by one cell, the two colours stored apart
(``v[c, k, h]`` is padded cell (k, 2h + (k + c) % 2), c = 0 red, 1 black), and the smoother is a
symmetric red–black Gauss–Seidel (red then black before the coarse correction, black then red
after it): each half-sweep is a branch-free unit-stride loop that the compiler vectorises, with
no dependency chain (the lexicographic sweep of the stencil form is bound by one). Non-free and
padding cells hold 0 in every vector (``q`` = 0 there). Kernels: ``rb_*`` in
:mod:`hjbplan.solvers._mg_fine_kernels` (NumPy twins in :mod:`hjbplan.solvers._mg_reference`).

Measured on the 1020² maze (tol 1e-10): 15 FCG iterations as with the lexicographic sweeps; the
two fine sweeps of an iteration 14 → 6 ms.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

__all__ = ["RedBlackFine", "red_black_fine", "red_black_coarse", "red_black_coarse_layout"]


@dataclass(frozen=True, eq=False)
class RedBlackFine:
    """The finest level on the red–black grid.

    Attributes
    ----------
    pos : int32 ndarray, shape (m,)
        Flat position of each unknown in the red–black layout (int64 on a grid of 2³¹ cells or
        more): the Laplace preconditioners' scatter and gather read it at every application.
    q : float64 ndarray, shape (2, ny + 2, n)
        1/4 on the free cells, 0 elsewhere (n = (nx + 3) // 2).
    aggR : int32 ndarray, shape (ny + 2, n)
        The level-1 aggregate of each red cell (0 where q = 0).
    tmp : float64 ndarray, shape (n,)
        A work row of the kernels.
    d : float
        The diagonal: 4 for the unit Laplacian, more for the screened one dI − Σ neighbours
        (then q = 1/d).
    """

    pos: NDArray[np.integer]
    q: NDArray[np.float64]
    aggR: NDArray[np.int32]
    tmp: NDArray[np.float64]
    d: float = 4.0

    @property
    def size(self) -> int:
        return int(self.q.size)

    def scatter(self, v: NDArray[np.float64], K) -> NDArray[np.float64]:
        """A flat grid vector holding ``v`` (one value per unknown) on the free cells, 0 elsewhere
        (by the kernel ``K.scatter_absmax``: 1024² maps ~4 → ~1.5 ms against fancy indexing)."""
        g = np.zeros(self.size)
        K.scatter_absmax(self.pos, np.asarray(v, dtype=np.float64), g)
        return g

    def gather(self, g: NDArray[np.float64], K) -> NDArray[np.float64]:
        """The values of the flat grid vector ``g`` on the unknowns (by ``K.gather``)."""
        v = np.empty(self.pos.shape[0])
        K.gather(self.pos, g, v)
        return v


def red_black_fine(K, shape, free, diag, W, col, agg) -> RedBlackFine | None:
    """The red–black finest level of this operator, or None when it is not the unit 2-D
    5-point Laplacian or a screened one (one diagonal d ≥ 4 on every free cell; then the
    stencil-form fine level is used)."""
    if len(shape) != 2 or W.shape[1] != 4 or diag.shape[0] == 0:
        return None
    d = float(diag[0])
    if not 4.0 <= d < np.inf:
        return None
    ok, pos, q, aggR = K.rb_layout(np.asarray(free).reshape(shape), diag, W, col, agg, d)
    if not ok:
        return None
    if q.size < 2**31:  # half the index stream of every scatter and gather
        pos = pos.astype(np.int32)
    return RedBlackFine(pos, q, aggR, np.zeros(q.shape[2]), d)


def red_black_coarse(K, h, rb: RedBlackFine, shape, free):
    """See :func:`red_black_coarse_layout` (this form drops the positions)."""
    out = red_black_coarse_layout(K, h, rb, shape, free)
    return None if out is None else out[:2]


def red_black_coarse_layout(K, h, rb: RedBlackFine, shape, free):
    """The coarse levels on their red–black box grids too, from level 1 down while the
    aggregates of the level above are whole 2×2 boxes (no box split by a diagonal pair: the
    benchmark maze, open rooms, 3-cell corridors) and the level is not the last (LU) one:
    returns ``(hc, rb1)``, a copy of the hierarchy whose first levels are weighted red–black grids
    (``rbw_*`` kernels) and the finest level restricting into the first of them; else None.

    The copy lives only inside the solve (``info.hierarchy`` stays ``h``, whose levels are the
    CSR/ELL ones that any finest level can use). The third item lists, per grid level, the flat
    red–black position of each of its nodes (what a caller that edits the weights in place,
    :mod:`hjbplan.solvers.persistent`, needs to find a node).
    """
    from .hierarchy import Hierarchy

    if len(h.levels) < 2 or len(shape) != 2 or h.boxes_whole is False:
        return None
    coords = K.free_coords(np.asarray(free).ravel(), np.array(shape, np.int64))
    gshape = np.array(shape, np.int64)
    grids = []  # (pos, wts, dg, invd, aggR to the next level) per grid level
    for lvl in range(len(h.levels) - 1):
        lv = h.levels[lvl]
        ok, pos, wts, dg, invd, aggn, coords = K.rbw_layout(
            coords, gshape, h.aggs[lvl], lv.n, lv.indptr, lv.indices, lv.data, h.aggs[lvl + 1])
        if not ok:
            break
        grids.append((pos, wts, dg, invd, aggn))
        gshape = (gshape + 1) // 2
    if not grids:
        return None
    levels = list(h.levels)
    for lvl, (_, wts, dg, invd, aggn) in enumerate(grids):
        if lvl + 1 < len(grids):  # the next level is a grid too: restrict to its positions
            aggn = grids[lvl + 1][0][aggn].astype(np.int32)
        levels[lvl] = replace(h.levels[lvl], work={}, vsize=int(invd.size), grid=(
            wts, dg, invd, aggn, np.zeros(invd.shape[2], invd.dtype)))
    hc = Hierarchy(**{**h.__dict__, "levels": tuple(levels)})
    return (hc, replace(rb, aggR=grids[0][0][rb.aggR].astype(np.int32)),
            [g[0] for g in grids])
