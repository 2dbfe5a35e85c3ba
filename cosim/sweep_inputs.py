"""What a sweep runs, checked before it runs (``gimbal sweep``, docs/sweep.md): the
settings every run has (``--set``), a calibration's report (``--from-calibration``: its
parameter file and intervals, on the plant of its gimbal), and the check of every name and
value against the scenarios, so that bad input is exit code 2 before any run rather than
a failed row.

The samples themselves are :mod:`cosim.sweep`'s (:func:`cosim.sweep.parse_vary`,
:func:`cosim.sweep.design`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.sweep import Variation, settings_of


def parse_settings(texts: Sequence[str]) -> dict[str, Any]:
    """Every ``--set COMP.VAR=VALUE`` as ``{"comp.var": value}`` (the value as ``gimbal run
    --set`` reads it); a ``*_file`` path is made absolute against the working directory,
    as ``gimbal run`` does, since a worker's may be another.

    Raises
    ------
    ValueError
        A text is not ``COMP.VAR=VALUE``, or sets one variable twice.
    """
    from cosim.overrides import parse_override

    out: dict[str, Any] = {}
    for text in texts:
        comp, var, value = parse_override(text)
        name = f"{comp}.{var}"
        if name in out:
            raise ValueError(f"--set {name}: given twice")
        if var.endswith("_file") and isinstance(value, str) and value:
            value = str(Path(value).resolve())
        out[name] = value
    return out


@dataclass(frozen=True)
class CalibrationReport:
    """What a sweep takes from a ``gimbal calibrate`` report.json.

    Attributes
    ----------
    path : Path
        The report, as given.
    axis : str
        The gimbal calibrated.
    parameter_file : Path
        The calibrated parameter file (``files.parameters`` beside the report), absolute.
    intervals : dict of str to (float, float)
        ``parameter_intervals``: plant parameter (``motor.J``...) -> (low, high), in the
        parameter's unit.
    """

    path: Path
    axis: str
    parameter_file: Path
    intervals: dict[str, tuple[float, float]]

    @property
    def option(self) -> str:
        """``--from-calibration PATH``, how messages name it."""
        return f"--from-calibration {self.path}"


def read_calibration(path: str | Path) -> CalibrationReport:
    """Read a calibration's report.json.

    Raises
    ------
    ValueError
        The file cannot be read, lacks ``axis``, ``files.parameters`` (or that file is not
        there) or usable ``parameter_intervals``; the message names the key.
    """
    path = Path(path)
    where = f"--from-calibration {path}"
    expected = "expected the report.json of gimbal calibrate"
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{where}: cannot read a JSON report ({exc})") from None
    if not isinstance(report, dict):
        raise ValueError(f"{where}: not a JSON object ({expected})")
    intervals = report.get("parameter_intervals")
    if not isinstance(intervals, dict):
        raise ValueError(f"{where}: no parameter_intervals ({expected})")
    if not intervals:
        why = ("the calibration kept its starting model (kept_start), which it fitted no "
               "intervals for" if report.get("kept_start") else "the report has none")
        raise ValueError(f"{where}: parameter_intervals is empty: {why}, so there is "
                         "nothing to draw from (sweep the parameter file with --set "
                         "COMP.parameter_file=FILE and --vary instead)")
    axis = report.get("axis")
    if not isinstance(axis, str) or not axis:
        raise ValueError(f"{where}: no axis ({expected})")
    files = report.get("files")
    name = files.get("parameters") if isinstance(files, dict) else None
    if not isinstance(name, str) or not name:
        raise ValueError(f"{where}: no files.parameters, the calibrated parameter file "
                         f"({expected})")
    parameter_file = (path.parent / name).resolve()
    if not parameter_file.is_file():
        raise ValueError(f"{where}: files.parameters {name!r}: no such file {parameter_file} "
                         "(expected the calibration's output directory as gimbal calibrate "
                         "wrote it)")
    bounds: dict[str, tuple[float, float]] = {}
    for key, pair in intervals.items():
        try:
            low, high = (float(b) for b in pair)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: parameter_intervals.{key} is not [low, high]") \
                from None
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            raise ValueError(f"{where}: parameter_intervals.{key} = [{low:g}, {high:g}] is "
                             "not an interval")
        bounds[key] = (low, high)
    return CalibrationReport(path, axis, parameter_file, bounds)


def calibrated_plants(scenario, axis: str) -> list[str]:
    """The components of ``scenario`` that are plant FMUs of the set for ``axis``."""
    from cosim.component_checks import catalog_role

    return [name for name, comp in scenario.components.items()
            if (role := catalog_role(comp.model_name)) is not None
            and role[:2] == ("plant", axis)]


def calibration_component(report: CalibrationReport, scenarios: Mapping[str, Any]) -> str:
    """The component a calibration applies to when ``--component`` is not given: the one
    plant of the calibrated gimbal, the same name in every scenario.

    Parameters
    ----------
    report : CalibrationReport
    scenarios : mapping
        Scenario file (as given) -> its loaded :class:`cosim.model.Scenario`.

    Raises
    ------
    ValueError
        A scenario has no such plant or several, or the scenarios name it differently.
    """
    found = {path: calibrated_plants(s, report.axis) for path, s in scenarios.items()}
    for path, names in found.items():
        if len(names) != 1:
            has = (f"{len(names)} plants of the {report.axis} gimbal ({', '.join(names)})"
                   if names else f"no plant of the {report.axis} gimbal (its components: "
                   f"{', '.join(scenarios[path].components)})")
            raise ValueError(f"{report.option}: {path} has {has}; give --component NAME, the "
                             "component that takes the calibrated parameters")
    names = {names[0] for names in found.values()}
    if len(names) > 1:
        raise ValueError(f"{report.option}: the plant of the {report.axis} gimbal is "
                         + ", ".join(f"{n[0]!r} in {p}" for p, n in found.items())
                         + "; give --component NAME, or sweep these scenarios apart")
    return names.pop()


def calibration_variations(report: CalibrationReport, component: str) -> list[Variation]:
    """Uniform variations of ``component`` over the report's intervals (a zero-width
    interval is held at its value)."""
    return [Variation(component, name, "list", (low,)) if low == high else
            Variation(component, name, "uniform", (low, high))
            for name, (low, high) in report.intervals.items()]


def probe_values(variation: Variation) -> tuple:
    """The values of a variation checked before the sweep: every listed value, the ends of
    a range, the mean of a normal (its tails are unbounded: a value drawn there that the
    scenario refuses is a row ``bad input: ...``)."""
    if variation.kind == "uniform":
        return variation.values
    if variation.kind == "normal":
        return variation.values[:1]
    return variation.values


def _name_problem(scenario, variation: Variation) -> str | None:
    """Why ``scenario`` has no variable ``variation`` varies, or None."""
    comp = scenario.components.get(variation.component)
    if comp is None:
        return f"no component {variation.component!r} (has {', '.join(scenario.components)})"
    if variation.variable not in comp.variables:
        return f"{variation.component} has no variable {variation.variable!r}"
    return None


def check_sweep(paths: Sequence[str | Path], variations: Sequence[Variation],
                fixed: Mapping[str, Any], labels: Mapping[str, str]
                ) -> tuple[list[str], dict[str, str | None]]:
    """Every problem of a sweep's names and values, before any run: each scenario loads
    with the ``fixed`` settings; each varied name is a variable of it; and it loads with
    each of :func:`probe_values` of each variation (the others at the scenario's values).

    Parameters
    ----------
    paths : sequence of path
        The scenario files.
    variations : sequence of Variation
    fixed : mapping
        ``{"comp.var": value}`` of every run.
    labels : mapping
        ``{"comp.var": how messages name it}`` (``--vary comp.var``...); ``--set
        comp.var`` when absent.

    Returns
    -------
    (list of str, dict)
        The problems (each naming the scenario file and the option), and ``{"comp.var":
        unit or None}`` of the varied names.
    """
    from cosim.errors import ScenarioError
    from cosim.scenario import load_scenario

    problems: list[str] = []
    units: dict[str, str | None] = {}

    def load(path, values: Mapping[str, Any], names: Mapping[str, str]):
        try:
            return load_scenario(path, settings=settings_of(dict(values)),
                                 labels={**labels, **names})
        except ScenarioError as exc:
            problems.extend(p for p in exc.problems if p not in problems)
            return None

    for path in paths:
        scenario = load(path, fixed, {})
        if scenario is None:
            continue
        unnamed = [(v, why) for v in variations
                   if (why := _name_problem(scenario, v)) is not None]
        problems += [f"{path}: {labels.get(v.name, f'--vary {v.name}')}: {why}"
                     for v, why in unnamed]
        if unnamed:
            continue
        units.update({v.name: scenario.components[v.component].variables[v.variable].unit
                      for v in variations})
        for v in variations:
            label = labels.get(v.name, f"--vary {v.name}")
            for value in probe_values(v):
                load(path, {**fixed, v.name: value}, {v.name: f"{label} = {value!r}"})
    return problems, units
