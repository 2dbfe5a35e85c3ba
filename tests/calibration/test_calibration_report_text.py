"""What the calibration says about its findings, without running one: the choice among
significant candidates gives its reason for each (calibration.pipeline.choose), and the
progress line and the report name the model each residual figure is of (a calibration that
kept the starting model has two: the fitted one's and the written one's)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from calibration.analysis import Trial
from calibration.pipeline import choose, residual_line
from calibration.report import structure_entry
from calibration.summary import verdict_paragraph


def trial(name: str, parameters: int, bic: float, validation: float, contains=(),
          reasons=()) -> Trial:
    """A fitted trial as choose() sees it: its BIC, held-out error and reasons."""
    candidate = SimpleNamespace(name=name, variables=[object()] * parameters,
                                contains={c: {} for c in contains})
    out = Trial(candidate, evidence=None, fit=SimpleNamespace(bic=lambda: bic),
                validation=validation)
    out.reasons = list(reasons)
    return out


def test_the_choice_gives_each_significant_candidate_its_reason():
    """A spring (which contains a constant torque) with the lowest BIC but a held-out error
    only 3 % below the torque bias's: the bias is chosen, and both say why; a third
    significant one too far above in BIC says so; a failed one gets no choice."""
    spring = trial("harness_spring", 2, bic=-1000.0, validation=0.97, contains=["torque_bias"])
    bias = trial("torque_bias", 1, bic=-980.0, validation=1.0)
    cogging = trial("cogging", 3, bic=-900.0, validation=0.9)
    failed = trial("input_delay", 1, bic=-2000.0, validation=0.5, reasons=["its size ..."])
    assert choose([spring, bias, cogging, failed]) is bias
    assert bias.choice == ("chosen: harness_spring, which contains it, does not predict the "
                           "held-out runs better")
    assert spring.choice == ("not chosen: it contains torque_bias and lowers the held-out "
                             "error by 3.0 % against it (needs > 10 %)")
    assert cogging.choice == "not chosen: its BIC is 100.0 above harness_spring's"
    assert failed.choice == ""


def test_the_choice_prefers_fewer_parameters_within_the_bic_margin():
    spring = trial("harness_spring", 2, bic=-1000.0, validation=0.5)
    bias = trial("torque_bias", 1, bic=-995.0, validation=1.0)
    assert choose([spring, bias]) is bias
    assert bias.choice == ("chosen: fewer parameters than harness_spring and a BIC within 10 "
                           "of harness_spring's (+5.0)")
    assert spring.choice == ("not chosen: torque_bias has fewer parameters and a BIC within "
                             "10 of this one's")
    alone = trial("cogging", 3, bic=-10.0, validation=0.5)
    assert choose([alone]) is alone
    assert alone.choice == "chosen: the lowest BIC of the significant candidates"


def test_a_kept_start_names_the_model_of_each_residual_figure():
    """The fitted model (base model with torque_bias) leaves 266.4 x the noise; the starting
    model, which replays the runs exactly, was written: the progress line gives the first,
    the report the second, each naming its model, and report.md both."""
    noise = 2e-5
    cal = SimpleNamespace(accepted=[SimpleNamespace(candidate=SimpleNamespace(
        name="torque_bias"))], structure_ratio=266.4, structure_left=True,
        base=SimpleNamespace(problem=SimpleNamespace(sigma=SimpleNamespace(position=noise))))
    models = SimpleNamespace(kept_start=True,
                             replays={"after": [SimpleNamespace(position_error=np.zeros(50))]})
    assert residual_line(cal) == ("residual of the fitted base model with torque_bias on the "
                                  "validation runs: 266.4 x its noise level (structure no "
                                  "candidate explains)")
    structure = structure_entry(cal, models)
    assert structure["message"] == ("the validation residual of calibrated.toml (the starting "
                                    "model, kept) is 0.0 x the measurement noise: no "
                                    "structure left")
    assert structure["ratio"] == 0.0 and not structure["left"]
    assert structure["fitted"]["ratio"] == 266.4 and structure["fitted"]["left"]
    text = verdict_paragraph({"kept_start": True, "effects": {}, "structure": structure})
    assert "calibrated.toml (the starting model, kept) is 0.0 x" in text
    assert "the fitted base model with torque_bias is 266.4 x" in text
    # not kept: the written model is the fitted one, named so
    models.kept_start = False
    structure = structure_entry(cal, models)
    assert structure["model"] == "calibrated.toml (the fitted base model with torque_bias)"
    text = verdict_paragraph({"kept_start": False, "effects": {"torque_bias": {"torque": 1e-3}},
                              "structure": structure})
    assert "266.4" not in text  # one model, one figure
