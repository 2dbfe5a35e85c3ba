"""``[[events]]`` of a scenario file (docs/scenarios.md): when something happens during a
run (``at`` a time, or ``when`` a condition holds, ``for`` a while) and what it does
(``set`` tunable parameters or inputs, ``log`` a line, start a ``fault``, ``stop`` the run).

:data:`EVENT_KEYS` and :data:`CONDITION_OPERANDS` declare the keys and the forms once: the
loader checks against them (:func:`load_events`, every problem with the file, the event's
index and the key), cosim/event_engine.py carries them out, and the reference table of
docs/scenarios.md is generated from them (``gimbal docs``). The fault kinds are
cosim/signal_faults.py's.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from cosim.criteria import OPERATORS, Criterion, is_device_criterion
from cosim.model import Component, Connection, Reference
from cosim.problems import Problems, a, check_keys, number, type_problem
from cosim.signal_faults import COMMON_KEYS, FAULT_KINDS
from cosim.wiring import CONNECTION, BrokenReferenceError, reference


@dataclass(frozen=True)
class EventKey:
    """One key of an ``[[events]]`` table.

    Attributes
    ----------
    name : str
    role : str
        ``trigger`` (exactly one of these), ``option`` or ``action`` (at least one).
    doc : str
    example : str
        The key with a value, as TOML (docs and tests).
    """

    name: str
    role: str
    doc: str
    example: str


#: every key of an ``[[events]]`` table, in the order the docs list them
EVENT_KEYS: dict[str, EventKey] = {k.name: k for k in (
    EventKey("at", "trigger", "fires at the first communication point at or after this time "
             "(s, within the run)", "at = 1.5"),
    EventKey("when", "trigger", "fires at the first communication point where the condition "
             "holds: `<operand> <op> <number>`, op one of " + ", ".join(OPERATORS)
             + "; checked on the row recorded at each point",
             'when = "inner_plant.position > 5.0"'),
    EventKey("for", "option", "with `when`: the condition must hold this long (s) first",
             "for = 0.05"),
    EventKey("name", "option", "the event's name in the log and events.csv (default "
             "`events[i]`)", 'name = "kP step"'),
    EventKey("set", "action", "set tunable parameters or unconnected inputs: `component.variable` "
             "= value", 'set = { "outer_controller.kP" = 150.0 }'),
    EventKey("log", "action", "a line in the run log and events.csv",
             'log = "inner gimbal near its upper stop"'),
    EventKey("fault", "action", "start a fault (kinds below)",
             'fault = { connection = "inner_plant.position -> inner_controller.position", '
             'kind = "stuck", duration = 0.3 }'),
    EventKey("stop", "action", "end the run here with this reason; the run fails",
             'stop = "outer gimbal lost the flare"'),
)}
TRIGGERS = tuple(k for k, v in EVENT_KEYS.items() if v.role == "trigger")
ACTIONS = tuple(k for k, v in EVENT_KEYS.items() if v.role == "action")

#: what a ``when`` condition may compare with a number: (form, meaning)
CONDITION_OPERANDS = (
    ("component.variable", "a recorded or connected variable (an input: the value it "
     "receives, faults applied)"),
    ("mrms.<gimbal>", "the gimbal's moving RMS (4.3) of set point minus position now (rad)"),
    ("max_mrms.<gimbal>", "the largest moving RMS of the gimbal so far (rad)"),
)
#: the gimbal measures a condition may use (the heads of :data:`CONDITION_OPERANDS`)
GIMBAL_MEASURES = ("mrms", "max_mrms")
_CONDITION = re.compile(r"^\s*([A-Za-z_][\w.\[\]]*)\s*(<=|>=|<|>)\s*(\S+)\s*$")


@dataclass(frozen=True)
class Condition:
    """A ``when`` condition.

    Attributes
    ----------
    text : str
    reference : (str, str) or None
        The variable compared; None for a gimbal measure.
    gimbal, measure : str or None
        The gimbal and measure (``mrms``, ``max_mrms``) compared; None for a variable.
    op : str
    limit : float
    """

    text: str
    reference: Reference | None
    gimbal: str | None
    measure: str | None
    op: str
    limit: float

    def holds(self, value: float) -> bool:
        return OPERATORS[self.op](value, self.limit)


@dataclass(frozen=True)
class FaultSpec:
    """A fault an event starts.

    Attributes
    ----------
    kind : str
        One of cosim/signal_faults.py's ``FAULT_KINDS``.
    connection : int or None
        Index into ``Scenario.connections`` (None: a fault on the hardware link).
    parameters : dict
        The kind's parameters.
    duration, until : float or None
        How long (s) or until when (s); both None: to the end of the run.
    """

    kind: str
    connection: int | None
    parameters: dict[str, float]
    duration: float | None = None
    until: float | None = None


@dataclass(frozen=True)
class Event:
    """One ``[[events]]`` table, checked.

    Attributes
    ----------
    name : str
    at : float or None
        The time it fires (s); None for a ``when`` event.
    when : Condition or None
    hold : float
        ``for``: how long the condition must hold (s).
    set : dict
        ``(component, variable) -> value``.
    log, stop : str or None
    fault : FaultSpec or None
    """

    name: str
    at: float | None = None
    when: Condition | None = None
    hold: float = 0.0
    set: dict[Reference, Any] = field(default_factory=dict)
    log: str | None = None
    fault: FaultSpec | None = None
    stop: str | None = None


@dataclass(frozen=True)
class FiredEvent:
    """An event as it fired during a run: what the run log, ``DIR/events.csv`` and an
    ``on_event`` subscriber of :func:`cosim.master.run` get.

    Attributes
    ----------
    time : float
        Simulated time (s) of the communication point it fired at.
    event : str
        The event's name (``events[i]`` unless it has one), or ``device`` for a fault the
        hardware reported.
    what : str
        What it did, for people (``set outer_controller.kP = 150``).
    """

    time: float
    event: str
    what: str


@dataclass
class RunTimes:
    """The run's times, for the checks (s)."""

    start: float
    stop: float
    step: float


def needs_hardware(raw: dict) -> str | None:
    """Why a scenario (its raw TOML) can run only with ``--hardware``: a fault on the
    hardware link or a criterion on the device's faults; None when it can run without."""
    events = raw.get("events", [])
    for i, event in enumerate(events if isinstance(events, list) else []):
        fault = event.get("fault") if isinstance(event, dict) else None
        kind = FAULT_KINDS.get(fault.get("kind")) if isinstance(fault, dict) else None
        if kind is not None and kind.on_link:
            return f"events[{i}].fault: {kind.name} acts on the hardware link"
    head = raw.get("scenario", {})
    criteria = head.get("criteria", []) if isinstance(head, dict) else []
    for i, text in enumerate(criteria if isinstance(criteria, list) else []):
        if is_device_criterion(text):
            return f"scenario.criteria[{i}]: {text.strip()} is about the device"
    return None


def load_events(problems: Problems, raw: Any, times: RunTimes | None,
                components: dict[str, Component], connections: list[Connection],
                record: list[Reference], gimbals: dict[str, tuple[Reference, Reference]],
                broken: set[str], replaced: set[str], hardware: bool) -> list[Event]:
    """``[[events]]``: every event checked against the parsed scenario (before any
    ``--hardware`` swap).

    Parameters
    ----------
    problems : Problems
    raw : list of dict
        The ``events`` array of tables.
    times : RunTimes or None
        None when the scenario's times are invalid (reported already).
    components, connections, record, gimbals
        The scenario's parsed parts.
    broken : set of str
        Components whose FMU failed to load (references to them reported already).
    replaced : set of str
        Components that ``--hardware`` replaces (an event cannot set them).
    hardware : bool
        The run is against the hardware (``--hardware``).
    """
    if not isinstance(raw, list):
        problems.add("events", "expected an array of tables: [[events]]")
        return []
    fed = {(c.target, c.input) for c in connections}
    known = set(record) | {(c.source, c.output) for c in connections} | fed
    events = []
    for i, table in enumerate(raw):
        key = f"events[{i}]"
        if not isinstance(table, dict):
            problems.add(key, "expected a table ([[events]]) with 'at' or 'when' and an action")
            continue
        check_keys(problems, key, table, set(EVENT_KEYS))
        event = _load_event(problems, key, table, times, components, connections, gimbals,
                            broken, replaced, hardware, known, fed, record)
        if event is not None:
            events.append(event)
    return events


def _load_event(problems, key, table, times, components, connections, gimbals, broken,
                replaced, hardware, known, fed, record) -> Event | None:
    before = len(problems.items)
    triggers = [t for t in TRIGGERS if t in table]
    if len(triggers) != 1:
        problems.add(key, "expected exactly one of " + " or ".join(f"'{t}'" for t in TRIGGERS)
                     + (f", got {' and '.join(triggers)}" if triggers else ""))
    if not any(k in table for k in ACTIONS):
        problems.add(key, "expected at least one action: " + ", ".join(ACTIONS))
    name = table.get("name", key)
    if not isinstance(name, str) or not name:
        problems.add(f"{key}.name", f"expected a non-empty string, got {name!r}")
        name = key
    at = None
    if "at" in table:
        at = number(problems, f"{key}.at", table["at"])
        if at is not None and times is not None:
            _within(problems, f"{key}.at", at, times)
    when = None
    if "when" in table:
        when = _condition(problems, f"{key}.when", table["when"], components, gimbals, broken,
                          known, record)
    hold = 0.0
    if "for" in table:
        if "when" not in table:
            problems.add(f"{key}.for", "applies only to a 'when' event")
        value = number(problems, f"{key}.for", table["for"])
        if value is not None and value < 0:
            problems.add(f"{key}.for", f"expected a duration >= 0 s, got {value!r}")
        hold = value or 0.0
    settings = _settings(problems, f"{key}.set", table.get("set", {}), components, broken,
                         replaced, fed)
    texts = {}
    for action in ("log", "stop"):
        if action in table:
            text = table[action]
            if not isinstance(text, str) or not text.strip():
                problems.add(f"{key}.{action}", f"expected a non-empty string, got {text!r}")
            else:
                texts[action] = text.strip()
    fault = None
    if "fault" in table:
        fault = _fault(problems, f"{key}.fault", table["fault"], at, times, components,
                       connections, broken, hardware)
    if len(problems.items) > before:
        return None
    return Event(name, at, when, hold, settings, texts.get("log"), fault, texts.get("stop"))


def _within(problems: Problems, key: str, t: float, times: RunTimes) -> bool:
    if t < times.start - 1e-9 * times.step or t > times.stop + 1e-9 * times.step:
        problems.add(key, f"{t:g} s is outside the run ({times.start:g} to {times.stop:g} s)")
        return False
    return True


def _condition(problems, key, text, components, gimbals, broken, known, record
               ) -> Condition | None:
    match = _CONDITION.match(text) if isinstance(text, str) else None
    forms = " or ".join(f"'{form}'" for form, _ in CONDITION_OPERANDS)
    if match is None:
        problems.add(key, f"expected '<operand> <op> <number>' (operand {forms}; op one of "
                     f"{', '.join(OPERATORS)}), got {text!r}")
        return None
    operand, op, limit_text = match.groups()
    try:
        limit = float(limit_text)
    except ValueError:
        problems.add(key, f"{text!r}: {limit_text!r} is not a number")
        return None
    if not math.isfinite(limit):
        problems.add(key, f"{text!r}: expected a finite number, got {limit_text!r}")
        return None
    head, _, rest = operand.partition(".")
    if head in GIMBAL_MEASURES:
        if rest not in gimbals:
            problems.add(key, f"{text!r}: unknown gimbal {rest!r} (known: "
                         f"{', '.join(sorted(gimbals)) or 'none defined in [gimbals]'})")
            return None
        missing = [".".join(r) for r in gimbals[rest] if r not in record]
        if missing:
            problems.add(key, f"{text!r}: the gimbal's {' and '.join(missing)} must be "
                         "recorded (scenario.record)")
            return None
        return Condition(text.strip(), None, rest, head, op, limit)
    try:
        ref = reference(problems, key, operand, components, broken)
    except BrokenReferenceError:
        return None
    if ref is None:
        return None
    if ref not in known:
        problems.add(key, f"{text!r}: {operand} is neither recorded nor connected (expected a "
                     "variable of scenario.record or of a connection)")
        return None
    return Condition(text.strip(), ref, None, None, op, limit)


def _settings(problems, key, raw, components, broken, replaced, fed) -> dict[Reference, Any]:
    if not isinstance(raw, dict):
        problems.add(key, "expected a table \"component.variable\" = value")
        return {}
    out = {}
    for text, value in raw.items():
        where = f"{key}.{text}" if "." not in text else f'{key}."{text}"'
        try:
            ref = reference(problems, where, text, components, broken)
        except BrokenReferenceError:
            continue
        if ref is None:
            continue
        comp, var = ref
        info = components[comp].variables[var]
        if comp in replaced:
            problems.add(where, f"{comp} is replaced by the hardware (--hardware)")
        elif info.causality == "parameter" and info.variability != "tunable":
            tunable = [v.name for v in components[comp].variables.values()
                       if v.causality == "parameter" and v.variability == "tunable"]
            problems.add(where, f"{text} is a {info.variability} parameter, which cannot change "
                         "during a run; an event may set tunable parameters ("
                         + (", ".join(tunable) if tunable else f"{comp} has none")
                         + ") and unconnected inputs")
        elif info.causality == "input" and ref in fed:
            problems.add(where, f"{text} is a connected input (its value comes from the "
                         "connection; a fault on the connection changes it)")
        elif info.causality not in ("parameter", "input"):
            problems.add(where, f"{text} is {a(info.causality)}; an event may set tunable "
                         "parameters and unconnected inputs")
        elif (why := type_problem(info, value)) is not None:
            problems.add(where, why)
        else:
            out[ref] = value
    return out


def _fault(problems, key, raw, at, times, components, connections, broken, hardware
           ) -> FaultSpec | None:
    if not isinstance(raw, dict):
        problems.add(key, "expected a table with 'kind' (" + ", ".join(FAULT_KINDS) + ")")
        return None
    kind = FAULT_KINDS.get(raw.get("kind"))
    if kind is None:
        problems.add(f"{key}.kind", f"expected one of {', '.join(FAULT_KINDS)}, got "
                     f"{raw.get('kind')!r}")
        return None
    names = {p.name for p in kind.parameters}
    allowed = set(COMMON_KEYS) - ({"connection"} if kind.on_link else set()) | names
    check_keys(problems, key, raw, allowed)
    before = len(problems.items)
    index = None
    if kind.on_link:
        if not hardware:
            problems.add(key, f"{kind.name} acts on the hardware link: run with --hardware URL")
    elif "connection" not in raw:
        problems.add(f"{key}.connection", "missing (expected 'component.output -> "
                     "component.input', one of the scenario's connections)")
    else:
        index = _connection(problems, f"{key}.connection", raw["connection"], connections,
                            broken)
    parameters = {}
    for p in kind.parameters:
        if p.name not in raw:
            problems.add(f"{key}.{p.name}", f"missing: {kind.name} needs {p.name} ({p.doc})")
            continue
        value = _parameter(problems, f"{key}.{p.name}", raw[p.name], p.check)
        if value is not None:
            parameters[p.name] = value
    if {"low", "high"} <= set(parameters) and not parameters["low"] < parameters["high"]:
        problems.add(f"{key}.high", f"expected high above low ({parameters['low']:g})")
    duration = until = None
    if "duration" in raw and "until" in raw:
        problems.add(key, "expected 'duration' or 'until', not both")
    if "duration" in raw:
        duration = number(problems, f"{key}.duration", raw["duration"], positive=True)
        if duration is not None and at is not None and times is not None and \
                at + duration > times.stop + 1e-9 * times.step:
            problems.add(f"{key}.duration", f"the fault would end at {at + duration:g} s, after "
                         f"the run ({times.stop:g} s); leave duration out for a fault to the end")
    elif kind.on_link:
        problems.add(f"{key}.duration", f"missing: {kind.name} needs a duration (s)")
    if "until" in raw:
        until = number(problems, f"{key}.until", raw["until"])
        if until is not None and times is not None and _within(problems, f"{key}.until", until,
                                                                times):
            if at is not None and until <= at:
                problems.add(f"{key}.until", f"{until:g} s is not after the event's time "
                             f"({at:g} s)")
    if len(problems.items) > before:
        return None
    return FaultSpec(kind.name, index, parameters, duration, until)


def _parameter(problems: Problems, key: str, value: Any, check: str) -> float | None:
    if check in ("count", "seed"):
        low = 1 if check == "count" else 0
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            problems.add(key, f"expected an integer >= {low}, got {value!r}")
            return None
        return value
    return number(problems, key, value, positive=check == "positive")


def _connection(problems, key, text, connections, broken) -> int | None:
    match = CONNECTION.match(text) if isinstance(text, str) else None
    if match is None:
        problems.add(key, f"expected 'component.output -> component.input', got {text!r}")
        return None
    src, out, dst, inp = match.groups()
    if src in broken or dst in broken:
        return None
    wanted = Connection(src, out, dst, inp)
    for i, conn in enumerate(connections):
        if conn == wanted:
            return i
    listed = "; ".join(str(c) for c in connections) or "none"
    problems.add(key, f"no connection {str(wanted)!r} in the scenario (its connections: "
                 f"{listed})")
    return None


def rename_events(events: list[Event], rename: Callable[[Reference], Reference]
                  ) -> list[Event]:
    """The events with their references renamed (``--hardware``'s swap)."""
    out = []
    for event in events:
        when = event.when
        if when is not None and when.reference is not None:
            when = replace(when, reference=rename(when.reference))
        out.append(replace(event, when=when))
    return out


def check_criteria(problems: Problems, criteria: list[tuple[int, Criterion]],
                   record: list[Reference], events: list[Event], times: RunTimes | None,
                   hardware: bool) -> None:
    """What a criterion needs from the rest of the scenario: a bound's variable recorded
    and its window within the run, a fault among the events for ``recovery``, the
    hardware for ``event("NAME")``."""
    recorded = {".".join(r) for r in record}
    for i, c in criteria:
        key = f"scenario.criteria[{i}]"
        if c.device_event is not None and not hardware:
            problems.add(key, f"{c.text!r} is about the device's faults: run with --hardware "
                         "URL")
        if c.variable is not None and c.variable not in recorded:
            problems.add(key, f"{c.text!r}: {c.variable} is not recorded (expected a variable "
                         "of scenario.record)")
        if c.window is not None and times is not None:
            for t in c.window:
                _within(problems, f"{key} (window)", t, times)
        if c.metric.startswith("recovery.") and not any(e.fault for e in events):
            problems.add(key, f"{c.text!r}: recovery is measured from the end of the last "
                         "fault, and no event starts one")


def rename_criteria(criteria: list[Criterion], rename: Callable[[Reference], Reference]
                    ) -> list[Criterion]:
    """The criteria with their bound variables renamed (``--hardware``'s swap)."""
    out = []
    for c in criteria:
        if c.variable is not None:
            comp, _, var = c.variable.partition(".")
            c = replace(c, variable=".".join(rename((comp, var))))
        out.append(c)
    return out
