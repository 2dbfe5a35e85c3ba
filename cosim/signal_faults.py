"""Signal-level faults of a scenario's events (``fault = {...}``, docs/scenarios.md): the
master applies them between a connection's output and its input, so that they act alike on
every FMU (pythonfmu, standalone C, the hardware FMU). Not to be confused with
hardware/faults.py, which corrupts the serial wire inside the virtual gimbal.

:data:`FAULT_KINDS` declares every kind once, with its parameters: the loader checks a
fault against it (cosim/events.py), the master applies it (:class:`ActiveFault`), and the
reference table of docs/scenarios.md is generated from it (``gimbal docs``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class FaultParameter:
    """One parameter of a fault kind.

    Attributes
    ----------
    name : str
        Its key in the fault's table.
    check : str
        What it must be: ``number`` (finite), ``positive`` (finite, > 0), ``count`` (an
        integer >= 1) or ``seed`` (an integer >= 0).
    doc : str
        What it means, with its unit.
    """

    name: str
    check: str
    doc: str


@dataclass(frozen=True)
class FaultKind:
    """One kind of fault.

    Attributes
    ----------
    name : str
        The value of ``kind``.
    doc : str
        What the input receives while the fault is active (``x``: the output's value).
    parameters : tuple of FaultParameter
        Its required keys besides ``kind``, the connection and the time keys.
    example : str
        A complete ``fault`` table of this kind (docs and tests).
    on_link : bool
        The fault acts on the hardware FMU's serial link, not on a connection (it takes no
        ``connection`` and needs ``--hardware``).
    """

    name: str
    doc: str
    parameters: tuple[FaultParameter, ...] = ()
    example: str = ""
    on_link: bool = False


_CONNECTION = '"inner_plant.position -> inner_controller.position"'

#: every fault kind, in the order the docs list them
FAULT_KINDS: dict[str, FaultKind] = {k.name: k for k in (
    FaultKind("stuck", "the value the output had when the fault started, held",
              example=f'{{ connection = {_CONNECTION}, kind = "stuck", duration = 0.3 }}'),
    FaultKind("offset", "`x + value`",
              (FaultParameter("value", "number", "added, in the connection's unit"),),
              f'{{ connection = {_CONNECTION}, kind = "offset", value = 1e-3 }}'),
    FaultKind("gain", "`value * x`",
              (FaultParameter("value", "number", "factor (1: no change)"),),
              f'{{ connection = {_CONNECTION}, kind = "gain", value = 0.9, until = 2.0 }}'),
    FaultKind("noise", "`x` plus a normal draw of mean 0 and standard deviation `sd`, one "
              "per communication point; the same `seed`, the same draws",
              (FaultParameter("sd", "positive", "standard deviation, in the connection's unit"),
               FaultParameter("seed", "seed", "seed of the fault's own generator")),
              f'{{ connection = {_CONNECTION}, kind = "noise", sd = 2e-4, seed = 1 }}'),
    FaultKind("delay", "the output's value `samples` communication points earlier (before "
              "the run's first point: the first point's)",
              (FaultParameter("samples", "count", "delay in communication points"),),
              f'{{ connection = {_CONNECTION}, kind = "delay", samples = 3, duration = 0.5 }}'),
    FaultKind("quantise", "`x` rounded to a multiple of `step`",
              (FaultParameter("step", "positive", "quantum, in the connection's unit"),),
              f'{{ connection = {_CONNECTION}, kind = "quantise", step = 1e-3 }}'),
    FaultKind("saturate", "`x` clipped to [`low`, `high`]",
              (FaultParameter("low", "number", "lower bound"),
               FaultParameter("high", "number", "upper bound, above low")),
              '{ connection = "inner_controller.voltage -> inner_plant.voltage", '
              'kind = "saturate", low = -6.0, high = 6.0, duration = 0.2 }'),
    FaultKind("nan", "NaN: the receiving FMU must refuse it (an FMI call status worse than "
              "warning); the run then stops naming the component and the input, and stops "
              "likewise when the FMU accepts it",
              example=f'{{ connection = {_CONNECTION}, kind = "nan", duration = 0.01 }}'),
    FaultKind("link_dropout", "(no connection) the hardware FMU sends no frame for the "
              "fault's duration, so the device's watchdog must turn the drives off; the "
              "run then stops with the device's fault. Needs `--hardware`",
              example='{ kind = "link_dropout", duration = 0.15 }', on_link=True),
)}

#: the keys every fault table may have besides its kind's parameters
TIME_KEYS = ("duration", "until")
COMMON_KEYS = ("kind", "connection", *TIME_KEYS)


@dataclass
class ActiveFault:
    """A fault as the master applies it, one value per communication point.

    Parameters
    ----------
    kind : str
        One of :data:`FAULT_KINDS` that acts on a connection.
    parameters : dict
        The kind's parameters (checked by the loader).
    """

    kind: str
    parameters: dict = field(default_factory=dict)

    def __post_init__(self):
        self._held: float | None = None
        p = self.parameters
        self._rng = np.random.default_rng(int(p["seed"])) if self.kind == "noise" else None
        #: ``delay``: the output's values of the last ``samples + 1`` points, newest last
        self.history: deque[float] = deque(maxlen=int(p.get("samples", 0)) + 1)

    @property
    def observes(self) -> bool:
        """Whether the fault needs the output's every value, active or not (``delay``)."""
        return self.kind == "delay"

    def observe(self, x: float) -> None:
        """The output's value at this point (called at every point, before :meth:`apply`)."""
        self.history.append(x)

    def start(self) -> None:
        """The fault begins (``stuck`` holds the next value it sees)."""
        self._held = None

    def apply(self, x: float) -> float:
        """The value the input receives at this point, the output being ``x``."""
        kind, p = self.kind, self.parameters
        if kind == "stuck":
            if self._held is None:
                self._held = x
            return self._held
        if kind == "offset":
            return x + p["value"]
        if kind == "gain":
            return x * p["value"]
        if kind == "noise":
            return x + float(self._rng.normal(0.0, p["sd"]))
        if kind == "delay":
            return self.history[0] if self.history else x
        if kind == "quantise":
            return p["step"] * round(x / p["step"]) if math.isfinite(x) else x
        if kind == "saturate":
            return min(max(x, p["low"]), p["high"])
        if kind == "nan":
            return math.nan
        raise ValueError(f"fault kind {kind!r} does not act on a connection")
