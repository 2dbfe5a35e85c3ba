"""``--hardware URL``: the components of ``[hardware]`` replaced by one GimbalHardware FMU.

The swap works on the parsed scenario: every reference ``(component, variable)`` to a
replaced component becomes ``("hardware", "<channel>.<variable>")`` in the connections,
the record, the gimbals and the log (the plants and the hardware FMU share one interface per
channel, fmus/catalog.py). The replaced components' own parameters do not carry over (the
gimbals are where they are), except one: each replaced component's ``initial_position``
becomes its channel's ``approach_target``, where the move to the start brings the gimbal
before t = 0 (hardware/approach.py): the gimbal then starts where the model-in-the-loop
plant starts. (That is the scenario's state at t0, which the MIL run's tracking figures
are computed from; the flare scenario puts it at the set point's start, (2.9)/(2.10) at
t = 0. The set point FMU's initial output would need an FMU instantiated to read; the
plant parameter is in the scenario already.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from cosim.model import Component, Connection, Reference
from cosim.problems import Problems, check_keys, number
from cosim.wiring import check_connections, check_inputs_fed
from hardware.approach import setting_fields
from hardware.device_clock import SAMPLE_DEVICE_TIME, SETPOINT_DEVICE_TIME
from hardware.link import COUNTERS, FAULT_OUTPUT, STATUS_OUTPUT, counter_output
from measures.accuracy import MEASURED_AT

HARDWARE_COMPONENT = "hardware"
HARDWARE_FMU = "GimbalHardware"
HARDWARE_CHANNELS = ("inner", "outer")
#: the key of ``[hardware]`` that holds the move to the start's settings, not a component
APPROACH_KEY = "approach"
#: the replaced component's parameter that says where its gimbal starts
START_PARAMETER = "initial_position"


def load_approach(problems: Problems, raw: Any) -> dict[str, float]:
    """``[hardware.approach]``: the move to the start's settings (the fields of
    hardware/approach.py's ``ApproachSettings``, each a positive number) as the hardware
    FMU's ``approach.<key>`` parameters."""
    where = f"hardware.{APPROACH_KEY}"
    if not isinstance(raw, dict):
        problems.add(where, "expected a table of the move to the start's settings")
        return {}
    names = {f.name for f in setting_fields()}
    check_keys(problems, where, raw, names)
    out = {}
    for key, value in raw.items():
        if key in names:
            value = number(problems, f"{where}.{key}", value, positive=True)
            if value is not None:
                out[f"{APPROACH_KEY}.{key}"] = value
    return out


@dataclass
class Parts:
    """The parts of a scenario the swap rewrites."""

    components: dict[str, Component]
    connections: list[Connection]
    record: list[Reference]
    gimbals: dict[str, tuple[Reference, Reference]]
    log: dict[str, Reference]


def swap_in_hardware(problems: Problems, parts: Parts, table: dict[str, str], url: str,
                     step: float, parameters: dict[str, Any] | None,
                     load: Callable[[dict], Component | None]) -> Parts:
    """Replace the components of ``table`` (component -> channel) by the hardware FMU.

    Parameters
    ----------
    problems : Problems
    parts : Parts
        The validated scenario parts.
    table : dict
        ``[hardware]``: component -> ``inner`` | ``outer``.
    url : str
        pyserial URL of the gimbals (the FMU's ``port``).
    step : float
        The scenario's base step (s).
    parameters : dict, optional
        Extra parameters of the hardware FMU (baudrate, realtime...).
    load : callable
        Loads a component table as ``[components.hardware]`` (checks included).

    Returns
    -------
    Parts
        The swapped parts; ``parts`` unchanged when the swap is impossible (problems added).
    """
    if not isinstance(table, dict) or not table:
        problems.add("hardware", "--hardware needs a [hardware] table saying which components "
                     "the hardware replaces (component = \"inner\" | \"outer\")")
        return parts
    if HARDWARE_COMPONENT in parts.components:
        problems.add(f"components.{HARDWARE_COMPONENT}", "the name is taken by the hardware "
                     "swap; rename the component")
        return parts
    replaced = {c: ch for c, ch in table.items()
                if c in parts.components and ch in HARDWARE_CHANNELS}
    if not replaced:
        return parts  # the [hardware] table's own problems are reported
    ratios = {parts.components[c].step_ratio for c in replaced}
    ratio = ratios.pop() if len(ratios) == 1 else 1
    idle = [ch for ch in HARDWARE_CHANNELS if ch not in replaced.values()]
    starts = {}
    for comp, channel in replaced.items():
        start = _start_position(parts.components[comp])
        if start is None:
            problems.add(f"hardware.{comp}", f"{comp} has no {START_PARAMETER} parameter: the "
                         "move to the start does not know where its gimbal starts")
        else:
            starts[f"{channel}.approach"] = True
            starts[f"{channel}.approach_target"] = start
    hardware_table = {"fmu": HARDWARE_FMU,
                      "parameters": {"port": url, "period": ratio * step, **starts,
                                     **(parameters or {})},
                      # a gimbal the scenario does not use is held at 0 V
                      "start": {f"{ch}.voltage": 0.0 for ch in idle}}
    if ratio != 1:
        hardware_table["step"] = ratio * step
    hardware = load(hardware_table)
    if hardware is None:
        return parts

    def swap(ref: Reference) -> Reference:
        new = swapped_reference(ref, replaced)
        if new != ref and new[1] not in hardware.variables:
            problems.add(f"hardware.{ref[0]}", f"{'.'.join(ref)} has no counterpart on "
                         f"{HARDWARE_FMU} (no variable {new[1]!r})")
        return new

    components = {n: c for n, c in parts.components.items() if n not in replaced}
    components[HARDWARE_COMPONENT] = hardware
    swapped = []
    for conn in parts.connections:
        (src, out), (dst, inp) = swap((conn.source, conn.output)), swap((conn.target, conn.input))
        swapped.append((f"hardware ({conn})", Connection(src, out, dst, inp)))
    valid = [c for c in swapped if HARDWARE_COMPONENT in (c[1].source, c[1].target)]
    connections = [c for _, c in swapped]
    if len(check_connections(problems, valid, components)) == len(valid):
        check_inputs_fed(problems, {HARDWARE_COMPONENT: hardware}, connections, set())
    record = [swap(r) for r in parts.record] + [
        (HARDWARE_COMPONENT, "round_trip"), (HARDWARE_COMPONENT, MEASURED_AT),
        (HARDWARE_COMPONENT, SETPOINT_DEVICE_TIME), (HARDWARE_COMPONENT, SAMPLE_DEVICE_TIME),
    ] + device_record() + approach_record(replaced.values())
    gimbals = {g: (swap(sp), swap(pos)) for g, (sp, pos) in parts.gimbals.items()}
    log = {column: swap(ref) for column, ref in parts.log.items()}
    return Parts(components, connections, record, gimbals, log)


def device_record() -> list[Reference]:
    """The hardware FMU's outputs on the device and the link that a run records: status
    bits, fault code and the link counters (cosim/report.py puts the counters' last values
    into metrics.json's ``link``)."""
    return [(HARDWARE_COMPONENT, STATUS_OUTPUT), (HARDWARE_COMPONENT, FAULT_OUTPUT),
            *((HARDWARE_COMPONENT, counter_output(c)) for c in COUNTERS)]


def swapped_reference(ref: Reference, table: dict[str, str]) -> Reference:
    """What ``ref`` becomes once the components of ``table`` (component -> channel) are
    replaced by the hardware FMU: ``inner_plant.position`` -> ``hardware.inner.position``."""
    comp, var = ref
    if comp not in table:
        return ref
    return HARDWARE_COMPONENT, f"{table[comp]}.{var}"


def approach_record(channels) -> list[Reference]:
    """The hardware FMU's outputs on the move to the start that a run records (constant
    over the run; cosim/report.py puts them into metrics.json)."""
    return [(HARDWARE_COMPONENT, "approach_duration"),
            *((HARDWARE_COMPONENT, f"{ch}.approach_error") for ch in HARDWARE_CHANNELS
              if ch in channels)]


def _start_position(component: Component) -> float | None:
    """Where ``component`` (a plant) starts (rad): its ``initial_position`` as the scenario
    sets it, else its FMU's start value; None when it has none."""
    if START_PARAMETER in component.parameters:
        return float(component.parameters[START_PARAMETER])
    info = component.variables.get(START_PARAMETER)
    if info is None or info.start is None:
        return None
    return float(info.start)
