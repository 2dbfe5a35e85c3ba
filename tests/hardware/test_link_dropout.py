"""The scenario fault ``link_dropout`` against the virtual gimbal (`gimbal emulate` in its own
process): no SETPOINT reaches the device for the fault's duration, its watchdog turns the
drives off, and the run stops at the dropout's end with the device's fault, which the
criterion ``event("watchdog")`` expects; afterwards the device reports the drives off."""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from cli.main import main
from hardware import protocol as p
from hardware.link import GimbalLink, LinkError
from tests.support.emulator import emulator

ROOT = Path(__file__).resolve().parents[2]
ACCEPTANCE = ROOT / "scenarios" / "acceptance"
DROPOUT = ACCEPTANCE / "link_dropout.toml"


def device_status(url: str) -> p.Telemetry:
    """The device's telemetry now (a SAMPLE; a latched fault raises, the reply is kept)."""
    link = GimbalLink(url, timeout=1.0)
    link.open()
    try:
        link.handshake()
        try:
            return link.sample()
        except LinkError:
            assert link.last_telemetry is not None
            return link.last_telemetry
    finally:
        link.close()


def assert_watchdog_stop(out: Path, stop_time: float) -> dict:
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "failed" and metrics["failed_component"] == "hardware"
    assert "device fault WATCHDOG" in metrics["error"] and "drives off" in metrics["error"]
    assert metrics["stop_expected"] and metrics["passed"]
    assert "watchdog" in metrics["device_events"]
    assert metrics["criteria"][0]["value"] == 1.0 and metrics["criteria"][0]["pass"]
    with (out / "events.csv").open() as f:
        rows = list(csv.reader(f))[1:]
    assert [r[1] for r in rows] == ["link dropout", "link dropout", "device"]
    assert [float(r[0]) for r in rows] == [1.0, stop_time, stop_time]
    assert rows[0][2].startswith("fault link_dropout on hardware link until")
    assert "device fault WATCHDOG" in rows[2][2]
    return metrics


def test_link_dropout_trips_the_devices_watchdog_lockstep(fmu_dir, tmp_path):
    """Against a lockstep device, unpaced: a dropout of 1.0 s against a watchdog of 0.5 s
    (wide margins, so that a busy machine's stall between two set-points trips nothing
    else). A dropped step lasts its period on the wall clock: the device sees 1 s of
    silence. The run stops at the first exchange after the dropout (t = 2.0 s), exit 0."""
    scenario = dropout_variant(tmp_path, 1.0)
    with emulator(tmp_path) as device:
        code = main(["run", str(scenario), "--hardware", device.path, "--no-pace",
                     "--set", "hardware.watchdog=0.5", "--out", str(tmp_path / "out"),
                     "--junit", str(tmp_path / "r.xml")])
        telemetry = device_status(device.path)
        log = device.log()
    assert code == 0
    metrics = assert_watchdog_stop(tmp_path / "out", 2.0)
    assert metrics["steps_completed"] == 200
    assert "fault WATCHDOG latched, drives off" in log
    assert telemetry.status & p.Status.WATCHDOG and telemetry.status & p.Status.FAULT
    assert not telemetry.status & p.Status.ENABLED and telemetry.fault == p.Fault.WATCHDOG
    suite = ET.parse(tmp_path / "r.xml").getroot()[0]
    assert suite.get("failures") == "0" and suite.get("errors") == "0"


def test_a_signal_fault_and_a_condition_follow_the_hardware_swap(fmu_dir, tmp_path):
    """The encoder-freeze scenario against a lockstep device: the fault's connection
    becomes hardware.inner.position -> inner_controller.position, the condition on
    inner_plant.position reads hardware.inner.position; the recorded input is held from
    1.2 s to 1.5 s at the device's position of 1.2 s while the device's gimbal moves on
    along the path, as in the model-in-the-loop run. The controller's stale-measurement
    guard keeps it off the end stop: the device never trips LIMIT_SWITCH and the run
    ends at its stop time (docs/scenarios.md, the acceptance suite)."""
    import numpy as np

    from cosim.master import run
    from tests.support.emulator import hil

    scenario = tmp_path / "freeze.toml"
    scenario.write_text('[[events]]\nname = "far"\nwhen = "inner_plant.position > 4.9"\n'
                        'log = "beyond 4.9 rad"\n'
                        + (ACCEPTANCE / "encoder_freeze.toml").read_text()
                        .replace("../../controllers", str(ROOT / "controllers")))
    with emulator(tmp_path) as device:
        result = run(hil(device.path, scenario))
    assert result.failed_component is None and result.error is None, result.error
    t, x, u = (result.column(c) for c in ("time", "hardware.inner.position",
                                          "inner_controller.position"))
    assert t[-1] == pytest.approx(2.5)
    held = (t >= 1.2 - 1e-9) & (t < 1.5 - 1e-9)
    assert held.sum() == 30 and np.all(u[held] == x[np.isclose(t, 1.2)][0])
    assert np.ptp(x[held]) > 0.01  # the gimbal moved on while its input was held
    assert np.array_equal(u[~held], x[~held])
    assert x.max() < 5.135  # the travel's end (Sect. 2.4.2): no limit switch
    far = [e for e in result.events if e.event == "far"]
    assert far[0].time == t[np.argmax(x > 4.9)]


def dropout_variant(tmp_path: Path, duration: float) -> Path:
    """scenarios/acceptance/link_dropout.toml with a dropout of ``duration`` seconds."""
    scenario = tmp_path / "dropout.toml"
    scenario.write_text(DROPOUT.read_text().replace("duration = 0.15", f"duration = {duration}")
                        .replace("../../controllers", str(ROOT / "controllers")))
    return scenario


#: both gimbals held at 0 V where they rest (no controller: nothing a late real-time step
#: could drive into a device protection on a loaded machine), a link dropout at 1.0 s
HELD = """
[scenario]
name = "held"
stop_time = 2.0
step = 0.01
connections = ["steps.voltage -> inner_plant.voltage", "steps.voltage -> outer_plant.voltage"]
record = ["inner_plant.position", "outer_plant.position"]
criteria = ['event("watchdog")']

[[events]]
name = "link dropout"
at = 1.0
fault = { kind = "link_dropout", duration = 0.6 }

[components.steps]
fmu = "VoltageSteps"
parameters = { amplitude = 0.0 }

[components.inner_plant]
fmu = "InnerNonlinearPlant"
parameters = { initial_position = 4.805 }

[components.outer_plant]
fmu = "OuterNonlinearPlant"
parameters = { initial_position = 2.08 }

[hardware]
inner_plant = "inner"
outer_plant = "outer"
"""


@pytest.mark.realtime
def test_link_dropout_trips_the_devices_watchdog_in_real_time(fmu_dir, tmp_path):
    """A paced run against a real-time virtual gimbal, both gimbals held at 0 V: a dropout
    of 0.6 s against a watchdog of 0.4 s. The bound: the device measures the silence on its
    own clock from the last set-point; a stall of the loaded PC shorter than 0.4 s trips
    nothing before the dropout (the acceptance suite's 0.15 s against 0.1 s needs a machine
    without stalls of 100 ms), and the dropout's 0.6 s exceed the watchdog whatever the
    load (the link's reply timeout is 0.2 s, as in tests/hardware/test_hardware.py's run against a
    real-time device: the 50 ms default is the rig's, not a loaded machine's). The run stops
    at the first exchange after the dropout, t = 1.6 s."""
    scenario = tmp_path / "held.toml"
    scenario.write_text(HELD)
    with emulator(tmp_path, clock="realtime") as device:
        code = main(["run", str(scenario), "--hardware", device.path,
                     "--set", "hardware.watchdog=0.4", "--set", "hardware.timeout=0.2",
                     "--max-overruns", "250",
                     "--out", str(tmp_path / "out")])
        telemetry = device_status(device.path)
    assert code == 0
    assert_watchdog_stop(tmp_path / "out", 1.6)
    assert telemetry.fault == p.Fault.WATCHDOG and not telemetry.status & p.Status.ENABLED


@pytest.mark.slow
@pytest.mark.realtime
def test_gimbal_test_runs_the_acceptance_suite_against_gimbal_emulate(fmu_dir, tmp_path):
    """gimbal test scenarios/acceptance --hardware: every scenario runs against the device,
    the link dropout included (none skipped), each with its testsuite. (Their verdicts in
    real time on a loaded machine are not judged here; the dropout's are, above.)"""
    with emulator(tmp_path, clock="realtime") as device:
        code = main(["test", str(ACCEPTANCE), "--hardware", device.path, "--out",
                     str(tmp_path / "out"), "--junit", str(tmp_path / "a.xml")])
    suites = {s.get("name"): s for s in ET.parse(tmp_path / "a.xml").getroot()}
    assert sorted(suites) == ["acceptance_encoder_freeze", "acceptance_link_dropout",
                              "acceptance_outer_kp_step", "acceptance_position_noise"]
    assert all(s.get("skipped") == "0" for s in suites.values())
    for name in suites:
        assert (tmp_path / "out" / name / "metrics.json").is_file()
    assert code in (0, 1)
