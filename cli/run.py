"""``gimbal run SCENARIO [--out DIR]``: run a scenario headless."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cli.main import EXIT_FAILED, EXIT_OK, UserError
from cosim.master import run as run_scenario
from cosim.report import write_outputs
from cosim.scenario import ScenarioError, load_scenario

PROGRESS_AFTER_S = 2.0  # show progress only for runs longer than this


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "run", help="run a scenario file headless (results.csv, metrics.json, plots)",
        description="Run a scenario (docs/scenarios.md) with fmpy and write DIR/results.csv, "
                    "DIR/metrics.json and one PNG per gimbal. Exit code 0 when every "
                    "criterion passes, 1 when one fails or the run stops early, 2 for bad "
                    "input.")
    parser.add_argument("scenario", type=Path, help="scenario file (TOML)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output directory (default: out/<scenario name>)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="COMPONENT.VARIABLE=VALUE",
                        help="set a parameter or input start value (repeatable), e.g. "
                             "--set steps.amplitude=0.4")
    parser.set_defaults(run=run)


class TerminalProgress:
    """Progress on standard error for runs that take more than a few seconds."""

    def __init__(self, stream=sys.stderr):
        self.stream = stream
        self.enabled = stream.isatty()
        self.shown = False
        self.started = time.perf_counter()

    def __call__(self, n: int, steps: int, wall: float) -> None:
        if not self.enabled or time.perf_counter() - self.started < PROGRESS_AFTER_S:
            return
        fraction = n / steps if steps else 1.0
        eta = wall * (1 - fraction) / fraction if fraction > 0 else float("nan")
        self.stream.write(f"\r  step {n}/{steps} ({fraction:5.1%}), {wall:6.1f} s elapsed, "
                          f"~{eta:5.1f} s to go ")
        self.stream.flush()
        self.shown = True

    def finish(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    try:
        scenario = load_scenario(args.scenario, args.overrides)
    except ScenarioError as exc:
        raise UserError(f"{len(exc.problems)} problem(s) in the scenario:\n  " +
                        "\n  ".join(exc.problems)) from None
    out = args.out or Path("out") / scenario.name
    print(f"running {scenario.name}: {len(scenario.components)} FMUs, {scenario.steps} steps "
          f"of {scenario.step:g} s", flush=True)
    progress = TerminalProgress()
    result = run_scenario(scenario, progress=progress)
    progress.finish()
    metrics, paths = write_outputs(result, out)
    report(metrics)
    for path in paths:
        print(f"wrote {path}")
    return EXIT_OK if metrics["passed"] else EXIT_FAILED


def report(metrics: dict) -> None:
    """Print the outcome: stop reason, max mRMS per gimbal, criteria, speed."""
    if metrics["status"] != "completed":
        print(f"RUN STOPPED after {metrics['steps_completed']} of {metrics['steps_planned']} "
              f"steps: {metrics['error']}", file=sys.stderr)
    for gimbal, value in metrics["max_mrms"].items():
        text = "n/a" if value is None else f"{value * 1e3:.3f} mrad"
        print(f"  max mRMS {gimbal}: {text}")
    for c in metrics["criteria"]:
        value = "n/a" if c["value"] is None else f"{c['value']:.6g}"
        print(f"  {'PASS' if c['pass'] else 'FAIL'}  {c['criterion']}  (value {value})")
    rtf = metrics["real_time_factor"]
    print(f"  simulation loop {metrics['wall_time_s']:.3f} s"
          + (f", {rtf:.1f}x real time" if rtf else ""))
