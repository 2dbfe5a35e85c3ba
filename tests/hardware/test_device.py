"""The virtual gimbal (hardware/device.py) driven in-process by the PC's protocol client
(hardware/link.py's GimbalLink over a ``virtual://`` port on a fake clock,
hardware/virtual_port.py), its settings (hardware/device_config.py), and the emulator
process (hardware/emulator.py, ``gimbal emulate``) end to end over a pseudo-terminal and
over TCP, with the same client."""

from __future__ import annotations

import contextlib
import math
import os
import random
import select
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cli import emulate as cli_emulate
from hardware import protocol as p
from hardware.device import VirtualGimbal
from hardware.device_config import (
    DeviceConfig,
    DeviceConfigError,
    GimbalConfig,
    load_device_config,
)
from hardware.faults import GARBAGE, FaultKind, FaultPlan
from hardware.link import GimbalLink, LinkError, LinkFailure
from hardware.virtual_port import FakeClock, register, unregister
from models import load_builtin, make_plant
from models.sensors import AlphaBetaFilter, sensors_of

ROOT = Path(__file__).resolve().parents[2]
MT = p.MessageType
INNER_MID = 0.5 * (4.805 + 5.135)
OUTER_MID = 0.5 * (1.855 + 2.08)
WIDE = (-100.0, 100.0)  # soft limits that never act


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def configuration(period_us=10_000, watchdog_us=0, voltage_limit=24.0, inner=WIDE,
                  outer=WIDE) -> p.Configuration:
    return p.Configuration(period_us, watchdog_us, voltage_limit, *inner, *outer)


def frames_of(data: bytes) -> list[p.Frame]:
    """The frames in one chunk of wire bytes (corrupted candidates left out)."""
    return [f for f in p.FrameDecoder().feed(data) if isinstance(f, p.Frame)]


#: the PCs of the running test, closed after it
_OPEN: list[PC] = []


@pytest.fixture(autouse=True)
def _close_pcs():
    yield
    while _OPEN:
        _OPEN.pop().close()


class PC:
    """The PC side in-process: the one protocol client, :class:`GimbalLink`, over a
    ``virtual://`` port to ``device`` on a fake clock (set with ``now``), and what the
    device sent as a serial monitor sees it (:attr:`frames`, :attr:`events`,
    :attr:`errors`).

    :meth:`raw` is a minimal raw writer beside the link, for the frames a protocol client
    never sends (another protocol version, unknown types, wrong lengths, bytes that are no
    frame, a retransmission with another payload, a restarted PC's sequence numbers) and
    for device answers that the link judges (a stale acknowledgement, a repeated sequence
    number, a reset): those tests look at the bytes the device sends, not at the link's
    verdict (tests/hardware/test_hardware.py has the link's). After a raw exchange the link has not
    seen the device's frames; a HELLO (:meth:`hello`) lets it start over.
    """

    def __init__(self, device: VirtualGimbal, now: float = 0.0, hello: bool = True):
        self.device = device
        self.clock = FakeClock(now)
        self.url = register(device, self.clock)
        self.link = GimbalLink(self.url, clock=self.clock)
        self.link.open()
        _OPEN.append(self)
        self.port = self.link.serial
        self._decoder = p.FrameDecoder()
        self._seen = 0
        self._frames: list[p.Frame] = []
        self._errors: list[p.DecodeError] = []
        if hello:
            self.hello()

    def close(self) -> None:
        self.link.close()
        unregister(self.url)

    @property
    def seq(self) -> int:
        """The sequence number of the PC's last frame."""
        return self.link.seq

    def _at(self, now: float | None) -> None:
        if now is not None:
            self.clock.now = now

    # -- the wire, as a serial monitor sees it -----------------------------------------
    def _monitor(self) -> list[p.Frame]:
        """Decode what the device sent since the last look; the new frames."""
        data = bytes(self.port.from_device[self._seen:])
        self._seen += len(data)
        new = []
        for item in self._decoder.feed(data):
            if isinstance(item, p.DecodeError):
                self._errors.append(item)
            else:
                new.append(item)
        self._frames += new
        return new

    @property
    def frames(self) -> list[p.Frame]:
        """Every frame the device sent."""
        self._monitor()
        return self._frames

    @property
    def events(self) -> list[p.Frame]:
        """The EVENT frames the device sent."""
        return [f for f in self.frames if f.type == MT.EVENT]

    @property
    def errors(self) -> list[p.DecodeError]:
        """The corrupted candidates the device sent."""
        self._monitor()
        return self._errors

    def event_codes(self) -> list[p.Event]:
        return [p.Event(p.EVENT.unpack(e.payload)[1]) for e in self.events]

    def reply(self) -> p.Frame:
        """The device's last frame that is not an EVENT."""
        return [f for f in self.frames if f.type != MT.EVENT][-1]

    def mark(self) -> int:
        """Where the record of the device's bytes is now (for :meth:`since`)."""
        return len(self.port.from_device)

    def since(self, mark: int) -> bytes:
        """The bytes the device sent since ``mark``."""
        return bytes(self.port.from_device[mark:])

    def advance(self, now: float) -> list[p.Frame]:
        """Move the clock to ``now`` (s) and let the port run the device's timers; the
        frames it sent meanwhile (they wait in the port for the link)."""
        self.clock.now = now
        assert self.port.in_waiting >= 0  # the port runs the device's timers
        return self._monitor()

    # -- the link ------------------------------------------------------------------------
    def hello(self) -> p.Frame:
        """HELLO through the link; the HELLO_REPLY."""
        self.link.handshake()
        return self.reply()

    def ack(self, type_: int, config: p.Configuration | None = None,
            now: float | None = None) -> tuple[p.ErrorCode, int]:
        """A command through the link; its ACK's result and status (a refusal, which the
        link raises as a protocol error, is returned too)."""
        self._at(now)
        commands = {MT.CONFIGURE: lambda: self.link.configure(config),
                    MT.ENABLE: self.link.enable, MT.DISABLE: self.link.disable,
                    MT.ESTOP: self.link.estop, MT.CLEAR_FAULT: self.link.clear_fault}
        try:
            commands[type_]()
        except LinkError as exc:
            if exc.reason is not LinkFailure.PROTOCOL:
                raise
        reply = self.reply()
        assert reply.type == MT.ACK and reply.ack == self.seq, reply
        acked, result, status = p.ACK.unpack(reply.payload)
        assert acked == type_
        return p.ErrorCode(result), status

    def _telemetry(self, request) -> p.Telemetry:
        """The TELEMETRY answering ``request()``, also when the link raises on the status
        it reports (a fault, the drives off, not configured)."""
        try:
            request()
        except LinkError as exc:
            if exc.reason not in (LinkFailure.FAULT, LinkFailure.DISABLED, LinkFailure.RESET):
                raise
        reply = self.reply()
        assert reply.type == MT.TELEMETRY and reply.ack == self.seq, reply
        return p.Telemetry.unpack(reply.payload)

    def setpoint(self, inner: float, outer: float, now: float | None = None) -> p.Telemetry:
        self._at(now)
        return self._telemetry(lambda: self.link.exchange(inner, outer))

    def sample(self, now: float | None = None) -> p.Telemetry:
        self._at(now)
        return self._telemetry(self.link.sample)

    # -- the raw writer ----------------------------------------------------------------------
    def write(self, data: bytes, now: float | None = None) -> bytes:
        """Put ``data`` on the wire past the link; the bytes the device answered (taken
        from the port, so the link does not see them)."""
        self._at(now)
        self.port.write(data)
        return self.port.read(self.port.in_waiting)

    def raw(self, type_: int, payload: bytes = b"", seq: int | None = None,
            now: float | None = None) -> bytes:
        """Send one frame past the link (the link's next seq unless given)."""
        if seq is None:
            self.link.seq = seq = (self.link.seq + 1) & 0xFFFF
        return self.write(p.encode_frame(type_, seq, 0, payload), now)

    def raw_request(self, type_: int, payload: bytes = b"", seq: int | None = None,
                    now: float | None = None) -> p.Frame:
        """:meth:`raw`, and the single reply (events set aside)."""
        replies = [f for f in frames_of(self.raw(type_, payload, seq, now))
                   if f.type != MT.EVENT]
        assert len(replies) == 1, replies
        return replies[0]


def lockstep(**kwargs) -> DeviceConfig:
    return DeviceConfig(clock="lockstep", **kwargs)


def ready(config: DeviceConfig | None = None, now: float = 0.0, boot: float | None = None,
          **configure) -> PC:
    """A device powered on at ``boot`` (default ``now``), after HELLO, CONFIGURE and ENABLE
    at ``now``."""
    pc = PC(VirtualGimbal(config or lockstep(), now=now if boot is None else boot), now=now)
    assert pc.ack(MT.CONFIGURE, configuration(**configure))[0] == p.ErrorCode.OK
    assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.OK
    return pc


def reference(axis: str, voltages: list[float], period: float,
              position: float | None = None) -> list[tuple[int, float, int]]:
    """Counts, f32 rate and current counts after each step of a plant of our own."""
    params = load_builtin(axis)
    plant = make_plant(axis, "nonlinear", params)
    start = 0.5 * (plant.lower + plant.upper) if position is None else position
    plant.reset(start)
    encoder, sensor = sensors_of(params)
    rate_filter = AlphaBetaFilter(params.value("sensors.rate_filter_alpha"),
                                  params.value("sensors.rate_filter_beta"), period)
    rate_filter.reset(encoder.quantize(start))
    out = []
    for v in voltages:
        plant.step(v, period)
        counts = encoder.counts(plant.position)
        rate = rate_filter.update(encoder.position(counts))
        out.append((counts, f32(rate), sensor.counts(plant.current)))
    return out


def samples(t: p.Telemetry) -> tuple[tuple[int, float, int], tuple[int, float, int]]:
    return tuple((g.position_counts, g.rate, g.current_counts) for g in (t.inner, t.outer))


# -- boot and handshake --------------------------------------------------------------------

def test_boot_sends_reset_event_with_seq_zero_once():
    pc = PC(VirtualGimbal(lockstep(), now=5.0), now=5.0, hello=False)
    frames = pc.advance(5.0)
    assert [(f.type, f.seq) for f in frames] == [(MT.EVENT, 0)]
    t_us, code, gimbal, value = p.EVENT.unpack(frames[0].payload)
    assert (t_us, code, gimbal, value) == (0, p.Event.RESET, 0xFF, 0.0)
    assert pc.advance(6.0) == []


def test_hello_reply_echoes_the_nonce_and_describes_the_device():
    config = lockstep(firmware_version=3, device_id=0xC0FFEE)
    pc = PC(VirtualGimbal(config), hello=False)
    pc.advance(0.0)
    reply = pc.hello()
    assert reply.type == MT.HELLO_REPLY and reply.ack == pc.seq and reply.seq == 1
    (hello,) = frames_of(bytes(pc.port.to_device))
    sent_version, sent_nonce = p.HELLO.unpack(hello.payload)
    version, nonce, firmware, counts, lsb, device_id = p.HELLO_REPLY.unpack(reply.payload)
    encoder, sensor = sensors_of(load_builtin("inner"))
    assert (version, nonce, firmware, device_id) == (sent_version, sent_nonce, 3, 0xC0FFEE)
    assert counts == encoder.counts_per_rev == 131072 == pc.link.info.counts_per_rev
    assert lsb == f32(sensor.lsb) == pc.link.info.amps_per_count


def test_hello_with_another_version_gets_error_version():
    pc = PC(VirtualGimbal(lockstep()), hello=False)
    reply = pc.raw_request(MT.HELLO, p.HELLO.pack(2, 1))  # a version GimbalLink never sends
    assert reply.type == MT.ERROR and reply.ack == pc.seq
    assert p.ERROR.unpack(reply.payload) == (p.ErrorCode.VERSION, MT.HELLO)


def test_device_seq_counts_every_frame_sent_and_replies_ack_the_request():
    pc = ready()
    seqs = [0]  # the boot event
    for _ in range(3):
        pc.setpoint(0.0, 0.0)
        reply = pc.reply()
        assert reply.ack == pc.seq
        seqs.append(reply.seq)
    assert seqs == [0, 4, 5, 6]  # HELLO_REPLY 1, ACK 2, ACK 3 in between


# -- configure / enable / disable ------------------------------------------------------------

def test_enable_needs_configure_and_acks_report_the_status():
    pc = PC(VirtualGimbal(lockstep()))
    assert pc.ack(MT.ENABLE) == (p.ErrorCode.NOT_CONFIGURED, 0)
    result, status = pc.ack(MT.CONFIGURE, configuration())
    assert (result, status) == (p.ErrorCode.OK, p.Status.CONFIGURED)
    assert pc.ack(MT.ENABLE) == (p.ErrorCode.OK, p.Status.CONFIGURED | p.Status.ENABLED)
    assert pc.ack(MT.DISABLE) == (p.ErrorCode.OK, p.Status.CONFIGURED)
    assert pc.ack(MT.DISABLE) == (p.ErrorCode.OK, p.Status.CONFIGURED)  # always succeeds


def test_configure_is_refused_while_enabled():
    pc = ready()
    result, status = pc.ack(MT.CONFIGURE, configuration(period_us=5000))
    assert result == p.ErrorCode.BAD_VALUE
    assert status == p.Status.CONFIGURED | p.Status.ENABLED
    assert pc.device.period_us == 10_000


@pytest.mark.parametrize("values", [
    {"period_us": 0}, {"period_us": 50}, {"voltage_limit": 30.0},
    {"voltage_limit": -1.0}, {"voltage_limit": math.nan},
    {"inner": (5.0, 4.9)}, {"outer": (1.9, math.inf)},
])
def test_configure_with_bad_values_is_refused_and_changes_nothing(values):
    pc = PC(VirtualGimbal(lockstep()))
    assert pc.ack(MT.CONFIGURE, configuration(**values)) == (p.ErrorCode.BAD_VALUE, 0)
    assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.NOT_CONFIGURED


def test_setpoint_is_ignored_while_disabled():
    pc = PC(VirtualGimbal(lockstep()))
    t = pc.setpoint(3.0, -3.0)
    assert (t.inner.applied_voltage, t.outer.applied_voltage) == (0.0, 0.0)
    assert t.status == 0
    assert samples(t) == (reference("inner", [0.0], 0.01)[0], reference("outer", [0.0], 0.01)[0])


# -- set-points and telemetry ---------------------------------------------------------------

def test_lockstep_telemetry_equals_stepping_the_plants_ourselves():
    inner_v = [0.5, 1.0, 2.0, 2.0, -0.3, 0.0, -1.5, 3.0]
    outer_v = [-0.4, 0.8, 0.8, 1.6, 0.0, -2.5, -2.5, 1.0]
    pc = ready()
    telemetry = [pc.setpoint(a, b) for a, b in zip(inner_v, outer_v, strict=True)]
    ref = list(zip(reference("inner", inner_v, 0.01), reference("outer", outer_v, 0.01),
                   strict=True))
    assert [samples(t) for t in telemetry] == ref
    assert [t.device_time_us for t in telemetry] == [10_000 * (k + 1) for k in range(8)]
    assert [t.inner.applied_voltage for t in telemetry] == [f32(v) for v in inner_v]
    assert [t.outer.applied_voltage for t in telemetry] == [f32(v) for v in outer_v]
    assert {t.status for t in telemetry} == {p.Status.CONFIGURED | p.Status.ENABLED}
    assert pc.device.ticks == 8
    for axis, g in pc.device.gimbals.items():
        encoder = sensors_of(load_builtin(axis))[0]
        assert getattr(telemetry[-1], axis).position_counts == encoder.counts(g.plant.position)


def test_setpoints_are_clamped_to_the_configured_voltage_limit():
    pc = ready(voltage_limit=1.5)
    t = pc.setpoint(4.0, -9.0)
    assert (t.inner.applied_voltage, t.outer.applied_voltage) == (1.5, -1.5)
    assert samples(t) == (reference("inner", [1.5], 0.01)[0], reference("outer", [-1.5], 0.01)[0])


def test_non_finite_setpoint_is_applied_as_zero():
    pc = ready()
    t = pc.setpoint(math.nan, math.inf)
    assert (t.inner.applied_voltage, t.outer.applied_voltage) == (0.0, 0.0)


def test_retransmission_resends_the_same_bytes_without_stepping():
    pc = ready()  # raw frames: a retransmission with another payload is no link's
    first = pc.raw(MT.SETPOINT, p.SETPOINT.pack(1.0, 1.0))
    ticks, sent = pc.device.ticks, pc.device.frames_sent
    again = pc.raw(MT.SETPOINT, p.SETPOINT.pack(5.0, 5.0), seq=pc.seq)  # same seq
    assert again == first
    assert (pc.device.ticks, pc.device.frames_sent) == (ticks, sent)
    assert pc.device.retransmissions == 1
    nxt = frames_of(pc.raw(MT.SETPOINT, p.SETPOINT.pack(1.0, 1.0)))
    assert nxt[0].seq == frames_of(first)[0].seq + 1
    assert pc.device.ticks == ticks + 1


def test_hello_resets_the_view_of_the_pc_seq():
    pc = ready()
    pc.setpoint(0.0, 0.0)
    seq = pc.seq
    pc.hello()
    ticks = pc.device.ticks
    reply = pc.raw_request(MT.SETPOINT, p.SETPOINT.pack(0.0, 0.0), seq=seq)  # PC restarted
    assert reply.type == MT.TELEMETRY and pc.device.ticks == ticks + 1


# -- protections -------------------------------------------------------------------------

def test_watchdog_trips_on_wall_time_without_setpoints():
    pc = ready(watchdog_us=100_000)
    pc.setpoint(0.5, 0.5, now=0.05)
    assert pc.advance(0.1499) == []
    assert pc.device.next_deadline() == pytest.approx(0.15)
    events = pc.advance(0.1501)
    assert [p.EVENT.unpack(e.payload)[1] for e in events] == [p.Event.WATCHDOG]
    t = pc.setpoint(0.5, 0.5, now=0.2)
    assert t.fault == p.Fault.WATCHDOG
    assert t.status == p.Status.CONFIGURED | p.Status.FAULT | p.Status.WATCHDOG
    assert t.inner.applied_voltage == 0.0
    assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.FAULT_LATCHED
    assert pc.ack(MT.CLEAR_FAULT) == (p.ErrorCode.OK, p.Status.CONFIGURED)
    assert pc.event_codes()[-1] == p.Event.FAULT_CLEARED
    assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.OK


def test_setpoints_keep_the_watchdog_quiet_and_zero_turns_it_off():
    pc = ready(watchdog_us=100_000)
    for k in range(1, 20):
        assert pc.setpoint(0.0, 0.0, now=0.09 * k).status & p.Status.ENABLED
    quiet = ready(watchdog_us=0)
    assert quiet.advance(1e6) == []
    assert quiet.device.enabled


def big_sensor_config(tmp_path: Path, **kwargs) -> DeviceConfig:
    """Both gimbals with a 30 A current sensor, so that over-current stays out of the way."""
    gimbals = {}
    for axis in ("inner", "outer"):
        path = tmp_path / f"{axis}.toml"
        params = load_builtin(axis).with_values({"drive.current_sensor_limit": 30.0}, "test")
        path.write_text(params.to_toml(), encoding="utf-8")
        gimbals[axis] = GimbalConfig(parameter_file=path, **kwargs.pop(axis, {}))
    return lockstep(**gimbals, **kwargs)


def test_limit_switch_cuts_the_drives_and_stays_latched_while_pressed(tmp_path):
    pc = ready(big_sensor_config(tmp_path))
    g = pc.device.gimbals["inner"]
    for _ in range(50):
        t = pc.setpoint(24.0, 0.0)
        if t.fault:
            break
    assert t.fault == p.Fault.LIMIT_SWITCH
    assert g.plant.position > g.upper + g.margin
    assert t.status & p.Status.LIMIT_INNER and not t.status & p.Status.LIMIT_OUTER
    assert t.status & p.Status.FAULT and not t.status & p.Status.ENABLED
    limit = [e for e in pc.events if p.EVENT.unpack(e.payload)[1] == p.Event.LIMIT_SWITCH]
    assert len(limit) == 1
    _, _, gimbal, value = p.EVENT.unpack(limit[0].payload)
    assert gimbal == 0 and value == pytest.approx(g.plant.position, abs=1e-4)
    # still pressed: stays latched
    result, status = pc.ack(MT.CLEAR_FAULT)
    assert result == p.ErrorCode.FAULT_LATCHED and status & p.Status.LIMIT_INNER
    assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.FAULT_LATCHED
    # drives off: the end stop pushes the gimbal back off the switch
    for _ in range(100):
        t = pc.setpoint(24.0, 0.0)
        assert t.inner.applied_voltage == 0.0
        if not t.status & p.Status.LIMIT_INNER:
            break
    assert not t.status & p.Status.LIMIT_INNER
    assert pc.ack(MT.CLEAR_FAULT)[0] == p.ErrorCode.OK
    assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.OK


def test_over_current_for_longer_than_one_period_trips():
    pc = ready()
    sensor = pc.device.gimbals["inner"].sensor
    first = pc.setpoint(24.0, 0.0)
    assert sensor.saturated(pc.device.gimbals["inner"].plant.current)
    assert first.fault == 0 and abs(first.inner.current_counts) == sensor.max_counts
    second = pc.setpoint(24.0, 0.0)
    assert second.fault == p.Fault.OVERCURRENT
    assert second.status & p.Status.OVERCURRENT and not second.status & p.Status.ENABLED
    assert pc.event_codes()[-1] == p.Event.OVERCURRENT
    _, _, gimbal, value = p.EVENT.unpack(pc.events[-1].payload)
    assert gimbal == 0 and value == pytest.approx(sensor.max_counts * sensor.lsb)


def test_soft_limit_zeroes_only_the_voltage_that_drives_further_out():
    pc = ready(inner=(4.0, INNER_MID - 0.01), outer=(OUTER_MID + 0.01, 3.0))
    t = pc.setpoint(1.0, -1.0)  # both beyond, both driving further out
    assert (t.inner.applied_voltage, t.outer.applied_voltage) == (0.0, 0.0)
    t = pc.setpoint(-1.0, 1.0)  # back towards the travel: applied
    assert (t.inner.applied_voltage, t.outer.applied_voltage) == (-1.0, 1.0)


def test_estop_latches_until_clear_fault():
    pc = ready()
    result, status = pc.ack(MT.ESTOP)
    assert result == p.ErrorCode.OK
    assert status == p.Status.CONFIGURED | p.Status.FAULT | p.Status.ESTOP
    assert pc.event_codes()[-1] == p.Event.ESTOP
    t = pc.setpoint(2.0, 2.0)
    assert t.fault == p.Fault.ESTOP and t.inner.applied_voltage == 0.0
    assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.FAULT_LATCHED
    assert pc.ack(MT.CLEAR_FAULT) == (p.ErrorCode.OK, p.Status.CONFIGURED)
    assert pc.event_codes()[-1] == p.Event.FAULT_CLEARED
    assert pc.setpoint(2.0, 2.0).inner.applied_voltage == 0.0  # drives off until ENABLE
    assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.OK
    assert pc.setpoint(2.0, 2.0).inner.applied_voltage == 2.0


def test_events_carry_the_last_pc_seq_and_are_counted_in_telemetry():
    pc = ready()
    pc.ack(MT.ESTOP)
    assert pc.events[-1].ack == pc.seq
    assert pc.setpoint(0.0, 0.0).events == 2  # RESET, ESTOP


# -- errors -------------------------------------------------------------------------------

@pytest.mark.parametrize(("type_", "payload", "code"), [
    (0x7F, b"", p.ErrorCode.UNKNOWN_TYPE),
    (MT.TELEMETRY, bytes(36), p.ErrorCode.UNKNOWN_TYPE),  # a device message sent to it
    (MT.ENABLE, b"\x01", p.ErrorCode.BAD_LENGTH),
    (MT.SETPOINT, bytes(8), p.ErrorCode.BAD_LENGTH),
    (MT.CONFIGURE, bytes(29), p.ErrorCode.BAD_LENGTH),
])
def test_error_for_unknown_type_and_bad_length(type_, payload, code):
    pc = ready()
    reply = pc.raw_request(type_, payload)  # frames GimbalLink never sends
    assert reply.type == MT.ERROR and reply.ack == pc.seq
    assert p.ERROR.unpack(reply.payload) == (code, type_)
    assert pc.device.enabled  # nothing else happened


def test_bad_frames_are_counted_and_the_stream_resynchronises():
    pc = ready()
    received = pc.device.frames_received
    assert pc.write(b"\x00\x12\x34\x00\x05\x01\x00") == b""  # no frames: raw bytes
    assert pc.device.bad_frames == 2
    assert pc.setpoint(0.0, 0.0).status & p.Status.ENABLED
    assert pc.device.frames_received == received + 1


# -- fault injection -----------------------------------------------------------------------

def faulty(kind: FaultKind | None = None, *exchanges: int, reset_at: int = 0) -> PC:
    """A ready device with fault ``kind`` planned for ``exchanges`` (and a reset)."""
    plan = {} if kind is None else {kind: exchanges}
    return ready(lockstep(faults=FaultPlan(plan, reset_at=reset_at)))


def test_fault_garbage_before_the_reply():
    pc = faulty(FaultKind.GARBAGE_BEFORE, 2)
    assert pc.setpoint(0.0, 0.0).status & p.Status.ENABLED
    mark = pc.mark()
    assert pc.setpoint(0.0, 0.0).status & p.Status.ENABLED  # the link reads past it
    raw = pc.since(mark)
    assert raw.startswith(GARBAGE) and 0 in GARBAGE
    frames = frames_of(raw)
    assert [f.type for f in frames] == [MT.TELEMETRY] and frames[0].ack == pc.seq
    assert len(pc.errors) == 2 == pc.link.stats.bad_frames


def wire_frames(data: bytes) -> list[bytes]:
    """The candidate frames of a chunk of wire bytes (between 0x00 delimiters)."""
    return [b"\x00" + c + b"\x00" for c in data.split(b"\x00") if c]


def test_fault_flip_bit_then_the_retransmission_is_clean():
    pc = faulty(FaultKind.FLIP_BIT, 1)
    mark = pc.mark()
    t = pc.setpoint(0.0, 0.0)  # the link times out (on the fake clock) and retransmits
    assert t.status & p.Status.ENABLED
    assert (pc.link.stats.retransmissions, pc.device.retransmissions) == (1, 1)
    bad, good = wire_frames(pc.since(mark))
    assert frames_of(bad) == [] and [e.reason for e in pc.errors] == ["crc"]
    frames = frames_of(good)
    assert [f.type for f in frames] == [MT.TELEMETRY] and frames[0].ack == pc.seq
    diff = [a ^ b for a, b in zip(p.cobs_decode(bad[1:-1]), p.cobs_decode(good[1:-1]),
                                  strict=True)]
    assert sorted(diff)[-1] == 1 and sum(1 for d in diff if d) == 1


def test_fault_truncate_sends_half_a_frame():
    pc = faulty(FaultKind.TRUNCATE, 1)
    mark = pc.mark()
    assert pc.setpoint(0.0, 0.0).status & p.Status.ENABLED  # after a retransmission
    short, full = wire_frames(pc.since(mark))
    assert frames_of(short) == [] and len(pc.errors) == 1
    assert short == full[:len(full) // 2] + b"\x00"
    assert frames_of(full)[0].type == MT.TELEMETRY


def test_fault_drop_ignores_the_exchange_and_its_retransmission():
    pc = faulty(FaultKind.DROP, 1)
    ticks, mark = pc.device.ticks, pc.mark()
    with pytest.raises(LinkError) as info:
        pc.link.exchange(1.0, 1.0)
    assert info.value.reason is LinkFailure.TIMEOUT
    assert pc.since(mark) == b""
    assert pc.device.retransmissions == pc.link.retries == 1
    assert pc.device.ticks == ticks
    assert pc.setpoint(1.0, 1.0).device_time_us == 10_000


# a reset, a repeated device seq and a stale acknowledgement are the link's to judge
# (tests/hardware/test_hardware.py): here the raw writer shows the bytes the device sends

def test_fault_reset_reboots_before_the_exchange():
    pc = faulty(reset_at=2)
    pc.setpoint(1.0, 1.0)
    frames = frames_of(pc.raw(MT.SETPOINT, p.SETPOINT.pack(1, 1)))
    assert [(f.type, f.seq) for f in frames] == [(MT.EVENT, 0), (MT.TELEMETRY, 1)]
    assert p.EVENT.unpack(frames[0].payload)[1] == p.Event.RESET
    t = p.Telemetry.unpack(frames[1].payload)
    assert t.status == 0 and t.events == 1 and t.inner.applied_voltage == 0.0
    assert t.device_time_us == 10_000  # the clock restarted, then one step
    pc.hello()  # the PC starts over
    assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.NOT_CONFIGURED


def test_fault_repeat_seq_reuses_the_previous_device_seq():
    pc = faulty(FaultKind.REPEAT_SEQ, 2)
    one = pc.raw_request(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    two = pc.raw_request(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    three = pc.raw_request(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    assert (one.seq, two.seq, three.seq) == (one.seq, one.seq, one.seq + 1)


def test_fault_stale_ack_answers_the_previous_request():
    pc = faulty(FaultKind.STALE_ACK, 2)
    pc.setpoint(0.0, 0.0)
    previous = pc.seq
    two = pc.raw_request(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    assert two.type == MT.TELEMETRY and two.ack == previous != pc.seq


# -- realtime clock ------------------------------------------------------------------------

class RealtimeReference:
    """A plant, encoder, current sensor and rate filter of our own, driven as the realtime
    device drives its gimbal: the plant stepped between the moments the sensors are read,
    the rate filter fed on the control ticks only (models.sensors.AlphaBetaFilter)."""

    def __init__(self, axis: str, period: float = 0.01):
        params = load_builtin(axis)
        self.plant = make_plant(axis, "nonlinear", params)
        start = 0.5 * (self.plant.lower + self.plant.upper)
        self.plant.reset(start)
        self.encoder, self.sensor = sensors_of(params)
        self.filter = AlphaBetaFilter(params.value("sensors.rate_filter_alpha"),
                                      params.value("sensors.rate_filter_beta"), period)
        self.filter.reset(self.encoder.quantize(start))
        self.rate = 0.0

    def run(self, voltage: float, duration: float, tick: bool) -> tuple[int, float, int]:
        """Step ``duration`` (s) at ``voltage`` (V), then read the sensors (and on a ``tick``
        run the filter); counts, f32 rate and current counts."""
        if duration > 0.0:
            self.plant.step(voltage, duration)
        if tick:
            self.rate = self.filter.update(self.encoder.quantize(self.plant.position))
        return (self.encoder.counts(self.plant.position), f32(self.rate),
                self.sensor.counts(self.plant.current))


def reference_segments(axis: str, segments: list[tuple[float, float, bool]]
                       ) -> tuple[int, float, int]:
    """Counts, f32 rate and current counts after (voltage, duration, tick) segments, each
    ending where the realtime device reads its sensors (a tick, or a request's arrival)."""
    reference = RealtimeReference(axis)
    for voltage, duration, tick in segments:
        out = reference.run(voltage, duration, tick)
    return out


def test_realtime_setpoint_samples_at_its_arrival_and_the_tick_keeps_its_schedule():
    """A set-point integrates the plants to its arrival, samples there and applies the new
    voltage from then on; the control tick (rate filter, protections) stays on its fixed
    schedule every period since boot, whatever the set-points do."""
    t0 = 1000.0
    pc = ready(DeviceConfig(clock="realtime", period=0.01), now=t0, boot=t0)
    device = pc.device
    t = pc.setpoint(1.0, -1.0, now=t0 + 0.005)
    assert t.device_time_us == 5_000
    ticks = device.ticks
    assert device.next_deadline() == pytest.approx(t0 + 0.01)
    pc.advance(t0 + 0.0099)
    assert device.ticks == ticks
    pc.advance(t0 + 0.0451)   # ticks at t0 + 0.01, 0.02, 0.03, 0.04
    assert device.ticks == ticks + 4 and device.sample_us == 40_000
    t = pc.setpoint(0.0, 0.0, now=t0 + 0.0475)
    assert t.device_time_us == 47_500
    segments = [(0.0, 0.005, False), (1.0, 0.005, True), (1.0, 0.01, True), (1.0, 0.01, True),
                (1.0, 0.01, True), (1.0, 0.0075, False)]
    assert samples(t)[0] == reference_segments("inner", segments)
    assert samples(t)[1] == reference_segments("outer", [(-v, d, k) for v, d, k in segments])


def test_realtime_new_period_keeps_the_schedule_on_the_last_tick():
    t0 = 0.0
    pc = ready(DeviceConfig(clock="realtime", period=0.01), now=t0)
    pc.setpoint(0.5, 0.5, now=t0 + 0.001)   # the ticks stay at t0 + 0.01, 0.02, ...
    pc.advance(t0 + 0.0265)
    assert pc.device.sample_us == 20_000
    assert pc.ack(MT.DISABLE)[0] == p.ErrorCode.OK
    assert pc.ack(MT.CONFIGURE, configuration(period_us=20_000))[0] == p.ErrorCode.OK
    assert pc.device.next_deadline() == pytest.approx(t0 + 0.04)


def rate_run(offsets: list[tuple[float, float]], voltage: float = 1.0):
    """The realtime device driven at ``voltage`` (V) on both gimbals with one SETPOINT per
    10 ms period at ``offset`` seconds into it and a SAMPLE ``lag`` seconds after it, for
    each (offset, lag) of ``offsets``; the inner gimbal's rate in every reply, its true rate
    then, and the rate of the reference filter fed on the ticks only."""
    period = 0.01
    pc = ready(DeviceConfig(clock="realtime", period=period), now=0.0)
    reference = RealtimeReference("inner", period)
    reported, true, expected = [], [], []
    last, applied, tick = 0.0, 0.0, period   # the reference's time, voltage, next tick
    for k, (offset, lag) in enumerate(offsets):
        for t, is_setpoint in ((k * period + offset, True), (k * period + offset + lag, False)):
            while tick <= t:
                reference.run(applied, tick - last, True)
                last, tick = tick, tick + period
            expected.append(reference.run(applied, t - last, False)[1])
            last = t
            reply = pc.setpoint(voltage, voltage, now=t) if is_setpoint else pc.sample(now=t)
            applied = voltage
            reported.append(reply.inner.rate)
            true.append(pc.device.gimbals["inner"].plant.rate)
    return reported, true, expected


def test_rate_filter_runs_on_the_fixed_tick_with_a_sample_just_after_the_setpoint():
    """The regression of issue 20: the alpha-beta filter fed at every SETPOINT and SAMPLE
    with the actual time between them diverged (to -4e20 rad/s) with a SAMPLE 0.2 ms after
    each SETPOINT. On the fixed tick it follows the gimbal to its end stop and settles
    there, and every reply carries the estimate of the tick-fed filter."""
    reported, true, expected = rate_run([(0.003, 0.0002)] * 150)
    assert max(map(abs, reported)) <= 1.2 * max(map(abs, true))
    assert reported == expected
    assert abs(true[-1]) < 1e-3 and abs(reported[-1]) < 1e-3   # at rest on the end stop


def test_rate_filter_runs_on_the_fixed_tick_at_random_request_times():
    rng = random.Random(20)
    offsets = [(rng.uniform(0.0, 0.0049), rng.uniform(0.0001, 0.0049)) for _ in range(150)]
    reported, true, expected = rate_run(offsets)
    assert max(map(abs, reported)) <= 1.2 * max(map(abs, true))
    assert reported == expected
    assert abs(reported[-1]) < 1e-3


def test_realtime_skips_ticks_when_far_behind_and_stays_on_the_schedule():
    device = VirtualGimbal(DeviceConfig(clock="realtime"), now=0.0)
    device.advance(10.0055)  # e.g. the process was suspended for 10 s
    assert device.ticks < 10
    assert any("overrun" in text for _, text in device.log)
    assert device.sample_us == 10_000_000
    assert device.next_deadline() == pytest.approx(10.01)


def test_limit_switch_pressed_at_power_on_latches():
    config = lockstep(inner=GimbalConfig(initial_position=5.135 + 0.008))
    pc = PC(VirtualGimbal(config), hello=False)
    pc.advance(0.0)
    assert pc.event_codes() == [p.Event.RESET, p.Event.LIMIT_SWITCH]
    pc.hello()
    pc.ack(MT.CONFIGURE, configuration())
    assert pc.ack(MT.ENABLE) == (p.ErrorCode.FAULT_LATCHED, p.Status.CONFIGURED | p.Status.FAULT
                                 | p.Status.LIMIT_INNER)


def test_lockstep_advance_steps_nothing():
    pc = ready()
    assert pc.advance(100.0) == [] and pc.device.ticks == 0
    assert pc.device.next_deadline() is None


# -- settings ------------------------------------------------------------------------------

def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "device.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_settings_file_with_every_key(tmp_path):
    (tmp_path / "params").mkdir()
    inner = tmp_path / "params" / "inner.toml"
    inner.write_text(load_builtin("inner").to_toml(), encoding="utf-8")
    path = write(tmp_path, """
[device]
clock = "lockstep"
period = 0.002
watchdog = 0
firmware_version = 7
device_id = 42
[gimbals.inner]
parameter_file = "params/inner.toml"
initial_position = 4.97
effects = {}
[gimbals.outer]
parameter_file = ""
[faults]
garbage_before = [1, 3]
flip_bit = [2]
truncate = []
drop = [4]
reset_at = 9
repeat_seq = [5]
stale_ack = [6]
""")
    c = load_device_config(path)
    assert (c.clock, c.period_us, c.watchdog_us, c.firmware_version, c.device_id) == \
        ("lockstep", 2000, 0, 7, 42)
    assert c.inner.parameter_file == tmp_path / "params" / "inner.toml"
    assert c.inner.initial_position == 4.97 and c.outer.parameter_file is None
    assert c.faults.of(FaultKind.GARBAGE_BEFORE) == (1, 3) and c.faults.reset_at == 9
    assert c.faults.at(FaultKind.DROP, 4) and not c.faults.at(FaultKind.DROP, 3)
    assert c.faults.of(FaultKind.TRUNCATE) == ()
    device = VirtualGimbal(c)
    assert device.gimbals["inner"].plant.position == 4.97
    assert device.gimbals["outer"].plant.position == OUTER_MID
    assert device.period_us == 2000


def test_empty_settings_file_gives_the_defaults(tmp_path):
    assert load_device_config(write(tmp_path, "")) == DeviceConfig(
        origin=str(tmp_path / "device.toml"))


@pytest.mark.parametrize(("text", "key"), [
    ("[device]\nperod = 0.01", "device.perod"),
    ("[devise]", "devise"),
    ("[device]\nclock = \"fast\"", "device.clock"),
    ("[device]\nperiod = 0", "device.period"),
    ("[device]\nperiod = \"10 ms\"", "device.period"),
    ("[device]\nwatchdog = -1", "device.watchdog"),
    ("[device]\nfirmware_version = 70000", "device.firmware_version"),
    ("[device]\ndevice_id = 1.5", "device.device_id"),
    ("[gimbals.middle]", "gimbals.middle"),
    ("[gimbals.inner]\ncolour = 1", "gimbals.inner.colour"),
    ("[gimbals.inner]\ninitial_position = 1.0", "gimbals.inner.initial_position"),
    ("[gimbals.inner]\nparameter_file = \"missing.toml\"", "gimbals.inner.parameter_file"),
    ("[gimbals.inner]\nparameter_file = 3", "gimbals.inner.parameter_file"),
    ("[gimbals.outer]\neffects = { friction = 1 }", "gimbals.outer.effects"),
    ("[gimbals.inner]\ncurrent_noise = -0.1", "gimbals.inner.current_noise"),
    ("[gimbals.outer]\nposition_noise = \"1 mrad\"", "gimbals.outer.position_noise"),
    ("[device]\nseed = -1", "device.seed"),
    ("[faults]\ndrop = [0]", "faults.drop"),
    ("[faults]\nflip_bit = 3", "faults.flip_bit"),
    ("[faults]\nreset_at = -2", "faults.reset_at"),
    ("[faults]\nexplode = [1]", "faults.explode"),
])
def test_bad_settings_name_the_file_and_the_key(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(DeviceConfigError) as info:
        load_device_config(path)
    assert str(path) in str(info.value) and f"'{key}'" in str(info.value)


def test_every_mistake_of_a_settings_file_is_reported_at_once(tmp_path):
    path = write(tmp_path, """
[device]
clock = "fast"
perod = 0.01
[gimbals.inner]
parameter_file = "missing.toml"
[faults]
drop = [0]
""")
    with pytest.raises(DeviceConfigError) as info:
        load_device_config(path)
    problems = info.value.problems
    assert len(problems) == 4, problems
    for problem, key, expected in zip(problems, (
            "device.perod", "device.clock", "faults.drop", "gimbals.inner.parameter_file"),
            ("allowed in this table", "expected one of realtime, lockstep",
             "expected a list of exchange numbers >= 1", "missing.toml"), strict=True):
        assert problem.startswith(f"{path}: ") and f"'{key}'" in problem, problem
        assert expected in problem, problem
    assert str(info.value) == "\n".join(problems)


def test_a_setting_that_is_not_a_table_is_reported_with_the_others(tmp_path):
    path = write(tmp_path, 'gimbals = 3\n[device]\nseed = -1\n')
    with pytest.raises(DeviceConfigError) as info:
        load_device_config(path)
    assert [("'gimbals' must be a table" in p, "'device.seed'" in p)
            for p in info.value.problems] == [(True, False), (False, True)]


def test_parameter_file_of_the_wrong_axis_is_refused(tmp_path):
    outer = tmp_path / "outer.toml"
    outer.write_text(load_builtin("outer").to_toml(), encoding="utf-8")
    with pytest.raises(DeviceConfigError, match=r"gimbals\.inner\.parameter_file"):
        load_device_config(write(tmp_path, '[gimbals.inner]\nparameter_file = "outer.toml"'))


def test_bad_settings_file_is_a_user_error_exit_2(tmp_path, capsys):
    path = write(tmp_path, "[device]\nperiod = -1")
    assert cli_emulate.main(["--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "device.period" in err and "Traceback" not in err
    assert cli_emulate.main(["--listen", "pty", "--port", "5"]) == 2


def test_gimbal_cli_registers_emulate():
    from cli import main as cli_main

    assert "cli.emulate" in cli_main.SUBCOMMANDS
    args = cli_main.build_parser().parse_args(["emulate", "--clock", "lockstep"])
    assert args.clock == "lockstep" and args.listen is None  # run() takes pty for None


# -- the emulator process ------------------------------------------------------------------

STARTUP_TIMEOUT = 30.0  # s: interpreter, numpy and the plants
REPLY_TIMEOUT = 5.0
EXIT_TIMEOUT = 10.0


@contextlib.contextmanager
def emulator(tmp_path: Path, *args: str):
    """Start ``python -m cli.emulate ARGS``; yield (process, device URL, log path)."""
    log = tmp_path / "emulator.log"
    with open(log, "wb") as stderr:
        proc = subprocess.Popen([sys.executable, "-m", "cli.emulate", *args], cwd=ROOT,
                                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=stderr, bufsize=0)
    try:
        yield proc, first_line(proc, log), log
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=EXIT_TIMEOUT)
        proc.stdout.close()


def first_line(proc: subprocess.Popen, log: Path) -> str:
    deadline = time.monotonic() + STARTUP_TIMEOUT
    buffer = b""
    fd = proc.stdout.fileno()
    while b"\n" not in buffer:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise AssertionError(f"no device path within {STARTUP_TIMEOUT} s: "
                                 f"{log.read_text(errors='replace')}")
        readable, _, _ = select.select([fd], [], [], remaining)
        if readable:
            chunk = os.read(fd, 256)
            if not chunk:
                raise AssertionError(f"emulator ended: {log.read_text(errors='replace')}")
            buffer += chunk
    return buffer.split(b"\n", 1)[0].decode().strip()


def wait_for_log(log: Path, text: str, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while text not in log.read_text(errors="replace"):
        if time.monotonic() > deadline:
            raise AssertionError(f"{text!r} not in the log: {log.read_text(errors='replace')}")
        time.sleep(0.02)


def serial_link(url: str) -> GimbalLink:
    """GimbalLink, open on the emulator's port, with a patient timeout (a busy machine)."""
    link = GimbalLink(url, timeout=REPLY_TIMEOUT)
    link.open()
    return link


def telemetry(link: GimbalLink, inner: float, outer: float) -> p.Telemetry:
    """A set-point's TELEMETRY, also when it reports a fault or the drives off (which the
    link raises)."""
    try:
        return link.exchange(inner, outer)
    except LinkError as exc:
        if exc.reason not in (LinkFailure.FAULT, LinkFailure.DISABLED):
            raise
        return link.last_telemetry


def listen_args(listen: str) -> list[str]:
    return ["--listen", listen]


@pytest.mark.slow
@pytest.mark.parametrize("listen", ["pty", "tcp"])
def test_emulator_exchange_and_clean_exit_on_sigterm(tmp_path, listen):
    with emulator(tmp_path, *listen_args(listen)) as (proc, url, log):
        assert url.startswith("/dev/" if listen == "pty" else "socket://127.0.0.1:")
        link = serial_link(url)
        try:
            link.handshake()  # checks the echoed nonce
            assert link.configure(configuration(watchdog_us=2_000_000)) == p.Status.CONFIGURED
            link.enable()  # raises unless OK
            t = link.exchange(1.0, -1.0)
            assert t.status == p.Status.CONFIGURED | p.Status.ENABLED
            assert t.inner.applied_voltage == 1.0 and t.outer.applied_voltage == -1.0
        finally:
            link.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=EXIT_TIMEOUT) == 0
        assert "ENABLE OK" in log.read_text()


@pytest.mark.slow
def test_emulator_ends_cleanly_on_sigint(tmp_path):
    with emulator(tmp_path, "--clock", "lockstep") as (proc, _url, _log):
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=EXIT_TIMEOUT) == 0


@pytest.mark.slow
@pytest.mark.parametrize("listen", ["pty", "tcp"])
def test_emulator_survives_the_pc_closing_the_port(tmp_path, listen):
    with emulator(tmp_path, *listen_args(listen)) as (proc, url, log):
        first = serial_link(url)
        try:
            first.handshake()
            first.configure(configuration(watchdog_us=500_000))  # each raises unless OK
            first.enable()
            assert first.exchange(0.5, 0.5).status & p.Status.ENABLED
        finally:
            first.close()
        wait_for_log(log, "EVENT WATCHDOG")  # no PC: the watchdog turns the drives off
        second = serial_link(url)
        try:
            second.handshake()
            t = telemetry(second, 0.5, 0.5)
            assert t.fault == p.Fault.WATCHDOG and t.status & p.Status.CONFIGURED
            assert not t.status & p.Status.ENABLED
            second.clear_fault()
            second.enable()
        finally:
            second.close()
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=EXIT_TIMEOUT) == 0


def test_sample_in_lockstep_returns_the_current_sample_without_a_step():
    pc = ready(lockstep(), now=0.0)
    t1 = pc.setpoint(1.0, -1.0)
    ticks = pc.device.ticks
    t2 = pc.sample()
    assert pc.device.ticks == ticks
    assert samples(t2) == samples(t1) and t2.device_time_us == t1.device_time_us


def test_sample_in_realtime_integrates_to_its_arrival_and_does_not_feed_the_watchdog():
    pc = ready(DeviceConfig(clock="realtime", period=0.01), now=0.0, watchdog_us=20_000)
    pc.setpoint(1.0, 1.0, now=0.001)
    t = pc.sample(now=0.006)
    assert t.device_time_us == 6_000
    assert samples(t)[0] == reference_segments("inner", [(0.0, 0.001, False),
                                                         (1.0, 0.005, False)])
    pc.advance(0.0215)  # 20 ms after the set-point, not after the sample
    assert pc.device.status & p.Status.WATCHDOG
