"""Acceptance criteria of a scenario, e.g. ``"max_mrms.outer < 2.0e-3"``,
``"max_abs(inner_plant.position, 1.0:2.0) < 5.1"``, ``"recovery.inner < 0.5"`` or
``'event("watchdog")'``.

:data:`CRITERION_FORMS` declares every form once: :func:`parse_criterion` accepts exactly
those, cosim/report.py evaluates them, and the reference table of docs/scenarios.md is
generated from it (``gimbal docs``).
"""

from __future__ import annotations

import operator
import re
from dataclasses import dataclass
from typing import Any

from cosim.problems import Problems
from hardware.link import DEVICE_EVENT_NAMES

OPERATORS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge}
GIMBAL_METRICS = ("max_mrms", "rms_error", "max_abs_error")
RUN_METRICS = ("real_time_factor", "wall_time_s")
#: bounds on a recorded variable, over the run or a window of it
BOUNDS = ("max", "min", "max_abs")
#: the time from the end of the last fault until a gimbal's mRMS is back below the goal
RECOVERY = "recovery"
#: the metric of ``event("name")``: 1 when the run saw the device fault or event, else 0
EVENT = "event"


@dataclass(frozen=True)
class CriterionForm:
    """One form of criterion, for the loader's messages and the docs.

    Attributes
    ----------
    form : str
        Its shape (``<op>`` one of :data:`OPERATORS`).
    example : str
        A criterion of this form that the demo's scenario accepts (tested).
    doc : str
        What the value is.
    """

    form: str
    example: str
    doc: str


#: every form of criterion, in the order the docs list them
CRITERION_FORMS = (
    CriterionForm("<metric>.<gimbal> <op> X", "max_mrms.outer < 2.0e-3",
                  f"a gimbal's figure over the run (rad): {', '.join(GIMBAL_METRICS)} "
                  "(maximum moving RMS (4.3) of set point minus position, its RMS, its "
                  "largest magnitude)"),
    CriterionForm("<run figure> <op> X", "real_time_factor > 1.0",
                  f"{' or '.join(RUN_METRICS)} of the simulation loop"),
    CriterionForm("max(VAR) <op> X", "max(inner_plant.position) < 5.135",
                  "largest value of a recorded variable over the run (in its unit)"),
    CriterionForm("min(VAR) <op> X", "min(outer_plant.position) > 1.855",
                  "smallest value of a recorded variable over the run"),
    CriterionForm("max_abs(VAR, A:B) <op> X", "max_abs(inner_controller.voltage, 1.0:2.0) < 24",
                  "largest magnitude of a recorded variable over the samples A <= t <= B "
                  "(seconds); `max(VAR, A:B)` and `min(VAR, A:B)` take a window too"),
    CriterionForm(f"{RECOVERY}.<gimbal> <op> T", f"{RECOVERY}.inner < 0.5",
                  "seconds from the end of the last fault until the gimbal's moving RMS "
                  "(4.3) is below the accuracy goal (2.00 mrad) and stays there to the end "
                  "of the run; none when it never gets there (the criterion fails)"),
    CriterionForm('event("NAME")', 'event("watchdog")',
                  "the run saw the device's fault or event NAME ("
                  + ", ".join(DEVICE_EVENT_NAMES) + "); `not event(\"NAME\")`: it did not. "
                  "Needs `--hardware`"),
)

_OP = r"(<=|>=|<|>)"
_PATTERN = re.compile(rf"^\s*([A-Za-z_][\w.]*)\s*{_OP}\s*(\S+)\s*$")
_BOUND = re.compile(rf"^\s*({'|'.join(sorted(BOUNDS, key=len, reverse=True))})\s*\(\s*"
                    r"([^,()\s]+)\s*(?:,\s*([^:()\s]+)\s*:\s*([^:()\s]+)\s*)?\)"
                    rf"\s*{_OP}\s*(\S+)\s*$")
_EVENT = re.compile(r"""^\s*(not\s+)?event\s*\(\s*["']([^"']*)["']\s*\)\s*$""")


@dataclass(frozen=True)
class Criterion:
    """One acceptance criterion.

    Attributes
    ----------
    text : str
        As written.
    metric : str
        What the value is: ``max_mrms.outer``, ``real_time_factor``, ``max``/``min``/
        ``max_abs`` (with :attr:`variable`), ``recovery.inner``, ``event.watchdog``.
    op : str
        One of :data:`OPERATORS`.
    limit : float
    variable : str or None
        ``component.variable`` of a bound (``max(VAR)``); after ``--hardware`` the column
        it is recorded as.
    window : (float, float) or None
        A bound's window (s), both ends included; None: the whole run.
    """

    text: str
    metric: str
    op: str
    limit: float
    variable: str | None = None
    window: tuple[float, float] | None = None

    @property
    def gimbal(self) -> str | None:
        """The gimbal the criterion judges (gimbal figures, recovery), else None."""
        head, _, name = self.metric.partition(".")
        return name if head in (*GIMBAL_METRICS, RECOVERY) else None

    @property
    def device_event(self) -> str | None:
        """The device fault or event an ``event("NAME")`` criterion is about, else None."""
        head, _, name = self.metric.partition(".")
        return name if head == EVENT else None

    def evaluate(self, value: float | None) -> bool:
        """True when ``value`` satisfies the criterion (a missing value fails)."""
        return value is not None and OPERATORS[self.op](value, self.limit)


def _limit(text: str, number: str) -> float:
    try:
        return float(number)
    except ValueError:
        raise ValueError(f"{text!r}: limit {number!r} is not a number") from None


def _expected() -> str:
    return "; expected one of the forms " + ", ".join(f"'{f.form}'" for f in CRITERION_FORMS)


def parse_criterion(text: str, gimbals: set[str]) -> Criterion:
    """Parse ``text``; raises ValueError saying what was expected.

    A bound's variable is not checked here (the loader checks it against the record).
    """
    if not isinstance(text, str):
        raise ValueError(f"{text!r} is not a string{_expected()}")
    if (match := _EVENT.match(text)) is not None:
        negated, name = match.groups()
        if name not in DEVICE_EVENT_NAMES:
            raise ValueError(f"{text!r}: unknown device fault or event {name!r} (expected one "
                             f"of {', '.join(DEVICE_EVENT_NAMES)})")
        return Criterion(text.strip(), f"{EVENT}.{name}", "<" if negated else ">=", 1.0)
    if (match := _BOUND.match(text)) is not None:
        bound, variable, low, high, op, number = match.groups()
        window = None
        if low is not None:
            try:
                window = (float(low), float(high))
            except ValueError:
                raise ValueError(f"{text!r}: window {low}:{high} is not two numbers of "
                                 "seconds 'A:B'") from None
            if not window[0] < window[1]:
                raise ValueError(f"{text!r}: window {low}:{high} is empty (expected A < B)")
        return Criterion(text.strip(), bound, op, _limit(text, number), variable, window)
    match = _PATTERN.match(text)
    if match is None:
        raise ValueError(f"{text!r} is not '<metric> <op> <number>' (op one of "
                         f"{', '.join(OPERATORS)}){_expected()}")
    metric, op, number = match.groups()
    limit = _limit(text, number)
    head, _, gimbal = metric.partition(".")
    if head in (*GIMBAL_METRICS, RECOVERY):
        if gimbal not in gimbals:
            known = ", ".join(sorted(gimbals)) or "none defined in [gimbals]"
            raise ValueError(f"{text!r}: unknown gimbal {gimbal!r} (known: {known})")
    elif metric not in RUN_METRICS:
        raise ValueError(f"{text!r}: unknown metric {metric!r}; expected "
                         f"{' / '.join(m + '.<gimbal>' for m in (*GIMBAL_METRICS, RECOVERY))}"
                         f" or {' / '.join(RUN_METRICS)}{_expected()}")
    return Criterion(text.strip(), metric, op, limit)


def is_device_criterion(text: Any) -> bool:
    """Whether ``text`` is an ``event("NAME")`` criterion (which needs ``--hardware``)."""
    return isinstance(text, str) and _EVENT.match(text) is not None


def load_criteria(problems: Problems, raw: Any, gimbals: set[str]
                  ) -> list[tuple[int, Criterion]]:
    """``scenario.criteria``: (index, criterion) of each valid one; a problem for each other."""
    if not isinstance(raw, list):
        problems.add("scenario.criteria", "expected a list of strings like "
                     "'max_mrms.outer < 2.0e-3'")
        return []
    criteria = []
    for i, text in enumerate(raw):
        try:
            criteria.append((i, parse_criterion(text, gimbals)))
        except ValueError as exc:
            problems.add(f"scenario.criteria[{i}]", str(exc))
    return criteria
