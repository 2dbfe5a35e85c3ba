"""The rig's sensors (Sect. 2.2): the position encoder, the current sensor and the
alpha-beta filter the microprocessor computes the rate with. Used by the virtual gimbal
and, for a like-for-like comparison, optionally by the plant FMUs."""

from __future__ import annotations

import math

from models.params import ParameterSet


def radians_per_count(counts_per_rev: int) -> float:
    """The encoder's resolution.

    Parameters
    ----------
    counts_per_rev : int
        Encoder counts per revolution.

    Returns
    -------
    float
        Angle of one count (rad).
    """
    return 2.0 * math.pi / counts_per_rev


def counts_to_radians(counts, counts_per_rev: int):
    """An encoder reading as an angle: the one conversion of counts to radians.

    Parameters
    ----------
    counts : int or ndarray
        Encoder reading (counts).
    counts_per_rev : int
        Encoder counts per revolution (HELLO_REPLY's, or the parameter file's
        ``sensors.encoder_counts``).

    Returns
    -------
    float or ndarray
        Position (rad): ``counts`` times :func:`radians_per_count`.
    """
    return counts * radians_per_count(counts_per_rev)


def counts_to_amps(counts, amps_per_count: float):
    """A current-sensor reading as a current: the one conversion of counts to amperes.

    Parameters
    ----------
    counts : int or ndarray
        Current-sensor reading (counts).
    amps_per_count : float
        The sensor's resolution (A per count; HELLO_REPLY's, or ``sensors.current_lsb``).

    Returns
    -------
    float or ndarray
        Current (A).
    """
    return counts * amps_per_count


class Encoder:
    """Absolute encoder: position (rad) to counts and back."""

    def __init__(self, counts_per_rev: int):
        if counts_per_rev < 1:
            raise ValueError(f"encoder counts per revolution must be >= 1, got {counts_per_rev}")
        self.counts_per_rev = int(counts_per_rev)
        self.resolution = radians_per_count(self.counts_per_rev)  # rad per count

    def counts(self, position: float) -> int:
        return round(position / self.resolution)

    def position(self, counts: int) -> float:
        return counts * self.resolution

    def quantize(self, position: float) -> float:
        return self.position(self.counts(position))


class CurrentSensor:
    """Signed converter: ``lsb`` amperes per count, saturating at +-``limit``."""

    def __init__(self, lsb: float, limit: float):
        if not (lsb > 0 and limit > 0):
            raise ValueError(f"current sensor needs lsb > 0 and limit > 0, got {lsb}, {limit}")
        self.lsb = lsb
        self.limit = limit
        self.max_counts = math.floor(limit / lsb + 1e-9)

    def counts(self, current: float) -> int:
        c = round(current / self.lsb)
        return max(-self.max_counts, min(self.max_counts, c))

    def current(self, counts: int) -> float:
        return counts_to_amps(counts, self.lsb)

    def saturated(self, current: float) -> bool:
        return abs(current) > self.limit


class AlphaBetaFilter:
    """Rate from sampled positions (Sect. 2.2), run on the microprocessor's fixed control
    tick: each update predicts x += T v, then corrects with the residual r: x += alpha r,
    v += beta r / T, always with the tick's period T.

    The gains are those of a filter sampled every T; fed at irregular times with the actual
    time since the last update instead, it is not the same filter and can diverge (a
    sample 0.2 ms after another makes beta / dt 50 times larger). A device therefore feeds
    it only on its tick and reads the rate estimate in between
    (tests/hardware/test_device.py)."""

    def __init__(self, alpha: float, beta: float, period: float):
        if not (0 < alpha <= 1 and 0 <= beta < 2 and period > 0):
            raise ValueError(f"alpha-beta filter needs 0 < alpha <= 1, 0 <= beta < 2, "
                             f"period > 0; got {alpha}, {beta}, {period}")
        self.alpha, self.beta, self.period = alpha, beta, period
        self.x = 0.0
        self.v = 0.0

    def reset(self, position: float) -> None:
        self.x, self.v = position, 0.0

    def update(self, measured: float) -> float:
        """One tick: feed the position measured at it (rad); returns the rate estimate
        (rad/s)."""
        predicted = self.x + self.period * self.v
        residual = measured - predicted
        self.x = predicted + self.alpha * residual
        self.v += self.beta * residual / self.period
        return self.v


def sensors_of(params: ParameterSet) -> tuple[Encoder, CurrentSensor]:
    """The encoder and current sensor of a gimbal parameter file."""
    return (Encoder(int(params.value("sensors.encoder_counts"))),
            CurrentSensor(params.value("sensors.current_lsb"),
                          params.value("drive.current_sensor_limit")))
