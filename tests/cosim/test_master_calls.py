"""The master's per-step FMI calls (cosim/master.py ``_step_group``: the FMU's own
fmi2SetReal, fmi2DoStep and fmi2GetReal, their status checked by the master): a refused
input mid-run is reported as every failed step is, with the status kind and the FMU's
logged reason; the rows up to it are kept."""

from __future__ import annotations

import numpy as np

from cosim.master import run
from cosim.scenario import load_scenario

SPOILER = '''
from xml.etree.ElementTree import SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial


class Spoiler(Fmi2Slave):
    """Outputs 1 V, then NaN from t = 0.3 s on (its outputs depend on no input)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 1.0
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact))

    def do_step(self, t, h):
        self.y = float("nan") if t + h >= 0.3 - 1e-9 else 1.0
        return True

    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        for unknown in root.find("ModelStructure").find("Outputs"):
            unknown.set("dependencies", "")
        return root
'''


def test_a_refused_input_mid_run_names_the_component_the_kind_and_the_reason(c_fmu_dir,
                                                                            tmp_path):
    """The C plant's fmi2SetReal refuses the NaN voltage of the point t = 0.3 s (fmi2Error):
    the run stops there, blaming the plant with its logged reason; the row of 0.3 s was
    written before the plant's step (the plant steps after the row)."""
    from pythonfmu.builder import FmuBuilder

    script = tmp_path / "Spoiler.py"
    script.write_text(SPOILER)
    FmuBuilder.build_FMU(script, dest=tmp_path, needsExecutionTool=False)
    path = tmp_path / "s.toml"
    path.write_text(f'''
[scenario]
name = "spoiled"
stop_time = 1.0
step = 0.01
connections = ["spoiler.y -> plant.voltage"]
record = ["spoiler.y", "plant.voltage", "plant.position"]

[components.spoiler]
fmu = "Spoiler.fmu"

[components.plant]
fmu = "{c_fmu_dir / 'InnerNonlinearPlant.fmu'}"
''')
    for algorithm in ("gauss-seidel", "jacobi"):
        result = run(load_scenario(path), algorithm=algorithm)
        assert not result.completed and result.failed_component == "plant"
        assert result.error.startswith("plant: step at t = 0.3 s failed (error) — ")
        assert "input voltage = nan refused" in result.error
        assert len(result.data) == 31 and result.data[-1, 0] == 0.3
        assert np.isnan(result.data[-1, 1]) and np.all(result.data[:-1, 1] == 1.0)
        # the recorded input is the value fed to it: its source's output
        assert np.array_equal(result.data[:, 1], result.data[:, 2], equal_nan=True)
        assert np.all(np.isfinite(result.data[:, 3]))
