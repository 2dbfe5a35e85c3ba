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

The search (Nelder-Mead from a grid of starts on the non-linear inner plant of
models/data/inner.toml) finds such a pair; its figure bounds the true minimum from above,
so a figure below 2 mrad says that the first two samples do not hold the goal out of reach.

    .venv/bin/python tools/rig_start_bound.py [--late 0.001]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hardware.link_defaults import SAMPLE_LEAD
from models import make_plant
from models.drive import VOLTAGE_LIMIT
from models.flare import FlareSetpoint

#: the control period (s), the scenario's communication step
PERIOD = 0.01
#: a step's command reaches the device this late after the step's start (s): the hardware
#: FMU's send_offset and half a SETPOINT round trip (tests/fmus/test_first_sample.py)
SEND_DELAY = 0.5e-3


def first_errors(plant, setpoint, commands: tuple[float, float], late: float,
                 sample_lead: float = SAMPLE_LEAD) -> tuple[float, float]:
    """The errors (rad) of samples 1 and 2 when the first command acts from
    ``SEND_DELAY`` and the second from ``PERIOD + SEND_DELAY + late`` (s); 0 V before."""
    plant.reset(setpoint(0.0))
    schedule = [(0.0, 0.0), (SEND_DELAY, commands[0]), (PERIOD + SEND_DELAY + late, commands[1])]
    now, errors = 0.0, []
    for k in (1, 2):
        due = k * PERIOD - sample_lead
        for (start, volts), (end, _) in zip(schedule, [*schedule[1:], (math.inf, 0.0)],
                                            strict=True):
            a, b = max(start, now), min(end, due)
            if b > a:
                plant.step(volts, b - a)
                now = b
        errors.append(setpoint(k * PERIOD) - plant.position)
    return errors[0], errors[1]


def two_sample_mrms(e1: float, e2: float) -> float:
    """The larger of the first two mRMS values (4.3), counted from k = 1 (rad)."""
    return max(abs(e1), math.sqrt((e1 * e1 + e2 * e2) / 2.0))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--late", type=float, default=1e-3,
                        help="how late the second command may be (s, default 0.001)")
    args = parser.parse_args(argv)
    flare = FlareSetpoint()
    plant = make_plant("inner", "nonlinear")
    timings = (0.0, args.late)

    def worst(u) -> float:
        u = np.clip(u, -VOLTAGE_LIMIT, VOLTAGE_LIMIT)
        return max(two_sample_mrms(*first_errors(plant, lambda t: flare(t)[0], tuple(u), d))
                   for d in timings)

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
        e1, e2 = first_errors(plant, lambda t: flare(t)[0], tuple(u), d)
        print(f"  lateness {d * 1e3:g} ms: errors {e1 * 1e3:.3f}, {e2 * 1e3:.3f} mrad")
    return 0


if __name__ == "__main__":
    sys.exit(main())
