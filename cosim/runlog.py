"""The run log: what the FMUs (and the master about them) said during a run, as records."""

from __future__ import annotations

from dataclasses import dataclass

#: FMI 2.0 status codes (fmi2Status) by value
STATUS_NAMES = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}


@dataclass(frozen=True)
class LogRecord:
    """One message of the run log.

    Attributes
    ----------
    component : str
        The scenario's name of the component the message is about.
    text : str
        The message (may hold several lines, e.g. an FMU's traceback).
    status : int or None
        The FMI status the FMU logged it with (0 ok ... 4 fatal); None for the master's
        own messages about the component.
    """

    component: str
    text: str
    status: int | None = None

    @property
    def level(self) -> str:
        """The status as a word (ok, warning, discard, error, fatal), or ``master``."""
        return "master" if self.status is None else STATUS_NAMES.get(self.status, "unknown")

    @property
    def is_problem(self) -> bool:
        """Logged with discard or worse (a candidate for a failure's reason)."""
        return self.status is not None and self.status >= 2

    def __str__(self) -> str:
        """The printed form, ``component: text``."""
        return f"{self.component}: {self.text}"
