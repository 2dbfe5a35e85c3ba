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

# one module per subcommand; each registers its own name (in this order in --help and in
# the generated README.md and docs/cli.md: cli/reference.py)
SUBCOMMANDS = (
    "cli.run",
    "cli.suite",
    "cli.sweep",
    "cli.export",
    "cli.results",
    "cli.analyze",
    "cli.emulate",
    "cli.calibrate",
    "cli.loop",
    "cli.tune",
    "cli.view",
    "cli.docs",
)
#: the installed distribution, whose metadata (pyproject.toml) gives ``gimbal --version``
DISTRIBUTION = "gimbal-hils"

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT, what a shell reports for Ctrl-C


class UserError(Exception):
    """Bad input from the user: printed as ``gimbal: error: <message>``, exit code 2."""


def exit_code_of(exc: BaseException) -> int | None:
    """The exit code of an exception of the project that no subcommand caught: 2 for bad
    input (a parameter, tuning, plant, data or scenario file, a device configuration, an
    address or folder of the monitor), 1 for a failure (the root of each package's
    exceptions: hardware, co-simulation, FMUs, firmware build, orchestration), None for
    any other (a bug: its traceback is shown). Imported here, not at start-up: only a
    failing command pays for it."""
    from analysis.tuning_setup import PlantFileError
    from calibration.data import DataError
    from controllers.tuning_file import TuningFileError
    from cosim.errors import CosimError, ScenarioError
    from firmware.build import FirmwareBuildError
    from fmus.errors import FmuError
    from hardware.device_config import DeviceConfigError
    from hardware.errors import HardwareError
    from models.errors import ModelsError
    from models.params import ParameterFileError
    from monitor.errors import MonitorError
    from orchestration.errors import OrchestrationError

    bad_input = (ParameterFileError, TuningFileError, PlantFileError, DataError, ScenarioError,
                 DeviceConfigError, MonitorError)
    failures = (HardwareError, CosimError, FmuError, FirmwareBuildError, OrchestrationError,
                ModelsError)
    if isinstance(exc, bad_input):
        return EXIT_USAGE
    if isinstance(exc, failures):
        return EXIT_FAILED
    return None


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


def version() -> str:
    """The version of the installed project (its package metadata, from pyproject.toml)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed(DISTRIBUTION)
    except PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown (not installed: pip install -e .)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gimbal",
        description="Flare motion simulator: thesis models, controllers and FMU co-simulation.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}",
                        help="print the version (the installed package's metadata) and exit")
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
    except Exception as exc:
        failed = exit_code_of(exc)
        if failed is None:
            raise
        print(f"gimbal: error: {exc}", file=sys.stderr)
        return failed
    return EXIT_OK if code is None else int(code)


if __name__ == "__main__":
    # `python -m cli.main`: run the imported module's main, whose UserError is the one the
    # subcommands raise (this file as __main__ is a second module with a second class)
    from cli.main import main as _main

    sys.exit(_main())
