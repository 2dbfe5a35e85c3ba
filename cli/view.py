"""``gimbal view DIR [--port [HOST:]PORT]``: a finished output folder in the browser (a run,
a sweep, a calibration or a tuning), read from its files, never rerun."""

from __future__ import annotations

import argparse
from pathlib import Path

from cli.main import EXIT_OK, UserError, say

#: the page's default port (the live view's examples use 8123)
DEFAULT_PORT = "8124"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "view", help="show an output folder (run, sweep, calibration, tuning) in the browser",
        description="Serve a page showing an output folder of gimbal run, sweep, calibrate or "
                    "tune, read from its files (nothing is rerun), until Ctrl-C "
                    "(docs/monitor.md).")
    parser.add_argument("folder", type=Path, help="the output folder")
    parser.add_argument("--port", default=DEFAULT_PORT, metavar="[HOST:]PORT",
                        help=f"where to serve it (default {DEFAULT_PORT} on 127.0.0.1; "
                             "another host is reachable from other machines and prints a "
                             "warning; 0 picks a free port)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from monitor import folders
    from monitor.live import AddressError, open_listener
    from monitor.server import App, serve_folder

    kind = "output"
    try:
        kind = folders.detect(args.folder)
        if kind == "run":
            from monitor.state import from_folder

            app = App("run", state=from_folder(args.folder), folder=args.folder)
        else:
            app = App(kind, payload=folders.LOADERS[kind](args.folder), folder=args.folder)
    except folders.FolderError as exc:
        raise UserError(str(exc)) from None
    except (OSError, KeyError, ValueError) as exc:
        raise UserError(f"{args.folder}: its {kind} files cannot be read "
                        f"({exc.__class__.__name__}: {exc})") from None
    try:
        address, sock = open_listener(args.port)
    except AddressError as exc:
        raise UserError(f"--port {exc}") from None
    say(f"view of the {kind} in {args.folder}: {address.url(sock.getsockname()[1])} "
        "(Ctrl-C ends it)")
    try:
        serve_folder(sock, app)
    except KeyboardInterrupt:
        say("view: stopped")
    return EXIT_OK
