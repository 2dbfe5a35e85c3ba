"""Measured test runs: the CSV files ``gimbal calibrate`` reads (docs/design.md, measured data).

One CSV per test run, header row ``time,voltage,position,rate,current`` (s, V commanded
input voltage, rad encoder position, rad/s, A), sampled uniformly (100 Hz in the thesis).
Columns may come in any order; extra columns are allowed and ignored. Row k's voltage is
the one held from ``time[k]`` to ``time[k+1]``; position, rate and current are measured at
``time[k]``.

Every problem is reported with the file, the line (1-based, the header is line 1) and the
column where it applies, and what was expected; :func:`read_runs` reports the problems of
all files at once.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from measures.measured_csv import COLUMNS, write_measured

REQUIRED_COLUMNS = COLUMNS
MIN_SAMPLES = 20                 # fewer rows than this: refused
UNIFORM_TOLERANCE = 0.01         # a time step may deviate this much (relative) from the median
PERIOD_TOLERANCE = 1e-6          # runs of one calibration: sample periods equal to this (relative)
MAX_PROBLEMS_PER_FILE = 10       # row problems listed per file before the rest are counted
#: a run whose gimbal moves faster than this (rad/s) before its first voltage does not start
#: at rest (ten times the rate estimate's noise on the rig: 20 µrad at 100 Hz, alpha-beta)
START_RATE_LIMIT = 2e-3
VALIDATION_STRIDE = 3            # default split: every third run by amplitude validates ...
VALIDATION_FIRST = 1             # ... starting with the second


class DataError(ValueError):
    """Measured data that cannot be used; the message names the file (and line/column) and
    what was expected. ``problems`` lists every reason, one per line of the message."""

    def __init__(self, problems: str | Sequence[str]):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


@dataclass(frozen=True, eq=False)
class Run:
    """One measured test run, as read from its CSV file.

    Attributes
    ----------
    name : str
        The file path as given.
    time : numpy.ndarray
        Sample times (s), float64, starting wherever the file starts.
    voltage : numpy.ndarray
        Commanded input voltage (V), held from ``time[k]`` to ``time[k+1]``.
    position : numpy.ndarray
        Encoder position (rad) at ``time[k]``.
    rate : numpy.ndarray
        Angular rate (rad/s) at ``time[k]``.
    current : numpy.ndarray
        Motor current (A) at ``time[k]``.
    lines : tuple of int, optional
        The file's line number of each sample (for messages; empty when not read from a
        file).

    Compared by identity (arrays have no single truth value).
    """

    name: str
    time: np.ndarray
    voltage: np.ndarray
    position: np.ndarray
    rate: np.ndarray
    current: np.ndarray
    lines: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        lengths = set()
        for column in REQUIRED_COLUMNS:
            values = np.asarray(getattr(self, column), dtype=np.float64)
            if values.ndim != 1:
                raise ValueError(f"{self.name}: {column} must be 1-D, got shape {values.shape}")
            object.__setattr__(self, column, values)
            lengths.add(values.size)
        if len(lengths) != 1:
            raise ValueError(f"{self.name}: columns of different lengths {sorted(lengths)}")

    @property
    def dt(self) -> float:
        """Sample period (s): the median of ``diff(time)``."""
        if self.time.size < 2:
            raise ValueError(f"{self.name}: a sample period needs at least two samples")
        return float(np.median(np.diff(self.time)))

    @property
    def samples(self) -> int:
        """Number of samples (rows)."""
        return int(self.time.size)

    @property
    def duration(self) -> float:
        """``time[-1] - time[0]`` (s)."""
        return float(self.time[-1] - self.time[0])

    @property
    def peak_voltage(self) -> float:
        """Largest commanded voltage magnitude, max ``|voltage|`` (V)."""
        return float(np.max(np.abs(self.voltage)))


# -- reading -------------------------------------------------------------------------------

def _is_blank(row: list[str]) -> bool:
    """An empty line (a line of only commas is not empty: it is a row of empty fields)."""
    return len(row) <= 1 and not "".join(row).strip()


def _read_rows(name: str, path: Path) -> list[tuple[int, list[str]]]:
    """Every row of the file with its (last) line number; trailing blank lines dropped."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            reader = csv.reader(handle)
            rows = []
            try:
                for row in reader:
                    rows.append((reader.line_num, row))
            except csv.Error as error:
                raise DataError(f"{name}: line {reader.line_num + 1}: not valid CSV "
                                f"({error})") from None
    except FileNotFoundError:
        raise DataError(f"{name}: no such file, expected a CSV of a measured run") from None
    except UnicodeDecodeError as error:
        raise DataError(f"{name}: not a text file ({error.reason}), expected a UTF-8 "
                        f"CSV") from None
    except OSError as error:
        raise DataError(f"{name}: cannot read the file ({error.strerror or error}), "
                        f"expected a readable CSV") from None
    while rows and _is_blank(rows[-1][1]):
        rows.pop()
    return rows


def _header(name: str, line: int, row: list[str]) -> dict[str, int]:
    """Column index of each required column; DataError for missing or duplicate names."""
    columns = [field.strip() for field in row]
    problems = []
    seen: set[str] = set()
    for column in columns:
        if column in seen:
            problems.append(f"{name}: line {line}: duplicate column {column!r}, expected "
                            f"each column name once")
        seen.add(column)
    missing = [column for column in REQUIRED_COLUMNS if column not in seen]
    if missing:
        listed = ", ".join(repr(column) for column in missing)
        found = ", ".join(repr(column) for column in columns)
        problems.append(f"{name}: line {line}: missing column{'s' if len(missing) > 1 else ''} "
                        f"{listed}; expected a header with {','.join(REQUIRED_COLUMNS)} "
                        f"(any order), found {found}")
    if problems:
        raise DataError(problems)
    return {column: columns.index(column) for column in REQUIRED_COLUMNS}


def _values(name: str, rows: list[tuple[int, list[str]]], width: int,
            index: dict[str, int]) -> tuple[dict[str, np.ndarray], list[str]]:
    """The required columns as float arrays, and every row problem (wrong field count, not
    a number, not finite)."""
    values = {column: np.empty(len(rows)) for column in REQUIRED_COLUMNS}
    problems = []
    for k, (line, row) in enumerate(rows):
        if len(row) != width:
            problems.append(f"{name}: line {line}: {len(row)} field"
                            f"{'s' if len(row) != 1 else ''}, expected {width} as in the "
                            f"header")
            continue
        for column in REQUIRED_COLUMNS:
            text = row[index[column]]
            try:
                value = float(text)
            except ValueError:
                problems.append(f"{name}: line {line}, column {column!r}: {text!r} is not a "
                                f"number, expected a decimal number")
                continue
            if not math.isfinite(value):
                problems.append(f"{name}: line {line}, column {column!r}: {text.strip()!r} is "
                                f"not finite, expected a finite number")
            values[column][k] = value
    return values, problems


def _time_problems(name: str, time: np.ndarray, lines: list[int]) -> list[str]:
    """Time strictly increasing and uniform: each step within 1 % of the median period."""
    steps = np.diff(time)
    backwards = np.flatnonzero(steps <= 0.0)
    if backwards.size:
        k = int(backwards[0]) + 1
        more = f" ({backwards.size} such rows)" if backwards.size > 1 else ""
        return [f"{name}: line {lines[k]}, column 'time': {time[k]!r} s does not follow "
                f"{time[k - 1]!r} s of line {lines[k - 1]}, expected strictly increasing "
                f"time{more}"]
    period = float(np.median(steps))
    uneven = np.flatnonzero(np.abs(steps - period) > UNIFORM_TOLERANCE * period)
    if uneven.size:
        k = int(uneven[0]) + 1
        more = f" ({uneven.size} such steps)" if uneven.size > 1 else ""
        return [f"{name}: line {lines[k]}, column 'time': step {steps[k - 1]:.6g} s from "
                f"line {lines[k - 1]}, expected the uniform period {period:.6g} s (within "
                f"{UNIFORM_TOLERANCE:.0%}){more}"]
    return []


def read_run(path: str | Path) -> Run:
    """Read one measured run from its CSV file.

    Parameters
    ----------
    path : str or pathlib.Path
        The CSV file; ``Run.name`` is this path as given.

    Returns
    -------
    Run
        Time (s), voltage (V), position (rad), rate (rad/s) and current (A).

    Raises
    ------
    DataError
        When the file is missing, unreadable, empty or has no data rows, lacks a required
        column or repeats one, has a row of the wrong length, a value that is not a finite
        number, time that is not strictly increasing or not uniform (1 %), or fewer than
        ``MIN_SAMPLES`` rows. Every problem found is listed, each with the file, line and
        column.
    """
    name = str(path)
    rows = _read_rows(name, Path(path))
    if not rows:
        raise DataError(f"{name}: empty file, expected a header row "
                        f"{','.join(REQUIRED_COLUMNS)} and data rows")
    (header_line, header_row), data = rows[0], rows[1:]
    index = _header(name, header_line, header_row)
    if not data:
        raise DataError(f"{name}: line {header_line}: header only, expected data rows "
                        f"(at least {MIN_SAMPLES})")
    values, problems = _values(name, data, len(header_row), index)
    if len(problems) > MAX_PROBLEMS_PER_FILE:
        rest = len(problems) - MAX_PROBLEMS_PER_FILE
        problems = [*problems[:MAX_PROBLEMS_PER_FILE],
                    f"{name}: ... and {rest} more problem{'s' if rest > 1 else ''}"]
    if len(data) < MIN_SAMPLES:
        problems.append(f"{name}: {len(data)} data row{'s' if len(data) > 1 else ''}, "
                        f"expected at least {MIN_SAMPLES}")
    if problems:
        raise DataError(problems)
    problems = _time_problems(name, values["time"], [line for line, _ in data])
    if problems:
        raise DataError(problems)
    return Run(name=name, **values, lines=tuple(line for line, _ in data))


def motion_at_start(run: Run, limit: float = START_RATE_LIMIT) -> str | None:
    """A warning when ``run`` does not start at rest, or None.

    The calibration starts every run's model at rest at its first position: a run whose
    gimbal already moves at its first sample (a record cut from a longer one, a test
    started before the gimbal settled) cannot be fitted. (Motion after the first sample,
    before any voltage, is physics the model may have: a spring pulling the gimbal.)
    """
    rate = float(run.rate[0])
    if not abs(rate) > limit:
        return None
    return (f"{run.name}: {line_of(run, 0)}: the gimbal moves at {rate:.3g} rad/s at the "
            f"first sample (> {limit:g} rad/s): the model starts every run at rest, so this "
            f"run will not fit; start each test with the gimbal at rest")


def line_of(run: Run, k: int) -> str:
    """``"line N"`` of sample ``k`` of ``run`` (or ``"sample k"`` when not from a file)."""
    return f"line {run.lines[k]}" if run.lines else f"sample {k}"


def travel_problems(run: Run, lower: float, upper: float, margin: float,
                    gimbal: str = "this gimbal") -> list[str]:
    """Why ``run`` cannot be of a gimbal with travel ``[lower, upper]`` (rad) and limit
    switches ``margin`` beyond it: a position past a switch means the run hit an end stop
    or is of the other gimbal (or in other units), and the model would fit the stop.
    Empty when it stays inside; otherwise one message naming the file and the line of its
    first sample outside (where to look first), with how many are and the worst."""
    outside = np.maximum(lower - margin - run.position, run.position - upper - margin)
    beyond = np.flatnonzero(outside > 0)
    if not beyond.size:
        return []
    k, worst = int(beyond[0]), int(np.argmax(outside))
    more = "" if beyond.size == 1 else \
        f" ({beyond.size} samples are; the farthest, {run.position[worst]:.6g} rad, at " \
        f"{line_of(run, worst)})"
    return [f"{run.name}: {line_of(run, k)}: position {run.position[k]:.6g} rad is outside "
            f"the travel [{lower:g}, {upper:g}] rad (+-{margin:g} rad to the limit switches)"
            f"{more}; expected a run of {gimbal} that stays clear of its end stops (a run "
            f"of the other gimbal? check --axis)"]



def read_runs(paths: Sequence[str | Path],
              check: Callable[[Run], list[str]] | None = None) -> list[Run]:
    """Read the runs of one calibration, in the order given.

    Every file is read; the problems of all of them are raised together as one DataError
    (one per line), so that everything can be fixed at once. Besides the problems of
    :func:`read_run`, refused are: no files, a file given twice (also under two spellings of
    its path), and sample periods that differ from the first run's by more than
    ``PERIOD_TOLERANCE`` (relative).

    Parameters
    ----------
    paths : sequence of str or pathlib.Path
        The CSV files, one per run.
    check : callable, optional
        ``check(run) -> [problem, ...]`` for each run that reads cleanly (e.g. the travel
        check of :func:`travel_problems`); its problems join the others.

    Returns
    -------
    list of Run
    """
    if not paths:
        raise DataError("no measured data files given, expected at least one CSV")
    problems: list[str] = []
    runs: list[Run] = []
    seen: dict[str, str] = {}
    for path in paths:
        name = str(path)
        key = os.path.normcase(os.path.realpath(path))
        if key in seen:
            same = "given twice" if seen[key] == name else f"the same file as {seen[key]}"
            problems.append(f"{name}: {same}, expected each run once")
            continue
        seen[key] = name
        try:
            runs.append(read_run(path))
        except DataError as error:
            problems.extend(error.problems)
            continue
        if check is not None:
            problems.extend(check(runs[-1]))
    if runs:
        first = runs[0]
        for run in runs[1:]:
            if abs(run.dt - first.dt) > PERIOD_TOLERANCE * first.dt:
                problems.append(f"{run.name}: sample period {run.dt:.9g} s, but {first.name} "
                                f"has {first.dt:.9g} s; expected one period for all runs")
    if problems:
        raise DataError(problems)
    return runs


# -- estimation and validation runs --------------------------------------------------------

def split_runs(runs: Sequence[Run], validation: Sequence[str] | None = None,
               ) -> tuple[list[Run], list[Run]]:
    """Split the runs into estimation runs and held-out validation runs.

    By default the runs are ordered by peak ``|voltage|`` (ties by name) and every third,
    starting with the second (positions 1, 4, 7, ... of that order), validates, so both sets
    span the amplitudes; of two runs, the larger-amplitude one validates. The split does not
    depend on the order of ``runs``; each returned list keeps that order.

    Parameters
    ----------
    runs : sequence of Run
        At least two runs, with distinct names.
    validation : sequence of str, optional
        Names of the runs (file paths as given) to validate on instead of the default rule.

    Returns
    -------
    estimation, validation : list of Run

    Raises
    ------
    DataError
        Fewer than two runs, duplicate names, unknown validation names, an empty validation
        set or one that takes every run.
    """
    if len(runs) < 2:
        raise DataError(f"{len(runs)} run{'' if len(runs) == 1 else 's'} given: a single run "
                        f"leaves nothing to validate on, give at least two")
    names = [run.name for run in runs]
    doubles = sorted({name for name in names if names.count(name) > 1})
    if doubles:
        raise DataError([f"{name}: run given twice, expected each run once" for name in doubles])
    if validation is None:
        order = sorted(runs, key=lambda run: (run.peak_voltage, run.name))
        chosen = {run.name for run in order[VALIDATION_FIRST::VALIDATION_STRIDE]}
    else:
        chosen = _validation_names(runs, validation)
    return ([run for run in runs if run.name not in chosen],
            [run for run in runs if run.name in chosen])


def _validation_names(runs: Sequence[Run], validation: Sequence[str]) -> set[str]:
    """Names of the runs that ``validation`` names (normalised paths also match)."""
    by_path = {os.path.normpath(run.name): run.name for run in runs}
    chosen = set()
    unknown = []
    for wanted in validation:
        name = by_path.get(os.path.normpath(str(wanted)))
        if name is None:
            unknown.append(str(wanted))
        else:
            chosen.add(name)
    problems = [f"{name}: validation run not among the runs read, expected one of "
                f"{', '.join(run.name for run in runs)}" for name in unknown]
    if not problems and not chosen:
        problems.append("no validation runs named, expected at least one")
    if not problems and len(chosen) == len(runs):
        problems.append(f"all {len(runs)} runs named for validation, expected at least one "
                        f"left to estimate on")
    if problems:
        raise DataError(problems)
    return chosen


# -- writing -------------------------------------------------------------------------------

def write_run(path: str | Path, run: Run) -> None:
    """Write ``run`` as a CSV that :func:`read_run` reads back exactly
    (measures.measured_csv.write_measured; ``run.name`` is not written)."""
    write_measured(path, {column: getattr(run, column) for column in REQUIRED_COLUMNS})
