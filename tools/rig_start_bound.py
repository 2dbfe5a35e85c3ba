"""How low can any controller keep the inner gimbal's first two errors on the rig, when the
second command may arrive late? (issue 23: is the late second step a floor of physics?)

The hardware FMU's timing (fmus/hardware.py): each command reaches the device
``send_delay`` after its step's start, and the position is measured ``sample_lead`` before
each step's end. The errors of the first two samples, ``e_k = theta_sp(kT) -
theta(kT - sample_lead)``, depend only on the first two commands, and both are fixed before
the second one's lateness can be seen (the second is computed from the measurement at
``T - sample_lead``). So whatever the controller, its max mRMS (4.3), counted over
k = 1..K as metrics.json counts it, is at least

    min over (u_0, u_1) in [-24, 24] V of max over the lateness of
        max(|e_1|, sqrt((e_1^2 + e_2^2) / 2)).

The two commands are played by :class:`Scripted` through analysis/closed_loop.py's rig
timing (its ``late`` and ``sample_lead``: the same model the tests and the tuner use). The
search (Nelder-Mead from a grid of starts on the non-linear inner plant of
models/data/inner.toml) finds such a pair; its figure bounds the true minimum from above,
so a figure below 2 mrad says that the first two samples do not hold the goal out of reach.

    .venv/bin/python tools/rig_start_bound.py [--late 0.001]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.closed_loop import simulate_closed_loop
from hardware.link_defaults import PERIOD, SAMPLE_LEAD, SEND_OFFSET
from models import make_plant
from models.drive import VOLTAGE_LIMIT
from models.flare import FlareSetpoint

#: a step's command reaches the device this late after the step's start (s): the hardware
#: FMU's send_offset (the link's own latency not counted)
SEND_DELAY = SEND_OFFSET


class Scripted:
    """A "controller" that plays given commands (V), one a sample, whatever it measures:
    any controller's first commands, for :func:`analysis.closed_loop.simulate_closed_loop`."""

    def __init__(self, commands, period: float = PERIOD):
        self.commands, self.period, self.k = list(commands), period, 0

    def reset(self, setpoint: float, measured: float) -> None:
        self.k = 0

    def first_output(self, *inputs: float) -> float:
        return self.commands[0]

    def update(self, *inputs: float) -> float:
        u = self.commands[self.k]
        self.k += 1
        return u


def first_two(plant, setpoint, commands, late: float):
    """The run of the first two samples (analysis.closed_loop.ClosedLoopRun) when the first
    command acts from ``SEND_DELAY`` and the second from ``PERIOD + SEND_DELAY + late`` (s);
    0 V before."""
    return simulate_closed_loop(plant, Scripted(commands), setpoint, 2 * PERIOD,
                                sample_lead=SAMPLE_LEAD, late=[SEND_DELAY, SEND_DELAY + late])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--late", type=float, default=1e-3,
                        help="how late the second command may be (s, default 0.001)")
    args = parser.parse_args(argv)
    flare = FlareSetpoint()
    plant = make_plant("inner", "nonlinear")
    timings = (0.0, args.late)

    def setpoint(t: float) -> float:
        return flare(t)[0]

    def worst(u) -> float:
        u = np.clip(u, -VOLTAGE_LIMIT, VOLTAGE_LIMIT)
        return max(first_two(plant, setpoint, u, d).max_mrms for d in timings)

    best = None
    for u0 in np.linspace(0.0, VOLTAGE_LIMIT, 9):
        for u1 in np.linspace(-VOLTAGE_LIMIT, VOLTAGE_LIMIT, 9):
            found = minimize(worst, [u0, u1], method="Nelder-Mead",
                             options={"xatol": 1e-4, "fatol": 1e-10})
            if best is None or found.fun < best.fun:
                best = found
    u = np.clip(best.x, -VOLTAGE_LIMIT, VOLTAGE_LIMIT)
    print(f"second command on time or {args.late * 1e3:g} ms late, SAMPLE {SAMPLE_LEAD * 1e3:g} "
          f"ms before each step's end, commands {SEND_DELAY * 1e3:g} ms after its start:")
    print(f"  first two commands {u[0]:.3f} V, {u[1]:.3f} V: the larger of the first two "
          f"mRMS values {best.fun * 1e3:.3f} mrad in the worse timing")
    for d in timings:
        e1, e2 = first_two(plant, setpoint, u, d).error[1:3]
        print(f"  lateness {d * 1e3:g} ms: errors {e1 * 1e3:.3f}, {e2 * 1e3:.3f} mrad")
    return 0


if __name__ == "__main__":
    sys.exit(main())
