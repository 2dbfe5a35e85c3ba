"""Stick-slip friction: Coulomb friction with a true rest state, and Stribeck friction.

The calibration base model (docs/design.md) has Coulomb friction that *sticks*: a gimbal at
rest stays at rest while the drive torque is below the break-away torque, instead of
creeping as a smoothed ``tanh`` law does. The law, with ``T`` every other torque on the
gimbal at rest (motor, load, effects, end stops):

* **stuck** (``omega = 0``): friction takes whatever value holds the gimbal, up to the
  break-away torque ``F_break = Fc + Fs``. The gimbal stays exactly where it is while
  ``|T| <= F_break``;
* **break-away**: at the instant ``|T|`` exceeds ``F_break`` the gimbal starts to slide in the
  direction of ``T``;
* **sliding** in direction ``s``: friction ``-s (Fc + Fs exp(-(omega/ws)^2))``, Coulomb plus
  the Stribeck term that fades with speed (``Fs`` = 0: plain Coulomb);
* **stop**: where the rate passes zero, the gimbal sticks if ``|T| <= F_break`` there, and
  slides on the other way otherwise.

This is Karnopp's model with an exact rest state: the plant integrator
(models/integrator.py) splits its steps at the break-away and stop instants, located to its
own accuracy, and holds rate and position exactly while stuck (models/nonlinear.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: friction state: at rest, held by friction
STUCK = 0


@dataclass(frozen=True)
class StickSlipFriction:
    """Coulomb friction with a rest state, plus optional Stribeck friction.

    Parameters
    ----------
    coulomb : float
        Sliding (Coulomb) friction torque Fc (N.m), >= 0.
    stribeck : float
        Extra friction at zero speed Fs (N.m), >= 0: the break-away torque is Fc + Fs.
    velocity : float
        Stribeck velocity ws (rad/s), > 0: where the extra friction has fallen to 1/e.
    """

    coulomb: float = 0.0
    stribeck: float = 0.0
    velocity: float = 1.0

    @property
    def breakaway(self) -> float:
        """The largest torque friction holds at rest, Fc + Fs (N.m)."""
        return self.coulomb + self.stribeck

    @property
    def active(self) -> bool:
        """Whether there is any friction (otherwise the plant needs no rest state)."""
        return self.breakaway > 0.0

    def sliding(self, omega: float) -> float:
        """Magnitude of the sliding friction at rate ``omega`` (N.m): Fc + Fs
        exp(-(omega/ws)^2)."""
        if self.stribeck == 0.0:
            return self.coulomb
        ratio = omega / self.velocity
        return self.coulomb + self.stribeck * math.exp(-ratio * ratio)

    def slope(self) -> float:
        """Largest ``|d sliding / d omega|`` (N.m.s/rad): the Stribeck term's, at
        ``omega = ws / sqrt(2)``."""
        return self.stribeck * math.sqrt(2.0 / math.e) / self.velocity

    def holds(self, torque: float) -> bool:
        """Whether friction holds a gimbal at rest under ``torque`` (N.m)."""
        return -self.breakaway <= torque <= self.breakaway

    def problems(self) -> list[str]:
        """Values no friction can have, naming their keys."""
        out = []
        if not self.coulomb >= 0.0:
            out.append(f"friction.coulomb = {self.coulomb!r} must be >= 0")
        if not self.stribeck >= 0.0:
            out.append(f"effects.stribeck_friction.torque = {self.stribeck!r} must be >= 0")
        if not self.velocity > 0.0:
            out.append(f"effects.stribeck_friction.velocity = {self.velocity!r} must be > 0")
        return out
