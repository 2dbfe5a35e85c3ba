"""What a calibration writes: the calibrated parameter file, ``report.json`` (the keys of
DESIGN.md and more), figures and a short ``report.md`` a person reads first.

The figures of merit (fit % (3.9) before and after, RMS errors) are computed by replaying
the validation runs through the plant code of models/ with the written parameter files
(calibration/replay.py), not with the fitting code's own simulator.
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
from calibration.pipeline import Calibration
from calibration.replay import Replay, mean_fit, position_rms, replay_all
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
    validation runs."""

    thesis: ParameterSet
    before: ParameterSet
    after: ParameterSet
    replays: dict[str, list[Replay]]

    @classmethod
    def of(cls, cal: Calibration, source: str) -> Models:
        n = len(cal.estimation)
        before = model_file(cal, cal.base, {}, source,
                            f"{cal.axis} gimbal, declared base model fitted on {n} runs")
        effects = effects_of(cal)
        after = model_file(cal, cal.final, effects, source,
                           f"{cal.axis} gimbal calibrated on {n} runs"
                           + (f" with {', '.join(effects)}" if effects else ""))
        models = {"thesis": cal.params, "before": before, "after": after}
        replays = {k: replay_all(p, cal.validation) for k, p in models.items()}
        return cls(cal.params, before, after, replays)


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
        "per_run": [float(v) for v in trial.per_run],
        "parameters": trial.effect_parameters(middle) if fitted else {},
        "significant": trial.significant,
        "accepted": accepted,
        "reasons": list(trial.reasons),
    }


def structure_message(cal: Calibration) -> str:
    ratio = cal.structure_ratio
    if cal.structure_left:
        return (f"the validation residual is {ratio:.1f} x the measurement noise: structure "
                "that no candidate effect explains is left (see residuals.png)")
    return f"the validation residual is {ratio:.1f} x the measurement noise: no structure left"


def report_dict(cal: Calibration, models: Models, files: Mapping[str, str]) -> dict:
    """The content of ``report.json``."""
    middle = cal.travel.middle
    effects = effects_of(cal)
    first = cal.accepted[0].candidate.name if cal.accepted else None
    rep = models.replays
    return {
        "axis": cal.axis,
        "fit_before": mean_fit(rep["before"]),
        "fit_after": mean_fit(rep["after"]),
        "fit_thesis": mean_fit(rep["thesis"]),
        "position_rms_before": position_rms(rep["before"]),
        "position_rms_after": position_rms(rep["after"]),
        "position_rms_thesis": position_rms(rep["thesis"]),
        "fit_per_run": {r.run.name: {k: rep[k][i].fit for k in rep}
                        for i, r in enumerate(rep["after"])},
        "effect": first,
        "effect_parameters": effects.get(first, {}) if first else {},
        "effects": effects,
        "parameters": {**file_values(cal.final),
                       **{f"effects.{e}.{k}": v for e, p in effects.items()
                          for k, v in p.items()}},
        "base_parameters": file_values(cal.base),
        "candidates": [candidate_entry(t, i + 1, any(t is a for a in cal.accepted), middle)
                       for i, trials in enumerate(cal.rounds) for t in trials],
        "estimation": [r.name for r in cal.estimation],
        "validation": [r.name for r in cal.validation],
        "noise": {"position": cal.base.problem.sigma.position,
                  "current": cal.base.problem.sigma.current},
        "structure": {"ratio": _number(cal.structure_ratio), "left": cal.structure_left,
                      "message": structure_message(cal)},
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
