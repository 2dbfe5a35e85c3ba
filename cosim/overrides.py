"""``--set component.variable=value``: settings applied on top of a scenario file."""

from __future__ import annotations

import tomllib
from typing import Any


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse one ``--set`` value.

    Parameters
    ----------
    text : str
        ``component.variable=value``; the value is a TOML scalar (1.5, true, "text", nan),
        or a bare word taken as a string.

    Returns
    -------
    (str, str, value)
        Component, variable and value.

    Raises
    ------
    ValueError
        ``text`` is not ``component.variable=value``.
    """
    target, sep, raw = text.partition("=")
    comp, dot, var = target.strip().partition(".")
    if not sep or not dot or not comp or not var:
        raise ValueError(f"--set {text!r}: expected component.variable=value")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word: a string
    return comp, var, value


def group_overrides(texts: list[str]) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """Parse every ``--set``: ({component: {variable: value}}, [messages for bad ones])."""
    by_component: dict[str, dict[str, Any]] = {}
    bad = []
    for text in texts:
        try:
            comp, var, value = parse_override(text)
        except ValueError as exc:
            bad.append(str(exc))
            continue
        by_component.setdefault(comp, {})[var] = value
    return by_component, bad
