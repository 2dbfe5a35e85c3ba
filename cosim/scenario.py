"""Scenario files: TOML that composes FMUs into a co-simulation (docs/scenarios.md).

The loader checks everything before anything runs and reports every problem at once, each
with the file, the key and what was expected.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from analysis.measured import COLUMNS
from cosim.criteria import Criterion, parse_criterion

REPO_FMU_DIR = Path(__file__).resolve().parents[1] / "build" / "fmus"
FMU_DIR_ENV = "GIMBAL_FMU_DIR"

TOP_KEYS = {"scenario", "components", "gimbals", "hardware", "log"}
SCENARIO_KEYS = {"name", "description", "start_time", "stop_time", "step", "connections",
                 "record", "criteria"}
COMPONENT_KEYS = {"fmu", "parameters", "start", "step"}
GIMBAL_KEYS = {"setpoint", "position"}
HARDWARE_CHANNELS = ("inner", "outer")
_CONNECTION = re.compile(r"^\s*(\w+)\.([\w.\[\]]+)\s*->\s*(\w+)\.([\w.\[\]]+)\s*$")
_REFERENCE = re.compile(r"^\s*(\w+)\.([\w.\[\]]+)\s*$")


class ScenarioError(ValueError):
    """A scenario that cannot run; ``problems`` lists every reason."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


@dataclass(frozen=True)
class VariableInfo:
    """One variable of an FMU's model description."""

    name: str
    causality: str
    variability: str
    type: str
    value_reference: int
    unit: str | None


@dataclass
class Component:
    """One FMU instance of a scenario."""

    name: str
    fmu: Path
    model_identifier: str
    guid: str
    variables: dict[str, VariableInfo]
    parameters: dict[str, Any]
    start: dict[str, Any]
    step_ratio: int
    feedthrough: bool

    def variables_of(self, causality: str) -> list[VariableInfo]:
        return [v for v in self.variables.values() if v.causality == causality]


@dataclass(frozen=True)
class Connection:
    """``source.output -> target.input``."""

    source: str
    output: str
    target: str
    input: str

    def __str__(self) -> str:
        return f"{self.source}.{self.output} -> {self.target}.{self.input}"


@dataclass
class Scenario:
    """A validated scenario, ready for :func:`cosim.master.run`."""

    path: Path
    name: str
    description: str
    start_time: float
    stop_time: float
    step: float
    components: dict[str, Component]
    connections: list[Connection]
    record: list[tuple[str, str]]
    gimbals: dict[str, tuple[tuple[str, str], tuple[str, str]]]
    criteria: list[Criterion]
    hardware: dict[str, str] = field(default_factory=dict)
    log: dict[str, tuple[str, str]] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of base communication steps."""
        return round((self.stop_time - self.start_time) / self.step)

    def time(self, n: int) -> float:
        """Communication point n: t0 + n h (never accumulated)."""
        return self.start_time + n * self.step


# -- reading model descriptions ------------------------------------------------------------

def fmu_directories() -> list[Path]:
    """Where FMU names (not paths) are looked up: $GIMBAL_FMU_DIR, then build/fmus."""
    dirs = [Path(p) for p in os.environ.get(FMU_DIR_ENV, "").split(os.pathsep) if p]
    return [*dirs, REPO_FMU_DIR]


def resolve_fmu(reference: str, base: Path) -> Path | None:
    """A path (with '/' or '.fmu') relative to the scenario file, or a name in the FMU
    directories; None when there is no such file."""
    if "/" in reference or reference.endswith(".fmu"):
        path = (base / reference).resolve()
        return path if path.is_file() else None
    for folder in fmu_directories():
        path = folder / f"{reference}.fmu"
        if path.is_file():
            return path
    return None


def read_variables(path: Path):
    """Model description of ``path``: (description, {name: VariableInfo}, feedthrough)."""
    from fmpy import read_model_description

    md = read_model_description(str(path))
    variables = {v.name: VariableInfo(v.name, v.causality, v.variability, v.type,
                                      v.valueReference, v.unit) for v in md.modelVariables}
    feedthrough = False
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    for unknown in md.outputs:
        deps = unknown.dependencies
        # no dependencies attribute: the output may depend on every input (FMI 2.0)
        if deps is None or any(d.name in inputs for d in deps):
            feedthrough = feedthrough or bool(inputs)
    return md, variables, feedthrough


# -- validation ------------------------------------------------------------------------------

class _Problems:
    def __init__(self, origin: str):
        self.origin = origin
        self.items: list[str] = []

    def add(self, key: str, message: str) -> None:
        self.items.append(f"{self.origin}: {key}: {message}")


def _check_keys(problems: _Problems, where: str, table: dict, allowed: set[str]) -> None:
    for key in table:
        if key not in allowed:
            problems.add(f"{where}.{key}" if where else key,
                         f"unknown key (expected one of {', '.join(sorted(allowed))})")


def _number(problems: _Problems, key: str, value: Any, positive: bool = False) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
        problems.add(key, f"expected a number, got {value!r}")
        return None
    if positive and value <= 0:
        problems.add(key, f"expected a positive number, got {value!r}")
        return None
    return float(value)


def _value_matches(var: VariableInfo, value: Any) -> bool:
    if var.type == "Real":
        return isinstance(value, int | float) and not isinstance(value, bool)
    if var.type in ("Integer", "Enumeration"):
        return isinstance(value, int) and not isinstance(value, bool)
    if var.type == "Boolean":
        return isinstance(value, bool)
    return isinstance(value, str)


def _load_component(problems: _Problems, name: str, table: Any, base: Path,
                    step: float | None, overrides: dict[str, Any]) -> Component | None:
    key = f"components.{name}"
    if not isinstance(table, dict):
        problems.add(key, "expected a table with at least 'fmu'")
        return None
    _check_keys(problems, key, table, COMPONENT_KEYS)
    reference = table.get("fmu")
    if not isinstance(reference, str) or not reference:
        problems.add(f"{key}.fmu", "expected an FMU name or a path to a .fmu file")
        return None
    path = resolve_fmu(reference, base)
    if path is None:
        where = "relative to the scenario file" if "/" in reference or \
            reference.endswith(".fmu") else f"in {', '.join(map(str, fmu_directories()))} " \
            "(run `python build.py` to build the FMUs)"
        problems.add(f"{key}.fmu", f"FMU {reference!r} not found {where}")
        return None
    try:
        md, variables, feedthrough = read_variables(path)
    except Exception as exc:  # fmpy raises many kinds for a broken file
        problems.add(f"{key}.fmu", f"{path} is not a readable FMU ({exc})")
        return None
    if md.coSimulation is None:
        problems.add(f"{key}.fmu", f"{path} does not support co-simulation")
        return None
    values: dict[str, dict[str, Any]] = {}
    for section, causality in (("parameters", "parameter"), ("start", "input")):
        given = table.get(section, {})
        values[section] = {}
        if not isinstance(given, dict):
            problems.add(f"{key}.{section}", "expected a table of variable = value")
            continue
        for var_name, value in given.items():
            var = variables.get(var_name)
            where = f"{key}.{section}.{var_name}"
            if var is None:
                problems.add(where, f"{md.modelName} has no variable {var_name!r}"
                             + _suggest(var_name, variables, causality))
            elif var.causality != causality:
                problems.add(where, f"is {_a(var.causality)}, not {_a(causality)}"
                             + (" (set inputs under 'start')" if causality == "parameter"
                                else " (set parameters under 'parameters')"))
            elif not _value_matches(var, value):
                problems.add(where, f"expected {_a(var.type)} value, got {value!r}")
            else:
                values[section][var_name] = _resolve_path(var, value, base)
    for var_name, value in overrides.items():
        var = variables.get(var_name)
        where = f"--set {name}.{var_name}"
        if var is None:
            problems.add(where, f"{md.modelName} has no variable {var_name!r}"
                         + _suggest(var_name, variables, None))
        elif var.causality not in ("parameter", "input"):
            problems.add(where, f"is {_a(var.causality)}; only parameters and inputs can be set")
        elif not _value_matches(var, value):
            problems.add(where, f"expected {_a(var.type)} value, got {value!r}")
        else:
            section = "parameters" if var.causality == "parameter" else "start"
            values[section][var_name] = _resolve_path(var, value, Path.cwd())
    ratio = _step_ratio(problems, key, table, md, step)
    return Component(name, path, md.coSimulation.modelIdentifier, md.guid, variables,
                     values["parameters"], values["start"], ratio or 1, feedthrough)


def _resolve_path(var: VariableInfo, value: Any, base: Path) -> Any:
    """String parameters named ``*_file`` are paths, relative to the scenario file (to the
    working directory for --set)."""
    if var.type == "String" and var.name.endswith("_file") and value and \
            not Path(value).is_absolute():
        return str((base / value).resolve())
    return value


def _step_ratio(problems: _Problems, key: str, table: dict, md, step: float | None) -> int | None:
    own = table.get("step")
    if own is None and md.defaultExperiment is not None and md.defaultExperiment.stepSize:
        own = float(md.defaultExperiment.stepSize)  # e.g. a controller's sample period
    if own is None or step is None:
        return 1
    own = _number(problems, f"{key}.step", own, positive=True)
    if own is None:
        return None
    ratio = own / step
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        problems.add(f"{key}.step", f"{own:g} s is not an integer multiple of the scenario "
                     f"step {step:g} s (ratio {ratio:g})")
        return None
    return round(ratio)


def _a(word: str) -> str:
    """``word`` with its indefinite article."""
    return f"{'an' if word[0] in 'aeiou' else 'a'} {word}"


def _suggest(name: str, variables: dict[str, VariableInfo], causality: str | None) -> str:
    import difflib

    pool = [v.name for v in variables.values() if causality is None or v.causality == causality]
    close = difflib.get_close_matches(name, pool, n=1)
    return f"; did you mean {close[0]!r}?" if close else (
        f"; its {causality}s are {', '.join(pool)}" if pool and causality else "")


def _reference(problems: _Problems, key: str, text: Any, components: dict[str, Component],
               causality: str | None = None) -> tuple[str, str] | None:
    match = _REFERENCE.match(text) if isinstance(text, str) else None
    if match is None:
        problems.add(key, f"expected 'component.variable', got {text!r}")
        return None
    comp, var = match.groups()
    if comp not in components:
        problems.add(key, f"unknown component {comp!r} in {text!r}")
        return None
    info = components[comp].variables.get(var)
    if info is None:
        problems.add(key, f"{comp} has no variable {var!r}"
                     + _suggest(var, components[comp].variables, causality))
        return None
    return comp, var


def _load_connections(problems: _Problems, raw: Any, components: dict[str, Component]
                      ) -> list[Connection]:
    if not isinstance(raw, list):
        problems.add("scenario.connections", "expected a list of 'a.output -> b.input' strings")
        return []
    connections, fed = [], {}
    for i, text in enumerate(raw):
        key = f"scenario.connections[{i}]"
        match = _CONNECTION.match(text) if isinstance(text, str) else None
        if match is None:
            problems.add(key, f"expected 'component.output -> component.input', got {text!r}")
            continue
        src, out, dst, inp = match.groups()
        ok = True
        for comp, var, role in ((src, out, "output"), (dst, inp, "input")):
            if comp not in components:
                problems.add(key, f"unknown component {comp!r} in {text!r}")
                ok = False
                continue
            info = components[comp].variables.get(var)
            if info is None:
                problems.add(key, f"{comp} has no variable {var!r}"
                             + _suggest(var, components[comp].variables, role))
                ok = False
            elif info.causality != role:
                problems.add(key, f"{comp}.{var} is {_a(info.causality)}; the "
                             f"{'source' if role == 'output' else 'target'} of a connection "
                             f"must be {_a(role)} ({text!r})")
                ok = False
        if not ok:
            continue
        a, b = components[src].variables[out], components[dst].variables[inp]
        if a.type != b.type:
            problems.add(key, f"type mismatch: {src}.{out} is {a.type}, {dst}.{inp} is "
                         f"{b.type}")
            continue
        if a.unit and b.unit and a.unit != b.unit:
            problems.add(key, f"unit mismatch: {src}.{out} is in {a.unit}, {dst}.{inp} in "
                         f"{b.unit}")
            continue
        if (dst, inp) in fed:
            problems.add(key, f"{dst}.{inp} is already connected by "
                         f"scenario.connections[{fed[(dst, inp)]}]")
            continue
        fed[(dst, inp)] = i
        connections.append(Connection(src, out, dst, inp))
    for comp in components.values():
        for var in comp.variables_of("input"):
            if (comp.name, var.name) not in fed and var.name not in comp.start:
                problems.add(f"components.{comp.name}", f"input {var.name!r} is not connected "
                             "(connect it, or give it a value under 'start')")
    return connections


def parse_override(text: str) -> tuple[str, str, Any]:
    """``component.variable=value`` (value a TOML scalar: 1.5, true, "text") ->
    (component, variable, value); raises ValueError."""
    target, sep, raw = text.partition("=")
    comp, dot, var = target.strip().partition(".")
    if not sep or not dot or not comp or not var:
        raise ValueError(f"--set {text!r}: expected component.variable=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word: a string
    return comp, var, value


HARDWARE_COMPONENT = "hardware"
HARDWARE_FMU = "GimbalHardware"


def swap_in_hardware(raw: dict, url: str, problems: _Problems,
                     parameters: dict[str, Any] | None = None) -> dict:
    """Replace the components of ``[hardware]`` by one GimbalHardware FMU at ``url``.

    References ``comp.var`` to a replaced component become ``hardware.<channel>.var``
    everywhere (connections, record, gimbals, log); the replaced components' own
    parameters do not carry over (the gimbals are where they are).
    """
    table = raw.get("hardware")
    comps = raw.get("components")
    if not isinstance(table, dict) or not table:
        problems.add("hardware", "--hardware needs a [hardware] table saying which components "
                     "the hardware replaces (component = \"inner\" | \"outer\")")
        return raw
    if not isinstance(comps, dict):
        return raw
    if HARDWARE_COMPONENT in comps:
        problems.add(f"components.{HARDWARE_COMPONENT}", "the name is taken by the hardware "
                     "swap; rename the component")
        return raw
    replaced = {c: ch for c, ch in table.items() if c in comps}
    steps = {comps[c].get("step") for c in replaced if isinstance(comps[c], dict)}
    head = raw.get("scenario", {})
    step = next(iter(steps)) if len(steps) == 1 and None not in steps else head.get("step")
    idle = [ch for ch in HARDWARE_CHANNELS if ch not in replaced.values()]
    hardware = {"fmu": HARDWARE_FMU,
                "parameters": {"port": url, **({"period": step} if step else {}),
                               **(parameters or {})},
                # a gimbal the scenario does not use is held at 0 V
                "start": {f"{ch}.voltage": 0.0 for ch in idle}}
    if step is not None and step != head.get("step"):
        hardware["step"] = step

    def rewrite(ref: Any) -> Any:
        if not isinstance(ref, str):
            return ref
        comp, dot, var = ref.strip().partition(".")
        return f"{HARDWARE_COMPONENT}.{replaced[comp]}.{var}" if dot and comp in replaced \
            else ref

    def rewrite_connection(text: Any) -> Any:
        match = _CONNECTION.match(text) if isinstance(text, str) else None
        if match is None:
            return text
        src, out, dst, inp = match.groups()
        return f"{rewrite(src + '.' + out)} -> {rewrite(dst + '.' + inp)}"

    new = dict(raw)
    new["components"] = {**{n: t for n, t in comps.items() if n not in replaced},
                         HARDWARE_COMPONENT: hardware}
    new_head = dict(head)
    if isinstance(head.get("connections"), list):
        new_head["connections"] = [rewrite_connection(c) for c in head["connections"]]
    if isinstance(head.get("record"), list):
        new_head["record"] = [rewrite(r) for r in head["record"]] + \
            [f"{HARDWARE_COMPONENT}.round_trip"]
    new["scenario"] = new_head
    if isinstance(raw.get("gimbals"), dict):
        new["gimbals"] = {g: {k: rewrite(v) for k, v in t.items()} if isinstance(t, dict) else t
                          for g, t in raw["gimbals"].items()}
    if isinstance(raw.get("log"), dict):
        new["log"] = {k: rewrite(v) for k, v in raw["log"].items()}
    new["hardware"] = {}
    return new


def load_scenario(path: str | Path, overrides: list[str] | None = None,
                  hardware: str | None = None,
                  hardware_parameters: dict[str, Any] | None = None) -> Scenario:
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
    """
    path = Path(path)
    by_component: dict[str, dict[str, Any]] = {}
    bad = []
    for text in overrides or []:
        try:
            comp, var, value = parse_override(text)
        except ValueError as exc:
            bad.append(str(exc))
            continue
        by_component.setdefault(comp, {})[var] = value
    problems = _Problems(str(path))
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError([f"{path}: no such scenario file"]) from None
    except OSError as exc:
        raise ScenarioError([f"{path}: cannot read ({exc.strerror})"]) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError([f"{path}: not valid TOML ({exc})"]) from None
    problems.items.extend(bad)
    _check_keys(problems, "", raw, TOP_KEYS)
    original_hardware = raw.get("hardware", {})
    if hardware is not None:
        raw = swap_in_hardware(raw, hardware, problems, hardware_parameters)
        for comp in list(by_component):
            if isinstance(original_hardware, dict) and comp in original_hardware:
                problems.add(f"--set {comp}", "this component is replaced by the hardware")
    head = raw.get("scenario", {})
    if not isinstance(head, dict):
        problems.add("scenario", "expected a table")
        head = {}
    _check_keys(problems, "scenario", head, SCENARIO_KEYS)
    start = _number(problems, "scenario.start_time", head.get("start_time", 0.0))
    stop = _number(problems, "scenario.stop_time", head.get("stop_time"))
    step = _number(problems, "scenario.step", head.get("step"), positive=True)
    if None not in (start, stop, step):
        steps = (stop - start) / step
        if stop <= start:
            problems.add("scenario.stop_time", f"must be after start_time ({start:g} s)")
        elif abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            problems.add("scenario.step", f"({stop:g} - {start:g}) / {step:g} = {steps:g} is not "
                         "an integer number of steps")
    comps_raw = raw.get("components")
    components: dict[str, Component] = {}
    if not isinstance(comps_raw, dict) or not comps_raw:
        problems.add("components", "expected at least one [components.<name>] table")
    else:
        for name, table in comps_raw.items():
            comp = _load_component(problems, name, table, path.parent, step,
                                   by_component.get(name, {}))
            if comp is not None:
                components[name] = comp
        for name in by_component:
            if name not in comps_raw:
                problems.add(f"--set {name}", f"unknown component {name!r}")
    connections = _load_connections(problems, head.get("connections", []), components) \
        if components else []
    record = _load_record(problems, head.get("record"), components)
    gimbals = _load_gimbals(problems, raw.get("gimbals", {}), components)
    criteria = []
    crit_raw = head.get("criteria", [])
    if not isinstance(crit_raw, list):
        problems.add("scenario.criteria", "expected a list of strings like "
                     "'max_mrms.outer < 2.0e-3'")
        crit_raw = []
    for i, text in enumerate(crit_raw):
        try:
            criteria.append(parse_criterion(text, set(gimbals)))
        except ValueError as exc:
            problems.add(f"scenario.criteria[{i}]", str(exc))
    hardware_table = _load_hardware(problems, raw.get("hardware", {}), components)
    if hardware is not None and isinstance(original_hardware, dict):
        hardware_table = dict(original_hardware)
    log = _load_log(problems, raw.get("log", {}), components)
    for ref in log.values():
        if ref not in record:
            record.append(ref)
    if problems.items:
        raise ScenarioError(problems.items)
    return Scenario(path, head.get("name", path.stem), head.get("description", ""), start,
                    stop, step, components, connections, record, gimbals, criteria,
                    hardware_table, log)


LOG_COLUMNS = COLUMNS[1:]  # the measured-data CSV's columns after time


def _load_log(problems: _Problems, raw: Any, components: dict[str, Component]
              ) -> dict[str, tuple[str, str]]:
    """``[log]``: measured-data column = "component.variable" (log.csv, the measured-data
    format, analysis/measured.py)."""
    if not isinstance(raw, dict):
        problems.add("log", "expected a table column = \"component.variable\"")
        return {}
    if raw:
        missing = [c for c in LOG_COLUMNS if c not in raw]
        if missing:
            problems.add("log", f"missing column(s) {', '.join(missing)} (the measured-data "
                         f"format is time,{','.join(LOG_COLUMNS)})")
    log = {}
    for column, text in raw.items():
        ref = _reference(problems, f"log.{column}", text, components)
        if ref is not None:
            log[column] = ref
    return log


def _load_record(problems: _Problems, raw: Any, components: dict[str, Component]
                 ) -> list[tuple[str, str]]:
    if raw is None:  # default: every output of every component
        return [(c.name, v.name) for c in components.values() for v in c.variables_of("output")]
    if not isinstance(raw, list):
        problems.add("scenario.record", "expected a list of 'component.variable' strings")
        return []
    refs = [_reference(problems, f"scenario.record[{i}]", text, components)
            for i, text in enumerate(raw)]
    return [r for r in refs if r is not None]


def _load_gimbals(problems: _Problems, raw: Any, components: dict[str, Component]) -> dict:
    if not isinstance(raw, dict):
        problems.add("gimbals", "expected [gimbals.<name>] tables with setpoint and position")
        return {}
    gimbals = {}
    for name, table in raw.items():
        key = f"gimbals.{name}"
        if not isinstance(table, dict):
            problems.add(key, "expected a table with 'setpoint' and 'position'")
            continue
        _check_keys(problems, key, table, GIMBAL_KEYS)
        refs = []
        for part in ("setpoint", "position"):
            if part not in table:
                problems.add(f"{key}.{part}", "missing (expected 'component.variable')")
                refs.append(None)
            else:
                refs.append(_reference(problems, f"{key}.{part}", table[part], components))
        if None not in refs:
            gimbals[name] = (refs[0], refs[1])
    return gimbals


def _load_hardware(problems: _Problems, raw: Any, components: dict[str, Component]
                   ) -> dict[str, str]:
    """``[hardware]``: component = channel, the components the hardware FMU replaces."""
    if not isinstance(raw, dict):
        problems.add("hardware", "expected a table component = \"inner\" | \"outer\"")
        return {}
    for comp, channel in raw.items():
        if comp not in components:
            problems.add(f"hardware.{comp}", f"unknown component {comp!r}")
        if channel not in HARDWARE_CHANNELS:
            problems.add(f"hardware.{comp}", f"expected one of {', '.join(HARDWARE_CHANNELS)}, "
                         f"got {channel!r}")
    channels = list(raw.values())
    for channel in set(channels):
        if channels.count(channel) > 1:
            problems.add("hardware", f"channel {channel!r} replaces more than one component")
    return dict(raw)
