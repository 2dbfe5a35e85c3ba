"""The pythonfmu FMU and the standalone C FMU of one name side by side
(build/fmus/ and build/fmus-c/), driven call by call with the same inputs, and the thesis
step tests' voltages that drive the plants."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.support.fmu_driver import FmuDriver

STEP = 0.01  # s, the controllers' sample period and the thesis scenarios' step


class Messages(list):
    def __call__(self, status: int, text: str) -> None:
        self.append((status, text))


def pair(fmu_dir: Path, c_fmu_dir: Path, name: str, **parameters):
    """The pythonfmu FMU and the C FMU ``name``, each in initialisation mode with
    ``parameters`` set."""
    out = []
    for directory in (fmu_dir, c_fmu_dir):
        driver = FmuDriver(directory, name, Messages())
        driver.set(**parameters)
        out.append(driver)
    return out


def outputs(driver: FmuDriver) -> np.ndarray:
    names = [v.name for v in driver.md.modelVariables if v.causality == "output"]
    return np.array(driver.fmu.getReal([driver.vars[n].valueReference for n in names]))


def free(*drivers: FmuDriver) -> None:
    for d in drivers:
        d.fmu.terminate()
        d.fmu.freeInstance()


def run_pair(fmu_dir, c_fmu_dir, name, inputs, parameters=None, h=STEP, changes=None,
             initial=None):
    """Both FMUs driven call by call: ``inputs[k]`` (name -> value) set before step k,
    ``changes[k]`` (tunable parameters) too; the outputs after initialisation and every
    step, per FMU. With ``initial`` (inputs), the outputs are read in initialisation mode
    (which builds the model), those inputs set there and the outputs read again."""
    py, c = pair(fmu_dir, c_fmu_dir, name, **(parameters or {}))
    try:
        trajectories = [[], []]
        for k, d in enumerate((py, c)):
            if initial is not None:
                trajectories[k].append(outputs(d))
                d.set(**initial)
                trajectories[k].append(outputs(d))
            d.fmu.exitInitializationMode()
            trajectories[k].append(outputs(d))
        for step, values in enumerate(inputs):
            for k, d in enumerate((py, c)):
                d.set(**values, **((changes or {}).get(step, {})))
                d.step(step * h, h)
                trajectories[k].append(outputs(d))
        return np.array(trajectories[0]), np.array(trajectories[1])
    finally:
        free(py, c)


#: the thesis step tests (scenarios/step_test_<axis>.toml): VoltageSteps parameters and
#: the plant's initial position
STEP_TESTS = {"Inner": ({"amplitude": 0.432, "on_time": 0.2, "off_time": 0.5, "delay": 0.1},
                        4.97),
              "Outer": ({"amplitude": 0.528, "on_time": 0.2, "off_time": 0.5, "delay": 0.1},
                        1.9675)}


def plant_inputs(name: str, steps: int = 160, scale: float = 1.0) -> list[dict[str, float]]:
    """The thesis step test's voltages (VoltageSteps, alternate) at 10 ms, ``scale`` times
    the amplitude."""
    from controllers.excitation import StepTest

    test = StepTest(**{k: v * (scale if k == "amplitude" else 1.0)
                       for k, v in STEP_TESTS[name[:5]][0].items()})
    return [{"voltage": float(test(k * STEP))} for k in range(steps)]
