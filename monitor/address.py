"""``[HOST:]PORT`` of the page, and its listening socket, opened before the long work so that
a malformed address or a port in use is bad input (exit 2) and nothing has run yet."""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

from monitor.errors import MonitorError

#: the host a bare PORT binds: this machine only
DEFAULT_HOST = "127.0.0.1"


class AddressError(MonitorError):
    """A malformed ``[HOST:]PORT`` or one that cannot be listened on (the message says
    which and what was expected)."""


@dataclass(frozen=True)
class Address:
    host: str
    port: int

    @property
    def loopback(self) -> bool:
        """Only this machine can connect (127.0.0.0/8, ::1, localhost)."""
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False

    def url(self, port: int | None = None) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{self.port if port is None else port}/"


EXPECTED = "expected [HOST:]PORT, e.g. 8123 or 127.0.0.1:8123 (PORT 0 picks a free one)"


def parse(text: str) -> Address:
    """``PORT``, ``HOST:PORT`` or ``[IPv6]:PORT``; HOST an IP address or ``localhost``.

    Raises
    ------
    AddressError
    """
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    elif host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise AddressError(f"{text!r}: the port must be a number 0..65535 ({EXPECTED})")
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise AddressError(f"{text!r}: {host!r} is not an IP address or localhost "
                               f"({EXPECTED})") from None
    return Address(host, int(port_text))


def listen(address: Address) -> socket.socket:
    """A socket listening on ``address`` (inheritable: the server process takes it over).

    Raises
    ------
    AddressError
        The port is in use, or the address is not this machine's.
    """
    family = socket.AF_INET6 if ":" in address.host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    # a port left in TIME_WAIT by the previous run is free (a listening one is still taken)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((address.host, address.port))
        sock.listen(16)
    except OSError as exc:
        sock.close()
        raise AddressError(f"{address.host}:{address.port}: cannot listen there "
                           f"({exc.strerror or exc}; expected a free port on an address of "
                           "this machine)") from None
    sock.set_inheritable(True)
    return sock


def warning(address: Address) -> str | None:
    """The warning printed when the page is reachable from other machines."""
    if address.loopback:
        return None
    return (f"WARNING: the monitor listens on {address.host}:{address.port}, reachable from "
            "other machines on the network (read-only, no authentication); bind 127.0.0.1 "
            "(a bare PORT) to keep it on this machine")
