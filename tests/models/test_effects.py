"""The optional physical effects of models/effects.py: each against an independent
reference (solve_ivp with the effect's torque written out again, or an exact time shift),
their parameter-file form, and the virtual gimbal configured with them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hardware.device import DeviceConfig, DeviceConfigError, VirtualGimbal, load_device_config
from models import load_builtin, make_plant
from models.effects import EFFECTS, TERMS, Effects, with_effects
from models.params import ParameterFileError, parse
from models.sensors import radians_per_count
from tests.support import plant_reference as ref

DT = 0.01  # s
# realistic sizes: a few per cent of the motor torque K i (0.026 N.m/A, about 1 A);
# Stribeck friction is part of the stick-slip friction law: tests/models/test_friction.py
TORQUE_CASES = {
    "harness_spring": {"stiffness": 0.02, "rest_position": 4.9},
    "torque_bias": {"torque": 0.002},
    "cogging": {"amplitude": 0.002, "cycles": 40.0, "phase": 0.3},
}


def reference_torque(name, v):
    """The formulas of docs/design.md, written out again for the reference."""
    if name == "harness_spring":
        return lambda th, w: -v["stiffness"] * (th - v["rest_position"])
    if name == "torque_bias":
        return lambda th, w: v["torque"]
    return lambda th, w: v["amplitude"] * math.sin(v["cycles"] * th + v["phase"])


def inner_with(effects):
    return with_effects(load_builtin("inner"), effects, "test")


def trajectory(plant, volts, start, dt=DT):
    plant.reset(start)
    out = []
    for v in volts:
        plant.step(v, dt)
        out.append((plant.position, plant.rate, plant.current))
    return np.array(out)


STEPS = [0.45] * 25 + [0.0] * 30 + [-0.45] * 25 + [0.0] * 30


@pytest.mark.parametrize("name", list(TORQUE_CASES))
def test_torque_effect_matches_tight_solve_ivp(name):
    params = inner_with({name: TORQUE_CASES[name]})
    plant = make_plant("inner", "nonlinear", params)
    plant.reset(4.9)
    x0 = list(plant.x)
    rhs = ref.nonlinear_rhs(params, ref.inner_load_torque,
                            reference_torque(name, TORQUE_CASES[name]))
    want = ref.integrate(rhs, x0, STEPS, DT, plant.dead_zone)
    got = np.array([(plant.step(v, DT), list(plant.x))[1] for v in STEPS])
    assert np.max(np.abs(got[:, 3] - want[:, 3])) < 20e-6
    # the effect matters at this size: the trajectory differs from the thesis model's
    plain = trajectory(make_plant("inner", "nonlinear"), STEPS, 4.9)
    assert np.max(np.abs(plain[:, 0] - got[:, 3])) > 200e-6, name


def test_input_delay_is_an_exact_time_shift():
    """A 25 ms delay at 10 ms steps equals the plain model stepped at 5 ms on the voltage
    sequence shifted by five half-steps."""
    rng = np.random.default_rng(3)
    volts = rng.uniform(-0.6, 0.6, 60)
    delayed = make_plant("inner", "nonlinear", inner_with({"input_delay": {"delay": 0.025}}))
    got = trajectory(delayed, volts, 4.95)
    half = [0.0] * 5 + [v for v in volts for _ in range(2)]
    plain = trajectory(make_plant("inner", "nonlinear"), half[:2 * len(volts)], 4.95,
                       dt=DT / 2)
    assert np.ptp(got[:, 0]) > 2e-3
    assert np.max(np.abs(got[:, 0] - plain[1::2, 0])) < 1e-12


def test_input_delay_state_round_trip_keeps_the_commands_in_flight():
    plant = make_plant("outer", "nonlinear", with_effects(load_builtin("outer"),
                                                          {"input_delay": {"delay": 0.033}},
                                                          "test"))
    rng = np.random.default_rng(5)
    volts = rng.uniform(-0.8, 0.8, 40)
    plant.reset(1.95)
    for v in volts[:20]:
        plant.step(v, DT)
    saved = plant.get_state()
    first = [(plant.step(v, DT), plant.position)[1] for v in volts[20:]]
    plant.set_state(saved)
    assert [(plant.step(v, DT), plant.position)[1] for v in volts[20:]] == first
    plant.reset(1.95)  # a reset forgets the commands in flight
    plant.step(0.0, DT)
    assert plant.applied_voltage == 0.0 and plant.position == 1.95


@pytest.mark.parametrize("kind", ["nonlinear", "simplified"])
def test_current_offset_shifts_the_measured_current_only(kind):
    params = with_effects(load_builtin("outer"), {"current_offset": {"offset": 0.05}}, "test")
    got = trajectory(make_plant("outer", kind, params), STEPS, 1.95)
    plain = trajectory(make_plant("outer", kind), STEPS, 1.95)
    assert np.array_equal(got[:, :2], plain[:, :2])
    assert np.allclose(got[:, 2] - plain[:, 2], 0.05, atol=1e-12)


def test_effects_round_trip_through_the_parameter_file():
    effects = {"harness_spring": {"stiffness": 0.01, "rest_position": 4.95},
               "input_delay": {"delay": 0.004}}
    params = inner_with(effects)
    again = parse(params.to_toml(), "round trip")
    assert Effects.of(again).values == effects
    assert make_plant("inner", "nonlinear", again).effects.names == tuple(effects)


def test_the_thesis_files_switch_no_effect_on():
    for axis in ("inner", "outer"):
        assert Effects.of(load_builtin(axis)).names == ()


@pytest.mark.parametrize(("effects", "match"), [
    ({"backlash": {"width": 0.001}}, "unknown effect 'backlash'"),
    ({"torque_bias": {}}, "missing torque"),
    ({"cogging": {"amplitude": 0.001, "cycles": 4, "phase": 0, "offset": 1}},
     "unknown parameter.*offset"),
    ({"torque_bias": {"torque": "big"}}, "expected a number"),
])
def test_bad_effects_are_refused_naming_them(effects, match):
    with pytest.raises(ParameterFileError, match=match):
        inner_with(effects)


def test_parameter_file_with_half_an_effect_names_what_is_missing():
    text = load_builtin("inner").to_toml() + \
        '\n[effects.cogging]\namplitude = { value = 0.001, unit = "N.m", source = "x" }\n'
    with pytest.raises(ParameterFileError, match=r"effects\.cogging lacks cycles, phase"):
        make_plant("inner", "nonlinear", parse(text, "half.toml"))


def test_torque_effect_on_a_model_without_torques_is_refused():
    with pytest.raises(ValueError, match="torque balance"):
        make_plant("inner", "linear", inner_with({"torque_bias": {"torque": 0.001}}))
    with pytest.raises(ValueError, match="must be >= 0"):
        make_plant("inner", "nonlinear", inner_with({"input_delay": {"delay": -0.01}}))


def test_every_effect_is_documented_with_units():
    assert set(TERMS) == set(EFFECTS)
    for name, spec in EFFECTS.items():
        assert spec and all(unit and meaning for unit, meaning in spec.values()), name


# -- the virtual gimbal with an effect the PC does not know ---------------------------------

def write(tmp_path, text):
    path = tmp_path / "device.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_device_configuration_adds_effects(tmp_path):
    config = load_device_config(write(tmp_path, """
[gimbals.inner.effects.torque_bias]
torque = 0.002
[gimbals.outer.effects.input_delay]
delay = 0.01
"""))
    device = VirtualGimbal(config)
    inner, outer = device.gimbals["inner"].plant, device.gimbals["outer"].plant
    assert Effects.of(inner.params).values == {"torque_bias": {"torque": 0.002}}
    assert Effects.of(outer.params).input_delay == 0.01
    # the bias drives the idle inner gimbal up; the thesis gimbal stays put
    plain = VirtualGimbal(DeviceConfig()).gimbals["inner"].plant
    start = inner.position
    for plant in (inner, plain):
        for _ in range(50):
            plant.step(0.0, DT)
    assert inner.position - start > 1e-3 and plain.position == start


@pytest.mark.parametrize(("text", "match"), [
    ("[gimbals.inner.effects.backlash]\nwidth = 1", "unknown effect 'backlash'"),
    ("[gimbals.outer.effects.harness_spring]\nstiffness = 0.1", "missing rest_position"),
    ("[gimbals.outer]\neffects = { torque_bias = 0.1 }", "expected a table of effect tables"),
])
def test_bad_device_effects_name_the_file_and_key(tmp_path, text, match):
    path = write(tmp_path, text)
    with pytest.raises(DeviceConfigError, match=match) as info:
        load_device_config(path)
    assert str(path) in str(info.value) and "gimbals." in str(info.value)


def test_device_sensor_noise_has_its_size_and_follows_the_seed(tmp_path):
    def readings(seed):
        config = load_device_config(write(tmp_path, f"""
[device]
seed = {seed}
[gimbals.outer]
current_noise = 0.01
position_noise = 0.0005
"""))
        g = VirtualGimbal(config).gimbals["outer"]
        rows = []
        for _ in range(2000):
            g.sample()
            rows.append((g.measured_position - g.plant.position,
                         g.sensor.current(g.current_counts) - g.plant.current))
        return np.array(rows)

    a, b, c = readings(1), readings(1), readings(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # the noise plus the quantisation (48 µrad / 2 mA steps, uniform: step / sqrt(12))
    assert np.std(a[:, 0]) == pytest.approx(
        math.hypot(5e-4, radians_per_count(131072) / 12**0.5), rel=0.06)
    assert np.std(a[:, 1]) == pytest.approx(math.hypot(0.01, 0.002 / 12**0.5), rel=0.06)
    assert abs(np.mean(a[:, 1])) < 4 * 0.01 / math.sqrt(2000)
