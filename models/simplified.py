"""Simplified non-linear and linear gimbal models, (3.20)-(3.23) and (3.30)-(3.33).

State ``x = [u_f, w, theta]``: input-filter output (V), low-pass output ``w`` (rad/s, the
model's rate) and position (rad). The simplified model passes ``gamma = v(u_a) u_a`` (3.22)
or ``r(u_a) u_a`` (3.32) through ``1/s * 1/(s/(2 pi f) + 1)`` (3.21)/(3.31); the linear model
replaces the gain function by its mean and drops the dead zone, (3.23)/(3.33).

Neither model has a current or an end stop. The current output is the quasi-static
armature current ``(u_a - K w) / R`` of (3.1c) with L -> 0, from the gimbal's motor
constants, so that every plant has the same outputs; and the position is held inside the
travel (the mechanical stops of Sect. 2.2), with the rate zeroed while pushing outward.
"""

from __future__ import annotations

import math

from models.params import ParameterSet
from models.plant import DEFAULT_MAX_STEP, Plant


class _FilteredIntegratorPlant(Plant):
    """Shared frame: input filter -> (gain) -> low-pass -> integrator, with end stops."""

    state_names = ("u_f", "w", "theta", "u_i")
    section = ""

    def __init__(self, params: ParameterSet, max_step: float = DEFAULT_MAX_STEP):
        self.lowpass_pole = 2.0 * math.pi * params.value(f"{self.section}.lowpass_hz")
        self.R = params.value("motor.R")
        self.K = params.value("motor.K")
        super().__init__(params, max_step)

    def _input_vector(self) -> list[float]:
        return [self.filter_pole, 0.0, 0.0]

    def _forcing_index(self) -> int:
        return 1

    def constrain(self, x: list[float]) -> list[float]:
        theta, w = x[2], x[1]
        if theta < self.lower and w <= 0.0:
            return [x[0], 0.0, self.lower]
        if theta > self.upper and w >= 0.0:
            return [x[0], 0.0, self.upper]
        return x

    def _check_model_parameters(self) -> list[str]:
        return [f"{name} = {value!r} must be positive"
                for name, value in (("motor.R", self.R), (f"{self.section}.lowpass_hz",
                                                          self.lowpass_pole)) if not value > 0]

    def _reset_state(self, position: float) -> None:
        self.x = [0.0, 0.0, position]
        self._u = 0.0

    @property
    def position(self) -> float:
        return self.x[2]

    @property
    def rate(self) -> float:
        return self.x[1]

    @property
    def current(self) -> float:
        """Quasi-static armature current (A), see the module notes (plus the current_offset
        effect)."""
        return (self.applied_voltage - self.K * self.x[1]) / self.R + \
            self.effects.current_offset


class SimplifiedPlant(_FilteredIntegratorPlant):
    """Simplified non-linear model, Figs 3.10 (inner) and 3.21 (outer).

    The gain functions are fitted on the step-test voltages; outside that range the gain
    is held at its edge value (the rate then stays proportional to the voltage).
    """

    kind = "simplified"
    section = "simplified"

    def __init__(self, params: ParameterSet, max_step: float = DEFAULT_MAX_STEP):
        self.gain_positive = params.polynomial("simplified.gain_positive")
        self.gain_negative = params.polynomial("simplified.gain_negative")
        super().__init__(params, max_step)

    def _linear_parts(self) -> dict[bool, list[list[float]]]:
        a, c = self.filter_pole, self.lowpass_pole
        A = [[-a, 0.0, 0.0], [0.0, -c, 0.0], [0.0, 1.0, 0.0]]
        return {False: A, True: A}

    def gamma(self, u_a: float) -> float:
        """(3.22)/(3.32): the amplified applied voltage, ``gain(u_a) u_a`` (rad/s)."""
        if u_a > 0.0:
            return self.gain_positive(u_a) * u_a
        if u_a < 0.0:
            return self.gain_negative(u_a) * u_a
        return 0.0

    def forcing(self, x: list[float]) -> float:
        return self.lowpass_pole * self.gamma(x[0]) if self._gate_open else 0.0


class LinearPlant(_FilteredIntegratorPlant):
    """Linear model (3.23)/(3.33), Figs 3.13 (inner) and 3.24 (outer): no dead zone."""

    kind = "linear"
    section = "linear"

    def __init__(self, params: ParameterSet, max_step: float = DEFAULT_MAX_STEP):
        # With no non-linear forcing the exponential integrator is exact over any interval,
        # so one step per interval: max_step only matters to the other models.
        self.gain = params.value("linear.gain")
        super().__init__(params, math.inf)

    def _dead_zone(self) -> float:
        return 0.0

    def _linear_parts(self) -> dict[bool, list[list[float]]]:
        a, c, G = self.filter_pole, self.lowpass_pole, self.gain
        A = [[-a, 0.0, 0.0], [c * G, -c, 0.0], [0.0, 1.0, 0.0]]
        return {False: A, True: A}

    def forcing(self, x: list[float]) -> float:
        return 0.0

    def transfer_function(self) -> tuple[list[float], list[float]]:
        """``theta(s)/E_i(s)`` as (numerator, denominator), highest power first, (4.1)/(4.4)."""
        tf_filter = 1.0 / self.filter_pole
        tf_lowpass = 1.0 / self.lowpass_pole
        den = [tf_filter * tf_lowpass, tf_filter + tf_lowpass, 1.0, 0.0]
        return [self.gain], den
