"""The move to the start: before a hardware run's t = 0, each gimbal is brought to the
scenario's initial set point, at rest, held there by what its load needs (0 V without one;
docs/hardware.md, Approach).

A real rig rests wherever it was left (the virtual gimbal powers up mid-travel), while a
scenario starts its plants at rest where its set point starts: the thesis flare set point
(2.9)/(2.10) starts at an end of each gimbal's travel (Sect. 2.4.2), and the final
controllers command the full +-24 V (Sect. 2.2) at t = 0 to an error of a tenth of a radian.

The approach is a bounded position servo on the measured position, one per gimbal:

- a reference ``r`` leaves the start position towards the target at no more than
  ``rate_limit`` (the rate limit);
- the voltage is a PID on ``e = r - theta``, ``u = kP e + kI sum(e) T - kD dtheta/dt``, with
  the derivative taken from successive positions (see :data:`GAINS`), clamped to
  ``voltage_limit`` (``models.drive.clamp``, the integral clamped to it too: no wind-up),
  and folded back to ``voltage_limit * current_limit / |i|`` while the measured current
  ``i`` exceeds ``current_limit`` (the current cap);
- the integral is cleared when the error changes sign, up to the first change of sign once
  the reference is at the target (the arrival: what was built to break away and to follow
  the reference would carry the gimbal past it); from then on it is kept, since it is what
  holds the gimbal against a steady load (a harness spring, an imbalance);
- inside half the tolerance of the target, once the reference is there, the drive holds
  the integral alone (the hold band: no P and D, which would act on every encoder count),
  so the gimbal comes to rest held by what the load needs, 0 V without one;
- it is done when every gimbal has stayed within ``tolerance`` of its target, with a rate
  below :data:`REST_RATE`, for ``settle_time``; a last SETPOINT of each servo's command
  (the hold voltage that kept it there) then gives the state the scenario starts from. It
  is not 0 V: a gimbal a load pulls would be let go before the scenario's controllers
  take over, when the other FMUs have left initialisation (docs/hardware.md).

It refuses, drives off (the caller disables them), when a gimbal cannot get there: no
motion of ``stuck_distance`` for ``stuck_time`` outside the tolerance with the voltage at
its cap (stuck), more than ``timeout`` in all (the refusal says per gimbal what kept it:
never there, or there but pulled back or carried past, or not at rest), a target outside
the soft limits, or any device fault (a limit switch, over-current: the link raises). A
gimbal already within the tolerance and at rest at the first sample is not moved at all
(no SETPOINT beyond the first).

:class:`ApproachSettings` holds the defaults, once; the hardware FMU's ``approach.*``
parameters (fmus/catalog.py) and a scenario's ``[hardware.approach]`` table
(docs/scenarios.md) are generated from and checked against its fields.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path

from hardware import protocol as p
from hardware.errors import HardwareError
from models import drive
from models.sensors import Encoder

#: below this measured rate (rad/s) a gimbal counts as at rest (the rate filter's noise from
#: one encoder count, 47.9 µrad, in one 10 ms sample is 4.8 mrad/s times its gain beta = 0.1)
REST_RATE = 0.005

#: the servo's gains per gimbal: kP (V/rad), kI (V/(rad.s)), kD (V.s/rad), for a
#: well-damped linear loop on the thesis's motor parameters (Sect. 3.3.1, 3.4.1) with their
#: input filters (3.13)/(3.24) at the 10 ms period, checked in the virtual gimbal on the
#: non-linear models (3.11)-(3.29) with and without steady loads. The derivative is the
#: difference of successive positions: the device's alpha-beta rate lags too much to damp
#: the loop (figures and reasons: docs/hardware.md, Approach).
GAINS: Mapping[str, tuple[float, float, float]] = {
    "inner": (40.0, 80.0, 4.0),
    "outer": (80.0, 150.0, 12.0),
}


def _setting(default: float, unit: str, doc: str):
    return field(default=default, metadata={"unit": unit, "doc": doc})


@dataclass(frozen=True)
class ApproachSettings:
    """The bounds of the move to the start; the defaults are the project's (written only
    here).

    Attributes
    ----------
    voltage_limit : float
        Voltage cap of the move (V).
    current_limit : float
        Current cap (A): above it the voltage cap folds back in proportion.
    rate_limit : float
        Largest rate of the servo's reference (rad/s).
    tolerance : float
        Largest distance from the target that counts as there (rad).
    settle_time : float
        Time every gimbal must stay within the tolerance, at rest, before the scenario
        starts (s).
    timeout : float
        Longest move; beyond it the move is refused (s).
    stuck_time : float
        Time without motion (less than ``stuck_distance``) outside the tolerance, with the
        voltage at its cap, after which a gimbal counts as stuck (s).
    stuck_distance : float
        Motion that counts as motion for ``stuck_time`` (rad).
    """

    voltage_limit: float = _setting(3.0, "V", "Voltage cap of the move to the start "
                                    "(a stalled inner gimbal then draws 2.5 A of the 4.095 A "
                                    "sensor range, Sect. 2.2)")
    current_limit: float = _setting(2.0, "A", "Current cap of the move to the start: above "
                                    "it the voltage cap folds back in proportion")
    rate_limit: float = _setting(0.1, "rad/s", "Largest rate of the move to the start "
                                 "(its reference's)")
    tolerance: float = _setting(2.5e-4, "rad", "Largest distance from the start position "
                                "that counts as there (about 5 encoder counts)")
    settle_time: float = _setting(0.2, "s", "Time within the tolerance, at rest, before the "
                                  "scenario starts")
    timeout: float = _setting(30.0, "s", "Longest move to the start; beyond it the run is "
                              "refused, drives off")
    stuck_time: float = _setting(2.0, "s", "No motion for this long outside the tolerance, "
                                 "at the voltage cap: the gimbal is stuck, the run is "
                                 "refused, drives off")
    stuck_distance: float = _setting(5e-4, "rad", "Motion that counts as motion for "
                                     "stuck_time")

    def __post_init__(self):
        problems = self.problems()
        if problems:
            raise ValueError("; ".join(problems))

    def problems(self) -> list[str]:
        """Why these settings cannot be used (every one), or an empty list."""
        out = []
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) or \
                    not math.isfinite(value) or value <= 0:
                out.append(f"{f.name}: expected a positive number, got {value!r}")
        if not out and self.voltage_limit > drive.VOLTAGE_LIMIT:
            out.append(f"voltage_limit: {self.voltage_limit:g} V is above the drive's "
                       f"{drive.VOLTAGE_LIMIT:g} V")
        return out

    @classmethod
    def from_values(cls, values: Mapping[str, float], prefix: str = "approach.") -> \
            ApproachSettings:
        """The settings from the hardware FMU's parameter values (``approach.<field>``)."""
        return cls(**{f.name: float(values[prefix + f.name]) for f in fields(cls)})


def setting_fields() -> tuple:
    """The fields of :class:`ApproachSettings`: name, default, ``metadata`` unit and doc."""
    return fields(ApproachSettings)


class ApproachError(HardwareError):
    """The move to the start is refused: the gimbals cannot get there (the message says
    why). The caller turns the drives off."""


@dataclass
class ApproachTrace:
    """The move's trace, one row per sample: kept apart from the scenario's rows
    (``DIR/approach.csv``), filled as the move goes, so that a refused move leaves it too.

    Attributes
    ----------
    columns : tuple of str
        ``time`` (s from the first sample) and per gimbal moved ``<axis>.position``,
        ``.reference``, ``.target`` (rad), ``.voltage`` (V, the command after that sample)
        and ``.current`` (A).
    rows : list of tuple of float
    """

    columns: tuple[str, ...] = ()
    rows: list[tuple[float, ...]] = field(default_factory=list)

    def write_csv(self, path: str | Path) -> None:
        """The trace as CSV (SI units); the directory is created if needed."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f)
            writer.writerow(self.columns)
            writer.writerows([repr(float(v)) for v in row] for row in self.rows)


@dataclass
class ApproachResult:
    """What the move did.

    Attributes
    ----------
    duration : float
        Time from the first sample to the last (s): steps times the period.
    error : dict of str to float
        Target minus position at the end, per gimbal moved (rad).
    start : dict of str to float
        Position at the first sample, per gimbal moved (rad).
    moved : bool
        False when every gimbal was already there (no SETPOINT beyond the first).
    telemetry : Telemetry
        The last sample: the state the scenario starts from.
    """

    duration: float
    error: dict[str, float]
    start: dict[str, float]
    moved: bool
    telemetry: p.Telemetry


class _Servo:
    """One gimbal's bounded position servo (the module docstring's law)."""

    def __init__(self, axis: str, target: float, start: float, settings: ApproachSettings,
                 period: float):
        self.axis, self.target, self.start, self.reference = axis, target, start, start
        self.kp, self.ki, self.kd = GAINS[axis]
        self.s, self.period = settings, period
        self.integral = 0.0       # V
        self.last_error = 0.0     # rad
        self.last_position = start  # rad, the previous sample's (the derivative's)
        self.holding = False      # past the arrival's change of sign: the integral is kept
        self.voltage = 0.0        # V, the last command
        self.limit = settings.voltage_limit  # V, the cap of the last command
        self.last_motion = start  # rad, where it was when it last moved
        self.still_for = 0.0      # s without motion outside the tolerance
        self.there_for = 0.0      # s within the tolerance at rest
        self.reached_at: float | None = None  # s, when it first came within the tolerance
        self.clock = 0.0          # s since the first sample

    def command(self, position: float, current: float) -> float:
        s, h = self.s, self.period
        step = s.rate_limit * h
        self.reference += max(-step, min(step, self.target - self.reference))
        limit = s.voltage_limit
        if abs(current) > s.current_limit:
            limit *= s.current_limit / abs(current)
        self.limit = limit
        rate = (position - self.last_position) / h
        self.last_position = position
        arrived = self.reference == self.target
        e = self.reference - position
        if arrived and abs(e) <= 0.5 * s.tolerance:
            self.voltage = drive.clamp(self.integral, limit)  # the hold band
            return self.voltage
        if e * self.last_error < 0.0 and not self.holding:
            self.integral = 0.0   # crossed: what was built to break away would overshoot
            self.holding = arrived
        self.last_error = e
        self.integral = drive.clamp(self.integral + self.ki * e * h, limit)
        self.voltage = drive.clamp(self.kp * e + self.integral - self.kd * rate, limit)
        return self.voltage

    def observe(self, position: float, rate: float) -> None:
        """Update the settle and stuck clocks with a new sample; raise when stuck."""
        s, h = self.s, self.period
        self.clock += h
        there = abs(self.target - position) <= s.tolerance
        if there and self.reached_at is None:
            self.reached_at = self.clock
        self.there_for = self.there_for + h if there and abs(rate) <= REST_RATE else 0.0
        saturated = abs(self.voltage) >= 0.999 * self.limit
        if there or abs(position - self.last_motion) >= s.stuck_distance:
            self.last_motion, self.still_for = position, 0.0
            return
        if not saturated:  # the integral is still building: not yet all it can do
            return
        self.still_for += h
        if self.still_for >= s.stuck_time:
            raise ApproachError(
                f"{self.axis} gimbal stuck at {position:.5f} rad: less than "
                f"{s.stuck_distance * 1e3:g} mrad of motion in {s.stuck_time:g} s with "
                f"{self.voltage:+.2f} V, {abs(self.target - position) * 1e3:.2f} mrad from "
                f"its start position {self.target:.5f} rad")

    def shortfall(self, position: float, rate: float) -> str:
        """What kept this gimbal from settling, for the refusal when time runs out."""
        s = self.s
        away = self.target - position
        tolerance = f"{s.tolerance * 1e3:g} mrad"
        if abs(away) <= s.tolerance:
            if self.there_for > 0.0:
                return f"{self.axis} there"
            return (f"{self.axis} within {tolerance}, but not at rest for {s.settle_time:g} s "
                    f"(moving at {abs(rate) * 1e3:.1f} mrad/s)")
        if self.reached_at is None:
            return f"{self.axis} {abs(away) * 1e3:.2f} mrad away, never within {tolerance}"
        how = "pulled back" if away * (self.target - self.start) > 0 else "carried past"
        return (f"{self.axis} reached it at {self.reached_at:.1f} s, but did not stay within "
                f"{tolerance}: {how} by {abs(away) * 1e3:.2f} mrad, with {self.voltage:+.2f} V "
                "at the end")


def plan_problems(targets: Mapping[str, float],
                  soft_limits: Mapping[str, tuple[float, float]]) -> list[str]:
    """Why the targets cannot be approached at all (outside the soft limits), or []."""
    out = []
    for axis, target in targets.items():
        lower, upper = soft_limits[axis]
        if not (math.isfinite(target) and lower <= target <= upper):
            out.append(f"{axis} start position {target!r} rad is outside the soft limits "
                       f"[{lower:.5f}, {upper:.5f}] rad")
    return out


def approach(link, first: p.Telemetry, targets: Mapping[str, float],
             settings: ApproachSettings, period: float, realtime: bool,
             trace: ApproachTrace | None = None,
             clock: Callable[[], float] = time.perf_counter,
             sleep: Callable[[float], None] = time.sleep,
             on_sample: Callable[[tuple[str, ...], tuple[float, ...]], None] | None = None
             ) -> ApproachResult:
    """Bring the gimbals in ``targets`` to their targets (the move of the module docstring).

    Parameters
    ----------
    link : hardware.link.GimbalLink
        A configured, enabled session (its ``info`` known from the handshake).
    first : Telemetry
        The first sample (after ENABLE, at 0 V).
    targets : mapping of str to float
        Start position per gimbal to move (rad), ``"inner"``/``"outer"``; a gimbal left out
        is held at 0 V.
    settings : ApproachSettings
    period : float
        The control period (s): one SETPOINT per period.
    realtime : bool
        Pace the SETPOINTs on an absolute schedule of ``period`` (a real-time device);
        False: one after the other (a lockstep device steps a period per SETPOINT).
    trace : ApproachTrace, optional
        Filled with the move's samples as they come (kept when the move is refused).
    clock, sleep : callable
        The wall clock and sleep (s), injectable for tests.
    on_sample : callable, optional
        ``on_sample(columns, row)`` with each row of the trace as it comes (a live view;
        it must return at once).

    Returns
    -------
    ApproachResult

    Raises
    ------
    ApproachError
        The gimbals cannot get there (the drives are still on: the caller disables them).
    hardware.link.LinkError
        A device fault (limit switch, over-current...) or a link failure.
    """
    encoder = Encoder(link.info.counts_per_rev)
    amps = link.info.amps_per_count
    axes = [a for a in ("inner", "outer") if a in targets]
    trace = trace if trace is not None else ApproachTrace()
    trace.columns = ("time", *(f"{a}.{c}" for a in axes for c in
                               ("position", "reference", "target", "voltage", "current")))

    def state(t: p.Telemetry, axis: str) -> tuple[float, float, float]:
        g = getattr(t, axis)
        return encoder.position(g.position_counts), g.rate, g.current_counts * amps

    start = {a: state(first, a)[0] for a in axes}
    servos = {a: _Servo(a, targets[a], start[a], settings, period) for a in axes}

    def record(k: int, t: p.Telemetry) -> None:
        row: list[float] = [k * period]
        for a in axes:
            position, _, current = state(t, a)
            sv = servos[a]
            row += [position, sv.reference, sv.target, sv.voltage, current]
        trace.rows.append(tuple(row))
        if on_sample is not None:
            on_sample(trace.columns, trace.rows[-1])

    def result(k: int, t: p.Telemetry, moved: bool) -> ApproachResult:
        error = {a: targets[a] - state(t, a)[0] for a in axes}
        return ApproachResult(k * period, error, start, moved, t)

    telemetry = first
    record(0, telemetry)
    if all(abs(targets[a] - state(first, a)[0]) <= settings.tolerance and
           abs(state(first, a)[1]) <= REST_RATE for a in axes):
        return result(0, telemetry, False)
    steps = math.ceil(settings.timeout / period)
    settle = round(settings.settle_time / period)
    anchor = clock()
    for k in range(1, steps + 1):
        voltages = {}
        for a in axes:
            position, _, current = state(telemetry, a)
            voltages[a] = servos[a].command(position, current)
        # settled: this last SETPOINT holds each gimbal with what held it for settle_time
        done = all(sv.there_for >= settle * period - 1e-9 for sv in servos.values())
        if realtime:
            remaining = anchor + k * period - clock()
            if remaining > 0:
                sleep(remaining)
        telemetry = link.exchange(voltages.get("inner", 0.0), voltages.get("outer", 0.0))
        record(k, telemetry)
        if done:
            return result(k, telemetry, True)
        for a in axes:
            position, rate, _ = state(telemetry, a)
            servos[a].observe(position, rate)
    why = "; ".join(servos[a].shortfall(*state(telemetry, a)[:2]) for a in axes)
    raise ApproachError(f"the gimbals did not settle at their start positions within "
                        f"{settings.timeout:g} s: {why}")
