"""``gimbal``: the command line of the flare motion simulator's FMU set.

Each subcommand lives in its own module with ``add_parser(subparsers)`` and ``run(args)``;
user errors raise :class:`UserError` and end with a one-line message and exit code 2, never a
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# one module per subcommand; each registers its own name
SUBCOMMANDS = (
    "cli.analyze",
    "cli.calibrate",
    "cli.docs",
    "cli.emulate",
    "cli.loop",
    "cli.results",
    "cli.run",
)

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class UserError(Exception):
    """Bad input from the user: printed as ``gimbal: error: <message>``, exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gimbal",
        description="Flare motion simulator: thesis models, controllers and FMU co-simulation.")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS:
        importlib.import_module(module).add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console command; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.run(args)
    except UserError as exc:
        print(f"gimbal: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("gimbal: interrupted", file=sys.stderr)
        return 130
    return EXIT_OK if code is None else int(code)


if __name__ == "__main__":
    sys.exit(main())
