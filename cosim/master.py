"""The co-simulation master: runs a :class:`~cosim.scenario.Scenario` with fmpy's FMU2Slave.

Order of exchange at each communication point t_n = t0 + n h (n = 0 .. N-1):

1. Components whose outputs depend directly on their inputs (ModelStructure dependencies:
   the sampled controllers) take their inputs from the current outputs of their sources
   and step first, in dependency order. Their outputs after the step are the values they
   hold over [t_n, t_n + h): a controller's voltage computed from the set point and the
   position measured at t_n, as the firmware does on the rig.
2. The row of recorded values at t_n is written.
3. Every other component (plants, set points: outputs depend on their state only) takes its
   inputs (the fresh controller outputs among them) and steps from t_n to t_n + h; its
   outputs are then those at t_{n+1}, which the controllers see at the next point: the
   controller sees the measurement the plant produced in the previous step.

That is the Gauss-Seidel order (``algorithm="gauss-seidel"``, the default). With
``algorithm="jacobi"`` every component, the controllers too, takes its inputs from the
outputs at t_n, taken before any of them steps, after the row at t_n is written: what
libcosim and Ecos do (docs/scenarios.md). A controller's voltage then acts one step later
than in Gauss-Seidel (one sample of delay); the master tells the controllers so (their
``delayed_host`` parameter, cosim/model.py ``values_for_host``) and, as libcosim and Ecos,
passes values on in initialisation, so that the first sample's command acts from the start.

A component with step m h steps at every m-th point with step m h and holds its outputs in
between (multi-rate). Each FMU is instantiated once per run and terminated and freed
whatever happens; a failing step stops the run, names the component and keeps the rows
recorded so far. Ctrl-C (SIGINT) or SIGTERM stops the run between two steps: every FMU is
terminated (a hardware FMU disables the drives), no component is blamed and the rows
recorded so far are kept too (``RunResult.interrupted``).

Only an FMI status worse than warning counts as an FMU failure (fmpy's
``FMICallException`` in set-up and tear-down, the status the master checks itself in the
per-step calls), and a NULL instance; any other exception is a bug of the master and
propagates with its traceback.
"""

from __future__ import annotations

import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from ctypes import c_double, c_uint, sizeof
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cosim.errors import CosimError, RunStoppedError, ScenarioError, StepFailedError
from cosim.model import Component, Scenario
from cosim.runlog import LogRecord
from hardware.realtime import PacingError, summarize

__all__ = ["ALGORITHMS", "FMUCallError", "Instance", "Observer", "RunResult", "StepFailedError",
           "record_columns", "run", "step_groups", "stepping_order"]

#: the master algorithms: the default first
ALGORITHMS = ("gauss-seidel", "jacobi")


@dataclass
class RunResult:
    """What a run produced, complete or not.

    Attributes
    ----------
    scenario : Scenario
    columns : list of str
        ``time`` and ``component.variable`` for every recorded variable.
    data : ndarray
        One row per communication point reached (rows after a failure are absent).
    wall_time_s : float
        Wall-clock time of the simulation loop (s).
    error : str or None
        Why the run stopped early, naming the component; None when it completed.
    failed_component : str or None
        The component whose call failed; None when none did (completed, interrupted, or
        stopped by the pacer).
    log : list of LogRecord
        Messages the FMUs logged, by component.
    timing : dict
        Extra per-step statistics from a pacer (real-time runs).
    interrupted : bool
        The user stopped the run (Ctrl-C: SIGINT, or SIGTERM); ``data`` holds the rows
        recorded so far.
    algorithm : str
        The master algorithm of the run (one of :data:`ALGORITHMS`).
    events : list of cosim.events.FiredEvent
        The scenario's events as they fired (time, event, what it did), in order.
    faults : list of cosim.event_engine.FaultWindow
        Every fault that started: when it acted and on what.
    failed_at : float or None
        The communication point (s) of the step that failed; None when none did or the
        failure was in set-up or tear-down.
    """

    scenario: Scenario
    columns: list[str]
    data: np.ndarray
    wall_time_s: float
    error: str | None = None
    failed_component: str | None = None
    log: list[LogRecord] = field(default_factory=list)
    timing: dict = field(default_factory=dict)
    interrupted: bool = False
    algorithm: str = ALGORITHMS[0]
    events: list = field(default_factory=list)
    faults: list = field(default_factory=list)
    failed_at: float | None = None

    @property
    def completed(self) -> bool:
        return self.error is None

    @property
    def simulated_time_s(self) -> float:
        return float(self.data[-1, 0] - self.data[0, 0]) if len(self.data) > 1 else 0.0

    @property
    def real_time_factor(self) -> float | None:
        """Simulated time per wall-clock time (50 means fifty times faster than real time)."""
        if self.wall_time_s <= 0.0 or self.simulated_time_s <= 0.0:
            return None
        return self.simulated_time_s / self.wall_time_s

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]


class FMUCallError(CosimError):
    """fmi2Instantiate returned no instance (fmpy raises a bare ``Exception`` for it)."""

    function = "fmi2Instantiate"
    status = None


def fmu_errors() -> tuple[type[Exception], ...]:
    """The exceptions that mean an FMU call failed: fmpy's FMICallException (a non-ok
    status) and :class:`FMUCallError`. Anything else is a bug of the master."""
    from fmpy.fmi1 import FMICallException

    return FMICallException, FMUCallError


#: the signals that stop a run between two steps, and how the error message names them
STOP_SIGNALS = {signal.SIGINT: "by the user (Ctrl-C)", signal.SIGTERM: "by SIGTERM"}


class Interrupt:
    """Ctrl-C (SIGINT) and SIGTERM as a flag the loop checks between steps, so that they
    never land inside an FMU's code (a pythonfmu FMU runs in this interpreter and would
    report the KeyboardInterrupt as its own failure). After the first, a Ctrl-C raises
    KeyboardInterrupt; a SIGTERM again is ignored (the run is stopping already). Only in
    the main thread (elsewhere signals cannot be caught): there it is inert.

    Attributes
    ----------
    requested : bool
        A signal came.
    cause : str or None
        What the first one was, for messages (:data:`STOP_SIGNALS`).
    """

    def __init__(self):
        self.requested = False
        self.cause: str | None = None
        self._previous: dict[int, object] = {}

    def __enter__(self) -> Interrupt:
        if threading.current_thread() is threading.main_thread():
            for signum in STOP_SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if not self.requested:
            self.cause = STOP_SIGNALS.get(signum, f"by signal {signum}")
        self.requested = True
        signal.signal(signal.SIGINT, signal.default_int_handler)

    def __exit__(self, *exc) -> None:
        for signum, previous in self._previous.items():
            if previous is not None:  # None: a handler not set from Python, cannot restore
                signal.signal(signum, previous)


class StepPlan(NamedTuple):
    """What :func:`_step_group` needs to step one instance, looked up once per run
    (:meth:`Instance.plan`). The per-step loop takes each as a plain tuple in this field
    order (:meth:`row`): CPython unpacks and indexes an exact tuple on a fast path that a
    named tuple misses (as fast as the positional tuple before: bench/events.py,
    docs/performance.md)."""

    instance: Instance
    ratio: int  # its step ratio: stepped at the points n with n % ratio == 0
    h: float  # its macro step, ratio times the scenario's (s)
    timer: list[float] | None  # its step times are appended here (s), or None
    sources: tuple[tuple[int, int], ...]  # (input slot, index in the shared output buffer)
    in_val: Any  # the ctypes array of its connected inputs
    set_real: Callable  # fmi2SetReal
    set_args: tuple | None  # its arguments (None: no connected inputs)
    do_step: Callable  # fmi2DoStep
    component: Any  # the FMU instance (fmi2Component)
    get_real: Callable  # fmi2GetReal
    get_args: tuple | None  # its arguments (None: no outputs read)

    def row(self) -> tuple:
        """The plan as the plain tuple :func:`_step_group` steps."""
        return tuple(self)


#: positions in a :meth:`StepPlan.row` of what the copy of the inputs reads
_RATIO, _SOURCES, _IN_VAL = (StepPlan._fields.index(f) for f in ("ratio", "sources", "in_val"))


class Instance:
    """One instantiated FMU with pre-built value-reference and value arrays for its
    connected inputs and read outputs.

    Set-up and tear-down go through fmpy's FMU2Slave. The per-step calls (:meth:`plan`,
    :func:`_step_group`) are the FMU's own fmi2SetReal, fmi2DoStep and fmi2GetReal from its
    shared library (the ctypes functions, with the argument and return types fmpy gives
    them) on the preallocated arrays, their status checked by the master: one call of each
    per component and step. The read outputs live in a slice of the run's shared output
    buffer (:meth:`prepare`), where the recorder and the components they feed read them.
    """

    def __init__(self, component: Component, unzip_dir: Path, log: list[LogRecord]):
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
            fmi2StepFinishedTYPE,
        )

        self.component = component
        self.name = component.name
        self.fmu = FMU2Slave(guid=component.guid, unzipDirectory=str(unzip_dir),
                             modelIdentifier=component.model_identifier,
                             instanceName=component.name)
        name = component.name

        def logger(env, instance, status, category, message):
            text = message.decode("utf-8", "replace") if message else ""
            record = LogRecord(name, text, status)
            log.append(record)
            if record.is_problem:  # discard, error, fatal: candidates for the failure reason
                self.problems.append(text)

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        callbacks.stepFinished = fmi2StepFinishedTYPE()
        self._callbacks = callbacks  # must outlive the instance (ctypes callbacks)
        self.problems: list[str] = []  # messages the FMU logged with status >= discard
        self.instantiated = False
        self.initialized = False
        self.outputs: list[str] = []
        #: (input slot, index of the source output in the shared output buffer)
        self.sources: list[tuple[int, int]] = []

    def instantiate(self) -> None:
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception:
            if getattr(self.fmu, "component", None) is not None:
                raise  # not the NULL instance fmpy reports with a bare Exception
            raise FMUCallError("fmi2Instantiate returned no instance") from None
        self.instantiated = True

    def prepare(self, input_names: list[str], output_names: list[str], buffer,
                offset: int) -> None:
        """The arrays of the connected inputs ``input_names`` and the read outputs
        ``output_names``; the outputs' values are ``buffer[offset:offset + len]`` (a ctypes
        double array shared by the run's instances)."""
        comp = self.component
        self._in_vr = (c_uint * len(input_names))(
            *(comp.variables[n].value_reference for n in input_names))
        self._in_val = (c_double * len(input_names))()
        self._n_in = len(input_names)
        self.outputs = list(output_names)
        self._out_vr = (c_uint * len(output_names))(
            *(comp.variables[n].value_reference for n in output_names))
        self._n_out = len(output_names)
        self._out_val = (c_double * self._n_out).from_buffer(
            buffer, offset * sizeof(c_double)) if self._n_out else (c_double * 0)()
        dll = self.fmu.dll  # the ctypes functions fmpy loaded (argtypes and restype set)
        self._set_real, self._do_step, self._get_real = \
            dll.fmi2SetReal, dll.fmi2DoStep, dll.fmi2GetReal

    @property
    def values(self) -> list[float]:
        """The current values of :attr:`outputs`."""
        return self._out_val[:]

    def read_outputs(self) -> None:
        """fmi2GetReal of the read outputs through fmpy (its FMICallException on failure)."""
        if self._n_out:
            self.fmu.fmi2GetReal(self.fmu.component, self._out_vr, self._n_out, self._out_val)

    def plan(self, ratio: int, h: float, timer: list[float] | None) -> StepPlan:
        """What :func:`_step_group` needs to step this instance with step ratio ``ratio``
        on the scenario's step ``h`` (s), its step times appended to ``timer`` (or None)."""
        c = self.fmu.component
        set_args = (c, self._in_vr, self._n_in, self._in_val) if self._n_in else None
        get_args = (c, self._out_vr, self._n_out, self._out_val) if self._n_out else None
        return StepPlan(self, ratio, ratio * h, timer, tuple(self.sources), self._in_val,
                        self._set_real, set_args, self._do_step, c, self._get_real, get_args)

    def set_start_values(self, values: dict) -> None:
        comp = self.component
        setters = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                   "Enumeration": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
                   "String": self.fmu.setString}
        for name, value in values.items():
            var = comp.variables[name]
            setters[var.type]([var.value_reference], [value])

    def close(self) -> list[LogRecord]:
        """Terminate and free; returns the problems met (an FMU's failure never raises)."""
        problems = []
        if self.initialized:
            try:
                self.fmu.terminate()
            except fmu_errors() as exc:
                problems.append(LogRecord(self.name, f"terminate failed ({exc})"))
        if self.instantiated:
            try:
                self.fmu.freeInstance()
            except fmu_errors() as exc:
                problems.append(LogRecord(self.name, f"freeInstance failed ({exc})"))
        self.instantiated = self.initialized = False
        return problems


def stepping_order(scenario: Scenario) -> tuple[list[str], list[str]]:
    """(feedthrough components in dependency order, the others in scenario order)."""
    feed = [n for n, c in scenario.components.items() if c.feedthrough]
    others = [n for n, c in scenario.components.items() if not c.feedthrough]
    deps = {n: {c.source for c in scenario.connections if c.target == n and c.source in feed}
            for n in feed}
    ordered: list[str] = []
    while deps:
        ready = [n for n, d in deps.items() if not (d - set(ordered))]
        if not ready:
            loop = " -> ".join(sorted(deps))
            raise ScenarioError([f"{scenario.path}: connections: algebraic loop among "
                                 f"direct-feedthrough components: {loop}"])
        for n in ready:
            ordered.append(n)
            del deps[n]
    return ordered, others


def step_groups(scenario: Scenario, algorithm: str = ALGORITHMS[0]
                ) -> tuple[list[str], list[str]]:
    """(the components stepped before the row at t_n is written, each on the outputs of those
    before it; the components stepped after it, all on the outputs at t_n).

    ``gauss-seidel``: :func:`stepping_order` (the feedthrough components first).
    ``jacobi``: none before; every component after, on the outputs at t_n.
    """
    if algorithm == "jacobi":
        return [], list(scenario.components)
    if algorithm != "gauss-seidel":
        raise ValueError(f"unknown algorithm {algorithm!r} (expected one of "
                         f"{', '.join(ALGORITHMS)})")
    return stepping_order(scenario)


Progress = Callable[[int, int, float], None]
#: ``observer(n, t, row)`` after the row of point n at time t is recorded (``row`` is the
#: run's own array, valid until the call returns: copy what you keep)
Observer = Callable[[int, float, np.ndarray], None]


def record_columns(scenario: Scenario) -> list[str]:
    """A run's columns: ``time`` and ``component.variable`` of each recorded variable."""
    return ["time"] + [f"{c}.{v}" for c, v in scenario.record]


def run(scenario: Scenario, progress: Progress | None = None,
        pacer=None, progress_every: int = 100, timed: tuple[str, ...] = (),
        algorithm: str = ALGORITHMS[0], observer: Observer | None = None,
        on_event=None) -> RunResult:
    """Run ``scenario`` headless.

    Parameters
    ----------
    scenario : Scenario
    progress : callable, optional
        ``progress(n, steps, wall_seconds)`` every ``progress_every`` steps.
    pacer : object, optional
        Real-time pacing (``start(steps)``, ``wait(n)`` before each step n, ``done(n)``
        after it, ``summary()``; see hardware/realtime.py). None: as fast as possible.
    timed : tuple of str
        Components whose every step (inputs, doStep, outputs) is timed (a hardware FMU).
        Median, 99th percentile and maximum go into ``timing["component_step_time"]``.
    algorithm : str
        ``gauss-seidel`` (the default) or ``jacobi`` (:func:`step_groups`).
    observer : callable, optional
        ``observer(n, t, row)`` (:data:`Observer`) after each recorded row, in the loop: it
        must return at once (a live view hands the row on without waiting, monitor/feed.py).
    on_event : callable, optional
        ``on_event(fired)`` with each :class:`cosim.events.FiredEvent` (time, event, what it
        did) as the scenario's events fire, in the master's thread; they are also in
        ``RunResult.events`` and the log.
    """
    feed, others = step_groups(scenario, algorithm)
    names = list(scenario.components)
    index = {n: i for i, n in enumerate(names)}
    log: list[LogRecord] = []
    workdir = Path(tempfile.mkdtemp(prefix="gimbal_run_"))
    instances: list[Instance] = []
    columns = record_columns(scenario)
    rows = np.full((scenario.steps + 1, len(columns)), np.nan)
    reached = 0
    error = failed = failed_at = None
    t_wall0: float | None = None
    timers: dict[int, list[float]] = {index[n]: [] for n in timed}
    engine = None
    with Interrupt() as interrupt:
        try:
            instances = _instantiate(scenario, names, workdir, log, algorithm == "jacobi")
            faulted = _faulted(scenario)
            out, slot, fault_slots = _wire(scenario, instances, index, faulted)
            record, constants = _recorders(scenario, out, slot, fault_slots)
            values = np.frombuffer(out, dtype=np.float64)  # a view of the shared buffer
            time_slot = int(record[0])
            t0, h, steps = scenario.start_time, scenario.step, scenario.steps
            plans = [[instances[index[m]].plan(scenario.components[m].step_ratio, h,
                                               timers.get(index[m])).row() for m in group]
                     for group in (feed, others)]
            feed_plan, other_plan = plans
            if scenario.events:  # else the lean loop, as fast as before events existed
                from cosim.event_engine import EventEngine

                engine = EventEngine(scenario, out, slot, fault_slots, constants, feed,
                                     others, feed_plan, other_plan, _step_group,
                                     _setter(instances, index), log, on_event)
            if pacer is not None and not interrupt.requested:
                pacer.start(steps)
            t_wall0 = time.perf_counter()
            for n in range(steps + 1):
                if interrupt.requested:
                    break
                t = t0 + n * h  # scenario.time(n)
                last = n == steps
                if engine is not None:
                    engine.begin(n, t)
                if not last:
                    if pacer is not None:
                        pacer.wait(n)
                    if engine is None:
                        _step_group(feed_plan, out, n, t)
                    else:
                        engine.step_first(n, t)
                out[time_slot] = t
                np.take(values, record, out=rows[n])
                reached = n + 1
                if engine is not None:
                    engine.after_row(n, t)
                if observer is not None:
                    observer(n, t, rows[n])
                if not last:
                    if engine is None:
                        _step_group(other_plan, out, n, t, sequential=False)
                    else:
                        engine.step_rest(n, t)
                    if pacer is not None:
                        pacer.done(n)
                if progress is not None and (n % progress_every == 0 or last):
                    progress(n, steps, time.perf_counter() - t_wall0)
        except StepFailedError as exc:
            failed, failed_at = exc.component, exc.time
            error = f"{exc.component}: {exc}"
        except PacingError as exc:
            error = f"stopped safely: {exc}"
        except RunStoppedError as exc:
            error = str(exc)
        finally:
            wall = time.perf_counter() - t_wall0 if t_wall0 is not None else 0.0
            for inst in reversed(instances):
                log.extend(inst.close())
            shutil.rmtree(workdir, ignore_errors=True)
        interrupted = interrupt.requested and error is None and reached < scenario.steps + 1
    if interrupted:
        at = f" at t = {scenario.time(reached - 1):.6g} s" if reached else " before the first step"
        error = f"interrupted {interrupt.cause}{at}"
    timing = pacer.summary() if pacer is not None else {}
    if timed and t_wall0 is not None:
        timing["component_step_time"] = {n: summarize(timers[index[n]]) for n in timed}
    if error is not None and failed is not None:
        error += _reason(log, failed, next((i for i in instances if i.name == failed), None))
    return RunResult(scenario, columns, rows[:reached], wall, error, failed, log, timing,
                     interrupted, algorithm,
                     engine.fired if engine is not None else [],
                     engine.windows if engine is not None else [], failed_at)


def _reason(log: list[LogRecord], component: str | None, instance: Instance | None) -> str:
    """The most telling message the failed component logged, as a suffix for the error:
    its first error-level message that is its own text (not the loader's generic 'Fatal py
    exception' line)."""
    if component is None:
        return ""
    candidates = instance.problems if instance is not None else []
    if not candidates:  # an error-level message first (a failed initialisation's reason)
        mine = [m for m in log if m.component == component]
        candidates = [m.text for m in mine if m.is_problem] or [m.text for m in mine]
    own = [m.strip() for m in candidates if m.strip() and
           not m.startswith("Fatal py exception")]
    chosen = own[0] if own else ""
    return f" — {chosen.splitlines()[0]}" if chosen else ""


def _instantiate(scenario: Scenario, names: list[str], workdir: Path, log: list[LogRecord],
                 jacobi: bool = False) -> list[Instance]:
    from fmpy import extract

    instances = []
    unzipped: dict[Path, Path] = {}
    for name in names:
        comp = scenario.components[name]
        if comp.fmu not in unzipped:
            unzipped[comp.fmu] = Path(extract(str(comp.fmu), str(workdir / name)))
        inst = Instance(comp, unzipped[comp.fmu], log)
        instances.append(inst)
        _call(inst, inst.instantiate)
    for inst in instances:
        comp = inst.component
        _call(inst, lambda i=inst: i.fmu.setupExperiment(startTime=scenario.start_time,
                                                        stopTime=scenario.stop_time))
        _call(inst, inst.fmu.enterInitializationMode)
        inst.initialized = True
        _call(inst, lambda i=inst, c=comp: i.set_start_values(c.values_for_host(jacobi)))
    _propagate_initial_values(scenario, instances)
    for inst in instances:
        _call(inst, inst.fmu.exitInitializationMode)
    return instances


def _propagate_initial_values(scenario: Scenario, instances: list[Instance]) -> None:
    """In initialisation mode, the connected outputs to the inputs they feed, as libcosim
    and Ecos do before the first step: as many passes as there are components, or until
    nothing changes. A controller then outputs its first sample's command (fmus/
    controller.py), which a Jacobi step applies from the start. An output that is not yet
    a finite number (the hardware FMU's before it connects) is not passed on."""
    by_name = {inst.name: inst for inst in instances}
    links = []
    for c in scenario.connections:
        source, target = by_name[c.source], by_name[c.target]
        out_var = source.component.variables[c.output]
        in_var = target.component.variables[c.input]
        if out_var.type == in_var.type == "Real":
            links.append((source, out_var.value_reference, target, in_var.value_reference))
    passed: dict[tuple[str, int], float] = {}
    for _ in range(len(instances)):
        changed = False
        for source, out_vr, target, in_vr in links:
            value: list[float] = []
            _call(source, lambda s=source, r=out_vr, v=value: v.extend(s.fmu.getReal([r])))
            key = (target.name, in_vr)
            if not np.isfinite(value[0]) or passed.get(key) == value[0]:
                continue
            passed[key] = value[0]
            _call(target, lambda t=target, r=in_vr, x=value[0]: t.fmu.setReal([r], [x]))
            changed = True
        if not changed:
            break


def _call(inst: Instance, function) -> None:
    """Run one FMU call of ``inst``; an FMU failure becomes :class:`StepFailedError`."""
    try:
        function()
    except fmu_errors() as exc:
        raise StepFailedError(inst.name, f"{getattr(exc, 'function', 'FMI call')} failed "
                         f"({exc})") from None


def _faulted(scenario: Scenario) -> list[int]:
    """The indices of the connections a fault of the scenario's events acts on."""
    if not scenario.events:
        return []
    from cosim.event_engine import faulted_connections

    return faulted_connections(scenario)


def _setter(instances: list[Instance], index: dict[str, int]):
    """``set_value(component, variable, value)`` on a running instance (an event's set)."""
    def set_value(component: str, variable: str, value) -> None:
        inst = instances[index[component]]
        _call(inst, lambda: inst.set_start_values({variable: value}))
    return set_value


def _wire(scenario: Scenario, instances: list[Instance], index: dict[str, int],
          faulted: list[int] = ()):
    """Prepare every instance's input and output arrays and read its outputs once.

    Parameters
    ----------
    faulted : list of int
        Indices of the connections a fault acts on: each input reads a slot of its own,
        which the event engine writes (cosim/event_engine.py).

    Returns
    -------
    (ctypes double array, dict, dict)
        The shared output buffer (every instance's read outputs, one slice each; room
        for :func:`_recorders`'s constants and the faulted connections' slots after them),
        (comp, output) -> its index in it, and connection index -> its fault slot.
    """
    read = {n: [] for n in index}
    for c in scenario.connections:
        if c.output not in read[c.source]:
            read[c.source].append(c.output)
    for comp, var in scenario.record:
        if scenario.components[comp].variables[var].causality == "output" and \
                var not in read[comp]:
            read[comp].append(var)
    slot = {}
    for name, outs in read.items():
        for var in outs:
            slot[(name, var)] = len(slot)
    # after the outputs: the time, a recorded input's start value when no connection
    # feeds it (at most one per recorded variable), and one slot per faulted connection
    first_fault = len(slot) + 1 + len(scenario.record)
    fault_slots = {i: first_fault + k for k, i in enumerate(faulted)}
    buffer = (c_double * (first_fault + len(fault_slots)))()
    offset = 0
    for inst in instances:
        conns = [(i, c) for i, c in enumerate(scenario.connections) if c.target == inst.name]
        inst.prepare([c.input for _, c in conns], read[inst.name], buffer, offset)
        offset += len(read[inst.name])
        inst.sources = [(k, fault_slots.get(i, slot[(c.source, c.output)]))
                        for k, (i, c) in enumerate(conns)]
        _call(inst, inst.read_outputs)
    for i, k in fault_slots.items():  # until the engine writes them: the outputs' values
        conn = scenario.connections[i]
        buffer[k] = buffer[slot[(conn.source, conn.output)]]
    return buffer, slot, fault_slots


def _recorders(scenario: Scenario, buffer, slot: dict, fault_slots: dict | None = None
               ) -> tuple[np.ndarray, dict]:
    """The indices into ``buffer`` of a row (time first, then the recorded variables, in
    column order), and (component, input) -> slot of each recorded unconnected input;
    writes the time's slot (0 here) and the constants the row holds. A recorded input fed
    by a faulted connection reads the fault's slot: the value its FMU received."""
    time_slot = len(slot)
    buffer[time_slot] = 0.0
    indices = [time_slot]
    constants = {}
    free = time_slot + 1
    fault_slots = fault_slots or {}
    for comp, var in scenario.record:
        info = scenario.components[comp].variables[var]
        if info.causality == "output":
            indices.append(slot[(comp, var)])
        else:  # an input: the value the master feeds it (connection or start value)
            source = next(((i, c) for i, c in enumerate(scenario.connections)
                           if c.target == comp and c.input == var), None)
            if source is not None:
                i, c = source
                indices.append(fault_slots.get(i, slot[(c.source, c.output)]))
            else:
                buffer[free] = float(scenario.components[comp].start.get(var, np.nan))
                constants[(comp, var)] = free
                indices.append(free)
                free += 1
    return np.array(indices, dtype=np.intp), constants


def _step_group(plan: list[tuple], out, n: int, t: float,
                sequential: bool = True) -> None:
    """Step the members of ``plan`` (:meth:`StepPlan.row` of each, in order) that are due at
    point ``n`` from ``t`` over their macro step; ``out`` is the shared output buffer.

    ``sequential`` (the direct-feedthrough group, in dependency order): each member reads
    its inputs just before its step, so it sees what the members before it computed for
    ``t``. Otherwise (the components without feedthrough) every member's inputs are the
    outputs at ``t``, taken before any of them steps: a step-test FMU stepped first must
    not hand the plant the voltage of ``t + h`` for the interval from ``t``.
    """
    if not sequential:
        for entry in plan:
            if not n % entry[_RATIO]:
                in_val = entry[_IN_VAL]
                for k, j in entry[_SOURCES]:
                    in_val[k] = out[j]
    clock = time.perf_counter
    for (inst, ratio, h, timer, sources, in_val, set_real, set_args, do_step, c, get_real,
         get_args) in plan:  # StepPlan's fields
        if n % ratio:
            continue
        t_start = clock() if timer is not None else 0.0
        if sequential:
            for k, j in sources:
                in_val[k] = out[j]
        status = set_real(*set_args) if set_args is not None else 0
        if status <= 1:  # fmi2OK or fmi2Warning: go on, as fmpy does
            status = do_step(c, t, h, 1)
            if status <= 1 and get_args is not None:
                status = get_real(*get_args)
        if status > 1:
            kind = {2: "discard", 3: "error", 4: "fatal"}.get(status, "failure")
            raise StepFailedError(inst.name, f"step at t = {t:.6g} s failed ({kind})", t)
        if timer is not None:
            timer.append(clock() - t_start)
