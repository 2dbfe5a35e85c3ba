"""``gimbal calibrate`` refusing bad input end to end (cli/calibrate.py): exit code 2, a
message on stderr beginning ``gimbal: error: `` with one line per problem naming the file
(and the line where it applies) and what was expected, no traceback, and nothing written
into ``--out``. The reader itself is unit-tested in tests/calibration/test_calibration_data.py."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from calibration.data import MIN_SAMPLES, Run
from cli.main import main
from models.params import load_builtin
from tests.support.cli import PREFIX
from tests.support.runs import CENTRE, DT, SAMPLES, line_of, make_run, write

ROOT = Path(__file__).resolve().parents[2]


def edit(path: Path, line: int, change) -> Path:
    """Replace 1-based file line ``line`` of ``path`` by ``change(fields)`` (a list)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    lines[line - 1] = ",".join(change(lines[line - 1].split(",")))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def set_field(path: Path, line: int, column: int, text: str) -> Path:
    def change(fields):
        fields[column] = text
        return fields
    return edit(path, line, change)


TIME, VOLTAGE, POSITION, RATE, CURRENT = range(5)   # column order of write_run


def mentions_line(message: str, line: int) -> bool:
    return re.search(rf"\bline {line}\b", message) is not None


def refused(capsys, out: Path, *args: str) -> list[str]:
    """Run ``gimbal calibrate --out out *args``; check it refused the input the way a user
    error must, and return the problems (one per line of the message)."""
    code = main(["calibrate", "--out", str(out), "--no-plots", *args])
    captured = capsys.readouterr()
    err = captured.err
    assert code == 2, err
    assert "Traceback" not in err and "Traceback" not in captured.out
    assert captured.out == ""
    assert err.startswith(PREFIX), err
    assert not (out / "report.json").exists()
    assert not out.exists() or not any(out.iterdir()), sorted(out.iterdir())
    lines = err.rstrip("\n").split("\n")
    first = lines[0].removeprefix(PREFIX)
    if len(lines) == 1:
        return [first]
    # several problems: a heading, then one indented line each, and nothing else
    assert first.endswith(":"), err
    assert all(line.startswith("  ") and line.strip() for line in lines[1:]), err
    return [line.strip() for line in lines[1:]]


def only(problems: list[str]) -> str:
    assert len(problems) == 1, problems
    return problems[0]


@pytest.fixture
def out(tmp_path) -> Path:
    return tmp_path / "report"


@pytest.fixture
def good(tmp_path) -> Path:
    """A valid outer-gimbal run, to go with the bad one (two runs are needed to validate)."""
    return write(tmp_path / "good.csv", make_run("outer", peak=0.8, seed=1))


# -- refused files, one problem each ------------------------------------------------------


def test_missing_column(capsys, tmp_path, out, good):
    bad = write(tmp_path / "no_current.csv")
    lines = bad.read_text(encoding="utf-8").splitlines()
    bad.write_text("\n".join(line.rsplit(",", 1)[0] for line in lines) + "\n",
                   encoding="utf-8")
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(bad)))
    assert problem.startswith(f"{bad}: ")
    assert "missing column 'current'" in problem
    assert mentions_line(problem, 1)
    assert "'time'" not in problem.split("expected")[0]   # only the missing one is missing


def test_nan_value(capsys, tmp_path, out, good):
    bad = set_field(write(tmp_path / "nan.csv"), line_of(9), POSITION, "nan")
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(bad)))
    assert problem.startswith(f"{bad}: ")
    assert mentions_line(problem, line_of(9))
    assert "'position'" in problem and "finite" in problem


def test_non_monotonic_time(capsys, tmp_path, out, good):
    k = 15
    bad = set_field(write(tmp_path / "backwards.csv"), line_of(k), TIME,
                    repr((k - 1.5) * DT))       # before the previous row's time
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(bad)))
    assert problem.startswith(f"{bad}: ")
    assert mentions_line(problem, line_of(k))
    assert "'time'" in problem and "increasing" in problem


def test_non_uniform_time(capsys, tmp_path, out, good):
    k = 12
    bad = set_field(write(tmp_path / "jitter.csv"), line_of(k), TIME,
                    repr((k + 0.3) * DT))       # 30 % late, still increasing
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(bad)))
    assert problem.startswith(f"{bad}: ")
    assert mentions_line(problem, line_of(k))
    assert "'time'" in problem and "uniform" in problem
    assert "increasing" not in problem


def test_empty_file(capsys, tmp_path, out, good):
    bad = tmp_path / "empty.csv"
    bad.write_text("", encoding="utf-8")
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(bad)))
    assert problem.startswith(f"{bad}: ")
    assert "empty" in problem and "header" in problem


def test_header_only_file(capsys, tmp_path, out, good):
    bad = tmp_path / "header.csv"
    bad.write_text("time,voltage,position,rate,current\n", encoding="utf-8")
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(bad)))
    assert problem.startswith(f"{bad}: ")
    assert mentions_line(problem, 1) and "data rows" in problem


def test_too_few_rows(capsys, tmp_path, out, good):
    bad = write(tmp_path / "short.csv", make_run(samples=MIN_SAMPLES - 1))
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(bad)))
    assert problem.startswith(f"{bad}: ")
    assert f"{MIN_SAMPLES - 1} data rows" in problem and str(MIN_SAMPLES) in problem


def test_nonexistent_file(capsys, tmp_path, out, good):
    missing = tmp_path / "nowhere" / "run.csv"
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(missing)))
    assert problem.startswith(f"{missing}: ")
    assert "no such file" in problem


def test_same_file_twice(capsys, tmp_path, out, good):
    other = write(tmp_path / "other.csv", make_run(seed=2))
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(other), str(good)))
    assert problem.startswith(f"{good}: ")
    assert "given twice" in problem


def test_same_file_under_two_spellings(capsys, tmp_path, out, good):
    (tmp_path / "sub").mkdir()
    again = tmp_path / "sub" / ".." / "good.csv"
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(again)))
    assert problem.startswith(f"{again}: ")
    assert f"the same file as {good}" in problem


def test_different_sample_periods(capsys, tmp_path, out, good):
    slow = write(tmp_path / "50hz.csv", make_run(dt=2 * DT))
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(slow)))
    assert problem.startswith(f"{slow}: ")
    assert "sample period" in problem and str(good) in problem


# -- a single run and the validation runs -------------------------------------------------


def six_runs(tmp_path: Path) -> list[Path]:
    """Six valid runs (the fewest a calibration takes)."""
    return [write(tmp_path / f"run{k}.csv", make_run(peak=0.3 + 0.1 * k, seed=30 + k))
            for k in range(6)]


def test_single_run(capsys, out, good):
    problems = refused(capsys, out, "--axis", "outer", str(good))
    assert any("1 usable run" in p and "at least 6" in p for p in problems), problems
    assert any("single run" in p and "at least two" in p for p in problems), problems


def test_five_runs(capsys, tmp_path, out):
    problem = only(refused(capsys, out, "--axis", "outer", *map(str, six_runs(tmp_path)[:5])))
    assert "5 usable runs" in problem and "at least 6 step tests" in problem


def test_validate_a_file_not_among_the_runs(capsys, tmp_path, out):
    runs = six_runs(tmp_path)
    stranger = write(tmp_path / "stranger.csv", make_run(seed=3))   # exists, not a run
    problem = only(refused(capsys, out, "--axis", "outer", "--validate", str(stranger),
                           *map(str, runs)))
    assert problem.startswith(f"{stranger}: ")
    assert "not among the runs" in problem
    assert all(str(r) in problem for r in runs)        # what was expected


def test_validate_every_run(capsys, tmp_path, out):
    runs = list(map(str, six_runs(tmp_path)))
    problem = only(refused(capsys, out, "--axis", "outer",
                           *(a for r in runs for a in ("--validate", r)), *runs))
    assert "all 6 runs named for validation" in problem


def test_runs_that_do_not_start_at_rest_are_left_out(capsys, tmp_path, out):
    runs = six_runs(tmp_path)
    moving = make_run(seed=40)
    rate = moving.rate.copy()
    rate[0] = 0.05  # rad/s at the first sample
    runs[2] = write(runs[2], Run("unused", moving.time, moving.voltage, moving.position, rate,
                                 moving.current))
    problem = only(refused(capsys, out, "--axis", "outer", *map(str, runs)))
    assert "5 usable runs (1 left out: not at rest at the start)" in problem


def test_runs_that_barely_move(capsys, tmp_path, out):
    still = []
    for k in range(6):
        run = make_run(seed=50 + k)
        still.append(write(tmp_path / f"still{k}.csv", Run(
            "unused", run.time, run.voltage, np.full(run.samples, CENTRE["outer"]),
            np.zeros(run.samples), run.current)))
    problem = only(refused(capsys, out, "--axis", "outer", *map(str, still)))
    assert "moves in 0 of the 6 runs" in problem and "break the gimbal away" in problem


def test_runs_that_move_one_way_only(capsys, tmp_path, out):
    up = []
    for k in range(6):
        run = make_run(seed=60 + k)
        ramp = CENTRE["outer"] + 0.001 * np.arange(run.samples)
        rate = np.where(np.arange(run.samples) == 0, 0.0, 0.1)
        up.append(write(tmp_path / f"up{k}.csv", Run("unused", run.time, np.abs(run.voltage),
                                                     ramp, rate, run.current)))
    problem = only(refused(capsys, out, "--axis", "outer", *map(str, up)))
    assert "moves the outer gimbal up only" in problem and "both signs" in problem


# -- travel of the gimbal -----------------------------------------------------------------


@pytest.mark.parametrize("side", ["upper", "lower"])
def test_run_beyond_the_travel(capsys, tmp_path, out, good, side):
    params = load_builtin("outer")
    lower, upper = params.value("travel.lower"), params.value("travel.upper")
    margin = params.value("sensors.limit_switch_margin")
    assert (lower, upper, margin) == (1.855, 2.08, 0.005)
    run = make_run("outer", seed=4)
    position = run.position.copy()
    if side == "upper":
        near, slightly, worst = upper + 0.8 * margin, upper + 2 * margin, upper + 0.1
    else:
        near, slightly, worst = lower - 0.8 * margin, lower - 2 * margin, lower - 0.1
    position[5], position[10], position[25] = slightly, worst, slightly
    bad = write(tmp_path / "stop.csv", Run("unused", run.time, run.voltage, position,
                                           run.rate, run.current))
    # a run that comes within the margin of the limit switch is fine
    position = make_run("outer", seed=5).position.copy()
    position[7] = near
    close = write(tmp_path / "close.csv", Run("unused", run.time, run.voltage, position,
                                              run.rate, run.current))
    problem = only(refused(capsys, out, "--axis", "outer", str(good), str(close), str(bad)))
    # the first sample outside, where to look first (issue 25), then the farthest
    assert problem.startswith(f"{bad}: line {line_of(5)}: position {slightly:.6g} rad ")
    assert f"3 samples are; the farthest, {worst:.6g} rad, at line {line_of(10)})" in problem
    assert not mentions_line(problem, line_of(25))
    assert "[1.855, 2.08]" in problem and "travel" in problem


@pytest.mark.parametrize("data_axis, axis", [("outer", "inner"), ("inner", "outer")])
def test_runs_of_the_other_gimbal(capsys, tmp_path, out, data_axis, axis):
    first = write(tmp_path / "a.csv", make_run(data_axis, peak=0.3, seed=6))
    second = write(tmp_path / "b.csv", make_run(data_axis, peak=0.6, seed=7))
    # both runs are fine for their own gimbal (which would go on to the calibration) ...
    params = load_builtin(data_axis)
    assert params.value("travel.lower") < CENTRE[data_axis] < params.value("travel.upper")
    # ... and refused for the other one, each at its sample farthest from that travel
    other = load_builtin(axis)
    travel = f"[{other.value('travel.lower'):g}, {other.value('travel.upper'):g}]"
    worst = line_of(0) if data_axis == "outer" else line_of(SAMPLES // 2)
    problems = refused(capsys, out, "--axis", axis, str(first), str(second))
    assert len(problems) == 2, problems
    for path, problem in zip((first, second), problems, strict=True):
        assert problem.startswith(f"{path}: ")
        assert mentions_line(problem, worst)
        assert travel in problem


# -- parameter file -----------------------------------------------------------------------


def test_parameters_of_the_other_axis(capsys, tmp_path, out, good):
    start = tmp_path / "start.toml"
    start.write_text((ROOT / "models" / "data" / "inner.toml").read_text(encoding="utf-8"),
                     encoding="utf-8")
    other = write(tmp_path / "other.csv", make_run(seed=2))
    problem = only(refused(capsys, out, "--axis", "outer", "--parameters", str(start),
                           str(good), str(other)))
    assert problem.startswith(f"{start}: ")
    assert "'inner'" in problem and "'outer'" in problem and "--axis" in problem


def test_parameters_file_missing(capsys, tmp_path, out, good):
    start = tmp_path / "absent.toml"
    other = write(tmp_path / "other.csv", make_run(seed=2))
    problem = only(refused(capsys, out, "--axis", "outer", "--parameters", str(start),
                           str(good), str(other)))
    assert problem.startswith(f"{start}: ")
    assert "cannot read" in problem


# -- everything at once -------------------------------------------------------------------


def test_every_bad_file_is_listed(capsys, tmp_path, out, good):
    nan = set_field(write(tmp_path / "nan.csv", make_run(seed=8)), line_of(3), CURRENT, "NaN")
    text = set_field(write(tmp_path / "text.csv", make_run(seed=9)), line_of(30), VOLTAGE,
                     "high")
    backwards = set_field(write(tmp_path / "backwards.csv", make_run(seed=10)), line_of(20),
                          TIME, repr(19 * DT))  # equal to the previous row's time
    empty = tmp_path / "empty.csv"
    empty.write_text("", encoding="utf-8")
    missing = tmp_path / "missing.csv"
    problems = refused(capsys, out, "--axis", "outer", "--quiet", str(nan), str(good),
                       str(text), str(backwards), str(empty), str(missing), str(good))
    expected = {nan: line_of(3), text: line_of(30), backwards: line_of(20), empty: None,
                missing: None, good: None}
    assert len(problems) == len(expected), problems
    for path, line in expected.items():
        (problem,) = [p for p in problems if p.startswith(f"{path}: ")]
        if line is not None:
            assert mentions_line(problem, line), problem
    assert "given twice" in next(p for p in problems if p.startswith(f"{good}: "))


def test_every_run_beyond_the_travel_is_listed(capsys, tmp_path, out, good):
    paths = []
    for i, k in enumerate((4, 33)):
        run = make_run("outer", seed=11 + i)
        position = run.position.copy()
        position[k] = 2.3
        paths.append(write(tmp_path / f"stop{i}.csv", Run("unused", run.time, run.voltage,
                                                          position, run.rate, run.current)))
    problems = refused(capsys, out, "--axis", "outer", str(paths[0]), str(good), str(paths[1]))
    assert len(problems) == 2, problems
    for path, k, problem in zip(paths, (4, 33), problems, strict=True):
        assert problem.startswith(f"{path}: ")
        assert mentions_line(problem, line_of(k))


def test_unreadable_and_out_of_travel_runs_are_listed_together(capsys, tmp_path, out, good):
    """A run beyond the travel is named in the same message as a file that does not read."""
    nan = set_field(write(tmp_path / "nan.csv", make_run(seed=21)), line_of(5), CURRENT, "NaN")
    run = make_run("outer", seed=22)
    position = run.position.copy()
    position[7] = 2.3
    stop = write(tmp_path / "stop.csv", Run("unused", run.time, run.voltage, position,
                                            run.rate, run.current))
    problems = refused(capsys, out, "--axis", "outer", str(good), str(nan), str(stop))
    assert len(problems) == 2, problems
    assert problems[0].startswith(f"{nan}: ") and mentions_line(problems[0], line_of(5))
    assert problems[1].startswith(f"{stop}: ") and mentions_line(problems[1], line_of(7))
    assert "--axis" in problems[1]
