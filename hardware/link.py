"""The PC side of the serial protocol (docs/protocol.md): open a pyserial URL, handshake,
configure, and exchange set-points for telemetry, detecting every fault the specification
lists. The hardware FMU is a thin wrapper over this class.
"""

from __future__ import annotations

import random
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from enum import StrEnum

from hardware import link_defaults
from hardware import protocol as p
from hardware.errors import HardwareError


class LinkFailure(StrEnum):
    """Why the link cannot go on (the value is the short code messages and logs show)."""

    #: no reply within the timeout, retransmissions included
    TIMEOUT = "timeout"
    #: more corrupted frames (CRC or framing errors) than tolerated
    CRC = "crc"
    #: a reply to an older request, or the device's sequence number went back
    STALE = "stale"
    #: the device sent the same sequence number twice
    REPEATED = "repeated"
    #: device frames are missing (sequence gap)
    GAP = "gap"
    #: the device latched a fault: drives off
    FAULT = "fault"
    #: the device rebooted: its configuration is lost
    RESET = "reset"
    #: the device reports the drives disabled
    DISABLED = "disabled"
    #: the port cannot be opened, or was lost
    PORT = "port"
    #: a reply the protocol does not allow (version, type, length, refusal, ...)
    PROTOCOL = "protocol"


#: the device's faults and events by the lower-case names the scenario criteria use
#: (``event("watchdog")``, cosim/criteria.py)
DEVICE_EVENT_NAMES = tuple(sorted({m.name.lower() for m in p.Fault if m is not p.Fault.NONE}
                                  | {m.name.lower() for m in p.Event}))
#: how the link's messages and the hardware FMU's log name a device fault or event
_DEVICE_MENTION = re.compile(r"\bdevice (?:fault|event) ([A-Z_]+)\b")


def device_events_in(text: str) -> set[str]:
    """The device faults and events (:data:`DEVICE_EVENT_NAMES`) that ``text`` mentions: a
    :class:`LinkError`'s ``device fault WATCHDOG ...`` and the hardware FMU's ``device event
    WATCHDOG ...`` log lines."""
    return {m.lower() for m in _DEVICE_MENTION.findall(text)} & set(DEVICE_EVENT_NAMES)


class LinkError(HardwareError):
    """The link cannot go on.

    Parameters
    ----------
    reason : LinkFailure
        What kind of failure.
    message : str
        What happened, for people.

    Attributes
    ----------
    reason : LinkFailure
        What kind of failure (a ``str`` enum: it compares equal to its code and shows as
        it, e.g. ``"timeout"``).
    """

    def __init__(self, reason: LinkFailure, message: str):
        self.reason = reason
        super().__init__(message)


@dataclass
class DeviceInfo:
    """What HELLO_REPLY says about the device."""

    version: int
    firmware: int
    counts_per_rev: int
    amps_per_count: float
    device_id: int


#: requests retransmitted whose answer is remembered, to recognise its duplicates later
REMEMBERED_RETRANSMISSIONS = 16


@dataclass
class LinkStats:
    """Counters of one session.

    Attributes
    ----------
    exchanges : int
        SETPOINT exchanges completed.
    bad_frames : int
        Candidates dropped (COBS, length or CRC errors).
    retransmissions : int
        Frames sent again after a timeout (same ``seq``).
    late_replies : int
        Replies used although they came after their request's timeout, i.e. after a
        retransmission of it.
    duplicate_replies : int
        Replies discarded because their request had been answered already: the answer to
        a retransmission, or the late original after the retransmission's answer.
    events : list of (int, str)
        The device's EVENT frames: device time (µs) and a description.
    """

    exchanges: int = 0
    bad_frames: int = 0
    retransmissions: int = 0
    late_replies: int = 0
    duplicate_replies: int = 0
    events: list[tuple[int, str]] = field(default_factory=list)


#: the counters of :class:`LinkStats`: metrics.json's ``link`` and the hardware FMU's
#: ``link.<counter>`` outputs
COUNTERS = tuple(f.name for f in fields(LinkStats) if f.type == "int")
#: the hardware FMU's outputs of the last telemetry's status bits (protocol.Status) and
#: fault code (protocol.Fault), which a hardware run records with the link counters
STATUS_OUTPUT, FAULT_OUTPUT = "device_status", "device_fault"


def counter_output(counter: str) -> str:
    """The hardware FMU's output of a link counter (one of :data:`COUNTERS`)."""
    return f"link.{counter}"


class GimbalLink:
    """One session with the gimbal microprocessor.

    Parameters
    ----------
    port : str
        A pyserial URL: a device path (``/dev/ttyUSB0``, a pseudo-terminal), ``socket://``,
        ``loop://`` or ``virtual://`` (the in-process virtual gimbal,
        hardware/virtual_port.py).
    baudrate : int
        Line speed (baud; ignored by socket:// and loop://).
    timeout : float
        Wait for a reply before retransmitting, then failing (s).
    retries : int
        Retransmissions of an unanswered frame (same seq) before failing.
    max_bad_frames : int
        CRC or framing errors tolerated in one session; more is a failure.
    clock : callable
        Monotonic time (s) the reply timeout is measured on. A clock that does not move by
        itself (``hardware.virtual_port.FakeClock``) has a ``sleep(seconds)`` method that
        advances it, which the link then waits with (else ``time.sleep``).

    Attributes
    ----------
    clock, sleep : callable
        The reply timeout's clock and the wait between polls (s); a test may replace both.
    """

    def __init__(self, port: str, baudrate: int = link_defaults.BAUDRATE,
                 timeout: float = link_defaults.TIMEOUT, retries: int = link_defaults.RETRIES,
                 max_bad_frames: int = link_defaults.MAX_BAD_FRAMES,
                 clock: Callable[[], float] = time.monotonic):
        self.port_url = port
        self.clock = clock
        self.sleep = getattr(clock, "sleep", time.sleep)
        self.baudrate = baudrate
        self.timeout = timeout
        self.retries = retries
        self.max_bad_frames = max_bad_frames
        self.serial = None
        self.decoder = p.FrameDecoder()
        self.seq = random.Random().randrange(0x10000)  # any start: HELLO resets the device's view
        self.device_seq: int | None = None
        self.info: DeviceInfo | None = None
        self.stats = LinkStats()
        self._dropped_since_good = 0
        self.last_telemetry: p.Telemetry | None = None
        self._pending: list = []  # decoded items after an awaited reply, for the next wait
        self.last_round_trip = 0.0
        # retransmitted requests: PC seq -> (reply type, device seq of the reply used)
        self._answered: dict[int, tuple[p.MessageType, int]] = {}

    # -- opening and closing ---------------------------------------------------------
    def open(self) -> None:
        import serial

        from hardware import virtual_port  # noqa: F401  (registers virtual://)

        try:
            self.serial = serial.serial_for_url(self.port_url, baudrate=self.baudrate,
                                                timeout=0, write_timeout=self.timeout * 4)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise LinkError(LinkFailure.PORT, f"cannot open {self.port_url!r}: {exc}") from None

    def close(self) -> None:
        if self.serial is not None:
            try:
                self.serial.close()
            finally:
                self.serial = None

    # -- the session -------------------------------------------------------------------
    def handshake(self) -> DeviceInfo:
        """HELLO: check the protocol version; remember the device's sensor scales."""
        nonce = random.Random().randrange(1 << 32)
        frame = self._request(p.MessageType.HELLO, p.HELLO.pack(p.PROTOCOL_VERSION, nonce),
                              p.MessageType.HELLO_REPLY, first=True)
        version, echoed, firmware, counts, amps, device_id = p.HELLO_REPLY.unpack(frame.payload)
        if version != p.PROTOCOL_VERSION:
            raise LinkError(LinkFailure.PROTOCOL, f"device speaks protocol {version}, "
                            f"this PC {p.PROTOCOL_VERSION}")
        if echoed != nonce:
            raise LinkError(LinkFailure.PROTOCOL, "HELLO_REPLY does not echo our nonce")
        self.info = DeviceInfo(version, firmware, counts, amps, device_id)
        return self.info

    def configure(self, config: p.Configuration) -> int:
        return self._command(p.MessageType.CONFIGURE, config.pack())

    def clear_fault(self) -> int:
        return self._command(p.MessageType.CLEAR_FAULT)

    def enable(self) -> int:
        return self._command(p.MessageType.ENABLE)

    def estop(self) -> int:
        return self._command(p.MessageType.ESTOP)

    def disable(self, best_effort: bool = False) -> None:
        """Drives off. ``best_effort``: never raise (used on every failure path)."""
        try:
            self._command(p.MessageType.DISABLE)
        except LinkError:
            if not best_effort:
                raise
            if self.serial is not None:  # at least put the frame on the wire once more
                try:
                    self.serial.write(p.encode_frame(p.MessageType.DISABLE, self._next_seq(),
                                                     self.device_seq or 0))
                except Exception:  # the port may be gone; nothing more to do
                    pass

    def exchange(self, inner_voltage: float, outer_voltage: float) -> p.Telemetry:
        """One SETPOINT and its TELEMETRY; raises LinkError on any fault. The time from
        sending to the reply is kept in ``last_round_trip`` (s)."""
        started = time.perf_counter()
        frame = self._request(p.MessageType.SETPOINT, p.SETPOINT.pack(inner_voltage,
                                                                      outer_voltage),
                              p.MessageType.TELEMETRY)
        self.last_round_trip = time.perf_counter() - started
        telemetry = p.Telemetry.unpack(frame.payload)
        self.stats.exchanges += 1
        self.last_telemetry = telemetry
        self._check_status(telemetry.status, telemetry.fault)
        return telemetry

    def sample(self) -> p.Telemetry:
        """SAMPLE: a fresh TELEMETRY, set-points unchanged; raises LinkError on any fault."""
        frame = self._request(p.MessageType.SAMPLE, b"", p.MessageType.TELEMETRY)
        telemetry = p.Telemetry.unpack(frame.payload)
        self.last_telemetry = telemetry
        self._check_status(telemetry.status, telemetry.fault)
        return telemetry

    def _check_status(self, status: int, fault: int) -> None:
        if not status & p.Status.CONFIGURED:
            raise LinkError(LinkFailure.RESET, "device reset: it is no longer configured (its "
                            "configuration was lost; drives off)")
        if status & p.Status.FAULT:
            name = p.Fault(fault).name if fault in p.Fault._value2member_map_ else str(fault)
            detail = f" ({self.stats.events[-1][1]})" if self.stats.events else ""
            raise LinkError(LinkFailure.FAULT, f"device fault {name}{detail}: drives off")
        if not status & p.Status.ENABLED:
            raise LinkError(LinkFailure.DISABLED, "device reports the drives disabled")

    # -- frames ------------------------------------------------------------------------
    def _next_seq(self) -> int:
        self.seq = (self.seq + 1) & 0xFFFF
        return self.seq

    def _command(self, type_: p.MessageType, payload: bytes = b"") -> int:
        frame = self._request(type_, payload, p.MessageType.ACK)
        acked, result, status = p.ACK.unpack(frame.payload)
        if acked != type_:
            raise LinkError(LinkFailure.PROTOCOL, f"ACK for {acked:#x}, expected {int(type_):#x}")
        if result != p.ErrorCode.OK:
            name = p.ErrorCode(result).name if result in p.ErrorCode._value2member_map_ else result
            raise LinkError(LinkFailure.PROTOCOL, f"device refused {type_.name}: {name}")
        return status

    def _request(self, type_: p.MessageType, payload: bytes, reply: p.MessageType,
                 first: bool = False) -> p.Frame:
        if self.serial is None:
            raise LinkError(LinkFailure.PORT, "the port is not open")
        seq = self._next_seq()
        wire = p.encode_frame(type_, seq, self.device_seq or 0, payload)
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats.retransmissions += 1
            self._write(wire)
            frame = self._await(seq, reply, first)
            if frame is not None:
                if attempt:
                    self._remember_answer(seq, frame)
                return frame
        raise LinkError(LinkFailure.TIMEOUT, f"no reply to {type_.name} (seq {seq}) within "
                        f"{self.timeout:g} s, {self.retries} retransmission(s)")

    def _write(self, data: bytes) -> None:
        import serial

        try:
            self.serial.write(data)
        except (serial.SerialException, OSError) as exc:
            raise LinkError(LinkFailure.PORT, f"lost port {self.port_url!r}: {exc}") from None

    def _read(self) -> bytes:
        import serial

        try:
            waiting = self.serial.in_waiting
            return self.serial.read(waiting or 1)
        except (serial.SerialException, OSError, TypeError) as exc:
            raise LinkError(LinkFailure.PORT, f"lost port {self.port_url!r}: {exc}") from None

    def _remember_answer(self, seq: int, frame: p.Frame) -> None:
        """A retransmitted request was answered (late): its other answer may still come."""
        self.stats.late_replies += 1
        self._answered[seq] = (p.MessageType(frame.type), frame.seq)
        while len(self._answered) > REMEMBERED_RETRANSMISSIONS:
            del self._answered[next(iter(self._answered))]

    def _await(self, seq: int, reply: p.MessageType, first: bool) -> p.Frame | None:
        deadline = self.clock() + self.timeout
        while True:
            data = b""
            if not self._pending:
                data = self._read()
                self._pending = list(self.decoder.feed(data))
            while self._pending:
                frame = self._accept(self._pending.pop(0), seq, reply, first)
                if frame is not None:
                    return frame
            if self.clock() >= deadline:
                return None
            if not data:
                self.sleep(min(0.0002, max(0.0, deadline - self.clock())))

    def _accept(self, item, seq: int, reply: p.MessageType, first: bool) -> p.Frame | None:
        """Check one decoded item; returns the awaited reply, None to keep waiting."""
        if isinstance(item, p.DecodeError):
            self.stats.bad_frames += 1
            self._dropped_since_good += 1
            if self.stats.bad_frames > self.max_bad_frames:
                raise LinkError(LinkFailure.CRC,
                                f"{self.stats.bad_frames} corrupted frames (CRC or "
                                f"framing errors), more than the {self.max_bad_frames} "
                                f"tolerated; last: {item}")
            return None
        if item.type == p.MessageType.EVENT and len(item.payload) == p.EVENT.size and \
                p.EVENT.unpack(item.payload)[1] == p.Event.RESET and not first:
            raise LinkError(LinkFailure.RESET,
                            "device reset (it sent EVENT RESET): configuration lost, "
                            "drives off")
        if self._is_duplicate(item, seq):
            self.stats.duplicate_replies += 1
            return None
        self._check_device_seq(item, first)
        if item.type == p.MessageType.EVENT:
            self._record_event(item)
            return None
        if item.type == p.MessageType.ERROR:
            code, rejected = p.ERROR.unpack(item.payload)
            name = p.ErrorCode(code).name if code in p.ErrorCode._value2member_map_ else code
            raise LinkError(LinkFailure.PROTOCOL,
                            f"device error {name} for frame type {rejected:#x}")
        if item.ack != seq:
            stale = p.seq_after(item.ack, seq) < 0
            raise LinkError(LinkFailure.STALE if stale else LinkFailure.PROTOCOL,
                            f"reply acknowledges seq {item.ack}, expected {seq} "
                            f"({'a stale reply' if stale else 'unexpected ack'})")
        if item.type != reply:
            raise LinkError(LinkFailure.PROTOCOL,
                            f"reply of type {item.type:#x}, expected {reply.name}")
        if p.check_length(item) != p.ErrorCode.OK:
            raise LinkError(LinkFailure.PROTOCOL,
                            f"{reply.name} payload of {len(item.payload)} bytes")
        return item

    def _is_duplicate(self, frame: p.Frame, seq: int) -> bool:
        """Whether ``frame`` is a second answer to a retransmitted request that was answered
        already (docs/protocol.md, late and duplicate replies): to be discarded.

        A TELEMETRY must be the identical frame again (same device ``seq``: the device
        resends it for a retransmission), and the device ``seq`` is left as it is. A
        command's reply (ACK, HELLO_REPLY) may carry the next device ``seq`` (the device
        carries a retransmitted command out again); it passes the sequence checks, which
        then advance the device ``seq``. Anything else acknowledging an older request is
        not explained by a retransmission and stays a fault."""
        if frame.type in (p.MessageType.EVENT, p.MessageType.ERROR) or frame.ack == seq:
            return False
        answered = self._answered.get(frame.ack)
        if answered is None or p.seq_after(frame.ack, seq) >= 0:
            return False
        reply_type, device_seq = answered
        if frame.type != reply_type:
            return False
        if reply_type == p.MessageType.TELEMETRY:
            return frame.seq == device_seq
        self._check_device_seq(frame, first=False)
        return True

    def _check_device_seq(self, frame: p.Frame, first: bool) -> None:
        previous = self.device_seq
        if previous is not None and not first:
            step = p.seq_after(frame.seq, previous)
            if step == 0:
                raise LinkError(LinkFailure.REPEATED,
                                f"device repeated sequence number {frame.seq}")
            if step < 0:
                raise LinkError(LinkFailure.STALE,
                                f"device sequence number went back from {previous} "
                                f"to {frame.seq}")
            if step > 1 + self._dropped_since_good:
                raise LinkError(LinkFailure.GAP,
                                f"sequence gap: device seq {previous} -> {frame.seq}, "
                                f"{step - 1} frame(s) missing, {self._dropped_since_good} "
                                "corrupted frame(s) seen")
        self.device_seq = frame.seq
        self._dropped_since_good = 0

    def _record_event(self, frame: p.Frame) -> None:
        t, code, gimbal, value = p.EVENT.unpack(frame.payload)
        name = p.Event(code).name if code in p.Event._value2member_map_ else str(code)
        where = {0: " inner", 1: " outer"}.get(gimbal, "")
        self.stats.events.append((t, f"{name}{where} at device time {t / 1e6:.3f} s"
                                     + (f", value {value:.6g}" if value else "")))
