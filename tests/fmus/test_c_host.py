"""A non-Python FMI host (tests/fmus/c_host/fmi_host.c, plain C + dlopen) runs an FMU of the set
with the environment docs/fmu_hosts.md documents, and gets fmpy's trajectory bit for bit."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
HOST_SOURCE = REPO / "tests" / "fmus" / "c_host" / "fmi_host.c"
DOC = REPO / "docs" / "fmu_hosts.md"
MODEL = "InnerNonlinearPlant"
FMU = REPO / "build" / "fmus" / f"{MODEL}.fmu"
FMI_HEADERS = Path(fmpy.__file__).parent / "c-code"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]

VOLTAGE = 0.432  # V, above the 0.22 V dead zone: the gimbal moves
STEPS = 50
STEP_SIZE = 0.01  # s

# What the host process needs, each computed by the project's interpreter with this code;
# docs/fmu_hosts.md shows the same snippets (test_doc_shows_the_environment_commands).
ENVIRONMENT_SNIPPETS = {
    # the shared interpreter library the FMU binary's Py_* symbols resolve against
    "LD_PRELOAD": "import sysconfig; "
                  "print(sysconfig.get_config_var('LIBDIR') + '/' "
                  "+ sysconfig.get_config_var('INSTSONAME'))",
    # where the standard library (and lib-dynload) is: the venv's base interpreter
    "PYTHONHOME": "import sys; print(sys.base_prefix)",
    # numpy and scipy (the project packages and pythonfmu are bundled in the FMU)
    "PYTHONPATH": "import site; print(site.getsitepackages()[0])",
}


def host_environment(python: str = sys.executable) -> dict[str, str]:
    """LD_PRELOAD, PYTHONHOME and PYTHONPATH for a non-Python host, as docs/fmu_hosts.md
    computes them from the project's interpreter ``python``."""
    environment = {}
    for name, snippet in ENVIRONMENT_SNIPPETS.items():
        result = subprocess.run([python, "-c", snippet], capture_output=True, text=True,
                                check=True)
        environment[name] = result.stdout.strip()
    library = Path(environment["LD_PRELOAD"])
    if not library.is_file():
        pytest.fail(f"{library} does not exist: {python} was not built with a shared libpython "
                    "(--enable-shared), so no non-Python host can load the FMUs")
    return environment


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    """The C host, compiled warning-free."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.fail("gcc not found on PATH: this test needs a C compiler to build "
                    f"{HOST_SOURCE.relative_to(REPO)}")
    executable = tmp_path_factory.mktemp("c_host") / "fmi_host"
    result = subprocess.run([gcc, *CFLAGS, f"-I{FMI_HEADERS}", str(HOST_SOURCE), "-o",
                             str(executable), "-ldl"], capture_output=True, text=True)
    assert result.returncode == 0, f"gcc failed:\n{result.stderr}"
    return executable


@pytest.fixture(scope="module")
def unzipped(fmu_dir, tmp_path_factory) -> Path:
    """The FMU, unzipped (fmu_dir rebuilds stale FMUs, so the C host and the in-process fmpy
    run use the same code)."""
    directory = tmp_path_factory.mktemp("fmu") / MODEL
    with zipfile.ZipFile(FMU) as archive:
        archive.extractall(directory)
    return directory


def value_reference(name: str) -> int:
    variables = fmpy.read_model_description(str(FMU)).modelVariables
    return next(v.valueReference for v in variables if v.name == name)


def run_host(host: Path, unzipped: Path, input_name: str, input_value: float,
             output_name: str, steps: int = STEPS, extra_env: dict[str, str] | None = None
             ) -> subprocess.CompletedProcess[str]:
    args = [str(host), str(unzipped), MODEL, str(steps), repr(STEP_SIZE),
            str(value_reference(input_name)), repr(input_value), str(value_reference(output_name))]
    return subprocess.run(args, capture_output=True, text=True, cwd=unzipped.parent,
                          env={**os.environ, **host_environment(), **(extra_env or {})},
                          timeout=300)


def test_c_host_matches_fmpy(host, unzipped):
    result = run_host(host, unzipped, "voltage", VOLTAGE, "position")
    assert result.returncode == 0, f"host failed ({result.returncode}):\n{result.stderr}"
    printed = np.array([[float(x) for x in line.split()] for line in result.stdout.splitlines()])

    reference = fmpy.simulate_fmu(str(FMU), stop_time=STEPS * STEP_SIZE, step_size=STEP_SIZE,
                                  output_interval=STEP_SIZE, start_values={"voltage": VOLTAGE},
                                  output=["position"])

    assert printed.shape == (STEPS + 1, 2)
    assert len(reference) == STEPS + 1
    np.testing.assert_array_equal(printed[:, 0], reference["time"])
    # Once the session has imported the project packages, the in-process FMU runs those (the
    # repository's), the C host the copy bundled in the FMU: a stale build/fmus/ shows here.
    np.testing.assert_allclose(printed[:, 1], reference["position"], rtol=0, atol=1e-12,
                               err_msg="C host and fmpy differ (is build/fmus/ stale?)")
    assert printed[-1, 1] - printed[0, 1] > 1e-3  # rad: the gimbal moved


def test_c_host_gets_the_models_reason_when_initialisation_fails(host, unzipped):
    """A negative max_step makes the model raise while it is built. The FMU logs the reason
    at error level (no exception may reach pythonfmu's handler, fmus/base.py) and its status
    layer makes fmi2ExitInitializationMode return fmi2Error: the host sees the error and the
    message, and can still free the instance."""
    result = run_host(host, unzipped, "max_step", -1.0, "position")
    assert result.returncode == 1
    assert "initialisation failed: max_step must be positive" in result.stderr
    assert "fmi2ExitInitializationMode returned Error" in result.stderr
    assert "[Error]" in result.stderr  # logged at error level


def test_c_host_that_does_not_finalize_exits_cleanly(host, unzipped):
    """pythonfmu alone crashes such a host at exit (SIGSEGV in 9 of 50 fmuCheck runs,
    docs/fmu_hosts.md); the status layer finalizes before the extension modules' C++ statics
    are destroyed. Twenty runs: with the bug, all twenty clean has a probability of 2 %."""
    crashes = []
    for _ in range(20):
        result = run_host(host, unzipped, "voltage", VOLTAGE, "position", steps=2,
                          extra_env={"FMI_HOST_NO_FINALIZE": "1"})
        if result.returncode != 0:
            crashes.append((result.returncode, result.stderr[-500:]))
    assert not crashes, crashes


def test_doc_shows_the_environment_commands():
    doc = DOC.read_text(encoding="utf-8")
    for name, snippet in ENVIRONMENT_SNIPPETS.items():
        assert f'export {name}="$(.venv/bin/python -c "{snippet}")"' in doc, name
    assert "tests/fmus/c_host/fmi_host.c" in doc
