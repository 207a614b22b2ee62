"""Fast solver for the planners' linear systems in stencil form (the numba backend of
:mod:`hjbplan.solvers.linalg`, which defines the stencil form and the result type).

Algorithm
---------
* **σ = 0 shortcut.** When no link carries weight in both directions the dependency graph may be
  acyclic (pure upwind advection); a Kahn topological order is tried and, if it covers every
  unknown, one Gauss–Seidel sweep in that order is an exact forward substitution.
* **Advection-dominated operators** (most weighted links one-way, σ ≈ 0 with cycles): BiCGStab
  preconditioned by one Gauss–Seidel sweep in an approximate upwind order (Kahn's order after
  dropping the weaker direction of each two-way link); falls through to multigrid if it stalls.
* **Multigrid** (:mod:`.hierarchy`). Aggregation on geometric boxes: level ℓ+1 groups the nodes
  of level ℓ by the 2×…×2 box of their (halved) grid coordinates, **split into connected
  pieces** of the matrix graph, so an aggregate never straddles a thin wall (which is what makes
  plain geometric multigrid fail on mazes). Interpolation is piecewise constant on the
  aggregates and the coarse operators are Galerkin, ``A_c = Pᵀ A P``. The finest operator is
  applied matrix-free from the stencil form (no CSR copy); the coarse levels are stored in
  float32 (the cycle is only a preconditioner; every outer residual is float64), as ELL (fixed
  4 slots; the steps after the sweeps gather, with no branch) where no row has more than 4
  neighbours (every level 1 in 2-D), else as hybrid ELL (4 slots a row and a small CSR of the
  overflow entries, the same sweeps with an overflow loop).
* **Red–black grids** (:mod:`.grid`). When the operator is the unit 2-D 5-point Laplacian (the
  harmonic system without reflecting walls or periodic axes) the finest level lives on its padded
  grid, the two colours stored apart, smoothed by symmetric red–black Gauss–Seidel (vectorised
  half-sweeps, no ``col``/``W``/``diag`` read), and every coarse level whose aggregates are whole
  2×2 boxes of the level above (no box split by a diagonal pair of cells) on its weighted
  red–black box grid too.
* **Cycle** (:mod:`.cycle`). Forward Gauss–Seidel down, backward up, and a **K-cycle** on the
  coarse levels (two Krylov-accelerated coarse visits per level), which keeps the iteration
  count flat with grid size; the coarsest level (≤ 1500 unknowns) is solved by sparse LU.
* **Krylov.** Flexible conjugate residuals (GCR truncated to one direction) for symmetric
  operators, right-preconditioned BiCGStab otherwise.
* **Passes over memory.** Every sweep is fused with the step after it: the forward sweep with
  the restriction of its residual, the backward sweep with the product ``A z`` the Krylov
  iteration needs next (so an iteration has no separate fine matrix–vector product), on the
  fine level through the grid-stencil pattern (the ELL and hybrid coarse levels, of any pattern,
  gather instead: the forward sweep's residual a bandwidth behind it, the product in a second
  pass); ``col`` is read as int32 and the sweeps multiply by ``1/diag``; on 2-D stencils the
  fine kernels are compiled for 4 links a row (their loops unrolled, the same arithmetic).
* **Reuse.** The aggregates depend only on which links carry weight, so policy iteration keeps
  them (``hierarchy=``, ``reuse="values"``) and recomputes only the Galerkin products.

Without numba the solve falls back to pyamg (:func:`hjbplan.solvers.linalg.solve_amg`) and says
so in ``info.message``; without pyamg too, to a sparse direct solve.
"""

from ..linalg import LinearInfo, LinearSolveError, numba_available, stencil_csr
from .hierarchy import Hierarchy
from .solve import LaplacePreconditioner, precompile, setup_hierarchy, solve_stencil

#: Deprecated name of :class:`~hjbplan.solvers.linalg.LinearInfo` (one result type now).
SolveInfo = LinearInfo


def stencil_matrix(shape, free, diag, W, col):
    """Deprecated: validate, then :func:`hjbplan.solvers.linalg.stencil_csr` (the one builder)."""
    import warnings

    from ..linalg import validate_stencil

    warnings.warn("multigrid.stencil_matrix is deprecated; use hjbplan.solvers.linalg.stencil_csr",
                  DeprecationWarning, stacklevel=2)
    _, _, diag, W, col = validate_stencil(shape, free, diag, W, col)
    return stencil_csr(diag, W, col)

__all__ = [
    "Hierarchy",
    "LaplacePreconditioner",
    "LinearInfo",
    "LinearSolveError",
    "solve_stencil",
    "setup_hierarchy",
    "stencil_csr",
    "numba_available",
    "precompile",
]
