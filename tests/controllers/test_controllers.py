"""Control laws of thesis Ch. 4 against independent references.

The references are the thesis's printed numbers (Tables 4.1-4.10, (4.2)-(4.25)), written
out here and not read from controllers/data/*.toml, hand computations written out in the
comments, and analytic facts about the bilinear (Tustin) transform. The code derives every
discrete law from its continuous form; the printed discrete coefficients are only rounded
to 4 digits, so comparisons against them use the printed number of digits.

Seed defects documented here (docs/design.md, "Decisions on the seed's defects"):
- (4.15b) prints 70.4 where Tustin of (4.15a) gives 470.4;
- (4.24b)/(4.25a) print the denominator 1 + 0.5219 z^-1 where Tustin gives 1 - 0.5219 z^-1;
- (4.7) is not Tustin at 10 ms of (4.5) but zero-order hold at 100 ms;
- Table 4.6 is missing; it is reconstructed from (4.15a).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from controllers import (
    STRATEGIES,
    TARGETS,
    TUNING_FOR_TARGET,
    load_controller_params,
    make_controller,
    tuned_values,
)
from controllers.discrete import DiscreteFilter, tustin
from controllers.laws import (
    FRICTION_RATE_SCALE,
    REST_FEEDBACK_SCALE,
    REST_HORIZON,
    clamp_voltage,
    feedforward_continuous,
    lead_lag_continuous,
    pd_continuous,
)
from controllers.schedules import InnerInverseGain, OuterInverseGain
from models.drive import VOLTAGE_LIMIT
from models.params import load_builtin

T = 0.01  # s, the firmware loop: (4.11b), (4.18b), (4.19b), (4.23b), (4.24b) are at 10 ms
HYPOTHESIS = settings(derandomize=True, max_examples=40, deadline=None)

# Start positions of the flare set points (2.9) / (2.10), rad
INNER_START = 4.805
OUTER_START = 2.08
START = {"inner": INNER_START, "outer": OUTER_START}


# --------------------------------------------------------------------------- helpers


def assert_printed(value: float, printed: str) -> None:
    """``value`` rounds to the thesis's ``printed`` number at the printed number of digits
    (e.g. "0.5219" -> |value - 0.5219| <= 0.00005)."""
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    half_unit = 0.5 * 10.0**-decimals
    assert abs(value - float(printed)) <= half_unit * (1 + 1e-9), (
        f"{value!r} does not round to the printed {printed}")


def freq_response_z(b, a, omega: float) -> complex:
    """``b(z^-1)/a(z^-1)`` at ``z = exp(j omega T)``."""
    zinv = cmath.exp(-1j * omega * T)
    return sum(c * zinv**i for i, c in enumerate(b)) / sum(c * zinv**i for i, c in enumerate(a))


def freq_response_s(num, den, s: complex) -> complex:
    """``num(s)/den(s)``, highest power first."""
    return complex(np.polyval(num, s)) / complex(np.polyval(den, s))


def prewarped(omega: float) -> float:
    """Tustin maps the discrete frequency omega to the continuous (2/T) tan(omega T/2)."""
    return 2.0 / T * math.tan(omega * T / 2.0)


def hand_v_inv(c: float) -> float:
    """(4.8) with the limits (4.9), written out from the thesis."""
    if c > 0.22:
        g = -229.5 * c**3 + 254.1 * c**2 - 92.96 * c + 11.49
    elif c < -0.22:
        g = 142.5 * c**3 + 163.3 * c**2 + 61.84 * c + 8.03
    else:
        g = 0.65
    return min(max(g, 0.25), 0.65)


def hand_r_inv(c: float) -> float:
    """(4.12) with the limits (4.13) and Sect. 4.3.2: c < 0 limited to [1.3, 2.527];
    c = 0 -> 2.5; 0 < c < 1.2 V limited to 2.5 (and, our choice, the 1.3 minimum);
    c >= 1.2 V -> 2.859."""
    if c < 0.0:
        g = 1.349 * c**3 + 3.877 * c**2 + 4.022 * c + 2.877
        return min(max(g, 1.3), 2.527)
    if c == 0.0:
        return 2.5
    if c >= 1.2:
        return 2.859
    g = -18.86 * c**4 + 50.84 * c**3 - 42.34 * c**2 + 11.26 * c + 1.549
    return min(max(g, 1.3), 2.5)


def random_run(seed: int, start: float, error_amplitude: float, step_amplitude: float,
               samples: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """A seeded set point (random walk from ``start``, steps of up to ``step_amplitude``
    rad per sample) and a measured position off it by a white error of up to
    ``error_amplitude`` rad."""
    rng = np.random.default_rng(seed)
    setpoint = start + np.cumsum(rng.uniform(-step_amplitude, step_amplitude, samples))
    error = rng.uniform(-error_amplitude, error_amplitude, samples)
    return setpoint, setpoint - error


def run_code(controller, start: float, setpoint, measured) -> np.ndarray:
    """Reset at rest at ``start`` (zero error) and run the controller object."""
    controller.reset(start, start)
    return np.array([controller.update(s, m) for s, m in zip(setpoint, measured, strict=True)])


def run_final_by_hand(start: float, setpoint, measured, ff, pd, schedule
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(4.20)/(4.25): c1[k] = b0 sp[k] + b1 sp[k-1] - a1 c1[k-1] (feed-forward),
    c2[k] = d0 e[k] + d1 e[k-1] - p1 c2[k-1] (PD), c = c1 + c2, u = c g(c).

    ``ff = (b0, b1, a1)``, ``pd = (d0, d1, p1)`` in the a(z^-1) = 1 + a1 z^-1 convention.
    Starts at rest: sp[-1] = start, e[-1] = 0, c1[-1] = c2[-1] = 0. Returns (u, c).
    """
    b0, b1, a1 = ff
    d0, d1, p1 = pd
    sp_prev, e_prev, c1, c2 = start, 0.0, 0.0, 0.0
    out, cs = [], []
    for sp, m in zip(setpoint, measured, strict=True):
        e = sp - m
        c1 = b0 * sp + b1 * sp_prev - a1 * c1
        c2 = d0 * e + d1 * e_prev - p1 * c2
        c = c1 + c2
        out.append(c * schedule(c))
        cs.append(c)
        sp_prev, e_prev = sp, e
    return np.array(out), np.array(cs)


# ------------------------------------------------------- continuous forms (Ch. 4 tables)


@pytest.mark.parametrize(
    ("gains", "printed_num", "printed_den"),
    [
        # Table 4.3 -> (4.11a) (8.225 s + 205)/(0.02 s + 1)
        ((205.0, 4.125, 50.0), [8.225, 205.0], [0.02, 1.0]),
        # Table 4.8 -> (4.18a) (4.7 s + 45)/(0.1 s + 1)
        ((45.0, 0.2, 10.0), [4.7, 45.0], [0.1, 1.0]),
        # Table 4.10 -> (4.23a) (718 s + 5040)/(s + 72)
        ((70.0, 9.0, 72.0), [718.0, 5040.0], [1.0, 72.0]),
        # reconstructed Table 4.6 (kP 55, kD 9, kN 60) -> (4.15a) (595 s + 3300)/(s + 60)
        ((55.0, 9.0, 60.0), [595.0, 3300.0], [1.0, 60.0]),
    ],
    ids=["4.11a", "4.18a", "4.23a", "4.15a"],
)
def test_pd_continuous_reproduces_the_printed_pd_transfer_functions(gains, printed_num,
                                                                     printed_den):
    """(4.10a) kP + kD s/(s/kN + 1) = ((kP/kN + kD) s + kP)/(s/kN + 1), equal to the
    printed simplified forms up to a common scaling (normalise the s^0 denominator to 1)."""
    num, den = pd_continuous(*gains)
    scale = den[-1] / printed_den[-1]
    np.testing.assert_allclose(np.array(printed_num) * scale, num, rtol=1e-12)
    np.testing.assert_allclose(np.array(printed_den) * scale, den, rtol=1e-12)


def test_outer_gimbal_gain_scheduling_values_are_reconstructed_from_4_15a():
    """Table 4.6 is missing; from (4.15a) (595 s + 3300)/(s + 60): kN = 60 (the pole),
    kP = 3300/60 = 55 (the DC gain), kD = 595/60 - kP/kN = 9.9167 - 0.9167 = 9."""
    values = tuned_values("outer", "gain_scheduling", "gimbal")
    assert values == {"kP": 55.0, "kD": 9.0, "kN": 60.0}
    params = load_controller_params("outer")
    for name in ("kP", "kD", "kN"):
        assert params[f"gain_scheduling.gimbal.{name}"].reconstructed, (
            f"{name} is a reconstruction and must say so")


def test_feedforward_continuous_is_kff_s_over_s_plus_2_pi_fc():
    """(4.19a) 250 s/(s + 377) and (4.24a) 150 s/(s + 62.83) (2 pi 60 and 2 pi 10)."""
    num, den = feedforward_continuous(250.0, 60.0)
    assert num == [250.0, 0.0]
    assert den[0] == 1.0
    assert_printed(den[1], "377")
    num, den = feedforward_continuous(150.0, 10.0)
    assert num == [150.0, 0.0]
    assert_printed(den[1], "62.83")


def test_lead_lag_continuous_is_4_5():
    """(4.5) 8 (1 + 0.27 s)/((1 + 0.05 s)(1 + 0.025 s)): expanded by hand the denominator
    is 0.00125 s^2 + 0.075 s + 1 and the numerator 2.16 s + 8."""
    num, den = lead_lag_continuous(8.0, 0.27, [0.05, 0.025])
    np.testing.assert_allclose(num, [2.16, 8.0], rtol=1e-12)
    np.testing.assert_allclose(den, [0.00125, 0.075, 1.0], rtol=1e-12)
    # (4.2): P alone
    assert lead_lag_continuous(2.4, 0.0, []) == ([2.4], [1.0])


# ---------------------------------------------------------- discretisation (Tustin 10 ms)


@pytest.mark.parametrize(
    ("num", "den", "printed_b", "printed_a"),
    [
        # (4.11a) -> (4.11b) (370 - 288 z^-1)/(1 - 0.6 z^-1); by hand, s = 200 (1-z^-1)/(1+z^-1):
        # num 1645 (1 - z^-1) + 205 (1 + z^-1) = 1850 - 1440 z^-1, den 5 - 3 z^-1
        ([8.225, 205.0], [0.02, 1.0], ["370", "-288"], ["1", "-0.6"]),
        # (4.18a) -> (4.18b): num 985 - 895 z^-1, den 21 - 19 z^-1 -> 46.905, -42.619, -0.90476
        ([4.7, 45.0], [0.1, 1.0], ["46.9", "-42.62"], ["1", "-0.9048"]),
        # (4.23a) -> (4.23b): num 148640 - 138560 z^-1, den 272 - 128 z^-1
        #   -> 546.47, -509.41, -0.47059 (509 is printed to 3 digits)
        ([718.0, 5040.0], [1.0, 72.0], ["546.5", "-509"], ["1", "-0.4706"]),
    ],
    ids=["4.11b", "4.18b", "4.23b"],
)
def test_tustin_of_printed_pd_gives_printed_discrete_pd(num, den, printed_b, printed_a):
    b, a = tustin(num, den, T)
    assert len(b) == len(a) == 2
    for value, printed in zip(b + a, printed_b + printed_a, strict=True):
        assert_printed(value, printed)


def test_tustin_of_4_11a_is_exactly_the_integers_of_4_11b():
    """(4.11b) is exact: 1850/5 = 370, 1440/5 = 288, 3/5 = 0.6."""
    b, a = tustin([8.225, 205.0], [0.02, 1.0], T)
    np.testing.assert_allclose(b, [370.0, -288.0], rtol=1e-12)
    np.testing.assert_allclose(a, [1.0, -0.6], rtol=1e-12)


def test_tustin_of_4_19a_gives_4_19b_with_the_exact_corner_2_pi_60():
    """(4.19b) (86.66 - 86.66 z^-1)/(1 + 0.3067 z^-1). By hand, w = 2 pi 60 = 376.99:
    b0 = 250*200/(200 + w) = 86.657, a1 = (w - 200)/(w + 200) = 0.30675 (pole at z = -0.3067,
    w T/2 > 1). The printed (4.19a) 377 is the rounded corner: with 377 itself
    a1 = 177/577 = 0.30676, which prints as 0.3068, not the thesis's 0.3067."""
    b, a = tustin(*feedforward_continuous(250.0, 60.0), T)
    assert_printed(b[0], "86.66")
    assert_printed(b[1], "-86.66")
    assert a[0] == 1.0
    assert_printed(a[1], "0.3067")
    _, a_rounded = tustin([250.0, 0.0], [1.0, 377.0], T)
    assert abs(a_rounded[1] - 0.3067) > 0.00005  # 0.30676 -> "0.3068"


def test_tustin_of_4_24a_gives_numerator_114_1_and_pole_magnitude_0_5219():
    """(4.24b): by hand b0 = 150*200/(200 + 62.83) = 114.14 and |a1| = 137.17/262.83 = 0.5219
    (the sign is the seed defect, next test)."""
    for num, den in (feedforward_continuous(150.0, 10.0), ([150.0, 0.0], [1.0, 62.83])):
        b, a = tustin(num, den, T)
        assert_printed(b[0], "114.1")
        assert_printed(b[1], "-114.1")
        assert_printed(abs(a[1]), "0.5219")


def test_4_24b_denominator_sign_is_minus_0_5219_not_the_printed_plus():
    """Seed defect: (4.24b)/(4.25a) print 1 + 0.5219 z^-1; Tustin of 150 s/(s + 62.83) gives
    1 - 0.5219 z^-1 since (w - 2/T)/(w + 2/T) < 0 for w = 62.83 < 200 (pole at z = +0.5219).

    Both signs have zero DC gain (a high-pass); the frequency response tells them apart.
    Tustin maps H_d(exp(j w T)) = H_c(j (2/T) tan(w T/2)) exactly, so the right discrete
    law matches the continuous one at the pre-warped frequency (to the 4 printed digits).
    By hand at 1 Hz: |H_c| = 150*6.285/|6.285j + 62.83| = 14.93, while the printed sign gives
    114.1*2 sin(0.0314)/|1 + 0.5219 e^{-0.0628j}| = 7.165/1.521 = 4.71.
    """
    b, a = tustin(*feedforward_continuous(150.0, 10.0), T)
    assert a[1] < 0.0
    assert freq_response_z(b, a, 0.0) == 0.0
    corrected = ([114.1, -114.1], [1.0, -0.5219])
    as_printed = ([114.1, -114.1], [1.0, +0.5219])
    for f_hz in (1.0, 20.0):
        omega = 2.0 * math.pi * f_hz
        continuous = freq_response_s([150.0, 0.0], [1.0, 62.83], 1j * prewarped(omega))
        good = freq_response_z(*corrected, omega)
        bad = freq_response_z(*as_printed, omega)
        assert abs(good - continuous) <= 1e-3 * abs(continuous)
        assert abs(bad - continuous) > 0.2 * abs(continuous)
    assert abs(freq_response_z(*as_printed, 2 * math.pi * 1.0)) == pytest.approx(4.71, abs=0.01)
    # and both signs block DC
    assert sum(corrected[0]) == sum(as_printed[0]) == 0.0


def test_4_15b_first_coefficient_is_470_4_not_the_printed_70_4():
    """Seed defect: (4.15b) (70.4 - 445 z^-1)/(1 - 0.5385 z^-1). By hand from (4.15a):
    num 595*200 (1 - z^-1) + 3300 (1 + z^-1) = 122300 - 115700 z^-1, den 260 - 140 z^-1:
    b0 = 470.38, b1 = -445.0, a1 = -0.53846. The 445 and 0.5385 match; 70.4 lost its '4'.
    With 470.4 the DC gain is (470.4 - 445)/(1 - 0.5385) = 55.0 = kP; with the printed 70.4
    it would be -811.7 V/rad (positive feedback)."""
    b, a = tustin([595.0, 3300.0], [1.0, 60.0], T)
    assert_printed(b[0], "470.4")
    assert abs(b[0] - 70.4) > 300.0  # not a rounding of the printed 70.4
    assert_printed(b[1], "-445")
    assert_printed(a[1], "-0.5385")
    assert (470.4 - 445.0) / (1.0 - 0.5385) == pytest.approx(55.0, abs=0.05)
    assert (70.4 - 445.0) / (1.0 - 0.5385) < 0.0


def test_4_7_is_not_tustin_at_10_ms_of_4_5():
    """(4.7) u = 8(2.011 e[k-1] - 1.163 e[k-2] + 0.1537 u[k-1] - 0.002479 u[k-2]) claims to be
    c2d(..., 'tustin') of (4.5). Tustin is biproper here (b0 != 0) and its poles at T = 10 ms
    are (1 - p T/2)/(1 + p T/2) = 0.8182 and 0.6667 (p = 20, 40 rad/s), so a1 = -1.4848."""
    b, a = tustin(*lead_lag_continuous(1.0, 0.27, [0.05, 0.025]), T)
    assert abs(b[0]) > 0.5  # 0.8333, while (4.7) has no e[k] term
    np.testing.assert_allclose(a, [1.0, -(9 / 11 + 2 / 3), 9 / 11 * 2 / 3], rtol=1e-12)
    assert abs(a[1] - (-0.1537)) > 1.0


def test_4_7_is_zero_order_hold_at_100_ms_of_4_5():
    """(4.7)'s coefficients are exactly scipy cont2discrete zoh at T = 0.1 s of
    (1 + 0.27 s)/((1 + 0.05 s)(1 + 0.025 s)) (the gain 8 written outside): zoh poles are
    exp(-T/tau): exp(-2) + exp(-4) = 0.1537, exp(-2) exp(-4) = exp(-6) = 0.002479, and the
    numerator has no z^0 term (strictly proper plant, one-sample delay)."""
    bd, ad, _ = signal.cont2discrete(([0.27, 1.0], [0.05 * 0.025, 0.075, 1.0]), 0.1,
                                     method="zoh")
    bd = np.squeeze(bd)
    assert abs(bd[0]) < 1e-12
    assert_printed(bd[1], "2.011")
    assert_printed(bd[2], "-1.163")
    assert_printed(-ad[1], "0.1537")
    assert_printed(ad[2], "0.002479")
    assert -ad[1] == pytest.approx(math.exp(-2) + math.exp(-4), rel=1e-12)
    assert ad[2] == pytest.approx(math.exp(-6), rel=1e-12)
    # a ZOH of a unity-DC-gain plant keeps DC gain 1; the printed numbers do to 4 digits
    assert (2.011 - 1.163) / (1 - 0.1537 + 0.002479) == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize(
    ("axis", "strategy", "continuous", "discrete"),
    [
        # (4.11a) -> (4.11b)
        ("inner", "gain_scheduling", [([8.225, 205.0], [0.02, 1.0])],
         [(["370", "-288"], ["1", "-0.6"])]),
        # (4.15a) -> (4.15b) corrected (470.4)
        ("outer", "gain_scheduling", [([595.0, 3300.0], [1.0, 60.0])],
         [(["470.4", "-445"], ["1", "-0.5385"])]),
        # (4.18a)/(4.19a) -> (4.18b)/(4.19b); 2 pi 60 printed as 377
        ("inner", "final", [([4.7, 45.0], [0.1, 1.0]), ([250.0, 0.0], [1.0, 120 * math.pi])],
         [(["46.9", "-42.62"], ["1", "-0.9048"]), (["86.66", "-86.66"], ["1", "0.3067"])]),
        # (4.23a)/(4.24a) -> (4.23b)/(4.24b) with the corrected sign
        ("outer", "final", [([718.0, 5040.0], [1.0, 72.0]), ([150.0, 0.0], [1.0, 20 * math.pi])],
         [(["546.5", "-509"], ["1", "-0.4706"]), (["114.1", "-114.1"], ["1", "-0.5219"])]),
    ],
    ids=["inner-4.11", "outer-4.15", "inner-4.18-4.19", "outer-4.23-4.24"],
)
def test_gimbal_controllers_implement_the_printed_laws(axis, strategy, continuous, discrete):
    """make_controller(..., "gimbal") filters: the printed discrete coefficients (to the
    printed digits) and the Tustin identity H_d(exp(j w T)) = H_c(j (2/T) tan(w T/2)) against
    the printed continuous forms at 0.5, 5 and 30 Hz."""
    controller = make_controller(axis, strategy, "gimbal")
    filters = controller.filters()
    assert len(filters) == len(continuous)
    for filt, (num, den), (printed_b, printed_a) in zip(filters, continuous, discrete,
                                                         strict=True):
        for value, printed in zip(filt.b + filt.a, printed_b + printed_a, strict=True):
            assert_printed(value, printed)
        for f_hz in (0.5, 5.0, 30.0):
            omega = 2 * math.pi * f_hz
            expected = freq_response_s(num, den, 1j * prewarped(omega))
            got = freq_response_z(filt.b, filt.a, omega)
            assert abs(got - expected) <= 1e-9 * abs(expected)


def test_outer_linear_controller_is_tustin_of_4_5_with_the_tuned_gain():
    """The code implements (4.5) by Tustin at 10 ms (not the printed (4.7)); gain 8 V/rad
    for the design and 80 V/rad on the gimbal (Sect. 4.2.2)."""
    for target, gain in (("design", 8.0), ("gimbal", 80.0)):
        filt = make_controller("outer", "linear", target).filters()[0]
        num = [gain * 0.27, gain]
        den = [0.05 * 0.025, 0.05 + 0.025, 1.0]
        for f_hz in (0.2, 3.0, 40.0):
            omega = 2 * math.pi * f_hz
            expected = freq_response_s(num, den, 1j * prewarped(omega))
            assert abs(freq_response_z(filt.b, filt.a, omega) - expected) <= 1e-9 * abs(expected)
        assert filt.dc_gain == pytest.approx(gain, rel=1e-12)


def test_tustin_of_a_static_gain_is_that_gain():
    """Substituting s = (2/T)(1 - z^-1)/(1 + z^-1) into a constant K leaves K: b = [K],
    a = [1]. (A realisation (K - K z^-1)/(1 - z^-1) has a spurious pole on the unit circle
    at z = 1 and an undefined DC gain 0/0.)"""
    b, a = tustin([70.0], [1.0], T)
    assert b == [70.0]
    assert a == [1.0]


def test_inner_linear_controller_is_a_pure_gain_4_2():
    """(4.2) E_i = P theta_e with P = 70 V/rad on the gimbal (Sect. 4.2.1): u[k] = 70 e[k]
    every sample and a DC gain of 70 (no pole at z = 1)."""
    controller = make_controller("inner", "linear", "gimbal")
    setpoint, measured = random_run(11, INNER_START, 3e-3, 1e-3, samples=200)
    out = run_code(controller, INNER_START, setpoint, measured)
    np.testing.assert_allclose(out, 70.0 * (setpoint - measured), rtol=0, atol=1e-12)
    assert controller.filters()[0].dc_gain == pytest.approx(70.0, rel=1e-12)


@HYPOTHESIS
@given(kP=st.floats(1.0, 500.0), kD=st.floats(0.0, 50.0), kN=st.floats(1.0, 150.0),
       f_hz=st.floats(0.01, 45.0))
def test_tustin_of_any_pd_matches_the_continuous_pd_at_the_prewarped_frequency(kP, kD, kN,
                                                                                f_hz):
    """(4.10a) kP + kD s/(s/kN + 1) evaluated directly at s = j (2/T) tan(w T/2)."""
    b, a = tustin(*pd_continuous(kP, kD, kN), T)
    omega = 2 * math.pi * f_hz
    s = 1j * prewarped(omega)
    expected = kP + kD * s / (s / kN + 1.0)
    assert abs(freq_response_z(b, a, omega) - expected) <= 1e-9 * abs(expected)


# --------------------------------------------------------------- difference equations


def test_inner_gain_scheduling_runs_4_11c_with_4_8_inverse_gain():
    """(4.11c) c[k] = 0.6 c[k-1] + 370 e[k] - 288 e[k-1], u[k] = c[k] v_inv(c[k]) with
    (4.8)/(4.9) by hand. The printed coefficients are exact (see above), so the match is to
    rounding. Errors up to 3 mrad keep |u| far below 24 V."""
    setpoint, measured = random_run(1, INNER_START, 3e-3, 1e-3)
    out = run_code(make_controller("inner", "gain_scheduling", "gimbal"), INNER_START,
                   setpoint, measured)
    c, e_prev, expected, cs = 0.0, 0.0, [], []
    for sp, m in zip(setpoint, measured, strict=True):
        e = sp - m
        c = 0.6 * c + 370.0 * e - 288.0 * e_prev
        expected.append(c * hand_v_inv(c))
        cs.append(c)
        e_prev = e
    expected, cs = np.array(expected), np.array(cs)
    assert np.abs(expected).max() < 0.5 * VOLTAGE_LIMIT
    # every branch of (4.8)-(4.9) is visited, the clamped ends too
    assert np.any(np.abs(cs) <= 0.22) and np.any(cs > 0.22) and np.any(cs < -0.22)
    assert np.any(np.abs(cs) > 0.5)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_inner_final_controller_runs_4_20_printed_coefficients():
    """(4.20a) c1[k] = 86.66 sp[k] - 86.66 sp[k-1] - 0.3067 c1[k-1],
    (4.20b) c2[k] = 46.9 e[k] - 42.62 e[k-1] + 0.9048 c2[k-1], (4.20c) u = c1 + c2: no gain
    scheduling on the inner gimbal (Sect. 4.4.1).

    Tolerance 1e-3 of the output scale: the printed 4-digit coefficients shift the PD's DC
    gain to (46.9 - 42.62)/(1 - 0.9048) = 44.96 from kP = 45 (0.1 %), the high-frequency
    gains by ~1e-4; a wrong coefficient, sign or a missing term is far outside that."""
    setpoint, measured = random_run(2, INNER_START, 3e-3, 1e-3)
    out = run_code(make_controller("inner", "final", "gimbal"), INNER_START, setpoint, measured)
    expected, _ = run_final_by_hand(INNER_START, setpoint, measured, (86.66, -86.66, 0.3067),
                                    (46.9, -42.62, -0.9048), lambda c: 1.0)
    scale = np.abs(expected).max()
    assert scale < 0.5 * VOLTAGE_LIMIT
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-3 * scale)


def test_inner_final_controller_runs_4_20_with_exact_tustin_fractions():
    """(4.20) with the coefficients derived by hand (T = 10 ms, s = 200 (1-z^-1)/(1+z^-1)):
    PD (4.18a): 985/21, -895/21, pole 19/21; FF (4.19a), w = 2 pi 60:
    b0 = 50000/(200 + w), a1 = (w - 200)/(w + 200). Matches to rounding."""
    setpoint, measured = random_run(3, INNER_START, 3e-3, 1e-3)
    out = run_code(make_controller("inner", "final", "gimbal"), INNER_START, setpoint, measured)
    w = 2 * math.pi * 60
    b0 = 50000.0 / (200.0 + w)
    expected, _ = run_final_by_hand(INNER_START, setpoint, measured,
                                    (b0, -b0, (w - 200.0) / (w + 200.0)),
                                    (985 / 21, -895 / 21, -19 / 21), lambda c: 1.0)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


def test_outer_final_controller_runs_4_25_with_exact_tustin_fractions():
    """(4.25) with the coefficients derived by hand: PD (4.23a): 148640/272, -138560/272,
    pole 128/272; FF (4.24a), w = 2 pi 10: b0 = 30000/(200 + w), a1 = (w - 200)/(w + 200)
    = -0.5219 (the corrected sign); u = c r_inv(c) with (4.12)/(4.13) by hand. Errors up to
    3 mrad drive c over every branch of r_inv, including c >= 1.2 V."""
    setpoint, measured = random_run(4, OUTER_START, 3e-3, 2e-3)
    out = run_code(make_controller("outer", "final", "gimbal"), OUTER_START, setpoint, measured)
    w = 2 * math.pi * 10
    b0 = 30000.0 / (200.0 + w)
    expected, cs = run_final_by_hand(OUTER_START, setpoint, measured,
                                     (b0, -b0, (w - 200.0) / (w + 200.0)),
                                     (148640 / 272, -138560 / 272, -128 / 272), hand_r_inv)
    scale = np.abs(expected).max()
    assert scale < 0.5 * VOLTAGE_LIMIT
    # every branch of (4.12): c < 0, 0 < c < 1.2 V, c >= 1.2 V
    assert np.any(cs < 0.0) and np.any((cs > 0.0) & (cs < 1.2)) and np.any(cs >= 1.2)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-9 * scale)


def test_outer_final_controller_runs_4_25_printed_with_corrected_sign():
    """(4.25a) corrected: c1[k] = 114.1 (sp[k] - sp[k-1]) + 0.5219 c1[k-1];
    (4.25b) c2[k] = 546.5 e[k] - 509 e[k-1] + 0.4706 c2[k-1]; (4.25c) c = c1 + c2;
    (4.25d) u = c r_inv(c) with (4.12)/(4.13) by hand.

    Errors of up to 1 mrad keep |c| < 1.2 V: r_inv jumps from 2.5 to 2.859 at 1.2 V, where
    a rounding-size difference in c would switch the gain (that branch is covered by the
    exact-fraction test above). Tolerance 3e-3 of the output scale: "509" is printed to 3
    digits for 509.41, which moves the PD's DC gain to 37.5/0.5294 = 70.8 from kP = 70
    (1.2 %) for slow errors, about 6e-4 for this white error; r_inv's slope (up to ~11 V/V
    per V near c = 0+) amplifies a difference in c by up to ~2.
    The as-printed sign (-0.5219 c1[k-1]) misses by far more (checked below)."""
    setpoint, measured = random_run(5, OUTER_START, 1e-3, 2e-3)
    out = run_code(make_controller("outer", "final", "gimbal"), OUTER_START, setpoint, measured)
    expected, c_hand = run_final_by_hand(OUTER_START, setpoint, measured,
                                         (114.1, -114.1, -0.5219), (546.5, -509.0, -0.4706),
                                         hand_r_inv)
    scale = np.abs(expected).max()
    assert np.abs(c_hand).max() < 1.1  # keep clear of the 1.2 V jump of r_inv
    assert np.any(c_hand < 0.0) and np.any(c_hand > 0.0)
    np.testing.assert_allclose(out, expected, rtol=0, atol=3e-3 * scale)
    as_printed, _ = run_final_by_hand(OUTER_START, setpoint, measured,
                                      (114.1, -114.1, +0.5219), (546.5, -509.0, -0.4706),
                                      hand_r_inv)
    assert np.abs(out - as_printed).max() > 10 * 3e-3 * scale


# --------------------------------------------------------------- bumpless start, ramps


@pytest.mark.parametrize("axis", ["inner", "outer"])
@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("target", TARGETS)
def test_constant_setpoint_after_reset_gives_zero_voltage(axis, strategy, target):
    """Bumpless start: after reset(sp0, sp0) a constant set point at the flare start
    ((2.9) 4.805 rad, (2.10) 2.08 rad) gives 0 V; the feed-forward high-pass starts in
    steady state (its output for a constant is 0), not as if the set point jumped from 0."""
    controller = make_controller(axis, strategy, target)
    sp0 = START[axis]
    controller.reset(sp0, sp0)
    out = [controller.update(sp0, sp0) for _ in range(100)]
    np.testing.assert_allclose(out, 0.0, rtol=0, atol=1e-9)


@pytest.mark.parametrize("axis", ["inner", "outer"])
def test_linear_design_controller_starts_bumpless(axis):
    controller = make_controller(axis, "linear", "design")
    controller.reset(START[axis], START[axis])
    out = [controller.update(START[axis], START[axis]) for _ in range(50)]
    np.testing.assert_allclose(out, 0.0, rtol=0, atol=1e-12)


def ramp_output(axis: str, slope: float, samples: int = 300) -> float:
    """Final gimbal controller with measured = set point (zero error, so the PD gives 0) on a
    ramp of ``slope`` rad/s from the flare start; last output (V)."""
    controller = make_controller(axis, "final", "gimbal")
    sp0 = START[axis]
    controller.reset(sp0, sp0)
    u = 0.0
    for k in range(1, samples + 1):
        sp = sp0 + slope * k * T
        u = controller.update(sp, sp)
    return u


def test_inner_feedforward_ramp_response_is_kff_slope_over_2_pi_fc():
    """kFF s/(s + wc) on a ramp of slope rho settles at kFF rho/wc (final value theorem);
    Tustin keeps it: b0 rho T/(1 + a1) = kFF (2/T) rho T/(2 wc). Table 4.8 kFF = 250, 60 Hz,
    rho = 0.175 rad/s (the slope of (2.9) at t = 0): 250*0.175/376.99 = 0.11605 V; inner
    final: u = c, no scheduling."""
    expected = 250.0 * 0.175 / (2 * math.pi * 60.0)
    assert expected == pytest.approx(0.11605, abs=1e-5)
    assert ramp_output("inner", 0.175) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize(
    ("slope", "gain"),
    [
        # c = 150*0.6/62.832 = 1.4324 V >= 1.2 V -> r_inv = 2.859: u = 4.0952 V
        (0.6, 2.859),
        # c = -1.4324 V: 1.349 c^3 + 3.877 c^2 + 4.022 c + 2.877
        #   = -3.964 + 7.955 - 5.761 + 2.877 = 1.107 < 1.3 -> limited to 1.3: u = -1.8621 V
        (-0.6, 1.3),
    ],
)
def test_outer_feedforward_ramp_response_is_kff_slope_over_2_pi_fc_times_r_inv(slope, gain):
    """Table 4.10 kFF = 150, 10 Hz: c = 150 rho/(2 pi 10), u = c r_inv(c) (4.25d)."""
    c = 150.0 * slope / (2 * math.pi * 10.0)
    assert abs(c) == pytest.approx(1.4324, abs=1e-4)
    if c < 0:
        assert 1.349 * c**3 + 3.877 * c**2 + 4.022 * c + 2.877 < 1.3
    assert ramp_output("outer", slope) == pytest.approx(c * gain, rel=1e-9)


# ------------------------------------------------------------------------ voltage clamp


def test_clamp_voltage_limits_to_plus_minus_24_v():
    """Sect. 2.2: the driver gives -24 V to +24 V."""
    assert VOLTAGE_LIMIT == 24.0
    assert clamp_voltage(30.0) == 24.0
    assert clamp_voltage(-30.0) == -24.0
    assert clamp_voltage(24.0) == 24.0
    assert clamp_voltage(-23.5) == -23.5
    assert clamp_voltage(0.0) == 0.0


@HYPOTHESIS
@given(u=st.floats(-1e6, 1e6))
def test_clamp_voltage_is_min_max(u):
    assert clamp_voltage(u) == min(max(u, -24.0), 24.0)


@pytest.mark.parametrize("axis", ["inner", "outer"])
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_controller_output_is_clamped_to_24_v(axis, strategy):
    """A 1 rad error step asks for more than 24 V from every gimbal controller (the
    smallest: the inner final PD, 46.9*1 = 46.9 V by (4.20b)); the output and last_output
    stop at the rails."""
    sp0 = START[axis]
    for sign in (1.0, -1.0):
        controller = make_controller(axis, strategy, "gimbal")
        controller.reset(sp0, sp0)
        u = controller.update(sp0, sp0 - sign * 1.0)
        assert u == sign * 24.0
        assert controller.last_output == sign * 24.0


def test_inner_linear_output_below_the_rail_is_not_clamped():
    """70 V/rad * 0.2 rad = 14 V < 24 V passes unchanged."""
    controller = make_controller("inner", "linear", "gimbal")
    controller.reset(INNER_START, INNER_START)
    assert controller.update(INNER_START, INNER_START - 0.2) == pytest.approx(14.0, rel=1e-12)


# ------------------------------------------------------------ inverse gains (4.8)-(4.13)


@pytest.fixture(scope="module")
def v_inv():
    return InnerInverseGain(load_controller_params("inner"))


@pytest.fixture(scope="module")
def r_inv():
    return OuterInverseGain(load_controller_params("outer"))


def test_inner_inverse_gain_at_hand_computed_points(v_inv):
    """(4.8)/(4.9)."""
    for c in (0.0, 0.1, -0.1, 0.22, -0.22):
        assert v_inv(c) == 0.65  # |c| <= 0.22 V
    # c = 0.3: -229.5(0.027) + 254.1(0.09) - 92.96(0.3) + 11.49
    #        = -6.1965 + 22.869 - 27.888 + 11.49 = 0.2745
    assert v_inv(0.3) == pytest.approx(0.2745, abs=1e-9)
    # c = -0.3: 142.5(-0.027) + 163.3(0.09) + 61.84(-0.3) + 8.03
    #         = -3.8475 + 14.697 - 18.552 + 8.03 = 0.3275
    assert v_inv(-0.3) == pytest.approx(0.3275, abs=1e-9)
    # c = 0.23: -2.7923 + 13.4419 - 21.3808 + 11.49 = 0.7588 -> MAX 0.65 (4.9b)
    assert v_inv(0.23) == 0.65
    # c = 0.5: -28.6875 + 63.525 - 46.48 + 11.49 = -0.1525 -> MIN 0.25 (4.9a)
    assert v_inv(0.5) == 0.25
    # c = -1: -142.5 + 163.3 - 61.84 + 8.03 = -33.01 -> 0.25
    assert v_inv(-1.0) == 0.25
    for c in np.linspace(-3.0, 3.0, 601):
        assert 0.25 <= v_inv(float(c)) <= 0.65
        assert v_inv(float(c)) == pytest.approx(hand_v_inv(float(c)), abs=1e-12)


def test_outer_inverse_gain_at_hand_computed_points(r_inv):
    """(4.12)/(4.13) and the limits of Sect. 4.3.2."""
    # c = -0.5: 1.349(-0.125) + 3.877(0.25) + 4.022(-0.5) + 2.877
    #         = -0.168625 + 0.96925 - 2.011 + 2.877 = 1.666625
    assert r_inv(-0.5) == pytest.approx(1.666625, abs=1e-9)
    # c = -1: -1.349 + 3.877 - 4.022 + 2.877 = 1.383
    assert r_inv(-1.0) == pytest.approx(1.383, abs=1e-9)
    # c = -2: -10.792 + 15.508 - 8.044 + 2.877 = -0.451 -> MIN 1.3 (4.13a)
    assert r_inv(-2.0) == 1.3
    # c = -0.01: ~ 2.877 - 0.0402 = 2.837 -> MAX 2.527 (4.13b)
    assert r_inv(-0.01) == 2.527
    assert r_inv(0.0) == 2.5
    # c = 0.5: -18.86(0.0625) + 50.84(0.125) - 42.34(0.25) + 11.26(0.5) + 1.549
    #        = -1.17875 + 6.355 - 10.585 + 5.63 + 1.549 = 1.77025
    assert r_inv(0.5) == pytest.approx(1.77025, abs=1e-9)
    # c = 1.1: -27.6129 + 67.6680 - 51.2314 + 12.386 + 1.549 = 2.7587 -> limited to 2.5
    assert r_inv(1.1) == 2.5
    for c in (1.2, 1.5, 5.0, 100.0):
        assert r_inv(c) == 2.859
    for c in np.linspace(-3.0, 3.0, 601):
        assert r_inv(float(c)) == pytest.approx(hand_r_inv(float(c)), abs=1e-12)


# (3.20) and (3.30) as printed: the plant gains the inverses undo
INNER_GAIN = {"positive": [941.9, -1078.0, 409.0, -47.54],
              "negative": [-226.1, -331.7, -153.6, -19.28]}
OUTER_GAIN = {"positive": [0.4479, -3.173, 3.582, -0.4804],
              "negative": [-1.923, -4.584, -3.701, -0.3271]}


def test_inner_inverse_gain_at_0_3_approximates_one_over_the_plant_gain(v_inv):
    """v(0.3) = 941.9(0.027) - 1078(0.09) + 409(0.3) - 47.54 = 25.431 - 97.02 + 122.7 - 47.54
    = 3.571, 1/v = 0.2800 vs v_inv(0.3) = 0.2745. Tolerance: (4.8)'s fit RMS to the inverse
    data, 0.02634 V/V, plus (3.20)'s fit RMS 0.09562 propagated to 1/v (0.09562/v^2 = 0.0075):
    0.034."""
    v = float(np.polyval(INNER_GAIN["positive"], 0.3))
    assert v == pytest.approx(3.5713, abs=1e-4)
    assert abs(v_inv(0.3) - 1.0 / v) <= 0.02634 + 0.09562 / v**2


@pytest.mark.parametrize(
    ("branch", "low", "high", "inverse_rms", "gain_rms"),
    [
        # inner: both defined on the (3.19) data range 0.22..0.48 V; away from the dead-zone
        # edge (where 1/v runs off to 3.4) and the clamped ends
        ("positive", 0.24, 0.44, 0.02634, 0.09562),
        ("negative", -0.46, -0.24, 0.02494, 0.01793),
    ],
)
def test_inner_inverse_gain_approximates_one_over_plant_gain(v_inv, branch, low, high,
                                                             inverse_rms, gain_rms):
    """RMS over the range of v_inv(c) - 1/v(c) within the fit RMS of (4.8) (Sect. 4.3.1) plus
    that of (3.20) (Sect. 3.3.2) propagated to 1/v (divided by the smallest v^2 there)."""
    c = np.linspace(low, high, 81)
    v = np.polyval(INNER_GAIN[branch], c)
    ours = np.array([v_inv(float(x)) for x in c])
    rms = float(np.sqrt(np.mean((ours - 1.0 / v) ** 2)))
    assert rms <= inverse_rms + gain_rms / float(np.min(v)) ** 2


@pytest.mark.parametrize(
    ("branch", "low", "high", "inverse_rms", "gain_rms"),
    [
        # outer: 0.4..1.0 V positive, -1.0..-0.4 V negative (Fig. 3.20 axes; near 0 the
        # printed r runs to 0 and 1/r off); (4.12) fit RMS 0.7191 / 0.2597, (3.30) 0.1976/0.076
        ("positive", 0.4, 1.0, 0.7191, 0.1976),
        ("negative", -1.0, -0.4, 0.2597, 0.076),
    ],
)
def test_outer_inverse_gain_approximates_one_over_plant_gain(r_inv, branch, low, high,
                                                             inverse_rms, gain_rms):
    """As for the inner gimbal, with the (much looser) outer fit errors of Sect. 4.3.2."""
    c = np.linspace(low, high, 61)
    r = np.polyval(OUTER_GAIN[branch], c)
    ours = np.array([r_inv(float(x)) for x in c])
    rms = float(np.sqrt(np.mean((ours - 1.0 / r) ** 2)))
    assert rms <= inverse_rms + gain_rms / float(np.min(r)) ** 2
    # pointwise at mid-range too: r(0.6) = 0.0967 - 1.1423 + 2.1492 - 0.4804 = 0.6233
    mid = 0.6 if branch == "positive" else -0.6
    assert abs(r_inv(mid) - 1.0 / float(np.polyval(OUTER_GAIN[branch], mid))) <= inverse_rms


def test_plant_gain_polynomials_match_the_model_files():
    """The gains compared with above are the simplified plants' (models/data)."""
    for axis, gains in (("inner", INNER_GAIN), ("outer", OUTER_GAIN)):
        params = load_builtin(axis)
        for branch, coefficients in gains.items():
            assert params.value(f"simplified.gain_{branch}") == coefficients


# ------------------------------------------------------- make_controller / tuned_values

# Tables 4.1-4.10 as printed (kN printed "V/V", kD "V/rad")
TABLES = {
    ("inner", "gain_scheduling", "simplified"): {"kN": 30.0, "kD": 12.0, "kP": 125.0},  # 4.1
    ("inner", "gain_scheduling", "nonlinear"): {"kN": 60.0, "kD": 16.0, "kP": 250.0},  # 4.2
    ("inner", "gain_scheduling", "gimbal"): {"kN": 50.0, "kD": 4.125, "kP": 205.0},  # 4.3
    ("outer", "gain_scheduling", "simplified"): {"kN": 50.0, "kD": 25.0, "kP": 25.0},  # 4.4
    ("outer", "gain_scheduling", "nonlinear"): {"kN": 72.0, "kD": 31.5, "kP": 175.0},  # 4.5
    ("inner", "final", "nonlinear"): {"kN": 15.0, "kD": 0.8, "kP": 100.0, "kFF": 300.0},  # 4.7
    ("inner", "final", "gimbal"): {"kN": 10.0, "kD": 0.2, "kP": 45.0, "kFF": 250.0},  # 4.8
    ("outer", "final", "nonlinear"): {"kN": 72.0, "kD": 31.5, "kP": 175.0, "kFF": 130.0},  # 4.9
    ("outer", "final", "gimbal"): {"kN": 72.0, "kD": 9.0, "kP": 70.0, "kFF": 150.0},  # 4.10
}
# Sect. 4.2.1 / 4.2.2: the tuned proportional gains (V/rad) per target
LINEAR_GAINS = {
    "inner": {"linear": 20.0, "simplified": 60.0, "nonlinear": 70.0, "gimbal": 70.0},
    "outer": {"linear": 25.0, "simplified": 45.0, "nonlinear": 65.0, "gimbal": 80.0},
}
CORNER_HZ = {"inner": 60.0, "outer": 10.0}  # (4.16a), (4.21b)


@pytest.mark.parametrize(("key", "table"), list(TABLES.items()),
                         ids=["-".join(k) for k in TABLES])
def test_tuned_values_are_the_printed_tables(key, table):
    axis, strategy, target = key
    values = tuned_values(axis, strategy, target)
    expected = dict(table)
    if strategy == "final":
        expected["ff_corner_hz"] = CORNER_HZ[axis]
    assert values == expected


@pytest.mark.parametrize("axis", ["inner", "outer"])
@pytest.mark.parametrize("target", TARGETS)
def test_linear_tuned_gains_are_the_printed_ones(axis, target):
    assert tuned_values(axis, "linear", target) == {"gain": LINEAR_GAINS[axis][target]}
    assert make_controller(axis, "linear", target).gain == LINEAR_GAINS[axis][target]


def test_linear_design_gains_are_4_2_and_4_5():
    """(4.2d) P = 2.4 V/rad, (4.5) 8 V/rad."""
    assert make_controller("inner", "linear", "design").gain == 2.4
    assert make_controller("outer", "linear", "design").gain == 8.0


def test_tuning_fallbacks_use_the_design_model_tables():
    """Gain scheduling was designed on the simplified model (Tables 4.1/4.4), the final
    controller on the non-linear model (Tables 4.7/4.9): the simpler targets use those."""
    assert set(TUNING_FOR_TARGET) == set(STRATEGIES)
    for strategy in STRATEGIES:
        assert set(TUNING_FOR_TARGET[strategy]) == set(TARGETS)
    for axis in ("inner", "outer"):
        assert (tuned_values(axis, "gain_scheduling", "linear")
                == TABLES[(axis, "gain_scheduling", "simplified")])
        for target in ("linear", "simplified"):
            expected = dict(TABLES[(axis, "final", "nonlinear")], ff_corner_hz=CORNER_HZ[axis])
            assert tuned_values(axis, "final", target) == expected


def test_make_controller_builds_the_tuned_gains_into_the_laws():
    inner = make_controller("inner", "final", "gimbal")
    assert (inner.kP, inner.kD, inner.kN, inner.kFF, inner.ff_corner_hz) == (
        45.0, 0.2, 10.0, 250.0, 60.0)
    assert inner.inverse_gain is None  # Sect. 4.4.1: no gain scheduling on the inner
    outer = make_controller("outer", "final", "gimbal")
    assert outer.inverse_gain is not None
    assert outer.inverse_gain(-0.5) == pytest.approx(1.666625, abs=1e-9)
    gs = make_controller("inner", "gain_scheduling", "nonlinear")
    assert (gs.kP, gs.kD, gs.kN) == (250.0, 16.0, 60.0)
    assert gs.inverse_gain(0.3) == pytest.approx(0.2745, abs=1e-9)


def test_make_controller_overrides_replace_individual_gains():
    """values={"kP": 100} changes the PD's DC gain to 100 and nothing else."""
    controller = make_controller("inner", "final", "gimbal", values={"kP": 100.0})
    assert (controller.kP, controller.kD, controller.kN, controller.kFF) == (
        100.0, 0.2, 10.0, 250.0)
    assert controller.pd.dc_gain == pytest.approx(100.0, rel=1e-12)
    linear = make_controller("outer", "linear", "gimbal", values={"gain": 50.0})
    assert linear.filters()[0].dc_gain == pytest.approx(50.0, rel=1e-12)


@pytest.mark.parametrize(
    ("call", "bad"),
    [
        (lambda: make_controller("inner", "bang_bang", "gimbal"), "bang_bang"),
        (lambda: tuned_values("inner", "bang_bang", "gimbal"), "bang_bang"),
        (lambda: make_controller("outer", "final", "testbench"), "testbench"),
        (lambda: tuned_values("outer", "linear", "testbench"), "testbench"),
        (lambda: make_controller("middle", "linear", "gimbal"), "middle"),
        (lambda: make_controller("inner", "gain_scheduling", "gimbal", values={"kI": 1.0}), "kI"),
        (lambda: make_controller("outer", "linear", "gimbal", values={"kP": 1.0}), "kP"),
        (lambda: make_controller("inner", "gain_scheduling", "gimbal", values={"kFF": 1.0}),
         "kFF"),
    ],
    ids=["strategy", "strategy-tuned", "target", "target-tuned", "axis", "override-kI",
         "override-linear-kP", "override-gs-kFF"],
)
def test_bad_names_raise_value_error_naming_the_value(call, bad):
    with pytest.raises(ValueError, match=bad):
        call()


def _drive(controller, setpoint, measured):
    return [controller.update(s, m) for s, m in zip(setpoint, measured, strict=True)]


@pytest.mark.parametrize("axis", ["inner", "outer"])
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_state_round_trip_reproduces_the_next_outputs_exactly(axis, strategy):
    """get_state after 60 samples, set_state on a fresh controller (and on the original
    after it ran on): the next 40 outputs are bit-identical."""
    setpoint, measured = random_run(7, START[axis], 3e-3, 1e-3, samples=100)
    first = make_controller(axis, strategy, "gimbal")
    first.reset(START[axis], START[axis])
    _drive(first, setpoint[:60], measured[:60])
    state = first.get_state()
    assert all(isinstance(v, float) for v in state)
    reference = _drive(first, setpoint[60:], measured[60:])
    second = make_controller(axis, strategy, "gimbal")
    second.reset(START[axis] + 0.1, START[axis])  # a different state, overwritten below
    second.set_state(state)
    assert second.get_state() == state
    assert _drive(second, setpoint[60:], measured[60:]) == reference
    first.set_state(state)
    assert _drive(first, setpoint[60:], measured[60:]) == reference
    assert first.last_output == reference[-1]


def test_set_state_of_the_wrong_length_raises_value_error():
    controller = make_controller("outer", "final", "gimbal")
    state = controller.get_state()
    with pytest.raises(ValueError, match=str(len(state))):
        controller.set_state((*state, 0.0))


def test_discrete_filter_rejects_unnormalised_or_mismatched_coefficients():
    with pytest.raises(ValueError):
        DiscreteFilter([1.0, 2.0], [2.0, 1.0])
    with pytest.raises(ValueError):
        DiscreteFilter([1.0], [1.0, 0.5])


def test_discrete_filter_runs_the_difference_equation():
    """y[k] = b0 x[k] + b1 x[k-1] - a1 y[k-1] for (370 - 288 z^-1)/(1 - 0.6 z^-1) on the
    impulse: 370, -288 + 0.6*370 = -66, 0.6*(-66) = -39.6."""
    filt = DiscreteFilter([370.0, -288.0], [1.0, -0.6])
    out = [filt(x) for x in (1.0, 0.0, 0.0)]
    np.testing.assert_allclose(out, [370.0, -66.0, -39.6], rtol=1e-12)


# -- the extension of the final controller (docs/tuning.md) -----------------------------

def _extension_part(axis: str, gains: dict, inputs: list[tuple[float, ...]]) -> np.ndarray:
    """What the extension adds to the final controller's output: the same controller with
    and without it, on the same inputs (set point, measured, rate, acceleration)."""
    with_it = make_controller(axis, "final", "gimbal", values=gains)
    without = make_controller(axis, "final", "gimbal")
    for c in (with_it, without):
        c.reset(inputs[0][0], inputs[0][1])
    return np.array([with_it.update(*x) - without.update(*x) for x in inputs])


def test_the_extensions_feed_forward_is_the_plant_inverse_along_the_path():
    """On a quadratic path leaving rest (rate w0 + alpha t from t = 0, the gimbal at rest
    before), with the exact acceleration given: kA sees the rate's step from rest as a
    pulse w0 / T (plus half of alpha, the trapezoid rule) on the first sample and then
    alpha itself; tF adds its time constant times the feed-forward's difference (the input
    filter's inverse), so the first sample's pulse is followed by its opposite. Written out
    by hand, the measured position on the set point (no error: no integral)."""
    T, w0, alpha = 0.01, 0.175, -0.0278
    kV, kA, uC, tF = 0.05, 0.2, 0.22, 0.008
    path = [(4.805 + w0 * k * T + 0.5 * alpha * (k * T) ** 2, w0 + alpha * k * T)
            for k in range(6)]
    inputs = [(p, p, w, alpha) for p, w in path]
    got = _extension_part("inner", {"kV": kV, "kA": kA, "uC": uC, "tF": tF}, inputs)
    f = [kV * w + kA * (w0 / T + alpha / 2 if k == 0 else alpha) + uC
         for k, (_, w) in enumerate(path)]
    want = [f[k] + tF * (f[k] - (f[k - 1] if k else 0.0)) / T for k in range(6)]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert got[0] > 3.5 and got[1] < 0.0  # the pulse and its opposite


def test_without_the_acceleration_input_the_kick_is_the_rates_difference():
    """The acceleration input unconnected (0): a_sp is the backward difference of the
    rate, as before the input existed (scenarios that do not connect it run as they did)."""
    T = 0.01
    rates = [0.175, 0.1747, 0.1744, 0.0, 0.0]
    inputs = [(4.9, 4.9, w, 0.0) for w in rates]
    got = _extension_part("inner", {"kA": 0.2}, inputs)
    previous = [0.0, *rates[:-1]]
    np.testing.assert_allclose(got, [0.2 * (w - p) / T for w, p in zip(rates, previous,
                                                                        strict=True)],
                               rtol=0, atol=1e-12)


def test_while_the_set_point_rests_the_dead_zone_inverse_acts_in_the_pds_direction():
    """The set point standing (rate and acceleration 0) with the gimbal off it: uD in the
    direction of the PD's output, full at REST_FEEDBACK_SCALE of it (the inner law's
    output without the extension is that output: u = c, the high-pass C_FF silent on a
    set point that stands). The integral (kI) does not turn it: 2 mrad of error held for
    ten samples, then the gimbal 30 urad past the set point."""
    uD = 0.22
    for error in (2e-3, -2e-3, 3e-5, -3e-5, 0.0):
        sp = INNER_START + 0.1
        inputs = [(sp, sp - error, 0.0, 0.0)] * 3
        without = make_controller("inner", "final", "gimbal")
        without.reset(sp, sp - error)
        pd = np.array([without.update(*x) for x in inputs])
        want = uD * np.clip(pd / REST_FEEDBACK_SCALE, -1.0, 1.0)
        got = _extension_part("inner", {"uD": uD}, inputs)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)  # the PD's steady rounding
        assert np.sign(got[0]) == np.sign(error)
    sp = INNER_START + 0.1
    held = [(sp, sp - 2e-3, 0.0, 0.0)] * 10 + [(sp, sp + 3e-5, 0.0, 0.0)] * 2
    controller = make_controller("inner", "final", "gimbal", values={"uD": uD, "kI": 50.0})
    controller.reset(*held[0][:2])
    for x in held[:-1]:
        controller.update(*x)
    assert controller.integral > 0.009  # V: it would hold the command positive
    thesis = make_controller("inner", "final", "gimbal")
    thesis.reset(*held[0][:2])
    pd = [thesis.update(*x) for x in held][-1]
    assert pd < 0.0
    assert controller.update(*held[-1]) == pytest.approx(
        pd + controller.integral + uD * max(-1.0, pd / REST_FEEDBACK_SCALE), abs=1e-9)


def test_a_set_point_that_moves_or_is_about_to_has_no_dead_zone_inverse():
    """Moving (rate beyond FRICTION_RATE_SCALE), or standing but accelerating so that
    REST_HORIZON ahead it moves that fast (the outer flare's start): no uD term; in between
    it fades linearly: a quarter of the scale leaves three quarters of it."""
    uD, sp = 0.22, INNER_START + 0.1
    for error in (2e-3, -2e-3):
        moving = _extension_part("inner", {"uD": uD}, [(sp, sp - error, -0.05, 0.0)] * 3)
        np.testing.assert_allclose(moving, 0.0, rtol=0, atol=1e-12)
        alpha = FRICTION_RATE_SCALE / REST_HORIZON
        starting = _extension_part("inner", {"uD": uD}, [(sp, sp - error, 0.0, alpha)] * 3)
        np.testing.assert_allclose(starting, 0.0, rtol=0, atol=1e-12)
        rate = 0.25 * FRICTION_RATE_SCALE
        fading = _extension_part("inner", {"uD": uD}, [(sp, sp - error, rate, 0.0)] * 3)
        np.testing.assert_allclose(fading, 0.75 * uD * np.sign(error), rtol=0, atol=1e-12)


@pytest.mark.parametrize("axis", ["inner", "outer"])
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_first_output_is_the_first_sample_and_leaves_the_state(axis, strategy):
    """first_output (what a controller FMU outputs in initialisation) is update after reset
    on the same inputs, and the controller goes on as if it had not been called."""
    gains = {"kI": 5.0, "kV": 0.1, "kA": 0.2, "uC": 0.2, "tF": 0.005} \
        if strategy == "final" else None
    inputs = [(START[axis] + 0.002 * k, START[axis] + 0.001 * k, 0.2, 0.01) for k in range(8)]
    probe = make_controller(axis, strategy, "gimbal", values=gains)
    fresh = make_controller(axis, strategy, "gimbal", values=gains)
    for c in (probe, fresh):
        c.reset(*inputs[0][:2])
    first = probe.first_output(*inputs[0])
    fresh.reset(*inputs[0][:2])
    assert first == fresh.update(*inputs[0])
    probe.reset(*inputs[0][:2])
    for x in inputs[1:4]:  # mid-run too: the state is put back
        probe.update(*x)
    state = probe.get_state()
    probe.first_output(*inputs[5])
    assert probe.get_state() == state


# -- the extension's stale-measurement guard -----------------------------------------------
GUARDED = {"kI": 5.0, "kV": 0.2, "kA": 0.02, "uC": 0.03}


def _ramp_run(axis: str, frozen: range, steps: int = 120, slope: float = 0.12,
              values: dict | None = None) -> tuple[list[float], object]:
    """The final controller of ``axis`` on a set point ramping at ``slope`` (rad/s) while
    the measured position follows it 1 mrad behind, except over the samples ``frozen``,
    where it repeats the reading of the sample before; the voltages (V) and the
    controller."""
    from controllers.laws import FinalController

    ctrl = make_controller(axis, "final", "nonlinear", GUARDED if values is None else values)
    assert isinstance(ctrl, FinalController)
    start, T = 4.805 if axis == "inner" else 2.08, ctrl.period
    ctrl.reset(start, start - 1e-3)  # already tracking 1 mrad behind: the guard's mean too
    out, reading = [], start
    for k in range(steps):
        sp = start + slope * k * T
        if k not in frozen:
            reading = sp - 1e-3
        out.append(ctrl.update(sp, reading, slope, 0.0))
    return out, ctrl


@pytest.mark.parametrize("axis", ["inner", "outer"])
def test_a_frozen_reading_holds_the_feedback_on_the_mean_fresh_error(axis):
    """A reading that repeats exactly while the set point ramps (tens of encoder counts a
    sample) holds the error at its mean fresh value: the voltage is the one of a gimbal
    still tracking 1 mrad behind, where without the guard the growing error winds the
    loop up; the integral holds meanwhile."""
    frozen = range(60, 90)
    held, ctrl = _ramp_run(axis, frozen)
    tracking, _ = _ramp_run(axis, range(0))
    # the held loop is the tracking one but for the integral, which holds: the tracking
    # loop's adds kI T e each sample
    step = GUARDED["kI"] * ctrl.period * 1e-3
    for k in frozen:
        assert held[k] - tracking[k] == pytest.approx(-step * (k - 59), abs=1e-9)
    unguarded = make_controller(axis, "final", "nonlinear", GUARDED)
    unguarded.stale_step = 0.0  # the guard off: the error grows to 30 samples of the ramp
    start = 4.805 if axis == "inner" else 2.08
    unguarded.reset(start, start)
    reading, wound = start, []
    for k in range(90):
        sp = start + 0.12 * k * unguarded.period
        if k not in frozen:
            reading = sp - 1e-3
        wound.append(unguarded.update(sp, reading, 0.12, 0.0))
    assert wound[89] - tracking[89] > 0.2  # volts more than the tracking loop's
    assert ctrl.repeats == 0  # the reading moved again after the freeze


def test_the_guard_gives_the_feedback_back_after_its_hold_limit():
    from controllers.laws import STALE_HOLD_LIMIT

    frozen = range(10, 10 + STALE_HOLD_LIMIT + 20)
    held, ctrl = _ramp_run("inner", frozen, steps=10 + STALE_HOLD_LIMIT + 20)
    tracking, _ = _ramp_run("inner", range(0), steps=10 + STALE_HOLD_LIMIT + 20)
    k = 10 + STALE_HOLD_LIMIT
    step = GUARDED["kI"] * ctrl.period * 1e-3  # the tracking loop's integral goes on
    assert held[k - 1] - tracking[k - 1] == pytest.approx(-step * STALE_HOLD_LIMIT, abs=1e-9)
    assert held[k + 5] - tracking[k + 5] > 0.1  # then the real (frozen) error acts


def test_the_guard_holds_the_mean_error_of_a_limit_cycle_not_its_last_peak():
    """Readings that swing +-0.5 mrad about 1 mrad behind (a limit cycle around the dead
    zone), then freeze on a swing's peak: the guard holds about the mean, 1 mrad, where
    holding the last fresh error would hold the peak (1.5 mrad) for the whole freeze."""
    from controllers.laws import STALE_ERROR_SAMPLES, FinalController

    ctrl = make_controller("inner", "final", "nonlinear", GUARDED)
    assert isinstance(ctrl, FinalController)
    start, T = 4.805, ctrl.period
    ctrl.reset(start, start - 1e-3)
    reading = start
    for k in range(80):
        sp = start + 0.12 * k * T
        if k < 60:
            reading = sp - 1e-3 - (0.5e-3 if k % 2 else -0.5e-3)
            last = sp - reading
        ctrl.update(sp, reading, 0.12, 0.0)
        if k >= 60:
            assert ctrl.repeats == k - 59  # the freeze is seen
    assert last == pytest.approx(1.5e-3, abs=1e-12)  # it froze on a peak
    # an exponential average over N samples of a +-0.5 mrad square wave: within
    # 0.5 / (2 N - 1) mrad of its mean
    assert ctrl.fresh_error == pytest.approx(1e-3, abs=0.5e-3 / (2 * STALE_ERROR_SAMPLES - 1)
                                             * 1.01)


def test_a_standing_reading_under_a_standing_set_point_is_no_freeze():
    """A gimbal at rest under a set point that does not move repeats its reading: the
    feedback acts on it (the guard needs the set point to move)."""
    held, ctrl = _ramp_run("inner", range(5, 40), steps=40, slope=0.0)
    ctrl2 = make_controller("inner", "final", "nonlinear", GUARDED)
    ctrl2.stale_step = 0.0
    ctrl2.reset(4.805, 4.805 - 1e-3)  # as _ramp_run
    expected = [ctrl2.update(4.805, 4.805 - 1e-3, 0.0, 0.0) for _ in range(40)]
    assert held == expected and ctrl.repeats == 0


@pytest.mark.parametrize("axis", ["inner", "outer"])
def test_a_gimbal_that_has_not_yet_turned_a_count_is_no_freeze(axis):
    """A gimbal starting from rest under a path that moves tens of counts a sample: its
    encoder reads the start's count again at the first samples (on a rig the SAMPLE comes
    a few ms after the first command acts), which is no frozen sensor: the feedback acts on
    the real error, as without the guard. Once the reading has changed, a repeat is one."""
    from controllers.laws import FinalController

    start = 4.805 if axis == "inner" else 2.08
    guarded = make_controller(axis, "final", "nonlinear", GUARDED)
    unguarded = make_controller(axis, "final", "nonlinear", GUARDED)
    assert isinstance(guarded, FinalController)
    unguarded.stale_step = 0.0
    T = guarded.period
    readings = [start, start, start, start + 0.3e-3, start + 0.3e-3]
    for ctrl in (guarded, unguarded):
        ctrl.reset(start, start)
    for k, reading in enumerate(readings):
        sp = start + 0.175 * k * T  # 1.75 mrad a sample: 36 counts of the inner encoder
        got = guarded.update(sp, reading, 0.175, 0.0)
        want = unguarded.update(sp, reading, 0.175, 0.0)
        if k < 4:
            assert got == want and guarded.repeats == 0, k
    assert guarded.repeats == 1 and got != want  # armed by the change at k = 3


def test_the_thesis_structure_has_no_guard():
    """Without the extension (the thesis tables) a frozen reading acts as it reads."""
    held, ctrl = _ramp_run("inner", range(20, 40), steps=40, values={})
    assert ctrl.repeats == 0 and not ctrl.extension.active
    tracking, _ = _ramp_run("inner", range(0), steps=40, values={})
    assert held[39] - tracking[39] > 0.1
