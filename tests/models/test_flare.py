"""Flare model (thesis Ch. 2) against independent references.

The references are written out here from the thesis's printed numbers (Table 2.2, (2.1),
(2.7), (2.9), (2.10), Sect. 2.4.2), not read from models/data/flare.toml, so a wrong entry
in the parameter file fails a test too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models import flare
from models.params import load_builtin

# Table 2.2, as printed
G = 9.81
CD = 0.82
MOLAR_MASS = 0.029
GAS_CONSTANT = 8.31
T0 = 288.15
LAPSE = 0.0065
P0 = 101325.0
# (2.1), as printed: A(t) = 0.000275 (t - 3)^2, m(t) = 0.013 (t - 3)^2
AREA_COEFF = 0.000275
MASS_COEFF = 0.013
BURNOUT = 3.0
# Sect. 2.3.1 / 2.4.1: the thesis ejection
HEIGHT = 3000.0
SPEED = 30.48
DURATION = 2.5
# (2.7), (2.9), (2.10) as printed (highest power first)
X_WORLD = [-2.347, 30.59, 0.0]
Y_WORLD = [0.504, -5.63, 0.41, 3000.0]
INNER = [-0.0139, 0.175, 4.805]
OUTER = [0.002702, -0.03016, 0.00022, 2.08]
# Sect. 2.4.2
SCALE = 5.3e-3
INNER_TRAVEL = (4.805, 5.135)
OUTER_TRAVEL = (1.855, 2.08)
# flare.toml [setpoint] travel_margin: the set point's soft limit inside an end it runs into
SOFT_LIMIT = 0.002
ACCURACY_GOAL = 2e-3  # rad, Sect. 2.4.2 / Ch. 4 mRMS goal

HYPOTHESIS = settings(derandomize=True, max_examples=25, deadline=None)


def hand_density(h: float) -> float:
    """(2.3) written out from Table 2.2, independently of models.flare."""
    temperature = T0 - LAPSE * h
    pressure = P0 * (1.0 - LAPSE * h / T0) ** (G * MOLAR_MASS / (GAS_CONSTANT * LAPSE))
    return MOLAR_MASS * pressure / (GAS_CONSTANT * temperature)


# --------------------------------------------------------------------------------------
# Air density (2.3) and burn profile (2.1)
# --------------------------------------------------------------------------------------

def test_sea_level_density_is_the_ideal_gas_law():
    # at h = 0 the power term is 1: rho = P0 M / (R T0) = 1.22714 kg/m^3
    expected = P0 * MOLAR_MASS / (GAS_CONSTANT * T0)
    assert flare.air_density(0.0) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(1.22714, abs=1e-5)


def test_density_at_the_thesis_ejection_height():
    # By hand: T = 288.15 - 0.0065*3000 = 268.65 K; exponent g M/(R L) = 0.28449/0.054015
    # = 5.2668; (1 - 19.5/288.15)^5.2668 = 0.932327^5.2668 = 0.69140; P = 70056 Pa;
    # rho = 0.029 * 70056 / (8.31 * 268.65) = 0.9100 kg/m^3. Sect. 2.4.1 quotes 0.9 kg/m^3.
    rho = flare.air_density(HEIGHT)
    assert rho == pytest.approx(0.9100, abs=5e-4)
    assert abs(rho - 0.9) < 0.02
    assert rho == pytest.approx(hand_density(HEIGHT), rel=1e-12)


def test_density_accepts_arrays_and_matches_scalars():
    heights = np.array([0.0, 500.0, 3000.0, 11000.0])
    densities = flare.air_density(heights)
    assert isinstance(densities, np.ndarray)
    for h, rho in zip(heights, densities, strict=True):
        assert rho == pytest.approx(hand_density(float(h)), rel=1e-12)
    assert np.all(np.diff(densities) < 0.0)  # thinner air higher up


@pytest.mark.parametrize("height", [T0 / LAPSE, 50_000.0, math.nan])
def test_density_outside_the_troposphere_model_is_rejected(height):
    with pytest.raises(ValueError, match="height"):
        flare.air_density(height)


@pytest.mark.parametrize("t", [0.0, 0.7, 1.5, 2.5, 3.0])
def test_burn_profile_matches_the_printed_form(t):
    assert flare.flare_area(t) == pytest.approx(AREA_COEFF * (t - BURNOUT) ** 2, rel=1e-12,
                                                abs=1e-18)
    assert flare.flare_mass(t) == pytest.approx(MASS_COEFF * (t - BURNOUT) ** 2, rel=1e-12,
                                                abs=1e-18)


def test_initial_area_and_mass_are_those_of_sect_2_4_1():
    assert flare.flare_area(0.0) == pytest.approx(0.002475, rel=1e-12)
    assert flare.flare_mass(0.0) == pytest.approx(0.117, rel=1e-12)


def test_area_to_mass_ratio_is_constant_during_the_burn():
    t = np.linspace(0.0, 2.9, 30)
    ratio = flare.flare_area(t) / flare.flare_mass(t)
    np.testing.assert_allclose(ratio, AREA_COEFF / MASS_COEFF, rtol=1e-12)


@pytest.mark.parametrize("t", [-0.01, 3.01])
def test_burn_profile_outside_the_burn_is_rejected(t):
    with pytest.raises(ValueError, match="burn"):
        flare.flare_mass(t)


def test_linear_density_is_half_rho_cd_area():
    t, h = 1.2, 2500.0
    expected = 0.5 * hand_density(h) * CD * AREA_COEFF * (t - BURNOUT) ** 2
    assert flare.linear_density(t, h) == pytest.approx(expected, rel=1e-12)


# --------------------------------------------------------------------------------------
# Flight (2.4)
# --------------------------------------------------------------------------------------

def test_defaults_are_the_thesis_ejection_and_grid_is_n_times_h():
    trajectory = flare.simulate_flare()
    n = np.arange(251)
    np.testing.assert_array_equal(trajectory.t, n * 0.01)
    assert trajectory.t[-1] == DURATION
    assert (trajectory.x[0], trajectory.y[0]) == (0.0, HEIGHT)
    assert (trajectory.vx[0], trajectory.vy[0]) == (SPEED, 0.0)


def test_grid_stops_at_the_last_sample_not_after_duration():
    trajectory = flare.simulate_flare(duration=0.105, sample_time=0.01)
    np.testing.assert_array_equal(trajectory.t, np.arange(11) * 0.01)


@HYPOTHESIS
@given(angle=st.floats(-80.0, 85.0), speed=st.floats(0.0, 60.0), height=st.floats(0.0, 12000.0))
def test_without_drag_the_flight_is_the_analytic_projectile(angle, speed, height):
    trajectory = flare.simulate_flare(height=height, angle_deg=angle, speed=speed, drag=False)
    t = trajectory.t
    a = math.radians(angle)
    vx0, vy0 = speed * math.cos(a), speed * math.sin(a)
    np.testing.assert_allclose(trajectory.x, vx0 * t, rtol=0, atol=1e-8)
    np.testing.assert_allclose(trajectory.y, height + vy0 * t - 0.5 * G * t * t, rtol=0,
                               atol=1e-8)
    np.testing.assert_allclose(trajectory.vx, vx0, rtol=0, atol=1e-8)
    np.testing.assert_allclose(trajectory.vy, vy0 - G * t, rtol=0, atol=1e-8)


def test_gravity_free_horizontal_drag_is_the_closed_form():
    # With g = 0, at sea level and angle 0 the flare stays at y = 0, so rho = P0 M/(R T0)
    # is constant, and lambda/m = 0.5 rho C_d * 0.000275/0.013 is constant by (2.1):
    # dvx/dt = -k vx^2  ->  x(t) = ln(1 + k v0 t)/k, vx(t) = v0/(1 + k v0 t).
    params = load_builtin("flare").with_values({"constants.g": 0.0}, source="test: no gravity")
    trajectory = flare.simulate_flare(height=0.0, angle_deg=0.0, speed=SPEED, duration=2.9,
                                      params=params)
    k = 0.5 * (P0 * MOLAR_MASS / (GAS_CONSTANT * T0)) * CD * AREA_COEFF / MASS_COEFF
    t = trajectory.t
    np.testing.assert_allclose(trajectory.x, np.log1p(k * SPEED * t) / k, rtol=0, atol=1e-7)
    np.testing.assert_allclose(trajectory.vx, SPEED / (1.0 + k * SPEED * t), rtol=0,
                               atol=1e-8)
    np.testing.assert_array_equal(trajectory.y, 0.0)
    np.testing.assert_array_equal(trajectory.vy, 0.0)


def test_density_is_taken_at_the_current_height():
    # Straight up with g = 0: dv/dt = -c rho(y) v^2 with c = 0.5 C_d A/m, so
    # dv/dy = -c rho(y) v and v(y) = v0 exp(-c int_0^y rho). With g = 0 the pressure term
    # of (2.3) is constant (exponent g M/(R L) = 0), rho = M P0/(R (T0 - L y)), and
    # int_0^y rho = M P0/(R L) ln(T0/(T0 - L y)):  v = v0 (1 - L y/T0)^(c M P0/(R L)).
    # A density frozen at the ejection height would be 5 % off in v after 2.9 s.
    params = load_builtin("flare").with_values({"constants.g": 0.0}, source="test: no gravity")
    v0 = 1000.0
    trajectory = flare.simulate_flare(height=0.0, angle_deg=90.0, speed=v0, duration=2.9,
                                      params=params)
    c = 0.5 * CD * AREA_COEFF / MASS_COEFF
    exponent = c * MOLAR_MASS * P0 / (GAS_CONSTANT * LAPSE)
    expected = v0 * (1.0 - LAPSE * trajectory.y / T0) ** exponent
    assert trajectory.y[-1] > 300.0
    np.testing.assert_allclose(trajectory.vy, expected, rtol=1e-8)


@pytest.mark.parametrize("angle", [0.0, 20.0, -30.0])
def test_drag_shortens_the_flight(angle):
    with_drag = flare.simulate_flare(angle_deg=angle)
    without = flare.simulate_flare(angle_deg=angle, drag=False)
    later = slice(1, None)
    assert with_drag.x[-1] < without.x[-1]
    assert np.all(with_drag.x[later] < without.x[later])
    # |vx| and |vy - vy0| grow more slowly with drag, so the speed stays below the
    # drag-free speed at every sample
    assert np.all(with_drag.speed[later] < without.speed[later])


def test_horizontal_ejection_decelerates():
    # dvx/dt = -(lambda/m)|v| vx < 0: the horizontal velocity falls strictly. The speed
    # itself is NOT monotonic over 2.5 s: gravity adds speed as the flare turns downward
    # (terminal speed sqrt(g m/lambda) = 35 m/s exceeds the ejection speed 30.48 m/s); the
    # speed falls from 30.48 m/s to a minimum of about 25.5 m/s near t = 1.6 s, then rises.
    trajectory = flare.simulate_flare(angle_deg=0.0)
    assert np.all(np.diff(trajectory.vx) < 0.0)
    speed = trajectory.speed
    slowest = int(np.argmin(speed))
    assert np.all(np.diff(speed[: slowest + 1]) < 0.0)
    assert trajectory.t[slowest] == pytest.approx(1.6, abs=0.1)
    # below sqrt(g / k) throughout, k = 0.5 rho(3000 m) C_d A/m
    k = 0.5 * hand_density(HEIGHT) * CD * AREA_COEFF / MASS_COEFF
    assert np.all(speed < math.sqrt(G / k))


def test_accurate_flight_against_the_thesis_polynomials_2_7():
    # Measured: max |x - (2.7a)| = 2.86 m (at 2.5 s, x = 58.94 m vs 61.81 m) and
    # max |y - (2.7b)| = 0.52 m (near 1.97 s). (2.7) cannot be reproduced exactly: the
    # thesis quotes fit RMS errors of 1e-13 m / 1e-11 m, i.e. it fitted data that were
    # exactly polynomials, which no drag flight is, and its printed scheme (2.5) does not
    # give (2.7) either (next test). Bounds: the measured figures rounded up (a few metres,
    # under 5 % of the 62 m horizontal range); the model must stay that close to the
    # thesis set points. 2.86 m is 15 mrad on the gimbal, which is why (2.7)/(2.9)/(2.10)
    # stay the canonical set points rather than being replaced by this model.
    trajectory = flare.simulate_flare()
    x_thesis = np.polyval(X_WORLD, trajectory.t)
    y_thesis = np.polyval(Y_WORLD, trajectory.t)
    dx = np.abs(trajectory.x - x_thesis)
    dy = np.abs(trajectory.y - y_thesis)
    assert dx.max() < 3.0
    assert dy.max() < 0.6
    assert dx.max() < 0.05 * x_thesis[-1]
    # thesis Sect. 2.4.2: 0 to 62 m and 3000 to 2975 m over the flight
    assert trajectory.x[-1] == pytest.approx(62.0, abs=3.5)
    assert trajectory.y[-1] == pytest.approx(2975.0, abs=1.5)


def euler_flight(velocity_step_power: int, delta: float, steps: int) -> tuple[float, float]:
    """(2.5)/(2.6) as printed (power 2: ``v += a delta^2``) or corrected (power 1).

    a[k+1] is computed from the state at k as (2.5e)/(2.5f) print; a[0] (not given in the
    thesis) from the initial state.
    """
    x, y, vx, vy = 0.0, HEIGHT, SPEED, 0.0

    def acceleration(k: int, y: float, vx: float, vy: float) -> tuple[float, float]:
        lam = 0.5 * hand_density(y) * CD * AREA_COEFF * (k * delta - BURNOUT) ** 2  # (2.6)
        m = MASS_COEFF * (k * delta - BURNOUT) ** 2
        speed = math.hypot(vx, vy)
        return -lam / m * vx * speed, -G - lam / m * vy * speed

    ax, ay = acceleration(0, y, vx, vy)
    for k in range(steps):
        x_next = x + vx * delta + 0.5 * ax * delta**2  # (2.5a)
        y_next = y + vy * delta + 0.5 * ay * delta**2  # (2.5b)
        vx_next = vx + ax * delta**velocity_step_power  # (2.5c)
        vy_next = vy + ay * delta**velocity_step_power  # (2.5d)
        ax, ay = acceleration(k, y, vx, vy)  # (2.5e)/(2.5f)
        x, y, vx, vy = x_next, y_next, vx_next, vy_next
    return x, y


def test_printed_delta_squared_scheme_cannot_give_2_7():
    # v += a delta^2 changes the velocity 100 times too slowly at delta = 10 ms: after
    # 2.5 s the flare has dropped 0.43 m and flown 75.9 m (almost the drag-free 76.2 m),
    # where (2.7b) drops 26.3 m and (2.7a) reaches 61.8 m.
    x, y = euler_flight(velocity_step_power=2, delta=0.01, steps=250)
    thesis_drop = Y_WORLD[-1] - np.polyval(Y_WORLD, DURATION)
    assert thesis_drop == pytest.approx(26.29, abs=0.01)
    assert HEIGHT - y < 1.0
    assert HEIGHT - y < thesis_drop / 20.0
    assert x > 75.0


def test_corrected_euler_scheme_converges_to_the_accurate_flight():
    # With a delta the scheme (2.5) is a first-order method for (2.4): at 10 ms it is
    # 0.07 m from the accurate flight, at 1 ms ten times closer.
    accurate = flare.simulate_flare()
    for delta, steps, bound in ((0.01, 250, 0.15), (0.001, 2500, 0.015)):
        x, y = euler_flight(velocity_step_power=1, delta=delta, steps=steps)
        assert abs(x - accurate.x[-1]) < bound
        assert abs(y - accurate.y[-1]) < bound


def test_trajectory_is_read_only_and_validated():
    trajectory = flare.simulate_flare(duration=0.5)
    with pytest.raises(ValueError):
        trajectory.x[0] = 1.0
    with pytest.raises(ValueError, match="t"):
        flare.FlareTrajectory(t=[0.0, 0.0], x=[0, 0], y=[0, 0], vx=[0, 0], vy=[0, 0])
    with pytest.raises(ValueError, match="vy"):
        flare.FlareTrajectory(t=[0.0, 1.0], x=[0, 0], y=[0, 0], vx=[0, 0], vy=[0])


@pytest.mark.parametrize(("kwargs", "argument"), [
    ({"duration": 0.0}, "duration"),
    ({"duration": -1.0}, "duration"),
    ({"duration": 3.0}, "duration"),
    ({"duration": math.nan}, "duration"),
    ({"speed": -1.0}, "speed"),
    ({"speed": math.inf}, "speed"),
    ({"height": -1.0}, "height"),
    ({"height": 44_400.0}, "height"),
    ({"angle_deg": math.nan}, "angle_deg"),
    ({"sample_time": 0.0}, "sample_time"),
    ({"sample_time": -0.01}, "sample_time"),
    ({"sample_time": 3.0}, "sample_time"),
])
def test_bad_ejection_is_rejected_naming_the_argument(kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        flare.simulate_flare(**kwargs)
    if "sample_time" not in kwargs:
        with pytest.raises(ValueError, match=argument):
            flare.FlareSetpoint.from_ejection(**kwargs)


# --------------------------------------------------------------------------------------
# Thesis polynomials and the gimbal frame
# --------------------------------------------------------------------------------------

def test_thesis_world_path_is_2_7():
    t = np.linspace(0.0, DURATION, 11)
    x, y = flare.thesis_world_path(t)
    np.testing.assert_allclose(x, -2.347 * t**2 + 30.59 * t, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(y, 0.504 * t**3 - 5.63 * t**2 + 0.41 * t + 3000, rtol=1e-14)
    assert flare.thesis_world_path(1.0) == pytest.approx((28.243, 2995.284), abs=1e-12)


def test_thesis_setpoints_start_at_the_gimbal_origins():
    assert flare.thesis_setpoints(0.0) == (4.805, 2.08)
    inner, outer = flare.thesis_setpoints(np.array([0.0, 1.0]))
    np.testing.assert_allclose(inner, [4.805, 4.805 + 0.175 - 0.0139])
    np.testing.assert_allclose(outer, [2.08, 2.08 + 0.002702 - 0.03016 + 0.00022])


def test_inner_thesis_setpoint_leaves_the_travel_at_2_309_s():
    # -0.0139 t^2 + 0.175 t + 4.805 = 5.135  <=>  0.0139 t^2 - 0.175 t + 0.33 = 0
    a, b, c = 0.0139, -0.175, 0.33
    root = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
    assert root == pytest.approx(2.309, abs=5e-4)
    inner, _ = flare.thesis_setpoints(root)
    assert inner == pytest.approx(INNER_TRAVEL[1], abs=1e-12)
    assert flare.thesis_setpoints(root + 0.01)[0] > INNER_TRAVEL[1]


def test_world_to_gimbal_is_sect_2_4_2():
    inner, outer = flare.world_to_gimbal(62.0, 2975.0, ejection_height=3000.0)
    assert inner == pytest.approx(4.805 + SCALE * 62.0, rel=1e-14)  # 0.3286 rad of 0.330
    assert outer == pytest.approx(2.08 - SCALE * 25.0, rel=1e-14)  # 1.9475 rad ("1.947")
    assert flare.world_to_gimbal(0.0, 500.0, ejection_height=500.0) == (4.805, 2.08)


@HYPOTHESIS
@given(x=st.floats(-100.0, 100.0), y=st.floats(0.0, 10000.0), h0=st.floats(0.0, 10000.0))
def test_world_gimbal_round_trip(x, y, h0):
    inner, outer = flare.world_to_gimbal(x, y, h0)
    back_x, back_y = flare.gimbal_to_world(inner, outer, h0)
    assert back_x == pytest.approx(x, abs=1e-9)
    assert back_y == pytest.approx(y, abs=1e-9)


def test_world_gimbal_round_trip_on_arrays():
    rng = np.random.default_rng(20240611)
    x = rng.uniform(0.0, 62.0, 50)
    y = rng.uniform(2975.0, 3000.0, 50)
    inner, outer = flare.world_to_gimbal(x, y, 3000.0)
    back_x, back_y = flare.gimbal_to_world(inner, outer, 3000.0)
    np.testing.assert_allclose(back_x, x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back_y, y, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------------------
# Fitting
# --------------------------------------------------------------------------------------

def polynomial_trajectory(x_coefficients, y_coefficients, duration=DURATION, h=0.01):
    t = np.arange(round(duration / h) + 1) * h
    return flare.FlareTrajectory(
        t=t, x=np.polyval(x_coefficients, t), y=np.polyval(y_coefficients, t),
        vx=np.polyval(np.polyder(x_coefficients), t),
        vy=np.polyval(np.polyder(y_coefficients), t))


def test_fitting_a_polynomial_flight_recovers_it():
    trajectory = polynomial_trajectory(X_WORLD, Y_WORLD)
    world = flare.fit_world_polynomials(trajectory)
    assert world.unit == "m"
    np.testing.assert_allclose(world.horizontal, X_WORLD, rtol=0, atol=1e-9)
    np.testing.assert_allclose(world.vertical, Y_WORLD, rtol=0, atol=1e-8)
    assert world.horizontal_rms < 1e-10
    assert world.vertical_rms < 1e-9

    gimbal = flare.fit_setpoint_polynomials(trajectory)
    assert gimbal.unit == "rad"
    expected_inner = [SCALE * c for c in X_WORLD[:-1]] + [4.805 + SCALE * X_WORLD[-1]]
    expected_outer = [SCALE * c for c in Y_WORLD[:-1]] + [2.08]
    np.testing.assert_allclose(gimbal.horizontal, expected_inner, rtol=0, atol=1e-11)
    np.testing.assert_allclose(gimbal.vertical, expected_outer, rtol=0, atol=1e-10)
    assert gimbal.horizontal_rms < 1e-12
    assert gimbal.vertical_rms < 1e-12


def test_fit_keeps_the_requested_degree_and_evaluates():
    trajectory = polynomial_trajectory([2.0, 0.0], [0.0, 0.0, 3000.0])  # x = 2t, y = 3000
    fit = flare.fit_world_polynomials(trajectory, degree_x=3, degree_y=1)
    assert len(fit.horizontal) == 4
    assert len(fit.vertical) == 2
    np.testing.assert_allclose(fit.horizontal, [0.0, 0.0, 2.0, 0.0], atol=1e-10)
    assert fit(1.5) == pytest.approx((3.0, 3000.0), abs=1e-9)


def test_fit_rms_is_2_8():
    # a quadratic fitted by a line: residual known from an independent numpy fit
    trajectory = polynomial_trajectory([1.0, 0.0, 0.0], [0.0, 3000.0])
    fit = flare.fit_world_polynomials(trajectory, degree_x=1, degree_y=0)
    line = np.polyfit(trajectory.t, trajectory.x, 1)
    residual = trajectory.x - np.polyval(line, trajectory.t)
    assert fit.horizontal_rms == pytest.approx(math.sqrt(np.sum(residual**2) / residual.size),
                                               rel=1e-9)
    np.testing.assert_allclose(fit.horizontal, line, rtol=1e-9, atol=1e-12)


def test_set_point_fit_of_the_thesis_flare_is_well_below_the_accuracy_goal():
    # Measured: RMS 0.33 mrad (inner, quadratic) and 0.008 mrad (outer, cubic); the
    # thesis's goal is a 2 mrad moving-RMS tracking error, so the fitting step costs at
    # most a sixth of it. In metres: 0.062 m and 0.0015 m.
    trajectory = flare.simulate_flare()
    gimbal = flare.fit_setpoint_polynomials(trajectory)
    assert gimbal.horizontal_rms < 0.2 * ACCURACY_GOAL
    assert gimbal.vertical_rms < 0.01 * ACCURACY_GOAL
    world = flare.fit_world_polynomials(trajectory)
    assert world.horizontal_rms == pytest.approx(gimbal.horizontal_rms / SCALE, rel=1e-6)
    assert world.vertical_rms == pytest.approx(gimbal.vertical_rms / SCALE, rel=1e-6)


@pytest.mark.parametrize(("kwargs", "argument"), [
    ({"degree_inner": -1}, "degree_inner"),
    ({"degree_outer": 2.5}, "degree_outer"),
    ({"degree_inner": 400}, "degree_inner"),
])
def test_bad_fit_degree_is_rejected(kwargs, argument):
    trajectory = flare.simulate_flare(duration=1.0)
    with pytest.raises(ValueError, match=argument):
        flare.fit_setpoint_polynomials(trajectory, **kwargs)


# --------------------------------------------------------------------------------------
# Set-point generator
# --------------------------------------------------------------------------------------

def test_default_setpoint_is_the_thesis_one_within_the_travel():
    setpoint = flare.FlareSetpoint()
    assert setpoint.inner_coefficients == tuple(INNER)
    assert setpoint.outer_coefficients == tuple(OUTER)
    assert setpoint.duration == DURATION
    assert setpoint.inner_travel == INNER_TRAVEL
    assert setpoint.outer_travel == OUTER_TRAVEL
    assert setpoint(0.0) == (4.805, 2.08)
    inner, outer = setpoint(1.0)
    assert inner == pytest.approx(np.polyval(INNER, 1.0), rel=1e-15)
    assert outer == pytest.approx(np.polyval(OUTER, 1.0), rel=1e-15)


def test_setpoint_stands_at_the_soft_limit_inside_the_inner_travel():
    """(2.9) reaches the end of the inner travel at 2.309 s and the soft limit, 2 mrad inside
    it, at the root of -0.0139 t^2 + 0.175 t + 4.805 = 5.133: there it stands, at rest."""
    setpoint = flare.FlareSetpoint()
    a, b, c = INNER[0], INNER[1], INNER[2] - (INNER_TRAVEL[1] - SOFT_LIMIT)
    arrival = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    assert 2.29 < arrival < 2.292
    assert setpoint(arrival - 1e-3)[0] < INNER_TRAVEL[1] - SOFT_LIMIT
    for t in (arrival + 1e-3, 2.31, 2.4, 2.5):
        inner, outer = setpoint(t)
        assert inner == pytest.approx(INNER_TRAVEL[1] - SOFT_LIMIT, abs=1e-15)
        assert setpoint.rate(t)[0] == 0.0
        assert outer == pytest.approx(np.polyval(OUTER, t), rel=1e-15)  # unclipped
    assert setpoint.inner_range == (INNER_TRAVEL[0], pytest.approx(5.133, abs=1e-15))
    # the set points start on an end of their travel, as the thesis has them: there
    assert setpoint(0.0) == (INNER_TRAVEL[0], OUTER_TRAVEL[1])
    assert setpoint.outer_range == (pytest.approx(OUTER_TRAVEL[0] + SOFT_LIMIT, abs=1e-15),
                                    OUTER_TRAVEL[1])


def test_setpoint_holds_after_duration_and_before_ejection():
    setpoint = flare.FlareSetpoint()
    final = setpoint(DURATION)
    assert final[1] == pytest.approx(np.polyval(OUTER, DURATION), rel=1e-15)
    for t in (2.5000001, 3.0, 100.0):
        assert setpoint(t) == final
    assert setpoint(-1.0) == setpoint(0.0)


def test_setpoint_clips_both_ends_of_both_travels():
    # inner falls through its lower limit, outer rises through its upper then falls
    # through its lower limit
    setpoint = flare.FlareSetpoint([-1.0, 4.9], [-1.0, 0.2, 2.0], duration=10.0,
                                   travel_margin=0.0)
    assert setpoint(0.0) == (4.9, 2.0)
    assert setpoint(0.1) == (4.805, pytest.approx(2.01))
    assert setpoint(0.1)[0] == INNER_TRAVEL[0]
    assert setpoint(0.1) != setpoint(0.2)  # 2.0 + 0.2 t - t^2 peaks at 2.01 < 2.08
    assert setpoint(5.0) == (INNER_TRAVEL[0], OUTER_TRAVEL[0])
    climbing = flare.FlareSetpoint([1.0, 4.9], [1.0, 2.0], duration=1.0, travel_margin=0.0)
    assert climbing(0.5) == (INNER_TRAVEL[1], OUTER_TRAVEL[1])


def test_a_set_point_stands_its_margin_inside_each_end_it_runs_into():
    """The same paths with a 10 mrad soft limit: each end they run into moves in by it."""
    m = 0.01
    setpoint = flare.FlareSetpoint([-1.0, 4.9], [-1.0, 0.2, 2.0], duration=10.0,
                                   travel_margin=m)
    assert setpoint(0.0) == (4.9, 2.0)
    assert setpoint(5.0) == (pytest.approx(INNER_TRAVEL[0] + m, abs=1e-15),
                             pytest.approx(OUTER_TRAVEL[0] + m, abs=1e-15))
    assert setpoint.rate(5.0) == (0.0, 0.0)
    climbing = flare.FlareSetpoint([1.0, 4.9], [1.0, 2.0], duration=1.0, travel_margin=m)
    assert climbing(0.5) == (pytest.approx(INNER_TRAVEL[1] - m, abs=1e-15),
                             pytest.approx(OUTER_TRAVEL[1] - m, abs=1e-15))
    # one that starts on an end, or inside the margin, starts where it starts
    near = flare.FlareSetpoint([1.0, INNER_TRAVEL[0] + 0.004], [-1.0, OUTER_TRAVEL[1]],
                               duration=1.0, travel_margin=m)
    assert near(0.0) == (INNER_TRAVEL[0] + 0.004, OUTER_TRAVEL[1])
    assert near.inner_range[0] == INNER_TRAVEL[0] + 0.004
    assert near.outer_range[1] == OUTER_TRAVEL[1]


def test_setpoint_on_arrays_matches_scalar_calls():
    setpoint = flare.FlareSetpoint()
    t = np.linspace(-0.5, 3.5, 41)
    inner, outer = setpoint(t)
    for k, tk in enumerate(t):
        assert (inner[k], outer[k]) == pytest.approx(setpoint(float(tk)), abs=1e-15)


def test_setpoint_travel_comes_from_the_gimbal_files():
    for axis, expected in (("inner", INNER_TRAVEL), ("outer", OUTER_TRAVEL)):
        gimbal = load_builtin(axis)
        assert (gimbal.value("travel.lower"), gimbal.value("travel.upper")) == expected
    narrow = flare.FlareSetpoint(inner_travel=(4.9, 5.0), outer_travel=(2.0, 2.05))
    assert narrow(0.0) == (4.9, 2.05)


@pytest.mark.parametrize(("kwargs", "argument"), [
    ({"duration": 0.0}, "duration"),
    ({"duration": math.inf}, "duration"),
    ({"inner_coefficients": []}, "inner_coefficients"),
    ({"outer_coefficients": [1.0, math.nan]}, "outer_coefficients"),
    ({"inner_travel": (5.0, 4.9)}, "inner_travel"),
    ({"outer_travel": (2.0, 2.0)}, "outer_travel"),
    ({"travel_margin": -1e-3}, "travel_margin"),
    ({"travel_margin": 0.2}, "travel_margin"),
])
def test_bad_setpoint_is_rejected_naming_the_argument(kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        flare.FlareSetpoint(**kwargs)


def test_setpoint_rejects_nan_time():
    setpoint = flare.FlareSetpoint()
    with pytest.raises(ValueError, match="t "):
        setpoint(math.nan)
    with pytest.raises(ValueError, match="NaN"):
        setpoint(np.array([0.0, math.nan]))


def test_setpoint_from_the_thesis_ejection_follows_the_simulated_flare():
    trajectory = flare.simulate_flare()
    inner_true, outer_true = flare.world_to_gimbal(trajectory.x, trajectory.y, HEIGHT)
    setpoint = flare.FlareSetpoint.from_ejection(HEIGHT, 0.0, SPEED, DURATION)
    assert setpoint.duration == DURATION
    inner, outer = setpoint(trajectory.t)
    # the quadratic fit's worst residual is below 1 mrad (RMS 0.33 mrad); clipping to the
    # travel only moves a set point towards the true angle when that is inside the travel
    assert np.max(np.abs(inner - inner_true)) < 1e-3
    assert np.max(np.abs(outer - outer_true)) < 1e-4
    assert setpoint(10.0) == setpoint(DURATION)


def test_setpoint_from_another_ejection_differs_from_the_thesis_one():
    low = flare.FlareSetpoint.from_ejection(height=500.0, angle_deg=-20.0, speed=40.0,
                                            duration=2.0)
    trajectory = flare.simulate_flare(height=500.0, angle_deg=-20.0, speed=40.0, duration=2.0)
    inner_true, outer_true = flare.world_to_gimbal(trajectory.x, trajectory.y, 500.0)
    inner, outer = low(trajectory.t)
    np.testing.assert_allclose(inner, np.clip(inner_true, *INNER_TRAVEL), atol=2e-3)
    np.testing.assert_allclose(outer, np.clip(outer_true, *OUTER_TRAVEL), atol=2e-3)
    assert low.duration == 2.0


def test_setpoint_acceleration_is_the_rates_derivative_where_it_moves():
    """The second derivative against a central difference of the rate (an independent
    check), on the cubic outer and the quadratic inner polynomial; 0 where the set point
    holds (before ejection, once the inner one is clipped, after the duration)."""
    setpoint = flare.FlareSetpoint()
    h = 1e-5
    for t in (0.1, 0.7, 1.5, 2.2, 2.45):
        central = [(a - b) / (2 * h) for a, b in zip(setpoint.rate(t + h), setpoint.rate(t - h),
                                                     strict=True)]
        got = setpoint.acceleration(t)
        assert got[1] == pytest.approx(central[1], abs=1e-8)
        if t < 2.3:
            assert got[0] == pytest.approx(central[0], abs=1e-8)
            assert got[0] == pytest.approx(2 * INNER[0], rel=1e-15)
        else:
            assert got[0] == 0.0  # clipped at the end of the travel
    assert setpoint.acceleration(-0.01) == (0.0, 0.0)
    assert setpoint.acceleration(DURATION) == (0.0, 0.0)
    # at 0 the inner set point leaves its origin; the outer one rises out of its upper end
    # (clipped, held) until the cubic turns down
    assert setpoint.acceleration(0.0) == (pytest.approx(2 * INNER[0], rel=1e-15), 0.0)
