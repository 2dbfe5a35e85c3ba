"""What a run records: ``scenario.record`` (results.csv), ``[log]`` (log.csv in the
measured-data format, measures/measured_csv.py), and whether the recording fits in memory."""

from __future__ import annotations

import os
from typing import Any

from cosim.model import Component, Reference
from cosim.problems import Problems
from cosim.wiring import BrokenReferenceError, reference
from measures.measured_csv import COLUMNS

LOG_COLUMNS = COLUMNS[1:]  # the measured-data CSV's columns after time
BYTES_PER_VALUE = 8  # float64
#: share of the available memory a recording may take (the rest: the FMUs, the plots)
MEMORY_SHARE = 0.5
#: used where the available memory cannot be read (bytes)
FALLBACK_MEMORY = 4 * 2**30


def load_record(problems: Problems, raw: Any, components: dict[str, Component],
                broken: set[str]) -> list[Reference]:
    """``scenario.record``; default: every output of every component."""
    if raw is None:
        return [(c.name, v.name) for c in components.values() for v in c.variables_of("output")]
    if not isinstance(raw, list):
        problems.add("scenario.record", "expected a list of 'component.variable' strings")
        return []
    refs = []
    for i, text in enumerate(raw):
        try:
            refs.append(reference(problems, f"scenario.record[{i}]", text, components, broken))
        except BrokenReferenceError:
            continue
    return [r for r in refs if r is not None]


def load_log(problems: Problems, raw: Any, components: dict[str, Component],
             broken: set[str]) -> dict[str, Reference]:
    """``[log]``: measured-data column = "component.variable"."""
    if not isinstance(raw, dict):
        problems.add("log", "expected a table column = \"component.variable\"")
        return {}
    if raw:
        missing = [c for c in LOG_COLUMNS if c not in raw]
        if missing:
            problems.add("log", f"missing column(s) {', '.join(missing)} (the measured-data "
                         f"format is time,{','.join(LOG_COLUMNS)})")
    log = {}
    for column, text in raw.items():
        try:
            ref = reference(problems, f"log.{column}", text, components, broken)
        except BrokenReferenceError:
            continue
        if ref is not None:
            log[column] = ref
    return log


def available_memory() -> int:
    """Physical memory available now (bytes); :data:`FALLBACK_MEMORY` where unknown."""
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return FALLBACK_MEMORY


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"


def check_recording_size(problems: Problems, start: float, stop: float, step: float,
                         columns: int, memory: int | None = None) -> None:
    """Refuse a run whose recording (one row of ``columns`` + time per step) would take more
    than :data:`MEMORY_SHARE` of the available memory.

    Parameters
    ----------
    start, stop, step : float
        The scenario's times (s).
    columns : int
        Recorded variables (besides time).
    memory : int, optional
        Available memory (bytes); default :func:`available_memory`.
    """
    rows = round((stop - start) / step) + 1
    needed = rows * (columns + 1) * BYTES_PER_VALUE
    memory = available_memory() if memory is None else memory
    if needed > MEMORY_SHARE * memory:
        problems.add("scenario.stop_time", f"the recording of {stop - start:g} s at "
                     f"{step:g} s would be {rows:,} rows x {columns + 1} columns = "
                     f"{_size(needed)}, more than {MEMORY_SHARE:.0%} of the {_size(memory)} of "
                     "memory available; expected a shorter run (stop_time - start_time) or "
                     "fewer recorded variables")
