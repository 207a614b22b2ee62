"""``hjbplan plan``: solve and write the path from a start to a goal."""

from __future__ import annotations

import time

from ..paths.planned import nav_path, path_csv, path_summary, plan_path, summary_json
from ._common import (
    EXIT_NO_PATH,
    EXIT_OK,
    CLIError,
    _check_start,
    _info,
    _inputs,
    _load_problem,
    _point,
    _solve,
    figure_bytes,
    outputs,
    problem_options,
)


def cmd_plan(args) -> int:
    start = _point(args.start, "--start")
    world, m, name = _load_problem(args)
    idx = _check_start(world, start)
    specs = [(args.out, "--out", "data"), (args.json, "--json", "data"),
             (args.nav_path, "--nav-path", "data"), (args.plot, "--plot", "figure")]
    with outputs(args, specs, _inputs(args, m)) as outs:  # every output checked before the solve
        summary = {"map": name, "start": list(start)}
        if not world.goal_reachable[idx]:
            msg = f"no path: the start {start} cannot reach any goal (it is walled off)"
            summary.update(outcome="unreachable", message=msg)
            _commit_summary_only(outs, args, summary)
            raise CLIError(EXIT_NO_PATH, msg)
        t0 = time.perf_counter()
        sol = _solve(args, world)
        solve_time = time.perf_counter() - t0
        path = plan_path(sol, start)
        summary = path_summary(name, sol, path, solve_time)
        if not path.reached:
            _commit_summary_only(outs, args, summary)
            raise CLIError(EXIT_NO_PATH, summary["message"])
        if args.plot:
            from ..plotting import plot_solution

            outs.write(args.plot, figure_bytes(plot_solution(sol, path.trajectories), args.plot))
        if args.nav_path:
            outs.write(args.nav_path, summary_json(nav_path(path.points)).encode())
        if args.json:
            outs.write(args.json, summary_json(summary).encode())
        outs.write(args.out, path_csv(path.points).encode())
        outs.commit()  # all files renamed into place together
    written = [p for p in (args.plot, args.nav_path, args.json, args.out) if p]
    _info(args, f"{path.label}: path of {path.length:.3f} m, value at start {path.value_at_start:.6g}, "
                f"{sol.iterations} iterations in {solve_time:.2f} s -> {', '.join(written)}")
    return EXIT_OK


def _commit_summary_only(outs, args, summary) -> None:
    """A run without a path writes its --json summary (the outcome) and leaves the rest untouched."""
    if args.json:
        outs.write(args.json, summary_json(summary).encode())
        outs.commit()


def register(sub, quiet, epilog: str) -> None:
    import argparse

    p = sub.add_parser("plan", parents=[quiet], help="solve and write the path from a start to a goal",
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=epilog)
    problem_options(p)
    p.add_argument("--start", required=True, metavar="X,Y", help="start point in metres (map frame)")
    p.add_argument("--out", required=True, metavar="PATH.csv", help="path as CSV x,y in metres")
    p.add_argument("--json", metavar="SUMMARY.json",
                   help="summary of the run (also written when no path is found; the other outputs "
                        "are then left untouched)")
    p.add_argument("--nav-path", metavar="PATH.json", help="the path as a nav_msgs/Path-shaped JSON")
    p.add_argument("--plot", metavar="FIG.png",
                   help="picture of the value, field and path (.png, .pdf, .svg, ...: by suffix)")
    p.set_defaults(func=cmd_plan)
