"""The thesis's results tables (4.11/4.12) recomputed: every controller on every model of
each gimbal, closed loop on the thesis flare set point, simulated directly in Python.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.closed_loop import ClosedLoopRun, simulate_closed_loop
from controllers import STRATEGIES, TUNING_FOR_TARGET, make_controller
from controllers.tuning_file import PREVIEW_LEAD, SHIPPED_TUNINGS, read_tuning_file
from measures.accuracy import ACCURACY_GOAL
from models import AXES, make_plant
from models.drive import VOLTAGE_LIMIT
from models.flare import FlareSetpoint

#: the row of the shipped tunings (controllers/data/tuned/, `make tune`): the final
#: controller with its extension (docs/tuning.md), tuned on the non-linear model
TUNED = "tuned"
STRATEGY_TITLES = {"linear": "Linear", "gain_scheduling": "Gain scheduling + PD",
                   "final": "Feed-forward + PD (final)",
                   TUNED: "Final, shipped tuning of `gimbal tune`"}
#: the table's rows: the thesis's three strategies, then the shipped tunings
ROWS = (*STRATEGIES, TUNED)
MODEL_TITLES = {"linear": "linear", "simplified": "simplified non-linear",
                "nonlinear": "non-linear"}
MODELS = ("linear", "simplified", "nonlinear")  # column order of Tables 4.11/4.12

# Maximum mRMS position errors the thesis reports (mrad), with where it says so. Tables
# 4.11/4.12 themselves are empty in the seed text; these come from the body and summary.
THESIS_MRMS = {
    ("inner", "linear", "linear"): (2.80, "Sect. 4.2.1"),
    ("inner", "linear", "gimbal"): (3.50, "Sect. 4.2.1, Fig. 4.7"),
    ("inner", "gain_scheduling", "gimbal"): (3.08, "Sect. 4.3.1 / Ch. 5 (summary: 3.80)"),
    ("inner", "final", "nonlinear"): (None, "Sect. 4.4.1: above 2.00, value not given"),
    ("inner", "final", "gimbal"): (2.60, "Sect. 4.4.1, Fig. 4.34"),
    ("outer", "linear", "gimbal"): (7.50, "Sect. 4.2.2, Fig. 4.14 (summary: 7.05)"),
    ("outer", "gain_scheduling", "nonlinear"): (None, "Sect. 4.4.2: below 2.00, not given"),
    ("outer", "gain_scheduling", "gimbal"): (3.45, "Sect. 4.3.2, Fig. 4.29 (summary: 4.70)"),
    ("outer", "final", "nonlinear"): (None, "Sect. 4.4.2: below 2.00, not given"),
    ("outer", "final", "gimbal"): (1.47, "Sect. 4.4.2, Fig. 4.39"),
}


@dataclass(frozen=True)
class Case:
    """One closed-loop case of the table."""

    axis: str
    strategy: str
    model: str
    run: ClosedLoopRun
    travel: tuple[float, float]

    @property
    def tuning(self) -> str:
        """Which target's tuned values the controller uses (TUNING_FOR_TARGET), or
        ``gimbal tune`` for the shipped tunings."""
        if self.strategy == TUNED:
            return "gimbal tune"
        return TUNING_FOR_TARGET[self.strategy][self.model]

    @property
    def max_mrms(self) -> float:
        return self.run.max_mrms

    @property
    def max_voltage(self) -> float:
        return float(np.max(np.abs(self.run.voltage)))

    @property
    def saturated(self) -> bool:
        """The controller hit the drive's +-24 V."""
        return self.max_voltage >= VOLTAGE_LIMIT

    @property
    def hit_stop(self) -> bool:
        """The gimbal was at an end stop (within 0.1 mrad, or beyond) while the set point
        was more than 2 mrad away from it: it ran into the stop."""
        lo, hi = self.travel
        pos, sp = self.run.position, self.run.setpoint
        at_lower = (pos <= lo + 1e-4) & (sp - lo > 2e-3)
        at_upper = (pos >= hi - 1e-4) & (hi - sp > 2e-3)
        return bool(np.any(at_lower | at_upper))


def thesis_setpoint(axis: str) -> Callable[[float], float]:
    """The thesis flare set point (2.9) or (2.10), held after the flare, clipped to the travel."""
    generator = FlareSetpoint()
    index = AXES.index(axis)
    return lambda t: generator(t)[index]


def compute_cases(progress: Callable[[Case], None] | None = None) -> list[Case]:
    """Run every controller on every model of each gimbal for the flare's duration: the
    thesis's strategies with its tunings, then the shipped tunings (row :data:`TUNED`),
    which read the set point's rate and acceleration ``PREVIEW_LEAD`` ahead."""
    flare = FlareSetpoint()
    duration = flare.duration
    cases = []
    for axis in AXES:
        setpoint = thesis_setpoint(axis)
        index = AXES.index(axis)
        for strategy in ROWS:
            for model in MODELS:
                plant = make_plant(axis, model)
                # the shipped tunings with the preview and the acceleration they were
                # made for (the demo's set point, scenarios/flare_final_mil.toml)
                preview = {}
                if strategy == TUNED:
                    gains = read_tuning_file(SHIPPED_TUNINGS[axis], axis, "final")
                    controller = make_controller(axis, "final", model, values=gains)
                    preview = {"lead": PREVIEW_LEAD, "setpoint_acceleration":
                               lambda t, i=index: flare.acceleration(t)[i]}
                else:
                    controller = make_controller(axis, strategy, model)
                run = simulate_closed_loop(plant, controller, setpoint, duration,
                                           setpoint_rate=lambda t, i=index: flare.rate(t)[i],
                                           **preview)
                case = Case(axis, strategy, model, run, (plant.lower, plant.upper))
                cases.append(case)
                if progress is not None:
                    progress(case)
    return cases


def _cell(case: Case) -> str:
    text = f"{case.max_mrms * 1e3:.2f}"
    flags = [f for f, on in (("sat", case.saturated), ("stop", case.hit_stop)) if on]
    return f"{text} ({', '.join(flags)})" if flags else text


def _thesis_figure(axis: str, strategy: str, target: str) -> str | None:
    """The thesis's figure for a case as text (mrad), or None when it gives none."""
    if (axis, strategy, target) not in THESIS_MRMS:
        return None
    value, source = THESIS_MRMS[(axis, strategy, target)]
    if value is None:
        return "< 2.00" if "below" in source else "> 2.00"
    return f"{value:.2f}"


def _row(cases: list[Case], axis: str, strategy: str, tuning: bool = False) -> list[str]:
    """One table row; ``tuning``: each cell also says which tuning its controller uses."""
    by_key = {(c.strategy, c.model): c for c in cases if c.axis == axis}
    cells = [STRATEGY_TITLES[strategy]]
    for model in MODELS:
        case = by_key[(strategy, model)]
        ours = _cell(case)
        thesis = _thesis_figure(axis, strategy, model)
        text = f"{ours} [{thesis}]" if thesis else ours
        cells.append(f"{text}<br>tuned: {case.tuning}" if tuning else text)
    cells.append(_thesis_figure(axis, strategy, "gimbal") or "-")
    return cells


def tuning_legend(cases: list[Case], axis: str) -> str:
    """The legend under a markdown table: what a cell holds, and the tuning of each."""
    used = sorted({(c.strategy, c.model, c.tuning) for c in cases
                   if c.axis == axis and c.strategy != TUNED},
                  key=lambda k: (STRATEGIES.index(k[0]), MODELS.index(k[1])))
    borrowed = [f"{STRATEGY_TITLES[s]} on the {MODEL_TITLES[m]} model uses the "
                f"{MODEL_TITLES[t] + ' model' if t in MODEL_TITLES else 'actual gimbal'}'s "
                "values"
                for s, m, t in used if t != m]
    return ("Each cell: our maximum mRMS (mrad), [the thesis's figure] where it gives one, "
            "and *tuned*: the thesis tuning the controller's values come from "
            "(`controllers.TUNING_FOR_TARGET`; the model's own where the thesis tuned the "
            "controller on it). *sat*: the controller reached the drive's 24 V; *stop*: the "
            "gimbal ran into an end stop. The last row: the shipped tunings of `gimbal tune` "
            "(controllers/data/tuned/, tuned on the non-linear model; docs/tuning.md)."
            + (f" Borrowed tunings: {'; '.join(borrowed)}." if borrowed else ""))


TABLE_HEADER = ["controller"] + [f"{MODEL_TITLES[m]} model" for m in MODELS] + [
    "thesis, actual gimbal"]


def markdown_table(cases: list[Case], axis: str) -> str:
    """Table 4.11 (inner) or 4.12 (outer): maximum mRMS (mrad) per controller and model."""
    lines = ["| " + " | ".join(TABLE_HEADER) + " |", "|" + "---|" * len(TABLE_HEADER)]
    for strategy in ROWS:
        lines.append("| " + " | ".join(_row(cases, axis, strategy, tuning=True)) + " |")
    return "\n".join(lines)


def plain_table(cases: list[Case]) -> str:
    """The two tables for a terminal."""
    out = []
    widths = (26, 24, 24, 24, 12)
    for axis, number in (("inner", "4.11"), ("outer", "4.12")):
        out.append(f"{axis.capitalize()} gimbal: maximum mRMS position error (mrad) on the "
                   f"thesis flare set point (cf. Table {number})")
        out.append("  ".join(h.ljust(w) for h, w in zip(TABLE_HEADER, widths, strict=True)))
        for strategy in ROWS:
            cells = _row(cases, axis, strategy)
            out.append("  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)))
        out.append("")
    out.append("[x]: the thesis's figure for that case. sat: the controller hit the drive's "
               "24 V; stop: the gimbal ran into an end stop.")
    out.append(f"Goal: below {ACCURACY_GOAL * 1e3:.2f} mrad.")
    return "\n".join(out)


def plot_axis(cases: list[Case], axis: str, path: Path) -> None:
    """PNG of set point, position and mRMS over time per model (like Figs 4.34/4.39)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(MODELS), figsize=(15, 7.5), sharex=True)
    for col, model in enumerate(MODELS):
        top, bottom = axes[0, col], axes[1, col]
        first = True
        for case in (c for c in cases if c.axis == axis and c.model == model):
            run = case.run
            if first:
                top.plot(run.t, run.setpoint, "k--", lw=1.5, label="set point")
                first = False
            label = STRATEGY_TITLES[case.strategy]
            top.plot(run.t, run.position, lw=1, label=label)
            bottom.plot(run.t[1:], run.mrms() * 1e3, lw=1, label=label)
        lo, hi = next(c.travel for c in cases if c.axis == axis)
        top.set_ylim(lo - 0.01, hi + 0.01)
        top.set_title(f"{axis} gimbal, {MODEL_TITLES[model]} model")
        top.set_ylabel("position (rad)")
        bottom.axhline(ACCURACY_GOAL * 1e3, color="r", ls=":", lw=1, label="goal 2.00 mrad")
        bottom.set_yscale("log")
        bottom.set_ylabel("mRMS position error (mrad)")
        bottom.set_xlabel("time (s)")
        top.grid(alpha=0.3)
        bottom.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=8)
    axes[1, 0].legend(fontsize=8)
    fig.suptitle(f"{axis.capitalize()} gimbal: thesis controllers on the thesis models, "
                 "flare set point (2.9)/(2.10), T = 10 ms")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def results_json(cases: list[Case]) -> dict:
    """Machine-readable results: max mRMS (rad) and flags per case."""
    return {
        "setpoint": "thesis (2.9)/(2.10), clipped to the travel",
        "duration_s": FlareSetpoint().duration,
        "cases": [{"axis": c.axis, "controller": c.strategy, "model": c.model,
                   "tuning": c.tuning, "max_mrms_rad": c.max_mrms,
                   "max_voltage_v": c.max_voltage, "saturated": c.saturated,
                   "hit_stop": c.hit_stop} for c in cases],
    }


def write_results(cases: list[Case], out: Path) -> list[Path]:
    """Write results.md, results.json and one PNG per gimbal into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for axis in AXES:
        path = out / f"results_{axis}.png"
        plot_axis(cases, axis, path)
        written.append(path)
    md = out / "results.md"
    md.write_text(_markdown_report(cases), encoding="utf-8")
    js = out / "results.json"
    js.write_text(json.dumps(results_json(cases), indent=2) + "\n", encoding="utf-8")
    return [md, js, *written]


def _markdown_report(cases: list[Case]) -> str:
    parts = ["# Results: the thesis controllers on the thesis models",
             "",
             "Generated by `gimbal results --out docs` (`make results`). Every controller on "
             "every model of each gimbal, closed loop at T = 10 ms on the thesis flare set "
             "point (2.9)/(2.10) for the flare's 2.5 s, simulated directly in Python "
             "(`analysis/closed_loop.py`). Figures are the maximum moving-RMS position error "
             "(4.3) in mrad; the goal is below 2.00 mrad. The controller on each model uses "
             "the thesis's values tuned for that model, or for the nearest model the thesis "
             "tuned it on (`controllers.TUNING_FOR_TARGET`). *sat*: the controller reached the "
             "drive's 24 V; *stop*: the gimbal ran into an end stop. The thesis figures give "
             "what the thesis reports (its Tables 4.11/4.12 are empty in the seed text; the "
             "figures come from the body, Sects 4.2-4.4): in brackets beside ours for the "
             "models, in the last column for the actual gimbal.",
             ""]
    for axis, number in (("inner", "4.11"), ("outer", "4.12")):
        parts += [f"## {axis.capitalize()} gimbal (cf. Table {number})", "",
                  markdown_table(cases, axis), "", tuning_legend(cases, axis), "",
                  f"![{axis} gimbal](results_{axis}.png)", ""]
    parts += ["See `docs/models.md` for why the inner gimbal's tuned gains do not carry over "
              "to the reconstructed models.", ""]
    return "\n".join(parts)
