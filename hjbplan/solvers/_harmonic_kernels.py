"""Numba kernels of :mod:`hjbplan.solvers.harmonic`: the harmonic system and the policy of Φ.

Private; imported only when numba is installed. Their NumPy twins are the plain code of
:mod:`hjbplan.solvers.harmonic` (``_system_numpy``, ``_policy_numpy``), which runs without numba;
``tests/test_mg_harmonic_kernels.py`` compares each pair. One pass over the stencil each, instead
of the several (m, 2n) float64 temporaries of the NumPy form.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..chain._sweep import chunk_bounds

__all__: list[str] = []  # private module


@njit(cache=True)
def harmonic_system(free_flat, nbr, col, ext):  # pragma: no cover - compiled
    """diag, W, rhs of the harmonic system (see ``harmonic._system``); ``ext`` the extended values.

    A neighbour that is the node itself (reflecting) drops out; one that is not an unknown
    (``col == -1``) moves its value ``ext[nbr]`` to the right-hand side.
    """
    m, k = col.shape
    diag = np.empty(m)
    W = np.empty((m, k))
    rhs = np.empty(m)
    for i in range(m):
        c = 0
        s = 0.0
        for d in range(k):
            if col[i, d] >= 0:
                W[i, d] = 1.0
                c += 1
            else:
                W[i, d] = 0.0
                if nbr[i, d] != free_flat[i]:
                    c += 1
                    s += ext[nbr[i, d]]
        diag[i] = c
        rhs[i] = s
    return diag, W, rhs


@njit(cache=True)
def harmonic_policy(free_flat, nbr, ext, policy):  # pragma: no cover - compiled
    """The paper's rule on the differences of ``ext`` (``chain.control.paper_control``), zero
    where every difference is exactly zero; written into ``policy`` (size, n) at ``free_flat``."""
    _policy_nodes(free_flat, nbr, ext, policy, 0, nbr.shape[0])


@njit(cache=True, parallel=True)
def harmonic_policy_chunks(free_flat, nbr, ext, policy, chunks):  # pragma: no cover - compiled
    """:func:`harmonic_policy` on ``chunks`` consecutive pieces of the nodes in numba's threads
    (every node on its own: bit for bit the serial kernel)."""
    for ch in prange(chunks):
        a, b = chunk_bounds(ch, nbr.shape[0], chunks)
        if a < b:
            _policy_nodes(free_flat, nbr, ext, policy, a, b)


@njit(cache=True)
def _policy_nodes(free_flat, nbr, ext, policy, i0, i1):  # pragma: no cover - compiled
    """:func:`harmonic_policy` on the nodes ``i0 <= i < i1``."""
    k = nbr.shape[1]
    n = k // 2
    a = np.empty(n)
    sg = np.empty(n)
    for i in range(i0, i1):
        v = ext[free_flat[i]]
        flat = True
        norm2 = 0.0
        for ax in range(n):
            dm = ext[nbr[i, 2 * ax]] - v
            dp = ext[nbr[i, 2 * ax + 1]] - v
            if dm != 0.0 or dp != 0.0:
                flat = False
            if dp <= dm:
                a[ax] = dp
                sg[ax] = 1.0
            else:
                a[ax] = dm
                sg[ax] = -1.0
            g = max(-a[ax], 0.0)
            norm2 += g * g
        row = free_flat[i]
        if flat:
            for ax in range(n):
                policy[row, ax] = 0.0
            continue
        norm = np.sqrt(norm2)
        if norm > 0:
            for ax in range(n):
                policy[row, ax] = sg[ax] * max(-a[ax], 0.0) / norm
        else:  # no descending neighbour: the least ascending axis (as paper_control)
            best = 0
            for ax in range(1, n):
                if a[ax] < a[best]:
                    best = ax
            for ax in range(n):
                policy[row, ax] = sg[ax] if ax == best else 0.0
