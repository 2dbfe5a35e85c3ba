"""Plant FMUs: one per gimbal and model, all with the same interface (voltage in;
position, rate, current and applied voltage out) so that they swap in a scenario.

The plant is the compiled one (models/compiled.py: the C plants of fmus/c/plants, which
the C FMUs and the calibration's fitting simulator run too); an FMU carries the library
for each platform it has binaries for (fmus/plant_library.py) and loads its own.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

from fmus.base import DeclaredSlave, ModelError
from models.compiled import CompiledPlant, CompiledPlantError, fmu_library
from models.effects import with_host_values
from models.params import ParameterFileError, ParameterSet, load_builtin, load_for_axis
from models.sensors import Encoder

#: model parameters that are absent (0) unless a parameter file or the host gives them
OPTIONAL_PREFIXES = ("effects.", "friction.")


class PlantSlave(DeclaredSlave):
    """Wraps the compiled plant (:class:`models.compiled.CompiledPlant`, with the interface
    of :class:`models.Plant`). Class attributes ``AXIS`` and ``KIND`` (and, for a calibrated
    plant, ``BAKED_PARAMETERS``: the TOML text of its parameter file) are set by the
    catalog."""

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

    def on_set(self, name: str) -> None:
        if name == "parameter_file":
            self.report_file_values()

    def report_file_values(self) -> None:
        """Make every model parameter the host has not set report the value the model will
        use: the parameter file's, 0 for an effect or friction the file does not have, NaN
        for a parameter of the thesis model the file's model does not have."""
        try:
            params = self.base_parameters()
        except ModelError:
            return  # initialisation reports it
        for name in self.MODEL_PARAMETERS:
            if name in self.explicitly_set:
                continue
            if name in params:
                self.values[name] = params.value(name)
            else:
                self.values[name] = 0.0 if name.startswith(OPTIONAL_PREFIXES) else float("nan")

    def create(self):
        # Every model parameter the host set acts (even at its start value) and overrides
        # the parameter file; setting an effect's parameter adds the effect.
        params = self.base_parameters()
        changed = {name: self.values[name] for name in self.MODEL_PARAMETERS
                   if name in self.explicitly_set}
        params = with_host_values(params, changed, f"FMU parameter of {self.SPEC.name}",
                                  self.values["parameter_file"]
                                  or "the built-in (thesis) parameters")
        try:
            library = fmu_library(resources_path(self.resources))
        except CompiledPlantError as exc:  # not a platform the library is built for
            raise ModelError(str(exc)) from None
        plant = CompiledPlant(params, self.KIND, self.values["max_step"], library)
        plant.reset(self.values["initial_position"])
        counts = self.values["encoder_counts"]
        self.encoder = Encoder(counts) if counts else None
        return plant

    def advance(self, current_time: float, step_size: float) -> None:
        self.model.step(self.values["voltage"], step_size)

    def do_step(self, current_time: float, step_size: float) -> bool:
        # the base class's do_step, advance and refresh_outputs in one, the compiled plant's
        # step called directly: this runs every step, and the plant FMUs' speed is
        # benchmarked against the pythonfmu floor (bench/cosim.py); anything but a plain
        # step (no model, a failure) takes the base class's path
        plant = self.model
        if plant is None or self.failed is not None:
            return super().do_step(current_time, step_size)
        values = self.values
        if plant.step_code(values["voltage"], step_size):
            return self._fail(f"ValueError: {plant.error()}")
        # (a slice: unpacking the ctypes array itself ends in an IndexError, which costs more)
        position, values["rate"], values["current"], values["applied_voltage"] = plant.out[:]
        values["position"] = position if self.encoder is None else \
            self.encoder.quantize(position)
        return True

    def outputs(self) -> dict[str, Any]:
        position, rate, current, applied = self.model.outputs
        if self.encoder is not None:
            position = self.encoder.quantize(position)
        return {"position": position, "rate": rate, "current": current,
                "applied_voltage": applied}



def resources_path(resources: str | None) -> str | None:
    """The FMU's resources folder as a path (a host may pass the fmuResourceLocation URI,
    ``file:///...``)."""
    if resources and resources.startswith("file:"):
        return unquote(urlparse(resources).path)
    return resources


def base_parameter_set(axis: str, baked: str | None) -> ParameterSet:
    """The thesis parameters of ``axis``, or the baked (calibrated) file's."""
    if baked is None:
        return load_builtin(axis)
    from models.params import parse

    return parse(baked, "baked calibrated parameters")
