"""Residual analysis: how much of the base fit's residual each candidate effect would
explain, and the rule that decides whether an effect is real.

Evidence (before any refit) is a score test: the candidate's sensitivity columns (the
Jacobian of the residuals with respect to its parameters, at the effect switched off) are
made orthogonal to the base model's columns, and the residual is projected onto them. The
fraction of the residual that projection removes is what the candidate would explain to
first order that the base parameters cannot already absorb; its least-squares solution
starts the candidate's refit. Candidates that are not linear at "off" are scanned over a
grid of their non-linear parameter (the Stribeck velocity, the cogging period), and a
delay, which to first order is indistinguishable from a slower input filter, is probed at
finite values instead of differentiated.

Acceptance (:func:`verdict`), all of:

- the Bayesian information criterion drops by more than :data:`BIC_DROP` on the
  estimation runs;
- the error on the held-out validation runs (position and current, weighted as in the
  fit) drops by more than :data:`VALIDATION_GAIN`, and by more than :data:`STRONG_GAIN`
  when the effect leaves structure (a residual beyond :data:`STRUCTURE_RATIO` x the noise);
- fitted on each estimation run alone (base parameters held), the effect's main parameter
  has the same sign in every run and a consistent size (relative spread at most
  :data:`RUN_SPREAD`);
- the effect did not vanish (a parameter bounded below by zero ending there). (An effect
  that re-labels a base parameter, a delay that is only a slower filter, has a size
  interval that reaches zero; the largest correlation with a base parameter is reported,
  not judged);
- its size is significant: the 95 % interval of its size excludes zero (the Wald test of
  calibration/uncertainty.py, which counts a run's samples as correlated);
- its footprint, the RMS change of the validation outputs when it is switched off, is at
  least :data:`MIN_FOOTPRINT` times the noise. A torque far below the friction can still
  fit the small differences in where runs come to rest (scanning a cogging period over
  hundreds of values finds one that does): an effect that moves the outputs by less
  than the noise is not claimed, however well it fits.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from calibration.electrical import ELECTRICAL_NAMES, fit_electrical
from calibration.fit import DIFFERENCE_STEP, FitResult, Problem, Progress, fit, fit_global
from calibration.simulate import RunBatch
from calibration.start import equation_error
from calibration.uncertainty import uncertainty
from calibration.variables import Candidate
from measures.accuracy import rms

BIC_DROP = 10.0
VALIDATION_GAIN = 0.10
RUN_SPREAD = 0.5
#: a validation residual more than this many times its noise level has structure left
STRUCTURE_RATIO = 1.5
#: an effect that leaves structure must have lowered the validation error by this much:
#: one listed effect in the data, once found, leaves the noise; one that takes a tenth off
#: and leaves the rest mimics part of something else (a backlash the encoder sees, which a
#: Stribeck friction half explains)
STRONG_GAIN = 0.5
#: an effect whose whole footprint on the validation runs (the RMS change of the outputs
#: when it is switched off, in noise units) is smaller than this is below detection
MIN_FOOTPRINT = 1.0


@dataclass
class Evidence:
    """What the residual says about one candidate before it is fitted.

    Attributes
    ----------
    explains : float
        Fraction of the weighted residual (sum of squares) the candidate removes to first
        order, beyond what the base parameters absorb (0..1).
    start : dict
        Linearised estimate of its variables (the refit's start).
    position_share : float
        Share of that explanation in the position channel (the rest: current).
    """

    explains: float
    start: dict[str, float]
    position_share: float


class _Projection:
    """The base fit's residual and the complement of its Jacobian's column space."""

    def __init__(self, base: FitResult):
        self.r = base.problem.residuals(base.x[None, :])[0]
        self.total = float(self.r @ self.r)
        self.q, _ = np.linalg.qr(base.jacobian)
        self.r_perp = self.perp(self.r)
        self.half = base.problem.samples  # the position residuals come first

    def perp(self, v: np.ndarray) -> np.ndarray:
        return v - self.q @ (self.q.T @ v)

    def share(self, fitted: np.ndarray) -> float:
        return float(fitted[:self.half] @ fitted[:self.half]) / \
            max(float(fitted @ fitted), 1e-300)


def evidence(base: FitResult, candidate: Candidate, extended: Problem) -> Evidence:
    """Score test (or probe) of ``candidate`` at the base fit (see the module notes).

    ``extended`` is the problem with the base variables followed by the candidate's (and
    the base problem's weights); every null or probe point is simulated in one batch.
    """
    proj = _Projection(base)
    nulls = candidate.nulls(extended.travel)
    if candidate.probe:
        return _probe(base, candidate, extended, proj, nulls)
    nb = base.parameters
    rows, steps, layout = [], [], []
    for null in nulls:
        x = np.concatenate([base.x, extended.to_x({**base.values, **null})[nb:]])
        free = [j for j, v in enumerate(candidate.variables) if null[v.name] == 0.0]
        layout.append((x, free))
        for j in free:
            h = DIFFERENCE_STEP * max(abs(x[nb + j]), 1e-3 * float(
                np.ptp(candidate.variables[j].x_bounds)))
            row = x.copy()
            row[nb + j] += h
            rows.append(row)
            steps.append(h)
    columns = (extended.residuals(np.vstack(rows)) - proj.r) / np.array(steps)[:, None]
    best: Evidence | None = None
    at = 0
    for null, (x, free) in zip(nulls, layout, strict=True):
        cols = proj.perp(columns[at:at + len(free)].T)
        at += len(free)
        delta, *_ = np.linalg.lstsq(cols, -proj.r_perp, rcond=None)
        fitted = cols @ delta
        explained = float(fitted @ fitted) / proj.total if proj.total > 0 else 0.0
        if best is not None and explained <= best.explains:
            continue
        start = dict(null)
        for j, d in zip(free, delta, strict=True):
            v = candidate.variables[j]
            start[v.name] = v.clip(v.from_x(x[nb + j] + d))
        best = Evidence(explained, start, proj.share(fitted))
    return best


def _probe(base: FitResult, candidate: Candidate, extended: Problem, proj: _Projection,
           probes: list[dict[str, float]]) -> Evidence:
    """Evidence of a probed candidate: the residual with the effect at each probe value,
    the base parameters re-solved to first order (the projection). The start it returns
    carries those re-solved base values too (a delay needs the filter it replaces
    undone)."""
    X = np.vstack([extended.to_x({**base.values, **p}) for p in probes])
    R = extended.residuals(X)
    best, best_r = None, None
    for p, r in zip(probes, R, strict=True):
        left = proj.perp(r)
        gain = (float(proj.r_perp @ proj.r_perp) - float(left @ left)) / proj.total
        if best is None or gain > best.explains:
            best = Evidence(max(gain, 0.0), dict(p), proj.share(proj.r_perp - left))
            best_r = r
    delta, *_ = np.linalg.lstsq(base.jacobian, -best_r, rcond=None)
    for v, x, d in zip(base.problem.variables, base.x, delta, strict=True):
        best.start[v.name] = v.clip(v.from_x(x + d))
    return best


@dataclass
class Trial:
    """One candidate tried: its evidence, refit, validation and verdict."""

    candidate: Candidate
    evidence: Evidence
    fit: FitResult | None = None
    #: the base fit the candidate is judged against (see :func:`reference_base`)
    reference: FitResult | None = None
    bic_drop: float = math.nan
    validation: float = math.nan
    validation_position_rms: float = math.nan
    validation_gain: float = math.nan
    per_run: list[float] = field(default_factory=list)
    max_correlation: float = math.nan
    footprint: float = math.nan
    #: Wald statistic of the effect's size and the 95 % point it must exceed
    size_statistic: float = math.nan
    size_limit: float = math.nan
    reasons: list[str] = field(default_factory=list)
    #: for a significant candidate: why the choice among them took it or not
    #: (calibration.pipeline.choose)
    choice: str = ""

    @property
    def significant(self) -> bool:
        return self.fit is not None and not self.reasons

    def effect_parameters(self, middle: float) -> dict[str, float]:
        return self.candidate.to_effect(self.fit.values, middle)


@dataclass(frozen=True)
class Validation:
    """Errors of a model on the held-out runs."""

    position: np.ndarray  # rad, masked samples of all runs
    current: np.ndarray   # A
    weighted_rms: float   # the fit's weighting: sqrt(mean of squared weighted residuals)

    @property
    def position_rms(self) -> float:
        return rms(self.position)


def validate(problem: Problem, values: Mapping[str, float], batch: RunBatch) -> Validation:
    """The model ``values`` of ``problem``'s structure on the runs of ``batch``."""
    other = problem.on(batch)
    x = other.to_x(values)[None, :]
    e_pos, e_cur, _ = other.errors(x)
    w_pos, w_cur = other.weighted_errors(x)
    return Validation(e_pos[0], e_cur[0], rms(np.concatenate([w_pos[0], w_cur[0]])))


#: scales of the jointly fitted effect tried on each run alone
RUN_SCALES = np.linspace(-1.0, 3.0, 81)


#: a run tells the size of an effect when its own cost changes by at least this (chi-square
#: units: two standard deviations) over the scales tried
RUN_INFORMATION = 4.0


def per_run_primary(trial: Trial, base: FitResult, extended: Problem, middle: float
                    ) -> list[float | None]:
    """The effect's main parameter fitted on each estimation run alone: the base
    parameters and the effect's shape (its non-linear parameters, a cogging phase) held,
    only its size scaled, signed. A cogging amplitude fitted freely per run would always
    come out positive; scaled, a run that wants the opposite torque shows a negative
    size. None for a run that does not tell the size (a run in which the gimbal barely
    moves says nothing about its friction at speed: its cost hardly changes with the
    size, :data:`RUN_INFORMATION`)."""
    linear = [v for v in trial.candidate.variables if v.lower <= 0.0 <= v.upper]
    joint = trial.fit.values
    held = {**extended.fixed, **{k: v for k, v in joint.items()
                                 if k not in {v.name for v in linear}}}
    primary = trial.candidate.to_effect(joint, middle)[trial.candidate.primary]
    sizes = []
    for run in extended.batch.runs:
        problem = Problem(RunBatch([run]), extended.travel, held,
                          linear, extended.sigma)
        X = np.array([[v.to_x(float(np.clip(k * joint[v.name], v.lower, v.upper)))
                       for v in linear] for k in RUN_SCALES])
        cost = np.sum(problem.residuals(X) ** 2, axis=1)
        if not np.ptp(cost) >= RUN_INFORMATION:
            sizes.append(None)
            continue
        # the main parameter is linear in the size (a cogging amplitude: |scale| A, signed)
        sizes.append(_parabola_minimum(RUN_SCALES, cost) * primary)
    return sizes


def _parabola_minimum(x: np.ndarray, y: np.ndarray) -> float:
    """Minimum of ``y(x)`` on a uniform grid, refined by a parabola through its
    neighbours."""
    k = int(np.argmin(y))
    if k == 0 or k == len(x) - 1:
        return float(x[k])
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    curvature = y0 - 2 * y1 + y2
    shift = 0.5 * (y0 - y2) / curvature if curvature > 0 else 0.0
    return float(x[k] + shift * (x[1] - x[0]))


def consistency_problem(values: Sequence[float | None], joint: float) -> str | None:
    """Why per-run values of the main parameter disagree, or None when they agree (runs
    that do not tell the size, None, are not counted)."""
    values = np.asarray([v for v in values if v is not None], dtype=float)
    if len(values) < 2:
        return None
    listed = ", ".join(f"{v:.3g}" for v in values)
    if joint == 0 or np.any(np.sign(values) != np.sign(joint)):
        return f"the sign changes from run to run ({listed})"
    spread = float(np.std(values) / abs(np.mean(values)))
    if spread > RUN_SPREAD:
        return (f"its size varies from run to run by {100 * spread:.0f} % "
                f"(> {100 * RUN_SPREAD:.0f} %: {listed})")
    return None


def vanished(trial: Trial) -> list[str]:
    """Effect variables bounded below by zero that ended there (the effect is off)."""
    return [v.name for v in trial.candidate.variables
            if v.lower == 0.0 and trial.fit.at_bound(v.name)
            and trial.fit.values[v.name] <= v.lower + 1e-12]


@dataclass(frozen=True)
class Check:
    """One acceptance test of a candidate, as :func:`verdict` judges it.

    Attributes
    ----------
    name : str
        What is tested (``"bic"``, ``"validation"``, ``"strong_validation"``, ``"size"``,
        ``"footprint"``, ``"switched_on"``).
    value : float
        What the candidate scored (BIC drop; validation gain as a fraction; Wald statistic
        over its 95 % point; footprint in noise units; NaN for ``switched_on``).
    threshold : float
        What it must exceed (``footprint``: reach).
    passed : bool
    reason : str
        Why it fails ("" when it passes), as the report gives it.
    """

    name: str
    value: float
    threshold: float
    passed: bool
    reason: str = ""


def checks(trial: Trial) -> list[Check]:
    """The acceptance tests of a fitted candidate (the module notes), in order; the size
    and footprint are not judged when the fit switched the effect off."""
    out = []
    zero = vanished(trial)
    out.append(Check("switched_on", math.nan, math.nan, not zero,
                     f"the fit switched it off ({', '.join(zero)} = 0)" if zero else ""))
    out.append(Check("bic", trial.bic_drop, BIC_DROP, trial.bic_drop > BIC_DROP,
                     f"BIC drops by {trial.bic_drop:.1f} (needs > {BIC_DROP:g})"))
    gain = trial.validation_gain
    out.append(Check("validation", gain, VALIDATION_GAIN, gain > VALIDATION_GAIN,
                     f"validation error changes by {-100 * gain:+.1f} % "
                     f"(needs < -{100 * VALIDATION_GAIN:.0f} %)"))
    left = trial.validation_position_rms / trial.fit.problem.sigma.position
    if gain > VALIDATION_GAIN and left > STRUCTURE_RATIO:
        out.append(Check("strong_validation", gain, STRONG_GAIN, gain > STRONG_GAIN,
                         f"it lowers the validation error by {100 * gain:.0f} % and leaves "
                         f"{left:.1f} x the noise: it explains a part of something else "
                         f"(needs > {100 * STRONG_GAIN:.0f} % when structure is left)"))
    if not zero:
        ratio = trial.size_statistic / trial.size_limit if trial.size_limit > 0 else math.nan
        out.append(Check("size", ratio, 1.0, trial.size_statistic > trial.size_limit,
                         f"its size is not significant: the 95 % interval contains zero "
                         f"(Wald {trial.size_statistic:.1f} <= {trial.size_limit:.1f})"))
        out.append(Check("footprint", trial.footprint, MIN_FOOTPRINT,
                         trial.footprint >= MIN_FOOTPRINT,
                         f"it moves the validation outputs by {trial.footprint:.2f} x the "
                         f"noise (needs >= {MIN_FOOTPRINT:g}: below detection)"))
    return [c if not c.passed else Check(c.name, c.value, c.threshold, True) for c in out]


def verdict(trial: Trial) -> list[str]:
    """The reasons the effect is not accepted (empty: accepted), see the module notes."""
    return [c.reason for c in checks(trial) if not c.passed]


def switched_off(candidate: Candidate, values: Mapping[str, float]) -> dict[str, float]:
    """``values`` with the candidate's effect off (its variables that may be 0 at 0)."""
    return {**values, **{v.name: 0.0 for v in candidate.variables if v.lower <= 0.0 <= v.upper}}


def footprint(candidate: Candidate, problem: Problem, values: Mapping[str, float],
              batch: RunBatch) -> float:
    """RMS change of position and current on ``batch`` when the effect is switched off,
    each channel in units of its noise (both channels pooled)."""
    other = problem.on(batch)
    X = np.vstack([other.to_x(values), other.to_x(switched_off(candidate, values))])
    pos, cur, _ = other.outputs(X)
    mask = batch.mask
    change = np.concatenate([(pos[0] - pos[1])[mask] / problem.sigma.position,
                             (cur[0] - cur[1])[mask] / problem.sigma.current])
    return rms(change)


def max_effect_correlation(result: FitResult, base_count: int) -> float:
    """Largest |correlation| between an effect variable and a base variable, with the
    torque scale held (K known: J, K and every torque scale together along a valley the
    data hardly see, calibration.fit.along_similarity, which would make every torque
    effect look like a re-labelled J)."""
    corr = result.correlations(held=("K",))
    block = np.abs(corr[base_count:, :base_count])
    return float(np.nanmax(block)) if block.size else 0.0


def refit_starts(candidate: Candidate, base: FitResult, ev: Evidence, extended: Problem
                 ) -> list[dict[str, float]]:
    """Starts of a candidate's refit.

    The base fit with the linearised effect (for a probed effect, also with the effect
    off, so the refit never ends worse than the base); and, for an effect linear in its
    torque, joint equation-error fits of the mechanics with the effect, at the non-linear
    parameter the evidence found and at the one the torque balance prefers (the base fit
    may have bent J, B and the friction to mimic the effect, a basin the first start can
    stay in). Every start takes the electrical values the current alone gives
    (calibration/electrical.py): a base model that cannot follow the data bends those too.
    """
    p = base.problem
    electrical = fit_electrical(p.batch.runs, p.sigma.current, p.variables,
                                {**p.fixed, **base.values})
    electrical = {k: electrical[k] for k in base.values if k in ELECTRICAL_NAMES}
    first = {**base.values, **ev.start}
    starts = [first, {**first, **electrical}]
    if candidate.probe:  # and the effect off: the refit then never ends worse than the base
        starts.append({**base.values, **{v.name: 0.0 for v in candidate.variables}})
    if candidate.regressors is not None:
        grid = [dict(ev.start), *candidate.nulls(p.travel)]
        fits = [equation_error(p.batch.runs, electrical["K"], electrical["filter_hz"],
                               electrical["dead_zone"], p.travel.lower, p.travel.upper,
                               candidate, {**ev.start, **g})
                for g in grid]
        best = int(np.argmin([e["cost"] for e in fits[1:]])) + 1
        for k in sorted({0, best}):
            ee = {**ev.start, **grid[k], **fits[k]}
            joint = {**first, **electrical}
            for name, value in ee.items():
                if name in joint and name not in ELECTRICAL_NAMES and \
                        math.isfinite(value) and (name != "J" or value > 0):
                    joint[name] = value
            starts.append(joint)
    unique = []
    for start in starts:  # the same start twice would only cost time
        if start not in unique:
            unique.append(start)
    return unique


def reference_base(base: FitResult, extended_fit: FitResult, validation: RunBatch,
                   base_validation: Validation) -> tuple[FitResult, Validation]:
    """The base model to judge a candidate against: ``base``, or the base model refitted
    from the candidate fit's base parameters when that ends better.

    The candidate's refit explores the base parameters too; when it finds a basin of
    the base model the base fit missed, that gain is the base model's, not the effect's.
    """
    start = {k: extended_fit.values[k] for k in base.values}
    refit = fit(base.problem, start)
    if refit.weighted_cost() >= base.weighted_cost():
        return base, base_validation
    return refit, validate(refit.problem, refit.values, validation)


def try_candidate(candidate: Candidate, base: FitResult, extended: Problem,
                  validation: RunBatch, base_validation: Validation, middle: float,
                  ev: Evidence | None = None, progress: Progress | None = None,
                  previous: Trial | None = None,
                  starts: Sequence[Mapping[str, float]] | None = None) -> Trial:
    """Evidence, refit (from each start of :func:`refit_starts`, the best kept),
    validation and verdict of one candidate; with ``previous`` (an earlier trial of it),
    refit only locally from ``starts`` (the basin they are in is the point) and keep the
    best of those and the earlier fit."""
    ev = evidence(base, candidate, extended) if ev is None else ev
    trial = Trial(candidate, ev)
    if previous is None:
        fits = [fit_global(extended, s, progress=progress, label=candidate.name)
                for s in (starts or refit_starts(candidate, base, ev, extended))]
    else:
        fits = [fit(extended, s, progress=progress, label=candidate.name) for s in starts]
        if previous.fit is not None:
            fits.append(previous.fit)
    trial.fit = min(fits, key=lambda f: f.weighted_cost())
    trial.reference, reference_check = reference_base(base, trial.fit, validation,
                                                      base_validation)
    trial.bic_drop = trial.reference.bic() - trial.fit.bic()
    checked = validate(extended, trial.fit.values, validation)
    trial.validation = checked.weighted_rms
    trial.validation_position_rms = checked.position_rms
    trial.validation_gain = 1.0 - checked.weighted_rms / reference_check.weighted_rms
    trial.max_correlation = max_effect_correlation(trial.fit, base.parameters)
    trial.footprint = footprint(candidate, extended, trial.fit.values, validation)
    trial.size_statistic, trial.size_limit = uncertainty(trial.fit).size_statistic(candidate)
    trial.reasons = verdict(trial)
    if not trial.reasons:
        trial.per_run = per_run_primary(trial, base, extended, middle)
        joint = trial.effect_parameters(middle)[candidate.primary]
        problem = consistency_problem(trial.per_run, joint)
        if problem:
            trial.reasons.append(problem)
    return trial
