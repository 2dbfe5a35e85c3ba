"""The three control laws of Ch. 4, sampled at T = 10 ms, output clamped to the drive.

Every law maps (set point, measured position) to a commanded voltage. Continuous forms are
those of the thesis; the discrete ones are derived from them by Tustin (scipy), never
typed in (the printed discrete coefficients are test references,
tests/controllers/test_controllers.py).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property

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


def _bounded(value: float, limit: float) -> float:
    """``min(limit, max(-limit, value))``, the same result for every ``value`` (NaN gives
    ``-limit``), without the two builtin calls (the final controller's every sample)."""
    value = value if value > -limit else -limit
    return value if value < limit else limit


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
    def _law(self, setpoint: float, error: float, setpoint_rate: float,
             setpoint_acceleration: float) -> float:
        """Unclamped output (V) for this sample."""

    def update(self, setpoint: float, measured: float, setpoint_rate: float = 0.0,
               setpoint_acceleration: float = 0.0) -> float:
        """One sample: set point and measured position (rad), the set point's rate (rad/s)
        and acceleration (rad/s^2) in (only the final controller's extension reads those
        two), voltage (V) out."""
        u = clamp_voltage(self._law(setpoint, setpoint - measured, setpoint_rate,
                                    setpoint_acceleration))
        self.last_output = u
        return u

    def first_output(self, setpoint: float, measured: float, setpoint_rate: float = 0.0,
                     setpoint_acceleration: float = 0.0) -> float:
        """The voltage (V) of the first sample for these inputs (as :meth:`update` after
        :meth:`reset` on them), leaving the controller's state as it was: what a
        controller FMU outputs in initialisation mode, so that a host that propagates
        values there applies the first sample's command from the start."""
        state = self.get_state()
        self.reset(setpoint, measured)
        u = self.update(setpoint, measured, setpoint_rate, setpoint_acceleration)
        self.set_state(state)
        return u

    @abstractmethod
    def filters(self) -> list[DiscreteFilter]:
        """The discrete filters (for state save/restore)."""

    def extra_state(self) -> list[float]:
        """State beyond the filters' (the final controller's extension), as floats."""
        return []

    def set_extra_state(self, values: list[float]) -> None:  # noqa: B027 (none by default)
        """Restore :meth:`extra_state`."""

    def get_state(self) -> tuple[float, ...]:
        """All internal state as floats."""
        return (self.last_output, *(v for f in self.filters() for v in f.state),
                *self.extra_state())

    def set_state(self, state: tuple[float, ...]) -> None:
        """Restore a state from :meth:`get_state`."""
        values = list(state)
        expected = 1 + sum(len(f.state) for f in self.filters()) + len(self.extra_state())
        if len(values) != expected:
            raise ValueError(f"{type(self).__name__} state has {expected} entries, "
                             f"got {len(values)}")
        self.last_output = float(values.pop(0))
        for f in self.filters():
            n = len(f.state)
            f.state = [float(v) for v in values[:n]]
            del values[:n]
        self.set_extra_state([float(v) for v in values])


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

    def _law(self, setpoint: float, error: float, setpoint_rate: float,
             setpoint_acceleration: float) -> float:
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

    def _law(self, setpoint: float, error: float, setpoint_rate: float,
             setpoint_acceleration: float) -> float:
        c = self.pd(error)
        return c * self.inverse_gain(c)


#: the final controller's extension gains (an addition to the thesis, docs/tuning.md):
#: with all of them zero (the thesis tables) it is the thesis's (4.16)-(4.25)
EXTENSION_GAINS = ("kI", "kV", "kA", "uC", "tF", "uD")
#: the integral term's bound (V), its anti-windup: well above the few tenths of a volt
#: of friction and load torque it has to hold, well below the drive's limit
INTEGRAL_LIMIT = 1.0
#: what each extension gain does (the FMUs' parameter descriptions)
EXTENSION_DESCRIPTIONS = {
    "kI": f"Integral gain on the position error, the integral bounded to +-{INTEGRAL_LIMIT:g} V",
    "kV": "Feed-forward of the set point's rate",
    "kA": "Feed-forward of the set point's acceleration (with its rate's steps, from rest "
          "at the start, as pulses of one sample)",
    "uC": "Friction and dead-zone feed-forward: this voltage in the direction the set "
          "point moves",
    "tF": "Time constant of the input filter the feed-forward inverts: the feed-forward "
          "plus this times its rate of change",
    "uD": "Dead-zone inverse while the set point rests: this voltage in the direction of "
          "the feedback",
}
#: the set-point rate (rad/s) at which the friction feed-forward reaches uC: a hundredth
#: of the flare's rates (0.1-0.2 rad/s), so the term is a sign that does not chatter
#: when the set point stops
FRICTION_RATE_SCALE = 0.002
#: the set point rests when its rate, and the rate its acceleration gives it over this
#: horizon (s), are both well below FRICTION_RATE_SCALE: it stands, and does not start to
#: move (the outer flare leaves rest with the acceleration of gravity)
REST_HORIZON = 0.1
#: the PD's output (V) at which the dead-zone inverse reaches uD: small against the dead
#: zone (3.14), so that the term is the feedback's sign
REST_FEEDBACK_SCALE = 0.01
#: the extension's stale-measurement guard: a measured position that repeats exactly while
#: the set point moved by more than this many counts of the gimbal's encoder in one sample
#: is a frozen sensor, not a gimbal that stands (the flare moves tens of counts a sample).
#: Armed by the reading's first change after the reset: until the gimbal has turned by one
#: count its encoder repeats, which a gimbal starting from rest may not have done by the
#: first sample (a rig's SAMPLE is taken a few ms after the first command acts)
STALE_ENCODER_COUNTS = 4
#: the longest the guard holds the feedback (samples, 0.5 s at T = 10 ms): a gimbal that
#: really stands still that long gets its feedback back
STALE_HOLD_LIMIT = 50
#: what the guard holds: the mean of the fresh errors over about this many samples (an
#: exponential average, 0.1 s at T = 10 ms), not the last one, which may be a peak of the
#: limit cycle around the dead zone (3.14): held for the whole freeze, a peak drives the
#: gimbal ahead of its path (docs/tuning.md, the stale-measurement guard)
STALE_ERROR_SAMPLES = 10


@dataclass(frozen=True)
class Extension:
    """The final controller's extension (an addition to the thesis, docs/tuning.md):
    integral action and a feed-forward of the plant's inverse along the set point's path,

        u += I + f[k] + tF (f[k] - f[k-1]) / T,
        f = kV w_sp + kA a_sp + uC sat(w_sp / FRICTION_RATE_SCALE)
            + uD r sat(c_PD / REST_FEEDBACK_SCALE),
        r = 1 - sat((|w_sp| + REST_HORIZON |alpha|) / FRICTION_RATE_SCALE),
        I[k] = clip(I[k-1] + kI T e[k], +-INTEGRAL_LIMIT),
        a_sp[k] = alpha[k] + s[k] / T,
        s[k] = w_sp[k] - w_sp[k-1] - T (alpha[k] + alpha[k-1]) / 2,

    with ``w_sp`` and ``alpha`` the set point's rate and acceleration (the flare FMU's
    ``inner_rate``/``inner_acceleration``, the exact derivatives of (2.9)/(2.10), which it
    gives ``lead`` ahead: the path where the voltage will act) and ``w_sp[-1] = alpha[-1] =
    0``. ``s`` is the step of the rate that its acceleration does not explain (0 on the
    smooth path, to the trapezoid rule's error): the flare's initial rate, since the gimbal
    starts at rest, and the stops where the set point reaches an end of its travel or its
    duration arrive as acceleration pulses of one sample. Without the acceleration input
    (``alpha = 0``) ``a_sp`` is the rate's backward difference. ``uC`` is the voltage that
    holds the motor above the dead zone (3.14) while the set point moves. ``uD`` is the
    dead zone's inverse while the set point rests (``r``): that voltage in the direction of
    the PD's output ``c_PD = C_PD theta_e`` (not the integral's, whose charge would push the
    gimbal on past the set point), without which a gimbal without friction at rest (the
    thesis's inner model) coasts on from the last brake with its command inside the dead
    zone; through ``tF`` like the rest of ``f``. ``f`` is then the
    motor's inverse (``kA = R J / K``, ``kV = K + R B / K``) and ``tF`` inverts the input
    filter in front of it ((3.13), (3.24): ``1 / (2 pi f_c)``), so a pulse of ``f`` becomes a
    pulse and its opposite a sample later (``f[-1] = 0``).

    Attributes
    ----------
    kI : float
        Integral gain (V/(rad.s)).
    kV : float
        Rate feed-forward (V.s/rad).
    kA : float
        Acceleration feed-forward (V.s^2/rad).
    uC : float
        Friction and dead-zone feed-forward (V).
    tF : float
        Time constant of the input filter the feed-forward inverts (s).
    uD : float
        Dead-zone inverse while the set point rests (V).
    """

    kI: float = 0.0  # noqa: N815 (the names of the gain tables)
    kV: float = 0.0  # noqa: N815
    kA: float = 0.0  # noqa: N815
    uC: float = 0.0  # noqa: N815
    tF: float = 0.0  # noqa: N815
    uD: float = 0.0  # noqa: N815

    @classmethod
    def of(cls, gains: Mapping[str, float]) -> Extension:
        """The extension of a gain table (missing gains: 0, the thesis structure)."""
        return cls(**{g: float(gains.get(g, 0.0)) for g in EXTENSION_GAINS})

    # cached: the final controller reads them every sample (the gains never change)
    @cached_property
    def uses_rate(self) -> bool:
        """Whether the law reads the set point's rate."""
        return bool(self.kV or self.kA or self.uC)

    @cached_property
    def active(self) -> bool:
        """Whether any gain of the extension is not 0."""
        return self.uses_rate or bool(self.kI or self.uD)


class FinalController(Controller):
    """(4.16)-(4.20) inner, (4.21)-(4.25) outer: ``c = C_FF theta_sp + C_PD theta_e``,
    ``u = c`` (inner) or ``u = c r_inv(c)`` (outer, gain scheduling kept), plus the
    :class:`Extension` (zero in the thesis tables)."""

    strategy = "final"

    def __init__(self, period: float, kP: float, kD: float, kN: float, kFF: float,
                 ff_corner_hz: float, inverse_gain: Callable[[float], float] | None,
                 extension: Extension = Extension(), stale_step: float = 0.0):
        super().__init__(period)
        self.stale_step = stale_step
        self.previous_setpoint = 0.0
        self.previous_measured = 0.0
        self.fresh_error = 0.0
        self.repeats = 0
        self.sensor_moved = False
        self.holding = False
        self.kP, self.kD, self.kN, self.kFF = kP, kD, kN, kFF
        self.ff_corner_hz = ff_corner_hz
        self.continuous_pd = pd_continuous(kP, kD, kN)
        self.continuous_ff = feedforward_continuous(kFF, ff_corner_hz)
        self.pd = DiscreteFilter(*tustin(*self.continuous_pd, period))
        self.ff = DiscreteFilter(*tustin(*self.continuous_ff, period))
        self.inverse_gain = inverse_gain
        self.extension = extension
        self.integral = 0.0
        self.previous_rate = 0.0
        self.previous_acceleration = 0.0
        self.previous_feed_forward = 0.0

    def filters(self) -> list[DiscreteFilter]:
        return [self.pd, self.ff]

    def extra_state(self) -> list[float]:
        return [self.integral, self.previous_rate, self.previous_acceleration,
                self.previous_feed_forward, self.previous_setpoint, self.previous_measured,
                self.fresh_error, float(self.repeats), float(self.sensor_moved)]

    def set_extra_state(self, values: list[float]) -> None:
        (self.integral, self.previous_rate, self.previous_acceleration,
         self.previous_feed_forward, self.previous_setpoint, self.previous_measured,
         self.fresh_error, repeats, moved) = values
        self.repeats = int(repeats)
        self.sensor_moved = bool(moved)

    def reset(self, setpoint: float, measured: float) -> None:
        self.pd.reset(setpoint - measured)
        self.ff.reset(setpoint)  # high-pass in steady state: no kick from the initial angle
        self.last_output = 0.0
        self.integral = 0.0
        self.previous_rate = 0.0  # the gimbal at rest
        self.previous_acceleration = 0.0
        self.previous_feed_forward = 0.0
        self.previous_setpoint = setpoint
        self.previous_measured = measured
        self.fresh_error = setpoint - measured
        self.repeats = 0
        self.sensor_moved = False

    def update(self, setpoint: float, measured: float, setpoint_rate: float = 0.0,
               setpoint_acceleration: float = 0.0) -> float:
        """One sample (as :meth:`Controller.update`), with the extension's stale-measurement
        guard: while the measured position repeats exactly although the set point moved by
        more than ``stale_step`` (rad) since the last sample (once the reading has changed
        since the reset: :data:`STALE_ENCODER_COUNTS`), for at most
        :data:`STALE_HOLD_LIMIT` samples, the feedback works on the mean of the fresh errors
        (an exponential average over :data:`STALE_ERROR_SAMPLES`) and the integral holds,
        so that a frozen encoder does not wind the loop up into an end stop (the
        feed-forward goes on along the path)."""
        error = setpoint - measured
        if self.extension.active and self.stale_step > 0.0:
            moved = abs(setpoint - self.previous_setpoint) > self.stale_step
            changed = measured != self.previous_measured
            self.sensor_moved = self.sensor_moved or changed
            self.repeats = self.repeats + 1 if (self.sensor_moved and not changed and moved) \
                else 0
            self.holding = 0 < self.repeats <= STALE_HOLD_LIMIT
            if self.holding:
                error = self.fresh_error
            else:
                self.fresh_error += (error - self.fresh_error) / STALE_ERROR_SAMPLES
            self.previous_setpoint = setpoint
            self.previous_measured = measured
        u = clamp_voltage(self._law(setpoint, error, setpoint_rate, setpoint_acceleration))
        self.holding = False
        self.last_output = u
        return u

    def _law(self, setpoint: float, error: float, setpoint_rate: float,
             setpoint_acceleration: float) -> float:
        feedback = self.pd(error)
        c = self.ff(setpoint) + feedback
        u = c * self.inverse_gain(c) if self.inverse_gain is not None else c
        x = self.extension
        if not x.active:
            return u
        T = self.period
        if not self.holding:
            self.integral = _bounded(self.integral + x.kI * T * error, INTEGRAL_LIMIT)
        step = setpoint_rate - self.previous_rate - \
            0.5 * T * (setpoint_acceleration + self.previous_acceleration)
        acceleration = setpoint_acceleration + step / T
        self.previous_rate = setpoint_rate
        self.previous_acceleration = setpoint_acceleration
        friction = _bounded(setpoint_rate / FRICTION_RATE_SCALE, 1.0)
        f = x.kV * setpoint_rate + x.kA * acceleration + x.uC * friction
        if x.uD:
            rest = 1.0 - min(1.0, (abs(setpoint_rate) + REST_HORIZON *
                                   abs(setpoint_acceleration)) / FRICTION_RATE_SCALE)
            f += x.uD * rest * _bounded(feedback / REST_FEEDBACK_SCALE, 1.0)
        change = f - self.previous_feed_forward
        self.previous_feed_forward = f
        return u + self.integral + f + x.tF * change / T
