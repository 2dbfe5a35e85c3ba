"""``gimbal loop [--out DIR]``: the whole calibration loop on the (virtual) rig.

Step tests against the virtual gimbal, calibration on their logs, model-in-the-loop reruns
of the step tests and of the flare scenario with the thesis and the calibrated plant, and
the model-versus-device error before and after (orchestration/loop.py,
docs/calibration.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.main import UserError, check_output_dir


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "loop", help="close the loop on the virtual rig: step tests, calibration, reruns",
        description="Run each gimbal's step-test scenario against the virtual gimbal "
                    "(gimbals with stick-slip friction and effects the models lack), "
                    "calibrate both on the logs, rerun the step tests and the flare scenario "
                    "model-in-the-loop with the calibrated plants, and report the "
                    "model-versus-device error before and after.")
    parser.add_argument("--out", type=Path, default=Path("out") / "loop", metavar="DIR",
                        help="output directory (default: out/loop)")
    parser.add_argument("--rig", type=Path, default=None, metavar="FILE",
                        help="device settings of the virtual rig (default: "
                             "orchestration/rig/device.toml)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from calibration.data import DataError
    from cosim.scenario import ScenarioError
    from hardware.device_config import DeviceConfigError, load_device_config
    from orchestration.emulator_process import EmulatorError
    from orchestration.loop import LoopError, LoopSettings, run_loop, summary

    # a relative --rig is the user's, relative to where they are (the emulator process
    # that reads it runs elsewhere)
    settings = LoopSettings() if args.rig is None else LoopSettings(rig=args.rig.resolve())
    if not settings.rig.is_file():
        raise UserError(f"--rig {args.rig}: no such device settings file")
    try:  # checked before anything runs: the emulator would only fail at its start
        load_device_config(settings.rig)
    except DeviceConfigError as exc:
        raise UserError(f"--rig: {exc}") from None
    check_output_dir(args.out)
    say = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    try:
        result = run_loop(args.out, settings, say)
    except (EmulatorError, LoopError, DataError, ScenarioError) as exc:
        print(f"gimbal loop: {exc}", file=sys.stderr)
        return 1
    s = summary(result)
    for entry in s["axes"].values():
        print(entry["verdict"])
        for key, label in (("step_tests_validation", "held-out step tests"),
                           ("flare", "flare scenario")):
            before, after = (1e6 * entry[key][m]["position_rms"]
                             for m in ("thesis", "calibrated"))
            print(f"  {label}: model-vs-device position RMS {before:.1f} µrad (thesis model) "
                  f"-> {after:.1f} µrad (calibrated)")
    print(f"report: {args.out / 'loop.md'}")
    return 0
