"""The output folders ``gimbal view`` shows, read from their files (never rerun): a run
(results.csv, metrics.json), a sweep (sweep.csv, summary.json), a calibration (report.json)
and a tuning (tuning.json)."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path

from measures.accuracy import ACCURACY_GOAL
from monitor.errors import MonitorError

#: each kind by the files that mark it, in the order they are tried
KINDS = {
    "run": ("metrics.json", "results.csv"),
    "sweep": ("sweep.csv", "summary.json"),
    "calibration": ("report.json",),
    "tuning": ("tuning.json",),
}
#: sweep rows sent to the page (the table filters them there)
MAX_SWEEP_ROWS = 50_000


class FolderError(MonitorError):
    """The folder holds none of the results ``gimbal view`` shows, or they cannot be read."""


def detect(folder: Path) -> str:
    """The kind of output ``folder`` holds (a key of :data:`KINDS`).

    Raises
    ------
    FolderError
    """
    if not folder.is_dir():
        raise FolderError(f"{folder}: not a directory (expected an output folder of gimbal "
                          "run, sweep, calibrate or tune)")
    for kind, files in KINDS.items():
        if all((folder / f).is_file() for f in files):
            return kind
    wanted = "; ".join(f"{kind}: {', '.join(files)}" for kind, files in KINDS.items())
    raise FolderError(f"{folder}: holds none of the results gimbal view shows (expected the "
                      f"files of a {wanted})")


def _json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise FolderError(f"{path}: cannot be read as JSON ({exc})") from None


def figures(folder: Path) -> list[str]:
    """The PNG figures the command wrote into ``folder``, by name."""
    return sorted(p.name for p in folder.glob("*.png"))


def sweep(folder: Path) -> dict:
    """sweep.csv (columns, rows as numbers where they are), summary.json, the varied
    variables, the gimbals and their limits (the scenario's ``max_mrms.<gimbal>`` criterion
    when its file still loads, else the 2 mrad goal)."""
    with (folder / "sweep.csv").open(encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        try:
            columns = next(reader)
        except StopIteration:
            raise FolderError(f"{folder / 'sweep.csv'}: empty (expected a header and one row "
                              "per run)") from None
        rows = [[_number(v) for v in row] for row in itertools.islice(reader, MAX_SWEEP_ROWS)]
    if "scenario" not in columns or "status" not in columns:
        raise FolderError(f"{folder / 'sweep.csv'}: expected the columns run, scenario, ... "
                          f"status (docs/sweep.md), got {', '.join(columns)}")
    gimbals = [c.partition(".")[2] for c in columns if c.startswith("max_mrms.")]
    first = columns.index("scenario") + 1
    varied = columns[first:min(columns.index(f"max_mrms.{g}") for g in gimbals)] \
        if gimbals else []
    scenarios = sorted({str(r[columns.index("scenario")]) for r in rows})
    return {"summary": _json(folder / "summary.json"), "columns": columns, "rows": rows,
            "varied": varied, "gimbals": gimbals, "limits": _limits(scenarios, gimbals),
            "goal": ACCURACY_GOAL, "figures": figures(folder)}


def _limits(scenarios: list[str], gimbals: list[str]) -> dict[str, float]:
    limits = dict.fromkeys(gimbals, ACCURACY_GOAL)
    for path in scenarios:
        try:
            from cosim.scenario import load_scenario

            criteria = load_scenario(Path(path)).criteria
        except Exception:
            continue
        for c in criteria:
            head, _, g = c.metric.partition(".")
            if head == "max_mrms" and g in limits:
                limits[g] = c.limit
    return limits


def _number(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def calibration(folder: Path) -> dict:
    """report.json (fit before and after, candidates with their evidence, parameters with
    their intervals) and the calibration's figures."""
    report = _json(folder / "report.json")
    if "candidates" not in report:
        raise FolderError(f"{folder / 'report.json'}: not a calibration report (expected the "
                          "keys of docs/calibration.md: fit_before, candidates, parameters)")
    return {"report": report, "figures": figures(folder)}


def tuning(folder: Path) -> dict:
    """tuning.json (the thesis tuning against the tuned gains) and tuning.png."""
    result = _json(folder / "tuning.json")
    if "gains" not in result:
        raise FolderError(f"{folder / 'tuning.json'}: not a tuning (expected the keys of "
                          "docs/tuning.md: gains, max_mrms, baseline_max_mrms)")
    return {"tuning": result, "figures": figures(folder)}


LOADERS = {"sweep": sweep, "calibration": calibration, "tuning": tuning}
