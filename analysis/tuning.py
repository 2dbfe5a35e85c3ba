"""Controller tuning on a (calibrated) plant model: the gains that minimise the worst-case
maximum mRMS position error (4.3) on the flare set point, within the drive's +-24 V and
without touching an end stop.

The thesis tuned by hand (Sect. 4.4, Tables 4.7-4.10). Here the closed loop is the
project's own Python simulation (analysis/closed_loop.py, the reference the co-simulation
is checked against), never a co-simulation of FMUs. The objective is the worst case over

* timings: the project master's (Gauss-Seidel), one extra sample of delay (a Jacobi host:
  libcosim, Ecos), the hardware FMU's measurement taken ``SAMPLE_LEAD`` before the end of
  each step, and three timings of a rig: late steps within the overrun budget, every
  command ``SEND_OFFSET`` late with the second one ``LATE_SECOND`` later still (the first
  command, a kick for the flare's rate step, then acts longer), and every command late by a
  seeded draw of up to ``LINK_JITTER`` (a link's round trip varies) (:data:`TIMINGS`);
* plants: the nominal plant and the corners of its parameter variations: J, B and the
  friction torques (the thesis load torque T_LG (3.16)/(3.27), or a calibrated model's
  Coulomb and Stribeck torques), each within +-10 %, or within a calibration's 95 %
  ``parameter_intervals`` (report.json) when given (:func:`plant_cases`).

A run that touches +-24 V (``models.drive.VOLTAGE_LIMIT``), an end stop
(``analysis.closed_loop.touches_stop``: beyond the travel by more than 0.1 mrad) or
:data:`CURRENT_MARGIN` of the OVERCURRENT threshold is infeasible. Reaching the drive's
limit raises the cost by :data:`INFEASIBLE` (rad); going beyond the travel raises it by
:data:`STOP_WEIGHT` times the distance, from the first micro-radian (so that the search
keeps clear of the tolerance rather than ending on it), a graded penalty that shows the
search the way back to the feasible gains (a constant one leaves it nothing to follow once
every case it minimises over is infeasible).

Search: scipy's differential evolution (seeded, one worker: reproducible) over the log10
of the gains on the nominal plant under every timing, then rounds of an active set: every
(timing, plant) case is simulated at the best gains, the worst case not yet in the
objective joins it and Nelder-Mead refines from there. Simulating every corner inside the
global search would cost 9x as much per evaluation; the active set finds the corners that
matter (typically one or two) at the price of a final local, not global, search on them.
The result reports the worst case over *every* case, not only the active ones.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from analysis.closed_loop import (
    STOP_TOLERANCE,
    ClosedLoopRun,
    beyond_travel,
    simulate_closed_loop,
)
from controllers import load_controller_params, make_controller
from controllers.tuning_file import STRATEGY_GAINS
from hardware.link_defaults import SAMPLE_LEAD, SEND_OFFSET
from hardware.realtime import OVERRUN_JITTER_PERIODS, OVERRUN_PERIODS, OVERRUN_SHARE
from models.drive import VOLTAGE_LIMIT
from models.flare import FlareSetpoint
from models.nonlinear import COULOMB_KEY, NonlinearPlant, load_torque_of
from models.params import ParameterSet

#: cost added to a run that touches the drive's limit or an end stop (rad): 1 rad is far
#: above any max mRMS of a feasible run (the travels are 0.33 and 1.0 rad wide)
INFEASIBLE = 1.0
#: cost per radian of excess beyond the travel (rad/rad): 0.1 mrad costs 10 mrad
STOP_WEIGHT = 100.0
#: cost per ampere beyond the current a tuning may reach, on top of INFEASIBLE (rad/A):
#: graded, as the end stop's, so that the search finds its way back below it
CURRENT_WEIGHT = 1.0
#: the share of the OVERCURRENT threshold a tuning may reach: a tuning that rides the
#: threshold on the model trips it on a rig whose timing gives a kick a little longer
CURRENT_MARGIN = 0.9
#: how much later than the others the second command reaches the device in the
#: ``late_second`` timing (s): a SETPOINT late on the link by a tenth of a period
LATE_SECOND = 1e-3
#: the ``link_jitter`` timing: every command ``SEND_OFFSET`` plus up to this late (s), drawn
#: uniformly (the emulated boards' round trip varies by about a millisecond)
LINK_JITTER = 1e-3
#: weight of the nominal case and of the mean over every case beside the worst case in the
#: objective (:func:`objective`): ties on the worst case are broken by them, and a worst
#: case held at a floor does not stop the others improving
TIE_WEIGHT = 0.1
#: relative variation of J, B and the friction torques without calibration intervals
DEFAULT_VARIATION = 0.10
#: search bounds of each gain (its units: controllers.tuning_file.GAIN_UNITS), wide around
#: the thesis values (Tables 4.1-4.10); kN below the Nyquist rate of T = 10 ms (314 rad/s)
GAIN_BOUNDS = {"gain": (0.5, 500.0), "kP": (1.0, 2000.0), "kD": (0.01, 50.0),
               "kN": (1.0, 300.0), "kFF": (1.0, 5000.0), "ff_corner_hz": (0.5, 100.0),
               # the extension (controllers.laws.Extension), around the inner gimbal's
               # physics: R J / K = 0.2 V.s2/rad, K = 0.026 V.s/rad, dead zone 0.22 V,
               # input filter 8 ms; kI and kV widened where earlier tunings ended on a bound
               "kI": (0.1, 1e4), "kV": (1e-5, 10.0), "kA": (1e-3, 3.0),
               "uC": (0.03, 1.0), "tF": (1e-4, 0.1)}
#: gains the search does not vary, each set from the plant's parameter file: the dead
#: zone's inverse is the dead zone (3.14)/(3.25) itself, and acts while the set point rests,
#: which the tuner's runs (ending with the flare) hardly see
FIXED_GAINS = {"uD": "input.dead_zone"}
#: how close (log10) to a bound a gain counts as on it (:meth:`Problem.at_bounds`): 1 %
BOUND_MARGIN = math.log10(1.01)
#: the thesis tuning the result is compared with and the search starts from: the rig's
#: (Tables 4.3-4.10), which the demo scenario uses
BASELINE_TUNING = "gimbal"
#: parameter-file keys of the friction torques of a calibrated model
FRICTION_KEYS = (COULOMB_KEY, "effects.stribeck_friction.torque")
#: the quantity name of the thesis load torque T_LG, scaled as a whole
LOAD_TORQUE = "load_torque"


@dataclass(frozen=True)
class Timing:
    """When the controller sees the position and when its voltage acts.

    Attributes
    ----------
    name : str
    delay_samples : int
        Extra samples between the controller's output and the plant (the first sample's
        command acts until its output arrives: analysis.closed_loop).
    sample_lead : float
        How long before the sample instant the position is measured (s).
    jitter_seed : int, optional
        Late steps drawn with this seed as the real-time overrun budget allows
        (:func:`late_steps`); None: every step on time.
    send_offset : float
        Every command this late (s): the hardware FMU's ``send_offset``.
    late_second : float
        The second command this much later still (s).
    link_seed : int, optional
        Every command up to :data:`LINK_JITTER` later still, drawn uniformly with this seed
        (numpy's default generator).
    """

    name: str
    delay_samples: int = 0
    sample_lead: float = 0.0
    jitter_seed: int | None = None
    send_offset: float = 0.0
    late_second: float = 0.0
    link_seed: int | None = None

    def lateness(self, steps: int, period: float) -> np.ndarray | None:
        """How late (s) each of ``steps`` commands reaches the plant
        (``analysis.closed_loop.simulate_closed_loop``'s ``late``); None: on time."""
        if self.jitter_seed is None and self.link_seed is None and \
                not (self.send_offset or self.late_second):
            return None
        late = np.full(steps, self.send_offset)
        if self.jitter_seed is not None:
            late = np.maximum(late, late_steps(steps, period, self.jitter_seed))
        if self.link_seed is not None:
            late += np.random.default_rng(self.link_seed).uniform(0.0, LINK_JITTER, steps)
        if steps > 1:
            late[1] += self.late_second
        return late


TIMINGS = (Timing("nominal"), Timing("delayed", delay_samples=1),
           Timing("sample_lead", sample_lead=SAMPLE_LEAD),
           Timing("jitter", sample_lead=SAMPLE_LEAD, jitter_seed=0),
           Timing("late_second", sample_lead=SAMPLE_LEAD, send_offset=SEND_OFFSET,
                  late_second=LATE_SECOND),
           Timing("link_jitter", sample_lead=SAMPLE_LEAD, send_offset=SEND_OFFSET,
                  link_seed=1))


def late_steps(steps: int, period: float, seed: int) -> np.ndarray:
    """How late (s) each of ``steps`` real-time steps starts: stalls at random steps, as
    many as the overrun budget of hardware/realtime.py allows, and every other step on time.

    A stall of x seconds at step k makes steps k, k+1, ... start x, x - T, ... late (a
    late step delays the next: the run catches up at once); each of them later than
    ``OVERRUN_JITTER_PERIODS`` T counts against the budget of ``OVERRUN_SHARE`` of the
    steps, and no stall reaches ``OVERRUN_PERIODS`` T.

    Parameters
    ----------
    steps : int
    period : float
        T (s).
    seed : int
        Seed of the draw (numpy's default generator).
    """
    rng = np.random.default_rng(seed)
    late = np.zeros(steps)
    budget = int(OVERRUN_SHARE * steps)
    jitter = OVERRUN_JITTER_PERIODS * period
    while budget > 0:
        spent = int(rng.integers(1, budget + 1))  # late steps of this stall
        stall = min(jitter + period * (spent - 1 + rng.uniform(1e-3, 1.0)),
                    OVERRUN_PERIODS * period * (1 - 1e-9))
        k = int(rng.integers(steps))
        for i in range(k, steps):
            if stall - (i - k) * period <= 0.0:
                break
            late[i] = max(late[i], stall - (i - k) * period)
        budget -= spent
    return late


class ScaledLoadTorque:
    """A load torque model (models/nonlinear.py) with its torque multiplied by ``factor``
    (1): a variation of the thesis's friction-like T_LG; everything else is delegated."""

    def __init__(self, load, factor: float):
        self._load = load
        self.factor = factor

    def __getattr__(self, name: str):
        return getattr(self._load, name)

    def __call__(self, u_a: float, omega: float, band: int | None = None) -> float:
        return self.factor * self._load(u_a, omega, band)


@dataclass(frozen=True)
class PlantCase:
    """One plant of the worst case: the nominal one, or a corner of the variations.

    Attributes
    ----------
    name : str
        ``nominal`` or e.g. ``J+ B- friction-``.
    values : dict
        Parameter-file key -> value replaced in the parameter file.
    load_factor : float
        Factor on the thesis load torque T_LG (1: unchanged).
    """

    name: str
    values: Mapping[str, float] = field(default_factory=dict)
    load_factor: float = 1.0

    def plant(self, params: ParameterSet) -> NonlinearPlant:
        """The non-linear plant of this case."""
        varied = params.with_values(dict(self.values), f"tuning variation {self.name}") \
            if self.values else params
        load = load_torque_of(varied)
        if self.load_factor != 1.0:
            load = ScaledLoadTorque(load, self.load_factor)
        return NonlinearPlant(varied, load_torque=load)


def variation_ranges(params: ParameterSet,
                     intervals: Mapping[str, Sequence[float]] | None = None
                     ) -> dict[str, dict[str, tuple[float, float]]]:
    """The varied quantities and their ranges: ``{"J": {"motor.J": (low, high)}, "B":
    ..., "friction": {key: (low, high), ...}}``; friction keys vary together.

    Parameters
    ----------
    params : ParameterSet
        The plant's parameter file.
    intervals : mapping, optional
        A calibration's ``parameter_intervals`` (key -> [low, high]); keys it lacks vary by
        +-:data:`DEFAULT_VARIATION`. The thesis T_LG has no interval: it varies by the
        default, as the factor ``(1 -+ 0.1)`` under the key :data:`LOAD_TORQUE`.
    """
    intervals = intervals or {}

    def span(key: str) -> tuple[float, float]:
        if key in intervals:
            low, high = (float(v) for v in intervals[key])
            return min(low, high), max(low, high)
        value = float(params.value(key))
        return value * (1 - DEFAULT_VARIATION), value * (1 + DEFAULT_VARIATION)

    friction = {k: span(k) for k in FRICTION_KEYS if k in params
                and (k != COULOMB_KEY or params.meta.get("load_torque") == "coulomb")}
    if params.meta.get("load_torque", "thesis") == "thesis":
        friction[LOAD_TORQUE] = (1 - DEFAULT_VARIATION, 1 + DEFAULT_VARIATION)
    return {"J": {"motor.J": span("motor.J")}, "B": {"motor.B": span("motor.B")},
            "friction": friction}


def plant_cases(params: ParameterSet,
                intervals: Mapping[str, Sequence[float]] | None = None) -> list[PlantCase]:
    """The nominal plant, then every corner (2^3) of :func:`variation_ranges`."""
    ranges = variation_ranges(params, intervals)
    cases = [PlantCase("nominal")]
    for ends in itertools.product((0, 1), repeat=len(ranges)):
        values: dict[str, float] = {}
        load = 1.0
        names = []
        for (quantity, keys), end in zip(ranges.items(), ends, strict=True):
            names.append(f"{quantity}{'-+'[end]}")
            for key, bounds in keys.items():
                if key == LOAD_TORQUE:
                    load = bounds[end]
                else:
                    values[key] = bounds[end]
        cases.append(PlantCase(" ".join(names), values, load))
    return cases


@dataclass(frozen=True)
class CaseResult:
    """One closed-loop run of the worst case.

    Attributes
    ----------
    timing, plant : str
        Names of the :class:`Timing` and the :class:`PlantCase`.
    max_mrms : float
        Maximum mRMS position error (4.3) (rad).
    max_voltage : float
        Largest commanded |voltage| (V).
    beyond : float
        How far the gimbal went beyond its travel (rad, ``analysis.closed_loop.beyond_travel``).
    peak_current : float
        Largest |current| (A) at the samples.
    current_limit : float
        The OVERCURRENT threshold it must stay below (A; :attr:`Problem.current_limit`).
    """

    timing: str
    plant: str
    max_mrms: float
    max_voltage: float
    beyond: float
    peak_current: float = 0.0
    current_limit: float = math.inf

    @property
    def hit_stop(self) -> bool:
        """The gimbal touched an end stop (``analysis.closed_loop.touches_stop``)."""
        return self.beyond > STOP_TOLERANCE

    @property
    def overcurrent(self) -> bool:
        """The current reached :data:`CURRENT_MARGIN` of the OVERCURRENT threshold."""
        return self.peak_current >= CURRENT_MARGIN * self.current_limit

    @property
    def feasible(self) -> bool:
        """Below the drive's voltage limit and the OVERCURRENT threshold, clear of the end
        stops."""
        return self.max_voltage < VOLTAGE_LIMIT and not self.hit_stop and \
            not self.overcurrent

    @property
    def cost(self) -> float:
        """Max mRMS (rad) with the penalties of an infeasible run (module notes)."""
        m = self.max_mrms if math.isfinite(self.max_mrms) else INFEASIBLE
        saturated = INFEASIBLE if self.max_voltage >= VOLTAGE_LIMIT else 0.0
        current = INFEASIBLE + CURRENT_WEIGHT * (
            self.peak_current - CURRENT_MARGIN * self.current_limit) if self.overcurrent else 0.0
        return m + saturated + current + STOP_WEIGHT * self.beyond


class Problem:
    """The tuning problem of one gimbal's controller on one plant parameter file.

    Parameters
    ----------
    axis : {"inner", "outer"}
    params : ParameterSet
        The plant's (non-linear model) parameter file.
    strategy : {"linear", "gain_scheduling", "final"}
    flare : FlareSetpoint, optional
        The set point; by default the thesis's (2.9)/(2.10).
    intervals : mapping, optional
        A calibration's ``parameter_intervals``.
    lead : float
        The set point's preview (s): the flare FMU's ``lead``, with which the controller
        will run (the rate and acceleration it feeds forward are ``lead`` ahead).
    """

    def __init__(self, axis: str, params: ParameterSet, strategy: str = "final",
                 flare: FlareSetpoint | None = None,
                 intervals: Mapping[str, Sequence[float]] | None = None,
                 lead: float = 0.0):
        if strategy not in STRATEGY_GAINS:
            raise ValueError(f"unknown strategy {strategy!r}; expected one of "
                             f"{', '.join(STRATEGY_GAINS)}")
        self.axis, self.params, self.strategy = axis, params, strategy
        self.flare = flare or FlareSetpoint()
        self.lead = float(lead)
        index = ("inner", "outer").index(axis)
        self.setpoint: Callable[[float], float] = lambda t: self.flare(t)[index]
        self.setpoint_rate: Callable[[float], float] = lambda t: self.flare.rate(t)[index]
        self.setpoint_acceleration: Callable[[float], float] = \
            lambda t: self.flare.acceleration(t)[index]
        self.duration = self.flare.duration
        self.gain_names = tuple(g for g in STRATEGY_GAINS[strategy] if g not in FIXED_GAINS)
        self.fixed_gains = {g: params.value(key) for g, key in FIXED_GAINS.items()
                            if g in STRATEGY_GAINS[strategy]}
        self.plant_cases = plant_cases(params, intervals)
        self._plants = {c.name: c.plant(params) for c in self.plant_cases}
        self.travel = (params.value("travel.lower"), params.value("travel.upper"))
        self.current_limit = current_limit(params)
        self.period = load_controller_params(axis).value("sample.period")
        steps = round(self.duration / self.period)
        self._late = {t.name: t.lateness(steps, self.period) for t in TIMINGS}
        self.evaluations = 0

    def baseline_gains(self) -> dict[str, float]:
        """The thesis's :data:`BASELINE_TUNING` gains of this controller."""
        from controllers import tuned_values

        values = tuned_values(self.axis, self.strategy, BASELINE_TUNING)
        # the extension's gains are zero in the thesis tables: the thesis structure
        return {g: float(values.get(g, 0.0)) for g in STRATEGY_GAINS[self.strategy]}

    def start_gains(self) -> dict[str, float]:
        """Where the search starts: the thesis gains (:meth:`baseline_gains`) with the
        extension's from the plant's own inverse (controllers.laws.Extension): the
        acceleration feed-forward ``R J / K``, the rate feed-forward ``K + R B / K`` (back
        EMF and viscous friction), the dead zone as the friction feed-forward and a slow
        integral action (V/(rad.s), a tenth of kP per second)."""
        gains = self.baseline_gains()
        if "uC" not in gains:
            return gains
        value = self.params.value
        R, J, K, B = (value(f"motor.{k}") for k in ("R", "J", "K", "B"))
        extension = {"kA": R * J / K, "kV": K + R * B / K, "uC": value("input.dead_zone"),
                     "kI": 0.1 * gains["kP"],
                     "tF": 1.0 / (2.0 * math.pi * value("input.filter_hz"))}
        return {**gains, **extension, **self.fixed_gains}

    def run(self, gains: Mapping[str, float], timing: Timing = TIMINGS[0],
            plant: str = "nominal") -> ClosedLoopRun:
        """One closed-loop run with ``gains``."""
        controller = make_controller(self.axis, self.strategy, BASELINE_TUNING,
                                     values=dict(gains))
        return simulate_closed_loop(self._plants[plant], controller, self.setpoint,
                                    self.duration, delay_samples=timing.delay_samples,
                                    sample_lead=timing.sample_lead,
                                    setpoint_rate=self.setpoint_rate,
                                    setpoint_acceleration=self.setpoint_acceleration,
                                    lead=self.lead, late=self._late.get(timing.name))

    def case(self, gains: Mapping[str, float], timing: Timing, plant: str) -> CaseResult:
        """Simulate one (timing, plant) case."""
        self.evaluations += 1
        run = self.run(gains, timing, plant)
        mrms = run.max_mrms
        return CaseResult(timing.name, plant, mrms if math.isfinite(mrms) else math.inf,
                          float(np.max(np.abs(run.voltage))),
                          beyond_travel(run.position, self.travel), run.peak_current,
                          self.current_limit)

    def all_cases(self) -> list[tuple[Timing, str]]:
        """Every (timing, plant) pair of the worst case."""
        return [(t, p.name) for p in self.plant_cases for t in TIMINGS]

    def evaluate(self, gains: Mapping[str, float],
                 cases: Sequence[tuple[Timing, str]] | None = None) -> list[CaseResult]:
        """Every case (default: :meth:`all_cases`) at ``gains``."""
        return [self.case(gains, t, p) for t, p in (cases or self.all_cases())]

    # -- the search space: log10 of the gains ---------------------------------------------
    def bounds(self) -> list[tuple[float, float]]:
        return [tuple(math.log10(v) for v in GAIN_BOUNDS[g]) for g in self.gain_names]

    def gains_of(self, x: Sequence[float]) -> dict[str, float]:
        """The gains at ``x``, with the :data:`FIXED_GAINS`."""
        return {**{g: float(10.0 ** v) for g, v in zip(self.gain_names, x, strict=True)},
                **self.fixed_gains}

    def at_bounds(self, gains: Mapping[str, float]) -> dict[str, str]:
        """The gains within :data:`BOUND_MARGIN` (in log10) of a bound of the search,
        each with the side (``lower``, ``upper``)."""
        out = {}
        for g, (low, high) in zip(self.gain_names, self.bounds(), strict=True):
            x = math.log10(gains[g]) if gains[g] > 0 else low
            if x - low < BOUND_MARGIN:
                out[g] = "lower"
            elif high - x < BOUND_MARGIN:
                out[g] = "upper"
        return out

    def x_of(self, gains: Mapping[str, float]) -> np.ndarray:
        lows, highs = zip(*self.bounds(), strict=True)
        # a zero gain (the extension off) starts at its lower bound
        return np.clip([math.log10(gains[g]) if gains[g] > 0 else lows[i]
                        for i, g in enumerate(self.gain_names)], lows, highs)


@dataclass(frozen=True)
class Budget:
    """How much search a tuning may do.

    Attributes
    ----------
    popsize : int
        Differential evolution's population, per gain.
    maxiter : int
        Its generations.
    rounds : int
        Active-set rounds (corners added, Nelder-Mead after each).
    local_evaluations : int
        Nelder-Mead's objective evaluations per round.
    polish_sweeps : int
        Sweeps of the final compass search over every case (:func:`compass_polish`; 0:
        none).
    workers : int
        Processes that evaluate a generation of the differential evolution (forked, so
        only where ``fork`` exists; 1: in this process). The result does not depend on it:
        a generation is evaluated as a whole (``updating="deferred"``), in order.
    """

    popsize: int = 6
    maxiter: int = 40
    rounds: int = 5
    local_evaluations: int = 150
    workers: int = 2
    polish_sweeps: int = 8


#: the default budget (docs/tuning.md; its time per axis: bench/tune.py, docs/performance.md)
DEFAULT_BUDGET = Budget()


@dataclass
class TuningResult:
    """What :func:`tune` found.

    Attributes
    ----------
    axis, strategy : str
    gains, baseline_gains : dict
        Tuned and thesis gains.
    cases, baseline_cases : list of CaseResult
        Every case of the worst case at the tuned and the thesis gains.
    active : list of (str, str)
        The (timing, plant) cases the final search minimised over.
    seconds : float
        Wall-clock time of the tuning (s).
    evaluations : int
        Closed-loop simulations run.
    seed : int
    at_bounds : dict
        Gain -> ``lower`` or ``upper``: the gains that ended on a bound of the search
        (:meth:`Problem.at_bounds`).
    """

    axis: str
    strategy: str
    gains: dict[str, float]
    baseline_gains: dict[str, float]
    cases: list[CaseResult]
    baseline_cases: list[CaseResult]
    active: list[tuple[str, str]]
    seconds: float
    evaluations: int
    seed: int
    at_bounds: dict[str, str] = field(default_factory=dict)

    @staticmethod
    def _pick(cases: list[CaseResult], timing: str, plant: str = "nominal") -> float:
        return next(c.max_mrms for c in cases if c.timing == timing and c.plant == plant)

    @property
    def max_mrms(self) -> float:
        """Nominal plant, the project master's timing (rad)."""
        return self._pick(self.cases, "nominal")

    @property
    def max_mrms_delayed(self) -> float:
        """Nominal plant, one extra sample of delay (rad)."""
        return self._pick(self.cases, "delayed")

    @property
    def max_mrms_worst(self) -> float:
        """The worst case over every timing and plant (rad)."""
        return max(c.max_mrms for c in self.cases)

    @property
    def feasible(self) -> bool:
        """Every case clear of the drive's limit and the end stops."""
        return all(c.feasible for c in self.cases)

    @property
    def baseline_max_mrms(self) -> float:
        """The thesis tuning, nominal plant and timing (rad)."""
        return self._pick(self.baseline_cases, "nominal")

    @property
    def baseline_max_mrms_delayed(self) -> float:
        return self._pick(self.baseline_cases, "delayed")

    @property
    def baseline_max_mrms_worst(self) -> float:
        return max(c.max_mrms for c in self.baseline_cases)


def objective(results: Sequence[CaseResult]) -> float:
    """What the search minimises (rad): the worst case's cost, plus :data:`TIE_WEIGHT`
    times the nominal case's (the nominal plant in the project master's timing, when among
    ``results``) and the mean over ``results``. The worst case comes first; the other
    terms break its ties and let every case improve while one is held at a floor."""
    costs = [r.cost for r in results]
    nominal = [r.cost for r in results if r.timing == TIMINGS[0].name and r.plant == "nominal"]
    return max(costs) + TIE_WEIGHT * (sum(nominal) + sum(costs) / len(costs))


def current_limit(params: ParameterSet) -> float:
    """The OVERCURRENT threshold a tuning must keep below (A): the drive's current sensor
    range ``drive.current_sensor_limit`` of the plant's parameter file and of the gimbal's
    built-in one (the virtual gimbal's, hardware/device.py), whichever is lower."""
    from models.params import load_builtin

    key = "drive.current_sensor_limit"
    axis = params.meta.get("axis")
    limits = [params.value(key)] if key in params else []
    if axis in ("inner", "outer"):
        limits.append(load_builtin(axis).value(key))
    return float(min(limits)) if limits else math.inf


#: the objective a forked worker of the differential evolution evaluates (set before the
#: pool forks: the problem's plants and closures are inherited, never pickled)
_FORKED_COST: Callable[[np.ndarray], float] | None = None


def _forked_cost(x: np.ndarray) -> float:
    assert _FORKED_COST is not None
    return _FORKED_COST(x)


class _Generations:
    """``map`` for differential evolution's ``workers``: a pool of forked processes, or
    the built-in map; counts the evaluations (the workers' own counters are lost)."""

    def __init__(self, cost: Callable[[np.ndarray], float], workers: int):
        global _FORKED_COST
        self.evaluations = 0
        self.pool = None
        if workers > 1 and "fork" in multiprocessing.get_all_start_methods():
            _FORKED_COST = cost
            self.pool = multiprocessing.get_context("fork").Pool(workers)

    def __call__(self, function, iterable):
        items = list(iterable)
        self.evaluations += len(items)
        if self.pool is None:
            return list(map(function, items))
        return self.pool.map(_forked_cost, items)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()


#: the compass search's first and last step (log10 of a gain: x2 and x1.05)
POLISH_STEP = (math.log10(2.0), math.log10(1.05))


def compass_polish(costs: Callable[[list[np.ndarray]], list[float]], x0: np.ndarray,
                   f0: float, bounds: Sequence[tuple[float, float]], sweeps: int,
                   step: tuple[float, float] = POLISH_STEP,
                   report: Callable[[int, float, float], None] | None = None
                   ) -> tuple[np.ndarray, float, int]:
    """A compass (coordinate pattern) search from ``x0``: each sweep tries every gain one
    step up and down (log10), moves to the best trial that lowers the cost, and halves the
    step when none does. A worst-case objective is a maximum over cases, with kinks where
    the worst case changes; the search only compares values, and takes what a local search
    over the active cases left (it too stops where two cases tie and only a joint move of
    several gains helps). One sweep's trials are independent, so ``costs`` may evaluate them in
    parallel; the result does not depend on how.

    Parameters
    ----------
    costs : callable
        The costs of a list of points (log10 gains).
    x0, f0 : ndarray, float
        The start and its cost.
    bounds : sequence of (low, high)
        The search bounds (log10).
    sweeps : int
        Sweeps at most.
    step : (float, float)
        First and smallest step (log10); the search ends below the smallest.
    report : callable, optional
        Called after each sweep with its number, the cost so far and the step.

    Returns
    -------
    (ndarray, float, int)
        The best point, its cost, and the number of points evaluated.
    """
    x, f, h, evaluated = np.asarray(x0, dtype=float), f0, step[0], 0
    lows, highs = (np.array(b) for b in zip(*bounds, strict=True))
    for sweep in range(1, sweeps + 1):
        if h < step[1]:
            break
        trials = []
        for i in range(len(x)):
            for sign in (1.0, -1.0):
                t = x.copy()
                t[i] = min(highs[i], max(lows[i], t[i] + sign * h))
                if t[i] != x[i]:
                    trials.append(t)
        values = costs(trials)
        evaluated += len(trials)
        k = int(np.argmin(values))
        if values[k] < f:
            x, f = trials[k], float(values[k])
        else:
            h /= 2.0
        if report is not None:
            report(sweep, f, h)
    return x, f, evaluated


def tune(problem: Problem, seed: int = 0, budget: Budget = DEFAULT_BUDGET,
         progress: Callable[[str], None] | None = None) -> TuningResult:
    """Tune ``problem``'s controller: the gains minimising the worst-case max mRMS.

    Parameters
    ----------
    problem : Problem
    seed : int
        Seed of differential evolution: the same seed gives the same gains.
    budget : Budget
    progress : callable, optional
        Called with one line of text per generation and round.

    Returns
    -------
    TuningResult
    """
    say = progress or (lambda line: None)
    start = time.perf_counter()
    first = problem.evaluations
    baseline = problem.baseline_gains()
    active = [(t, "nominal") for t in TIMINGS]

    def cost(x: np.ndarray) -> float:
        return objective(problem.evaluate(problem.gains_of(x), active))

    generation = [0]

    def report(intermediate_result) -> None:
        generation[0] += 1
        say(f"  generation {generation[0]:3d}/{budget.maxiter}: objective "
            f"{intermediate_result.fun * 1e3:9.3f} mrad ({time.perf_counter() - start:5.1f} s)")

    say(f"{problem.axis} gimbal, {problem.strategy} controller: differential evolution over "
        f"{', '.join(problem.gain_names)} on the nominal plant, timings "
        f"{', '.join(t.name for t in TIMINGS)}")
    generations = _Generations(cost, budget.workers)
    try:
        de = optimize.differential_evolution(
            cost, problem.bounds(), seed=seed, popsize=budget.popsize, maxiter=budget.maxiter,
            x0=problem.x_of(problem.start_gains()), polish=False, workers=generations,
            updating="deferred", init="latinhypercube", tol=1e-6, callback=report)
    finally:
        generations.close()
    if generations.pool is not None:  # simulations run in the workers
        problem.evaluations += generations.evaluations * len(active)
    x = de.x
    results = problem.evaluate(problem.gains_of(x))
    # the best gains evaluated over every case: a local search over the active cases may
    # worsen one outside them, and its result is then not kept
    best = (objective(results), x, results)
    timing = {t.name: t for t in TIMINGS}
    for round_ in range(1, budget.rounds + 1):
        keys = [(r.timing, r.plant) for r in results]
        names = {(t.name, p) for t, p in active}
        ranked = sorted(zip(results, keys, strict=True), key=lambda rk: -rk[0].cost)
        worst_all = ranked[0][0].cost
        worst_active = max(r.cost for r, k in ranked if k in names)
        say(f"  round {round_}: worst over all {len(results)} cases {worst_all * 1e3:.3f} mrad "
            f"({ranked[0][1][0]}, {ranked[0][1][1]}); over the {len(active)} searched "
            f"{worst_active * 1e3:.3f} mrad; objective {objective(results) * 1e3:.3f} mrad")
        if worst_all <= worst_active:
            break
        active += [(timing[k[0]], k[1]) for r, k in ranked[:2] if k not in names]
        local = optimize.minimize(cost, x, method="Nelder-Mead", bounds=problem.bounds(),
                                  options={"maxfev": budget.local_evaluations,
                                           "xatol": 1e-3, "fatol": 1e-6})
        if local.fun < cost(x):
            x = local.x
            results = problem.evaluate(problem.gains_of(x))
            if objective(results) < best[0]:
                best = (objective(results), x, results)
    if budget.polish_sweeps:
        # the last word over every case: a compass search from the best so far
        every = problem.all_cases()

        def cost_all(x: np.ndarray) -> float:
            return objective(problem.evaluate(problem.gains_of(x), every))

        pool = _Generations(cost_all, budget.workers)
        try:
            polished, f, n = compass_polish(
                lambda xs: pool(cost_all, xs), best[1], best[0], problem.bounds(),
                budget.polish_sweeps,
                report=lambda k, f, h: say(
                    f"  polish sweep {k}/{budget.polish_sweeps}: objective over all "
                    f"{len(every)} cases {f * 1e3:.3f} mrad, step x{10 ** h:.3f} "
                    f"({time.perf_counter() - start:5.1f} s)"))
        finally:
            pool.close()
        if pool.pool is not None:
            problem.evaluations += n * len(every)
        say(f"  polish: objective over all {len(every)} cases {best[0] * 1e3:.3f} -> "
            f"{f * 1e3:.3f} mrad ({n} points)")
        if f < best[0]:
            best = (f, polished, problem.evaluate(problem.gains_of(polished)))
    _, x, cases = best
    gains = problem.gains_of(x)
    baseline_cases = problem.evaluate(baseline)
    seconds = time.perf_counter() - start
    result = TuningResult(problem.axis, problem.strategy, gains, baseline, cases,
                          baseline_cases, [(t.name, p) for t, p in active], seconds,
                          problem.evaluations - first, seed, problem.at_bounds(gains))
    say(f"  done in {seconds:.1f} s ({result.evaluations} simulations): max mRMS "
        f"{result.max_mrms * 1e3:.3f} mrad nominal, {result.max_mrms_delayed * 1e3:.3f} "
        f"delayed, {result.max_mrms_worst * 1e3:.3f} worst (thesis tuning "
        f"{result.baseline_max_mrms * 1e3:.3f} / {result.baseline_max_mrms_delayed * 1e3:.3f}"
        f" / {result.baseline_max_mrms_worst * 1e3:.3f})")
    if result.at_bounds:
        say("  at a bound of the search: " + ", ".join(
            f"{g} = {gains[g]:.4g} ({side})" for g, side in result.at_bounds.items()))
    return result
