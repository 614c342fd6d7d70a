"""``jaxposture view``: the live controller, or a saved run, in the browser (viser; an optional extra)."""

from __future__ import annotations

import argparse
import sys

from .. import viewer
from ..scenarios import ConfigError

INSTALL = 'jaxposture view needs viser, an optional extra: pip install "jaxposture[viewer]"'


def command(args: argparse.Namespace) -> int:
    try:
        from ..viewer import app
    except ImportError as error:
        if getattr(error, "name", None) != "viser" and "viser" not in str(error):
            raise
        print(f"jaxposture: error: {INSTALL}", file=sys.stderr)
        return 2
    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port: must be 0 … 65535, got {args.port}")
    source = viewer.load(args.source)
    if isinstance(source, viewer.Replay) and (args.method or args.ghost):
        raise ConfigError("--method and --ghost steer the live controller; a replay shows the saved episode as it ran")
    try:
        handle = app.serve(source, host=args.host, port=args.port, method=args.method, ghost=args.ghost)
    except KeyboardInterrupt:  # Ctrl-C while the step compiles: the server is already stopped
        return 0
    mode = "replaying" if isinstance(source, viewer.Replay) else "live"
    print(f"jaxposture view ({mode}): {handle.url}  (Ctrl-C stops it)", flush=True)
    handle.wait()  # until Ctrl-C, then stops the loop and the server
    return 0


def add_parser(sub) -> None:
    vi = sub.add_parser(
        "view",
        help="watch and steer the controller live in the browser, or replay a run",
        description="Serve a page (viser) that shows a scenario's arm live, in real time, with its target and "
        "obstacles draggable and the controller's values on sliders; or replays a folder written by "
        "`jaxposture run` (or its trajectory.npz) with a timeline. Prints the URL and runs until Ctrl-C.",
    )
    vi.add_argument(
        "source",
        nargs="?",
        metavar="CONFIG | RUN_DIR",
        help="scenario TOML (live), or a run folder / trajectory.npz (replay); default: the built-in Fig. 5 scene",
    )
    vi.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1: this machine only). --host 0.0.0.0 is your choice to let "
        "every machine that can reach this one open the page and steer the controller; there is no login",
    )
    vi.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free one if taken; 0: any)")
    vi.add_argument("--method", help="the live arm's method (default: the file's controller.method)")
    vi.add_argument("--ghost", help="a second method drawn translucent beside the first, e.g. pseudoinverse")
    vi.set_defaults(func=command)
