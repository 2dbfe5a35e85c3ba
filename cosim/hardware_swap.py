"""``--hardware URL``: the components of ``[hardware]`` replaced by one GimbalHardware FMU.

The swap works on the parsed scenario: every reference ``(component, variable)`` to a
replaced component becomes ``("hardware", "<channel>.<variable>")`` in the connections,
the record, the gimbals and the log (the plants and the hardware FMU share one interface per
channel, fmus/catalog.py). The replaced components' own parameters do not carry over (the
gimbals are where they are).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from cosim.model import Component, Connection, Reference
from cosim.problems import Problems
from cosim.wiring import check_connections, check_inputs_fed

HARDWARE_COMPONENT = "hardware"
HARDWARE_FMU = "GimbalHardware"
HARDWARE_CHANNELS = ("inner", "outer")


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
    hardware_table = {"fmu": HARDWARE_FMU,
                      "parameters": {"port": url, "period": ratio * step, **(parameters or {})},
                      # a gimbal the scenario does not use is held at 0 V
                      "start": {f"{ch}.voltage": 0.0 for ch in idle}}
    if ratio != 1:
        hardware_table["step"] = ratio * step
    hardware = load(hardware_table)
    if hardware is None:
        return parts

    def swap(ref: Reference) -> Reference:
        comp, var = ref
        if comp not in replaced:
            return ref
        name = f"{replaced[comp]}.{var}"
        if name not in hardware.variables:
            problems.add(f"hardware.{comp}", f"{comp}.{var} has no counterpart on "
                         f"{HARDWARE_FMU} (no variable {name!r})")
        return HARDWARE_COMPONENT, name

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
    record = [swap(r) for r in parts.record] + [(HARDWARE_COMPONENT, "round_trip")]
    gimbals = {g: (swap(sp), swap(pos)) for g, (sp, pos) in parts.gimbals.items()}
    log = {column: swap(ref) for column, ref in parts.log.items()}
    return Parts(components, connections, record, gimbals, log)
