"""What a calibration hands on: report.json (the keys of docs/design.md), the calibrated parameter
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
from calibration.figures import candidate_rows
from calibration.replay import replay
from calibration.report import write_report
from cli.main import main
from models.params import load
from tests.support.calibration import EFFECTS, calibrated, record

ROOT = Path(__file__).resolve().parents[2]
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
    # cogging is a torque: seen in the position; a current offset would be in the current.
    # The score test is first order at the base fit: on data that sticks, a stiff spring
    # explains about as much of the first residual as the cogging does (each about 0.4),
    # and only the refits tell them apart, so the evidence is asserted as strong, not first
    assert first["cogging"]["explains"] > 0.25 and first["cogging"]["position_share"] > 0.5
    assert first["cogging"]["explains"] >= 0.9 * max(c["explains"] for c in first.values())
    assert first["current_offset"]["explains"] < 0.05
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
def test_candidates_figure_shows_the_tests_and_the_choice(cogging_report):
    """candidates.png draws, per tried candidate, the acceptance tests as the calibration
    judged them (not the first-order score test, which a rejected candidate can top) and
    why the accepted one won."""
    out, report = cogging_report
    cal = calibrated("outer", "cogging", 1)
    rows = candidate_rows(cal, report["kept_start"])
    trials = [t for trials in cal.rounds for t in trials]
    assert len(rows) == len(trials) == len(report["candidates"])
    accepted = [r for r in rows if r.accepted]
    assert len(accepted) == 1 and accepted[0].label.startswith("cogging (round 1)\nscore test ")
    assert accepted[0].label.endswith("\nACCEPTED")
    assert accepted[0].verdict.startswith("ACCEPTED, chosen: ")
    assert all(accepted[0].passed.values())
    for row, t, entry in zip(rows, trials, report["candidates"], strict=True):
        if t.fit is None:  # not tried (a second round's score test): nothing judged
            assert set(row.passed.values()) == {None} and row.verdict == t.reasons[0]
            continue
        assert row.values["bic"] == t.bic_drop
        assert row.values["validation"] == pytest.approx(100 * t.validation_gain)
        assert row.values["footprint"] == t.footprint
        if not t.significant:  # the failed tests are the reasons given
            assert row.verdict == "; ".join(t.reasons) == "; ".join(entry["reasons"])
            # a numeric test drawn failed, or one the panels do not draw
            assert False in row.passed.values() or any(
                word in r for r in t.reasons for word in ("switched it off", "sign", "varies"))
        else:
            assert entry["choice"] == t.choice and t.choice in row.verdict
    # the figure's labels are these rows'
    assert (out / "candidates.png").read_bytes().startswith(PNG)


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
def test_build_bakes_the_calibrated_file_into_a_plant_fmu(fmu_dir, cogging_report, tmp_path,
                                                         capsys):
    out, _ = cogging_report
    sys.path.insert(0, str(ROOT))
    from fmus import build

    fmus, c_fmus = tmp_path / "fmus", tmp_path / "fmus-c"
    assert build.main(["--calibrated", str(out / "calibrated.toml"), "--out", str(fmus),
                       "--c-out", str(c_fmus)]) == 0
    for kind, folder in (("pythonfmu", fmus), ("C", c_fmus)):
        fmu = folder / "OuterCalibratedPlant.fmu"
        assert not build.validate(fmu)
        scenario = tmp_path / f"baked_{kind}.toml"
        scenario.write_text(STEP.read_text().replace('fmu = "OuterNonlinearPlant"',
                                                     f'fmu = "{fmu}"'))
        assert main(["run", str(scenario), "--out", str(tmp_path / f"baked_{kind}")]) == 0
    assert main(["run", str(STEP), "--out", str(tmp_path / "loaded"),
                 "--set", f"plant.parameter_file={out / 'calibrated.toml'}"]) == 0
    baked = read_run(tmp_path / "baked_pythonfmu" / "log.csv")
    loaded = read_run(tmp_path / "loaded" / "log.csv")
    assert np.array_equal(baked.position, loaded.position)
    # the C FMU baked from the same file: the pythonfmu run to 1e-9 rad, on a real
    # calibration's file (cogging found and added)
    baked_c = read_run(tmp_path / "baked_C" / "log.csv")
    assert np.max(np.abs(baked_c.position - baked.position)) < 1e-9
    assert np.ptp(baked.position) > 0.01  # rad: the step test moves the gimbal
    capsys.readouterr()
    assert build.main(["--calibrated", str(out / "calibrated.toml"), "--name",
                       "OuterNonlinearPlant", "--out", str(fmus)]) == 2
    assert "expected a Python identifier" in capsys.readouterr().err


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
    """Step tests of both gimbals against the emulated rig (its own process, stick-slip
    friction), calibration, model-in-the-loop reruns: each gimbal's effect is found and the
    calibrated plants are far closer to the device than the thesis models. The tunings run
    on a small budget (tests/orchestration/test_loop_tuning.py checks that stage's figures)."""
    out = tmp_path / "loop"
    assert main(["loop", "--out", str(out), "--quiet", "--tune-generations", "2",
                 "--tune-rounds", "0", "--tune-polish-sweeps", "0"]) == 0
    summary = json.loads((out / "loop.json").read_text())
    truth = {"inner": ("torque_bias", "torque", 0.0015),
             "outer": ("stribeck_friction", "torque", 0.003)}
    for axis, (effect, key, value) in truth.items():
        entry = summary["axes"][axis]
        assert entry["effect"] == effect, (axis, entry["verdict"])
        # a torque is known as well as K (the rig's current is noisy, the K interval wide):
        # the effect's size relative to the fitted Coulomb friction is the rig's
        report = json.loads((out / "calibration" / axis / "report.json").read_text())
        rig = load(ROOT / "orchestration" / "rig" / f"{axis}_gimbal.toml")
        ratio = entry["effect_parameters"][key] / report["parameters"]["friction.coulomb"]
        assert ratio == pytest.approx(value / rig.value("friction.coulomb"), rel=0.15), axis
        held_out = entry["step_tests_validation"]
        assert held_out["calibrated"]["position_rms"] < \
            held_out["thesis"]["position_rms"] / 20, axis
        assert held_out["calibrated"]["position_rms"] < 100e-6, axis
        flare = entry["flare"]
        assert flare["calibrated"]["position_rms"] < flare["thesis"]["position_rms"] / 3, axis
    # the calibrated model predicts the rig's tracking error, the thesis model does not
    mrms = summary["flare_max_mrms"]
    assert abs(mrms["calibrated"]["outer"] - mrms["rig"]["outer"]) < \
        0.25 * abs(mrms["thesis"]["outer"] - mrms["rig"]["outer"])
    assert set(summary["tuning"]) == set(truth)
    for name in ("loop.md", "loop.png", "calibration/inner/report.json",
                 "calibration/outer/calibrated.toml", "tuning/inner/tuning.toml",
                 "tuning/outer/report.md"):
        assert (out / name).is_file(), name


@pytest.mark.slow
def test_runs_that_do_not_start_at_rest_are_left_out(tmp_path, capsys):
    """Three of ten runs cut out of a longer record, so that they start in the middle of a
    step (the gimbal moving): the model cannot start from there; they are left out, the
    calibration goes on with the other seven, and stderr and the report say so by name."""
    from calibration.data import Run, motion_at_start

    runs = record("outer", {}, 1, tmp_path)
    files = []
    for k, run in enumerate(runs):
        if k in (2, 5, 8):  # cut where the first step moves the gimbal fastest
            cut = int(np.argmax(np.abs(run.rate[:60])))
            run = Run(run.name, run.time[cut:] - run.time[cut], run.voltage[cut:],
                      run.position[cut:], run.rate[cut:], run.current[cut:])
            assert motion_at_start(run) is not None
        else:
            assert motion_at_start(run) is None
        files.append(tmp_path / Path(run.name).name)
        write_run(files[-1], run)
    out = tmp_path / "report"
    assert main(["calibrate", "--axis", "outer", "--out", str(out), "--no-plots", "--quiet",
                 *map(str, files)]) == 0
    report = json.loads((out / "report.json").read_text())
    left_out = {str(files[k]) for k in (2, 5, 8)}
    assert len(report["warnings"]) == 3
    assert left_out.isdisjoint(report["estimation"] + report["validation"])
    assert len(report["estimation"] + report["validation"]) == 7
    err = capsys.readouterr().err
    for k in (2, 5, 8):
        assert f"gimbal: warning: {files[k]}: line 2:" in err and "left out" in err
    assert "## Warnings" in (out / "report.md").read_text()
