"""The path from one start and its summary, in the formats of ``hjbplan plan`` (no Bokeh needed).

:func:`plan_path` descends a solution from one start exactly as ``hjbplan plan`` does (including
its fallback to −log of the goals' harmonic measure where the harmonic potential is flat to
round-off), :func:`path_csv` writes the CSV (header ``x,y``, one ``repr`` float pair per row) and
:func:`path_summary` the JSON summary. The viewer's exports use these; ``hjbplan plan`` writes the
same bytes (the end-to-end tests compare them).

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

import numpy as np
from numpy.typing import NDArray

__all__ = ["PlannedPath", "plan_path", "path_csv", "path_summary", "summary_json", "NO_PATH_WHY"]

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
        The value function at the start (interpolated; the node value where the fallback field
        was descended).
    descended : str
        ``"value"`` or ``"log_goal_measure"`` (the harmonic fallback).
    """

    start: tuple[float, float]
    points: NDArray[np.float64]
    label: str
    reached: bool
    length: float
    value_at_start: float
    descended: str

    @property
    def message(self) -> str | None:
        """``"no path: ..."`` as ``hjbplan plan`` says it, or None when a goal was reached."""
        if self.reached:
            return None
        return f"no path: {NO_PATH_WHY.get(self.label, self.label)}"


def plan_path(solution, start) -> PlannedPath:
    """Descend ``solution`` from one ``start`` ``(x, y)`` in metres, as ``hjbplan plan`` does.

    The start must lie on the map and off obstacles (:func:`hjbplan.descend` raises otherwise).
    """
    from ..paths.trajectory import descend

    world = solution.world
    # a start on the map's outer faces (up to half a cell beyond the outermost nodes) starts on the
    # outermost node line, where the value function is defined (as ``hjbplan plan`` does on main)
    lo = world.to_world(np.zeros(world.ndim))
    hi = world.to_world(np.asarray(world.shape) - 1)
    s = np.clip(np.asarray([start], float), lo, hi)
    tr = descend(solution, s)
    field = "value"
    if solution.planner == "harmonic" and tr.labels[0] == "flat":
        from ..solvers.harmonic import log_goal_measure

        try:
            psi, top = log_goal_measure(world)
        except ValueError:
            pass
        else:
            tr = descend(psi, s, world=world, edge_value=top)
            field = "log_goal_measure"
    if field == "value":
        v0 = float(tr.values[0][0])
    else:
        v0 = float(solution.value[tuple(int(i) for i in world.nearest_node(s[0]))])
    return PlannedPath((float(start[0]), float(start[1])), np.asarray(tr.points[0], float),
                       tr.labels[0], bool(tr.reached[0]), float(tr.length[0]), v0, field)


def path_csv(points) -> str:
    """The CSV text of ``hjbplan plan --out``: header ``x,y``, rows ``repr(x),repr(y)``, final newline."""
    lines = ["x,y"] + [f"{float(x)!r},{float(y)!r}" for x, y in np.asarray(points, float)]
    return "\n".join(lines) + "\n"


def _finite(x):
    return None if isinstance(x, float) and not math.isfinite(x) else x


def path_summary(map_name: str, solution, path: PlannedPath, solve_time: float) -> dict:
    """The summary of ``hjbplan plan --json`` for ``path`` (same keys, same order)."""
    p: dict = {"planner": solution.planner}
    if solution.planner == "hjb":
        p.update(sigma=solution.sigma, gamma=solution.gamma, control=solution.control,
                 iteration=solution.iteration)
    p["linear_solver"] = solution.linear_solver
    p["tol"] = solution.tol
    summary = {"map": map_name, "start": list(path.start)}
    summary.update(p, outcome=path.label, length=path.length, value_at_start=path.value_at_start,
                   iterations=solution.iterations, residual=_finite(float(solution.residual)),
                   solve_time=round(float(solve_time), 6), points=int(len(path.points)),
                   descended=path.descended)
    if path.message is not None:
        summary["message"] = path.message
    return summary


def summary_json(summary: dict) -> str:
    """The JSON text ``hjbplan plan --json`` writes (indent 2, no NaN, final newline)."""
    return json.dumps(summary, indent=2, sort_keys=False, allow_nan=False) + "\n"
