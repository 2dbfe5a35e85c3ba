"""``gimbal test PATH... [--out DIR] [--hardware URL] [--junit FILE]``: run a suite of scenario
files (the rig's acceptance tests), one after the other, and report every verdict.

Every file is loaded and checked before the first runs (bad input: exit 2, nothing run).
A scenario that needs the hardware (a ``link_dropout`` fault, an ``event("NAME")``
criterion) is checked as it would run with it and skipped without ``--hardware``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

from cli.main import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK, UserError, check_output_dir, say
from cli.run import (
    DEFAULT_OUT,
    add_hardware_options,
    add_report_options,
    check_hardware_options,
    check_junit,
    execute,
    load,
)
from cosim.events import needs_hardware
from cosim.junit import criterion_message, scenario_suite, skipped_suite, write_junit
from cosim.master import ALGORITHMS

#: the URL a hardware-only scenario is checked with when no --hardware is given (the port
#: is never opened: loading a scenario does not talk to the device)
CHECK_URL = "loop://"


@dataclass
class Entry:
    """One scenario of the suite."""

    path: Path
    scenario: object
    out: Path
    skip: str | None = None  # why it is not run
    metrics: dict | None = None
    interrupted: bool = False


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "test", help="run every scenario of folders and files, with a summary and a JUnit "
                     "report",
        description="Run every scenario file (*.toml) of the folders (recursively, by name) "
                    "and files given, in order, each into DIR/<scenario name>/ as gimbal run "
                    "does, going on past a failing one; then print a summary table. Exit code "
                    "0 when every criterion of every scenario run passes, 1 otherwise, 2 for "
                    "bad input (checked for every file before the first run). Without "
                    "--hardware, a scenario that needs it (a link_dropout fault, an "
                    "event(\"NAME\") criterion) is skipped. scenarios/acceptance/ is an "
                    "example suite (docs/scenarios.md).")
    parser.add_argument("paths", type=Path, nargs="+", metavar="PATH",
                        help="scenario files and folders of them")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help="output directory: each scenario's outputs go into "
                             "DIR/<scenario name>/ (default: out, as gimbal run's default "
                             "out/<scenario name>)")
    parser.add_argument("--junit", type=Path, default=None, metavar="FILE",
                        help="write a JUnit XML report: one testsuite per scenario, one "
                             "testcase per criterion")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="COMPONENT.VARIABLE=VALUE",
                        help="set a parameter or input start value in every scenario "
                             "(repeatable), e.g. --set hardware.watchdog=0.2")
    add_report_options(parser)
    add_hardware_options(parser)
    parser.set_defaults(run=run, algorithm=ALGORITHMS[0])


def scenario_files(paths: list[Path]) -> list[Path]:
    """The scenario files of ``paths`` in order: a file as it is, a folder's ``*.toml``
    files (recursively) sorted by path; each once."""
    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            found = sorted(path.rglob("*.toml"))
            if not found:
                raise UserError(f"{path}: no scenario files (*.toml) in this folder")
            files += found
        elif path.is_file():
            files.append(path)
        else:
            raise UserError(f"{path}: no such file or folder (expected scenario files or "
                            "folders of them)")
    return list(dict.fromkeys(f.resolve() for f in files))


def _read_raw(path: Path) -> dict:
    import tomllib

    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return {}  # the loader reports it


def plan(args: argparse.Namespace) -> list[Entry]:
    """Every scenario loaded and checked; all their problems in one :class:`UserError`."""
    entries, problems = [], []
    names: dict[str, int] = {}
    for path in scenario_files(args.paths):
        skip = None
        hardware = None
        if args.hardware is None:
            reason = needs_hardware(_read_raw(path))
            if reason is not None:
                skip, hardware = f"needs --hardware ({reason})", CHECK_URL
        try:
            scenario = load(path, args, hardware)
        except UserError as exc:
            problems.append(str(exc).split("\n", 1)[-1].strip())
            continue
        count = names.get(scenario.name, 0)
        names[scenario.name] = count + 1
        folder = scenario.name if not count else f"{scenario.name}_{count + 1}"
        entries.append(Entry(path, scenario, args.out / folder, skip))
    if problems:
        lines = [line.strip() for p in problems for line in p.splitlines()]
        raise UserError(f"{len(lines)} problem(s) in the scenarios:\n  " + "\n  ".join(lines))
    return entries


def verdict(entry: Entry) -> str:
    if entry.skip is not None:
        return "SKIP"
    if entry.metrics is None:
        return "NOT RUN"
    if entry.interrupted:
        return "INTERRUPTED"
    return "PASS" if entry.metrics["passed"] else "FAIL"


def summary(entries: list[Entry]) -> list[str]:
    """The summary table: scenario, verdict, criteria passed, and why it did not pass."""
    rows = [("scenario", "verdict", "criteria", "why")]
    for e in entries:
        m = e.metrics
        why = e.skip or ""
        criteria = "-"
        if m is not None:
            passed = sum(c["pass"] for c in m["criteria"])
            criteria = f"{passed}/{len(m['criteria'])}"
            failing = [f"{c['criterion']} ({criterion_message(c)})" for c in m["criteria"]
                       if not c["pass"]]
            if m["status"] != "completed" and not m.get("stop_expected"):
                failing.insert(0, f"stopped: {m['error']}")
            why = "; ".join(failing)
        rows.append((e.scenario.name, verdict(e), criteria, why))
    widths = [max(len(r[k]) for r in rows) for k in range(3)]
    return ["  ".join(r[k].ljust(widths[k]) for k in range(3)) + "  " + r[3] for r in rows]


def run(args: argparse.Namespace) -> int:
    check_hardware_options(args)
    check_junit(args.junit, args.out)
    check_output_dir(args.out)
    entries = plan(args)
    say(f"gimbal test: {len(entries)} scenario(s)"
        + (f" against the hardware at {args.hardware}" if args.hardware else
           " model-in-the-loop"))
    started = time.perf_counter()
    interrupted = False
    for k, entry in enumerate(entries, 1):
        say(f"[{k}/{len(entries)}] {entry.path}")
        if entry.skip is not None:
            say(f"  skipped: {entry.skip}")
            continue
        check_output_dir(entry.out)
        try:
            result, entry.metrics, _, _ = execute(entry.scenario, entry.out, args)
        except KeyboardInterrupt:
            interrupted = True
            break
        entry.interrupted = result.interrupted
        say(f"  {verdict(entry)}: {entry.out}")
        if result.interrupted:
            interrupted = True
            break
    say(f"summary ({time.perf_counter() - started:.1f} s):")
    for line in summary(entries):
        say(f"  {line}")
    if args.junit is not None:
        suites = [skipped_suite(e.scenario.name, str(e.path), e.skip) if e.skip else
                  scenario_suite(e.metrics) for e in entries if e.skip or e.metrics]
        say(f"wrote {write_junit(args.junit, suites)}")
    if interrupted:
        return EXIT_INTERRUPTED
    ran = [e for e in entries if e.skip is None]
    return EXIT_OK if all(e.metrics is not None and e.metrics["passed"] for e in ran) \
        else EXIT_FAILED
