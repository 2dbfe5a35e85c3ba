"""The drive: the PWM H-bridge between the microprocessor and each motor (Sect. 2.2).

Its voltage range is a fact of the parameter files (``drive.voltage_limit``, the thesis's
+-24 V for both gimbals); :data:`VOLTAGE_LIMIT` reads it from there, so that the plants,
the controllers' output clamp, the virtual gimbal and the hardware FMU all use that one
value.
"""

from __future__ import annotations

import math

from models.params import load_builtin


def _limit() -> float:
    limits = {axis: load_builtin(axis).value("drive.voltage_limit") for axis in ("inner", "outer")}
    if len(set(limits.values())) != 1:
        raise ValueError(f"the gimbals' parameter files differ in drive.voltage_limit {limits}; "
                         f"one drive type drives both gimbals (Sect. 2.2)")
    return float(limits["inner"])


#: the drive's voltage range, +-this (V), Sect. 2.2
VOLTAGE_LIMIT = _limit()


def clamp(voltage: float, limit: float = VOLTAGE_LIMIT) -> float:
    """``voltage`` (V) clamped to +-``limit`` (V). A NaN stays NaN: what a NaN command means
    (refused by a plant, 0 V on the device) is for the caller to decide."""
    if math.isnan(voltage):
        return voltage
    return limit if voltage > limit else -limit if voltage < -limit else float(voltage)
