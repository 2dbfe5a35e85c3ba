"""Discrete transfer functions for the firmware controllers: Tustin at T = 10 ms from the
thesis's continuous forms, run sample by sample."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import signal


def tustin(num: Sequence[float], den: Sequence[float], period: float
           ) -> tuple[list[float], list[float]]:
    """Discretise ``num(s)/den(s)`` with the bilinear (Tustin) transform, as the thesis's
    Matlab ``c2d(..., 'tustin')`` did.

    Parameters
    ----------
    num, den : sequence of float
        Continuous numerator and denominator, highest power of s first.
    period : float
        Sample time T (s).

    Returns
    -------
    (b, a) : lists of float
        Coefficients of ``b(z^-1)/a(z^-1)`` with ``a[0] = 1``, same length.
    """
    if len(num) == 1 and len(den) == 1:
        # a static gain; cont2discrete would return (K - K z^-1)/(1 - z^-1), a pole at z = 1
        # cancelled by a zero, which leaves an integrator state accumulating rounding
        return [float(num[0]) / float(den[0])], [1.0]
    b, a, _ = signal.cont2discrete((list(num), list(den)), period, method="bilinear")
    b = np.atleast_1d(np.squeeze(b))
    a = np.atleast_1d(np.squeeze(a))
    b, a = b / a[0], a / a[0]
    n = max(len(b), len(a))
    b = np.concatenate((np.zeros(n - len(b)), b))  # cont2discrete pads on the left
    a = np.concatenate((a, np.zeros(n - len(a))))
    return b.tolist(), a.tolist()


class DiscreteFilter:
    """``y[k] = sum b_i x[k-i] - sum_{i>=1} a_i y[k-i]`` in transposed direct form II.

    Parameters
    ----------
    b, a : sequence of float
        Numerator and denominator in powers of ``z^-1``, ``a[0] = 1``, same length.
    """

    __slots__ = ("_zi", "a", "b", "state")

    def __init__(self, b: Sequence[float], a: Sequence[float]):
        if len(b) != len(a) or not a or a[0] != 1.0:
            raise ValueError("need b and a of one length with a[0] = 1")
        self.b = [float(v) for v in b]
        self.a = [float(v) for v in a]
        self.state = [0.0] * (len(a) - 1)
        # the steady state per unit input, computed here: a reset in a real-time step
        # (a controller's first sample) is then a multiplication, not a linear solve
        self._zi = (signal.lfilter_zi(self.b, self.a).tolist()
                    if self.state and abs(sum(self.a)) > 1e-12 else [0.0] * len(self.state))

    @property
    def dc_gain(self) -> float:
        """Gain at z = 1 (steady state)."""
        return sum(self.b) / sum(self.a)

    def reset(self, x0: float = 0.0) -> None:
        """Put the filter in steady state for a constant input ``x0`` (bumpless start: a
        high-pass, e.g. the feed-forward (4.16a), then starts at zero output)."""
        self.state = [z * x0 for z in self._zi]

    def __call__(self, x: float) -> float:
        b, a, z = self.b, self.a, self.state
        if len(z) == 1:  # first order (the PD and feed-forward terms): the loop below, unrolled
            y = b[0] * x + z[0]
            z[0] = b[1] * x - a[1] * y + 0.0
            return y
        y = b[0] * x + (z[0] if z else 0.0)
        n = len(z)
        for i in range(n):
            z[i] = b[i + 1] * x - a[i + 1] * y + (z[i + 1] if i + 1 < n else 0.0)
        return y
