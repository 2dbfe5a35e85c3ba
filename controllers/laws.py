"""The three control laws of Ch. 4, sampled at T = 10 ms, output clamped to the drive.

Every law maps (set point, measured position) to a commanded voltage. Continuous forms are
those of the thesis; the discrete ones are derived from them by Tustin (scipy), never
typed in (the printed discrete coefficients are test references, tests/test_controllers.py).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable

from controllers.discrete import DiscreteFilter, tustin
from models.drive import clamp as clamp_voltage


def pd_continuous(kP: float, kD: float, kN: float) -> tuple[list[float], list[float]]:
    """(4.10a)/(4.14a)/(4.16b): ``kP + kD s / (s/kN + 1)`` as (num, den) in s."""
    return [kP / kN + kD, kP], [1.0 / kN, 1.0]


def feedforward_continuous(kFF: float, corner_hz: float) -> tuple[list[float], list[float]]:
    """(4.16a)/(4.21b): ``kFF s / (s + 2 pi f_c)`` as (num, den) in s."""
    return [kFF, 0.0], [1.0, 2.0 * math.pi * corner_hz]


def lead_lag_continuous(gain: float, zero_time_constant: float,
                        pole_time_constants: list[float]) -> tuple[list[float], list[float]]:
    """(4.5): ``P (1 + tz s) / prod(1 + tp s)`` as (num, den) in s; P alone for (4.2)."""
    den = [1.0]
    for tp in pole_time_constants:
        den = _poly_mul(den, [tp, 1.0])
    num = [gain * zero_time_constant, gain] if zero_time_constant else [gain]
    return num, den


def _poly_mul(p: list[float], q: list[float]) -> list[float]:
    out = [0.0] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            out[i + j] += a * b
    return out


class Controller(ABC):
    """A sampled position controller: ``update(set point, measured) -> voltage``.

    Parameters
    ----------
    period : float
        Sample time T (s).
    """

    strategy = ""

    def __init__(self, period: float):
        self.period = period
        self.last_output = 0.0

    @abstractmethod
    def reset(self, setpoint: float, measured: float) -> None:
        """Start in steady state at ``setpoint``/``measured`` (rad), output zero error."""

    @abstractmethod
    def _law(self, setpoint: float, error: float) -> float:
        """Unclamped output (V) for this sample."""

    def update(self, setpoint: float, measured: float) -> float:
        """One sample: set point and measured position (rad) in, voltage (V) out."""
        u = clamp_voltage(self._law(setpoint, setpoint - measured))
        self.last_output = u
        return u

    @abstractmethod
    def filters(self) -> list[DiscreteFilter]:
        """The discrete filters (for state save/restore)."""

    def get_state(self) -> tuple[float, ...]:
        """All internal state as floats."""
        return (self.last_output, *(v for f in self.filters() for v in f.state))

    def set_state(self, state: tuple[float, ...]) -> None:
        """Restore a state from :meth:`get_state`."""
        values = list(state)
        expected = 1 + sum(len(f.state) for f in self.filters())
        if len(values) != expected:
            raise ValueError(f"{type(self).__name__} state has {expected} entries, "
                             f"got {len(values)}")
        self.last_output = float(values.pop(0))
        for f in self.filters():
            n = len(f.state)
            f.state = [float(v) for v in values[:n]]
            del values[:n]


class LinearController(Controller):
    """(4.2) inner P, (4.5)-(4.7) outer lead-lag: ``C(s) theta_e``."""

    strategy = "linear"

    def __init__(self, period: float, gain: float, zero_time_constant: float = 0.0,
                 pole_time_constants: tuple[float, ...] = ()):
        super().__init__(period)
        self.gain = gain
        self.continuous = lead_lag_continuous(gain, zero_time_constant,
                                              list(pole_time_constants))
        self.filter = DiscreteFilter(*tustin(*self.continuous, period))

    def filters(self) -> list[DiscreteFilter]:
        return [self.filter]

    def reset(self, setpoint: float, measured: float) -> None:
        self.filter.reset(setpoint - measured)
        self.last_output = 0.0

    def _law(self, setpoint: float, error: float) -> float:
        return self.filter(error)


class GainSchedulingController(Controller):
    """(4.10)/(4.14): ``c = C_PD theta_e``, ``u = c g_inv(c)``."""

    strategy = "gain_scheduling"

    def __init__(self, period: float, kP: float, kD: float, kN: float,
                 inverse_gain: Callable[[float], float]):
        super().__init__(period)
        self.kP, self.kD, self.kN = kP, kD, kN
        self.continuous = pd_continuous(kP, kD, kN)
        self.pd = DiscreteFilter(*tustin(*self.continuous, period))
        self.inverse_gain = inverse_gain

    def filters(self) -> list[DiscreteFilter]:
        return [self.pd]

    def reset(self, setpoint: float, measured: float) -> None:
        self.pd.reset(setpoint - measured)
        self.last_output = 0.0

    def _law(self, setpoint: float, error: float) -> float:
        c = self.pd(error)
        return c * self.inverse_gain(c)


class FinalController(Controller):
    """(4.16)-(4.20) inner, (4.21)-(4.25) outer: ``c = C_FF theta_sp + C_PD theta_e``,
    ``u = c`` (inner) or ``u = c r_inv(c)`` (outer, gain scheduling kept)."""

    strategy = "final"

    def __init__(self, period: float, kP: float, kD: float, kN: float, kFF: float,
                 ff_corner_hz: float, inverse_gain: Callable[[float], float] | None):
        super().__init__(period)
        self.kP, self.kD, self.kN, self.kFF = kP, kD, kN, kFF
        self.ff_corner_hz = ff_corner_hz
        self.continuous_pd = pd_continuous(kP, kD, kN)
        self.continuous_ff = feedforward_continuous(kFF, ff_corner_hz)
        self.pd = DiscreteFilter(*tustin(*self.continuous_pd, period))
        self.ff = DiscreteFilter(*tustin(*self.continuous_ff, period))
        self.inverse_gain = inverse_gain

    def filters(self) -> list[DiscreteFilter]:
        return [self.pd, self.ff]

    def reset(self, setpoint: float, measured: float) -> None:
        self.pd.reset(setpoint - measured)
        self.ff.reset(setpoint)  # high-pass in steady state: no kick from the initial angle
        self.last_output = 0.0

    def _law(self, setpoint: float, error: float) -> float:
        c = self.ff(setpoint) + self.pd(error)
        return c * self.inverse_gain(c) if self.inverse_gain is not None else c
