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


def is_model_parameter(name: str) -> bool:
    """Whether a plant FMU's parameter is one of its model's (``motor.J``,
    ``effects.torque_bias.torque``...): those have dotted names (fmus/catalog.py), the FMU's
    own (``initial_position``, ``max_step``...) have none."""
    return "." in name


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
    if PLANT_VARIABLES <= set(variables) and (
            (PLANT_VARIABLES | set(BUILD_PARAMETERS)) & set(parameters)
            or any(is_model_parameter(n) for n in parameters)):
        _check_plant(problems, key, model_name, variables, parameters, where_set)


def resolve_tuning(problems: Problems, model_name: str, parameters: dict[str, Any],
                   where_set: dict[str, str]) -> None:
    """A controller given both ``tuning`` (a thesis table) and a ``tuning_file``: the file's
    gains replace the table's, so one of the two would be ignored. The command line wins
    over the scenario file: a ``--set`` or a sweep's ``--vary`` of one drops the other from
    the scenario (removed from ``parameters``); given at the same level (both in the file,
    or both by ``--set``) they are refused, naming both.

    Parameters
    ----------
    problems : Problems
    model_name : str
        The FMU's model name (only the set's controllers are resolved).
    parameters : dict
        The parameter values of the scenario and ``--set``; changed in place.
    where_set : dict
        Variable -> the key that set it (``--set x.y`` for the command line).
    """
    if "tuning" not in parameters or not parameters.get("tuning_file"):
        return
    role = catalog_role(model_name)
    if role is None or role[0] != "controller":
        return
    # a --set (``--set x.y``) and a sweep's sample of --vary (``sample x.y``, cosim/sweep.py)
    # are the command line's
    by_command = {name: where_set[name].startswith(("--", "sample "))
                  for name in ("tuning", "tuning_file")}
    if by_command["tuning"] != by_command["tuning_file"]:
        del parameters["tuning_file" if by_command["tuning"] else "tuning"]
        return
    problems.add(f"{where_set['tuning']}, {where_set['tuning_file']}",
                 f"both a tuning ({parameters['tuning']!r}) and a tuning_file are given; the "
                 "file's gains replace the table's, so the tuning would be ignored: give one "
                 "(a --set of either wins over the scenario file's other)")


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
    params = None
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
    if role is not None and role[0] == "plant" and \
            not _check_model(problems, role, params, variables, parameters, where_set):
        return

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


#: a plant FMU's own parameters that its model is built with (fmus/plant.py)
BUILD_PARAMETERS = ("max_step", "encoder_counts")


def _check_model(problems: Problems, role: tuple[str, str, str], params,
                 variables: dict[str, VariableInfo], parameters: dict[str, Any],
                 where_set: dict[str, str]) -> bool:
    """Build the plant's model as the FMU will (its parameter file, or the thesis's, with the
    model parameters set on top, :func:`models.effects.with_host_values`; its ``max_step``
    and encoder), so that a value no gimbal can have (``motor.J = -1``) or a parameter the
    model lacks is refused at load, naming the key or ``--set`` that gave it. Returns
    whether the model was built."""
    from models import make_plant
    from models.effects import with_host_values
    from models.params import load_builtin
    from models.sensors import Encoder

    _, axis, kind = role
    values = {n: v for n, v in parameters.items() if is_model_parameter(n)}
    path = parameters.get("parameter_file", "")
    built = {n: parameters[n] for n in BUILD_PARAMETERS if n in parameters}
    if not values and not path and not built:
        return True  # the thesis model as built and tested
    base = params if params is not None else load_builtin(axis)
    model = path or "the built-in (thesis) parameters"
    max_step = float(built.get("max_step", variables["max_step"].start))
    counts = int(built.get("encoder_counts", variables["encoder_counts"].start))
    try:
        make_plant(axis, kind, with_host_values(base, values, "the scenario", model), max_step)
        if counts:
            Encoder(counts)
    except ValueError as exc:  # ParameterFileError is one
        text = str(exc).removeprefix(f"{base.origin}: ")
        culprits = [n for n in (*values, *built) if n in text]
        if "encoder counts" in text and "encoder_counts" in built:
            culprits.append("encoder_counts")
        culprits = culprits or (["parameter_file"] if path else [*values, *built])
        problems.add(", ".join(where_set[n] for n in culprits),
                     f"refused by the {kind} model of the {axis} gimbal"
                     + ("" if model in text else f" ({model})") + f": {text}")
        return False
    return True


#: the final controllers' input that only their extension reads (controllers.laws.Extension)
RATE_INPUT = "setpoint_rate"
#: the final controllers' input that may stay unconnected whatever the gains: without it the
#: extension's acceleration is the difference of the rate (controllers.laws.Extension)
ACCELERATION_INPUT = "setpoint_acceleration"


def unfed_input_problem(model_name: str, input_name: str,
                        parameters: dict[str, Any]) -> str | None:
    """Why an input left unconnected (at its start value) is a problem, or None when it
    may stay so: a final controller's ``setpoint_acceleration`` may, and its
    ``setpoint_rate`` unless its gains feed the set point's rate forward (a tuning file's or
    parameters' kV, kA or uC above zero), which would silently lose that feed-forward at
    0 rad/s.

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
    if role is not None and role[0] == "controller" and input_name == ACCELERATION_INPUT:
        return None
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
