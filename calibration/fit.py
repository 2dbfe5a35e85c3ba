"""Simulation-error least squares on the batched simulator.

The residuals are the model's position and current minus the measured ones at every
sample of every run, each channel divided by its noise scale ``sigma`` (rad, A). The
optimiser is scipy's ``least_squares`` (trust-region reflective, bounds); its Jacobian is
computed here by forward differences in one batched simulation of all perturbed parameter
sets, whose trajectories the compiled plant's binding shares among the cores
(models/shared_work.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from calibration.data import Run
from calibration.electrical import ELECTRICAL_NAMES, electrical_fit
from calibration.simulate import RunBatch, Travel, simulate
from calibration.variables import TORQUE_SCALED, FitVariable

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Sigma:
    """Noise scale of each channel (rad, A): the residual weights."""

    position: float
    current: float

    @classmethod
    def of(cls, runs: Sequence[Run], quantum: float) -> Sigma:
        """The measurement noise of the runs, estimated robustly from their highest
        frequencies (the signals are smooth at the sample rate, the noise is not):
        ``1.4826 MAD(d^2 x) / sqrt 6`` for the position (second differences, where the
        motion's share is an acceleration times dt^2), the same of the first differences
        over sqrt 2 for the current, and never below the quantisation step / sqrt 12
        (``quantum`` for the position, the smallest current step for the current)."""
        d2 = np.concatenate([np.diff(r.position, 2) for r in runs])
        d1 = np.concatenate([np.diff(r.current) for r in runs])
        steps = np.abs(d1[np.abs(d1) > 1e-12])
        lsb = float(np.min(steps)) if steps.size else 0.0
        return cls(max(_mad(d2) / math.sqrt(6), quantum / math.sqrt(12), 1e-9),
                   max(_mad(d1) / math.sqrt(2), lsb / math.sqrt(12), 1e-9))


def _mad(x: np.ndarray) -> float:
    """Median absolute deviation scaled to a normal standard deviation."""
    return 1.4826 * float(np.median(np.abs(x - np.median(x)))) if x.size else 0.0


#: the largest weighted residual a simulation gives (see Problem.residuals)
RESIDUAL_CAP = 1e12


class Problem:
    """The least-squares problem of one model structure on one set of runs.

    Parameters
    ----------
    batch : RunBatch
        The runs.
    travel : Travel
        End stops.
    fixed : mapping of str to float
        Coefficients held fixed (K, and any not fitted).
    variables : sequence of FitVariable
        The fitted coefficients, in order.
    sigma : Sigma
        Residual weights.
    declared : sequence of FitVariable, optional
        The variables as declared, before :func:`anchored` narrowed them to what the
        current told (default: ``variables``): what a new fit of this structure, another
        candidate's say, starts from.
    """

    def __init__(self, batch: RunBatch, travel: Travel, fixed: Mapping[str, float],
                 variables: Sequence[FitVariable], sigma: Sigma,
                 declared: Sequence[FitVariable] | None = None):
        self.batch, self.travel = batch, travel
        self.fixed = dict(fixed)
        self.variables = tuple(variables)
        self.declared = self.variables if declared is None else tuple(declared)
        self.sigma = sigma
        self.names = tuple(v.name for v in self.variables)
        with_prior = [j for j, v in enumerate(self.variables) if v.prior is not None]
        self._prior_index = np.array(with_prior, dtype=int)
        self._prior_x = np.array([self.variables[j].to_x(self.variables[j].prior)
                                  for j in with_prior])
        self._prior_spread = np.array([self.variables[j].prior_spread for j in with_prior])
        clash = set(self.names) & set(self.fixed)
        if clash:
            raise ValueError(f"coefficients both fixed and fitted: {sorted(clash)}")
        self.evaluations = 0

    def on(self, batch: RunBatch) -> Problem:
        """The same model structure, fixed values and weights on the runs of ``batch``."""
        return Problem(batch, self.travel, self.fixed, self.variables, self.sigma,
                       self.declared)

    # -- coordinates ---------------------------------------------------------------------
    def to_x(self, values: Mapping[str, float]) -> np.ndarray:
        return np.array([v.to_x(v.clip(values[v.name])) for v in self.variables])

    def values(self, x: Sequence[float]) -> dict[str, float]:
        return {v.name: v.from_x(xi) for v, xi in zip(self.variables, x, strict=True)}

    @property
    def x_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lower, upper = zip(*(v.x_bounds for v in self.variables), strict=True)
        return np.array(lower), np.array(upper)

    # -- simulation ----------------------------------------------------------------------
    def outputs(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Model position, current and the current's timing variance (see
        calibration.simulate.simulate), shape (S, runs, samples), for the rows of ``X``."""
        X = np.atleast_2d(X)
        coefficients = {name: np.full(len(X), value) for name, value in self.fixed.items()}
        for j, v in enumerate(self.variables):
            coefficients[v.name] = np.exp(X[:, j]) if v.log else X[:, j]
        self.evaluations += len(X)
        return simulate(self.batch, self.travel, coefficients)

    def errors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position and current errors (model - measured) at the masked samples, and the
        model current's timing variance there (A^2), shape (S, samples).

        The start of each run is known only to the encoder's step: the measured first
        position is the true one rounded to a count. Each run's position error is
        therefore taken relative to its own mean, within half a count (a nuisance
        parameter solved in closed form; the dynamics do not depend on a shift that
        small). Without it, the rounding, the same in runs that start at the same place,
        looks like a slow drift that a tiny bias torque "explains".
        """
        pos, cur, var = self.outputs(X)
        mask = self.batch.mask
        e_pos = pos - self.batch.position
        counts = mask.sum(axis=1)
        mean = np.where(mask, e_pos, 0.0).sum(axis=2) / np.maximum(counts, 1)
        half = 0.5 * self.batch.quantum
        e_pos = e_pos - np.clip(mean, -half, half)[:, :, None]
        return e_pos[:, mask], (cur - self.batch.current)[:, mask], var[:, mask]

    def weighted_errors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position and current errors in units of their uncertainty: the measurement
        noise, and for the current also the model's timing variance (a sample taken
        just as the dead-zone gate switches), shape (S, samples)."""
        e_pos, e_cur, var = self.errors(X)
        return (e_pos / self.sigma.position,
                e_cur / np.sqrt(self.sigma.current ** 2 + var))

    def residuals(self, X: np.ndarray) -> np.ndarray:
        """Weighted residual vectors, shape (S, 2 samples + priors). A parameter set whose
        simulation blows up (non-finite values, or finite ones beyond
        :data:`RESIDUAL_CAP`) gets residuals of that cap instead, which the optimiser backs
        away from; capped, a finite-difference Jacobian across the blow-up stays finite."""
        w_pos, w_cur = self.weighted_errors(X)
        r = np.hstack([w_pos, w_cur, self.prior_residuals(X)])
        return np.where(np.isfinite(r), np.clip(r, -RESIDUAL_CAP, RESIDUAL_CAP), RESIDUAL_CAP)

    def prior_residuals(self, X: np.ndarray) -> np.ndarray:
        """``(x - prior) / spread`` of the variables with a prior, shape (S, priors)."""
        X = np.atleast_2d(X)
        return (X[:, self._prior_index] - self._prior_x) / self._prior_spread

    @property
    def samples(self) -> int:
        return int(self.batch.mask.sum())


@dataclass
class FitResult:
    """A least-squares fit.

    Attributes
    ----------
    values : dict of str to float
        Fitted coefficients (SI).
    x : ndarray
        Optimiser coordinates.
    jacobian : ndarray
        Weighted residual Jacobian at ``x`` (d residual / d x).
    rss : tuple of float
        Unweighted residual sums of squares (position rad^2, current A^2).
    weighted : tuple of float
        Sums of squared weighted residuals (position, current; see
        :meth:`Problem.weighted_errors`).
    samples : int
        Samples per channel.
    evaluations : int
        Parameter sets simulated.
    """

    values: dict[str, float]
    x: np.ndarray
    jacobian: np.ndarray
    rss: tuple[float, float]
    weighted: tuple[float, float]
    samples: int
    evaluations: int
    problem: Problem

    @property
    def parameters(self) -> int:
        return len(self.x)

    def bic(self) -> float:
        """Bayesian information criterion ``chi^2 + k ln(N)`` with the problem's noise
        scales taken as known (the measurement noise, :meth:`Sigma.of`; models compared
        share them), N residuals."""
        return self.weighted_cost() + self.parameters * math.log(2 * self.samples)

    def weighted_cost(self) -> float:
        """Sum of squared weighted residuals, the priors' included (what the fit
        minimises)."""
        prior = self.problem.prior_residuals(self.x)
        return self.weighted[0] + self.weighted[1] + float(np.sum(prior * prior))

    def at_bound(self, name: str) -> bool:
        """Whether variable ``name`` ended at one of its bounds."""
        j = self.problem.names.index(name)
        lower, upper = self.problem.x_bounds
        span = upper[j] - lower[j]
        return bool(min(self.x[j] - lower[j], upper[j] - self.x[j]) <= 1e-9 * span)

    def rms(self) -> tuple[float, float]:
        """RMS error of position (rad) and current (A)."""
        return tuple(math.sqrt(r / self.samples) for r in self.rss)

    def correlations(self, held: Sequence[str] = ()) -> np.ndarray:
        """Correlation matrix of the estimates (from the Jacobian; NaN where singular),
        with the variables ``held`` taken as known (their rows and columns are NaN)."""
        keep = np.array([n not in held for n in self.problem.names])
        J = np.where(keep[None, :], self.jacobian, 0.0)
        jtj = J.T @ J + np.diag(np.where(keep, 0.0, 1.0))
        try:
            cov = np.linalg.pinv(jtj)
        except np.linalg.LinAlgError:
            return np.full(jtj.shape, np.nan)
        d = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
        corr = cov / np.outer(d, d)
        corr[~keep, :] = corr[:, ~keep] = np.nan
        return corr


def jacobian(problem: Problem, x: np.ndarray, r0: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Forward-difference Jacobian of the weighted residuals at ``x`` (one batch), and
    the residuals there. Steps go inwards at a bound; their size is
    :func:`difference_steps`."""
    upper = problem.x_bounds[1]
    steps = difference_steps(problem, x)
    steps = np.where(x + steps > upper, -steps, steps)
    X = np.vstack([x, x + np.diag(steps)]) if r0 is None else x + np.diag(steps)
    R = problem.residuals(X)
    if r0 is None:
        r0, R = R[0], R[1:]
    return (R - r0).T / steps, r0


#: relative size of a finite-difference step (see difference_steps)
DIFFERENCE_STEP = 1e-7


def difference_steps(problem: Problem, x: np.ndarray) -> np.ndarray:
    """Finite-difference steps: :data:`DIFFERENCE_STEP` of each coordinate's magnitude (or
    of a thousandth of its range, where it is near zero).

    Relative, not absolute: a friction torque of 3 mN.m moves every later sample of a run
    that barely breaks away, and where the gimbal is on the edge of sticking the outputs
    have kinks (stick or slide on) a few 1e-5 of it apart. A step of that size straddles
    them, and the Jacobian it gives is wrong along the very directions the data cannot
    tell apart (J, K and the torques scaled together), which then look well determined.
    """
    lower, upper = problem.x_bounds
    scale = np.maximum(np.abs(x), 1e-3 * (upper - lower))
    return DIFFERENCE_STEP * scale


def fit(problem: Problem, start: Mapping[str, float], max_nfev: int = 60,
        progress: Progress | None = None, label: str = "",
        tolerance: float | None = None) -> FitResult:
    """Minimise the weighted simulation error from ``start``.

    Parameters
    ----------
    problem : Problem
        What to fit.
    start : mapping
        Start value of every variable.
    max_nfev : int
        Iteration budget of the optimiser.
    progress : callable, optional
        Receives one line per iteration.
    label : str
        Name of this fit in the progress lines.
    tolerance : float, optional
        The optimiser's stopping tolerance (default :data:`TOLERANCE`).
    """
    tolerance = TOLERANCE if tolerance is None else tolerance
    cache: dict[bytes, np.ndarray] = {}
    iteration = [0]

    def fun(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = problem.residuals(x[None, :])[0]
        return cache[key]

    def jac(x):
        J, _ = jacobian(problem, x, fun(x))
        iteration[0] += 1
        if progress is not None:
            cost = 0.5 * float(fun(x) @ fun(x))
            progress(f"{label}: iteration {iteration[0]}, cost {cost:.6g}")
        return J

    lower, upper = problem.x_bounds
    values = dict(start)
    x, cost = None, math.inf
    for _ in range(1 + SIMILARITY_ROUNDS):
        x0 = np.clip(problem.to_x(values), lower + 1e-12 * (upper - lower),
                     upper - 1e-12 * (upper - lower))
        solution = least_squares(fun, x0, jac=jac, bounds=(lower, upper), x_scale="jac",
                                 method="trf", max_nfev=max_nfev, xtol=tolerance,
                                 ftol=tolerance)
        if x is not None and not float(solution.fun @ solution.fun) < cost:
            break
        x, cost = solution.x, float(solution.fun @ solution.fun)
        moved = along_similarity(problem, problem.values(x), cost)
        if moved is None:
            break
        values = moved
    J, _ = jacobian(problem, x, fun(x))
    return result_at(problem, x, J)


#: the optimiser's stopping tolerance (scipy's ``ftol`` and ``xtol``) of the fits that search:
#: a fit stops when a step lowers the weighted cost by less than this share of it, or moves
#: the scaled variables by less. The cost is a chi-square of thousands of residuals, so the
#: share is a few hundredths of a unit, far below what the calibration decides on (BIC_DROP
#: and RUN_INFORMATION in calibration/analysis.py), at far fewer simulations than
#: :data:`FINE_TOLERANCE` (docs/performance.md, Calibration)
TOLERANCE = 1e-5
#: the stopping tolerance of a polished result's last fit (:func:`polish`), whose parameters
#: are the ones reported: along the flat valleys the parameters stop where the tolerance
#: lets them, so the reported ones are converged further
FINE_TOLERANCE = 1e-8
#: how often a fit moves along the torque similarity and fits again (see along_similarity)
SIMILARITY_ROUNDS = 2
#: scale factors of the torque similarity tried
SIMILARITY_SCALES = np.geomspace(1 / 3, 3, 41)


def along_similarity(problem: Problem, values: Mapping[str, float], cost: float
                     ) -> dict[str, float] | None:
    """The best point along the torque similarity of ``values`` when it beats ``cost``, or
    None.

    The mechanics see the torques only relative to the inertia, and the current sees K only
    through its small back-emf share: multiplying J, K, every torque and the total damping
    B + K^2/R by one factor leaves the position unchanged and the current almost so. The
    optimiser creeps along that valley (a dead-zone staircase on its floor stops it); the
    scale is a single number, so it is scanned here in one batch, the minimum refined by a
    parabola, and the back-emf and the prior on K decide it.
    """
    if "K" not in problem.names:
        return None
    full = {**problem.fixed, **values}
    scales = SIMILARITY_SCALES
    c = costs(problem, [_clipped(problem, torque_scaled(full, float(lam))) for lam in scales])
    k = int(np.nanargmin(c))
    lam = float(scales[k])
    if 0 < k < len(scales) - 1:  # a parabola through the neighbours, in log scale
        y0, y1, y2 = c[k - 1], c[k], c[k + 1]
        curvature = y0 - 2 * y1 + y2
        if curvature > 0:
            step = math.log(scales[1] / scales[0])
            lam = float(scales[k] * math.exp(0.5 * (y0 - y2) / curvature * step))
    best = _clipped(problem, torque_scaled(full, lam))
    best_cost = float(costs(problem, [best])[0])
    if not best_cost < min(c[k], cost):
        best, best_cost = _clipped(problem, torque_scaled(full, float(scales[k]))), float(c[k])
    return best if best_cost < cost - SIMILARITY_GAIN else None


#: the scales of the torque similarity a polished fit restarts from
POLISH_SCALES = (0.8, 0.9, 1.12, 1.25)


def polish(result: FitResult, progress: Progress | None = None, label: str = "") -> FitResult:
    """``result`` refitted from points moved along the torque similarity
    (:data:`POLISH_SCALES`), the best kept.

    Along that valley the data tell the torque scale only through the back-emf share of
    the current, a few units of chi-square; the stick-slip kinks leave local minima of
    that depth elsewhere, so a fit can settle a few per cent off in K, and every torque
    with it. Restarting from either side finds the deeper one. The restarts search at
    :data:`TOLERANCE`; the best is then fitted again at :data:`FINE_TOLERANCE`.
    """
    best = result
    if "K" in result.problem.names:
        best = _deepest_restart(result, progress, label)
    again = fit(best.problem, best.values, progress=progress, label=f"{label} (converged)",
                tolerance=FINE_TOLERANCE)
    return again if again.weighted_cost() <= best.weighted_cost() else best


def _deepest_restart(result: FitResult, progress: Progress | None, label: str) -> FitResult:
    """The best of ``result`` and its refits from :data:`POLISH_SCALES`."""
    best = result
    full = {**result.problem.fixed, **result.values}
    for lam in POLISH_SCALES:
        start = _clipped(result.problem, torque_scaled(full, lam))
        again = fit(result.problem, start, progress=progress, label=f"{label} (x{lam:g})")
        if again.weighted_cost() < best.weighted_cost():
            best = again
    return best


#: the gain (chi-square units) a move along the similarity must bring
SIMILARITY_GAIN = 1e-3


def _clipped(problem: Problem, values: Mapping[str, float]) -> dict[str, float]:
    return {v.name: v.clip(values[v.name]) for v in problem.variables}


def torque_scaled(values: Mapping[str, float], lam: float) -> dict[str, float]:
    """``values`` with J, K and every torque scaled by ``lam`` and B set so that the total
    damping B + K^2/R scales by ``lam`` too (not below 0)."""
    out = dict(values)
    for name in TORQUE_SCALED:
        if name in out:
            out[name] = lam * out[name]
    if "B" in out:
        K, R = values["K"], values["R"]
        out["B"] = max(lam * (values["B"] + K * K / R) - (lam * K) ** 2 / R, 0.0)
    return out



def result_at(problem: Problem, x: np.ndarray, J: np.ndarray) -> FitResult:
    """The :class:`FitResult` of ``problem`` at ``x`` with Jacobian ``J``."""
    e_pos, e_cur, _ = problem.errors(x[None, :])
    w_pos, w_cur = problem.weighted_errors(x[None, :])
    return FitResult(problem.values(x), x, J,
                     (float(e_pos[0] @ e_pos[0]), float(e_cur[0] @ e_cur[0])),
                     (float(w_pos[0] @ w_pos[0]), float(w_cur[0] @ w_cur[0])),
                     problem.samples, problem.evaluations, problem)


def costs(problem: Problem, starts: Sequence[Mapping[str, float]]) -> np.ndarray:
    """Weighted cost of each start, all simulated in one batch."""
    X = np.vstack([problem.to_x(s) for s in starts])
    return np.sum(problem.residuals(X) ** 2, axis=1)


def best_of(problem: Problem, starts: Sequence[Mapping[str, float]]) -> dict[str, float]:
    """The start with the smallest weighted cost."""
    return dict(starts[int(np.nanargmin(costs(problem, starts)))])


def subproblem(problem: Problem, names: Sequence[str], held: Mapping[str, float]
               ) -> Problem:
    """``problem`` with only the variables ``names`` free, the others held at ``held``."""
    free = [v for v in problem.variables if v.name in names]
    fixed = {**problem.fixed, **{v.name: held[v.name] for v in problem.variables
                                 if v.name not in names}}
    return Problem(problem.batch, problem.travel, fixed, free, problem.sigma)


#: how many of the electrical fit's standard errors the joint fit may move an electrical
#: parameter away from what the current alone told
ANCHOR_WIDTH = 3.0
#: electrical parameters the position tells better than the current: left free
FREE_OF_ANCHOR = ("dead_zone", "delay", "filter_hz")


def anchored(problem: Problem, values: Mapping[str, float], spreads: Mapping[str, float]
             ) -> Problem:
    """``problem`` with the electrical variables held near what the current alone told of
    them (their values in ``values``, standard errors in ``spreads``,
    calibration/electrical.py): each bounded to :data:`ANCHOR_WIDTH` standard errors about
    it, and K's prior replaced by it.

    The electrical fit reads the current with the measured rate, which tells K, R, the
    cut-off, a delay and an offset whatever the model of the mechanics (K to a few per
    cent). The joint fit's current sees them only through a back-emf computed from the
    simulated rate, and the position sees K only along the torque similarity (J, K and every
    torque scaled together). Left free, a joint fit whose mechanics cannot follow the data
    (an effect the model lacks) bends them far from the truth to buy position error, and
    every fitted torque moves with K. The dead zone, a delay and the cut-off stay free
    (:data:`FREE_OF_ANCHOR`): the position tells them through when the gimbal breaks away and
    how late it follows, better than the few current samples where the gate switches; and
    in the current a delay and a slower filter look alike.
    """
    if not spreads:
        return problem
    # a delay and a slower filter look alike in the current: with a delay fitted the
    # electrical values are only as good as the delay they were fitted with, which the
    # position decides; then only K's prior is replaced, nothing bounded
    bounded = "delay" not in problem.names
    variables = []
    for v in problem.variables:
        spread = spreads.get(v.name)
        if spread is None or v.name in FREE_OF_ANCHOR or (v.name != "K" and not bounded):
            variables.append(v)
            continue
        spread = max(spread, 1e-9)
        if not bounded:
            variables.append(replace(v, prior=values["K"], prior_spread=spread))
            continue
        x = v.to_x(v.clip(values[v.name]))
        low, high = v.x_bounds
        lower = v.from_x(max(low, x - ANCHOR_WIDTH * spread))
        upper = v.from_x(min(high, x + ANCHOR_WIDTH * spread))
        if not lower < upper:
            variables.append(v)
            continue
        if v.name == "K":
            v = replace(v, prior=values["K"], prior_spread=spread)
        variables.append(replace(v, lower=lower, upper=upper))
    return Problem(problem.batch, problem.travel, problem.fixed, tuple(variables),
                   problem.sigma, problem.declared)


def fit_staged(problem: Problem, start: Mapping[str, float], progress: Progress | None = None,
               label: str = "") -> FitResult:
    """Fit in three stages from ``start``: the electrical variables on the current alone
    with the measured rate for the back-emf (calibration/electrical.py: a grid, then least
    squares; nothing of the mechanics enters), then the rest (mechanics and torque effects)
    with the electrical ones held, then everything. Each stage starts the next near its
    valley, which a joint fit from a rough start can miss (a dead zone traded for a faster
    filter, say)."""
    values, spreads = electrical_fit(problem.batch.runs, problem.sigma.current,
                                     problem.variables, {**problem.fixed, **start})
    values = {v.name: values[v.name] for v in problem.variables}
    problem = anchored(problem, values, spreads)
    mechanical = [v.name for v in problem.variables if v.name not in ELECTRICAL_NAMES]
    if mechanical:
        part = subproblem(problem, mechanical, values)
        result = fit(part, values, progress=progress, label=f"{label} (mechanical)")
        values.update(result.values)
        problem.evaluations += part.evaluations
    return fit(problem, values, progress=progress, label=label)


def scan(problem: Problem, values: Mapping[str, float]) -> tuple[dict[str, float], float]:
    """The best point of one-dimensional scans of the variables of ``problem`` that have a
    scan grid (:attr:`FitVariable.scan`) around ``values`` (all scans in one batch), and
    its weighted cost."""
    points = [dict(values)]
    for v in problem.variables:
        if v.scan is not None:
            points += [{**values, v.name: v.clip(float(x))} for x in v.scan(values[v.name])]
    c = costs(problem, points)
    k = int(np.nanargmin(c))
    return points[k], float(c[k])


def fit_global(problem: Problem, start: Mapping[str, float], progress: Progress | None = None,
               label: str = "", rounds: int = 2) -> FitResult:
    """:func:`fit_staged`, then up to ``rounds`` times: scan the hard variables
    (:func:`scan`) and, where a scan finds a point better by more than 1 %, fit again from
    there."""
    result = fit_staged(problem, start, progress, label)
    for _ in range(rounds):
        point, cost = scan(result.problem, result.values)
        if not cost < 0.99 * result.weighted_cost():
            break
        again = fit_staged(problem, point, progress, f"{label} (from a scan)")
        if not again.weighted_cost() < result.weighted_cost():
            break
        result = again
    return result
