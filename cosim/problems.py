"""Collecting a scenario's problems: every one at once, each with its file and key."""

from __future__ import annotations

import difflib
import math
from typing import Any

from cosim.fmu_files import VariableInfo


class Problems:
    """The problems found in one scenario file.

    Parameters
    ----------
    origin : str
        The file, the prefix of every message.
    """

    def __init__(self, origin: str):
        self.origin = origin
        self.items: list[str] = []

    def add(self, key: str, message: str) -> None:
        """Record ``<origin>: <key>: <message>``."""
        self.items.append(f"{self.origin}: {key}: {message}")


def check_keys(problems: Problems, where: str, table: dict, allowed: set[str]) -> None:
    """One problem per key of ``table`` not in ``allowed``."""
    for key in table:
        if key not in allowed:
            problems.add(f"{where}.{key}" if where else key,
                         f"unknown key (expected one of {', '.join(sorted(allowed))})")


def number(problems: Problems, key: str, value: Any, positive: bool = False) -> float | None:
    """``value`` as a finite float (positive when asked), or None after adding a problem."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        problems.add(key, f"expected a finite number, got {value!r}")
        return None
    if positive and value <= 0:
        problems.add(key, f"expected a positive number, got {value!r}")
        return None
    return float(value)


def type_problem(var: VariableInfo, value: Any) -> str | None:
    """Why ``value`` cannot be given to ``var`` (wrong type, NaN or infinite), or None."""
    if var.type == "Real":
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if ok and not math.isfinite(value):
            return f"expected a finite Real value, got {value!r}"
    elif var.type in ("Integer", "Enumeration"):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif var.type == "Boolean":
        ok = isinstance(value, bool)
    else:
        ok = isinstance(value, str)
    return None if ok else f"expected {a(var.type)} value, got {value!r}"


def a(word: str) -> str:
    """``word`` with its indefinite article."""
    return f"{'an' if word[0] in 'aeiou' else 'a'} {word}"


def suggest(name: str, variables: dict[str, VariableInfo], causality: str | None) -> str:
    """``; did you mean 'x'?`` for the closest variable name (of ``causality``), or the list."""
    pool = [v.name for v in variables.values() if causality is None or v.causality == causality]
    close = difflib.get_close_matches(name, pool, n=1)
    return f"; did you mean {close[0]!r}?" if close else (
        f"; its {causality}s are {', '.join(pool)}" if pool and causality else "")
