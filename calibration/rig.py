"""Step tests for calibration, and their recording on the virtual gimbal in-process.

:func:`step_tests` designs the identification experiment (the thesis's step tests, Sect.
3.3: +A, the voltage removed, -A, removed) at several amplitudes. :func:`record` plays a
voltage sequence to a :class:`hardware.device.VirtualGimbal` in lockstep through the
protocol frames of docs/protocol.md, exactly as the hardware FMU would over a serial port,
and returns the measured-data run (encoder position, filtered rate, current-sensor
reading). The tests and the benchmark use it; ``gimbal loop`` records through the real
path instead (the step-test scenario against ``gimbal emulate``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from calibration.data import Run
from controllers.excitation import StepTest
from hardware import protocol as p
from hardware.device import DeviceConfig, VirtualGimbal
from models.drive import VOLTAGE_LIMIT

MT = p.MessageType
WIDE_LIMITS = (-100.0, 100.0)  # rad: soft limits that never act (the switches still do)


def step_tests(amplitudes: Sequence[float], on_time: float = 0.4, off_time: float = 0.6,
               delay: float = 0.1) -> list[StepTest]:
    """One thesis step test per amplitude (V): +A for ``on_time``, 0 for ``off_time``,
    -A, 0 (s), after ``delay`` at rest."""
    return [StepTest(a, on_time, off_time, delay) for a in amplitudes]


def voltages(test: StepTest, dt: float, tail: float = 0.0) -> np.ndarray:
    """The test's voltage at each sample ``k dt`` (V), held to the next sample, until the
    test ends plus ``tail`` (s)."""
    n = round((test.duration + tail) / dt) + 1
    return np.array([test(k * dt) for k in range(n)])


class _LockstepSession:
    """The PC side of the protocol, in-process: handshake, configure, enable, set-points."""

    def __init__(self, device: VirtualGimbal, period: float):
        self.device = device
        self.decoder = p.FrameDecoder()
        self.seq = 0
        device.advance(0.0)
        self.request(MT.HELLO, p.HELLO.pack(p.PROTOCOL_VERSION, 1))
        config = p.Configuration(round(period * 1e6), 0, VOLTAGE_LIMIT, *WIDE_LIMITS,
                                 *WIDE_LIMITS)
        self.request(MT.CONFIGURE, config.pack())
        self.request(MT.ENABLE)

    def request(self, type_: int, payload: bytes = b"") -> p.Frame:
        self.seq = (self.seq + 1) & 0xFFFF
        out = self.device.receive(p.encode_frame(type_, self.seq, 0, payload), 0.0)
        replies = [f for f in self.decoder.feed(out)
                   if isinstance(f, p.Frame) and f.type != MT.EVENT]
        if len(replies) != 1 or replies[0].ack != self.seq:
            raise RuntimeError(f"virtual gimbal: no single reply to {MT(type_).name}: "
                               f"{replies}; log: {self.device.drain_log()}")
        reply = replies[0]
        if reply.type == MT.ACK:
            _, result, _ = p.ACK.unpack(reply.payload)
            if result != p.ErrorCode.OK:
                raise RuntimeError(f"virtual gimbal refused {MT(type_).name}: "
                                   f"{p.ErrorCode(result).name}")
        return reply

    def telemetry(self, type_: int, payload: bytes = b"") -> p.Telemetry:
        reply = self.request(type_, payload)
        if reply.type != MT.TELEMETRY:
            raise RuntimeError(f"virtual gimbal answered {MT(reply.type).name}, not TELEMETRY")
        t = p.Telemetry.unpack(reply.payload)
        if t.fault:
            raise RuntimeError(f"virtual gimbal fault {t.fault}: {self.device.drain_log()}")
        return t


def record(config: DeviceConfig, axis: str, volts: Sequence[float], name: str,
           lead_in: int = 0) -> Run:
    """Play ``volts`` (one per period) to gimbal ``axis`` of a freshly booted virtual
    gimbal in lockstep (the other gimbal at 0 V) and return the measured run.

    Row k holds the time ``k T``, the voltage sent then and the measurement the device
    reported for that instant (row 0: a SAMPLE before the first set-point). ``lead_in``
    periods of 0 V go first, unrecorded: the run then starts at that time of the
    device's clock (a vibration of the rig is not in phase with the test sequencer).
    """
    config = dataclasses.replace(config, clock="lockstep", watchdog=0.0)
    device = VirtualGimbal(config)
    period = config.period
    session = _LockstepSession(device, period)
    resolution = 2.0 * np.pi / device.counts_per_rev
    lsb = device.amps_per_count

    def measured(t: p.Telemetry) -> tuple[float, float, float]:
        g = getattr(t, axis)
        return g.position_counts * resolution, g.rate, g.current_counts * lsb

    for _ in range(lead_in):
        session.telemetry(MT.SETPOINT, p.SETPOINT.pack(0.0, 0.0))
    rows = [measured(session.telemetry(MT.SAMPLE))]
    for v in volts[:-1]:
        pair = (v, 0.0) if axis == "inner" else (0.0, v)
        rows.append(measured(session.telemetry(MT.SETPOINT, p.SETPOINT.pack(*pair))))
    session.request(MT.DISABLE)
    data = np.array(rows)
    time = np.arange(len(volts)) * period
    return Run(name, time, np.asarray(volts, dtype=float), data[:, 0], data[:, 1], data[:, 2])


def record_step_tests(config: DeviceConfig, axis: str, tests: Sequence[StepTest],
                      tail: float = 0.3, lead_in: float = 0.0) -> list[Run]:
    """Record each step test on a freshly booted device.

    Run ``k`` draws its sensor noise from seed ``config.seed * 1000 + k`` (independent
    noise per run) and, with ``lead_in`` > 0 (s), starts after a lead-in at 0 V drawn
    uniformly from ``[0, lead_in)`` with the same seed.
    """
    runs = []
    for k, test in enumerate(tests):
        seed = config.seed * 1000 + k
        cfg = dataclasses.replace(config, seed=seed)
        periods = int(np.random.default_rng(seed).uniform(0.0, lead_in) / config.period) \
            if lead_in > 0 else 0
        runs.append(record(cfg, axis, voltages(test, config.period, tail),
                           f"{axis}_step_{k:02d}_{test.amplitude:+.2f}V.csv", periods))
    return runs
