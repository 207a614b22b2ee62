"""Solvers of the σ family: :func:`~.hjb.solve_hjb` (0 ≤ σ < ∞), :func:`~.harmonic.solve_harmonic`
(σ → ∞), and the linear-solve layer beneath them (:mod:`.linalg`, :mod:`.multigrid`)."""

from .harmonic import solve_harmonic
from .hjb import bellman_residual, solve_hjb

__all__ = ["solve_harmonic", "solve_hjb", "bellman_residual"]
