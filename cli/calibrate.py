"""``gimbal calibrate``: close the loop on measured data (docs/calibration.md).

Reads measured runs (CSV ``time,voltage,position,rate,current``), splits them into
estimation and held-out validation runs, fits the declared base model, analyses the
residual against every candidate effect, adds the one that explains it when it is
significant, and writes ``report.json``, ``report.md``, the calibrated parameter file and
figures into ``--out``. Progress goes to stderr; bad input ends with exit code 2 and a
message naming the file and line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from calibration.data import DataError
from cli.main import UserError, check_output_dir
from models import AXES
from models.params import ParameterFileError, load_builtin, load_for_axis


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``calibrate`` on the ``gimbal`` command line."""
    parser = subparsers.add_parser(
        "calibrate",
        help="fit the gimbal model to measured runs and find the effect it lacks",
        description="Calibrate a gimbal model on measured step-test or trajectory runs (CSV "
                    "time,voltage,position,rate,current): fit the base model on estimation "
                    "runs, test every candidate effect against the residual, add the one "
                    "that is significant on the held-out runs, and write report.json, "
                    "report.md, calibrated.toml and PNG figures (docs/calibration.md). "
                    "build.py --calibrated DIR/calibrated.toml bakes the result into a "
                    "plant FMU (pythonfmu and standalone C); any pythonfmu plant FMU loads "
                    "it as parameter_file.")
    parser.add_argument("--axis", required=True, choices=AXES, help="which gimbal the runs are of")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="directory for the report and the calibrated parameter file")
    parser.add_argument("--validate", action="append", metavar="FILE", default=None,
                        help="hold out this run for validation (repeatable; default: every "
                             "third run by amplitude)")
    parser.add_argument("--parameters", type=Path, metavar="FILE",
                        help="parameter file to start from (default: the thesis values of "
                             "the axis); its travel, stops and K are kept")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--verbose", action="store_true",
                        help="also report every optimiser iteration")
    parser.add_argument("files", nargs="+", metavar="FILE", help="measured runs (CSV)")
    parser.set_defaults(run=run)
    return parser


def _start_parameters(args: argparse.Namespace):
    if args.parameters is None:
        return load_builtin(args.axis)
    try:
        return load_for_axis(args.parameters, args.axis)
    except ParameterFileError as exc:
        raise UserError(f"{exc} (--axis)") from None


def _progress(args: argparse.Namespace):
    if args.quiet:
        return None
    return lambda line: print(line, file=sys.stderr, flush=True)


def _fit(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def run(args: argparse.Namespace) -> int:
    from calibration.report import REPORT_JSON, REPORT_MD
    from calibration.session import calibrate_files

    params = _start_parameters(args)
    check_output_dir(args.out)
    try:
        report = calibrate_files(args.axis, args.files, args.out, params, args.validate,
                                 progress=_progress(args), plots=not args.no_plots,
                                 iterations=args.verbose)
    except DataError as exc:
        raise UserError("measured data refused:\n  " + "\n  ".join(exc.problems)) from None
    except OSError as exc:
        raise UserError(f"{args.out}: cannot write the report: {exc}") from None
    for warning in report["warnings"]:
        print(f"gimbal: warning: {warning}", file=sys.stderr)
    print(f"{report['verdict']}; fit % (3.9) on the validation runs "
          f"{_fit(report['fit_before'])} -> {_fit(report['fit_after'])} (starting model "
          f"{_fit(report['fit_start'])}); {report['structure']['message']}")
    print(f"report: {args.out / REPORT_MD}, {args.out / REPORT_JSON}")
    return 0
