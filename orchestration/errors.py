"""The root of the orchestration package's exceptions: a child process (the virtual gimbal,
the firmware) that does not start, or a stage of ``gimbal loop`` that fails."""


class OrchestrationError(Exception):
    """A workflow over the rig, or one of its child processes, failed (the message says
    which and why)."""
