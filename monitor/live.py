"""``gimbal run --monitor [HOST:]PORT``: the glue between cli/run.py and the live view.

:func:`open_listener` comes first (bad input before the long work), :func:`start` once the
scenario is loaded, :func:`end` after the run's files are written.
"""

from __future__ import annotations

import sys

from cosim.criterion_values import gimbal_columns
from cosim.master import record_columns
from cosim.report import mrms_window
from monitor.address import Address, AddressError, listen, parse, warning
from monitor.feed import Monitor

#: --linger's default (s): the final state stays served this long after the run
LINGER_S = 5.0


def open_listener(text: str):
    """(Address, listening socket) of ``--monitor TEXT``; a warning is printed when it is
    reachable from other machines.

    Raises
    ------
    AddressError
        Malformed, or the port is in use (the caller's exit 2).
    """
    address = parse(text)
    sock = listen(address)
    note = warning(address)
    if note:
        print(note, file=sys.stderr, flush=True)
    return address, sock


def meta(scenario, hardware: bool, paced: bool) -> dict:
    """The run's description for the page (monitor/state.py ``RunState``)."""
    columns = record_columns(scenario)
    return {"scenario": scenario.name, "description": scenario.description,
            "start_time": scenario.start_time, "stop_time": scenario.stop_time,
            "step": scenario.step, "steps": scenario.steps, "columns": columns,
            "gimbals": gimbal_columns(scenario, columns),
            "mrms_window": mrms_window(scenario.step), "hardware": hardware, "paced": paced,
            "criteria": [c.text for c in scenario.criteria]}


def start(listener: tuple[Address, object], scenario, pacer, hardware: bool) -> Monitor:
    """Start the server process for this run and register the move to the start's
    observer (a hardware run: the hardware FMU runs in this interpreter)."""
    address, sock = listener
    monitor = Monitor(sock, address, meta(scenario, hardware, pacer is not None), pacer)
    if hardware:
        from fmus.hardware import APPROACH_OBSERVERS

        APPROACH_OBSERVERS.append(monitor.approach_sample)
    print(f"monitor: {monitor.url}", flush=True)
    return monitor


def end(monitor: Monitor, out, result, linger: float) -> None:
    """The run's files are written: show the final state, serve it ``linger`` s (or until
    Ctrl-C), then stop the server."""
    from fmus.hardware import APPROACH_OBSERVERS

    if monitor.approach_sample in APPROACH_OBSERVERS:
        APPROACH_OBSERVERS.remove(monitor.approach_sample)
    try:
        monitor.finish(out, "finished" if result.completed else "failed", result.error)
        monitor.linger(linger)
    except KeyboardInterrupt:  # a Ctrl-C before the linger's own wait: the run is done
        print("monitor: stopped", flush=True)
    finally:
        monitor.close()


__all__ = ["LINGER_S", "AddressError", "end", "meta", "open_listener", "start"]
