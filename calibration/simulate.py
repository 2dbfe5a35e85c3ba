"""The fitting code's own simulator of the calibration base model, batched.

The optimiser needs hundreds of simulations of every run (finite-difference Jacobians,
start grids, candidate refits), so this simulator advances many trajectories at once: one
numpy operation per term and sub-step for all (parameter set x run) pairs, instead of one
Python-level plant per trajectory (models.NonlinearPlant, ~1000x slower for a batch).
It is a separate implementation of the same equations as models/ (the virtual gimbal's
physics), which keeps the calibration tests honest: data and fit do not share a solver.

The model (the base model of docs/design.md, with the optional effects of models/effects.py):

    u_f' = a (u(t - d) - u_f)                 input low-pass, cut-off a / 2 pi, delay d
    u_a  = u_f if |u_f| > dead_zone else 0    dead zone (3.14)
    i    = (u_a - K omega) / R                quasi-static armature (L / R ~ 0.1 ms is far
                                              below the 10 ms sample, so L is dropped)
    J omega' = K i - B omega - T_friction - T_stop(theta, omega) + T_effects
    theta' = omega
    measured current = i + i0

with stick-slip friction (models/friction.py): at rest the gimbal stays at rest while the
static torque ``K u_a / R + T_effects - T_stop`` is within the break-away torque Fc + Fs;
sliding, ``T_friction = sign(omega) (Fc + Fs exp(-(omega/ws)^2))``.

The filter is solved exactly over each sub-step (including a delayed switch inside it);
the dead zone is applied as the exact mean of the gated voltage over the sub-step (the
filter output taken linear across it), which keeps the output a smooth function of the
dead zone and the delay for the optimiser; the mechanics advance with Heun's method while
sliding, and each sub-step is split where the gimbal breaks away or stops, so the
trajectory is a continuous function of the friction (a smoothed law would creep instead of
sticking, and a stuck/sliding decision per whole sub-step would make the cost a staircase).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numba
import numpy as np

from calibration.data import Run
from calibration.variables import COEFFICIENTS

#: sub-steps per sample: 2 ms at the thesis's 10 ms sample. Against the virtual gimbal
#: (every effect on) the error is the same from 2 to 10 sub-steps, 5 µrad RMS beside the
#: plant's own integrator (docs/calibration.md, tests/test_calibration.py); the cost is
#: proportional to it.
SUBSTEPS = 5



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
        Each of :data:`calibration.variables.COEFFICIENTS` (absent: 0) as an array of one
        value per parameter set, all of the same length S.

    Returns
    -------
    position, current, current_variance : ndarray, shape (S, n_runs, length)
        Model position (rad), measured current (A) and the current's timing variance
        (A^2) at the sample times.

    Notes
    -----
    The current jumps where the dead-zone gate opens or closes, so a current sample
    taken as the gate switches is decided by when exactly it switches: a change of the dead
    zone or the filter too small to matter elsewhere moves that one sample by the whole
    jump, and the cost becomes a staircase no gradient climbs (a J and K traded along
    their valley, say, crosses hundreds of its steps). The simulator therefore reports the
    current a gate switching uncertain by :data:`GATE_TIMING` samples gives: with ``p``
    the probability that the gate is open, ``p u_f / R - K omega / R + i0``, and the
    variance ``p (1 - p) (u_f / R)^2`` that the fit adds to the noise of that sample (far
    from a switch ``p`` is 0 or 1 and both are the hard-gated values).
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
        K, R, c["current_offset"], a])
    stops = np.array([travel.lower, travel.upper, travel.stiffness, travel.damping,
                      travel.middle])
    pos, cur, var = _simulate(batch.voltage, batch.start, params, stops, h, batch.substeps,
                              GATE_TIMING * batch.dt)
    shape = (sets, runs, batch.length)
    return pos.reshape(shape), cur.reshape(shape), var.reshape(shape)


# The kernels are compiled with numba: the loop over sub-steps is sequential, and
# vectorised over trajectories with numpy it cost ~30 array calls per sub-step, which
# made a calibration take minutes; compiled, a batch of ten parameter sets of ten runs
# takes milliseconds (bench/calibration.py). They run on one thread: most calls simulate
# one parameter set, and a parallel region waits at its end for its slowest thread, which
# on a busy machine is a descheduled one (a whole time slice, tens of times the work).

#: friction events (break-away, stop) handled within one sub-step
MAX_EVENTS = 4
#: how uncertain the switching instant of the dead-zone gate is taken to be in the
#: current's samples, as a fraction of the sample period (see simulate's notes)
GATE_TIMING = 0.5


@numba.njit(cache=True)
def _other_torque(omega, theta, p, stops):
    """Every torque but the drive's and friction (N.m), for one trajectory's coefficients
    ``p``: viscous and back-emf damping, end stops, bias and spring, cogging."""
    t = -p[1] * omega
    if theta < stops[0]:
        t -= stops[2] * (theta - stops[0]) + stops[3] * omega
    elif theta > stops[1]:
        t -= stops[2] * (theta - stops[1]) + stops[3] * omega
    t += p[3] - p[4] * (theta - stops[4])
    if p[7] != 0.0 or p[8] != 0.0:
        n_theta = p[9] * (theta - stops[4])
        t += p[7] * math.sin(n_theta) + p[8] * math.cos(n_theta)
    return t


@numba.njit(cache=True)
def _sliding(omega, p):
    """Sliding friction magnitude Fc + Fs exp(-(omega/ws)^2) (N.m)."""
    if p[5] == 0.0:
        return p[2]
    r = omega / p[6]
    return p[2] + p[5] * math.exp(-r * r)


@numba.njit(cache=True)
def _gated(u, dead_zone):
    return u if abs(u) > dead_zone else 0.0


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
def _breakaway(u0, u1, dead_zone, gain, rest, limit, start):
    """First fraction ``f`` in ``[start, 1]`` of a sub-step at which a stuck gimbal breaks
    away, and the direction it slides; ``(2.0, 0)`` when it stays stuck.

    The filter output goes linearly from ``u0`` to ``u1`` over the sub-step; the static
    torque is ``gain * u_a + rest`` with ``u_a`` the gated voltage (so it jumps where the
    gate opens) and ``rest`` every other torque at rest; it breaks away where ``|torque|``
    exceeds ``limit`` (the break-away torque).
    """
    du = u1 - u0
    best, direction = 2.0, 0
    for side in (1.0, -1.0):
        # the gate passes this side's voltage where side * (u0 + f du) > dead_zone
        a, b = side * u0 - dead_zone, side * du
        if b == 0.0:
            if a <= 0.0:
                continue
            lo, hi = start, 1.0
        elif b > 0.0:
            lo, hi = max(start, -a / b), 1.0
        else:
            lo, hi = start, min(1.0, -a / b)
        if lo >= hi:
            continue
        t_lo = gain * (u0 + lo * du) + rest
        t_hi = gain * (u0 + hi * du) + rest
        if abs(t_lo) > limit:
            f = lo
            d = 1 if t_lo > 0.0 else -1
        elif t_hi > limit:
            f = lo + (limit - t_lo) / (t_hi - t_lo) * (hi - lo)
            d = 1
        elif t_hi < -limit:
            f = lo + (-limit - t_lo) / (t_hi - t_lo) * (hi - lo)
            d = -1
        else:
            continue
        if f < best:
            best, direction = f, d
    return best, direction


@numba.njit(cache=True)
def _held(voltage, run, index):
    """The voltage held at sample ``index`` of ``run`` (0 V before the run)."""
    if index < 0:
        return 0.0
    n = voltage.shape[1]
    return voltage[run, index if index < n else n - 1]


@numba.njit(cache=True)
def _heun(omega, theta, slip, drive, tau, p, stops):
    """One Heun step of length ``tau`` of a gimbal sliding in direction ``slip``."""
    inv_j = p[0]
    k1 = (drive + _other_torque(omega, theta, p, stops) - slip * _sliding(omega, p)) * inv_j
    omega_p = omega + tau * k1
    theta_p = theta + tau * omega
    k2 = (drive + _other_torque(omega_p, theta_p, p, stops) -
          slip * _sliding(omega_p, p)) * inv_j
    return omega + 0.5 * tau * (k1 + k2), theta + 0.5 * tau * (omega + omega_p)


@numba.njit(cache=True)
def _gate_probability(u_f, rate_of_change, dead_zone, timing):
    """Probability that the gate passes ``u_f`` when its switching instant is uncertain
    by ``timing`` (s): the normal CDF of the distance to the dead zone over the change of
    ``u_f`` in that time."""
    scale = abs(rate_of_change) * timing
    distance = abs(u_f) - dead_zone
    if scale <= 1e-12:
        return 1.0 if distance > 0.0 else 0.0
    return 0.5 * (1.0 + math.erf(distance / (scale * math.sqrt(2.0))))


@numba.njit(cache=True)
def _simulate(voltage, start, params, stops, h, m, timing):
    """Every trajectory (parameter set x run; run = index % runs): the input filter
    solved exactly per sub-step (a delayed switch inside it included), the dead zone as
    the gated mean, Heun's method on (omega, theta) while sliding, and stick-slip
    friction with a rest state: within a sub-step the break-away (the static torque
    reaching Fc + Fs, the filter output taken linear across the sub-step) and the stop (the
    rate passing zero, taken linear across the Heun step) are located and the sub-step is
    split there. Position, measured current and its timing variance at the samples."""
    runs, n = voltage.shape
    T = params.shape[0]
    pos = np.empty((T, n))
    cur = np.empty((T, n))
    var = np.zeros((T, n))
    for i in range(T):
        p = params[i]
        run = i % runs
        gain, dz, decay, after, shift = p[10], p[11], p[12], p[13], p[14]
        K, R, offset, pole = p[15], p[16], p[17], p[18]
        limit = p[2] + p[5]  # break-away torque
        theta, omega, u_f = start[run], 0.0, 0.0
        rest = _other_torque(0.0, theta, p, stops)
        slip = 0 if abs(rest) <= limit else (1 if rest > 0.0 else -1)
        pos[i, 0] = theta
        cur[i, 0] = offset
        for j in range(n * m):
            # the delayed input at the start and at the end of sub-step j
            u0 = _held(voltage, run, math.floor((j - shift + 1e-9) / m))
            u1 = _held(voltage, run, math.floor((j + 1 - shift - 1e-9) / m))
            u_next = u1 + (u0 - u1) * after + (u_f - u0) * decay
            done = 0.0  # fraction of the sub-step advanced
            for _ in range(MAX_EVENTS):
                if slip == 0:
                    rest = _other_torque(0.0, theta, p, stops)
                    f, direction = _breakaway(u_f, u_next, dz, gain, rest, limit, done)
                    if f > 1.0:
                        break
                    slip, done = direction, f
                    continue
                u_done = u_f + done * (u_next - u_f)
                tau = (1.0 - done) * h
                drive = gain * _gated_mean(u_done, u_next, dz)
                omega_new, theta_new = _heun(omega, theta, slip, drive, tau, p, stops)
                if slip * omega_new >= 0.0:
                    omega, theta = omega_new, theta_new
                    break
                # the rate passes zero within the step: stop there, then stick or reverse
                c = omega / (omega - omega_new)
                theta += tau * (c * omega + 0.5 * c * c * (omega_new - omega))
                omega = 0.0
                done += c * (1.0 - done)
                u_c = u_f + done * (u_next - u_f)
                torque = gain * _gated(u_c, dz) + _other_torque(0.0, theta, p, stops)
                slip = 0 if abs(torque) <= limit else (1 if torque > 0.0 else -1)
            if slip == 0:
                omega = 0.0
            u_f = u_next
            k = (j + 1) // m
            if (j + 1) % m == 0 and k < n:
                pos[i, k] = theta
                g = _gate_probability(u_f, pole * (u1 - u_f), dz, timing)
                cur[i, k] = (g * u_f - K * omega) / R + offset
                var[i, k] = g * (1.0 - g) * (u_f / R) ** 2
    return pos, cur, var
