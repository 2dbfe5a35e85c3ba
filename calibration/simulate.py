"""The calibration's fitting simulator: the gimbal plant that the plant FMUs run, stepped
for many parameter sets at once.

The optimiser needs hundreds of simulations of every run (finite-difference Jacobians,
start grids, candidate refits). Each is the non-linear plant of the calibration base model
(docs/design.md: ``load_torque = "coulomb"``, stick-slip friction, the effects of
models/effects.py), computed by the C plants of fmus/c/plants through the binding
models/compiled.py: every (parameter set x run) trajectory of a call in one call of the C
code (``plant_run_sets``). That is the code every plant FMU runs and ``build.py
--calibrated`` exports, so the model a calibration fits is the model it hands over, and
the tests hold that code to the Python reference (models/) and to solve_ivp.

What the fit compares with the measured current is read from the plant's states at each
sample (its measurement model of the current sensor): the quasi-static armature current
``(u_a - K omega) / R + i0`` of the filter output ``u_f`` and the rate, with the dead-zone
gate's switching instant taken as uncertain by :data:`GATE_TIMING` samples (see
:func:`simulate`). The gate switches the current by ``u_f / R`` within the armature's
0.1 ms, so a current sample taken as it switches is decided by the exact switching
instant; read hard, a change of the dead zone or the filter too small to matter elsewhere
moves that one sample by the whole jump, and the cost becomes a staircase no gradient
climbs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.special import erf

from calibration.base import COULOMB, base_parameters
from calibration.data import Run
from calibration.trajectory_cache import TrajectoryCache
from calibration.variables import COEFFICIENTS
from models.compiled import RUN_OUTPUTS, ParameterSets, run_sets, template
from models.params import ParameterSet
from models.plant import Plant

#: how uncertain the switching instant of the dead-zone gate is taken to be in the
#: current's samples, as a fraction of the sample period (see simulate's notes)
GATE_TIMING = 0.5


@dataclass(frozen=True)
class Travel:
    """Travel and end stops of the gimbal, and the parameter file they come from.

    ``file`` is the file the calibration starts from: the simulated plant takes from it
    what is not fitted (the armature's L, the drive's voltage limit, the axis).
    """

    lower: float        # rad
    upper: float        # rad
    stiffness: float    # N.m/rad
    damping: float      # N.m.s/rad
    file: ParameterSet | None = field(default=None, compare=False, hash=False)

    @property
    def middle(self) -> float:
        return 0.5 * (self.lower + self.upper)


def position_quantum(runs: Sequence[Run]) -> float:
    """The encoder's step (rad): the smallest non-zero change of the measured positions."""
    steps = np.concatenate([np.abs(np.diff(r.position)) for r in runs])
    steps = steps[steps > 1e-12]
    return float(np.min(steps)) if steps.size else 0.0


class RunBatch:
    """Runs padded to a common length for batched simulation.

    Parameters
    ----------
    runs : sequence of Run
        Runs with one sample period.
    """

    def __init__(self, runs: Sequence[Run]):
        self.runs = list(runs)
        self.dt = self.runs[0].dt
        n = max(r.samples for r in self.runs)
        self.length = n
        self.voltage = np.zeros((len(self.runs), n))
        self.position = np.zeros((len(self.runs), n))
        self.current = np.zeros((len(self.runs), n))
        self.mask = np.zeros((len(self.runs), n), dtype=bool)
        for k, r in enumerate(self.runs):
            m = r.samples
            self.voltage[k, :m] = r.voltage
            self.position[k, :m], self.current[k, :m] = r.position, r.current
            self.position[k, m:] = r.position[-1]
            self.mask[k, 1:m] = True  # sample 0 is the initial condition
        self.start = self.position[:, 0].copy()
        self.quantum = position_quantum(self.runs)
        #: the trajectories already simulated on these runs, by parameter set
        self.trajectories = TrajectoryCache()

    @property
    def n_runs(self) -> int:
        return len(self.runs)


def simulate(batch: RunBatch, travel: Travel, coefficients: Mapping[str, np.ndarray]
             ) -> tuple[np.ndarray, np.ndarray]:
    """Simulate every run of ``batch`` for every parameter set.

    Parameters
    ----------
    batch : RunBatch
        The runs (voltages, initial positions).
    travel : Travel
        End stops, and the parameter file the plant takes the rest from.
    coefficients : mapping of str to array
        Any of :data:`calibration.variables.COEFFICIENTS` as an array of one value per
        parameter set, all of the same length S (absent: the file's value for the base
        model's, an effect off).

    Returns
    -------
    position, current, current_variance : ndarray, shape (S, n_runs, length)
        Model position (rad), measured current (A) and the current's timing variance
        (A^2) at the sample times.

    Notes
    -----
    Each trajectory is the C plant's (models.compiled.run_sets): the non-linear model of
    the base file (``load_torque = "coulomb"``) at its default internal step, started at
    rest at the run's first position; a parameter set simulated before on the same runs is
    taken from the batch's :class:`~calibration.trajectory_cache.TrajectoryCache` (the same
    bits). The current is read from its states as the module
    notes say: with ``p`` the probability that the gate is open when its switching is
    uncertain by :data:`GATE_TIMING` samples, ``p u_f / R - K omega / R + i0``, and the
    variance ``p (1 - p) (u_f / R)^2`` that the fit adds to the noise of that sample (far
    from a switch ``p`` is 0 or 1 and both are the hard-gated values). A parameter set the
    plant refuses gives NaN (the fit's residuals turn them into a large cost).
    """
    unknown = set(coefficients) - set(COEFFICIENTS)
    if unknown:
        raise KeyError(f"unknown coefficient(s) {sorted(unknown)}")
    sets = len(next(iter(coefficients.values())))
    c = {name: np.asarray(value, dtype=float) for name, value in coefficients.items()}
    values = plant_values(c, travel.middle)
    plants = ParameterSets(base_template(travel, tuple(k for k in values
                                                       if k.startswith("effects."))), sets)
    for key, value in values.items():
        plants.set(key, value)
    margin = Plant.START_MARGIN  # a start rounded to the encoder just past an end stop
    start = np.clip(batch.start, travel.lower - margin, travel.upper + margin)
    out = batch.trajectories.trajectories(
        plants, lambda sets: run_sets("nonlinear", sets, batch.voltage, start, batch.dt)[0])
    position, rate, u_f, filter_input = (out[..., k] for k in range(len(RUN_OUTPUTS)))

    def per_set(name: str, default: float) -> np.ndarray:
        value = c.get(name)
        return np.full((sets, 1, 1), default) if value is None else value[:, None, None]

    K, R = per_set("K", travel.file.value("motor.K")), per_set("R", travel.file.value("motor.R"))
    pole = 2.0 * np.pi * per_set("filter_hz", travel.file.value("input.filter_hz"))
    dead_zone = per_set("dead_zone", travel.file.value("input.dead_zone"))
    p = gate_probability(u_f, pole * (filter_input - u_f), dead_zone, GATE_TIMING * batch.dt)
    # an optimiser's trial set far out of the plant's range overflows here: the fit's
    # residuals cap what is not finite (fit.RESIDUAL_CAP)
    with np.errstate(over="ignore", invalid="ignore"):
        current = (p * u_f - K * rate) / R + per_set("current_offset", 0.0)
        return position, current, p * (1.0 - p) * (u_f / R) ** 2


#: the base model's coefficients and the parameter-file keys they are
BASE_KEYS = {"J": "motor.J", "B": "motor.B", "K": "motor.K", "R": "motor.R",
             "coulomb": COULOMB, "dead_zone": "input.dead_zone",
             "filter_hz": "input.filter_hz"}


def plant_values(c: Mapping[str, np.ndarray], middle: float) -> dict[str, np.ndarray]:
    """The plant's parameter values (by parameter-file key) of the coefficients ``c``,
    each an array of one value per parameter set: the base model's, and the effects of
    models/effects.py that the candidates' coefficients given describe (with the
    conversions of calibration/variables.py: spring and cogging about the middle of the
    travel, ``middle``, rad).

    A spring's constant torque (``spring_torque``) joins the bias torque: ``-k (theta -
    middle) + tau`` is the harness spring ``-k (theta - theta0)`` with ``theta0 = middle +
    tau / k``, and stays a torque where ``k`` is 0.
    """
    out = {key: c[name] for name, key in BASE_KEYS.items() if name in c}
    zero = np.zeros_like(next(iter(c.values())))
    if "bias" in c or "spring_torque" in c:
        out["effects.torque_bias.torque"] = c.get("bias", zero) + c.get("spring_torque", zero)
    if "spring_k" in c:
        out["effects.harness_spring.stiffness"] = c["spring_k"]
        out["effects.harness_spring.rest_position"] = zero + middle
    if "stribeck_F" in c or "stribeck_ws" in c:
        velocity = c.get("stribeck_ws", zero)
        out["effects.stribeck_friction.torque"] = c.get("stribeck_F", zero)
        out["effects.stribeck_friction.velocity"] = np.where(velocity > 0, velocity, 1.0)
    if {"cog_sin", "cog_cos", "cog_cycles"} & set(c):
        a, b, n = (c.get(name, zero) for name in ("cog_sin", "cog_cos", "cog_cycles"))
        # a sin(n (theta - m)) + b cos(n (theta - m)) = A sin(n theta + phi)
        # (calibration.variables._cogging, elementwise)
        out["effects.cogging.amplitude"] = np.hypot(a, b)
        out["effects.cogging.cycles"] = n
        out["effects.cogging.phase"] = np.array([
            math.remainder(math.atan2(bi, ai) - ni * middle, 2 * math.pi)
            for ai, bi, ni in zip(a, b, n, strict=True)])
    if "delay" in c:
        out["effects.input_delay.delay"] = c["delay"]
    return out


_TEMPLATES: dict[tuple[int, tuple[str, ...]], tuple[ParameterSet, bytes]] = {}


def base_file(travel: Travel) -> ParameterSet:
    """The calibration base model of the file ``travel`` comes from, without its effects:
    what the plant takes from the file besides the coefficients."""
    if travel.file is None:
        raise ValueError("the fitting simulator needs the parameter file the travel comes "
                         "from (calibration.pipeline.travel_of)")
    return base_parameters(travel.file, 0.0, "calibration base model").without("effects")


def base_template(travel: Travel, effects: tuple[str, ...]) -> bytes:
    """The C plant's parameters of :func:`base_file` with the effects of the keys
    ``effects`` switched on (models.compiled.template), made once per file and effects."""
    key = (id(travel.file), effects)
    cached = _TEMPLATES.get(key)
    if cached is None or cached[0] is not travel.file:
        if len(_TEMPLATES) > 64:
            _TEMPLATES.clear()
        cached = _TEMPLATES[key] = (travel.file, template(base_file(travel), effects))
    return cached[1]


def gate_probability(u_f: np.ndarray, rate_of_change: np.ndarray, dead_zone: np.ndarray,
                     timing: float) -> np.ndarray:
    """Probability that the gate passes ``u_f`` (V) when its switching instant is uncertain
    by ``timing`` (s): the normal CDF of the distance to the dead zone over the change of
    ``u_f`` in that time (``rate_of_change``, V/s); 0 or 1 where that change is nil."""
    scale = np.abs(rate_of_change) * timing
    distance = np.abs(u_f) - dead_zone
    p = (distance > 0.0).astype(float)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        z = distance / (scale * math.sqrt(2.0))
    # the CDF only where it is neither 0 nor 1 in double precision (|z| < 28)
    soft = (scale > 1e-12) & (np.abs(z) < 28.0)
    p[soft] = 0.5 * (1.0 + erf(z[soft]))
    return p
