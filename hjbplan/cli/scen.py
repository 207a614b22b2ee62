"""``hjbplan scen``: run a Moving AI scenario file (parsing and reporting only; the logic is
:mod:`hjbplan.experiments.scen`)."""

from __future__ import annotations

import math
import os

from ._common import EXIT_MAP, EXIT_NOT_CONVERGED, EXIT_OK, EXIT_USAGE, CLIError, _info


def _check_args(args) -> None:
    if not (math.isfinite(args.sigma) and args.sigma >= 0):
        raise CLIError(EXIT_USAGE, f"--sigma must be a finite number >= 0; got {args.sigma!r:.80}")
    if not (0.0 < args.gamma < 1.0):
        raise CLIError(EXIT_USAGE, f"--gamma must be in (0, 1); got {args.gamma!r:.80}")
    if args.limit is not None and args.limit < 1:
        raise CLIError(EXIT_USAGE, f"--limit must be >= 1; got {args.limit!r:.80}")
    if args.workers is not None and args.workers < 1:
        raise CLIError(EXIT_USAGE, f"--workers must be >= 1; got {args.workers!r:.80}")
    if args.workers is not None and args.scheduler is not None:
        raise CLIError(EXIT_USAGE, "give --workers N or --scheduler ADDRESS, not both")
    if args.plot and os.path.splitext(args.plot)[1].lower() not in (".png", ".pdf", ".svg"):
        raise CLIError(EXIT_USAGE, f"--plot must end in .png, .pdf or .svg; got {args.plot!r:.80}")
    if args.plot and not os.path.isdir(os.path.dirname(args.plot) or "."):
        raise CLIError(EXIT_USAGE, f"the folder of --plot {args.plot!r:.80} does not exist")
    if args.workers is not None or args.scheduler is not None:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            raise CLIError(EXIT_USAGE, "--workers / --scheduler need Dask: pip install "
                           "'hjbplan[distributed]'") from None


def cmd_scen(args) -> int:
    from ..experiments import scen as S
    from ..maps.errors import MapError

    _check_args(args)
    try:
        options = S.ScenOptions(args.planner, args.sigma, args.gamma, args.control)
        S.check_output(args.out, args.resume)
    except ValueError as e:
        raise CLIError(EXIT_USAGE, str(e)) from None
    if not os.path.isfile(args.scen):
        raise CLIError(EXIT_MAP, f"scenario file {args.scen!r:.80} not found")

    def progress(done, total):
        if not args.quiet and (done == total or done % max(1, total // 20) == 0):
            _info(args, f"scen: {done}/{total} goals done")

    try:
        rows = S.run_scen(args.scen, args.out, options, map_path=args.map, limit=args.limit,
                          resume=args.resume, workers=args.workers, scheduler=args.scheduler,
                          progress=progress)
    except MapError as e:
        raise CLIError(EXIT_MAP, str(e)) from None
    except OSError as e:  # an unreadable .scen / .map, or the scheduler cannot be reached
        raise CLIError(EXIT_MAP if args.scheduler is None else EXIT_USAGE, str(e)[:300]) from None
    except ImportError as e:
        raise CLIError(EXIT_USAGE, str(e)) from None
    except Exception as e:
        from ..result import ConvergenceError

        if isinstance(e, ConvergenceError):
            raise CLIError(EXIT_NOT_CONVERGED, str(e)[:300]) from None
        raise
    summary = S.summarise(rows)
    print(summary.text())
    if args.plot:
        from ..plotting import save_figure

        save_figure(S.plot_rows(rows, title=os.path.basename(args.scen)), args.plot)
    _info(args, f"wrote {len(rows)} rows to {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return EXIT_OK


def register(sub, quiet, epilog: str) -> None:
    import argparse

    p = sub.add_parser(
        "scen", parents=[quiet], help="run every problem of a Moving AI scenario file (.scen)",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=epilog,
        description="Solve once per goal of a Moving AI .scen, follow every start's path and "
                    "append one CSV row per problem (index,bucket,map,start_x,start_y,goal_x,goal_y,"
                    "optimal_length,length,outcome,solve_s,path_s; solve_s is the goal's solve "
                    "with the per-solve preparation of its paths, path_s one path alone). Exit 0 "
                    "when every selected problem ran, whatever its outcome.")
    p.add_argument("scen", metavar="SCEN_FILE", help="Moving AI scenario file (.scen)")
    p.add_argument("--map", metavar="MAP_FILE",
                   help="the .map (default: the base name of the scenario's map column, next to "
                        "the .scen)")
    p.add_argument("--planner", choices=["hjb", "harmonic"], default="hjb")
    p.add_argument("--sigma", type=float, default=0.0, help="noise level σ >= 0 (default 0)")
    p.add_argument("--gamma", type=float, default=0.95, help="discount γ in (0, 1) (default 0.95)")
    p.add_argument("--control", choices=["paper", "exact"], default="paper")
    p.add_argument("--limit", type=int, metavar="N",
                   help="run N problems spread evenly over the file (indices floor(i*M/N))")
    p.add_argument("--out", default="results.csv", metavar="RESULTS.csv",
                   help="results CSV, one row appended per problem (default results.csv)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, metavar="N", help="run on a local Dask cluster of N workers")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on an existing dask.distributed scheduler (tcp://host:port)")
    p.add_argument("--resume", action="store_true",
                   help="skip the problems already in --out and append the rest")
    p.add_argument("--plot", metavar="FIG.png", help="picture of length / optimal against optimal length")
    p.set_defaults(func=cmd_scen)
