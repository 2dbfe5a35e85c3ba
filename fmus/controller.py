"""Controller FMUs: one per gimbal and strategy; set point and measured position in,
voltage out; gains are tunable parameters with the thesis values as start values, or come
from a tuning file (``tuning_file``, written by ``gimbal tune``)."""

from __future__ import annotations

from typing import Any

from controllers import TARGETS, make_controller
from controllers.tuning_file import read_tuning_file
from fmus.base import DeclaredSlave


class ControllerSlave(DeclaredSlave):
    """Wraps a :class:`controllers.Controller`. ``AXIS``, ``STRATEGY`` and ``GAINS`` (the
    tunable gain names) are set by the catalog. One sample per communication step (the
    step must equal the sample period): doStep computes the voltage from the inputs at the
    start of the step and holds it over the step; setting the inputs alone does not change
    it (no direct feedthrough). Before the first step the output is the 0 V held before the
    first sample."""

    AXIS = ""
    STRATEGY = ""
    GAINS: tuple[str, ...] = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._retune = False
        self._started = False

    def on_set(self, name: str) -> None:
        if name in self.GAINS and self.model is not None:
            self._retune = True

    def _build(self):
        # `tuning` picks the thesis table; a gain parameter the host set acts (even when set
        # to its start value, the non-linear model's table), during the run too: it replaces
        # that gain only, the others stay the table's or the tuning file's
        values = {g: self.values[g] for g in self.GAINS if g in self.explicitly_set}
        tuning = self.values["tuning"]
        if tuning not in TARGETS and not (tuning == "design" and self.STRATEGY == "linear"):
            raise ValueError(f"tuning {tuning!r} is not one of {', '.join(TARGETS)}"
                             + (" or design" if self.STRATEGY == "linear" else ""))
        path = self.values["tuning_file"]
        if path:
            # a tuning file (gimbal tune) replaces the table's gains; a gain the host set
            # still wins; a wrong gimbal, strategy or a missing file raises TuningFileError
            values = {**read_tuning_file(path, self.AXIS, self.STRATEGY), **values}
        return make_controller(self.AXIS, self.STRATEGY, tuning, values=values)

    def create(self):
        self._started = False
        return self._build()

    def advance(self, current_time: float, step_size: float) -> None:
        if not self._started:
            # bumpless start on the first sample's inputs (the inputs at initialisation
            # may still be their start values, before the master propagated outputs)
            self.model.reset(self.values["setpoint"], self.values["position"])
            self._started = True
        if self._retune:
            # new gains, same filter states: the law changes from this sample on
            state = self.model.get_state()
            self.model = self._build()
            self.model.set_state(state)
            self._retune = False
        self.model.update(self.values["setpoint"], self.values["position"],
                          self.values.get("setpoint_rate", 0.0))

    def extra_state(self) -> dict[str, Any]:
        return {"started": self._started}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        self._started = state["started"]

    def outputs(self) -> dict[str, Any]:
        return {"voltage": self.model.last_output}
