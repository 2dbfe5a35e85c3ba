"""Shared fixtures: the FMUs are built once per session (only when their sources changed)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def fmu_dir() -> Path:
    """build/fmus with every FMU of the catalog, built if stale."""
    sys.path.insert(0, str(ROOT))
    import build

    assert build.main(["--if-stale"]) == 0
    return build.DEFAULT_OUT
