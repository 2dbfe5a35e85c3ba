"""Small scalar functions the thesis models are built from: fitted polynomials held at
the edge of their fitted range, band look-ups, the dead-zone gate and the limit stop."""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Sequence


class EdgeHeldPolynomial:
    """A polynomial fitted on ``domain`` and held at the edge value outside it.

    Parameters
    ----------
    coefficients : sequence of float
        Highest power first (numpy.polyval order).
    domain : (float, float)
        Range of the fit; arguments are clipped to it before evaluation.
    """

    __slots__ = ("coefficients", "high", "low")

    def __init__(self, coefficients: Sequence[float], domain: tuple[float, float]):
        self.coefficients = tuple(float(c) for c in coefficients)
        self.low, self.high = float(domain[0]), float(domain[1])

    def __call__(self, u: float) -> float:
        return horner(self.coefficients, self.edge_argument(u))

    def edge_argument(self, u: float) -> float:
        """The argument clipped to the domain."""
        return self.low if u < self.low else self.high if u > self.high else u


def horner(coefficients: Sequence[float], x: float) -> float:
    """Evaluate a polynomial (highest power first) at ``x`` by Horner's rule (faster than
    numpy.polyval for a scalar)."""
    result = 0.0
    for c in coefficients:
        result = result * x + c
    return result


class Bands:
    """Piecewise-constant look-up by band.

    Parameters
    ----------
    edges : sequence of float
        Increasing band edges.
    values : sequence
        ``len(edges) + 1`` values, one per band.
    lower_inclusive : bool
        True: band k covers ``[edges[k-1], edges[k])`` (3.18). False: ``(edges[k-1],
        edges[k]]`` (3.29).
    """

    __slots__ = ("_find", "edges", "values")

    def __init__(self, edges: Sequence[float], values: Sequence, lower_inclusive: bool):
        if len(values) != len(edges) + 1:
            raise ValueError(f"{len(edges)} edges need {len(edges) + 1} values, got {len(values)}")
        if any(b <= a for a, b in itertools.pairwise(edges)):
            raise ValueError(f"band edges must increase: {list(edges)}")
        self.edges = tuple(float(e) for e in edges)
        self.values = tuple(values)
        self._find = bisect.bisect_right if lower_inclusive else bisect.bisect_left

    def __call__(self, x: float):
        return self.values[self._find(self.edges, x)]


def dead_zone_gate(u_f: float, dead_zone: float) -> float:
    """(3.14)-(3.15), (3.25)-(3.26): pass ``u_f`` when ``|u_f| > dead_zone``, else 0."""
    return u_f if (u_f > dead_zone or u_f < -dead_zone) else 0.0


def limit_stop_torque(theta: float, omega: float, lower: float, upper: float,
                      stiffness: float, damping: float, engaged_below: bool | None = None
                      ) -> float:
    """Load torque of the end stops, (3.11) with a damper (N.m).

    (3.11) prints ``K_LL (theta_LL - theta)`` below the lower limit; in (3.1d) the load
    torque is subtracted, so for the stop to push the gimbal back the printed gains must be
    negative. We write the restoring form with a positive ``stiffness`` and add a damper
    that acts only beyond the switch (see the parameter files).

    ``engaged_below`` freezes which stop acts (True: lower, False: upper) whatever
    ``theta``; by default it follows ``theta``.
    """
    if engaged_below is None:
        if lower <= theta <= upper:
            return 0.0
        engaged_below = theta < lower
    limit = lower if engaged_below else upper
    return stiffness * (theta - limit) + damping * omega
