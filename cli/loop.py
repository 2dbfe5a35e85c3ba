"""``gimbal loop [--out DIR]``: the whole calibration loop on the (virtual) rig.

Step tests against the virtual gimbal, calibration on their logs, model-in-the-loop reruns
of the step tests and of the flare scenario with the thesis and the calibrated plant, and
the model-versus-device error before and after; then the final controllers tuned on the
calibrated models, and the flare's max mRMS of the thesis tuning and the tuned controllers
on the rig and on the models (orchestration/loop.py, docs/calibration.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.main import UserError, check_output_dir


def add_parser(subparsers) -> None:
    from analysis.tuning import DEFAULT_BUDGET

    parser = subparsers.add_parser(
        "loop", help="close the loop on the virtual rig: step tests, calibration, reruns, "
                     "tuning",
        description="Run each gimbal's step-test scenario against the virtual gimbal "
                    "(gimbals with stick-slip friction and effects the models lack), "
                    "calibrate both on the logs, rerun the step tests and the flare scenario "
                    "model-in-the-loop with the calibrated plants, and report the "
                    "model-versus-device error before and after; then tune both final "
                    "controllers on the calibrated models (as gimbal tune), run the flare "
                    "scenario with the tuned controllers on the rig and on the models, and "
                    "report its max mRMS, thesis tuning versus tuned (docs/calibration.md; "
                    "make loop).")
    parser.add_argument("--out", type=Path, default=Path("out") / "loop", metavar="DIR",
                        help="output directory (default: out/loop)")
    parser.add_argument("--rig", type=Path, default=None, metavar="FILE",
                        help="device settings of the virtual rig (default: "
                             "orchestration/rig/device.toml)")
    parser.add_argument("--tune-generations", type=int, default=DEFAULT_BUDGET.maxiter,
                        metavar="N",
                        help="generations of each tuning's differential evolution (default "
                             f"{DEFAULT_BUDGET.maxiter}, as gimbal tune); fewer: faster, less "
                             "tuned")
    parser.add_argument("--tune-rounds", type=int, default=DEFAULT_BUDGET.rounds, metavar="N",
                        help="active-set rounds of each tuning (default "
                             f"{DEFAULT_BUDGET.rounds}, as gimbal tune; 0: the nominal plant "
                             "only)")
    parser.add_argument("--tune-polish-sweeps", type=int, default=DEFAULT_BUDGET.polish_sweeps,
                        metavar="N",
                        help="sweeps of each tuning's final compass search (default "
                             f"{DEFAULT_BUDGET.polish_sweeps}, as gimbal tune; 0: none)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from analysis.tuning import DEFAULT_BUDGET
    from calibration.data import DataError
    from cosim.scenario import ScenarioError
    from hardware.device_config import DeviceConfigError, load_device_config
    from orchestration.emulator_process import EmulatorError
    from orchestration.loop import LoopError, LoopSettings, run_loop, summary

    if args.tune_generations < 1:
        raise UserError(f"--tune-generations {args.tune_generations}: expected at least 1")
    if args.tune_rounds < 0:
        raise UserError(f"--tune-rounds {args.tune_rounds}: expected 0 or more")
    if args.tune_polish_sweeps < 0:
        raise UserError(f"--tune-polish-sweeps {args.tune_polish_sweeps}: expected 0 or more")
    budget = dataclasses.replace(DEFAULT_BUDGET, maxiter=args.tune_generations,
                                 rounds=args.tune_rounds,
                                 polish_sweeps=args.tune_polish_sweeps)
    # a relative --rig is the user's, relative to where they are (the emulator process
    # that reads it runs elsewhere)
    settings = LoopSettings(tuning_budget=budget) if args.rig is None else \
        LoopSettings(rig=args.rig.resolve(), tuning_budget=budget)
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
    for axis, entry in s["tuning"].items():
        table = {k: {w: 1e3 * v for w, v in runs.items()}
                 for k, runs in entry["flare_max_mrms"].items()}
        thesis, tuned = table["thesis_tuning"], table["tuned"]
        print(f"{axis} flare max mRMS: thesis tuning {thesis['rig']:.3f} mrad (rig) / "
              f"{thesis['model']:.3f} (model) -> tuned {tuned['rig']:.3f} (rig) / "
              f"{tuned['model']:.3f} (model)")
    print(f"report: {args.out / 'loop.md'}")
    return 0
