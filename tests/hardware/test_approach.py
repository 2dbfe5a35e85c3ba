"""The move to the start (hardware/approach.py, docs/hardware.md): the servo against the
in-process virtual gimbal through a small in-test transport, then the hardware FMU and
`gimbal run --hardware` against `gimbal emulate` in its own process, and the documented run
end to end: a plain emulator, twice in a row, with one core kept busy."""

from __future__ import annotations

import json
import re
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cli.main import main
from cosim.errors import ScenarioError
from cosim.scenario import load_scenario
from hardware import protocol as p
from hardware.approach import (
    GAINS,
    ApproachError,
    ApproachSettings,
    ApproachTrace,
    approach,
    plan_problems,
)
from hardware.device import DeviceConfig, GimbalConfig, VirtualGimbal
from hardware.device_config import parse_device_config
from hardware.link import GimbalLink, LinkError, LinkFailure
from hardware.link_defaults import WATCHDOG
from models.params import load_builtin
from models.sensors import Encoder
from tests.support.cli import FLARE, THESIS_TUNING
from tests.support.cpu_hog import (
    MachineState,
    assert_kept_real_time_or_stopped_safely,
    one_core_busy,
)
from tests.support.emulator import Emulator, assert_completed, emulator, run_cli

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


def session(start: dict[str, float], soft=None, inner_file=None, effects=None,
            config: DeviceConfig | None = None):
    """A configured, enabled link to a lockstep virtual gimbal powered up at ``start``,
    with ``effects`` (``{axis: {effect: {parameter: value}}}``) the PC side does not know;
    or to one of ``config`` (its clock and watchdog made lockstep and off)."""
    soft = soft or {a: TRAVEL[a] for a in TRAVEL}
    effects = effects or {}
    if config is None:
        config = DeviceConfig(
            inner=GimbalConfig(inner_file, start["inner"], effects.get("inner", {})),
            outer=GimbalConfig(initial_position=start["outer"],
                               effects=effects.get("outer", {})))
    device = VirtualGimbal(replace(config, clock="lockstep", watchdog=0.0))
    link = GimbalLink("in-test://")
    link.serial = Wire(device)
    link.handshake()
    link.disable()
    link.configure(p.Configuration(10_000, 0, 24.0, *soft["inner"], *soft["outer"]))
    link.clear_fault()
    link.enable()
    return device, link, link.exchange(0.0, 0.0)


def move(start, targets, soft=None, inner_file=None, effects=None, config=None,
         link_out: list | None = None, **settings):
    device, link, first = session(start, soft, inner_file, effects, config)
    if link_out is not None:
        link_out.append(link)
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
        # it ends at rest, held by the integral: with no load on the gimbal, within the
        # dead zone (3.14)/(3.25), so unpowered in effect, as a model-in-the-loop plant starts
        assert abs(voltage[-1]) < load_builtin(axis).value("input.dead_zone")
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


# -- a steady load: what holds a gimbal at its start ------------------------------------------

DOCS = Path(__file__).resolve().parents[2] / "docs" / "hardware.md"


def documented_device_toml() -> str:
    """docs/hardware.md's example ``device.toml`` (with the harness spring), as written."""
    text = DOCS.read_text(encoding="utf-8")
    start = text.index("```toml\n[device]") + len("```toml\n")
    return text[start:text.index("```", start)]


def spring(stiffness, rest):
    return {"harness_spring": {"stiffness": stiffness, "rest_position": rest}}


def bias(torque):
    return {"torque_bias": {"torque": torque}}


def stribeck(torque, velocity):
    return {"stribeck_friction": {"torque": torque, "velocity": velocity}}


#: (axis, start, target, effect): each effect from below and from above the target, so that
#: the load opposes the move once and helps it once (a spring pulls towards its rest
#: position, a torque bias one way; Stribeck friction opposes either way)
LOADS = {
    "outer spring, from below": ("outer", 1.95, 2.03, spring(0.08, 1.95)),
    "outer spring, from above": ("outer", 2.075, 2.03, spring(0.08, 1.95)),
    "outer torque bias, from below": ("outer", 1.9, 2.0, bias(0.006)),
    "outer torque bias, from above": ("outer", 2.06, 2.0, bias(0.006)),
    "outer Stribeck friction, from below": ("outer", 1.9, 2.0, stribeck(0.01, 0.01)),
    "outer Stribeck friction, from above": ("outer", 2.06, 2.0, stribeck(0.01, 0.01)),
    "inner spring, from below": ("inner", 4.9, 5.0, spring(0.05, 4.85)),
    "inner spring, from above": ("inner", 5.1, 5.0, spring(0.05, 4.85)),
    "inner torque bias, from below": ("inner", 4.9, 5.0, bias(-0.005)),
    "inner torque bias, from above": ("inner", 5.1, 5.0, bias(-0.005)),
    "inner Stribeck friction, from below": ("inner", 4.9, 5.0, stribeck(0.01, 0.01)),
    "inner Stribeck friction, from above": ("inner", 5.1, 5.0, stribeck(0.01, 0.01)),
}
MIDDLE = {a: sum(TRAVEL[a]) / 2 for a in TRAVEL}
#: how long the last SETPOINT is held in the checks below (s): as long as the device's
#: watchdog lets one stand, so at least any gap before the scenario's first step
HOLD = WATCHDOG


def held(link, axis: str, voltage: float, seconds: float) -> np.ndarray:
    """Positions (rad) of ``axis`` while ``voltage`` is sent every period for ``seconds``
    (the other gimbal at 0 V)."""
    encoder = Encoder(link.info.counts_per_rev)
    out = []
    for _ in range(round(seconds / 0.01)):
        t = link.exchange(*(voltage if a == axis else 0.0 for a in ("inner", "outer")))
        out.append(encoder.position(getattr(t, axis).position_counts))
    return np.array(out)


def check_settled_and_held(device, link, result, rows, trace, axis, target, steady: bool):
    assert result.moved and abs(result.error[axis]) <= DEFAULTS.tolerance, result.error
    assert not device.faults
    voltage = rows[:, trace.columns.index(f"{axis}.voltage")]
    current = rows[:, trace.columns.index(f"{axis}.current")]
    assert np.max(np.abs(voltage)) <= DEFAULTS.voltage_limit + 1e-12  # the caps hold
    assert np.max(np.abs(current)) < 4.095
    # the last SETPOINT (what held it for settle_time) keeps holding it: it stays there
    positions = held(link, axis, voltage[-1], HOLD)
    assert np.max(np.abs(target - positions)) <= DEFAULTS.tolerance, voltage[-1]
    if steady:
        # it carries the load: beyond the dead zone, and 0 V lets the load pull it away
        assert abs(voltage[-1]) > load_builtin(axis).value("input.dead_zone")
        released = held(link, axis, 0.0, 0.5)
        assert np.max(np.abs(target - released)) > 4 * DEFAULTS.tolerance


def test_the_documented_harness_spring_is_held_at_the_flare_start():
    """docs/hardware.md's device.toml, the outer gimbal where its harness spring left it in
    real time before the run (near the spring's rest position, 1.95 rad): the move brings
    it to the flare start, 2.08 rad, and holds it there against the spring's 6.5 mN.m."""
    config = parse_device_config(documented_device_toml(), "docs/hardware.md")
    assert config.outer.effects == spring(0.05, 1.95)
    config = replace(config, outer=replace(config.outer, initial_position=1.955))
    links: list = []
    device, result, rows, trace = move(None, FLARE_START, config=config, link_out=links)
    check_settled_and_held(device, links[0], result, rows, trace, "outer", FLARE_START["outer"],
                           steady=True)
    assert result.duration < 0.125 / DEFAULTS.rate_limit + 5


@pytest.mark.parametrize("name", list(LOADS))
def test_a_steady_load_or_friction_is_held_at_the_start(name):
    """A spring, a torque bias (the integral is what carries them, kept once the gimbal has
    arrived) and Stribeck friction (break-away above the sliding friction: the hunting an
    integral can start), each from both sides: the gimbal settles within the tolerance and
    stays there under the last SETPOINT."""
    axis, start, target, effect = LOADS[name]
    other = "outer" if axis == "inner" else "inner"
    links: list = []
    device, result, rows, trace = move({axis: start, other: MIDDLE[other]}, {axis: target},
                                       effects={axis: effect}, link_out=links)
    check_settled_and_held(device, links[0], result, rows, trace, axis, target,
                           steady="stribeck_friction" not in effect)


def test_a_gimbal_that_gets_there_but_cannot_stay_is_refused_saying_so():
    """A periodic torque of 20 mN.m at 2 Hz on the outer gimbal (the ``vibration`` effect: a
    pump on the rig's frame), more than the servo can hold still against: the gimbal gets
    there, is shaken off again, and the refusal says that it was there, how far off it was
    at the end and which way."""
    links: list = []
    vibration = {"vibration": {"amplitude": 0.02, "frequency": 2.0, "phase": 0.0}}
    with pytest.raises(ApproachError) as caught:
        move({"inner": MIDDLE["inner"], "outer": 1.9}, {"outer": 2.0},
             effects={"outer": vibration}, link_out=links, timeout=5.0)
    message = str(caught.value)
    found = re.fullmatch(r"the gimbals did not settle at their start positions within 5 s: "
                         r"outer reached it at (\d+\.\d) s, but did not stay within 0\.25 "
                         r"mrad: (pulled back|carried past) by (\d+\.\d\d) mrad, with "
                         r"[+-]\d\.\d\d V at the end", message)
    assert found, message
    encoder = Encoder(links[0].info.counts_per_rev)
    away = 2.0 - encoder.position(links[0].sample().outer.position_counts)
    assert float(found.group(3)) == pytest.approx(abs(away) * 1e3, abs=0.01)
    assert found.group(2) == ("pulled back" if away > 0 else "carried past")  # from below
    assert 0.5 < float(found.group(1)) < 5  # the move itself takes 1 s at the rate limit


def _closed_loop_poles(axis: str, gains: tuple[float, float, float]) -> np.ndarray:
    """Poles (1/s) of the servo's loop, linear and without the dead zone or the load
    torques: the motor (R, K, J, B of the parameter file), its input filter, a zero-order
    hold over the 10 ms period and the servo's PID with the derivative from successive
    positions."""
    from scipy.linalg import expm

    v = load_builtin(axis).value
    R, K, J, B, a = v("motor.R"), v("motor.K"), v("motor.J"), v("motor.B"), \
        2 * np.pi * v("input.filter_hz")
    T = 0.01
    A = np.array([[0, 1, 0], [0, -(B + K * K / R) / J, K / (R * J)], [0, 0, -a]])
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3] = A * T, [0, 0, a * T]
    E = expm(M)
    kp, ki, kd = gains

    def step(z):  # z: theta, omega, filtered voltage, integral, previous theta
        theta, omega, uf, integral, previous = z
        integral = integral - ki * theta * T
        u = -kp * theta + integral - kd * (theta - previous) / T
        x = E[:3, :3] @ [theta, omega, uf] + E[:3, 3] * u
        return np.array([*x, integral, theta])

    closed = np.column_stack([step(col) for col in np.eye(5)])
    z = np.linalg.eigvals(closed)
    return np.log(z[np.abs(z) > 1e-9].astype(complex)) / T


@pytest.mark.parametrize("axis", ["inner", "outer"])
def test_the_servo_gains_give_a_damped_loop(axis):
    """The hold carries a load with the PID's linear loop: it must be well damped, or the
    gimbal hunts about its start (the gains before gave 0.29 inner, 0.26 outer here, and
    less with the device's rate, whose filter lags)."""
    poles = _closed_loop_poles(axis, GAINS[axis])
    damping = -poles.real / np.abs(poles)
    assert np.all(damping > 0.7), poles
    assert np.all(poles.real < -0.5), poles  # and not slow: settled within some seconds


def test_a_stuck_gimbal_is_refused():
    """A voltage cap below the inner gimbal's dead zone (3.14), 0.22 V: no motion."""
    with pytest.raises(ApproachError, match=r"inner gimbal stuck at 4\.9"):
        move({"inner": 4.9, "outer": 2.0}, {"inner": 4.805}, voltage_limit=0.1,
             stuck_time=0.5)


def test_a_move_too_slow_times_out():
    with pytest.raises(ApproachError) as caught:
        move({"inner": 5.0, "outer": 2.0}, FLARE_START, timeout=0.5)
    assert re.fullmatch(r"the gimbals did not settle at their start positions within 0\.5 s: "
                        r"inner \d+\.\d\d mrad away, never within 0\.25 mrad; "
                        r"outer \d+\.\d\d mrad away, never within 0\.25 mrad",
                        str(caught.value)), str(caught.value)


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
            assert_completed(code, metrics)
            assert len(rows) == 252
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

def documented_runs_twice(device: Emulator, tmp_path, capsys) -> tuple[list, bool]:
    """`gimbal run scenarios/flare_final_mil.toml --hardware URL` twice in a row against
    ``device``, with the default settings (the link's, the watchdog's, the overrun budget):
    each completed run's exit code, metrics.json and output, once checked that its move to
    the start ended within the tolerance; and whether both completed (False: a run loaded
    beyond a free core stopped safely instead, tests/support/cpu_hog.py, and the runs end there)."""
    runs = []
    for run in (1, 2):
        out = tmp_path / f"run{run}"
        machine = MachineState.now()
        code = main(["run", str(FLARE), "--hardware", device.path, "--out", str(out)])
        metrics = json.loads((out / "metrics.json").read_text())
        said = str((run, code, metrics["error"], capsys.readouterr()))
        if not assert_kept_real_time_or_stopped_safely(metrics, machine, said):
            return runs, False
        move = metrics["approach"]
        assert move["duration_s"] > 0.0, said  # it was moved (the defaults: mid-travel)
        assert all(abs(e) <= DEFAULTS.tolerance for e in move["final_error_rad"].values()), \
            said
        runs.append((code, metrics, said))
    return runs, True


@pytest.mark.slow
@pytest.mark.realtime
def test_documented_run_against_a_plain_emulator_twice_under_load(fmu_dir, tmp_path, capsys):
    """`gimbal emulate` with its default settings (realtime, powered up mid-travel), then
    `gimbal run scenarios/flare_final_mil.toml --hardware URL` twice in a row, with one
    core kept busy: both complete, their exit code is their criteria's, both gimbals pass
    their criteria (the thesis's 2 mrad, issue 23: the shipped inner tuning holds the rig's
    timings, docs/tuning.md) and the outer gimbal tracks like the model-in-the-loop run.
    A completed run kept the overrun budget, whose late steps the tuning's jitter timing
    covers (its worst plant corner 1.39 mrad; the rig's plant is the nominal one)."""
    # the model-in-the-loop run as the outer gimbal's reference
    main(["run", str(FLARE), "--out", str(tmp_path / "mil")])
    assert json.loads((tmp_path / "mil" / "metrics.json").read_text())["status"] == "completed"
    mil = json.loads((tmp_path / "mil" / "metrics.json").read_text())["max_mrms"]["outer"]
    outer = []
    (tmp_path / "plain").mkdir()
    with one_core_busy():
        device = Emulator(tmp_path / "plain", "")  # an empty device.toml: the defaults
        try:
            runs, both = documented_runs_twice(device, tmp_path, capsys)
        finally:
            device.stop()
    for code, metrics, said in runs:
        assert code == (0 if metrics["passed"] else 1), said
        judged = {c["gimbal"]: c["pass"] for c in metrics["criteria"]}
        assert judged["outer"] and judged["inner"] and code == 0, said
        assert metrics["approach"]["duration_s"] > 1.0, said
        outer.append(metrics["max_mrms"]["outer"])
    if not both:
        return  # loaded beyond the hog: stopped safely (tests/support/cpu_hog.py)
    print(f"outer max mRMS: model-in-the-loop {mil * 1e3:.3f} mrad, rig runs "
          + ", ".join(f"{v * 1e3:.3f}" for v in outer) + " mrad")
    for value in outer:
        assert abs(value - mil) < 0.3e-3, (value, mil)


@pytest.mark.slow
@pytest.mark.realtime
def test_documented_spring_device_reaches_the_start_and_completes_twice(fmu_dir, tmp_path,
                                                                        capsys):
    """docs/hardware.md's device.toml as written (real time, the outer gimbal's harness
    spring), then the documented `gimbal run scenarios/flare_final_mil.toml --hardware URL`
    twice in a row. By the time a run connects the spring has pulled the outer gimbal off
    its power-on position, the flare start, and the second run starts where the first left
    it (the flare's end): each moves it to the start, holds it against the spring, and the
    demo runs to its end, no device fault, no refused move. (Whether the spring, which the
    demo's controllers do not know, leaves the criteria met is not asked here.)

    The bound: on a core of its own (tests/support/cpu_hog.py's share) every run completes; on a
    machine loaded beyond that it may instead stop safely on the overrun budget."""
    (tmp_path / "spring").mkdir()
    device = Emulator(tmp_path / "spring", documented_device_toml())
    try:
        runs, _ = documented_runs_twice(device, tmp_path, capsys)  # both, or stopped safely
    finally:
        device.stop()
    # (a watchdog latched after a run's DISABLE, when the set-points stop, is no fault of it)
    assert not re.search(r"fault (LIMIT_SWITCH|OVERCURRENT|ESTOP) latched", device.log())
    for run, (code, metrics, said) in enumerate(runs, 1):
        assert code in (0, 1) and metrics["steps_completed"] == 250, said
        print(f"spring run {run}: exit {code}, move to the start "
              f"{metrics['approach']['duration_s']:.2f} s, max mRMS "
              + ", ".join(f"{g} {v * 1e3:.3f} mrad" for g, v in metrics["max_mrms"].items()))
