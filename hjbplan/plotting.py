"""Pictures: value fields, obstacles, streamlines, trajectories, Figure 2 and convergence plots.

matplotlib is imported inside each function (a non-interactive backend), so the numerical core
never needs it. Axes are in world units (metres) with ``origin="lower"``: row 0 is the smallest y.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .experiments.convergence import RefinementStudy, SigmaSweep
    from .experiments.figure2 import Figure2
    from .paths.trajectory import Trajectories
    from .result import Solution
    from .world import World

__all__ = ["plot_world", "plot_solution", "plot_figure2", "plot_convergence", "save_figure"]

OUTCOME_COLOURS = {"obstacle": "tab:red", "stalled": "tab:orange", "flat": "tab:purple",
                   "max_length": "tab:brown"}
GOAL_COLOURS = ["tab:blue", "tab:green", "tab:cyan", "tab:olive", "tab:pink", "tab:gray"]


def _plt():
    try:
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - matplotlib is a core dependency
        raise ImportError("plotting needs matplotlib: pip install matplotlib") from e
    return plt


def _label_colour(label: str) -> str:
    if label.startswith("goal "):
        return GOAL_COLOURS[(int(label.split()[1]) - 1) % len(GOAL_COLOURS)]
    return OUTCOME_COLOURS.get(label, "black")


def plot_world(ax, world: World, *, value=None, cmap="viridis", alpha=1.0):
    """Draw obstacles (dark), goals (gold) and optionally a value field on ``ax`` (2-D only)."""
    if world.ndim != 2:
        raise ValueError("plotting supports 2-D worlds")
    ext = world.extent
    if value is not None:
        v = np.where(world.free, value, np.nan)
        ax.imshow(v, origin="lower", extent=ext, cmap=cmap, alpha=alpha, interpolation="nearest")
    rgba = np.zeros(world.shape + (4,))
    rgba[world.obstacle] = (0.1, 0.1, 0.1, 1.0)
    rgba[world.goal] = (0.95, 0.75, 0.1, 1.0)
    ax.imshow(rgba, origin="lower", extent=ext, interpolation="nearest")
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_aspect("equal")


def _draw_trajectories(ax, tr: Trajectories, lw=0.8):
    for pts, lab in zip(tr.points, tr.labels, strict=True):
        ax.plot(pts[:, 0], pts[:, 1], color=_label_colour(lab), lw=lw)
        ax.plot(pts[0, 0], pts[0, 1], ".", color=_label_colour(lab), ms=2.5)


def plot_solution(solution: Solution, trajectories: Trajectories | None = None, *,
                  streamlines: bool = True, title: str | None = None):
    """Value image (metres, origin lower), obstacles, streamlines of −∇J and trajectories.

    Returns the matplotlib Figure.
    """
    plt = _plt()
    world = solution.world
    fig, ax = plt.subplots(figsize=(7, 7 * world.shape[0] / max(world.shape[1], 1) + 0.5))
    plot_world(ax, world, value=solution.value)
    if streamlines:
        y = world.origin[1] + np.arange(world.shape[0]) * world.spacing
        x = world.origin[0] + np.arange(world.shape[1]) * world.spacing
        ux = np.where(world.free, solution.policy[..., 1], np.nan)
        uy = np.where(world.free, solution.policy[..., 0], np.nan)
        ax.streamplot(x, y, np.nan_to_num(ux), np.nan_to_num(uy), color="white", linewidth=0.4,
                      density=1.2, arrowsize=0.5)
    if trajectories is not None:
        _draw_trajectories(ax, trajectories, lw=1.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title is None:
        title = "harmonic" if solution.planner == "harmonic" else (
            f"σ = {solution.sigma:g}, γ = {solution.gamma:g} ({solution.control})")
    ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_figure2(fig2: Figure2):
    """The eight panels of Figure 2 (2 × 4). Returns the matplotlib Figure."""
    plt = _plt()
    n = len(fig2.panels)
    cols = 4
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4.8 * rows))
    for ax, p in zip(np.ravel(axes), fig2.panels, strict=False):
        plot_world(ax, fig2.world)
        _draw_trajectories(ax, p.trajectories, lw=0.6)
        c = p.counts(fig2.goal_names)
        summary = ", ".join(f"{k} {v}" for k, v in c.items() if v)
        ax.set_title(f"{p.title}\n{summary}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in np.ravel(axes)[n:]:
        ax.axis("off")
    fig.suptitle(f"Figure 2: trajectories along −∇J on paper-maze (γ = {fig2.gamma:g})")
    fig.tight_layout()
    return fig


def plot_convergence(sweep: SigmaSweep, study: RefinementStudy | None = None):
    """Log-log plots of Theorem 3.2 (and the δ × σ study). Returns the matplotlib Figure."""
    plt = _plt()
    ncol = 2 if study is not None else 1
    fig, axes = plt.subplots(1, ncol, figsize=(6 * ncol, 4.5), squeeze=False)
    ax = axes[0, 0]
    ax.loglog(sweep.sigmas, sweep.max_dev, "o-", label=f"max|J−Φ| (slope {sweep.slope_max:.3f})")
    ax.loglog(sweep.sigmas, sweep.h1_dev, "s-", label=f"H¹ distance (slope {sweep.slope_h1:.3f})")
    ax.set_xlabel("σ")
    ax.set_ylabel("distance to Φ")
    ax.set_title("Theorem 3.2 on paper-maze")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    if study is not None:
        ax = axes[0, 1]
        for i, M in enumerate(study.Ms):
            ax.loglog(study.sigmas, study.h1_dev[i], "o-", label=f"δ = 1/{M}")
        ax.set_xlabel("σ")
        ax.set_ylabel("‖J_σ^δ − Φ^δ‖_H¹")
        ax.set_title("Theorem 3.1: fixed domain, δ → 0")
        ax.legend()
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def save_figure(fig, path) -> None:
    """Write a figure atomically (PNG by extension) and close it."""
    import io

    from .atomic import atomic_write

    buf = io.BytesIO()
    from pathlib import Path

    fmt = Path(path).suffix.lstrip(".").lower() or "png"  # "d.v2/pf" has no suffix: PNG
    fig.savefig(buf, format=fmt, dpi=110)
    _plt().close(fig)
    with atomic_write(path, mode="wb") as fh:
        fh.write(buf.getvalue())
