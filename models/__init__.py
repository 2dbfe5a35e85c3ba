"""Physics of the flare motion simulator: flare set points and gimbal plant models."""

from models.nonlinear import NonlinearPlant
from models.params import ParameterSet, load, load_builtin
from models.plant import DEFAULT_MAX_STEP, Plant
from models.simplified import LinearPlant, SimplifiedPlant

AXES = ("inner", "outer")
PLANT_KINDS = {"nonlinear": NonlinearPlant, "simplified": SimplifiedPlant, "linear": LinearPlant}


def make_plant(axis: str, kind: str, params: ParameterSet | None = None,
               max_step: float = DEFAULT_MAX_STEP) -> Plant:
    """Build a plant model.

    Parameters
    ----------
    axis : {"inner", "outer"}
        Which gimbal (ignored when ``params`` is given: the file's ``axis`` decides).
    kind : {"nonlinear", "simplified", "linear"}
        Which of the thesis's three models.
    params : ParameterSet, optional
        Parameters; by default the thesis file ``models/data/<axis>.toml``.
    max_step : float
        Largest internal integration step (s).
    """
    if kind not in PLANT_KINDS:
        raise ValueError(f"unknown plant kind {kind!r}; expected one of {', '.join(PLANT_KINDS)}")
    if params is None:
        if axis not in AXES:
            raise ValueError(f"unknown axis {axis!r}; expected one of {', '.join(AXES)}")
        params = load_builtin(axis)
    return PLANT_KINDS[kind](params, max_step)


__all__ = ["AXES", "PLANT_KINDS", "LinearPlant", "NonlinearPlant", "Plant", "SimplifiedPlant",
           "load", "load_builtin", "make_plant"]
