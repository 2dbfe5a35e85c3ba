"""``virtual://``: a pyserial URL handler whose other end is an in-process virtual gimbal.

Importing this module registers the scheme (as pyserial's own ``loop://`` and ``spy://``
are registered): it appends :data:`HANDLER_PACKAGE` to ``serial.protocol_handler_packages``,
whose ``protocol_virtual`` module provides :class:`Serial`. ``serial.serial_for_url`` then
opens ``virtual://`` URLs, and so does :class:`hardware.link.GimbalLink` (which imports this
module before it opens a port), so the calibration rig, the tests and the benchmark talk
to the in-process device with the same link code as the hardware FMU.

URL syntax
----------
``virtual://NAME``
    The :class:`hardware.device.VirtualGimbal` registered under ``NAME`` with
    :func:`register` (or :func:`registered`), with its clock. The device outlives the
    port: a second port opened on the same name finds the gimbal where the first left it.
``virtual:///PATH/device.toml``
    A device booted when the port opens, from the settings file at the absolute path
    ``PATH/device.toml`` (docs/hardware.md), on the wall clock (``time.monotonic``).
``virtual://``
    The same with the default settings (``DeviceConfig()``).

The port is the wire, the device behind it the microprocessor: a write hands the bytes to
``device.receive(data, clock())``; everything else (``in_waiting``, ``read``) first runs
``device.advance(clock())`` so that the device's timers (realtime ticks, watchdog) fire,
and then serves what the device sent. ``timeout``, ``in_waiting``, ``reset_input_buffer``
and ``close`` behave as ``loop://``'s, except that a read never waits for bytes that cannot
come (a device with nothing to do before the deadline), and that it waits with the
clock's own ``sleep``: on a :class:`FakeClock` a read with a timeout advances the clock
instead of sleeping, so tests stay deterministic and take no wall time.
"""

from __future__ import annotations

import itertools
import math
import time
import urllib.parse
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

import serial
from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

if TYPE_CHECKING:  # the device is imported when a port needs one (the link imports this)
    from hardware.device import VirtualGimbal

SCHEME = "virtual"
#: the package that holds ``protocol_virtual`` (pyserial looks the scheme up there)
HANDLER_PACKAGE = "hardware.urlhandler"

if HANDLER_PACKAGE not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append(HANDLER_PACKAGE)


class FakeClock:
    """A clock that moves only when told to: the time of deterministic tests and lockstep.

    Call it for the time (s). :meth:`sleep` advances it instead of waiting, so a
    :class:`hardware.link.GimbalLink` or a port read that waits on it costs no wall time.

    Parameters
    ----------
    now : float
        Start time (s).

    Attributes
    ----------
    now : float
        The current time (s); set it to move the clock.
    """

    def __init__(self, now: float = 0.0):
        self.now = float(now)

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        """Advance the clock by ``seconds`` (s; negative is nothing)."""
        self.now += max(0.0, seconds)


@dataclass
class Endpoint:
    """The far end of a ``virtual://`` port: a device and the clock it runs on.

    Attributes
    ----------
    device : VirtualGimbal
        The emulated microprocessor.
    clock : callable
        Monotonic time (s), passed to the device with every call.
    sleep : callable
        Waits (or, on a fake clock, advances the clock) by its argument (s).
    """

    device: VirtualGimbal
    clock: Callable[[], float]
    sleep: Callable[[float], None]


_endpoints: dict[str, Endpoint] = {}
_names = itertools.count(1)


def sleep_of(clock: Callable[[], float]) -> Callable[[float], None]:
    """How to wait on ``clock``: its own ``sleep`` method if it has one (a
    :class:`FakeClock`), else ``time.sleep`` (a wall clock such as ``time.monotonic``)."""
    return getattr(clock, "sleep", time.sleep)


def register(device: VirtualGimbal, clock: Callable[[], float] = time.monotonic,
             name: str | None = None) -> str:
    """Make ``device`` reachable as ``virtual://NAME``.

    Parameters
    ----------
    device : VirtualGimbal
        The device (boot it at ``clock()``: its power-on time is on that clock).
    clock : callable
        Monotonic time (s) the device runs on: ``time.monotonic``, or a :class:`FakeClock`
        the caller moves (in lockstep the device's own time is the simulated time; the
        clock only drives its watchdog).
    name : str, optional
        The URL's name; by default a new one (``device-1``, ``device-2``, ...).

    Returns
    -------
    str
        The URL to open.
    """
    if name is None:
        name = f"device-{next(_names)}"
    if not name or "/" in name or name in _endpoints:
        raise ValueError(f"virtual device name {name!r} is empty, has a '/' or is taken")
    _endpoints[name] = Endpoint(device, clock, sleep_of(clock))
    return f"{SCHEME}://{name}"


def unregister(url_or_name: str) -> None:
    """Forget a registered device (ports already open keep it)."""
    name = url_or_name.removeprefix(f"{SCHEME}://")
    _endpoints.pop(name, None)


@contextmanager
def registered(device: VirtualGimbal, clock: Callable[[], float] = time.monotonic,
               name: str | None = None) -> Iterator[str]:
    """:func:`register` for the ``with`` block; yields the URL."""
    url = register(device, clock, name)
    try:
        yield url
    finally:
        unregister(url)


def endpoint_of(url: str) -> Endpoint:
    """The device and clock a ``virtual://`` URL designates (see the module docstring).

    Raises
    ------
    serial.SerialException
        The URL is not ``virtual://``, names no registered device, or its settings file
        cannot be loaded.
    """
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != SCHEME:
        raise SerialException(f"expected a virtual:// URL, got {url!r}")
    if parts.netloc:
        if parts.path not in ("", "/") or parts.query:
            raise SerialException(f"virtual:// URL {url!r}: a registered name has no path "
                                  "or options (a settings file is virtual:///PATH)")
        try:
            return _endpoints[parts.netloc]
        except KeyError:
            raise SerialException(f"no virtual device registered as {parts.netloc!r} "
                                  f"({url!r}; registered: {sorted(_endpoints)})") from None
    from hardware.device import (
        DeviceConfig,
        DeviceConfigError,
        VirtualGimbal,
        load_device_config,
    )

    try:
        config = load_device_config(parts.path) if parts.path else DeviceConfig()
    except (DeviceConfigError, OSError) as exc:
        raise SerialException(f"virtual:// URL {url!r}: {exc}") from None
    clock = time.monotonic
    return Endpoint(VirtualGimbal(config, now=clock()), clock, time.sleep)


class Serial(SerialBase):
    """A pyserial port whose other end is an in-process :class:`VirtualGimbal`.

    Opened by ``serial.serial_for_url("virtual://...")``; the line settings (baud rate,
    parity, ...) are accepted and ignored, as ``loop://`` does.

    Attributes
    ----------
    endpoint : Endpoint or None
        The device and clock behind the open port.
    to_device, from_device : bytearray
        Every byte written to the device, and every byte it sent (read or not), since the
        port opened: the wire as a serial monitor sees it, for tests to inspect.
    """

    def __init__(self, *args, **kwargs):
        self.endpoint: Endpoint | None = None
        self.to_device = bytearray()
        self.from_device = bytearray()
        self._input = bytearray()
        super().__init__(*args, **kwargs)

    # -- opening and closing ---------------------------------------------------------
    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        self.endpoint = endpoint_of(self.port)
        self._input.clear()
        self.to_device.clear()
        self.from_device.clear()
        self.is_open = True

    def close(self) -> None:
        self.is_open = False
        self.endpoint = None
        super().close()

    def _reconfigure_port(self) -> None:
        """Line settings mean nothing here (nothing to configure)."""

    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    # -- data ----------------------------------------------------------------------------
    def _deliver(self, data: bytes) -> None:
        """Bytes the device sent: readable, and on the record."""
        self._input += data
        self.from_device += data

    def _pump(self) -> None:
        """Let the device do what is due by now (ticks, watchdog) and take what it sends."""
        e = self._open_endpoint()
        self._deliver(e.device.advance(e.clock()))

    def _open_endpoint(self) -> Endpoint:
        if not self.is_open or self.endpoint is None:
            raise PortNotOpenError()
        return self.endpoint

    @property
    def in_waiting(self) -> int:
        """Bytes from the device ready to read (after running what is due by now)."""
        self._pump()
        return len(self._input)

    def read(self, size: int = 1) -> bytes:
        """Up to ``size`` bytes from the device.

        With ``timeout`` 0 returns what is there; with a timeout (s) or None (block) waits
        on the endpoint's clock, waking when the device has something due
        (``device.next_deadline()``), until ``size`` bytes came, the timeout passed, or
        nothing more can come (no device deadline before the timeout).
        """
        e = self._open_endpoint()
        self._pump()
        deadline = None if self._timeout is None else e.clock() + self._timeout
        while len(self._input) < size and self._timeout != 0:
            now = e.clock()
            due = e.device.next_deadline()
            wake = min(t for t in (deadline, due, math.inf) if t is not None)
            if (deadline is not None and now >= deadline) or wake == math.inf:
                break
            before = len(self._input)
            e.sleep(max(0.0, wake - now))
            self._pump()
            if len(self._input) == before and due is not None and due <= now \
                    and e.device.next_deadline() == due:
                break  # the device did not act on its own deadline: do not spin
        out = bytes(self._input[:size])
        del self._input[:size]
        return out

    def write(self, data) -> int:
        """Hand ``data`` to the device at the clock's time; its replies become readable."""
        e = self._open_endpoint()
        data = to_bytes(data)
        self.to_device += data
        self._deliver(e.device.receive(data, e.clock()))
        return len(data)

    def flush(self) -> None:
        """Writes are delivered at once: nothing to wait for."""

    def reset_input_buffer(self) -> None:
        """Discard what the device sent and was not read."""
        self._open_endpoint()
        self._input.clear()

    def reset_output_buffer(self) -> None:
        """Nothing is ever waiting to go out."""
        self._open_endpoint()

    @property
    def out_waiting(self) -> int:
        self._open_endpoint()
        return 0

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
