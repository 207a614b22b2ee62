"""``hjbplan solve`` and ``hjbplan plot``: a value field saved to .npz and drawn from it."""

from __future__ import annotations

import json

import numpy as np

from .. import __version__
from ._common import (
    EXIT_MAP,
    EXIT_OK,
    CLIError,
    _check_start,
    _info,
    _jsonable,
    _load_problem,
    _params,
    _point,
    _solve,
    problem_options,
)


def cmd_solve(args) -> int:
    from ..atomic import atomic_write

    world, _m, name = _load_problem(args)
    sol = _solve(args, world)
    meta = dict(_params(args, sol), map=name, iterations=sol.iterations,
                residual=_jsonable(float(sol.residual)), solve_time=sol.solve_time,
                hjbplan_version=__version__)
    arrays = dict(value=sol.value, policy=sol.policy, obstacle=world.obstacle, goal=world.goal,
                  cost=world.cost, spacing=world.spacing, origin=np.asarray(world.origin),
                  edge_cost=world.edge_cost, residuals=np.asarray(sol.residuals),
                  meta=json.dumps(meta))
    if sol.deviation is not None:
        arrays["deviation"] = sol.deviation
    with atomic_write(args.save, mode="wb") as fh:
        np.savez_compressed(fh, **arrays)
    _info(args, f"{sol.message} -> {args.save}")
    return EXIT_OK


def _load_field(path: str):
    from ..result import Solution, Status
    from ..world import World

    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            world = World(z["obstacle"], z["goal"], spacing=float(z["spacing"]),
                          origin=tuple(z["origin"]), cost=z["cost"], edge_cost=float(z["edge_cost"]))
            sol = Solution(world=world, planner=meta["planner"], value=z["value"], policy=z["policy"],
                           iterations=int(meta["iterations"]), residuals=tuple(z["residuals"]),
                           status=Status.CONVERGED,
                           iteration=meta.get("iteration", meta.get("method", "")),
                           linear_solver=meta.get("linear_solver"),
                           sigma=meta.get("sigma"), gamma=meta.get("gamma"),
                           control=meta.get("control"))
    except (OSError, KeyError, ValueError, json.JSONDecodeError) as e:
        raise CLIError(EXIT_MAP, f"field file {path!r} is not a 'hjbplan solve --save' file: "
                       f"{e}") from None
    return sol


def cmd_plot(args) -> int:
    from ..paths.trajectory import descend
    from ..plotting import plot_solution, save_figure

    sol = _load_field(args.field)
    tr = None
    if args.start:
        starts = [_point(s, "--start") for s in args.start]
        for s in starts:
            _check_start(sol.world, s)
        tr = descend(sol, np.asarray(starts, float))
    save_figure(plot_solution(sol, tr, streamlines=not args.no_streamlines), args.out)
    _info(args, f"wrote {args.out}")
    return EXIT_OK


def register(sub, quiet, epilog: str) -> None:
    import argparse

    p = sub.add_parser("solve", parents=[quiet], help="solve and save the value field and policy (.npz)",
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=epilog)
    problem_options(p)
    p.add_argument("--save", required=True, metavar="FIELD.npz")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("plot", parents=[quiet],
                       help="draw a saved field (value, obstacles, streamlines, paths)")
    p.add_argument("field", metavar="FIELD.npz")
    p.add_argument("--out", required=True, metavar="FIG.png")
    p.add_argument("--start", action="append", metavar="X,Y", help="draw a trajectory from here")
    p.add_argument("--no-streamlines", action="store_true")
    p.set_defaults(func=cmd_plot)
