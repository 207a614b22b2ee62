"""How a followed path ends: the one outcome type of :mod:`hjbplan.paths` (descent paths and
vehicles), its labels and counts."""

from __future__ import annotations

import enum

import numpy as np
from numpy.typing import NDArray

from ..world import World

__all__ = ["Outcome", "ORDER", "outcome_counts", "OutcomeLabels"]


class Outcome(enum.Enum):
    """How a trajectory ended. ``outcome.message`` explains it in words.

    The label strings (``Trajectories.labels``) are ``"goal k"`` for ``GOAL`` (k = goal component
    number from :meth:`World.goal_labels`) and the enum value otherwise.
    """

    GOAL = "goal"
    OBSTACLE = "obstacle"
    STALLED = "stalled"
    FLAT = "flat"
    MAX_LENGTH = "max_length"

    @property
    def message(self) -> str:
        return {
            Outcome.GOAL: "entered a goal cell",
            Outcome.OBSTACLE: "had to enter an obstacle cell (or leave the map) even at the "
            "smallest step",
            Outcome.STALLED: "stopped making progress: at or circling a local minimum of J",
            Outcome.FLAT: "|∇J| underflowed (corner values equal to round-off) and no policy "
            "direction was available; descend a field kept with relative precision instead",
            Outcome.MAX_LENGTH: "reached max_length before any other outcome; raise max_length",
        }[self]



ORDER: tuple[Outcome, ...] = (
    Outcome.GOAL, Outcome.OBSTACLE, Outcome.STALLED, Outcome.FLAT, Outcome.MAX_LENGTH)
"""Outcome codes of the compiled kernels and the vectorised loops: ``ORDER[code]``."""


def outcome_counts(world: World, labels) -> dict[str, int]:
    """Count outcome labels (``"goal k"``, ``"obstacle"``, ...), listing every goal of ``world``
    and every outcome, 0 where none."""
    _, k = world.goal_labels()
    out = {f"goal {i}": 0 for i in range(1, k + 1)}
    out.update({o.value: 0 for o in Outcome if o is not Outcome.GOAL})
    for lab in labels:
        out[lab] += 1
    return out



class OutcomeLabels:
    """Labels, reached flags and counts of a result holding ``world``, ``outcome`` and ``goal``
    (shared by :class:`~hjbplan.paths.Trajectories` and ``VehicleTrajectories``)."""

    world: World
    outcome: tuple[Outcome, ...]
    goal: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.outcome)

    @property
    def labels(self) -> tuple[str, ...]:
        """Outcome label per run: ``"goal k"``, ``"obstacle"``, ``"stalled"``, ``"flat"``,
        ``"max_length"``."""
        return tuple(
            f"goal {int(g)}" if o is Outcome.GOAL else o.value
            for o, g in zip(self.outcome, self.goal, strict=True)
        )

    @property
    def reached(self) -> NDArray[np.bool_]:
        """Whether each run reached a goal, shape ``(m,)``."""
        return np.array([o is Outcome.GOAL for o in self.outcome], dtype=bool)

    def counts(self) -> dict[str, int]:
        """Number of runs per outcome label, every goal and outcome listed (0 if none)."""
        return outcome_counts(self.world, self.labels)
