"""Result objects, statuses and errors shared by every solver."""

from __future__ import annotations

import enum
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .world import World

__all__ = ["Status", "Solution", "ConvergenceError", "Progress", "IterationInfo"]


class Status(enum.Enum):
    """Why a solver stopped. ``status.message`` explains it in words."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    STAGNATED = "stagnated"

    @property
    def _solver_label(self) -> str:
        return self.iteration + (f", {self.linear_solver}" if self.linear_solver else "")

    @property
    def message(self) -> str:
        return {
            Status.CONVERGED: "the residual fell below the tolerance",
            Status.MAX_ITERATIONS: "the iteration limit was reached before the residual fell "
            "below the tolerance; raise max_iter, loosen tol, or use iteration='policy'",
            Status.STAGNATED: "the residual stopped decreasing before reaching the tolerance "
            "(round-off floor or policy cycling); loosen tol or switch control rule/iteration",
        }[self]


@dataclass(frozen=True)
class IterationInfo:
    """What a progress callback receives after each iteration."""

    iteration: int
    residual: float
    tol: float
    max_iter: int
    phase: str = "solve"


Progress = Callable[[IterationInfo], None]
"""A progress callback: called with an :class:`IterationInfo` after every iteration."""


class Converging:
    """``converged`` and ``residual`` of every result that has a ``status`` and ``residuals``
    (:class:`Solution` and the linear layer's :class:`~hjbplan.solvers.linalg.LinearInfo`)."""

    status: Status
    residuals: tuple[float, ...]

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def residual(self) -> float:
        """The last residual reached (NaN if no iteration ran)."""
        return self.residuals[-1] if self.residuals else float("nan")


@dataclass(frozen=True, eq=False)
class Solution(Converging):
    """The result of :func:`hjbplan.solve_hjb` or :func:`hjbplan.solve_harmonic`.

    Attributes
    ----------
    world : World
        The world that was solved.
    planner : "hjb" or "harmonic"
    value : ndarray, shape ``world.shape``
        J (or Φ) on every node; boundary cells hold their terminal cost C.
    policy : ndarray, shape ``(*world.shape, n)``
        Unit control vector per free node in **axis order** (zeros on boundary cells). For the
        harmonic planner: the steepest-descent direction of Φ (paper's rule applied to Φ).
    deviation : ndarray or None, shape ``world.shape``
        ``J − Φ`` computed directly (the large-σ formulation), zero on boundary cells; None when
        the standard formulation was used. Resolved with relative precision even at σ = 10¹⁰.
    iterations : int
        Outer iterations (sweeps for value iteration, policy evaluations for policy iteration,
        Krylov/relaxation iterations for the harmonic solve).
    residuals : tuple of float
        Residual history, one entry per iteration: for the HJB planner the **scaled** Bellman
        residual max|BJ − J|·N/δ that the solver stops on (:func:`hjbplan.bellman_residual`
        gives the plain max|BJ − J|); for the harmonic planner the relative linear residual
        ‖b − AΦ‖₂/‖b‖₂ (relaxation: the largest change of a sweep).
    status : Status
    sigma, gamma : float or None
    control : str or None
        ``"paper"`` or ``"exact"`` (None for harmonic).
    iteration : str
        The outer iteration that ran: ``"policy"``, ``"jacobi"``, ``"gauss-seidel"`` (HJB), or
        ``"linear"`` (harmonic: one linear solve), or a label such as ``"mixed(alpha=0.5)"``.
    linear_solver : str or None
        The linear solver actually used (e.g. ``"direct"``, ``"cr+mg"``,
        ``"bicgstab+upwind-gs"``), never ``"auto"``; None when no linear system was solved.
    solve_time : float
        Wall time of the solve in seconds.
    """

    world: World
    planner: str
    value: NDArray[np.float64]
    policy: NDArray[np.float64]
    iterations: int
    residuals: tuple[float, ...]
    status: Status
    iteration: str
    solve_time: float = 0.0
    sigma: float | None = None
    gamma: float | None = None
    control: str | None = None
    deviation: NDArray[np.float64] | None = None
    tol: float | None = None
    linear_solver: str | None = None

    @property
    def method(self) -> str:
        """Deprecated (0.2): ``iteration`` and ``linear_solver`` say which solver ran."""
        warnings.warn("Solution.method is deprecated; use Solution.iteration and "
                      "Solution.linear_solver", DeprecationWarning, stacklevel=2)
        return self.iteration

    @property
    def theta(self) -> NDArray[np.float64]:
        """2-D only: heading of the policy in the world frame, ``atan2(u_y, u_x)`` in radians
        (NaN on boundary cells)."""
        if self.world.ndim != 2:
            raise ValueError("theta is defined for 2-D worlds; use .policy in n-D")
        th = np.arctan2(self.policy[..., 0], self.policy[..., 1])
        return np.where(self.world.free, th, np.nan)

    @property
    def _solver_label(self) -> str:
        return self.iteration + (f", {self.linear_solver}" if self.linear_solver else "")

    @property
    def message(self) -> str:
        return (
            f"{self.planner} solve ({self._solver_label}) {self.status.value} after {self.iterations} "
            f"iterations, residual {self.residual:.3g}: {self.status.message}"
        )


class ConvergenceError(RuntimeError):
    """A solver did not reach its tolerance. ``err.solution`` holds the partial result."""

    def __init__(self, message: str, solution: Solution):
        super().__init__(message)
        self.solution = solution
