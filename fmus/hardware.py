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
from hardware.link import GimbalLink, LinkError, LinkFailure
from models.sensors import counts_to_amps, counts_to_radians

CHANNELS = ("inner", "outer")


class HardwareSlave(DeclaredSlave):
    """Opens and handshakes in initialisation (never in the constructor); each step sends
    the set-points and reads the telemetry; any fault disables the drives, logs why and
    fails the step; terminate always disables the drives and closes the port."""

    link: GimbalLink | None = None
    _anchor: float | None = None  # wall time of simulated time 0 (s, perf_counter)

    def create(self):
        v = self.values
        link = GimbalLink(v["port"], v["baudrate"], v["timeout"], v["retries"],
                          v["max_bad_frames"])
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
        except LinkError as exc:
            link.disable(best_effort=True)
            link.close()
            raise RuntimeError(f"{self.SPEC.name}: {v['port']}: {exc}") from None
        self.log(f"{self.SPEC.name}: connected to device {info.device_id} (firmware "
                 f"{info.firmware}) on {v['port']}", Fmi2Status.ok, category="logAll")
        self.link = link
        self.telemetry = telemetry
        return _Session(link)

    def advance(self, current_time: float, step_size: float) -> None:
        """Apply the voltages now; return the gimbals' state at the end of the step.

        Real time passes on the rig: with ``realtime`` the step sends the set-points at
        once, waits until ``sample_lead`` before the step's end and then takes a SAMPLE,
        so the controller at the next point sees a measurement ``sample_lead`` old (one
        exchange per step would hand it one a whole step old: a period of delay in every
        loop, which the thesis's inner gimbal gains do not tolerate). With
        ``sample_lead = 0`` the SETPOINT reply is the output (short steps: at 1 kHz a step
        of delay is 1 ms). Against a lockstep device the SETPOINT reply already is the
        state a period later."""
        if self._anchor is None:  # the rig's absolute schedule starts with the first step
            self._anchor = time.perf_counter() - current_time
        period = self.values["period"]
        if abs(step_size - period) > 1e-9 * period:
            raise LinkError(LinkFailure.PROTOCOL, f"communication step {step_size:g} s "
                            f"differs from the configured period {period:g} s")
        try:
            self.telemetry = self.link.exchange(self.values["inner.voltage"],
                                                self.values["outer.voltage"])
            if self.values["realtime"] and self.values["sample_lead"] > 0:
                # on an absolute schedule, not relative to this call: a step that starts
                # late still samples on time
                wake = self._anchor + current_time + step_size - self.values["sample_lead"]
                remaining = wake - time.perf_counter()
                if remaining > 0:
                    time.sleep(remaining)
                self.telemetry = self.link.sample()
        except LinkError:
            self.link.disable(best_effort=True)
            raise

    def outputs(self) -> dict[str, Any]:
        info, t = self.link.info, self.telemetry
        out = {}
        for name, g in (("inner", t.inner), ("outer", t.outer)):
            out[f"{name}.position"] = counts_to_radians(g.position_counts, info.counts_per_rev)
            out[f"{name}.rate"] = g.rate
            out[f"{name}.current"] = counts_to_amps(g.current_counts, info.amps_per_count)
            out[f"{name}.applied_voltage"] = g.applied_voltage
        out["round_trip"] = self.link.last_round_trip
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


class _Session:
    """The base class keeps a 'model'; for the hardware it is the session (no state)."""

    def __init__(self, link: GimbalLink):
        self.link = link

    def get_state(self) -> tuple[float, ...]:
        return ()

    def set_state(self, state: tuple[float, ...]) -> None:
        pass
