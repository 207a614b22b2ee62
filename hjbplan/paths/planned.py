"""One planned path and its files: the formats of ``hjbplan plan``, for the CLI and the viewer alike.

:func:`plan_path` descends a solution from one start (:func:`~hjbplan.paths.trajectory.descend`,
whose descent field is chosen by the library's one rule), :func:`path_csv` writes the CSV (header
``x,y``, one ``repr`` float pair per row), :func:`path_summary` / :func:`summary_json` the JSON
summary and :func:`nav_path` a ``nav_msgs/Path``-shaped dict. ``hjbplan plan`` and the viewer's
exports both call these, so they write the same bytes (the end-to-end tests compare them).

Examples
--------
>>> import numpy as np
>>> from hjbplan import World, solve_hjb
>>> ob = np.zeros((5, 8), bool); goal = np.zeros_like(ob); goal[2, 7] = True
>>> sol = solve_hjb(World(ob, goal), sigma=0.0, gamma=0.95)
>>> r = plan_path(sol, (1.0, 2.0))
>>> r.label, path_csv(r.points).splitlines()[0]
('goal 1', 'x,y')
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["PlannedPath", "plan_path", "onto_nodes", "path_csv", "path_summary", "solver_params",
           "summary_json", "nav_path", "NO_PATH_WHY"]

#: why a path that did not reach a goal ended, in the words of ``hjbplan plan``
NO_PATH_WHY = {
    "stalled": "the trajectory stalled at a local minimum of the value function (waiting is safer "
               "than moving at this noise level; try a smaller --sigma or --planner harmonic)",
    "obstacle": "the trajectory ran into an obstacle",
    "flat": "the value function is flat here to machine precision",
    "max_length": "the trajectory exceeded the length limit",
}


@dataclass(frozen=True)
class PlannedPath:
    """One descended path.

    Attributes
    ----------
    start : (float, float)
        Start point in metres.
    points : ndarray, shape ``(k, 2)``
        Path points ``(x, y)`` in metres, start first.
    label : str
        ``"goal k"``, ``"stalled"``, ``"obstacle"``, ``"flat"`` or ``"max_length"``.
    reached : bool
    length : float
        Path length in metres.
    value_at_start : float
        The value function at the start (interpolated).
    descended : str
        The field the path descended (``Trajectories.fields``: ``"value"``, ``"travel_time"``,
        ``"log_goal_measure"``, ...).
    trajectories : Trajectories
        The one-start result of :func:`~hjbplan.descend` (for plotting).
    """

    start: tuple[float, float]
    points: NDArray[np.float64]
    label: str
    reached: bool
    length: float
    value_at_start: float
    descended: str
    trajectories: Any = None

    @property
    def message(self) -> str | None:
        """``"no path: ..."`` as ``hjbplan plan`` says it, or None when a goal was reached."""
        if self.reached:
            return None
        return f"no path: {NO_PATH_WHY.get(self.label, self.label)}"


def onto_nodes(world, points) -> NDArray[np.float64]:
    """Points ``(..., n)`` on the map's outer faces (up to half a cell beyond the outermost nodes, on
    any side alike) moved onto the outermost node line, where the value function is defined."""
    lo = world.to_world(np.zeros(world.ndim))
    hi = world.to_world(np.asarray(world.shape) - 1)
    return np.clip(np.asarray(points, float), lo, hi)


def plan_path(solution, start) -> PlannedPath:
    """Descend ``solution`` from one ``start`` ``(x, y)`` in metres, as ``hjbplan plan`` does.

    The start must lie on the map and off obstacles (:func:`hjbplan.descend` raises otherwise).
    """
    from .trajectory import descend

    tr = descend(solution, onto_nodes(solution.world, [start]))
    return PlannedPath((float(start[0]), float(start[1])), np.asarray(tr.points[0], float),
                       tr.labels[0], bool(tr.reached[0]), float(tr.length[0]),
                       float(tr.values[0][0]), tr.fields[0], tr)


def path_csv(points) -> str:
    """The CSV text of ``hjbplan plan --out``: header ``x,y``, rows ``repr(x),repr(y)``, final newline."""
    lines = ["x,y"] + [f"{float(x)!r},{float(y)!r}" for x, y in np.asarray(points, float)]
    return "\n".join(lines) + "\n"


def finite_or_none(x):
    """A float for JSON: None where it is NaN or infinite (JSON has neither)."""
    return None if isinstance(x, float) and not math.isfinite(x) else x


def solver_params(solution) -> dict:
    """The solver's parameters as the JSON outputs record them (planner, σ, γ, rule, solvers, tol)."""
    p: dict = {"planner": solution.planner}
    if solution.planner == "hjb":
        p.update(sigma=solution.sigma, gamma=solution.gamma, control=solution.control,
                 iteration=solution.iteration)
    p["linear_solver"] = solution.linear_solver
    p["tol"] = solution.tol
    return p


def path_summary(map_name: str, solution, path: PlannedPath, solve_time: float) -> dict:
    """The summary of ``hjbplan plan --json`` for ``path`` (same keys, same order)."""
    summary = {"map": map_name, "start": list(path.start)}
    summary.update(solver_params(solution), outcome=path.label, length=path.length,
                   value_at_start=path.value_at_start, iterations=solution.iterations,
                   residual=finite_or_none(float(solution.residual)),
                   solve_time=round(float(solve_time), 6), points=int(len(path.points)),
                   descended=path.descended)
    if path.message is not None:
        summary["message"] = path.message
    return summary


def summary_json(summary: dict) -> str:
    """The JSON text ``hjbplan plan --json`` writes (indent 2, no NaN, final newline)."""
    return json.dumps(summary, indent=2, sort_keys=False, allow_nan=False) + "\n"


def nav_path(points, frame: str = "map") -> dict:
    """A ``nav_msgs/Path``-shaped dict: poses with positions and yaw quaternions along the path."""
    poses = []
    for i, (x, y) in enumerate(points):
        j = min(i + 1, len(points) - 1)
        k = j - 1 if j == i else i
        dx, dy = points[j][0] - points[k][0], points[j][1] - points[k][1]
        yaw = math.atan2(dy, dx) if (dx or dy) else 0.0
        poses.append({
            "header": {"frame_id": frame, "stamp": {"sec": 0, "nanosec": 0}},
            "pose": {"position": {"x": float(x), "y": float(y), "z": 0.0},
                     "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2),
                                     "w": math.cos(yaw / 2)}},
        })
    return {"header": {"frame_id": frame, "stamp": {"sec": 0, "nanosec": 0}}, "poses": poses}
