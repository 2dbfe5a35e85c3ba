"""What the rig's test automation reports: the criterion forms' values against numpy on
results.csv, MF4 and MAT recordings read back bit for bit, JUnit XML of gimbal run, gimbal
test and gimbal sweep, gimbal test's summary and exit codes, bad input (exit 2, one
message), and the generated reference of docs/scenarios.md."""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cli.main import main
from cosim.criteria import CRITERION_FORMS, parse_criterion
from cosim.criterion_values import criterion_value, device_events_seen, expected_stop
from cosim.master import RunResult, run
from cosim.report import evaluate
from cosim.runlog import LogRecord
from cosim.scenario import load_scenario
from measures.accuracy import ACCURACY_GOAL, moving_rms
from tests.support.scenarios import LOOP, fault, write

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "scenarios" / "flare_final_mil.toml"
ACCEPTANCE = ROOT / "scenarios" / "acceptance"


def read_results(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


# -- criteria ------------------------------------------------------------------------------

def test_bounds_and_windows_are_the_recorded_columns_extremes(fmu_dir, tmp_path):
    result = run(load_scenario(write(tmp_path)))
    t, x, v = (result.column(c) for c in ("time", "inner_plant.position",
                                          "inner_controller.voltage"))
    window = (t >= 0.5) & (t <= 1.0 + 1e-12)
    for text, want in (("max(inner_plant.position) < 9", x.max()),
                       ("min(inner_plant.position) > 0", x.min()),
                       ("max_abs(inner_controller.voltage) < 30", np.abs(v).max()),
                       ("max_abs(inner_controller.voltage, 0.5:1.0) < 30",
                        np.abs(v[window]).max()),
                       ("max(inner_plant.position, 0.5:1.0) < 9", x[window].max())):
        c = parse_criterion(text, {"inner"})
        assert criterion_value(c, {}, result, 50) == want, text


def recovery_reference(t, e, end, goal=ACCURACY_GOAL, window=50):
    """Walk back from the end of the run while the mRMS is below the goal."""
    mrms = moving_rms(e, window)
    k = len(mrms)
    while k > 0 and mrms[k - 1] < goal:
        k -= 1
    if k == len(mrms):
        return None
    k = max(k, int(np.argmax(t >= end - 1e-12)))
    return t[k] - end


def test_recovery_is_the_time_from_the_last_faults_end_to_a_lasting_mrms_below_the_goal(
        fmu_dir, tmp_path):
    """The demo's outer loop with an offset of 4 mrad on its measured position over
    [0.5, 0.8): the mRMS rises above the goal and comes back below it; the value is checked
    against a reference computed here. With the fault to the end there is no value."""
    text = LOOP.replace("inner", "outer").replace("Inner", "Outer").replace("4.805", "2.08")
    text = text.replace('criteria = ["max_mrms.outer < 1.0"]', 'criteria = ["recovery.outer < 1"]')
    connection = "outer_plant.position -> outer_controller.position"
    result = run(load_scenario(write(tmp_path, fault(connection, kind="offset", value=4e-3,
                                                      duration=0.3), text)))
    assert result.completed, result.error
    t = result.column("time")[1:]
    e = (result.column("setpoint.outer") - result.column("outer_plant.position"))[1:]
    assert moving_rms(e, 50).max() > ACCURACY_GOAL
    value = criterion_value(result.scenario.criteria[0], {}, result, 50)
    assert value is not None and 0.1 < value < 1.0
    assert value == pytest.approx(recovery_reference(t, e, 0.8), abs=1e-12)
    lasting = replace(result, faults=[replace(result.faults[0], end=None)])
    assert criterion_value(result.scenario.criteria[0], {}, lasting, 50) is None


def fake_hardware_run(scenario, log_texts, error=None, failed_at=1.15):
    """A RunResult of ``scenario`` (without its gimbals: no columns) with the hardware FMU's
    log ``log_texts`` and, when given, a failure of the hardware FMU."""
    result = RunResult(replace(scenario, gimbals={}), ["time"], np.zeros((3, 1)), 0.1)
    result.log = [LogRecord("hardware", text) for text in log_texts]
    if error is not None:
        result.error, result.failed_component, result.failed_at = error, "hardware", failed_at
    return result


def test_device_events_are_read_from_the_hardware_fmus_log_and_error(fmu_dir):
    scenario = load_scenario(ACCEPTANCE / "link_dropout.toml", hardware="loop://")
    error = ("hardware: step at t = 1.15 s failed (error) — GimbalHardware: step failed: "
             "LinkError: device fault WATCHDOG (WATCHDOG at device time 3.4 s): drives off")
    stopped = fake_hardware_run(scenario, ["GimbalHardware: device event LIMIT_SWITCH inner at "
                                           "device time 1.000 s"], error)
    assert device_events_seen(stopped) == {"watchdog", "limit_switch"}
    assert expected_stop(stopped)
    metrics = evaluate(stopped)
    assert metrics["passed"] and metrics["stop_expected"]
    assert metrics["criteria"][0]["value"] == 1.0
    # the same fault in the set-up (the move to the start) is no expected stop
    early = fake_hardware_run(scenario, [], error.replace("step at t = 1.15 s", "init"), None)
    assert not expected_stop(early) and not evaluate(early)["passed"]
    # another device fault stops the run unexpectedly
    other = fake_hardware_run(scenario, [], error.replace("WATCHDOG", "OVERCURRENT"))
    assert not expected_stop(other) and not evaluate(other)["passed"]
    negated = replace(stopped.scenario,
                      criteria=[parse_criterion('not event("limit_switch")', set())])
    assert not evaluate(replace(stopped, scenario=negated, error=None,
                                failed_component=None))["passed"]
    assert evaluate(replace(stopped, scenario=negated, log=[], error=None,
                            failed_component=None))["passed"]


# -- recordings ------------------------------------------------------------------------------

def test_mf4_and_mat_read_back_equal_to_results_csv_bit_for_bit(fmu_dir, tmp_path):
    from asammdf import MDF
    from scipy.io import loadmat

    out = tmp_path / "out"
    assert main(["run", str(DEMO), "--out", str(out), "--format", "mf4",
                 "--format", "mat"]) == 0
    header, rows = read_results(out / "results.csv")
    scenario = load_scenario(DEMO)
    info = {f"{c}.{v}": scenario.components[c].variables[v] for c, v in scenario.record}
    mdf = MDF(out / "results.mf4")
    assert mdf.version == "4.10"
    assert set(mdf.channels_db) == set(header)
    for k, name in enumerate(header[1:], 1):
        signal = mdf.get(name)
        assert signal.samples.dtype == np.float64
        assert signal.samples.tobytes() == rows[:, k].tobytes(), name
        assert signal.timestamps.tobytes() == rows[:, 0].tobytes()
        assert signal.unit == (info[name].unit or "")
        assert signal.comment == info[name].description and signal.comment
    mdf.close()
    mat = loadmat(out / "results.mat")
    names = mat["names"][0, 0]
    units = mat["units"][0, 0]
    assert len(names.dtype.names) == len(header)
    for field in names.dtype.names:
        column = str(names[field][0])
        k = header.index(column)
        assert mat[field].shape == (len(rows), 1)
        assert mat[field][:, 0].tobytes() == rows[:, k].tobytes(), column
        assert str(units[field][0]) == ("s" if column == "time" else info[column].unit)
        assert field[0].isalpha() and field.replace("_", "").isalnum() and len(field) <= 63


def test_matlab_names_are_valid_and_distinct():
    from cosim.recording_formats import matlab_names

    names = matlab_names(["time", "a.b", "a_b", "end", "9x.y", "x" * 80, "x" * 80 + "y"])
    assert names[:5] == ["time", "a_b", "a_b_2", "end_", "v_9x_y"]
    assert len(set(names)) == len(names) and all(len(n) <= 63 for n in names)


# -- JUnit, gimbal test ------------------------------------------------------------------------

def test_run_junit_has_one_testcase_per_criterion_and_failures_with_value_and_bound(
        fmu_dir, tmp_path):
    text = LOOP.replace('criteria = ["max_mrms.inner < 1.0"]',
                        'criteria = ["max_mrms.inner < 1.0", "max(inner_plant.position) < 4.9"]')
    path = write(tmp_path, text=text)
    report = tmp_path / "r.xml"
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--junit", str(report)]) == 1
    suites = ET.parse(report).getroot()
    assert suites.tag == "testsuites" and len(suites) == 1
    suite = suites[0]
    assert suite.get("name") == "loop" and suite.get("tests") == "2"
    assert suite.get("failures") == "1"
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == ["max_mrms.inner < 1.0",
                                              "max(inner_plant.position) < 4.9"]
    assert cases[0].find("failure") is None
    _, rows = read_results(tmp_path / "out" / "results.csv")
    message = cases[1].find("failure").get("message")
    assert message == f"value {rows[:, 2].max():.6g}, bound < 4.9"


@pytest.mark.parametrize(("args", "expected"), [
    (["--format", "xlsx"], "argument --format: invalid choice: 'xlsx'"),
    (["--junit", "nowhere/r.xml"], "--junit nowhere/r.xml: the directory nowhere does not "
                                   "exist (expected the path of a file in an existing "
                                   "directory or in the output directory)"),
    (["--junit", "."], "--junit .: is a directory"),
])
def test_bad_report_options_exit_2_with_one_message(fmu_dir, tmp_path, capsys, monkeypatch,
                                                    args, expected):
    monkeypatch.chdir(tmp_path)
    for command in (["run", str(DEMO), "--out", "out"], ["test", str(DEMO), "--out", "out"]):
        with pytest.raises(SystemExit) if args[0] == "--format" else _nothing() as exit_info:
            code = main([*command, *args])
        code = exit_info.value.code if args[0] == "--format" else code
        assert code == 2
        err = capsys.readouterr().err
        assert expected in err and "Traceback" not in err
        assert len([line for line in err.splitlines() if "error:" in line]) == 1
        assert not (tmp_path / "out").exists()


def test_junit_into_the_output_directory_the_command_creates(fmu_dir, tmp_path, monkeypatch):
    """From a fresh directory: `gimbal test PATH --junit out/a.xml` and `gimbal run ...
    --junit out/r.xml` write into out/, which the command creates (the default --out)."""
    path = write(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(["test", str(path), "--junit", "out/a.xml"]) == 0
    assert (tmp_path / "out" / "loop" / "results.csv").is_file()
    assert [s.get("name") for s in ET.parse(tmp_path / "out" / "a.xml").getroot()] == ["loop"]
    (tmp_path / "out" / "a.xml").unlink()
    assert main(["run", str(path), "--junit", "out/sub/r.xml", "--out", "out/sub/run"]) == 0
    assert ET.parse(tmp_path / "out" / "sub" / "r.xml").getroot()[0].get("name") == "loop"


class _nothing:  # noqa: N801 - a context manager that catches nothing
    value = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def suite_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "suite"
    folder.mkdir()
    write(folder, name="a_pass.toml")
    write(folder, text=LOOP.replace('name = "loop"', 'name = "failing"').replace(
        'criteria = ["max_mrms.inner < 1.0"]', 'criteria = ["max_mrms.inner < 1e-4"]'),
        name="b_fail.toml")
    (folder / "sub").mkdir()
    text = LOOP.replace('name = "loop"', 'name = "device"').replace(
        'criteria = ["max_mrms.inner < 1.0"]', "criteria = ['event(\"watchdog\")']") \
        + '\n[hardware]\ninner_plant = "inner"\n'
    write(folder / "sub", '[[events]]\nat = 0.5\nfault = { kind = "link_dropout", '
                          'duration = 0.15 }\n', text, name="c_hw.toml")
    return folder


def test_gimbal_test_runs_every_scenario_goes_on_past_a_failure_and_reports(fmu_dir,
                                                                           tmp_path, capsys):
    folder = suite_folder(tmp_path)
    report = tmp_path / "t.xml"
    code = main(["test", str(folder), str(folder / "a_pass.toml"), "--out",
                 str(tmp_path / "out"), "--junit", str(report)])
    assert code == 1
    out = capsys.readouterr().out
    table = out.split("summary", 1)[1].splitlines()[1:]
    assert table[0].split()[:4] == ["scenario", "verdict", "criteria", "why"]
    assert [line.split()[:2] for line in table[1:4]] == [["loop", "PASS"], ["failing", "FAIL"],
                                                         ["device", "SKIP"]]
    assert "max_mrms.inner < 1e-4 (value" in table[2]
    assert "needs --hardware (events[0].fault: link_dropout acts on the hardware link)" \
        in table[3]
    assert (tmp_path / "out" / "loop" / "results.csv").is_file()
    assert (tmp_path / "out" / "failing" / "metrics.json").is_file()
    assert not (tmp_path / "out" / "device").exists()
    suites = ET.parse(report).getroot()
    assert [s.get("name") for s in suites] == ["loop", "failing", "device"]
    assert [(s.get("tests"), s.get("failures"), s.get("skipped")) for s in suites] == [
        ("1", "0", "0"), ("1", "1", "0"), ("1", "0", "1")]
    assert suites.get("failures") == "1"
    # only the passing and the skipped one: exit 0
    assert main(["test", str(folder / "a_pass.toml"), str(folder / "sub"), "--out",
                 str(tmp_path / "out2")]) == 0


def test_gimbal_test_checks_every_file_first_and_runs_nothing_on_bad_input(fmu_dir,
                                                                          tmp_path, capsys):
    folder = suite_folder(tmp_path)
    write(folder, fault("inner_plant.rate -> inner_controller.position", kind="stuck"),
          name="d_bad.toml")
    (folder / "sub" / "c_hw.toml").write_text(
        (folder / "sub" / "c_hw.toml").read_text().replace("duration = 0.15", "duration = -1"))
    code = main(["test", str(folder), "--out", str(tmp_path / "out")])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("gimbal: error: 2 problem(s) in the scenarios:")
    assert f"{folder / 'd_bad.toml'}: events[0].fault.connection: no connection" in err
    assert f"{folder / 'sub' / 'c_hw.toml'}: events[0].fault.duration: expected a positive " \
        "number" in err
    assert not (tmp_path / "out").exists()
    assert main(["test", str(tmp_path / "none"), "--out", str(tmp_path / "out")]) == 2
    # --set applies to every scenario: a component one of them lacks is bad input
    assert main(["test", str(folder / "a_pass.toml"), str(folder / "b_fail.toml"), "--set",
                 "inner_controller.kQ=1", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("--set inner_controller.kQ: InnerFinalController has no variable") == 2


@pytest.mark.slow
def test_the_acceptance_suite_model_in_the_loop(fmu_dir, tmp_path, capsys):
    """gimbal test scenarios/acceptance --junit: one testsuite per scenario; the link
    dropout is skipped without --hardware; the noise, the kP step and the encoder freeze
    pass, exit code 0. In the freeze the final controller's stale-measurement guard keeps
    the gimbal off its end stop (without it the gimbal ran into the stop 0.2 s into the
    freeze) and, holding the mean fresh error, within the goal: recovery.inner is 0 s
    (holding the last fresh error, a peak of the limit cycle, it was 0.56 s)."""
    report = tmp_path / "a.xml"
    code = main(["test", str(ACCEPTANCE), "--out", str(tmp_path / "out"), "--junit",
                 str(report)])
    suites = {s.get("name"): s for s in ET.parse(report).getroot()}
    assert sorted(suites) == ["acceptance_encoder_freeze", "acceptance_link_dropout",
                              "acceptance_outer_kp_step", "acceptance_position_noise"]
    assert suites["acceptance_link_dropout"].get("skipped") == "1"
    for name, tests in (("acceptance_outer_kp_step", "2"), ("acceptance_position_noise", "2"),
                        ("acceptance_encoder_freeze", "3")):
        assert suites[name].get("failures") == "0" and suites[name].get("tests") == tests
    freeze = {c.get("name"): c for c in suites["acceptance_encoder_freeze"].findall("testcase")}
    assert set(freeze) == {"max_mrms.outer < 2.0e-3", "max(inner_plant.position) < 5.135",
                           "recovery.inner < 0.5"}
    metrics = json.loads((tmp_path / "out" / "acceptance_encoder_freeze" / "metrics.json")
                         .read_text())
    assert metrics["max_mrms"]["inner"] < 2.0e-3  # the goal held through the freeze
    assert code == 0


@pytest.mark.slow
def test_sweep_junit_has_one_testcase_per_run(fmu_dir, tmp_path):
    report = tmp_path / "s.xml"
    code = main(["sweep", str(write(tmp_path)), "--out", str(tmp_path / "out"), "--vary",
                 "inner_controller.kP=20,52,4000", "--workers", "1", "--junit", str(report)])
    suites = ET.parse(report).getroot()
    cases = suites[0].findall("testcase")
    assert len(cases) == 3
    assert [c.get("name") for c in cases] == [
        "run 0 (inner_controller.kP=20)", "run 1 (inner_controller.kP=52)",
        "run 2 (inner_controller.kP=4000)"]
    failed = [c for c in cases if c.find("failure") is not None or c.find("error") is not None]
    with (tmp_path / "out" / "sweep.csv").open() as f:
        passed = [r["passed"] for r in csv.DictReader(f)]
    assert len(failed) == passed.count("false")
    assert code == (0 if not failed else 1)


# -- docs ------------------------------------------------------------------------------------

def test_the_reference_tables_of_docs_scenarios_are_generated_and_current():
    from cli.docs import SCENARIOS_PAGE, with_scenario_forms

    page = SCENARIOS_PAGE.read_text(encoding="utf-8")
    assert with_scenario_forms(page) == page, "run gimbal docs"


def test_every_declared_example_loads(fmu_dir, tmp_path):
    """The examples of the declarations (the docs' tables) are accepted by the loader, on
    the demo (with --hardware, for link_dropout and event("NAME")): each event key's in an
    event of its own, each fault kind's, every criterion form's."""
    from cosim.events import EVENT_KEYS
    from cosim.signal_faults import FAULT_KINDS

    text = DEMO.read_text().replace("../controllers", str(ROOT / "controllers"))
    criteria = ", ".join(f"'{f.example}'" for f in CRITERION_FORMS)
    text = text.replace('criteria = ["max_mrms.outer < 2.0e-3", "max_mrms.inner < 2.0e-3"]',
                        f"criteria = [{criteria}]")
    assert criteria in text
    events = []
    for key in EVENT_KEYS.values():
        lines = [key.example, "log = 'x'" if key.role != "action" else ""]
        if key.name == "for":
            lines.append('when = "inner_plant.position > 5.0"')
        elif key.role != "trigger":
            lines.append("at = 1.0")
        events.append("[[events]]\n" + "\n".join(line for line in lines if line) + "\n")
    events += [f"[[events]]\nat = 1.0\nfault = {k.example}\n" for k in FAULT_KINDS.values()]
    path = tmp_path / "examples.toml"
    path.write_text("".join(events) + text)
    scenario = load_scenario(path, hardware="loop://")
    assert len(scenario.events) == len(EVENT_KEYS) + len(FAULT_KINDS)
    assert len(scenario.criteria) == len(CRITERION_FORMS)
