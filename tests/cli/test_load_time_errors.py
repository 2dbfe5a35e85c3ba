"""Mistakes that used to get weaker messages than the rest (issue 25, item 4): each is now
exit code 2 at load, naming the ``--set``, ``--vary`` or key and what was expected, before
anything runs. (``--vary`` values: tests/cosim/test_sweep_settings.py.)"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import cosim.fmu_files
from cosim.errors import ScenarioError
from cosim.scenario import load_scenario
from tests.support.cli import PREFIX, refused
from tests.support.runs import line_of, make_run, write

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "scenarios" / "flare_final_mil.toml"
STEP_TEST = ROOT / "scenarios" / "step_test_outer.toml"


def problems_of(path, *overrides) -> list[str]:
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path, list(overrides))
    return caught.value.problems


# -- a model parameter no gimbal can have --------------------------------------------------

def test_set_a_negative_inertia_is_refused_at_load_naming_the_set(fmu_dir, tmp_path, capsys):
    err = refused(capsys, "run", DEMO, "--out", tmp_path / "out",
                  "--set", "inner_plant.motor.J=-1")
    assert f"{DEMO}: --set inner_plant.motor.J: refused by the nonlinear model of the inner " \
           "gimbal (the built-in (thesis) parameters): motor.J = -1.0 must be positive" in err
    assert "models/data/inner.toml" not in err  # the file is not what was wrong
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("setting, message", [
    ("plant.max_step=0", "max_step must be positive, got 0.0"),
    ("plant.encoder_counts=-5", "encoder counts per revolution must be >= 1, got -5")])
def test_what_the_plant_is_built_with_is_checked_at_load(fmu_dir, setting, message):
    (problem,) = problems_of(STEP_TEST, setting)
    assert problem.startswith(f"{STEP_TEST}: --set {setting.partition('=')[0]}: refused by "
                              "the nonlinear model of the outer gimbal")
    assert problem.endswith(message)


def test_a_model_parameter_in_the_scenario_file_names_its_key(fmu_dir, tmp_path):
    text = STEP_TEST.read_text().replace("parameters = { initial_position = 1.9675 }",
                                         'parameters = { initial_position = 1.9675, '
                                         '"motor.B" = -0.5 }')
    path = tmp_path / "s.toml"
    path.write_text(text)
    (problem,) = problems_of(path)
    assert problem.startswith(f"{path}: components.plant.parameters.motor.B: refused by the "
                              "nonlinear model of the outer gimbal")
    assert "motor.B = -0.5 must be >= 0" in problem


def test_a_parameter_the_model_lacks_is_refused_at_load(fmu_dir):
    (problem,) = problems_of(STEP_TEST, "plant.friction.coulomb=0.002")
    assert problem.startswith(f"{STEP_TEST}: --set plant.friction.coulomb: refused by the "
                              "nonlinear model of the outer gimbal: friction.coulomb: not a "
                              "parameter of the model of the built-in (thesis) parameters")


def test_valid_model_parameters_still_load(fmu_dir):
    scenario = load_scenario(STEP_TEST, ["plant.motor.J=0.03",
                                         "plant.effects.torque_bias.torque=0.01"])
    assert scenario.components["plant"].parameters["motor.J"] == 0.03


# -- an FMU that does not exist --------------------------------------------------------------

def with_fmu(tmp_path: Path, name: str) -> Path:
    text = STEP_TEST.read_text().replace('fmu = "OuterNonlinearPlant"', f'fmu = "{name}"')
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_a_misspelt_fmu_gets_the_close_name_and_no_build_hint(fmu_dir, tmp_path):
    (problem,) = problems_of(with_fmu(tmp_path, "OuterNonlinaerPlant"))
    assert problem.endswith("; did you mean 'OuterNonlinearPlant'?")
    assert "build.py" not in problem


def test_an_unknown_fmu_far_from_every_name_says_what_was_expected(fmu_dir, tmp_path):
    (problem,) = problems_of(with_fmu(tmp_path, "Zzz"))
    assert "FMU 'Zzz' not found in" in problem and "build.py" not in problem
    assert "expected the name of an FMU there" in problem


def test_an_fmu_of_the_set_not_built_yet_keeps_the_build_hint(fmu_dir, tmp_path, monkeypatch):
    monkeypatch.setattr(cosim.fmu_files, "REPO_FMU_DIR", tmp_path / "empty")
    monkeypatch.delenv(cosim.fmu_files.FMU_DIR_ENV, raising=False)
    problems = problems_of(STEP_TEST)
    assert any("FMU 'OuterNonlinearPlant' not found" in p and "not built yet (run `python "
               "build.py`" in p for p in problems), problems


# -- a missing key ----------------------------------------------------------------------

@pytest.mark.parametrize("key", ["stop_time", "step"])
def test_a_missing_stop_time_or_step_says_the_key_is_missing(fmu_dir, tmp_path, key):
    text = re.sub(rf"^{key} = .*\n", "", STEP_TEST.read_text(), flags=re.MULTILINE)
    path = tmp_path / "s.toml"
    path.write_text(text)
    (problem,) = problems_of(path)
    assert problem.startswith(f"{path}: scenario.{key}: missing key (expected ")
    assert "None" not in problem


# -- calibrate with the wrong --axis ---------------------------------------------------------

def test_calibrate_with_the_wrong_axis_cites_the_first_line_outside(capsys, tmp_path):
    """A run of the inner gimbal given as the outer's: every sample is outside the outer
    travel; the message cites the first (line 2), not the farthest."""
    runs = [write(tmp_path / f"inner{i}.csv", make_run("inner", peak=0.5 + 0.1 * i, seed=i))
            for i in range(3)]
    err = refused(capsys, "calibrate", "--axis", "outer", "--out", tmp_path / "report",
                  "--no-plots", *runs)
    assert err.startswith(PREFIX)
    problems = [line.strip() for line in err.splitlines()[1:]]
    assert len(problems) == 3
    for run, problem in zip(runs, problems, strict=True):
        assert problem.startswith(f"{run}: line {line_of(0)}: position 4.9 rad is outside "
                                  "the travel"), problem
        assert "check --axis" in problem
