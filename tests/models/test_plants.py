"""Plant models: accuracy against solve_ivp, the thesis's step-response behaviour, and the
thesis values of the load-torque functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from models import PLANT_KINDS, load_builtin, make_plant
from models.nonlinear import InnerLoadTorque, OuterLoadTorque
from models.plant import threshold_crossings
from tests.support import plant_reference as ref

DT = 0.01  # s, the controllers' sample time: plants are stepped at it in every test
AXES = ("inner", "outer")
KINDS = tuple(PLANT_KINDS)


def run(plant, voltages, start=None):
    """Step ``plant`` through ``voltages`` (one per DT) and return (position, rate, current)
    after each step."""
    plant.reset(plant.lower + 0.1 if start is None else start)
    rows = []
    for v in voltages:
        plant.step(v, DT)
        rows.append((plant.position, plant.rate, plant.current))
    return np.array(rows)


def pulse(level, on, off, negative=True):
    """The thesis step test: +level for ``on`` samples, 0, -level, 0 (Figs 3.7, 3.18)."""
    seq = [level] * on + [0.0] * off
    return seq + [-level] * on + [0.0] * off if negative else seq


# -- accuracy -------------------------------------------------------------------------

@pytest.mark.parametrize(("axis", "level", "bound"), [
    # bound: 1 % of the 2 mrad goal; the module comment of models/plant.py gives the study
    ("inner", 0.432, 20e-6),   # Fig. 3.7 step
    ("outer", 0.19, 20e-6),    # lowest band of (3.29), where the schedule memory is inert
])
def test_nonlinear_plant_matches_tight_solve_ivp(axis, level, bound):
    params = load_builtin(axis)
    plant = make_plant(axis, "nonlinear")
    volts = pulse(level, 25, 40) + [0.0] * 20
    plant.reset(plant.lower + 0.05)
    x0 = list(plant.x)
    load = ref.inner_load_torque if axis == "inner" else ref.outer_load_torque_low_band
    want = ref.integrate(ref.nonlinear_rhs(params, load), x0, volts, DT, plant.dead_zone)
    got = []
    for v in volts:
        plant.step(v, DT)
        got.append(list(plant.x))
    got = np.array(got)
    assert np.ptp(want[:, 3]) > 0.01  # the test moves the gimbal (>10 mrad)
    assert np.max(np.abs(got[:, 3] - want[:, 3])) < bound
    assert np.max(np.abs(got[:, 1] - want[:, 1])) < 1e-4  # current (A)


@pytest.mark.parametrize("axis", AXES)
def test_simplified_plant_matches_tight_solve_ivp(axis):
    params = load_builtin(axis)
    plant = make_plant(axis, "simplified")
    level = 0.3 if axis == "inner" else 0.5
    volts = pulse(level, 8, 30) + [0.0] * 20
    plant.reset(plant.lower + 0.15)
    want = ref.integrate(ref.simplified_rhs(params), list(plant.x), volts, DT, plant.dead_zone)
    got = run(plant, volts, start=plant.lower + 0.15)
    assert np.ptp(want[:, 2]) > 0.005
    # 25 µrad, 1.25 % of the goal: the gain function (3.20) is steepest (v goes from 0.3 to
    # 3.6 between 0.22 and 0.3 V) exactly where the filtered step sweeps it
    assert np.max(np.abs(got[:, 0] - want[:, 2])) < 25e-6


def test_integrator_is_second_order_on_the_inner_step_test():
    """Halving the internal step divides the error by about four (ETD2RK): the region
    splitting removes the first-order error of the rate-band jumps of (3.18)."""
    params = load_builtin("inner")
    volts = pulse(0.432, 25, 40)
    errors = []
    for h in (2e-3, 1e-3, 0.5e-3):
        plant = make_plant("inner", "nonlinear", max_step=h)
        plant.reset(plant.lower + 0.05)
        if not errors:
            want = ref.integrate(ref.nonlinear_rhs(params, ref.inner_load_torque),
                                 list(plant.x), volts, DT, plant.dead_zone)
        got = run(plant, volts, start=plant.lower + 0.05)
        errors.append(np.max(np.abs(got[:, 0] - want[:, 3])))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(3.0 < r < 5.5 for r in ratios), ratios


@pytest.mark.parametrize("axis", AXES)
def test_linear_plant_equals_the_closed_form_step_response(axis):
    """(3.23)/(3.33): theta = G/s((tau1 s + 1)(tau2 s + 1)) E; a step of U from rest gives
    theta(t) = G U [t - tau1 - tau2 + (tau1^2 e^{-t/tau1} - tau2^2 e^{-t/tau2})/(tau1 - tau2)]."""
    params = load_builtin(axis)
    G = params.value("linear.gain")
    tau1 = 1 / (2 * math.pi * params.value("input.filter_hz"))
    tau2 = 1 / (2 * math.pi * params.value("linear.lowpass_hz"))
    U = 0.05
    plant = make_plant(axis, "linear")
    got = run(plant, [U] * 60, start=plant.lower)
    t = DT * np.arange(1, 61)
    transient = (tau1**2 * np.exp(-t / tau1) - tau2**2 * np.exp(-t / tau2)) / (tau1 - tau2)
    want = plant.lower + G * U * (t - tau1 - tau2 + transient)
    np.testing.assert_allclose(got[:, 0], want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("axis", AXES)
def test_linear_plant_transfer_function_is_4_1_and_4_4(axis):
    """(4.1): 3.4 / (0.0002814 s^3 + 0.0433 s^2 + s);
    (4.4): 0.6038 / (0.00422 s^3 + 0.2812 s^2 + s)."""
    num, den = make_plant(axis, "linear").transfer_function()
    printed = {"inner": ([3.4], [0.0002814, 0.0433, 1.0, 0.0]),
               "outer": ([0.6038], [0.00422, 0.2812, 1.0, 0.0])}[axis]
    np.testing.assert_allclose(num, printed[0])
    np.testing.assert_allclose(den[:3], printed[1][:3], rtol=2e-3)  # printed to 3-4 digits
    assert den[3] == 0.0


# -- behaviour of Figs 3.7, 3.11, 3.14, 3.18, 3.22, 3.25 -------------------------------

@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("kind", KINDS)
def test_positive_voltage_moves_up_negative_down(axis, kind):
    plant = make_plant(axis, kind)
    mid = 0.5 * (plant.lower + plant.upper)
    up = run(plant, [0.5] * 5, start=mid)
    assert up[-1, 0] > mid + 1e-4 and up[-1, 1] > 0
    down = run(plant, [-0.5] * 5, start=mid)
    assert down[-1, 0] < mid - 1e-4 and down[-1, 1] < 0


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("kind", ["nonlinear", "simplified"])
def test_voltage_inside_the_dead_zone_does_not_move_the_gimbal(axis, kind):
    plant = make_plant(axis, kind)
    below = 0.95 * plant.dead_zone
    out = run(plant, [below] * 100, start=plant.lower + 0.1)
    assert np.max(np.abs(out[:, 0] - (plant.lower + 0.1))) == 0.0
    assert plant.applied_voltage == 0.0


def test_linear_model_has_no_dead_zone():
    plant = make_plant("inner", "linear")
    out = run(plant, [0.1] * 20, start=plant.lower + 0.1)
    assert out[-1, 0] > plant.lower + 0.1 + 1e-3


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("kind", KINDS)
def test_gimbal_stops_when_the_voltage_is_removed(axis, kind):
    plant = make_plant(axis, kind)
    level = 0.432 if axis == "inner" else 0.5
    on = 15 if axis == "inner" else 30
    out = run(plant, [level] * on + [0.0] * 300, start=plant.lower + 0.05)
    rate = np.abs(out[on + 5:, 1])   # from 50 ms after the voltage is removed
    moving = np.max(np.abs(out[:on + 5, 1]))
    assert moving > 0.02
    assert np.all(np.diff(rate) <= 1e-12)  # decelerates, never picks up speed again
    assert rate[-1] < 0.02 * moving        # and comes to rest


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("direction", [1, -1])
def test_gimbal_stops_at_the_limit_switch(axis, kind, direction):
    plant = make_plant(axis, kind)
    mid = 0.5 * (plant.lower + plant.upper)
    out = run(plant, [direction * 3.0] * 150, start=mid)
    stop = plant.upper if direction > 0 else plant.lower
    overshoot = direction * (out[:, 0] - stop)
    assert np.max(overshoot) < 0.01            # never more than 10 mrad into the stop
    assert abs(out[-1, 0] - stop) < 0.01       # pressed against it
    assert abs(out[-1, 1]) < 1e-3              # at rest


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("kind", KINDS)
def test_commanded_voltage_is_clamped_to_24_volts(axis, kind):
    a = make_plant(axis, kind)
    b = make_plant(axis, kind)
    mid = 0.5 * (a.lower + a.upper)
    np.testing.assert_array_equal(run(a, [1000.0] * 3, start=mid), run(b, [24.0] * 3, start=mid))
    assert a.commanded_voltage == 24.0


def test_nan_voltage_is_rejected():
    plant = make_plant("inner", "nonlinear")
    with pytest.raises(ValueError, match="NaN"):
        plant.step(float("nan"), DT)


@pytest.mark.parametrize("axis", AXES)
def test_nonlinear_current_obeys_the_armature_equation_in_steady_state(axis):
    """(3.1c) with di/dt = 0: i = (u_a - K omega)/R once the filter and armature settle."""
    plant = make_plant(axis, "nonlinear")
    out = run(plant, [0.4] * 10, start=plant.lower + 0.02)
    K, R = plant.K, plant.R
    assert out[-1, 2] == pytest.approx((plant.applied_voltage - K * out[-1, 1]) / R, rel=1e-3)


def test_inner_load_torque_nearly_cancels_the_motor_at_break_away():
    """Sect. 3.2.2: the dead zone is where the break-away force is overcome; with T_LG acting
    with the motor (models/nonlinear.py notes) the load just above 0.22 V cancels more than
    three quarters of the motor torque K u/R (8 % is left at +0.221 V, 19 % at -0.221 V with
    the reconstructed negative branch), and above ~0.4 V it relieves the motor."""
    p = load_builtin("inner")
    load = InnerLoadTorque(p)
    K, R = p.value("motor.K"), p.value("motor.R")
    for u in (0.221, -0.221):
        motor = K * u / R
        assert abs(motor + load(u, 0.0)) < 0.25 * abs(motor)
    assert load(0.45, 0.0) > 0 and load(-0.45, 0.0) < 0


def test_inner_load_torque_thesis_values():
    """(3.17)-(3.19) at hand-computed points (t1 negative with the reconstructed -0.09886)."""
    load = InnerLoadTorque(load_builtin("inner"))
    u = 0.3  # t1 = 4.1 u^3 - 4.5 u^2 + 1.7 u - 0.22 = 0.1107 - 0.405 + 0.51 - 0.22
    assert load(u, 0.0) == pytest.approx((0.1107 - 0.405 + 0.51 - 0.22) * u, rel=1e-9)
    assert load(u, 2.0) == pytest.approx(0.0005 * 4 + (0.1107 - 0.405 + 0.51 - 0.22) * u)
    u = -0.3  # -1.13 u^3 - 1.387 u^2 - 0.6198 u - 0.09886 = 0.03051 - 0.12483 + 0.18594 - 0.09886
    assert load(u, 0.0) == pytest.approx((0.03051 - 0.12483 + 0.18594 - 0.09886) * u, rel=1e-9)
    assert load(-0.3, -2.0) == pytest.approx(-0.0007 * 4 + load(-0.3, 0.0))
    # (3.18) with no voltage: w(omega) omega^2, one value per band
    for omega, w in [(-2.0, 0.0025), (-1.0, 0.01), (-0.7, 0.01), (-0.5, 1.0), (-0.1, 1.0),
                     (0.1, -0.1), (0.2, -0.06), (0.8, -0.01), (1.5, -0.0025)]:
        assert load(0.0, omega) == pytest.approx(w * omega**2)
    # beyond the fitted range the torque t1(u) u is held at its edge value
    assert load(5.0, 0.0) == pytest.approx(load(0.48, 0.0))


def test_inner_brake_with_no_voltage_opposes_the_rate():
    load = InnerLoadTorque(load_builtin("inner"))
    for omega in (-1.5, -0.7, -0.2, 0.1, 0.5, 0.9, 1.5):
        assert load(0.0, omega) * omega < 0  # acting with the motor: negative = braking


def test_outer_schedule_bands_and_memory():
    """(3.29) by |u_a|, and (3.28): t2 or t4 keep the previous step's value while the voltage
    moves against the rate."""
    load = OuterLoadTorque(load_builtin("outer"))
    load.update(0.3, 0.0, 0.0)  # band (0.2, 0.4]
    assert (load.t2, load.t4, load.t5, load.t6) == (0.018, -0.0135, 0.001, -0.0175)
    load.update(0.45, 0.0, 0.0)
    assert load.t2 == 0.02
    load.update(0.45, 1.0, -0.1)  # du/dt > 0, omega < -0.005: t2 kept, the rest fixed
    assert (load.t2, load.t4, load.t5, load.t6) == (0.02, -0.0135, -0.003, 0.005)
    load.update(0.55, 0.0, 0.0)   # band (0.5, 0.6]
    assert load.t4 == -0.0115
    load.update(0.55, -0.2, 0.1)  # du/dt < -0.1 V/s, omega > 0.005: t4 kept
    assert (load.t2, load.t4, load.t5, load.t6) == (0.018, -0.0115, -0.003, 0.005)
    load.update(0.55, -0.05, 0.1)  # not falling fast enough: the band again
    assert load.t4 == -0.0115 and load.t6 == 0.0


def test_outer_brake_with_no_voltage():
    """(3.27), u_a = 0: Coulomb brakes t2 > 0 (negative rates) and t4 < 0 (positive), and
    the linear brake of the rest band reaching 0.001 N.m at 0.005 rad/s."""
    load = OuterLoadTorque(load_builtin("outer"))
    assert load(0.0, -0.1) == pytest.approx(0.018)
    assert load(0.0, 0.1) == pytest.approx(-0.0135)
    assert load(0.0, 0.004) == pytest.approx(-0.001 / 0.005 * 0.004)
    assert load(0.2, -0.1) == -0.003 and load(0.2, 0.1) == pytest.approx(0.0005)


# -- the exact gate timing --------------------------------------------------------------

@pytest.mark.parametrize(("u_f0", "u_i"), [(0.0, 0.5), (0.5, 0.0), (0.3, -0.3), (-0.1, 0.05),
                                           (0.0, 0.1), (0.25, 0.2)])
def test_threshold_crossings_match_a_dense_search(u_f0, u_i):
    a, dz, levels, dt = 2 * math.pi * 20, 0.22, (0.22, 0.4), 0.01
    got = threshold_crossings(u_f0, u_i, a, levels, dt)
    t = np.linspace(0, dt, 200001)
    u_f = u_i + (u_f0 - u_i) * np.exp(-a * t)
    want = []
    for level in levels:
        for sgn in (1, -1):
            s = np.sign(u_f - sgn * level)
            idx = np.nonzero(np.diff(s))[0]
            want.extend(t[idx])
    assert len(got) == len(want)
    np.testing.assert_allclose(sorted(got), sorted(want), atol=dt / 100000)
    del dz


# -- state -------------------------------------------------------------------------------

@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("kind", KINDS)
def test_state_round_trip_reproduces_the_trajectory(axis, kind):
    rng = np.random.default_rng(7)
    volts = rng.uniform(-0.6, 0.6, 60)
    plant = make_plant(axis, kind)
    plant.reset(0.5 * (plant.lower + plant.upper))
    for v in volts[:30]:
        plant.step(v, DT)
    saved = plant.get_state()
    assert len(saved) == len(plant.state_names)
    first = [(plant.step(v, DT), plant.position)[1] for v in volts[30:]]
    plant.set_state(saved)
    second = [(plant.step(v, DT), plant.position)[1] for v in volts[30:]]
    assert first == second


def test_bad_step_length_is_rejected():
    with pytest.raises(ValueError, match="positive"):
        make_plant("outer", "linear").step(1.0, 0.0)


def test_make_plant_rejects_unknown_names():
    with pytest.raises(ValueError, match="kind"):
        make_plant("inner", "quadratic")
    with pytest.raises(ValueError, match="axis"):
        make_plant("middle", "linear")


def test_step_responses_use_the_thesis_travel():
    for axis, (lo, hi) in {"inner": (4.805, 5.135), "outer": (1.855, 2.08)}.items():
        p = make_plant(axis, "nonlinear")
        assert (p.lower, p.upper) == (lo, hi)


def test_linear_plant_frequency_response_matches_scipy():
    """The linear plant stepped with a sampled sine equals scipy.signal.lsim of (4.1) with a
    zero-order-hold input (both exact for a piecewise-constant input)."""
    plant = make_plant("inner", "linear")
    num, den = plant.transfer_function()
    t = DT * np.arange(200)
    u = 0.05 * np.sin(2 * math.pi * 1.5 * t)
    A, B, C, D = signal.tf2ss(num, den)
    dsys = signal.cont2discrete((A, B, C, D), DT, method="zoh")
    _, y, _ = signal.dlsim(dsys, u)
    mid = 0.5 * (plant.lower + plant.upper)
    got = run(plant, u, start=mid)[:, 0] - mid
    np.testing.assert_allclose(got[:-1], np.squeeze(y)[1:], atol=1e-11)


@pytest.mark.parametrize(("kind", "name", "value", "match"), [
    ("nonlinear", "motor.R", 0.0, "motor.R = 0.0 must be positive"),
    ("nonlinear", "motor.J", -1.0, "motor.J = -1.0 must be positive"),
    ("nonlinear", "motor.B", -0.1, "motor.B = -0.1 must be >= 0"),
    ("simplified", "simplified.lowpass_hz", 0.0, "must be positive"),
    ("linear", "travel.upper", 4.0, "must be below travel.upper"),
])
def test_impossible_parameters_are_rejected_naming_the_key(kind, name, value, match):
    params = load_builtin("inner").with_values({name: value}, "test")
    with pytest.raises(ValueError, match=match):
        make_plant("inner", kind, params)


@pytest.mark.parametrize("kind", KINDS)
def test_a_start_outside_the_travel_is_rejected(kind):
    plant = make_plant("outer", kind)
    plant.reset(plant.upper + 0.005)  # pressed against the stop: allowed
    with pytest.raises(ValueError, match="outside the travel"):
        plant.reset(100.0)
