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
than in Gauss-Seidel (one sample of delay).

A component with step m h steps at every m-th point with step m h and holds its outputs in
between (multi-rate). Each FMU is instantiated once per run and terminated and freed
whatever happens; a failing step stops the run, names the component and keeps the rows
recorded so far. Ctrl-C (SIGINT) or SIGTERM stops the run between two steps: every FMU is
terminated (a hardware FMU disables the drives), no component is blamed and the rows
recorded so far are kept too (``RunResult.interrupted``).

Only fmpy's ``FMICallException`` (and a NULL instance) count as an FMU failure; any other
exception is a bug of the master and propagates with its traceback.
"""

from __future__ import annotations

import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from ctypes import c_double, c_uint
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.errors import CosimError, ScenarioError, StepFailedError
from cosim.model import Component, Scenario
from cosim.runlog import LogRecord
from hardware.realtime import PacingError, summarize

__all__ = ["ALGORITHMS", "FMUCallError", "Instance", "RunResult", "StepFailedError", "run",
           "step_groups", "stepping_order"]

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


class Instance:
    """One instantiated FMU with pre-built value-reference arrays for its connected
    inputs and read outputs (fmpy's low-level calls, without per-call conversions)."""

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
        self.inputs: list[tuple[int, int]] = []   # (source instance index, source slot)
        self.outputs: list[str] = []
        self.values: list[float] = []              # current values of self.outputs
        self.input_values: list[float] = []

    def instantiate(self) -> None:
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception:
            if getattr(self.fmu, "component", None) is not None:
                raise  # not the NULL instance fmpy reports with a bare Exception
            raise FMUCallError("fmi2Instantiate returned no instance") from None
        self.instantiated = True

    def prepare(self, input_names: list[str], output_names: list[str]) -> None:
        comp = self.component
        self._in_vr = (c_uint * len(input_names))(
            *(comp.variables[n].value_reference for n in input_names))
        self._in_val = (c_double * len(input_names))()
        self._n_in = len(input_names)
        self.outputs = list(output_names)
        self._out_vr = (c_uint * len(output_names))(
            *(comp.variables[n].value_reference for n in output_names))
        self._out_val = (c_double * len(output_names))()
        self._n_out = len(output_names)
        self.values = [0.0] * len(output_names)

    def set_inputs(self, values: list[float]) -> None:
        if self._n_in:
            self._in_val[:] = values
            self.fmu.fmi2SetReal(self.fmu.component, self._in_vr, self._n_in, self._in_val)
        self.input_values = values

    def read_outputs(self) -> None:
        if self._n_out:
            self.fmu.fmi2GetReal(self.fmu.component, self._out_vr, self._n_out, self._out_val)
            self.values = self._out_val[:]

    def do_step(self, t: float, h: float) -> None:
        self.fmu.fmi2DoStep(self.fmu.component, t, h, 1)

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


def run(scenario: Scenario, progress: Progress | None = None,
        pacer=None, progress_every: int = 100, timed: tuple[str, ...] = (),
        algorithm: str = ALGORITHMS[0]) -> RunResult:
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
    """
    feed, others = step_groups(scenario, algorithm)
    names = list(scenario.components)
    index = {n: i for i, n in enumerate(names)}
    log: list[LogRecord] = []
    workdir = Path(tempfile.mkdtemp(prefix="gimbal_run_"))
    instances: list[Instance] = []
    columns = ["time"] + [f"{c}.{v}" for c, v in scenario.record]
    rows = np.full((scenario.steps + 1, len(columns)), np.nan)
    reached = 0
    error = failed = None
    t_wall0: float | None = None
    timers: dict[int, list[float]] = {index[n]: [] for n in timed}
    with Interrupt() as interrupt:
        try:
            instances = _instantiate(scenario, names, workdir, log)
            slot = _wire(scenario, instances, index)
            readers = _recorders(scenario, instances, index, slot)
            h = scenario.step
            feed_i = [index[n] for n in feed]
            other_i = [index[n] for n in others]
            ratios = [scenario.components[n].step_ratio for n in names]
            if pacer is not None and not interrupt.requested:
                pacer.start(scenario.steps)
            t_wall0 = time.perf_counter()
            for n in range(scenario.steps + 1):
                if interrupt.requested:
                    break
                t = scenario.time(n)
                last = n == scenario.steps
                if pacer is not None and not last:
                    pacer.wait(n)
                if not last:
                    _step_group(instances, feed_i, ratios, n, t, h, timers)
                rows[n, 0] = t
                rows[n, 1:] = [read() for read in readers]
                reached = n + 1
                if not last:
                    _step_group(instances, other_i, ratios, n, t, h, timers, sequential=False)
                    if pacer is not None:
                        pacer.done(n)
                if progress is not None and (n % progress_every == 0 or last):
                    progress(n, scenario.steps, time.perf_counter() - t_wall0)
        except StepFailedError as exc:
            failed = exc.component
            error = f"{exc.component}: {exc}"
        except PacingError as exc:
            error = f"stopped safely: {exc}"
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
                     interrupted, algorithm)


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


def _instantiate(scenario: Scenario, names: list[str], workdir: Path, log: list[LogRecord]
                 ) -> list[Instance]:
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
        _call(inst, lambda i=inst, c=comp: i.set_start_values({**c.parameters, **c.start}))
        _call(inst, inst.fmu.exitInitializationMode)
    return instances


def _call(inst: Instance, function) -> None:
    """Run one FMU call of ``inst``; an FMU failure becomes :class:`StepFailedError`."""
    try:
        function()
    except fmu_errors() as exc:
        raise StepFailedError(inst.name, f"{getattr(exc, 'function', 'FMI call')} failed "
                         f"({exc})") from None


def _wire(scenario: Scenario, instances: list[Instance], index: dict[str, int]
          ) -> dict[tuple[str, str], tuple[int, int]]:
    """Prepare every instance's input/output arrays; returns (comp, output) -> slot."""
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
        for j, var in enumerate(outs):
            slot[(name, var)] = (index[name], j)
    for inst in instances:
        conns = [c for c in scenario.connections if c.target == inst.name]
        inst.prepare([c.input for c in conns], read[inst.name])
        inst.inputs = [slot[(c.source, c.output)] for c in conns]
        _call(inst, inst.read_outputs)
    return slot


def _recorders(scenario: Scenario, instances: list[Instance], index: dict[str, int],
               slot: dict) -> list[Callable[[], float]]:
    readers = []
    for comp, var in scenario.record:
        info = scenario.components[comp].variables[var]
        if info.causality == "output":
            i, j = slot[(comp, var)]
            readers.append(lambda i=i, j=j: instances[i].values[j])
        else:  # an input: the value the master feeds it (connection or start value)
            source = next((c for c in scenario.connections
                           if c.target == comp and c.input == var), None)
            if source is not None:
                i, j = slot[(source.source, source.output)]
                readers.append(lambda i=i, j=j: instances[i].values[j])
            else:
                value = float(scenario.components[comp].start.get(var, np.nan))
                readers.append(lambda value=value: value)
    return readers


def _step_group(instances: list[Instance], members: list[int], ratios: list[int], n: int,
                t: float, h: float, timers: dict[int, list[float]],
                sequential: bool = True) -> None:
    """Step ``members`` from ``t`` over their macro step.

    ``sequential`` (the direct-feedthrough group, in dependency order): each member reads
    its inputs just before its step, so it sees what the members before it computed for
    ``t``. Otherwise (the components without feedthrough) every member's inputs are the
    outputs at ``t``, taken before any of them steps: a step-test FMU stepped first must
    not hand the plant the voltage of ``t + h`` for the interval from ``t``.
    """
    due = [i for i in members if not n % ratios[i]]
    frozen = {} if sequential else {
        i: [instances[a].values[b] for a, b in instances[i].inputs] for i in due}
    for i in due:
        ratio = ratios[i]
        inst = instances[i]
        timer = timers.get(i)
        t_start = time.perf_counter() if timer is not None else 0.0
        try:
            inst.set_inputs(frozen[i] if i in frozen else
                            [instances[a].values[b] for a, b in inst.inputs])
            inst.do_step(t, ratio * h)
            inst.read_outputs()
            if timer is not None:
                timer.append(time.perf_counter() - t_start)
        except fmu_errors() as exc:
            status = getattr(exc, "status", None)
            kind = {1: "warning", 2: "discard", 3: "error", 4: "fatal"}.get(status, "failure")
            raise StepFailedError(inst.name, f"step at t = {t:.6g} s failed ({kind})") from None
