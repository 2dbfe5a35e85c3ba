"""Plant FMUs: one per gimbal and model, all with the same interface (voltage in;
position, rate, current and applied voltage out) so that they swap in a scenario."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fmus.base import DeclaredSlave, ModelError
from models import make_plant
from models.params import ParameterFileError, ParameterSet, load_builtin, load_for_axis
from models.sensors import Encoder


class PlantSlave(DeclaredSlave):
    """Wraps a :class:`models.Plant`. Class attributes ``AXIS`` and ``KIND`` (and, for a
    calibrated plant, ``BAKED_PARAMETERS``: the TOML text of its parameter file) are set by
    the catalog."""

    AXIS = ""
    KIND = ""
    BAKED_PARAMETERS: str | None = None
    #: scalar model parameters exposed as FMU parameters (dotted names)
    MODEL_PARAMETERS: tuple[str, ...] = ()
    encoder: Encoder | None = None

    def base_parameters(self) -> ParameterSet:
        """The parameter set before the FMU's own parameter values are applied."""
        path = self.values.get("parameter_file", "")
        if path:
            try:
                return load_for_axis(Path(path), self.AXIS)
            except ParameterFileError as exc:
                raise ModelError(f"{exc} (this FMU is the {self.AXIS} gimbal)") from None
        return base_parameter_set(self.AXIS, self.BAKED_PARAMETERS)

    def create(self):
        # A model parameter acts when its value differs from the FMU's start value (the
        # thesis or baked value); it then overrides the parameter file too.
        params = self.base_parameters()
        starts = {v.name: v.start for v in self.SPEC.variables}
        changed = {name: self.values[name] for name in self.MODEL_PARAMETERS
                   if self.values[name] != starts[name]}
        if changed:
            params = params.with_values(changed, f"FMU parameter of {self.SPEC.name}")
        plant = make_plant(self.AXIS, self.KIND, params, self.values["max_step"])
        plant.reset(self.values["initial_position"])
        counts = self.values["encoder_counts"]
        self.encoder = Encoder(counts) if counts else None
        return plant

    def advance(self, current_time: float, step_size: float) -> None:
        self.model.step(self.values["voltage"], step_size)

    def outputs(self) -> dict[str, Any]:
        plant = self.model
        position = plant.position if self.encoder is None else \
            self.encoder.quantize(plant.position)
        return {"position": position, "rate": plant.rate, "current": plant.current,
                "applied_voltage": plant.applied_voltage}


def base_parameter_set(axis: str, baked: str | None) -> ParameterSet:
    """The thesis parameters of ``axis``, or the baked (calibrated) file's."""
    if baked is None:
        return load_builtin(axis)
    from models.params import parse

    return parse(baked, "baked calibrated parameters")
