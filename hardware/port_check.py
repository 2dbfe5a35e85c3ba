"""A look at a ``--hardware`` port before a run: is there anything to talk to?

:func:`port_problem` answers without opening a serial device: opening one can toggle its
modem lines (DTR/RTS reset many microcontroller boards), so a character device is only
checked to exist and to be a character device. A ``socket://`` URL is tried with one short
TCP connection, closed at once; ``loop://`` (tests) is always fine.
"""

from __future__ import annotations

import os
import socket
import stat
from urllib.parse import urlsplit

#: how long a ``socket://`` connection attempt may take (s)
CONNECT_TIMEOUT = 1.0


def port_problem(url: str, timeout: float = CONNECT_TIMEOUT) -> str | None:
    """Why the pyserial URL ``url`` cannot be a gimbal link, or None when it may be.

    Parameters
    ----------
    url : str
        A device path (``/dev/ttyUSB0``, a pseudo-terminal ``/dev/pts/N``),
        ``socket://host:port`` or ``loop://``.
    timeout : float
        Longest wait for a ``socket://`` connection (s).

    Returns
    -------
    str or None
        A message naming ``url`` and what is wrong with it; None when the path is a
        character device, the TCP port accepts a connection, or the URL is ``loop://``.
        Other pyserial URL schemes are not checked (None).
    """
    if not url:
        return "no port given: expected a device path, socket://host:port or loop://"
    scheme = urlsplit(url).scheme if "://" in url else ""
    if scheme == "loop":
        return None
    if scheme == "socket":
        return _socket_problem(url, timeout)
    if scheme:
        return None  # another pyserial handler (rfc2217://, spy://, ...): its business
    return _device_problem(url)


def _device_problem(path: str) -> str | None:
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return f"{path}: no such device (is the gimbal connected, or the emulator running?)"
    except OSError as exc:
        return f"{path}: cannot be examined ({exc.strerror})"
    if stat.S_ISCHR(mode):
        return None
    if stat.S_ISDIR(mode):
        what = "a directory"
    elif stat.S_ISREG(mode):
        what = "a regular file"
    else:
        what = "not a character device"
    return f"{path}: {what}, not a serial device (expected e.g. /dev/ttyUSB0 or /dev/pts/N)"


def _socket_problem(url: str, timeout: float) -> str | None:
    parts = urlsplit(url)
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or port is None:
        return f"{url}: expected socket://host:port"
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except TimeoutError:
        return f"{url}: no answer from {host}:{port} within {timeout:g} s"
    except OSError as exc:
        return f"{url}: cannot connect to {host}:{port} ({exc.strerror or exc})"
    return None
