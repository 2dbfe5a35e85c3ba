"""Direct Python simulation of one gimbal's closed loop: set point, controller, plant.

This is the reference the co-simulation is checked against: the controller samples at
t_k = k T, sees the position measured at t_k (the plant's output at the end of the previous
step, as on the rig) and the set point at t_k; its voltage is held over [t_k, t_k + T).

Two other timings, those of other hosts and of the rig, are options of
:func:`simulate_closed_loop`: ``delay_samples`` (a Jacobi host, libcosim or Ecos, applies
the voltage one step later: ``delay_samples = 1``) and ``sample_lead`` (the hardware FMU
measures the position ``sample_lead`` seconds before the end of each step,
fmus/catalog.py ``sample_lead``). With the rig's timing each error compares the position
with the set point when it was measured, as cosim/report.py does with the hardware FMU's
``sample_time``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from controllers import Controller
from measures.accuracy import MRMS_WINDOW, errors_when_measured, moving_rms
from models import Plant


@dataclass(frozen=True)
class ClosedLoopRun:
    """Sampled trajectories of one closed-loop run (one row per sample t_k, k = 0..K).

    Attributes
    ----------
    t : ndarray
        Sample times (s).
    setpoint, position, rate, current, voltage : ndarray
        Set point (rad), measured position (rad), rate (rad/s), current (A) at t_k and
        the voltage (V) the plant got from t_k on.
    peak_current : float
        Largest |current| (A) at the samples and measurements (NaN: not recorded).
    measured_at : ndarray, optional
        When each sample's position was measured (s), where that is not t_k (the rig's
        timing: ``sample_lead``, ``late``).
    """

    t: np.ndarray
    setpoint: np.ndarray
    position: np.ndarray
    rate: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    peak_current: float = float("nan")
    measured_at: np.ndarray | None = None

    @property
    def error(self) -> np.ndarray:
        """Position error theta_sp - theta_m (rad), each against the set point when its
        position was measured (``measured_at``), as cosim/report.py takes a rig's."""
        if self.measured_at is None:
            return self.setpoint - self.position
        return np.concatenate(([self.setpoint[0] - self.position[0]], errors_when_measured(
            self.t, self.setpoint, self.position, self.measured_at)))

    def mrms(self, window: int = MRMS_WINDOW) -> np.ndarray:
        """Moving RMS (4.3) of the error over the samples k = 1..K (the first sample, at
        t = 0, is the initial condition and is not counted)."""
        return moving_rms(self.error[1:], window)

    @property
    def max_mrms(self) -> float:
        """Maximum mRMS position error (rad), the thesis's accuracy figure."""
        return float(np.max(self.mrms()))


#: how far beyond an end of the travel counts as touching its end stop (rad): 0.1 mrad,
#: two counts of the 17-bit encoder (models/data/*.toml sensors.encoder_counts)
STOP_TOLERANCE = 1e-4


def beyond_travel(position: np.ndarray, travel: tuple[float, float]) -> float:
    """How far the gimbal went beyond an end of its travel, where the end stop (3.11) acts
    (rad; 0 when it stayed within).

    Parameters
    ----------
    position : ndarray
        Position (rad), one per sample.
    travel : (float, float)
        Lower and upper end of the travel (rad).
    """
    lo, hi = travel
    return float(max(0.0, lo - np.min(position), np.max(position) - hi))


def touches_stop(position: np.ndarray, travel: tuple[float, float],
                 tolerance: float = STOP_TOLERANCE) -> bool:
    """Whether the gimbal touched an end stop: went beyond an end of its travel by more
    than ``tolerance`` (rad) (:func:`beyond_travel`)."""
    return beyond_travel(position, travel) > tolerance


def simulate_closed_loop(plant: Plant, controller: Controller,
                         setpoint: Callable[[float], float], duration: float,
                         start_position: float | None = None, delay_samples: int = 0,
                         sample_lead: float = 0.0,
                         setpoint_rate: Callable[[float], float] | None = None,
                         setpoint_acceleration: Callable[[float], float] | None = None,
                         lead: float = 0.0, late: Sequence[float] | None = None,
                         delayed_host: bool = True) -> ClosedLoopRun:
    """Run ``controller`` on ``plant`` tracking ``setpoint(t)`` for ``duration`` seconds.

    Parameters
    ----------
    plant : Plant
        Reset to rest at ``start_position`` (default: the set point at t = 0).
    controller : Controller
        Reset in steady state at the start; its ``period`` is the sample time.
    setpoint : callable
        ``t -> theta_sp`` (rad).
    duration : float
        Simulated time (s); the number of samples is ``round(duration / T)``.
    start_position : float, optional
        Initial plant position (rad).
    delay_samples : int
        Extra samples (of T) between the controller's output and the plant: 0 is the
        project master's Gauss-Seidel timing, 1 a Jacobi host's (cosim/master.py,
        libcosim, Ecos). Over the first step the plant gets the first sample's command,
        which the controller FMU outputs in initialisation mode and the hosts propagate
        there (:meth:`controllers.Controller.first_output`); each later command acts a step
        after the sample that computed it.
    sample_lead : float
        How long before t_k the position the controller sees at t_k was measured (s),
        ``0 <= sample_lead < T``: the hardware FMU's real-time SAMPLE (its ``sample_lead``
        parameter). The recorded position is that measurement.
    setpoint_rate, setpoint_acceleration : callable, optional
        ``t -> d theta_sp / dt`` (rad/s) and ``t -> d2 theta_sp / dt2`` (rad/s^2), the
        final controller's extension's inputs; default 0.
    lead : float
        The set point's preview (s, >= 0): the controller gets the rate and acceleration
        at ``t_k + lead`` (the flare FMU's ``lead`` parameter).
    late : sequence of float, optional
        Per sample, how late (s, >= 0) its voltage reaches the plant (a real-time step that
        starts late: the previous voltage acts until then). A measurement due before the
        late voltage arrives is taken when it arrives (the hardware FMU's SAMPLE follows the
        step's exchange). Each entry must be at least the previous one minus T (a late step
        delays the next). With ``sample_lead``; not with ``delay_samples``.
    delayed_host : bool
        With ``delay_samples``: the controller is told that its host applies each output a
        step late (the controller FMUs' ``delayed_host``, set by the Jacobi hosts), so the
        sample of initialisation is its first and its first step computes the second; False:
        it computes the first sample again in its first step (a controller not told, whose
        first command the plant then gets twice).
    """
    T = controller.period
    if delay_samples < 0:
        raise ValueError(f"delay_samples must be >= 0, got {delay_samples!r}")
    if not 0.0 <= sample_lead < T:
        raise ValueError(f"sample_lead must be in [0, {T:g}) s, got {sample_lead!r}")
    if not lead >= 0.0:
        raise ValueError(f"lead must be >= 0 s, got {lead!r}")
    n = round(duration / T)
    t = np.arange(n + 1) * T  # t_k = k T, never accumulated
    if late is not None:
        late = np.asarray(late, dtype=float)
        if delay_samples or late.shape != (n,) or np.any(late < 0.0) or \
                np.any(late[1:] < late[:-1] - T * (1 + 1e-9)):
            raise ValueError(f"late must be {n} lateness values >= 0 s, each at least the "
                             "previous one minus T, without delay_samples")
    rate_of = setpoint_rate or (lambda _t: 0.0)
    acceleration_of = setpoint_acceleration or (lambda _t: 0.0)
    sp0 = setpoint(0.0)
    plant.reset(sp0 if start_position is None else start_position)
    controller.reset(sp0, plant.position)
    measured = plant.position
    first = controller.first_output(sp0, measured, rate_of(lead), acceleration_of(lead))
    pending = deque([first] * delay_samples)
    applied = first if delay_samples else 0.0
    now = 0.0  # the plant's time (with late steps)
    peak = 0.0
    rows = np.empty((n + 1, 6))
    when = t.copy()  # when each row's position was measured (s)
    for k in range(n + 1):
        # the set point at the time the flare FMU is at after doStep(t_k-1, T): t_k-1 + T,
        # which may differ from k T by an ulp (on either side of the flare's end, 2.5 s,
        # where its rate steps to rest, the preview then differs)
        t_sp = float(t[k - 1]) + T if k else float(t[0])
        sp = setpoint(t_sp)
        if k < n:
            ahead = t_sp + lead
            u = controller.update(sp, measured, rate_of(ahead), acceleration_of(ahead))
            if delay_samples and k == 0 and delayed_host:
                # the first sample acted from initialisation: this step computes the second
                u = controller.update(sp, measured, rate_of(ahead), acceleration_of(ahead))
            if delay_samples:
                pending.append(u)
                u = pending.popleft()
            if late is not None and float(t[k]) + late[k] > now:
                # the previous voltage acts until this one arrives
                plant.step(applied, float(t[k]) + late[k] - now)
                now = float(t[k]) + late[k]
                peak = max(peak, abs(plant.current))
            applied = u
        rows[k] = (t[k], sp, measured, plant.rate, plant.current, applied)
        peak = max(peak, abs(plant.current))
        if k == n:
            break
        if late is not None:
            # the next sample's measurement: at t_k+1 - sample_lead, or at once when the
            # late voltage arrived after that
            due = max(float(t[k + 1]) - sample_lead, now)
            if due > now:
                plant.step(applied, due - now)
                now = due
            measured, when[k + 1] = plant.position, due
        elif sample_lead > 0.0:
            plant.step(applied, T - sample_lead)
            measured, when[k + 1] = plant.position, float(t[k + 1]) - sample_lead
            peak = max(peak, abs(plant.current))
            plant.step(applied, sample_lead)
        else:
            plant.step(applied, T)
            measured = plant.position
    rig = late is not None or sample_lead > 0.0
    return ClosedLoopRun(*rows.T.copy(), peak_current=float(peak),
                         measured_at=when if rig else None)
