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

__all__ = ["RedBlackFine", "red_black_fine", "red_black_coarse"]


@dataclass(frozen=True, eq=False)
class RedBlackFine:
    """The finest level on the red–black grid.

    Attributes
    ----------
    pos : int64 ndarray, shape (m,)
        Flat position of each unknown in the red–black layout.
    q : float64 ndarray, shape (2, ny + 2, n)
        1/4 on the free cells, 0 elsewhere (n = (nx + 3) // 2).
    aggR : int32 ndarray, shape (ny + 2, n)
        The level-1 aggregate of each red cell (0 where q = 0).
    tmp : float64 ndarray, shape (n,)
        A work row of the kernels.
    """

    pos: NDArray[np.int64]
    q: NDArray[np.float64]
    aggR: NDArray[np.int32]
    tmp: NDArray[np.float64]

    @property
    def size(self) -> int:
        return int(self.q.size)

    def scatter(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        """A flat grid vector holding ``v`` (one value per unknown) on the free cells, 0 elsewhere."""
        g = np.zeros(self.size)
        g[self.pos] = v
        return g

    def gather(self, g: NDArray[np.float64]) -> NDArray[np.float64]:
        """The values of the flat grid vector ``g`` on the unknowns."""
        return g[self.pos]


def red_black_fine(K, shape, free, diag, W, col, agg) -> RedBlackFine | None:
    """The red–black finest level of this operator, or None when it is not the unit 2-D
    5-point Laplacian (then the stencil-form fine level is used)."""
    if len(shape) != 2 or W.shape[1] != 4:
        return None
    ok, pos, q, aggR = K.rb_layout(np.asarray(free).reshape(shape), diag, W, col, agg)
    if not ok:
        return None
    return RedBlackFine(pos, q, aggR, np.zeros(q.shape[2]))


def red_black_coarse(K, h, rb: RedBlackFine, shape, free):
    """Level 1 on its red–black box grid too, when the aggregates of the finest level are whole
    2×2 boxes (no box split by a diagonal pair of cells: the benchmark maze, open rooms, 3-cell
    corridors): returns ``(hc, rb1)``, a copy of the hierarchy whose level 1 is the weighted
    red–black grid (``rbw_*`` kernels) and the finest level restricting into it; else None.

    The copy lives only inside the solve (``info.hierarchy`` stays ``h``, whose level 1 is the
    CSR/ELL one that any finest level can use).
    """
    from .hierarchy import Hierarchy

    if len(h.levels) < 2 or len(shape) != 2:
        return None
    lv = h.levels[0]
    ok, pos1, wts, dg, invd, aggR2 = K.rbw_layout(np.asarray(free).reshape(shape), h.aggs[0],
                                                  lv.n, lv.indptr, lv.indices, lv.data, h.aggs[1])
    if not ok:
        return None
    glv = replace(lv, work={}, grid=(wts, dg, invd, aggR2, np.zeros(invd.shape[2], invd.dtype)),
                  vsize=int(invd.size))
    hc = Hierarchy(**{**h.__dict__, "levels": (glv,) + tuple(h.levels[1:])})
    return hc, replace(rb, aggR=pos1[rb.aggR].astype(np.int32))
