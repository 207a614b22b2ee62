"""hjbplan: trajectory planning with value functions, one family indexed by the noise level σ.

σ = 0: shortest paths; 0 < σ < ∞: stochastic optimal control (Kushner–Dupuis chain, eq. 7–8);
σ → ∞: the harmonic planner. See ``docs/architecture.md`` for the conventions.
"""

from .harmonic import solve_harmonic
from .hjb import bellman_residual, solve_hjb
from .result import ConvergenceError, IterationInfo, Solution, Status
from .world import World

__version__ = "0.1.0"

__all__ = [
    "World",
    "solve_harmonic",
    "solve_hjb",
    "bellman_residual",
    "Solution",
    "Status",
    "ConvergenceError",
    "IterationInfo",
    "__version__",
]
