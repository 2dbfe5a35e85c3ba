"""GimbalHardware: the FMU that replaces both plant FMUs by the real gimbals (or the virtual
gimbal) over the serial link. Same variable names as the plants, one channel per gimbal:
``inner.voltage`` in, ``inner.position``, ``inner.rate``, ``inner.current``,
``inner.applied_voltage`` out, and the same for ``outer``."""

from __future__ import annotations

import time
from typing import Any

from pythonfmu.enums import Fmi2Status

from fmus.base import DeclaredSlave
from hardware import protocol as p
from hardware.approach import (
    ApproachError,
    ApproachResult,
    ApproachSettings,
    ApproachTrace,
    approach,
    plan_problems,
)
from hardware.device_clock import SAMPLE_DEVICE_TIME, SETPOINT_DEVICE_TIME, DeviceClock
from hardware.link import (
    COUNTERS,
    FAULT_OUTPUT,
    STATUS_OUTPUT,
    GimbalLink,
    LinkError,
    LinkFailure,
    counter_output,
)
from hardware.link_defaults import ANCHOR_SLACK
from measures.accuracy import MEASURED_AT
from models.sensors import counts_to_amps, counts_to_radians

CHANNELS = ("inner", "outer")
#: the tunable parameter that takes the link down (the scenario fault link_dropout)
LINK_DROPOUT = "link_dropout"

#: in-process observers of the move to the start: a host that runs this FMU in its own
#: interpreter (``gimbal run --monitor``, monitor/feed.py) appends ``f(columns, row)``, called
#: with each sample of the move as it comes (hardware/approach.py ``on_sample``)
APPROACH_OBSERVERS: list = []


def _sleep_until(wall: float) -> None:
    """Sleep until ``time.perf_counter()`` reaches ``wall`` (s); at once when past it."""
    remaining = wall - time.perf_counter()
    if remaining > 0:
        time.sleep(remaining)


def _schedule_problem(v) -> str | None:
    """Why the real-time schedule of the parameter values ``v`` cannot work, or None: the
    SETPOINT's ``send_offset`` must leave room before the SAMPLE ``sample_lead`` before the
    step's end."""
    if not (v["realtime"] and v["sample_lead"] > 0):
        return None
    room = v["period"] - v["sample_lead"]
    if 0.0 <= v["send_offset"] < room:
        return None
    return (f"send_offset {v['send_offset']:g} s: expected >= 0 and below period - "
            f"sample_lead ({room:g} s)")


def _approach_sample(columns: tuple[str, ...], row: tuple[float, ...]) -> None:
    for observer in APPROACH_OBSERVERS:
        observer(columns, row)


class HardwareSlave(DeclaredSlave):
    """Opens and handshakes in initialisation (never in the constructor); each step sends
    the set-points and reads the telemetry; any fault disables the drives, logs why and
    fails the step; terminate always disables the drives and closes the port."""

    link: GimbalLink | None = None
    approach: ApproachResult | None = None
    _anchor: float | None = None  # wall time of simulated time 0 (s, perf_counter)
    _dropout: list | None = None  # link_dropout: [its wall start (s), steps dropped]
    _sample_time: float = float("nan")  # simulated time the outputs' state was measured (s)
    _device_clock: DeviceClock | None = None  # from the first step's SETPOINT
    _device_times: tuple[float, float] = (float("nan"), float("nan"))  # setpoint, sample (s)

    def create(self):
        """Open, handshake, configure, enable; then the move to the start
        (hardware/approach.py) of every channel whose ``<channel>.approach`` is true, in
        initialisation mode, before the first step (the master's real-time schedule starts
        after it). Its trace goes to ``approach.file``; its duration and final errors are
        outputs. Any failure or refusal disables the drives and closes the port."""
        v = self.values
        problem = _schedule_problem(v)
        if problem is not None:  # before the port is opened and anything moves
            raise RuntimeError(f"{self.SPEC.name}: {problem} (nothing was moved)")
        targets = {ch: v[f"{ch}.approach_target"] for ch in CHANNELS if v[f"{ch}.approach"]}
        soft = {ch: (v[f"{ch}.soft_lower"], v[f"{ch}.soft_upper"]) for ch in CHANNELS}
        try:
            settings = ApproachSettings.from_values(v)
        except ValueError as exc:
            raise RuntimeError(f"{self.SPEC.name}: approach settings: {exc}") from None
        problems = plan_problems(targets, soft)
        if problems:
            raise RuntimeError(f"{self.SPEC.name}: no move to the start: " + "; ".join(problems)
                               + " (nothing was moved)")
        link = GimbalLink(v["port"], v["baudrate"], v["timeout"], v["retries"],
                          v["max_bad_frames"])
        trace = ApproachTrace()
        try:
            link.open()
            info = link.handshake()
            link.disable()
            link.configure(p.Configuration(
                round(v["period"] * 1e6), round(v["watchdog"] * 1e6), v["voltage_limit"],
                v["inner.soft_lower"], v["inner.soft_upper"], v["outer.soft_lower"],
                v["outer.soft_upper"]))
            link.clear_fault()
            link.enable()
            telemetry = link.exchange(0.0, 0.0)  # first sample, drives on at 0 V
            self.log(f"{self.SPEC.name}: connected to device {info.device_id} (firmware "
                     f"{info.firmware}) on {v['port']}", Fmi2Status.ok, category="logAll")
            moved = approach(link, telemetry, targets, settings, v["period"], v["realtime"],
                             trace, on_sample=_approach_sample if APPROACH_OBSERVERS else None)
        except (LinkError, ApproachError) as exc:
            link.disable(best_effort=True)
            link.close()
            what = "move to the start refused" if isinstance(exc, ApproachError) or trace.rows \
                else None
            raise RuntimeError(f"{self.SPEC.name}: {v['port']}: "
                               + (f"{what}: " if what else "") + f"{exc}; drives off") from None
        finally:
            if v["approach.file"] and trace.rows:
                trace.write_csv(v["approach.file"])
        self.log(f"{self.SPEC.name}: {describe(moved, targets, settings)}", Fmi2Status.ok,
                 category="logAll")
        self.link = link
        self.telemetry = moved.telemetry
        self.approach = moved
        return _Session(link)

    def _build_for_initialization(self) -> None:
        """Connect (and move to the start) once, in exitInitializationMode, never on a read:
        until then the measured outputs are NaN (docs/fmu_hosts.md)."""

    def advance(self, current_time: float, step_size: float) -> None:
        """Apply the voltages now; return the gimbals' state at the end of the step.

        Real time passes on the rig: with ``realtime`` the step sends the set-points
        ``send_offset`` after its scheduled start on the rig's own schedule (each voltage
        then acts for one period), waits until ``sample_lead`` before the step's end and
        then takes a SAMPLE,
        so the controller at the next point sees a measurement ``sample_lead`` old (one
        exchange per step would hand it one a whole step old: a period of delay in every
        loop, which the thesis's inner gimbal gains do not tolerate). With
        ``sample_lead = 0`` the SETPOINT reply is the output (short steps: at 1 kHz a step
        of delay is 1 ms). Against a lockstep device the SETPOINT reply already is the
        state a period later."""
        v = self.values
        # the rig's absolute schedule, from the first step: a step that starts more than
        # ANCHOR_SLACK earlier moves it (a first step held up by one-off costs would delay
        # every later exchange); a late step never moves it
        start = time.perf_counter() - current_time
        if self._anchor is None or start < self._anchor - ANCHOR_SLACK:
            self._anchor = start
        period = v["period"]
        if abs(step_size - period) > 1e-9 * period:
            raise LinkError(LinkFailure.PROTOCOL, f"communication step {step_size:g} s "
                            f"differs from the configured period {period:g} s")
        scheduled = v["realtime"] and v["sample_lead"] > 0  # checked in create
        if v[LINK_DROPOUT]:
            # the link is down: nothing is sent and the outputs hold. The k-th dropped step
            # ends no earlier than k periods after the dropout began on the wall clock, so
            # that the device's watchdog sees the whole silence also when the master is
            # behind its real-time schedule (or does not pace at all)
            now = time.perf_counter()
            if self._dropout is None:
                self._dropout = [now, 0]
            self._dropout[1] += 1
            _sleep_until(self._dropout[0] + self._dropout[1] * step_size)
            return
        self._dropout = None
        try:
            if scheduled:
                # the SETPOINT and the SAMPLE on the rig's absolute schedule, not relative to
                # this call: the device applies a voltage when it arrives, so voltages sent
                # a period apart act for a period each, and a step that starts late still
                # samples on time
                _sleep_until(self._anchor + current_time + v["send_offset"])
            sent = time.perf_counter()
            self.telemetry = self.link.exchange(v["inner.voltage"], v["outer.voltage"])
            received = time.perf_counter()
            if self._device_clock is None:
                self._device_clock = DeviceClock()
            setpoint_at = self._device_clock.seconds(self.telemetry.device_time_us)
            if scheduled:
                _sleep_until(self._anchor + current_time + step_size - v["sample_lead"])
                sent = time.perf_counter()
                self.telemetry = self.link.sample()
                received = time.perf_counter()
            self._device_times = (setpoint_at,
                                  self._device_clock.seconds(self.telemetry.device_time_us))
        except LinkError:
            self.link.disable(best_effort=True)
            raise
        # when the state in the outputs was measured, in simulated time: in real time the
        # middle of the exchange that brought it (the device measures as it answers); a
        # lockstep device's reply is its state a period on
        self._sample_time = ((sent + received) / 2 - self._anchor if v["realtime"]
                             else current_time + step_size)

    def outputs(self) -> dict[str, Any]:
        info, t = self.link.info, self.telemetry
        out = {}
        for name, g in (("inner", t.inner), ("outer", t.outer)):
            out[f"{name}.position"] = counts_to_radians(g.position_counts, info.counts_per_rev)
            out[f"{name}.rate"] = g.rate
            out[f"{name}.current"] = counts_to_amps(g.current_counts, info.amps_per_count)
            out[f"{name}.applied_voltage"] = g.applied_voltage
        out["round_trip"] = self.link.last_round_trip
        out[MEASURED_AT] = self._sample_time
        out[SETPOINT_DEVICE_TIME], out[SAMPLE_DEVICE_TIME] = self._device_times
        out[STATUS_OUTPUT], out[FAULT_OUTPUT] = t.status, t.fault
        stats = self.link.stats
        for counter in COUNTERS:
            out[counter_output(counter)] = getattr(stats, counter)
        out["approach_duration"] = self.approach.duration
        for name in CHANNELS:
            out[f"{name}.approach_error"] = self.approach.error.get(name, float("nan"))
        return out

    def terminate(self):
        if self.link is not None:
            self.link.disable(best_effort=True)
            stats = self.link.stats
            self.log(f"{self.SPEC.name}: link: {stats.exchanges} exchanges, {stats.bad_frames} "
                     f"corrupted frames, {stats.retransmissions} retransmissions, "
                     f"{stats.late_replies} late replies used, {stats.duplicate_replies} "
                     "duplicate replies discarded; drives disabled, port closed",
                     Fmi2Status.ok, category="logAll")
            for _, text in stats.events:
                self.log(f"{self.SPEC.name}: device event {text}", Fmi2Status.ok,
                         category="logAll")
            self.link.close()
            self.link = None
        super().terminate()

    def _get_fmu_state(self):
        # canGetAndSetFMUstate is false; a host that calls anyway gets an error log, not an
        # exception (which pythonfmu would turn into a corrupted interpreter, fmus/base.py)
        self.log("GimbalHardware cannot save or restore its state (no rollback)",
                 Fmi2Status.error)
        return {}

    def _set_fmu_state(self, state):
        self.log("GimbalHardware cannot save or restore its state (no rollback)",
                 Fmi2Status.error)


def describe(result: ApproachResult, targets: dict[str, float],
             settings: ApproachSettings) -> str:
    """One line on the move to the start, for the log."""
    if not targets:
        return "no move to the start (no channel asks for one)"
    where = ", ".join(f"{ch} {result.start[ch]:.5f} -> {targets[ch]:.5f} rad (final error "
                      f"{result.error[ch] * 1e3:+.3f} mrad)" for ch in targets)
    if not result.moved:
        return f"move to the start: none needed, already there: {where}"
    return (f"move to the start: {where} in {result.duration:.2f} s (caps "
            f"{settings.voltage_limit:g} V, {settings.current_limit:g} A, "
            f"{settings.rate_limit:g} rad/s)")


class _Session:
    """The base class keeps a 'model'; for the hardware it is the session (no state)."""

    def __init__(self, link: GimbalLink):
        self.link = link

    def get_state(self) -> tuple[float, ...]:
        return ()

    def set_state(self, state: tuple[float, ...]) -> None:
        pass
