"""Shared fixtures: the compiled plant (build/plant/) and the FMUs are built once per
session (only when their sources changed)."""

from __future__ import annotations

import fcntl
import sys
from pathlib import Path

import pytest
from hypothesis import settings

# Every hypothesis test runs the same examples every time: derandomized, and without the
# example database (which would replay a past run's failures first, so that a run's
# examples would depend on the runs before it on this machine)
settings.register_profile("repeatable", derandomize=True, database=None)
settings.load_profile("repeatable")

ROOT = Path(__file__).resolve().parents[1]


def _import_the_project() -> None:
    """Import every module of the project's packages (pyproject.toml's import-linter
    root_packages). Hypothesis draws some examples from the constants in the source of the
    modules imported so far (not the tests'), so without this a derandomized test's
    examples depend on which test modules a pytest-xdist worker happened to import before
    it: a test that passes alone could fail after another file, or the other way round."""
    import importlib
    import pkgutil
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    for root in config["tool"]["importlinter"]["root_packages"]:
        package = importlib.import_module(root)
        for module in pkgutil.walk_packages(package.__path__, f"{root}."):
            importlib.import_module(module.name)
    # and what some tests import from outside the packages: build.py and tools/
    importlib.import_module("build")
    for module in pkgutil.iter_modules([str(ROOT / "tools")], "tools."):
        importlib.import_module(module.name)


_import_the_project()


@pytest.fixture(scope="session", autouse=True)
def compiled_plant() -> Path:
    """build/plant/ with the compiled plant of every platform (models/compiled.py loads it;
    the plant FMUs carry it), built if older than its sources, under the lock of
    :func:`fmu_dir` (pytest-xdist workers start together)."""
    from fmus import build

    build.DEFAULT_OUT.parent.mkdir(parents=True, exist_ok=True)
    with (build.DEFAULT_OUT.parent / ".fmus.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            build.plant_libraries()
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    from models.compiled import BUILD_DIR

    return BUILD_DIR


@pytest.fixture(scope="session")
def fmu_dir() -> Path:
    """build/fmus with every FMU of the catalog, built if stale.

    Each pytest-xdist worker runs this fixture in its own session: a lock file makes the
    second wait while the first builds, and then find the FMUs up to date (without it one
    worker would read an FMU that the other is rewriting)."""
    sys.path.insert(0, str(ROOT))
    from fmus import build

    build.DEFAULT_OUT.mkdir(parents=True, exist_ok=True)
    with (build.DEFAULT_OUT.parent / ".fmus.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            assert build.main(["--if-stale"]) == 0
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return build.DEFAULT_OUT


@pytest.fixture(scope="session")
def c_fmu_dir() -> Path:
    """build/fmus-c with every C FMU whose C sources exist, built if stale (under the lock of
    :func:`fmu_dir`, for the same reason)."""
    sys.path.insert(0, str(ROOT))
    from fmus import build

    build.DEFAULT_C_OUT.mkdir(parents=True, exist_ok=True)
    with (build.DEFAULT_OUT.parent / ".fmus.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            assert build.main(["--kind", "c", "--if-stale"]) == 0
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return build.DEFAULT_C_OUT


@pytest.fixture(scope="session")
def firmware_dir() -> Path:
    """build/firmware with every port of the gimbal firmware, built if stale (the ARM ports
    need arm-none-eabi-gcc: make firmware installs it; its absence fails loudly), under the
    lock of :func:`fmu_dir` (two workers must not rewrite one ELF)."""
    sys.path.insert(0, str(ROOT))
    from firmware import build

    build.BUILD.mkdir(parents=True, exist_ok=True)
    with (build.BUILD.parent / ".fmus.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            build.build(progress=lambda text: None)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return build.BUILD
