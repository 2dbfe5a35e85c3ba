"""What ``gimbal run`` writes: results.csv, metrics.json, one PNG per gimbal, events.csv
when events fired, and the recordings of ``--format``."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.criterion_values import (
    criterion_value,
    device_events_seen,
    expected_stop,
    gimbal_columns,
    gimbal_error,
    missing_reason,
)
from cosim.events import FiredEvent
from cosim.hardware_swap import HARDWARE_COMPONENT
from cosim.master import RunResult
from cosim.recording_formats import write_formats
from hardware.link import COUNTERS, counter_output, device_events_in
from hardware.realtime import summarize
from measures.accuracy import ACCURACY_GOAL, MRMS_SAMPLE_TIME, MRMS_WINDOW, moving_rms, rms
from measures.measured_csv import write_measured

#: the columns of DIR/events.csv
EVENT_COLUMNS = ("time", "event", "what")
#: the ``event`` of an events.csv row on a fault the device reported
DEVICE_EVENT = "device"

MRMS_WINDOW_S = MRMS_WINDOW * MRMS_SAMPLE_TIME  # 0.5 s, (4.3)


def mrms_window(step: float) -> int:
    """Samples in the (4.3) window at a recording step ``step`` (50 at 10 ms)."""
    return max(1, round(MRMS_WINDOW_S / step))


def gimbal_errors(result: RunResult) -> dict[str, np.ndarray]:
    """Position error set point - position per gimbal, samples n = 1..N
    (cosim/criterion_values.py ``gimbal_error``: each position against the set point when
    it was measured)."""
    return {name: gimbal_error(result, name) for name in result.scenario.gimbals}


def gimbal_metrics(result: RunResult) -> dict[str, dict[str, float | None]]:
    """max mRMS (4.3), RMS and max |error| per gimbal (rad)."""
    window = mrms_window(result.scenario.step)
    metrics = {}
    for name, e in gimbal_errors(result).items():
        if e.size == 0:
            metrics[name] = {"max_mrms": None, "rms_error": None, "max_abs_error": None}
            continue
        metrics[name] = {"max_mrms": float(np.max(moving_rms(e, window))),
                         "rms_error": rms(e),
                         "max_abs_error": float(np.max(np.abs(e)))}
    return metrics


def status(result: RunResult) -> str:
    """``completed``, ``interrupted`` (Ctrl-C: the rows so far are kept) or ``failed``."""
    if result.completed:
        return "completed"
    return "interrupted" if result.interrupted else "failed"


def uncovered_gimbals(scenario) -> list[str]:
    """The gimbals no criterion judges (their figures do not enter ``passed``)."""
    covered = {c.gimbal for c in scenario.criteria}
    return [g for g in scenario.gimbals if g not in covered]


def approach_metrics(result: RunResult) -> dict | None:
    """The move to the start of a hardware run (hardware/approach.py), from the hardware
    FMU's outputs the swap records (constant over the run): ``duration_s`` and
    ``final_error_rad`` per channel (start position minus position when the scenario
    starts). None without hardware; values None when the FMU never got that far."""
    name = "hardware.approach_duration"
    if name not in result.columns:
        return None
    first = (lambda c: float(result.column(c)[0])) if len(result.data) else \
        (lambda c: float("nan"))
    errors = {c.split(".")[1]: first(c) for c in result.columns
              if c.startswith("hardware.") and c.endswith(".approach_error")}
    return {"duration_s": first(name), "final_error_rad": errors}


def link_counts(result: RunResult) -> dict[str, int] | None:
    """The link counters of a hardware run at its last recorded row (hardware/link.py
    COUNTERS); None without hardware or rows."""
    names = {c: f"hardware.{counter_output(c)}" for c in COUNTERS}
    if not len(result.data) or any(n not in result.columns for n in names.values()):
        return None
    last = {c: float(result.column(n)[-1]) for c, n in names.items()}
    return {c: int(v) if math.isfinite(v) else None for c, v in last.items()}


def evaluate(result: RunResult) -> dict:
    """The metrics.json content; ``passed`` is False when a criterion does not hold or the
    run stopped early, unless a device fault that an ``event("NAME")`` criterion expects
    stopped it (``stop_expected``: the criteria are then judged on the rows recorded)."""
    gimbals = gimbal_metrics(result)
    timing = dict(result.timing)
    if "hardware.round_trip" in result.columns and len(result.data) > 1:
        timing["round_trip"] = summarize(list(result.column("hardware.round_trip")[1:]))
    stop_expected = expected_stop(result)
    judged = result.completed or stop_expected
    window = mrms_window(result.scenario.step)
    criteria = []
    for c in result.scenario.criteria:
        value = criterion_value(c, gimbals, result, window) if judged else None
        entry = {"criterion": c.text, "metric": c.metric, "gimbal": c.gimbal, "value": value,
                 "limit": c.limit, "op": c.op, "pass": c.evaluate(value)}
        if value is None:
            entry["note"] = missing_reason(c, result) if judged else "the run stopped early"
        criteria.append(entry)
    scenario = result.scenario
    return {
        "scenario": scenario.name,
        "scenario_file": str(scenario.path),
        "status": status(result),
        "error": result.error,
        "failed_component": result.failed_component,
        "start_time_s": scenario.start_time,
        "stop_time_s": scenario.stop_time,
        "step_s": scenario.step,
        "algorithm": result.algorithm,
        "steps_completed": max(len(result.data) - 1, 0),
        "steps_planned": scenario.steps,
        "max_mrms": {g: m["max_mrms"] for g, m in gimbals.items()},
        "gimbal_columns": gimbal_columns(scenario, result.columns),
        "gimbals": gimbals,
        "mrms_window_samples": mrms_window(scenario.step),
        "criteria": criteria,
        "passed": judged and all(c["pass"] for c in criteria),
        "stop_expected": stop_expected,
        "events": [{"time_s": e.time, "event": e.event, "what": e.what}
                   for e in result.events],
        "device_events": sorted(device_events_seen(result)),
        "wall_time_s": result.wall_time_s,
        "real_time_factor": result.real_time_factor,
        "components": {n: {"fmu": str(c.fmu), "step_ratio": c.step_ratio,
                           "feedthrough": c.feedthrough}
                       for n, c in scenario.components.items()},
        **({"timing": timing} if timing else {}),
        **({"approach": approach} if (approach := approach_metrics(result)) else {}),
        **({"link": link} if (link := link_counts(result)) is not None else {}),
    }


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def write_csv(result: RunResult, path: Path) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(result.columns)
        for row in result.data:
            writer.writerow([repr(float(v)) for v in row])


def event_rows(result: RunResult) -> list[FiredEvent]:
    """What DIR/events.csv holds: the events that fired, then the device fault that stopped
    the run (hardware.link's ``device fault NAME``), if one did."""
    rows = list(result.events)
    error = result.error or ""
    if result.failed_component == HARDWARE_COMPONENT and device_events_in(error):
        t = result.failed_at if result.failed_at is not None else \
            (float(result.data[-1, 0]) if len(result.data) else result.scenario.start_time)
        rows.append(FiredEvent(t, DEVICE_EVENT, error.split(": ", 1)[-1]))
    return rows


def write_events(rows: list[FiredEvent], path: Path) -> None:
    """DIR/events.csv: one row per fired event (time in s, event, what it did)."""
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(EVENT_COLUMNS)
        for e in rows:
            writer.writerow([repr(float(e.time)), e.event, e.what])


def write_measured_log(result: RunResult, path: Path) -> None:
    """The scenario's [log] columns as a measured-data CSV (measures/measured_csv.py), uniform
    sampling at the scenario step."""
    columns = {"time": result.column("time")}
    columns.update({name: result.column(".".join(ref))
                    for name, ref in result.scenario.log.items()})
    write_measured(path, columns)


def write_outputs(result: RunResult, out: Path, formats: tuple[str, ...] = ()
                  ) -> tuple[dict, list[Path]]:
    """Write results.csv, metrics.json, the plots, events.csv (when the scenario has events
    or the device reported a fault) and the recordings of ``formats``
    (cosim.recording_formats.FORMATS) into ``out``; returns (metrics, paths)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    csv_path = out / "results.csv"
    write_csv(result, csv_path)
    paths.append(csv_path)
    paths += write_formats(result, out, list(formats))
    rows = event_rows(result)
    if rows or result.scenario.events:
        events_path = out / "events.csv"
        write_events(rows, events_path)
        paths.append(events_path)
    if result.scenario.log:
        log_path = out / "log.csv"
        write_measured_log(result, log_path)
        paths.append(log_path)
    metrics = evaluate(result)
    json_path = out / "metrics.json"
    json_path.write_text(json.dumps(_json_safe(metrics), indent=2) + "\n", encoding="utf-8")
    paths.append(json_path)
    if len(result.data) > 1:
        paths += plot_gimbals(result, out)
    return metrics, paths


#: which panel of a gimbal's figure draws a criterion on each gimbal metric
CRITERION_PANELS = {"max_mrms": "mrms", "rms_error": "mrms", "max_abs_error": "error"}
THESIS_GOAL_LABEL = (f"thesis goal (Sect. 2.4.2): max mRMS < {ACCURACY_GOAL * 1e3:.2f} mrad")


@dataclass(frozen=True)
class LimitLine:
    """A horizontal line of a gimbal's figure: a criterion's limit or the thesis goal.

    Attributes
    ----------
    panel : {"error", "mrms"}
        The panel it is drawn on (an ``max_abs_error`` limit at plus and minus ``value``).
    value : float
        The limit (rad).
    label : str
        Its legend entry: the criterion as the scenario writes it, in mrad, and whether the
        run meets it.
    kind : {"criterion", "thesis_goal"}
    """

    panel: str
    value: float
    label: str
    kind: str


def limit_lines(result: RunResult, gimbal: str, metrics: dict | None = None
                ) -> list[LimitLine]:
    """The lines ``gimbal``'s figure draws: each of the scenario's criteria on that gimbal
    (on the panel of its metric, labelled with the criterion, the run's value and whether
    it passes), and the thesis goal on the mRMS panel, labelled as the thesis's."""
    metrics = gimbal_metrics(result) if metrics is None else metrics
    lines = []
    for c in result.scenario.criteria:
        head, _, name = c.metric.partition(".")
        if name != gimbal or head not in CRITERION_PANELS:
            continue
        value = metrics.get(gimbal, {}).get(head) if result.completed else None
        verdict = "not evaluated" if value is None else \
            f"{'passed' if c.evaluate(value) else 'FAILED'} with {value * 1e3:.2f} mrad"
        lines.append(LimitLine(CRITERION_PANELS[head], c.limit,
                               f"criterion {c.text} ({c.limit * 1e3:.2f} mrad): {verdict}",
                               "criterion"))
    lines.append(LimitLine("mrms", ACCURACY_GOAL, THESIS_GOAL_LABEL, "thesis_goal"))
    return lines


LINE_STYLES = {"criterion": {"color": "tab:red", "ls": "--", "lw": 1.2},
               "thesis_goal": {"color": "tab:gray", "ls": ":", "lw": 1.2}}


def gimbal_figure(result: RunResult, name: str, metrics: dict | None = None):
    """One gimbal's figure: set point and position, error, and mRMS over time, with the
    lines of :func:`limit_lines` (a matplotlib Figure; the caller saves and closes it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.column("time")
    window = mrms_window(result.scenario.step)
    sp, pos = result.scenario.gimbals[name]
    setpoint, position = result.column(".".join(sp)), result.column(".".join(pos))
    error = setpoint - position
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    axes[0].plot(t, setpoint, "k--", label=f"set point ({'.'.join(sp)})")
    axes[0].plot(t, position, label=f"position ({'.'.join(pos)})")
    axes[0].set_ylabel("rad")
    axes[1].plot(t, error * 1e3, label="set point - position")
    axes[1].set_ylabel("error (mrad)")
    axes[2].plot(t[1:], moving_rms(error[1:], window) * 1e3,
                 label=f"moving RMS (4.3), {window}-sample window")
    axes[2].set_ylabel("mRMS (mrad)")
    axes[2].set_xlabel("time (s)")
    panels = {"error": axes[1], "mrms": axes[2]}
    for line in limit_lines(result, name, metrics):
        ax, style = panels[line.panel], LINE_STYLES[line.kind]
        ax.axhline(line.value * 1e3, label=line.label, **style)
        if line.panel == "error":  # |error| < limit: both signs
            ax.axhline(-line.value * 1e3, **style)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    status = "" if result.completed else f" - STOPPED: {result.error}"
    fig.suptitle(f"{result.scenario.name}: {name} gimbal{status}", fontsize=10)
    fig.tight_layout()
    return fig


def plot_gimbals(result: RunResult, out: Path) -> list[Path]:
    """One PNG per gimbal (:func:`gimbal_figure`), ``<gimbal>.png`` in ``out``."""
    import matplotlib.pyplot as plt

    paths = []
    metrics = gimbal_metrics(result)
    for name in result.scenario.gimbals:
        fig = gimbal_figure(result, name, metrics)
        path = out / f"{name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths
