"""The value of each criterion form of cosim/criteria.py on a run's result, and what the
run saw of the device (its faults and events, from the hardware FMU's log)."""

from __future__ import annotations

import numpy as np

from cosim.criteria import BOUNDS, EVENT, RECOVERY, Criterion
from cosim.hardware_swap import HARDWARE_COMPONENT
from cosim.master import RunResult
from hardware.link import device_events_in
from measures.accuracy import ACCURACY_GOAL, MEASURED_AT, errors_when_measured, moving_rms


def gimbal_columns(scenario, columns) -> dict[str, dict[str, str]]:
    """Per gimbal the recorded columns of its set point, its position and, where the
    component giving the position records when that was measured (a rig's SAMPLE:
    measures/accuracy.py ``MEASURED_AT``), of that instant (``measured_at``)."""
    out = {}
    for g, (sp, pos) in scenario.gimbals.items():
        out[g] = {"setpoint": ".".join(sp), "position": ".".join(pos)}
        if f"{pos[0]}.{MEASURED_AT}" in columns:
            out[g]["measured_at"] = f"{pos[0]}.{MEASURED_AT}"
    return out


def gimbal_error(result: RunResult, gimbal: str) -> np.ndarray:
    """The gimbal's position errors set point - position (rad), rows n = 1..N (the row at
    t0 is the initial condition, as in the thesis's count from k = 1), each against the set
    point when its position was measured (:func:`gimbal_columns`, ``measured_at``; without
    it at the row's time)."""
    cols = gimbal_columns(result.scenario, result.columns)[gimbal]
    at = cols.get("measured_at")
    return errors_when_measured(result.column("time"), result.column(cols["setpoint"]),
                                result.column(cols["position"]),
                                result.column(at) if at else None)


def device_events_seen(result: RunResult) -> set[str]:
    """The device faults and events (hardware.link.DEVICE_EVENT_NAMES) the hardware FMU
    reported during the run: its log (the link's ``device fault ...`` failures, the
    ``device event ...`` lines at terminate) and the run's error."""
    seen = set()
    for record in result.log:
        if record.component == HARDWARE_COMPONENT:
            seen |= device_events_in(record.text)
    if result.failed_component == HARDWARE_COMPONENT and result.error:
        seen |= device_events_in(result.error)
    return seen


def expected_stop(result: RunResult) -> bool:
    """The run was stopped during its steps (not in the set-up, the move to the start) by a
    device fault that an ``event("NAME")`` criterion expects (a link dropout's watchdog):
    the criteria are then judged on the rows recorded."""
    if result.completed or result.failed_component != HARDWARE_COMPONENT or \
            result.failed_at is None:
        return False
    expected = {c.device_event for c in result.scenario.criteria
                if c.device_event is not None and c.op == ">="}
    return bool(expected & device_events_in(result.error or ""))


def recovery_time(result: RunResult, gimbal: str, step: float, window: int) -> float | None:
    """Seconds from the end of the last fault until the gimbal's mRMS (4.3) is below the
    accuracy goal and stays there to the end of the run; None when a fault lasted to the
    end, none ended, or the mRMS is not below the goal at the end.

    Parameters
    ----------
    result : RunResult
    gimbal : str
    step : float
        The recording step (s).
    window : int
        Samples of the mRMS window.
    """
    ends = [f.end for f in result.faults]
    if not ends or None in ends or len(result.data) < 2:
        return None
    end = max(ends)
    t = result.column("time")[1:]
    mrms = moving_rms(gimbal_error(result, gimbal), window)
    above = np.flatnonzero(~(mrms < ACCURACY_GOAL))
    first = int(above[-1]) + 1 if above.size else 0
    if first >= t.size:
        return None
    start = int(np.searchsorted(t, end - 1e-9 * step))
    return float(t[max(first, start)] - end)


def criterion_value(c: Criterion, gimbals: dict, result: RunResult, window: int
                    ) -> float | None:
    """The value criterion ``c`` compares with its limit on ``result`` (None: none).

    Parameters
    ----------
    c : Criterion
    gimbals : dict
        cosim.report.gimbal_metrics of the run.
    result : RunResult
    window : int
        Samples of the mRMS window.
    """
    head, _, name = c.metric.partition(".")
    if c.metric in BOUNDS:
        if not len(result.data):
            return None
        values = result.column(c.variable)
        if c.window is not None:
            t = result.column("time")
            tol = 1e-9 * result.scenario.step
            values = values[(t >= c.window[0] - tol) & (t <= c.window[1] + tol)]
            if not values.size:
                return None
        if c.metric == "max_abs":
            values = np.abs(values)
        return float(np.min(values) if c.metric == "min" else np.max(values))
    if head == RECOVERY:
        return recovery_time(result, name, result.scenario.step, window)
    if head == EVENT:
        return 1.0 if name in device_events_seen(result) else 0.0
    if name:
        return gimbals.get(name, {}).get(head)
    return {"real_time_factor": result.real_time_factor, "wall_time_s": result.wall_time_s}[
        c.metric]


def missing_reason(c: Criterion, result: RunResult) -> str:
    """Why criterion ``c`` has no value on a judged run, for people ("" when it has one or
    the form always has one)."""
    head = c.metric.partition(".")[0]
    if head == RECOVERY:
        ends = [f.end for f in result.faults]
        if not ends:
            return "no fault started"
        if None in ends:
            return "a fault lasted to the end of the run"
        return "the mRMS is not below the accuracy goal at the end of the run"
    if c.metric in BOUNDS:
        return "no sample in the window" if len(result.data) else "no sample"
    return ""
