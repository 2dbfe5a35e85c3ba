"""One calibration from files to report: what ``gimbal calibrate`` and ``gimbal loop`` run.

Read the runs, refuse bad ones (calibration/data.py), split them, calibrate
(calibration/pipeline.py) and write the report (calibration/report.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from datetime import date
from pathlib import Path

from calibration.data import DataError, read_runs, split_runs, travel_problems
from calibration.screening import screen
from models.params import ParameterSet


def calibrate_files(axis: str, files: Sequence[str | Path], out: Path, params: ParameterSet,
                    validation: Sequence[str] | None = None,
                    progress: Callable[[str], None] | None = None, plots: bool = True,
                    iterations: bool = False) -> dict:
    """Calibrate gimbal ``axis`` on the CSV ``files`` and write the report into ``out``.

    Parameters
    ----------
    axis : {"inner", "outer"}
    files : sequence of path
        Measured runs.
    out : Path
        Report directory.
    params : ParameterSet
        The parameter file to start from (the thesis file of ``axis``).
    validation : sequence of str, optional
        Runs to hold out (default: every third by amplitude, calibration.data.split_runs).
    progress : callable, optional
        Receives progress lines.
    plots, iterations : bool
        Write the PNG figures; report every optimiser iteration.

    Returns
    -------
    dict
        The content of ``report.json``; its ``warnings`` list the runs left out, with the
        reason (calibration.screening).

    Raises
    ------
    calibration.data.DataError
        Bad measured data, naming the file and line.
    """
    from calibration.pipeline import calibrate
    from calibration.report import write_report

    lower, upper = params.value("travel.lower"), params.value("travel.upper")
    margin = params.value("sensors.limit_switch_margin")
    runs = read_runs(files, lambda run: travel_problems(run, lower, upper, margin,
                                                        f"the {axis} gimbal"))
    screened, problems = None, []
    try:
        screened = screen(runs, axis)
    except DataError as error:
        problems += error.problems
    try:
        estimation, validation_runs = split_runs(screened.runs if screened else runs,
                                                 validation)
    except DataError as error:
        problems += error.problems
    if problems:  # every reason at once, before any fitting
        raise DataError(problems)
    warnings = screened.warnings
    if progress is not None:
        for warning in warnings:
            progress(f"warning: {warning}")
        progress(f"estimation runs: {', '.join(r.name for r in estimation)}")
        progress(f"validation runs (held out): {', '.join(r.name for r in validation_runs)}")
    cal = calibrate(axis, estimation, validation_runs, params, progress=progress,
                    iterations=iterations)
    source = (f"gimbal calibrate {date.today().isoformat()} on {len(estimation)} estimation "
              f"runs, validated on {len(validation_runs)}")
    if progress is not None:
        progress(f"writing the report into {out}")
    return write_report(cal, out, source, plots=plots, warnings=warnings)
