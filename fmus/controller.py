"""Controller FMUs: one per gimbal and strategy; set point and measured position in,
voltage out; gains are tunable parameters with the thesis values as start values, or come
from a tuning file (``tuning_file``, written by ``gimbal tune``)."""

from __future__ import annotations

from operator import itemgetter
from typing import Any

from controllers import TARGETS, make_controller
from controllers.tuning_file import read_tuning_file
from fmus.base import DeclaredSlave
from fmus.variables import DELAYED_HOST

#: the inputs a controller's law reads, in the order of controllers.Controller.update (the
#: linear and gain-scheduling FMUs have the first two only: the others read as 0)
INPUTS = ("setpoint", "position", "setpoint_rate", "setpoint_acceleration")


class ControllerSlave(DeclaredSlave):
    """Wraps a :class:`controllers.Controller`. ``AXIS``, ``STRATEGY`` and ``GAINS`` (the
    tunable gain names) are set by the catalog. One sample per communication step (the
    step must equal the sample period): doStep computes the voltage from the inputs at the
    start of the step and holds it over the step; setting the inputs alone does not change
    it (no direct feedthrough). Before the first step (initialisation) the output is the
    first sample's command for the inputs set so far
    (:meth:`controllers.Controller.first_output`): a host that propagates values in
    initialisation (libcosim, Ecos, the project's master) applies it from the start. The
    first doStep computes that sample from its own inputs; told that the host applies each
    output a step late (``delayed_host``, a Jacobi host), it takes that sample as done and
    computes the second."""

    AXIS = ""
    STRATEGY = ""
    GAINS: tuple[str, ...] = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._retune = False
        self._started = False
        # the law's inputs this FMU has, read in one call: setpoint and position, and on the
        # final controllers the set point's rate and acceleration too (the catalog); on
        # the others those two are missing, and the law's update takes them as 0
        self._read_inputs = itemgetter(*(name for name in INPUTS if name in self.values))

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
            if self.values[DELAYED_HOST]:
                # the first sample is the one the host applied from initialisation (its
                # inputs are those of initialisation): this step computes the second
                self.model.update(*self._inputs())
        if self._retune:
            # new gains, same filter states: the law changes from this sample on
            state = self.model.get_state()
            self.model = self._build()
            self.model.set_state(state)
            self._retune = False
        self.model.update(*self._inputs())

    def _inputs(self) -> tuple[float, ...]:
        return self._read_inputs(self.values)

    def extra_state(self) -> dict[str, Any]:
        return {"started": self._started}

    def restore_extra_state(self, state: dict[str, Any]) -> None:
        self._started = state["started"]

    def _voltage(self) -> float:
        if not self._started:
            return self.model.first_output(*self._inputs())
        return self.model.last_output

    def outputs(self) -> dict[str, Any]:
        return {"voltage": self._voltage()}

    def refresh_outputs(self) -> None:
        self.values["voltage"] = self._voltage()  # one output: no dict per step
