"""Measured-data reader of the calibration (calibration/data.py): the CSV format of
docs/design.md, every refusal with file, line and column, and the estimation/validation split."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from calibration.data import (
    MIN_SAMPLES,
    REQUIRED_COLUMNS,
    DataError,
    Run,
    read_run,
    read_runs,
    split_runs,
    write_run,
)

DT = 0.01  # s, 100 Hz as in the thesis


def make_run(name: str = "run.csv", peak: float = 1.0, samples: int = 40, dt: float = DT,
             seed: int = 0, start: float = 0.0) -> Run:
    """A run with square-wave voltage of amplitude ``peak`` (V) and random measurements."""
    rng = np.random.default_rng(seed)
    k = np.arange(samples)
    return Run(name=name, time=start + k * dt,
               voltage=peak * np.where(k % 20 < 10, 1.0, -1.0),
               position=rng.normal(0.0, 0.3, samples), rate=rng.normal(0.0, 2.0, samples),
               current=rng.normal(0.0, 0.5, samples))


def good_lines(samples: int = 30) -> list[str]:
    """Header and ``samples`` valid rows, as text lines (line n of the file is index n-1)."""
    lines = [",".join(REQUIRED_COLUMNS)]
    for k in range(samples):
        lines.append(f"{k * DT!r},{0.5 * (-1) ** k},{0.001 * k},{0.1},{0.2}")
    return lines


def replace(lines: list[str], line: int, text: str) -> list[str]:
    """``lines`` with 1-based file line ``line`` replaced."""
    out = list(lines)
    out[line - 1] = text
    return out


def row(time: float, voltage="0.5", position="0.0", rate="0.1", current="0.2") -> str:
    return f"{time!r},{voltage},{position},{rate},{current}"


def write_text(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def mentions_line(message: str, line: int) -> bool:
    return re.search(rf"\bline {line}\b", message) is not None


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


# ------------------------------------------------------------------ reading good files


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(7)
    samples = 250
    time = 12.345 + np.arange(samples) * DT + rng.uniform(-1e-5, 1e-5, samples) * DT
    run = Run(name="ignored", time=time, voltage=rng.uniform(-3.0, 3.0, samples),
              position=rng.normal(0.0, 1.0, samples) * 10.0 ** rng.integers(-300, 300, samples),
              rate=rng.normal(0.0, 5.0, samples), current=rng.normal(0.0, 1e-9, samples))
    path = tmp_path / "measured.csv"
    write_run(path, run)
    back = read_run(path)
    assert back.name == str(path)
    for column in REQUIRED_COLUMNS:
        assert same_bits(getattr(back, column), getattr(run, column)), column
    assert path.read_text().splitlines()[0] == "time,voltage,position,rate,current"


def test_properties(tmp_path):
    run = make_run(peak=2.5, samples=50, start=3.0)
    run = Run(run.name, run.time, -run.voltage, run.position, run.rate, run.current)
    assert run.samples == 50
    assert run.dt == pytest.approx(DT, rel=1e-12)
    assert run.duration == pytest.approx(49 * DT, rel=1e-12)
    assert run.peak_voltage == 2.5  # max |voltage|, the sign does not matter
    assert run.time.dtype == np.float64


def test_run_refuses_columns_of_different_lengths():
    run = make_run(samples=30)
    with pytest.raises(ValueError, match="different lengths"):
        Run("x", run.time, run.voltage[:-1], run.position, run.rate, run.current)


def test_extra_columns_and_any_order(tmp_path):
    run = make_run(samples=30, seed=3)
    order = ["current", "label", "rate", "time", "position", "voltage", "temperature"]
    lines = [",".join(order)]
    for k in range(run.samples):
        fields = {column: repr(float(getattr(run, column)[k])) for column in REQUIRED_COLUMNS}
        fields["label"] = f"step {k}"          # not a number: ignored
        fields["temperature"] = "nan"          # not finite: ignored
        lines.append(",".join(fields[column] for column in order))
    back = read_run(write_text(tmp_path / "extra.csv", lines))
    for column in REQUIRED_COLUMNS:
        assert same_bits(getattr(back, column), getattr(run, column)), column


def test_trailing_blank_lines_spaces_and_bom_are_accepted(tmp_path):
    lines = good_lines(25)
    lines[0] = " time , voltage,position ,rate,current"
    path = tmp_path / "trailing.csv"
    path.write_text("\ufeff" + "\n".join(lines) + "\n\n\n  \n", encoding="utf-8")
    run = read_run(path)
    assert run.samples == 25
    assert run.rate[0] == 0.1


def test_minimum_number_of_samples_is_accepted(tmp_path):
    run = read_run(write_text(tmp_path / "short.csv", good_lines(MIN_SAMPLES)))
    assert run.samples == MIN_SAMPLES


# ------------------------------------------------------------------ refusals


BAD = {
    # case: (file lines or None for no file, expected line, expected fragments)
    "empty file": ([], None, ["empty"]),
    "blank lines only": (["", "", ""], None, ["empty"]),
    "header only": (good_lines(0), 1, ["header only"]),
    "missing columns": (["time,voltage,position", *[row(k * DT)[:-8] for k in range(30)]], 1,
                        ["'rate'", "'current'", "found 'time', 'voltage', 'position'"]),
    "duplicate column": ([",".join(REQUIRED_COLUMNS) + ",rate",
                          *[row(k * DT) + ",0.1" for k in range(30)]], 1,
                         ["duplicate column 'rate'"]),
    "too few fields": (replace(good_lines(), 5, "0.03,0.5,0.0,0.1"), 5,
                       ["4 fields, expected 5"]),
    "too many fields": (replace(good_lines(), 6, row(0.04) + ",9"), 6,
                        ["6 fields, expected 5"]),
    "blank line inside": (replace(good_lines(), 9, ""), 9, ["0 fields, expected 5"]),
    "not a number": (replace(good_lines(), 7, row(0.05, position="abc")), 7,
                     ["'position'", "'abc'", "not a number"]),
    "empty value": (replace(good_lines(), 11, row(0.09, voltage="")), 11,
                    ["'voltage'", "''", "not a number"]),
    "nan": (replace(good_lines(), 8, row(0.06, rate="nan")), 8, ["'rate'", "not finite"]),
    "infinite": (replace(good_lines(), 9, row(0.07, current="-inf")), 9,
                 ["'current'", "not finite"]),
    "time repeated": (replace(good_lines(), 10, row(0.07)), 10,
                      ["'time'", "strictly increasing"]),
    "time backwards": (replace(good_lines(), 20, row(0.0)), 20,
                       ["'time'", "strictly increasing"]),
    "time not uniform": (replace(good_lines(), 12, row(10.5 * DT)), 12,
                         ["step 0.015 s", "period 0.01 s", "1%"]),
    "time gap": (good_lines(30)[:16] + [row(t * DT) for t in range(16, 31)], 17,
                 ["step 0.02 s", "period 0.01 s"]),
    "too few samples": (good_lines(MIN_SAMPLES - 1), None,
                        [f"{MIN_SAMPLES - 1} data rows", f"at least {MIN_SAMPLES}"]),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_file_is_refused_with_file_line_and_column(tmp_path, case):
    lines, line, fragments = BAD[case]
    path = tmp_path / f"{case.replace(' ', '_')}.csv"
    path.write_text("\n".join(lines), encoding="utf-8")
    with pytest.raises(DataError) as caught:
        read_run(path)
    message = str(caught.value)
    assert str(path) in message
    if line is not None:
        assert mentions_line(message, line), message
    for fragment in fragments:
        assert fragment in message, message


def test_missing_file_and_directory_are_refused(tmp_path):
    missing = tmp_path / "nowhere.csv"
    with pytest.raises(DataError, match="no such file") as caught:
        read_run(missing)
    assert str(missing) in str(caught.value)
    with pytest.raises(DataError, match="cannot read") as caught:
        read_run(tmp_path)
    assert str(tmp_path) in str(caught.value)


def test_binary_file_is_refused(tmp_path):
    path = tmp_path / "binary.csv"
    path.write_bytes(b"\xff\xfe\x00\x81" * 10)
    with pytest.raises(DataError, match=re.escape("binary.csv: not a text file")):
        read_run(path)


def test_all_row_problems_of_a_file_are_listed(tmp_path):
    lines = replace(good_lines(), 4, row(0.02, voltage="x"))
    lines = replace(lines, 14, row(0.12, rate="inf"))
    with pytest.raises(DataError) as caught:
        read_run(write_text(tmp_path / "two.csv", lines))
    assert len(caught.value.problems) == 2
    assert mentions_line(caught.value.problems[0], 4)
    assert mentions_line(caught.value.problems[1], 14)


def test_many_row_problems_are_counted_not_all_listed(tmp_path):
    lines = good_lines(40)
    for line in range(2, 42):
        lines = replace(lines, line, row((line - 2) * DT, current="?"))
    with pytest.raises(DataError) as caught:
        read_run(write_text(tmp_path / "many.csv", lines))
    problems = caught.value.problems
    assert len(problems) == 11
    assert "30 more problems" in problems[-1]


# ------------------------------------------------------------------ several runs


def test_read_runs_keeps_order(tmp_path):
    paths = []
    for i, peak in enumerate([0.3, 2.0, 1.0]):
        paths.append(tmp_path / f"r{i}.csv")
        write_run(paths[-1], make_run(peak=peak, seed=i))
    runs = read_runs([str(p) for p in paths])
    assert [r.name for r in runs] == [str(p) for p in paths]
    assert [r.peak_voltage for r in runs] == [0.3, 2.0, 1.0]


def test_read_runs_reports_every_bad_file_at_once(tmp_path):
    good = tmp_path / "good.csv"
    write_run(good, make_run())
    first = write_text(tmp_path / "first.csv", replace(good_lines(), 7, row(0.05, rate="x")))
    second = write_text(tmp_path / "second.csv", replace(good_lines(), 15, row(0.0)))
    missing = tmp_path / "missing.csv"
    with pytest.raises(DataError) as caught:
        read_runs([first, good, second, missing])
    problems = caught.value.problems
    assert len(problems) == 3
    assert str(first) in problems[0] and mentions_line(problems[0], 7)
    assert str(second) in problems[1] and mentions_line(problems[1], 15)
    assert str(missing) in problems[2]
    assert str(caught.value).splitlines() == problems
    assert str(good) not in str(caught.value)


def test_read_runs_refuses_different_sample_periods(tmp_path):
    fast, slow = tmp_path / "fast.csv", tmp_path / "slow.csv"
    write_run(fast, make_run(dt=0.01))
    write_run(slow, make_run(dt=0.02))
    with pytest.raises(DataError) as caught:
        read_runs([fast, slow])
    message = str(caught.value)
    assert str(fast) in message and str(slow) in message
    assert "period 0.02 s" in message and "has 0.01 s" in message


def test_read_runs_accepts_periods_within_tolerance(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    write_run(a, make_run(dt=0.01))
    write_run(b, make_run(dt=0.01 * (1 + 1e-8), seed=1))
    assert len(read_runs([a, b])) == 2
    write_run(b, make_run(dt=0.01 * (1 + 1e-5), seed=1))
    with pytest.raises(DataError, match="sample period"):
        read_runs([a, b])


def test_read_runs_refuses_duplicate_paths(tmp_path):
    path = tmp_path / "same.csv"
    write_run(path, make_run())
    with pytest.raises(DataError, match="given twice"):
        read_runs([path, path])
    with pytest.raises(DataError, match="the same file as"):
        read_runs([str(path), f"{tmp_path}/./same.csv"])


def test_read_runs_refuses_no_files():
    with pytest.raises(DataError, match="no measured data"):
        read_runs([])


# ------------------------------------------------------------------ estimation / validation


def amplitude_runs(count: int = 10, seed: int = 11) -> tuple[list[Run], np.ndarray]:
    """``count`` runs with distinct peak voltages in a random order (named by position)."""
    rng = np.random.default_rng(seed)
    peaks = rng.permutation(np.round(np.linspace(0.1, 2.0, count), 6))
    return [make_run(f"run{i}.csv", peak=float(p), seed=i) for i, p in enumerate(peaks)], peaks


def test_default_split_every_third_by_amplitude():
    runs, peaks = amplitude_runs()
    estimation, validation = split_runs(runs)
    by_amplitude = sorted(peaks)
    assert sorted(r.peak_voltage for r in validation) == [by_amplitude[i] for i in (1, 4, 7)]
    assert len(estimation) == 7
    assert {r.name for r in estimation} | {r.name for r in validation} == \
        {r.name for r in runs}
    median = float(np.median(peaks))
    for part in (estimation, validation):
        assert min(r.peak_voltage for r in part) < median < max(r.peak_voltage for r in part)
    assert min(peaks) in [r.peak_voltage for r in estimation]
    assert max(peaks) in [r.peak_voltage for r in estimation]
    # each list keeps the given order
    assert [r for r in runs if r in estimation] == estimation
    assert [r for r in runs if r in validation] == validation


def test_default_split_does_not_depend_on_given_order():
    runs, _ = amplitude_runs()
    estimation, validation = split_runs(runs)
    expected = ({r.name for r in estimation}, {r.name for r in validation})
    rng = np.random.default_rng(5)
    for _ in range(5):
        shuffled = [runs[i] for i in rng.permutation(len(runs))]
        est, val = split_runs(shuffled)
        assert ({r.name for r in est}, {r.name for r in val}) == expected


def test_default_split_ties_by_name():
    a, b, c = make_run("a.csv", 1.0), make_run("b.csv", 1.0), make_run("c.csv", 2.0)
    for given in ([a, b, c], [c, b, a], [b, c, a]):
        estimation, validation = split_runs(given)
        assert [r.name for r in validation] == ["b.csv"]
        assert {r.name for r in estimation} == {"a.csv", "c.csv"}


def test_default_split_of_two_validates_the_larger():
    small, large = make_run("small.csv", 0.5), make_run("large.csv", 1.5)
    for given in ([small, large], [large, small]):
        estimation, validation = split_runs(given)
        assert [r.name for r in validation] == ["large.csv"]
        assert [r.name for r in estimation] == ["small.csv"]


def test_explicit_validation_names():
    runs, _ = amplitude_runs(5)
    estimation, validation = split_runs(runs, validation=["run3.csv", "run0.csv"])
    assert [r.name for r in validation] == ["run0.csv", "run3.csv"]
    assert [r.name for r in estimation] == ["run1.csv", "run2.csv", "run4.csv"]


def test_explicit_validation_refusals():
    runs, _ = amplitude_runs(3)
    with pytest.raises(DataError, match=re.escape("other.csv: validation run not among")):
        split_runs(runs, validation=["run1.csv", "other.csv"])
    with pytest.raises(DataError, match="left to estimate on"):
        split_runs(runs, validation=["run0.csv", "run1.csv", "run2.csv"])
    with pytest.raises(DataError, match="no validation runs"):
        split_runs(runs, validation=[])


@pytest.mark.parametrize("count", [0, 1])
def test_single_run_leaves_nothing_to_validate_on(count):
    with pytest.raises(DataError) as caught:
        split_runs([make_run()] * count)
    message = str(caught.value)
    assert "validate" in message and "at least two" in message


def test_split_refuses_duplicate_names():
    with pytest.raises(DataError, match="twice"):
        split_runs([make_run("a.csv", 1.0), make_run("a.csv", 2.0)])
