"""A minimal FMU2Slave driver for the tests, call by call (the master has its own): the
FMU instantiated with a logger, in initialisation mode, its variables set and read by name.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2StepFinishedTYPE,
)

#: s, the controllers' sample time and the thesis scenarios' step
DT = 0.01


class FmuDriver:
    """FMU ``name`` of ``fmu_dir``, instantiated with logging on and left in
    initialisation mode.

    Parameters
    ----------
    fmu_dir : Path
        Folder of the built FMUs.
    name : str
        Model identifier.
    on_message : callable
        ``(status, text)`` for every message the FMU logs.
    """

    def __init__(self, fmu_dir: Path, name: str, on_message: Callable[[int, str], None]):
        path = str(fmu_dir / f"{name}.fmu")
        self.md = read_model_description(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.dir = extract(path)
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(
            lambda env, inst, status, cat, msg: on_message(status, msg.decode()))
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        cb.stepFinished = fmi2StepFinishedTYPE()
        self._cb = cb  # kept alive as long as the instance
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=name, instanceName=name)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)
        try:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        except Exception:
            self.fmu.freeInstance()
            raise

    def set(self, **values) -> None:
        """Set variables by name, each with the setter of its type."""
        for name, value in values.items():
            v = self.vars[name]
            setter = {"Real": self.fmu.setReal, "Boolean": self.fmu.setBoolean,
                      "Integer": self.fmu.setInteger, "String": self.fmu.setString}[v.type]
            setter([v.valueReference], [value])

    def get(self, name: str) -> float:
        """A Real variable's value."""
        return self.fmu.getReal([self.vars[name].valueReference])[0]

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)


class RunningFmu(FmuDriver):
    """An FMU out of initialisation with ``parameters`` set; ``log`` collects what it
    logged (the list given, to read after a failed initialisation)."""

    def __init__(self, fmu_dir, name, log=None, **parameters):
        self.log: list[str] = [] if log is None else log
        super().__init__(fmu_dir, name, lambda status, text: self.log.append(text))
        try:
            self.set(**parameters)
            self.fmu.exitInitializationMode()
        except Exception:
            self.fmu.freeInstance()
            raise

    def close(self):
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()
