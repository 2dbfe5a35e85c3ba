"""``[components.<name>]``: one FMU instance, its parameter and start values checked against
its model description (and, for the set's own FMUs, against what they accept)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cosim.component_checks import check_values, resolve_tuning
from cosim.fmu_files import VariableInfo, not_found, read_variables, resolve_fmu
from cosim.model import Component
from cosim.problems import Problems, a, check_keys, number, suggest, type_problem
from cosim.tuning_inline import inline_tuning_file

COMPONENT_KEYS = {"fmu", "parameters", "start", "step"}


def load_component(problems: Problems, name: str, table: Any, base: Path,
                   step: float | None, overrides: dict[str, Any],
                   labels: Mapping[str, str] | None = None) -> Component | None:
    """Read one component table; None (after adding the problems) when its FMU is unusable.

    Parameters
    ----------
    problems : Problems
    name : str
        The component's name in the scenario.
    table : dict
        Its ``[components.<name>]`` table.
    base : Path
        Directory of the scenario file (relative FMU and ``*_file`` paths).
    step : float or None
        The scenario's base step (s); None when it is invalid.
    overrides : dict
        ``--set`` values for this component, variable -> value.
    labels : mapping, optional
        How messages name an override ``<name>.<variable>`` (default ``--set
        <name>.<variable>``; ``gimbal sweep`` names its ``--vary`` values so).
    """
    key = f"components.{name}"
    if not isinstance(table, dict):
        problems.add(key, "expected a table with at least 'fmu'")
        return None
    check_keys(problems, key, table, COMPONENT_KEYS)
    reference = table.get("fmu")
    if not isinstance(reference, str) or not reference:
        problems.add(f"{key}.fmu", "expected an FMU name or a path to a .fmu file")
        return None
    path = resolve_fmu(reference, base)
    if path is None:
        problems.add(f"{key}.fmu", not_found(reference))
        return None
    try:
        md, variables, feedthrough = read_variables(path)
    except Exception as exc:  # fmpy raises many kinds for a broken file
        problems.add(f"{key}.fmu", f"{path} is not a readable FMU ({exc})")
        return None
    if md.coSimulation is None:
        problems.add(f"{key}.fmu", f"{path} does not support co-simulation")
        return None
    values: dict[str, dict[str, Any]] = {"parameters": {}, "start": {}}
    where_set: dict[str, str] = {}  # variable -> the key that set it, for later messages
    for section, causality in (("parameters", "parameter"), ("start", "input")):
        given = table.get(section, {})
        if not isinstance(given, dict):
            problems.add(f"{key}.{section}", "expected a table of variable = value")
            continue
        for var_name, value in given.items():
            var = variables.get(var_name)
            where = f"{key}.{section}.{var_name}"
            if var is None:
                problems.add(where, f"{md.modelName} has no variable {var_name!r}"
                             + suggest(var_name, variables, causality))
            elif var.causality != causality:
                problems.add(where, f"is {a(var.causality)}, not {a(causality)}"
                             + (" (set inputs under 'start')" if causality == "parameter"
                                else " (set parameters under 'parameters')"))
            elif (why := type_problem(var, value)) is not None:
                problems.add(where, why)
            else:
                values[section][var_name] = resolve_path(var, value, base)
                where_set[var_name] = where
    for var_name, value in overrides.items():
        var = variables.get(var_name)
        where = (labels or {}).get(f"{name}.{var_name}", f"--set {name}.{var_name}")
        if var is None:
            problems.add(where, f"{md.modelName} has no variable {var_name!r}"
                         + suggest(var_name, variables, None))
        elif var.causality not in ("parameter", "input"):
            problems.add(where, f"is {a(var.causality)}; only parameters and inputs can be set")
        elif (why := type_problem(var, value)) is not None:
            problems.add(where, why)
        else:
            section = "parameters" if var.causality == "parameter" else "start"
            values[section][var_name] = resolve_path(var, value, Path.cwd())
            where_set[var_name] = where
    resolve_tuning(problems, md.modelName, values["parameters"], where_set)
    check_values(problems, key, md.modelName, variables, values["parameters"], where_set)
    if is_standalone_c(md):
        values["parameters"] = for_c_fmu(problems, md.modelName, variables,
                                         values["parameters"], where_set)
    ratio = step_ratio(problems, key, table, md, step)
    return Component(name, path, md.coSimulation.modelIdentifier, md.guid, variables,
                     values["parameters"], values["start"], ratio or 1, feedthrough,
                     md.modelName)


def is_standalone_c(md) -> bool:
    """True for a standalone C FMU of the set (build/fmus-c, fmus/c_build.py)."""
    from fmus.c_build import GENERATION_TOOL

    return md.generationTool == GENERATION_TOOL


def for_c_fmu(problems: Problems, model_name: str, variables: dict[str, VariableInfo],
              parameters: dict[str, Any], where_set: dict[str, str]) -> dict[str, Any]:
    """The parameters a standalone C FMU of the set is given: it reads no TOML, so a
    controller's ``tuning_file`` becomes the gains it holds (as ``gimbal export`` does),
    and a plant's ``parameter_file`` is refused with what to do instead."""
    from controllers.tuning_file import TuningFileError

    if parameters.get("parameter_file"):
        problems.add(where_set["parameter_file"],
                     f"{model_name} is a standalone C FMU, which reads no parameter file: "
                     "bake the file into a C FMU of its own (`python build.py --calibrated "
                     "FILE --kind c`) and name that FMU, or use the pythonfmu FMU "
                     "(build/fmus)")
        return parameters
    try:
        return inline_tuning_file(model_name, variables, parameters)
    except TuningFileError:  # reported by check_values
        return parameters


def resolve_path(var: VariableInfo, value: Any, base: Path) -> Any:
    """String parameters named ``*_file`` are paths, relative to the scenario file (to the
    working directory for --set)."""
    if var.type == "String" and var.name.endswith("_file") and value and \
            not Path(value).is_absolute():
        return str((base / value).resolve())
    return value


def step_ratio(problems: Problems, key: str, table: dict, md, step: float | None) -> int | None:
    """The component's step over the base step: its ``step`` key, else its
    DefaultExperiment stepSize (a controller's sample period), else 1."""
    own = table.get("step")
    if own is None and md.defaultExperiment is not None and md.defaultExperiment.stepSize:
        own = float(md.defaultExperiment.stepSize)
    if own is None or step is None:
        return 1
    own = number(problems, f"{key}.step", own, positive=True)
    if own is None:
        return None
    ratio = own / step
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        problems.add(f"{key}.step", f"{own:g} s is not an integer multiple of the scenario "
                     f"step {step:g} s (ratio {ratio:g})")
        return None
    return round(ratio)
