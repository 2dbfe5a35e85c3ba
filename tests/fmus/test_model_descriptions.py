"""Every FMU's modelDescription.xml: valid against the FMI 2.0 schema fmpy ships (beside
fmpy.validation, tests/fmus/test_fmus.py), and carrying the metadata the catalog declares:
DefaultExperiment, version, declared types with display unit mrad, the drive's hard
limits, the runtime requirement, no direct feedthrough, the fixed step of the controllers."""

from __future__ import annotations

import zipfile
from pathlib import Path

import fmpy
import pytest
from lxml import etree

from fmus.base import MODEL_VERSION
from fmus.catalog import RUNTIME, entries
from models.drive import VOLTAGE_LIMIT

NAMES = list(entries())
SCHEMA = Path(fmpy.__file__).parent / "schema" / "fmi2" / "fmi2ModelDescription.xsd"


@pytest.fixture(scope="module")
def schema():
    return etree.XMLSchema(etree.parse(str(SCHEMA)))


def model_description(fmu_dir, name):
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as archive:
        return etree.fromstring(archive.read("modelDescription.xml"))


@pytest.mark.parametrize("name", NAMES)
def test_model_description_is_valid_against_the_fmi2_schema(fmu_dir, schema, name):
    root = model_description(fmu_dir, name)
    assert schema.validate(root), schema.error_log


@pytest.mark.parametrize("name", NAMES)
def test_metadata_of_every_fmu(fmu_dir, name):
    root = model_description(fmu_dir, name)
    spec = entries()[name].spec
    assert root.get("version") == MODEL_VERSION
    assert RUNTIME in root.get("description")
    experiment = root.find("DefaultExperiment")
    assert float(experiment.get("startTime")) == spec.start_time
    assert float(experiment.get("stopTime")) == spec.stop_time > spec.start_time
    cs = root.find("CoSimulation")
    variable_step = cs.get("canHandleVariableCommunicationStepSize") == "true"
    if spec.fixed_step is not None:
        assert not variable_step
        assert float(experiment.get("stepSize")) == spec.fixed_step
    for unknown in root.find("ModelStructure").find("Outputs"):
        assert unknown.get("dependencies") == ""  # no FMU of the set has direct feedthrough


@pytest.mark.parametrize("name", NAMES)
def test_angles_are_declared_with_display_unit_mrad(fmu_dir, name):
    root = model_description(fmu_dir, name)
    types = {t.get("name"): t.find("Real") for t in root.iter("SimpleType")}
    units = {u.get("name"): u for u in root.iter("Unit")}
    for sv in root.find("ModelVariables"):
        real = sv.find("Real")
        if real is None or real.get("unit") != "rad":
            continue
        assert real.get("declaredType") == "Angle" and real.get("displayUnit") == "mrad"
        assert types["Angle"].get("displayUnit") == "mrad"
        display = units["rad"].find("DisplayUnit")
        assert display.get("name") == "mrad" and float(display.get("factor")) == 1000.0


def test_the_drive_voltage_is_bounded_by_the_drive(fmu_dir):
    for name in ("InnerFinalController", "OuterNonlinearPlant"):
        root = model_description(fmu_dir, name)
        reals = {sv.get("name"): sv.find("Real") for sv in root.find("ModelVariables")}
        voltage = reals["voltage" if "Controller" in name else "applied_voltage"]
        assert voltage.get("declaredType") == "Voltage"
        assert float(voltage.get("min")) == -VOLTAGE_LIMIT
        assert float(voltage.get("max")) == VOLTAGE_LIMIT


def test_every_fmu_ships_the_status_layer(fmu_dir):
    """The linux64 binary is fmus/shim/status_shim.c, pythonfmu's beside it."""
    for name in NAMES:
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as archive:
            files = set(archive.namelist())
        assert {f"binaries/linux64/{name}.so",
                f"binaries/linux64/{name}_pythonfmu.so"} <= files, name
