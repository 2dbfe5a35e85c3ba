"""A scenario as an SSP 1.0 archive (``gimbal export``), for other co-simulation engines.

``DIR/<scenario name>.ssp`` is a zip archive with

- ``SystemStructure.ssd``: one ``ssd:System`` named after the scenario, a ``ssd:Component``
  per scenario component (source ``resources/<FMU file>``) with a connector for every input,
  output and parameter of its FMU, the scenario's connections, and a ``DefaultExperiment``
  with the scenario's start and stop time. SSP 1.0 has no attribute for the communication
  step: it is in the DefaultExperiment's OSP annotation
  (``osp:Algorithm/osp:FixedStepAlgorithm baseStepSize``), which libcosim reads; other
  hosts take it as an argument (Ecos, fmpy: docs/fmu_hosts.md);
- ``resources/<FMU file>``: every FMU the scenario uses, once;
- the scenario's parameter and input start values as one parameter set, named after the
  scenario: one ``resources/<scenario name>.<component>.ssv`` per component that has values
  (each an ``ssv:ParameterSet`` of that name, with the component's bare variable names),
  referenced by that component's ``ssd:ParameterBinding``. One file per component rather
  than one file for the system because libcosim and Ecos read parameter bindings on
  components only and take the names in them as the component's variable names (neither
  applies a binding's ``prefix``, nor a binding on the system).

What SSP (as these hosts read it) cannot express is refused, each problem naming its key
(:class:`ExportError`): a multi-rate component (a component step other than the scenario
step), a ``[log]`` table (measured-data columns of a rig run), and a ``*_file`` parameter
(a path on this machine that the FMU opens at run time; a controller's ``tuning_file`` is
exported as the gains it holds). ``record``, ``[gimbals]`` and
``criteria`` have no SSP counterpart and are not exported: a host records what its own
observer is told to.

The XML uses the prefixes ``ssd``, ``ssc``, ``ssv`` and ``osp`` for the namespaces: libcosim's
and Ecos's parsers match element names with these prefixes literally.
"""

from __future__ import annotations

import datetime as _dt
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.errors import CosimError
from cosim.model import Component, Scenario
from cosim.tuning_inline import inline_tuning_file

__all__ = ["NS", "ExportError", "Exported", "export_ssp", "parameter_set_name"]

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
OSP_ANNOTATION = "com.opensimulationplatform"
GENERATION_TOOL = "gimbal-hils gimbal export"
SSP_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}
KINDS = ("input", "output", "parameter")
BASE_UNIT_KEYS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad", "factor", "offset")


class ExportError(CosimError):
    """The scenario cannot be exported as SSP; ``problems`` lists every reason, each
    ``<key>: <why and what to do>``."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


@dataclass
class Exported:
    """What :func:`export_ssp` wrote.

    Attributes
    ----------
    path : Path
        The ``.ssp`` archive.
    parameter_set : str
        The name of the parameter set (the scenario's name).
    members : list of str
        The archive's files.
    notes : list of str
        What of the scenario the archive leaves out, for the user.
    """

    path: Path
    parameter_set: str
    members: list[str]
    notes: list[str]


def parameter_set_name(scenario: Scenario) -> str:
    return scenario.name


def export_ssp(scenario: Scenario, out_dir: Path) -> Exported:
    """Write ``out_dir/<scenario name>.ssp``; raises :class:`ExportError` (nothing written)
    when the scenario has something SSP cannot express.

    Parameters
    ----------
    scenario : Scenario
        A loaded scenario (:func:`cosim.scenario.load_scenario`, after any hardware swap).
    out_dir : Path
        Created if missing.
    """
    check_exportable(scenario)
    sources = _fmu_sources(scenario)
    set_name = parameter_set_name(scenario)
    ssv_files = {name: f"resources/{scenario.name}.{name}.ssv"
                 for name, comp in scenario.components.items() if _values(comp)}
    ssd = ssd_xml(scenario, sources, ssv_files)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{scenario.name}.ssp"
    tmp = path.with_name(path.name + ".part")
    members = ["SystemStructure.ssd"]
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ssd)
        for name, member in ssv_files.items():
            zf.writestr(member, ssv_xml(set_name, scenario.components[name]))
            members.append(member)
        for fmu, member in sorted(set(sources.values()), key=lambda x: x[1]):
            zf.write(fmu, member)
            members.append(member)
    tmp.replace(path)
    notes = ["not exported (no SSP counterpart): record, [gimbals], criteria; the "
             f"communication step {scenario.step:g} s is in the DefaultExperiment's OSP "
             "annotation (libcosim reads it; give it to other hosts)"]
    return Exported(path, set_name, members, notes)


def check_exportable(scenario: Scenario) -> None:
    """Raise :class:`ExportError` listing everything SSP cannot express."""
    problems = []
    for name, comp in scenario.components.items():
        if comp.step_ratio != 1:
            problems.append(
                f"components.{name}.step: the component steps every "
                f"{comp.step_ratio * scenario.step:g} s (its 'step' key, else its FMU's "
                f"DefaultExperiment stepSize), the scenario every "
                f"{scenario.step:g} s; SSP 1.0 has one communication step for the system, "
                "so a multi-rate component cannot be exported (give it the scenario's "
                "step, or the scenario its step)")
        for var, value in _values(comp).items():
            info = comp.variables[var]
            if info.type == "String" and var.endswith("_file") and value:
                section = "parameters" if info.causality == "parameter" else "start"
                problems.append(
                    f"components.{name}.{section}.{var}: a file the FMU opens at run time "
                    f"({value}) is a path on this machine and cannot travel in an SSP "
                    "archive; set the values it holds as parameters instead")
            elif info.type not in SSP_TYPES:
                problems.append(f"components.{name}.{var}: {info.type} values are not "
                                "exported (libcosim cannot read them in a parameter set)")
    if scenario.log:
        problems.append(
            "log: the [log] table maps a rig run's measured-data columns to the scenario's "
            "variables; SSP has no such mapping (remove [log] to export the scenario)")
    if scenario.events:
        problems.append(
            "events: the [[events]] set values, start faults and stop the run at times the "
            "master chooses; SSP 1.0 has no timed actions, so the exported system would run "
            "differently (remove them to export the scenario)")
    if problems:
        raise ExportError(problems)


def _values(comp: Component) -> dict[str, Any]:
    """The component's explicitly set values: parameters, then input start values, a
    controller's ``tuning_file`` (a path on this machine) replaced by the gains it holds
    (cosim/tuning_inline.py)."""
    # the hosts of an SSP archive (libcosim, Ecos) are Jacobi masters
    return inline_tuning_file(comp.model_name, comp.variables,
                              comp.values_for_host(jacobi=True))


def _fmu_sources(scenario: Scenario) -> dict[str, tuple[Path, str]]:
    """component -> (FMU file, archive member ``resources/<file name>``); two different
    files with one name get distinct members."""
    by_file: dict[Path, str] = {}
    taken: set[str] = set()
    out = {}
    for name, comp in scenario.components.items():
        fmu = Path(comp.fmu).resolve()
        if fmu not in by_file:
            member = f"resources/{fmu.name}"
            k = 2
            while member in taken:
                member = f"resources/{fmu.stem}_{k}{fmu.suffix}"
                k += 1
            taken.add(member)
            by_file[fmu] = member
        out[name] = (fmu, by_file[fmu])
    return out


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _number(value: float) -> str:
    return repr(float(value))


def _typed(parent, prefix: str, var_type: str, value: Any = None, unit: str | None = None):
    from lxml import etree

    attrs = {}
    if value is not None:
        attrs["value"] = _format_value(var_type, value)
    if unit:
        attrs["unit"] = unit
    return etree.SubElement(parent, _q(prefix, SSP_TYPES[var_type]), attrs)


def _format_value(var_type: str, value: Any) -> str:
    if var_type == "Real":
        return _number(value)
    if var_type == "Integer":
        return str(int(value))
    if var_type == "Boolean":
        return "true" if value else "false"
    return str(value)


def _units(scenario: Scenario) -> dict[str, dict[str, float]]:
    """unit name -> BaseUnit exponents, for the units of the exported connectors (from the
    FMUs' UnitDefinitions; a unit an FMU defines without a BaseUnit is left out)."""
    from fmpy import read_model_description

    units: dict[str, dict[str, float]] = {}
    seen: set[Path] = set()
    for comp in scenario.components.values():
        if comp.fmu in seen:
            continue
        seen.add(comp.fmu)
        md = read_model_description(str(comp.fmu), validate=False)
        for unit in md.unitDefinitions:
            base = unit.baseUnit
            if base is None or unit.name in units:
                continue
            units[unit.name] = {k: getattr(base, k) for k in BASE_UNIT_KEYS
                                if getattr(base, k, None) not in (None, 0, 0.0)
                                and not (k == "factor" and getattr(base, k) == 1.0)}
    return units


def ssd_xml(scenario: Scenario, sources: dict[str, tuple[Path, str]],
            ssv_files: dict[str, str]) -> bytes:
    """SystemStructure.ssd."""
    from lxml import etree

    units = _units(scenario)
    used_units: set[str] = set()
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=NS, attrib={
        "version": "1.0", "name": scenario.name, "generationTool": GENERATION_TOOL,
        "generationDateAndTime": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")})
    if scenario.description:
        root.set("description", scenario.description)
    system = etree.SubElement(root, _q("ssd", "System"), name=scenario.name)
    if scenario.description:
        system.set("description", scenario.description)
    elements = etree.SubElement(system, _q("ssd", "Elements"))
    for name, comp in scenario.components.items():
        element = etree.SubElement(elements, _q("ssd", "Component"), {
            "name": name, "type": "application/x-fmu-sharedlibrary",
            "source": sources[name][1]})
        connectors = etree.SubElement(element, _q("ssd", "Connectors"))
        for kind in KINDS:
            for var in comp.variables_of(kind):
                if var.type not in SSP_TYPES:
                    continue
                connector = etree.SubElement(connectors, _q("ssd", "Connector"),
                                             name=var.name, kind=kind)
                unit = var.unit if var.type == "Real" and var.unit in units else None
                if unit:
                    used_units.add(unit)
                _typed(connector, "ssc", var.type, unit=unit)
        if name in ssv_files:
            bindings = etree.SubElement(element, _q("ssd", "ParameterBindings"))
            etree.SubElement(bindings, _q("ssd", "ParameterBinding"), {
                "type": "application/x-ssp-parameter-set", "source": ssv_files[name]})
    connections = etree.SubElement(system, _q("ssd", "Connections"))
    for c in scenario.connections:
        etree.SubElement(connections, _q("ssd", "Connection"), {
            "startElement": c.source, "startConnector": c.output,
            "endElement": c.target, "endConnector": c.input})
    if used_units:
        units_el = etree.SubElement(root, _q("ssd", "Units"))
        for unit in sorted(used_units):
            unit_el = etree.SubElement(units_el, _q("ssc", "Unit"), name=unit)
            etree.SubElement(unit_el, _q("ssc", "BaseUnit"),
                             {k: (str(int(v)) if k not in ("factor", "offset") else _number(v))
                              for k, v in units[unit].items()})
    experiment = etree.SubElement(root, _q("ssd", "DefaultExperiment"), {
        "startTime": _number(scenario.start_time), "stopTime": _number(scenario.stop_time)})
    annotations = etree.SubElement(experiment, _q("ssd", "Annotations"))
    annotation = etree.SubElement(annotations, _q("ssc", "Annotation"), type=OSP_ANNOTATION)
    algorithm = etree.SubElement(annotation, _q("osp", "Algorithm"))
    etree.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"),
                     baseStepSize=_number(scenario.step))
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def ssv_xml(set_name: str, comp: Component) -> bytes:
    """One component's values as an ``ssv:ParameterSet`` named ``set_name``."""
    from lxml import etree

    nsmap = {k: NS[k] for k in ("ssv", "ssc")}
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap=nsmap, attrib={
        "version": "1.0", "name": set_name, "generationTool": GENERATION_TOOL})
    parameters = etree.SubElement(root, _q("ssv", "Parameters"))
    for var, value in _values(comp).items():
        info = comp.variables[var]
        parameter = etree.SubElement(parameters, _q("ssv", "Parameter"), name=var)
        _typed(parameter, "ssv", info.type, value=value)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
