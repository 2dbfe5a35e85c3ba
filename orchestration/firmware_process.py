"""The gimbal firmware (firmware/) as a child process: the posix build, or an emulated board
in QEMU (``qemu-system-arm``); start it, learn its device path or ``socket://`` URL, stop
it. ``gimbal emulate --firmware PORT`` and the tests use it.

The posix build opens a pseudo-terminal or a TCP port itself and prints where. An emulated
board's UART is QEMU's ``-serial tcp:127.0.0.1:PORT,server=on,wait=off,nodelay=on``: a TCP
server that QEMU keeps while PCs come and go (a pseudo-terminal would lose its output
whenever no PC holds it open, and QEMU notices a reopened one only about once a second),
with Nagle's algorithm off (with it, an exchange stretches to tens of milliseconds).

The child runs in its own process group, at the favoured niceness of a real-time run where
that is permitted (hardware.realtime.raise_priority; QEMU also at the lowest real-time
priority, :data:`QEMU_RR_PRIORITY`), and is told to end when this process dies (Linux's
parent-death signal), so that no emulator outlives the command that started it. Bad input
raises :class:`FirmwareError` before anything starts.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from firmware.ports import APT_QEMU, PORTS, ROOT, RUNNABLE
from hardware.realtime import raise_priority
from orchestration.emulator_process import DeviceProcess
from orchestration.errors import OrchestrationError

BUILD = ROOT / "build" / "firmware"
QEMU = "qemu-system-arm"
LISTEN_MODES = ("pty", "tcp")
STARTUP_TIMEOUT = 20.0  # s
#: PR_SET_PDEATHSIG of <linux/prctl.h>
PR_SET_PDEATHSIG = 1
#: QEMU's real-time priority (SCHED_RR, the lowest): its UART model hands every received
#: byte from QEMU's I/O thread to the emulated CPU and back, so a busy machine's scheduling
#: delays add up over the bytes of a frame (docs/firmware.md); the guest sleeps in WFI, and
#: the kernel's real-time throttling leaves the machine its share even if it did not
QEMU_RR_PRIORITY = 1


class FirmwareError(OrchestrationError):
    """The firmware cannot be started as asked: the message says why and what to do."""


def image_path(port: str) -> Path:
    """Where the build puts the port's ELF (firmware/build.py)."""
    return BUILD / port / PORTS[port].image_name


def check_request(port: str, listen: str | None, tcp_port: int | None,
                  initial_positions: Sequence[str] = ()) -> str:
    """The listen mode to use; raises :class:`FirmwareError` on an unknown port, options
    the port does not take, a missing image or QEMU, or a TCP port already in use."""
    if port not in RUNNABLE:
        raise FirmwareError(f"--firmware {port!r}: unknown port; the ports that run here: "
                            f"{', '.join(RUNNABLE)}")
    emulated = bool(PORTS[port].qemu_machine)
    listen = listen or ("tcp" if emulated else "pty")
    if listen not in LISTEN_MODES:
        raise FirmwareError(f"--listen {listen!r}: expected one of {', '.join(LISTEN_MODES)}")
    if emulated and listen != "tcp":
        raise FirmwareError(f"--firmware {port} serves its UART on TCP only (--listen tcp): "
                            "QEMU drops what it sends while no PC holds a pseudo-terminal open")
    if emulated and initial_positions:
        raise FirmwareError(f"--initial-position: the {port} firmware's gimbals power up "
                            "mid-travel (only --firmware posix takes start positions)")
    if tcp_port is not None and listen != "tcp":
        raise FirmwareError("--port applies to --listen tcp only")
    if tcp_port is not None and not 0 <= tcp_port <= 65535:
        raise FirmwareError(f"--port {tcp_port} is not a TCP port (0 to 65535)")
    image = image_path(port)
    if not image.is_file():
        shown = image.relative_to(ROOT) if image.is_relative_to(ROOT) else image
        raise FirmwareError(f"{shown} is not built: run 'make firmware' "
                            f"(or '.venv/bin/python build.py --kind firmware')")
    if emulated and shutil.which(QEMU) is None:
        raise FirmwareError(f"{QEMU} not found on PATH (it runs the {port} firmware): run "
                            f"'{APT_QEMU}' or 'make qemu' as root")
    if tcp_port:
        _check_free(tcp_port)
    return listen


def _check_free(tcp_port: int) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind(("127.0.0.1", tcp_port))
        except OSError as exc:
            raise FirmwareError(f"--port {tcp_port}: 127.0.0.1:{tcp_port} is in use "
                                f"({exc.strerror})") from None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _listening(tcp_port: int) -> bool:
    """Whether a socket listens on 127.0.0.1:tcp_port, from /proc/net/tcp (neither binding
    the port, which could take it from QEMU as it starts, nor connecting to it)."""
    wanted = f"0100007F:{tcp_port:04X}"
    with open("/proc/net/tcp") as table:
        next(table)
        return any(fields[1] == wanted and fields[3] == "0A"   # TCP_LISTEN
                   for fields in (line.split() for line in table))


def _child_setup(realtime: bool) -> None:
    """In the child before exec: no signal blocked, favoured niceness (and with
    ``realtime`` the lowest real-time priority, where permitted), end with the parent."""
    signal.pthread_sigmask(signal.SIG_SETMASK, set())
    raise_priority()
    if realtime:
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(QEMU_RR_PRIORITY))
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class FirmwareProcess(DeviceProcess):
    """A running firmware port; use as a context manager.

    Parameters
    ----------
    port : str
        One of :data:`firmware.ports.RUNNABLE`.
    listen : {"pty", "tcp"}, optional
        The posix build's link (default pty); the emulated boards serve TCP.
    tcp_port : int, optional
        The TCP port (default: a free one).
    initial_positions : sequence of str
        ``AXIS=RAD`` start positions (the posix build only).
    log : file, optional
        Where the child's standard error goes (default: this process's).

    Attributes
    ----------
    url : str
        The device path or ``socket://`` URL to give ``gimbal run --hardware``.
    process : subprocess.Popen
        The child (the posix build or QEMU).
    """

    def __init__(self, port: str, listen: str | None = None, tcp_port: int | None = None,
                 initial_positions: Sequence[str] = (), log: IO | None = None):
        self.port = port
        self.listen = check_request(port, listen, tcp_port, initial_positions)
        self.tcp_port = tcp_port
        self.initial_positions = tuple(initial_positions)
        self.log = log

    def _popen(self, cmd: list[str], stdout) -> subprocess.Popen:
        realtime = bool(PORTS[self.port].qemu_machine)
        return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=stdout,
                                stderr=self.log, bufsize=0, start_new_session=True,
                                preexec_fn=lambda: _child_setup(realtime))

    def start(self) -> str:
        """Start the firmware; returns (and keeps in :attr:`url`) where to reach it."""
        try:
            if PORTS[self.port].qemu_machine:
                self.url = self._start_qemu()
            else:
                self.url = self._start_posix()
        except BaseException:
            self.stop()
            raise
        return self.url

    def _start_posix(self) -> str:
        cmd = [str(image_path(self.port)), "--listen", self.listen]
        if self.tcp_port is not None:
            cmd += ["--port", str(self.tcp_port)]
        for item in self.initial_positions:
            cmd += ["--initial-position", item]
        self.process = self._popen(cmd, subprocess.PIPE)
        line = self.first_line(STARTUP_TIMEOUT)
        if not line:
            code = self.process.wait(STARTUP_TIMEOUT)
            raise FirmwareError(f"the {self.port} firmware did not start (exit code {code}"
                                f"{'' if self.log is None else ', see its log'})")
        return line

    def _start_qemu(self) -> str:
        # a port chosen here may be taken by someone else before QEMU binds it: try anew
        for _attempt in range(1 if self.tcp_port else 3):
            tcp_port = self.tcp_port or _free_port()
            url = self._qemu_on(tcp_port)
            if url:
                return url
        raise FirmwareError(f"{QEMU} -M {PORTS[self.port].qemu_machine} ended at once "
                            f"(exit code {self.process.returncode}); is 127.0.0.1:{tcp_port} "
                            "in use?")

    def _qemu_on(self, tcp_port: int) -> str:
        """Start QEMU serving 127.0.0.1:tcp_port; its URL, or "" when it ended at once."""
        machine = PORTS[self.port].qemu_machine
        cmd = [QEMU, "-M", machine, "-display", "none", "-monitor", "none", "-nodefaults",
               "-serial", f"tcp:127.0.0.1:{tcp_port},server=on,wait=off,nodelay=on",
               "-kernel", str(image_path(self.port))]
        self.process = self._popen(cmd, subprocess.DEVNULL)
        deadline = time.monotonic() + STARTUP_TIMEOUT
        while not _listening(tcp_port):
            if self.process.poll() is not None:
                return ""
            if time.monotonic() > deadline:
                raise FirmwareError(f"{QEMU} -M {machine} did not open 127.0.0.1:{tcp_port} "
                                    f"within {STARTUP_TIMEOUT:g} s")
            time.sleep(0.02)
        return f"socket://127.0.0.1:{tcp_port}"
