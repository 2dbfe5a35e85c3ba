"""``gimbal sweep`` as the sweep tests run it: a small sweep of the outer gimbal's
thesis scenario and its rows, and a calibration folder that ``--from-calibration`` reads."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from calibration.base import base_parameters
from cli.main import main
from models.effects import with_effects
from models.params import load_builtin

DEMO = "scenarios/thesis/outer_final_nonlinear.toml"  # 2.5 s, one gimbal


def run_sweep(tmp_path, name, *extra, scenario=DEMO):
    """4 runs; the normal's lowest Latin hypercube stratum (below its 25 % point, 0.0098 -
    0.674 x 0.02) draws a negative motor.B, which the loader refuses in its run (a bad input
    row: the check before the sweep sees only the mean)."""
    out = tmp_path / name
    code = main(["sweep", str(scenario), "--out", str(out), "--vary", "plant.motor.J=0.012:0.025",
                 "--vary", "plant.motor.B=normal:0.0098:0.02", "--samples", "4", "--seed", "5",
                 *extra])
    return code, out


def sweep_rows(out):
    with (out / "sweep.csv").open() as f:
        return list(csv.DictReader(f))


#: parameter_intervals of the calibration below: the Coulomb friction and the torque bias
#: exist only in its calibrated.toml (the thesis model has neither)
INTERVALS = {"motor.J": [0.022, 0.028], "friction.coulomb": [0.0025, 0.0035],
             "effects.torque_bias.torque": [0.001, 0.002], "motor.K": [0.0259, 0.0259]}


def write_calibration(directory: Path) -> Path:
    """What ``gimbal calibrate --axis outer --out DIRECTORY`` writes that a sweep reads:
    report.json (axis, files.parameters, parameter_intervals) and calibrated.toml, the base
    model with a Coulomb friction and a torque bias (calibration/base.py's format, as the
    calibration writes it). Returns the report's path."""
    directory.mkdir(parents=True, exist_ok=True)
    params = with_effects(base_parameters(load_builtin("outer"), 0.003, "test calibration",
                                          {"motor.J": 0.025}),
                          {"torque_bias": {"torque": 0.0015}}, "test calibration")
    (directory / "calibrated.toml").write_text(params.to_toml())
    report = {"axis": "outer", "kept_start": False, "parameter_intervals": INTERVALS,
              "files": {"parameters": "calibrated.toml", "summary": "report.md"}}
    (directory / "report.json").write_text(json.dumps(report))
    return directory / "report.json"
