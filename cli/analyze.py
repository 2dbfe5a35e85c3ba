"""``gimbal analyze``: margins and step response of a gimbal's linear design (Sect. 4.2).

Prints the gain and phase margins of the open loop (the linear plant alone, or with the
design controller) and, with the controller, the unity-feedback step metrics, each beside
the thesis's figure where it gives one (:data:`analysis.linear.THESIS_FIGURES`).
"""

from __future__ import annotations

import argparse
import json
import math

from analysis.linear import ANALYSIS_KEYS, LOOP_CONTROLLERS, THESIS_FIGURES, analyze
from cli.main import say
from models import AXES

# key -> (label, unit) of the human-readable table, in ANALYSIS_KEYS order
ROWS = {
    "gain_margin_db": ("gain margin", "dB"),
    "gain_margin_freq_rad_s": ("  at phase crossover", "rad/s"),
    "phase_margin_deg": ("phase margin", "deg"),
    "phase_margin_freq_rad_s": ("  at gain crossover", "rad/s"),
    "rise_time_s": ("rise time (10-90 %)", "s"),
    "settling_time_s": ("settling time (2 %)", "s"),
    "overshoot_pct": ("overshoot", "%"),
}

LOOP_NAMES = {"none": "L = G, linear plant alone", "linear": "L = C G, design controller"}


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``analyze`` on the ``gimbal`` command line."""
    parser = subparsers.add_parser(
        "analyze",
        help="gain/phase margins and step metrics of a linear design",
        description="Gain and phase margins of a gimbal's open loop (thesis Figs 4.1/4.8) "
                    "and, with the design controller, the unity-feedback step response "
                    "(Figs 4.3/4.10), beside the thesis's figures.")
    parser.add_argument("--axis", required=True, choices=AXES, help="which gimbal")
    parser.add_argument("--controller", choices=LOOP_CONTROLLERS, default="linear",
                        help="'none': the linear plant alone (no step metrics); 'linear': "
                             "with the design controller, inner P (4.2), outer lead-lag "
                             "(4.5) (default: linear)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object with the keys "
                             f"{', '.join(ANALYSIS_KEYS)}; an infinite margin (no crossing) "
                             "is null with a null frequency, and the step keys are null "
                             "with --controller none")
    parser.set_defaults(run=run)
    return parser


def to_json(result: dict[str, float | None]) -> str:
    """The analysis as one JSON object; infinite margins become null."""
    clean = {k: None if v is None or math.isinf(v) else v for k, v in result.items()}
    return json.dumps(clean, allow_nan=False)


def _format_value(value: float | None) -> str:
    if value is None:
        return "n/a"
    if math.isinf(value):
        return "inf (no crossing)"
    return f"{value:.4g}"


def format_table(axis: str, controller: str, result: dict[str, float | None]) -> str:
    """Human-readable table: quantity, our value, unit and the thesis's figure."""
    references = THESIS_FIGURES.get((axis, controller), {})
    lines = [f"{axis} gimbal, {LOOP_NAMES[controller]}",
             f"{'quantity':<22} {'ours':>18}  {'unit':<6} thesis"]
    for key, (label, unit) in ROWS.items():
        ref = references.get(key)
        thesis = f"{ref.text} ({ref.figure})" if ref else "-"
        lines.append(f"{label:<22} {_format_value(result[key]):>18}  {unit:<6} {thesis}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Analyse and print; returns the exit code."""
    result = analyze(args.axis, args.controller)
    say(to_json(result) if args.json else format_table(args.axis, args.controller, result))
    return 0
