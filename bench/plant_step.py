"""Internal step of the non-linear plants: accuracy against a tight solve_ivp run and cost,
as ratios measured in one run (the machine is shared; absolute times are noisy).

    .venv/bin/python bench/plant_step.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models import load_builtin, make_plant
from tests.support import plant_reference as ref

DT = 0.01
STEPS = (4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4)
CASES = {"inner": (0.432, ref.inner_load_torque), "outer": (0.19, ref.outer_load_torque_low_band)}


def voltages(level: float) -> list[float]:
    return [level] * 25 + [0.0] * 40 + [-level] * 25 + [0.0] * 40


def trajectory(axis: str, h: float, volts: list[float]) -> np.ndarray:
    plant = make_plant(axis, "nonlinear", max_step=h)
    plant.reset(plant.lower + 0.05)
    out = []
    for v in volts:
        plant.step(v, DT)
        out.append(plant.position)
    return np.array(out)


def cost(axis: str, h: float, volts: list[float], repeats: int = 5) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        trajectory(axis, h, volts)
        best = min(best, time.perf_counter() - t0)
    return best / len(volts)


def main() -> None:
    print("max |theta - solve_ivp| on the thesis step test, and cost per 10 ms step "
          "relative to the default 1 ms internal step")
    for axis, (level, load) in CASES.items():
        volts = voltages(level)
        plant = make_plant(axis, "nonlinear")
        plant.reset(plant.lower + 0.05)
        want = ref.integrate(ref.nonlinear_rhs(load_builtin(axis), load), list(plant.x), volts,
                             DT, plant.dead_zone)[:, 3]
        base = cost(axis, 1e-3, volts)
        print(f"{axis}: (default 1 ms costs {base * 1e6:.1f} us per 10 ms step on this machine)")
        for h in STEPS:
            err = np.max(np.abs(trajectory(axis, h, volts) - want))
            print(f"  h = {h * 1e3:5.2f} ms  error {err * 1e6:8.3f} urad  "
                  f"cost x{cost(axis, h, volts) / base:5.2f}")


if __name__ == "__main__":
    main()
