"""Step tests for calibration, and their recording on the virtual gimbal in-process.

:func:`step_tests` designs the identification experiment (the thesis's step tests, Sect.
3.3: +A, the voltage removed, -A, removed) at several amplitudes. :func:`record` plays a
voltage sequence to a :class:`hardware.device.VirtualGimbal` in lockstep, in-process,
through :class:`hardware.link.GimbalLink` over a ``virtual://`` port
(hardware/virtual_port.py): the protocol client of the hardware FMU, on a fake clock. It
returns the measured-data run (encoder position, filtered rate, current-sensor reading).
The tests and the benchmark use it (:func:`record_virtual_step_tests`); ``gimbal loop``
records through the real path instead (the step-test scenario against ``gimbal emulate``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from calibration.data import Run
from controllers.excitation import StepTest
from hardware import protocol as p
from hardware.device import DeviceConfig, VirtualGimbal
from hardware.link import GimbalLink, LinkError
from hardware.virtual_port import FakeClock, registered
from models.drive import VOLTAGE_LIMIT
from models.sensors import counts_to_amps, counts_to_radians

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


def _configuration(period: float) -> p.Configuration:
    """CONFIGURE for a step test: the period (s), no watchdog, the drive's voltage limit,
    soft limits that never act."""
    return p.Configuration(round(period * 1e6), 0, VOLTAGE_LIMIT, *WIDE_LIMITS, *WIDE_LIMITS)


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
    clock = FakeClock(0.0)  # lockstep: the device's time is the simulated time
    device = VirtualGimbal(config, now=clock())
    # the device's own scales, not HELLO_REPLY's float32 current resolution: the recorded
    # runs stay those calibrated so far
    counts_per_rev, amps_per_count = device.counts_per_rev, device.amps_per_count

    def measured(t: p.Telemetry) -> tuple[float, float, float]:
        g = getattr(t, axis)
        return (counts_to_radians(g.position_counts, counts_per_rev), g.rate,
                counts_to_amps(g.current_counts, amps_per_count))

    with registered(device, clock) as url:
        link = GimbalLink(url, clock=clock)
        link.open()
        try:
            link.handshake()
            link.configure(_configuration(config.period))
            link.enable()
            for _ in range(lead_in):
                link.exchange(0.0, 0.0)
            rows = [measured(link.sample())]
            for v in volts[:-1]:
                pair = (v, 0.0) if axis == "inner" else (0.0, v)
                rows.append(measured(link.exchange(*pair)))
            link.disable()
        except LinkError as exc:
            raise RuntimeError(f"virtual gimbal: {exc}; log: {device.drain_log()}") from exc
        finally:
            link.close()
    data = np.array(rows)
    time = np.arange(len(volts)) * config.period
    return Run(name, time, np.asarray(volts, dtype=float), data[:, 0], data[:, 1], data[:, 2])


def record_virtual_step_tests(config: DeviceConfig, axis: str, tests: Sequence[StepTest],
                              tail: float = 0.3, lead_in: float = 0.0) -> list[Run]:
    """Record each step test in-process, on a freshly booted virtual gimbal in lockstep
    (:func:`record`; ``orchestration.loop.record_step_tests`` records them against
    ``gimbal emulate`` instead).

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
