"""The compiled plant library (models/compiled.py loads it): the C plants of fmus/c/plants
with their generated parameter tables, one shared library per platform.

* linux64 ``gimbal_plant.so``, compiled with the system's gcc;
* win64 ``gimbal_plant.dll``, cross-compiled with Debian's mingw-w64
  (``x86_64-w64-mingw32-gcc``; the Makefile installs it), libgcc linked in statically so
  that the DLL needs only KERNEL32.dll and msvcrt.dll.

:func:`build_libraries` writes them into ``build/plant/<platform>/`` (with the stamp of
the sources that models/compiled.py checks); :func:`add_to_fmu` puts them into a pythonfmu
FMU beside its own binaries, one per platform the FMU has binaries for.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from fmus import c_plant_params
from fmus.errors import FmuError
from models import compiled

#: ISO C99, no fused multiply-adds (the operations as the Python reference does them), the
#: warnings as errors; the symbols exported (the binding calls them by name). -O3 with
#: link-time optimisation and without semantic interposition lets the compiler inline the
#: models' functions into the integrator's loop across the files (the calibration steps
#: the plants hundreds of thousands of times); none of it reorders floating-point
#: operations, so the results are those of the C FMUs' -O2 build
FLAGS = ("-std=c99", "-O3", "-flto", "-fno-semantic-interposition", "-ffp-contract=off",
         "-shared", "-Wall", "-Wextra", "-Werror")


@dataclass(frozen=True)
class Toolchain:
    """How one platform's library is compiled.

    Attributes
    ----------
    compiler : str
        The compiler's command.
    flags : tuple of str
        Flags besides :data:`FLAGS`.
    package : str
        The Debian package that has the compiler (for the message when it is missing).
    """

    compiler: str
    flags: tuple[str, ...]
    package: str


TOOLCHAINS = {
    "linux64": Toolchain("gcc", ("-fPIC",), "gcc"),
    "win64": Toolchain("x86_64-w64-mingw32-gcc", ("-static-libgcc",),
                       "gcc-mingw-w64-x86-64-posix"),
}
#: the functions the binding calls (models/compiled.py PROTOTYPES): every library exports them
EXPORTS = tuple(name for name, _, _ in compiled.PROTOTYPES)


class PlantLibraryError(FmuError):
    """A library that cannot be built: the message says which platform and why."""


def library(platform: str, root: Path = compiled.BUILD_DIR) -> Path:
    """Where the library of ``platform`` is under ``root``."""
    return root / platform / compiled.LIBRARY_NAMES[platform]


def is_current(platform: str, digest: str, root: Path = compiled.BUILD_DIR) -> bool:
    """Whether ``root`` holds the library of ``platform`` built from sources of ``digest``."""
    stamp = root / platform / compiled.STAMP
    return library(platform, root).is_file() and stamp.is_file() and \
        stamp.read_text().strip() == digest


def compile_library(platform: str, path: Path) -> Path:
    """Compile the plants and their generated parameter tables into ``path``.

    Raises
    ------
    PlantLibraryError
        The compiler is missing (naming its Debian package) or fails (with its output).
    """
    chain = TOOLCHAINS[platform]
    compiler = shutil.which(chain.compiler)
    if compiler is None:
        raise PlantLibraryError(
            f"{chain.compiler} not found on PATH: it compiles the compiled plant for "
            f"{platform} ({path.name}), which the pythonfmu plant FMUs carry (install "
            f"Debian's {chain.package}; `make` does when it runs as root)")
    with tempfile.TemporaryDirectory(prefix="gimbal_plant_") as tmp:
        generated = Path(tmp)
        c_plant_params.generate(generated)
        sources = [str(c_plant_params.SOURCE_DIR / s) for s in c_plant_params.LIBRARY_SOURCES]
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".tmp")
        command = [compiler, *FLAGS, *chain.flags, f"-I{c_plant_params.SOURCE_DIR}",
                   f"-I{generated}", *sources, str(generated / "plant_params.c"), "-o",
                   str(partial), "-lm"]
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            raise PlantLibraryError(f"{chain.compiler} failed on the plants for {platform}:\n"
                                    f"{result.stderr}")
        partial.replace(path)
    return path


def build_libraries(if_stale: bool = True, root: Path = compiled.BUILD_DIR
                    ) -> dict[str, Path]:
    """The library of every platform of :data:`TOOLCHAINS` under ``root``, built when it
    is missing or older than its sources (always with ``if_stale`` false).

    Returns
    -------
    dict of str to Path
        The library by platform.
    """
    digest = compiled.source_digest()
    out = {}
    for platform in TOOLCHAINS:
        path = library(platform, root)
        if not (if_stale and is_current(platform, digest, root)):
            compile_library(platform, path)
            (root / platform / compiled.STAMP).write_text(digest + "\n")
        out[platform] = path
    return out


def fmu_platforms(fmu: Path) -> list[str]:
    """The platforms ``fmu`` has binaries for (its ``binaries/<platform>/`` folders)."""
    with zipfile.ZipFile(fmu) as z:
        return sorted({n.split("/")[1] for n in z.namelist()
                       if n.startswith("binaries/") and n.count("/") >= 2})


def add_to_fmu(fmu: Path, libraries: dict[str, Path]) -> list[str]:
    """Put the library of every platform ``fmu`` has binaries for into
    ``binaries/<platform>/`` (where models/compiled.py's :func:`~models.compiled.fmu_library`
    finds it); returns the platforms.

    Raises
    ------
    PlantLibraryError
        For a platform of the FMU without a library.
    """
    platforms = fmu_platforms(fmu)
    missing = [p for p in platforms if p not in libraries]
    if missing:
        raise PlantLibraryError(f"{fmu.name} has binaries for {', '.join(missing)}, for which "
                                f"there is no compiled plant (fmus/plant_library.py TOOLCHAINS)")
    with zipfile.ZipFile(fmu, "a", zipfile.ZIP_DEFLATED) as z:
        for platform in platforms:
            z.write(libraries[platform],
                    f"binaries/{platform}/{compiled.LIBRARY_NAMES[platform]}")
    return platforms
