"""Inverse-gain (gain-scheduling) functions of the controllers, (4.8)-(4.9) and
(4.12)-(4.13): the PD output ``c`` is multiplied by a gain that undoes the plant's
voltage-dependent gain (3.20)/(3.30)."""

from __future__ import annotations

from models.functions import horner
from models.params import ParameterSet


def _limited(gain: float, low: float, high: float) -> float:
    """``min(max(gain, low), high)``, the same result for every ``gain`` (NaN stays NaN),
    without the two builtin calls (the controllers' every sample)."""
    gain = low if low > gain else gain
    return high if high < gain else gain


class InnerInverseGain:
    """(4.8)-(4.9): ``v_inv(c)`` limited to [0.25, 0.65] V/V."""

    def __init__(self, params: ParameterSet):
        p = params.section("inverse_gain")
        self.positive = tuple(p["positive"])
        self.negative = tuple(p["negative"])
        self.threshold = p["threshold"]
        self.inside = p["inside"]
        self.minimum, self.maximum = p["minimum"], p["maximum"]

    def __call__(self, c: float) -> float:
        """Gain (V/V) for PD output ``c`` (V)."""
        if c > self.threshold:
            gain = horner(self.positive, c)
        elif c < -self.threshold:
            gain = horner(self.negative, c)
        else:
            gain = self.inside
        return _limited(gain, self.minimum, self.maximum)


class OuterInverseGain:
    """(4.12)-(4.13): ``r_inv(c)``, the extended scheduling of the outer gimbal."""

    def __init__(self, params: ParameterSet):
        p = params.section("inverse_gain")
        self.negative = tuple(p["negative"])
        self.positive = tuple(p["positive"])
        self.at_zero = p["at_zero"]
        self.extension_start, self.extension = p["extension_start"], p["extension"]
        self.negative_limits = (p["negative_minimum"], p["negative_maximum"])
        self.positive_limits = (p["positive_minimum"], p["positive_maximum"])

    def __call__(self, c: float) -> float:
        """Gain (V/V) for PD output ``c`` (V)."""
        if c < 0.0:
            return _limited(horner(self.negative, c), *self.negative_limits)
        if c == 0.0:
            return self.at_zero
        if c >= self.extension_start:
            return self.extension
        return _limited(horner(self.positive, c), *self.positive_limits)


INVERSE_GAINS = {"inner": InnerInverseGain, "outer": OuterInverseGain}
