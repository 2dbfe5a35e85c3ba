"""What a calibration hands on: report.json (DESIGN.md's keys), the calibrated parameter
file that a plant FMU, a scenario and build.py take, the figures, report.md; the command
line; and the whole loop on the virtual rig (gimbal loop)."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from calibration.data import read_run, write_run
from calibration.replay import replay
from calibration.report import write_report
from cli.main import main
from models.params import load
from tests.test_calibration import EFFECTS, calibrated, record

ROOT = Path(__file__).resolve().parents[1]
STEP = ROOT / "scenarios" / "step_test_outer_rig.toml"
DESIGN_KEYS = {"axis", "fit_before", "fit_after", "effect", "effect_parameters", "parameters",
               "candidates"}
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def cogging_report(tmp_path_factory):
    """The report of the outer gimbal with cogging (seed 1), written once."""
    out = tmp_path_factory.mktemp("cogging")
    report = write_report(calibrated("outer", "cogging", 1), out, "tests")
    return out, report


@pytest.mark.slow
def test_report_json_has_the_design_keys_and_the_finding(cogging_report):
    out, report = cogging_report
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk == report
    assert DESIGN_KEYS <= set(on_disk)
    assert on_disk["axis"] == "outer" and on_disk["effect"] == "cogging"
    assert on_disk["effect_parameters"]["amplitude"] == pytest.approx(0.0015, rel=0.1)
    assert on_disk["fit_after"] > on_disk["fit_before"] + 10
    assert on_disk["parameters"]["effects.cogging.cycles"] == pytest.approx(200, rel=0.01)
    tried = {c["name"] for c in on_disk["candidates"] if c["round"] == 1}
    assert tried == set(EFFECTS)
    for c in on_disk["candidates"]:
        assert {"name", "improvement", "significant", "explains", "correlation",
                "position_share", "reasons"} <= set(c)
        assert c["significant"] == (c["name"] == "cogging" and c["round"] == 1)
        assert c["correlation"] == pytest.approx(c["explains"] ** 0.5)
    first = {c["name"]: c for c in on_disk["candidates"] if c["round"] == 1}
    # cogging is a torque: seen in the position; a current offset would be in the current
    assert first["cogging"]["correlation"] > 0.9 and first["cogging"]["position_share"] > 0.5
    assert first["cogging"]["explains"] == max(c["explains"] for c in first.values())
    assert set(on_disk["validation"]).isdisjoint(on_disk["estimation"])
    assert len(on_disk["validation"]) == 3 and len(on_disk["estimation"]) == 7


@pytest.mark.slow
def test_report_files_a_person_reads(cogging_report):
    out, report = cogging_report
    for name in ("validation.png", "residuals.png", "candidates.png"):
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 20_000, name
    text = (out / "report.md").read_text()
    assert "`cogging`" in text and f"{report['fit_after']:.2f}" in text
    assert "held out" in text
    rows = [line for line in text.splitlines() if line.startswith(("| 1 |", "| 2 |"))]
    assert len(rows) == len(report["candidates"])
    for row in rows:  # seven cells each (a "|" inside a cell, as in |omega|, is escaped)
        assert len(re.findall(r"(?<!\\)\|", row)) == 8, row


@pytest.mark.slow
def test_calibrated_file_switches_the_effect_on_in_a_plant_fmu_and_a_scenario(
        fmu_dir, cogging_report, tmp_path):
    """The thesis plant FMU with parameter_file = calibrated.toml runs the calibrated model:
    its step test equals the plant code's replay of the same voltages."""
    out, _ = cogging_report
    calibrated_file = out / "calibrated.toml"
    params = load(calibrated_file)
    assert params.value("effects.cogging.amplitude") == pytest.approx(0.0015, rel=0.1)
    run_dir = tmp_path / "run"
    assert main(["run", str(STEP), "--out", str(run_dir),
                 "--set", f"plant.parameter_file={calibrated_file}"]) == 0
    log = read_run(run_dir / "log.csv")
    assert np.max(np.abs(replay(params, log).position - log.position)) < 1e-9
    thesis_dir = tmp_path / "thesis"
    assert main(["run", str(STEP), "--out", str(thesis_dir)]) == 0
    assert np.max(np.abs(read_run(thesis_dir / "log.csv").position - log.position)) > 1e-3


@pytest.mark.slow
def test_build_bakes_the_calibrated_file_into_a_plant_fmu(fmu_dir, cogging_report, tmp_path):
    out, _ = cogging_report
    sys.path.insert(0, str(ROOT))
    import build

    fmus = tmp_path / "fmus"
    assert build.main(["--calibrated", str(out / "calibrated.toml"), "--out", str(fmus)]) == 0
    fmu = fmus / "OuterCalibratedPlant.fmu"
    assert not build.validate(fmu)
    scenario = tmp_path / "baked.toml"
    scenario.write_text(STEP.read_text().replace('fmu = "OuterNonlinearPlant"',
                                                 f'fmu = "{fmu}"'))
    assert main(["run", str(scenario), "--out", str(tmp_path / "baked")]) == 0
    assert main(["run", str(STEP), "--out", str(tmp_path / "loaded"),
                 "--set", f"plant.parameter_file={out / 'calibrated.toml'}"]) == 0
    baked = read_run(tmp_path / "baked" / "log.csv")
    loaded = read_run(tmp_path / "loaded" / "log.csv")
    assert np.array_equal(baked.position, loaded.position)
    with pytest.raises(SystemExit, match="expected a Python identifier"):
        build.main(["--calibrated", str(out / "calibrated.toml"), "--name", "OuterNonlinearPlant",
                    "--out", str(fmus)])


@pytest.mark.slow
def test_gimbal_calibrate_command_line(tmp_path, capsys):
    files = []
    for run in record("outer", {"torque_bias": EFFECTS["torque_bias"]}, 5, tmp_path):
        files.append(tmp_path / Path(run.name).name)
        write_run(files[-1], run)
    out = tmp_path / "report"
    assert main(["calibrate", "--axis", "outer", "--out", str(out), "--no-plots",
                 *map(str, files)]) == 0
    captured = capsys.readouterr()
    assert "effect torque_bias" in captured.out
    assert "validation runs (held out)" in captured.err and "[" in captured.err  # progress
    report = json.loads((out / "report.json").read_text())
    assert report["effect"] == "torque_bias"
    assert report["effect_parameters"]["torque"] == pytest.approx(0.0015, rel=0.1)
    assert not list(out.glob("*.png"))


@pytest.mark.slow
def test_gimbal_loop_end_to_end(fmu_dir, tmp_path):
    """Step tests against the emulated rig (its own process), calibration, model-in-the-loop
    reruns: the calibrated plant is far closer to the device than the thesis model."""
    out = tmp_path / "loop"
    assert main(["loop", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "loop.json").read_text())
    assert summary["effect"] == "stribeck_friction"
    assert summary["effect_parameters"]["torque"] == pytest.approx(0.003, rel=0.1)
    held_out = summary["step_tests_validation"]
    assert held_out["calibrated"]["position_rms"] < held_out["thesis"]["position_rms"] / 50
    assert held_out["calibrated"]["position_rms"] < 60e-6
    flare = summary["flare"]
    assert flare["calibrated"]["position_rms"] < flare["thesis"]["position_rms"] / 5
    # the calibrated model predicts the rig's tracking error, the thesis model does not
    mrms = summary["flare_max_mrms"]
    assert abs(mrms["calibrated"]["outer"] - mrms["rig"]["outer"]) < \
        0.25 * abs(mrms["thesis"]["outer"] - mrms["rig"]["outer"])
    for name in ("loop.md", "loop.png", "calibration/report.json", "calibration/calibrated.toml"):
        assert (out / name).is_file(), name


@pytest.mark.slow
def test_runs_that_do_not_start_at_rest_are_warned_about(tmp_path, capsys):
    """A spring that keeps the gimbal moving through an unrecorded lead-in: the runs start
    in motion, which the model cannot start from; the report and stderr say so by name."""
    from calibration.data import motion_at_start

    spring = {"harness_spring": EFFECTS["harness_spring"]}
    moving = record("outer", spring, 1, tmp_path, lead_in=1.0)
    settled = record("outer", {}, 1, tmp_path, lead_in=1.0)
    from_rest = record("outer", spring, 1, tmp_path)  # the spring pulls, but from rest
    assert all(motion_at_start(r) is None for r in [*settled, *from_rest])
    flagged = [r.name for r in moving if motion_at_start(r) is not None]
    assert len(flagged) >= 5
    files = []
    for run in moving:
        files.append(tmp_path / Path(run.name).name)
        write_run(files[-1], run)
    out = tmp_path / "report"
    main(["calibrate", "--axis", "outer", "--out", str(out), "--no-plots", "--quiet",
          *map(str, files)])
    report = json.loads((out / "report.json").read_text())
    assert len(report["warnings"]) == len(flagged)
    err = capsys.readouterr().err
    for name in flagged:
        assert f"gimbal: warning: {tmp_path / name}: line 2:" in err
    assert "## Warnings" in (out / "report.md").read_text()
