"""What the page shows about one run: its rows (bounded), the errors and their mRMS against
the goal, the pacer's overruns against their budget, the link and the device, the move to the
start, the events, and the criteria at the end. Built live from the ring (monitor/server.py)
or from a finished run's files (:func:`from_folder`); the page asks it for what is new.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import numpy as np

from cosim.hardware_swap import HARDWARE_COMPONENT
from hardware import protocol as p
from hardware.link import COUNTERS, FAULT_OUTPUT, STATUS_OUTPUT, counter_output
from measures.accuracy import ACCURACY_GOAL, setpoint_when_measured

#: the pacer's values the run hands on before each recorded row (monitor/feed.py)
PACER_COLUMNS = ("pacer.overruns", "pacer.late_overruns", "pacer.max_overruns",
                 "pacer.lateness")
#: points kept for the page's traces; a longer run keeps every k-th row (the mRMS is still
#: computed on every row)
MAX_POINTS = 20_000
#: rows of the move to the start kept (at 100 Hz: more than its default timeout)
MAX_APPROACH_ROWS = 20_000
#: events kept (the first ones; later ones are counted)
MAX_EVENTS = 1_000
#: the states of /api/status
STATES = ("approach", "running", "finished", "failed")

STATUS_COLUMN = f"{HARDWARE_COMPONENT}.{STATUS_OUTPUT}"
FAULT_COLUMN = f"{HARDWARE_COMPONENT}.{FAULT_OUTPUT}"
ROUND_TRIP_COLUMN = f"{HARDWARE_COMPONENT}.round_trip"
LINK_COLUMNS = {c: f"{HARDWARE_COMPONENT}.{counter_output(c)}" for c in COUNTERS}


def status_flags(bits: float) -> list[str]:
    """The names of the device's status bits set in ``bits`` (protocol.Status)."""
    if not math.isfinite(bits):
        return []
    value = int(bits)
    return [f.name for f in p.Status if f & value]


def fault_name(code: float) -> str | None:
    """The device's fault code by name (protocol.Fault); None when there is none."""
    if not math.isfinite(code) or int(code) == 0:
        return None
    value = int(code)
    return p.Fault(value).name if value in p.Fault._value2member_map_ else str(value)


def mrms_tail(e: np.ndarray, start: int, window: int) -> np.ndarray:
    """The moving RMS (4.3) of ``e`` at samples ``start`` .. ``len(e) - 1``, equal to
    ``measures.accuracy.moving_rms(e, window)[start:]`` but computed on the last windows only."""
    lo = max(0, start - window + 1)
    seg = e[lo:]
    sums = np.convolve(seg * seg, np.ones(window))[: seg.size]
    count = np.minimum(np.arange(lo + 1, lo + seg.size + 1), window)
    return np.sqrt(sums / count)[start - lo:]


def json_safe(value):
    """``value`` with NaN and infinities as None (the browser's JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.floating | np.integer):
        return json_safe(value.item())
    return value


def gimbal_columns_guess(columns: list[str], gimbals) -> dict[str, dict[str, str]]:
    """A run folder without metrics.json's ``gimbal_columns`` (written before it had them):
    the set point is ``<...setpoint...>.<gimbal>``, the position a column of the gimbal
    ending in ``.position``."""
    out = {}
    for g in gimbals:
        sp = next((c for c in columns if c.endswith(f".{g}") and "setpoint" in c), None)
        pos = next((c for c in columns if g in c and c.endswith(".position")), None)
        if sp and pos:
            out[g] = {"setpoint": sp, "position": pos}
    return out


class RunState:
    """The live (or finished) state of one run; thread-safe (a lock around every method).

    Parameters
    ----------
    meta : dict
        ``scenario``, ``start_time``, ``stop_time``, ``step``, ``steps``, ``columns`` (the
        recorded row's), ``gimbals`` (gimbal -> ``setpoint``/``position`` column),
        ``mrms_window`` (samples), ``hardware`` (bool), ``paced`` (bool), ``criteria``
        (their texts).
    """

    def __init__(self, meta: dict):
        self.meta = dict(meta)
        self.columns = list(meta["columns"])
        self.all_columns = list(PACER_COLUMNS) + self.columns
        self.col = {c: i for i, c in enumerate(self.all_columns)}
        total = int(meta["steps"]) + 1  # rows: t0 and one per step
        self.stride = max(1, math.ceil(total / MAX_POINTS))
        self.gimbals = dict(meta["gimbals"])
        self.window = int(meta["mrms_window"])
        self.goal = ACCURACY_GOAL
        rows = total // self.stride + 2
        self.points = np.full((rows, len(self.all_columns) + 2 * len(self.gimbals)), np.nan)
        self.n_points = 0
        self.point_index = np.zeros(rows, dtype=np.int64)
        self.total = total
        self.errors = {g: np.full(total, np.nan) for g in self.gimbals}
        self._previous: dict[str, tuple[float, float]] = {}  # gimbal -> last (set point, t)
        self.mrms = {g: np.full(total, np.nan) for g in self.gimbals}
        self.max_mrms: dict[str, float | None] = dict.fromkeys(self.gimbals)
        self.reached = 0           # rows seen (the last index + 1)
        self.dropped = 0           # rows the ring lost
        self.last = np.full(len(self.all_columns), np.nan)
        self.approach_columns: list[str] = []
        self.approach_rows: list[list[float]] = []
        self.approach_seen = 0
        self.events: list[dict] = []
        self.events_seen = 0
        self.final: dict | None = None
        self.state = "approach" if meta.get("hardware") else "running"
        self.error: str | None = None
        self._flags: list[str] = []
        self._fault: str | None = None
        self._lock = threading.Lock()

    # feeding -----------------------------------------------------------------------------

    def _errors(self, g: str, cols: dict[str, str], rows: np.ndarray) -> np.ndarray:
        """The rows' errors set point - position of gimbal ``g`` (rad), each against the set
        point when its position was measured where the run records that (``measured_at``:
        cosim/criterion_values.py ``gimbal_columns``, as metrics.json's)."""
        sp = rows[:, self.col[cols["setpoint"]]]
        pos = rows[:, self.col[cols["position"]]]
        at = cols.get("measured_at")
        if at is None:
            return sp - pos
        t = rows[:, self.col["time"]]
        before_sp, before_t = self._previous.get(g, (math.nan, math.nan))
        self._previous[g] = (float(sp[-1]), float(t[-1]))
        return setpoint_when_measured(np.concatenate(([before_sp], sp[:-1])), sp,
                                      np.concatenate(([before_t], t[:-1])), t,
                                      rows[:, self.col[at]]) - pos

    def add_rows(self, indices: np.ndarray, rows: np.ndarray) -> None:
        """Rows of the ring (:data:`PACER_COLUMNS` then the recorded row), in order."""
        if not len(indices):
            return
        with self._lock:
            if self.state == "approach":
                self.state = "running"
            self._add_rows(indices, rows)

    def _add_rows(self, indices, rows) -> None:
        keep = indices < self.total
        indices, rows = indices[keep], rows[keep]
        if not len(indices):
            return
        first = int(indices[0])
        extra = []
        for g, cols in self.gimbals.items():
            e = self._errors(g, cols, rows)
            self.errors[g][indices] = e
            # the errors of samples 1..N (t = t0 is the initial condition, as metrics.json)
            start = max(first, 1)
            end = int(indices[-1]) + 1
            if end > start:
                values = mrms_tail(self.errors[g][1:end], start - 1, self.window)
                self.mrms[g][start:end] = values
                top = float(np.nanmax(values)) if np.isfinite(values).any() else None
                if top is not None:
                    old = self.max_mrms[g]
                    self.max_mrms[g] = top if old is None else max(old, top)
            extra.append(e)
            extra.append(self.mrms[g][indices])
        for k, n in enumerate(indices):
            if n % self.stride == 0 or n == self.total - 1:
                i = self.n_points
                self.points[i, :len(self.all_columns)] = rows[k]
                self.points[i, len(self.all_columns):] = [x[k] for x in extra]
                self.point_index[i] = n
                self.n_points += 1
        self.reached = max(self.reached, int(indices[-1]) + 1)
        self.last = rows[-1].copy()
        self._device_events(rows)

    def _device_events(self, rows) -> None:
        """An event for each change of the device's status bits or fault code."""
        if STATUS_COLUMN not in self.col:
            return
        t_col = self.col["time"]
        for row in rows:
            flags = status_flags(row[self.col[STATUS_COLUMN]])
            fault = fault_name(row[self.col[FAULT_COLUMN]])
            if flags != self._flags:
                gone = [f for f in self._flags if f not in flags]
                new = [f for f in flags if f not in self._flags]
                what = ", ".join([f"+{f}" for f in new] + [f"-{f}" for f in gone])
                if self._flags or new != ["CONFIGURED", "ENABLED"]:
                    self._event(float(row[t_col]), "device status", what)
                self._flags = flags
            if fault != self._fault:
                self._event(float(row[t_col]), "device fault", fault or "cleared")
                self._fault = fault

    def add_approach(self, columns: list[str], rows: np.ndarray) -> None:
        with self._lock:
            self.approach_columns = list(columns)
            for row in rows:
                self.approach_seen += 1
                if len(self.approach_rows) < MAX_APPROACH_ROWS:
                    self.approach_rows.append([float(v) for v in row[:len(columns)]])

    def event(self, time: float | None, name: str, what: str) -> None:
        """An event or fault as it fires (the master's event engine, a fault)."""
        with self._lock:
            self._event(time, name, what)

    def _event(self, time, name, what) -> None:
        self.events_seen += 1
        if len(self.events) < MAX_EVENTS:
            self.events.append({"time": time, "name": str(name), "what": str(what)})

    def finish(self, metrics: dict | None, state: str, error: str | None = None) -> None:
        """The run ended: metrics.json's content (the numbers the page then shows)."""
        with self._lock:
            self.final = metrics
            self.state = state
            self.error = error
            if metrics:
                self.max_mrms = {g: metrics["max_mrms"].get(g) for g in self.gimbals}
            if error:
                self._event(self.time, "run stopped", error)

    # reading -----------------------------------------------------------------------------

    @property
    def time(self) -> float | None:
        t = self.last[self.col["time"]]
        return float(t) if math.isfinite(t) else None

    def _pacer(self, name: str) -> int | None:
        v = self.last[self.col[name]]
        return int(v) if math.isfinite(v) else None

    def status(self) -> dict:
        """/api/status: ``scenario``, ``state``, ``time``, ``stop_time``, ``max_mrms`` (per
        gimbal, rad, so far), ``overruns``, ``link`` (metrics.json's counts), and more."""
        with self._lock:
            return json_safe(self._status())

    def _status(self) -> dict:
        final = self.final or {}
        timing = final.get("timing", {})
        link = final.get("link") or {c: self._last_int(col) for c, col in LINK_COLUMNS.items()
                                     if col in self.col}
        overruns = timing.get("overruns", self._pacer("pacer.overruns"))
        return {
            "scenario": self.meta["scenario"], "state": self.state, "time": self.time,
            "start_time": self.meta["start_time"], "stop_time": self.meta["stop_time"],
            "steps_completed": max(self.reached - 1, 0), "steps_planned": self.meta["steps"],
            "max_mrms": dict(self.max_mrms),
            "mrms": {g: self._last_of(self.mrms[g]) for g in self.gimbals},
            "error": {g: self._last_of(self.errors[g]) for g in self.gimbals},
            "goal": self.goal,
            "overruns": overruns,
            "late_overruns": timing.get("late_overruns", self._pacer("pacer.late_overruns")),
            "max_overruns": timing.get("max_overruns", self._pacer("pacer.max_overruns")),
            "paced": bool(self.meta.get("paced")), "hardware": bool(self.meta.get("hardware")),
            "link": link,
            "round_trip": self._last_float(ROUND_TRIP_COLUMN),
            "device": {"status": status_flags(self._last_float(STATUS_COLUMN, math.nan)),
                       "fault": fault_name(self._last_float(FAULT_COLUMN, math.nan))}
            if STATUS_COLUMN in self.col else None,
            "dropped_rows": self.dropped, "events": self.events_seen,
            "approach_samples": self.approach_seen, "message": self.error,
        }

    def _last_of(self, a: np.ndarray) -> float | None:
        if self.reached == 0:
            return None
        v = a[self.reached - 1]
        return float(v) if math.isfinite(v) else None

    def _last_float(self, column: str, default=None):
        if column not in self.col:
            return default
        v = self.last[self.col[column]]
        return float(v) if math.isfinite(v) else default

    def _last_int(self, column: str) -> int | None:
        v = self._last_float(column)
        return None if v is None else int(v)

    def describe(self) -> dict:
        """What the page needs once: the meta, the columns of :meth:`data`'s rows."""
        with self._lock:
            return json_safe({**self.meta, "goal": self.goal,
                              "point_columns": self.point_columns(),
                              "status_names": [f.name for f in p.Status]})

    def point_columns(self) -> list[str]:
        return self.all_columns + [f"{k}.{g}" for g in self.gimbals for k in ("error", "mrms")]

    def data(self, rows_from: int = 0, approach_from: int = 0, events_from: int = 0,
             final: bool = True) -> dict:
        """What is new since the page's last request: points (by position in the kept
        points), approach rows, events, the status and, at the end (and ``final``),
        metrics.json."""
        with self._lock:
            rows_from = max(0, min(rows_from, self.n_points))
            points = self.points[rows_from:self.n_points]
            approach = self.approach_rows[approach_from:]
            return json_safe({
                "rows_from": rows_from, "rows_next": self.n_points,
                "points": points.T.tolist() if len(points) else [],
                "approach_columns": self.approach_columns, "approach_from": approach_from,
                "approach_next": approach_from + len(approach), "approach": approach,
                "events_from": events_from, "events_next": len(self.events),
                "events": self.events[events_from:],
                "status": self._status(), "final": self.final if final else None,
            })


def from_folder(folder: Path) -> RunState:
    """A finished run's state from its files (results.csv, metrics.json, approach.csv):
    ``gimbal view`` of a run folder, never rerun."""
    metrics = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    with (folder / "results.csv").open(encoding="utf-8") as f:
        columns = f.readline().strip().split(",")
    data = np.loadtxt(folder / "results.csv", delimiter=",", skiprows=1, ndmin=2)
    gimbals = metrics.get("gimbal_columns") or gimbal_columns_guess(columns, metrics["max_mrms"])
    state = RunState({
        "scenario": metrics["scenario"], "start_time": metrics["start_time_s"],
        "stop_time": metrics["stop_time_s"], "step": metrics["step_s"],
        "steps": metrics["steps_planned"], "columns": columns, "gimbals": gimbals,
        "mrms_window": metrics["mrms_window_samples"], "hardware": "approach" in metrics,
        "paced": "lateness" in metrics.get("timing", {}),
        "criteria": [c["criterion"] for c in metrics["criteria"]], "folder": str(folder)})
    pacer = np.full((len(data), len(PACER_COLUMNS)), np.nan)
    state.add_rows(np.arange(len(data)), np.hstack([pacer, data]) if len(data) else pacer)
    approach = folder / "approach.csv"
    if approach.exists():
        with approach.open(encoding="utf-8") as f:
            a_columns = f.readline().strip().split(",")
        rows = np.loadtxt(approach, delimiter=",", skiprows=1, ndmin=2)
        state.add_approach(a_columns, rows)
    state.finish(metrics, "finished" if metrics["status"] == "completed" else "failed",
                 metrics.get("error"))
    return state
