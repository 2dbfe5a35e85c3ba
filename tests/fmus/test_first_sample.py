"""The first sample in every host (docs/fmu_hosts.md, "Outputs in initialisation mode"): a
controller FMU outputs its first sample's command in initialisation mode, for the inputs set
there; the project master propagates values there as libcosim and Ecos do, so a Jacobi run
applies that command over [0, T) (analysis/closed_loop.py's delayed timing); the flare FMU's
preview (``lead``). tests/fmus/test_hosts.py runs the same against libcosim and Ecos."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.closed_loop import simulate_closed_loop
from controllers import make_controller
from controllers.tuning_file import SHIPPED_TUNINGS, read_tuning_file
from models import make_plant
from models.flare import FlareSetpoint
from tests.support.fmu_driver import FmuDriver

INPUTS = [{"setpoint": 4.806, "position": 4.805, "setpoint_rate": 0.175,
           "setpoint_acceleration": -0.0278},
          {"setpoint": 4.81, "position": 4.805, "setpoint_rate": 0.17,
           "setpoint_acceleration": -0.0278}]
GAINS = {"kI": 5.0, "kV": 0.1, "kA": 0.2, "uC": 0.2, "tF": 0.008}


def _first(values: dict, gains: dict | None = None) -> float:
    controller = make_controller("inner", "final", "gimbal", values=gains)
    return controller.first_output(values["setpoint"], values["position"],
                                   values["setpoint_rate"], values["setpoint_acceleration"])


@pytest.mark.parametrize("kind", ["pythonfmu", "C"])
def test_a_controller_fmu_outputs_its_first_sample_in_initialisation(fmu_dir, c_fmu_dir,
                                                                     kind):
    """In initialisation mode the voltage is the first sample's command for the inputs set
    so far, and follows them; after initialisation it stays; the first doStep on the same
    inputs computes that sample (the Gauss-Seidel order's), the second the next one."""
    directory = fmu_dir if kind == "pythonfmu" else c_fmu_dir
    fmu = FmuDriver(directory, "InnerFinalController", lambda status, text: None)
    try:
        fmu.set(tuning="gimbal", **GAINS)
        for values in INPUTS:
            fmu.set(**values)
            assert fmu.get("voltage") == pytest.approx(_first(values, GAINS), abs=1e-12)
        assert abs(fmu.get("voltage")) > 1.0  # V: the first sample's kick
        fmu.fmu.exitInitializationMode()
        assert fmu.get("voltage") == pytest.approx(_first(INPUTS[1], GAINS), abs=1e-12)
        fmu.set(**INPUTS[0])  # after initialisation an input alone changes nothing
        assert fmu.get("voltage") == pytest.approx(_first(INPUTS[1], GAINS), abs=1e-12)
        controller = make_controller("inner", "final", "gimbal", values=GAINS)
        controller.reset(INPUTS[0]["setpoint"], INPUTS[0]["position"])
        for k, values in enumerate(INPUTS):
            fmu.set(**values)
            fmu.step(k * 0.01, 0.01)
            assert fmu.get("voltage") == pytest.approx(controller.update(*values.values()),
                                                       abs=1e-12)
    finally:
        fmu.fmu.terminate()
        fmu.fmu.freeInstance()


@pytest.mark.parametrize("kind", ["pythonfmu", "C"])
def test_the_flare_fmu_gives_rate_and_acceleration_lead_ahead(fmu_dir, c_fmu_dir, kind):
    """With lead = 25 ms the rates and accelerations are the set point's 25 ms later, the set
    points those of now; the inner rate drops to 0 25 ms before the set point reaches its
    soft limit inside the end of the travel (2.291 s)."""
    directory = fmu_dir if kind == "pythonfmu" else c_fmu_dir
    fmu = FmuDriver(directory, "FlareSetpoint", lambda status, text: None)
    flare, lead, h = FlareSetpoint(), 0.025, 0.01
    try:
        fmu.set(lead=lead)
        fmu.fmu.exitInitializationMode()
        for k in range(250):
            t = k * h
            names = ("inner", "outer", "inner_rate", "outer_rate", "inner_acceleration",
                     "outer_acceleration")
            got = [fmu.get(n) for n in names]
            want = [*flare(t), *flare.rate(t + lead), *flare.acceleration(t + lead)]
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=f"t = {t}")
            if 2.27 < t < 2.29:
                assert got[2] == 0.0 and flare.rate(t)[0] > 0.1
            fmu.step(t, h)
    finally:
        fmu.fmu.terminate()
        fmu.fmu.freeInstance()


def test_a_negative_lead_fails_initialisation_with_the_reason(fmu_dir, c_fmu_dir):
    from fmpy.fmi1 import FMICallException

    for directory in (fmu_dir, c_fmu_dir):
        log: list[str] = []
        fmu = FmuDriver(directory, "FlareSetpoint",
                        lambda status, text, log=log: log.append(text))
        try:
            fmu.set(lead=-0.01)
            with pytest.raises(FMICallException):
                fmu.fmu.exitInitializationMode()
            assert any("lead must be a finite number of seconds >= 0" in m for m in log), log
        finally:
            fmu.fmu.freeInstance()


def test_a_jacobi_run_applies_the_first_sample_from_the_start(fmu_dir):
    """gimbal run --algorithm jacobi: the master propagates values in initialisation and
    tells the controllers that each output acts a step late (delayed_host); their voltage
    at t = 0 is their first sample's command, which the plants get over [0, T), and their
    first step computes the second sample, which acts over [T, 2T):
    analysis/closed_loop.py's delayed timing, to 1e-9 rad over the demo. The Gauss-Seidel
    run's first voltage is the same command."""
    from cosim.master import run
    from cosim.scenario import load_scenario
    from tests.support.cli import FLARE

    scenario = load_scenario(FLARE)
    jacobi = run(scenario, algorithm="jacobi")
    seidel = run(scenario)
    lead = float(scenario.components["setpoint"].parameters.get("lead", 0.0))
    flare = FlareSetpoint()
    for index, axis in enumerate(("inner", "outer")):
        gains = read_tuning_file(SHIPPED_TUNINGS[axis], axis, "final")
        direct = simulate_closed_loop(
            make_plant(axis, "nonlinear"), make_controller(axis, "final", "gimbal",
                                                           values=gains),
            lambda t, i=index: flare(t)[i], 2.5, delay_samples=1, lead=lead,
            setpoint_rate=lambda t, i=index: flare.rate(t)[i],
            setpoint_acceleration=lambda t, i=index: flare.acceleration(t)[i])
        voltage = jacobi.column(f"{axis}_controller.voltage")
        assert voltage[0] == seidel.column(f"{axis}_controller.voltage")[0]
        np.testing.assert_allclose(voltage[:-1], direct.voltage[:-1], rtol=0, atol=1e-9)
        position = jacobi.column(f"{axis}_plant.position")
        assert np.max(np.abs(position - direct.position)) < 1e-9, axis
    assert abs(jacobi.column("inner_controller.voltage")[0]) > 1.0  # V: not the 0 V of old
    assert jacobi.column("inner_plant.position")[1] - 4.805 > 1e-4  # moved over [0, T)


def _inner_on_the_rig(late: list[float]) -> float:
    """The demo's inner gimbal (shipped tuning, the set point's preview) with the hardware
    FMU's real-time SAMPLE (``SAMPLE_LEAD`` before each step's end) and each step's voltage
    ``late[k]`` seconds late (analysis/closed_loop.py): its max mRMS (rad)."""
    import tomllib

    from hardware.link_defaults import SAMPLE_LEAD
    from tests.support.cli import FLARE

    lead = tomllib.loads(FLARE.read_text())["components"]["setpoint"]["parameters"]["lead"]
    flare = FlareSetpoint()
    gains = read_tuning_file(SHIPPED_TUNINGS["inner"], "inner", "final")
    run = simulate_closed_loop(
        make_plant("inner", "nonlinear"), make_controller("inner", "final", "gimbal",
                                                          values=gains),
        lambda t: flare(t)[0], 2.5, sample_lead=SAMPLE_LEAD, lead=lead, late=late,
        setpoint_rate=lambda t: flare.rate(t)[0],
        setpoint_acceleration=lambda t: flare.acceleration(t)[0])
    return run.max_mrms  # over k = 1..K, as the run's metrics.json (cosim/report.py)


#: a real-time step's voltage reaches the device this late after the step's scheduled start
#: (s): the feed-through group's doSteps and half a SETPOINT round trip (docs/performance.md)
SEND_DELAY = 0.5e-3


def test_the_inner_goal_holds_when_every_rig_step_is_equally_late():
    """Each step's command 1 ms late, every step alike: each still acts for one period,
    and the inner gimbal keeps the 2 mrad goal (Sect. 2.4.2)."""
    assert _inner_on_the_rig([SEND_DELAY + 1e-3] * 250) < 2.0e-3


def test_the_inner_goal_holds_when_the_rigs_second_step_is_late():
    """The second command 1 ms later than the others: the first command (a kick for the
    flare's rate step at t = 0) acts 1 ms longer. The tuner's ``late_second`` timing
    (analysis/tuning.py); the tuning of 2026-12-23 gave 4.8 mrad here."""
    late = [SEND_DELAY] * 250
    late[1] += 1e-3
    assert _inner_on_the_rig(late) < 2.0e-3


@pytest.mark.parametrize("boundary", [1, 2, 3])
@pytest.mark.parametrize("shift", [-0.5e-3, 0.3e-3, 1e-3])
def test_the_inner_goal_holds_when_one_of_the_first_commands_moves(boundary, shift):
    """Any one of the first three voltage boundaries (the kick's end, the brake's, the
    next) 0.5 ms early or 0.3 or 1 ms late, as an emulated board's round trip moves them
    (docs/performance.md): the tuning of 2026-12-23 gave 2.39 mrad for the kick's end
    0.3 ms late and 2.06 for the brake's 0.5 ms early."""
    late = [SEND_DELAY] * 250
    late[boundary] += shift
    assert _inner_on_the_rig(late) < 2.0e-3
