"""``hjbplan solve`` and ``hjbplan plot``: a value field saved to .npz and drawn from it."""

from __future__ import annotations

import io
import json

import numpy as np

from .. import __version__
from ..paths.planned import finite_or_none, onto_nodes, solver_params
from ._common import (
    EXIT_MAP,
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

# what a field file holds: key -> (dimensions, largest size); read through the bounded .npz reader
_FIELD_KEYS = {"value": (None, None), "policy": (None, None), "obstacle": (None, None),
               "goal": (None, None), "cost": (None, None), "spacing": (None, 1), "origin": (1, 8),
               "edge_cost": (None, 1), "residuals": (1, 10**7), "meta": (None, None)}


def cmd_solve(args) -> int:
    world, m, name = _load_problem(args)
    with outputs(args, [(args.save, "--save", "data")], _inputs(args, m)) as outs:
        sol = _solve(args, world)
        meta = dict(solver_params(sol), map=name, iterations=sol.iterations,
                    residual=finite_or_none(float(sol.residual)), solve_time=sol.solve_time,
                    hjbplan_version=__version__)
        arrays = dict(value=sol.value, policy=sol.policy, obstacle=world.obstacle, goal=world.goal,
                      cost=world.cost, spacing=world.spacing, origin=np.asarray(world.origin),
                      edge_cost=world.edge_cost, residuals=np.asarray(sol.residuals),
                      meta=np.asarray(json.dumps(meta)))
        if sol.deviation is not None:
            arrays["deviation"] = sol.deviation
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        outs.write(args.save, buf.getvalue())
        outs.commit()
    _info(args, f"{sol.message} -> {args.save}")
    return EXIT_OK


def _load_field(path: str):
    """A field saved by ``hjbplan solve --save``, read with the map reader's guards (regular file,
    sizes checked against the memory budget before decoding, nothing unpickled) and checked again
    as a World and a Solution; any defect is exit 3 naming the file."""
    from ..maps import MapError
    from ..maps.npy import read_npz_arrays
    from ..result import Solution, Status
    from ..world import World

    def bad(problem: str) -> CLIError:
        return CLIError(EXIT_MAP, f"field file {path!r} is not a 'hjbplan solve --save' file: {problem}")

    try:
        z = read_npz_arrays(path, _FIELD_KEYS, required=tuple(k for k in _FIELD_KEYS if k != "meta"),
                            allow_unicode=("meta",))
    except MapError as e:
        raise bad(e.problem) from None
    try:
        meta = json.loads(str(z["meta"])) if "meta" in z else None
        if not isinstance(meta, dict):
            raise ValueError("its 'meta' entry is missing or not a JSON object")
        world = World(z["obstacle"], z["goal"], spacing=float(z["spacing"].ravel()[0]),
                      origin=tuple(float(v) for v in z["origin"]), cost=z["cost"],
                      edge_cost=float(z["edge_cost"].ravel()[0]))
        value = np.asarray(z["value"], float)
        policy = np.asarray(z["policy"], float)
        if value.shape != world.shape or policy.shape != (*world.shape, world.ndim):
            raise ValueError(f"value {value.shape} / policy {policy.shape} do not fit the grid "
                             f"{world.shape}")
        if not np.isfinite(value[world.free]).all():
            raise ValueError("the value holds NaN or infinity on free cells")
        sol = Solution(world=world, planner=str(meta["planner"]), value=value, policy=policy,
                       iterations=int(meta["iterations"]), residuals=tuple(z["residuals"].tolist()),
                       status=Status.CONVERGED,
                       iteration=meta.get("iteration", meta.get("method", "")),
                       linear_solver=meta.get("linear_solver"),
                       sigma=meta.get("sigma"), gamma=meta.get("gamma"),
                       control=meta.get("control"))
    except (KeyError, ValueError, TypeError, IndexError, OverflowError) as e:
        raise bad(f"{type(e).__name__}: {str(e)[:120]}") from None
    return sol


def cmd_plot(args) -> int:
    from ..paths.trajectory import descend
    from ..plotting import plot_solution

    starts = [_point(s, "--start") for s in (args.start or [])]
    with outputs(args, [(args.out, "--out", "figure")], [args.field]) as outs:
        sol = _load_field(args.field)
        for s in starts:
            _check_start(sol.world, s)
        tr = descend(sol, onto_nodes(sol.world, starts)) if starts else None
        fig = plot_solution(sol, tr, streamlines=not args.no_streamlines)
        outs.write(args.out, figure_bytes(fig, args.out))
        outs.commit()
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
    p.add_argument("--out", required=True, metavar="FIG.png", help="the figure (.png, .pdf, .svg, ...)")
    p.add_argument("--start", action="append", metavar="X,Y", help="draw a trajectory from here")
    p.add_argument("--no-streamlines", action="store_true")
    p.set_defaults(func=cmd_plot)
