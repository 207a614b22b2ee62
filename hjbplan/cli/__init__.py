"""The ``hjbplan`` command line (also ``python -m hjbplan``).

Exit codes (documented in ``hjbplan --help`` and the README; the mapping from errors to codes is
the one table :func:`hjbplan.cli._common.error_table`):

====  =====================================================================================
0     success
1     internal error (a bug: please report it; set HJBPLAN_DEBUG=1 for the traceback)
2     usage: a bad option or parameter value (σ < 0, γ outside (0, 1], --tol <= 0, ...), or an
      output that cannot be written (missing or read-only folder, a folder, a pipe or device, the
      same file twice, an input of the run, an unknown figure suffix) — found before any solve
3     the map file is unreadable or invalid (the message names the file and the line/field), or
      the map is too large for the memory budget (free memory, ulimit -v, cgroup, HJBPLAN_MAX_BYTES)
4     a start or goal lies outside the map or inside an obstacle
5     no path: the start cannot reach any goal, or the trajectory stalled / hit an obstacle
6     the solver did not converge
130   interrupted (Ctrl-C); 143 terminated (SIGTERM)
====  =====================================================================================

Outputs are written as a set: every output path is checked before the solve, each file is staged
unnamed, and all are renamed into place together at the end, so a failed or interrupted run leaves
no partial or hidden file and never replaces a good one. Results go to files or stdout; progress
and messages go to stderr.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence

from .. import __version__
from . import experiments, field, plan, scen, view
from ._common import (  # noqa: F401 - the exit codes are part of this module's interface
    EXIT_INTERNAL,
    EXIT_MAP,
    EXIT_NO_PATH,
    EXIT_NOT_CONVERGED,
    EXIT_OK,
    EXIT_POINT,
    EXIT_USAGE,
    CLIError,
    exit_for,
    join_negative_points,
)

EPILOG = """\
exit codes: 0 success, 2 usage (bad option value, or an output that cannot be written: checked
before solving), 3 unreadable, invalid or too large map, 4 start or goal outside the map or inside
an obstacle, 5 no path (unreachable goal, or the trajectory stalled), 6 the solver did not
converge, 130/143 interrupted/terminated, 1 internal error (a bug).

examples:
  hjbplan plan paper-maze --start 50,40 --planner hjb --sigma 0.5 --out path.csv --plot path.png
  hjbplan plan hjbplan/data/maps/office.yaml --start 0.5,0.5 --goal 5.5,3.5,0.2 --out path.csv
  hjbplan solve paper-maze --sigma 1 --save field.npz && hjbplan plot field.npz --out field.png
  hjbplan figure2 --out out/
  hjbplan convergence --out out/
"""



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

    for module in (plan, field, experiments, scen, view):
        module.register(sub, quiet, EPILOG)
    return parser


def _on_sigterm(signum, frame):  # pragma: no cover - exercised through a subprocess
    """SIGTERM: drop the staged outputs and exit 143 at once. Not an exception: one raised inside a
    numba kernel would surface as an unrelated SystemError. A commit in progress blocks SIGTERM,
    so it finishes first and the set stays whole."""
    from ..atomic import discard_all

    discard_all()
    try:
        os.write(2, b"hjbplan: terminated\n")
    finally:
        os._exit(143)


def main(argv: Sequence[str] | None = None) -> int:
    argv = join_negative_points(list(sys.argv[1:] if argv is None else argv))
    # the command line draws to files only; the library never picks a matplotlib backend
    os.environ.setdefault("MPLBACKEND", "Agg")
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    old = None
    if hasattr(signal, "SIGTERM"):
        try:
            old = signal.signal(signal.SIGTERM, _on_sigterm)
        except ValueError:  # pragma: no cover - not in the main thread
            old = None
    try:
        return int(args.func(args))
    except KeyboardInterrupt:  # pragma: no cover
        print("hjbplan: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - the one error table, then the last line of defence
        known = exit_for(e)
        if known is not None:
            code, message = known
            print(f"hjbplan: error: {message}", file=sys.stderr)
            return code
        if os.environ.get("HJBPLAN_DEBUG"):
            raise
        print(f"hjbplan: internal error: {type(e).__name__}: {str(e)[:200]}\n(please report it; set "
              "HJBPLAN_DEBUG=1 to see the traceback)", file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
