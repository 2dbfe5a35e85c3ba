"""``gimbal``: the command line of the flare motion simulator's FMU set.

Each subcommand lives in its own module with ``add_parser(subparsers)`` and ``run(args)``;
user errors raise :class:`UserError` and end with a one-line message and exit code 2, never a
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path

# one module per subcommand; each registers its own name
SUBCOMMANDS = (
    "cli.analyze",
    "cli.calibrate",
    "cli.docs",
    "cli.emulate",
    "cli.export",
    "cli.loop",
    "cli.results",
    "cli.run",
    "cli.suite",
    "cli.sweep",
    "cli.tune",
    "cli.view",
)

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for Ctrl-C


class UserError(Exception):
    """Bad input from the user: printed as ``gimbal: error: <message>``, exit code 2."""


def check_output_dir(path: Path, option: str = "--out") -> None:
    """Raise :class:`UserError` unless ``path`` is a directory that can be written into, or
    can be created (its nearest existing parent is a writable directory). Called before the
    long work, so that bad input loses no results.

    Parameters
    ----------
    path : Path
        The output directory.
    option : str
        The command-line option that gave it, for the message.
    """
    expected = "expected a directory to write into, or a path where one can be created"
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} {path}: is a file, not a directory ({expected})")
    probe = path
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        raise UserError(f"{option} {path}: {probe} is a file, so the directory cannot be "
                        f"created ({expected})")
    if not os.access(probe, os.W_OK | os.X_OK):
        what = "is not writable" if probe == path else \
            f"cannot be created: {probe} is not writable"
        raise UserError(f"{option} {path}: {what} ({expected})")


def _stdout_gone() -> None:
    """The reader of standard output went away (``| head``): send the rest to /dev/null so
    that neither later prints nor the interpreter's final flush raise (the Python docs'
    recipe for SIGPIPE)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def say(text: str = "") -> None:
    """Print a line and flush; a closed pipe silences the rest instead of stopping the
    command (``gimbal results | head -1`` still writes its files)."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        _stdout_gone()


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
    code = None
    try:
        code = args.run(args)
        sys.stdout.flush()
    except UserError as exc:
        print(f"gimbal: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("gimbal: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _stdout_gone()  # the reader went away: quietly
        return EXIT_FAILED if code is None else int(code)
    return EXIT_OK if code is None else int(code)


if __name__ == "__main__":
    # `python -m cli.main`: run the imported module's main, whose UserError is the one the
    # subcommands raise (this file as __main__ is a second module with a second class)
    from cli.main import main as _main

    sys.exit(_main())
