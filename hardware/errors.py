"""The root of the hardware package's exceptions: a caller (the hardware FMU, the CLI)
catches :class:`HardwareError` for any failure of the link, the device, the pacing or the
move to the start; the subclasses say which (each in the module it belongs to)."""


class HardwareError(Exception):
    """A failure on the hardware side: the link, the (virtual) gimbal, its configuration,
    the real-time pacing or the move to the start."""
