"""Numba kernel of :mod:`hjbplan.solvers.hjb`: the scaled policy-evaluation system in one pass.

Private; imported only when numba is installed. Its NumPy twin is the plain code of
``hjb._Problem.system`` (``chain.control.evaluation_system`` and the base flow summed a neighbour
column at a time), which runs without numba; ``tests/test_hjb_system_kernel.py`` compares them.
One pass over the stencil, writing the weights W over the advective weights it reads (no second
(m, 2n) array), instead of the NumPy form's passes and temporaries.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._mg_fine_kernels import by_width

__all__: list[str] = []  # private module


@njit(cache=True, inline="always")
def _scaled_system(adv, N, nbr, col, is_self, base_ext, base0, c, sigma, lam, delta, deviation,
                   k):  # pragma: no cover - compiled
    m = adv.shape[0]
    half = 0.5 * sigma * sigma
    scale = half + delta
    d2 = delta * delta
    diag = np.empty(m)
    rhs = np.empty(m)
    one_c = c.shape[0] == 1
    for i in range(m):
        n_i = N[i]
        e1 = math.expm1(lam * (d2 / n_i))
        d = n_i + n_i * e1
        s = 0.0
        flow = 0.0
        lap = 0.0
        b0 = base0[i]
        for j in range(k):
            a = adv[i, j]
            db = base_ext[nbr[i, j]] - b0
            flow += a * db
            lap += db
            w = half + a
            if is_self[i, j]:
                s += w
            adv[i, j] = w / scale if col[i, j] >= 0 else 0.0
        if s != 0.0:
            d -= s
        if not deviation:
            flow += half * lap
        ci = c[0] if one_c else c[i]
        diag[i] = d / scale
        rhs[i] = (ci * d2 * (1.0 + e1) - n_i * e1 * b0 + flow) / scale
    return diag, rhs


@njit(cache=True)
def _scaled_system4(adv, N, nbr, col, is_self, base_ext, base0, c, sigma, lam, delta,
                    deviation):  # pragma: no cover - compiled
    return _scaled_system(adv, N, nbr, col, is_self, base_ext, base0, c, sigma, lam, delta,
                          deviation, 4)


@njit(cache=True)
def _scaled_systemn(adv, N, nbr, col, is_self, base_ext, base0, c, sigma, lam, delta,
                    deviation):  # pragma: no cover - compiled
    return _scaled_system(adv, N, nbr, col, is_self, base_ext, base0, c, sigma, lam, delta,
                          deviation, adv.shape[1])


#: the link loop of a known width (:func:`hjbplan.solvers._mg_fine_kernels.by_width`; 1024²
#: maze, σ = 0.5: 32.5 → 27.5 ms, bit for bit)
scaled_system = by_width(
    _scaled_system4, _scaled_systemn, 0, "scaled_system",
    """(diag, rhs) of ``_Problem.system``, with ``adv`` (m, 2n) overwritten by W.

    Per row, in the NumPy form's order of operations: ``τ = δ²/N``, ``e1 = expm1(λτ)``, diag
    ``N + N·e1 − Σ_reflecting w``, ``w = σ²/2 + adv`` zeroed where the neighbour is not an
    unknown, the base flow ``Σ_j adv_j (base_j − base_0)`` (+ σ²/2·Σ_j (base_j − base_0) in the
    standard form, that sum taken here in ``_Problem._dbase_sum``'s order: no (m,) array),
    rhs ``c δ² (1 + e1) − N e1 base_0 + flow``; all three divided by ``σ²/2 + δ``. ``c`` has
    one entry per row, or one for all.
    """)
