"""Following a solved field: interpolation (:mod:`.interpolate`), descent paths
(:mod:`.trajectory`), vehicles with general dynamics (:mod:`.dynamics`) and Monte Carlo rollouts
of the chain and the SDE (:mod:`.rollout`)."""

from .trajectory import Outcome, Trajectories, descend

__all__ = ["descend", "Outcome", "Trajectories"]
