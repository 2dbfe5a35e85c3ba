"""Scenario files written by the tests: the demo's inner loop (:data:`LOOP`) with events
in front of it (:func:`write`, :func:`fault`), the demo lasting longer (:func:`long_flare`),
and a third-party FMU's source that fails on purpose (:data:`FAILER`, built with
pythonfmu)."""

from __future__ import annotations

from pathlib import Path

from tests.support.cli import FLARE, ROOT

TUNED = ROOT / "controllers" / "data" / "tuned"
FREEZE = "inner_plant.position -> inner_controller.position"
DRIVE = "inner_controller.voltage -> inner_plant.voltage"

#: the demo's inner loop (final controller with its shipped tuning, non-linear plant)
LOOP = f'''
[scenario]
name = "loop"
stop_time = 1.6
step = 0.01
connections = [
    "setpoint.inner -> inner_controller.setpoint",
    "setpoint.inner_rate -> inner_controller.setpoint_rate",
    "{FREEZE}",
    "{DRIVE}",
]
record = ["setpoint.inner", "inner_plant.position", "inner_controller.position",
          "inner_controller.voltage", "inner_plant.voltage"]
criteria = ["max_mrms.inner < 1.0"]

[components.setpoint]
fmu = "FlareSetpoint"

[components.inner_controller]
fmu = "InnerFinalController"
parameters = {{ tuning_file = "{TUNED / 'inner.toml'}" }}

[components.inner_plant]
fmu = "InnerNonlinearPlant"
parameters = {{ initial_position = 4.805 }}

[gimbals.inner]
setpoint = "setpoint.inner"
position = "inner_plant.position"
'''


def write(tmp_path: Path, events: str = "", text: str = LOOP, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(events + "\n" + text)  # events first: a bare ``events = ...`` too
    return path


def fault(connection: str, **keys) -> str:
    """An [[events]] table starting a fault at ``keys['at']``."""
    at = keys.pop("at", 0.5)
    body = ", ".join(f"{k} = {v!r}".replace("'", '"') for k, v in keys.items())
    return f'[[events]]\nat = {at}\nfault = {{ connection = "{connection}", {body} }}\n'



def long_flare(tmp_path: Path, seconds: float) -> Path:
    """The demo scenario lasting ``seconds`` (its tuning paths made absolute in the copy)."""
    path = tmp_path / "long.toml"
    path.write_text(FLARE.read_text().replace("stop_time = 2.5", f"stop_time = {seconds}")
                    .replace('"../controllers/', f'"{ROOT}/controllers/'))
    return path


FAILER = """
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial, Fmi2Status


class Failer(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.fail_at = 0.5
        self.register_variable(Real("u", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact))
        self.register_variable(Real("fail_at", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))

    def do_step(self, t, h):
        if t >= self.fail_at - 1e-9:
            self.log("deliberate failure for the test", Fmi2Status.discard)
            return False
        self.y = self.u
        return True

    def terminate(self):
        self.log("Failer: terminated")
"""
