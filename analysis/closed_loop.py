"""Direct Python simulation of one gimbal's closed loop: set point, controller, plant.

This is the reference the co-simulation is checked against: the controller samples at
t_k = k T, sees the position measured at t_k (the plant's output at the end of the previous
step, as on the rig) and the set point at t_k; its voltage is held over [t_k, t_k + T).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from analysis.metrics import MRMS_WINDOW, moving_rms
from controllers import Controller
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
        the voltage (V) the controller commanded at t_k.
    """

    t: np.ndarray
    setpoint: np.ndarray
    position: np.ndarray
    rate: np.ndarray
    current: np.ndarray
    voltage: np.ndarray

    @property
    def error(self) -> np.ndarray:
        """Position error theta_sp - theta_m (rad)."""
        return self.setpoint - self.position

    def mrms(self, window: int = MRMS_WINDOW) -> np.ndarray:
        """Moving RMS (4.3) of the error over the samples k = 1..K (the first sample, at
        t = 0, is the initial condition and is not counted)."""
        return moving_rms(self.error[1:], window)

    @property
    def max_mrms(self) -> float:
        """Maximum mRMS position error (rad), the thesis's accuracy figure."""
        return float(np.max(self.mrms()))


def simulate_closed_loop(plant: Plant, controller: Controller,
                         setpoint: Callable[[float], float], duration: float,
                         start_position: float | None = None) -> ClosedLoopRun:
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
    """
    T = controller.period
    n = round(duration / T)
    t = np.arange(n + 1) * T  # t_k = k T, never accumulated
    sp0 = setpoint(0.0)
    plant.reset(sp0 if start_position is None else start_position)
    controller.reset(sp0, plant.position)
    rows = np.empty((n + 1, 6))
    for k in range(n + 1):
        sp = setpoint(float(t[k]))
        measured = plant.position
        u = controller.update(sp, measured) if k < n else controller.last_output
        rows[k] = (t[k], sp, measured, plant.rate, plant.current, u)
        if k < n:
            plant.step(u, T)
    return ClosedLoopRun(*rows.T.copy())
