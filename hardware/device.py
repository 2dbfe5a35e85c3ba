"""The virtual gimbal: the rig's microprocessor emulated, without I/O (docs/protocol.md).

:class:`VirtualGimbal` is the protocol state machine of the device behind the serial link,
with the fault injection of its settings; each gimbal behind it is a
:class:`hardware.virtual_axis.VirtualAxis`, the settings are hardware/device_config.py's and
the faults hardware/faults.py's. It owns no port, thread or clock: the process around it
(hardware/emulator.py) feeds it the bytes from the PC with :meth:`VirtualGimbal.receive` and
the time with :meth:`VirtualGimbal.advance`, and sends back the bytes they return. Time is
any monotonic clock in seconds, passed in, so the tests drive it with a fake clock.

Two clocks:

``realtime``
    The firmware's control loop: a control tick on the absolute schedule
    ``t_k = t_boot + k * period`` whatever the PC does (the plants integrated up to it with
    the drive voltages held, the sensors read, the rate filter run, the protections
    checked); a SETPOINT or SAMPLE integrates the plants up to its arrival and reads the
    sensors there, the rate being the filter's estimate of the last tick.
``lockstep``
    Each new SETPOINT steps the physics exactly one period before its TELEMETRY; time
    stands still in between (the device clock is the simulated time). The watchdog still
    runs on the wall time passed in.

The settings' names (``DeviceConfig``, ``load_device_config``, ...) and ``FaultPlan`` and
``GARBAGE`` are importable from here too, where the code using the device imports them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from hardware import protocol as p
from hardware.device_config import (
    CLOCKS,
    MIN_PERIOD_US,
    U16_MAX,
    U32_MAX,
    DeviceConfig,
    DeviceConfigError,
    GimbalConfig,
    gimbal_parameters,
    load_device_config,
    parse_device_config,
)
from hardware.faults import GARBAGE, WIRE_FAULTS, FaultKind, FaultPlan, corrupt
from hardware.virtual_axis import VirtualAxis, clamp
from models import AXES, drive
from models.params import ParameterSet

__all__ = [
    "CLOCKS", "GARBAGE", "MAX_VOLTAGE_LIMIT", "MIN_PERIOD_US", "DeviceConfig",
    "DeviceConfigError", "FaultKind", "FaultPlan", "GimbalConfig", "VirtualGimbal",
    "configuration_problem", "gimbal_parameters", "load_device_config",
    "parse_device_config",
]

NO_GIMBAL = 0xFF
#: largest voltage limit CONFIGURE may set (V), docs/protocol.md: the drive's
MAX_VOLTAGE_LIMIT = drive.VOLTAGE_LIMIT
#: consecutive over-range current samples that trip OVERCURRENT ("longer than one period")
OVERCURRENT_SAMPLES = 2
#: realtime: when the device is more than this behind its schedule (s), e.g. after the
#: process was suspended, the missed ticks are skipped instead of being run all at once
MAX_CATCH_UP = 1.0


# -- the device ----------------------------------------------------------------------------

class VirtualGimbal:
    """The gimbal microprocessor, emulated: protocol state machine and physics.

    Parameters
    ----------
    config : DeviceConfig
        Settings (clock, default period and watchdog, gimbals, faults to inject).
    now : float
        Power-on time on the caller's monotonic clock (s).

    Attributes
    ----------
    frames_received : int
        Valid frames received since power-on.
    bad_frames : int
        Candidates dropped (COBS, length or CRC), since power-on.
    frames_sent, retransmissions, exchanges, ticks : int
        Frames sent, SETPOINT retransmissions answered, new SETPOINT exchanges (the fault
        plan's numbering), physics steps, all since power-on.
    log : list of (float, str)
        What happened, with the device time (s since boot); see :meth:`drain_log`.
    gimbals : dict of str to VirtualAxis
        The two gimbals by axis.
    """

    def __init__(self, config: DeviceConfig, now: float = 0.0):
        self.config = config
        self.realtime = config.clock == "realtime"
        params = gimbal_parameters(config)
        self.gimbals = {axis: VirtualAxis(axis, params[axis],
                                          self._start(config, axis, params[axis]),
                                          config.period_us / 1e6, config.gimbal(axis),
                                          config.seed)
                        for axis in AXES}
        inner = self.gimbals["inner"]
        self.counts_per_rev = inner.encoder.counts_per_rev
        self.amps_per_count = inner.sensor.lsb
        self.frames_received = 0
        self.bad_frames = 0
        self.frames_sent = 0
        self.retransmissions = 0
        self.exchanges = 0
        self.ticks = 0
        self.log: list[tuple[float, str]] = []
        self._decoder = p.FrameDecoder()
        self._out = bytearray()
        # fault delay_reply: output waiting on the wire, (release wall time in s, bytes), FIFO
        self._held: list[tuple[float, bytes]] = []
        self._handlers: dict[int, Callable[[p.Frame, int | None, float], None]] = {
            p.MessageType.HELLO: self._on_hello,
            p.MessageType.CONFIGURE: self._on_configure,
            p.MessageType.ENABLE: self._on_enable,
            p.MessageType.DISABLE: self._on_disable,
            p.MessageType.ESTOP: self._on_estop,
            p.MessageType.CLEAR_FAULT: self._on_clear_fault,
            p.MessageType.SETPOINT: self._on_setpoint,
            p.MessageType.SAMPLE: self._on_sample,
        }
        self._boot(now)

    @staticmethod
    def _start(config: DeviceConfig, axis: str, params: ParameterSet) -> float:
        position = config.gimbal(axis).initial_position
        if position is None:
            return 0.5 * (params.value("travel.lower") + params.value("travel.upper"))
        return float(position)

    # -- boot -----------------------------------------------------------------------------
    def _boot(self, now: float) -> None:
        """Power-on or reset: firmware state to defaults, the gimbals stay where they are."""
        c = self.config
        self.period_us = c.period_us
        self.watchdog_us = c.watchdog_us
        self.voltage_limit = MAX_VOLTAGE_LIMIT
        self.soft_limits = {axis: (-math.inf, math.inf) for axis in AXES}
        self.configured = False
        self.enabled = False
        self.faults: list[p.Fault] = []
        self.events_sent = 0
        self._seq = 0
        self._last_rx: int | None = None
        self._forget_pc_seq()
        self._boot_wall = now
        self._anchor_wall, self._anchor_us, self._k = now, 0, 0
        self._physics_wall = now   # realtime: wall time the plants are integrated to
        self._sim_us = 0
        self.sample_us = 0
        self._last_setpoint_wall = now
        for g in self.gimbals.values():
            g.setpoint = 0.0
            g.switch_seen = False
            g.over_samples = 0
            g.set_period(self.period)
        self._note(0, f"boot: firmware {c.firmware_version}, device id {c.device_id}, clock "
                      f"{c.clock}, period {self.period_us} us, watchdog {self.watchdog_us} us")
        self._event(p.Event.RESET, NO_GIMBAL, 0.0, 0)
        self._check_sample(0)

    def _forget_pc_seq(self) -> None:
        self._last_setpoint_seq: int | None = None
        self._last_telemetry = b""
        self._dropped = False

    # -- clocks ---------------------------------------------------------------------------
    @property
    def period(self) -> float:
        """Control period (s)."""
        return self.period_us / 1e6

    def device_us(self, now: float) -> int:
        """Device time at wall time ``now`` (µs since boot, not wrapped): the wall clock in
        realtime mode, the simulated time in lockstep mode."""
        if self.realtime:
            return round((now - self._boot_wall) * 1e6)
        return self._sim_us

    def time(self, now: float) -> float:
        """Device time at wall time ``now`` (s since boot)."""
        return self.device_us(now) / 1e6

    def _next_tick_wall(self) -> float:
        return self._anchor_wall + (self._k + 1) * self.period

    def _watchdog_deadline(self) -> float | None:
        if not (self.enabled and self.watchdog_us > 0):
            return None
        return self._last_setpoint_wall + self.watchdog_us / 1e6

    def next_deadline(self) -> float | None:
        """Wall time (s) of the next thing the device must do by itself (a realtime tick,
        the watchdog, or releasing a reply held back by the fault ``delay_reply``), or
        None: when to call :meth:`advance` next."""
        times = [t for t in (self._watchdog_deadline(),
                             self._next_tick_wall() if self.realtime else None,
                             self._held[0][0] if self._held else None)
                 if t is not None]
        return min(times) if times else None

    # -- public entry points ----------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> bytes:
        """Handle bytes from the PC at wall time ``now`` (s).

        The device first catches up with its schedule (ticks and watchdog due by ``now``),
        then handles every complete frame in ``data``.

        Returns
        -------
        bytes
            What the device sends: events and replies, in order.
        """
        self._catch_up(now)
        for item in self._decoder.feed(data):
            if isinstance(item, p.DecodeError):
                self.bad_frames += 1
                self._note(self.device_us(now), f"bad frame dropped ({item})")
            else:
                self.frames_received += 1
                self._handle(item, now)
        return self._flush(now)

    def advance(self, now: float) -> bytes:
        """Run what is due by wall time ``now`` (s): realtime ticks and the watchdog.

        Returns
        -------
        bytes
            EVENT frames (and the power-on EVENT RESET on the first call), and replies
            held back by the fault ``delay_reply`` that are due.
        """
        self._catch_up(now)
        return self._flush(now)

    def drain_log(self) -> list[tuple[float, str]]:
        """Return and forget the log entries: (device time in s, text)."""
        entries, self.log = self.log, []
        return entries

    def _flush(self, now: float) -> bytes:
        """What goes on the wire by wall time ``now`` (s): the new output, unless held
        replies are waiting, which it then queues behind (a serial line is FIFO)."""
        if self._out and self._held:
            self._held.append((self._held[-1][0], bytes(self._out)))
            self._out.clear()
        while self._held and self._held[0][0] <= now:
            self._out += self._held.pop(0)[1]
        out = bytes(self._out)
        self._out.clear()
        return out

    def _hold(self, wire: bytes, release: float) -> None:
        """Send ``wire`` at wall time ``release`` (s), after what is queued before it."""
        if self._out:
            self._held.append((self._held[-1][0] if self._held else -math.inf,
                               bytes(self._out)))
            self._out.clear()
        self._held.append((max(release, self._held[-1][0]) if self._held else release, wire))

    # -- schedule -------------------------------------------------------------------------
    def _catch_up(self, now: float) -> None:
        if self.realtime:
            self._skip_if_far_behind(now)
        while True:
            watchdog = self._watchdog_deadline()
            tick = self._next_tick_wall() if self.realtime else math.inf
            if watchdog is not None and watchdog <= now and watchdog <= tick:
                self._trip_watchdog(watchdog)
            elif tick <= now:
                self._k += 1
                self._tick(self._anchor_us + self._k * self.period_us)
            else:
                return

    def _skip_if_far_behind(self, now: float) -> None:
        lag = now - self._next_tick_wall()
        if lag > MAX_CATCH_UP:
            skipped = int(lag / self.period)
            self._k += skipped
            self._note(self.device_us(now), f"overrun: {skipped} ticks skipped (the process "
                                            f"was {lag:.3f} s behind its schedule)")

    def _tick(self, t_us: int) -> None:
        """One control tick at device time ``t_us``: the plants integrated up to it (in
        realtime mode, from wherever a set-point's sample left them) or stepped one period
        (lockstep), then the sample with the rate filter and the protections. The tick
        keeps its fixed schedule whatever the PC does: the rate filter is a filter of that
        period only (models.sensors.AlphaBetaFilter)."""
        if self.realtime:
            self._integrate_to(self._anchor_wall + self._k * self.period)
        else:
            self._step(self.period)
        self._sample(t_us, tick=True)

    def _integrate_to(self, wall: float) -> None:
        """Realtime: integrate the plants up to wall time ``wall`` with the drive voltages
        held."""
        dt = wall - self._physics_wall
        if dt > 0.0:
            self._physics_wall = wall
            self._step(dt)

    def _step(self, dt: float) -> None:
        """Step both plants by ``dt`` (s) with the drive voltages held."""
        voltages = {axis: self._drive_voltage(g) for axis, g in self.gimbals.items()}
        for axis, g in self.gimbals.items():
            g.step(voltages[axis], dt)

    def _sample(self, t_us: int, tick: bool) -> None:
        """Read the sensors at device time ``t_us``; on a tick also run the rate filter and
        check the protections (over-current "longer than one period" counts ticks)."""
        for g in self.gimbals.values():
            g.sample(tick)
        self.sample_us = t_us
        if tick:
            self.ticks += 1
            self._check_sample(t_us)

    def _sample_on_arrival(self, now: float) -> None:
        """Realtime: a SETPOINT or SAMPLE reads the sensors at its arrival, the plants
        integrated up to it, so that its reply carries a fresh measurement and a new voltage
        acts from then on (a sample up to a period old, and a voltage waiting for the next
        tick, would add a period of delay to every loop). The rate in the reply is the
        filter's estimate of the last tick."""
        self._integrate_to(now)
        self._sample(self.device_us(now), tick=False)

    def _drive_voltage(self, g: VirtualAxis) -> float:
        """What the drive of ``g`` outputs now (V): its set-point through the drive state
        and the soft limits."""
        if not self.enabled:
            return 0.0
        return g.gate(g.setpoint, *self.soft_limits[g.axis])

    # -- protections ----------------------------------------------------------------------
    def _check_sample(self, t_us: int) -> None:
        """Limit switches and over-current after a sample taken at device time ``t_us``."""
        for g in self.gimbals.values():
            pressed = g.switch_pressed()
            if pressed and not g.switch_seen:
                self._event(p.Event.LIMIT_SWITCH, g.index, g.measured_position, t_us)
                self._latch(p.Fault.LIMIT_SWITCH, t_us)
            g.switch_seen = pressed
            g.over_samples = g.over_samples + 1 if g.over_current() else 0
            if g.over_samples == OVERCURRENT_SAMPLES:
                self._event(p.Event.OVERCURRENT, g.index, g.sensor.current(g.current_counts),
                            t_us)
                self._latch(p.Fault.OVERCURRENT, t_us)

    def _trip_watchdog(self, at_wall: float) -> None:
        t_us = self.device_us(at_wall)
        last = self.device_us(self._last_setpoint_wall)
        self._note(t_us, f"watchdog: no set-point since device time {last / 1e6:.6f} s "
                         f"({(t_us - last) / 1e3:.1f} ms, timeout {self.watchdog_us / 1e3:g} ms)")
        self._event(p.Event.WATCHDOG, NO_GIMBAL, 0.0, t_us)
        self._latch(p.Fault.WATCHDOG, t_us)

    def _latch(self, fault: p.Fault, t_us: int) -> None:
        if fault not in self.faults:
            self.faults.append(fault)
        self._drives_off()
        self._note(t_us, f"fault {fault.name} latched, drives off")

    def _drives_off(self) -> None:
        self.enabled = False
        for g in self.gimbals.values():
            g.setpoint = 0.0

    def _cause_gone(self, fault: p.Fault) -> bool:
        if fault == p.Fault.LIMIT_SWITCH:
            return not any(g.switch_pressed() for g in self.gimbals.values())
        if fault == p.Fault.OVERCURRENT:
            return not any(g.over_current() for g in self.gimbals.values())
        return True

    # -- status ---------------------------------------------------------------------------
    @property
    def status(self) -> int:
        """Status bits (docs/protocol.md, ``protocol.Status``)."""
        s = p.Status(0)
        flags = (
            (self.configured, p.Status.CONFIGURED), (self.enabled, p.Status.ENABLED),
            (bool(self.faults), p.Status.FAULT), (p.Fault.ESTOP in self.faults, p.Status.ESTOP),
            (p.Fault.WATCHDOG in self.faults, p.Status.WATCHDOG),
            (self.gimbals["inner"].switch_seen, p.Status.LIMIT_INNER),
            (self.gimbals["outer"].switch_seen, p.Status.LIMIT_OUTER),
            (p.Fault.OVERCURRENT in self.faults, p.Status.OVERCURRENT),
        )
        for on, bit in flags:
            if on:
                s |= bit
        return int(s)

    @property
    def fault(self) -> int:
        """Fault code: the first fault latched and not yet cleared (0: none)."""
        return int(self.faults[0]) if self.faults else int(p.Fault.NONE)

    # -- sending --------------------------------------------------------------------------
    def _frame(self, type_: int, payload: bytes, ack: int, repeat_seq: bool = False) -> bytes:
        """Encode a frame with the next device seq (or the previous one again)."""
        if repeat_seq:
            seq = (self._seq - 1) & U16_MAX
        else:
            seq, self._seq = self._seq, (self._seq + 1) & U16_MAX
        self.frames_sent += 1
        return p.encode_frame(type_, seq, ack, payload)

    def _event(self, code: p.Event, gimbal: int, value: float, t_us: int) -> None:
        payload = p.EVENT.pack(t_us & U32_MAX, code, gimbal, value)
        self._out += self._frame(p.MessageType.EVENT, payload, self._last_rx or 0)
        self.events_sent += 1
        where = "" if gimbal == NO_GIMBAL else f" {AXES[gimbal]}"
        detail = {p.Event.LIMIT_SWITCH: f" at {value:.5f} rad",
                  p.Event.OVERCURRENT: f" {value:+.3f} A"}.get(code, "")
        self._note(t_us, f"EVENT {code.name}{where}{detail}")

    def _reply(self, frame: p.Frame, type_: int, payload: bytes) -> None:
        self._out += self._frame(type_, payload, frame.seq)

    def _ack(self, frame: p.Frame, result: p.ErrorCode) -> None:
        self._reply(frame, p.MessageType.ACK, p.ACK.pack(frame.type, result, self.status))

    def _error(self, frame: p.Frame, code: p.ErrorCode, now: float) -> None:
        self._reply(frame, p.MessageType.ERROR, p.ERROR.pack(code, frame.type))
        self._note(self.device_us(now), f"ERROR {code.name} for frame type 0x{frame.type:02x} "
                                        f"(seq {frame.seq}, {len(frame.payload)} payload bytes)")

    def _note(self, t_us: int, text: str) -> None:
        self.log.append((t_us / 1e6, text))

    # -- frame handling -------------------------------------------------------------------
    def _handle(self, frame: p.Frame, now: float) -> None:
        prior, self._last_rx = self._last_rx, frame.seq
        handler = self._handlers.get(frame.type)
        if handler is None:
            self._error(frame, p.ErrorCode.UNKNOWN_TYPE, now)
        elif p.check_length(frame) != p.ErrorCode.OK:
            self._error(frame, p.ErrorCode.BAD_LENGTH, now)
        else:
            handler(frame, prior, now)

    def _on_hello(self, frame: p.Frame, prior: int | None, now: float) -> None:
        version, nonce = p.HELLO.unpack(frame.payload)
        if version != p.PROTOCOL_VERSION:
            self._error(frame, p.ErrorCode.VERSION, now)
            return
        self._forget_pc_seq()
        c = self.config
        self._reply(frame, p.MessageType.HELLO_REPLY, p.HELLO_REPLY.pack(
            p.PROTOCOL_VERSION, nonce, c.firmware_version, self.counts_per_rev,
            self.amps_per_count, c.device_id))
        self._note(self.device_us(now), f"HELLO version {version}, nonce 0x{nonce:08x}")

    def _on_configure(self, frame: p.Frame, prior: int | None, now: float) -> None:
        cfg = p.Configuration.unpack(frame.payload)
        problem = "enabled (DISABLE first)" if self.enabled else configuration_problem(cfg)
        t_us = self.device_us(now)
        if problem:
            self._note(t_us, f"CONFIGURE refused: {problem}")
            self._ack(frame, p.ErrorCode.BAD_VALUE)
            return
        self._set_period(cfg.period_us, now)
        self.watchdog_us = cfg.watchdog_us
        self.voltage_limit = cfg.voltage_limit
        self.soft_limits = {"inner": (cfg.inner_lower, cfg.inner_upper),
                            "outer": (cfg.outer_lower, cfg.outer_upper)}
        self.configured = True
        self._note(t_us, f"CONFIGURE period {cfg.period_us} us, watchdog {cfg.watchdog_us} us, "
                         f"limit {cfg.voltage_limit:g} V, soft limits inner "
                         f"[{cfg.inner_lower:.4f}, {cfg.inner_upper:.4f}] outer "
                         f"[{cfg.outer_lower:.4f}, {cfg.outer_upper:.4f}] rad")
        self._ack(frame, p.ErrorCode.OK)

    def _set_period(self, period_us: int, now: float) -> None:
        """New control period; the realtime schedule restarts from the last tick."""
        if period_us == self.period_us:
            return
        self._anchor_wall = self._anchor_wall + self._k * self.period
        self._anchor_us = self._anchor_us + self._k * self.period_us
        self._k = 0
        self.period_us = period_us
        for g in self.gimbals.values():
            g.set_period(self.period)

    def _on_enable(self, frame: p.Frame, prior: int | None, now: float) -> None:
        if not self.configured:
            result = p.ErrorCode.NOT_CONFIGURED
        elif self.faults:
            result = p.ErrorCode.FAULT_LATCHED
        else:
            result = p.ErrorCode.OK
            self.enabled = True
            for g in self.gimbals.values():
                g.setpoint = 0.0
            self._last_setpoint_wall = now
        self._note(self.device_us(now), f"ENABLE {result.name}")
        self._ack(frame, result)

    def _on_disable(self, frame: p.Frame, prior: int | None, now: float) -> None:
        self._drives_off()
        self._note(self.device_us(now), "DISABLE")
        self._ack(frame, p.ErrorCode.OK)

    def _on_estop(self, frame: p.Frame, prior: int | None, now: float) -> None:
        t_us = self.device_us(now)
        self._event(p.Event.ESTOP, NO_GIMBAL, 0.0, t_us)
        self._latch(p.Fault.ESTOP, t_us)
        self._ack(frame, p.ErrorCode.OK)

    def _on_clear_fault(self, frame: p.Frame, prior: int | None, now: float) -> None:
        t_us = self.device_us(now)
        remaining = [f for f in self.faults if not self._cause_gone(f)]
        cleared = [f for f in self.faults if f not in remaining]
        self.faults = remaining
        if cleared:
            self._event(p.Event.FAULT_CLEARED, NO_GIMBAL, 0.0, t_us)
        self._note(t_us, "CLEAR_FAULT: cleared " + (", ".join(f.name for f in cleared) or "none")
                   + ("; still latched " + ", ".join(f.name for f in remaining)
                      if remaining else ""))
        self._ack(frame, p.ErrorCode.FAULT_LATCHED if remaining else p.ErrorCode.OK)

    def _on_setpoint(self, frame: p.Frame, prior: int | None, now: float) -> None:
        if frame.seq == self._last_setpoint_seq:
            self._retransmission(now)
            return
        self.exchanges += 1
        n = self.exchanges
        plan = self.config.faults
        if n == plan.reset_at:
            self._note(self.device_us(now), f"fault injection: reset before exchange {n}")
            self._boot(now)
            prior, self._last_rx = None, frame.seq
        self._last_setpoint_seq = frame.seq
        self._dropped = plan.at(FaultKind.DROP, n)
        if self._dropped:
            self._note(self.device_us(now), f"fault injection: exchange {n} dropped")
            return
        self._last_setpoint_wall = now
        if self.realtime:
            self._sample_on_arrival(now)
        inner, outer = p.SETPOINT.unpack(frame.payload)
        for g, voltage in ((self.gimbals["inner"], inner), (self.gimbals["outer"], outer)):
            limit = min(self.voltage_limit, g.voltage_limit)
            g.setpoint = clamp(voltage, limit) if self.enabled else 0.0
        applied = {axis: self._drive_voltage(g) for axis, g in self.gimbals.items()}
        if not self.realtime:
            self._sim_us += self.period_us
            self._tick(self._sim_us)
        self._send_telemetry(frame, prior, applied, n, now)

    def _on_sample(self, frame: p.Frame, prior: int | None, now: float) -> None:
        """SAMPLE: a fresh TELEMETRY without changing the set-points (realtime: integrated
        to the arrival; lockstep: the current sample, no step). Does not feed the watchdog."""
        if frame.seq == self._last_setpoint_seq:
            self._retransmission(now, feeds_watchdog=False)
            return
        self._last_setpoint_seq = frame.seq
        self._dropped = False
        if self.realtime:
            self._sample_on_arrival(now)
        applied = {axis: self._drive_voltage(g) for axis, g in self.gimbals.items()}
        self._send_telemetry(frame, prior, applied, 0, now)

    def _retransmission(self, now: float, feeds_watchdog: bool = True) -> None:
        self.retransmissions += 1
        if self._dropped:
            self._note(self.device_us(now), "fault injection: retransmission dropped too")
            return
        if feeds_watchdog:
            self._last_setpoint_wall = now
        self._out += self._last_telemetry

    def _send_telemetry(self, frame: p.Frame, prior: int | None, applied: dict[str, float],
                        n: int, now: float) -> None:
        plan = self.config.faults
        telemetry = p.Telemetry(
            self.sample_us, self.status, self.fault, self.events_sent,
            self.gimbals["inner"].telemetry(applied["inner"]),
            self.gimbals["outer"].telemetry(applied["outer"]))
        ack = frame.seq
        if plan.at(FaultKind.STALE_ACK, n):
            ack = prior if prior is not None else (frame.seq - 1) & U16_MAX
        wire = self._frame(p.MessageType.TELEMETRY, telemetry.pack(), ack,
                           repeat_seq=plan.at(FaultKind.REPEAT_SEQ, n))
        self._last_telemetry = wire
        delay = plan.delay(n) if n else 0.0
        if delay > 0.0:
            self._note(self.device_us(now), f"fault injection: exchange {n} reply held back "
                                            f"{delay * 1e3:g} ms")
            self._hold(self._corrupt(wire, n), now + delay)
        else:
            self._out += self._corrupt(wire, n)

    def _corrupt(self, wire: bytes, n: int) -> bytes:
        """The reply as it goes on the wire: the link faults planned for exchange ``n``."""
        injected = [k for k in WIRE_FAULTS if self.config.faults.at(k, n)]
        if injected:
            self._note(self.sample_us, f"fault injection: exchange {n} "
                                       f"{', '.join(k.value for k in injected)}")
        return corrupt(wire, set(injected))


def configuration_problem(cfg: p.Configuration) -> str:
    """Why a CONFIGURE cannot be accepted, or "" when it can."""
    if cfg.period_us < MIN_PERIOD_US:
        return f"period {cfg.period_us} us is below {MIN_PERIOD_US} us"
    if not (math.isfinite(cfg.voltage_limit) and 0.0 <= cfg.voltage_limit <= MAX_VOLTAGE_LIMIT):
        return f"voltage limit {cfg.voltage_limit!r} V is outside 0 to {MAX_VOLTAGE_LIMIT:g} V"
    for axis, lower, upper in (("inner", cfg.inner_lower, cfg.inner_upper),
                               ("outer", cfg.outer_lower, cfg.outer_upper)):
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            return (f"{axis} soft limits [{lower!r}, {upper!r}] rad are not finite with "
                    f"lower < upper")
    return ""
