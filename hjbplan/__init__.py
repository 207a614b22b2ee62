"""hjbplan: trajectory planning with value functions, one family indexed by the noise level σ.

σ = 0: shortest paths; 0 < σ < ∞: stochastic optimal control (Kushner–Dupuis chain, eq. 7–8);
σ → ∞: the harmonic planner. See ``docs/architecture.md`` for the conventions.
"""

from .atomic import atomic_write
from .boundary import mixed_harmonic, neumann, with_reflecting
from .configspace import TwoLinkArm, arm_world, building_world
from .costs import running_cost_from_costmap, running_cost_from_distance, with_region_costs
from .dynamics import HolonomicPoint, UnicycleCar, simulate
from .harmonic import solve_harmonic
from .hjb import bellman_residual, solve_hjb
from .incremental import IncrementalPlanner
from .interpolate import interpolate, interpolate_gradient, sample_field
from .maps import Goal, MapData, MapError, PointError, goal_mask, point_to_index, read_map, write_map
from .result import ConvergenceError, IterationInfo, Solution, Status
from .rollout import MonteCarlo, simulate_chain, simulate_sde
from .trajectory import Outcome, Trajectories, descend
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
    "atomic_write",
    "IncrementalPlanner",
    "neumann",
    "with_reflecting",
    "mixed_harmonic",
    "with_region_costs",
    "running_cost_from_distance",
    "running_cost_from_costmap",
    "UnicycleCar",
    "HolonomicPoint",
    "simulate",
    "TwoLinkArm",
    "arm_world",
    "building_world",
    "__version__",
]
