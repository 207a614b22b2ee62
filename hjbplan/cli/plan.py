"""``hjbplan plan``: solve and write the path from a start to a goal."""

from __future__ import annotations

import math
import time

import numpy as np

from ._common import (
    EXIT_NO_PATH,
    EXIT_OK,
    CLIError,
    _check_start,
    _info,
    _jsonable,
    _load_problem,
    _params,
    _point,
    _reaches_goal,
    _solve,
    _write_json,
    _write_text,
    problem_options,
)


def _nav_path(points, frame: str = "map") -> dict:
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


def cmd_plan(args) -> int:
    from ..paths.trajectory import descend

    start = _point(args.start, "--start")
    world, _m, name = _load_problem(args)
    idx = _check_start(world, start)
    summary = {"map": name, "start": list(start)}
    if not _reaches_goal(world, idx):
        msg = f"no path: the start {start} cannot reach any goal (it is walled off)"
        summary.update(outcome="unreachable", message=msg)
        if args.json:
            _write_json(args.json, summary)
        raise CLIError(EXIT_NO_PATH, msg)
    t0 = time.perf_counter()
    sol = _solve(args, world)
    solve_time = time.perf_counter() - t0
    tr = descend(sol, np.asarray([start], float))
    field = tr.fields[0]
    pts = tr.points[0]
    label = tr.labels[0]
    value_at_start = float(tr.values[0][0])
    summary.update(
        _params(args, sol), outcome=label, length=float(tr.length[0]),
        value_at_start=value_at_start, iterations=sol.iterations,
        residual=_jsonable(float(sol.residual)), solve_time=round(solve_time, 6),
        points=int(len(pts)), descended=field,
    )
    if not tr.reached[0]:
        why = {"stalled": "the trajectory stalled at a local minimum of the value function "
                          "(waiting is safer than moving at this noise level; try a smaller --sigma "
                          "or --planner harmonic)",
               "obstacle": "the trajectory ran into an obstacle",
               "flat": "the value function is flat here to machine precision",
               "max_length": "the trajectory exceeded the length limit"}.get(label, label)
        summary["message"] = f"no path: {why}"
        if args.json:
            _write_json(args.json, summary)
        raise CLIError(EXIT_NO_PATH, summary["message"])
    lines = ["x,y"] + [f"{float(x)!r},{float(y)!r}" for x, y in pts]
    outputs = []
    if args.plot:
        from ..plotting import plot_solution, save_figure

        save_figure(plot_solution(sol, tr), args.plot)
        outputs.append(args.plot)
    if args.nav_path:
        _write_json(args.nav_path, _nav_path(pts))
        outputs.append(args.nav_path)
    if args.json:
        _write_json(args.json, summary)
        outputs.append(args.json)
    _write_text(args.out, "\n".join(lines) + "\n")
    outputs.append(args.out)
    _info(args, f"{label}: path of {tr.length[0]:.3f} m, value at start {value_at_start:.6g}, "
                f"{sol.iterations} iterations in {solve_time:.2f} s -> {', '.join(outputs)}")
    return EXIT_OK


def register(sub, quiet, epilog: str) -> None:
    import argparse

    p = sub.add_parser("plan", parents=[quiet], help="solve and write the path from a start to a goal",
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=epilog)
    problem_options(p)
    p.add_argument("--start", required=True, metavar="X,Y", help="start point in metres (map frame)")
    p.add_argument("--out", required=True, metavar="PATH.csv", help="path as CSV x,y in metres")
    p.add_argument("--json", metavar="SUMMARY.json", help="summary of the run")
    p.add_argument("--nav-path", metavar="PATH.json", help="the path as a nav_msgs/Path-shaped JSON")
    p.add_argument("--plot", metavar="FIG.png", help="picture of the value, field and path")
    p.set_defaults(func=cmd_plan)
