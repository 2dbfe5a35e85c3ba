"""``virtual://``: the in-process virtual gimbal as a pyserial port (the module pyserial's
``serial_for_url`` imports for the scheme; the handler is hardware/virtual_port.py's)."""

from hardware.virtual_port import Serial

__all__ = ["Serial"]
