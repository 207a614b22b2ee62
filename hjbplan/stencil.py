"""The 2n-neighbour graph of the free nodes, built once per world.

Every solver reads neighbours through a :class:`Stencil`, so the array edge, periodic axes and
reflecting walls are handled in one place.

Neighbour order: column ``2*i`` is ``x − e_i`` and column ``2*i + 1`` is ``x + e_i`` (axis ``i``,
axis order). ``nbr`` indexes the *extended* value vector ``ext`` of length ``size + 1``:
``ext[:size]`` is the field in C order and ``ext[size]`` the implicit wall beyond the array edge
(value ``edge_cost``). A neighbour that is a reflecting wall (or a reflecting edge) points at the
node itself, so its difference ``J(nb) − J(x)`` is zero and its weight drops out of the generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse import csgraph

from .world import World

__all__ = ["Stencil", "build_stencil", "check_well_posed", "index_dtype"]


def index_dtype(size: int) -> type:
    """int32 for node indices of a grid of ``size`` cells (plus the edge slot) if they fit, else int64.

    >>> index_dtype(4096 * 4096), index_dtype(2**31)
    (<class 'numpy.int32'>, <class 'numpy.int64'>)
    """
    return np.int32 if size + 1 < 2**31 - 1 else np.int64


@dataclass(frozen=True, eq=False)
class Stencil:
    """Index arrays describing the neighbours of every free node.

    Attributes
    ----------
    shape : tuple of int
    free_flat : int (m,)
        Flat (C-order) indices of the m free nodes.
    nbr : int (m, 2n)
        Neighbour indices into the extended vector (``size`` = edge slot; the node itself when the
        neighbour reflects).
    col : int (m, 2n)
        Position of the neighbour among the free nodes, −1 when it is a boundary node, the edge or
        the node itself (reflection).

    The index arrays are int32 when every index fits (fewer than 2³¹ − 1 cells: half the memory,
    ~36 bytes per free node in 2-D), else int64 (:func:`index_dtype`); read-only.
    is_self : bool (m, 2n)
        The neighbour reflects (move stays in place).
    """

    shape: tuple[int, ...]
    free_flat: NDArray[np.integer]
    nbr: NDArray[np.integer]
    col: NDArray[np.integer]
    is_self: NDArray[np.bool_]

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def m(self) -> int:
        return int(self.free_flat.size)

    def extend(self, field: NDArray[np.float64], edge_value: float) -> NDArray[np.float64]:
        """The extended vector ``[field.ravel(), edge_value]``."""
        ext = np.empty(self.size + 1)
        ext[: self.size] = field.ravel()
        ext[self.size] = edge_value
        return ext

    def differences(self, ext: NDArray[np.float64]) -> NDArray[np.float64]:
        """``d[k, j] = ext[nbr[k, j]] − ext[free_flat[k]]``, shape (m, 2n)."""
        return ext[self.nbr] - ext[self.free_flat][:, None]


def build_stencil(world: World) -> Stencil:
    """Build (and cache on the world) the neighbour structure of ``world``."""
    cached = world._cache.get("stencil")
    if cached is not None:
        return cached
    shape = world.shape
    n = world.ndim
    size = int(np.prod(shape))
    itype = index_dtype(size)
    free_flat = np.flatnonzero(world.free).astype(itype)
    idx = np.unravel_index(free_flat, shape)
    strides = np.array([int(np.prod(shape[i + 1 :])) for i in range(n)], dtype=itype)
    reflect_flat = world.reflecting.ravel()
    nbr = np.empty((free_flat.size, 2 * n), dtype=itype)
    for ax in range(n):
        for k, step in enumerate((-1, 1)):
            j = idx[ax] + step
            if world.periodic[ax]:
                j = np.mod(j, shape[ax])
                nb = free_flat + (j - idx[ax]) * strides[ax]
            else:
                out = (j < 0) | (j >= shape[ax])
                nb = free_flat + step * strides[ax]
                nb[out] = free_flat[out] if world.edge_reflecting else size
            inside = nb < size
            refl = np.zeros(nb.shape, bool)
            refl[inside] = reflect_flat[nb[inside]]
            nb[refl] = free_flat[refl]
            nbr[:, 2 * ax + k] = nb
    pos = np.full(size + 1, -1, dtype=itype)
    pos[free_flat] = np.arange(free_flat.size, dtype=itype)
    is_self = nbr == free_flat[:, None]
    col = np.where(is_self, itype(-1), pos[nbr])
    del pos
    for a in (free_flat, nbr, col, is_self):
        a.setflags(write=False)
    st = Stencil(tuple(shape), free_flat, nbr, col, is_self)
    world._cache["stencil"] = st
    return st


def check_well_posed(world: World, st: Stencil) -> None:
    """Every free region must touch an absorbing (Dirichlet) node, else the value is not unique.

    Regions are the connected components of the stencil graph (periodic axes and reflecting
    walls included); a region touches an absorbing node when one of its neighbours is an
    obstacle, a goal or the absorbing array edge.
    """
    if not st.is_self.any() and (st.col < 0).any():
        return  # no reflecting link: a region touching nothing absorbing would be the whole grid
    bnd = (~st.is_self & (st.col < 0)).any(axis=1)
    if bnd.all():
        return
    keep = st.col >= 0
    rows = np.broadcast_to(np.arange(st.m)[:, None], st.col.shape)[keep]
    graph = sparse.csr_matrix((np.ones(rows.size), (rows, st.col[keep])), shape=(st.m, st.m))
    ncomp, lab = csgraph.connected_components(graph, directed=False)
    touching = np.zeros(ncomp, bool)
    touching[lab[bnd]] = True
    if not touching.all():
        bad = int(np.flatnonzero(~touching)[0])
        cells = np.flatnonzero(lab == bad)
        first = tuple(int(i) for i in np.unravel_index(st.free_flat[cells[0]], world.shape))
        raise ValueError(
            f"a free region of {cells.size} cell(s) (first at index {first}) is enclosed by "
            "reflecting walls only, so its value is not determined; add a goal in it, make one of "
            "its walls absorbing, or mark it as obstacle"
        )
