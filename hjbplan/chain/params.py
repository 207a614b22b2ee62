"""The parameters of the Kushner–Dupuis chain of eq. (7)–(8), as one small frozen value.

Every function of :mod:`hjbplan.chain.control` and the policy/value iterations of
:mod:`hjbplan.solvers.hjb` take the chain's four numbers together: the noise level σ, the discount
rate λ = −ln γ (per unit time), the grid step δ (metres) and the running cost c (per unit time,
a scalar or one value per free node).

Examples
--------
>>> from hjbplan.chain.params import ChainParams
>>> p = ChainParams.from_gamma(sigma=0.5, gamma=0.9, spacing=1.0)
>>> round(p.lam, 6), p.sigma2
(0.105361, 0.25)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["ChainParams"]


@dataclass(frozen=True, eq=False)
class ChainParams:
    """σ, λ, δ and c of the chain (see the module docstring).

    Attributes
    ----------
    sigma : float
        Noise level σ ≥ 0.
    lam : float
        Discount rate λ = −ln γ ≥ 0.
    spacing : float
        Grid step δ > 0.
    running_cost : float or ndarray, shape (m,)
        c ≥ 0 per free node (or one scalar for all).
    """

    sigma: float
    lam: float
    spacing: float
    running_cost: NDArray[np.float64] | float = 0.0

    @classmethod
    def from_gamma(cls, *, sigma: float, gamma: float, spacing: float,
                   running_cost: NDArray[np.float64] | float = 0.0) -> ChainParams:
        """The parameters for a discount factor γ ∈ (0, 1] instead of the rate λ."""
        return cls(float(sigma), float(-np.log(gamma)), float(spacing), running_cost)

    @property
    def sigma2(self) -> float:
        """σ²."""
        return self.sigma * self.sigma

    def at(self, rows: NDArray[np.intp]) -> ChainParams:
        """The same chain restricted to the free nodes ``rows`` (the running cost sliced)."""
        c = self.running_cost
        return ChainParams(self.sigma, self.lam, self.spacing, c[rows] if np.ndim(c) else c)
