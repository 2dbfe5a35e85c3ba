"""The declared calibration base model (docs/design.md) as a parameter file.

Input low-pass, dead zone, DC motor (R, L, K), inertia J, viscous friction B, Coulomb
friction, limit stops: the thesis's non-linear model with its load torque T_LG replaced by
Coulomb friction (``load_torque = "coulomb"``, models.nonlinear.CoulombLoadTorque). A base
file keeps the thesis file's travel, drive, sensors, stops and motor constants and drops
the thesis's load-torque and simplified/linear sections, so every value in it belongs to
the one model it describes.
"""

from __future__ import annotations

from collections.abc import Mapping

from models.params import Parameter, ParameterSet

#: sections of a thesis gimbal file the base model keeps
KEPT_SECTIONS = ("travel", "drive", "sensors", "motor", "input", "limit_stop", "effects")
COULOMB = "friction.coulomb"


def base_parameters(thesis: ParameterSet, coulomb: float, source: str,
                    values: Mapping[str, float] | None = None,
                    description: str | None = None) -> ParameterSet:
    """A base-model parameter set made from a thesis gimbal file.

    Parameters
    ----------
    thesis : ParameterSet
        A gimbal file (models/data/<axis>.toml or an earlier calibration).
    coulomb : float
        Coulomb friction torque Fc (N.m).
    source : str
        Where the new values come from (written into the file).
    values : mapping, optional
        Replacements for kept parameters, e.g. ``{"motor.J": 0.02}``.
    description : str, optional
        The file's description.
    """
    kept = {name: p for name, p in thesis.items() if name.split(".")[0] in KEPT_SECTIONS}
    kept[COULOMB] = Parameter(COULOMB, float(coulomb), "N.m", source)
    meta = {**thesis.meta, "load_torque": "coulomb"}
    if description is not None:
        meta["description"] = description
    base = ParameterSet(kept, meta, thesis.origin)
    return base.with_values(dict(values), source) if values else base
