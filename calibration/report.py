"""What a calibration writes: the calibrated parameter file, ``report.json`` (the keys of
docs/design.md and more), figures and a short ``report.md`` a person reads first.

The figures of merit (fit % (3.9) before and after, RMS errors) are computed by replaying
the validation runs through the plant the plant FMUs run, with the written parameter files
(calibration/replay.py), one run at a time as an FMU steps it. The starting model
competes with the calibrated one on those replays, and is kept when it is not worse.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from calibration.analysis import Trial
from calibration.base import COULOMB, base_parameters
from calibration.fit import FitResult
from calibration.pipeline import STRUCTURE_RATIO, Calibration, fitted_model
from calibration.replay import (
    Figure,
    Replay,
    current_rms,
    pooled_fit,
    position_rms,
    replay_all,
)
from calibration.uncertainty import parameter_intervals, uncertainty
from models.effects import with_effects
from models.params import ParameterSet

PARAMETER_FILE = "calibrated.toml"
BASE_FILE = "base.toml"
REPORT_JSON = "report.json"
REPORT_MD = "report.md"


def file_values(fit: FitResult) -> dict[str, float]:
    """The fitted base variables under their parameter-file keys."""
    return {v.key: float(fit.values[v.name]) for v in fit.problem.variables if v.key}


def effects_of(cal: Calibration) -> dict[str, dict[str, float]]:
    """``{effect: {parameter: value}}`` of the accepted effects, from the final fit."""
    middle = cal.travel.middle
    return {t.candidate.name: {k: float(v) for k, v in
                               t.candidate.to_effect(cal.final.values, middle).items()}
            for t in cal.accepted}


def model_file(cal: Calibration, fit: FitResult, effects: Mapping[str, Mapping[str, float]],
               source: str, description: str) -> ParameterSet:
    """A base-model parameter file with the values of ``fit`` and ``effects`` switched on."""
    values = file_values(fit)
    coulomb = values.pop(COULOMB)
    params = base_parameters(cal.params, coulomb, source, values, description)
    return with_effects(params, {k: dict(v) for k, v in effects.items()}, source) \
        if effects else params


@dataclass
class Models:
    """The models a calibration compares, as parameter sets, and their replays of the
    validation runs.

    ``start`` is the parameter file the calibration started from (``--parameters``, the
    thesis's by default), ``before`` the base model fitted, ``after`` the model written as
    ``calibrated.toml``: the base model with the accepted effects, or the starting model
    itself when that predicts the held-out runs at least as well (``kept_start``: the
    calibration is never worse than where it started).
    """

    start: ParameterSet
    before: ParameterSet
    after: ParameterSet
    replays: dict[str, list[Replay]]
    kept_start: bool

    @classmethod
    def of(cls, cal: Calibration, source: str) -> Models:
        n = len(cal.estimation)
        before = model_file(cal, cal.base, {}, source,
                            f"{cal.axis} gimbal, declared base model fitted on {n} runs")
        effects = effects_of(cal)
        after = model_file(cal, cal.final, effects, source,
                           f"{cal.axis} gimbal calibrated on {n} runs"
                           + (f" with {', '.join(effects)}" if effects else ""))
        replays = {k: replay_all(p, cal.validation, cal.base.problem.batch.quantum)
                   for k, p in (("start", cal.params), ("before", before), ("after", after))}
        kept = position_rms(replays["start"]) <= position_rms(replays["after"])
        if kept:
            after, replays["after"] = cal.params, replays["start"]
        return cls(cal.params, before, after, replays, kept)


def _number(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def candidate_entry(trial: Trial, round_index: int, accepted: bool, middle: float) -> dict:
    """One tried candidate for ``report.json``."""
    fitted = trial.fit is not None
    return {
        "name": trial.candidate.name,
        "round": round_index,
        "signal": trial.candidate.signal,
        "explains": _number(trial.evidence.explains),
        # the multiple correlation of the residual with the candidate's signature (its
        # sensitivity columns beyond the base parameters'), and where that lies
        "correlation": _number(math.sqrt(max(trial.evidence.explains, 0.0))),
        "position_share": _number(trial.evidence.position_share),
        "tried": fitted,
        "bic_drop": _number(trial.bic_drop),
        "validation_gain": _number(trial.validation_gain),
        "improvement": _number(trial.validation_gain),
        "footprint": _number(trial.footprint),
        "max_correlation": _number(trial.max_correlation),
        "per_run": [None if v is None else float(v) for v in trial.per_run],
        "parameters": trial.effect_parameters(middle) if fitted else {},
        "significant": trial.significant,
        "accepted": accepted,
        "reasons": list(trial.reasons),
        "choice": trial.choice,
    }


def written_model(cal: Calibration, kept_start: bool) -> str:
    """Which model ``calibrated.toml`` holds, as the report names it."""
    if kept_start:
        return "calibrated.toml (the starting model, kept)"
    return f"calibrated.toml ({fitted_model(cal.accepted)})"


def structure_message(ratio: float, left: bool, model: str) -> str:
    """What is left of the held-out runs' residual by ``model`` (named in the message: the
    fitted model and the one written can differ, see :class:`Models`)."""
    head = f"the validation residual of {model} is {ratio:.1f} x the measurement noise"
    if left:
        return f"{head}: structure that no candidate effect explains is left (see residuals.png)"
    return f"{head}: no structure left"


def structure_entry(cal: Calibration, models: Models) -> dict:
    """``report.json``'s ``structure``: the written model's residual on the held-out runs
    (replayed with the plant code of models/) in noise units, and the fitted model's (the
    calibration loop's simulator, the figure its progress line gives), each naming its
    model."""
    noise = cal.base.problem.sigma.position
    ratio = position_rms(models.replays["after"]) / noise
    left = ratio > STRUCTURE_RATIO
    model = written_model(cal, models.kept_start)
    fitted = fitted_model(cal.accepted)
    return {"ratio": _number(ratio), "left": left, "model": model,
            "message": structure_message(ratio, left, model),
            "fitted": {"model": fitted, "ratio": _number(cal.structure_ratio),
                       "left": cal.structure_left,
                       "message": structure_message(cal.structure_ratio, cal.structure_left,
                                                    fitted)}}


def figure_entry(figure: Figure) -> dict:
    return {"value": _number(figure.value), "reason": figure.reason}


def verdict_line(axis: str, effects: Mapping, kept_start: bool) -> str:
    """The one-line finding (the summary line of ``gimbal calibrate`` and report.md)."""
    if kept_start:
        return (f"{axis} gimbal: the calibration found nothing better than the starting model: "
                f"it predicts the held-out runs at least as well as the calibrated one, so "
                f"calibrated.toml holds the starting model")
    if not effects:
        return f"{axis} gimbal: effect null (no candidate is significant)"
    return f"{axis} gimbal: effect {', '.join(effects)}"


def intervals_of(cal: Calibration, kept_start: bool) -> dict[str, list[float]]:
    """95 % intervals of the written model's fitted parameters (none when the starting
    model was kept: nothing of it was fitted)."""
    if kept_start:
        return {}
    keys = {v.name: v.key for v in cal.final.problem.variables if v.key}
    effects = {t.candidate.name: t.candidate for t in cal.accepted}
    return parameter_intervals(uncertainty(cal.final), keys, effects, cal.travel.middle)


def report_dict(cal: Calibration, models: Models, files: Mapping[str, str]) -> dict:
    """The content of ``report.json``."""
    middle = cal.travel.middle
    kept = models.kept_start
    effects = {} if kept else effects_of(cal)
    first = next(iter(effects), None)
    rep = models.replays
    noise = cal.base.problem.sigma
    pooled = {k: pooled_fit(rep[k]) for k in rep}
    return {
        "axis": cal.axis,
        "fit_before": _number(pooled["before"].value),
        "fit_after": _number(pooled["after"].value),
        "fit_start": _number(pooled["start"].value),
        "fit_notes": {k: pooled[k].reason for k in pooled if pooled[k].reason},
        "position_rms_before": position_rms(rep["before"]),
        "position_rms_after": position_rms(rep["after"]),
        "position_rms_start": position_rms(rep["start"]),
        "current_rms_before": current_rms(rep["before"]),
        "current_rms_after": current_rms(rep["after"]),
        "current_rms_start": current_rms(rep["start"]),
        "fit_per_run": {r.run.name: {k: figure_entry(rep[k][i].fit(noise.position))
                                     for k in rep}
                        for i, r in enumerate(rep["after"])},
        "kept_start": kept,
        "verdict": verdict_line(cal.axis, effects, kept),
        "effect": first,
        "effect_parameters": effects.get(first, {}) if first else {},
        "effects": effects,
        "parameters": {**file_values(cal.final),
                       **{f"effects.{e}.{k}": v for e, p in effects_of(cal).items()
                          for k, v in p.items()}},
        "parameter_intervals": intervals_of(cal, kept),
        "base_parameters": file_values(cal.base),
        "candidates": [candidate_entry(t, i + 1, any(t is a for a in cal.accepted) and not kept,
                                       middle)
                       for i, trials in enumerate(cal.rounds) for t in trials],
        "not_considered": dict(cal.not_considered),
        "estimation": [r.name for r in cal.estimation],
        "validation": [r.name for r in cal.validation],
        "noise": {"position": noise.position, "current": noise.current},
        "structure": structure_entry(cal, models),
        "seconds": _number(cal.seconds),
        "files": dict(files),
    }


def write_report(cal: Calibration, out: Path, source: str, plots: bool = True,
                 warnings: Sequence[str] = ()) -> dict:
    """Write every output of a calibration into ``out``; returns the report dict
    (``warnings``: doubts about the data, reported with it)."""
    from calibration.figures import write_figures
    from calibration.summary import summary_markdown

    out.mkdir(parents=True, exist_ok=True)
    models = Models.of(cal, source)
    (out / PARAMETER_FILE).write_text(models.after.to_toml())
    (out / BASE_FILE).write_text(models.before.to_toml())
    files = {"parameters": PARAMETER_FILE, "base_parameters": BASE_FILE,
             "summary": REPORT_MD}
    if plots:
        files.update(write_figures(cal, models, out))
    report = report_dict(cal, models, files)
    report["warnings"] = list(warnings)
    (out / REPORT_JSON).write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    (out / REPORT_MD).write_text(summary_markdown(report))
    return report
