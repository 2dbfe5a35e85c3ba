"""Parameter files of the plant tests: the thesis file as the calibration's base model
(stick-slip Coulomb friction, no thesis load torque) with every effect the C plant must
reproduce, a harness spring resting mid-travel."""

from __future__ import annotations

from models import load_builtin
from models.effects import with_effects
from models.nonlinear import COULOMB_KEY
from models.params import Parameter, ParameterSet

# N.m, of the order a rig's bearings give; the inner gimbal's breaks away above its dead zone
COULOMB = {"inner": 0.006, "outer": 0.005}
MIDDLE = {"inner": 4.97, "outer": 1.9675}   # rad


def base_model(axis: str, coulomb: float | None = None, effects=None) -> ParameterSet:
    """The thesis file of ``axis`` as the calibration base model: no thesis load torque,
    Coulomb friction with a rest state."""
    thesis = load_builtin(axis)
    kept = {k: v for k, v in thesis.items() if not k.startswith(("nonlinear", "simplified",
                                                                   "linear"))}
    fc = COULOMB[axis] if coulomb is None else coulomb
    kept[COULOMB_KEY] = Parameter(COULOMB_KEY, fc, "N.m", "test")
    params = ParameterSet(kept, {**thesis.meta, "load_torque": "coulomb"}, "test base model")
    return with_effects(params, effects, "test") if effects else params


def calibrated(axis: str, effects=None):
    return base_model(axis, COULOMB[axis], effects)


EFFECT_SETS = {
    "coulomb": None,
    "stribeck": {"stribeck_friction": {"torque": 0.003, "velocity": 0.05}},
    "spring_bias_cogging_offset": {
        "harness_spring": {"stiffness": 0.05, "rest_position": 0.0},
        "torque_bias": {"torque": 0.002},
        "cogging": {"amplitude": 0.001, "cycles": 24.0, "phase": 0.3},
        "current_offset": {"offset": 0.01}},
    "vibration_delay": {"vibration": {"amplitude": 0.004, "frequency": 7.0, "phase": 0.1},
                        "input_delay": {"delay": 0.015}},
}


def fix_rest(axis, effects):
    """A harness spring's rest position in the middle of the axis's travel."""
    if effects and "harness_spring" in effects:
        effects = {**effects, "harness_spring": {**effects["harness_spring"],
                                                 "rest_position": MIDDLE[axis]}}
    return effects
