"""The electrical half of the model fitted on its own: the current from the commanded
voltage and the measured motion.

The armature current is ``i = (u_a - K omega) / R + i0`` (L/R ~ 0.1 ms dropped, as in the
fitting simulator), with ``u_a`` the commanded voltage through the input delay, the
low-pass (3.13)/(3.24) and the dead-zone gate (3.14)/(3.25). With ``omega`` taken from the
*measured* positions (central differences of the encoder, whose rounding costs a tenth of a
mA here) instead of a simulation, the current depends on the electrical parameters alone:
the dead zone, the cut-off, the delay, R, K and the offset can be fitted before anything is
known of the mechanics. A simulated rate would carry every error of a wrong J or friction
into the back-emf and drag the dead zone and the filter with it (a bad start of the
mechanics then spoils the electrical fit that should have fixed it).

For a dead zone, a cut-off and a delay the current is linear in ``1/R``, ``K/R`` and
``i0``: each point of the grid over those three is solved in closed form, and the best is
refined by least squares on every electrical variable at once. The gate's switching
instant is taken as uncertain by calibration.simulate.GATE_TIMING samples, as in the
simulator: the expected current and its variance at the samples where it switches.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter
from scipy.special import ndtr

from calibration.data import Run
from calibration.simulate import GATE_TIMING
from calibration.variables import FitVariable

#: what the current alone determines, fitted here
ELECTRICAL_NAMES = ("dead_zone", "filter_hz", "R", "K", "delay", "current_offset")
#: delays (s) tried on the grid when the delay is fitted
DELAY_GRID = (0.0, 0.002, 0.005, 0.01, 0.015, 0.02, 0.03, 0.04, 0.06)


class CurrentModel:
    """The measured runs, ready to predict their current.

    Parameters
    ----------
    runs : sequence of Run
        Runs of one sample period.
    sigma : float
        The current's noise (A).
    """

    def __init__(self, runs: Sequence[Run], sigma: float):
        self.runs = list(runs)
        self.dt = self.runs[0].dt
        self.sigma = sigma
        # samples 1.. of each run (sample 0 is the initial condition, as in the fit)
        self.rate = np.concatenate([np.gradient(r.position, self.dt)[1:] for r in self.runs])
        self.measured = np.concatenate([r.current[1:] for r in self.runs])

    def filtered(self, filter_hz: float, delay: float) -> tuple[np.ndarray, np.ndarray]:
        """The filter output at the samples and the delayed input just before them (V).

        The input is the zero-order-held voltage shifted by ``delay``: over the interval
        from ``t_k`` it is ``u[k - m - 1]`` for the first ``f`` of it and ``u[k - m]``
        after (``delay = (m + f) dt``), which the first-order filter integrates exactly.
        """
        a = 2 * math.pi * filter_hz
        shift = delay / self.dt
        m = math.floor(shift + 1e-9)
        f = shift - m if shift - m > 1e-9 else 0.0
        decay = math.exp(-a * self.dt)
        first = (1 - math.exp(-a * f * self.dt)) * math.exp(-a * (1 - f) * self.dt)
        second = 1 - math.exp(-a * (1 - f) * self.dt)
        outputs, inputs = [], []
        for run in self.runs:
            u = np.concatenate([np.zeros(m + 1), run.voltage])  # u[k - m - 1] at index k
            late, early = u[:run.samples], u[1:run.samples + 1]  # u[k-m-1], u[k-m]
            drive = first * late + second * early
            u_f = lfilter([0.0, 1.0], [1.0, -decay], drive)  # u_f[k] from the inputs before k
            outputs.append(u_f[1:])
            inputs.append(late[1:])
        return np.concatenate(outputs), np.concatenate(inputs)

    def gate(self, filter_hz: float, dead_zone: float, delay: float,
             filtered: tuple[np.ndarray, np.ndarray] | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """The filter output at the samples and the probability that the gate passes it
        (``filtered``: :meth:`filtered`'s result for the same cut-off and delay)."""
        u_f, u_in = filtered or self.filtered(filter_hz, delay)
        scale = np.abs(2 * math.pi * filter_hz * (u_in - u_f)) * GATE_TIMING * self.dt
        distance = np.abs(u_f) - dead_zone
        with np.errstate(divide="ignore", invalid="ignore"):
            p = np.where(scale > 1e-12, ndtr(distance / np.maximum(scale, 1e-300)),
                         (distance > 0).astype(float))
        return u_f, p

    def predict(self, values: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """Expected current (A) and its timing variance (A^2) at the samples."""
        u_f, p = self.gate(values["filter_hz"], values["dead_zone"], values.get("delay", 0.0))
        R, K = values["R"], values["K"]
        current = (p * u_f - K * self.rate) / R + values.get("current_offset", 0.0)
        return current, p * (1 - p) * (u_f / R) ** 2

    def residuals(self, values: Mapping[str, float]) -> np.ndarray:
        current, var = self.predict(values)
        return (current - self.measured) / np.sqrt(self.sigma ** 2 + var)

    def linear_solves(self, filter_hz: float, dead_zones: np.ndarray, delay: float,
                      offset: bool, filtered: tuple[np.ndarray, np.ndarray] | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``1/R``, ``K/R`` (and ``i0``) by least squares for the gate of each dead zone of
        ``dead_zones``, and the cost, one array each (one entry per dead zone).

        Solved for all dead zones at once from the normal equations (a 2 x 2 or 3 x 3
        system per dead zone; pseudo-inverted, so that a gate that passes no sample gets
        ``1/R`` = 0 as a minimum-norm least-squares solution would): the grid of
        :func:`_grid` solves thousands of these, and one small least-squares call each cost
        more than the fit around them.
        """
        u_f, u_in = filtered or self.filtered(filter_hz, delay)
        scale = np.abs(2 * math.pi * filter_hz * (u_in - u_f)) * GATE_TIMING * self.dt
        distance = np.abs(u_f)[None, :] - np.asarray(dead_zones, dtype=float)[:, None]
        p = (distance > 0).astype(float)
        # the normal CDF only where it is neither 0 nor 1 in double precision (|z| < 40),
        # as gate() has it
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            z = distance / scale
        soft = (scale > 1e-12) & (np.abs(z) < 40.0)
        p[soft] = ndtr(z[soft])
        gated = p * u_f                                   # the first column, per dead zone
        fixed = [-self.rate] + ([np.ones_like(u_f)] if offset else [])
        F = np.column_stack(fixed)                        # the columns all dead zones share
        n = 1 + len(fixed)
        G = np.empty((len(p), n, n))
        G[:, 0, 0] = np.einsum("zi,zi->z", gated, gated)
        G[:, 0, 1:] = G[:, 1:, 0] = gated @ F
        G[:, 1:, 1:] = F.T @ F
        b = np.empty((len(p), n))
        b[:, 0] = gated @ self.measured
        b[:, 1:] = F.T @ self.measured
        solution = np.einsum("zij,zj->zi", np.linalg.pinv(G), b)
        error = solution[:, :1] * gated + (solution[:, 1:] @ F.T) - self.measured
        i0 = solution[:, 2] if offset else np.zeros(len(p))
        return solution[:, 0], solution[:, 1], i0, np.einsum("zi,zi->z", error, error)


def fit_electrical(runs: Sequence[Run], sigma: float, variables: Sequence[FitVariable],
                   values: Mapping[str, float]) -> dict[str, float]:
    """``values`` with the electrical variables among ``variables`` fitted on the current
    (:func:`electrical_fit` without the standard errors).
    """
    return electrical_fit(runs, sigma, variables, values)[0]


def electrical_fit(runs: Sequence[Run], sigma: float, variables: Sequence[FitVariable],
                   values: Mapping[str, float]) -> tuple[dict[str, float], dict[str, float]]:
    """``values`` with the electrical variables among ``variables`` fitted on the current,
    and the standard error of each fitted one in its optimiser coordinate (relative for a
    logarithmic one), from the Jacobian at the optimum.

    Parameters
    ----------
    runs : sequence of Run
        The runs fitted on.
    sigma : float
        The current's noise (A).
    variables : sequence of FitVariable
        The problem's free variables; those of :data:`ELECTRICAL_NAMES` are fitted, the
        others untouched.
    values : mapping
        Start values of every variable (and the held ones).
    """
    by_name = {v.name: v for v in variables if v.name in ELECTRICAL_NAMES}
    if not {"dead_zone", "filter_hz", "R"} <= set(by_name):
        return dict(values), {}
    model = CurrentModel(runs, sigma)
    out = dict(values)
    out.update(_grid(model, by_name, values))
    free = list(by_name.values())
    lower, upper = (np.array(b) for b in zip(*(v.x_bounds for v in free), strict=True))

    def residuals(x: np.ndarray) -> np.ndarray:
        trial = {**out, **{v.name: v.from_x(xi) for v, xi in zip(free, x, strict=True)}}
        prior = [(v.to_x(trial[v.name]) - v.to_x(v.prior)) / v.prior_spread
                 for v in free if v.prior is not None]
        return np.concatenate([model.residuals(trial), prior])

    x0 = np.clip([v.to_x(v.clip(out[v.name])) for v in free],
                 lower + 1e-12 * (upper - lower), upper - 1e-12 * (upper - lower))
    solution = least_squares(residuals, x0, bounds=(lower, upper), x_scale="jac",
                             method="trf", max_nfev=200, diff_step=1e-7)
    out.update({v.name: v.from_x(xi) for v, xi in zip(free, solution.x, strict=True)})
    spreads = _spreads(model, solution.jac, solution.fun, free)
    return out, spreads


def _spreads(model: CurrentModel, J: np.ndarray, r: np.ndarray,
             free: Sequence[FitVariable]) -> dict[str, float]:
    """Standard errors of the electrical fit: the larger, variable by variable, of the
    classical estimate and the run-clustered sandwich (a model error of the current, the
    armature's inductance dropped say, is correlated along a run)."""
    data = len(model.measured)
    scale = max(1.0, float(r[:data] @ r[:data]) / max(data - len(free), 1))
    try:
        inverse = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        inverse = np.linalg.pinv(J.T @ J)
    classical = inverse * scale
    run_of = np.concatenate([np.full(run.samples - 1, k) for k, run in enumerate(model.runs)])
    scores = np.zeros((len(model.runs), len(free)))
    np.add.at(scores, run_of, J[:data] * r[:data, None])
    groups = len(model.runs)
    clustered = inverse @ (scores.T @ scores) @ inverse * (groups / max(groups - 1, 1))
    variance = np.maximum(np.diag(classical), np.diag(clustered))
    return {v.name: float(math.sqrt(max(variance[j], 0.0))) for j, v in enumerate(free)}


def _grid(model: CurrentModel, by_name: Mapping[str, FitVariable],
          values: Mapping[str, float]) -> dict[str, float]:
    """The best dead zone, cut-off (and delay) of a grid (the cut-off's whole range in
    steps of 20 %), R, K and the offset solved in closed form at each point."""
    # wide grids, not about the start: a start from a fit whose mechanics could not follow
    # the data (or that lacked a delay) may have its cut-off bent by a factor of five
    zones = np.linspace(0.0, max(0.6, 1.5 * values["dead_zone"]), 41)
    low, high = by_name["filter_hz"].lower, by_name["filter_hz"].upper
    cutoffs = np.geomspace(low, high, 1 + round(math.log(high / low) / math.log(1.2)))
    delays = DELAY_GRID if "delay" in by_name else (values.get("delay", 0.0),)
    offset = "current_offset" in by_name
    best, best_cost = {}, math.inf
    for delay in delays:
        for cutoff in cutoffs:
            cutoff = by_name["filter_hz"].clip(float(cutoff))
            g, kr, i0, cost = model.linear_solves(cutoff, zones, delay, offset,
                                                  model.filtered(cutoff, delay))
            cost = np.where(g > 0, cost, np.inf)
            k = int(np.argmin(cost))  # the first of equal costs, as a scan in order keeps
            if not cost[k] < best_cost:
                continue
            R = by_name["R"].clip(1.0 / g[k])
            K = by_name["K"].clip(kr[k] * R) if "K" in by_name else values["K"]
            best_cost = float(cost[k])
            best = {"dead_zone": float(zones[k]), "filter_hz": cutoff, "R": R, "K": K}
            if "delay" in by_name:
                best["delay"] = by_name["delay"].clip(delay)
            if offset:
                best["current_offset"] = by_name["current_offset"].clip(float(i0[k]))
    return best
