"""References ``component.variable`` and connections ``a.output -> b.input``.

A component whose FMU could not be loaded (already reported once) is in ``broken``: a
reference to it is skipped without a second problem, and an input it would feed is not
reported as unconnected.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from typing import Any

from cosim.component_checks import unfed_input_problem
from cosim.errors import CosimError
from cosim.model import Component, Connection, Reference
from cosim.problems import Problems, a, suggest

CONNECTION = re.compile(r"^\s*(\w+)\.([\w.\[\]]+)\s*->\s*(\w+)\.([\w.\[\]]+)\s*$")
REFERENCE = re.compile(r"^\s*(\w+)\.([\w.\[\]]+)\s*$")


class BrokenReferenceError(CosimError):
    """A reference to a component that failed to load: skip, already reported."""


def reference(problems: Problems, key: str, text: Any, components: dict[str, Component],
              broken: Iterable[str] = (), causality: str | None = None) -> Reference | None:
    """Parse and check ``component.variable``; None (after adding a problem) when wrong.

    Raises
    ------
    BrokenReferenceError
        The component is one of ``broken``.
    """
    match = REFERENCE.match(text) if isinstance(text, str) else None
    if match is None:
        problems.add(key, f"expected 'component.variable', got {text!r}")
        return None
    comp, var = match.groups()
    if comp in broken:
        raise BrokenReferenceError(comp)
    if comp not in components:
        problems.add(key, f"unknown component {comp!r} in {text!r}")
        return None
    if var not in components[comp].variables:
        problems.add(key, f"{comp} has no variable {var!r}"
                     + suggest(var, components[comp].variables, causality))
        return None
    return comp, var


def parse_connections(problems: Problems, raw: Any, components: dict[str, Component],
                      broken: set[str]) -> tuple[list[tuple[str, Connection]], set[Reference]]:
    """The ``scenario.connections`` strings that name loaded components.

    Returns
    -------
    (list of (key, Connection), set of (component, input))
        The connections to check, with their keys, and the inputs fed from a broken
        component (not to be reported as unconnected).
    """
    if not isinstance(raw, list):
        problems.add("scenario.connections", "expected a list of 'a.output -> b.input' strings")
        return [], set()
    parsed, fed_by_broken = [], set()
    for i, text in enumerate(raw):
        key = f"scenario.connections[{i}]"
        match = CONNECTION.match(text) if isinstance(text, str) else None
        if match is None:
            problems.add(key, f"expected 'component.output -> component.input', got {text!r}")
            continue
        src, out, dst, inp = match.groups()
        if src in broken or dst in broken:
            fed_by_broken.add((dst, inp))
            continue
        parsed.append((key, Connection(src, out, dst, inp)))
    return parsed, fed_by_broken


def check_connections(problems: Problems, parsed: list[tuple[str, Connection]],
                      components: dict[str, Component]) -> list[Connection]:
    """Causality, type, unit and single-source checks; returns the valid connections."""
    connections: list[Connection] = []
    fed: dict[Reference, str] = {}
    for key, conn in parsed:
        text = str(conn)
        ok = True
        for comp, var, role in ((conn.source, conn.output, "output"),
                                (conn.target, conn.input, "input")):
            if comp not in components:
                problems.add(key, f"unknown component {comp!r} in {text!r}")
                ok = False
                continue
            info = components[comp].variables.get(var)
            if info is None:
                problems.add(key, f"{comp} has no variable {var!r}"
                             + suggest(var, components[comp].variables, role))
                ok = False
            elif info.causality != role:
                problems.add(key, f"{comp}.{var} is {a(info.causality)}; the "
                             f"{'source' if role == 'output' else 'target'} of a connection "
                             f"must be {a(role)} ({text!r})")
                ok = False
        if not ok:
            continue
        src = components[conn.source].variables[conn.output]
        dst = components[conn.target].variables[conn.input]
        if src.type != dst.type:
            problems.add(key, f"type mismatch: {conn.source}.{conn.output} is {src.type}, "
                         f"{conn.target}.{conn.input} is {dst.type}")
            continue
        if src.unit and dst.unit and src.unit != dst.unit:
            problems.add(key, f"unit mismatch: {conn.source}.{conn.output} is in {src.unit}, "
                         f"{conn.target}.{conn.input} in {dst.unit}")
            continue
        target = (conn.target, conn.input)
        if target in fed:
            problems.add(key, f"{conn.target}.{conn.input} is already connected by {fed[target]}")
            continue
        fed[target] = key
        connections.append(conn)
    return connections


def check_inputs_fed(problems: Problems, components: dict[str, Component],
                     connections: list[Connection], also_fed: set[Reference]) -> None:
    """Every input is connected or has a start value, except an input the FMU does not
    need (cosim.component_checks.unfed_input_problem)."""
    fed = {(c.target, c.input) for c in connections} | also_fed
    for comp in components.values():
        for var in comp.variables_of("input"):
            if (comp.name, var.name) not in fed and var.name not in comp.start:
                problem = unfed_input_problem(comp.model_name, var.name, comp.parameters)
                if problem:
                    problems.add(f"components.{comp.name}", problem)
