"""Acceptance criteria of a scenario: ``"<metric> <op> <number>"``, e.g.
``"max_mrms.outer < 2.0e-3"``."""

from __future__ import annotations

import operator
import re
from dataclasses import dataclass

OPERATORS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}
GIMBAL_METRICS = ("max_mrms", "rms_error", "max_abs_error")
RUN_METRICS = ("real_time_factor", "wall_time_s")
_PATTERN = re.compile(r"^\s*([A-Za-z_][\w.]*)\s*(<=|>=|<|>)\s*(\S+)\s*$")


@dataclass(frozen=True)
class Criterion:
    """One acceptance criterion."""

    text: str
    metric: str
    op: str
    limit: float

    def evaluate(self, value: float | None) -> bool:
        """True when ``value`` satisfies the criterion (a missing value fails)."""
        return value is not None and OPERATORS[self.op](value, self.limit)


def parse_criterion(text: str, gimbals: set[str]) -> Criterion:
    """Parse ``text``; raises ValueError saying what was expected."""
    match = _PATTERN.match(text) if isinstance(text, str) else None
    if match is None:
        raise ValueError(f"{text!r} is not '<metric> <op> <number>' (op one of "
                         f"{', '.join(OPERATORS)})")
    metric, op, number = match.groups()
    try:
        limit = float(number)
    except ValueError:
        raise ValueError(f"{text!r}: limit {number!r} is not a number") from None
    head, _, gimbal = metric.partition(".")
    if head in GIMBAL_METRICS:
        if gimbal not in gimbals:
            known = ", ".join(sorted(gimbals)) or "none defined in [gimbals]"
            raise ValueError(f"{text!r}: unknown gimbal {gimbal!r} (known: {known})")
    elif metric not in RUN_METRICS:
        raise ValueError(f"{text!r}: unknown metric {metric!r}; expected "
                         f"{' / '.join(m + '.<gimbal>' for m in GIMBAL_METRICS)} or "
                         f"{' / '.join(RUN_METRICS)}")
    return Criterion(text.strip(), metric, op, limit)
