"""The ``hjbplan`` command line (also ``python -m hjbplan``).

Exit codes (documented in ``hjbplan --help`` and the README):

====  =====================================================================================
0     success
1     internal error (a bug: please report it; set HJBPLAN_DEBUG=1 for the traceback)
2     usage: bad option or parameter value (σ < 0, γ outside (0, 1], ...)
3     the map file is unreadable or invalid (the message names the file and the line/field), or
      the map is too large to solve in the memory available
4     a start or goal lies outside the map or inside an obstacle
5     no path: the start cannot reach any goal, or the trajectory stalled / hit an obstacle
6     the solver did not converge
====  =====================================================================================

Output files are written atomically: a failed run leaves no partial file and never overwrites a
good one. Results go to files or stdout; progress and messages go to stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from . import __version__

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_MAP, EXIT_POINT, EXIT_NO_PATH, EXIT_NOT_CONVERGED = range(7)

EPILOG = """\
exit codes: 0 success, 2 usage, 3 unreadable, invalid or too large map, 4 start or goal outside the map
or inside an obstacle, 5 no path (unreachable goal, or the trajectory stalled), 6 the solver did
not converge, 1 internal error.

examples:
  hjbplan plan paper-maze --start 50,40 --planner hjb --sigma 0.5 --out path.csv --plot path.png
  hjbplan plan hjbplan/data/maps/office.yaml --start 0.5,0.5 --goal 5.5,3.5,0.2 --out path.csv
  hjbplan solve paper-maze --sigma 1 --save field.npz && hjbplan plot field.npz --out field.png
  hjbplan figure2 --out out/
  hjbplan convergence --out out/
"""


class CLIError(Exception):
    """A user-facing failure with its exit code."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


# ------------------------------------------------------------------------------ helpers
def _info(args, msg: str) -> None:
    if not getattr(args, "quiet", False):
        print(msg, file=sys.stderr)


def _progress(args, desc: str):
    """A progress callback drawing a tqdm bar on stderr when it is a terminal (else None)."""
    if getattr(args, "quiet", False) or not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    bar = tqdm(desc=desc, unit="it", file=sys.stderr, leave=False)

    def cb(info):
        bar.update(1)
        bar.set_postfix(residual=f"{info.residual:.2e}")

    return cb


def _point(text: str, what: str, n_min: int = 2, n_max: int = 2) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if not (n_min <= len(vals) <= n_max) or not all(math.isfinite(v) for v in vals):
        shape = "X,Y" if n_max == 2 else "X,Y[,R[,COST]]"
        raise CLIError(EXIT_USAGE, f"{what} must be {shape} in metres (finite numbers); got {text!r}")
    return vals


def _write_text(path: str, text: str) -> None:
    from .atomic import atomic_write

    with atomic_write(path, mode="w") as fh:
        fh.write(text)


def _write_json(path: str, obj) -> None:
    _write_text(path, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")


def _jsonable(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# ------------------------------------------------------------------------------ problems
def _load_problem(args):
    """Read the map and goals; returns (world, map_data_or_None, map_name)."""
    from .maps import MapError, PointError, read_map

    name = args.map
    goals = [_point(g, "--goal", 2, 4) for g in (args.goal or [])]
    if name == "paper-maze":
        from .experiments.paper_maze import paper_maze

        world = paper_maze()
        if goals:
            raise CLIError(EXIT_USAGE, "paper-maze has its own goals G1 and G2; drop --goal")
        return world, None, name
    try:
        kw = {"unknown": args.unknown}
        m = read_map(name, **kw)
    except MapError as e:
        raise CLIError(EXIT_MAP, str(e)) from None
    except FileNotFoundError as e:  # pragma: no cover - read_map raises MapError
        raise CLIError(EXIT_MAP, str(e)) from None
    try:
        world = m.to_world(goals or None)
    except PointError as e:
        raise CLIError(EXIT_POINT, str(e)) from None
    except ValueError as e:
        raise CLIError(EXIT_USAGE, f"{e} (give goals with --goal X,Y[,R[,COST]])") from None
    return world, m, name


def _check_start(world, start) -> tuple[int, ...]:
    idx = np.rint(world.to_index(np.asarray(start, float))).astype(int)
    if np.any(idx < 0) or np.any(idx >= np.array(world.shape)):
        lo = world.to_world(np.zeros(world.ndim))
        hi = world.to_world(np.array(world.shape) - 1)
        raise CLIError(EXIT_POINT, f"start {tuple(start)} lies outside the map (nodes span x "
                       f"{lo[0]:g}..{hi[0]:g}, y {lo[1]:g}..{hi[1]:g} m); pick a point on the map")
    idx = tuple(int(i) for i in idx)
    if world.obstacle[idx]:
        raise CLIError(EXIT_POINT, f"start {tuple(start)} lies inside an obstacle (cell {idx[::-1]} "
                       "as column,row); move it to free space")
    return idx


def _reaches_goal(world, idx) -> bool:
    from scipy import ndimage

    lab, _ = ndimage.label(~world.obstacle)
    return bool(world.goal[lab == lab[idx]].any())


def _solve(args, world):
    from . import ConvergenceError, solve_harmonic, solve_hjb

    cb = _progress(args, f"{args.planner} solve")
    try:
        if args.planner == "harmonic":
            return solve_harmonic(world, tol=args.tol or 1e-12, max_iter=args.max_iter, callback=cb)
        if args.sigma is None:
            raise CLIError(EXIT_USAGE, "--planner hjb needs --sigma S (the noise level, >= 0)")
        return solve_hjb(world, sigma=args.sigma, gamma=args.gamma, control=args.control,
                         method=args.method, tol=args.tol or 1e-10, max_iter=args.max_iter,
                         callback=cb)
    except ConvergenceError as e:
        raise CLIError(EXIT_NOT_CONVERGED, f"{e} Try --method policy, a larger --tol, or a "
                       "smaller map.") from None
    except MemoryError as e:
        raise CLIError(EXIT_MAP, f"map too large: {e}") from None
    except ValueError as e:
        raise CLIError(EXIT_USAGE, str(e)) from None


def _params(args, sol) -> dict:
    p = {"planner": sol.planner}
    if sol.planner == "hjb":
        p.update(sigma=sol.sigma, gamma=sol.gamma, control=sol.control, method=sol.method)
    p["tol"] = sol.tol
    return p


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


# ------------------------------------------------------------------------------ commands
def cmd_plan(args) -> int:
    from .trajectory import descend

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
    field = "value"
    if sol.planner == "harmonic" and tr.labels[0] == "flat":
        # Φ is flat to round-off here (long corridor): descend −log of the goals' harmonic
        # measure instead, the same harmonic control with relative precision
        from .harmonic import log_goal_measure

        try:
            psi, top = log_goal_measure(world)
        except ValueError:
            pass
        else:
            tr = descend(psi, np.asarray([start], float), world=world, edge_value=top)
            field = "log_goal_measure"
    pts = tr.points[0]
    label = tr.labels[0]
    value_at_start = float(sol.value[_check_start(world, start)]) if field != "value" else float(
        tr.values[0][0])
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
        from .plotting import plot_solution, save_figure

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


def cmd_solve(args) -> int:
    from .atomic import atomic_write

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
    from .result import Solution, Status
    from .world import World

    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            world = World(z["obstacle"], z["goal"], spacing=float(z["spacing"]),
                          origin=tuple(z["origin"]), cost=z["cost"], edge_cost=float(z["edge_cost"]))
            sol = Solution(world=world, planner=meta["planner"], value=z["value"], policy=z["policy"],
                           iterations=int(meta["iterations"]), residuals=tuple(z["residuals"]),
                           status=Status.CONVERGED, method=meta.get("method", ""),
                           sigma=meta.get("sigma"), gamma=meta.get("gamma"),
                           control=meta.get("control"))
    except (OSError, KeyError, ValueError, json.JSONDecodeError) as e:
        raise CLIError(EXIT_MAP, f"field file {path!r} is not a 'hjbplan solve --save' file: "
                       f"{e}") from None
    return sol


def cmd_plot(args) -> int:
    from .plotting import plot_solution, save_figure
    from .trajectory import descend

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


def cmd_figure2(args) -> int:
    from .experiments.figure2 import figure2
    from .plotting import plot_figure2, save_figure

    t0 = time.perf_counter()
    fig2 = figure2(gamma=args.gamma, control=args.control, stride=args.stride)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = fig2.table()
    doc = {"map": "paper-maze", "gamma": fig2.gamma, "control": args.control,
           "starts": int(len(fig2.starts)), "goal_names": {str(k): v for k, v in fig2.goal_names.items()},
           "panels": table}
    save_figure(plot_figure2(fig2), out / "figure2.png")
    _write_json(str(out / "figure2.json"), doc)
    keys = list(table[0]["counts"])
    print(f"{'panel':>12} " + " ".join(f"{k:>10}" for k in keys))
    for p, row in zip(fig2.panels, table, strict=True):
        print(f"{p.title:>12} " + " ".join(f"{row['counts'][k]:>10d}" for k in keys))
    _info(args, f"{len(fig2.starts)} starts, γ = {fig2.gamma:g}; wrote {out / 'figure2.png'} and "
                f"{out / 'figure2.json'} in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK


def cmd_convergence(args) -> int:
    from .experiments.convergence import refinement_study, sigma_sweep
    from .experiments.paper_maze import paper_maze
    from .plotting import plot_convergence, save_figure

    t0 = time.perf_counter()
    sigmas = np.logspace(2, 8, 13)
    sweep = sigma_sweep(paper_maze(), sigmas, gamma=args.gamma, control=args.control)
    Ms = (16, 32) if args.quick else (16, 32, 64, 128)
    study = refinement_study(Ms, gamma=args.gamma, control=args.control)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"Theorem 3.2 on paper-maze (γ = {args.gamma:g}, control = {args.control})")
    print(f"{'sigma':>10} {'max|J-Phi|':>14} {'H1 distance':>14} {'sigma^2*max':>14}")
    for s, m, h, c in zip(sweep.sigmas, sweep.max_dev, sweep.h1_dev, sweep.constant, strict=True):
        print(f"{s:>10.3g} {m:>14.6e} {h:>14.6e} {c:>14.8f}")
    print(f"fitted slope: max {sweep.slope_max:.4f}, H1 {sweep.slope_h1:.4f}; "
          f"constant sigma^2*max|J-Phi| -> {sweep.constant[-1]:.8f}")
    print()
    print("Theorem 3.1 on the unit square (goal disc, one wall): H1 distance ||J_sigma^delta - Phi^delta||")
    print(f"{'delta':>8} " + " ".join(f"{'s=' + format(s, 'g'):>11}" for s in study.sigmas)
          + "  slope(large s)")
    for i, M in enumerate(study.Ms):
        print(f"{'1/' + str(M):>8} " + " ".join(f"{v:>11.4e}" for v in study.h1_dev[i])
              + f"  {study.slope_sigma_h1[i]:.4f}")
    print("delta-convergence of J_sigma^delta (L2 norm of J^delta - J^(delta/2) on coarse nodes):")
    for i in range(len(study.Ms) - 1):
        print(f"{'1/' + str(study.Ms[i]):>8} " + " ".join(f"{v:>11.4e}" for v in study.successive[i]))
    doc = {
        "theorem_3_2": {"map": "paper-maze", "gamma": args.gamma, "sigmas": sweep.sigmas.tolist(),
                        "max_dev": sweep.max_dev.tolist(), "h1_dev": sweep.h1_dev.tolist(),
                        "slope_max": sweep.slope_max, "slope_h1": sweep.slope_h1,
                        "sigma2_max_dev": sweep.constant.tolist()},
        "theorem_3_1": {"domain": "unit square", "Ms": list(study.Ms), "sigmas": study.sigmas.tolist(),
                        "max_dev": study.max_dev.tolist(), "h1_dev": study.h1_dev.tolist(),
                        "successive_l2": study.successive.tolist(),
                        "slope_sigma_h1": study.slope_sigma_h1.tolist()},
    }
    save_figure(plot_convergence(sweep, study), out / "convergence.png")
    _write_json(str(out / "convergence.json"), doc)
    _info(args, f"wrote {out / 'convergence.png'} and {out / 'convergence.json'} in "
                f"{time.perf_counter() - t0:.1f} s")
    return EXIT_OK


def cmd_bench(args) -> int:
    try:
        from . import bench
    except ImportError as e:  # pragma: no cover
        raise CLIError(EXIT_INTERNAL, f"the benchmark runner is not available: {e}") from None
    return int(bench.main(args.rest))


# ------------------------------------------------------------------------------ parser
def _problem_options(p) -> None:
    p.add_argument("map", metavar="MAP", help="map file (.yaml Nav2, .map Moving AI, .png/.pgm, "
                   ".npy/.npz, .txt) or the built-in 'paper-maze'")
    p.add_argument("--goal", action="append", metavar="X,Y[,R[,COST]]",
                   help="goal point (metres, map frame), optional radius and terminal cost; repeat "
                        "for several goals (default: goals marked in the map file)")
    p.add_argument("--planner", choices=["hjb", "harmonic"], default="hjb")
    p.add_argument("--sigma", type=float, default=0.0,
                   help="noise level σ >= 0 (planner hjb; default 0: shortest paths)")
    p.add_argument("--gamma", type=float, default=0.95, help="discount γ in (0, 1] (default 0.95)")
    p.add_argument("--control", choices=["paper", "exact"], default="paper")
    p.add_argument("--method", choices=["policy", "jacobi", "gauss-seidel"], default="policy")
    p.add_argument("--tol", type=float, default=None, help="solver tolerance")
    p.add_argument("--max-iter", type=int, default=None, help="iteration cap of the solver")
    p.add_argument("--unknown", choices=["obstacle", "free"], default="obstacle",
                   help="how unknown map cells are treated (default obstacle)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hjbplan", formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG,
        description="Trajectory planning with value functions: shortest paths (σ = 0), stochastic "
                    "optimal control (0 < σ < ∞) and harmonic control (σ → ∞).")
    parser.add_argument("--version", action="version", version=f"hjbplan {__version__}")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress or messages on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    quiet = argparse.ArgumentParser(add_help=False)
    quiet.add_argument("--quiet", "-q", action="store_true", default=argparse.SUPPRESS,
                       help="no progress or messages on stderr")

    p = sub.add_parser("plan", parents=[quiet], help="solve and write the path from a start to a goal",
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    _problem_options(p)
    p.add_argument("--start", required=True, metavar="X,Y", help="start point in metres (map frame)")
    p.add_argument("--out", required=True, metavar="PATH.csv", help="path as CSV x,y in metres")
    p.add_argument("--json", metavar="SUMMARY.json", help="summary of the run")
    p.add_argument("--nav-path", metavar="PATH.json", help="the path as a nav_msgs/Path-shaped JSON")
    p.add_argument("--plot", metavar="FIG.png", help="picture of the value, field and path")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("solve", parents=[quiet], help="solve and save the value field and policy (.npz)",
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    _problem_options(p)
    p.add_argument("--save", required=True, metavar="FIELD.npz")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("plot", parents=[quiet],
                       help="draw a saved field (value, obstacles, streamlines, paths)")
    p.add_argument("field", metavar="FIELD.npz")
    p.add_argument("--out", required=True, metavar="FIG.png")
    p.add_argument("--start", action="append", metavar="X,Y", help="draw a trajectory from here")
    p.add_argument("--no-streamlines", action="store_true")
    p.set_defaults(func=cmd_plot)

    for name, func, helptext in (("figure2", cmd_figure2, "reproduce the paper's Figure 2"),
                                 ("convergence", cmd_convergence, "Theorems 3.1 and 3.2 as experiments")):
        p = sub.add_parser(name, parents=[quiet], help=helptext)
        p.add_argument("--out", default="out", metavar="DIR", help="output folder (default out/)")
        p.add_argument("--gamma", type=float, default=0.95)
        p.add_argument("--control", choices=["paper", "exact"], default="paper")
        if name == "figure2":
            p.add_argument("--stride", type=int, default=4, help="start spacing in cells (default 4)")
        else:
            p.add_argument("--quick", action="store_true", help="fewer refinement levels")
        p.set_defaults(func=func)

    p = sub.add_parser("bench", help="the benchmark suite (see benchmarks/README.md)", add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["bench"]:  # the benchmark runner has its own options (hjbplan bench --help)
        return cmd_bench(argparse.Namespace(rest=argv[1:]))
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except CLIError as e:
        print(f"hjbplan: error: {e}", file=sys.stderr)
        return e.code
    except KeyboardInterrupt:  # pragma: no cover
        print("hjbplan: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - last line of defence: no traceback for users
        if os.environ.get("HJBPLAN_DEBUG"):
            raise
        print(f"hjbplan: internal error: {type(e).__name__}: {e}\n(please report it; set "
              "HJBPLAN_DEBUG=1 to see the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
