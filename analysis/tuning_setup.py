"""What a tuning runs on and what its file records (``gimbal tune``, ``gimbal loop``): a
gimbal's plant parameter file with the calibration's ``parameter_intervals`` beside it, and
the provenance of the tuning file (controllers/tuning_file.py)."""

from __future__ import annotations

import datetime
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from analysis.tuning import CURRENT_MARGIN, TIMINGS
from models.drive import VOLTAGE_LIMIT
from models.params import ParameterFileError, ParameterSet, load_builtin, load_for_axis

#: the set point of the thesis, as the provenance names it
THESIS_SETPOINT = "thesis (2.9)/(2.10)"
#: the figure of the objective, for the tuning file's provenance
OBJECTIVE = ("worst-case max mRMS (4.3) on the flare set point over the timings {timings} "
             "and the plant corners of J, B and the friction torques ({variation}), ties "
             "broken by the nominal case and the mean over the cases; infeasible: |u| "
             "reaching {limit:g} V, the current {margin:.0%} of its OVERCURRENT threshold or "
             "an end stop touched")


class PlantFileError(ValueError):
    """A plant parameter file a tuning cannot run on: the message starts with the file."""


def plant_parameters(path: str | Path | None, axis: str
                     ) -> tuple[ParameterSet, str, dict[str, list[float]] | None]:
    """The plant a tuning of gimbal ``axis`` runs on.

    Parameters
    ----------
    path : str or Path, optional
        A parameter file of the gimbal (e.g. ``calibrated.toml`` of ``gimbal calibrate``);
        None: the thesis's ``models/data/<axis>.toml``. A calibration's ``report.json``
        beside it, of the same gimbal, gives the variation ranges.
    axis : {"inner", "outer"}

    Returns
    -------
    tuple
        (the parameter set, its description for the provenance, the calibration's
        ``parameter_intervals`` (key -> [low, high], in the parameters' units) or None).

    Raises
    ------
    PlantFileError
        The file is missing, not a parameter file of this gimbal, gives no valid
        non-linear plant, or the report beside it is not readable JSON.
    """
    from calibration.report import REPORT_JSON
    from models.nonlinear import NonlinearPlant

    if path is None:
        return load_builtin(axis), f"thesis (models/data/{axis}.toml)", None
    path = Path(path)
    try:
        params = load_for_axis(path, axis)
        NonlinearPlant(params)
    except (ParameterFileError, ValueError, KeyError) as exc:
        raise PlantFileError(f"{path}: {exc} (expected a parameter file of the {axis} gimbal, "
                             "e.g. calibrated.toml from gimbal calibrate)") from None
    report = path.parent / REPORT_JSON
    intervals = None
    if report.is_file():
        try:
            data = json.loads(report.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise PlantFileError(f"{path}: {report} beside it is not readable JSON "
                                 f"({exc})") from None
        if data.get("axis") == axis and isinstance(data.get("parameter_intervals"), dict):
            intervals = data["parameter_intervals"] or None
    return params, str(path), intervals


def provenance(plant_text: str, intervals: Mapping[str, Sequence[float]] | None, seed: int,
               setpoint_text: str = THESIS_SETPOINT, lead: float = 0.0) -> dict[str, str]:
    """The provenance of a tuning file (``controllers.tuning_file.PROVENANCE``).

    Parameters
    ----------
    plant_text : str
        The plant's description (:func:`plant_parameters`).
    intervals : mapping, optional
        The calibration intervals the plant corners came from (None: +-10 %).
    seed : int
        Seed of the differential evolution.
    setpoint_text : str
        The set point's description.
    lead : float
        The set point's preview the tuning was made for (s).
    """
    variation = "the calibration's 95 % parameter_intervals" if intervals else "+-10 %"
    objective = OBJECTIVE.format(timings=", ".join(t.name for t in TIMINGS),
                                 variation=variation, limit=VOLTAGE_LIMIT,
                                 margin=CURRENT_MARGIN)
    return {"plant_parameters": plant_text, "objective": objective,
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "seed": str(seed), "setpoint": f"{setpoint_text}, lead {lead:g} s"}
