"""``hjbplan view``: the interactive planner in the browser (needs the ``viewer`` extra)."""

from __future__ import annotations

import sys

from ._common import EXIT_MAP, EXIT_OK, EXIT_POINT, EXIT_USAGE, CLIError


def cmd_view(args) -> int:
    try:
        from ..viewer import _bokeh as need_bokeh
        from ..viewer import serve

        need_bokeh()
    except ImportError as e:
        raise CLIError(EXIT_USAGE, str(e)) from None
    from ..maps import MapError, PointError

    if not 0 <= args.port <= 65535:
        raise CLIError(EXIT_USAGE, f"--port must be 0..65535 (0: any free port); got {args.port!r:.80}")

    def ready(url: str) -> None:
        # the URL goes to stdout even with --quiet: it is the command's result
        print(url, flush=True)
        if not args.quiet:
            print(f"hjbplan view: serving {args.map} on {url} (Ctrl-C to stop)", file=sys.stderr, flush=True)

    try:
        serve(args.map, host=args.host, port=args.port, open_browser=not args.no_browser,
              allow_websocket_origin=args.allow_websocket_origin or (), flow=not args.no_flow,
              precompute=not args.no_ladder, on_ready=ready)
    except MapError as e:
        raise CLIError(EXIT_MAP, str(e)) from None
    except PointError as e:
        raise CLIError(EXIT_POINT, str(e)) from None
    except OSError as e:
        raise CLIError(EXIT_USAGE, f"cannot listen on {args.host}:{args.port}: {e.strerror or e}; "
                       "pick another --port (0: any free port)") from None
    return EXIT_OK


def register(sub, quiet, epilog: str) -> None:
    import argparse

    p = sub.add_parser("view", parents=[quiet], help="interactive planner in the browser (viewer extra)",
                       formatter_class=argparse.RawDescriptionHelpFormatter, epilog=epilog,
                       description="Serve the interactive viewer: click a start, move σ, watch the value,\n"
                                   "the flow and the path change. Prints the URL; opens a browser unless\n"
                                   "--no-browser. Needs pip install \"hjbplan[viewer]\".")
    p.add_argument("map", metavar="MAP", help="map file (any format `hjbplan plan` reads) or 'paper-maze'")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this machine only); pages are accepted from "
                        "HOST:PORT only, so for 0.0.0.0 add --allow-websocket-origin NAME:PORT for the name "
                        "the browsers use")
    p.add_argument("--port", type=int, default=5006, help="port (default 5006; 0: any free port)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser")
    p.add_argument("--allow-websocket-origin", action="append", metavar="HOST[:PORT]",
                   help="also accept pages served under this host (e.g. behind a proxy); repeatable")
    p.add_argument("--no-flow", action="store_true", help="start with the flow lines hidden")
    p.add_argument("--no-ladder", action="store_true", help="do not precompute the σ ladder")
    p.set_defaults(func=cmd_view)
