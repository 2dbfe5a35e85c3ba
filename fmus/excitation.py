"""The voltage step-test FMU: drives a plant (or the gimbals) with the thesis step tests."""

from __future__ import annotations

from typing import Any

from controllers.excitation import StepTest
from fmus.base import DeclaredSlave


class StepTestSlave(DeclaredSlave):
    """Wraps :class:`controllers.excitation.StepTest`. The output after a step ending at t
    is the voltage held from t on."""

    _time = 0.0

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self._time = float(start_time)

    def create(self):
        v = self.values
        return StepTest(v["amplitude"], v["on_time"], v["off_time"], v["delay"], v["cycles"],
                        v["alternate"])

    def advance(self, current_time: float, step_size: float) -> None:
        self._time = current_time + step_size

    def outputs(self) -> dict[str, Any]:
        return {"voltage": self.model(self._time)}

    def extra_state(self) -> dict[str, Any]:
        return {"time": self._time}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        self._time = state["time"]
