"""One gimbal of the virtual device: its plant, encoder, current sensor and the alpha-beta
rate filter of the microprocessor, and the latest sample of them.

The plant is the compiled non-linear plant of its parameter file
(``models.compiled.CompiledPlant``, held to ``models.make_plant(axis, "nonlinear", params)``
by tests/fmus/test_c_plants.py); the encoder and the current sensor are those of its parameter
file (models/sensors.py).
"""

from __future__ import annotations

import math
import random

from hardware import protocol as p
from hardware.device_config import GimbalConfig
from models import AXES, drive
from models.compiled import CompiledPlant
from models.params import ParameterSet
from models.sensors import AlphaBetaFilter, sensors_of

#: the gimbal numbers of the protocol (EVENT, docs/protocol.md)
GIMBAL_INDEX = {"inner": 0, "outer": 1}


class VirtualAxis:
    """One gimbal of the device: plant, sensors, rate filter and the latest sample.

    Parameters
    ----------
    axis : {"inner", "outer"}
        Which gimbal.
    params : ParameterSet
        Its parameter file.
    position : float
        Position at power-on (rad).
    period : float
        Sample period of the rate filter (s).
    settings : GimbalConfig, optional
        Its device settings; only the sensor noise is read here (default: none).
    seed : int
        Seed of the sensor noise; each gimbal draws from its own stream.
    """

    def __init__(self, axis: str, params: ParameterSet, position: float, period: float,
                 settings: GimbalConfig | None = None, seed: int = 0):
        self.axis = axis
        self.index = GIMBAL_INDEX[axis]
        # the compiled plant (models/compiled.py), the physics every plant FMU runs: the
        # device integrates between arrivals in its reply path, where the Python reference
        # near a stick-slip transition takes milliseconds (docs/performance.md)
        self.plant = CompiledPlant(params, "nonlinear")
        self.plant.reset(position)
        self.encoder, self.sensor = sensors_of(params)
        self.lower, self.upper = params.value("travel.lower"), params.value("travel.upper")
        self.margin = params.value("sensors.limit_switch_margin")
        self.voltage_limit = params.value("drive.voltage_limit")  # V, the drive's own range
        self.filter = AlphaBetaFilter(params.value("sensors.rate_filter_alpha"),
                                      params.value("sensors.rate_filter_beta"), period)
        self.filter.reset(self.encoder.quantize(position))
        settings = settings or GimbalConfig()
        self.position_noise = settings.position_noise  # rad, standard deviation
        self.current_noise = settings.current_noise    # A, standard deviation
        self.rng = random.Random(seed * len(AXES) + self.index)  # one stream per gimbal
        self.setpoint = 0.0       # V, clamped set-point held by the drive
        self.switch_seen = False  # limit switch state at the last check
        self.over_samples = 0     # consecutive samples with the current beyond the sensor
        self.counts = self.encoder.counts(position)
        self.rate = 0.0
        self.current_counts = self.sensor.counts(self.plant.current)

    @property
    def measured_position(self) -> float:
        """Encoder position of the latest sample (rad)."""
        return self.encoder.position(self.counts)

    def set_period(self, period: float) -> None:
        """Change the rate filter's sample period (s), keeping its estimate."""
        old = self.filter
        self.filter = AlphaBetaFilter(old.alpha, old.beta, period)
        self.filter.x, self.filter.v = old.x, old.v

    def step(self, voltage: float, period: float) -> None:
        """Advance the plant by ``period`` (s) with ``voltage`` (V) held."""
        self.plant.step(voltage, period)

    def sample(self, tick: bool = True) -> None:
        """Read the encoder and the current sensor; on a control tick (``tick``) also
        update the rate filter, which runs on the tick's fixed period only (between ticks
        :attr:`rate` is the estimate of the last one)."""
        position, current = self.plant.position, self.plant.current
        if self.position_noise:
            position += self.rng.gauss(0.0, self.position_noise)
        if self.current_noise:
            current += self.rng.gauss(0.0, self.current_noise)
        self.counts = self.encoder.counts(position)
        if tick:
            self.rate = self.filter.update(self.encoder.position(self.counts))
        self.current_counts = self.sensor.counts(current)

    def switch_pressed(self) -> bool:
        """Whether the true position is beyond a limit switch."""
        position = self.plant.position
        return position < self.lower - self.margin or position > self.upper + self.margin

    def over_current(self) -> bool:
        """Whether the current is beyond the sensor's range."""
        return self.sensor.saturated(self.plant.current)

    def gate(self, voltage: float, lower: float, upper: float) -> float:
        """``voltage`` (V), or 0 when the gimbal is beyond a soft limit (rad) and the
        voltage would drive it further out (judged on the encoder position)."""
        position = self.measured_position
        if (position > upper and voltage > 0.0) or (position < lower and voltage < 0.0):
            return 0.0
        return voltage

    def telemetry(self, applied: float) -> p.GimbalTelemetry:
        """This gimbal's part of a TELEMETRY message (``applied``: drive output, V)."""
        return p.GimbalTelemetry(self.counts, self.rate, self.current_counts, applied)


def clamp(voltage: float, limit: float) -> float:
    """Clamp to +-``limit`` (V); a non-finite set-point is applied as 0 V (fail safe)."""
    if not math.isfinite(voltage):
        return 0.0
    return drive.clamp(voltage, limit)
