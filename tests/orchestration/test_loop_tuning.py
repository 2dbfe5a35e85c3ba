"""The tuning and flare stages of ``gimbal loop`` on their own (orchestration/loop.py): the
final controllers tuned on "calibrated" models (the thesis's parameter files, standing in
for a calibration's), then the flare scenario with the thesis tuning and the tuned
controllers, against the virtual gimbal in its own process and model-in-the-loop."""

from __future__ import annotations

import json
import math

import pytest

from analysis.tuning import Budget
from controllers.tuning_file import read_tuning_file
from models.params import load_builtin
from orchestration.loop import (
    AXES,
    TUNED_STRATEGY,
    LoopResult,
    LoopSettings,
    run_flare,
    tune_on_calibrated,
    tuning_summary,
    write_loop_report,
)

#: a few dozen closed-loop simulations per gimbal: the stage's plumbing, not a tuning
TINY = Budget(popsize=2, maxiter=2, rounds=0, local_evaluations=10, polish_sweeps=0)


@pytest.mark.slow
def test_tuning_and_flare_stages_on_the_rig(fmu_dir, tmp_path):
    calibrated = {}
    for axis in AXES:
        path = tmp_path / "calibration" / axis / "calibrated.toml"
        path.parent.mkdir(parents=True)
        path.write_text(load_builtin(axis).to_toml(), encoding="utf-8")
        calibrated[axis] = path
    settings = LoopSettings(tuning_budget=TINY)
    lines: list[str] = []
    result = LoopResult()
    result.tunings = tune_on_calibrated(settings, calibrated, tmp_path / "tuning", lines.append)
    for axis, tuned in result.tunings.items():
        assert tuned.file == (tmp_path / "tuning" / axis / "tuning.toml").resolve()
        assert read_tuning_file(tuned.file, axis, TUNED_STRATEGY) == tuned.figures["gains"]
        assert json.loads((tuned.file.parent / "tuning.json").read_text())["gains"] == \
            tuned.figures["gains"]
        assert str(calibrated[axis]) in tuned.file.read_text()  # the provenance
    assert any(line.startswith("inner tuning on the calibrated model") for line in lines)

    result.flare, result.flare_mrms = run_flare(
        settings, calibrated, tmp_path / "flare", lines.append,
        {axis: tuned.file for axis, tuned in result.tunings.items()})
    table = tuning_summary(result)
    assert set(table) == set(AXES)
    for axis, entry in table.items():
        flare = entry["flare_max_mrms"]
        values = [flare[t][w] for t in ("thesis_tuning", "tuned") for w in ("rig", "model")]
        assert all(math.isfinite(v) and v > 0 for v in values), (axis, flare)
        if entry["gains"] != entry["baseline_gains"]:
            # the controller FMUs read the tuning files: other gains, another tracking error
            assert flare["tuned"]["rig"] != pytest.approx(flare["thesis_tuning"]["rig"],
                                                          rel=1e-6), axis
            assert flare["tuned"]["model"] != pytest.approx(flare["thesis_tuning"]["model"],
                                                            rel=1e-6), axis
        assert entry["max_mrms_worst"] >= entry["max_mrms"] > 0
    assert any(entry["gains"] != entry["baseline_gains"] for entry in table.values())
    # the thesis tuning's column is the existing stage's: the rig run and the calibrated MIL run
    assert table["outer"]["flare_max_mrms"]["thesis_tuning"] == {
        "rig": result.flare_mrms["rig"]["outer"],
        "model": result.flare_mrms["calibrated"]["outer"]}

    # what loop.json, loop.md and loop.png hold of it (no calibration stages ran here)
    write_loop_report(result, settings, tmp_path)
    assert json.loads((tmp_path / "loop.json").read_text())["tuning"] == table
    markdown = (tmp_path / "loop.md").read_text()
    assert "## Tuning on the calibrated models" in markdown
    assert "| inner | tuned |" in markdown and "| outer | thesis tuning |" in markdown
    assert (tmp_path / "loop.png").stat().st_size > 0
