"""``gimbal results``: the thesis results tables recomputed, with plots."""

from __future__ import annotations

import argparse
from pathlib import Path

from analysis.results import compute_cases, plain_table, write_results
from cli.main import check_output_dir, say


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "results", help="every thesis controller on every model: max mRMS table and plots",
        description="Simulate every controller on every model of each gimbal on the thesis "
                    "flare set point, directly in Python (no FMUs), print the maximum-mRMS "
                    "table beside the thesis figures and write results.md, results.json and "
                    "one PNG per gimbal (make results writes docs/results.md).")
    parser.add_argument("--out", type=Path, default=Path("docs"), metavar="DIR",
                        help="directory for results.md, results.json and the PNGs "
                             "(default: docs)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    check_output_dir(args.out)

    def progress(case):
        say(f"  {case.axis:5s} {case.strategy:15s} on {case.model:10s} "
            f"max mRMS {case.max_mrms * 1e3:8.2f} mrad")

    say("simulating 18 closed loops (3 controllers x 3 models x 2 gimbals)...")
    cases = compute_cases(progress)
    written = write_results(cases, args.out)  # first: a closed stdout must not lose them
    say()
    say(plain_table(cases))
    for path in written:
        say(f"wrote {path}")
    return 0
