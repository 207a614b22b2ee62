"""A harmonic solver state that survives map edits (the warm path of incremental planning).

:func:`~hjbplan.solvers.harmonic.solve_harmonic` builds everything per call: the stencil of the
free cells, the multigrid hierarchy on them, the red–black form of its finest level. When a map
changes in a few cells (an :class:`~hjbplan.problems.incremental.IncrementalPlanner` edit) almost
none of that changes. :class:`HarmonicState` keeps it:

* **Every cell is an unknown.** The vectors live on the fixed red–black layout of the padded
  grid (:mod:`hjbplan.solvers.multigrid.grid`: ``v[c, k, h]`` is padded cell
  (k, 2h + (k + c) % 2)); a boundary cell (obstacle, goal) is an identity row ``x = 0`` there,
  through ``q = 0`` (its terminal cost enters the right-hand side of its free neighbours). So
  the numbering and the pattern never change; an edit rewrites ``q``, ``b`` and ``x`` on the
  edited cells and their neighbours only (a window around the edit), not the whole grid.
* **One hierarchy, built once for a support pattern S** (the free cells when it was built) and
  kept while the free cells stay inside S. An edit inside S updates it in place to the Galerkin
  hierarchy of the new free cells on the same aggregates (:meth:`HarmonicState.update`: the
  Galerkin product is linear, so the change of level 1 is carried down through the aggregates
  and added into each level's storage; the coarsest level is factorised again). It is only a
  preconditioner either way: the outer flexible conjugate residuals stop on the true float64 residual
  ``‖b − AΦ‖₂/‖b‖₂`` of the *current* map. A cell freed outside S, or a solve that needs more
  iterations than the owner allows (``IncrementalPlanner``: ``REBUILD_ITERATIONS``), rebuilds it
  for the current free cells.
* **Warm start and a local solve.** The previous Φ is kept on the grid; cells that became
  obstacles or goals are zeroed, newly freed cells start from the nearest previously free
  value. Before the global iterations, the warm-start residual (concentrated around the edit)
  is removed by an exact sparse solve in a window around the edited cells with the field
  outside held fixed; the global flexible conjugate residuals (their work vectors kept too)
  then start from it.
  Value and policy are read off the red–black vector by a grid kernel (no stencil is built).
* **As a preconditioner.** :meth:`HarmonicState.laplace_preconditioner` hands the kept
  hierarchy to nonsymmetric systems on the current free cells (:class:`LaplaceOnState`, the
  interface of :class:`~hjbplan.solvers.multigrid.LaplacePreconditioner`): the policy
  evaluations of σ² ≫ δ, without a Laplace hierarchy built per solve.

It applies where the cold solver's red–black path does: a 2-D world without reflecting walls
or periodic axes, more than :data:`hjbplan.solvers.linalg.DIRECT_LIMIT` free cells, and numba
installed (:meth:`HarmonicState.applies`); elsewhere the caller solves cold with
``solve_harmonic(initial=...)``, the same equations and the same converged answer.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray
from scipy import ndimage

from ..result import IterationInfo, Solution, Status
from ..stencil import build_stencil
from ..world import World
from . import linalg
from .harmonic import checked

try:  # numba (the 'fast' extra)
    from . import _persistent_kernels as _PK
except ImportError:  # pragma: no cover - the plain install
    _PK = None

__all__ = ["HarmonicState", "LaplaceOnState", "rb_slices", "to_red_black", "from_red_black"]


# ----------------------------------------------------------------------------- layout
def rb_slices(k0: int, k1: int, j0: int, j1: int):
    """The four parity classes of the grid block rows ``k0:k1``, columns ``j0:j1`` in the
    red–black layout: tuples ``(c, rb_rows, rb_cols, block_rows, block_cols)`` of slices, so that
    ``v[c, rb_rows, rb_cols]`` and ``block[block_rows, block_cols]`` are the same cells (cell
    (k, j) is ``v[(k + j) % 2, k + 1, (j + 1) // 2]``)."""
    out = []
    for pk in (0, 1):
        ka = k0 + ((pk - k0) % 2)
        if ka >= k1:
            continue
        for pj in (0, 1):
            ja = j0 + ((pj - j0) % 2)
            if ja >= j1:
                continue
            cnt = len(range(ja, j1, 2))
            ha = (ja + 1) // 2
            out.append(((pk + pj) % 2, slice(ka + 1, k1 + 1, 2), slice(ha, ha + cnt),
                        slice(ka - k0, k1 - k0, 2), slice(ja - j0, j1 - j0, 2)))
    return out


def rb_shape(shape: tuple[int, int]) -> tuple[int, int, int]:
    """Shape of the red–black layout of a 2-D grid: ``(2, ny + 2, (nx + 3) // 2)``."""
    return (2, shape[0] + 2, (shape[1] + 3) // 2)


def to_red_black(block: NDArray, v: NDArray, k0: int = 0, j0: int = 0) -> None:
    """Write the grid block ``block`` (its corner at cell (k0, j0)) into the red–black array ``v``."""
    k1, j1 = k0 + block.shape[0], j0 + block.shape[1]
    for c, rr, rc, br, bc in rb_slices(k0, k1, j0, j1):
        v[c, rr, rc] = block[br, bc]


def from_red_black(v: NDArray, shape: tuple[int, int], k0: int = 0, j0: int = 0,
                   out: NDArray | None = None) -> NDArray:
    """The grid block of ``shape`` with its corner at cell (k0, j0), read from ``v``."""
    out = np.empty(shape, v.dtype) if out is None else out
    for c, rr, rc, br, bc in rb_slices(k0, k0 + shape[0], j0, j0 + shape[1]):
        out[br, bc] = v[c, rr, rc]
    return out


def boundary_rhs(world: World, k0: int, k1: int, j0: int, j1: int) -> NDArray[np.float64]:
    """The harmonic right-hand side on the block rows ``k0:k1``, columns ``j0:j1``: on a free
    cell the sum of the terminal costs of its non-free neighbours (``edge_cost`` beyond the
    array edge), 0 on the other cells (the stencil form's ``rhs``, without reflecting walls)."""
    ny, nx = world.shape
    a0, a1, b0, b1 = max(k0 - 1, 0), min(k1 + 1, ny), max(j0 - 1, 0), min(j1 + 1, nx)
    hi = (k1 - k0 + 2, j1 - j0 + 2)
    val = np.full(hi, float(world.edge_cost))  # padded by one cell: off-grid cells are the edge
    free = np.zeros(hi, bool)
    sl = (slice(a0 - k0 + 1, a1 - k0 + 1), slice(b0 - j0 + 1, b1 - j0 + 1))
    f = world.free[a0:a1, b0:b1]
    val[sl] = np.where(f, 0.0, world.cost[a0:a1, b0:b1])
    free[sl] = f
    rhs = val[:-2, 1:-1] + val[2:, 1:-1] + val[1:-1, :-2] + val[1:-1, 2:]
    return np.where(free[1:-1, 1:-1], rhs, 0.0)


# ----------------------------------------------------------------------------- level edits
def _sum_entries(I, J, V):  # I, J int64 (the key I·n + J)
    """(I, J, v) with duplicate (I, J) pairs summed and zero sums dropped."""
    if I.size == 0:
        return I, J, V
    key = I * (int(max(I.max(), J.max())) + 1) + J
    u, inv = np.unique(key, return_inverse=True)
    v = np.bincount(inv, weights=V)
    first = np.zeros(u.size, np.int64)
    first[inv] = np.arange(inv.size)
    keep = v != 0
    return I[first][keep], J[first][keep], v[keep]


def _set_inverse(inv, d, idx):
    d = d[idx]
    inv[idx] = np.where(d != 0, 1.0 / np.where(d != 0, d, 1.0), 0.0)


def _apply_csr(lv, I, J, V) -> None:
    """``A[I, J] += V`` in a CSR level (the entries exist: the support's pattern holds every
    link of a subset of its cells); the diagonal also into ``invdiag``."""
    for i, j, v in zip(I.tolist(), J.tolist(), V.tolist(), strict=True):
        p0, p1 = lv.indptr[i], lv.indptr[i + 1]
        p = p0 + int(np.flatnonzero(lv.indices[p0:p1] == j)[0])
        lv.data[p] += v
        if i == j and lv.ell is None and lv.grid is None:
            d = lv.data[p]
            lv.invdiag[i] = 1.0 / d if d != 0 else 0.0


def _apply_ell(lv, I, J, V) -> None:
    """An ELL level, or a hybrid one (an entry beyond the row's ELL slots is an overflow one)."""
    ecol, ea, dg, _ = lv.ell
    for i, j, v in zip(I.tolist(), J.tolist(), V.tolist(), strict=True):
        if i == j:
            dg[i] += v
            lv.invdiag[i] = 1.0 / dg[i] if dg[i] != 0 else 0.0
            continue
        slot = np.flatnonzero(ecol[i] == j)
        if slot.size:
            ea[i, int(slot[0])] += v
            continue
        optr, ocol, oa = lv.over
        p0 = int(optr[i])
        oa[p0 + int(np.flatnonzero(ocol[p0:optr[i + 1]] == j)[0])] += v


def _apply_grid(lv, pos, I, J, V) -> None:
    """A red–black box-grid level: ``wts[d]`` holds −A[I, J] for the neighbour J of I in
    direction d (above, below, left, right), ``dg`` the diagonal, ``invd`` its inverse."""
    wts, dg, invd = lv.grid[0], lv.grid[1], lv.grid[2]
    _, ny2, n = dg.shape
    pi, pj = pos[I], pos[J]
    ci, ki, hi = pi // (ny2 * n), (pi // n) % ny2, pi % n
    cj, kj, hj = pj // (ny2 * n), (pj // n) % ny2, pj % n
    xi = 2 * hi + (ki + ci) % 2
    xj = 2 * hj + (kj + cj) % 2
    dk, dj = kj - ki, xj - xi
    on = I == J
    dg[ci[on], ki[on], hi[on]] += V[on].astype(dg.dtype)
    off = ~on
    d = np.select([dk == -1, dk == 1, dj == -1, dj == 1], [0, 1, 2, 3], -1)[off]
    if np.any(d < 0):
        raise AssertionError("a grid level's link does not join side neighbours")
    np.add.at(wts, (d, ci[off], ki[off], hi[off]), -V[off].astype(wts.dtype))
    c, k, hh = ci[on], ki[on], hi[on]
    g = dg[c, k, hh]
    invd[c, k, hh] = np.where(g > 0, 1.0 / np.where(g > 0, g, 1.0), 0.0)


# ----------------------------------------------------------------------------- state
@dataclass(eq=False)
class HarmonicState:
    """Multigrid state for repeated harmonic solves of one 2-D grid whose map changes.

    Attributes
    ----------
    shape : (ny, nx)
    support : bool ndarray (ny, nx)
        The free cells the hierarchy was built for; the current free cells must lie inside it.
    hc, rb_support :
        The hierarchy with its coarse levels on red–black box grids, and the red–black finest
        level of ``support`` (:func:`hjbplan.solvers.multigrid.grid.red_black_fine`).
    q, b, x : float64 ndarrays in the red–black layout (:func:`rb_shape`)
        1/4 on the current free cells (else 0), the right-hand side, the current Φ on the free
        cells (0 elsewhere).
    world : World
        The map ``q``, ``b`` and ``x`` describe.
    first_iterations : int
        Iterations of the first solve on it (the owner's rebuild criterion compares with it).
    """

    shape: tuple[int, int]
    support: NDArray[np.bool_]
    hc: object
    rb_support: object
    q: NDArray[np.float64]
    b: NDArray[np.float64]
    x: NDArray[np.float64]
    world: World
    #: the level-1 aggregate of each support cell (−1 elsewhere)
    agg_grid: NDArray[np.int32] | None = None
    #: per red–black grid level, the flat position of each node (``red_black_coarse_layout``)
    positions: list | None = None
    first_iterations: int = 0
    work: dict | None = None
    #: set by the owner when the kept hierarchy should be rebuilt before the next solve
    rebuild: bool = False
    #: half-width (cells) of the window of the local solve around the edited cells
    window: int = 16

    # ------------------------------------------------------------------ construction
    @staticmethod
    def applies(world: World) -> bool:
        """Whether the persistent path serves this world (see the module docstring)."""
        if world.ndim != 2 or not linalg.numba_available():
            return False
        if any(world.periodic) or world.edge_reflecting or np.any(world.reflecting):
            return False
        return int(np.count_nonzero(world.free)) > linalg.DIRECT_LIMIT

    @classmethod
    def build(cls, world: World) -> HarmonicState | None:
        """The state for ``world`` (hierarchy built on its free cells), or None where the
        red–black multigrid path does not apply (then solve cold)."""
        if not cls.applies(world):
            return None
        from .multigrid import grid, setup_hierarchy

        K = linalg.kernels()
        st = build_stencil(world)
        free = world.free
        m = st.m
        diag = np.full(m, 4.0)
        W = np.where(st.col >= 0, 1.0, 0.0)
        h = setup_hierarchy(world.shape, free, diag, W, st.col, symmetric=True)
        if not h.levels:
            return None
        rb = grid.red_black_fine(K, world.shape, free, diag, W, h.col32, h.aggs[0])
        if rb is None:
            return None
        hc, rbc, positions = grid.red_black_coarse_layout(K, h, rb, world.shape, free) or (
            h, rb, [])
        shp = rb_shape(world.shape)
        b = np.zeros(shp)
        to_red_black(boundary_rhs(world, 0, world.shape[0], 0, world.shape[1]), b)
        agg_grid = np.full(world.shape, -1, np.int32)
        agg_grid.ravel()[st.free_flat] = h.aggs[0]
        # keep nothing of the stencil form (the red–black cycle never reads col) nor the
        # unknowns' positions (every vector here is a grid vector)
        from .multigrid.hierarchy import Hierarchy

        hc = Hierarchy(**{**hc.__dict__, "col32": None, "col_src": None})
        rbc = grid.RedBlackFine(np.zeros(0, np.int64), rbc.q, rbc.aggR, rbc.tmp)
        state = cls(shape=tuple(world.shape), support=np.array(free), hc=hc, rb_support=rbc,
                    q=rbc.q.copy(), b=b, x=np.zeros(shp), world=world,
                    agg_grid=agg_grid, positions=positions)
        state._refactor_coarsest()  # the symmetric-mode LU from the first solve on
        return state

    def covers(self, world: World) -> bool:
        """Whether ``world`` can be solved on this state (same grid, free cells inside the
        support, and the persistent path applies)."""
        return (tuple(world.shape) == self.shape and self.applies(world)
                and not np.any(world.free & ~self.support))

    # ------------------------------------------------------------------ edits
    def _changed_box(self, world: World):
        """Bounding box (k0, k1, j0, j1) of the cells whose role or terminal cost changed, or
        None when nothing did; the whole grid when the edge cost changed."""
        old = self.world
        ny, nx = self.shape
        if float(old.edge_cost) != float(world.edge_cost):
            return 0, ny, 0, nx
        if old.obstacle is world.obstacle and old.goal is world.goal and old.cost is world.cost:
            return None
        bnd = ~world.free
        diff = (old.free != world.free) | (bnd & (old.cost != world.cost))
        rows = np.flatnonzero(diff.any(axis=1))
        if rows.size == 0:
            return None
        cols = np.flatnonzero(diff[rows[0]:rows[-1] + 1].any(axis=0))
        return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1

    def update(self, world: World) -> tuple[int, int, int, int] | None:
        """Move the state to ``world`` (``covers(world)`` must hold): rewrite ``q``, ``b`` and
        the warm start ``x`` around the edited cells. Returns the box of edited cells."""
        box = self._changed_box(world)
        self_world, self.world = self.world, world
        if box is None:
            return None
        ny, nx = self.shape
        k0, k1, j0, j1 = box
        # q and x on the edited cells; b on them and their neighbours
        a0, a1, c0, c1 = max(k0 - 1, 0), min(k1 + 1, ny), max(j0 - 1, 0), min(j1 + 1, nx)
        to_red_black(boundary_rhs(world, a0, a1, c0, c1), self.b, a0, c0)
        free = world.free[k0:k1, j0:j1]
        to_red_black(np.where(free, 0.25, 0.0), self.q, k0, j0)
        was = self_world.free[k0:k1, j0:j1]
        x = from_red_black(self.x, free.shape, k0, j0)
        newly = free & ~was
        if newly.any():
            # newly freed cells: the nearest previously free value (looked for in a margin)
            g = 8
            e0, e1, f0, f1 = max(k0 - g, 0), min(k1 + g, ny), max(j0 - g, 0), min(j1 + g, nx)
            wasw = self_world.free[e0:e1, f0:f1].copy()
            wasw[k0 - e0:k1 - e0, j0 - f0:j1 - f0] &= ~newly  # (they were not free)
            if wasw.any():
                xw = from_red_black(self.x, wasw.shape, e0, f0)
                _, idx = ndimage.distance_transform_edt(~wasw, return_indices=True)
                near = xw[tuple(idx)][k0 - e0:k1 - e0, j0 - f0:j1 - f0]
                x = np.where(newly, near, x)
        to_red_black(np.where(free, x, 0.0), self.x, k0, j0)
        if np.any(free != was):
            self._update_hierarchy(self_world.free, world.free, box)
        return box

    # ------------------------------------------------------------------ hierarchy
    def _fine_delta(self, old_free, new_free, box):
        """The change of ``Pᵀ A P`` (level 1) when the free cells change in ``box``: arrays
        (I, J, v) of level-1 entries, duplicates summed. ``A`` is the unit 5-point Laplacian on
        the free cells (diagonal 4, −1 per link between two free cells), ``P`` the support's
        piecewise-constant aggregation restricted to the free cells."""
        ny, nx = self.shape
        k0, k1, j0, j1 = box
        a0, a1, c0, c1 = max(k0 - 1, 0), min(k1 + 1, ny), max(j0 - 1, 0), min(j1 + 1, nx)
        of = old_free[a0:a1, c0:c1].astype(np.int64)
        nf = new_free[a0:a1, c0:c1].astype(np.int64)
        ag = self.agg_grid[a0:a1, c0:c1].astype(np.int64)
        d = nf - of
        t = d != 0
        Is, Js, Vs = [ag[t]], [ag[t]], [4.0 * d[t]]
        for sl1, sl2 in (((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
                         ((slice(None, -1), slice(None)), (slice(1, None), slice(None)))):
            dl = nf[sl1] * nf[sl2] - of[sl1] * of[sl2]
            e = dl != 0
            i, j, v = ag[sl1][e], ag[sl2][e], -dl[e].astype(float)
            Is += [i, j]
            Js += [j, i]
            Vs += [v, v]
        return _sum_entries(np.concatenate(Is), np.concatenate(Js), np.concatenate(Vs))

    def _update_hierarchy(self, old_free, new_free, box) -> None:
        """Make the kept hierarchy the Galerkin hierarchy of the new free cells on the support's
        aggregates, in place: Galerkin products are linear, so the change of level 1 is carried
        down level by level through the aggregates (``ΔA_{ℓ+1} = P_ℓᵀ ΔA_ℓ P_ℓ``) and written
        into whichever form each level is stored in (red–black box grid, ELL, CSR); the coarsest
        level is factorised again (an aggregate left with no free cell gets an identity row)."""
        h = self.hc
        I, J, V = self._fine_delta(old_free, new_free, box)
        L = len(h.levels)
        for lvl in range(1, L + 1):
            if I.size == 0:
                return
            lv = h.levels[lvl - 1]
            if (lv.grid is None and lv.ell is None) or lvl == L:
                _apply_csr(lv, I, J, V)  # (a grid or ELL level's CSR is not read after the build)
            if lv.grid is not None:
                _apply_grid(lv, self.positions[lvl - 1], I, J, V)
            elif lv.ell is not None:
                _apply_ell(lv, I, J, V)
            if lvl == L:
                self._refactor_coarsest()
                return
            agg = h.aggs[lvl]
            I, J, V = _sum_entries(agg[I].astype(np.int64), agg[J].astype(np.int64), V)

    def _refactor_coarsest(self) -> None:
        h = self.hc
        lv = h.levels[-1]
        A = sp.csr_matrix((lv.data.astype(np.float64), lv.indices, lv.indptr), shape=(lv.n, lv.n))
        d = A.diagonal()
        if np.any(d == 0):
            A = A + sp.diags((d == 0).astype(float))
        # the level is symmetric positive definite: a symmetric-mode LU (minimum degree on
        # A + Aᵀ, diagonal pivots) has a third fewer entries than the default one at 1024²
        # (coarsest 1041 unknowns: factor 1.5 against 1.6 ms, each of the ~14 solves per
        # iteration 53 against 76 µs)
        lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        object.__setattr__(h, "coarse_lu", lu)

    # ------------------------------------------------------------------ solving
    def local_solve(self, box) -> None:
        """Solve the harmonic equations exactly on the free cells of the window ``box`` dilated
        by :attr:`window`, with Φ outside the window held at its current values (a sparse LU of
        the window's unit 5-point Laplacian): removes the warm-start residual around an edit."""
        ny, nx = self.shape
        w = self.window
        k0, k1, j0, j1 = box
        k0, k1, j0, j1 = max(k0 - w, 0), min(k1 + w, ny), max(j0 - w, 0), min(j1 + w, nx)
        if (k1 - k0) * (j1 - j0) > 40_000:
            return  # a large edit: the global iteration does it
        # the window with a one-cell ring of the outside values (0 off the grid and on non-free)
        a0, a1, c0, c1 = max(k0 - 1, 0), min(k1 + 1, ny), max(j0 - 1, 0), min(j1 + 1, nx)
        xr = np.zeros((k1 - k0 + 2, j1 - j0 + 2))
        xr[a0 - k0 + 1:a1 - k0 + 1, c0 - j0 + 1:c1 - j0 + 1] = from_red_black(
            self.x, (a1 - a0, c1 - c0), a0, c0)
        free = self.world.free[k0:k1, j0:j1]
        bw = from_red_black(self.b, free.shape, k0, j0)
        idx = np.full(free.shape, -1, np.int64)
        n = int(free.sum())
        if n == 0:
            return
        idx[free] = np.arange(n)
        rhs = bw[free].copy()
        rows, cols = [np.arange(n)], [np.arange(n)]
        vals = [np.full(n, 4.0)]
        ii = idx[free]
        kk, jj = np.nonzero(free)
        hk, hj = free.shape
        for dk, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            k2, j2 = kk + dk, jj + dj
            inside = (k2 >= 0) & (k2 < hk) & (j2 >= 0) & (j2 < hj)
            nb = np.full(n, -1, np.int64)
            nb[inside] = idx[k2[inside], j2[inside]]
            # neighbours outside the window: their current Φ (0 when not free) is data
            out = ~inside
            rhs[out] += xr[k2[out] + 1, j2[out] + 1]
            link = nb >= 0
            rows.append(ii[link])
            cols.append(nb[link])
            vals.append(np.full(int(link.sum()), -1.0))
        A = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(n, n))
        sol = spla.spsolve(A, rhs)
        xw = np.zeros(free.shape)
        xw[free] = sol
        to_red_black(xw, self.x, k0, j0)

    def solve(self, tol: float, max_iter: int, res: list[float]) -> tuple[Status, int]:
        """Flexible conjugate residuals (:func:`~.multigrid.cycle.fcr`) preconditioned by the
        kept hierarchy on the current map, from ``x``; appends the relative residuals to ``res``."""
        from .multigrid import cycle, grid

        K = linalg.kernels()
        rb = grid.RedBlackFine(self.rb_support.pos, self.q, self.rb_support.aggR,
                               self.rb_support.tmp)
        bf = self.b.reshape(-1)
        bnorm = float(np.sqrt(K.dot(bf, bf)))
        if bnorm == 0.0:
            self.x[:] = 0.0
            res.append(0.0)
            return Status.CONVERGED, 0
        if self.work is None:
            self.work = {}
        status, it = cycle.fcr(K, self.hc, rb, bf, self.x.reshape(-1), tol, max_iter, bnorm, res,
                               work=self.work)
        if not np.all(np.isfinite(res)):
            self.work = None
        return status, it

    def solution(self, world: World, *, tol: float = 1e-12, max_iter: int | None = None,
                 throw: bool = True, callback=None, local: bool = True) -> Solution:
        """Solve ``world`` (``covers(world)`` must hold) from the kept field: :meth:`update`,
        :meth:`local_solve` around the edit, :meth:`solve`; the result is what
        :func:`~hjbplan.solvers.harmonic.solve_harmonic` returns for ``world`` (same equations,
        same tolerance on the same relative residual, same policy rule)."""
        t0 = time.perf_counter()
        box = self.update(world)
        if local and box is not None:
            self.local_solve(box)
        cap = 500 if max_iter is None else int(max_iter)
        hist: list[float] = []
        status, iters = self.solve(tol, cap, hist)
        if status is Status.CONVERGED and not hist[-1] <= max(tol, 1e-15):
            status = Status.MAX_ITERATIONS
        if not np.isfinite(hist[-1]):
            status = Status.STAGNATED
        if callback is not None:
            callback(IterationInfo(iters, hist[-1], tol, cap, "harmonic"))
        value, policy = self.value_policy()
        sol = Solution(world=world, planner="harmonic", value=value, policy=policy,
                       iterations=iters, residuals=tuple(float(r) for r in hist), status=status,
                       iteration="linear", linear_solver="cr+mg", tol=tol,
                       solve_time=time.perf_counter() - t0)
        return checked(sol, bool(np.all(np.isfinite(value))), throw)

    def laplace_preconditioner(self) -> LaplaceOnState:
        """The kept hierarchy as the preconditioner of nonsymmetric systems on the free cells of
        :attr:`world` (the interface of
        :class:`~hjbplan.solvers.multigrid.LaplacePreconditioner`): see :class:`LaplaceOnState`."""
        return LaplaceOnState(self)

    def set_field(self, value: NDArray[np.float64]) -> None:
        """Start the next solve from the full field ``value`` (its free cells; e.g. the warm
        field of a solution computed elsewhere)."""
        v = np.where(self.world.free, np.nan_to_num(np.asarray(value, dtype=float)), 0.0)
        to_red_black(v, self.x)

    def value_policy(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The full field (:meth:`value`) and its paper-rule policy, as
        :func:`~hjbplan.solvers.harmonic.solve_harmonic` computes them (the grid kernel
        ``_persistent_kernels.grid_policy``, bit for bit the stencil kernel's result)."""
        w = self.world
        if _PK is None:  # pragma: no cover - the state is built only with numba
            from .harmonic import _policy

            value = self.value()
            return value, _policy(w, build_stencil(w), value)
        value = np.empty(self.shape)
        _PK.field_from_red_black(self.x, w.free, w.cost, value)
        policy = np.empty(self.shape + (2,))
        from ..chain._sweep import PARALLEL_CHUNKS, PARALLEL_MIN

        if value.size >= PARALLEL_MIN:  # in numba's threads, bit for bit the serial kernel
            _PK.grid_policy_chunks(value, float(w.edge_cost), w.free, policy, PARALLEL_CHUNKS)
        else:
            _PK.grid_policy(value, float(w.edge_cost), w.free, policy)
        return value, policy

    def value(self) -> NDArray[np.float64]:
        """The full field of the current map: Φ on the free cells, C on the others."""
        w = self.world
        v = from_red_black(self.x, self.shape)
        return np.where(w.free, v, w.cost)


class LaplaceOnState:
    """z = M r, one K-cycle of a :class:`HarmonicState`'s kept hierarchy, for systems on the
    free cells of the state's current map (unknowns in ``stencil.free_flat`` order).

    The interface of :class:`~hjbplan.solvers.multigrid.LaplacePreconditioner` (``m`` and a call
    ``(r, z, y) -> False``), so ``multigrid.solve_stencil(preconditioner=...)`` takes it for a
    policy-evaluation system at σ² ≫ δ: ``r`` is scattered onto the free cells of the red–black
    grid (0 on every other cell), the state's cycle (boundary cells are identity rows there)
    runs on it, and ``z`` is read back on the free cells. That is ``Eᵀ M E`` with ``E`` the
    embedding of the free cells and ``M`` the state's (symmetric positive definite) cycle: a
    valid preconditioner of the free-cell Laplacian, with no hierarchy built. Valid until the
    state moves to another map (:meth:`HarmonicState.update`).
    """

    def __init__(self, state: HarmonicState):
        from .multigrid import cycle, grid

        shp = state.q.shape
        k, j = np.nonzero(state.world.free)  # C order: the stencil's free_flat order
        pos = ((k + j) % 2) * (shp[1] * shp[2]) + (k + 1) * shp[2] + (j + 1) // 2
        self.pos = pos.astype(np.int32) if state.q.size < 2**31 else pos  # (a lighter stream)
        self.m = int(self.pos.size)
        self.h = state.hc
        self.fine = grid.RedBlackFine(state.rb_support.pos, state.q, state.rb_support.aggR,
                                      state.rb_support.tmp)
        self.K = linalg.kernels()
        self._precondition = cycle.precondition
        self._r, self._z = np.zeros(state.q.size), np.zeros(state.q.size)

    def __call__(self, r, z, y=None) -> bool:
        """z = M r (z overwritten); never fills ``y`` (returns False: the caller multiplies by
        its own operator)."""
        rmax = self.K.scatter_absmax(self.pos, r, self._r)
        # no y: the fine sweep skips the Laplacian product (the caller multiplies by its own A)
        self._precondition(self.K, self.h, self.fine, self._r, self._z, None, rmax)
        self.K.gather(self.pos, self._z, z)
        return False
