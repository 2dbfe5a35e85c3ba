"""``python -m tests.support.independent_rig --out DIR [--case NAME ...] [--seeds N ...] [--list]``.

Writes each case of the catalogue (or the named ones) into ``DIR/<case name>/`` as
``run_00.csv`` .. ``run_09.csv`` and ``truth.json``, and prints a line per case.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .cases import all_cases, case_named, write_case


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="python -m tests.support.independent_rig",
        description="Write the independent rig's step-test data sets with their truth.",
    )
    parser.add_argument("--out", type=Path, help="directory the cases are written into")
    parser.add_argument(
        "--case",
        action="append",
        default=[],
        metavar="NAME",
        help="write only this case (repeatable; any seed, e.g. outer-cogging-large-s7)",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=[0, 1, 2],
        metavar="N",
        help="seeds of the catalogue (default 0 1 2)",
    )
    parser.add_argument("--list", action="store_true", help="list the case names and exit")
    args = parser.parse_args(argv)
    try:
        cases = [case_named(n) for n in args.case] if args.case else all_cases(args.seeds)
    except ValueError as exc:
        parser.error(str(exc))
    if args.list:
        try:
            for c in cases:
                print(c.name)
        except BrokenPipeError:  # e.g. piped into head
            sys.stderr.close()
        return 0
    if args.out is None:
        parser.error("--out is required (or --list)")
    start = time.perf_counter()
    for c in cases:
        t0 = time.perf_counter()
        path = write_case(c, args.out / c.name)
        n = len(list(path.glob("run_*.csv")))
        print(f"{c.name}: {n} runs in {time.perf_counter() - t0:.2f} s -> {path}", flush=True)
    print(f"{len(cases)} cases in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
