"""Where FMUs are found and what their model descriptions say (variables, feedthrough)."""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass
from pathlib import Path

REPO_FMU_DIR = Path(__file__).resolve().parents[1] / "build" / "fmus"
FMU_DIR_ENV = "GIMBAL_FMU_DIR"


@dataclass(frozen=True)
class VariableInfo:
    """One variable of an FMU's model description.

    Attributes
    ----------
    name, causality, variability, type : str
        As in the model description (``type`` is Real, Integer, Boolean, String or
        Enumeration).
    value_reference : int
    unit : str or None
        The declared unit (e.g. ``rad``, ``V``), None when the variable has none.
    start : str or None
        The declared start value as written in the model description.
    description : str or None
        The variable's description, None when it has none.
    """

    name: str
    causality: str
    variability: str
    type: str
    value_reference: int
    unit: str | None
    start: str | None = None
    description: str | None = None


def fmu_directories() -> list[Path]:
    """Where FMU names (not paths) are looked up: ``$GIMBAL_FMU_DIR``, then build/fmus."""
    dirs = [Path(p) for p in os.environ.get(FMU_DIR_ENV, "").split(os.pathsep) if p]
    return [*dirs, REPO_FMU_DIR]


def is_path_reference(reference: str) -> bool:
    """True when ``reference`` names a file (has a '/' or ends in '.fmu'), not an FMU name."""
    return "/" in reference or reference.endswith(".fmu")


def resolve_fmu(reference: str, base: Path) -> Path | None:
    """The FMU file a scenario's ``fmu = ...`` names.

    Parameters
    ----------
    reference : str
        A path (with '/' or '.fmu'), relative to ``base``, or a name looked up in
        :func:`fmu_directories`.
    base : Path
        The scenario file's directory.

    Returns
    -------
    Path or None
        None when there is no such file.
    """
    if is_path_reference(reference):
        path = (base / reference).resolve()
        return path if path.is_file() else None
    for folder in fmu_directories():
        path = folder / f"{reference}.fmu"
        if path.is_file():
            return path
    return None


def not_found(reference: str) -> str:
    """Why the FMU a scenario's ``fmu = ...`` names was not found, and what to do: an FMU
    of the set that is not built yet gets the build command; any other name gets the close
    names among the set's FMUs and those in :func:`fmu_directories` (a misspelling is not
    cured by building)."""
    if is_path_reference(reference):
        return f"FMU {reference!r} not found relative to the scenario file"
    from fmus.catalog import entries

    folders = fmu_directories()
    where = ", ".join(map(str, folders))
    catalog = set(entries())
    if reference in catalog:
        return (f"FMU {reference!r} not found in {where}: it is one of the set's FMUs, not "
                "built yet (run `python build.py` to build the FMUs)")
    present = {p.stem for folder in folders if folder.is_dir() for p in folder.glob("*.fmu")}
    close = difflib.get_close_matches(reference, sorted(catalog | present), n=1)
    return (f"FMU {reference!r} not found in {where}"
            + (f"; did you mean {close[0]!r}?" if close else
               " (expected the name of an FMU there, docs/fmus.md lists the set's, or a "
               "path to a .fmu file)"))


def read_variables(path: Path):
    """Model description of ``path``.

    Returns
    -------
    (ModelDescription, dict of str to VariableInfo, bool)
        fmpy's model description, the variables by name, and whether the component steps
        before the others in the master's (Gauss-Seidel) order: an output depends directly
        on an input (direct feedthrough), or the component is sampled: it has inputs, only
        discrete outputs and a fixed communication step
        (canHandleVariableCommunicationStepSize="false"), so that the outputs after a step
        are the values it computed from the inputs at the step's start and held over the
        step (the set's controllers, docs/fmu_hosts.md).
    """
    from fmpy import read_model_description

    md = read_model_description(str(path))
    variables = {v.name: VariableInfo(v.name, v.causality, v.variability, v.type,
                                      v.valueReference, v.unit, v.start, v.description)
                 for v in md.modelVariables}
    feedthrough = False
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    for unknown in md.outputs:
        deps = unknown.dependencies
        # no dependencies attribute: the output may depend on every input (FMI 2.0)
        if deps is None or any(d.name in inputs for d in deps):
            feedthrough = feedthrough or bool(inputs)
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    cs = md.coSimulation
    sampled = bool(inputs) and bool(outputs) and cs is not None and \
        not cs.canHandleVariableCommunicationStepSize and \
        all(v.variability == "discrete" for v in outputs)
    return md, variables, feedthrough or sampled
