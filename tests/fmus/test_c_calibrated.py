"""build.py --calibrated with C: a calibrated plant baked into a standalone C FMU (the
calibrated file's values the C plant's built-in parameters, its effects on) has the
pythonfmu calibrated FMU's model description and trajectory (to 1e-9), differs from the
thesis plant, exports only the FMI functions; --kind python builds no C FMU and bad input
exits 2 naming the file."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree.ElementTree import Element, fromstring, tostring

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from models import make_plant
from models.params import load_builtin
from tests.support.c_fmus import plant_inputs, run_pair
from tests.support.plants import EFFECT_SETS, MIDDLE, calibrated, fix_rest

pytestmark = pytest.mark.slow  # about 20 s: five FMU builds, twelve FMU pair runs

ROOT = Path(__file__).resolve().parents[2]
TOL = 1e-9  # rad, rad/s, A, V: "the pythonfmu FMU's outputs"
#: the calibrated file of each axis: the calibration base model (stick-slip Coulomb
#: friction, no thesis load torque) with effects on
EFFECTS = {"inner": "spring_bias_cogging_offset", "outer": "stribeck_spring"}
STRIBECK_SPRING = {**EFFECT_SETS["stribeck"],
                   "harness_spring": {"stiffness": 0.05, "rest_position": 0.0}}
#: the thesis step test's voltages (VoltageSteps) at these multiples of its amplitude
SCALES = (1.0, 3.0, 10.0)
NAME = {"inner": "InnerCalibratedPlant", "outer": "OuterCalibratedPlant"}


def build_main(argv: list[str]) -> int:
    """build.py's command line, in this process."""
    sys.path.insert(0, str(ROOT))
    from fmus import build

    return build.main(argv)


def calibrated_file(axis: str, path: Path) -> Path:
    """Write the calibrated parameter file of ``axis`` (:data:`EFFECTS`) to ``path``."""
    effects = STRIBECK_SPRING if EFFECTS[axis] == "stribeck_spring" else \
        EFFECT_SETS[EFFECTS[axis]]
    path.write_text(calibrated(axis, fix_rest(axis, effects)).to_toml(), encoding="utf-8")
    return path


@pytest.fixture(scope="module", params=["inner", "outer"])
def built(request, tmp_path_factory):
    """(axis, parameter file, pythonfmu FMU directory, C FMU directory): both FMUs of the
    axis's calibrated plant, built by ``build.py --calibrated FILE`` (the default --kind
    all)."""
    axis = request.param
    tmp = tmp_path_factory.mktemp(f"calibrated_{axis}")
    path = calibrated_file(axis, tmp / "calibrated.toml")
    py, c = tmp / "fmus", tmp / "fmus-c"
    assert build_main(["--calibrated", str(path), "--out", str(py), "--c-out", str(c)]) == 0
    return axis, path, py, c


def section(fmu: Path, tag: str) -> bytes:
    """The element ``tag`` of the FMU's model description, whitespace removed."""
    with zipfile.ZipFile(fmu) as z:
        root = fromstring(z.read("modelDescription.xml"))
    element = root.find(tag) if tag != "." else Element("fmiModelDescription", {
        k: root.get(k, "") for k in ("fmiVersion", "modelName", "variableNamingConvention",
                                     "numberOfEventIndicators")})
    assert element is not None, (fmu, tag)
    for node in element.iter():
        node.text = node.text.strip() or None if node.text else None
        node.tail = None
    return tostring(element)


def test_the_c_fmu_is_valid_with_the_pythonfmu_model_description(built):
    axis, _, py, c = built
    name = NAME[axis]
    assert validate_fmu(str(c / f"{name}.fmu")) == []
    for tag in (".", "ModelVariables", "ModelStructure", "UnitDefinitions", "TypeDefinitions",
                "DefaultExperiment"):
        assert section(c / f"{name}.fmu", tag) == section(py / f"{name}.fmu", tag), tag


def test_the_calibrated_values_are_baked_into_the_c_sources(built):
    axis, _, _, c = built
    with zipfile.ZipFile(c / f"{NAME[axis]}.fmu") as z:
        header = z.read("sources/plant_params_data.h").decode()
    baked = header.split(f"PLANT_PARAMS_{axis.upper()} = {{")[1].split("};")[0]
    assert ".load_model = 1," in baked and "/* friction.coulomb */" in baked
    for effect in ("STRIBECK_FRICTION", "HARNESS_SPRING") if axis == "outer" else \
            ("HARNESS_SPRING", "TORQUE_BIAS", "COGGING", "CURRENT_OFFSET"):
        assert f"PLANT_EFFECT_{effect}" in baked


def trajectories(built, parameters=None) -> list[tuple[np.ndarray, np.ndarray]]:
    """(pythonfmu, C) outputs of the calibrated plant on the thesis step test at each of
    :data:`SCALES`, from the middle of the travel, with ``parameters`` set too."""
    axis, _, py, c = built
    start = {"initial_position": MIDDLE[axis], **(parameters or {})}
    return [run_pair(py, c, NAME[axis], plant_inputs(NAME[axis], scale=s), start)
            for s in SCALES]


def test_the_c_fmu_runs_like_the_pythonfmu_fmu(built):
    """The baked defaults and the effects of the file (nothing set but the start)."""
    for scale, (py, c) in zip(SCALES, trajectories(built), strict=True):
        assert np.isfinite(py).all()
        difference = float(np.max(np.abs(py - c)))
        print(f"{built[0]} x{scale}: max |C - pythonfmu| = {difference:.3g}")
        assert difference < TOL, scale
    assert np.ptp(py[:, 0]) > 1e-2  # rad: the gimbal moved


def test_model_parameters_override_the_baked_values_as_in_the_pythonfmu_fmu(built):
    """A parameter of the file and one of an effect the file lacks (which adds it)."""
    added = "effects.vibration.amplitude" if built[0] == "outer" else \
        "effects.stribeck_friction.torque"
    parameters = {"motor.B": 2e-4, added: 0.003}
    if added.startswith("effects.vibration"):
        parameters["effects.vibration.frequency"] = 7.0
    else:
        parameters["effects.stribeck_friction.velocity"] = 0.05
    for py, c in trajectories(built, parameters):
        assert float(np.max(np.abs(py - c))) < TOL


def test_the_baked_values_are_not_the_thesis_plant(built):
    """The C FMU's trajectory is far from the thesis plant's (so the tests above can
    fail)."""
    axis = built[0]
    inputs = plant_inputs(NAME[axis], scale=3.0)
    _, c = trajectories(built)[1]
    thesis = make_plant(axis, "nonlinear", load_builtin(axis))
    thesis.reset(MIDDLE[axis])
    positions = [thesis.position]
    for values in inputs:
        thesis.step(values["voltage"], 0.01)
        positions.append(thesis.position)
    assert np.max(np.abs(c[:, 0] - positions)) > 1e-3


def test_the_c_binary_exports_only_the_fmi_functions(built):
    axis, _, _, c = built
    name = NAME[axis]
    with zipfile.ZipFile(c / f"{name}.fmu") as z:
        library = Path(z.extract(f"binaries/linux64/{name}.so", c / "unzipped"))
    symbols = subprocess.run(["nm", "-D", "--defined-only", str(library)], capture_output=True,
                             text=True, check=True).stdout.split("\n")
    names = [line.split()[-1] for line in symbols if line.strip()]
    assert names and all(n.startswith("fmi2") for n in names), names


def test_kind_python_builds_no_c_fmu(tmp_path):
    path = calibrated_file("outer", tmp_path / "calibrated.toml")
    py, c = tmp_path / "fmus", tmp_path / "fmus-c"
    assert build_main(["--calibrated", str(path), "--kind", "python", "--out", str(py),
                       "--c-out", str(c), "--name", "Baked"]) == 0
    assert (py / "Baked.fmu").is_file()
    assert not c.exists() or not list(c.iterdir())


def test_kind_c_builds_only_the_c_fmu(tmp_path):
    path = calibrated_file("inner", tmp_path / "calibrated.toml")
    py, c = tmp_path / "fmus", tmp_path / "fmus-c"
    assert build_main(["--calibrated", str(path), "--kind", "c", "--out", str(py),
                       "--c-out", str(c), "--name", "Baked"]) == 0
    assert (c / "Baked.fmu").is_file() and validate_fmu(str(c / "Baked.fmu")) == []
    assert not py.exists()


def test_bad_input_exits_2_naming_the_file(tmp_path, capsys):
    """A file without a gimbal's axis; one with a list longer than the C plant's field (which
    the pythonfmu FMU accepts: the non-linear model does not read it)."""
    no_axis = tmp_path / "no_axis.toml"
    no_axis.write_text(load_builtin("inner").to_toml().replace('axis = "inner"',
                                                               'axis = "middle"'))
    gain = load_builtin("inner")["simplified.gain_positive"].value
    long = tmp_path / "long.toml"
    long.write_text(load_builtin("inner").with_values(
        {"simplified.gain_positive": [0.0] * (9 - len(gain)) + gain}, "test").to_toml())
    for path, reason in ((no_axis, "axis 'middle'"),
                         (long, "simplified.gain_positive has 9 values")):
        capsys.readouterr()
        assert build_main(["--calibrated", str(path), "--kind", "c", "--out",
                           str(tmp_path / "fmus"), "--c-out", str(tmp_path / "fmus-c")]) == 2
        err = capsys.readouterr().err
        assert str(path) in err and reason in err and err.count("\n") == 1, err
    assert not (tmp_path / "fmus-c").exists() or not list((tmp_path / "fmus-c").iterdir())
