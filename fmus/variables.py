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
    declared_type : str
        Name of a :data:`TYPE_DEFINITIONS` entry ("" for none): the variable's quantity,
        unit, display unit (mrad for angles) and nominal value come from it.
    min, max : float or None
        Hard limits of the value (a Real): the drive's voltage clamp, the travel.
    """

    name: str
    causality: str
    variability: str
    type: str
    unit: str
    description: str
    start: Any = None
    declared_type: str = ""
    min: float | None = None
    max: float | None = None

    def __post_init__(self):
        if self.causality not in CAUSALITIES:
            raise ValueError(f"{self.name}: causality {self.causality!r} not in {CAUSALITIES}")
        if self.variability not in VARIABILITIES:
            raise ValueError(f"{self.name}: variability {self.variability!r}")
        if self.type not in TYPES:
            raise ValueError(f"{self.name}: type {self.type!r}")
        if self.causality != "output" and self.start is None:
            raise ValueError(f"{self.name}: a {self.causality} needs a start value")
        if self.declared_type:
            declared = TYPE_DEFINITIONS[self.declared_type]
            if self.type != "Real" or declared.unit != self.unit:
                raise ValueError(f"{self.name}: declared type {self.declared_type} is a Real "
                                 f"in {declared.unit}, not a {self.type} in {self.unit!r}")


@dataclass(frozen=True)
class TypeDefinition:
    """A Real type of the model description's TypeDefinitions.

    Attributes
    ----------
    name, quantity, unit : str
        FMI type name, physical quantity and unit.
    nominal : float
        Typical magnitude (in ``unit``), for hosts that scale tolerances.
    display_unit : str
        Unit to show values in ("" for ``unit`` itself); defined in :data:`DISPLAY_UNITS`.
    """

    name: str
    quantity: str
    unit: str
    nominal: float
    display_unit: str = ""


#: display units: (base unit, factor): value in the display unit = factor * value in it
#: the Boolean parameter that tells a sampled FMU (the controllers) that its host applies
#: each output a communication step after the doStep that computed it, and the output of
#: initialisation mode over the first step: a Jacobi host (libcosim, Ecos, the project's
#: master with --algorithm jacobi, which set it: cosim/model.py values_for_host)
DELAYED_HOST = "delayed_host"

DISPLAY_UNITS = {"mrad": ("rad", 1000.0), "mrad/s": ("rad/s", 1000.0)}

#: the declared types of the set (a variable names one in ``declared_type``)
TYPE_DEFINITIONS = {t.name: t for t in (
    TypeDefinition("Voltage", "ElectricPotential", "V", 1.0),
    TypeDefinition("Angle", "Angle", "rad", 1.0, "mrad"),
    TypeDefinition("AngularVelocity", "AngularVelocity", "rad/s", 1.0),
    TypeDefinition("Current", "ElectricCurrent", "A", 1.0),
)}
DECLARED_BY_UNIT = {t.unit: t.name for t in TYPE_DEFINITIONS.values()}


def real_input(name: str, unit: str, description: str, start: float = 0.0,
               limits: tuple[float, float] | None = None) -> Variable:
    """A continuous Real input; ``limits`` (min, max) where the value is a hard limit."""
    lo, hi = limits or (None, None)
    return Variable(name, "input", "continuous", "Real", unit, description, float(start),
                    DECLARED_BY_UNIT.get(unit, ""), lo, hi)


def real_output(name: str, unit: str, description: str, discrete: bool = False,
                limits: tuple[float, float] | None = None) -> Variable:
    """A Real output (discrete: it changes only at communication points)."""
    lo, hi = limits or (None, None)
    return Variable(name, "output", "discrete" if discrete else "continuous", "Real", unit,
                    description, None, DECLARED_BY_UNIT.get(unit, ""), lo, hi)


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
    unit = unit if kind == "Real" else ""
    return Variable(name, "parameter", "tunable" if tunable else "fixed", kind, unit,
                    description, start, DECLARED_BY_UNIT.get(unit, "") if kind == "Real" else "")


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
        Whether the outputs depend directly on the inputs at the same communication point
        (without a doStep in between). No FMU of the set has it: a sampled controller
        computes its voltage in doStep from the inputs at the step's start and holds it over
        the step (docs/fmu_hosts.md). Written into ModelStructure.
    fixed_step : float or None
        Communication step the FMU requires (a sampled controller), or None for any
        (written as canHandleVariableCommunicationStepSize="false" and the
        DefaultExperiment stepSize).
    start_time, stop_time : float
        The DefaultExperiment: the thesis scenario the FMU is used in (its stepSize is
        ``fixed_step``, only where the FMU requires one: the scenario loader reads it as the
        component's step).
    """

    name: str
    description: str
    variables: tuple[Variable, ...]
    feedthrough: bool
    fixed_step: float | None = None
    start_time: float = 0.0
    stop_time: float = 1.0

    def __post_init__(self):
        names = [v.name for v in self.variables]
        duplicates = {n for n in names if names.count(n) > 1}
        if duplicates:
            raise ValueError(f"{self.name}: duplicate variables {sorted(duplicates)}")

    @property
    def default_experiment(self) -> dict[str, float]:
        """Keyword arguments of pythonfmu's DefaultExperiment."""
        return {"start_time": self.start_time, "stop_time": self.stop_time,
                "step_size": self.fixed_step}

    @property
    def options(self) -> dict[str, bool]:
        """Capability flags that follow from the spec (build.py adds the common ones)."""
        return {"canHandleVariableCommunicationStepSize": self.fixed_step is None}

    def by_causality(self, causality: str) -> list[Variable]:
        return [v for v in self.variables if v.causality == causality]
