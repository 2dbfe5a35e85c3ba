"""The serial protocol between the PC and the gimbal microprocessor (docs/protocol.md).

Wire format: ``0x00 | COBS(header | payload | crc16) | 0x00``. All fields little-endian.
Header: type u8, flags u8, seq u16, ack u16. CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF)
over header and payload. The decoder resynchronises on the next 0x00 after any garbage.

This module is the single definition of the messages: docs/protocol.md's tables are
checked against it (tests/hardware/test_protocol.py) and the virtual gimbal and the hardware FMU
both encode and decode through it.
"""

from __future__ import annotations

import binascii
import enum
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import ClassVar

from hardware.errors import HardwareError

PROTOCOL_VERSION = 1
DELIMITER = 0x00
HEADER = struct.Struct("<BBHH")  # type, flags, seq, ack
CRC = struct.Struct("<H")
MAX_BODY = 250  # header + payload + crc; keeps COBS to one overhead byte, frames <= 253 bytes


class MessageType(enum.IntEnum):
    """Message types: PC -> device below 0x80, device -> PC from 0x80."""

    HELLO = 0x01
    CONFIGURE = 0x02
    ENABLE = 0x03
    DISABLE = 0x04
    ESTOP = 0x05
    CLEAR_FAULT = 0x06
    SETPOINT = 0x10
    SAMPLE = 0x11
    HELLO_REPLY = 0x81
    ACK = 0x82
    TELEMETRY = 0x90
    EVENT = 0xA0
    ERROR = 0xEE


class Status(enum.IntFlag):
    """Device status bits (u16) in ACK and TELEMETRY."""

    CONFIGURED = 0x0001
    ENABLED = 0x0002
    FAULT = 0x0004        # a fault is latched (see the fault code); drives are off
    ESTOP = 0x0008        # emergency stop latched until CLEAR_FAULT
    WATCHDOG = 0x0010     # set-points stopped arriving; drives off
    LIMIT_INNER = 0x0020  # inner gimbal limit switch pressed
    LIMIT_OUTER = 0x0040  # outer gimbal limit switch pressed
    OVERCURRENT = 0x0080


class Fault(enum.IntEnum):
    """Fault code (u8): why the drives were turned off."""

    NONE = 0
    LIMIT_SWITCH = 1
    WATCHDOG = 2
    OVERCURRENT = 3
    ESTOP = 4
    RESET = 5          # the device restarted: configuration lost
    PROTOCOL = 6


class Event(enum.IntEnum):
    """Event codes (u8) of EVENT messages."""

    LIMIT_SWITCH = 1
    WATCHDOG = 2
    OVERCURRENT = 3
    ESTOP = 4
    RESET = 5
    FAULT_CLEARED = 6


class ErrorCode(enum.IntEnum):
    """ERROR message codes (u8) and ACK results (0 = OK)."""

    OK = 0
    UNKNOWN_TYPE = 1
    BAD_LENGTH = 2
    NOT_CONFIGURED = 3
    FAULT_LATCHED = 4
    BAD_VALUE = 5
    VERSION = 6


@dataclass(frozen=True)
class Frame:
    """A decoded frame: header fields and the raw payload."""

    type: int
    flags: int
    seq: int
    ack: int
    payload: bytes


class DecodeError(HardwareError, ValueError):
    """A frame that cannot be decoded; ``reason`` is one of REASONS."""

    REASONS: ClassVar[tuple[str, ...]] = ("cobs", "short", "crc", "long")

    def __init__(self, reason: str, detail: str):
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


# -- COBS (Cheshire & Baker, IEEE/ACM Trans. Networking 7(2), 1999) -------------------------
# Written here rather than taken from a package: it is a dozen lines, the firmware needs the
# exact same algorithm from docs/protocol.md, and the pure-Python "cobs" package offers
# nothing more for frames this short.

def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (no zero byte in the result)."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Decode COBS ``data`` (without delimiters); raises DecodeError('cobs')."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise DecodeError("cobs", f"zero byte at {i}")
        end = i + code
        if end > n:
            raise DecodeError("cobs", f"block of {code - 1} bytes runs past the end")
        block = data[i + 1:end]
        if 0 in block:
            raise DecodeError("cobs", "zero byte inside a block")
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0): check value
    0x29B1 for b"123456789". binascii.crc_hqx is this CRC, in C."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode_frame(type_: int, seq: int, ack: int, payload: bytes = b"", flags: int = 0) -> bytes:
    """A complete wire frame: delimiter, COBS body, delimiter."""
    body = HEADER.pack(type_, flags, seq & 0xFFFF, ack & 0xFFFF) + payload
    if len(body) + CRC.size > MAX_BODY:
        raise ValueError(f"frame body of {len(body) + CRC.size} bytes exceeds {MAX_BODY}")
    body += CRC.pack(crc16(body))
    return bytes([DELIMITER]) + cobs_encode(body) + bytes([DELIMITER])


def decode_body(encoded: bytes) -> Frame:
    """Decode one COBS body (the bytes between two delimiters); raises DecodeError."""
    if len(encoded) > MAX_BODY + 2:
        raise DecodeError("long", f"{len(encoded)} bytes")
    body = cobs_decode(encoded)
    if len(body) < HEADER.size + CRC.size:
        raise DecodeError("short", f"{len(body)} bytes, need at least "
                          f"{HEADER.size + CRC.size}")
    (crc,) = CRC.unpack_from(body, len(body) - CRC.size)
    if crc16(body[:-CRC.size]) != crc:
        raise DecodeError("crc", f"crc 0x{crc:04x} does not match")
    type_, flags, seq, ack = HEADER.unpack_from(body)
    return Frame(type_, flags, seq, ack, bytes(body[HEADER.size:-CRC.size]))


class FrameDecoder:
    """Incremental decoder of a byte stream: feed bytes, get frames and errors.

    Bytes before the first delimiter are discarded (joining a stream mid-frame); every
    delimiter ends a candidate frame; an empty candidate (two delimiters in a row) is
    skipped. A candidate longer than a frame can be is dropped at once (runaway garbage
    without delimiters cannot grow the buffer without bound).
    """

    def __init__(self):
        self._buffer = bytearray()
        self._synced = False
        self._overflow = False

    def feed(self, data: bytes) -> Iterator[Frame | DecodeError]:
        """Yield a Frame or a DecodeError for every delimited candidate in ``data``.

        Consume the whole iterator (``list(...)``): bytes after the point where iteration
        stops are not buffered.
        """
        for byte in data:
            if byte == DELIMITER:
                candidate, overflow = bytes(self._buffer), self._overflow
                # reset before yielding: a consumer that stops iterating must not see this
                # candidate again when it feeds the next chunk
                self._buffer.clear()
                self._overflow = False
                was_synced, self._synced = self._synced, True
                if not was_synced or not (candidate or overflow):
                    continue
                if overflow:
                    yield DecodeError("long", "no delimiter within a frame's length")
                    continue
                try:
                    yield decode_body(candidate)
                except DecodeError as exc:
                    yield exc
            elif self._synced:
                if len(self._buffer) > MAX_BODY + 2:
                    self._overflow = True
                    self._buffer.clear()
                elif not self._overflow:
                    self._buffer.append(byte)


# -- messages ------------------------------------------------------------------------------

HELLO = struct.Struct("<HI")                  # version, nonce
HELLO_REPLY = struct.Struct("<HIHIfI")        # version, nonce, firmware, counts/rev, A/count, id
CONFIGURE = struct.Struct("<IIfffff")         # period us, watchdog us, V limit, 4 soft limits
ACK = struct.Struct("<BBH")                   # acked type, result, status
SETPOINT = struct.Struct("<dd")               # inner V, outer V
GIMBAL = struct.Struct("<ifhf")               # position counts, rate, current counts, applied V
TELEMETRY_HEAD = struct.Struct("<IHBB")       # device time us, status, fault, event count
EVENT = struct.Struct("<IBBf")                # device time us, code, gimbal, value
ERROR = struct.Struct("<BB")                  # code, rejected type

PAYLOADS = {
    MessageType.HELLO: HELLO.size, MessageType.CONFIGURE: CONFIGURE.size,
    MessageType.ENABLE: 0, MessageType.DISABLE: 0, MessageType.ESTOP: 0,
    MessageType.CLEAR_FAULT: 0, MessageType.SETPOINT: SETPOINT.size, MessageType.SAMPLE: 0,
    MessageType.HELLO_REPLY: HELLO_REPLY.size, MessageType.ACK: ACK.size,
    MessageType.TELEMETRY: TELEMETRY_HEAD.size + 2 * GIMBAL.size,
    MessageType.EVENT: EVENT.size, MessageType.ERROR: ERROR.size,
}


@dataclass(frozen=True)
class GimbalTelemetry:
    """One gimbal's measurements in a TELEMETRY message."""

    position_counts: int
    rate: float
    current_counts: int
    applied_voltage: float


@dataclass(frozen=True)
class Telemetry:
    """A TELEMETRY message."""

    device_time_us: int
    status: int
    fault: int
    events: int
    inner: GimbalTelemetry
    outer: GimbalTelemetry

    def pack(self) -> bytes:
        return (TELEMETRY_HEAD.pack(self.device_time_us & 0xFFFFFFFF, self.status, self.fault,
                                    self.events & 0xFF)
                + GIMBAL.pack(*_gimbal_fields(self.inner))
                + GIMBAL.pack(*_gimbal_fields(self.outer)))

    @classmethod
    def unpack(cls, payload: bytes) -> Telemetry:
        head = TELEMETRY_HEAD.unpack_from(payload)
        inner = GimbalTelemetry(*GIMBAL.unpack_from(payload, TELEMETRY_HEAD.size))
        outer = GimbalTelemetry(*GIMBAL.unpack_from(payload, TELEMETRY_HEAD.size + GIMBAL.size))
        return cls(*head, inner, outer)


def _gimbal_fields(g: GimbalTelemetry) -> tuple:
    return (g.position_counts, g.rate, max(-32768, min(32767, g.current_counts)),
            g.applied_voltage)


@dataclass(frozen=True)
class Configuration:
    """A CONFIGURE message: loop period, watchdog, voltage limit and soft limits (rad)."""

    period_us: int
    watchdog_us: int
    voltage_limit: float
    inner_lower: float
    inner_upper: float
    outer_lower: float
    outer_upper: float

    def pack(self) -> bytes:
        return CONFIGURE.pack(self.period_us, self.watchdog_us, self.voltage_limit,
                              self.inner_lower, self.inner_upper, self.outer_lower,
                              self.outer_upper)

    @classmethod
    def unpack(cls, payload: bytes) -> Configuration:
        return cls(*CONFIGURE.unpack(payload))


def check_length(frame: Frame) -> ErrorCode:
    """OK when the payload has the length of its type, else why not."""
    try:
        expected = PAYLOADS[MessageType(frame.type)]
    except ValueError:
        return ErrorCode.UNKNOWN_TYPE
    return ErrorCode.OK if len(frame.payload) == expected else ErrorCode.BAD_LENGTH


def seq_after(a: int, b: int) -> int:
    """How many steps ``a`` is after ``b`` in u16 sequence space (negative: before)."""
    d = (a - b) & 0xFFFF
    return d - 0x10000 if d >= 0x8000 else d


def wire_bytes(type_: MessageType) -> int:
    """Bytes on the wire for one frame of ``type_`` (delimiters included)."""
    body = HEADER.size + PAYLOADS[type_] + CRC.size
    return body + 1 + 2  # one COBS overhead byte below 254, two delimiters


def exchange_time(baud: int, bits_per_byte: int = 10, sample: bool = False) -> float:
    """Seconds on the wire for one SETPOINT and its TELEMETRY at ``baud`` (8N1: 10 bits),
    plus a SAMPLE and its TELEMETRY when ``sample`` (a real-time step, docs/protocol.md)."""
    nbytes = wire_bytes(MessageType.SETPOINT) + wire_bytes(MessageType.TELEMETRY)
    if sample:
        nbytes += wire_bytes(MessageType.SAMPLE) + wire_bytes(MessageType.TELEMETRY)
    return nbytes * bits_per_byte / baud
