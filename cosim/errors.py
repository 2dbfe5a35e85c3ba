"""The errors of the co-simulation package: one family, :class:`CosimError`.

A caller that wants every failure of ``cosim`` catches :class:`CosimError`; a bug in the
master itself (a ``TypeError``, ``IndexError``...) is not one of them and keeps its
traceback.
"""

from __future__ import annotations


class CosimError(Exception):
    """Base of every error the ``cosim`` package raises on purpose."""


class ScenarioError(CosimError, ValueError):
    """A scenario that cannot run; ``problems`` lists every reason.

    Parameters
    ----------
    problems : list of str
        One line per problem, each ``<file>: <key>: <what is wrong and what is expected>``.
    """

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


class StepFailedError(CosimError):
    """An FMU call failed during the run.

    Parameters
    ----------
    component : str
        The scenario's name of the component whose call failed.
    message : str
        Which call failed and how (FMI status).
    time : float, optional
        The communication point (s) of the failed step; None in set-up and tear-down.
    """

    def __init__(self, component: str, message: str, time: float | None = None):
        self.component = component
        self.time = time
        super().__init__(message)


class RunStoppedError(CosimError):
    """A ``stop`` event of the scenario ended the run (cosim/event_engine.py); the message
    says which, when and why."""
