"""A raw protocol session over TCP for the firmware tests: frames written exactly as asked
(any type, seq, length), every frame the device sends decoded and kept, requests matched to
their replies by ``ack`` (docs/protocol.md). Beside :class:`hardware.link.GimbalLink`, which
judges a device as the hardware FMU does, this one only records what the device said, so
that the tests can compare the firmware with the virtual gimbal frame by frame."""

from __future__ import annotations

import contextlib
import socket
import time
from pathlib import Path

from hardware import protocol as p
from orchestration.emulator_process import EmulatorProcess
from orchestration.firmware_process import FirmwareProcess

MT = p.MessageType
REPLY_TIMEOUT = 2.0  # s: generous, a loaded machine may stall either process


class RawSession:
    """One TCP connection to a device at ``url`` (``socket://host:port``)."""

    def __init__(self, url: str):
        host, port = url.removeprefix("socket://").rsplit(":", 1)
        self.sock = socket.create_connection((host, int(port)), timeout=REPLY_TIMEOUT)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.decoder = p.FrameDecoder()
        self.frames: list[p.Frame] = []     # every frame received, in order
        self.errors: list[p.DecodeError] = []
        self.raw = bytearray()              # every byte received
        self.seq = 100

    def close(self) -> None:
        self.sock.close()

    def write(self, data: bytes) -> None:
        self.sock.sendall(data)

    def send(self, type_: int, payload: bytes = b"", seq: int | None = None) -> int:
        """Write one frame (the next seq unless given; a given one is where the count goes
        on from); its seq."""
        self.seq = (self.seq + 1) & 0xFFFF if seq is None else seq
        seq = self.seq
        self.write(p.encode_frame(type_, seq, 0, payload))
        return seq

    def _receive(self, timeout: float) -> bool:
        self.sock.settimeout(max(timeout, 1e-3))
        try:
            data = self.sock.recv(4096)
        except (TimeoutError, BlockingIOError):
            return False
        if not data:
            raise ConnectionError("the device closed the connection")
        self.raw += data
        for item in self.decoder.feed(data):
            (self.errors if isinstance(item, p.DecodeError) else self.frames).append(item)
        return True

    def wait_for(self, predicate, timeout: float = REPLY_TIMEOUT) -> p.Frame:
        """The first frame received from now on (or already waiting) that satisfies
        ``predicate``; AssertionError after ``timeout`` s."""
        seen = len(self.frames)
        deadline = time.monotonic() + timeout
        while True:
            for frame in self.frames[seen:]:
                if predicate(frame):
                    return frame
            seen = len(self.frames)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(f"no such frame within {timeout:g} s; got "
                                     f"{self.frames[-5:]}")
            self._receive(remaining)

    def request(self, type_: int, payload: bytes = b"", seq: int | None = None,
                timeout: float = REPLY_TIMEOUT) -> p.Frame:
        """Send a frame; the reply that acknowledges it (not an EVENT)."""
        seq = self.send(type_, payload, seq)
        return self.wait_for(lambda f: f.type != MT.EVENT and f.ack == seq, timeout)

    def drain(self, seconds: float) -> list[p.Frame]:
        """Receive for ``seconds``; the frames that came."""
        seen = len(self.frames)
        deadline = time.monotonic() + seconds
        while (remaining := deadline - time.monotonic()) > 0:
            self._receive(remaining)
        return self.frames[seen:]

    def events_since(self, mark: int) -> list[tuple[int, int, int, float]]:
        """(device time us, code, gimbal, value) of the EVENTs received after frame ``mark``."""
        return [p.EVENT.unpack(f.payload) for f in self.frames[mark:] if f.type == MT.EVENT]

    # -- requests with decoded replies ------------------------------------------------------
    def ack(self, type_: int, payload: bytes = b"") -> tuple[int, int]:
        reply = self.request(type_, payload)
        assert reply.type == MT.ACK, reply
        acked, result, status = p.ACK.unpack(reply.payload)
        assert acked == type_
        return result, status

    def configure(self, period_us=10_000, watchdog_us=0, voltage_limit=3.0,
                  inner=(-100.0, 100.0), outer=(-100.0, 100.0)) -> tuple[int, int]:
        config = p.Configuration(period_us, watchdog_us, voltage_limit, *inner, *outer)
        return self.ack(MT.CONFIGURE, config.pack())

    def telemetry(self, reply: p.Frame) -> p.Telemetry:
        assert reply.type == MT.TELEMETRY, reply
        return p.Telemetry.unpack(reply.payload)

    def setpoint(self, inner: float, outer: float, seq: int | None = None) -> p.Telemetry:
        return self.telemetry(self.request(MT.SETPOINT, p.SETPOINT.pack(inner, outer), seq))

    def sample(self) -> p.Telemetry:
        return self.telemetry(self.request(MT.SAMPLE))

    def hello(self) -> p.Frame:
        reply = self.request(MT.HELLO, p.HELLO.pack(p.PROTOCOL_VERSION, 0x1234ABCD))
        assert reply.type == MT.HELLO_REPLY, reply
        return reply

    def ready(self, **configure) -> None:
        """HELLO, CONFIGURE (voltage limit 3 V, soft limits wide open, watchdog off unless
        given), CLEAR_FAULT, ENABLE, each asserted OK."""
        self.hello()
        assert self.configure(**configure)[0] == p.ErrorCode.OK
        self.ack(MT.CLEAR_FAULT)
        assert self.ack(MT.ENABLE)[0] == p.ErrorCode.OK


@contextlib.contextmanager
def posix_firmware(tmp_path: Path, *initial_positions: str):
    """The posix firmware on TCP (``AXIS=RAD`` start positions); its log in
    ``tmp_path/firmware.log``; yields (process, session)."""
    log = (tmp_path / "firmware.log").open("w")
    device = FirmwareProcess("posix", "tcp", initial_positions=initial_positions, log=log)
    device.start()
    session = RawSession(device.url)
    try:
        yield device, session
    finally:
        session.close()
        device.stop()
        log.close()


@contextlib.contextmanager
def virtual_gimbal(tmp_path: Path, config: str = ""):
    """``gimbal emulate --listen tcp`` (realtime, the settings text ``config``); yields
    (process, session)."""
    path = tmp_path / "device.toml"
    path.write_text(config)
    with EmulatorProcess(path, tmp_path / "device.log", ("--listen", "tcp")) as device:
        session = RawSession(device.url)
        try:
            yield device, session
        finally:
            session.close()
