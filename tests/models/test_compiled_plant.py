"""The compiled plant (models/compiled.py, fmus/plant_library.py): the library the pythonfmu
plant FMUs carry for every platform they have binaries for and load from their own
binaries folder; the win64 DLL's form (it is built here but cannot run here); the
calibration's batched runs equal to the FMU's step-by-step plant bit for bit; a missing or
stale library refused with the command that builds it.

(The C code's equivalence with the Python reference is tests/fmus/test_c_plants.py.)"""

from __future__ import annotations

import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmus import plant_library
from fmus.catalog import entries
from models import AXES, compiled, load_builtin, shared_work
from models.compiled import CompiledPlant, CompiledPlantError, ParameterSets, run_sets
from models.effects import with_effects
from models.params import ParameterSet
from tests.support.plants import EFFECT_SETS, MIDDLE, calibrated, fix_rest

PLANTS = [name for name, e in entries().items() if "KIND" in e.attributes]


def test_every_plant_fmu_carries_the_compiled_plant_for_each_of_its_platforms(fmu_dir):
    """pythonfmu gives every FMU linux64 and win64 binaries; each plant FMU has the compiled
    plant of both beside them, the other FMUs (which step no plant) none."""
    for name in entries():
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            files = set(z.namelist())
        platforms = plant_library.fmu_platforms(fmu_dir / f"{name}.fmu")
        assert platforms == ["linux64", "win64"], name
        carried = {p for p in platforms
                   if f"binaries/{p}/{compiled.LIBRARY_NAMES[p]}" in files}
        assert carried == (set(platforms) if name in PLANTS else set()), name


def test_an_unzipped_plant_fmu_finds_its_own_library(fmu_dir, tmp_path):
    """Where the FMU's resources are, its binaries are beside them: the plant found there
    steps as the build tree's (the same sources, built once)."""
    with zipfile.ZipFile(fmu_dir / "OuterNonlinearPlant.fmu") as z:
        z.extractall(tmp_path)
    found = compiled.fmu_library(tmp_path / "resources")
    assert found == (tmp_path / "binaries" / "linux64" / "gimbal_plant.so").resolve()
    assert compiled.fmu_library(tmp_path / "elsewhere" / "resources") is None
    params = load_builtin("outer")
    own, tree = CompiledPlant(params, "nonlinear", library=found), \
        CompiledPlant(params, "nonlinear")
    for plant in (own, tree):
        plant.reset(MIDDLE["outer"])
    for k in range(200):
        voltage = 0.4 if k % 80 < 40 else -0.3
        own.step(voltage, 0.01)
        tree.step(voltage, 0.01)
        assert own.outputs == tree.outputs


def test_a_library_is_loaded_once_whatever_folder_it_comes_from(fmu_dir, tmp_path):
    """A host extracts an FMU anew for every run (the project's master does) and a loaded
    library stays in the process: the same bytes from another folder are the library
    already loaded, not one more in the process's memory."""
    def mapped() -> int:
        return sum("gimbal_plant" in line for line in Path("/proc/self/maps").open())

    copies = []
    for k in range(5):
        with zipfile.ZipFile(fmu_dir / "InnerNonlinearPlant.fmu") as z:
            z.extractall(tmp_path / str(k))
        copies.append(compiled.fmu_library(tmp_path / str(k) / "resources"))
    first = compiled.load(copies[0])
    before = mapped()
    assert all(compiled.load(path) is first for path in copies[1:])
    assert compiled.load() is first  # the build tree's: the same sources, the same bytes
    assert mapped() == before


def pe_form(data: bytes) -> tuple[int, bool, set[str], set[str]]:
    """Of a PE image: its machine, whether it is a DLL, the names it exports and the DLLs
    it imports from (the PE/COFF format's headers, export and import directories)."""
    pe = struct.unpack_from("<I", data, 0x3C)[0]
    assert data[pe:pe + 4] == b"PE\0\0"
    machine, sections, _, _, _, optional_size, characteristics = \
        struct.unpack_from("<HHIIIHH", data, pe + 4)
    optional = pe + 24
    assert struct.unpack_from("<H", data, optional)[0] == 0x20B  # PE32+
    (export_rva, _), (import_rva, _) = (struct.unpack_from("<II", data, optional + 112 + 8 * k)
                                        for k in (0, 1))
    table = []
    for k in range(sections):
        _, virtual_size, address, raw_size, raw = struct.unpack_from(
            "<8sIIII", data, optional + optional_size + 40 * k)
        table.append((address, max(virtual_size, raw_size), raw))

    def at(rva: int) -> int:
        return next(rva - a + raw for a, size, raw in table if a <= rva < a + size)

    def text(rva: int) -> str:
        start = at(rva)
        return data[start:data.index(b"\0", start)].decode()

    n_names, names_rva = struct.unpack_from("<I4xI", data, at(export_rva) + 24)
    exported = {text(struct.unpack_from("<I", data, at(names_rva) + 4 * k)[0])
                for k in range(n_names)}
    imported, entry = set(), at(import_rva)
    while any(struct.unpack_from("<5I", data, entry)):
        imported.add(text(struct.unpack_from("<I", data, entry + 12)[0]))
        entry += 20
    return machine, bool(characteristics & 0x2000), exported, imported


def test_the_win64_library_is_a_dll_with_the_functions_of_the_binding():
    """The win64 DLL (cross-compiled with mingw-w64; nothing here runs Windows code): an
    x86-64 DLL exporting every function models/compiled.py calls, needing only the DLLs
    every Windows has (libgcc linked in)."""
    path = plant_library.library("win64")
    machine, dll, exported, imported = pe_form(path.read_bytes())
    assert machine == 0x8664 and dll
    assert set(plant_library.EXPORTS) <= exported
    assert {name.lower() for name in imported} <= {"kernel32.dll", "msvcrt.dll"}, imported


def test_a_missing_or_stale_library_is_refused_with_how_to_build_it(monkeypatch, tmp_path):
    monkeypatch.setattr(compiled, "BUILD_DIR", tmp_path)
    with pytest.raises(CompiledPlantError, match=r"is missing: run `make fmus`"):
        compiled.library_path()
    folder = tmp_path / compiled.platform()
    folder.mkdir()
    (folder / compiled.LIBRARY_NAMES[compiled.platform()]).write_bytes(b"")
    (folder / compiled.STAMP).write_text("0" * 64 + "\n")
    with pytest.raises(CompiledPlantError, match=r"older than its sources.*make fmus"):
        compiled.library_path()
    (folder / compiled.STAMP).write_text(compiled.source_digest() + "\n")
    assert compiled.library_path() == folder / compiled.LIBRARY_NAMES[compiled.platform()]


def test_parameters_no_gimbal_can_have_are_refused_naming_the_file():
    params = load_builtin("inner").with_values({"motor.J": -1.0}, "test")
    with pytest.raises(ValueError, match=r"^models/data/inner.toml: motor.J must be positive"):
        CompiledPlant(params, "nonlinear")
    with pytest.raises(ValueError, match="max_step must be positive, got -1"):
        CompiledPlant(load_builtin("inner"), "nonlinear", max_step=-1.0)
    full = with_effects(load_builtin("inner"), EFFECT_SETS["stribeck"], "test")
    broken = ParameterSet({k: p for k, p in full.items()
                           if k != "effects.stribeck_friction.velocity"}, full.meta, full.origin)
    with pytest.raises(ValueError, match="stribeck_friction lacks velocity"):
        CompiledPlant(broken, "nonlinear")


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("axis", AXES)
def test_batched_runs_are_the_fmus_plant_step_by_step(axis, threads, monkeypatch):
    """plant_run_sets (the calibration's) against CompiledPlant (the plant FMUs'): every
    parameter set on every run gives the same positions and rates to the last bit, and
    u_f the plant's state; on one thread and shared among two (models/shared_work.py)."""
    monkeypatch.setattr(shared_work, "_threads", threads)
    rng = np.random.default_rng(3)
    params = calibrated(axis, fix_rest(axis, EFFECT_SETS["spring_bias_cogging_offset"]))
    dz = params.value("input.dead_zone")
    voltage = np.repeat(rng.uniform(-4 * dz, 4 * dz, size=(3, 12)), 15, axis=1)
    start = MIDDLE[axis] + rng.uniform(-0.02, 0.02, size=3)
    masses = params.value("motor.J") * np.array([0.8, 1.0, 1.3])
    sets = ParameterSets(compiled.template(params), len(masses))
    sets.set("motor.J", masses)
    out, status = run_sets("nonlinear", sets, voltage, start, 0.01)
    assert not status.any()
    for s, J in enumerate(masses):
        for r in range(len(start)):
            plant = CompiledPlant(params.with_values({"motor.J": float(J)}, "test"),
                                  "nonlinear")
            plant.reset(start[r])
            rows = [(plant.position, plant.rate, plant.get_state()[0])]
            for u in voltage[r, :-1]:
                plant.step(u, 0.01)
                rows.append((plant.position, plant.rate, plant.get_state()[0]))
            np.testing.assert_array_equal(out[s, r, :, :3], np.array(rows))
    assert np.ptp(out[..., 0]) > 1e-3  # rad: the gimbal moved
    assert np.ptp(out[:, 0, -1, 0]) > 0  # and the mass mattered


def test_a_refused_parameter_set_gives_nan_and_its_status():
    params = calibrated("outer")
    sets = ParameterSets(compiled.template(params), 2)
    sets.set("motor.J", [params.value("motor.J"), -1.0])
    out, status = run_sets("nonlinear", sets, np.zeros((1, 5)), np.array([MIDDLE["outer"]]),
                           0.01)
    assert status[0, 0] == 0 and status[1, 0] != 0
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all()


def test_library_sources_are_the_plants_and_the_binding_calls():
    """The library holds the C FMUs' plant sources and plant_run.c, nothing else (the
    firmware and the C FMUs compile the same files)."""
    from fmus import c_plant_params

    sources = set(c_plant_params.LIBRARY_SOURCES)
    on_disk = {p.name for p in Path(c_plant_params.SOURCE_DIR).glob("*.c")}
    assert sources == on_disk
    assert sources - set(c_plant_params.SOURCES) == {"plant_run.c"}


@pytest.mark.parametrize("axis", AXES)
def test_the_independent_rigs_step_tests_run_as_in_the_python_reference(axis):
    """Today's trajectories on the independent rig's cases (tests/support/independent_rig): its step
    tests' voltages, each run from its first measured position, through the calibration base
    model with the case's true values and effect (each listed effect at its medium size, and
    none): the compiled plant (the fitting simulator's, the replays', the FMUs') is the
    Python reference, models.NonlinearPlant, to 1e-9 rad."""
    from calibration.base import base_parameters
    from models.nonlinear import NonlinearPlant
    from tests.support.independent_rig import all_cases, build_case

    cases = [c for c in all_cases((0,)) if c.axis == axis
             and (c.effect is None or (c.listed and c.size == "medium"))]
    assert len(cases) == 7  # six effects and none
    worst, moved = 0.0, 0.0
    for case in cases:
        data = build_case(case, n_runs=3)
        truth = data.truth()["parameters"]
        keys = {"J": "motor.J", "B": "motor.B", "R": "motor.R", "L": "motor.L",
                "K": "motor.K", "filter_hz": "input.filter_hz", "dead_zone": "input.dead_zone"}
        params = base_parameters(load_builtin(axis), truth["coulomb"], "independent rig",
                                 {key: truth[name] for name, key in keys.items()})
        if case.effect:
            params = with_effects(params, {case.effect: dict(case.parameters)}, "rig")
        for m in data.measurements:
            py, c = NonlinearPlant(params), CompiledPlant(params, "nonlinear")
            start = float(np.clip(m.position[0], py.lower - py.START_MARGIN,
                                  py.upper + py.START_MARGIN))
            py.reset(start)
            c.reset(start)
            for u in m.voltage[:-1]:
                py.step(float(u), 0.01)
                c.step(float(u), 0.01)
                worst = max(worst, abs(py.position - c.position), abs(py.current - c.current))
            moved = max(moved, abs(py.position - start))
    assert worst < 1e-9
    assert moved > 0.01  # rad: the runs move the gimbal
