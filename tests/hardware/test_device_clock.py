"""The device's clock as the PC reads it (hardware/device_clock.py): the TELEMETRY's u32
device time in µs, unwrapped into seconds since the first reading."""

from __future__ import annotations

import pytest

from hardware.device_clock import WRAP_US, DeviceClock


def test_the_first_reading_is_zero_and_later_ones_count_from_it():
    clock = DeviceClock()
    assert clock.seconds(123_456_789) == 0.0
    assert clock.seconds(123_466_789) == pytest.approx(0.010, abs=1e-12)
    assert clock.seconds(123_476_789) == pytest.approx(0.020, abs=1e-12)


def test_a_reading_past_the_wrap_goes_on_counting():
    clock = DeviceClock()
    clock.seconds(WRAP_US - 4_000)  # 4 ms before the u32 wraps
    assert clock.seconds(6_000) == pytest.approx(0.010, abs=1e-12)


def test_an_hour_and_a_half_of_periods_crosses_the_wrap_once_and_stays_exact():
    clock, raw = DeviceClock(), WRAP_US - 1_000_000
    clock.seconds(raw)
    periods = 90 * 60 * 100  # 90 minutes at 100 Hz: longer than one wrap (71.6 min)
    for _ in range(periods):
        raw = (raw + 10_000) % WRAP_US
        t = clock.seconds(raw)
    assert t == pytest.approx(periods * 0.010, abs=1e-9)


def test_a_stale_reading_counts_back():
    clock = DeviceClock()
    clock.seconds(50)
    clock.seconds(20_050)
    assert clock.seconds(10_050) == pytest.approx(0.010, abs=1e-12)
    assert clock.seconds(30) == pytest.approx(-20e-6, abs=1e-12)  # before the first
