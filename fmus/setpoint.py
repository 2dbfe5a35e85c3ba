"""The flare set-point FMU: both gimbals' set points, from the thesis polynomials or from
the physical flare model for any ejection."""

from __future__ import annotations

import math
from typing import Any

from fmus.base import DeclaredSlave
from models.flare import FlareSetpoint

#: the outputs: the set points at t, their rates and accelerations at t + lead
OUTPUTS = ("inner", "outer", "inner_rate", "outer_rate", "inner_acceleration",
           "outer_acceleration")


class SetpointSlave(DeclaredSlave):
    """Wraps :class:`models.flare.FlareSetpoint`. Outputs after a step ending at t are the
    set points at t and their rates and accelerations at t + ``lead`` (the preview: they
    are functions of time, no state)."""

    def create(self):
        v = self.values
        if v["physical"]:
            generator = FlareSetpoint.from_ejection(height=v["height"], angle_deg=v["angle"],
                                                    speed=v["speed"], duration=v["duration"],
                                                    drag=v["drag"])
        else:
            generator = FlareSetpoint(duration=v["duration"])
        if not 0.0 <= v["lead"] < math.inf:
            raise ValueError(f"lead must be a finite number of seconds >= 0, got {v['lead']!r}")
        self._time = self._start_time
        return _Stateless(generator)

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self._start_time = float(start_time)

    _start_time = 0.0

    def advance(self, current_time: float, step_size: float) -> None:
        self._time = current_time + step_size

    def _output_values(self) -> tuple[float, ...]:
        """The values of :data:`OUTPUTS`."""
        generator = self.model.generator
        return (*generator(self._time),
                *generator.rate_and_acceleration(self._time + self.values["lead"]))

    def outputs(self) -> dict[str, Any]:
        return dict(zip(OUTPUTS, self._output_values(), strict=True))

    def refresh_outputs(self) -> None:
        # every step: written into the values directly, no dict per step
        self.values.update(zip(OUTPUTS, self._output_values(), strict=True))

    def extra_state(self) -> dict[str, Any]:
        return {"time": getattr(self, "_time", self._start_time)}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        self._time = state["time"]


class _Stateless:
    """Gives the generator the get/set state interface the base class uses."""

    def __init__(self, generator: FlareSetpoint):
        self.generator = generator

    def get_state(self) -> tuple[float, ...]:
        return ()

    def set_state(self, state: tuple[float, ...]) -> None:
        pass
