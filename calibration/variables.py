"""What the calibration fits: the base model's parameters and each candidate effect's.

A :class:`FitVariable` is one coefficient of the batched simulator
(calibration/simulate.py) with its bounds and scaling; the base variables map onto keys
of the gimbal's parameter file, a :class:`Candidate` maps its variables onto the
parameters of its effect in models/effects.py.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from calibration.base import COULOMB
from models.functions import FRICTION_SMOOTHING
from models.params import ParameterSet


@dataclass(frozen=True)
class FitVariable:
    """One fitted coefficient.

    Attributes
    ----------
    name : str
        Simulator coefficient (calibration.simulate.COEFFICIENTS).
    key : str
        Parameter-file key it is written to ("" for effect variables, which their
        candidate converts).
    unit : str
        SI unit.
    lower, upper : float
        Bounds.
    log : bool
        Optimise its logarithm (positive scale parameters).
    """

    name: str
    key: str
    unit: str
    lower: float
    upper: float
    log: bool = False

    def to_x(self, value: float) -> float:
        """Optimiser coordinate of ``value``."""
        return math.log(value) if self.log else value

    def from_x(self, x: float) -> float:
        return math.exp(x) if self.log else x

    @property
    def x_bounds(self) -> tuple[float, float]:
        return self.to_x(self.lower), self.to_x(self.upper)

    def clip(self, value: float) -> float:
        return min(max(value, self.lower), self.upper)


def base_variables(params: ParameterSet) -> tuple[FitVariable, ...]:
    """The base model's fitted parameters (DESIGN.md: J, B, Coulomb friction, dead zone,
    filter cut-off, R; L and K stay at the file's values), bounded around the values of
    ``params`` (the thesis file) by a factor of 20 where the value is a scale."""
    J, B, R = (params.value(k) for k in ("motor.J", "motor.B", "motor.R"))
    return (
        FitVariable("J", "motor.J", "kg.m^2", J / 20, J * 20, log=True),
        FitVariable("B", "motor.B", "N.m.s/rad", 0.0, B * 20 + 0.01),
        FitVariable("coulomb", COULOMB, "N.m", 0.0, 0.2),
        FitVariable("dead_zone", "input.dead_zone", "V", 0.0, 1.5),
        FitVariable("filter_hz", "input.filter_hz", "Hz", 0.5, 200.0, log=True),
        FitVariable("R", "motor.R", "ohm", R / 20, R * 20, log=True),
    )


@dataclass(frozen=True)
class Candidate:
    """An effect the base model lacks, as the calibration tries it.

    Attributes
    ----------
    name : str
        Effect name (models/effects.py, DESIGN.md).
    variables : tuple of FitVariable
        Its fitted coefficients.
    signal : str
        The signal its residual signature follows (for the report).
    primary : str
        The effect parameter whose sign and size must agree run by run.
    starts : tuple of dict
        Start values of its variables to try (nonlinear ones need a grid).
    to_effect : callable
        ``(values, travel_middle) -> {effect parameter: value}``.
    null : dict
        Values that switch it off where that is not all zeros.
    probe : bool
        Not linear at "off" even to first order (a delay looks like a slower filter):
        the residual analysis evaluates it at ``starts`` instead of differentiating.
    regressors : callable or None
        ``(run, values, travel_middle) -> {variable: torque per unit of it}`` for an
        effect linear in its torque variables (at the given non-linear ones): the
        equation-error start of its refit.
    """

    name: str
    variables: tuple[FitVariable, ...]
    signal: str
    primary: str
    starts: tuple[dict[str, float], ...]
    to_effect: Callable[[Mapping[str, float], float], dict[str, float]]
    null: dict[str, float] = field(default_factory=dict)
    probe: bool = False
    regressors: Callable[..., dict[str, np.ndarray]] | None = None


#: highest cogging frequency tried: a period of 16 mrad, four 10 ms samples of it at 1 rad/s
COGGING_MAX_CYCLES = 400.0


def _spring(v: Mapping[str, float], middle: float) -> dict[str, float]:
    k = v["spring_k"]
    rest = middle + v["spring_torque"] / k if k > 0 else middle
    return {"stiffness": k, "rest_position": rest}


def _cogging(v: Mapping[str, float], middle: float) -> dict[str, float]:
    # fitted about the middle of the travel, where period and phase do not trade off:
    # a sin(n (t - m)) + b cos(n (t - m)) = A sin(n t + phi), A = hypot(a, b),
    # phi = atan2(b, a) - n m (wrapped to (-pi, pi])
    a, b, n = v["cog_sin"], v["cog_cos"], v["cog_cycles"]
    phase = math.remainder(math.atan2(b, a) - n * middle, 2 * math.pi)
    return {"amplitude": math.hypot(a, b), "cycles": n, "phase": phase}


def _spring_regressors(run, values, middle):
    return {"spring_k": -(run.position - middle), "spring_torque": np.ones_like(run.position)}


def _stribeck_regressors(run, values, middle):
    r = run.rate / values["stribeck_ws"]
    return {"stribeck_F": -np.exp(-r * r) * np.tanh(run.rate / FRICTION_SMOOTHING)}


def _cogging_regressors(run, values, middle):
    n_theta = values["cog_cycles"] * (run.position - middle)
    return {"cog_sin": np.sin(n_theta), "cog_cos": np.cos(n_theta)}


CANDIDATES: dict[str, Candidate] = {c.name: c for c in (
    Candidate("harness_spring",
              (FitVariable("spring_k", "", "N.m/rad", 0.0, 10.0),
               FitVariable("spring_torque", "", "N.m", -0.2, 0.2)),
              "position (a torque proportional to theta - theta0)", "stiffness",
              ({"spring_k": 0.0, "spring_torque": 0.0},), _spring,
              regressors=_spring_regressors),
    Candidate("torque_bias",
              (FitVariable("bias", "", "N.m", -0.2, 0.2),),
              "a constant torque (drift one way at rest, asymmetric steps)", "torque",
              ({"bias": 0.0},), lambda v, m: {"torque": v["bias"]},
              regressors=lambda run, v, m: {"bias": np.ones_like(run.position)}),
    Candidate("stribeck_friction",
              (FitVariable("stribeck_F", "", "N.m", 0.0, 0.2),
               FitVariable("stribeck_ws", "", "rad/s", 0.002, 2.0, log=True)),
              "low rate (extra friction fading with |omega|)", "torque",
              tuple({"stribeck_F": 0.0, "stribeck_ws": w} for w in (0.02, 0.06, 0.2)),
              lambda v, m: {"torque": v["stribeck_F"], "velocity": v["stribeck_ws"]},
              null={"stribeck_ws": 0.06}, regressors=_stribeck_regressors),
    Candidate("input_delay",
              (FitVariable("delay", "", "s", 0.0, 0.1),),
              "the voltage's rate of change (a time shift of the response)", "delay",
              tuple({"delay": d} for d in (0.002, 0.005, 0.01, 0.02, 0.04)),
              lambda v, m: {"delay": v["delay"]}, probe=True),
    Candidate("current_offset",
              (FitVariable("current_offset", "", "A", -0.5, 0.5),),
              "a constant in the current (also at rest)", "offset",
              ({"current_offset": 0.0},), lambda v, m: {"offset": v["current_offset"]}),
    Candidate("cogging",
              (FitVariable("cog_sin", "", "N.m", -0.2, 0.2),
               FitVariable("cog_cos", "", "N.m", -0.2, 0.2),
               FitVariable("cog_cycles", "", "1/rev", 1.0, COGGING_MAX_CYCLES, log=True)),
              "position, periodically (a torque sin(n theta + phi))", "amplitude",
              (), _cogging, regressors=_cogging_regressors),
)}


def cogging_cycles_range(lower: float, upper: float, visited: float | None = None
                         ) -> tuple[float, float]:
    """Cogging periods per revolution the calibration considers (1/rev).

    Parameters
    ----------
    lower, upper : float
        The travel (rad): at least two periods over it (fewer cannot be told from a
        spring or a bias).
    visited : float, optional
        The span of positions the runs visit (rad): at least one period over it. A
        torque field the runs see less than one period of is not known to be periodic;
        a slow "cogging" fitted there mimics whatever smooth torque the data wants.

    The upper end is :data:`COGGING_MAX_CYCLES`.
    """
    low = 2 * 2 * math.pi / (upper - lower)
    if visited is not None and visited > 0:
        low = max(low, 2 * math.pi / visited)
    return min(low, COGGING_MAX_CYCLES), COGGING_MAX_CYCLES


def candidates_for(lower: float, upper: float, visited: float | None = None
                   ) -> dict[str, Candidate]:
    """:data:`CANDIDATES` with the bounds that depend on the travel and on the span of
    positions the runs visit (rad, see :func:`cogging_cycles_range`)."""
    low, high = cogging_cycles_range(lower, upper, visited)
    out = dict(CANDIDATES)
    cog = out["cogging"]
    out["cogging"] = replace(cog, variables=tuple(
        replace(v, lower=low, upper=high) if v.name == "cog_cycles" else v
        for v in cog.variables))
    return out
