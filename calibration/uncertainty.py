"""How well the data pin the fitted values down: standard errors and 95 % intervals.

From the Jacobian ``J`` of the weighted residuals at the optimum (calibration/fit.py), the
covariance of the optimiser coordinates is the larger of two estimates, variable by
variable:

* the classical ``(J^T J)^-1 s^2``, with ``s^2`` the weighted residual variance per
  degree of freedom when it exceeds 1 (a model error the noise weights do not cover);
* the run-clustered sandwich ``(J^T J)^-1 (sum_r g_r g_r^T) (J^T J)^-1 G / (G - 1)``,
  ``g_r = J_r^T r_r`` the score of run ``r`` alone, ``G`` runs. A simulation error is
  correlated along a run (a wrong friction shifts every later sample of it), which the
  classical estimate, counting every sample as independent, would take for information.

The classical correlation structure is kept and its variances scaled up to the larger of
the two. Intervals are ``x +- 1.96 se`` in the optimiser's coordinates (a relative
interval for the scale parameters it fits as logarithms), clipped to the bounds; the
effect parameters that are functions of several coordinates (a spring's rest position, a
cogging amplitude and phase) take the 2.5 and 97.5 % points of seeded draws from the
normal approximation. The size of an effect is significant when its Wald statistic
exceeds the chi-square 95 % point (for one variable: its interval excludes zero).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from calibration.fit import FitResult, torque_scaled
from calibration.variables import Candidate

Z95 = 1.959963984540054   # two-sided 95 % point of the standard normal
LEVEL = 0.95
DRAWS = 4000              # samples of the normal approximation for derived parameters
SEED = 20261215           # the draws are seeded: the same fit gives the same intervals


@dataclass(frozen=True)
class Uncertainty:
    """Covariance of a fit's optimiser coordinates.

    Attributes
    ----------
    fit : FitResult
        The fit.
    covariance : ndarray
        Covariance of ``fit.x`` (optimiser coordinates).
    """

    fit: FitResult
    covariance: np.ndarray

    @property
    def standard_errors(self) -> np.ndarray:
        """Standard error of each optimiser coordinate."""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def value_interval(self, name: str) -> tuple[float, float]:
        """95 % interval of variable ``name`` in its own units, clipped to its bounds."""
        j = self.fit.problem.names.index(name)
        v = self.fit.problem.variables[j]
        x, se = self.fit.x[j], self.standard_errors[j]
        low, high = v.x_bounds
        return (v.from_x(float(np.clip(x - Z95 * se, low, high))),
                v.from_x(float(np.clip(x + Z95 * se, low, high))))

    def value_error(self, name: str) -> float:
        """Standard error of variable ``name`` in its own units (delta method)."""
        j = self.fit.problem.names.index(name)
        v = self.fit.problem.variables[j]
        se = float(self.standard_errors[j])
        return se * v.from_x(float(self.fit.x[j])) if v.log else se

    def draws(self) -> list[dict[str, float]]:
        """Seeded draws of every variable from the normal approximation, clipped to the
        bounds (values in their own units)."""
        problem = self.fit.problem
        rng = np.random.default_rng(SEED)
        low, high = problem.x_bounds
        X = rng.multivariate_normal(self.fit.x, self.covariance, size=DRAWS,
                                    method="eigh", check_valid="ignore")
        X = np.clip(X, low, high)
        return [problem.values(row) for row in X]

    def size_statistic(self, candidate: Candidate) -> tuple[float, float]:
        """Wald statistic of the candidate's size variables being zero, and the chi-square
        95 % point it must exceed."""
        names = self.fit.problem.names
        idx = [names.index(n) for n in candidate.size_variables]
        delta = self.fit.x[idx]
        cov = self.covariance[np.ix_(idx, idx)]
        try:
            statistic = float(delta @ np.linalg.solve(cov, delta))
        except np.linalg.LinAlgError:
            statistic = 0.0
        return statistic, float(chi2.ppf(LEVEL, len(idx)))

    def size_significant(self, candidate: Candidate) -> bool:
        statistic, limit = self.size_statistic(candidate)
        return statistic > limit


def uncertainty(fit: FitResult) -> Uncertainty:
    """The covariance of ``fit``'s coordinates (see the module notes).

    The torque constant K is the exception: the data tell it through the back-emf of the
    current, which the electrical fit (calibration/electrical.py) reads with the measured
    rate and hands to the joint fit as K's prior (calibration.fit.anchored). Counting the
    joint fit's own current as a second source would count those samples twice, and every
    torque would look as well known as K then looks. So the other coordinates' covariance is
    computed at a known K, and K's uncertainty (the prior's spread) is added along the torque
    similarity, the one direction it moves them: J, K and every torque in proportion, the
    damping B + K^2/R with them.
    """
    problem, J = fit.problem, fit.jacobian
    names = problem.names
    k = names.index("K") if "K" in names else None
    spread = problem.variables[k].prior_spread if k is not None else math.inf
    held = [j for j in range(len(names)) if j != k] if math.isfinite(spread) else \
        list(range(len(names)))
    covariance = np.zeros((len(names), len(names)))
    covariance[np.ix_(held, held)] = _covariance(fit, J[:, held])
    if len(held) < len(names):
        g = similarity_direction(fit)
        covariance += spread ** 2 * np.outer(g, g)
    return Uncertainty(fit, covariance)


def similarity_direction(fit: FitResult, step: float = 1e-6) -> np.ndarray:
    """How the optimiser coordinates move per unit of log scale along the torque
    similarity (calibration.fit.torque_scaled), at ``fit``."""
    problem = fit.problem
    full = {**problem.fixed, **fit.values}
    moved = torque_scaled(full, math.exp(step))
    return (problem.to_x(moved) - fit.x) / step


def _covariance(fit: FitResult, J: np.ndarray) -> np.ndarray:
    """The larger, variable by variable, of the classical and the run-clustered
    covariance of the coordinates whose Jacobian columns are ``J``."""
    problem = fit.problem
    r = problem.residuals(fit.x[None, :])[0]
    A = J.T @ J
    try:
        inverse = np.linalg.inv(A)
    except np.linalg.LinAlgError:
        inverse = np.linalg.pinv(A)
    samples, p = problem.samples, J.shape[1]
    data = 2 * samples
    s2 = max(1.0, float(r[:data] @ r[:data]) / max(data - p, 1))
    classical = inverse * s2
    # the score of each run: the position rows, then the current rows, run by run
    per_run = problem.batch.mask.sum(axis=1)
    run_of = np.concatenate([np.repeat(np.arange(len(per_run)), per_run)] * 2)
    scores = np.zeros((len(per_run), p))
    np.add.at(scores, run_of, J[:data] * r[:data, None])
    groups = len(per_run)
    meat = scores.T @ scores * (groups / max(groups - 1, 1))
    clustered = inverse @ meat @ inverse
    var_c, var_cl = np.diag(classical), np.diag(clustered)
    scale = np.sqrt(np.where(var_c > 0, np.maximum(var_c, var_cl) / np.where(var_c > 0, var_c,
                                                                          1.0), 1.0))
    return classical * np.outer(scale, scale)


def percentile_interval(values: list[float]) -> tuple[float, float]:
    """The 2.5 and 97.5 % points of ``values``."""
    low, high = np.percentile(np.asarray(values, dtype=float), [2.5, 97.5])
    return float(low), float(high)


def parameter_intervals(u: Uncertainty, keys: Mapping[str, str],
                        effects: Mapping[str, Candidate], middle: float
                        ) -> dict[str, list[float]]:
    """95 % intervals under parameter-file names.

    Parameters
    ----------
    u : Uncertainty
        Of the final fit.
    keys : mapping
        Base variable name -> parameter-file key (``"J" -> "motor.J"``).
    effects : mapping
        Effect name -> its candidate (the effects the fit includes).
    middle : float
        Middle of the travel (rad), where spring and cogging are referred to.
    """
    out = {key: list(u.value_interval(name)) for name, key in keys.items()}
    if effects:
        draws = u.draws()
        for effect, candidate in effects.items():
            mapped = [candidate.to_effect(d, middle) for d in draws]
            for parameter in mapped[0]:
                values = [m[parameter] for m in mapped]
                if parameter == "phase":  # an angle: take the spread about the fit's value
                    centre = candidate.to_effect(u.fit.values, middle)[parameter]
                    values = [centre + math.remainder(v - centre, 2 * math.pi)
                              for v in values]
                out[f"effects.{effect}.{parameter}"] = list(percentile_interval(values))
    return out
