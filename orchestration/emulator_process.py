"""``gimbal emulate`` as a child process: start it, read the device path it prints, stop it.

The virtual gimbal runs in its own process, as the rig's microprocessor would: the PC side
then talks to it only through the pseudo-terminal, exactly as to the real gimbals.
"""

from __future__ import annotations

import select
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from orchestration.errors import OrchestrationError

STARTUP_TIMEOUT = 30.0  # s: interpreter, numpy and the plants
STOP_TIMEOUT = 10.0


class EmulatorError(OrchestrationError, RuntimeError):
    """The emulator did not start (its log says why)."""


class DeviceProcess:
    """A device (the virtual gimbal, the firmware: orchestration/firmware_process.py) in a
    child process that prints where to reach it as its first line; a context manager that
    starts it (:meth:`start`, in the subclass) and stops it.

    Attributes
    ----------
    url : str
        The device path or URL to give ``--hardware``.
    process : subprocess.Popen or None
        The child.
    """

    process: subprocess.Popen | None = None
    url = ""

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> str:
        raise NotImplementedError

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def first_line(self, timeout: float) -> str | None:
        """The child's first line of standard output, stripped; None when it ends or says
        nothing within ``timeout`` s."""
        deadline = time.monotonic() + timeout
        fd = self.process.stdout.fileno()
        buffer = b""
        while b"\n" not in buffer:
            remaining = deadline - time.monotonic()
            if self.process.poll() is not None or remaining <= 0:
                return None
            readable, _, _ = select.select([fd], [], [], min(remaining, 0.5))
            if readable:
                buffer += self.process.stdout.read(1)
        return buffer.decode(errors="replace").strip()

    def stop(self) -> int | None:
        """SIGTERM (the device disables its drives and ends), then SIGKILL if needed; the
        exit code."""
        if self.process is None:
            return None
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(STOP_TIMEOUT)
        if self.process.stdout is not None:
            self.process.stdout.close()
        return self.process.returncode


class EmulatorProcess(DeviceProcess):
    """A running ``gimbal emulate --config CONFIG [ARGS]``; use as a context manager.

    Parameters
    ----------
    config : Path
        Device settings file (docs/hardware.md).
    log_path : Path
        Where the device's events (its standard error) go.
    args : sequence of str
        Further options, e.g. ``("--initial-position", "outer=1.855")``.

    Attributes
    ----------
    url : str
        The device path to give ``--hardware``.
    """

    def __init__(self, config: Path, log_path: Path, args: Sequence[str] = ()):
        self.config, self.log_path = Path(config), Path(log_path)
        self.args = tuple(args)
        self.process: subprocess.Popen | None = None
        self.url = ""

    def start(self) -> str:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "wb") as stderr:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "cli.emulate", "--config", str(self.config), *self.args],
                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=stderr, bufsize=0,
                cwd=Path(__file__).resolve().parents[1])
        line = self.first_line(STARTUP_TIMEOUT)
        if line is None:
            why = "exited" if self.process.poll() is not None else \
                f"printed no device path within {STARTUP_TIMEOUT:g} s"
            self.stop()
            log = self.log_path.read_text(errors="replace").strip()
            raise EmulatorError(f"gimbal emulate --config {self.config} {why}: {log}")
        self.url = line
        return self.url
