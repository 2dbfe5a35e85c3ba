"""``gimbal emulate [--config FILE] [--clock realtime|lockstep] [--listen pty|tcp] [--port N]
[--initial-position AXIS=RAD] [--firmware PORT]``:
run the virtual gimbal device (hardware/device.py) behind a pseudo-terminal or a TCP port,
or with ``--firmware PORT`` the gimbal firmware in C (firmware/, docs/firmware.md): its posix
build, or an emulated board in QEMU (orchestration/firmware_process.py).

The first line on standard output is the device path (``/dev/pts/N``) or URL
(``socket://127.0.0.1:PORT``) to give the hardware FMU; the device's events follow on
standard error. SIGTERM or Ctrl-C stop it (exit code 0), the firmware's process with it.

Also runnable as ``python -m cli.emulate`` (same options).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from cli.main import EXIT_USAGE, UserError
from firmware.ports import RUNNABLE
from hardware.device_config import (
    CLOCKS,
    DeviceConfig,
    DeviceConfigError,
    gimbal_parameters,
    load_device_config,
)
from hardware.emulator import LISTEN_MODES, EmulatorLinkError, run_emulator
from models import AXES
from orchestration.firmware_process import FirmwareError, FirmwareProcess


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "emulate", help="run the virtual gimbal device on a pseudo-terminal or TCP port",
        description="Emulate the gimbal microprocessor (docs/protocol.md) with the non-linear "
                    "plants behind it, the virtual gimbal of docs/hardware.md. Prints the "
                    "device path or socket:// URL as the first line of standard output, "
                    "then runs until SIGTERM or Ctrl-C; events go to standard error. With "
                    "--firmware PORT it runs the gimbal firmware in C instead: on the PC "
                    "(posix), or on an emulated Cortex-M3 (mps2-an385) or STM32F405 "
                    "(netduinoplus2) in QEMU (make firmware builds it; docs/firmware.md).")
    add_arguments(parser)
    parser.set_defaults(run=run)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``gimbal emulate``."""
    parser.add_argument("--config", type=Path, default=None, metavar="FILE",
                        help="device settings (TOML: [device], [gimbals.inner], "
                             "[gimbals.outer], [faults]); default: built-in settings")
    parser.add_argument("--clock", choices=CLOCKS, default=None,
                        help="realtime: physics on the wall clock; lockstep: one period per "
                             "SETPOINT (overrides the settings file)")
    parser.add_argument("--listen", choices=LISTEN_MODES, default=None,
                        help="pty: a pseudo-terminal (default); tcp: a server on 127.0.0.1 "
                             "(the default of the emulated boards, which serve TCP only)")
    parser.add_argument("--port", type=int, default=None, metavar="N",
                        help="TCP port for --listen tcp (default: any free port)")
    parser.add_argument("--initial-position", action="append", default=[],
                        metavar="AXIS=RAD",
                        help="where gimbal AXIS rests at power-up (overrides the settings "
                             "file; repeatable), e.g. outer=1.855")
    parser.add_argument("--firmware", metavar="PORT", default=None,
                        help="run the gimbal firmware in C instead of the virtual gimbal: "
                             f"{', '.join(RUNNABLE)} (docs/firmware.md; make firmware builds "
                             "it)")


def settings(args: argparse.Namespace) -> DeviceConfig:
    """The device settings from the options; raises UserError."""
    try:
        config = DeviceConfig() if args.config is None else load_device_config(args.config)
        if args.clock is not None:
            config = dataclasses.replace(config, clock=args.clock)
        starts = initial_positions(args.initial_position)
        if starts:
            config = dataclasses.replace(config, **{
                axis: dataclasses.replace(getattr(config, axis), initial_position=value)
                for axis, value in starts.items()})
            gimbal_parameters(config)  # checks the positions against the travel
    except DeviceConfigError as exc:
        raise UserError(str(exc)) from None
    return config


def initial_positions(items: Sequence[str]) -> dict[str, float]:
    """``{axis: rad}`` from ``AXIS=RAD`` texts; raises UserError naming the bad one."""
    out = {}
    for item in items:
        axis, _, value = item.partition("=")
        try:
            position = float(value)
        except ValueError:
            position = math.nan
        if axis not in AXES or not math.isfinite(position):
            raise UserError(f"--initial-position {item!r}: expected AXIS=RAD with AXIS one "
                            f"of {', '.join(AXES)} and a finite position in rad")
        out[axis] = position
    return out


def run(args: argparse.Namespace) -> int:
    if args.firmware is not None:
        return run_firmware(args)
    args.listen = args.listen or "pty"
    if args.port is not None and args.listen != "tcp":
        raise UserError("--port applies to --listen tcp only")
    port = 0 if args.port is None else args.port
    if not 0 <= port <= 65535:
        raise UserError(f"--port {port} is not a TCP port (0 to 65535)")
    config = settings(args)
    try:
        return run_emulator(config, listen=args.listen, port=port)
    except (DeviceConfigError, EmulatorLinkError) as exc:
        raise UserError(str(exc)) from None


def run_firmware(args: argparse.Namespace) -> int:
    """``--firmware PORT``: start it, print where it is, wait for SIGTERM or Ctrl-C, stop it
    (exit 0); 1 when it ends by itself."""
    for option, value in (("--config", args.config), ("--clock", args.clock)):
        if value is not None:
            raise UserError(f"{option} applies to the virtual gimbal, not to --firmware "
                            f"{args.firmware}")
    settings(args)   # the start positions checked as for the virtual gimbal (the travel)
    try:
        device = FirmwareProcess(args.firmware, args.listen, args.port, args.initial_position)
        try:
            device.start()
            print(device.url, flush=True)
            stopped = _wait_for_a_stop(device)
        finally:
            device.stop()
    except FirmwareError as exc:
        raise UserError(str(exc)) from None
    if not stopped:
        print(f"gimbal emulate: the {args.firmware} firmware ended by itself (exit code "
              f"{device.process.returncode})", file=sys.stderr)
        return 1
    return 0


def _wait_for_a_stop(device: FirmwareProcess) -> bool:
    """Wait until SIGINT or SIGTERM (True) or until the firmware ends (False). The signals
    are blocked and taken with sigtimedwait, so that one cannot interrupt the stop."""
    signals = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, signals)
    try:
        while device.alive():
            if signal.sigtimedwait(signals, 0.2) is not None:
                return True
        return False
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m cli.emulate``: the subcommand on its own; returns the exit code."""
    parser = argparse.ArgumentParser(prog="gimbal emulate",
                                     description="Run the virtual gimbal device.")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except UserError as exc:
        print(f"gimbal: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # before the emulator's own handler is installed
        print("gimbal: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
