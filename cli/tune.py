"""``gimbal tune``: a controller's gains tuned on the (calibrated) non-linear model for the
worst-case max mRMS (4.3) on the flare set point (controllers/tuning.py)."""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

from cli.main import UserError, check_output_dir, say

#: the figure of the objective, for the tuning file's provenance
OBJECTIVE = ("worst-case max mRMS (4.3) on the flare set point over the timings {timings} "
             "and the plant corners of J, B and the friction torques ({variation}); "
             "infeasible: |u| reaching {limit:g} V or an end stop touched")


def add_parser(subparsers) -> None:
    from controllers import STRATEGIES
    from controllers.tuning import DEFAULT_BUDGET
    from models import AXES

    parser = subparsers.add_parser(
        "tune", help="tune a controller on the (calibrated) model: worst-case max mRMS",
        description="Tune the gains of one gimbal's controller on the non-linear model (the "
                    "thesis's, or a calibrated parameter file) to minimise the worst-case "
                    "max mRMS (4.3) on the flare set point, over the project master's timing, "
                    "one extra sample of delay (Jacobi hosts), the hardware FMU's sample lead "
                    "and +-10 %% on J, B and the friction torques (or the 95 %% "
                    "parameter_intervals of the calibration's report.json beside the file). "
                    "Writes tuning.toml (a tuning_file for the controller FMUs), tuning.json, "
                    "tuning.png and report.md.")
    parser.add_argument("--axis", required=True, choices=AXES, help="which gimbal")
    parser.add_argument("--out", required=True, type=Path, help="output directory")
    parser.add_argument("--plant-parameters", type=Path, default=None, metavar="FILE",
                        help="a parameter file of the gimbal (e.g. calibrated.toml from gimbal "
                             "calibrate; a report.json beside it gives the variation ranges); "
                             "default: the thesis's models/data/<axis>.toml")
    parser.add_argument("--strategy", choices=STRATEGIES, default="final",
                        help="controller to tune (default: final, the thesis's final "
                             "feed-forward + PD controller)")
    parser.add_argument("--setpoint", default="thesis", metavar="thesis|FILE",
                        help="the set point: thesis (2.9)/(2.10), or a flare parameter file "
                             "in the format of models/data/flare.toml (default: thesis)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the differential evolution (default 0): the same seed "
                             "gives the same gains")
    parser.add_argument("--generations", type=int, default=DEFAULT_BUDGET.maxiter,
                        help="generations of the differential evolution (default "
                             f"{DEFAULT_BUDGET.maxiter}); fewer: faster, less tuned")
    parser.add_argument("--rounds", type=int, default=DEFAULT_BUDGET.rounds,
                        help="active-set rounds after it: the worst plant corners join the "
                             f"objective and Nelder-Mead refines (default {DEFAULT_BUDGET.rounds};"
                             " 0: the nominal plant only, the corners are only reported)")
    parser.set_defaults(run=run)


def _plant_parameters(path: Path | None, axis: str):
    """(the parameter set, its description, the calibration intervals or None)."""
    from calibration.report import REPORT_JSON
    from models.nonlinear import NonlinearPlant
    from models.params import ParameterFileError, load_builtin, load_for_axis

    if path is None:
        return load_builtin(axis), f"thesis (models/data/{axis}.toml)", None
    try:
        params = load_for_axis(path, axis)
        NonlinearPlant(params)
    except (ParameterFileError, ValueError, KeyError) as exc:
        raise UserError(f"--plant-parameters {path}: {exc} (expected a parameter file of the "
                        f"{axis} gimbal, e.g. calibrated.toml from gimbal calibrate)") from None
    report = path.parent / REPORT_JSON
    intervals = None
    if report.is_file():
        try:
            data = json.loads(report.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise UserError(f"--plant-parameters {path}: {report} beside it is not readable "
                            f"JSON ({exc})") from None
        if data.get("axis") == axis and isinstance(data.get("parameter_intervals"), dict):
            intervals = data["parameter_intervals"] or None
    return params, str(path), intervals


def _setpoint(text: str):
    from models.flare import FlareSetpoint
    from models.params import ParameterFileError, load

    if text == "thesis":
        return FlareSetpoint(), "thesis (2.9)/(2.10)"
    try:
        return FlareSetpoint(params=load(text)), text
    except (ParameterFileError, ValueError, KeyError) as exc:
        raise UserError(f"--setpoint {text}: {exc} (expected thesis or a flare parameter "
                        "file in the format of models/data/flare.toml)") from None


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from controllers.tuning import DEFAULT_BUDGET, TIMINGS, Problem, tune
    from models.drive import VOLTAGE_LIMIT

    check_output_dir(args.out)
    if args.seed < 0:
        raise UserError(f"--seed {args.seed}: expected a seed >= 0")
    if args.generations < 1:
        raise UserError(f"--generations {args.generations}: expected at least 1")
    if args.rounds < 0:
        raise UserError(f"--rounds {args.rounds}: expected 0 or more")
    params, plant_text, intervals = _plant_parameters(args.plant_parameters, args.axis)
    flare, setpoint_text = _setpoint(args.setpoint)
    problem = Problem(args.axis, params, args.strategy, flare, intervals)
    budget = dataclasses.replace(DEFAULT_BUDGET, maxiter=args.generations, rounds=args.rounds)
    variation = ("the calibration's 95 % parameter_intervals" if intervals else
                 "+-10 %")
    objective = OBJECTIVE.format(timings=", ".join(t.name for t in TIMINGS),
                                 variation=variation, limit=VOLTAGE_LIMIT)
    result = tune(problem, seed=args.seed, budget=budget,
                  progress=lambda line: print(line, file=sys.stderr, flush=True))
    provenance = {"plant_parameters": plant_text, "objective": objective,
                  "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                  "seed": str(args.seed), "setpoint": setpoint_text}
    from analysis.tuning_report import write_outputs

    written = write_outputs(result, problem, args.out, provenance, budget)
    say(f"{args.axis} gimbal, {args.strategy} controller: max mRMS "
        f"{result.max_mrms * 1e3:.3f} mrad (thesis tuning {result.baseline_max_mrms * 1e3:.3f})"
        f", delayed {result.max_mrms_delayed * 1e3:.3f}, worst {result.max_mrms_worst * 1e3:.3f}"
        f" mrad in {result.seconds:.0f} s")
    if not result.feasible:
        bad = [f"{c.timing}/{c.plant}" for c in result.cases if not c.feasible]
        say(f"warning: the tuned gains reach 24 V or an end stop in {len(bad)} of "
            f"{len(result.cases)} cases ({', '.join(bad[:4])}{', ...' if len(bad) > 4 else ''})"
            "; see report.md")
    for path in written:
        say(f"wrote {path}")
    return 0
