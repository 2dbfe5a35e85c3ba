"""The calibration on data it did not make (issue 9): step tests from the independent rig
(tests/support/independent_rig: its own integrator, stick-slip friction, 16-bit encoder, alpha-beta
rate, 1 mA current steps, sensor noise, parameters drawn within +-20 % of the thesis's),
calibrated from the thesis model exactly as ``gimbal calibrate`` does.

Each case must be judged right by tools/confusion.py's rule (the one the
confusion matrix of docs/calibration_confusion.md counts): the effect named right (``null``
for none, ``null`` with structure left for an effect outside the candidate list), its main
parameter within 15 %, the held-out error lowered. The full catalogue (every effect at three
sizes, both gimbals, three seeds) is ``make confusion``; here, one of each kind.

Also: the thesis's own plants, recorded with ``gimbal run`` as a user would, calibrate to
the starting model, never to a worse one.
"""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from cli.main import main
from tests.support.independent_rig.cases import CALIBRATION_CASES, case_named, write_case
from tools.confusion import calibrate_case, judge

CASES = CALIBRATION_CASES


#: what the calibration found on these cases when its fitting simulator was numba (the
#: file says how it was made: bench/calibration.py --record, for the same CALIBRATION_CASES)
NUMBA = Path(__file__).parent / "data" / "calibration_numba.json"
#: the issue's equivalence: each parameter within this share of its 95 % interval's width
EQUIVALENCE = 0.01


@cache
def calibrated(name: str) -> tuple[dict, float]:
    return calibrate_case(case_named(name))


def outcome(name: str):
    return judge(case_named(name), *calibrated(name))


@pytest.mark.slow
@pytest.mark.parametrize("name", CASES)
def test_the_calibration_is_right_on_the_independent_rig(name):
    result = outcome(name)
    assert result.passed, f"{name}: {result.why} (reported {result.reported})"


def numba_result(name: str) -> dict:
    return json.loads(NUMBA.read_text())["cases"][name]


@pytest.mark.slow
@pytest.mark.parametrize("name", CASES)
def test_the_compiled_plant_names_the_effects_the_numba_simulator_named(name):
    """The fitting simulator is the C plant now; the calibration names what it named with
    its own numba simulator (recorded from git history): the same effects, the same choice
    of the written model, the same fitted parameters."""
    want, (got, _) = numba_result(name), calibrated(name)
    assert sorted(got["effects"]) == sorted(want["effects"])
    assert got["kept_start"] == want["kept_start"]
    assert set(got["parameters"]) == set(want["parameters"])


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 24's goal not met: the compiled plant (the "
                   "models/ reference) moves some fitted values, mostly the electrical "
                   "ones, by more than 1 % of their intervals' widths from the numba "
                   "approximation's, which missed the truth where the compiled plant's "
                   "hold it (test_the_input_intervals_hold_the_truth; docs/performance.md, "
                   "Calibration)")
def test_each_parameter_is_within_one_percent_of_its_interval_of_the_numba_result():
    """The issue's equivalence: every fitted parameter of every case within 1 % of the
    width of its 95 % interval (the recorded one) of what the numba simulator gave."""
    beyond = []
    for name in CASES:
        want, (got, _) = numba_result(name), calibrated(name)
        for key, value in want["parameters"].items():
            interval = want["parameter_intervals"].get(key)
            if interval is None:  # the starting model was kept: nothing of it was fitted
                continue
            share = abs(got["parameters"][key] - value) / (interval[1] - interval[0])
            if share > EQUIVALENCE:
                beyond.append((name, key, round(100 * share, 2)))
    assert not beyond, beyond


@pytest.mark.slow
def test_the_intervals_hold_the_truth():
    """The 95 % intervals of the effect's size and of the torque constant K hold the true
    values in most cases (they are honest, not a fraction of the error)."""
    listed = [outcome(n) for n in CASES if outcome(n).true_main is not None and
              outcome(n).main_interval is not None]
    assert len(listed) >= 8
    inside = [o.main_interval[0] <= o.true_main <= o.main_interval[1] for o in listed]
    assert sum(inside) >= len(listed) - 2, [(o.case, o.true_main, o.main_interval)
                                            for o, ok in zip(listed, inside, strict=True)
                                            if not ok]
    from tests.support.independent_rig.cases import build_case

    k_inside = []
    for name in CASES:
        o = outcome(name)
        if o.K_interval is None:
            continue
        true_k = build_case(case_named(name)).truth()["parameters"]["K"]
        k_inside.append(o.K_interval[0] <= true_k <= o.K_interval[1])
    assert sum(k_inside) >= len(k_inside) - 2, k_inside


#: the input's parameters and the independent rig's names for them
INPUT = {"input.filter_hz": "filter_hz", "input.dead_zone": "dead_zone"}


@pytest.mark.slow
@pytest.mark.parametrize("key", sorted(INPUT))
def test_the_input_intervals_hold_the_truth(key):
    """Where the base model can follow the data (a listed effect, or none: 12 cases), the
    95 % intervals of the input filter's cut-off and of the dead zone hold the independent
    rig's true values in all but at most two cases. The numba simulator's results, which
    the 1 % equivalence above compares with, missed the cut-off in 10 of the 12 and the
    dead zone in 5 (docs/performance.md, "Which results are nearer the truth")."""
    from tests.support.independent_rig.cases import build_case

    representable = [n for n in CASES if case_named(n).listed or case_named(n).effect is None]
    missed = []
    for name in representable:
        report, _ = calibrated(name)
        low, high = report["parameter_intervals"][key]
        true = build_case(case_named(name)).truth()["parameters"][INPUT[key]]
        if not low <= true <= high:
            missed.append((name, true, (low, high)))
    assert len(representable) == 12 and len(missed) <= 2, missed


@pytest.mark.slow
def test_an_effect_outside_the_list_leaves_structure_and_names_nothing():
    for name in ("outer-vibration-s1", "inner-position_friction-s0"):
        result = outcome(name)
        assert result.reported == "none" and result.structure_left, name


@pytest.mark.slow
@pytest.mark.parametrize("axis", ["inner", "outer"])
def test_thesis_plants_calibrate_to_the_starting_model(axis, fmu_dir, tmp_path, capsys):
    """Ten step tests of the thesis's own plant (``gimbal run`` of the step-test scenario,
    A = +-0.25 ... +-0.65 V): the base model cannot represent the thesis's load torques, so
    the starting model must win, calibrated.toml must be it, and the summary must say so."""
    files = []
    for amplitude in (0.25, -0.25, 0.35, -0.35, 0.45, -0.45, 0.55, -0.55, 0.65, -0.65):
        out = tmp_path / f"run_{amplitude:+.2f}"
        assert main(["run", f"scenarios/step_test_{axis}.toml", "--out", str(out),
                     "--set", f"steps.amplitude={amplitude}"]) == 0
        files.append(str(out / "log.csv"))
    capsys.readouterr()
    report_dir = tmp_path / "calibration"
    assert main(["calibrate", "--axis", axis, "--out", str(report_dir), "--no-plots",
                 *files]) == 0
    captured = capsys.readouterr()
    summary = captured.out
    report = json.loads((report_dir / "report.json").read_text())
    # two residual figures, of two models, each named: the fitted model's in the progress,
    # the written one's (the starting model, which replays its own runs) in the summary
    progress = next(line for line in captured.err.splitlines() if "residual of" in line)
    fitted = report["structure"]["fitted"]
    assert f"residual of {fitted['model']} on the validation runs: {fitted['ratio']:.1f} x" \
        in progress and fitted["model"].startswith("the fitted base model")
    assert report["structure"]["model"] == "calibrated.toml (the starting model, kept)"
    assert report["structure"]["message"] in summary
    assert "calibrated.toml (the starting model, kept) is 0.0 x" in summary
    assert report["kept_start"] and report["effect"] is None
    assert report["position_rms_after"] <= report["position_rms_start"]
    assert report["position_rms_after"] < 1e-9  # the thesis plant replays itself
    assert "nothing better than the starting model" in summary
    assert "Nothing better than the starting model" in (report_dir / "report.md").read_text()
    thesis = (report_dir / "calibrated.toml").read_text()
    assert f'axis = "{axis}"' in thesis and "load_torque" not in thesis
    for figure in ("fit_before", "fit_after", "fit_start"):
        assert report[figure] is None or -100.0 <= report[figure] <= 100.0


@pytest.mark.slow
def test_fit_figures_are_finite_and_bounded(tmp_path):
    """A data set with runs that barely break away: no fit figure is infinite or NaN, the
    per-run fit is computed only for runs that move, and each missing one says why."""
    result_dir = tmp_path / "report"
    from calibration.session import calibrate_files
    from models.params import load_builtin

    case = case_named("outer-torque_bias-medium-s1")
    folder = write_case(case, tmp_path / case.name)
    report = calibrate_files("outer", sorted(folder.glob("run_*.csv")), result_dir,
                             load_builtin("outer"), plots=False)
    for key in ("fit_before", "fit_after", "fit_start"):
        value = report[key]
        assert value is not None and math.isfinite(value)
        assert value >= -100.0 or key[4:] in report["fit_notes"], key
    for run, figures in report["fit_per_run"].items():
        for model, figure in figures.items():
            assert (figure["value"] is None) == ("not computed" in (figure["reason"] or "")), \
                (run, model, figure)
    json.dumps(report, allow_nan=False)  # no NaN anywhere


@pytest.mark.slow
def test_runs_that_cover_a_few_mrad_leave_cogging_out_with_the_reason(tmp_path):
    """Six step tests that barely break the gimbal away (the whole set covers a few mrad):
    no cogging period fits into what the runs visit, so cogging is not considered, the
    report says why, and the calibration still completes (it used to crash)."""
    from calibration.session import calibrate_files
    from models.params import load_builtin
    from tests.support.independent_rig.cases import write_csv
    from tests.support.independent_rig.experiment import StepTest
    from tests.support.independent_rig.physics import nominal, simulate_run

    plant = nominal("outer")
    threshold = plant.breakaway * plant.R / plant.K  # V whose stall torque breaks away
    files = []
    for k, (scale, sign) in enumerate([(1.15, 1), (1.25, -1), (1.2, 1), (1.3, -1), (1.18, -1),
                                       (1.28, 1)]):
        volts = StepTest(max(scale * threshold, 1.05 * plant.dead_zone), sign, 0.3,
                         0.6).voltage()
        run = simulate_run(plant, volts, 1.95, seed=k)
        files.append(write_csv(run.measurement, tmp_path / f"run_{k}.csv"))
    report = calibrate_files("outer", files, tmp_path / "report", load_builtin("outer"),
                             plots=False)
    positions = np.concatenate([np.loadtxt(f, delimiter=",", skiprows=1)[:, 2] for f in files])
    visited = float(np.ptp(positions))
    assert visited < 0.016
    assert "cogging" in report["not_considered"]
    assert "no cogging period" in report["not_considered"]["cogging"]
    assert "cogging" not in {c["name"] for c in report["candidates"]}
