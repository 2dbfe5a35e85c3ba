"""Bad input on the command line: exit code 2, one clear message saying what is wrong and
what is expected, no traceback, nothing written, and all of it before the long work. Also
a closed standard output (``| head -1``) and Ctrl-C during a run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support.cli import FLARE, ROOT, THESIS_TUNING, default_sigint, gimbal

PYTHON = sys.executable


def flare_copy(tmp_path: Path, **replace: str) -> Path:
    text = THESIS_TUNING.read_text()
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def listing(folder: Path) -> set[Path]:
    return set(folder.rglob("*"))


# -- output directories ----------------------------------------------------------------------

def test_run_out_a_regular_file_is_refused_before_running(fmu_dir, tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("keep me")
    code, out, err = gimbal(capsys, "run", FLARE, "--out", target)
    assert code == 2
    assert f"--out {target}: is a file, not a directory" in err
    assert "expected a directory" in err
    assert "running" not in out  # refused before the run
    assert target.read_text() == "keep me"


def test_run_out_under_a_file_is_refused(fmu_dir, tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    code, _, err = gimbal(capsys, "run", FLARE, "--out", target / "sub")
    assert code == 2 and "is a file, so the directory cannot be created" in err
    assert listing(tmp_path) == {target}


def test_run_out_unwritable_directory_is_refused(fmu_dir, tmp_path, capsys, monkeypatch):
    """An unwritable directory (os.access says so; root may write anywhere, hence the
    monkeypatch)."""
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr("cli.main.os.access",
                        lambda p, mode: False if Path(p) == locked else real_access(p, mode))
    code, out, err = gimbal(capsys, "run", FLARE, "--out", locked / "out")
    assert code == 2 and f"cannot be created: {locked} is not writable" in err
    assert "running" not in out
    assert listing(locked) == set()


@pytest.mark.parametrize("command", [["results"], ["docs"]])
def test_results_and_docs_out_a_regular_file(tmp_path, capsys, command):
    target = tmp_path / "file"
    target.write_text("keep me")
    code, out, err = gimbal(capsys, *command, "--out", target)
    assert code == 2 and "is a file, not a directory" in err
    assert out == "" and target.read_text() == "keep me"


# -- the scenario's values -------------------------------------------------------------------

def test_a_recording_that_does_not_fit_in_memory(fmu_dir, tmp_path, capsys):
    path = flare_copy(tmp_path, **{"stop_time = 2.5": "stop_time = 1e9"})
    code, _, err = gimbal(capsys, "run", path, "--out", tmp_path / "out")
    assert code == 2
    assert "scenario.stop_time: the recording of 1e+09 s at 0.01 s would be " \
           "100,000,000,001 rows x 11 columns = 8.0 TiB" in err
    assert "memory available; expected a shorter run" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("value", "expected"), [
    ("nan", "--set inner_plant.initial_position: expected a finite Real value, got nan"),
    ("inf", "--set inner_plant.initial_position: expected a finite Real value, got inf"),
    ("1e9", "--set inner_plant.initial_position: 1e+09 rad is outside the inner gimbal's "
            "travel [4.805, 5.135] rad (expected a position within it)"),
])
def test_initial_position_not_finite_or_outside_the_travel(fmu_dir, tmp_path, capsys, value,
                                                           expected):
    code, out, err = gimbal(capsys, "run", FLARE, "--out", tmp_path / "out",
                            "--set", f"inner_plant.initial_position={value}")
    assert code == 2
    assert expected in err
    assert err.count("initial_position") == 1  # once, not once per failed call
    assert "1 problem(s)" in err
    assert "running" not in out and not (tmp_path / "out").exists()


def test_a_tuning_that_does_not_exist(fmu_dir, tmp_path, capsys):
    code, _, err = gimbal(capsys, "run", FLARE, "--out", tmp_path / "out",
                          "--set", "inner_controller.tuning=best")
    assert code == 2
    assert "--set inner_controller.tuning: tuning 'best' does not exist for " \
           "InnerFinalController; expected one of linear, simplified, nonlinear, gimbal" in err
    assert not (tmp_path / "out").exists()


def test_a_tuning_in_the_file_that_does_not_exist(fmu_dir, tmp_path, capsys):
    path = flare_copy(tmp_path, **{'parameters = { tuning = "gimbal" }\n\n[components.outer':
                                   'parameters = { tuning = "rig" }\n\n[components.outer'})
    code, _, err = gimbal(capsys, "run", path, "--out", tmp_path / "out")
    assert code == 2
    assert "components.inner_controller.parameters.tuning: tuning 'rig' does not exist" in err


def test_a_missing_parameter_file(fmu_dir, tmp_path, capsys):
    missing = tmp_path / "none.toml"
    code, _, err = gimbal(capsys, "run", FLARE, "--out", tmp_path / "out",
                          "--set", f"inner_plant.parameter_file={missing}")
    assert code == 2
    assert f"--set inner_plant.parameter_file: {missing}: cannot read parameter file" in err
    assert "expected a parameter file of the inner gimbal" in err
    assert not (tmp_path / "out").exists()


def test_a_parameter_file_for_the_other_gimbal(fmu_dir, tmp_path, capsys):
    outer = ROOT / "models" / "data" / "outer.toml"
    code, _, err = gimbal(capsys, "run", FLARE, "--out", tmp_path / "out",
                          "--set", f"inner_plant.parameter_file={outer}")
    assert code == 2
    assert "parameter file is for axis 'outer', expected 'inner'" in err
    assert err.count("parameter file is for axis") == 1


def test_one_mistyped_fmu_name_is_one_problem(fmu_dir, tmp_path, capsys):
    """Every connection, record entry, gimbal and [hardware] line naming the component is
    not a problem of its own: the FMU name is."""
    path = flare_copy(tmp_path, **{'fmu = "InnerNonlinearPlant"': 'fmu = "InnerNonlinarPlant"'})
    code, _, err = gimbal(capsys, "run", path, "--out", tmp_path / "out")
    assert code == 2
    assert "1 problem(s) in the scenario" in err
    assert "components.inner_plant.fmu: FMU 'InnerNonlinarPlant' not found" in err


# -- hardware options ----------------------------------------------------------------------

def test_no_pace_without_hardware(fmu_dir, tmp_path, capsys):
    code, out, err = gimbal(capsys, "run", FLARE, "--out", tmp_path / "out", "--no-pace")
    assert code == 2 and "--no-pace applies only with --hardware URL" in err
    assert out == "" and not (tmp_path / "out").exists()


@pytest.mark.parametrize(("option", "value", "expected"), [
    ("--baudrate", "0", "expected a positive line speed in baud, got 0"),
    ("--baudrate", "fast", "expected a positive line speed in baud, got 'fast'"),
    ("--max-overruns", "-1", "expected a number of steps >= 0, got -1"),
])
def test_bad_numbers_are_usage_errors(tmp_path, capsys, option, value, expected):
    code, out, err = gimbal(capsys, "run", FLARE, "--out", tmp_path / "out", option, value)
    assert code == 2 and expected in err and option in err
    assert out == "" and not (tmp_path / "out").exists()


def test_baudrate_help_gives_the_link_default(capsys):
    from hardware.link_defaults import BAUDRATE

    code, out, _ = gimbal(capsys, "run", "--help")
    assert code == 0 and f"hardware FMU's, {BAUDRATE})" in " ".join(out.split())


def test_hardware_port_problem_is_refused_before_loading(fmu_dir, tmp_path, capsys,
                                                          monkeypatch):
    """The call to hardware.port_check.port_problem (monkeypatched: the module comes with
    the hardware branch)."""
    seen = []

    def problem(url):
        seen.append(url)
        return "no such device"

    monkeypatch.setattr("cli.run.port_problem", problem)
    code, out, err = gimbal(capsys, "run", FLARE, "--out", tmp_path / "out",
                            "--hardware", "/dev/ttyNOPE")
    assert code == 2 and seen == ["/dev/ttyNOPE"]
    assert "--hardware /dev/ttyNOPE: no such device (expected a serial device" in err
    assert out == "" and not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", ["missing", "file", "directory"])
def test_hardware_port_check_for_real(fmu_dir, tmp_path, capsys, kind):
    url = {"missing": tmp_path / "ttyNOPE", "file": FLARE, "directory": tmp_path}[kind]
    code, _, err = gimbal(capsys, "run", FLARE, "--out", tmp_path / "out", "--hardware", url)
    assert code == 2 and f"--hardware {url}: " in err
    assert not (tmp_path / "out").exists()


# -- gimbal docs --fmus ------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["missing", "empty"])
def test_docs_without_built_fmus_writes_nothing(tmp_path, capsys, kind):
    fmus = tmp_path / "fmus"
    if kind == "empty":
        fmus.mkdir()
    out = tmp_path / "docs"
    code, stdout, err = gimbal(capsys, "docs", "--out", out, "--fmus", fmus)
    assert code == 2
    expected = "does not exist" if kind == "missing" else "holds none of the catalog's FMUs"
    assert f"--fmus {fmus}: {expected}; expected the folder of the built FMUs" in err
    assert stdout == "" and not out.exists()


# -- the demo's summary --------------------------------------------------------------------

def test_the_summary_says_which_gimbals_the_criteria_cover(fmu_dir, tmp_path, capsys):
    """The thesis-tuning scenario judges the outer gimbal only (the demo judges both)."""
    code, out, _ = gimbal(capsys, "run", THESIS_TUNING, "--out", tmp_path / "out")
    assert code == 0
    assert "max mRMS inner:" in out and "mrad (no criterion)" in out
    assert "the criteria judge the outer gimbal; not the inner gimbal: PASS/FAIL says " \
           "nothing about it" in out


# -- a closed standard output ------------------------------------------------------------------

def _piped(command: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(["bash", "-c", f"{command} | head -1; exit ${{PIPESTATUS[0]}}"],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def test_analyze_into_head(tmp_path):
    done = _piped(f"{PYTHON} -m cli.main analyze --axis inner", tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("inner gimbal")
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr


def test_results_into_head_still_writes_its_files(tmp_path):
    out = tmp_path / "res"
    done = _piped(f"{PYTHON} -m cli.main results --out {out}", tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("simulating 18 closed loops")
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr
    assert {p.name for p in out.iterdir()} == {"results.md", "results.json",
                                               "results_inner.png", "results_outer.png"}


# -- Ctrl-C ------------------------------------------------------------------------------------

def test_ctrl_c_during_a_run_keeps_the_rows_and_blames_nobody(fmu_dir, tmp_path):
    """SIGINT to `gimbal run` on a 3000 s scenario (about a minute of stepping): exit code
    130, results.csv with the rows recorded so far and metrics.json with status
    'interrupted', no component blamed, no traceback."""
    path = flare_copy(tmp_path, **{"stop_time = 2.5": "stop_time = 3000.0"})
    out = tmp_path / "out"
    stdout, stderr = tmp_path / "stdout", tmp_path / "stderr"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with stdout.open("w") as so, stderr.open("w") as se:
        proc = subprocess.Popen([PYTHON, "-m", "cli.main", "run", str(path), "--out", str(out)],
                                cwd=ROOT, env=env, stdout=so, stderr=se,
                                # Ctrl-C's default even under a runner that ignores it (a
                                # child inherits an ignored SIGINT)
                                preexec_fn=default_sigint)
        try:
            deadline = time.monotonic() + 120
            while "running" not in stdout.read_text() and time.monotonic() < deadline:
                assert proc.poll() is None, stderr.read_text()
                time.sleep(0.2)
            time.sleep(6.0)  # let it instantiate the FMUs and step (generous on a busy box)
            assert proc.poll() is None, "the run ended before the interrupt"
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=300)
        finally:
            if proc.poll() is None:
                proc.kill()
    err = stderr.read_text()
    assert code == 130, err
    assert "Traceback" not in err
    assert "RUN STOPPED" in err and "interrupted by the user (Ctrl-C)" in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "interrupted" and metrics["passed"] is False
    assert metrics["failed_component"] is None
    assert metrics["steps_completed"] < metrics["steps_planned"] == 300_000
    rows = (out / "results.csv").read_text().splitlines()
    assert rows[0].startswith("time,")
    recorded = len(rows) - 1
    assert recorded == (metrics["steps_completed"] + 1 if recorded else 0)


def test_python_m_cli_main_reports_user_errors_too(tmp_path):
    """`python -m cli.main` (this file as __main__) exits 2 with the message, as `gimbal`."""
    target = tmp_path / "file"
    target.write_text("x")
    done = subprocess.run([PYTHON, "-m", "cli.main", "run", str(FLARE), "--out", str(target)],
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert "gimbal: error: --out" in done.stderr and "Traceback" not in done.stderr


# -- gimbal loop and gimbal calibrate ----------------------------------------------------------

@pytest.mark.parametrize("command", ["loop", "calibrate"])
def test_loop_and_calibrate_out_a_regular_file(tmp_path, capsys, command):
    target = tmp_path / "file"
    target.write_text("keep me")
    extra = ["--axis", "outer", FLARE] if command == "calibrate" else []
    code, _, err = gimbal(capsys, command, "--out", target, *extra)
    assert code == 2 and f"--out {target}: is a file, not a directory" in err
    assert target.read_text() == "keep me"


def test_loop_rig_relative_to_the_users_directory(tmp_path, capsys, monkeypatch):
    """A relative --rig is found where the user is, and a malformed one is refused (exit 2,
    every problem named) before any emulator starts."""
    (tmp_path / "rig.toml").write_text('[device]\nclock = "fast"\nperiod = -1\n')
    monkeypatch.chdir(tmp_path)
    code, _, err = gimbal(capsys, "loop", "--rig", "rig.toml", "--out", tmp_path / "out")
    assert code == 2
    assert "device.clock" in err and "device.period" in err and str(tmp_path) in err
    assert not (tmp_path / "out").exists()
    code, _, err = gimbal(capsys, "loop", "--rig", "missing.toml", "--out", tmp_path / "out")
    assert code == 2 and "--rig missing.toml: no such device settings file" in err


@pytest.mark.parametrize(("argv", "message"), [
    (["--tune-generations", "0"], "--tune-generations 0: expected at least 1"),
    (["--tune-rounds", "-1"], "--tune-rounds -1: expected 0 or more"),
])
def test_loop_refuses_a_bad_tuning_budget_before_the_work(tmp_path, capsys, argv, message):
    code, _, err = gimbal(capsys, "loop", "--out", tmp_path / "out", *argv)
    assert code == 2 and message in err
    assert not (tmp_path / "out").exists()
