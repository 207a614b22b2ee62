"""Following a solved field: interpolation (:mod:`.interpolate`), descent paths
(:mod:`.trajectory`, through the field of :mod:`.descent_field`), vehicles with general dynamics
(:mod:`.dynamics`) and Monte Carlo rollouts of the chain and the SDE (:mod:`.rollout`); outcomes
in :mod:`.outcome`."""

from .descent_field import descent_field, goal_measure, log_goal_measure
from .outcome import Outcome
from .trajectory import Trajectories, descend, prepare_descent

__all__ = ["descend", "descent_field", "goal_measure", "log_goal_measure", "prepare_descent", "Outcome",
           "Trajectories"]
