"""The multigrid hierarchy: connectivity-split box aggregates and Galerkin coarse operators.

Level 0 is the stencil-form operator itself (``diag``, ``W``, ``col``), applied matrix-free: the
hierarchy stores no copy of it. Levels 1.. are CSR matrices in the preconditioner's precision
(float32 by default: the cycle is only a preconditioner, the outer Krylov residuals stay in
float64); the coarsest (≤ ``COARSE_SIZE`` unknowns) is factorised by sparse LU in float64.

The aggregates depend only on the sparsity pattern of the operator (which links carry weight),
not on its values, so a hierarchy is rebuilt from the same aggregates when only the weights
change (policy iteration): :func:`build` with ``aggs=``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from .. import linalg

__all__ = ["Hierarchy", "build", "COARSE_SIZE"]

COARSE_SIZE = 1500  # solve directly below this many unknowns
#: Off-diagonal entries per row of an ELL coarse level. A level-1 aggregate of a 2-D 5-point
#: stencil (a connected piece of a 2×2 box) has at most one neighbouring aggregate per side (the
#: two cells of the next box along a side are adjacent, so one piece), hence at most 4.
ELL_WIDTH = 4
_MAX_LEVELS = 40


@dataclass(frozen=True, eq=False)
class Level:
    """One coarse level: CSR (diagonal inside the rows and in ``invdiag``) and work vectors."""

    indptr: NDArray[np.int64]
    indices: NDArray[np.int32]
    data: NDArray[np.floating]
    invdiag: NDArray[np.floating]
    work: dict = field(default_factory=dict)
    #: the level as ELL (``ell_from_csr``: columns, entries, diagonal, bandwidth) when
    #: every row has at most ``ELL_WIDTH`` off-diagonal entries, else None; the sweeps then use it
    ell: tuple | None = None
    #: the overflow entries of a level whose rows have more than ``ELL_WIDTH`` (``hyb_from_csr``:
    #: ``optr``, ``ocol``, ``oa``; ``ell`` then holds each row's first ``ELL_WIDTH``), else None
    over: tuple | None = None
    #: the level on its red–black box grid (``rbw_layout``: weights, diagonal, 1/diagonal, the
    #: next level's aggregates of the red cells, a work row), set only inside a solve whose
    #: finest level is red–black (:func:`.grid.red_black_coarse`); its vectors then have
    #: ``vsize`` entries (the grid's cells) instead of ``n``
    grid: tuple | None = None
    vsize: int | None = None

    @property
    def n(self) -> int:
        return int(self.indptr.shape[0] - 1)

    def vec(self, name: str) -> NDArray[np.floating]:
        """A work vector of this level (allocated once, reused by every cycle)."""
        v = self.work.get(name)
        if v is None:
            v = self.work[name] = np.zeros(self.n if self.vsize is None else self.vsize,
                                           self.data.dtype)
        return v

    @property
    def nbytes(self) -> int:
        arrs = [self.indptr, self.indices, self.data, self.invdiag, *self.work.values()]
        arrs += [] if self.ell is None else list(self.ell[:3])
        arrs += [] if self.over is None else list(self.over)
        return int(sum(a.nbytes for a in arrs))


@dataclass(frozen=True, eq=False)
class Hierarchy:
    """A multigrid hierarchy for one free-node pattern; reusable across solves.

    Pass ``info.hierarchy`` back into :func:`~hjbplan.solvers.multigrid.solve_stencil`
    (``hierarchy=``) when the operator changed only in its weights (policy iteration): with
    ``reuse="all"`` the coarse levels are kept as they are (no setup; the fine level is always
    the new operator), with ``reuse="values"`` the aggregates are kept and the Galerkin
    operators recomputed from the new weights.

    Attributes
    ----------
    shape : tuple of int
        Grid shape it was built for.
    m : int
        Number of unknowns (free nodes).
    backend : {"numba", "pyamg"}
        Which implementation built it.
    setup_time : float
        Seconds spent building it (s).
    aggs : tuple of int32 ndarray
        ``aggs[ℓ][i]``: the node of level ℓ+1 that node ``i`` of level ℓ belongs to.
    levels : tuple of Level
        Levels 1.. (level 0 is the operator itself, never stored).
    dtype : numpy dtype
        Precision of the coarse levels (float32: a preconditioner only).
    col32 : int32 ndarray, shape (m, 2n)
        The ``col`` it was built with, as int32 (every pass over the fine level reads half the
        index bytes); ``col_src`` is that ``col`` itself, so a later solve on the same array
        (policy iteration) reuses it instead of converting again.
    """

    shape: tuple[int, ...]
    m: int
    backend: str
    setup_time: float
    aggs: tuple[NDArray[np.int32], ...] = ()
    levels: tuple[Level, ...] = ()
    coarse_lu: Any = None
    pyamg_solver: Any = None
    symmetric: bool = True
    dtype: Any = np.float32
    col32: Any = None
    col_src: Any = None
    #: ``(hc, rb)``: the red–black grid form the symmetric solve that returned this hierarchy
    #: ran on (unit 2-D Laplacian only; see ``grid.red_black_coarse``), or None. It lets
    #: :class:`~hjbplan.solvers.multigrid.LaplacePreconditioner` take the levels as they are,
    #: with no system or layout built again.
    grid_form: Any = None
    #: False when some 2×2 box of the finest grid holds two or more level-1 aggregates (a box
    #: split by an obstacle into pieces: then level 1 has no red–black box grid, and
    #: ``grid.red_black_coarse_layout`` returns at once instead of computing the grid
    #: coordinates to find out, ~6 ms at 1024²); None when not known (aggregates passed in, or
    #: a nonsymmetric operator, which never takes that layout)
    boxes_whole: bool | None = None
    #: The Galerkin pattern kept for a refresh on the same aggregates (nonsymmetric operators
    #: whose every link carries weight: policy evaluation at σ > 0): ``(off, steps)`` with ``off``
    #: the level-1 offsets of the finest links (``stencil_to_coarse_csr_kept``) and ``steps[k-1]``
    #: the ``(off, dpos)`` of level k → k+1 (``galerkin_offsets``); None when not kept.
    kept: Any = None

    @property
    def n_levels(self) -> int:
        """Number of levels, the finest included."""
        if self.backend == "pyamg":
            return len(self.pyamg_solver.levels)
        return len(self.levels) + 1

    @property
    def level_sizes(self) -> tuple[int, ...]:
        """Unknowns per level, finest first."""
        if self.backend == "pyamg":
            return tuple(int(lv.A.shape[0]) for lv in self.pyamg_solver.levels)
        return (self.m,) + tuple(lv.n for lv in self.levels)

    @property
    def nbytes(self) -> int:
        """Bytes held by the coarse levels and aggregates (the coarse LU factors and ``col32``,
        16 B per unknown, not counted)."""
        return int(sum(lv.nbytes for lv in self.levels) + sum(a.nbytes for a in self.aggs))


def compact_col(col, old: Hierarchy | None = None):
    """``col`` as int32 (``old.col32`` when ``old`` was built on this very array)."""
    if old is not None and old.col32 is not None and old.col_src is col:
        return old.col32
    if col.shape[0] >= np.iinfo(np.int32).max:
        return col
    return np.ascontiguousarray(col, dtype=np.int32)  # the stencil's own array when already int32


def _level(indptr, indices, data, diag, dtype, like: Level | None = None) -> Level:
    """A coarse level of CSR (indptr, indices, data). ``like``: a level of the same pattern
    stored as ELL (a refresh): its columns and bandwidth are kept, only the entries refilled."""
    with np.errstate(divide="ignore"):
        inv = np.where(diag != 0, 1.0 / np.where(diag != 0, diag, 1.0), 0.0)
    K = linalg.kernels()
    data = np.ascontiguousarray(data, dtype=dtype)
    inv = np.ascontiguousarray(inv, dtype=dtype)
    # the ELL sweeps take any pattern of at most ELL_WIDTH off-diagonal entries a row and no
    # transpose positions; a wider level takes the hybrid form (ELL_WIDTH slots a row and the
    # overflow entries in a small CSR), whose sweeps are the ELL ones with an overflow loop
    diag = np.ascontiguousarray(diag, dtype=dtype)
    if like is not None and like.ell is not None and like.over is None:
        ecol, _, _, band = like.ell
        ea = np.empty_like(like.ell[1])
        K.ell_values(indptr, indices, data, ea)
        return Level(indptr, indices, data, inv, ell=(ecol, ea, diag, band))
    ok, ecol, ea, band = K.ell_from_csr(indptr, indices, data, ELL_WIDTH)
    if ok:
        return Level(indptr, indices, data, inv, ell=(ecol, ea, diag, int(band)))
    ecol, ea, band, optr, ocol, oa = K.hyb_from_csr(indptr, indices, data, ELL_WIDTH)
    return Level(indptr, indices, data, inv, ell=(ecol, ea, diag, int(band)),
                 over=(optr, ocol, oa))


def _coarse_factor(lv: Level):
    A = sp.csr_matrix((lv.data.astype(np.float64), lv.indices, lv.indptr), shape=(lv.n, lv.n)).tocsc()
    try:
        return spla.splu(A)
    except RuntimeError as e:  # exactly singular
        raise ValueError(
            "the operator is singular: some connected group of free nodes touches no boundary "
            "node and has no absorption (e.g. a region closed by reflecting walls); give it a "
            f"Dirichlet node or absorption ({e})"
        ) from None


def _fine_lu(diag, W, col):
    A = linalg.stencil_csr(diag, W, col).tocsc()
    try:
        return spla.splu(A)
    except RuntimeError as e:
        raise ValueError(f"the operator is singular; give every region a Dirichlet node ({e})") from None


def _kept_pattern(off, levels, aggs):
    """The ``Hierarchy.kept`` of a new hierarchy (``off``: the level-1 offsets of
    ``stencil_to_coarse_csr_kept``), or None where its pattern is not kept."""
    K = linalg.kernels()
    steps = []
    for k in range(1, len(levels)):
        fine, coarse = levels[k - 1], levels[k]
        ok, goff, dpos = K.galerkin_offsets(fine.indptr, fine.indices, aggs[k], coarse.indptr,
                                            coarse.indices)
        if not ok:
            return None
        steps.append((goff, dpos))
    return off, tuple(steps)


def _refresh(old: Hierarchy, diag, W, col32, t0) -> Hierarchy | None:
    """``old`` rebuilt for new weights on its kept pattern (bit for bit what :func:`build` with
    ``aggs=old.aggs`` returns), or None when a link of the finest level carries no weight now."""
    K = linalg.kernels()
    off, steps = old.kept
    lv = old.levels[0]
    ok, cx, cd = K.coarse_values(diag, W, col32, off, old.aggs[0], lv.indptr)
    if not ok:
        return None
    levels = [_level(lv.indptr, lv.indices, cx, cd, old.dtype, like=lv)]
    for k, (goff, dpos) in enumerate(steps, start=1):
        cx, cd = K.galerkin_values(old.levels[k - 1].indptr, cx, old.aggs[k], goff,
                                   old.levels[k].indptr, dpos)
        lv = old.levels[k]
        levels.append(_level(lv.indptr, lv.indices, cx, cd, old.dtype, like=lv))
    last = levels[-1]
    lu = _coarse_factor(Level(last.indptr, last.indices, cx, last.invdiag))
    return Hierarchy(shape=old.shape, m=old.m, backend="numba",
                     setup_time=time.perf_counter() - t0, aggs=old.aggs, levels=tuple(levels),
                     coarse_lu=lu, symmetric=old.symmetric, dtype=old.dtype, col32=col32,
                     col_src=old.col_src, kept=old.kept)


def build(shape, free, diag, W, col, symmetric: bool, aggs=None, coarse_size: int = COARSE_SIZE,
          dtype=np.float32, col32=None, old: Hierarchy | None = None) -> Hierarchy:
    """Build the hierarchy of a stencil-form operator (numba kernels).

    ``aggs``: the aggregates of an earlier hierarchy on the same pattern (only the Galerkin
    products are recomputed); otherwise new aggregates are formed from the grid coordinates.
    ``col32``: ``col`` as int32 when the caller has it already (:func:`compact_col`).
    ``old``: that earlier hierarchy (with ``aggs=old.aggs``): where it kept its Galerkin pattern
    (:attr:`Hierarchy.kept`: a nonsymmetric operator whose every link carries weight, built on
    this very ``col``) and every link still carries weight, the products are added into that
    pattern (bit for bit the same hierarchy; 1024² maze, a σ = 0.5 system: 58.6 → 16.9 ms).
    """
    K = linalg.kernels()
    t0 = time.perf_counter()
    m = diag.shape[0]
    col32 = compact_col(col) if col32 is None else col32
    if (old is not None and old.kept is not None and aggs is old.aggs and old.col_src is col
            and old.dtype == dtype and not symmetric):
        h = _refresh(old, diag, W, col32, t0)
        if h is not None:
            return h
    if m <= coarse_size:
        return Hierarchy(shape=tuple(shape), m=m, backend="numba", setup_time=time.perf_counter() - t0,
                         coarse_lu=_fine_lu(diag, W, col), symmetric=symmetric, dtype=dtype,
                         col32=col32, col_src=col)
    if aggs is None:
        coords = K.free_coords(free.ravel(), np.array(shape, np.int64))
        cshape = (np.array(shape, np.int64) + 1) // 2
        agg, nc, coords = K.stencil_box_aggregate(W, col32, coords, cshape)
        # the pieces' boxes are their coarse coordinates: a box repeated is a split box (only
        # symmetric solves read it: the red–black layout is the unit Laplacian's)
        boxes_whole = None if (len(shape) != 2 or not symmetric) else (nc == 0 or int(np.bincount(
            coords[:, 0].astype(np.int64) * int(cshape[1]) + coords[:, 1]).max()) <= 1)
    else:
        boxes_whole = None
        agg = aggs[0]
        nc = int(agg.max()) + 1 if agg.size else 0
    off = None  # the pattern kept for refreshes (policy evaluation: nonsymmetric; ~10 ms at 1024²)
    if symmetric:
        cp, cj, cx, cd = K.stencil_to_coarse_csr(diag, W, col32, agg, nc)
    else:
        cp, cj, cx, cd, ok, off = K.stencil_to_coarse_csr_kept(diag, W, col32, agg, nc)
        off = off if ok else None
    new_aggs = [agg]
    levels = [_level(cp, cj, cx, cd, dtype)]
    # the coarse levels aggregate in float64 values (pattern only), stored in `dtype`
    cur = (cp, cj, cx)
    for k in range(1, _MAX_LEVELS):
        n = cur[0].shape[0] - 1
        if n <= coarse_size:
            break
        if aggs is not None:
            if k >= len(aggs):
                break
            agg = aggs[k]
            nc = int(agg.max()) + 1 if agg.size else 0
        else:
            cshape = (cshape + 1) // 2
            agg, nc, coords = K.box_aggregate(cur[0], cur[1], cur[2], coords, cshape)
            if nc > 0.9 * n and n <= 40 * coarse_size:
                break  # coarsening stalled; the direct solve is still cheap here
        cp, cj, cx, cd = K.galerkin_aggregate(cur[0], cur[1], cur[2], agg, nc)
        new_aggs.append(agg)
        levels.append(_level(cp, cj, cx, cd, dtype))
        cur = (cp, cj, cx)
    lu = _coarse_factor(Level(cur[0], cur[1], cur[2].astype(np.float64), levels[-1].invdiag))
    kept = None if off is None else _kept_pattern(off, levels, new_aggs)
    return Hierarchy(shape=tuple(shape), m=m, backend="numba", setup_time=time.perf_counter() - t0,
                     aggs=tuple(new_aggs), levels=tuple(levels), coarse_lu=lu, symmetric=symmetric,
                     dtype=dtype, col32=col32, col_src=col, boxes_whole=boxes_whole, kept=kept)
