"""The device's clock as the PC reads it: the TELEMETRY's device time (µs since boot, a u32
that wraps every 71.6 minutes; docs/protocol.md) as seconds since a chosen first reading."""

from __future__ import annotations

#: the device time's range (µs): it wraps to 0 after 2**32 - 1
WRAP_US = 1 << 32
#: the hardware FMU's outputs of the device's time (s since the run's first SETPOINT
#: arrived, on the device's clock): this step's SETPOINT arrival, and the sample in the
#: outputs (the SAMPLE's, or else the SETPOINT's)
SETPOINT_DEVICE_TIME = "setpoint_device_time"
SAMPLE_DEVICE_TIME = "sample_device_time"


class DeviceClock:
    """Seconds of device time since the first reading, unwrapped.

    Each reading is taken to be at most one wrap (71.6 minutes) after the one before, as a
    link that exchanges every period gives; a reading older than the last one (a stale
    telemetry) is counted back from it.
    """

    def __init__(self) -> None:
        self._last_us: int | None = None
        self._elapsed_us = 0

    def seconds(self, device_time_us: int) -> float:
        """The device time of a reading (µs, as the TELEMETRY carries it) as seconds since
        the first reading given to this clock (0.0 for that one)."""
        if self._last_us is not None:
            step = (device_time_us - self._last_us) % WRAP_US
            self._elapsed_us += step - WRAP_US if step >= WRAP_US // 2 else step
        self._last_us = device_time_us
        return self._elapsed_us * 1e-6
