"""Measured runs for the calibration's input, written as ``gimbal calibrate`` reads them
(calibration/data.py's CSV): a valid run of either gimbal, and the file line of a sample."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from calibration.data import MIN_SAMPLES, Run, write_run

DT = 0.01                       # s, 100 Hz as in the thesis
SAMPLES = MIN_SAMPLES + 20
CENTRE = {"outer": 1.95, "inner": 4.9}   # rad, inside each gimbal's travel


def line_of(k: int) -> int:
    """File line of sample ``k`` (the header is line 1)."""
    return k + 2


def make_run(axis: str = "outer", peak: float = 0.5, seed: int = 0,
             samples: int = SAMPLES, dt: float = DT) -> Run:
    """A valid run: voltage steps of amplitude ``peak``, position near the middle of the
    travel of ``axis`` going up and back down (1 mrad per sample), starting at rest, and a
    noisy current."""
    rng = np.random.default_rng(seed)
    k = np.arange(samples)
    up = np.minimum(k, samples - k)  # samples: up, then down again
    return Run(name="unused", time=k * dt,
               voltage=peak * np.where(k < samples // 2, 1.0, -1.0),
               position=CENTRE[axis] + 0.001 * up,
               rate=np.where(k == 0, 0.0, 0.1 * np.sign(samples // 2 - k)),
               current=0.2 + rng.normal(0.0, 0.01, samples))


def write(path: Path, run: Run | None = None) -> Path:
    write_run(path, run if run is not None else make_run())
    return path
