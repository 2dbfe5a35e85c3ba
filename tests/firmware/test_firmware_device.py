"""The firmware's device behaviour (docs/protocol.md, "Device behaviour") against its posix
build: a scripted session answered frame for frame as the virtual gimbal answers it (the
handshake, refusals, CONFIGURE, ENABLE, the clamp, the soft limits, a retransmission from
the reply cache, ESTOP and CLEAR_FAULT), and what the firmware does on its own on its
control tick: the watchdog (with no host), over-current, the limit switches, the e-stop
input, and the count of bad frames.

Every wait has a bound well above what the firmware needs on an idle machine, since the
test machine is shared and either process may stall for tens of milliseconds; the bounds
that matter for safety (a watchdog never early, drives off at once) are asserted exactly.
The two tests whose outcome depends on when things happen (the watchdog's latency, a
current pulse shorter than a period) are real-time tests: make test runs them alone.
"""

from __future__ import annotations

import math
import re
import signal
import time

import pytest

from hardware import protocol as p
from models.params import load_builtin
from models.sensors import radians_per_count
from tests.support.firmware_session import MT, RawSession, posix_firmware, virtual_gimbal

E = p.ErrorCode
S = p.Status
INNER = load_builtin("inner")
UPPER_SWITCH = INNER.value("travel.upper") + INNER.value("sensors.limit_switch_margin")
#: one count of the inner encoder (rad)
ONE_COUNT = radians_per_count(int(INNER.value("sensors.encoder_counts")))
MID = {axis: 0.5 * (load_builtin(axis).value("travel.lower") +
                    load_builtin(axis).value("travel.upper")) for axis in ("inner", "outer")}
#: scheduling allowance of a shared 2-core machine on top of what the firmware guarantees
STALL = 0.05  # s


def f64(x: float) -> bytes:
    return p.SETPOINT.pack(x, 0.0)[:8]


def script(s: RawSession) -> list[tuple]:
    """One session of every request the device answers by itself, with the fields of each
    reply that do not depend on time or on where the gimbals are."""
    out = []

    def note(reply: p.Frame, kind: str) -> p.Frame:
        fields: tuple = ()
        if reply.type == MT.ACK:
            fields = p.ACK.unpack(reply.payload)
        elif reply.type == MT.ERROR:
            fields = p.ERROR.unpack(reply.payload)
        elif reply.type == MT.HELLO_REPLY:
            version, nonce, _, counts, amps, _ = p.HELLO_REPLY.unpack(reply.payload)
            fields = (version, nonce, counts, amps)
        elif reply.type == MT.TELEMETRY:
            t = p.Telemetry.unpack(reply.payload)
            fields = (t.status, t.fault, t.events, t.inner.applied_voltage,
                      t.outer.applied_voltage)
        out.append((kind, reply.type, fields))
        return reply

    def events(mark: int, kind: str) -> None:
        out.append((kind, "events", [e[1:3] for e in s.events_since(mark)]))

    note(s.hello(), "hello")
    note(s.request(MT.HELLO, p.HELLO.pack(2, 7)), "hello, version 2")
    note(s.request(MT.ENABLE), "enable, not configured")
    note(s.request(MT.SETPOINT, p.SETPOINT.pack(1.0, 1.0)), "set-point, disabled")
    note(s.request(0x42), "unknown type")
    note(s.request(MT.TELEMETRY, bytes(36)), "a device type from the PC")
    note(s.request(MT.SETPOINT, b"\x01\x02\x03"), "bad length")
    note(s.request(MT.ENABLE, b"\x00"), "bad length of an empty one")
    for label, config in (
            ("period too short", (50, 0, 3.0, -100, 100, -100, 100)),
            ("voltage limit 30 V", (10_000, 0, 30.0, -100, 100, -100, 100)),
            ("voltage limit NaN", (10_000, 0, math.nan, -100, 100, -100, 100)),
            ("soft limits crossed", (10_000, 0, 3.0, 1, -1, -100, 100)),
            ("soft limit infinite", (10_000, 0, 3.0, -100, 100, -math.inf, 100))):
        note(s.request(MT.CONFIGURE, p.Configuration(*config).pack()), label)
    # the inner gimbal mid-travel is above its soft upper limit of 4.9 rad
    good = p.Configuration(10_000, 0, 3.0, 4.8, 4.9, -100, 100).pack()
    note(s.request(MT.CONFIGURE, good), "configure")
    note(s.request(MT.ENABLE), "enable")
    note(s.request(MT.CONFIGURE, good), "configure while enabled")
    note(s.request(MT.SETPOINT, p.SETPOINT.pack(1.0, 10.0)), "beyond the soft limit, clamp")
    note(s.request(MT.SETPOINT, p.SETPOINT.pack(-1.0, math.nan)), "back inside, NaN")
    seq = s.send(MT.SETPOINT, p.SETPOINT.pack(-2.0, 0.5))
    first = note(s.wait_for(lambda f: f.type == MT.TELEMETRY and f.ack == seq), "set-point")
    again = s.request(MT.SETPOINT, p.SETPOINT.pack(2.0, -0.5), seq=seq)
    out.append(("retransmission: the same frame", again == first))
    note(s.request(MT.SAMPLE), "sample: the first set-point applied, not the repeat")
    note(s.request(MT.SETPOINT, p.SETPOINT.pack(0.0, 0.0)), "zero")
    mark = len(s.frames)
    note(s.request(MT.ESTOP), "estop")
    events(mark, "estop")
    note(s.request(MT.SETPOINT, p.SETPOINT.pack(1.0, 1.0)), "set-point, e-stopped")
    note(s.request(MT.ENABLE), "enable, e-stopped")
    mark = len(s.frames)
    note(s.request(MT.CLEAR_FAULT), "clear fault")
    events(mark, "clear fault")
    note(s.request(MT.CLEAR_FAULT), "clear fault, none")
    note(s.request(MT.ENABLE), "enable again")
    note(s.request(MT.DISABLE), "disable")
    note(s.request(MT.SETPOINT, p.SETPOINT.pack(1.0, 1.0)), "set-point, disabled again")
    seq = s.seq
    note(s.hello(), "hello again")
    note(s.request(MT.SETPOINT, p.SETPOINT.pack(0.0, 0.0), seq=seq), "an old seq after HELLO")
    return out


def test_a_session_is_answered_as_the_virtual_gimbal_answers_it(firmware_dir, tmp_path):
    (tmp_path / "vg").mkdir()
    with virtual_gimbal(tmp_path / "vg", '[device]\nwatchdog = 0.0\n') as (_, session):
        expected = script(session)
    with posix_firmware(tmp_path) as (_, session):
        got = script(session)
    assert got == expected
    assert ("retransmission: the same frame", True) in got


@pytest.mark.realtime
def test_the_watchdog_turns_the_drives_off_without_a_host(firmware_dir, tmp_path):
    """No SETPOINT for the watchdog time: EVENT WATCHDOG and the drives off, never before
    the timeout, within one control tick after it (and a scheduling allowance); with the PC
    gone as well, the fault is latched when it comes back."""
    watchdog = 0.05
    with posix_firmware(tmp_path) as (device, s):
        s.ready(watchdog_us=round(watchdog * 1e6))
        t = s.setpoint(0.5, 0.5)
        mark = len(s.frames)
        event = s.wait_for(lambda f: f.type == MT.EVENT, timeout=1.0)
        when, code, gimbal, _ = p.EVENT.unpack(event.payload)
        assert code == p.Event.WATCHDOG and gimbal == 0xFF
        late = (when - t.device_time_us) * 1e-6
        assert watchdog <= late <= watchdog + 0.01 + STALL, late
        t = s.sample()
        assert t.status & S.WATCHDOG and t.status & S.FAULT and not t.status & S.ENABLED
        assert t.fault == p.Fault.WATCHDOG
        assert t.inner.applied_voltage == t.outer.applied_voltage == 0.0
        assert s.ack(MT.ENABLE)[0] == E.FAULT_LATCHED
        assert [e[1] for e in s.events_since(mark)] == [p.Event.WATCHDOG]
        # again, with the PC gone after its last set-point
        assert s.ack(MT.CLEAR_FAULT)[0] == E.OK and s.ack(MT.ENABLE)[0] == E.OK
        s.setpoint(0.5, 0.5)
        s.close()
        time.sleep(0.3)
        s2 = RawSession(device.url)
        try:
            s2.hello()
            t = s2.sample()
            assert t.fault == p.Fault.WATCHDOG and not t.status & S.ENABLED
        finally:
            s2.close()


@pytest.mark.realtime
def test_over_current_for_longer_than_one_period_trips(firmware_dir, tmp_path):
    """24 V into the inner gimbal at rest: 20 A, beyond the sensor's 4.095 A, for longer
    than a control period: EVENT OVERCURRENT with the current at full scale, drives off.
    A pulse shorter than a period (24 V, then 0 V at once) does not trip."""
    with posix_firmware(tmp_path) as (_, s):
        s.ready(voltage_limit=24.0)
        s.setpoint(24.0, 0.0)
        t = s.setpoint(0.0, 0.0)
        s.drain(0.1)
        t = s.sample()
        assert not t.fault, t
        mark = len(s.frames)
        s.setpoint(24.0, 0.0)
        event = s.wait_for(lambda f: f.type == MT.EVENT, timeout=1.0)
        _, code, gimbal, value = p.EVENT.unpack(event.payload)
        assert (code, gimbal) == (p.Event.OVERCURRENT, 0)
        assert value == pytest.approx(4.094, abs=1e-4)   # full scale: 2047 counts of 2 mA
        t = s.sample()
        assert t.fault == p.Fault.OVERCURRENT and t.status & S.OVERCURRENT
        assert not t.status & S.ENABLED and t.inner.applied_voltage == 0.0
        assert [e[1] for e in s.events_since(mark)] == [p.Event.OVERCURRENT]


def test_a_limit_switch_cuts_the_drives_and_stays_latched(firmware_dir, tmp_path):
    """Driven into the upper end stop at 4.5 V (3.75 A at stall, below the current sensor's
    full scale) the inner gimbal overshoots past its switch for a few ticks: EVENT
    LIMIT_SWITCH with the position, both drives off, the fault latched after the end stop
    has pushed it back, until CLEAR_FAULT (now that the switch is released) and ENABLE."""
    with posix_firmware(tmp_path) as (_, s):   # from mid-travel: it hits the stop fast
        s.ready(voltage_limit=4.5)
        mark = len(s.frames)
        deadline = time.monotonic() + 3.0
        while not s.events_since(mark) and time.monotonic() < deadline:
            s.setpoint(4.5, 0.0)
            time.sleep(0.01)
        (_, code, gimbal, value), *rest = s.events_since(mark)
        assert (code, gimbal) == (p.Event.LIMIT_SWITCH, 0) and not rest
        # the event reports the encoder's reading (whole counts, as float32) of the tick
        # whose switch input was pressed: up to a count below where the switch acts
        assert value > UPPER_SWITCH - ONE_COUNT - 1e-6
        t = s.setpoint(4.5, 0.5)
        assert t.fault == p.Fault.LIMIT_SWITCH and not t.status & S.ENABLED
        assert t.inner.applied_voltage == t.outer.applied_voltage == 0.0
        s.drain(0.3)
        t = s.sample()
        assert not t.status & S.LIMIT_INNER and t.status & S.FAULT   # released, latched
        assert s.ack(MT.ENABLE)[0] == E.FAULT_LATCHED
        assert s.ack(MT.CLEAR_FAULT)[0] == E.OK
        assert s.ack(MT.ENABLE)[0] == E.OK


def test_a_limit_switch_pressed_at_power_up_latches_before_any_pc(firmware_dir, tmp_path):
    with posix_firmware(tmp_path, f"inner={UPPER_SWITCH + 0.003}") as (_, s):
        s.hello()
        assert s.configure()[0] == E.OK
        assert s.ack(MT.ENABLE)[0] == E.FAULT_LATCHED
        t = s.sample()
        assert t.fault == p.Fault.LIMIT_SWITCH
    log = (tmp_path / "firmware.log").read_text()
    assert log.index(f"EVENT {int(p.Event.LIMIT_SWITCH)}") < log.index("PC connected")


def test_the_estop_input_latches_until_released_and_cleared(firmware_dir, tmp_path):
    """The posix build's e-stop input toggles on SIGUSR1."""
    with posix_firmware(tmp_path) as (device, s):
        s.ready()
        mark = len(s.frames)
        device.process.send_signal(signal.SIGUSR1)
        event = s.wait_for(lambda f: f.type == MT.EVENT, timeout=1.0)
        assert p.EVENT.unpack(event.payload)[1:3] == (p.Event.ESTOP, 0xFF)
        t = s.sample()
        assert t.fault == p.Fault.ESTOP and t.status & S.ESTOP and not t.status & S.ENABLED
        assert s.ack(MT.CLEAR_FAULT)[0] == E.FAULT_LATCHED   # the input still active
        device.process.send_signal(signal.SIGUSR1)
        s.drain(0.1)
        assert s.ack(MT.CLEAR_FAULT)[0] == E.OK
        assert s.ack(MT.ENABLE)[0] == E.OK
        assert [e[1] for e in s.events_since(mark)] == [p.Event.ESTOP, p.Event.FAULT_CLEARED]


def test_bad_frames_are_dropped_counted_and_the_stream_resynchronises(firmware_dir, tmp_path):
    """Garbage, a truncated frame, a flipped bit and a run of garbage longer than a frame:
    the firmware drops and counts each candidate the reference decoder rejects (with its
    reason), and answers the next good frame."""
    good = p.encode_frame(MT.SAMPLE, 900, 0)
    flipped = good[:3] + bytes([good[3] ^ 0x10]) + good[4:]
    damage = b"\x13\x37" + good[:6] + flipped + b"\x00" + b"\x07" * 300
    reference = p.FrameDecoder()
    list(reference.feed(b"\x00"))   # synchronised, as the device is after a frame
    expected = [x.reason for x in reference.feed(damage + good) if isinstance(x, p.DecodeError)]
    reasons = dict(enumerate(p.DecodeError.REASONS, start=2))   # WIRE_ERR_* of wire.h
    with posix_firmware(tmp_path) as (device, s):
        s.hello()
        s.write(damage)
        reply = s.request(MT.SAMPLE)
        assert reply.type == MT.TELEMETRY
        device.stop()
    log = (tmp_path / "firmware.log").read_text()
    got = [reasons[int(r)] for r in re.findall(r"bad frame dropped, reason (\d+)", log)]
    assert got == expected and len(expected) >= 3
    assert re.search(rf" {len(expected)} bad,", log), log[-400:]
    assert re.search(r"(\d+) frames received", log).group(1) == "2"


def test_setpoints_are_applied_once_and_counted(firmware_dir, tmp_path):
    with posix_firmware(tmp_path) as (device, s):
        s.ready()
        seq = s.seq + 1
        first = s.setpoint(1.0, -1.0, seq=seq)
        again = s.setpoint(2.0, -2.0, seq=seq)
        assert again == first
        t = s.sample()
        assert (t.inner.applied_voltage, t.outer.applied_voltage) == (1.0, -1.0)
        device.stop()
    log = (tmp_path / "firmware.log").read_text()
    assert re.search(r" 1 retransmissions, 1 set-points", log), log[-300:]


def test_the_rate_filter_runs_on_the_tick_whatever_the_requests_do(firmware_dir, tmp_path):
    """A SAMPLE 0.2 ms after every SETPOINT (issue 20's divergence of a filter fed at each
    request): the rates stay those of a gimbal driven into its end stop and settle there."""
    with posix_firmware(tmp_path) as (_, s):
        s.ready()
        rates = []
        for _ in range(150):
            rates.append(s.setpoint(1.0, 0.0).inner.rate)
            time.sleep(0.0002)
            rates.append(s.sample().inner.rate)
            time.sleep(0.008)
        s.drain(0.2)
        final = s.sample()
    assert max(rates) > 0.3 and all(-0.5 < r < 3.0 for r in rates), (min(rates), max(rates))
    assert abs(final.inner.rate) < 1e-2 and final.inner.position_counts > 107_000  # at rest
