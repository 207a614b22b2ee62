"""What every command shares: the error type and exit codes, messages and progress, point
parsing, output writers, loading a problem and solving it."""

from __future__ import annotations

import json
import math
import sys

import numpy as np

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE, EXIT_MAP, EXIT_POINT, EXIT_NO_PATH, EXIT_NOT_CONVERGED = range(7)


class CLIError(Exception):
    """A user-facing failure with its exit code."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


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
    from ..atomic import atomic_write

    with atomic_write(path, mode="w") as fh:
        fh.write(text)


def _write_json(path: str, obj) -> None:
    _write_text(path, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")


def _jsonable(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _load_problem(args):
    """Read the map and goals; returns (world, map_data_or_None, map_name)."""
    from ..maps import MapError, PointError, read_map

    name = args.map
    goals = [_point(g, "--goal", 2, 4) for g in (args.goal or [])]
    if name == "paper-maze":
        from ..experiments.paper_maze import paper_maze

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
    from .. import ConvergenceError, solve_harmonic, solve_hjb

    cb = _progress(args, f"{args.planner} solve")
    try:
        if args.planner == "harmonic":
            return solve_harmonic(world, tol=args.tol or 1e-12, max_iter=args.max_iter, callback=cb)
        if args.sigma is None:
            raise CLIError(EXIT_USAGE, "--planner hjb needs --sigma S (the noise level, >= 0)")
        return solve_hjb(world, sigma=args.sigma, gamma=args.gamma, control=args.control,
                         iteration=args.iteration, tol=args.tol or 1e-10, max_iter=args.max_iter,
                         callback=cb)
    except ConvergenceError as e:
        raise CLIError(EXIT_NOT_CONVERGED, f"{e} Try --iteration policy, a larger --tol, or a "
                       "smaller map.") from None
    except MemoryError as e:
        raise CLIError(EXIT_MAP, f"map too large: {e}") from None
    except ValueError as e:
        raise CLIError(EXIT_USAGE, str(e)) from None


def _params(args, sol) -> dict:
    p = {"planner": sol.planner}
    if sol.planner == "hjb":
        p.update(sigma=sol.sigma, gamma=sol.gamma, control=sol.control, iteration=sol.iteration)
    p["linear_solver"] = sol.linear_solver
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


def problem_options(p) -> None:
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
    p.add_argument("--iteration", "--method", dest="iteration", default="policy",
                   choices=["policy", "jacobi", "gauss-seidel"],
                   help="outer iteration of the hjb planner: policy iteration (default) or the paper's "
                        "value iteration (--method is the deprecated name)")
    p.add_argument("--tol", type=float, default=None, help="solver tolerance")
    p.add_argument("--max-iter", type=int, default=None, help="iteration cap of the solver")
    p.add_argument("--unknown", choices=["obstacle", "free"], default="obstacle",
                   help="how unknown map cells are treated (default obstacle)")
