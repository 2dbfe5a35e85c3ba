"""Declarations of FMU variables: the one place an FMU's interface is written.

An FMU's variables, their units, descriptions and start values are built from these
declarations (and those from the parameter files); the pythonfmu registration, the model
description and docs/fmus.md are generated from them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

CAUSALITIES = ("parameter", "input", "output")
VARIABILITIES = ("fixed", "tunable", "discrete", "continuous")
TYPES = ("Real", "Integer", "Boolean", "String")


@dataclass(frozen=True)
class Variable:
    """One FMU variable.

    Attributes
    ----------
    name : str
        FMI name (structured convention, e.g. ``position`` or ``motor.R``).
    causality : {"parameter", "input", "output"}
    variability : {"fixed", "tunable", "discrete", "continuous"}
    type : {"Real", "Integer", "Boolean", "String"}
    unit : str
        Unit of a Real ("" for none).
    description : str
        What it is, with the thesis equation or table it comes from.
    start : value
        Start value (parameters and inputs); outputs are calculated at initialisation.
    """

    name: str
    causality: str
    variability: str
    type: str
    unit: str
    description: str
    start: Any = None

    def __post_init__(self):
        if self.causality not in CAUSALITIES:
            raise ValueError(f"{self.name}: causality {self.causality!r} not in {CAUSALITIES}")
        if self.variability not in VARIABILITIES:
            raise ValueError(f"{self.name}: variability {self.variability!r}")
        if self.type not in TYPES:
            raise ValueError(f"{self.name}: type {self.type!r}")
        if self.causality != "output" and self.start is None:
            raise ValueError(f"{self.name}: a {self.causality} needs a start value")


def real_input(name: str, unit: str, description: str, start: float = 0.0) -> Variable:
    return Variable(name, "input", "continuous", "Real", unit, description, float(start))


def real_output(name: str, unit: str, description: str, discrete: bool = False) -> Variable:
    return Variable(name, "output", "discrete" if discrete else "continuous", "Real", unit,
                    description)


def parameter(name: str, start: Any, unit: str, description: str,
              tunable: bool = False) -> Variable:
    """A parameter; its FMI type follows the Python type of ``start``."""
    if isinstance(start, bool):
        kind = "Boolean"
    elif isinstance(start, int):
        kind = "Integer"
    elif isinstance(start, str):
        kind = "String"
    else:
        kind, start = "Real", float(start)
    return Variable(name, "parameter", "tunable" if tunable else "fixed", kind,
                    unit if kind == "Real" else "", description, start)


@dataclass(frozen=True)
class FmuSpec:
    """Everything that defines one FMU's interface.

    Attributes
    ----------
    name : str
        Model name and identifier (the FMU file is ``<name>.fmu``).
    description : str
        One line for the model description.
    variables : tuple of Variable
        In value-reference order.
    feedthrough : bool
        Whether the outputs depend directly on the inputs at the same instant (a sampled
        controller) or only on the state (a plant, a set-point generator). Written into
        ModelStructure; the co-simulation master orders components by it.
    fixed_step : float or None
        Communication step the FMU requires (a sampled controller), or None for any.
    """

    name: str
    description: str
    variables: tuple[Variable, ...]
    feedthrough: bool
    fixed_step: float | None = None

    def __post_init__(self):
        names = [v.name for v in self.variables]
        duplicates = {n for n in names if names.count(n) > 1}
        if duplicates:
            raise ValueError(f"{self.name}: duplicate variables {sorted(duplicates)}")

    def by_causality(self, causality: str) -> list[Variable]:
        return [v for v in self.variables if v.causality == causality]
