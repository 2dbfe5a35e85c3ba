"""The move to the start (hardware/approach.py, docs/hardware.md): the servo against the
in-process virtual gimbal through a small in-test transport, then the hardware FMU and
`gimbal run --hardware` against `gimbal emulate` in its own process, and the documented run
end to end: a plain emulator, twice in a row, with one core kept busy."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from cli.main import main
from cosim.errors import ScenarioError
from cosim.scenario import load_scenario
from hardware import protocol as p
from hardware.approach import (
    ApproachError,
    ApproachSettings,
    ApproachTrace,
    approach,
    plan_problems,
)
from hardware.device import DeviceConfig, GimbalConfig, VirtualGimbal
from hardware.link import GimbalLink, LinkError, LinkFailure
from models.params import load_builtin
from tests.cpu_hog import (
    assert_kept_real_time_or_stopped_safely,
    free_core_share,
    one_core_busy,
)
from tests.test_cli_bad_input import THESIS_TUNING
from tests.test_hardware import FLARE, Emulator, emulator, run_cli

TRAVEL = {axis: (load_builtin(axis).value("travel.lower"), load_builtin(axis).value("travel.upper"))
          for axis in ("inner", "outer")}
#: where the flare scenario starts (its plants' initial_position, the set point at t = 0)
FLARE_START = {"inner": 4.805, "outer": 2.08}
#: where the flare scenario ends (the set point (2.9)/(2.10) at 2.5 s): a second run's start
FLARE_END = {"inner": 5.135, "outer": 1.934}
WIDE = {"inner": (4.7, 5.2), "outer": (1.8, 2.2)}
DEFAULTS = ApproachSettings()
#: the switches close this far beyond the travel (models/data/*.toml)
SWITCH_MARGIN = load_builtin("inner").value("sensors.limit_switch_margin")


class Wire:
    """A pyserial-like port straight into an in-process VirtualGimbal (lockstep: the device
    steps one period per SETPOINT, the wall clock does not matter)."""

    def __init__(self, device: VirtualGimbal):
        self.device, self.buffer = device, bytearray()

    def write(self, data: bytes) -> int:
        self.buffer += self.device.receive(data, time.monotonic())
        return len(data)

    @property
    def in_waiting(self) -> int:
        return len(self.buffer)

    def read(self, n: int = 1) -> bytes:
        out = bytes(self.buffer[:n])
        del self.buffer[:n]
        return out

    def close(self) -> None:
        pass


def session(start: dict[str, float], soft=None, inner_file=None):
    """A configured, enabled link to a lockstep virtual gimbal powered up at ``start``."""
    soft = soft or {a: TRAVEL[a] for a in TRAVEL}
    config = DeviceConfig(clock="lockstep", watchdog=0.0,
                          inner=GimbalConfig(inner_file, start["inner"]),
                          outer=GimbalConfig(initial_position=start["outer"]))
    device = VirtualGimbal(config)
    link = GimbalLink("in-test://")
    link.serial = Wire(device)
    link.handshake()
    link.disable()
    link.configure(p.Configuration(10_000, 0, 24.0, *soft["inner"], *soft["outer"]))
    link.clear_fault()
    link.enable()
    return device, link, link.exchange(0.0, 0.0)


def move(start, targets, soft=None, inner_file=None, **settings):
    device, link, first = session(start, soft, inner_file)
    trace = ApproachTrace()
    result = approach(link, first, targets, ApproachSettings(**settings), 0.01, False, trace)
    return device, result, np.array(trace.rows), trace


@pytest.mark.parametrize(("name", "start"), [
    ("power-on, mid-travel", {a: sum(TRAVEL[a]) / 2 for a in TRAVEL}),
    ("where a first run left it", FLARE_END),
    ("the other ends", {"inner": TRAVEL["inner"][1], "outer": TRAVEL["outer"][0]}),
])
def test_the_gimbals_get_to_the_flare_start(name, start):
    device, result, rows, trace = move(start, FLARE_START)
    assert result.moved
    for i, axis in enumerate(("inner", "outer")):
        assert abs(result.error[axis]) <= DEFAULTS.tolerance, (axis, result.error)
        assert result.start[axis] == pytest.approx(start[axis], abs=1e-4)
        position = rows[:, 1 + 5 * i]
        voltage, current = rows[:, 4 + 5 * i], rows[:, 5 + 5 * i]
        assert np.max(np.abs(voltage)) <= DEFAULTS.voltage_limit + 1e-12
        assert np.max(np.abs(current)) < 4.095  # never near the over-current trip
        # the reference never outruns the rate limit
        assert np.max(np.abs(np.diff(rows[:, 2 + 5 * i]))) <= DEFAULTS.rate_limit * 0.01 + 1e-12
        # the targets are ends of the travel: no overshoot to the limit switch
        lower, upper = TRAVEL[axis]
        assert lower - SWITCH_MARGIN / 2 < position.min() and \
            position.max() < upper + SWITCH_MARGIN / 2
        # it ends at rest, at 0 V
        assert voltage[-1] == 0.0
        assert abs(getattr(result.telemetry, axis).rate) < 0.01
    assert not device.faults
    distance = max(abs(FLARE_START[a] - start[a]) for a in TRAVEL)
    # generous: the move at the rate limit, the settling, slow servo tails on the models
    assert distance / DEFAULTS.rate_limit <= result.duration < distance / DEFAULTS.rate_limit + 5
    assert trace.columns[0] == "time" and len(trace.columns) == 11
    assert rows[-1, 0] == pytest.approx(result.duration)


def test_mid_travel_targets_are_reached_too():
    device, result, _, _ = move({"inner": 5.0, "outer": 1.9}, {"inner": 4.93, "outer": 1.99})
    assert all(abs(e) <= DEFAULTS.tolerance for e in result.error.values())
    assert not device.faults


def test_a_gimbal_already_there_is_not_moved():
    device, link, first = session(FLARE_START)
    exchanges = device.exchanges
    result = approach(link, first, FLARE_START, DEFAULTS, 0.01, False)
    assert not result.moved and result.duration == 0.0
    assert device.exchanges == exchanges  # not one SETPOINT more
    assert all(abs(e) <= DEFAULTS.tolerance for e in result.error.values())


def test_only_the_gimbals_asked_for_move():
    device, result, _, trace = move({"inner": 4.9, "outer": 2.0}, {"inner": 4.85})
    assert set(result.error) == {"inner"} and trace.columns[1] == "inner.position"
    assert device.gimbals["outer"].measured_position == pytest.approx(2.0, abs=1e-4)


def test_a_stuck_gimbal_is_refused():
    """A voltage cap below the inner gimbal's dead zone (3.14), 0.22 V: no motion."""
    with pytest.raises(ApproachError, match=r"inner gimbal stuck at 4\.9"):
        move({"inner": 4.9, "outer": 2.0}, {"inner": 4.805}, voltage_limit=0.1,
             stuck_time=0.5)


def test_a_move_too_slow_times_out():
    with pytest.raises(ApproachError, match=r"did not reach their start positions within 0\.5 s"):
        move({"inner": 5.0, "outer": 2.0}, FLARE_START, timeout=0.5)


def test_a_gimbal_held_by_its_end_stop_is_refused_as_stuck():
    """A start position beyond the end of the travel (soft limits wide open): the gimbal
    presses against its end stop (3.11) at the voltage cap, short of the switch: stuck."""
    target = TRAVEL["inner"][0] - 2 * SWITCH_MARGIN
    with pytest.raises(ApproachError, match="inner gimbal stuck"):
        move({"inner": 4.85, "outer": 2.0}, {"inner": target}, soft=WIDE)


def test_a_limit_switch_stops_the_move(tmp_path):
    """A target far beyond the end stop, the full drive voltage allowed (and a 30 A current
    sensor, so that the stall current does not trip the over-current protection first):
    the servo pushes the gimbal into its stop up to the limit switch, the device latches
    LIMIT_SWITCH, the link raises (the caller turns the drives off)."""
    params = load_builtin("inner").with_values({"drive.current_sensor_limit": 30.0}, "test")
    (tmp_path / "inner.toml").write_text(params.to_toml())
    with pytest.raises(LinkError) as caught:
        move({"inner": 4.85, "outer": 2.0}, {"inner": 4.6}, soft=WIDE,
             inner_file=tmp_path / "inner.toml", voltage_limit=24.0, current_limit=30.0,
             rate_limit=0.5, stuck_time=10.0)
    assert caught.value.reason is LinkFailure.FAULT and "LIMIT_SWITCH" in str(caught.value)


def test_targets_outside_the_soft_limits_are_refused_before_moving():
    soft = {a: TRAVEL[a] for a in TRAVEL}
    assert plan_problems(FLARE_START, soft) == []
    problems = plan_problems({"inner": 4.7, "outer": float("nan")}, soft)
    assert len(problems) == 2 and "inner start position 4.7 rad is outside" in problems[0]


def test_settings_are_checked():
    with pytest.raises(ValueError) as caught:
        ApproachSettings(rate_limit=0.0, timeout=float("inf"))
    assert "rate_limit" in str(caught.value) and "timeout" in str(caught.value)
    with pytest.raises(ValueError, match="above the drive's 24 V"):
        ApproachSettings(voltage_limit=30.0)


# -- the scenario's [hardware.approach] -------------------------------------------------------

def flare_with(tmp_path, table: str):
    path = tmp_path / "flare.toml"
    path.write_text(THESIS_TUNING.read_text() + table)  # no paths relative to the file
    return path


def test_hardware_approach_table_sets_the_fmu_parameters(fmu_dir, tmp_path):
    path = flare_with(tmp_path, "\n[hardware.approach]\nrate_limit = 0.05\ntimeout = 60\n")
    scenario = load_scenario(path, hardware="loop://")
    hw = scenario.components["hardware"].parameters
    assert hw["approach.rate_limit"] == 0.05 and hw["approach.timeout"] == 60.0
    # the targets: the replaced plants' initial_position
    assert hw["inner.approach"] and hw["inner.approach_target"] == FLARE_START["inner"]
    assert hw["outer.approach"] and hw["outer.approach_target"] == FLARE_START["outer"]
    # the command line wins over the file
    scenario = load_scenario(path, ["hardware.approach.rate_limit=0.02"], hardware="loop://")
    # (a --set is applied by the component loader: it lands in the parameters as well)
    assert scenario.components["hardware"].parameters["approach.rate_limit"] == 0.02
    assert scenario.hardware == {"inner_plant": "inner", "outer_plant": "outer"}
    assert load_scenario(path).hardware == scenario.hardware  # without --hardware: ignored


def test_hardware_approach_table_problems_are_listed(fmu_dir, tmp_path):
    path = flare_with(tmp_path, "\n[hardware.approach]\nrate = 0.05\ntolerance = -1\n")
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path, hardware="loop://")
    text = "\n".join(caught.value.problems)
    assert "hardware.approach.rate: unknown key" in text
    assert "hardware.approach.tolerance: expected a positive number" in text


# -- against `gimbal emulate` ------------------------------------------------------------------

def test_run_moves_to_the_start_and_reports_it(fmu_dir, tmp_path, capsys):
    """A lockstep emulator powered up mid-travel (no initial positions): the run moves the
    gimbals to the flare start, writes approach.csv apart from results.csv, reports the
    move in metrics.json; a second run against the same device starts where the first
    left the gimbals and passes as well."""
    with emulator(tmp_path, gimbals="") as device:
        for run in (1, 2):
            code, metrics, rows = run_cli(tmp_path, device)
            out = capsys.readouterr().out
            assert code == 0, metrics["error"]
            assert metrics["status"] == "completed" and len(rows) == 252
            move = metrics["approach"]
            assert move["duration_s"] > 1.0, run
            assert all(abs(e) <= DEFAULTS.tolerance for e in move["final_error_rad"].values())
            trace = (tmp_path / "out" / "approach.csv").read_text().splitlines()
            assert trace[0].startswith("time,inner.position,inner.reference,inner.target")
            assert len(trace) - 1 == round(move["duration_s"] / 0.01) + 1
            # the scenario's time axis starts at 0 after the move
            assert rows[1].split(",")[0] == "0.0"
            # the operator's view came before the run's first line of results
            assert "the gimbals are at: inner" in out and "move to the start: inner" in out
            assert out.index("move to the start: inner") < out.index("max mRMS")
            assert "limits: drive +-24 V" in out
    assert metrics["passed"]


def test_a_refused_move_stops_the_run_with_the_drives_off(fmu_dir, tmp_path):
    with emulator(tmp_path, gimbals="") as device:
        code, metrics, _ = run_cli(tmp_path, device, "--set",
                                      "hardware.approach.voltage_limit=0.1", "--set",
                                      "hardware.approach.stuck_time=0.5")
        log = device.log()
    assert code == 1 and metrics["status"] == "failed" and metrics["steps_completed"] == 0
    assert "move to the start refused" in metrics["error"] and "stuck" in metrics["error"]
    assert "drives off" in metrics["error"]
    assert "DISABLE" in log.rsplit("ENABLE OK", 1)[1]
    assert (tmp_path / "out" / "approach.csv").exists()
    assert metrics["approach"]["duration_s"] is None  # never started the scenario


# -- the documented run, end to end ------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.realtime
def test_documented_run_against_a_plain_emulator_twice_under_load(fmu_dir, tmp_path, capsys):
    """`gimbal emulate` with its default settings (realtime, powered up mid-travel), then
    `gimbal run scenarios/flare_final_mil.toml --hardware URL` twice in a row, with one
    core kept busy: both pass their criteria and track like the model-in-the-loop run."""
    assert main(["run", str(FLARE), "--out", str(tmp_path / "mil")]) == 0
    mil = json.loads((tmp_path / "mil" / "metrics.json").read_text())["max_mrms"]["outer"]
    outer = []
    (tmp_path / "plain").mkdir()
    with one_core_busy():
        device = Emulator(tmp_path / "plain", "")  # an empty device.toml: the defaults
        try:
            for run in (1, 2):
                out = tmp_path / f"run{run}"
                share = free_core_share()
                # default settings: the link's, the watchdog's and the overrun budget
                code = main(["run", str(FLARE), "--hardware", device.path, "--out", str(out)])
                metrics = json.loads((out / "metrics.json").read_text())
                said = str((run, metrics["error"], capsys.readouterr()))
                if not assert_kept_real_time_or_stopped_safely(metrics, share, said):
                    return  # loaded beyond the hog: stopped safely (tests/cpu_hog.py)
                assert code == 0, said
                assert metrics["passed"] and metrics["approach"]["duration_s"] > 1.0
                assert all(abs(e) <= DEFAULTS.tolerance
                           for e in metrics["approach"]["final_error_rad"].values())
                outer.append(metrics["max_mrms"]["outer"])
        finally:
            device.stop()
    print(f"outer max mRMS: model-in-the-loop {mil * 1e3:.3f} mrad, rig runs "
          + ", ".join(f"{v * 1e3:.3f}" for v in outer) + " mrad")
    for value in outer:
        assert abs(value - mil) < 0.3e-3, (value, mil)
