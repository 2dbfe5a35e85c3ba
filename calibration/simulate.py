"""The fitting code's own simulator of the calibration base model, batched.

The optimiser needs hundreds of simulations of every run (finite-difference Jacobians,
start grids, candidate refits), so this simulator advances many trajectories at once: one
numpy operation per term and sub-step for all (parameter set x run) pairs, instead of one
Python-level plant per trajectory (models.NonlinearPlant, ~1000x slower for a batch).
It is a separate implementation of the same equations as models/ (the virtual gimbal's
physics), which keeps the calibration tests honest: data and fit do not share a solver.

The model (DESIGN.md's base model, with the optional effects of models/effects.py):

    u_f' = a (u(t - d) - u_f)                 input low-pass, cut-off a / 2 pi, delay d
    u_a  = u_f if |u_f| > dead_zone else 0    dead zone (3.14)
    i    = (u_a - K omega) / R                quasi-static armature (L / R ~ 0.1 ms is far
                                              below the 10 ms sample, so L is dropped)
    J omega' = K i - B omega - Fc tanh(omega / eps) - T_stop(theta, omega) + T_effects
    theta' = omega
    measured current = i + i0

The filter is solved exactly over each sub-step (including a delayed switch inside it);
the dead zone is applied as the exact mean of the gated voltage over the sub-step (the
filter output taken linear across it), which keeps the output a smooth function of the
dead zone and the delay for the optimiser; the mechanics advance with Heun's method.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numba
import numpy as np

from calibration.data import Run
from models.functions import FRICTION_SMOOTHING

#: sub-steps per sample: 2 ms at the thesis's 10 ms sample. Against the virtual gimbal
#: (every effect on) the error is the same from 2 to 10 sub-steps, 5 µrad RMS beside the
#: plant's own integrator (docs/calibration.md, tests/test_calibration.py); the cost is
#: proportional to it.
SUBSTEPS = 5

#: coefficients the simulator reads, in SI units (missing ones are zero / absent)
COEFFICIENTS = (
    "J", "B", "coulomb", "dead_zone", "filter_hz", "R", "K",
    "spring_k", "spring_torque",          # -k (theta - theta_mid) + torque at mid-travel
    "bias",                               # constant torque
    "stribeck_F", "stribeck_ws",          # -F exp(-(w/ws)^2) tanh(w/eps)
    "delay",                              # s
    "current_offset",                     # A
    "cog_sin", "cog_cos", "cog_cycles",   # a sin(n (theta - theta_mid)) + b cos(...)
)


@dataclass(frozen=True)
class Travel:
    """Travel and end stops of the gimbal (from its parameter file)."""

    lower: float        # rad
    upper: float        # rad
    stiffness: float    # N.m/rad
    damping: float      # N.m.s/rad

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
    substeps : int
        Sub-steps per sample.
    """

    def __init__(self, runs: Sequence[Run], substeps: int = SUBSTEPS):
        self.runs = list(runs)
        self.dt = self.runs[0].dt
        self.substeps = substeps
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
        End stops.
    coefficients : mapping of str to array
        Each of :data:`COEFFICIENTS` (absent: 0) as an array of one value per parameter
        set, all of the same length S.

    Returns
    -------
    position, current : ndarray, shape (S, n_runs, length)
        Model position (rad) and measured current (A) at the sample times.
    """
    unknown = set(coefficients) - set(COEFFICIENTS)
    if unknown:
        raise KeyError(f"unknown coefficient(s) {sorted(unknown)}")
    sets = len(next(iter(coefficients.values())))
    runs = batch.n_runs

    def get(name: str) -> np.ndarray:
        value = coefficients.get(name)
        if value is None:
            return np.zeros(sets * runs)
        return np.repeat(np.asarray(value, dtype=float), runs)

    c = {name: get(name) for name in COEFFICIENTS}
    K, R = c["K"], c["R"]
    h = batch.dt / batch.substeps
    a = 2.0 * np.pi * c["filter_hz"]
    shift = c["delay"] / h                                         # sub-steps
    fraction = shift - np.floor(shift + 1e-9)
    fraction[fraction < 1e-9] = 0.0
    params = np.column_stack([
        1.0 / c["J"], c["B"] + K * K / R,          # N.m.s/rad: viscous plus back-emf
        c["coulomb"], c["bias"] + c["spring_torque"], c["spring_k"], c["stribeck_F"],
        np.where(c["stribeck_ws"] > 0, c["stribeck_ws"], 1.0),
        c["cog_sin"], c["cog_cos"], c["cog_cycles"],
        K / R, c["dead_zone"], np.exp(-a * h), np.exp(-a * (1.0 - fraction) * h), shift,
        K, R, c["current_offset"]])
    stops = np.array([travel.lower, travel.upper, travel.stiffness, travel.damping,
                      travel.middle, 1.0 / FRICTION_SMOOTHING])
    pos, cur = _simulate(batch.voltage, batch.start, params, stops, h, batch.substeps)
    shape = (sets, runs, batch.length)
    return pos.reshape(shape), cur.reshape(shape)


# The kernels are compiled with numba: the loop over sub-steps is sequential, and
# vectorised over trajectories with numpy it cost ~30 array calls per sub-step, which
# made a calibration take minutes; compiled and parallel over trajectories, a batch of
# ten parameter sets of ten runs takes milliseconds (bench/calibration.py).

@numba.njit(cache=True)
def _torque(omega, theta, p, stops):
    """Every torque but the drive's (N.m), for one trajectory's coefficients ``p``."""
    t = -p[1] * omega
    if p[2] != 0.0:
        t -= p[2] * math.tanh(omega * stops[5])
    if theta < stops[0]:
        t -= stops[2] * (theta - stops[0]) + stops[3] * omega
    elif theta > stops[1]:
        t -= stops[2] * (theta - stops[1]) + stops[3] * omega
    t += p[3] - p[4] * (theta - stops[4])
    if p[5] != 0.0:
        r = omega / p[6]
        t -= p[5] * math.exp(-r * r) * math.tanh(omega * stops[5])
    if p[7] != 0.0 or p[8] != 0.0:
        n_theta = p[9] * (theta - stops[4])
        t += p[7] * math.sin(n_theta) + p[8] * math.cos(n_theta)
    return t


@numba.njit(cache=True)
def _gated_mean(u0, u1, dead_zone):
    """Mean over a sub-step of ``u if |u| > dead_zone else 0`` with ``u`` going linearly
    from ``u0`` to ``u1``: the difference of the antiderivative G(u) = (u^2 - dz^2)/2 for
    |u| > dz (0 inside) over ``u1 - u0``; the midpoint value where the two are equal."""
    du = u1 - u0
    if abs(du) < 1e-12:
        mid = 0.5 * (u0 + u1)
        return mid if abs(mid) > dead_zone else 0.0
    dz2 = dead_zone * dead_zone
    g0 = 0.5 * (u0 * u0 - dz2) if abs(u0) > dead_zone else 0.0
    g1 = 0.5 * (u1 * u1 - dz2) if abs(u1) > dead_zone else 0.0
    return (g1 - g0) / du


@numba.njit(cache=True)
def _held(voltage, run, index):
    """The voltage held at sample ``index`` of ``run`` (0 V before the run)."""
    if index < 0:
        return 0.0
    n = voltage.shape[1]
    return voltage[run, index if index < n else n - 1]


@numba.njit(cache=True, parallel=True)
def _simulate(voltage, start, params, stops, h, m):
    """Every trajectory (parameter set x run; run = index % runs): the input filter
    solved exactly per sub-step (a delayed switch inside it included), the dead zone as
    the gated mean, Heun's method on (omega, theta); position and measured current at
    the samples."""
    runs, n = voltage.shape
    T = params.shape[0]
    pos = np.empty((T, n))
    cur = np.empty((T, n))
    for i in numba.prange(T):
        p = params[i]
        run = i % runs
        inv_j, gain, dz, decay, after, shift = p[0], p[10], p[11], p[12], p[13], p[14]
        K, R, offset = p[15], p[16], p[17]
        theta, omega, u_f = start[run], 0.0, 0.0
        pos[i, 0] = theta
        cur[i, 0] = offset
        for j in range(n * m):
            # the delayed input at the start and at the end of sub-step j
            u0 = _held(voltage, run, math.floor((j - shift + 1e-9) / m))
            u1 = _held(voltage, run, math.floor((j + 1 - shift - 1e-9) / m))
            u_next = u1 + (u0 - u1) * after + (u_f - u0) * decay
            d = gain * _gated_mean(u_f, u_next, dz)
            u_f = u_next
            k1 = (d + _torque(omega, theta, p, stops)) * inv_j
            omega_p = omega + h * k1
            theta_p = theta + h * omega
            k2 = (d + _torque(omega_p, theta_p, p, stops)) * inv_j
            theta += 0.5 * h * (omega + omega_p)
            omega += 0.5 * h * (k1 + k2)
            k = (j + 1) // m
            if (j + 1) % m == 0 and k < n:
                pos[i, k] = theta
                u_a = u_f if abs(u_f) > dz else 0.0
                cur[i, k] = (u_a - K * omega) / R + offset
    return pos, cur
