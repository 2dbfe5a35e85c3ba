"""Scenario files: TOML that composes FMUs into a co-simulation (docs/scenarios.md).

The loader checks everything before anything runs and reports every problem at once, each
with the file, the key and what was expected. The parts live in their own modules:

- :mod:`cosim.fmu_files`: FMU lookup and model descriptions;
- :mod:`cosim.components`, :mod:`cosim.component_checks`: ``[components.<name>]``;
- :mod:`cosim.wiring`: references and connections;
- :mod:`cosim.recording`: ``record``, ``[log]`` and the size of the recording;
- :mod:`cosim.overrides`: ``--set``;
- :mod:`cosim.hardware_swap`: ``--hardware``;
- :mod:`cosim.model`: the parsed :class:`Scenario`; :mod:`cosim.errors`: the errors.

The names importers used from this module are re-exported here.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cosim.components import COMPONENT_KEYS, load_component
from cosim.criteria import load_criteria
from cosim.errors import ScenarioError
from cosim.events import RunTimes, check_criteria, load_events, rename_criteria, rename_events
from cosim.fmu_files import (
    FMU_DIR_ENV,
    REPO_FMU_DIR,
    VariableInfo,
    fmu_directories,
    read_variables,
    resolve_fmu,
)
from cosim.hardware_swap import (
    APPROACH_KEY,
    HARDWARE_CHANNELS,
    HARDWARE_COMPONENT,
    HARDWARE_FMU,
    Parts,
    load_approach,
    swap_in_hardware,
    swapped_reference,
)
from cosim.model import Component, Connection, Reference, Scenario
from cosim.overrides import group_overrides, parse_override
from cosim.problems import Problems, check_keys, number
from cosim.recording import LOG_COLUMNS, check_recording_size, load_log, load_record
from cosim.wiring import (
    BrokenReferenceError,
    check_connections,
    check_inputs_fed,
    parse_connections,
    reference,
)

__all__ = [
    "COMPONENT_KEYS", "FMU_DIR_ENV", "HARDWARE_CHANNELS", "HARDWARE_COMPONENT", "HARDWARE_FMU",
    "LOG_COLUMNS", "REPO_FMU_DIR", "Component", "Connection", "Scenario", "ScenarioError",
    "VariableInfo", "fmu_directories", "load_scenario", "parse_override", "read_variables",
    "resolve_fmu",
]

TOP_KEYS = {"scenario", "components", "gimbals", "hardware", "log", "events"}
SCENARIO_KEYS = {"name", "description", "start_time", "stop_time", "step", "connections",
                 "record", "criteria"}
GIMBAL_KEYS = {"setpoint", "position"}


def _read(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError([f"{path}: no such scenario file"]) from None
    except IsADirectoryError:
        raise ScenarioError([f"{path}: is a directory, expected a scenario file"]) from None
    except UnicodeDecodeError:
        raise ScenarioError([f"{path}: not a text file (expected TOML)"]) from None
    except OSError as exc:
        raise ScenarioError([f"{path}: cannot read ({exc.strerror})"]) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([f"{path}: not valid TOML ({exc})"]) from None


def _required(problems: Problems, head: dict, key: str, expected: str,
              positive: bool = False) -> float | None:
    """``scenario.<key>``, a number the scenario must give."""
    if key not in head:
        problems.add(f"scenario.{key}", f"missing key (expected {expected})")
        return None
    return number(problems, f"scenario.{key}", head[key], positive=positive)


def _times(problems: Problems, head: dict) -> tuple[float | None, float | None, float | None]:
    start = number(problems, "scenario.start_time", head.get("start_time", 0.0))
    stop = _required(problems, head, "stop_time", "the end time in s, a finite number")
    step = _required(problems, head, "step", "the base step in s, a positive number",
                     positive=True)
    if None not in (start, stop, step):
        steps = (stop - start) / step
        if stop <= start:
            problems.add("scenario.stop_time", f"must be after start_time ({start:g} s)")
        elif abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            problems.add("scenario.step", f"({stop:g} - {start:g}) / {step:g} = {steps:g} is not "
                         "an integer number of steps")
    return start, stop, step


def load_scenario(path: str | Path, overrides: list[str] | None = None,
                  hardware: str | None = None,
                  hardware_parameters: dict[str, Any] | None = None,
                  settings: Mapping[str, Mapping[str, Any]] | None = None,
                  labels: Mapping[str, str] | None = None) -> Scenario:
    """Read and validate a scenario file; raises :class:`ScenarioError` with every problem.

    Parameters
    ----------
    path : path
        The scenario file.
    overrides : list of str, optional
        ``component.variable=value`` settings applied on top of the file (``--set``).
    hardware : str, optional
        A pyserial URL: replace the components of ``[hardware]`` by the GimbalHardware FMU
        talking to it (``--hardware``).
    hardware_parameters : dict, optional
        Extra parameters of the GimbalHardware FMU (baudrate, timeout...).
    settings : mapping, optional
        ``{component: {variable: value}}``: settings applied like ``overrides``, for callers
        that hold the values rather than ``--set`` text (they win over ``overrides``).
    labels : mapping, optional
        How messages name a setting ``component.variable`` (default ``--set
        component.variable``), e.g. ``--vary ...`` for a sweep's.
    """
    path = Path(path)
    by_component, bad = group_overrides(overrides or [])
    for component, values in (settings or {}).items():
        by_component.setdefault(component, {}).update(values)
    raw = _read(path)
    problems = Problems(str(path))
    problems.items.extend(bad)
    check_keys(problems, "", raw, TOP_KEYS)
    head = raw.get("scenario", {})
    if not isinstance(head, dict):
        problems.add("scenario", "expected a table")
        head = {}
    check_keys(problems, "scenario", head, SCENARIO_KEYS)
    start, stop, step = _times(problems, head)
    hardware_raw = raw.get("hardware", {})
    replaced = set(hardware_raw) - {APPROACH_KEY} \
        if hardware is not None and isinstance(hardware_raw, dict) \
        else set()
    for comp in by_component:
        if comp in replaced:
            problems.add(f"--set {comp}", "this component is replaced by the hardware")

    comps_raw = raw.get("components")
    components: dict[str, Component] = {}
    broken: set[str] = set()  # components whose FMU failed to load: reported once
    if not isinstance(comps_raw, dict) or not comps_raw:
        problems.add("components", "expected at least one [components.<name>] table")
        comps_raw = {}
    for name, table in comps_raw.items():
        comp = load_component(problems, name, table, path.parent, step,
                              {} if name in replaced else by_component.get(name, {}), labels)
        if comp is None:
            broken.add(name)
        else:
            components[name] = comp
    for name in by_component:
        if name not in comps_raw and not (hardware is not None and name == HARDWARE_COMPONENT):
            problems.add(f"--set {name}", f"unknown component {name!r}"
                         + (f" (the components are {', '.join(comps_raw)})" if comps_raw
                            else ""))

    parsed, fed_by_broken = parse_connections(problems, head.get("connections", []),
                                              components, broken)
    connections = check_connections(problems, parsed, components)
    if components:
        check_inputs_fed(problems, components, connections, fed_by_broken)
    record = load_record(problems, head.get("record"), components, broken)
    gimbals, unresolved_gimbals = _load_gimbals(problems, raw.get("gimbals", {}), components,
                                                broken)
    criteria = load_criteria(problems, head.get("criteria", []),
                             set(gimbals) | unresolved_gimbals)
    times = RunTimes(start, stop, step) if None not in (start, stop, step) and stop > start \
        else None
    events = load_events(problems, raw.get("events", []), times, components, connections,
                         record, gimbals, broken, replaced, hardware is not None)
    check_criteria(problems, criteria, record, events, times, hardware is not None)
    hardware_table, approach = _load_hardware(problems, hardware_raw, components, broken)
    log = load_log(problems, raw.get("log", {}), components, broken)
    parts = Parts(components, connections, record, gimbals, log)
    if hardware is not None and step is not None:
        parts = swap_in_hardware(
            problems, parts, hardware_table, hardware, step,
            {**approach, **(hardware_parameters or {})},
            lambda table: load_component(problems, HARDWARE_COMPONENT, table, path.parent,
                                         step, by_component.get(HARDWARE_COMPONENT, {})))
    for ref in parts.log.values():
        if ref not in parts.record:
            parts.record.append(ref)
    if None not in (start, stop, step) and stop > start:
        check_recording_size(problems, start, stop, step, len(parts.record))
    if problems.items:
        raise ScenarioError(problems.items)
    criteria = [c for _, c in criteria]
    if hardware is not None:
        def rename(ref):
            return swapped_reference(ref, hardware_table)

        criteria, events = rename_criteria(criteria, rename), rename_events(events, rename)
    return Scenario(path, head.get("name", path.stem), head.get("description", ""), start,
                    stop, step, parts.components, parts.connections, parts.record,
                    parts.gimbals, criteria, hardware_table, parts.log, events)


def _load_gimbals(problems: Problems, raw: Any, components: dict[str, Component],
                  broken: set[str]) -> tuple[dict[str, tuple[Reference, Reference]], set[str]]:
    """``[gimbals.<name>]``: (the gimbals, the names of those referring to a broken
    component, which criteria may still name)."""
    if not isinstance(raw, dict):
        problems.add("gimbals", "expected [gimbals.<name>] tables with setpoint and position")
        return {}, set()
    gimbals, unresolved = {}, set()
    for name, table in raw.items():
        key = f"gimbals.{name}"
        if not isinstance(table, dict):
            problems.add(key, "expected a table with 'setpoint' and 'position'")
            continue
        check_keys(problems, key, table, GIMBAL_KEYS)
        refs = []
        for part in ("setpoint", "position"):
            if part not in table:
                problems.add(f"{key}.{part}", "missing (expected 'component.variable')")
                refs.append(None)
                continue
            try:
                refs.append(reference(problems, f"{key}.{part}", table[part], components,
                                      broken))
            except BrokenReferenceError:
                unresolved.add(name)
                refs.append(None)
        if None not in refs:
            gimbals[name] = (refs[0], refs[1])
    return gimbals, unresolved


def _load_hardware(problems: Problems, raw: Any, components: dict[str, Component],
                   broken: set[str]) -> tuple[dict[str, str], dict[str, float]]:
    """``[hardware]``: component = channel, the components the hardware FMU replaces, and
    its ``approach`` table, the move to the start's settings (hardware/approach.py).

    Returns
    -------
    (dict, dict)
        component -> channel; the hardware FMU's ``approach.<key>`` parameters the table
        sets.
    """
    if not isinstance(raw, dict):
        problems.add("hardware", "expected a table component = \"inner\" | \"outer\"")
        return {}, {}
    table = {k: v for k, v in raw.items() if k != APPROACH_KEY}
    for comp, channel in table.items():
        if comp not in components and comp not in broken:
            problems.add(f"hardware.{comp}", f"unknown component {comp!r}")
        if channel not in HARDWARE_CHANNELS:
            problems.add(f"hardware.{comp}", f"expected one of {', '.join(HARDWARE_CHANNELS)}, "
                         f"got {channel!r}")
    channels = list(table.values())
    for channel in set(channels):
        if channels.count(channel) > 1:
            problems.add("hardware", f"channel {channel!r} replaces more than one component")
    return dict(table), load_approach(problems, raw.get(APPROACH_KEY, {}))
