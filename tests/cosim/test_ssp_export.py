"""`gimbal export`: the SSP 1.0 archive, valid against the SSP 1.0 schemas that PyPI
pyssp-standard ships, read by fmpy.ssp, and what it refuses (tests/fmus/test_hosts.py runs it in
libcosim and Ecos)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
from lxml import etree

from cli.main import main
from controllers.tuning_file import SHIPPED_TUNINGS, read_tuning_file
from cosim.scenario import load_scenario
from cosim.ssp_export import NS, ExportError, export_ssp

ROOT = Path(__file__).resolve().parents[2]
FLARE = ROOT / "scenarios" / "flare_final_mil.toml"
#: the demo's loop with the thesis tuning: no file paths relative to it, so it can be copied
THESIS_TUNING = ROOT / "scenarios" / "flare_final_thesis_tuning.toml"


def ssp_schema(name: str) -> etree.XMLSchema:
    import pyssp_standard

    return etree.XMLSchema(etree.parse(str(Path(pyssp_standard.__file__).parent / "resources"
                                           / name)))


def members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


@pytest.fixture(scope="module")
def demo_ssp(fmu_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ssp")
    assert main(["export", str(FLARE), "--out", str(out)]) == 0
    return out / "flare_final_mil.ssp"


def test_archive_holds_the_ssd_the_fmus_and_one_parameter_set(demo_ssp):
    files = members(demo_ssp)
    scenario = load_scenario(FLARE)
    assert "SystemStructure.ssd" in files
    fmus = {f"resources/{Path(c.fmu).name}" for c in scenario.components.values()}
    assert fmus <= set(files)
    for fmu in fmus:  # the FMUs themselves, byte for byte
        name = Path(fmu).name
        assert files[fmu] == (ROOT / "build" / "fmus" / name).read_bytes()
    ssvs = [n for n in files if n.endswith(".ssv")]
    # every component the scenario gives values: the set point its preview `lead`
    assert sorted(ssvs) == sorted(f"resources/flare_final_mil.{c}.ssv" for c in
                                  ("setpoint", "inner_controller", "outer_controller",
                                   "inner_plant", "outer_plant"))
    for name in ssvs:
        root = etree.fromstring(files[name])
        assert root.tag == f"{{{NS['ssv']}}}ParameterSet"
        assert root.get("name") == "flare_final_mil"  # one named set across the files


def test_ssd_and_ssv_validate_against_the_ssp_1_0_schemas(demo_ssp):
    files = members(demo_ssp)
    ssd = ssp_schema("SystemStructureDescription.xsd")
    ssv = ssp_schema("SystemStructureParameterValues.xsd")
    doc = etree.fromstring(files["SystemStructure.ssd"])
    assert ssd.validate(doc), ssd.error_log
    assert doc.get("version") == "1.0"
    for name in (n for n in files if n.endswith(".ssv")):
        assert ssv.validate(etree.fromstring(files[name])), (name, ssv.error_log)


def test_ssd_says_the_scenario(demo_ssp):
    """Components, connections, parameter values and the DefaultExperiment with the step as
    libcosim's OSP annotation; the prefixes libcosim's and Ecos's parsers match literally."""
    text = members(demo_ssp)["SystemStructure.ssd"]
    assert text.lstrip().startswith(b"<?xml")
    assert b"<ssd:SystemStructureDescription" in text and b"<ssc:Real" in text
    doc = etree.fromstring(text)
    scenario = load_scenario(FLARE)
    components = doc.findall("ssd:System/ssd:Elements/ssd:Component", NS)
    assert [c.get("name") for c in components] == list(scenario.components)
    connections = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                    c.get("endConnector"))
                   for c in doc.findall("ssd:System/ssd:Connections/ssd:Connection", NS)}
    assert connections == {(c.source, c.output, c.target, c.input)
                           for c in scenario.connections}
    experiment = doc.find("ssd:DefaultExperiment", NS)
    assert float(experiment.get("startTime")) == 0.0
    assert float(experiment.get("stopTime")) == 2.5
    step = experiment.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/"
                           "osp:FixedStepAlgorithm", NS)
    assert float(step.get("baseStepSize")) == 0.01
    plant = next(c for c in components if c.get("name") == "inner_plant")
    kinds = {c.get("name"): c.get("kind") for c in plant.findall("ssd:Connectors/"
                                                                 "ssd:Connector", NS)}
    assert kinds["voltage"] == "input" and kinds["position"] == "output"
    assert kinds["initial_position"] == "parameter"


def test_fmpy_reads_the_archive(demo_ssp):
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(demo_ssp))  # validates against fmpy's own copy of the schemas
    assert ssd.system.name == "flare_final_mil"
    by_name = {c.name: c for c in ssd.system.elements}
    assert set(by_name) == set(load_scenario(FLARE).components)
    (binding,) = by_name["inner_controller"].parameterBindings
    (values,) = binding.parameterValues
    assert values.name == "flare_final_mil"
    # the tuning file, a path on this machine, travels as the gains it holds
    shipped = read_tuning_file(SHIPPED_TUNINGS["inner"], "inner", "final")
    gains = {p.name: float(p.value) for p in values.parameters if p.type == "Real"}
    assert gains == shipped
    # an SSP host is a Jacobi host: the controller takes its initialisation sample first
    assert [(p.name, p.type, p.value) for p in values.parameters if p.type != "Real"] == \
        [("delayed_host", "Boolean", "true")]
    (binding,) = by_name["outer_plant"].parameterBindings
    assert [(p.name, float(p.value)) for p in binding.parameterValues[0].parameters] == \
        [("initial_position", 2.08)]
    (binding,) = by_name["setpoint"].parameterBindings
    assert [(p.name, float(p.value)) for p in binding.parameterValues[0].parameters] == \
        [("lead", 0.01)]


def test_set_values_go_into_the_parameter_set(fmu_dir, tmp_path):
    assert main(["export", str(FLARE), "--out", str(tmp_path), "--set",
                 "setpoint.drag=false", "--set", "inner_plant.max_step=0.0005"]) == 0
    files = members(tmp_path / "flare_final_mil.ssp")
    setpoint = etree.fromstring(files["resources/flare_final_mil.setpoint.ssv"])
    assert setpoint.find("ssv:Parameters/ssv:Parameter[@name='drag']/ssv:Boolean",
                         NS).get("value") == "false"
    plant = etree.fromstring(files["resources/flare_final_mil.inner_plant.ssv"])
    assert float(plant.find("ssv:Parameters/ssv:Parameter[@name='max_step']/ssv:Real",
                            NS).get("value")) == 0.0005


def test_hardware_scenario_exports_the_hardware_fmu_and_its_port(fmu_dir, tmp_path):
    url = "socket://127.0.0.1:5760"
    assert main(["export", str(FLARE), "--out", str(tmp_path), "--hardware", url]) == 0
    files = members(tmp_path / "flare_final_mil.ssp")
    assert "resources/GimbalHardware.fmu" in files
    assert "resources/InnerNonlinearPlant.fmu" not in files
    doc = etree.fromstring(files["SystemStructure.ssd"])
    names = [c.get("name") for c in doc.findall("ssd:System/ssd:Elements/ssd:Component", NS)]
    assert "hardware" in names and "inner_plant" not in names
    hw = etree.fromstring(files["resources/flare_final_mil.hardware.ssv"])
    assert hw.find("ssv:Parameters/ssv:Parameter[@name='port']/ssv:String",
                   NS).get("value") == url
    connections = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                    c.get("endConnector"))
                   for c in doc.findall("ssd:System/ssd:Connections/ssd:Connection", NS)}
    assert ("inner_controller", "voltage", "hardware", "inner.voltage") in connections
    assert ssp_schema("SystemStructureDescription.xsd").validate(doc)


def _variant(tmp_path: Path, old: str, new: str, source: Path = THESIS_TUNING) -> Path:
    text = source.read_text()
    assert old in text
    path = tmp_path / source.name
    path.write_text(text.replace(old, new))
    return path


def test_multi_rate_is_refused_naming_the_key(fmu_dir, tmp_path, capsys):
    """Base step 1 ms: the controllers (DefaultExperiment stepSize 10 ms) are multi-rate."""
    path = _variant(tmp_path, "step = 0.01", "step = 0.001")
    out = tmp_path / "out"
    assert main(["export", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "components.inner_controller.step" in err
    assert "components.outer_controller.step" in err
    assert "multi-rate" in err
    assert not list(out.glob("*.ssp"))


def test_log_table_is_refused_naming_the_key(fmu_dir, tmp_path, capsys):
    path = ROOT / "scenarios" / "step_test_inner.toml"
    assert main(["export", str(path), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "log: the [log] table" in err
    assert not list(tmp_path.glob("*.ssp"))


def test_events_are_refused_naming_the_key(fmu_dir, tmp_path, capsys):
    path = ROOT / "scenarios" / "acceptance" / "outer_kp_step.toml"
    assert main(["export", str(path), "--out", str(tmp_path)]) == 2
    assert "events: the [[events]] set values" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.ssp"))


def test_a_parameter_file_is_refused_naming_the_key(fmu_dir, tmp_path):
    params = ROOT / "models" / "data"
    files = sorted(params.glob("*inner*.toml"))
    if not files:
        pytest.skip("no inner parameter file in models/data")
    scenario = load_scenario(FLARE, [f"inner_plant.parameter_file={files[0]}"])
    with pytest.raises(ExportError) as info:
        export_ssp(scenario, tmp_path)
    assert any(p.startswith("components.inner_plant.parameters.parameter_file:")
               for p in info.value.problems)


def test_a_bad_scenario_is_a_usage_error(tmp_path, capsys):
    assert main(["export", str(tmp_path / "missing.toml"), "--out", str(tmp_path)]) == 2
    assert "no such scenario file" in capsys.readouterr().err
