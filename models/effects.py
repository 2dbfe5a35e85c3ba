"""Physical effects the thesis models lack, as optional terms of a plant (off by default).

A parameter file switches an effect on with a table ``[effects.<name>]`` holding its
parameters (the calibration writes them; the virtual gimbal's configuration can add them
without telling the PC-side models). The names are fixed (docs/design.md); :data:`EFFECTS`
lists each one's parameters and :data:`TERMS` its formula (``gimbal docs`` prints both
into docs/parameters.md).

Signs: a torque here acts on the gimbal like the motor's (positive drives theta up), so a
spring pulls back with ``-k (theta - theta0)`` and friction opposes the rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from models.params import Parameter, ParameterFileError, ParameterSet

# effect -> {parameter: (unit, meaning)}
EFFECTS: dict[str, dict[str, tuple[str, str]]] = {
    "harness_spring": {"stiffness": ("N.m/rad", "spring constant k"),
                       "rest_position": ("rad", "position theta0 where the spring is slack")},
    "torque_bias": {"torque": ("N.m", "constant torque tau (an imbalance, a harness weight)")},
    "stribeck_friction": {"torque": ("N.m", "extra friction F at zero speed"),
                          "velocity": ("rad/s", "Stribeck velocity ws where it has fallen "
                                                "to 1/e")},
    "input_delay": {"delay": ("s", "transport delay d of the voltage")},
    "current_offset": {"offset": ("A", "offset i0 added to the measured current")},
    "cogging": {"amplitude": ("N.m", "amplitude A"),
                "cycles": ("1/rev", "periods n per revolution"),
                "phase": ("rad", "phase phi")},
    # not a calibration candidate: the "effect outside the list" the tests inject
    "vibration": {"amplitude": ("N.m", "amplitude A of a torque periodic in time (a fan, "
                                       "a pump on the rig's frame)"),
                  "frequency": ("Hz", "frequency f"),
                  "phase": ("rad", "phase phi at t = 0")},
}
# effect -> the term it adds (documentation; Effects.torque is the code)
TERMS: dict[str, str] = {
    "harness_spring": "torque -k (theta - theta0)",
    "torque_bias": "constant torque tau",
    "stribeck_friction": "sliding friction -(Fc + F exp(-(w/ws)^2)) sign(w); the gimbal breaks "
                         "away at Fc + F (models/friction.py)",
    "input_delay": "the voltage reaches the input filter d seconds later",
    "current_offset": "i0 added to the measured current",
    "cogging": "torque A sin(n theta + phi)",
    "vibration": "torque A sin(2 pi f t + phi), held over each plant step at its middle",
}
TORQUE_EFFECTS = ("harness_spring", "torque_bias", "stribeck_friction", "cogging",
                  "vibration")


@dataclass(frozen=True)
class Effects:
    """The effects switched on in a parameter set, with their values."""

    values: dict[str, dict[str, float]]

    @classmethod
    def of(cls, params: ParameterSet) -> Effects:
        found: dict[str, dict[str, float]] = {}
        for name, spec in EFFECTS.items():
            present = {k for k in spec if f"effects.{name}.{k}" in params}
            if not present:
                continue
            missing = sorted(set(spec) - present)
            if missing:
                raise ParameterFileError(f"{params.origin}: effects.{name} lacks "
                                         f"{', '.join(missing)}")
            found[name] = {k: params.value(f"effects.{name}.{k}") for k in spec}
        unknown = sorted({n.split(".")[1] for n in params if n.startswith("effects.")}
                         - set(EFFECTS))
        if unknown:
            raise ParameterFileError(f"{params.origin}: unknown effect(s) {', '.join(unknown)}; "
                                     f"known: {', '.join(EFFECTS)}")
        return cls(found)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.values)

    @property
    def has_torque(self) -> bool:
        return any(n in self.values for n in TORQUE_EFFECTS)

    def stiffness(self) -> float:
        """Largest |d torque / d theta| of the torque effects (N.m/rad)."""
        c = self.values.get("cogging", {})
        return abs(self.values.get("harness_spring", {}).get("stiffness", 0.0)) + \
            abs(c.get("amplitude", 0.0) * c.get("cycles", 0.0))

    @property
    def input_delay(self) -> float:
        return self.values.get("input_delay", {}).get("delay", 0.0)

    @property
    def current_offset(self) -> float:
        return self.values.get("current_offset", {}).get("offset", 0.0)

    def torque(self, theta: float, omega: float) -> float:
        """Sum of the torque effects (N.m) at position ``theta`` and rate ``omega``, but
        Stribeck friction, which is part of the plant's stick-slip friction
        (models/friction.py)."""
        v = self.values
        total = 0.0
        if "harness_spring" in v:
            e = v["harness_spring"]
            total -= e["stiffness"] * (theta - e["rest_position"])
        if "torque_bias" in v:
            total += v["torque_bias"]["torque"]
        if "cogging" in v:
            e = v["cogging"]
            total += e["amplitude"] * math.sin(e["cycles"] * theta + e["phase"])
        return total

    @property
    def has_clock(self) -> bool:
        """Whether an effect depends on time (the plant then keeps a clock)."""
        return "vibration" in self.values

    def time_torque(self, t: float) -> float:
        """Torque of the time-dependent effects (N.m) at time ``t`` (s)."""
        e = self.values.get("vibration")
        if e is None:
            return 0.0
        return e["amplitude"] * math.sin(2.0 * math.pi * e["frequency"] * t + e["phase"])


def with_effects(params: ParameterSet, effects: dict[str, dict[str, float]], source: str
                 ) -> ParameterSet:
    """``params`` with effects added or replaced (``{name: {parameter: value}}``)."""
    added: dict[str, Parameter] = {}
    for name, values in effects.items():
        if name not in EFFECTS:
            raise ParameterFileError(f"unknown effect {name!r}; known: {', '.join(EFFECTS)}")
        spec = EFFECTS[name]
        unknown = sorted(set(values) - set(spec))
        missing = sorted(set(spec) - set(values))
        if unknown or missing:
            raise ParameterFileError(
                f"effect {name}: " + "; ".join(
                    ([f"unknown parameter(s) {', '.join(unknown)}"] if unknown else []) +
                    ([f"missing {', '.join(missing)}"] if missing else [])) +
                f" (expected {', '.join(spec)})")
        for key, value in values.items():
            if isinstance(value, bool) or not isinstance(value, int | float) or \
                    not math.isfinite(value):
                raise ParameterFileError(f"effect {name}.{key}: expected a number, got "
                                         f"{value!r}")
            unit, meaning = spec[key]
            pname = f"effects.{name}.{key}"
            added[pname] = Parameter(pname, float(value), unit, f"{source} ({meaning})")
    return params.with_parameters(added)


def with_host_values(params: ParameterSet, values: dict[str, float], source: str,
                     model: str) -> ParameterSet:
    """``params`` with the model parameters a host sets on top of them (a plant FMU's
    parameters, a scenario's values): each replaces the set's value, and a parameter of an
    effect the set lacks adds that effect (its other parameters 0, as the FMU's start
    values are).

    Parameters
    ----------
    params : ParameterSet
        The parameter file's (or the built-in thesis) parameters.
    values : dict
        Dotted parameter name -> value (in the parameter's unit).
    source : str
        Recorded as the source of every value set.
    model : str
        What ``params`` are, for the message (a path, "the built-in (thesis) parameters").

    Raises
    ------
    ParameterFileError
        A name the model of ``params`` does not have.
    """
    effects: dict[str, dict[str, float]] = {}
    for name in values:
        if name.startswith("effects.") and name not in params:
            effect = name.split(".")[1]
            if effect in EFFECTS:
                effects[effect] = {key: values.get(f"effects.{effect}.{key}", 0.0)
                                   for key in EFFECTS[effect]}
    if effects:
        params = with_effects(params, effects, source)
    unknown = sorted(n for n in values if n not in params)
    if unknown:
        raise ParameterFileError(
            f"{', '.join(unknown)}: not a parameter of the model of {model}; set only the "
            "parameters that model has (friction.coulomb belongs to a parameter file with "
            "load_torque = \"coulomb\")")
    added = {f"effects.{e}.{k}" for e in effects for k in EFFECTS[e]}
    rest = {n: v for n, v in values.items() if n not in added}
    return params.with_values(rest, source) if rest else params
