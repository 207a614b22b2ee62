"""What every command shares: the exit codes and the one table mapping errors to them, the one
validation layer for options (argparse types) and output paths (checked before any solve),
messages and progress, loading a problem and solving it."""

from __future__ import annotations

import argparse
import io
import math
import os
import re
import sys
from pathlib import Path

from .._validate import quote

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
        raise CLIError(EXIT_USAGE, f"{what} must be {shape} in metres (finite numbers); got {quote(text)}")
    return vals


def _json_bytes(obj) -> bytes:
    from ..paths.planned import summary_json

    return summary_json(obj).encode()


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
    m = read_map(name, unknown=args.unknown)  # MapError: exit 3 by the error table
    try:
        world = m.to_world(goals or None)
    except (MapError, PointError):
        raise
    except ValueError as e:
        hint = " (give goals with --goal X,Y[,R[,COST]])" if "marks no goal" in str(e) else ""
        raise CLIError(EXIT_USAGE, f"{e}{hint}") from None
    return world, m, name


def _inputs(args, m) -> list[str]:
    """Every file the run reads (the map, a Nav2 image, the .map of a .scen): never an output."""
    files = [] if args.map == "paper-maze" else [args.map]
    if m is not None:
        files += [f for f in (m.source, m.meta.get("image"), m.meta.get("scen")) if f]
    return files


def _check_start(world, start) -> tuple[int, ...]:
    """The start's node by the package's one rule (World.locate: outer faces on the map)."""
    index, inside = world.locate([float(v) for v in start])
    if not inside:
        left, right, bottom, top = world.extent
        raise CLIError(EXIT_POINT, f"start {tuple(start)} lies outside the map (its cells cover x "
                       f"{left:g}..{right:g}, y {bottom:g}..{top:g} m); pick a point on the map")
    idx = tuple(int(i) for i in index)
    if world.obstacle[idx]:
        raise CLIError(EXIT_POINT, f"start {tuple(start)} lies inside an obstacle (cell {idx[::-1]} "
                       "as column,row); move it to free space")
    return idx


def _solve(args, world):
    from .. import solve_harmonic, solve_hjb

    cb = _progress(args, f"{args.planner} solve")
    if args.planner == "harmonic":
        return solve_harmonic(world, tol=1e-12 if args.tol is None else args.tol,
                              max_iter=args.max_iter, callback=cb)
    return solve_hjb(world, sigma=args.sigma, gamma=args.gamma, control=args.control,
                     iteration=args.iteration, tol=1e-10 if args.tol is None else args.tol,
                     max_iter=args.max_iter, callback=cb)


def problem_options(p) -> None:
    p.add_argument("map", metavar="MAP", help="map file (.yaml Nav2, .map Moving AI, .png/.pgm, "
                   ".npy/.npz, .txt) or the built-in 'paper-maze'")
    p.add_argument("--goal", action="append", metavar="X,Y[,R[,COST]]",
                   help="goal point (metres, map frame), optional radius >= 0 and terminal cost; "
                        "repeat for several goals (default: goals marked in the map file); negative "
                        "coordinates are fine: --goal -0.8,1.5")
    p.add_argument("--planner", choices=["hjb", "harmonic"], default="hjb")
    p.add_argument("--sigma", type=nonnegative, default=0.0,
                   help="noise level σ >= 0 (planner hjb; default 0: shortest paths)")
    p.add_argument("--gamma", type=discount, default=0.95, help="discount γ in (0, 1] (default 0.95)")
    p.add_argument("--control", choices=["paper", "exact"], default="paper")
    p.add_argument("--iteration", "--method", dest="iteration", default="policy",
                   choices=["policy", "jacobi", "gauss-seidel"],
                   help="outer iteration of the hjb planner: policy iteration (default) or the paper's "
                        "value iteration (--method is the deprecated name)")
    p.add_argument("--tol", type=positive, default=None,
                   help="solver tolerance > 0 (default 1e-10 hjb, 1e-12 harmonic)")
    p.add_argument("--max-iter", type=count(1), default=None, help="iteration cap of the solver (>= 1)")
    p.add_argument("--unknown", choices=["obstacle", "free"], default="obstacle",
                   help="how unknown map cells are treated (default obstacle)")


# ---------------------------------------------------------------------- the validation layer
def _float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number; got {quote(text)}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number; got {quote(text)}")
    return v


def nonnegative(text: str) -> float:
    """argparse type: a finite number >= 0 (σ)."""
    v = _float(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0; got {quote(text)}")
    return v


def positive(text: str) -> float:
    """argparse type: a finite number > 0 (a tolerance)."""
    v = _float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0; got {quote(text)}")
    return v


def discount(text: str) -> float:
    """argparse type: γ in (0, 1]."""
    v = _float(text)
    if not 0 < v <= 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1]; got {quote(text)}")
    return v


def count(lo: int, hi: int | None = None):
    """argparse type: an integer in ``lo..hi``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer; got {quote(text)}") from None
        if v < lo or (hi is not None and v > hi):
            rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
            raise argparse.ArgumentTypeError(f"must be an integer {rng}; got {quote(text)}")
        return v

    parse.__name__ = "integer"
    return parse


_POINT_OPTIONS = ("--start", "--goal")
_NEGATIVE = re.compile(r"^-(\d|\.\d)")


def join_negative_points(argv: list[str]) -> list[str]:
    """``--goal -0.8,1`` -> ``--goal=-0.8,1``: argparse would read ``-0.8,1`` as an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in _POINT_OPTIONS and i + 1 < len(argv) and _NEGATIVE.match(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


FIGURE_FORMATS = ("png", "pdf", "svg", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


def figure_format(path: str, what: str) -> str:
    """The figure format named by the file's suffix (``d.v2/pf`` has none), checked before any work."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in FIGURE_FORMATS:
        raise CLIError(EXIT_USAGE, f"{what} {quote(path)}: the figure format is chosen by the file "
                       f"suffix, one of .{', .'.join(FIGURE_FORMATS)}; got "
                       f"{quote('.' + suffix) if suffix else 'no suffix'}")
    return suffix


def outputs(args, specs, inputs=()):
    """The run's outputs, every one checked now (before the solve) and staged for one commit.

    ``specs``: ``(path or None, option name, kind)`` with kind ``"figure"`` or ``"data"``. Returns
    an :class:`~hjbplan.atomic.OutputSet`; refusals raise OutputError/OSError (exit 2 by the table).
    """
    from ..atomic import OutputSet

    outs = OutputSet(inputs)
    try:
        for path, what, kind in specs:
            if path is None:
                continue
            if kind == "figure":
                figure_format(path, what)
            outs.add(path, what)
    except BaseException:
        outs.discard()
        raise
    return outs


def figure_bytes(fig, path: str) -> bytes:
    """Render a matplotlib figure to the bytes of the format its path names, and close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=figure_format(path, "figure"), dpi=110)
    finally:
        plt.close(fig)
    return buf.getvalue()


def check_out_folder(path: str, what: str = "--out") -> Path:
    """A folder output (figure2, convergence): an existing folder, or one that can be created in an
    existing writable folder; an existing file is refused. Checked before the experiment runs."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise CLIError(EXIT_USAGE, f"{what} {quote(path)} is a file, not a folder; name a folder "
                       "(it is created if missing)")
    probe = p
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise CLIError(EXIT_USAGE, f"{what} {quote(path)}: cannot write in {quote(str(probe))}; "
                       "choose a writable folder")
    return p


# ---------------------------------------------------------------------- the one error table
def _convergence_hint(e) -> str:
    return f"{e} Try --iteration policy, a larger --tol, or a smaller map."


def error_table():
    """Exception type -> (exit code, message) in the order they are matched; the README's exit
    code paragraph is this table. Exit 1 is left for bugs (anything not listed)."""
    from ..atomic import OutputError
    from ..maps import MapError, PointError
    from ..result import ConvergenceError

    return (
        (CLIError, lambda e: (e.code, str(e))),
        (PointError, lambda e: (EXIT_USAGE if e.reason == "invalid" else EXIT_POINT, str(e))),
        (MapError, lambda e: (EXIT_MAP, str(e))),
        (MemoryError, lambda e: (EXIT_MAP, f"map too large: {e}")),
        (ConvergenceError, lambda e: (EXIT_NOT_CONVERGED, _convergence_hint(e))),
        (OutputError, lambda e: (EXIT_USAGE, str(e))),
        (OSError, lambda e: (EXIT_USAGE, _os_message(e))),
        (ValueError, lambda e: (EXIT_USAGE, str(e))),
    )


def _os_message(e: OSError) -> str:
    text = str(e)
    if e.filename is not None and text.startswith("[Errno"):
        text = f"{quote(str(e.filename))}: {e.strerror}"
    return text


def exit_for(e: BaseException) -> tuple[int, str] | None:
    """The exit code and message for an exception, or None for a bug (exit 1)."""
    for typ, rule in error_table():
        if isinstance(e, typ):
            return rule(e)
    return None
