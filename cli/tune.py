"""``gimbal tune``: a controller's gains tuned on the (calibrated) non-linear model for the
worst-case max mRMS (4.3) on the flare set point (analysis/tuning.py)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.main import UserError, check_output_dir, say


def add_parser(subparsers) -> None:
    from analysis.tuning import DEFAULT_BUDGET
    from controllers import STRATEGIES
    from controllers.tuning_file import PREVIEW_LEAD
    from models import AXES

    parser = subparsers.add_parser(
        "tune", help="tune a controller on the (calibrated) model: worst-case max mRMS",
        description="Tune the gains of one gimbal's controller on the non-linear model (the "
                    "thesis's, or a calibrated parameter file) to minimise the worst-case "
                    "max mRMS (4.3) on the flare set point, over the project master's timing, "
                    "one extra sample of delay (Jacobi hosts), the hardware FMU's sample lead "
                    "with and without late steps, and +-10 % on J, B and the friction torques "
                    "(or the 95 % parameter_intervals of the calibration's report.json beside "
                    "the file), below the drive's voltage and current limits. "
                    "Writes tuning.toml (a controller FMU's tuning_file), tuning.json, "
                    "tuning.png and report.md (docs/tuning.md; make tune regenerates the "
                    "shipped tunings in controllers/data/tuned/).")
    parser.add_argument("--axis", required=True, choices=AXES, help="which gimbal")
    parser.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="output directory")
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
    parser.add_argument("--lead", type=float, default=PREVIEW_LEAD, metavar="SECONDS",
                        help="the set point's preview the controller will run with (the "
                             "FlareSetpoint FMU's lead parameter; default "
                             f"{PREVIEW_LEAD:g} s, one sample: the demo's)")
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help="seed of the differential evolution (default 0): the same seed "
                             "gives the same gains")
    parser.add_argument("--generations", type=int, default=DEFAULT_BUDGET.maxiter, metavar="N",
                        help="generations of the differential evolution (default "
                             f"{DEFAULT_BUDGET.maxiter}); fewer: faster, less tuned")
    parser.add_argument("--polish-sweeps", type=int, default=DEFAULT_BUDGET.polish_sweeps,
                        metavar="N",
                        help="sweeps of the final compass search over every case (default "
                             f"{DEFAULT_BUDGET.polish_sweeps}; 0: none)")
    parser.add_argument("--rounds", type=int, default=DEFAULT_BUDGET.rounds, metavar="N",
                        help="active-set rounds after it: the worst plant corners join the "
                             f"objective and Nelder-Mead refines (default {DEFAULT_BUDGET.rounds};"
                             " 0: the nominal plant only, the corners are only reported)")
    parser.set_defaults(run=run)


def _plant_parameters(path: Path | None, axis: str):
    """(the parameter set, its description, the calibration intervals or None)."""
    from analysis.tuning_setup import PlantFileError, plant_parameters

    try:
        return plant_parameters(path, axis)
    except PlantFileError as exc:
        raise UserError(f"--plant-parameters {exc}") from None


def _setpoint(text: str):
    from analysis.tuning_setup import THESIS_SETPOINT
    from models.flare import FlareSetpoint
    from models.params import ParameterFileError, load

    if text == "thesis":
        return FlareSetpoint(), THESIS_SETPOINT
    try:
        return FlareSetpoint(params=load(text)), text
    except (ParameterFileError, ValueError, KeyError) as exc:
        raise UserError(f"--setpoint {text}: {exc} (expected thesis or a flare parameter "
                        "file in the format of models/data/flare.toml)") from None


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from analysis.tuning import DEFAULT_BUDGET, Problem, tune
    from analysis.tuning_setup import provenance

    check_output_dir(args.out)
    if args.seed < 0:
        raise UserError(f"--seed {args.seed}: expected a seed >= 0")
    if args.generations < 1:
        raise UserError(f"--generations {args.generations}: expected at least 1")
    if args.rounds < 0:
        raise UserError(f"--rounds {args.rounds}: expected 0 or more")
    if args.polish_sweeps < 0:
        raise UserError(f"--polish-sweeps {args.polish_sweeps}: expected 0 or more")
    if not 0.0 <= args.lead < 1.0:
        raise UserError(f"--lead {args.lead:g}: expected a preview of 0 s or more, under 1 s")
    params, plant_text, intervals = _plant_parameters(args.plant_parameters, args.axis)
    flare, setpoint_text = _setpoint(args.setpoint)
    problem = Problem(args.axis, params, args.strategy, flare, intervals, lead=args.lead)
    budget = dataclasses.replace(DEFAULT_BUDGET, maxiter=args.generations, rounds=args.rounds,
                                 polish_sweeps=args.polish_sweeps)
    result = tune(problem, seed=args.seed, budget=budget,
                  progress=lambda line: print(line, file=sys.stderr, flush=True))
    written_provenance = provenance(plant_text, intervals, args.seed, setpoint_text,
                                    lead=args.lead)
    from analysis.tuning_report import infeasible_cases, write_outputs

    written = write_outputs(result, problem, args.out, written_provenance, budget)
    say(f"{args.axis} gimbal, {args.strategy} controller: max mRMS "
        f"{result.max_mrms * 1e3:.3f} mrad (thesis tuning {result.baseline_max_mrms * 1e3:.3f})"
        f", delayed {result.max_mrms_delayed * 1e3:.3f}, worst {result.max_mrms_worst * 1e3:.3f}"
        f" mrad in {result.seconds:.0f} s")
    if not result.feasible:
        say(f"warning: {infeasible_cases(result)}; see report.md")
    for path in written:
        say(f"wrote {path}")
    return 0
