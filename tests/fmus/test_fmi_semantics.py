"""FMI 2.0 semantics that hold in any host (issue 12 item 1): outputs in initialisation
mode, fmi2Error on failure, no direct feedthrough, explicitly set parameters honoured, a
parameter file's values reported, non-finite inputs refused."""

from __future__ import annotations

import math

import pytest
from fmpy.fmi1 import FMICallException

from models.params import load_builtin
from tests.support.fmu_driver import FmuDriver

DT = 0.01


class Raw(FmuDriver):
    """An FMU instantiated and in initialisation mode, driven call by call; ``log`` holds
    (status, message) of everything it logged."""

    def __init__(self, fmu_dir, name):
        self.log: list[tuple[int, str]] = []
        super().__init__(fmu_dir, name, lambda status, text: self.log.append((status, text)))

    def close(self):
        self.fmu.freeInstance()


@pytest.fixture
def raw(fmu_dir):
    made = []

    def make(name):
        made.append(Raw(fmu_dir, name))
        return made[-1]

    yield make
    for r in made:
        r.close()


def test_plant_outputs_are_computed_in_initialisation_mode(raw):
    fmu = raw("InnerNonlinearPlant")
    fmu.set(initial_position=4.9)
    assert fmu.get("position") == pytest.approx(4.9)
    assert fmu.get("rate") == 0.0
    fmu.set(initial_position=5.0)  # a parameter set after a read still acts
    fmu.fmu.exitInitializationMode()
    assert fmu.get("position") == pytest.approx(5.0)


@pytest.mark.parametrize(("name", "output"), [("FlareSetpoint", "inner"),
                                              ("VoltageSteps", "voltage"),
                                              ("InnerFinalController", "voltage")])
def test_other_outputs_are_finite_in_initialisation_mode(raw, name, output):
    assert math.isfinite(raw(name).get(output))


def test_controller_has_no_direct_feedthrough(raw):
    """Setting the inputs does not change the voltage; doStep computes it from them."""
    fmu = raw("InnerGainSchedulingController")
    fmu.fmu.exitInitializationMode()
    fmu.set(setpoint=4.9, position=4.9)
    fmu.fmu.doStep(0.0, DT)
    before = fmu.get("voltage")
    fmu.set(setpoint=4.9 + 0.01, position=4.9)
    assert fmu.get("voltage") == before
    fmu.fmu.doStep(DT, DT)
    assert fmu.get("voltage") != before


def test_a_gain_set_to_its_start_value_is_honoured(raw):
    """kP = 100 is the start value (non-linear table); with tuning = gimbal it must stay 100,
    not become the gimbal table's 45 (Table 4.6)."""
    runs = {}
    for explicit in (False, True):
        fmu = raw("InnerFinalController")
        start = float(fmu.vars["kP"].start)
        fmu.set(tuning="gimbal", kD=0.0, **({"kP": start} if explicit else {}))
        fmu.fmu.exitInitializationMode()
        fmu.set(setpoint=4.9 + 1e-4, position=4.9)
        fmu.fmu.doStep(0.0, DT)
        fmu.set(setpoint=4.9 + 2e-4, position=4.9)
        fmu.fmu.doStep(DT, DT)
        runs[explicit] = fmu.get("voltage")
    assert runs[True] != runs[False]


def test_a_parameter_file_reports_its_values(raw, tmp_path):
    params = load_builtin("inner").with_values({"motor.J": 0.025}, "test")
    path = tmp_path / "inner.toml"
    path.write_text(params.to_toml())
    fmu = raw("InnerNonlinearPlant")
    assert fmu.get("motor.J") == pytest.approx(load_builtin("inner").value("motor.J"))
    fmu.set(parameter_file=str(path))
    assert fmu.get("motor.J") == 0.025
    assert fmu.get("friction.coulomb") == 0.0  # exposed; absent from this model
    fmu.fmu.exitInitializationMode()
    assert fmu.get("motor.J") == 0.025


def test_a_parameter_the_model_does_not_have_fails_with_a_clear_error(raw):
    fmu = raw("InnerNonlinearPlant")
    fmu.set(**{"friction.coulomb": 0.01})
    with pytest.raises(FMICallException) as info:
        fmu.fmu.exitInitializationMode()
    assert info.value.status == 3
    assert any(status == 3 and "friction.coulomb: not a parameter of the model" in text
               for status, text in fmu.log), fmu.log


def test_setting_an_effect_parameter_adds_the_effect(raw):
    positions = []
    for torque in (0.0, 0.02):
        fmu = raw("InnerNonlinearPlant")
        fmu.set(initial_position=4.9, **({"effects.torque_bias.torque": torque}
                                         if torque else {}))
        fmu.fmu.exitInitializationMode()
        for k in range(20):
            fmu.fmu.doStep(k * DT, DT)
        positions.append(fmu.get("position"))
    assert positions[0] != positions[1]


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_a_non_finite_input_is_an_error_naming_the_variable(raw, value):
    fmu = raw("OuterFinalController")
    fmu.fmu.exitInitializationMode()
    with pytest.raises(FMICallException) as info:
        fmu.set(position=value)
    assert info.value.status == 3
    assert any(status == 3 and "input position" in text for status, text in fmu.log)


def test_a_failed_step_is_an_error(raw):
    fmu = raw("InnerLinearController")
    fmu.fmu.exitInitializationMode()
    with pytest.raises(FMICallException) as info:
        fmu.fmu.doStep(0.0, 0.005)
    assert info.value.status == 3
