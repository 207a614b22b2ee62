"""Numba kernels of the σ ≈ 0 paths of :mod:`hjbplan.solvers.multigrid`: topological and
upwind (Kahn) orders of the dependency graph and Gauss–Seidel sweeps in such an order.

Private; re-exported by :mod:`hjbplan.solvers._mg_kernels` (their NumPy twins are in
:mod:`hjbplan.solvers._mg_reference`). CSR as there: ``indptr`` int64, ``indices`` int32.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__: list[str] = []  # private module


@njit(cache=True)
def ordered_substitution(indptr, indices, data, invdiag, order, x, b):  # pragma: no cover
    """One Gauss–Seidel sweep in the given order (exact when the order is topological)."""
    for t in range(order.shape[0]):
        i = order[t]
        s = b[i]
        for p in range(indptr[i], indptr[i + 1]):
            s -= data[p] * x[indices[p]]
        x[i] += s * invdiag[i]


@njit(cache=True)
def _kahn(indptr, indices, keep, n, release):  # pragma: no cover - compiled
    """Kahn order of the links ``keep`` (row i depends on column j of a kept entry).

    With ``release`` a node left on a cycle is appended (the lowest unplaced one) and the order
    goes on; without, the order stops there. Returns (order, count).
    """
    indeg = np.zeros(n, np.int32)
    cnt = np.zeros(n + 1, np.int64)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            if keep[p]:
                indeg[i] += 1
                cnt[indices[p] + 1] += 1
    for j in range(n):
        cnt[j + 1] += cnt[j]
    dep = np.empty(cnt[n], np.int32)  # dep[cnt[j]:cnt[j+1]] = rows depending on j
    fill = cnt[:-1].copy()
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            if keep[p]:
                j = indices[p]
                dep[fill[j]] = i
                fill[j] += 1
    order = np.empty(n, np.int32)
    placed = np.zeros(n, np.bool_)
    head = 0
    tail = 0
    for i in range(n):
        if indeg[i] == 0:
            order[tail] = i
            placed[i] = True
            tail += 1
    nxt = 0
    while head < tail or (release and tail < n):
        if head == tail:  # a cycle: release the lowest unplaced node
            while placed[nxt]:
                nxt += 1
            order[tail] = nxt
            placed[nxt] = True
            tail += 1
        j = order[head]
        head += 1
        for q in range(cnt[j], cnt[j + 1]):
            i = dep[q]
            indeg[i] -= 1
            if indeg[i] == 0 and not placed[i]:
                order[tail] = i
                placed[i] = True
                tail += 1
    return order, tail


@njit(cache=True)
def topological_order(indptr, indices, data, n):  # pragma: no cover - compiled
    """Kahn order of the dependency graph (row i depends on j when a_ij != 0, j != i).

    Returns (order, count); count < n when the graph has a cycle (order[:count] is valid).
    """
    keep = np.zeros(indptr[n], np.bool_)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            keep[p] = indices[p] != i and data[p] != 0.0
    return _kahn(indptr, indices, keep, n, False)


@njit(cache=True)
def upwind_order(indptr, indices, data, n):  # pragma: no cover - compiled
    """Approximate topological (upwind) order: Kahn's algorithm after dropping the weaker
    direction of every two-way link; nodes left on longer cycles are appended in index order.
    """
    keep = np.zeros(indptr[n], np.bool_)
    for i in range(n):
        for p in range(indptr[i], indptr[i + 1]):
            j = indices[p]
            if j == i or data[p] == 0.0:
                continue
            a = abs(data[p])
            b = 0.0
            for q in range(indptr[j], indptr[j + 1]):
                if indices[q] == i:
                    b += abs(data[q])
            if a > b or (a == b and i > j):
                keep[p] = True
    return _kahn(indptr, indices, keep, n, True)[0]


@njit(cache=True)
def ordered_sweep_zero(indptr, indices, data, invdiag, order, x, b):  # pragma: no cover
    """x = one Gauss–Seidel sweep in ``order`` from x = 0."""
    x[:] = 0.0
    ordered_substitution(indptr, indices, data, invdiag, order, x, b)
