"""Plant FMUs: one per gimbal and model, all with the same interface (voltage in;
position, rate, current and applied voltage out) so that they swap in a scenario."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fmus.base import DeclaredSlave, ModelError
from models import make_plant
from models.effects import EFFECTS, with_effects
from models.params import ParameterFileError, ParameterSet, load_builtin, load_for_axis
from models.sensors import Encoder

#: model parameters that are absent (0) unless a parameter file or the host gives them
OPTIONAL_PREFIXES = ("effects.", "friction.")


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
        effects: dict[str, dict[str, float]] = {}
        for name in [n for n in changed if n.startswith("effects.") and n not in params]:
            effect = name.split(".")[1]
            effects[effect] = {key: self.values[f"effects.{effect}.{key}"]
                               for key in EFFECTS[effect]}
        if effects:
            params = with_effects(params, effects, f"FMU parameter of {self.SPEC.name}")
        unknown = sorted(n for n in changed if n not in params)
        if unknown:
            raise ModelError(
                f"{', '.join(unknown)}: not a parameter of the model of "
                f"{self.values['parameter_file'] or 'the built-in (thesis) parameters'}; "
                "set only the parameters that model has (friction.coulomb belongs to a "
                "parameter file with load_torque = \"coulomb\")")
        changed = {n: v for n, v in changed.items() if not n.startswith("effects.")
                   or n not in {f"effects.{e}.{k}" for e in effects for k in EFFECTS[e]}}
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
