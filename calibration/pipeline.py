"""The calibration loop: fit the base model, analyse the residual against every candidate
effect, add the one that explains it (if any is significant), look once more for a second,
and check what is left.

:func:`calibrate` returns a :class:`Calibration`; calibration/report.py writes it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from calibration.analysis import (
    BIC_DROP,
    STRUCTURE_RATIO,
    VALIDATION_GAIN,
    Trial,
    Validation,
    evidence,
    try_candidate,
    validate,
)
from calibration.data import Run
from calibration.fit import FitResult, Problem, Sigma, fit_global, polish
from calibration.simulate import RunBatch, Travel
from calibration.start import MOVING_RATE, base_start
from calibration.variables import FitVariable, base_variables, candidates_for
from models.params import ParameterSet

#: a candidate "stands out" for a second round when it would explain this share of the
#: remaining residual (score test)
STANDS_OUT = 0.05
MAX_EFFECTS = 2


class Reporter:
    """Progress lines with the elapsed time, to a callable (default: nothing)."""

    def __init__(self, sink: Callable[[str], None] | None = None, iterations: bool = False):
        self.sink = sink
        self.iterations = iterations
        self.t0 = time.perf_counter()

    def __call__(self, message: str) -> None:
        if self.sink is not None:
            self.sink(f"[{time.perf_counter() - self.t0:6.1f} s] {message}")

    def iteration(self, message: str) -> None:
        if self.iterations:
            self(message)


@dataclass
class Calibration:
    """Everything the calibration found (calibration/report.py turns it into files)."""

    axis: str
    params: ParameterSet
    estimation: list[Run]
    validation: list[Run]
    travel: Travel
    base: FitResult
    base_validation: Validation
    equation_error: dict[str, float]
    start: dict[str, float]
    rounds: list[list[Trial]] = field(default_factory=list)
    accepted: list[Trial] = field(default_factory=list)
    final_validation: Validation | None = None
    noise: float = math.nan
    structure_ratio: float = math.nan
    seconds: float = math.nan
    #: candidates the runs cannot resolve, with the reason
    not_considered: dict[str, str] = field(default_factory=dict)

    @property
    def final(self) -> FitResult:
        return self.accepted[-1].fit if self.accepted else self.base

    @property
    def structure_left(self) -> bool:
        return self.structure_ratio > STRUCTURE_RATIO


def fitted_model(accepted: Sequence[Trial]) -> str:
    """Which model the calibration fitted, as its figures name it: the base model with the
    accepted effects (the model ``calibrated.toml`` holds unless the starting model is kept,
    calibration/report.py)."""
    names = [t.candidate.name for t in accepted]
    return "the fitted base model" + (f" with {', '.join(names)}" if names else "")


def residual_line(cal: Calibration) -> str:
    """The progress line on what the fitted model leaves of the held-out runs, naming that
    model (calibrated.toml may hold another: the starting model, when it predicts them at
    least as well, calibration/report.py)."""
    return (f"residual of {fitted_model(cal.accepted)} on the validation runs: "
            f"{cal.structure_ratio:.1f} x its noise level"
            + (" (structure no candidate explains)" if cal.structure_left else ""))


def travel_of(params: ParameterSet) -> Travel:
    """The travel and end stops of ``params``, with the file (what the fitting simulator's
    plant takes from it)."""
    v = params.value
    return Travel(v("travel.lower"), v("travel.upper"), v("limit_stop.stiffness"),
                  v("limit_stop.damping"), params)


def visited_span(runs: Sequence[Run]) -> float:
    """Span of the positions the runs visit (rad)."""
    return float(max(r.position.max() for r in runs) - min(r.position.min() for r in runs))


def typical_rate(runs: Sequence[Run]) -> float:
    """The 90th percentile of the measured |rate| where the gimbal moves (rad/s; 0 when
    it never does)."""
    rates = np.concatenate([np.abs(r.rate) for r in runs])
    moving = rates[rates > MOVING_RATE]
    return float(np.percentile(moving, 90)) if moving.size else 0.0


def file_values(params: ParameterSet, variables: Sequence[FitVariable]) -> dict[str, float]:
    """The parameter file's values of the base variables (0 where it has none)."""
    return {v.name: v.clip(params.value(v.key)) if v.key in params else 0.0
            for v in variables}


def fit_base(problem: Problem, runs: Sequence[Run], params: ParameterSet, report: Reporter
             ) -> tuple[FitResult, dict[str, float], dict[str, float]]:
    """Equation-error start, best grid start, fit, re-weight by the channels' errors, refit."""
    K = params.value("motor.K")
    ee, start = base_start(problem, runs, file_values(params, problem.variables), K)
    report("base model: equation-error start " +
           ", ".join(f"{k} = {v:.4g}" for k, v in ee.items()))
    result = polish(fit_global(problem, start, progress=report.iteration, label="base"),
                    report.iteration, "base")
    report(f"base model fitted: position RMS {1e6 * result.rms()[0]:.1f} µrad, current RMS "
           f"{1e3 * result.rms()[1]:.2f} mA")
    return result, ee, start


def extended_problem(base: FitResult, candidate_variables: Sequence[FitVariable]) -> Problem:
    """The base model's problem with a candidate's variables added, every variable as
    declared (not narrowed to the base fit's electrical values: a candidate's current may
    tell them otherwise, a delay's does)."""
    p = base.problem
    return Problem(p.batch, p.travel, p.fixed, (*p.declared, *candidate_variables), p.sigma)


def calibrate(axis: str, estimation: Sequence[Run], validation: Sequence[Run],
              params: ParameterSet, progress: Callable[[str], None] | None = None,
              iterations: bool = False) -> Calibration:
    """Calibrate gimbal ``axis`` on the runs.

    Parameters
    ----------
    axis : {"inner", "outer"}
        The gimbal.
    estimation, validation : sequence of Run
        Runs to fit on and held-out runs to judge on.
    params : ParameterSet
        The gimbal's parameter file (the thesis file): travel, stops, K, L, start values.
    progress : callable, optional
        Receives progress lines.
    iterations : bool
        Also report every optimiser iteration.
    """
    # BLAS threads (scipy's least squares) spinning beside the simulator on the same cores
    # slow it down, and the matrices here are too small to gain from them.
    with threadpool_limits(limits=1, user_api="blas"):
        return _calibrate(axis, estimation, validation, params, Reporter(progress, iterations))


def _calibrate(axis: str, estimation: Sequence[Run], validation: Sequence[Run],
               params: ParameterSet, report: Reporter) -> Calibration:
    travel = travel_of(params)
    est, val = RunBatch(estimation), RunBatch(validation)
    report(f"{axis} gimbal: {len(estimation)} estimation runs, {len(validation)} "
           f"validation runs, {est.mask.sum()} + {val.mask.sum()} samples")
    sigma = Sigma.of([*estimation, *validation], est.quantum)
    report(f"measurement noise: position {1e6 * sigma.position:.1f} µrad, current "
           f"{1e3 * sigma.current:.2f} mA (the residual weights)")
    problem = Problem(est, travel, {}, base_variables(params), sigma)
    base, ee, start = fit_base(problem, estimation, params, report)
    base_check = validate(base.problem, base.values, val)
    report(f"base model on the validation runs: position RMS "
           f"{1e6 * base_check.position_rms:.1f} µrad")
    cal = Calibration(axis, params, list(estimation), list(validation), travel, base,
                      base_check, ee, start)
    current, current_check = base, base_check
    remaining, cal.not_considered = candidates_for(
        travel.lower, travel.upper, visited_span(estimation), typical_rate(estimation),
        est.dt, est.quantum)
    for name, reason in cal.not_considered.items():
        report(f"{name} not considered: {reason}")
    while remaining and len(cal.accepted) < MAX_EFFECTS:
        trials = _round(current, current_check, remaining, val, travel, start, report,
                        second=bool(cal.accepted))
        cal.rounds.append(trials)
        chosen = choose(trials)
        if chosen is None:
            break
        chosen.fit = polish(chosen.fit, report.iteration, chosen.candidate.name)
        cal.accepted.append(chosen)
        report(f"accepted {chosen.candidate.name}: " + ", ".join(
            f"{k} = {v:.4g}" for k, v in chosen.effect_parameters(travel.middle).items()))
        current = chosen.fit
        current_check = validate(current.problem, current.values, val)
        remaining.pop(chosen.candidate.name)
    cal.final_validation = validate(cal.final.problem, cal.final.values, val)
    cal.noise = sigma.position
    cal.structure_ratio = cal.final_validation.position_rms / cal.noise
    report(residual_line(cal))
    cal.seconds = time.perf_counter() - report.t0
    return cal


def choose(trials: Sequence[Trial]) -> Trial | None:
    """The significant candidate to add: the one with the lowest BIC, except that one with
    fewer parameters whose BIC is within :data:`calibration.analysis.BIC_DROP` of it is
    preferred (a harness spring contains a constant torque: on data with only a bias it
    fits as well, and its extra stiffness must earn its place like any effect), and that a
    candidate containing a simpler significant one must also lower the held-out error by
    :data:`calibration.analysis.VALIDATION_GAIN` against it.

    Every significant trial's ``choice`` says why it was or was not taken (candidates.png,
    report.md)."""
    significant = [t for t in trials if t.significant]
    if not significant:
        return None
    lowest = min(significant, key=lambda t: t.fit.bic())
    close = [t for t in significant if t.fit.bic() <= lowest.fit.bic() + BIC_DROP]
    chosen = min(close, key=lambda t: (len(t.candidate.variables), t.fit.bic()))
    why = "the lowest BIC of the significant candidates" if chosen is lowest else (
        f"fewer parameters than {lowest.candidate.name} and a BIC within {BIC_DROP:g} of "
        f"{lowest.candidate.name}'s ({chosen.fit.bic() - lowest.fit.bic():+.1f})")
    # and an effect that contains a simpler significant one must predict the held-out runs
    # better than it, as any effect must beat the base model (a spring's stiffness can buy
    # BIC from how exactly runs that barely break away stick, without predicting better)
    by_name = {t.candidate.name: t for t in significant}
    for simpler in chosen.candidate.contains:
        other = by_name.get(simpler)
        if other is not None and \
                not chosen.validation < (1.0 - VALIDATION_GAIN) * other.validation:
            gain = 100 * (1.0 - chosen.validation / other.validation)
            chosen.choice = (f"not chosen: it contains {simpler} and lowers the held-out error "
                             f"by {gain:.1f} % against it (needs > {100 * VALIDATION_GAIN:.0f} "
                             "%)")
            chosen, why = other, (f"{chosen.candidate.name}, which contains it, does not "
                                  "predict the held-out runs better")
            break
    chosen.choice = f"chosen: {why}"
    for t in significant:
        if t is chosen or t.choice:
            continue
        if t in close:
            t.choice = (f"not chosen: {chosen.candidate.name} has fewer parameters and a BIC "
                        f"within {BIC_DROP:g} of this one's")
        else:
            t.choice = (f"not chosen: its BIC is {t.fit.bic() - lowest.fit.bic():.1f} above "
                        f"{lowest.candidate.name}'s")
    return chosen


def _round(base: FitResult, base_check: Validation, candidates: dict, validation: RunBatch,
           travel: Travel, start: dict[str, float], report: Reporter, second: bool
           ) -> list[Trial]:
    """Try every candidate against ``base`` (in a second round only those that stand
    out in the score test)."""
    trials = []
    for name, candidate in candidates.items():
        extended = extended_problem(base, candidate.variables)
        ev = evidence(base, candidate, extended)
        if second:
            if ev.explains < STANDS_OUT:
                trials.append(Trial(candidate, ev, reasons=[
                    f"explains {100 * ev.explains:.1f} % of the remaining residual "
                    f"(a second effect needs >= {100 * STANDS_OUT:.0f} % to be tried)"]))
                report(f"second effect? {name}: explains {100 * ev.explains:.1f} %, not tried")
                continue
        trial = try_candidate(candidate, base, extended, validation, base_check, travel.middle,
                              ev, report.iteration)
        trials.append(trial)
        _report_trial(report, trial, second)
    return _share_basins(trials, base, base_check, validation, travel, report, second)


def _report_trial(report: Reporter, trial: Trial, second: bool, again: bool = False) -> None:
    report(f"{'second effect? ' if second else ''}{trial.candidate.name}"
           f"{' (refitted from the best basin)' if again else ''}: explains "
           f"{100 * trial.evidence.explains:.1f} % of the residual; refit: BIC "
           f"{-trial.bic_drop:+.1f}, validation error {-100 * trial.validation_gain:+.1f} %"
           f" -> {'significant' if trial.significant else '; '.join(trial.reasons)}")


def _share_basins(trials: list[Trial], base: FitResult, base_check: Validation,
                  validation: RunBatch, travel: Travel, report: Reporter, second: bool
                  ) -> list[Trial]:
    """Refit every candidate whose fit ended more than :data:`BIC_DROP` above the best
    candidate's from the best one's base parameters (and, for a candidate the best one
    contains, from its values mapped across: a spring with no stiffness is a constant
    torque).

    Each refit starts from its own base fit; the stick-slip friction leaves the
    mechanics several basins, and a candidate's refit can stay in a worse one than
    another candidate found. An effect must not lose (or win) by where its optimiser
    started: the choice between a spring and the constant torque it contains hinges on
    their costs being each one's best.
    """
    fitted = [t for t in trials if t.fit is not None]
    if not fitted:
        return trials
    best = min(fitted, key=lambda t: t.fit.weighted_cost())
    out = []
    for trial in trials:
        if trial is best or trial.fit is None or \
                not trial.fit.weighted_cost() > best.fit.weighted_cost() + BIC_DROP:
            out.append(trial)
            continue
        start = {**trial.fit.values,
                 **{k: v for k, v in best.fit.values.items() if k in base.values}}
        start.update(best.candidate.nested_values(trial.candidate.name, best.fit.values))
        extended = trial.fit.problem  # as its own fit narrowed it (calibration.fit.anchored)
        again = try_candidate(trial.candidate, base, extended, validation, base_check,
                              travel.middle, trial.evidence, report.iteration,
                              previous=trial, starts=[start])
        if again.fit is not trial.fit:
            _report_trial(report, again, second, again=True)
        out.append(again)
    return out
