"""Parameter sweeps and Monte Carlo runs of scenarios (``gimbal sweep``, docs/sweep.md).

The plain-Python core, independent of Dask: parse ``--vary``, draw the samples (a Latin
hypercube for ranges, the full grid for lists), run one sample (the ``gimbal run`` code
path: :func:`cosim.scenario.load_scenario` with the sample as settings,
:func:`cosim.master.run`, :func:`cosim.report.evaluate`) and turn the rows into
``sweep.csv``, ``summary.json`` and ``sweep.png``, and pack a scenario with the files it
reads into a :class:`Bundle`, for workers that cannot read them by path. :mod:`cli.sweep`
distributes :func:`run_one` on Dask (and uploads the bundles); :mod:`cosim.sweep_inputs`
checks its settings, a calibration's report and every value first.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import os
import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

#: rad, the thesis's accuracy goal for max mRMS (Sect. 2.4.2 / Ch. 4): the line drawn in
#: sweep.png when the scenario has no ``max_mrms.<gimbal>`` criterion of its own
ACCURACY_GOAL = 2e-3
#: the status of a run that completed (others: the master's stop status, or what failed)
COMPLETED = "completed"
QUANTILES = (5, 50, 95)  # %, of max mRMS in summary.json
#: where a bundle's files go, under the directory a bundle is written to (Bundle.write)
BUNDLE_FILES = "files"


@dataclass(frozen=True)
class Variation:
    """One varied variable.

    Attributes
    ----------
    component, variable : str
        What is set, as in ``--set component.variable=value``.
    kind : str
        ``"uniform"`` (``values`` = low, high), ``"normal"`` (mean, sd) or ``"list"``
        (the values themselves, each run on the full grid).
    values : tuple
        The parameters of the distribution, or the listed values; in the variable's unit.
    """

    component: str
    variable: str
    kind: str
    values: tuple

    @property
    def name(self) -> str:
        """``component.variable``, the column of sweep.csv."""
        return f"{self.component}.{self.variable}"


def _number(text: str, what: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"--vary {spec!r}: {what} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"--vary {spec!r}: {what} {text!r} is not finite")
    return value


def _scalar(text: str):
    """A listed value: a TOML scalar (1.5, true, "x"), or a bare word taken as a string."""
    try:
        return tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def parse_vary(spec: str) -> Variation:
    """Parse one ``--vary`` value.

    Parameters
    ----------
    spec : str
        ``COMP.VAR=LOW:HIGH`` (uniform, LOW < HIGH), ``COMP.VAR=normal:MEAN:SD`` (SD > 0)
        or ``COMP.VAR=a,b,c`` (a list; one value alone is a list of one).

    Returns
    -------
    Variation

    Raises
    ------
    ValueError
        ``spec`` is none of these; the message says what was expected.
    """
    target, sep, body = spec.partition("=")
    comp, dot, var = target.strip().partition(".")
    expected = "expected COMP.VAR=LOW:HIGH, COMP.VAR=normal:MEAN:SD or COMP.VAR=a,b,c"
    if not sep or not dot or not comp or not var or not body.strip():
        raise ValueError(f"--vary {spec!r}: {expected}")
    body = body.strip()
    parts = body.split(":")
    if parts[0].strip().lower() == "normal":
        if len(parts) != 3:
            raise ValueError(f"--vary {spec!r}: expected normal:MEAN:SD")
        mean = _number(parts[1], "MEAN", spec)
        sd = _number(parts[2], "SD", spec)
        if sd <= 0:
            raise ValueError(f"--vary {spec!r}: SD must be > 0, got {sd:g}")
        return Variation(comp, var, "normal", (mean, sd))
    if len(parts) == 2:
        low = _number(parts[0], "LOW", spec)
        high = _number(parts[1], "HIGH", spec)
        if not low < high:
            raise ValueError(f"--vary {spec!r}: LOW must be < HIGH, got {low:g}:{high:g}")
        return Variation(comp, var, "uniform", (low, high))
    if len(parts) > 2:
        raise ValueError(f"--vary {spec!r}: {expected}")
    values = tuple(_scalar(v) for v in body.split(","))
    if any(v == "" for v in values):
        raise ValueError(f"--vary {spec!r}: an empty value in the list ({expected})")
    if var.endswith("_file"):  # paths, relative to where gimbal sweep runs (as --set)
        values = tuple(str(Path(v).resolve()) if isinstance(v, str) else v for v in values)
    return Variation(comp, var, "list", values)


def design(variations: list[Variation], samples: int, seed: int) -> list[dict[str, Any]]:
    """The samples: every point of the grid of the lists, each with the same ``samples``
    Latin hypercube points of the ranges (so tunings are compared on the same plants).

    Parameters
    ----------
    variations : list of Variation
        The varied variables (names must be distinct).
    samples : int
        Latin hypercube points (>= 1); with no ranges, each grid point is run once.
    seed : int
        Seed of the Latin hypercube (scipy.stats.qmc.LatinHypercube).

    Returns
    -------
    list of dict
        ``{"comp.var": value}`` per run, in run order.
    """
    from scipy.stats import norm, qmc

    names = [v.name for v in variations]
    if len(set(names)) != len(names):
        raise ValueError("a variable is varied twice: " +
                         ", ".join(sorted({n for n in names if names.count(n) > 1})))
    ranges = [v for v in variations if v.kind != "list"]
    lists = [v for v in variations if v.kind == "list"]
    points: list[dict[str, Any]] = [{}]
    if ranges:
        unit = qmc.LatinHypercube(d=len(ranges), seed=seed).random(samples)
        points = []
        for row in unit:
            point = {}
            for v, u in zip(ranges, row, strict=True):
                if v.kind == "uniform":
                    value = v.values[0] + u * (v.values[1] - v.values[0])
                else:
                    value = norm.ppf(u, loc=v.values[0], scale=v.values[1])
                point[v.name] = float(value)
            points.append(point)
    elif not lists:
        points = [{} for _ in range(samples)]
    runs = []
    for combo in itertools.product(*(v.values for v in lists)):
        grid = {v.name: value for v, value in zip(lists, combo, strict=True)}
        for point in points:
            runs.append({**grid, **point})
    return runs


def settings_of(sample: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``{"comp.var": value}`` as load_scenario's ``settings``: ``{comp: {var: value}}``."""
    out: dict[str, dict[str, Any]] = {}
    for name, value in sample.items():
        comp, _, var = name.partition(".")
        out.setdefault(comp, {})[var] = value
    return out


def empty_row(index: int, scenario: str, sample: dict[str, Any],
              status: str | None = None) -> dict[str, Any]:
    """A row of :func:`run_one` before the run (no result, not passed)."""
    row: dict[str, Any] = {"run": index, "scenario": scenario, "sample": sample,
                           "max_mrms": {}, "limits": {}, "passed": False}
    if status is not None:
        row["status"] = status
    return row


def run_one(index: int, scenario_path: str, sample: dict[str, Any], seed: int,
            fixed: dict[str, Any] | None = None) -> dict:
    """Run one sample: the ``gimbal run`` code path with the sample as ``--set`` settings.

    Never raises for a bad value or an FMU error: the row's ``status`` says what happened.

    Parameters
    ----------
    index : int
        The run's number (the row's ``run``).
    scenario_path : str
        The scenario file, as the worker can read it.
    sample : dict
        ``{"comp.var": value}``.
    seed : int
        The sweep's seed; NumPy's global generator is seeded with ``seed + index`` before
        the run, so a component drawing from it gives the same numbers on any worker.
    fixed : dict, optional
        ``{"comp.var": value}`` set in every run (``--set``, a calibration's
        ``parameter_file``); the sample's names are never among them.

    Returns
    -------
    dict
        ``run``, ``scenario``, the sample, ``max_mrms`` ({gimbal: rad or None}),
        ``limits`` ({gimbal: rad} of the scenario's ``max_mrms`` criteria), ``criteria``
        (metrics.json's, when the run ran), ``passed``, ``status``.
    """
    from cosim.errors import ScenarioError
    from cosim.master import run
    from cosim.report import evaluate
    from cosim.scenario import load_scenario

    row = empty_row(index, str(scenario_path), sample)
    np.random.seed((seed + index) % 2**32)  # noqa: NPY002 - the global one, for FMUs
    try:
        scenario = load_scenario(scenario_path,
                                 settings=settings_of({**(fixed or {}), **sample}),
                                 labels={name: f"sample {name}" for name in sample})
    except ScenarioError as exc:  # the row names the scenario: not where this worker has it
        row["status"] = "bad input: " + "; ".join(
            p.removeprefix(f"{scenario_path}: ") for p in exc.problems)
        return row
    except Exception as exc:
        row["status"] = f"error: {type(exc).__name__}: {exc}"
        return row
    row["limits"] = {c.metric.partition(".")[2]: c.limit for c in scenario.criteria
                     if c.metric.startswith("max_mrms.")}
    try:
        metrics = evaluate(run(scenario))
    except Exception as exc:
        row["status"] = f"error: {type(exc).__name__}: {exc}"
        return row
    row["max_mrms"] = metrics["max_mrms"]
    row["criteria"] = metrics["criteria"]
    row["passed"] = bool(metrics["passed"])
    row["status"] = metrics["status"] if metrics["error"] is None else \
        f"{metrics['status']}: {metrics['error']}"
    return row


def _toml_value(value) -> str:
    """``value`` (what tomllib reads: str, int, float, bool, list, dict) as TOML: JSON's
    strings, numbers, booleans and arrays are TOML's; a dict is an inline table."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}"
                               for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if not isinstance(value, str | int | float):  # bool is an int
        raise ValueError(f"cannot write {value!r} ({type(value).__name__}) back as TOML")
    return json.dumps(value)


def toml_text(document: dict) -> str:
    """A TOML document of ``document`` (as :func:`tomllib.loads` returns it): one line per
    top-level key, tables inline (comments and layout are not kept)."""
    return "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in document.items())


@dataclass(frozen=True)
class Bundle:
    """A scenario with the files it reads, for a worker that cannot read them by path.

    Attributes
    ----------
    name : str
        The scenario's file name.
    files : dict of str to bytes
        ``name`` (the scenario, its FMU and ``*_file`` references rewritten to the copies)
        and the copies, under ``files/<sha256>/<file name>``; paths relative to the
        bundle's directory.
    """

    name: str
    files: dict[str, bytes]

    @cached_property  # asked once per run (cached_property writes past the frozen class)
    def key(self) -> str:
        """A digest of the contents (the bundle's directory name on a worker)."""
        digest = hashlib.sha256()
        for rel in sorted(self.files):
            digest.update(rel.encode() + b"\0" + hashlib.sha256(self.files[rel]).digest())
        return digest.hexdigest()[:24]

    def write(self, directory: Path) -> Path:
        """Write the files into ``directory`` (those present are kept: same key, same
        bytes; each written to a temporary name and renamed, so a reader never sees half
        a file); returns the scenario's path."""
        for rel, data in self.files.items():
            target = directory / rel
            if not target.is_file():
                target.parent.mkdir(parents=True, exist_ok=True)
                partial = target.with_name(f".{target.name}.{os.getpid()}")
                partial.write_bytes(data)
                os.replace(partial, target)
        return directory / self.name


def _copy_into(files: dict[str, bytes], source: Path) -> str:
    """Add ``source`` to a bundle's ``files``; returns its path in the bundle."""
    data = source.read_bytes()
    rel = f"{BUNDLE_FILES}/{hashlib.sha256(data).hexdigest()[:16]}/{source.name}"
    files[rel] = data
    return rel


def bundle(scenario_path: str | Path) -> Bundle:
    """Pack a scenario with the files it reads: the FMUs of its components (found as the
    scenario loader finds them) and the files named by ``*_file`` parameters and start
    values (relative to the scenario file).

    Raises
    ------
    OSError
        A file cannot be read.
    ValueError
        The scenario is not TOML (tomllib.TOMLDecodeError), or holds a value
        :func:`toml_text` cannot write (a date).

    Notes
    -----
    A reference that names no file is kept as it is, for the loader on the worker to
    report. Values given by ``--vary`` are not files of the bundle.
    """
    from cosim.fmu_files import resolve_fmu

    path = Path(scenario_path).resolve()
    document = tomllib.loads(path.read_text(encoding="utf-8"))
    files: dict[str, bytes] = {}
    components = document.get("components")
    for table in (components.values() if isinstance(components, dict) else ()):
        if not isinstance(table, dict):
            continue
        if isinstance(table.get("fmu"), str) and \
                (fmu := resolve_fmu(table["fmu"], path.parent)) is not None:
            table["fmu"] = _copy_into(files, fmu)
        for section in ("parameters", "start"):
            values = table.get(section)
            for var, value in (values.items() if isinstance(values, dict) else ()):
                if var.endswith("_file") and isinstance(value, str) and value and \
                        (path.parent / value).is_file():
                    values[var] = _copy_into(files, path.parent / value)
    files[path.name] = toml_text(document).encode("utf-8")
    return Bundle(path.name, files)


def _cell(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return repr(value) if isinstance(value, float) else str(value)


def columns(rows: list[dict], varied: list[str]) -> tuple[list[str], list[str]]:
    """The varied names and the gimbals (sorted) that appear in ``rows``."""
    gimbals = sorted({g for r in rows for g in r["max_mrms"]})
    return varied, gimbals


def write_csv(rows: list[dict], varied: list[str], path: Path) -> None:
    """sweep.csv: one row per run sorted by ``run``; max mRMS in rad."""
    _, gimbals = columns(rows, varied)
    header = ["run", "scenario", *varied, *(f"max_mrms.{g}" for g in gimbals), "passed",
              "status"]
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for r in sorted(rows, key=lambda r: r["run"]):
            writer.writerow([r["run"], r["scenario"],
                             *(_cell(r["sample"].get(n)) for n in varied),
                             *(_cell(r["max_mrms"].get(g)) for g in gimbals),
                             str(r["passed"]).lower(), r["status"]])


def summarize(rows: list[dict], planned: int, workers: int | None, wall_time_s: float,
              retried: int | None, interrupted: bool = False,
              settings: dict[str, Any] | None = None) -> dict:
    """summary.json: counts, pass rate, wall time (s), per gimbal the 5/50/95 % quantiles
    of max mRMS (rad, over the runs that have a value), and the ``settings`` every run had
    (``{"comp.var": value}``: ``--set``, a calibration's parameter file)."""
    passed = sum(r["passed"] for r in rows)
    _, gimbals = columns(rows, [])
    quantiles = {}
    for g in gimbals:
        values = [r["max_mrms"][g] for r in rows if r["max_mrms"].get(g) is not None]
        quantiles[g] = {f"p{q}": (float(np.percentile(values, q)) if values else None)
                        for q in QUANTILES}
    return {
        "runs": len(rows),
        "planned": planned,
        "passed": passed,
        "failed": len(rows) - passed,
        "errors": sum(not r["status"].startswith(COMPLETED) for r in rows),
        "pass_rate": passed / len(rows) if rows else None,
        "workers": workers,
        "wall_time_s": wall_time_s,
        "retried": retried,
        "interrupted": interrupted,
        "max_mrms_quantiles_rad": quantiles,
        "settings": dict(settings or {}),
    }


def write_plot(rows: list[dict], varied: list[str], path: Path,
               units: dict[str, str | None] | None = None) -> None:
    """sweep.png: per gimbal, the histogram of max mRMS (mrad) with the limit line, and
    max mRMS against each varied variable (numeric ones; others by their index), labelled
    with ``units`` (``{"comp.var": unit}``, as the FMUs declare them)."""
    units = units or {}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _, gimbals = columns(rows, varied)
    if not gimbals:
        gimbals = [None]
    ncols = 1 + len(varied)
    fig, axes = plt.subplots(len(gimbals), ncols, figsize=(4.2 * ncols, 3.4 * len(gimbals)),
                             squeeze=False)
    for i, g in enumerate(gimbals):
        ok = [r for r in rows if g is not None and r["max_mrms"].get(g) is not None]
        mrad = np.array([r["max_mrms"][g] * 1e3 for r in ok])
        limit = next((r["limits"][g] for r in rows if g in r.get("limits", {})),
                     ACCURACY_GOAL)
        ax = axes[i][0]
        if len(mrad):
            ax.hist(mrad, bins=max(5, min(40, len(mrad) // 3 or 1)), color="tab:blue",
                    label=f"{len(mrad)} runs")
        ax.axvline(limit * 1e3, color="tab:red", ls="--", label=f"limit {limit * 1e3:g} mrad")
        ax.set_xlabel(f"max mRMS {g or ''} (mrad)")
        ax.set_ylabel("runs")
        ax.set_title(f"{g or 'no gimbal'}: max mRMS")
        ax.legend(fontsize=8)
        for j, name in enumerate(varied, start=1):
            ax = axes[i][j]
            xs = [r["sample"].get(name) for r in ok]
            numeric = all(isinstance(x, int | float) and not isinstance(x, bool) for x in xs)
            labels = sorted({str(x) for x in xs})
            x = np.array(xs, dtype=float) if numeric else \
                np.array([labels.index(str(v)) for v in xs], dtype=float)
            colors = ["tab:green" if r["passed"] else "tab:orange" for r in ok]
            ax.scatter(x, mrad, s=12, c=colors)
            ax.scatter([], [], c="tab:green", s=12, label="passed")
            ax.scatter([], [], c="tab:orange", s=12, label="failed")
            ax.axhline(limit * 1e3, color="tab:red", ls="--", label="limit")
            if not numeric:
                ax.set_xticks(range(len(labels)), labels)
            ax.set_xlabel(f"{name} ({units[name]})" if units.get(name) else name)
            ax.set_ylabel("max mRMS (mrad)")
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_outputs(rows: list[dict], varied: list[str], summary: dict, out: Path,
                  units: dict[str, str | None] | None = None) -> list[Path]:
    """Write sweep.csv, summary.json and sweep.png (``units``: see :func:`write_plot`)
    into ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "sweep.csv", out / "summary.json", out / "sweep.png"]
    write_csv(rows, varied, paths[0])
    paths[1].write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    write_plot(rows, varied, paths[2], units)
    return paths
