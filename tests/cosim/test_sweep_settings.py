"""``gimbal sweep``'s settings (cosim/sweep_inputs.py, cli/sweep.py): ``--from-calibration``
on the plant of the calibrated gimbal with its calibrated parameter file, ``--set`` in every
run, and bad names or values refused before any run (issue 25, items 2 and 4)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from cli.main import main
from cosim.master import run
from cosim.report import evaluate
from cosim.scenario import load_scenario
from cosim.sweep_inputs import (
    calibration_component,
    calibration_variations,
    probe_values,
    read_calibration,
)
from tests.support.cli import refused
from tests.support.sweep import INTERVALS, write_calibration

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "scenarios" / "flare_final_mil.toml"
STEP_TEST = ROOT / "scenarios" / "step_test_outer.toml"
OUTER = ROOT / "scenarios" / "thesis" / "outer_final_nonlinear.toml"  # component "plant"
INNER = ROOT / "scenarios" / "thesis" / "inner_final_nonlinear.toml"


def rows(out: Path) -> list[dict]:
    with (out / "sweep.csv").open() as f:
        return list(csv.DictReader(f))


# -- the calibration's component --------------------------------------------------------

def test_the_default_component_is_the_one_plant_of_the_calibrated_gimbal(fmu_dir, tmp_path):
    report = read_calibration(write_calibration(tmp_path / "cal"))
    assert report.parameter_file == (tmp_path / "cal" / "calibrated.toml").resolve()
    for path, plant in ((DEMO, "outer_plant"), (STEP_TEST, "plant"), (OUTER, "plant")):
        assert calibration_component(report, {str(path): load_scenario(path)}) == plant
    with pytest.raises(ValueError, match=r"has no plant of the outer gimbal .*--component"):
        calibration_component(report, {str(INNER): load_scenario(INNER)})
    with pytest.raises(ValueError, match=r"'outer_plant' in .*'plant' in .*--component"):
        calibration_component(report, {str(p): load_scenario(p) for p in (DEMO, OUTER)})


def test_the_intervals_become_uniform_variations_and_a_point_is_held(tmp_path):
    report = read_calibration(write_calibration(tmp_path))
    varied = calibration_variations(report, "outer_plant")
    by_name = {v.name: v for v in varied}
    assert by_name["outer_plant.motor.J"].kind == "uniform"
    assert by_name["outer_plant.motor.J"].values == (0.022, 0.028)
    assert by_name["outer_plant.motor.K"].kind == "list"  # zero width: held
    assert probe_values(by_name["outer_plant.motor.J"]) == (0.022, 0.028)


@pytest.mark.parametrize("report, message", [
    ({"axis": "outer", "files": {"parameters": "calibrated.toml"}}, "no parameter_intervals"),
    ({"axis": "outer", "files": {"parameters": "calibrated.toml"}, "kept_start": True,
      "parameter_intervals": {}}, "kept its starting model"),
    ({"files": {"parameters": "calibrated.toml"}, "parameter_intervals": INTERVALS}, "no axis"),
    ({"axis": "outer", "parameter_intervals": INTERVALS}, "no files.parameters"),
    ({"axis": "outer", "files": {"parameters": "gone.toml"}, "parameter_intervals": INTERVALS},
     "files.parameters 'gone.toml': no such file"),
])
def test_an_unusable_report_is_refused(tmp_path, report, message):
    path = write_calibration(tmp_path)
    path.write_text(json.dumps(report))
    with pytest.raises(ValueError, match=message):
        read_calibration(path)


# -- before any run ------------------------------------------------------------------------

def test_a_value_the_scenario_refuses_is_exit_2_before_any_run(fmu_dir, tmp_path, capsys):
    """docs/sweep.md promises exit code 2 before any run for a bad value: a listed value of
    the wrong type, and a range whose end no gimbal can have."""
    out = tmp_path / "out"
    err = refused(capsys, "sweep", DEMO, "--out", out, "--vary", "outer_plant.motor.J=abc",
                  "--vary", "inner_plant.motor.B=-1:0.003")
    assert f"{DEMO}: --vary outer_plant.motor.J = 'abc': expected a Real value, got 'abc'" \
        in err
    assert f"{DEMO}: --vary inner_plant.motor.B = -1.0: refused by the nonlinear model of " \
           "the inner gimbal" in err
    assert not out.exists()


def test_the_docs_old_example_names_the_missing_component(fmu_dir, tmp_path, capsys):
    err = refused(capsys, "sweep", DEMO, "--out", tmp_path / "o", "--vary",
                  "plant.motor.J=0.012:0.025")
    assert "--vary plant.motor.J: no component 'plant' (has setpoint, inner_controller" in err


def test_set_and_vary_problems_are_refused(fmu_dir, tmp_path, capsys):
    out = tmp_path / "o"
    err = refused(capsys, "sweep", OUTER, "--out", out, "--set", "plant.motor.J=-2")
    assert "--set plant.motor.J: refused by the nonlinear model" in err
    err = refused(capsys, "sweep", OUTER, "--out", out, "--set", "plant.motor.J=0.02",
                  "--vary", "plant.motor.J=0.01:0.03")
    assert "plant.motor.J: both set (--set) and varied" in err
    err = refused(capsys, "sweep", OUTER, "--out", out, "--set", "motorJ")
    assert "expected component.variable=value" in err
    err = refused(capsys, "sweep", OUTER, "--out", out, "--component", "plant")
    assert "--component plant: applies only with --from-calibration" in err
    assert not out.exists()


def test_a_calibration_parameter_the_model_lacks_without_its_file(fmu_dir, tmp_path, capsys):
    """What the old --from-calibration did to step_test_outer.toml (every run failed with
    'friction.coulomb: not a parameter'), now said before any run."""
    err = refused(capsys, "sweep", STEP_TEST, "--out", tmp_path / "o", "--vary",
                  "plant.friction.coulomb=0.002:0.003")
    assert "--vary plant.friction.coulomb = 0.002: refused by the nonlinear model of the " \
           "outer gimbal: friction.coulomb: not a parameter of the model of the built-in" in err


def test_component_without_that_plant_and_a_set_parameter_file(fmu_dir, tmp_path, capsys):
    report = write_calibration(tmp_path / "cal")
    err = refused(capsys, "sweep", INNER, "--out", tmp_path / "o", "--from-calibration", report)
    assert "has no plant of the outer gimbal" in err and "--component NAME" in err
    err = refused(capsys, "sweep", OUTER, "--out", tmp_path / "o", "--from-calibration", report,
                  "--set", "plant.parameter_file=x.toml")
    assert "--set plant.parameter_file: --from-calibration" in err


# -- the runs ----------------------------------------------------------------------------------

@pytest.mark.slow
def test_a_calibrated_sweep_runs_the_calibrated_plant_within_its_intervals(fmu_dir, tmp_path):
    """``--from-calibration`` on a scenario of the outer gimbal: every run completes with
    the calibrated parameter file (the old sweep failed every run: its friction.coulomb
    and torque bias are not the thesis model's), draws each parameter within its interval
    and holds the zero-width one; a row is the run ``gimbal run --set`` gives with the
    file and the row's values; ``--set`` reaches every run; summary.json lists both."""
    report = write_calibration(tmp_path / "cal")
    out = tmp_path / "sweep"
    code = main(["sweep", str(OUTER), "--out", str(out), "--from-calibration", str(report),
                 "--set", "controller.tuning=gimbal", "--samples", "3", "--workers", "1"])
    assert code == 0
    found = rows(out)
    assert len(found) == 3
    columns = {f"plant.{name}" for name in INTERVALS}
    assert columns <= set(found[0])
    calibrated = str((tmp_path / "cal" / "calibrated.toml").resolve())
    for row in found:
        assert row["status"] == "completed"
        for name, (low, high) in INTERVALS.items():
            assert low <= float(row[f"plant.{name}"]) <= high
        values = {name: float(row[f"plant.{name}"]) for name in INTERVALS}
        alone = evaluate(run(load_scenario(OUTER, ["controller.tuning=gimbal"], settings={
            "plant": {"parameter_file": calibrated, **values}})))
        assert float(row["max_mrms.outer"]) == pytest.approx(alone["max_mrms"]["outer"],
                                                             rel=1e-12)
    assert len({row["plant.motor.J"] for row in found}) == 3
    thesis = evaluate(run(load_scenario(OUTER, ["controller.tuning=gimbal"])))
    assert float(found[0]["max_mrms.outer"]) != thesis["max_mrms"]["outer"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["settings"] == {"controller.tuning": "gimbal",
                                   "plant.parameter_file": calibrated}


@pytest.mark.slow
def test_a_calibrated_sweep_of_the_step_test(fmu_dir, tmp_path):
    """The issue's step_test_outer.toml: every run failed with 'friction.coulomb: not a
    parameter' (the calibrated file was not applied); now each completes."""
    report = write_calibration(tmp_path / "cal")
    out = tmp_path / "sweep"
    assert main(["sweep", str(STEP_TEST), "--out", str(out), "--from-calibration",
                 str(report), "--samples", "2", "--workers", "1"]) == 0
    found = rows(out)
    assert len(found) == 2 and all(r["status"] == "completed" for r in found)
