"""Step tests recorded from the virtual gimbal with an effect in it, and their calibration,
cached per process: the tests of one file (and, in one pytest-xdist worker, of the files it
runs) share each dataset's calibration."""

from __future__ import annotations

from functools import cache

from calibration.base import base_parameters
from calibration.data import split_runs
from calibration.pipeline import calibrate
from calibration.rig import record_virtual_step_tests, step_tests
from hardware.device import DeviceConfig, GimbalConfig
from models.params import load_builtin
from orchestration.loop import AMPLITUDES, ROOT

RIG = {"outer": ROOT / "orchestration" / "rig" / "outer_gimbal.toml"}
NOISE = {"position_noise": 2e-5, "current_noise": 0.005}  # rad, A RMS before rounding
ON, OFF = {"outer": 0.3, "inner": 0.12}, 0.7              # s
INNER_AMPLITUDES = (0.28, 0.32, 0.36, 0.4, 0.45, 0.5, 0.3, -0.3, -0.34, -0.38)  # V

#: each candidate effect at a realistic size on the outer gimbal (Coulomb friction 3 mN.m)
EFFECTS = {
    "harness_spring": {"stiffness": 0.05, "rest_position": 1.94},
    "torque_bias": {"torque": 0.0015},
    "stribeck_friction": {"torque": 0.003, "velocity": 0.05},
    "input_delay": {"delay": 0.015},
    "current_offset": {"offset": 0.03},
    "cogging": {"amplitude": 0.0015, "cycles": 200.0, "phase": 0.5},
}
#: outside the candidate list: a 6 Hz vibration of the rig's frame, not in phase with the
#: test sequencer (each run starts after a random lead-in)
VIBRATION = {"vibration": {"amplitude": 0.001, "frequency": 6.0, "phase": 0.3}}


def inner_rig():
    """The inner gimbal of the rig, as a base-model file (values unlike the thesis's)."""
    return base_parameters(load_builtin("inner"), 0.002,
                           "test rig (tests/support/calibration.py)",
                           {"motor.J": 0.005, "motor.B": 0.004, "input.dead_zone": 0.2,
                            "input.filter_hz": 18.0, "motor.R": 1.3})


def record(axis: str, effects: dict, seed: int, tmp_dir, lead_in: float = 0.0):
    """Ten step tests of ``axis`` on a virtual gimbal with ``effects`` and sensor noise."""
    if axis == "outer":
        path, amplitudes = RIG["outer"], AMPLITUDES["outer"]
    else:
        path, amplitudes = tmp_dir / "inner_rig.toml", INNER_AMPLITUDES
        path.write_text(inner_rig().to_toml())
    config = DeviceConfig(clock="lockstep", seed=seed, **{axis: GimbalConfig(
        parameter_file=path, effects=effects, **NOISE)})
    return record_virtual_step_tests(config, axis, step_tests(amplitudes, ON[axis], OFF),
                             lead_in=lead_in)


@cache
def calibrated(axis: str, effect: str, seed: int):
    """The calibration of one dataset (cached: several tests look at each)."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        if effect == "vibration":
            runs = record(axis, VIBRATION, seed, Path(tmp), lead_in=1.0)
        else:
            effects = {} if effect == "none" else {effect: EFFECTS[effect]}
            runs = record(axis, effects, seed, Path(tmp))
    estimation, validation = split_runs(runs)
    return calibrate(axis, estimation, validation, load_builtin(axis))
