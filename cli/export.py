"""``gimbal export SCENARIO --out DIR``: the scenario as an SSP 1.0 archive
(cosim/ssp_export.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cli.main import UserError, check_output_dir, say
from cosim.errors import ScenarioError
from cosim.scenario import load_scenario
from cosim.ssp_export import ExportError, export_ssp


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "export", help="export a scenario as an SSP 1.0 archive for other co-simulation "
                       "engines (libcosim, Ecos, ...)",
        description="Write DIR/<scenario name>.ssp, an SSP 1.0 archive for other "
                    "co-simulation engines (docs/fmu_hosts.md shows how to run it in "
                    "libcosim and Ecos): SystemStructure.ssd (components, connections, "
                    "DefaultExperiment with the step as an OSP annotation), the FMUs under "
                    "resources/ and the parameter values as one parameter set named after "
                    "the scenario (resources/*.ssv). A controller's tuning_file is exported "
                    "as the gains it holds. Refused, exit code 2, naming the key: a "
                    "multi-rate component, a [log] table, and any other *_file parameter (a "
                    "path on this machine that the FMU opens at run time, such as a plant's "
                    "parameter_file).")
    parser.add_argument("scenario", type=Path, metavar="SCENARIO", help="scenario file (TOML)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="output directory")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="COMPONENT.VARIABLE=VALUE",
                        help="set a parameter or input start value (repeatable)")
    parser.add_argument("--hardware", metavar="URL", default=None,
                        help="export the scenario with its [hardware] components replaced by "
                             "the hardware FMU talking to this pyserial URL (its 'port' "
                             "parameter; the port is not opened here)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    check_output_dir(args.out)
    try:
        scenario = load_scenario(args.scenario, args.overrides, hardware=args.hardware)
    except ScenarioError as exc:
        raise UserError(f"{len(exc.problems)} problem(s) in the scenario:\n  " +
                        "\n  ".join(exc.problems)) from None
    try:
        exported = export_ssp(scenario, args.out)
    except ExportError as exc:
        raise UserError(f"{args.scenario}: cannot export as SSP, {len(exc.problems)} "
                        "problem(s):\n  " + "\n  ".join(exc.problems)) from None
    fmus = [m for m in exported.members if m.endswith(".fmu")]
    say(f"exported {scenario.name}: {len(scenario.components)} components, "
        f"{len(scenario.connections)} connections, {len(fmus)} FMU(s), parameter set "
        f"{exported.parameter_set!r}, {scenario.start_time:g} to {scenario.stop_time:g} s "
        f"in steps of {scenario.step:g} s")
    for note in exported.notes:
        say(f"  {note}")
    say(f"wrote {exported.path}")
    return 0
