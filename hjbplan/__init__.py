"""hjbplan: trajectory planning with value functions, one family indexed by the noise level σ.

σ = 0: shortest paths; 0 < σ < ∞: stochastic optimal control (Kushner–Dupuis chain, eq. 7–8);
σ → ∞: the harmonic planner. See ``docs/architecture.md`` for the conventions.
"""

from . import _compat
from .atomic import atomic_write  # noqa: F401 - importable as in 0.1, no longer in __all__
from .maps import Goal, MapData, MapError, PointError, goal_mask, point_to_index, read_map, write_map
from .paths.dynamics import Dynamics, HolonomicPoint, UnicycleCar, simulate
from .paths.interpolate import interpolate, interpolate_gradient, sample_field
from .paths.rollout import MonteCarlo, simulate_chain, simulate_sde
from .paths.trajectory import Outcome, Trajectories, descend
from .problems.boundary import mixed_harmonic, neumann, with_reflecting
from .problems.configspace import TwoLinkArm, arm_world, building_world
from .problems.costs import running_cost_from_costmap, running_cost_from_distance, with_region_costs
from .problems.incremental import IncrementalPlanner
from .result import ConvergenceError, IterationInfo, Solution, Status
from .solvers.harmonic import solve_harmonic
from .solvers.hjb import bellman_residual, solve_hjb
from .world import World

__version__ = "0.2.0"

_compat.install()


def __getattr__(name: str):
    # hjbplan.view: the interactive viewer, imported on first use (Bokeh is the optional extra)
    if name == "view":
        from .viewer import view

        return view
    raise AttributeError(f"module 'hjbplan' has no attribute {name!r}")

__all__ = [
    "World",
    "solve_harmonic",
    "solve_hjb",
    "bellman_residual",
    "Solution",
    "Status",
    "ConvergenceError",
    "IterationInfo",
    "descend",
    "Outcome",
    "Trajectories",
    "simulate_chain",
    "simulate_sde",
    "MonteCarlo",
    "interpolate",
    "interpolate_gradient",
    "sample_field",
    "read_map",
    "write_map",
    "MapData",
    "MapError",
    "PointError",
    "Goal",
    "goal_mask",
    "point_to_index",
    "IncrementalPlanner",
    "neumann",
    "with_reflecting",
    "mixed_harmonic",
    "with_region_costs",
    "running_cost_from_distance",
    "running_cost_from_costmap",
    "Dynamics",
    "UnicycleCar",
    "HolonomicPoint",
    "simulate",
    "TwoLinkArm",
    "arm_world",
    "building_world",
    "view",
    "__version__",
]
