"""A controller's ``tuning`` and ``tuning_file`` together (cosim/component_checks.py,
``resolve_tuning``): the file's gains replace the table's, so one of the two would be
ignored. The command line wins over the scenario file; both at one level are refused at
load, naming both keys. Never silently ignored (issue 25, item 3)."""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.errors import ScenarioError
from cosim.master import run
from cosim.report import evaluate
from cosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "scenarios" / "flare_final_mil.toml"  # tuning_file on both controllers
THESIS_TUNING = ROOT / "scenarios" / "flare_final_thesis_tuning.toml"  # tuning = "gimbal"
INNER_TUNED = ROOT / "controllers" / "data" / "tuned" / "inner.toml"


def test_a_set_tuning_drops_the_scenarios_tuning_file(fmu_dir):
    scenario = load_scenario(DEMO, ["inner_controller.tuning=gimbal"])
    inner = scenario.components["inner_controller"].parameters
    assert inner["tuning"] == "gimbal" and "tuning_file" not in inner
    # the other controller keeps the scenario's file
    assert scenario.components["outer_controller"].parameters["tuning_file"]


def test_a_swept_tuning_drops_the_scenarios_tuning_file(fmu_dir):
    """A sweep's sample (``--vary inner_controller.tuning=...``, labelled as cosim/sweep.py
    labels it) is the command line's, as a --set: docs/sweep.md's laptop example."""
    scenario = load_scenario(DEMO, ["inner_controller.tuning=nonlinear"],
                             labels={"inner_controller.tuning": "sample inner_controller.tuning"})
    inner = scenario.components["inner_controller"].parameters
    assert inner["tuning"] == "nonlinear" and "tuning_file" not in inner


def demo_with(tmp_path: Path, inner_parameters: str) -> Path:
    """A copy of the demo whose inner controller has ``inner_parameters`` (TOML)."""
    text = DEMO.read_text()
    old = 'parameters = { tuning_file = "../controllers/data/tuned/inner.toml" }'
    assert old in text
    path = tmp_path / "demo.toml"
    path.write_text(text.replace(old, f"parameters = {inner_parameters}")
                    .replace('"../controllers/', f'"{ROOT}/controllers/'))
    return path


def test_a_set_tuning_file_drops_the_scenarios_tuning(fmu_dir, tmp_path):
    scenario = load_scenario(demo_with(tmp_path, '{ tuning = "gimbal" }'),
                             [f"inner_controller.tuning_file={INNER_TUNED}"])
    inner = scenario.components["inner_controller"].parameters
    assert inner["tuning_file"] == str(INNER_TUNED) and "tuning" not in inner


def test_both_in_the_scenario_file_are_refused(fmu_dir, tmp_path):
    path = demo_with(tmp_path, f'{{ tuning = "gimbal", tuning_file = "{INNER_TUNED}" }}')
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    (problem,) = caught.value.problems
    assert problem.startswith(f"{path}: components.inner_controller.parameters.tuning, "
                              "components.inner_controller.parameters.tuning_file: ")
    assert "the tuning would be ignored" in problem


def test_both_by_set_are_refused(fmu_dir):
    with pytest.raises(ScenarioError) as caught:
        load_scenario(DEMO, ["inner_controller.tuning=nonlinear",
                             f"inner_controller.tuning_file={INNER_TUNED}"])
    (problem,) = caught.value.problems
    assert "--set inner_controller.tuning, --set inner_controller.tuning_file: " in problem


@pytest.mark.slow
def test_set_tuning_on_the_demo_runs_that_tuning(fmu_dir):
    """The demo with ``--set <controller>.tuning=gimbal`` is the thesis-tuning scenario's run
    (the same loop with those tables), not the demo's own: before the fix the tuning was
    ignored and the run was the demo's (3.06 mrad inner instead of 12.10)."""
    both = ["inner_controller.tuning=gimbal", "outer_controller.tuning=gimbal"]
    set_on_demo = evaluate(run(load_scenario(DEMO, both)))["max_mrms"]
    thesis = evaluate(run(load_scenario(THESIS_TUNING)))["max_mrms"]
    demo = evaluate(run(load_scenario(DEMO)))["max_mrms"]
    for gimbal in ("inner", "outer"):
        assert set_on_demo[gimbal] == pytest.approx(thesis[gimbal], rel=1e-12)
    assert abs(set_on_demo["inner"] - demo["inner"]) > 1e-3  # rad: 12.1 against 3.1 mrad
