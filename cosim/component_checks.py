"""Checks of values the set's own FMUs would reject only once running: a plant's
``parameter_file`` (readable, for its gimbal) and ``initial_position`` (within the travel),
a controller's ``tuning`` (a table the thesis has) and ``tuning_file`` (a tuning file of
its gimbal and strategy). They run at load time so that a bad
value is one clear message before anything runs, not a failed first step.

Plants and controllers are recognised by their model name (``fmus.catalog``); an FMU from
elsewhere is not checked beyond its model description.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from cosim.fmu_files import VariableInfo
from cosim.problems import Problems

PLANT_VARIABLES = {"initial_position", "travel.lower", "travel.upper", "parameter_file"}


@cache
def catalog_role(model_name: str) -> tuple[str, str, str] | None:
    """``("plant", axis, kind)`` or ``("controller", axis, strategy)`` for an FMU of the set
    (``fmus.catalog`` names), None for any other model. Imported only when needed (the
    controllers pull in scipy)."""
    from controllers import STRATEGIES
    from fmus.catalog import controller_name, plant_name
    from models import AXES, PLANT_KINDS

    for axis in AXES:
        for kind in PLANT_KINDS:
            if plant_name(axis, kind) == model_name:
                return "plant", axis, kind
        for strategy in STRATEGIES:
            if controller_name(axis, strategy) == model_name:
                return "controller", axis, strategy
    return None


def check_values(problems: Problems, key: str, model_name: str,
                 variables: dict[str, VariableInfo], parameters: dict[str, Any],
                 where_set: dict[str, str]) -> None:
    """Add a problem for every parameter value the FMU would fail on.

    Parameters
    ----------
    problems : Problems
    key : str
        ``components.<name>``.
    model_name : str
        The FMU's model name.
    variables : dict
        Its variables (start values from the model description).
    parameters : dict
        The parameter values the scenario and ``--set`` give (already type-checked).
    where_set : dict
        Variable -> the key that set it (``components.x.parameters.y`` or ``--set x.y``).
    """
    if "tuning" in parameters and "tuning" in variables:
        _check_tuning(problems, where_set["tuning"], model_name, parameters["tuning"])
    if parameters.get("tuning_file") and "tuning_file" in variables:
        _check_tuning_file(problems, where_set["tuning_file"], model_name,
                           parameters["tuning_file"])
    if PLANT_VARIABLES <= set(variables) and PLANT_VARIABLES & set(parameters):
        _check_plant(problems, key, model_name, variables, parameters, where_set)


def _check_tuning(problems: Problems, where: str, model_name: str, tuning: str) -> None:
    role = catalog_role(model_name)
    if role is None or role[0] != "controller":
        return
    from controllers import TARGETS

    allowed = list(TARGETS) + (["design"] if role[2] == "linear" else [])
    if tuning not in allowed:
        problems.add(where, f"tuning {tuning!r} does not exist for {model_name}; expected one "
                     f"of {', '.join(allowed)}")


def _check_tuning_file(problems: Problems, where: str, model_name: str, path: str) -> None:
    """The tuning file as the controller FMU reads it: readable, for its gimbal and
    strategy, with every gain (controllers/tuning_file.py)."""
    role = catalog_role(model_name)
    if role is None or role[0] != "controller":
        return
    from controllers.tuning_file import TuningFileError, read_tuning_file

    try:
        read_tuning_file(path, role[1], role[2])
    except TuningFileError as exc:
        problems.add(where, f"{exc} (expected a tuning.toml written by `gimbal tune --axis "
                     f"{role[1]} --strategy {role[2]}`)")


def _check_plant(problems: Problems, key: str, model_name: str,
                 variables: dict[str, VariableInfo], parameters: dict[str, Any],
                 where_set: dict[str, str]) -> None:
    """The parameter file (as fmus/plant.py reads it) and the initial position in the travel
    the plant will have: an FMU parameter that differs from its start value wins over the
    parameter file, which wins over the start value."""
    from models.params import ParameterFileError, load, load_for_axis

    role = catalog_role(model_name)
    axis = role[1] if role is not None and role[0] == "plant" else None
    from_file: dict[str, float] = {}
    path = parameters.get("parameter_file", "")
    if path:
        where = where_set["parameter_file"]
        try:
            params = load_for_axis(path, axis) if axis else load(path)
        except ParameterFileError as exc:
            expected = f"a parameter file of the {axis} gimbal" if axis else "a parameter file"
            problems.add(where, f"{exc} (expected {expected}, e.g. one written by "
                         "`gimbal calibrate`)")
            return
        for name in ("travel.lower", "travel.upper"):
            if name in params:
                from_file[name] = float(params.value(name))

    def effective(name: str) -> float:
        start = float(variables[name].start)
        given = parameters.get(name)
        if given is not None and given != start:
            return float(given)
        return from_file.get(name, start)

    lower, upper = effective("travel.lower"), effective("travel.upper")
    position = effective("initial_position") if "initial_position" not in parameters \
        else float(parameters["initial_position"])
    if not lower - 1e-12 <= position <= upper + 1e-12:
        where = where_set.get("initial_position", f"{key}.parameters.initial_position")
        gimbal = f"the {axis} gimbal's" if axis else "the"
        problems.add(where, f"{position:g} rad is outside {gimbal} travel [{lower:g}, "
                     f"{upper:g}] rad (expected a position within it)")


#: the final controllers' input that only their extension reads (controllers.laws.Extension)
RATE_INPUT = "setpoint_rate"


def unfed_input_problem(model_name: str, input_name: str,
                        parameters: dict[str, Any]) -> str | None:
    """Why an input left unconnected (at its start value) is a problem, or None when it
    may stay so: a final controller's ``setpoint_rate`` may, unless its gains feed the set
    point's rate forward (a tuning file's or parameters' kV, kA or uC above zero), which
    would silently lose that feed-forward at 0 rad/s.

    Parameters
    ----------
    model_name : str
        The FMU's model name.
    input_name : str
        The unconnected input.
    parameters : dict
        The component's parameter values (scenario and ``--set``).
    """
    generic = (f"input {input_name!r} is not connected (connect it, or give it a value under "
               "'start')")
    role = catalog_role(model_name)
    if input_name != RATE_INPUT or role is None or role[0] != "controller":
        return generic
    from controllers.laws import Extension
    from controllers.tuning_file import TuningFileError, read_tuning_file

    gains: dict[str, float] = {}
    if parameters.get("tuning_file"):
        try:
            gains.update(read_tuning_file(parameters["tuning_file"], role[1], role[2]))
        except TuningFileError:
            return None  # reported by check_values
    gains.update({k: v for k, v in parameters.items() if isinstance(v, (int, float))})
    users = [g for g in ("kV", "kA", "uC") if gains.get(g)]
    if not Extension.of(gains).uses_rate:
        return None
    source = (f"tuning_file {parameters['tuning_file']}" if parameters.get("tuning_file")
              else "its parameters")
    return (f"input {RATE_INPUT!r} is not connected, but its gains ({source}: "
            f"{', '.join(users)}) feed the set point's rate forward: connect the set point's "
            f"rate to it (e.g. 'setpoint.{role[1]}_rate -> <controller>.{RATE_INPUT}')")
