"""The measured-data CSV (docs/design.md): one file per test run, header
``time,voltage,position,rate,current`` (s, V commanded input voltage, rad encoder position,
rad/s, A), one row per sample, row k holding the voltage applied from ``t_k`` to
``t_{k+1}`` and the measurements at ``t_k``.

The one definition of the columns and the one writer: ``gimbal run`` writes its step-test
logs with it (cosim/report.py), the calibration writes runs with it and reads them
(calibration/data.py, which also checks everything a file can get wrong).
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

COLUMNS = ("time", "voltage", "position", "rate", "current")


def write_measured(path: str | Path, columns: Mapping[str, Sequence[float]]) -> None:
    """Write a measured-data CSV that reads back exactly.

    Parameters
    ----------
    path : str or Path
        The file.
    columns : mapping
        Each of :data:`COLUMNS` -> its values, one per sample (in SI units); written in the
        order of :data:`COLUMNS`, each value as its shortest exact decimal (``repr``).
    """
    missing = [c for c in COLUMNS if c not in columns]
    if missing:
        raise ValueError(f"measured data lacks {', '.join(missing)}")
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(COLUMNS)
        for row in zip(*(columns[c] for c in COLUMNS), strict=True):
            writer.writerow([repr(float(value)) for value in row])
