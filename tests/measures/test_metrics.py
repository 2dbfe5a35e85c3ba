"""Accuracy measures of the thesis against hand computations and naive references:
RMS error (2.8), fit % (3.9) and the moving RMS position error (4.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from measures.accuracy import (
    ACCURACY_GOAL,
    MRMS_SAMPLE_TIME,
    MRMS_WINDOW,
    MovingRms,
    errors_when_measured,
    fit_percent,
    moving_rms,
    rms_error,
    setpoint_when_measured,
)

HYPOTHESIS = settings(derandomize=True, max_examples=60, deadline=None)


def naive_moving_rms(error, window: int) -> np.ndarray:
    """(4.3) literally, O(K N): for k = 1..K,
    sqrt(sum_{n = max(1, k-N+1)}^{k} e[n]^2 / min(k, N)) (1-based n, k)."""
    e = [float(x) for x in error]
    out = []
    for k in range(1, len(e) + 1):
        first = max(1, k - window + 1)
        total = sum(e[n - 1] ** 2 for n in range(first, k + 1))
        out.append(math.sqrt(total / min(k, window)))
    return np.array(out)


# ------------------------------------------------------------------ RMS error (2.8)


def test_rms_error_hand_case():
    """(2.8) y = [1, 2, 3, 4], y_hat = [1, 2, 3, 5]: differences 0, 0, 0, -1,
    sum of squares 1, N = 4: sqrt(1/4) = 0.5."""
    assert rms_error([1, 2, 3, 4], [1, 2, 3, 5]) == pytest.approx(0.5, rel=1e-15)


def test_rms_error_second_hand_case():
    """y = [0.1, -0.2, 0.3], y_hat = 0: (0.01 + 0.04 + 0.09)/3 = 0.046667, sqrt = 0.216025."""
    assert rms_error([0.1, -0.2, 0.3], [0.0, 0.0, 0.0]) == pytest.approx(
        math.sqrt(0.14 / 3), rel=1e-12)
    assert rms_error([0.1, -0.2, 0.3], [0.0, 0.0, 0.0]) == pytest.approx(0.216025, abs=1e-6)


def test_rms_error_is_symmetric_and_zero_for_identical_series():
    a, b = [1.0, 5.0, -2.0], [0.5, 4.0, -1.0]
    assert rms_error(a, b) == rms_error(b, a)
    assert rms_error(a, a) == 0.0


@HYPOTHESIS
@given(values=st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=50),
       offset=st.floats(-10.0, 10.0))
def test_rms_error_of_a_constant_offset_is_its_magnitude(values, offset):
    """(2.8) with y_hat = y + d: sqrt(N d^2 / N) = |d| (abs 1e-9: y + d rounds at
    ulp(1e3) ~ 1e-13)."""
    shifted = [v + offset for v in values]
    assert rms_error(values, shifted) == pytest.approx(abs(offset), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize(
    ("a", "b"),
    [([1.0, 2.0], [1.0, 2.0, 3.0]), ([], []), ([[1.0, 2.0]], [[1.0, 2.0]])],
    ids=["mismatched", "empty", "two-dimensional"],
)
def test_rms_error_rejects_bad_input(a, b):
    with pytest.raises(ValueError):
        rms_error(a, b)


# ---------------------------------------------------------------------- fit % (3.9)


def test_fit_percent_hand_case():
    """(3.9) x_ref = [1, 2, 3, 4] (mean 2.5), x = [1, 2, 3, 5]:
    ||x_ref - x|| = ||[0, 0, 0, -1]|| = 1;
    ||x_ref - mean|| = ||[-1.5, -0.5, 0.5, 1.5]|| = sqrt(2.25 + 0.25 + 0.25 + 2.25) = sqrt(5);
    fit = (1 - 1/sqrt(5)) 100 = (1 - 0.447214) 100 = 55.2786 %."""
    assert fit_percent([1, 2, 3, 4], [1, 2, 3, 5]) == pytest.approx(55.2786, abs=1e-4)
    assert fit_percent([1, 2, 3, 4], [1, 2, 3, 5]) == pytest.approx(
        (1 - 1 / math.sqrt(5)) * 100, rel=1e-12)


def test_fit_percent_is_100_for_identical_series():
    assert fit_percent([0.3, -1.0, 2.0, 7.5], [0.3, -1.0, 2.0, 7.5]) == 100.0


def test_fit_percent_is_0_for_the_reference_mean():
    """x = mean(x_ref) = 2.5 everywhere: ||x_ref - x|| = ||x_ref - mean||, fit 0 %."""
    assert fit_percent([1, 2, 3, 4], [2.5, 2.5, 2.5, 2.5]) == pytest.approx(0.0, abs=1e-12)


def test_fit_percent_is_negative_for_a_worse_fit():
    """x = reversed [4, 3, 2, 1]: ||x_ref - x|| = ||[-3, -1, 1, 3]|| = sqrt(20) = 2 sqrt(5),
    fit = (1 - 2) 100 = -100 % (worse than the mean, like the thesis's -83.63 %)."""
    assert fit_percent([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-100.0, rel=1e-12)


@HYPOTHESIS
@given(reference=st.lists(st.floats(-100.0, 100.0), min_size=2, max_size=40),
       scale=st.floats(-3.0, 5.0))
def test_fit_percent_of_a_scaled_deviation(reference, scale):
    """x = m + s (x_ref - m), m = mean(x_ref): x_ref - x = (1 - s)(x_ref - m), so
    fit = (1 - |1 - s|) 100 (s = 1: 100 %, s = 0: 0 %, s = -1 or 3: -100 %)."""
    ref = np.array(reference)
    m = ref.mean()
    spread = np.linalg.norm(ref - m)
    if spread < 1e-6 * max(1.0, float(np.abs(ref).max())):
        return  # (numerically) constant reference: covered by the ValueError test
    x = m + scale * (ref - m)
    assert fit_percent(ref, x) == pytest.approx((1 - abs(1 - scale)) * 100, abs=1e-6)


@pytest.mark.parametrize(
    ("ref", "sim"),
    [([2.0, 2.0, 2.0], [1.0, 2.0, 3.0]), ([1.0, 2.0], [1.0, 2.0, 3.0]), ([], []),
     ([[1.0, 2.0], [3.0, 4.0]], [[1.0, 2.0], [3.0, 4.0]])],
    ids=["constant-reference", "mismatched", "empty", "two-dimensional"],
)
def test_fit_percent_rejects_bad_input(ref, sim):
    with pytest.raises(ValueError):
        fit_percent(ref, sim)


def test_fit_percent_constant_reference_message_says_why():
    with pytest.raises(ValueError, match="constant"):
        fit_percent([5.0, 5.0], [5.0, 4.0])


# ------------------------------------------------------------------- moving RMS (4.3)


def test_moving_rms_constants_are_the_thesis_values():
    """(4.3): N = 50 samples of 0.01 s (a 0.5 s window); goal mRMS < 2.00 mrad."""
    assert MRMS_WINDOW == 50
    assert MRMS_SAMPLE_TIME == 0.01
    assert MRMS_WINDOW * MRMS_SAMPLE_TIME == pytest.approx(0.5)
    assert ACCURACY_GOAL == 2.0e-3


def test_moving_rms_hand_case_window_3():
    """(4.3) with N = 3 on e = [3, 4, 0, 0, 0, 6]; the divisor is min(k, N):
    k=1: sqrt(9/1) = 3;  k=2: sqrt((9 + 16)/2) = sqrt(12.5) = 3.5355;
    k=3: sqrt(25/3) = 2.8868;  k=4: sqrt((16 + 0 + 0)/3) = 2.3094;
    k=5: sqrt(0/3) = 0;  k=6: sqrt((0 + 0 + 36)/3) = sqrt(12) = 3.4641."""
    expected = [3.0, math.sqrt(12.5), math.sqrt(25 / 3), math.sqrt(16 / 3), 0.0,
                math.sqrt(12.0)]
    got = moving_rms([3.0, 4.0, 0.0, 0.0, 0.0, 6.0], window=3)
    assert got.shape == (6,)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=0)
    np.testing.assert_allclose(got, [3.0, 3.5355, 2.8868, 2.3094, 0.0, 3.4641], atol=1e-4)


def test_moving_rms_default_window_is_50_samples():
    """A single unit error at k = 1: mRMS[k] = sqrt(1/k) while it is in the window
    (k <= 50), then 0 (k >= 51): the default N is 50."""
    e = np.zeros(70)
    e[0] = 1.0
    got = moving_rms(e)
    k = np.arange(1, 51)
    np.testing.assert_allclose(got[:50], np.sqrt(1.0 / k), rtol=1e-12)
    np.testing.assert_array_equal(got[50:], 0.0)


def test_moving_rms_of_a_constant_error_is_its_magnitude():
    """e[n] = -3 mrad: every window holds min(k, N) copies of 9e-6, mRMS = 3 mrad."""
    np.testing.assert_allclose(moving_rms(np.full(120, -3e-3)), 3e-3, rtol=1e-12)


@pytest.mark.parametrize("window", [1, 3, 50, 2000])
def test_moving_rms_equals_naive_implementation_on_seeded_random_errors(window):
    """1000 samples of a few mrad (seeded), windows shorter and longer than the series.

    moving_rms subtracts running sums of squares: the rounding is eps times the total sum
    (~1e-2 rad^2 here), absolute not relative, so a 1-sample window on a few-urad error loses
    relative digits; atol 1e-9 max|e| (1e-11 rad) allows that and nothing coarser."""
    rng = np.random.default_rng(43)
    e = 3e-3 * rng.standard_normal(1000) + 1e-3 * np.sin(np.arange(1000) * 0.05)
    np.testing.assert_allclose(moving_rms(e, window), naive_moving_rms(e, window),
                               rtol=1e-9, atol=1e-9 * np.abs(e).max())


@HYPOTHESIS
@given(error=st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=80),
       window=st.integers(1, 20))
def test_moving_rms_equals_naive_implementation_property(error, window):
    """Tolerance: the running-sum form rounds in the squares, |d sum| <= K eps max e^2, so
    |d mRMS| <= sqrt(K eps) max|e| ~ 1.3e-7 max|e| for K <= 80."""
    scale = max(abs(x) for x in error)
    np.testing.assert_allclose(moving_rms(error, window), naive_moving_rms(error, window),
                               rtol=1e-9, atol=1e-6 * scale)


@pytest.mark.parametrize("window", [0, -5])
def test_moving_rms_rejects_a_window_below_one(window):
    with pytest.raises(ValueError, match=str(window)):
        moving_rms([1.0, 2.0], window)
    with pytest.raises(ValueError, match=str(window)):
        MovingRms(window)


def test_moving_rms_rejects_two_dimensional_input():
    with pytest.raises(ValueError):
        moving_rms([[1.0, 2.0], [3.0, 4.0]])


def test_streaming_moving_rms_hand_case_and_maximum():
    """Same hand case as above (N = 3): the maximum of 3, 3.5355, 2.8868, 2.3094, 0, 3.4641
    is sqrt(12.5) at k = 2."""
    stream = MovingRms(3)
    assert stream.maximum == 0.0
    values = [stream.update(x) for x in (3.0, 4.0, 0.0, 0.0, 0.0, 6.0)]
    np.testing.assert_allclose(values, [3.0, math.sqrt(12.5), math.sqrt(25 / 3),
                                        math.sqrt(16 / 3), 0.0, math.sqrt(12.0)], rtol=1e-12)
    assert stream.maximum == pytest.approx(math.sqrt(12.5), rel=1e-15)


@pytest.mark.parametrize("window", [1, 7, 50])
def test_streaming_moving_rms_equals_batch_and_tracks_the_maximum(window):
    rng = np.random.default_rng(2024)
    e = 2e-3 * rng.standard_normal(600)
    e[300:320] += 8e-3  # a burst, so the maximum is not at the start
    stream = MovingRms(window)
    streamed = np.array([stream.update(float(x)) for x in e])
    batch = moving_rms(e, window)
    # atol: the batch form's running-sum rounding (see the naive comparison above)
    np.testing.assert_allclose(streamed, batch, rtol=1e-9, atol=1e-9 * np.abs(e).max())
    np.testing.assert_allclose(streamed, naive_moving_rms(e, window), rtol=1e-12, atol=0)
    assert stream.maximum == pytest.approx(float(batch.max()), rel=1e-9)
    assert stream.maximum == max(streamed)


def test_streaming_moving_rms_default_window_is_50():
    stream = MovingRms()
    assert stream.window == 50
    values = [stream.update(1.0 if k == 0 else 0.0) for k in range(60)]
    assert values[49] == pytest.approx(math.sqrt(1 / 50), rel=1e-12)
    assert values[50] == 0.0


def test_a_position_measured_before_its_row_is_compared_with_the_set_point_then():
    """A gimbal that follows a ramp exactly, measured 4 ms before each 10 ms row (a rig's
    SAMPLE): against the set point when measured its error is 0; paired with the row's set
    point it would be the ramp's rate times 4 ms. Without the instants, the row's own."""
    rate, lead = 0.13, 0.004
    t = np.arange(0, 0.5, 0.01)
    setpoint = 4.8 + rate * t
    measured_at = np.concatenate(([0.0], t[1:] - lead))
    position = 4.8 + rate * measured_at
    assert np.max(np.abs(errors_when_measured(t, setpoint, position, measured_at))) < 1e-15
    paired = errors_when_measured(t, setpoint, position)
    assert np.allclose(paired, rate * lead, rtol=0, atol=1e-15)
    assert np.array_equal(paired, setpoint[1:] - position[1:])


def test_a_measurement_outside_its_rows_takes_the_nearer_rows_set_point():
    """Held over a link dropout (older than the previous row) or taken by a late step (after
    its row): the set point of the nearer of the two rows."""
    sp = setpoint_when_measured([1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [0.0, 0.0, 0.0],
                                [0.01, 0.01, 0.01], [-0.05, 0.0025, 0.02])
    assert list(sp) == [1.0, 1.25, 2.0]

