"""Numba kernels of :mod:`hjbplan.solvers.persistent`.

Private; imported only when numba is installed. :func:`grid_policy` is the 2-D grid form of
``_harmonic_kernels.harmonic_policy`` (no stencil arrays: it reads the padded field directly);
its NumPy twin is ``harmonic._policy_numpy`` (the paper's rule through the stencil), and
``tests/test_incremental_persistent.py`` compares the two bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..chain._sweep import _lower, chunk_bounds

__all__: list[str] = []  # private module


@njit(cache=True)
def field_from_red_black(x, free, cost, value):  # pragma: no cover - compiled
    """value = x (red–black layout, cell (k, j) at ``x[(k + j) % 2, k + 1, (j + 1) // 2]``) on
    the free cells, ``cost`` elsewhere."""
    ny, nx = free.shape
    for k in range(ny):
        for j in range(nx):
            if free[k, j]:
                value[k, j] = x[(k + j) % 2, k + 1, (j + 1) // 2]
            else:
                value[k, j] = cost[k, j]


@njit(cache=True, inline="always")
def _cell_policy(v, vm0, vp0, vm1, vp1):  # pragma: no cover - compiled
    """The paper's rule at one free cell of value ``v`` from its four neighbour values (lower
    and upper along axis 0, then axis 1): the unit control ``(p0, p1)``, in exactly the
    operations of ``harmonic_policy`` (so bit for bit its result)."""
    dm0 = vm0 - v
    dp0 = vp0 - v
    dm1 = vm1 - v
    dp1 = vp1 - v
    if dm0 == 0.0 and dp0 == 0.0 and dm1 == 0.0 and dp1 == 0.0:
        return 0.0, 0.0
    # per axis the lower neighbour difference a and the direction s towards it
    a0, s0 = _lower(dm0, dp0)
    a1, s1 = _lower(dm1, dp1)
    g0 = max(-a0, 0.0)
    g1 = max(-a1, 0.0)
    norm2 = 0.0
    norm2 += g0 * g0
    norm2 += g1 * g1
    norm = np.sqrt(norm2)
    if norm > 0:
        return s0 * g0 / norm, s1 * g1 / norm
    if a1 < a0:  # no descending neighbour: the least ascending axis
        return 0.0, s1
    return s0, 0.0


@njit(cache=True, inline="always")
def _grid_policy_rows(value, edge, free, policy, k0, k1):  # pragma: no cover - compiled
    ny, nx = free.shape
    for k in range(k0, k1):
        for j in range(nx):
            if not free[k, j]:
                policy[k, j, 0] = 0.0
                policy[k, j, 1] = 0.0
                continue
            vm0 = value[k - 1, j] if k > 0 else edge
            vp0 = value[k + 1, j] if k < ny - 1 else edge
            vm1 = value[k, j - 1] if j > 0 else edge
            vp1 = value[k, j + 1] if j < nx - 1 else edge
            p0, p1 = _cell_policy(value[k, j], vm0, vp0, vm1, vp1)
            policy[k, j, 0] = p0
            policy[k, j, 1] = p1


@njit(cache=True)
def grid_policy(value, edge, free, policy):  # pragma: no cover - compiled
    """The paper's rule on the neighbour differences of Φ, on a 2-D grid without reflecting
    walls or periodic axes: ``value`` (ny, nx) the field, ``edge`` the value beyond the array
    edge (``edge_cost``), ``free`` (ny, nx) the free cells; ``policy`` (ny, nx, 2) is written
    (zero off the free cells and where every difference is exactly zero). Axis 0 is the row
    axis. (One bounds test per neighbour, on its own axis: half the time of a generic
    in-grid test per neighbour at 1024².)"""
    _grid_policy_rows(value, edge, free, policy, 0, free.shape[0])


@njit(cache=True, parallel=True)
def grid_policy_chunks(value, edge, free, policy, chunks):  # pragma: no cover - compiled
    """:func:`grid_policy` on ``chunks`` consecutive bands of rows in numba's threads (every
    cell on its own: bit for bit the serial kernel)."""
    for ch in prange(chunks):
        k0, k1 = chunk_bounds(ch, free.shape[0], chunks)
        if k0 < k1:
            _grid_policy_rows(value, edge, free, policy, k0, k1)
