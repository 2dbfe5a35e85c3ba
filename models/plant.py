"""The common frame of every gimbal plant: commanded voltage in, position, rate and
current out, stepped over communication intervals with the voltage held.

All plants start with the thesis input chain: the commanded voltage ``u_i`` (clamped to the
drive's +-24 V) passes a first-order low-pass filter, (3.13)/(3.24), whose output ``u_f`` is
state 0; a dead-zone gate, (3.14)/(3.25), passes ``u_f`` only when it exceeds the break-away
voltage. Within one interval ``u_i`` is constant, so ``u_f(t) = u_i + (u_f(0) - u_i)
e^{-a t}`` is known in closed form and the instants where the gate opens or closes are
computed exactly; the interval is split there, so the integrator never steps across a
discontinuity of the gate.
"""

from __future__ import annotations

import bisect
import math
from abc import ABC, abstractmethod
from collections import deque

from models.drive import clamp
from models.effects import Effects
from models.functions import dead_zone_gate
from models.integrator import ExponentialIntegrator
from models.params import ParameterSet

# Internal step of the non-linear plants. The armature (L/R ~ 0.1 ms) is solved exactly by
# the exponential integrator; the step only has to follow the input filter (8-16 ms) and the
# non-linear torques, the stiffest being the inner gimbal's omega^2 brake (3.18). The error
# is second order in the step. The rule: the step keeps the position error of the thesis
# step test (against solve_ivp) below 1 % of the 2 mrad accuracy goal on both gimbals
# (tests/models/test_plants.py checks it; docs/performance.md has the measured errors and costs).
DEFAULT_MAX_STEP = 1e-3


def threshold_crossings(u_f0: float, u_i: float, a: float, levels: tuple[float, ...],
                        duration: float) -> list[float]:
    """Instants in ``(0, duration)`` where the filtered voltage crosses ``+-level``.

    Parameters
    ----------
    u_f0 : float
        Filter output at the start of the interval (V).
    u_i : float
        Filter input, constant over the interval (V).
    a : float
        Filter pole, 2 pi f_c (1/s).
    levels : tuple of float
        Positive thresholds (V): the dead zone, and for the outer gimbal the voltage
        bands of (3.29).
    duration : float
        Interval length (s).

    Returns
    -------
    list of float
        Sorted crossing times (s); ``u_f`` is monotonic, so each level is crossed at most
        once in each sign.
    """
    span = u_f0 - u_i
    if span == 0.0:
        return []
    times = []
    for magnitude in levels:
        for level in (magnitude, -magnitude):
            ratio = (level - u_i) / span  # e^{-a t} at the crossing
            if 0.0 < ratio < 1.0:
                t = -math.log(ratio) / a
                if 0.0 < t < duration:
                    times.append(t)
    return sorted(times)


class Plant(ABC):
    """A gimbal plant: commanded voltage in; position, rate and current out.

    Parameters
    ----------
    params : ParameterSet
        The gimbal's parameter file (``models/data/inner.toml`` or a calibrated one).
    max_step : float
        Largest internal step (s).

    Notes
    -----
    Subclasses provide the linear part per gate mode, the scalar non-linear forcing and the
    outputs; this class owns the voltage clamp, the exact gate timing and the state.
    """

    #: "nonlinear", "simplified" or "linear"
    kind: str = ""
    #: names of the entries of :meth:`get_state`, for FMU state and diagnostics
    state_names: tuple[str, ...] = ()

    def __init__(self, params: ParameterSet, max_step: float = DEFAULT_MAX_STEP):
        self.params = params
        self.axis = params.meta.get("axis", "")
        self.voltage_limit = params.value("drive.voltage_limit")
        self.filter_pole = 2.0 * math.pi * params.value("input.filter_hz")
        self.dead_zone = self._dead_zone()
        self.lower = params.value("travel.lower")
        self.upper = params.value("travel.upper")
        self.effects = Effects.of(params)
        self.input_delay = self.effects.input_delay
        # a clock is kept (and saved in the state) when an effect needs time
        self.keeps_clock = self.input_delay > 0.0 or self.effects.has_clock
        self._time_torque = 0.0  # time-dependent effect torque over the current step (N.m)
        self._check_parameters()
        self.max_step = min(max_step, self.stable_step())
        self.integrator = ExponentialIntegrator(
            self._linear_parts(), self._input_vector(), self._forcing_index(), self.max_step)
        self._levels = self._voltage_levels()
        self._u = 0.0          # commanded voltage of the current interval (after the clamp)
        self._gate_open = False
        self._segment_u_a = 0.0  # applied voltage at the middle of the current segment
        self._edges_by_gate = {g: self._switch_edges(g) for g in (False, True)}
        self._edges = self._edges_by_gate[False]
        self._region: tuple[int, ...] = ()
        self.x: list[float] = []
        self.reset(self.lower)

    #: how far beyond the travel a plant may start (rad): pressed against an end stop
    START_MARGIN = 0.01
    #: whether the model sums torques (the torque effects of models/effects.py need it)
    has_torque_balance = False

    def stable_step(self) -> float:
        """Largest internal step (s) the explicit treatment of the forcing resolves (steep
        smoothed friction, stiff position-dependent torques); the plant uses the smaller of
        this and its ``max_step``. Models without such terms: infinite."""
        return math.inf

    def _check_parameters(self) -> None:
        """Reject values no gimbal can have, naming the parameter file and key."""
        problems = []
        if not self.voltage_limit > 0:
            problems.append(f"drive.voltage_limit = {self.voltage_limit!r} must be positive")
        if not self.filter_pole > 0:
            problems.append("input.filter_hz must be positive")
        if not self.dead_zone >= 0:
            problems.append(f"input.dead_zone = {self.dead_zone!r} must be >= 0")
        if not self.lower < self.upper:
            problems.append(f"travel.lower = {self.lower!r} must be below "
                            f"travel.upper = {self.upper!r}")
        if self.effects.has_torque and not self.has_torque_balance:
            problems.append(f"the torque effects {', '.join(self.effects.names)} need a model "
                            f"with a torque balance; the {self.kind} model has none")
        if self.input_delay < 0:
            problems.append(f"effects.input_delay.delay = {self.input_delay!r} must be >= 0")
        problems += self._check_model_parameters()
        if problems:
            raise ValueError(f"{self.params.origin}: " + "; ".join(problems))

    def _check_model_parameters(self) -> list[str]:
        """Problems with the parameters of a subclass's own equations."""
        return []

    def _check_start(self, position: float) -> float:
        position = float(position)
        if not (self.lower - self.START_MARGIN <= position <= self.upper + self.START_MARGIN):
            raise ValueError(f"initial position {position!r} rad is outside the travel "
                             f"[{self.lower}, {self.upper}] rad of the {self.axis} gimbal")
        return position

    # -- what subclasses define ------------------------------------------------------
    def _dead_zone(self) -> float:
        return self.params.value("input.dead_zone")

    def _voltage_levels(self) -> tuple[float, ...]:
        """``|u_f|`` levels where the model changes: the interval is split there."""
        return (self.dead_zone,) if self.dead_zone > 0.0 else ()

    @abstractmethod
    def _linear_parts(self) -> dict[bool, list[list[float]]]:
        """Linear part ``A`` by gate mode (True: the gate passes ``u_f``)."""

    @abstractmethod
    def _input_vector(self) -> list[float]:
        """``b``: how the commanded voltage enters (through the input filter)."""

    @abstractmethod
    def _forcing_index(self) -> int:
        """State equation the scalar non-linear forcing enters."""

    @abstractmethod
    def forcing(self, x: list[float]) -> float:
        """The scalar non-linear forcing at state ``x`` (gate mode ``_gate_open``, branches
        of ``_region``)."""

    def reset(self, position: float) -> None:
        """Put the plant at rest at ``position`` (rad) with no voltage applied (and no
        delayed voltage on its way)."""
        self._reset_delay()
        self._reset_state(self._check_start(position))

    @abstractmethod
    def _reset_state(self, position: float) -> None:
        """Set the model's states to rest at ``position`` (rad, already checked)."""

    #: ``h(x)`` called at the start of each internal step, or None (models with memory
    #: update it there)
    on_substep = None

    #: ``g(x) -> x`` applied after each internal step, or None (plants without a stop
    #: torque hold their position inside the travel with it)
    constrain = None

    # -- regions of the piecewise forcing (see ExponentialIntegrator.advance) --------------
    def _switch_edges(self, gate_open: bool) -> tuple[tuple[int, tuple[float, ...]], ...]:
        """``((state index, edges), ...)``: where the forcing jumps, per gate mode."""
        return ()

    def region(self, x: list[float]) -> tuple[int, ...]:
        """Index of the band each switching variable is in (see ``_switch_edges``)."""
        return tuple(bisect.bisect_right(edges, x[i]) for i, edges in self._edges)

    def enter_region(self, region: tuple[int, ...]) -> None:
        """Freeze the branches the forcing uses to those of ``region``."""
        self._region = region

    @property
    def mode(self) -> bool:
        """Key of the linear part that applies (see :meth:`_linear_parts`): whether the
        dead-zone gate passes the voltage."""
        return self._gate_open

    def cross(self, x: list[float], x1: list[float]) -> tuple[list[float], tuple[int, ...]]:
        """At a region change located at ``x``: go on from ``x`` in the region the unsplit
        step ended in (``x1``'s)."""
        region = self.region(x1)
        self.enter_region(region)
        return x, region

    def switch_fraction(self, x0: list[float], x1: list[float]) -> float:
        """First fraction of the step ``x0 -> x1`` where a switching variable meets an edge."""
        first = 1.0
        for i, edges in self._edges:
            v0, v1 = x0[i], x1[i]
            if v0 == v1:
                continue
            low, high = (v0, v1) if v0 < v1 else (v1, v0)
            for e in edges:
                if low < e <= high:
                    first = min(first, (e - v0) / (v1 - v0))
        return first

    # -- outputs ------------------------------------------------------------------------
    @property
    @abstractmethod
    def position(self) -> float:
        """Gimbal position (rad), the encoder reading without quantisation."""

    @property
    @abstractmethod
    def rate(self) -> float:
        """Gimbal rate (rad/s)."""

    @property
    @abstractmethod
    def current(self) -> float:
        """Armature current (A)."""

    @property
    def applied_voltage(self) -> float:
        """Voltage after the input filter and the dead zone, ``u_a`` (V)."""
        return dead_zone_gate(self.x[0], self.dead_zone)

    @property
    def commanded_voltage(self) -> float:
        """Commanded voltage of the last step after the +-24 V clamp (V)."""
        return self._u

    # -- stepping -------------------------------------------------------------------------
    def clamp_voltage(self, voltage: float) -> float:
        """Clamp a commanded voltage to the drive's range (V); NaN is rejected."""
        if voltage != voltage:
            raise ValueError("commanded voltage is NaN")
        return clamp(voltage, self.voltage_limit)

    def step(self, voltage: float, dt: float) -> None:
        """Advance by ``dt`` seconds with ``voltage`` held (clamped to +-24 V).

        With the ``input_delay`` effect the voltage reaches the input filter ``d`` seconds
        later: the interval is split where a delayed command takes over.

        Parameters
        ----------
        voltage : float
            Commanded input voltage ``u_i`` (V).
        dt : float
            Interval length (s), > 0.
        """
        if not dt > 0.0:
            raise ValueError(f"step length must be positive, got {dt!r}")
        u = self.clamp_voltage(voltage)
        if self.effects.has_clock:
            self._time_torque = self.effects.time_torque(self._clock + 0.5 * dt)
        if self.input_delay <= 0.0:
            self._step_held(u, dt)
            self._clock += dt
            return
        t, end = self._clock, self._clock + dt
        self._pending.append((t + self.input_delay, u))
        while t < end:
            change = self._pending[0][0] if self._pending else end
            stop = min(change, end)
            if stop - t > 1e-12 * max(1.0, end):
                self._step_held(self._delayed, stop - t)
                t = stop
            if self._pending and self._pending[0][0] <= t + 1e-12 * max(1.0, end):
                self._delayed = self._pending.popleft()[1]
            elif stop >= end:
                break
        self._clock = end
        self._u = u

    def _reset_delay(self) -> None:
        self._clock = 0.0
        self._delayed = 0.0
        self._pending: deque[tuple[float, float]] = deque()

    def _step_held(self, u: float, dt: float) -> None:
        """Advance by ``dt`` with the input filter fed ``u`` (already clamped)."""
        self._u = u
        a, dz = self.filter_pole, self.dead_zone
        u_f0 = self.x[0]
        _, tau = self.integrator.substeps(dt)
        t = 0.0
        for end in [*threshold_crossings(u_f0, u, a, self._levels, dt), dt]:
            if end - t <= 1e-12:
                continue
            # The gate and the voltage band are constant on the segment: decide them at its
            # middle, where u_f is safely away from every threshold.
            u_f_mid = u + (u_f0 - u) * math.exp(-a * 0.5 * (t + end))
            self._gate_open = dz <= 0.0 or abs(u_f_mid) > dz
            self._segment_u_a = u_f_mid if self._gate_open else 0.0
            self._edges = self._edges_by_gate[self._gate_open]
            self.x = self.integrator.advance(self, self.x, u, end - t, tau)
            t = end

    # -- state (for FMU get/set state and for tests) ------------------------------------
    def get_state(self) -> tuple[float, ...]:
        """The full internal state as a tuple of floats: the states (``state_names``),
        the held voltage and, with a time-dependent effect, its clock and pending (delayed)
        commands."""
        delay = ()
        if self.keeps_clock:
            delay = (self._clock, self._delayed, float(len(self._pending)),
                     *(v for item in self._pending for v in item))
        return (*self.x, self._u, *delay, *self._extra_state())

    def set_state(self, state: tuple[float, ...]) -> None:
        """Restore a state returned by :meth:`get_state`."""
        state = [float(v) for v in state]
        n = len(self.x)
        self.x, self._u, rest = state[:n], state[n], state[n + 1:]
        if self.keeps_clock:
            self._clock, self._delayed, count = rest[0], rest[1], int(rest[2])
            items = rest[3:3 + 2 * count]
            self._pending = deque(zip(items[::2], items[1::2], strict=True))
            rest = rest[3 + 2 * count:]
        self._set_extra_state(tuple(rest))

    def _extra_state(self) -> tuple[float, ...]:
        """State of subclass parts (e.g. the outer gimbal's schedule memory)."""
        return ()

    def _set_extra_state(self, state: tuple[float, ...]) -> None:
        if state:
            raise ValueError(f"{type(self).__name__}: {len(state)} unexpected state entries")
