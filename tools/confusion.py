"""The calibration judged on the independent rig: one ``gimbal calibrate`` per case of
:func:`tests.support.independent_rig.cases.all_cases`, and the confusion matrix of true effect
against reported effect, written as Markdown (docs/calibration_confusion.md).

    python -m tools.confusion [--out docs/calibration_confusion.md]
        [--seeds 0 1 2] [--workers 2] [--case NAME ...]

The rig (tests/support/independent_rig/physics.py) shares no code with the project; this runner
is the only place the two meet, through the measured-data CSV files and ``report.json``.

A case passes when
- the effect is named right: its own name for a listed effect, ``null`` for none, and
  ``null`` with structure left flagged for an effect outside the candidate list (the
  smallest listed size, near the noise floor, may also be ``null``: not seen is not wrong);
- the effect's main parameter is within :data:`SIZE_TOLERANCE` of the truth;
- the held-out error is lowered: below the starting (thesis) model's and, with an effect
  named, below the base model's (position and current, each in units of its noise).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

from calibration.variables import CANDIDATES
from models.shared_work import set_threads
from tests.support.independent_rig.cases import MAIN_PARAMETER

#: the main parameter of each candidate effect, as report.json's effect_parameters names it
MAIN = {name: MAIN_PARAMETER[name] for name in CANDIDATES}
SIZE_TOLERANCE = 0.15
NONE = "none"


@dataclass
class Outcome:
    """One case's calibration, judged."""

    case: str
    axis: str
    truth: str  # effect name, "none", or the outside effect's name
    listed: bool
    size: str | None
    reported: str  # effect name or "none"
    structure_left: bool
    true_main: float | None
    found_main: float | None
    rms_start: float
    rms_before: float
    rms_after: float
    kept_start: bool
    seconds: float
    passed: bool
    why: str
    #: the 95 % interval of the main parameter (found effect) and of K, from report.json
    main_interval: list[float] | None = None
    K: float | None = None
    K_interval: list[float] | None = None


def judge(case, report: dict, seconds: float) -> Outcome:
    """Whether ``report`` (report.json of ``case``) is right (see the module notes)."""
    truth = case.effect or NONE
    reported = report["effect"] or NONE
    left = bool(report["structure"]["left"])
    reasons = []
    if case.effect is None or not case.listed:
        if reported != NONE:
            reasons.append(f"named {reported}")
        if case.effect is not None and not left:
            reasons.append("structure left not flagged")
    elif reported != truth and not (reported == NONE and case.size == "small"):
        reasons.append(f"named {reported}")
    true_main = found_main = None
    if case.listed and case.effect is not None:
        true_main = float(case.main_value)
        if reported == truth:
            found_main = float(report["effect_parameters"][MAIN[truth]])
            if abs(found_main - true_main) > SIZE_TOLERANCE * abs(true_main):
                reasons.append(f"{MAIN[truth]} {found_main:.4g}, true {true_main:.4g}")
    rms = {k: report[f"position_rms_{k}"] for k in ("start", "before", "after")}
    noise = report["noise"]
    held_out = {k: math.hypot(report[f"position_rms_{k}"] / noise["position"],
                              report[f"current_rms_{k}"] / noise["current"])
                for k in ("start", "before", "after")}
    if not held_out["after"] < held_out["start"]:
        reasons.append("held-out error not below the starting model's")
    if reported != NONE and not held_out["after"] < held_out["before"]:
        reasons.append("held-out error not below the base model's")
    intervals = report["parameter_intervals"]
    return Outcome(
        case.name,
        case.axis,
        truth,
        case.listed,
        case.size,
        reported,
        left,
        true_main,
        found_main,
        rms["start"],
        rms["before"],
        rms["after"],
        bool(report["kept_start"]),
        seconds,
        not reasons,
        "; ".join(reasons),
        intervals.get(f"effects.{reported}.{MAIN[reported]}") if reported in MAIN else None,
        report["parameters"].get("motor.K"),
        intervals.get("motor.K"),
    )


def run_case(case) -> Outcome:
    """Write ``case``'s runs, calibrate on them, judge the report."""
    return judge(case, *calibrate_case(case))


def calibrate_case(case) -> tuple[dict, float]:
    """Write ``case``'s runs and calibrate on them as ``gimbal calibrate`` does: the
    report (report.json's content) and the calibration's wall time (s)."""
    from calibration.session import calibrate_files
    from models.params import load_builtin
    from tests.support.independent_rig.cases import write_case

    with tempfile.TemporaryDirectory() as tmp:
        folder = write_case(case, Path(tmp) / case.name)
        files = sorted(folder.glob("run_*.csv"))
        t0 = time.perf_counter()
        report = calibrate_files(
            case.axis, files, Path(tmp) / "report", load_builtin(case.axis), plots=False
        )
        return report, time.perf_counter() - t0


def matrix(outcomes: list[Outcome]) -> list[str]:
    """The confusion matrix (true effect x reported effect) as Markdown rows."""
    truths = sorted({o.truth for o in outcomes}, key=_order)
    reported = sorted({o.reported for o in outcomes} | {NONE}, key=_order)
    counts = Counter((o.truth, o.reported) for o in outcomes)
    rows = [
        "| true \\ reported | " + " | ".join(f"`{r}`" for r in reported) + " |",
        "|---|" + "---|" * len(reported),
    ]
    for t in truths:
        cells = [str(counts[(t, r)]) if counts[(t, r)] else "." for r in reported]
        rows.append(f"| `{t}` | " + " | ".join(cells) + " |")
    return rows


def _order(name: str) -> tuple[int, str]:
    keys = [*MAIN, NONE]
    return (keys.index(name), name) if name in keys else (len(keys), name)


def not_seen(o: Outcome) -> bool:
    """A listed effect in the data that the calibration did not find (reported ``null``):
    the rule lets it pass at the smallest size only (not seen is not wrong)."""
    return o.listed and o.truth != NONE and o.reported == NONE


def headline(outcomes: list[Outcome]) -> str:
    """The page's verdict: the cases that pass by finding what is there, those that pass
    as not seen (:func:`not_seen`) counted apart, and those that fail."""
    found = sum(o.passed and not not_seen(o) for o in outcomes)
    unseen = Counter(o.truth for o in outcomes if o.passed and not_seen(o))
    failed = sum(not o.passed for o in outcomes)
    where = ", ".join(f"{n} `{t}`" for t, n in sorted(unseen.items(), key=lambda i: _order(i[0])))
    return (f"**{found} of {len(outcomes)} pass** with the effect found (named right, its "
            f"main parameter within {100 * SIZE_TOLERANCE:.0f} %, held-out error lowered; see "
            f"the module notes); **{sum(unseen.values())} more pass as not seen**: a listed "
            "effect at its smallest size, near the noise floor, reported as `none`, which the "
            "rule allows" + (f" ({where})" if where else "") + f"; **{failed} fail**.")


def markdown(outcomes: list[Outcome], command: str) -> str:
    lines = [
        "# The calibration on the independent rig",
        "",
        f"Generated by `{command}` (tools/confusion.py): "
        f"{len(outcomes)} data sets, each ten step tests of one gimbal from the independent "
        "rig (tests/support/independent_rig: its own integrator, stick-slip friction, 16-bit "
        "encoder, alpha-beta rate, 1 mA current steps, sensor noise, parameters drawn within "
        "+-20 % of the thesis's), calibrated from the thesis model with `gimbal calibrate`'s code.",
        "",
        headline(outcomes),
        "",
        "## Confusion matrix (all gimbals, sizes and seeds)",
        "",
        *matrix(outcomes),
        "",
        "Rows: the effect in the data (`none`: no effect; `backlash`, `position_friction`, "
        "`vibration`: effects outside the candidate list, for which `none` with structure "
        "left is right). Columns: the effect the calibration reported.",
        "",
        "## Every case",
        "",
        "| case | reported | structure left | main parameter (found / true) | held-out RMS "
        "start / before / after (µrad) | s | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for o in outcomes:
        main = (
            "-"
            if o.true_main is None
            else (f"{'-' if o.found_main is None else f'{o.found_main:.4g}'} / {o.true_main:.4g}")
        )
        lines.append(
            f"| {o.case} | `{o.reported}` | {'yes' if o.structure_left else 'no'} | "
            f"{main} | {1e6 * o.rms_start:.0f} / {1e6 * o.rms_before:.1f} / "
            f"{1e6 * o.rms_after:.1f} | {o.seconds:.0f} | "
            f"{'pass' if o.passed else 'FAIL: ' + o.why} |"
        )
    seconds = [o.seconds for o in outcomes]
    lines += [
        "",
        f"Calibration time per data set: median {sorted(seconds)[len(seconds) // 2]:.0f}"
        f" s, longest {max(seconds):.0f} s.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from tests.support.independent_rig.cases import all_cases

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs") / "calibration_confusion.md")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--case", action="append", default=None, help="only the named cases (repeatable)"
    )
    args = parser.parse_args(argv)
    cases = all_cases(seeds=tuple(args.seeds))
    if args.case:
        unknown = sorted(set(args.case) - {c.name for c in cases})
        if unknown:
            parser.error(f"unknown case(s) {', '.join(unknown)}")
        cases = [c for c in cases if c.name in args.case]
    outcomes: list[Outcome] = []
    t0 = time.perf_counter()
    # the workers fill the cores side by side: each calibrates on one thread
    with multiprocessing.get_context("spawn").Pool(args.workers, initializer=set_threads,
                                                   initargs=(1,)) as pool:
        for k, outcome in enumerate(pool.imap(run_case, cases), start=1):
            outcomes.append(outcome)
            print(
                f"[{time.perf_counter() - t0:6.0f} s] {k}/{len(cases)} {outcome.case}: "
                f"{outcome.reported} {'pass' if outcome.passed else 'FAIL ' + outcome.why}",
                file=sys.stderr,
                flush=True,
            )
    command = "python -m tools.confusion" + (
        "" if args.seeds == [0, 1, 2] else " --seeds " + " ".join(map(str, args.seeds))
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(markdown(outcomes, command))
    args.out.with_suffix(".json").write_text(
        json.dumps([asdict(o) for o in outcomes], indent=1) + "\n"
    )
    print(f"{sum(o.passed for o in outcomes)}/{len(outcomes)} pass; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
