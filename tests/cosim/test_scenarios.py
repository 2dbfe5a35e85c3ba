"""Scenario files: the shipped ones load, the generated ones are current, and bad input
gets one clear message per problem, all at once, with file and key."""

from __future__ import annotations

from pathlib import Path

import pytest

from cli.main import main
from cosim import thesis
from cosim.scenario import ScenarioError, load_scenario, parse_override

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted((ROOT / "scenarios").rglob("*.toml"))

GOOD = '''
[scenario]
stop_time = 0.1
step = 0.01
connections = [
    "setpoint.inner -> controller.setpoint",
    "plant.position -> controller.position",
    "controller.voltage -> plant.voltage",
]
criteria = ["max_mrms.inner < 1.0"]

[components.setpoint]
fmu = "FlareSetpoint"

[components.controller]
fmu = "InnerLinearController"
parameters = { gain = 20.0 }

[components.plant]
fmu = "InnerLinearPlant"

[gimbals.inner]
setpoint = "setpoint.inner"
position = "plant.position"
'''


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def problems_of(path, overrides=None):
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides)
    return info.value.problems


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(ROOT)))
def test_shipped_scenarios_load(fmu_dir, path):
    """Each loads as it runs: a hardware-only one (scenarios/acceptance/link_dropout.toml)
    with --hardware (loop://: loading opens no port), the others without."""
    import tomllib

    from cosim.events import needs_hardware

    hardware = "loop://" if needs_hardware(tomllib.loads(path.read_text())) else None
    scenario = load_scenario(path, hardware=hardware)
    assert scenario.steps > 0


def test_thesis_scenarios_are_generated_and_current():
    """scenarios/thesis/ is the generator's output, one file per thesis experiment."""
    files = {p.name: p.read_text() for p in (ROOT / "scenarios" / "thesis").glob("*.toml")}
    assert files == thesis.all_scenarios()
    assert len(files) == 18


def test_good_scenario_loads(fmu_dir, tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    assert list(s.components) == ["setpoint", "controller", "plant"]
    assert s.components["controller"].feedthrough and not s.components["plant"].feedthrough
    assert s.steps == 10


@pytest.mark.parametrize(("edit", "expected"), [
    (("plant.position -> controller.position", "plant.positon -> controller.position"),
     "plant has no variable 'positon'; did you mean 'position'?"),
    (('fmu = "InnerLinearPlant"', 'fmu = "InnerQuadraticPlant"'),
     "components.plant.fmu: FMU 'InnerQuadraticPlant' not found"),
    (("gain = 20.0", 'gain = "twenty"'),
     "components.controller.parameters.gain: expected a Real value, got 'twenty'"),
    (("controller.voltage -> plant.voltage", "controller.voltage -> plant.position"),
     "plant.position is an output; the target of a connection must be an input"),
    (("stop_time = 0.1", "stop_time = 0.105"), "is not an integer number of steps"),
    (("step = 0.01\n", "step = 0.01\nspeed = 3\n"), "scenario.speed: unknown key"),
    (('criteria = ["max_mrms.inner < 1.0"]', 'criteria = ["max_mrms.middle < 1.0"]'),
     "unknown gimbal 'middle'"),
    (('criteria = ["max_mrms.inner < 1.0"]', 'criteria = ["max_mrms.inner about 1.0"]'),
     "is not '<metric> <op> <number>'"),
    (('fmu = "InnerLinearController"', 'fmu = "InnerLinearController"\nstep = 0.015'),
     "components.controller.step: 0.015 s is not an integer multiple"),
    (('parameters = { gain = 20.0 }', 'parameters = { voltage = 1.0 }'),
     "components.controller.parameters.voltage: is an output, not a parameter"),
])
def test_each_bad_input_gets_a_clear_message(fmu_dir, tmp_path, edit, expected):
    old, new = edit
    assert old in GOOD
    problems = problems_of(write(tmp_path, GOOD.replace(old, new, 1)))
    assert any(expected in p for p in problems), problems
    assert all(p.startswith(str(tmp_path / "s.toml") + ": ") for p in problems)


def test_connection_between_two_outputs_and_unconnected_input(fmu_dir, tmp_path):
    text = GOOD.replace('"controller.voltage -> plant.voltage",',
                        '"controller.voltage -> setpoint.inner",')
    problems = problems_of(write(tmp_path, text))
    assert any("setpoint.inner is an output; the target of a connection must be an input" in p
               for p in problems)
    assert any("input 'voltage' is not connected" in p for p in problems)


def test_every_problem_is_reported_at_once(fmu_dir, tmp_path):
    text = (GOOD.replace("plant.position ->", "plant.positon ->")
            .replace("gain = 20.0", 'gain = "x"')
            .replace("stop_time = 0.1", "stop_time = 0.105"))
    assert len(problems_of(write(tmp_path, text))) >= 3


def test_input_connected_twice(fmu_dir, tmp_path):
    text = GOOD.replace('"controller.voltage -> plant.voltage",',
                        '"controller.voltage -> plant.voltage",\n'
                        '    "controller.voltage -> plant.voltage",')
    assert any("already connected" in p for p in problems_of(write(tmp_path, text)))


def test_fmu_path_resolves_relative_to_the_scenario(fmu_dir, tmp_path):
    (tmp_path / "sub").mkdir()
    target = tmp_path / "sub" / "p.fmu"
    target.write_bytes((fmu_dir / "InnerLinearPlant.fmu").read_bytes())
    s = load_scenario(write(tmp_path, GOOD.replace('fmu = "InnerLinearPlant"',
                                                   'fmu = "sub/p.fmu"')))
    assert s.components["plant"].fmu == target.resolve()


def test_set_overrides_parameters_and_reports_bad_ones(fmu_dir, tmp_path):
    path = write(tmp_path, GOOD)
    s = load_scenario(path, ["controller.gain=7", "plant.initial_position=4.9"])
    assert s.components["controller"].parameters["gain"] == 7
    assert s.components["plant"].parameters["initial_position"] == 4.9
    problems = problems_of(path, ["controller.gian=7", "nobody.x=1", "plant.position=1"])
    assert any("--set controller.gian: InnerLinearController has no variable 'gian'" in p
               for p in problems)
    assert any("--set nobody: unknown component" in p for p in problems)
    assert any("--set plant.position: is an output" in p for p in problems)


def test_parse_override_values():
    assert parse_override("a.b=1.5") == ("a", "b", 1.5)
    assert parse_override("a.b=true") == ("a", "b", True)
    assert parse_override("a.b=file.toml") == ("a", "b", "file.toml")
    with pytest.raises(ValueError, match=r"component\.variable=value"):
        parse_override("ab=1")


def test_not_a_file_and_not_toml(tmp_path):
    assert "no such scenario file" in problems_of(tmp_path / "none.toml")[0]
    assert "not valid TOML" in problems_of(write(tmp_path, "[scenario\n"))[0]


def test_cli_bad_input_exits_2_without_traceback(fmu_dir, tmp_path, capsys):
    path = write(tmp_path, GOOD.replace("plant.position ->", "plant.positon ->"))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'position'?" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_the_documented_complete_example_loads_and_runs(fmu_dir, tmp_path):
    """docs/scenarios.md's complete example is a working scenario."""
    from cosim.master import run

    doc = (ROOT / "docs" / "scenarios.md").read_text()
    block = doc.split("## Complete example", 1)[1].split("```toml", 1)[1].split("```", 1)[0]
    path = write(tmp_path, block)
    scenario = load_scenario(path)
    assert scenario.hardware == {"inner_plant": "inner"}
    assert set(scenario.log) == {"voltage", "position", "rate", "current"}
    assert run(scenario).completed
