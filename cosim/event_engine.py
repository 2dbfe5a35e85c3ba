"""The master's side of ``[[events]]``: fires the events of a running scenario and applies
their faults between outputs and inputs (cosim/events.py declares them, cosim/master.py
calls this only for a scenario that has events: a run without keeps the lean loop).

At each communication point t_n the master calls, in this order:

1. :meth:`EventEngine.begin` before anything steps: the actions due at t_n (``at`` events,
   and those of ``when`` events that fired at t_{n-1}), the faults starting and ending at
   t_n, and the faulted connections whose source has its value for t_n already (every
   source but the components stepped before the row);
2. :meth:`EventEngine.step_first` instead of the master's first group (the controllers in
   Gauss-Seidel): each member steps, then the faulted connections it feeds are evaluated;
3. the row at t_n is recorded (a recorded input shows the value its FMU received);
4. :meth:`EventEngine.after_row`: the ``when`` conditions on that row; a ``stop`` ends the
   run here (:class:`RunStoppedError`), the other actions of a ``when`` event act from t_{n+1};
5. :meth:`EventEngine.step_rest` instead of the master's second group.

A faulted connection's input reads a slot of its own in the shared buffer, which the
engine writes: the output's value with the active faults applied in the order they started
(cosim/signal_faults.py). An FMU that accepts the NaN of a ``nan`` fault stops the run as
one that refuses it does, naming the component and the input.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from cosim.errors import RunStoppedError, StepFailedError
from cosim.events import Event, FaultSpec, FiredEvent
from cosim.master import StepPlan
from cosim.model import Scenario
from cosim.runlog import LogRecord
from cosim.signal_faults import FAULT_KINDS, ActiveFault
from measures.accuracy import MEASURED_AT, MovingRms, setpoint_when_measured

#: the run-log component of the events' records
EVENTS_COMPONENT = "events"
#: fraction of a step within which a time counts as a communication point
TIME_TOLERANCE = 1e-9


@dataclass
class FaultWindow:
    """A fault as it happened in a run.

    Attributes
    ----------
    event : str
        The event that started it.
    kind : str
    target : str
        The connection, or ``hardware link``.
    start : float
        Time of the first point it acted at (s).
    end : float or None
        Time of the first point it no longer acted at (s); None: it lasted to the end of
        the run (or the run stopped first).
    """

    event: str
    kind: str
    target: str
    start: float
    end: float | None = None


def point_at(t: float, t0: float, h: float) -> int:
    """The index of the first communication point at or after ``t`` (s)."""
    return max(0, math.ceil((t - t0) / h - TIME_TOLERANCE))


class _Running:
    """A fault started by an event: the point it ends at (None: the run's end), its record
    and how it acts (None: on the hardware link)."""

    def __init__(self, event: Event, spec: FaultSpec, end: int | None, window: FaultWindow,
                 fault: ActiveFault | None):
        self.event, self.spec, self.end = event, spec, end
        self.window, self.fault = window, fault


class _Watched:
    """A gimbal whose mRMS a condition reads: its buffer slots (set point, position and,
    when its position is measured at another instant than the row's, that instant:
    measures/accuracy.py ``MEASURED_AT``), its streaming mRMS, and the previous row's set
    point and time (the set point when the position was measured lies between the two)."""

    def __init__(self, setpoint: int, position: int, measured_at: int | None, window: int):
        self.setpoint, self.position, self.measured_at = setpoint, position, measured_at
        self.mrms = MovingRms(window)
        self.value = 0.0
        self.previous = (math.nan, math.nan)  # (set point, time) of the previous row

    def error(self, out, t: float) -> float:
        """This row's error set point - position (rad)."""
        setpoint = out[self.setpoint]
        if self.measured_at is not None:
            previous, t_previous = self.previous
            setpoint = float(setpoint_when_measured(previous, setpoint, t_previous, t,
                                                    out[self.measured_at]))
        return setpoint - out[self.position]


class EventEngine:
    """Fires ``scenario.events`` and applies their faults (see the module's docstring).

    Parameters
    ----------
    scenario : Scenario
    out : ctypes double array
        The master's shared buffer; ``fault_slots`` are slots of it.
    slot : dict
        (component, output) -> its index in ``out``.
    fault_slots : dict
        Connection index -> the slot its input reads.
    constants : dict
        (component, input) -> the slot holding an unconnected recorded input's value.
    first, rest : list of str
        The components of the master's two groups, in order (cosim.master.step_groups).
    first_plan, rest_plan : list of tuple
        Their step plans (cosim.master.StepPlan.row).
    step_group : callable
        cosim.master's ``_step_group(plan, out, n, t, sequential=True)``.
    set_value : callable
        ``set_value(component, variable, value)``: an FMI set call on a running instance.
    log : list of LogRecord
        The run log; each fired event adds a record.
    on_event : callable, optional
        Called with each :class:`~cosim.events.FiredEvent` as it fires.
    """

    def __init__(self, scenario: Scenario, out, slot: dict, fault_slots: dict[int, int],
                 constants: dict, first: list[str], rest: list[str], first_plan: list,
                 rest_plan: list, step_group: Callable, set_value: Callable,
                 log: list[LogRecord], on_event: Callable[[FiredEvent], None] | None = None):
        self.scenario = scenario
        self.out = out
        self.slot = slot
        self.t0, self.h = scenario.start_time, scenario.step
        self.first_plan, self.rest_plan = first_plan, rest_plan
        self.step_group = step_group
        self.set_value = set_value
        self.log = log
        self.on_event = on_event
        self.constants = constants
        self.fault_slots = fault_slots
        #: what fired, in order (RunResult.events)
        self.fired: list[FiredEvent] = []
        #: every fault that started (RunResult.faults)
        self.windows: list[FaultWindow] = []
        self._timed: dict[int, list[Event]] = {}
        self._armed: list[tuple[Event, int | None]] = []  # when-events: (event, value slot)
        self._since: dict[int, float] = {}  # armed index -> time its condition began to hold
        self._due: list[Event] = []  # fired at the previous point, acting at this one
        self._running: dict[int, list[_Running]] = {}  # connection index -> its faults
        self._link: list[_Running] = []
        self._observers: dict[int, list[ActiveFault]] = {}  # delay faults, fed every point
        self._events_of_fault: dict[int, ActiveFault] = {}  # id(event) -> its fault
        measured: set[str] = set()  # the gimbals whose mRMS a condition reads
        for event in scenario.events:
            if event.fault is not None and event.fault.connection is not None:
                fault = ActiveFault(event.fault.kind, dict(event.fault.parameters))
                self._events_of_fault[id(event)] = fault
                if fault.observes:
                    self._observers.setdefault(event.fault.connection, []).append(fault)
            if event.at is not None:
                self._timed.setdefault(point_at(event.at, self.t0, self.h), []).append(event)
            else:
                cond = event.when
                if cond.reference is not None:
                    self._armed.append((event, self._value_slot(cond.reference, fault_slots)))
                else:
                    measured.add(cond.gimbal)
                    self._armed.append((event, None))
        from cosim.report import mrms_window

        self._gimbals = {g: _Watched(self._value_slot(sp, fault_slots),
                                     self._value_slot(pos, fault_slots),
                                     slot.get((pos[0], MEASURED_AT)), mrms_window(self.h))
                         for g, (sp, pos) in scenario.gimbals.items() if g in measured}
        conns = scenario.connections
        first_set = set(first)
        # faulted connections evaluated in begin (sources that hold their value for t_n)
        self._early = [(i, slot[(conns[i].source, conns[i].output)], s)
                       for i, s in fault_slots.items() if conns[i].source not in first_set]
        # ... and after the member of the first group that feeds them
        self._after = {name: [(i, slot[(conns[i].source, conns[i].output)], s)
                              for i, s in fault_slots.items() if conns[i].source == name]
                       for name in first}
        # nan faults: connection index -> (target component, input)
        self._targets = {i: (conns[i].target, conns[i].input) for i in fault_slots}
        self._rest_ratio = {p.instance.name: p.ratio for p in map(StepPlan._make, rest_plan)}
        #: each member of the first group: (its plan's row alone, its name, its step ratio)
        self._first_members = [([row], plan.instance.name, plan.ratio)
                               for row, plan in ((r, StepPlan._make(r)) for r in first_plan)]

    def _value_slot(self, ref, fault_slots: dict[int, int]) -> int:
        """The buffer slot holding the value of ``ref`` at each point after the row."""
        if ref in self.slot:
            return self.slot[ref]
        for i, conn in enumerate(self.scenario.connections):
            if (conn.target, conn.input) == ref:
                return fault_slots.get(i, self.slot[(conn.source, conn.output)])
        return self.constants[ref]

    # -- the master's calls ------------------------------------------------------------
    def begin(self, n: int, t: float) -> None:
        """Point ``n`` (time ``t``) before anything steps: due actions, fault starts and
        ends, the faulted connections whose source has its value for t."""
        for run in [r for runs in self._running.values() for r in runs] + self._link:
            if run.end is not None and n >= run.end:
                self._finish(run, t)
        due, self._due = self._due, []
        for event in due:
            self._apply(event, n, t)
        for event in self._timed.pop(n, []):
            self._fire(event, n, t)
        for i, source, target in self._early:
            self._evaluate(i, source, target)

    def step_first(self, n: int, t: float) -> None:
        """The master's first group at point ``n``, one member at a time."""
        for member, name, ratio in self._first_members:
            self.step_group(member, self.out, n, t)
            for i, source, target in self._after[name]:
                self._evaluate(i, source, target)
            if not n % ratio:
                self._refused_nan(name, t)

    def after_row(self, n: int, t: float) -> None:
        """The row at ``t`` is recorded: update the gimbals' mRMS, check the conditions."""
        out = self.out
        for g in self._gimbals.values():
            if n > 0:  # the mRMS counts samples from n = 1, as cosim/report.py does
                g.value = g.mrms.update(g.error(out, t))
            g.previous = (out[g.setpoint], t)
        for k, (event, slot) in enumerate(self._armed):
            if event is None:
                continue
            cond = event.when
            if slot is not None:
                value = out[slot]
            else:
                g = self._gimbals[cond.gimbal]
                value = g.value if cond.measure == "mrms" else g.mrms.maximum
            if not cond.holds(value):
                self._since.pop(k, None)
                continue
            since = self._since.setdefault(k, t)
            if t - since < event.hold - TIME_TOLERANCE * self.h:
                continue
            self._armed[k] = (None, None)  # an event fires once
            self._note(t, event, f"when {cond.text} (value {value:.6g})"
                       + (f", held {t - since:g} s" if event.hold else ""))
            self._fire(event, n, t)

    def step_rest(self, n: int, t: float) -> None:
        """The master's second group at point ``n``."""
        self.step_group(self.rest_plan, self.out, n, t, sequential=False)
        for name, ratio in self._rest_ratio.items():
            if not n % ratio:
                self._refused_nan(name, t)

    # -- actions -----------------------------------------------------------------------
    def _fire(self, event: Event, n: int, t: float) -> None:
        """``event`` fires at point ``n``: log and stop at once; set and fault at once for
        an ``at`` event (nothing has stepped from t yet), from the next point for a ``when``
        event (its condition was read on the row of t, after the first group stepped)."""
        if event.log is not None:
            self._note(t, event, f"log: {event.log}")
        if event.stop is not None:
            self._note(t, event, f"stop: {event.stop}")
            raise RunStoppedError(f"stopped by {event.name} at t = {t:.6g} s: {event.stop}")
        if event.at is not None:
            self._apply(event, n, t)
        elif event.set or event.fault is not None:
            self._due.append(event)

    def _apply(self, event: Event, n: int, t: float) -> None:
        """``event``'s set and fault actions, at point ``n``."""
        for (comp, var), value in event.set.items():
            self.set_value(comp, var, value)
            if (comp, var) in self.constants:
                self.out[self.constants[(comp, var)]] = float(value)
            self._note(t, event, f"set {comp}.{var} = {value!r}")
        if event.fault is not None:
            self._start(event, event.fault, n, t)

    def _start(self, event: Event, spec: FaultSpec, n: int, t: float) -> None:
        h, t0 = self.h, self.t0
        if spec.duration is not None:
            end = point_at(t + spec.duration, t0, h)
        elif spec.until is not None:
            end = point_at(spec.until, t0, h)
        else:
            end = None
        if end is not None and end <= n:
            self._note(t, event, f"fault {spec.kind}: not started, its end ({spec.until:g} s) "
                       "has passed")
            return
        if spec.connection is None:
            target = "hardware link"
        else:
            target = str(self.scenario.connections[spec.connection])
        window = FaultWindow(event.name, spec.kind, target, t)
        self.windows.append(window)
        fault = self._events_of_fault.get(id(event))
        run = _Running(event, spec, end, window, fault)
        lasting = "to the end of the run" if end is None else \
            f"until {self.t0 + end * h:g} s"
        self._note(t, event, f"fault {spec.kind} on {target} {lasting}"
                   + "".join(f", {k} = {v:g}" for k, v in spec.parameters.items()))
        if FAULT_KINDS[spec.kind].on_link:
            self._link_dropout(True)
            self._link.append(run)
        else:
            fault.start()
            self._running.setdefault(spec.connection, []).append(run)

    def _finish(self, run: _Running, t: float) -> None:
        run.window.end = t
        if run.fault is None:
            self._link.remove(run)
            self._link_dropout(False)
        else:
            self._running[run.spec.connection].remove(run)
        self._note(t, run.event, f"end of fault {run.spec.kind} on {run.window.target}")

    def _link_dropout(self, on: bool) -> None:
        from cosim.hardware_swap import HARDWARE_COMPONENT
        from fmus.hardware import LINK_DROPOUT

        self.set_value(HARDWARE_COMPONENT, LINK_DROPOUT, on)

    def _note(self, t: float, event: Event, what: str) -> None:
        fired = FiredEvent(t, event.name, what)
        self.fired.append(fired)
        self.log.append(LogRecord(EVENTS_COMPONENT, f"t = {t:.6g} s: {event.name}: {what}"))
        if self.on_event is not None:
            self.on_event(fired)

    # -- faults ------------------------------------------------------------------------
    def _evaluate(self, i: int, source: int, target: int) -> None:
        out = self.out
        x = out[source]
        for fault in self._observers.get(i, ()):
            fault.observe(x)
        for run in self._running.get(i, ()):
            x = run.fault.apply(x)
        out[target] = x

    def _refused_nan(self, component: str, t: float) -> None:
        """A member stepped with a NaN input of a ``nan`` fault and did not refuse it."""
        for i, runs in self._running.items():
            target, var = self._targets[i]
            if target == component and any(r.spec.kind == "nan" for r in runs) and \
                    math.isnan(self.out[self.fault_slots[i]]):
                raise StepFailedError(component, f"accepted input {var} = nan at t = {t:.6g} "
                                      "s (a fault of kind nan): an FMU must refuse a "
                                      "non-finite input (status fmi2Error)", t)


def faulted_connections(scenario: Scenario) -> list[int]:
    """The indices of the connections a fault acts on (each gets a slot of its own)."""
    return sorted({e.fault.connection for e in scenario.events
                   if e.fault is not None and e.fault.connection is not None})


__all__ = ["EVENTS_COMPONENT", "EventEngine", "FaultWindow",
           "faulted_connections", "point_at"]
