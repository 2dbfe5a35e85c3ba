"""The root of the monitor package's exceptions: bad input to the live view or the viewer
(an address, a folder)."""


class MonitorError(ValueError):
    """The live view or the viewer cannot serve what it was given (the message says what
    and what was expected)."""
