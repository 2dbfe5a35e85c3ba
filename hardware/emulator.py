"""The process around the virtual gimbal: a serial link (a pseudo-terminal or a TCP port),
the clock and the signals (``gimbal emulate``).

One thread, one ``select()`` loop: bytes from the PC go to
:meth:`hardware.device.VirtualGimbal.receive`; in realtime mode the loop wakes at the
device's next deadline (an absolute schedule, never ``sleep(period)``) and calls
:meth:`~hardware.device.VirtualGimbal.advance`; whatever the device returns is written to
the link. Like a UART, the device transmits whether anyone listens or not: bytes the link
cannot take at once are dropped, never queued.

The PC may close the port at any time; the device keeps running (its watchdog turns the
drives off) and answers the next PC: the pseudo-terminal stays open (this process holds
its slave end too), the TCP server accepts a new client. SIGTERM and SIGINT end the loop;
the link is closed and :func:`run_emulator` returns 0.
"""

from __future__ import annotations

import errno
import os
import select
import signal
import socket
import sys
import threading
import time
import tty
from collections.abc import Callable
from contextlib import contextmanager
from typing import TextIO

from hardware.device import VirtualGimbal
from hardware.device_config import DeviceConfig
from hardware.errors import HardwareError
from hardware.realtime import raise_priority

LISTEN_MODES = ("pty", "tcp")
READ_SIZE = 4096
#: after EIO on the pseudo-terminal master (no slave open), wait this long before reading
#: it again (s): select() would report it readable at once, for ever
EIO_BACKOFF = 0.1


class EmulatorLinkError(HardwareError, RuntimeError):
    """The emulator's side of the link (its pseudo-terminal or TCP port) could not be
    opened, e.g. the TCP port is taken. (The PC's failures are :class:`hardware.link.LinkError`.)"""


class PtyLink:
    """A pseudo-terminal: the PC opens the slave (reported by :attr:`url`).

    The slave is kept open here too, in raw mode, so that a PC closing it does not hang up
    the terminal: the next PC opens the same path.
    """

    def __init__(self):
        try:
            self.master, self.slave = os.openpty()
        except OSError as exc:
            raise EmulatorLinkError(f"cannot open a pseudo-terminal ({exc.strerror})") from None
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.url = os.ttyname(self.slave)
        self.notices: list[str] = []
        self._retry_at = 0.0

    def fds(self, now: float) -> list[int]:
        """File descriptors to wait on for reading."""
        return [self.master] if now >= self._retry_at else []

    def wake_at(self) -> float | None:
        """When :meth:`fds` changes by itself (s, monotonic), or None."""
        return self._retry_at if self._retry_at > 0.0 else None

    def read(self, fd: int, now: float) -> bytes:
        """Bytes from the PC (empty when there were none)."""
        try:
            data = os.read(self.master, READ_SIZE)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise
            self._retry_at = now + EIO_BACKOFF  # no slave open: nobody to read from
            return b""
        self._retry_at = 0.0
        return data

    def write(self, data: bytes) -> None:
        """Send ``data``; what the terminal cannot take now is dropped."""
        try:
            os.write(self.master, data)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            if exc.errno != errno.EIO:
                raise

    def close(self) -> None:
        for fd in (self.master, self.slave):
            os.close(fd)


class TcpLink:
    """A TCP server on 127.0.0.1, one PC at a time: a second client is closed at once."""

    def __init__(self, port: int = 0):
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.listener.bind(("127.0.0.1", port))
            self.listener.listen(1)
        except OSError as exc:
            self.listener.close()
            raise EmulatorLinkError(f"cannot listen on 127.0.0.1:{port} ({exc.strerror})") from None
        self.listener.setblocking(False)
        self.url = f"socket://127.0.0.1:{self.listener.getsockname()[1]}"
        self.client: socket.socket | None = None
        self.notices: list[str] = []

    def fds(self, now: float) -> list[int]:
        """File descriptors to wait on for reading."""
        fds = [self.listener.fileno()]
        if self.client is not None:
            fds.append(self.client.fileno())
        return fds

    def wake_at(self) -> float | None:
        """Nothing changes by itself."""
        return None

    def read(self, fd: int, now: float) -> bytes:
        """Accept a PC, or bytes from the connected one (empty when there were none)."""
        if fd == self.listener.fileno():
            self._accept()
            return b""
        if self.client is None:
            return b""
        try:
            data = self.client.recv(READ_SIZE)
        except BlockingIOError:
            return b""
        except OSError as exc:
            self._disconnect(f"connection lost ({exc.strerror})")
            return b""
        if not data:
            self._disconnect("PC closed the connection")
        return data

    def _accept(self) -> None:
        try:
            conn, peer = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        if self.client is not None:
            conn.close()
            self.notices.append(f"link: refused a second PC from {peer[0]}:{peer[1]}")
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.client = conn
        self.notices.append(f"link: PC connected from {peer[0]}:{peer[1]}")

    def _disconnect(self, why: str) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
            self.notices.append(f"link: {why}; waiting for a new connection")

    def write(self, data: bytes) -> None:
        """Send ``data`` to the PC, if one is connected; what it cannot take is dropped."""
        if self.client is None:
            return
        try:
            self.client.send(data)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            self._disconnect(f"connection lost ({exc.strerror})")

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        self.listener.close()


def open_link(listen: str, port: int = 0) -> PtyLink | TcpLink:
    """Open the link: ``"pty"`` or ``"tcp"`` (on ``port``, 0: any free port)."""
    if listen == "pty":
        return PtyLink()
    if listen == "tcp":
        return TcpLink(port)
    raise ValueError(f"unknown listen mode {listen!r}; expected one of {', '.join(LISTEN_MODES)}")


def announce(text: str) -> None:
    """Print ``text`` as one line on standard output, flushed."""
    print(text, flush=True)


class _Stop:
    requested = False


@contextmanager
def _stop_on_signals():
    """SIGTERM and SIGINT set the flag and wake select() through a pipe (main thread only;
    elsewhere the caller stops the loop by other means)."""
    stop = _Stop()
    read_fd, write_fd = os.pipe()
    os.set_blocking(read_fd, False)
    os.set_blocking(write_fd, False)
    main = threading.current_thread() is threading.main_thread()
    previous: dict[int, object] = {}

    def handler(signum, frame):
        stop.requested = True

    try:
        if main:
            old_wakeup = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
            for signum in (signal.SIGTERM, signal.SIGINT):
                previous[signum] = signal.signal(signum, handler)
        yield stop, read_fd
    finally:
        if main:
            for signum, old in previous.items():
                signal.signal(signum, old)
            signal.set_wakeup_fd(old_wakeup)
        os.close(read_fd)
        os.close(write_fd)


def _print_log(device: VirtualGimbal, link, now: float, stream: TextIO) -> None:
    lines = [f"device: {t:.6f} {text}" for t, text in device.drain_log()]
    t = device.time(now)
    lines += [f"device: {t:.6f} {text}" for text in link.notices]
    link.notices.clear()
    if lines:
        stream.write("\n".join(lines) + "\n")
        stream.flush()


def _timeout(device: VirtualGimbal, link, now: float) -> float | None:
    times = [t for t in (device.next_deadline(), link.wake_at()) if t is not None]
    return max(0.0, min(times) - now) if times else None


def run_emulator(config: DeviceConfig, listen: str = "pty", port: int = 0,
                 ready: Callable[[str], None] = announce, clock: Callable[[], float] =
                 time.monotonic, stream: TextIO | None = None) -> int:
    """Run the virtual gimbal until SIGTERM or SIGINT.

    Parameters
    ----------
    config : DeviceConfig
        The device settings.
    listen : {"pty", "tcp"}
        A pseudo-terminal, or a TCP server on 127.0.0.1.
    port : int
        TCP port (0: any free port); ignored for ``"pty"``.
    ready : callable
        Called once with the device path (``/dev/pts/N``) or URL
        (``socket://127.0.0.1:PORT``) when the link is open; by default printed as the
        first line of standard output.
    clock : callable
        Monotonic wall clock (s).
    stream : text stream, optional
        Where the device's events go, one line each (default: standard error).

    Returns
    -------
    int
        Exit code: 0.

    Raises
    ------
    EmulatorLinkError
        When the link cannot be opened.
    hardware.device_config.DeviceConfigError
        When the settings cannot be used.
    """
    stream = sys.stderr if stream is None else stream
    # the device is a microprocessor of its own on a rig: favour its process here
    stream.write(f"device: {raise_priority()}\n")
    device = VirtualGimbal(config, now=clock())
    link = open_link(listen, port)
    try:
        with _stop_on_signals() as (stop, wake_fd):
            ready(link.url)
            _serve(device, link, stop, wake_fd, clock, stream)
    finally:
        link.close()
    _print_log(device, link, clock(), stream)
    stream.write(f"device: {device.time(clock()):.6f} stopped: {device.frames_received} frames "
                 f"received, {device.bad_frames} bad, {device.frames_sent} sent\n")
    stream.flush()
    return 0


def _serve(device: VirtualGimbal, link, stop: _Stop, wake_fd: int,
           clock: Callable[[], float], stream: TextIO) -> None:
    link.write(device.advance(clock()))
    _print_log(device, link, clock(), stream)
    while not stop.requested:
        now = clock()
        readable, _, _ = select.select([wake_fd, *link.fds(now)], [], [],
                                       _timeout(device, link, now))
        now = clock()
        out = bytearray()
        for fd in readable:
            if fd == wake_fd:
                _drain(wake_fd)
            else:
                out += device.receive(link.read(fd, now), now)
        out += device.advance(now)
        if out:
            link.write(bytes(out))
        _print_log(device, link, now, stream)


def _drain(fd: int) -> None:
    try:
        while os.read(fd, 256):
            pass
    except BlockingIOError:
        pass
