"""The thesis's accuracy measures: fit % (3.9), RMS error (2.8) and moving RMS (4.3).

One module so that the results table, the scenario runner and the calibration all measure
the same way.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import ArrayLike

MRMS_WINDOW = 50           # samples, (4.3): N = 50 samples of 0.01 s, a 0.5 s window
MRMS_SAMPLE_TIME = 0.01    # s, (4.3)
ACCURACY_GOAL = 2.0e-3     # rad, Sect. 2.4.2 and Ch. 4: maximum mRMS position error < 2.00 mrad


def _pair(reference: ArrayLike, estimate: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    ref = np.asarray(reference, dtype=float)
    est = np.asarray(estimate, dtype=float)
    if ref.shape != est.shape or ref.ndim != 1 or ref.size == 0:
        raise ValueError(f"need two non-empty 1-D series of one length, got shapes "
                         f"{ref.shape} and {est.shape}")
    return ref, est


def rms(values: ArrayLike) -> float:
    """Root mean square of a series, ``sqrt(mean(x^2))`` (units of the series): the RMS of
    (2.8) applied to an error that is already formed. An empty series has none (NaN)."""
    x = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def rms_error(actual: ArrayLike, estimate: ArrayLike) -> float:
    """RMS error (2.8): ``sqrt(sum((y - y_hat)^2) / N)`` (units of the series)."""
    y, y_hat = _pair(actual, estimate)
    return float(np.sqrt(np.mean((y - y_hat) ** 2)))


def fit_percent(reference: ArrayLike, simulated: ArrayLike) -> float:
    """Normalised RMS fit (3.9), in %: ``(1 - ||x_ref - x|| / ||x_ref - mean(x_ref)||) 100``.

    100 % is a perfect match, 0 % no better than the reference's mean; it is negative for
    a worse fit (the thesis's -83.63 % for the inner linear model at 0.24 V). A constant
    reference has no spread to normalise by and raises ValueError.
    """
    x_ref, x = _pair(reference, simulated)
    spread = np.linalg.norm(x_ref - x_ref.mean())
    if spread == 0.0:
        raise ValueError("fit % (3.9) is undefined for a constant reference")
    return float((1.0 - np.linalg.norm(x_ref - x) / spread) * 100.0)


def pooled_fit_percent(references, simulations) -> float:
    """Fit (3.9) pooled over several series, in %: ``(1 - ||e|| / ||x_ref - mean||) 100``
    with the error and the spread summed over every sample of every series, each series'
    spread taken about its own mean (series that start at different places do not inflate
    it). Series that barely move weigh little instead of dividing by nearly zero as their
    own fit (3.9) would. No spread at all raises ValueError.

    Parameters
    ----------
    references, simulations : sequence of array_like
        The measured series and the model's, pairwise of one length.
    """
    error = spread = 0.0
    for reference, simulated in zip(references, simulations, strict=True):
        x_ref, x = _pair(reference, simulated)
        error += float(np.sum((x_ref - x) ** 2))
        spread += float(np.sum((x_ref - x_ref.mean()) ** 2))
    if spread == 0.0:
        raise ValueError("fit % (3.9) is undefined for constant references")
    return float((1.0 - math.sqrt(error / spread)) * 100.0)


def moving_rms(error: ArrayLike, window: int = MRMS_WINDOW) -> np.ndarray:
    """Moving RMS (4.3) of a sampled error, one value per sample.

    ``mRMS[k] = sqrt(sum_{n=max(1, k-N+1)}^{k} e[n]^2 / min(k, N))`` for k = 1..K (the
    thesis counts samples from 1): the window grows over the first N samples, then slides.

    Parameters
    ----------
    error : array_like
        Position error ``theta_e[k]`` (rad), one per sample.
    window : int
        N, samples in the window (50 in the thesis: 0.5 s at 10 ms).
    """
    e = np.asarray(error, dtype=float)
    if e.ndim != 1:
        raise ValueError(f"error must be 1-D, got shape {e.shape}")
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    # Each window summed on its own (a convolution), not as a difference of running sums,
    # which would lose relative precision after a large transient.
    sums = np.convolve(e * e, np.ones(window))[: e.size]
    count = np.minimum(np.arange(1, e.size + 1), window)
    return np.sqrt(sums / count)


class MovingRms:
    """Streaming form of :func:`moving_rms`, for a running simulation: feed one error per
    sample, read the current mRMS. Sums exactly over the window (no drift)."""

    def __init__(self, window: int = MRMS_WINDOW):
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.window = window
        self._squares: deque[float] = deque(maxlen=window)
        self.maximum = 0.0

    def update(self, error: float) -> float:
        """Add ``error`` (rad) and return the mRMS including it."""
        self._squares.append(error * error)
        value = math.sqrt(math.fsum(self._squares) / len(self._squares))
        self.maximum = max(self.maximum, value)
        return value


#: the output of a component whose position is measured at another instant than the row it
#: is recorded in (the hardware FMU's real-time SAMPLE): that instant, in simulated time (s)
MEASURED_AT = "sample_time"


def setpoint_when_measured(previous: ArrayLike, current: ArrayLike, t_previous: ArrayLike,
                           t_current: ArrayLike, measured_at: ArrayLike) -> np.ndarray:
    """The set point at the instant a recorded position was measured, so that the error
    (4.3) compares the two at one instant: the set point between the row's and the
    previous row's, interpolated linearly at ``measured_at``, within those two rows.

    A rig's position recorded at t_k was measured ``sample_lead`` before t_k; paired with
    the set point at t_k, the error would include the set point's own motion over that
    lead (its rate times the lead). Between two rows of 10 ms the interpolation is exact
    on a ramp and within ``a T^2 / 8`` (``a`` the set point's acceleration) otherwise.

    Parameters
    ----------
    previous, current : array_like
        The set point (rad) at the previous row and at the row.
    t_previous, t_current : array_like
        Their times (s).
    measured_at : array_like
        When the row's position was measured (s); outside the two rows, the nearer row's
        set point (a measurement held over a link dropout is older than the previous row).
    """
    previous, current = np.asarray(previous, float), np.asarray(current, float)
    span = np.asarray(t_current, float) - np.asarray(t_previous, float)
    share = np.clip((np.asarray(measured_at, float) - t_previous) / span, 0.0, 1.0)
    return previous + share * (current - previous)


def errors_when_measured(time: ArrayLike, setpoint: ArrayLike, position: ArrayLike,
                         measured_at: ArrayLike | None = None) -> np.ndarray:
    """Position errors set point - position of rows n = 1..N (row 0, the initial condition,
    is not counted, as in the thesis's count from k = 1), the set point taken when each
    position was measured (:func:`setpoint_when_measured`); without ``measured_at`` at the
    row's own time (model-in-the-loop: the plant's position at t_k).

    Parameters
    ----------
    time, setpoint, position : array_like
        The rows' times (s), set points (rad) and positions (rad).
    measured_at : array_like, optional
        When each row's position was measured (s).
    """
    t, sp, pos = (np.asarray(a, float) for a in (time, setpoint, position))
    if measured_at is None:
        return sp[1:] - pos[1:]
    at = np.asarray(measured_at, float)
    return setpoint_when_measured(sp[:-1], sp[1:], t[:-1], t[1:], at[1:]) - pos[1:]
