"""Figure 2 of the paper: trajectories on ``paper-maze`` for increasing σ, and the harmonic planner.

Starts are "equally spread": every ``stride``-th node in x and y (offset ``stride // 2``) that is
free. Each panel descends the solved field with :func:`hjbplan.paths.trajectory.descend` and counts the
outcomes. Pure computation; drawing is :func:`hjbplan.plotting.plot_figure2`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..paths.trajectory import Trajectories, descend
from ..result import Solution
from ..solvers.harmonic import solve_harmonic
from ..solvers.hjb import solve_hjb
from ..world import World
from .paper_maze import goal_names, paper_maze

__all__ = ["PAPER_SIGMAS", "Panel", "Figure2", "spread_starts", "figure2"]

PAPER_SIGMAS = (0.0, 0.4, 0.5, 1.0, 50.0, 500.0, 1e6)


@dataclass(frozen=True, eq=False)
class Panel:
    """One panel: the planner, its σ (None for harmonic), the solution and the trajectories."""

    planner: str
    sigma: float | None
    solution: Solution
    trajectories: Trajectories

    @property
    def title(self) -> str:
        if self.sigma is None:
            return "harmonic"
        return f"σ = {self.sigma:g}" if self.sigma < 1e5 else f"σ = 10^{np.log10(self.sigma):.0f}"

    def counts(self, names: dict[int, str] | None = None) -> dict[str, int]:
        """Outcome counts; goal labels renamed by ``names`` (e.g. ``{1: "G2", 2: "G1"}``)."""
        c = self.trajectories.counts()
        if names:
            c = {(names.get(int(k.split()[1]), k) if k.startswith("goal ") else k): v
                 for k, v in c.items()}
        return c


@dataclass(frozen=True, eq=False)
class Figure2:
    world: World
    gamma: float
    starts: NDArray[np.float64]
    panels: tuple[Panel, ...]
    goal_names: dict[int, str]

    def table(self) -> list[dict]:
        """One row per panel: σ, planner, outcome counts (JSON-ready)."""
        return [
            {"sigma": p.sigma, "planner": p.planner, "counts": p.counts(self.goal_names),
             "iterations": p.solution.iterations}
            for p in self.panels
        ]

    def panel(self, sigma: float | None) -> Panel:
        for p in self.panels:
            if p.sigma == sigma:
                return p
        raise KeyError(sigma)


def spread_starts(world: World, stride: int = 4) -> NDArray[np.float64]:
    """World points of every ``stride``-th free node (offset ``stride // 2``), shape (m, n)."""
    axes = [np.arange(stride // 2, s, stride) for s in world.shape]
    idx = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, world.ndim)
    idx = idx[world.free[tuple(idx.T)]]
    return world.to_world(idx)


def figure2(*, sigmas=PAPER_SIGMAS, gamma: float = 0.95, control: str = "paper", stride: int = 4,
            world: World | None = None) -> Figure2:
    """Solve every panel of Figure 2 and descend from equally spread starts."""
    names: dict[int, str] = {}
    if world is None:
        world = paper_maze()
        names = goal_names(world)
    starts = spread_starts(world, stride)
    phi = solve_harmonic(world, tol=1e-14)
    panels = []
    for s in sigmas:
        sol = solve_hjb(world, sigma=float(s), gamma=gamma, control=control, harmonic=phi)
        # the paper's controller: the value's own gradient (field="monotone" keeps only its
        # precision transforms), so the stalls of σ = 1 and 50 show; descend's default would
        # follow the goal-hitting measure there and arrive
        panels.append(Panel("hjb", float(s), sol, descend(sol, starts, field="monotone")))
    panels.append(Panel("harmonic", None, phi, descend(phi, starts)))
    return Figure2(world, gamma, starts, tuple(panels), names)
