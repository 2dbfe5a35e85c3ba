"""The parsed scenario: components, connections and the :class:`Scenario` the master runs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.criteria import Criterion
from cosim.fmu_files import VariableInfo
from fmus.variables import DELAYED_HOST

#: ``(component, variable)``: one variable of one component
Reference = tuple[str, str]


@dataclass
class Component:
    """One FMU instance of a scenario.

    Attributes
    ----------
    name : str
        The scenario's name of the instance (``[components.<name>]``).
    fmu : Path
    model_identifier, guid : str
        From the model description (co-simulation).
    variables : dict of str to VariableInfo
    parameters, start : dict
        Values set before initialisation: parameters and input start values.
    step_ratio : int
        The component steps every ``step_ratio``-th communication point, over
        ``step_ratio`` base steps.
    feedthrough : bool
        The component steps first (cosim.fmu_files.read_variables): an output depends
        directly on an input, or it is a sampled component (the controllers).
    model_name : str
        The model description's modelName (the catalog's FMU name for the set's FMUs).
    """

    name: str
    fmu: Path
    model_identifier: str
    guid: str
    variables: dict[str, VariableInfo]
    parameters: dict[str, Any]
    start: dict[str, Any]
    step_ratio: int
    feedthrough: bool
    model_name: str = ""

    def variables_of(self, causality: str) -> list[VariableInfo]:
        """The variables of ``causality`` (input, output, parameter...), in declared order."""
        return [v for v in self.variables.values() if v.causality == causality]

    def values_for_host(self, jacobi: bool) -> dict[str, Any]:
        """The values set before initialisation: the parameters and input start values, and
        for a Jacobi host (each output acts a step after the doStep that computed it) the
        FMU's ``DELAYED_HOST`` parameter true where it declares one and the scenario does
        not set it: a controller then takes the sample it computed in initialisation, which
        the host applies over the first step, as its first (fmus/controller.py)."""
        values = {**self.parameters, **self.start}
        if jacobi and DELAYED_HOST in self.variables and DELAYED_HOST not in values:
            values[DELAYED_HOST] = True
        return values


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
    """A validated scenario, ready for :func:`cosim.master.run`.

    Attributes
    ----------
    start_time, stop_time, step : float
        Seconds; ``step`` is the base communication step h.
    record : list of (component, variable)
        The recorded variables, in column order after ``time``.
    gimbals : dict
        Gimbal name -> ((set-point reference), (position reference)).
    hardware : dict of str to str
        The ``[hardware]`` table: component -> gimbal channel.
    log : dict
        Measured-data column -> reference (``[log]``).
    events : list of cosim.events.Event
        ``[[events]]``, checked (none: the master's lean loop).
    """

    path: Path
    name: str
    description: str
    start_time: float
    stop_time: float
    step: float
    components: dict[str, Component]
    connections: list[Connection]
    record: list[Reference]
    gimbals: dict[str, tuple[Reference, Reference]]
    criteria: list[Criterion]
    hardware: dict[str, str] = field(default_factory=dict)
    log: dict[str, Reference] = field(default_factory=dict)
    events: list = field(default_factory=list)

    @property
    def steps(self) -> int:
        """Number of base communication steps."""
        return round((self.stop_time - self.start_time) / self.step)

    def time(self, n: int) -> float:
        """Communication point n (s): t0 + n h (never accumulated)."""
        return self.start_time + n * self.step
