"""Start values for the base fit: an equation-error fit on the measured signals, then the
best of a small grid of starts by simulation error (one batched simulation).

Equation error: with the rate omega and its derivative from the encoder positions
(:func:`smoothed`) and the measured current i,
the torque balance of a sliding gimbal ``K i = J domega/dt + B omega + Fc sign(omega)`` is
linear in (J, B, Fc) (and in the torque of a candidate effect) and is solved by bounded
linear least squares (scipy.optimize.lsq_linear) on the samples where the gimbal moves
(at rest friction takes any value up to break-away, which the balance cannot say); the
armature equation ``u_a = R i + K omega``, with ``u_a`` the voltage through the file's
filter and dead zone, gives R and K. The rate is the rig's filtered estimate, so these are
biased starts, not answers: the simulation-error fit (calibration/fit.py) takes over from
the best of the grid.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np
from scipy.optimize import lsq_linear
from scipy.signal import lfilter, savgol_filter

from calibration.data import Run
from calibration.fit import Problem, best_of
from calibration.variables import Candidate, FitVariable

#: a sample whose measured rate is below this (rad/s) may be stuck: left out of the torque
#: balance (about ten times the rate estimate's noise at rest)
MOVING_RATE = 2e-3
GRID_FACTORS = {"J": (0.5, 1.0, 2.0), "dead_zone": (0.5, 1.0, 1.5), "filter_hz": (0.5, 1.0, 2.0)}


def filtered_gate(run: Run, filter_hz: float, dead_zone: float) -> np.ndarray:
    """The run's voltage through the first-order low-pass (exact for a zero-order-held
    input, scipy.signal.lfilter) and the dead zone: the applied voltage at the samples."""
    decay = math.exp(-2 * math.pi * filter_hz * run.dt)
    u_f = lfilter([0.0, 1.0 - decay], [1.0, -decay], run.voltage)
    return np.where(np.abs(u_f) > dead_zone, u_f, 0.0)


def equation_error(runs: Sequence[Run], K: float, filter_hz: float, dead_zone: float,
                   lower: float, upper: float, candidate: Candidate | None = None,
                   values: Mapping[str, float] | None = None) -> dict[str, float]:
    """J, B, Coulomb friction, R and K from the measured signals (see the module notes);
    with a ``candidate`` that has torque regressors, its torque variables too (its
    non-linear variables taken from ``values``). ``K`` is the torque constant to fall back
    on when the armature equation cannot tell it (or tells one more than a factor of 3 away).
    ``"cost"`` is the torque balance's residual sum of squares (N.m)^2."""
    middle = 0.5 * (lower + upper)
    names = ["J", "B", "coulomb"]
    bounds = [(0.0, np.inf)] * 3
    if candidate is not None and candidate.regressors is not None:
        extra = candidate.regressors(runs[0], values, middle)
        names += list(extra)
        by_name = {v.name: v for v in candidate.variables}
        bounds += [(by_name[n].lower, by_name[n].upper) for n in extra]
    runs = [smoothed(run) for run in runs]
    volts, amps, omegas = [], [], []
    for run in runs:
        u_a = filtered_gate(run, filter_hz, dead_zone)
        driven = (run.position > lower) & (run.position < upper) & (u_a != 0.0)
        volts.append(u_a[driven])
        amps.append(run.current[driven])
        omegas.append(run.rate[driven])
    R, K_fit = armature(np.concatenate(amps), np.concatenate(omegas), np.concatenate(volts))
    if math.isfinite(K_fit) and K / 3 < K_fit < 3 * K:
        K = K_fit
    rows, lhs = [], []
    for run in runs:
        moving = np.abs(run.rate) > MOVING_RATE
        inside = (run.position > lower) & (run.position < upper) & moving
        accel = savgol_filter(run.position, SMOOTHING, 3, deriv=2, delta=run.dt)
        columns = [accel, run.rate, np.sign(run.rate)]
        if len(names) > 3:
            # K i = J a + B w + Fc sign(w) - T_effect: an effect's torque enters with a minus
            columns += [-c for c in candidate.regressors(run, values, middle).values()]
        rows.append(np.column_stack(columns)[inside])
        lhs.append(K * run.current[inside])
    lo, hi = zip(*bounds, strict=True)
    A, y = np.vstack(rows), np.concatenate(lhs)
    if not len(y):  # nothing moves: nothing to say
        out = {n: math.nan for n in names}
        out["cost"] = math.inf
    else:
        solution = lsq_linear(A, y, bounds=(lo, hi))
        out = dict(zip(names, (float(v) for v in solution.x), strict=True))
        out["cost"] = 2.0 * float(solution.cost)
    out["R"], out["K"] = R, K
    return out


#: samples of the Savitzky-Golay window the rate and acceleration are taken from
SMOOTHING = 9


def smoothed(run: Run) -> Run:
    """``run`` with its rate replaced by the derivative of a cubic fitted to the encoder
    positions over :data:`SMOOTHING` samples (scipy.signal.savgol_filter): centred, where
    the rig's alpha-beta estimate lags the motion by a few samples (and the torque balance
    pairs each rate with the current measured at the same instant)."""
    if run.samples < SMOOTHING:
        return run
    rate = savgol_filter(run.position, SMOOTHING, 3, deriv=1, delta=run.dt)
    return replace(run, rate=rate)


def armature(current: np.ndarray, rate: np.ndarray, voltage: np.ndarray
             ) -> tuple[float, float]:
    """R and K from ``u_a = R i + K omega`` on the driven samples (ohm, N.m/A; NaN where
    the samples cannot tell them)."""
    A = np.column_stack([current, rate])
    if len(voltage) < 2 or np.linalg.matrix_rank(A) < 2:
        return math.nan, math.nan
    (R, K), *_ = np.linalg.lstsq(A, voltage, rcond=None)
    return float(R), float(K)


def grid_starts(first: dict[str, float], variables: Sequence[FitVariable]
                ) -> list[dict[str, float]]:
    """The equation-error start scaled by :data:`GRID_FACTORS`, clipped to the bounds."""
    bounds = {v.name: v for v in variables}
    names = list(GRID_FACTORS)
    starts = []
    for factors in itertools.product(*(GRID_FACTORS[n] for n in names)):
        s = dict(first)
        for name, f in zip(names, factors, strict=True):
            s[name] = bounds[name].clip(first[name] * f)
        starts.append(s)
    return starts


def base_start(problem: Problem, runs: Sequence[Run], file_values: dict[str, float],
               K: float) -> tuple[dict[str, float], dict[str, float]]:
    """The equation-error estimate and the best grid start for the base fit.

    ``file_values`` holds the parameter file's values of the base variables (the fall-back
    where the equation error gives nothing usable, and the dead zone and filter).
    """
    travel = problem.travel
    ee = equation_error(runs, K, file_values["filter_hz"], file_values["dead_zone"],
                        travel.lower, travel.upper)
    first = dict(file_values)
    for name, value in ee.items():
        if name in first and math.isfinite(value) and value > 0:
            first[name] = value
    first = {v.name: v.clip(first[v.name]) for v in problem.variables}
    return ee, best_of(problem, grid_starts(first, problem.variables))
