"""The virtual gimbal (hardware/device.py) driven with protocol frames in-process, its
settings (hardware/device_config.py), and the emulator process (hardware/emulator.py,
``gimbal emulate``) end to end over a
pseudo-terminal and over TCP with pyserial."""

from __future__ import annotations

import contextlib
import math
import os
import select
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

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
from models import load_builtin, make_plant
from models.sensors import AlphaBetaFilter, sensors_of

ROOT = Path(__file__).resolve().parents[1]
MT = p.MessageType
INNER_MID = 0.5 * (4.805 + 5.135)
OUTER_MID = 0.5 * (1.855 + 2.08)
WIDE = (-100.0, 100.0)  # soft limits that never act


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def configuration(period_us=10_000, watchdog_us=0, voltage_limit=24.0, inner=WIDE,
                  outer=WIDE) -> bytes:
    return p.Configuration(period_us, watchdog_us, voltage_limit, *inner, *outer).pack()


class PC:
    """The PC side in-process: numbers its frames, decodes what the device sends."""

    def __init__(self, device: VirtualGimbal, seq: int = 100):
        self.device = device
        self.seq = seq
        self.decoder = p.FrameDecoder()
        self.events: list[p.Frame] = []
        self.errors: list[p.DecodeError] = []
        self.now = 0.0

    def send(self, type_: int, payload: bytes = b"", seq: int | None = None,
             now: float | None = None) -> bytes:
        """Send one frame (a new seq unless given); the raw bytes the device returns."""
        if seq is None:
            self.seq = (self.seq + 1) & 0xFFFF
            seq = self.seq
        if now is not None:
            self.now = now
        return self.device.receive(p.encode_frame(type_, seq, 0, payload), self.now)

    def decode(self, data: bytes) -> list[p.Frame]:
        """Frames in ``data``; events are also kept in :attr:`events`, errors in
        :attr:`errors`."""
        frames = []
        for item in self.decoder.feed(data):
            if isinstance(item, p.DecodeError):
                self.errors.append(item)
            else:
                frames.append(item)
                if item.type == MT.EVENT:
                    self.events.append(item)
        return frames

    def request(self, type_: int, payload: bytes = b"", seq: int | None = None,
                now: float | None = None) -> p.Frame:
        """Send one frame and return the single reply (events set aside)."""
        replies = [f for f in self.decode(self.send(type_, payload, seq, now))
                   if f.type != MT.EVENT]
        assert len(replies) == 1, replies
        return replies[0]

    def ack(self, type_: int, payload: bytes = b"", now: float | None = None):
        reply = self.request(type_, payload, now=now)
        assert reply.type == MT.ACK and reply.ack == self.seq
        acked, result, status = p.ACK.unpack(reply.payload)
        assert acked == type_
        return p.ErrorCode(result), status

    def setpoint(self, inner: float, outer: float, now: float | None = None) -> p.Telemetry:
        reply = self.request(MT.SETPOINT, p.SETPOINT.pack(inner, outer), now=now)
        assert reply.type == MT.TELEMETRY and reply.ack == self.seq
        return p.Telemetry.unpack(reply.payload)

    def event_codes(self) -> list[p.Event]:
        return [p.Event(p.EVENT.unpack(e.payload)[1]) for e in self.events]


def lockstep(**kwargs) -> DeviceConfig:
    return DeviceConfig(clock="lockstep", **kwargs)


def ready(config: DeviceConfig | None = None, now: float = 0.0, boot: float | None = None,
          **configure) -> PC:
    """A device powered on at ``boot`` (default ``now``), after HELLO, CONFIGURE and ENABLE
    at ``now``."""
    pc = PC(VirtualGimbal(config or lockstep(), now=now if boot is None else boot))
    pc.decode(pc.device.advance(now))
    pc.now = now
    assert pc.request(MT.HELLO, p.HELLO.pack(1, 7)).type == MT.HELLO_REPLY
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
    device = VirtualGimbal(lockstep(), now=5.0)
    pc = PC(device)
    frames = pc.decode(device.advance(5.0))
    assert [(f.type, f.seq) for f in frames] == [(MT.EVENT, 0)]
    t_us, code, gimbal, value = p.EVENT.unpack(frames[0].payload)
    assert (t_us, code, gimbal, value) == (0, p.Event.RESET, 0xFF, 0.0)
    assert device.advance(6.0) == b""


def test_hello_reply_echoes_the_nonce_and_describes_the_device():
    config = lockstep(firmware_version=3, device_id=0xC0FFEE)
    pc = PC(VirtualGimbal(config))
    pc.decode(pc.device.advance(0.0))
    reply = pc.request(MT.HELLO, p.HELLO.pack(1, 0xDEADBEEF))
    assert reply.type == MT.HELLO_REPLY and reply.ack == pc.seq and reply.seq == 1
    version, nonce, firmware, counts, lsb, device_id = p.HELLO_REPLY.unpack(reply.payload)
    encoder, sensor = sensors_of(load_builtin("inner"))
    assert (version, nonce, firmware, device_id) == (1, 0xDEADBEEF, 3, 0xC0FFEE)
    assert counts == encoder.counts_per_rev == 131072
    assert lsb == f32(sensor.lsb)


def test_hello_with_another_version_gets_error_version():
    pc = PC(VirtualGimbal(lockstep()))
    reply = pc.request(MT.HELLO, p.HELLO.pack(2, 1))
    assert reply.type == MT.ERROR and reply.ack == pc.seq
    assert p.ERROR.unpack(reply.payload) == (p.ErrorCode.VERSION, MT.HELLO)


def test_device_seq_counts_every_frame_sent_and_replies_ack_the_request():
    pc = ready()
    seqs = [0]  # the boot event
    for _ in range(3):
        reply = pc.request(MT.SETPOINT, p.SETPOINT.pack(0.0, 0.0))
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
    pc = ready()
    first = pc.send(MT.SETPOINT, p.SETPOINT.pack(1.0, 1.0))
    ticks, sent = pc.device.ticks, pc.device.frames_sent
    again = pc.send(MT.SETPOINT, p.SETPOINT.pack(5.0, 5.0), seq=pc.seq)  # same seq
    assert again == first
    assert (pc.device.ticks, pc.device.frames_sent) == (ticks, sent)
    assert pc.device.retransmissions == 1
    nxt = pc.decode(pc.send(MT.SETPOINT, p.SETPOINT.pack(1.0, 1.0)))
    assert nxt[0].seq == pc.decode(first)[0].seq + 1
    assert pc.device.ticks == ticks + 1


def test_hello_resets_the_view_of_the_pc_seq():
    pc = ready()
    pc.setpoint(0.0, 0.0)
    seq = pc.seq
    pc.request(MT.HELLO, p.HELLO.pack(1, 1))
    ticks = pc.device.ticks
    reply = pc.request(MT.SETPOINT, p.SETPOINT.pack(0.0, 0.0), seq=seq)  # PC restarted
    assert reply.type == MT.TELEMETRY and pc.device.ticks == ticks + 1


# -- protections -------------------------------------------------------------------------

def test_watchdog_trips_on_wall_time_without_setpoints():
    pc = ready(watchdog_us=100_000)
    pc.setpoint(0.5, 0.5, now=0.05)
    assert pc.decode(pc.device.advance(0.1499)) == []
    assert pc.device.next_deadline() == pytest.approx(0.15)
    events = pc.decode(pc.device.advance(0.1501))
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
    assert quiet.decode(quiet.device.advance(1e6)) == []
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
    reply = pc.request(type_, payload)
    assert reply.type == MT.ERROR and reply.ack == pc.seq
    assert p.ERROR.unpack(reply.payload) == (code, type_)
    assert pc.device.enabled  # nothing else happened


def test_bad_frames_are_counted_and_the_stream_resynchronises():
    pc = ready()
    received = pc.device.frames_received
    assert pc.device.receive(b"\x00\x12\x34\x00\x05\x01\x00", 0.0) == b""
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
    assert pc.decode(pc.send(MT.SETPOINT, p.SETPOINT.pack(0, 0)))[0].type == MT.TELEMETRY
    raw = pc.send(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    assert raw.startswith(GARBAGE) and 0 in GARBAGE
    frames = pc.decode(raw)
    assert [f.type for f in frames] == [MT.TELEMETRY] and frames[0].ack == pc.seq
    assert len(pc.errors) == 2


def test_fault_flip_bit_then_the_retransmission_is_clean():
    pc = faulty(FaultKind.FLIP_BIT, 1)
    bad = pc.send(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    assert pc.decode(bad) == [] and [e.reason for e in pc.errors] == ["crc"]
    good = pc.send(MT.SETPOINT, p.SETPOINT.pack(0, 0), seq=pc.seq)
    frames = pc.decode(good)
    assert [f.type for f in frames] == [MT.TELEMETRY] and frames[0].ack == pc.seq
    diff = [a ^ b for a, b in zip(p.cobs_decode(bad[1:-1]), p.cobs_decode(good[1:-1]),
                                  strict=True)]
    assert sorted(diff)[-1] == 1 and sum(1 for d in diff if d) == 1


def test_fault_truncate_sends_half_a_frame():
    pc = faulty(FaultKind.TRUNCATE, 1)
    short = pc.send(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    assert pc.decode(short) == [] and len(pc.errors) == 1
    full = pc.send(MT.SETPOINT, p.SETPOINT.pack(0, 0), seq=pc.seq)
    assert short == full[:len(full) // 2] + b"\x00"
    assert pc.decode(full)[0].type == MT.TELEMETRY


def test_fault_drop_ignores_the_exchange_and_its_retransmission():
    pc = faulty(FaultKind.DROP, 1)
    ticks = pc.device.ticks
    assert pc.send(MT.SETPOINT, p.SETPOINT.pack(1, 1)) == b""
    assert pc.send(MT.SETPOINT, p.SETPOINT.pack(1, 1), seq=pc.seq) == b""
    assert pc.device.ticks == ticks
    assert pc.setpoint(1.0, 1.0).device_time_us == 10_000


def test_fault_reset_reboots_before_the_exchange():
    pc = faulty(reset_at=2)
    pc.setpoint(1.0, 1.0)
    frames = pc.decode(pc.send(MT.SETPOINT, p.SETPOINT.pack(1, 1)))
    assert [(f.type, f.seq) for f in frames] == [(MT.EVENT, 0), (MT.TELEMETRY, 1)]
    assert p.EVENT.unpack(frames[0].payload)[1] == p.Event.RESET
    t = p.Telemetry.unpack(frames[1].payload)
    assert t.status == 0 and t.events == 1 and t.inner.applied_voltage == 0.0
    assert t.device_time_us == 10_000  # the clock restarted, then one step
    assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.NOT_CONFIGURED


def test_fault_repeat_seq_reuses_the_previous_device_seq():
    pc = faulty(FaultKind.REPEAT_SEQ, 2)
    one = pc.request(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    two = pc.request(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    three = pc.request(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    assert (one.seq, two.seq, three.seq) == (one.seq, one.seq, one.seq + 1)


def test_fault_stale_ack_answers_the_previous_request():
    pc = faulty(FaultKind.STALE_ACK, 2)
    pc.setpoint(0.0, 0.0)
    previous = pc.seq
    two = pc.request(MT.SETPOINT, p.SETPOINT.pack(0, 0))
    assert two.type == MT.TELEMETRY and two.ack == previous != pc.seq


# -- realtime clock ------------------------------------------------------------------------

def reference_segments(axis: str, segments: list[tuple[float, float]]
                       ) -> tuple[int, float, int]:
    """Counts, f32 rate and current counts after (voltage, duration) segments, each ending
    with a sample (the realtime device's integration between its samples)."""
    params = load_builtin(axis)
    plant = make_plant(axis, "nonlinear", params)
    start = 0.5 * (plant.lower + plant.upper)
    plant.reset(start)
    encoder, sensor = sensors_of(params)
    rate_filter = AlphaBetaFilter(params.value("sensors.rate_filter_alpha"),
                                  params.value("sensors.rate_filter_beta"), 0.01)
    rate_filter.reset(encoder.quantize(start))
    rate = 0.0
    for voltage, duration in segments:
        plant.step(voltage, duration)
        rate = rate_filter.update(encoder.quantize(plant.position), duration)
    f32 = struct.unpack("<f", struct.pack("<f", rate))[0]
    return encoder.counts(plant.position), f32, sensor.counts(plant.current)


def test_realtime_setpoint_samples_at_its_arrival_and_the_tick_free_runs_without_them():
    """A set-point integrates the plants to its arrival, samples there and applies the new
    voltage from then on; without set-points the device ticks every period, the first tick
    1.5 periods after the last set-point."""
    t0 = 1000.0
    pc = ready(DeviceConfig(clock="realtime", period=0.01), now=t0, boot=t0)
    device = pc.device
    t = pc.setpoint(1.0, -1.0, now=t0 + 0.005)
    assert t.device_time_us == 5_000
    ticks = device.ticks
    assert device.next_deadline() == pytest.approx(t0 + 0.02)
    pc.decode(device.advance(t0 + 0.0199))
    assert device.ticks == ticks
    pc.decode(device.advance(t0 + 0.0451))   # ticks at t0 + 0.02, 0.03, 0.04
    assert device.ticks == ticks + 3 and device.sample_us == 40_000
    t = pc.setpoint(0.0, 0.0, now=t0 + 0.0475)
    assert t.device_time_us == 47_500
    segments = [(0.0, 0.005), (1.0, 0.015), (1.0, 0.01), (1.0, 0.01), (1.0, 0.0075)]
    assert samples(t)[0] == reference_segments("inner", segments)
    assert samples(t)[1] == reference_segments("outer", [(-v, d) for v, d in segments])


def test_realtime_new_period_keeps_the_free_running_schedule_on_the_last_tick():
    t0 = 0.0
    pc = ready(DeviceConfig(clock="realtime", period=0.01), now=t0)
    pc.setpoint(0.5, 0.5, now=t0 + 0.001)   # next free tick at t0 + 0.016
    pc.decode(pc.device.advance(t0 + 0.0265))  # ticks at 0.016, 0.026
    assert pc.device.sample_us == 26_000
    assert pc.ack(MT.DISABLE)[0] == p.ErrorCode.OK
    assert pc.ack(MT.CONFIGURE, configuration(period_us=20_000))[0] == p.ErrorCode.OK
    assert pc.device.next_deadline() == pytest.approx(t0 + 0.046)


def test_realtime_skips_ticks_when_far_behind_and_stays_on_the_schedule():
    device = VirtualGimbal(DeviceConfig(clock="realtime"), now=0.0)
    device.advance(10.0055)  # e.g. the process was suspended for 10 s
    assert device.ticks < 10
    assert any("overrun" in text for _, text in device.log)
    assert device.sample_us == 10_000_000
    assert device.next_deadline() == pytest.approx(10.01)


def test_limit_switch_pressed_at_power_on_latches():
    config = lockstep(inner=GimbalConfig(initial_position=5.135 + 0.008))
    pc = PC(VirtualGimbal(config))
    pc.decode(pc.device.advance(0.0))
    assert pc.event_codes() == [p.Event.RESET, p.Event.LIMIT_SWITCH]
    pc.ack(MT.CONFIGURE, configuration())
    assert pc.ack(MT.ENABLE) == (p.ErrorCode.FAULT_LATCHED, p.Status.CONFIGURED | p.Status.FAULT
                                 | p.Status.LIMIT_INNER)


def test_lockstep_advance_steps_nothing():
    pc = ready()
    assert pc.device.advance(100.0) == b"" and pc.device.ticks == 0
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
    assert args.clock == "lockstep" and args.listen == "pty"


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


class SerialPC:
    """The PC over pyserial: request/reply with a deadline, events skipped."""

    def __init__(self, url: str, seq: int = 1000):
        self.port = serial.serial_for_url(url, timeout=0.1)
        self.seq = seq
        self.decoder = p.FrameDecoder()

    def request(self, type_: int, payload: bytes = b"") -> p.Frame:
        self.seq += 1
        self.port.write(p.encode_frame(type_, self.seq, 0, payload))
        deadline = time.monotonic() + REPLY_TIMEOUT
        while time.monotonic() < deadline:
            # consume the whole chunk: the decoder is a generator and keeps state
            items = list(self.decoder.feed(self.port.read(max(1, self.port.in_waiting))))
            replies = [f for f in items if isinstance(f, p.Frame) and f.type != MT.EVENT
                       and f.ack == self.seq]
            if replies:
                return replies[0]
        raise AssertionError(f"no reply to type 0x{type_:02x} seq {self.seq}")

    def ack(self, type_: int, payload: bytes = b"") -> tuple[int, int]:
        reply = self.request(type_, payload)
        assert reply.type == MT.ACK
        return p.ACK.unpack(reply.payload)[1:]

    def setpoint(self, inner: float, outer: float) -> p.Telemetry:
        reply = self.request(MT.SETPOINT, p.SETPOINT.pack(inner, outer))
        assert reply.type == MT.TELEMETRY
        return p.Telemetry.unpack(reply.payload)

    def hello(self, nonce: int) -> None:
        reply = self.request(MT.HELLO, p.HELLO.pack(1, nonce))
        assert reply.type == MT.HELLO_REPLY and p.HELLO_REPLY.unpack(reply.payload)[1] == nonce

    def close(self) -> None:
        self.port.close()


def listen_args(listen: str) -> list[str]:
    return ["--listen", listen]


@pytest.mark.slow
@pytest.mark.parametrize("listen", ["pty", "tcp"])
def test_emulator_exchange_and_clean_exit_on_sigterm(tmp_path, listen):
    with emulator(tmp_path, *listen_args(listen)) as (proc, url, log):
        assert url.startswith("/dev/" if listen == "pty" else "socket://127.0.0.1:")
        pc = SerialPC(url)
        try:
            pc.hello(0x1234)
            assert pc.ack(MT.CONFIGURE, configuration(watchdog_us=2_000_000)) == \
                (p.ErrorCode.OK, p.Status.CONFIGURED)
            assert pc.ack(MT.ENABLE)[0] == p.ErrorCode.OK
            t = pc.setpoint(1.0, -1.0)
            assert t.status == p.Status.CONFIGURED | p.Status.ENABLED
            assert t.inner.applied_voltage == 1.0 and t.outer.applied_voltage == -1.0
        finally:
            pc.close()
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
        first = SerialPC(url)
        try:
            first.hello(1)
            assert first.ack(MT.CONFIGURE, configuration(watchdog_us=500_000))[0] == 0
            assert first.ack(MT.ENABLE)[0] == 0
            assert first.setpoint(0.5, 0.5).status & p.Status.ENABLED
        finally:
            first.close()
        wait_for_log(log, "EVENT WATCHDOG")  # no PC: the watchdog turns the drives off
        second = SerialPC(url, seq=7)
        try:
            second.hello(2)
            t = second.setpoint(0.5, 0.5)
            assert t.fault == p.Fault.WATCHDOG and t.status & p.Status.CONFIGURED
            assert not t.status & p.Status.ENABLED
            assert second.ack(MT.CLEAR_FAULT)[0] == p.ErrorCode.OK
            assert second.ack(MT.ENABLE)[0] == p.ErrorCode.OK
        finally:
            second.close()
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=EXIT_TIMEOUT) == 0


def test_sample_in_lockstep_returns_the_current_sample_without_a_step():
    pc = ready(lockstep(), now=0.0)
    t1 = pc.setpoint(1.0, -1.0)
    ticks = pc.device.ticks
    t2 = p.Telemetry.unpack(pc.request(MT.SAMPLE).payload)
    assert pc.device.ticks == ticks
    assert samples(t2) == samples(t1) and t2.device_time_us == t1.device_time_us


def test_sample_in_realtime_integrates_to_its_arrival_and_does_not_feed_the_watchdog():
    pc = ready(DeviceConfig(clock="realtime", period=0.01), now=0.0, watchdog_us=20_000)
    pc.setpoint(1.0, 1.0, now=0.001)
    t = p.Telemetry.unpack(pc.request(MT.SAMPLE, now=0.006).payload)
    assert t.device_time_us == 6_000
    assert samples(t)[0] == reference_segments("inner", [(0.0, 0.001), (1.0, 0.005)])
    pc.decode(pc.device.advance(0.0215))  # 20 ms after the set-point, not after the sample
    assert pc.device.status & p.Status.WATCHDOG
