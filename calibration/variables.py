"""What the calibration fits: the base model's parameters and each candidate effect's.

A :class:`FitVariable` is one coefficient of the batched simulator
(calibration/simulate.py) with its bounds and scaling; the base variables map onto keys
of the gimbal's parameter file, a :class:`Candidate` maps its variables onto the
parameters of its effect in models/effects.py.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from calibration.base import COULOMB
from models.effects import EFFECTS
from models.params import ParameterSet

if TYPE_CHECKING:
    from calibration.simulate import Travel


@dataclass(frozen=True)
class FitVariable:
    """One fitted coefficient.

    Attributes
    ----------
    name : str
        Simulator coefficient (:data:`COEFFICIENTS`).
    key : str
        Parameter-file key it is written to ("" for effect variables, which their
        candidate converts).
    unit : str
        SI unit.
    lower, upper : float
        Bounds.
    log : bool
        Optimise its logarithm (positive scale parameters).
    prior : float or None
        Prior knowledge of the value (a data sheet's), or None.
    prior_spread : float
        Its uncertainty, in optimiser coordinates (for a ``log`` variable a relative
        spread: 0.1 is about 10 %). The fit adds ``(x - prior) / prior_spread`` to its
        residuals: where the data cannot tell the value it stays near the prior.
    scan : callable or None
        ``value -> grid`` for a variable whose cost is not smooth or has many valleys: after
        a fit it is scanned on this one-dimensional grid around its value
        (calibration.fit.scan). None: the optimiser alone moves it.
    """

    name: str
    key: str
    unit: str
    lower: float
    upper: float
    log: bool = False
    prior: float | None = None
    prior_spread: float = math.inf
    scan: Callable[[float], np.ndarray] | None = None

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


# The scan grids of the variables whose cost is not smooth (FitVariable.scan): the dead
# zone switches the current on and off; a cogging period, a Stribeck velocity and a delay
# trade against phases and filters.

def _dead_zone_scan(value: float) -> np.ndarray:
    return np.concatenate([value * np.linspace(0.4, 1.6, 25), np.linspace(0, 0.3, 7)])


def _cycles_scan(value: float) -> np.ndarray:
    return value * np.linspace(0.85, 1.15, 61)


def _stribeck_velocity_scan(value: float) -> np.ndarray:
    return value * np.geomspace(0.3, 3.0, 15)


def _delay_scan(value: float) -> np.ndarray:
    return np.linspace(0.0, max(2 * value, 0.03), 16)


#: relative uncertainty of the starting file's torque constant: weak (a data sheet's K is
#: good to about 10 %; a rig's motor may be another one), so that the back-emf decides
#: where it can and the prior only where it cannot
K_PRIOR_SPREAD = 0.2


def base_variables(params: ParameterSet) -> tuple[FitVariable, ...]:
    """The base model's fitted parameters (docs/design.md: J, B, Coulomb friction, dead
    zone, filter cut-off, R and K; L stays at the file's value), bounded around the values
    of ``params`` (the thesis file) by a factor of 20 where the value is a scale.

    K is fitted: it sets the scale of every torque (the drive's is K i, with i measured),
    and the back-emf term K omega / R of the current separates it from R and J. Held at a
    data sheet's value that is off by some per cent, every fitted torque (friction, bias,
    spring, cogging) would be off by as much. But step tests tell K only through the small
    back-emf share of the current (J and K trade against each other in the position), so
    the file's value enters as a prior with :data:`K_PRIOR_SPREAD`: the fit moves K only as
    far as the current asks. K is bounded to a factor of 3 around the file's value."""
    J, B, R, K = (params.value(k) for k in ("motor.J", "motor.B", "motor.R", "motor.K"))
    return (
        FitVariable("J", "motor.J", "kg.m^2", J / 20, J * 20, log=True),
        FitVariable("B", "motor.B", "N.m.s/rad", 0.0, B * 20 + 0.01),
        FitVariable("coulomb", COULOMB, "N.m", 0.0, 0.2),
        FitVariable("dead_zone", "input.dead_zone", "V", 0.0, 1.5, scan=_dead_zone_scan),
        FitVariable("filter_hz", "input.filter_hz", "Hz", 0.5, 200.0, log=True),
        FitVariable("R", "motor.R", "ohm", R / 20, R * 20, log=True),
        FitVariable("K", "motor.K", "N.m/A", K / 3, K * 3, log=True, prior=K,
                    prior_spread=K_PRIOR_SPREAD),
    )


@dataclass(frozen=True)
class Candidate:
    """An effect the base model lacks, as the calibration tries it.

    Attributes
    ----------
    name : str
        Effect name: a key of models.effects.EFFECTS (the one list of effect names,
        docs/design.md); :func:`to_effect` returns its parameters.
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
    size_variables : tuple of str
        The variables that are all zero when the effect is off: its size, whose
        significance decides whether it is there at all (calibration/uncertainty.py).
    contains : mapping
        Simpler candidates this one contains, each with how its variables map onto theirs
        when its own extra ones are zero (``{"torque_bias": {"bias": "spring_torque"}}``:
        a spring with no stiffness is a constant torque).
    null_grid : callable or None
        ``(candidate, travel) -> values`` of its one non-linear variable (the one not in
        ``size_variables``) at which the residual analysis tests it, its size held at zero;
        None for an effect linear in all its variables (or a probed one).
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
    size_variables: tuple[str, ...] = ()
    contains: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    null_grid: Callable[[Candidate, Travel], Sequence[float]] | None = None

    def __post_init__(self):
        if self.name not in EFFECTS:
            raise ValueError(f"candidate {self.name!r} is not an effect of "
                             f"models.effects.EFFECTS ({', '.join(EFFECTS)})")

    def nulls(self, travel: Travel) -> list[dict[str, float]]:
        """Points where the candidate is off, one per value of its non-linear variable
        (:attr:`null_grid`), or for a probed candidate its probe points."""
        if self.probe:
            return [dict(s) for s in self.starts]
        off = {name: 0.0 for name in self.size_variables}
        if self.null_grid is None:
            return [{v.name: 0.0 for v in self.variables}]
        (scanned,) = (v.name for v in self.variables if v.name not in self.size_variables)
        return [{**off, scanned: float(value)} for value in self.null_grid(self, travel)]

    def nested_values(self, other: str, values: Mapping[str, float]) -> dict[str, float]:
        """The values of candidate ``other``'s variables that this candidate's ``values``
        imply, when it contains ``other`` (else none)."""
        return {theirs: values[mine] for theirs, mine in self.contains.get(other, {}).items()}


#: the fewest periods of a cogging torque the runs must visit for it to be considered
MIN_PERIODS_SEEN = 0.75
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


def cogging_grid(candidate: Candidate, travel: Travel) -> np.ndarray:
    """Cogging periods per revolution the score test scans: the candidate's range of
    ``cog_cycles`` (:func:`cogging_cycles_range`), in steps that keep the phase error over
    the travel below a quarter period."""
    cycles = next(v for v in candidate.variables if v.name == "cog_cycles")
    step = 0.25 * 2 * math.pi / (travel.upper - travel.lower)
    return np.arange(cycles.lower, cycles.upper + step, step)


def _stribeck_grid(candidate: Candidate, travel: Travel) -> list[float]:
    return [s["stribeck_ws"] for s in candidate.starts]


def _spring_regressors(run, values, middle):
    return {"spring_k": -(run.position - middle), "spring_torque": np.ones_like(run.position)}


def _stribeck_regressors(run, values, middle):
    r = run.rate / values["stribeck_ws"]
    return {"stribeck_F": -np.exp(-r * r) * np.sign(run.rate)}


def _cogging_regressors(run, values, middle):
    n_theta = values["cog_cycles"] * (run.position - middle)
    return {"cog_sin": np.sin(n_theta), "cog_cos": np.cos(n_theta)}


CANDIDATES: dict[str, Candidate] = {c.name: c for c in (
    Candidate("harness_spring",
              (FitVariable("spring_k", "", "N.m/rad", 0.0, 10.0),
               FitVariable("spring_torque", "", "N.m", -0.2, 0.2)),
              "position (a torque proportional to theta - theta0)", "stiffness",
              ({"spring_k": 0.0, "spring_torque": 0.0},), _spring,
              regressors=_spring_regressors, size_variables=("spring_k",),
              contains={"torque_bias": {"bias": "spring_torque"}}),
    Candidate("torque_bias",
              (FitVariable("bias", "", "N.m", -0.2, 0.2),),
              "a constant torque (drift one way at rest, asymmetric steps)", "torque",
              ({"bias": 0.0},), lambda v, m: {"torque": v["bias"]},
              regressors=lambda run, v, m: {"bias": np.ones_like(run.position)},
              size_variables=("bias",)),
    Candidate("stribeck_friction",
              (FitVariable("stribeck_F", "", "N.m", 0.0, 0.2),
               FitVariable("stribeck_ws", "", "rad/s", 0.002, 2.0, log=True,
                           scan=_stribeck_velocity_scan)),
              "low rate (extra friction fading with |omega|)", "torque",
              tuple({"stribeck_F": 0.0, "stribeck_ws": w} for w in (0.02, 0.06, 0.2)),
              lambda v, m: {"torque": v["stribeck_F"], "velocity": v["stribeck_ws"]},
              null={"stribeck_ws": 0.06}, regressors=_stribeck_regressors,
              size_variables=("stribeck_F",), null_grid=_stribeck_grid),
    Candidate("input_delay",
              (FitVariable("delay", "", "s", 0.0, 0.1, scan=_delay_scan),),
              "the voltage's rate of change (a time shift of the response)", "delay",
              tuple({"delay": d} for d in (0.002, 0.005, 0.01, 0.02, 0.04)),
              lambda v, m: {"delay": v["delay"]}, probe=True, size_variables=("delay",)),
    Candidate("current_offset",
              (FitVariable("current_offset", "", "A", -0.5, 0.5),),
              "a constant in the current (also at rest)", "offset",
              ({"current_offset": 0.0},), lambda v, m: {"offset": v["current_offset"]},
              size_variables=("current_offset",)),
    Candidate("cogging",
              (FitVariable("cog_sin", "", "N.m", -0.2, 0.2),
               FitVariable("cog_cos", "", "N.m", -0.2, 0.2),
               FitVariable("cog_cycles", "", "1/rev", 1.0, COGGING_MAX_CYCLES, log=True,
                           scan=_cycles_scan)),
              "position, periodically (a torque sin(n theta + phi))", "amplitude",
              (), _cogging, regressors=_cogging_regressors,
              size_variables=("cog_sin", "cog_cos"), null_grid=cogging_grid),
)}

#: the base model's coefficients of the fitting simulator (base_variables fits them; L and
#: the travel come from the file)
BASE_COEFFICIENTS = ("J", "B", "coulomb", "dead_zone", "filter_hz", "R", "K")
#: every coefficient the fitting simulator takes: the base model's, then each candidate's
#: (calibration.simulate.simulate)
COEFFICIENTS = (*BASE_COEFFICIENTS,
                *(v.name for c in CANDIDATES.values() for v in c.variables))
#: units of a torque: a coefficient in one of them scales with the torque similarity
TORQUE_UNITS = ("N.m", "N.m/rad")
#: the coefficients the torque similarity scales (calibration.fit.torque_scaled): inertia,
#: torque constant, and every torque
TORQUE_SCALED = ("J", "K", "coulomb",
                 *(v.name for c in CANDIDATES.values() for v in c.variables
                   if v.unit in TORQUE_UNITS))


def cogging_cycles_range(lower: float, upper: float, visited: float | None = None,
                         rate: float | None = None, dt: float | None = None,
                         quantum: float | None = None) -> tuple[float, float] | None:
    """Cogging periods per revolution the calibration considers (1/rev), or None when the
    runs cannot resolve any.

    Parameters
    ----------
    lower, upper : float
        The travel (rad): at least one period over it.
    visited : float, optional
        The span of positions the runs visit (rad): at least :data:`MIN_PERIODS_SEEN`
        periods over it. A torque field the runs see much less than one period of is not
        known to be periodic; a slow "cogging" fitted there mimics whatever smooth torque
        the data wants (three quarters of a period already bend where a spring cannot).
    rate, dt : float, optional
        A typical rate of the moving gimbal (rad/s) and the sample period (s): a period
        passes in at least four samples at that rate (a faster torque ripple is averaged
        out between the samples).
    quantum : float, optional
        The encoder's step (rad): a period spans at least eight counts.

    The upper end is at most :data:`COGGING_MAX_CYCLES`.
    """
    low = 2 * math.pi / (upper - lower)
    if visited is not None and visited > 0:
        low = max(low, MIN_PERIODS_SEEN * 2 * math.pi / visited)
    high = COGGING_MAX_CYCLES
    if rate is not None and dt is not None and rate > 0:
        high = min(high, 2 * math.pi / (4 * dt * rate))
    if quantum is not None and quantum > 0:
        high = min(high, 2 * math.pi / (8 * quantum))
    return (low, high) if low < high else None


def candidates_for(lower: float, upper: float, visited: float | None = None,
                   rate: float | None = None, dt: float | None = None,
                   quantum: float | None = None
                   ) -> tuple[dict[str, Candidate], dict[str, str]]:
    """:data:`CANDIDATES` with the bounds that depend on the travel and on the runs (see
    :func:`cogging_cycles_range`), and the candidates the runs cannot resolve, each with
    the reason."""
    out = dict(CANDIDATES)
    window = cogging_cycles_range(lower, upper, visited, rate, dt, quantum)
    if window is None:
        out.pop("cogging")
        return out, {"cogging": (
            f"the runs visit {1e3 * (visited or 0.0):.1f} mrad: no cogging period both fits "
            f"once into that span and passes slowly enough to be sampled (four samples "
            f"at {rate or 0.0:.2g} rad/s) and resolved by the encoder")}
    low, high = window
    cog = out["cogging"]
    out["cogging"] = replace(cog, variables=tuple(
        replace(v, lower=low, upper=high) if v.name == "cog_cycles" else v
        for v in cog.variables))
    return out, {}
