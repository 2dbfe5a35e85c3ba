"""Hardware in the loop against the virtual gimbal (`gimbal emulate` in its own process,
talking over a pseudo-terminal): the swap equivalence, a real-time run, and every fault of
the issue, each ending with no hang, a clear message, the drives off and the results so
far on disk."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cli.main import main
from cosim.master import run
from cosim.report import evaluate
from cosim.scenario import load_scenario
from hardware.device_clock import SAMPLE_DEVICE_TIME, SETPOINT_DEVICE_TIME
from hardware.link import GimbalLink, LinkError, LinkFailure
from hardware.link_defaults import SAMPLE_LEAD, SEND_OFFSET
from hardware.realtime import OVERRUN_PERIODS, OVERRUN_SHARE, Pacer
from models.params import load_builtin
from models.sensors import sensors_of
from tests.support.cli import FLARE, ROOT
from tests.support.cpu_hog import MachineState, assert_kept_real_time_or_stopped_safely
from tests.support.emulator import assert_completed, assert_failed_safely, emulator, hil, run_cli

STEP_TEST = ROOT / "scenarios" / "step_test_inner.toml"
COUNTS = int(load_builtin("inner").value("sensors.encoder_counts"))
QUANTUM = sensors_of(load_builtin("inner"))[0].resolution


def test_link_session_against_the_emulator(fmu_dir, tmp_path):
    with emulator(tmp_path) as device:
        link = GimbalLink(device.path, timeout=1.0)
        link.open()
        try:
            info = link.handshake()
            assert info.counts_per_rev == COUNTS and info.amps_per_count == pytest.approx(0.002)
            link.disable()
            telemetry = link.exchange(0.0, 0.0)  # not enabled: drives off, a clear error
        except LinkError as exc:
            assert exc.reason is LinkFailure.RESET  # not configured yet: reported as a reset
        else:
            raise AssertionError(f"an unconfigured device answered {telemetry}")
        finally:
            link.close()


def test_swap_equivalence_lockstep(fmu_dir, tmp_path):
    """flare_final_mil model-in-the-loop (plants quantising their position like the encoder)
    and against the virtual gimbal in lockstep with the same models: the trajectories are
    equal within encoder quantisation."""
    mil = run(load_scenario(FLARE, [f"inner_plant.encoder_counts={COUNTS}",
                                    f"outer_plant.encoder_counts={COUNTS}"]))
    with emulator(tmp_path) as device:
        result = run(hil(device.path), timed=("hardware",))
    assert mil.completed and result.completed, result.error
    for axis in ("inner", "outer"):
        a = mil.column(f"{axis}_plant.position")
        b = result.column(f"hardware.{axis}.position")
        assert np.ptp(a) > 0.1
        assert np.max(np.abs(a - b)) <= QUANTUM * (1 + 1e-9), axis
        v_mil, v_hil = mil.column(f"{axis}_controller.voltage"), \
            result.column(f"{axis}_controller.voltage")
        assert np.max(np.abs(v_mil - v_hil)) < 1e-9
    assert result.timing["component_step_time"]["hardware"]["count"] == 250
    assert np.all(result.column("hardware.round_trip")[1:] > 0)
    # the device's own clock: a lockstep device steps one period per SETPOINT, and without
    # a SAMPLE the outputs are the SETPOINT's reply
    arrived = result.column(f"hardware.{SETPOINT_DEVICE_TIME}")
    assert np.isnan(arrived[0]) and arrived[1] == 0.0
    np.testing.assert_allclose(np.diff(arrived[1:]), 0.01, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(result.column(f"hardware.{SAMPLE_DEVICE_TIME}")[1:],
                                  arrived[1:])


@pytest.mark.slow
@pytest.mark.realtime
def test_real_time_run_keeps_the_overrun_budget_and_the_thesis_criterion(fmu_dir, tmp_path):
    """flare_final_mil paced in real time at 100 Hz against the realtime virtual gimbal,
    with the overrun budget of ``gimbal run`` (hardware/realtime.py: at most 2 % of the 250
    steps, 5, more than half a period late, none 5 periods late; one more stops the run):
    it completes and the outer gimbal stays below 2.00 mrad. The bound holds with a core
    free for the run (make test runs the real-time tests alone; a step takes a few ms of its
    10 ms; the overruns measured under a CPU hog are in docs/performance.md); on a machine
    loaded beyond that (the share of a core measured just before the run) the run may
    instead have stopped safely on the budget, and nothing else (tests/support/cpu_hog.py)."""
    with emulator(tmp_path, clock="realtime") as device:
        # a shared test machine may stall a process for tens of ms: generous link and
        # watchdog timeouts here (the fault tests check those paths)
        scenario = hil(device.path, realtime=True, watchdog=0.5, timeout=0.2)
        machine = MachineState.now()
        result = run(scenario, pacer=Pacer(scenario.step), timed=("hardware",))
    metrics = evaluate(result)
    if not assert_kept_real_time_or_stopped_safely(metrics, machine, str(result.error)):
        return
    assert metrics["criteria"][0]["pass"], metrics["max_mrms"]
    # each position was measured by the SAMPLE, sample_lead (4 ms) before its row, and the
    # errors compare it with the set point then: numpy's interpolation of the recorded set
    # point at the recorded instants gives metrics.json's max mRMS
    t, at = result.column("time"), result.column("hardware.sample_time")
    after = at[1:] - (t[1:] - SAMPLE_LEAD)  # the SAMPLE is never early, seldom late
    assert np.all(after > 0.0) and np.median(after) < 1e-3, (at[1:5], t[1:5])
    # (a step that started late measures late: within its row's step, as metrics.json)
    within = np.clip(at[1:], t[:-1], t[1:])
    for axis in ("inner", "outer"):
        sp = np.interp(within, t, result.column(f"setpoint.{axis}"))
        e = sp - result.column(f"hardware.{axis}.position")[1:]
        window = metrics["mrms_window_samples"]
        mrms = [np.sqrt(np.mean(e[max(0, k - window + 1):k + 1] ** 2)) for k in range(e.size)]
        assert max(mrms) == pytest.approx(metrics["max_mrms"][axis], rel=1e-9), axis
    # on the device's own clock (the realtime virtual gimbal's wall clock): the SETPOINTs
    # arrive a period apart and each SAMPLE period - sample_lead - send_offset after its
    # step's SETPOINT (medians: a step delayed by the machine moves one pair, not the rest)
    arrived = result.column(f"hardware.{SETPOINT_DEVICE_TIME}")[1:]
    sampled = result.column(f"hardware.{SAMPLE_DEVICE_TIME}")[1:]
    assert abs(np.median(np.diff(arrived)) - scenario.step) < 0.5e-3
    lead = scenario.step - SAMPLE_LEAD - SEND_OFFSET  # the defaults, which hil() keeps
    assert abs(np.median(sampled - arrived) - lead) < 1e-3, np.median(sampled - arrived)
    timing = metrics["timing"]
    assert timing["steps"] == 250
    assert timing["max_overruns"] == int(OVERRUN_SHARE * 250) == 5
    assert timing["late_overruns"] <= timing["max_overruns"]
    assert timing["overrun_worst_s"] < OVERRUN_PERIODS * scenario.step


@pytest.mark.parametrize(("fault", "expect"), [
    ("garbage_before = [10, 20]", 2),
    ("flip_bit = [30]", 1),
    ("truncate = [40]", 1),
])
def test_a_few_corrupted_frames_are_survived(fmu_dir, tmp_path, capsys, fault, expect):
    """Garbage between frames, a flipped bit, a truncated frame: the decoder resynchronises,
    the lost reply is retransmitted, the run completes and says what it met."""
    with emulator(tmp_path, extra=f"[faults]\n{fault}") as device:
        code, metrics, rows = run_cli(tmp_path, device)
    assert_completed(code, metrics)
    assert len(rows) == 252
    out = capsys.readouterr().out
    link = next(line for line in out.splitlines() if "link:" in line)
    counted = [int(w) for w in link.replace(",", "").split() if w.isdigit()]
    assert counted[1] >= 1 or counted[2] >= 1, link  # corrupted frames or retransmissions
    assert sum(counted[1:3]) >= expect


@pytest.mark.parametrize(("fault", "words", "steps"), [
    ("garbage_before = " + str(list(range(5, 200))), "corrupted frames", 5),
    ("drop = [50]", "no reply to SETPOINT", 49),
    ("reset_at = 60", "device reset", 59),
    ("repeat_seq = [70]", "repeated sequence number", 69),
    ("stale_ack = [80]", "acknowledges seq", 79),
])
def test_link_faults_stop_the_run_safely(fmu_dir, tmp_path, fault, words, steps):
    with emulator(tmp_path, extra=f"[faults]\n{fault}") as device:
        code, metrics, rows = run_cli(tmp_path, device)
    assert_failed_safely(code, metrics, rows, device, words, steps)


def test_limit_switch_stops_the_run_with_the_drives_off(fmu_dir, tmp_path):
    """A step test that drives the inner gimbal into its stop: the device's limit switch
    cuts the drives and the run stops naming it. (A 30 A current sensor, so that the stall
    current does not trip the over-current protection first.)"""
    params = load_builtin("inner").with_values({"drive.current_sensor_limit": 30.0}, "test")
    (tmp_path / "inner.toml").write_text(params.to_toml())
    gimbals = ('[gimbals.inner]\nparameter_file = "inner.toml"\ninitial_position = 5.0\n'
               "[gimbals.outer]\ninitial_position = 2.0\n")
    with emulator(tmp_path, gimbals=gimbals) as device:
        code, metrics, rows = run_cli(tmp_path, device, "--set", "steps.amplitude=3.0",
                                      "--set", "steps.on_time=1.0", scenario=STEP_TEST)
    assert_failed_safely(code, metrics, rows, device, "LIMIT_SWITCH", 5)
    assert "EVENT LIMIT_SWITCH inner" in device.log()


@pytest.mark.realtime
def test_device_killed_mid_run(fmu_dir, tmp_path):
    """The device process dies at step 50 of a real-time run (killed from the master's
    progress callback, so that a slow start-up on a busy machine does not move it): the
    next exchange gets no reply (or the port is gone); the run stops within the timeouts,
    naming it."""
    killed = []

    def kill_at_step_50(n: int, steps: int, wall: float) -> None:
        if n >= 50 and not killed:
            device.process.kill()
            killed.append(n)

    with emulator(tmp_path, clock="realtime") as device:
        scenario = hil(device.path, realtime=True)
        started = time.monotonic()
        result = run(scenario, progress=kill_at_step_50, progress_every=10,
                     pacer=Pacer(scenario.step, max_overruns=250))
    assert killed, "the run never reached step 50"
    assert not result.completed and result.failed_component == "hardware"
    assert any(w in result.error for w in ("no reply", "lost port")), result.error
    assert 50 <= len(result.data) < 250
    # the timeouts (0.05 s, one retransmission) are far below this; the bound only
    # catches a hang
    assert time.monotonic() - started < 60


@pytest.mark.realtime
def test_pc_killed_mid_run_the_device_watchdog_turns_the_drives_off(fmu_dir, tmp_path):
    """The PC process is killed (SIGKILL: no terminate, no DISABLE): the device's own
    watchdog turns the drives off within its timeout, measured on the device's clock."""
    with emulator(tmp_path, clock="realtime") as device:
        pc = subprocess.Popen([sys.executable, "-m", "cli.main", "run", str(FLARE),
                               "--hardware", device.path, "--set", "hardware.watchdog=0.1",
                               "--set", "hardware.timeout=0.2", "--max-overruns", "250",
                               "--out", str(tmp_path / "out")], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + 30
            while "ENABLE OK" not in device.log() and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.5)  # mid-run
            pc.send_signal(signal.SIGKILL)
            pc.wait(10)
            deadline = time.monotonic() + 10
            while "watchdog:" not in device.log() and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            if pc.poll() is None:
                pc.kill()
                pc.wait(10)
        log = device.log()
    watchdog = [line for line in log.splitlines() if "watchdog:" in line]
    assert watchdog, f"no watchdog trip; device log:\n{log}\nPC output:\n{pc.stdout.read()}"
    line = watchdog[0]
    gap_ms = float(re.search(r"\(([\d.]+) ms, timeout", line).group(1))
    assert gap_ms <= 100.0 + 10.0  # the timeout plus one period of the device's loop
    assert "fault WATCHDOG latched, drives off" in log


def test_loop_url_fails_cleanly_without_a_device(fmu_dir, tmp_path):
    """loop:// echoes the PC's own frames: the handshake sees its HELLO come back and the
    hardware FMU reports it as a protocol error at the first step, without hanging."""
    scenario = load_scenario(FLARE, hardware="loop://")
    result = run(scenario)
    assert not result.completed and result.failed_component == "hardware"
    assert "initialisation failed" in result.error and "loop://" in result.error


def test_gimbal_emulate_cli_reports_a_bad_config(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[device]\nclock = "sometimes"\n')
    assert main(["emulate", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "clock" in err and "Traceback" not in err
