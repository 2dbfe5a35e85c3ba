"""The FMUs: valid model descriptions, standalone simulation, the same numbers as the Python
models they wrap, FMU state, tunable gains and failures reported as fmi2Error
(tests/fmus/test_fmi_semantics.py has the FMI semantics in detail)."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from controllers import make_controller
from fmus.catalog import entries
from models import make_plant
from models.params import load_builtin
from tests.support.fmu_driver import DT, RunningFmu

NAMES = list(entries())


@pytest.mark.parametrize("name", NAMES)
def test_fmu_validates_with_no_problem(fmu_dir, name):
    path = fmu_dir / f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.coSimulation.needsExecutionTool is False
    assert md.modelName == name


@pytest.mark.parametrize("name", NAMES)
def test_every_variable_has_a_description_and_reals_have_units(fmu_dir, name):
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real" and v.name not in ("max_step",):
            assert v.unit, v.name


def test_plant_start_values_are_the_parameter_file_values(fmu_dir):
    """One declaration: the FMU's start values come from models/data/inner.toml."""
    md = read_model_description(str(fmu_dir / "InnerNonlinearPlant.fmu"))
    params = load_builtin("inner")
    starts = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    for name in ("motor.R", "motor.J", "motor.B", "input.dead_zone", "limit_stop.stiffness"):
        assert float(starts[name]) == params.value(name)


@pytest.mark.parametrize("name", [n for n in NAMES if n != "GimbalHardware"])
def test_fmu_simulates_standalone_with_fmpy(fmu_dir, name):
    """(GimbalHardware needs a device: tests/hardware/test_hardware.py runs it against the virtual
    gimbal.)"""
    md = read_model_description(str(fmu_dir / f"{name}.fmu"))
    inputs = {v.name for v in md.modelVariables if v.causality == "input"}
    start = {"voltage": 0.4} if "voltage" in inputs else {}
    if "setpoint" in inputs:
        start = {"setpoint": 2.0005, "position": 2.0}
    result = simulate_fmu(str(fmu_dir / f"{name}.fmu"), stop_time=0.2, step_size=DT,
                          output_interval=DT, start_values=start)
    assert len(result) == 21
    assert np.all(np.isfinite(result.view((float, len(result.dtype.names)))))


@pytest.mark.parametrize("axis", ["inner", "outer"])
@pytest.mark.parametrize("kind", ["nonlinear", "simplified", "linear"])
def test_plant_fmu_equals_the_python_model(fmu_dir, axis, kind):
    name = f"{axis.capitalize()}{kind.capitalize()}Plant"
    plant = make_plant(axis, kind)
    start = 0.5 * (plant.lower + plant.upper)
    result = simulate_fmu(str(fmu_dir / f"{name}.fmu"), stop_time=0.5, step_size=DT,
                          output_interval=DT, output=["position", "current"],
                          start_values={"voltage": 0.5, "initial_position": start})
    plant.reset(start)
    want = [plant.position]
    for _ in range(50):
        plant.step(0.5, DT)
        want.append(plant.position)
    assert np.ptp(want) > 1e-3
    np.testing.assert_allclose(result["position"], want, rtol=0, atol=1e-12)


def test_controller_fmu_equals_the_python_controller(fmu_dir):
    rng = np.random.default_rng(3)
    sp = 2.0 + np.cumsum(rng.normal(0, 1e-4, 30))
    pos = 2.0 + np.cumsum(rng.normal(0, 1e-4, 30))
    fmu = RunningFmu(fmu_dir, "OuterFinalController")
    try:
        controller = make_controller("outer", "final", "nonlinear")
        got, want = [], []
        for k in range(30):
            fmu.set(setpoint=sp[k], position=pos[k])
            fmu.step(k * DT, DT)
            got.append(fmu.get("voltage"))
            if k == 0:
                controller.reset(sp[0], pos[0])
            want.append(controller.update(sp[k], pos[k]))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    finally:
        fmu.close()


@pytest.mark.parametrize(("tuning", "kP"), [("nonlinear", 175.0), ("gimbal", 55.0),
                                            ("simplified", 25.0)])
def test_the_tuning_parameter_selects_the_thesis_table(fmu_dir, tuning, kP):
    """Tables 4.5 (non-linear model), 4.6 (gimbal, from (4.15a)) and 4.4 (simplified): with
    kD = 0 the first sample is kP e times the inverse gain r_inv(kP e)."""
    from controllers import load_controller_params
    from controllers.schedules import OuterInverseGain

    fmu = RunningFmu(fmu_dir, "OuterGainSchedulingController", tuning=tuning, kD=1e-12)
    try:
        fmu.set(setpoint=2.0 + 1e-3, position=2.0)
        fmu.step(0.0, DT)
        c = kP * 1e-3
        r_inv = OuterInverseGain(load_controller_params("outer"))(c)
        assert fmu.get("voltage") == pytest.approx(c * r_inv, rel=1e-6)
    finally:
        fmu.close()


def test_an_unknown_tuning_fails_initialisation(fmu_dir):
    from fmpy.fmi1 import FMICallException

    log: list[str] = []
    with pytest.raises(FMICallException) as info:
        RunningFmu(fmu_dir, "InnerFinalController", tuning="bench", log=log)
    assert info.value.status == 3  # fmi2Error from fmi2ExitInitializationMode
    assert any("tuning 'bench' is not one of" in m for m in log), log


def test_tuning_a_gain_mid_run_changes_the_law(fmu_dir):
    """kP is tunable: doubling it doubles the proportional part from the next sample on."""
    fmu = RunningFmu(fmu_dir, "InnerGainSchedulingController")
    try:
        for k in range(5):
            fmu.set(setpoint=4.9, position=4.9)
            fmu.step(k * DT, DT)
        assert fmu.get("voltage") == 0.0
        fmu.set(kP=500.0, kD=0.0)
        fmu.set(setpoint=4.9 + 1e-4, position=4.9)
        fmu.step(5 * DT, DT)
        # kD = 0: the PD is kP e; |c| < 0.22 V so the inverse gain is 0.65 (4.8)
        assert fmu.get("voltage") == pytest.approx(500.0 * 1e-4 * 0.65, rel=1e-12)
    finally:
        fmu.close()


def test_fmu_state_round_trip_reproduces_the_run(fmu_dir):
    fmu = RunningFmu(fmu_dir, "OuterNonlinearPlant", initial_position=1.95)
    try:
        volts = [0.3] * 20 + [0.0] * 10 + [-0.4] * 20
        for k, v in enumerate(volts[:20]):
            fmu.set(voltage=v)
            fmu.step(k * DT, DT)
        state = fmu.fmu.getFMUstate()
        serialized = fmu.fmu.serializeFMUstate(state)
        first = []
        for k, v in enumerate(volts[20:], 20):
            fmu.set(voltage=v)
            fmu.step(k * DT, DT)
            first.append(fmu.get("position"))
        fmu.fmu.setFMUstate(fmu.fmu.deSerializeFMUstate(serialized))
        second = []
        for k, v in enumerate(volts[20:], 20):
            fmu.set(voltage=v)
            fmu.step(k * DT, DT)
            second.append(fmu.get("position"))
        assert np.ptp(first) > 1e-3
        assert first == second
        fmu.fmu.freeFMUstate(state)
    finally:
        fmu.close()


def test_controller_rejects_a_step_other_than_its_period_as_an_error(fmu_dir):
    from fmpy.fmi1 import FMICallException

    fmu = RunningFmu(fmu_dir, "InnerLinearController")
    try:
        with pytest.raises(FMICallException) as info:
            fmu.step(0.0, 0.02)
        assert info.value.status == 3  # fmi2Error, not fatal: terminate still works
        assert any("differs from the sample period" in m for m in fmu.log)
    finally:
        fmu.close()


def test_bad_parameter_file_fails_initialisation_with_its_reason(fmu_dir, tmp_path):
    from fmpy.fmi1 import FMICallException

    bad = tmp_path / "outer.toml"
    bad.write_text(load_builtin("outer").to_toml())
    log: list[str] = []
    with pytest.raises(FMICallException) as info:
        RunningFmu(fmu_dir, "InnerNonlinearPlant", parameter_file=str(bad), log=log)
    assert info.value.status == 3  # fmi2Error from fmi2ExitInitializationMode
    assert any("parameter file is for axis 'outer'" in m for m in log), log


def test_plant_loads_a_parameter_file(fmu_dir, tmp_path):
    """parameter_file replaces the built-in values (the path the calibration output takes)."""
    heavy = load_builtin("inner").with_values({"motor.J": 0.04}, "test")
    path = tmp_path / "heavy.toml"
    path.write_text(heavy.to_toml())
    runs = []
    for extra in ({}, {"parameter_file": str(path)}):
        fmu = RunningFmu(fmu_dir, "InnerNonlinearPlant", initial_position=4.9, **extra)
        try:
            for k in range(30):
                fmu.set(voltage=0.4)
                fmu.step(k * DT, DT)
            runs.append(fmu.get("position"))
        finally:
            fmu.close()
    plant = make_plant("inner", "nonlinear", heavy)
    plant.reset(4.9)
    for _ in range(30):
        plant.step(0.4, DT)
    assert runs[1] == pytest.approx(plant.position, abs=1e-12)
    assert abs(runs[0] - runs[1]) > 1e-3  # ten times the inertia moves much less


def test_plant_fmu_runs_a_parameter_file_with_effects(fmu_dir, tmp_path):
    """A calibrated file switches effects on; the FMU equals the Python model with them,
    and its state (with the commands still in the delay line) round-trips."""
    from models.effects import with_effects

    params = with_effects(load_builtin("inner"), {
        "harness_spring": {"stiffness": 0.02, "rest_position": 4.9},
        "input_delay": {"delay": 0.015}}, "test")
    path = tmp_path / "calibrated.toml"
    path.write_text(params.to_toml())
    volts = [0.45] * 15 + [0.0] * 10 + [-0.45] * 15
    plant = make_plant("inner", "nonlinear", params)
    plant.reset(4.9)
    want = [(plant.step(v, DT), plant.position)[1] for v in volts]
    fmu = RunningFmu(fmu_dir, "InnerNonlinearPlant", initial_position=4.9,
                 parameter_file=str(path))
    try:
        got = []
        for k, v in enumerate(volts):
            fmu.set(voltage=v)
            fmu.step(k * DT, DT)
            got.append(fmu.get("position"))
            if k == 20:
                state = fmu.fmu.serializeFMUstate(fmu.fmu.getFMUstate())
        fmu.fmu.setFMUstate(fmu.fmu.deSerializeFMUstate(state))
        again = []
        for k, v in enumerate(volts[21:], 21):
            fmu.set(voltage=v)
            fmu.step(k * DT, DT)
            again.append(fmu.get("position"))
    finally:
        fmu.close()
    assert got == pytest.approx(want, abs=1e-12)
    assert again == got[21:]


def test_many_instances_in_one_process(fmu_dir):
    """pythonfmu's loader over-releases the script's globals on every instantiation;
    fmus.base.pin_script_globals compensates (without it the second instance fails)."""
    for i in range(12):
        fmu = RunningFmu(fmu_dir, "FlareSetpoint", physical=i % 3 == 0)
        try:
            fmu.step(0.0, DT)
            assert 4.805 <= fmu.get("inner") <= 5.135
        finally:
            fmu.close()
