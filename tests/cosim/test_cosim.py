"""The co-simulation master: the same trajectories as the direct Python simulation,
communication points t0 + n h, multi-rate stepping, failures that stop cleanly, and the
`gimbal run` outputs."""

from __future__ import annotations

import json

import matplotlib.pyplot as plt
import numpy as np
import pytest

from analysis.closed_loop import simulate_closed_loop
from analysis.results import compute_cases, thesis_setpoint
from cli.main import main
from controllers import make_controller
from controllers.tuning_file import SHIPPED_TUNINGS, read_tuning_file
from cosim import thesis
from cosim.criteria import parse_criterion
from cosim.master import run, stepping_order
from cosim.report import evaluate, gimbal_figure, gimbal_metrics
from cosim.scenario import load_scenario
from models import make_plant
from models.flare import FlareSetpoint
from tests.support.cli import FLARE, ROOT, THESIS_TUNING
from tests.support.scenarios import FAILER


def _thesis_gains(axis: str) -> dict:
    return {}


#: a bound of the final controllers' gain from a measured position to their voltage (V/rad)
VOLTS_PER_RAD = 1e4


def _shipped_gains(axis: str) -> dict:
    return read_tuning_file(SHIPPED_TUNINGS[axis], axis, "final")


@pytest.mark.parametrize(("scenario", "gains"), [(FLARE, _shipped_gains),
                                               (THESIS_TUNING, _thesis_gains)],
                         ids=["demo-tuned", "thesis-tuning"])
def test_fmu_run_equals_the_direct_python_simulation(fmu_dir, scenario, gains):
    """flare_final_mil (the shipped tunings, with the extension's feed-forward of the set
    point's rate) and flare_final_thesis_tuning through the FMUs, and the same models
    directly in Python."""
    import tomllib

    result = run(load_scenario(scenario))
    assert result.completed
    flare = FlareSetpoint()
    # the set point's preview (the flare FMU's lead parameter), as the scenario sets it
    setpoint = tomllib.loads(scenario.read_text())["components"]["setpoint"]
    lead = setpoint.get("parameters", {}).get("lead", 0.0)
    for index, axis in enumerate(("inner", "outer")):
        direct = simulate_closed_loop(make_plant(axis, "nonlinear"),
                                      make_controller(axis, "final", "gimbal",
                                                      values=gains(axis)),
                                      thesis_setpoint(axis), 2.5,
                                      setpoint_rate=lambda t, i=index: flare.rate(t)[i],
                                      setpoint_acceleration=lambda t, i=index:
                                      flare.acceleration(t)[i], lead=lead)
        moved = np.max(np.abs(result.column(f"{axis}_plant.position") - direct.position))
        for column, want, tolerance in (
                (f"{axis}_plant.position", direct.position, 1e-9),
                (f"{axis}_plant.rate", direct.rate, 1e-9),
                # the plants agree to a few 1e-13 rad, and the controller's voltage answers a
                # measured position with up to (kP + kD / T)(1 + uD / REST_FEEDBACK_SCALE),
                # 4.6e3 V/rad with the shipped inner gains (the dead-zone inverse at rest)
                (f"{axis}_controller.voltage", direct.voltage,
                 1e-9 + VOLTS_PER_RAD * moved),
                (f"setpoint.{axis}", direct.setpoint, 1e-9)):
            got = result.column(column)
            assert got.shape == want.shape
            assert np.max(np.abs(got - want)) < tolerance, column
        assert np.ptp(direct.position) > 0.1


@pytest.mark.slow
def test_thesis_scenarios_reproduce_the_results_table(fmu_dir, tmp_path):
    """The 18 scenarios of scenarios/thesis/ give the max mRMS of docs/results.md."""
    direct = {(c.axis, c.strategy, c.model): c.max_mrms for c in compute_cases()}
    for axis in ("inner", "outer"):
        for strategy in ("linear", "gain_scheduling", "final"):
            for model in thesis.MODELS:
                path = ROOT / "scenarios" / "thesis" / \
                    f"{thesis.scenario_name(axis, strategy, model)}.toml"
                result = run(load_scenario(path))
                value = gimbal_metrics(result)[axis]["max_mrms"]
                assert value == pytest.approx(direct[(axis, strategy, model)], abs=1e-9), path


def test_communication_points_are_t0_plus_n_h(fmu_dir, tmp_path):
    text = THESIS_TUNING.read_text().replace("start_time = 0.0", "start_time = 0.3").replace(
        "stop_time = 2.5", "stop_time = 1.3")
    path = tmp_path / "s.toml"
    path.write_text(text)
    result = run(load_scenario(path))
    t = result.column("time")
    assert np.array_equal(t, 0.3 + np.arange(101) * 0.01)


def test_feedthrough_components_step_first(fmu_dir):
    feed, others = stepping_order(load_scenario(FLARE))
    assert feed == ["inner_controller", "outer_controller"]
    assert others == ["setpoint", "inner_plant", "outer_plant"]


def test_multi_rate_controller_at_10_ms_plant_at_1_ms(fmu_dir, tmp_path):
    """Base step 1 ms: the controller (DefaultExperiment step 10 ms) samples every tenth
    point and holds its voltage; the plant steps every millisecond. Equals the direct
    simulation with the plant stepped ten times per sample."""
    text = THESIS_TUNING.read_text().replace("step = 0.01", "step = 0.001")
    path = tmp_path / "s.toml"
    path.write_text(text)
    scenario = load_scenario(path)
    assert scenario.components["inner_controller"].step_ratio == 10
    assert scenario.components["inner_plant"].step_ratio == 1
    result = run(scenario)
    volts = result.column("outer_controller.voltage")
    assert np.all(volts[1:10] == volts[0]) and volts[10] != volts[9]

    plant = make_plant("outer", "nonlinear")
    controller = make_controller("outer", "final", "gimbal")
    setpoint = thesis_setpoint("outer")
    plant.reset(2.08)
    positions = [plant.position]
    for k in range(250):
        sp = setpoint(k * 0.01)
        if k == 0:
            controller.reset(sp, plant.position)
        u = controller.update(sp, plant.position)
        for _ in range(10):
            plant.step(u, 0.001)
            positions.append(plant.position)
    assert np.max(np.abs(result.column("outer_plant.position") - positions)) < 1e-9


def test_a_failing_step_stops_the_run_names_the_component_and_keeps_the_rows(fmu_dir,
                                                                             tmp_path):
    """The inner controller is forced to a 20 ms step it rejects (its period is 10 ms): the
    first step fails, the run stops, every FMU is terminated, the rows so far are kept."""
    text = THESIS_TUNING.read_text().replace('fmu = "InnerFinalController"',
                                     'fmu = "InnerFinalController"\nstep = 0.02')
    path = tmp_path / "s.toml"
    path.write_text(text)
    result = run(load_scenario(path))
    assert not result.completed
    assert result.failed_component == "inner_controller"
    assert "inner_controller: step at t = 0 s failed (error)" in result.error
    assert "differs from the sample period" in result.error
    assert len(result.data) == 0  # it failed before the first row
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out)])
    assert code == 1
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and metrics["passed"] is False
    assert (out / "results.csv").read_text().startswith("time,")


def test_a_failure_mid_run_keeps_what_was_recorded(fmu_dir, tmp_path):
    """A third-party FMU (built here with pythonfmu) fails its step at t = 0.5 s: the run
    stops there naming it, keeps the rows recorded so far, and terminates every FMU. Its
    model description gives no output dependencies, so the master steps it with the
    controllers, before the row of t = 0.5 s: the last complete row is t = 0.49 s."""
    from pythonfmu.builder import FmuBuilder

    script = tmp_path / "Failer.py"
    script.write_text(FAILER)
    FmuBuilder.build_FMU(script, dest=tmp_path, needsExecutionTool=False)
    text = THESIS_TUNING.read_text().replace(
        "[components.setpoint]", '[components.failer]\nfmu = "Failer.fmu"\n'
        'parameters = { fail_at = 0.5 }\n\n[components.setpoint]').replace(
        '    "outer_controller.voltage -> outer_plant.voltage",',
        '    "outer_controller.voltage -> outer_plant.voltage",\n'
        '    "setpoint.inner -> failer.u",')
    path = tmp_path / "s.toml"
    path.write_text(text)
    result = run(load_scenario(path))
    assert not result.completed and result.failed_component == "failer"
    assert "failer: step at t = 0.5 s failed (discard)" in result.error
    assert "deliberate failure for the test" in result.error
    assert result.scenario.components["failer"].feedthrough
    assert len(result.data) == 50 and result.data[-1, 0] == pytest.approx(0.49)
    assert np.all(np.isfinite(result.data))
    for name in ("failer", "setpoint", "inner_controller", "outer_controller",
                 "inner_plant", "outer_plant"):
        assert any(m.component == name and m.text.endswith("terminated")
                   for m in result.log), name
        assert any(str(m).startswith(f"{name}: ") for m in result.log), name


def test_an_fmu_failing_at_initialisation_is_named_with_its_reason(fmu_dir, tmp_path):
    text = THESIS_TUNING.read_text().replace('fmu = "FlareSetpoint"',
                                     'fmu = "FlareSetpoint"\nparameters = { physical = true, '
                                     'height = 50000.0 }')
    path = tmp_path / "s.toml"
    path.write_text(text)
    result = run(load_scenario(path))
    assert not result.completed and result.failed_component == "setpoint"
    assert "height" in result.error


def test_criteria_failing_gives_exit_code_1(fmu_dir, tmp_path):
    text = THESIS_TUNING.read_text().replace('criteria = ["max_mrms.outer < 2.0e-3"]',
                                     'criteria = ["max_mrms.outer < 1.0e-4"]')
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 1
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    crit = metrics["criteria"][0]
    assert crit["pass"] is False and crit["limit"] == 1e-4 and crit["value"] > 1e-4


def test_gimbal_run_writes_results_metrics_and_plots(fmu_dir, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(FLARE), "--out", str(out)])
    metrics = json.loads((out / "metrics.json").read_text())
    assert code == 0 and metrics["passed"]  # the thesis's goal on both gimbals
    for key in ("scenario", "max_mrms", "criteria", "wall_time_s", "real_time_factor"):
        assert key in metrics
    assert metrics["scenario"] == "flare_final_mil"
    assert [c["criterion"] for c in metrics["criteria"]] == [
        "max_mrms.outer < 2.0e-3", "max_mrms.inner < 2.0e-3"]
    assert all(c["pass"] for c in metrics["criteria"])
    assert 0 < metrics["max_mrms"]["outer"] < 2e-3
    assert 0 < metrics["max_mrms"]["inner"] < 2e-3  # the shipped tuning (thesis's: 12.1)
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "outer_plant.position" in header
    assert (out / "inner.png").stat().st_size > 10_000
    assert (out / "outer.png").stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "PASS  max_mrms.outer < 2.0e-3" in printed and "PASS  max_mrms.inner < 2.0e-3" in printed


def _labelled_lines(ax) -> dict[str, list[float]]:
    """The y values (mrad) of an axes' horizontal lines, by legend label."""
    return {line.get_label(): sorted({float(y) for y in line.get_ydata()})
            for line in ax.get_lines() if not line.get_label().startswith("_")}


def test_run_figures_draw_each_gimbals_criteria_and_the_thesis_goal(fmu_dir):
    """Each gimbal's PNG draws that gimbal's own criteria (the demo's: < 2.0 mrad on both)
    and the thesis goal, labelled as the thesis's,
    not one "goal 2.00 mrad" for every gimbal; a failed criterion and a max |error| one
    are drawn and labelled too."""
    result = run(load_scenario(FLARE))
    metrics = gimbal_metrics(result)
    for gimbal, text, limit in (("inner", "2.0e-3", 2.0), ("outer", "2.0e-3", 2.0)):
        fig = gimbal_figure(result, gimbal, metrics)
        mrms = _labelled_lines(fig.axes[2])
        criteria = [k for k in mrms if k.startswith("criterion ")]
        assert criteria == [f"criterion max_mrms.{gimbal} < {text} ({limit:.2f} mrad): "
                            f"passed with {metrics[gimbal]['max_mrms'] * 1e3:.2f} mrad"]
        assert mrms[criteria[0]] == [pytest.approx(limit)]
        assert mrms["thesis goal (Sect. 2.4.2): max mRMS < 2.00 mrad"] == [2.0]
        legend = [t.get_text() for t in fig.axes[2].get_legend().get_texts()]
        assert set(criteria) | {"thesis goal (Sect. 2.4.2): max mRMS < 2.00 mrad"} <= set(legend)
        assert not any("criterion" in k for k in _labelled_lines(fig.axes[1]))
        plt.close(fig)
    result.scenario.criteria = [parse_criterion(text, {"inner", "outer"}) for text in
                                ("max_mrms.inner < 1e-3", "max_abs_error.outer < 1.5e-3")]
    fig = gimbal_figure(result, "inner")
    assert "criterion max_mrms.inner < 1e-3 (1.00 mrad): FAILED with " \
        f"{metrics['inner']['max_mrms'] * 1e3:.2f} mrad" in _labelled_lines(fig.axes[2])
    plt.close(fig)
    fig = gimbal_figure(result, "outer")
    error = _labelled_lines(fig.axes[1])
    label = next(k for k in error if k.startswith("criterion max_abs_error.outer"))
    assert error[label] == [pytest.approx(1.5)] and "passed" in label
    # drawn at both signs: the second line has no legend entry
    assert sorted(float(line.get_ydata()[0]) for line in fig.axes[1].get_lines()[1:]) == \
        [pytest.approx(-1.5), pytest.approx(1.5)]
    assert not any("criterion" in k for k in _labelled_lines(fig.axes[2]))
    plt.close(fig)


def test_step_test_log_is_in_the_measured_data_format(fmu_dir, tmp_path):
    out = tmp_path / "o"
    assert main(["run", str(ROOT / "scenarios" / "step_test_inner.toml"), "--out", str(out),
                 "--set", "steps.amplitude=0.3"]) == 0
    lines = (out / "log.csv").read_text().splitlines()
    assert lines[0] == "time,voltage,position,rate,current"
    data = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert np.allclose(np.diff(data[:, 0]), 0.01)
    assert set(np.round(data[:, 1], 9)) == {0.0, 0.3, -0.3}
    assert np.ptp(data[:, 2]) > 1e-3


@pytest.mark.parametrize("axis", ["inner", "outer"])
def test_step_test_log_holds_each_voltage_from_its_own_row_on(fmu_dir, tmp_path, axis):
    """Row k of the measured-data log is the voltage applied from t_k to t_{k+1} and the
    position at t_k (docs/design.md): replaying the log's own voltages through the plant code
    reproduces its positions. (Stepping the step-test FMU before the plant and handing the
    plant its new output once fed every voltage one step early.)"""
    from calibration.data import read_run
    from calibration.replay import replay
    from models.params import load_builtin

    out = tmp_path / "o"
    assert main(["run", str(ROOT / "scenarios" / f"step_test_{axis}.toml"), "--out", str(out),
                 "--set", "steps.amplitude=0.6"]) == 0
    log = read_run(out / "log.csv")
    replayed = replay(load_builtin(axis), log)
    assert np.ptp(log.position) > 1e-3
    assert np.max(np.abs(replayed.position - log.position)) < 1e-9
    assert np.max(np.abs(replayed.current - log.current)) < 1e-9


def test_metrics_are_the_thesis_definitions(fmu_dir):
    result = run(load_scenario(THESIS_TUNING))
    metrics = evaluate(result)
    direct = simulate_closed_loop(make_plant("outer", "nonlinear"),
                                  make_controller("outer", "final", "gimbal"),
                                  thesis_setpoint("outer"), 2.5)
    assert metrics["max_mrms"]["outer"] == pytest.approx(direct.max_mrms, abs=1e-12)
