"""Numba kernels of :mod:`hjbplan.solvers.persistent`.

Private; imported only when numba is installed. :func:`grid_policy` is the 2-D grid form of
``_harmonic_kernels.harmonic_policy`` (no stencil arrays: it reads the padded field directly);
its NumPy twin is ``harmonic._policy_numpy`` (the paper's rule through the stencil), and
``tests/test_incremental_persistent.py`` compares the two bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__: list[str] = []  # private module


@njit(cache=True, inline="always")
def _axis(dm, dp):  # pragma: no cover - compiled
    """(a, sign) of one axis as in ``harmonic_policy``: the lower neighbour difference."""
    if dp <= dm:
        return dp, 1.0
    return dm, -1.0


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
def _at(value, k, j, edge):  # pragma: no cover - compiled
    ny, nx = value.shape
    if 0 <= k < ny and 0 <= j < nx:
        return value[k, j]
    return edge


@njit(cache=True)
def grid_policy(value, edge, free, policy):  # pragma: no cover - compiled
    """The paper's rule on the neighbour differences of Φ, on a 2-D grid without reflecting
    walls or periodic axes: ``value`` (ny, nx) the field, ``edge`` the value beyond the array
    edge (``edge_cost``), ``free`` (ny, nx) the free cells; ``policy`` (ny, nx, 2) is written
    (zero off the free cells and where every difference is exactly zero). Axis 0 is the row
    axis."""
    ny, nx = free.shape
    for k in range(ny):
        for j in range(nx):
            if not free[k, j]:
                policy[k, j, 0] = 0.0
                policy[k, j, 1] = 0.0
                continue
            v = value[k, j]
            dm0 = _at(value, k - 1, j, edge) - v
            dp0 = _at(value, k + 1, j, edge) - v
            dm1 = _at(value, k, j - 1, edge) - v
            dp1 = _at(value, k, j + 1, edge) - v
            if dm0 == 0.0 and dp0 == 0.0 and dm1 == 0.0 and dp1 == 0.0:
                policy[k, j, 0] = 0.0
                policy[k, j, 1] = 0.0
                continue
            a0, s0 = _axis(dm0, dp0)
            a1, s1 = _axis(dm1, dp1)
            g0 = max(-a0, 0.0)
            g1 = max(-a1, 0.0)
            norm2 = 0.0
            norm2 += g0 * g0
            norm2 += g1 * g1
            norm = np.sqrt(norm2)
            if norm > 0:
                policy[k, j, 0] = s0 * g0 / norm
                policy[k, j, 1] = s1 * g1 / norm
            elif a1 < a0:  # no descending neighbour: the least ascending axis
                policy[k, j, 0] = 0.0
                policy[k, j, 1] = s1
            else:
                policy[k, j, 0] = s0
                policy[k, j, 1] = 0.0
