"""Build the firmware's ports (firmware/ports.py) into build/firmware/<port>/: the ELF, its
map file, and a size report (``size.txt``, ``size.json``: flash and RAM, and how much of
each the core, the simulation, the plants, the port and the libraries take, from the map).

    .venv/bin/python build.py --kind firmware [--only PORT]      # or: make firmware

A port is rebuilt only when something it is built from changed (its sources, the
generated headers, the flags, the compiler). A missing cross compiler is a
:class:`FirmwareBuildError` naming the command that installs it.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from firmware import generate
from firmware.ports import (
    APT_TOOLCHAIN,
    ARM_GCC,
    COMMON_FLAGS,
    CORE_SOURCES,
    FIRMWARE,
    FREESTANDING,
    PLANT_DIR,
    PLANT_FLAGS,
    PORTS,
    ROOT,
    SIM_SOURCES,
    Port,
)

BUILD = ROOT / "build" / "firmware"
GENERATED = BUILD / "gen"
STAMP = ".sources.sha256"
#: the groups of the size report, by the object's name prefix (:func:`_objects`)
GROUPS = ("core", "port", "sim", "plants", "libraries")


class FirmwareBuildError(Exception):
    """A port that cannot be built: the message says which and why."""


@dataclass(frozen=True)
class Unit:
    """One C file of a port: where it is, its object, its group, whether freestanding."""

    source: Path
    group: str
    freestanding: bool

    @property
    def object_name(self) -> str:
        return f"{self.group}__{self.source.stem}.o"


def units(port: Port) -> list[Unit]:
    """The C files of a port: the core, its own sources, and (simulated) the simulation and
    the plants."""
    out = [Unit(FIRMWARE / s, "core", True) for s in CORE_SOURCES]
    for s in port.sources:
        # the bare-metal support and a port without simulated gimbals are freestanding; a
        # simulated port's own file and the simulation's C library shim are not
        bare = s.startswith("ports/cortex-m/") or not port.simulated
        out.append(Unit(FIRMWARE / s, "sim" if s.startswith("sim/") else "port", bare))
    if port.simulated:
        from fmus.c_plant_params import SOURCES

        out += [Unit(FIRMWARE / s, "sim", False) for s in SIM_SOURCES]
        out += [Unit(PLANT_DIR / s, "plants", False) for s in SOURCES]
        out.append(Unit(GENERATED / "plant_params.c", "plants", False))
    return out


def _includes() -> list[str]:
    dirs = (FIRMWARE, FIRMWARE / "core", FIRMWARE / "sim", FIRMWARE / "ports",
            FIRMWARE / "ports" / "cortex-m", PLANT_DIR, GENERATED)
    return [f"-I{d}" for d in dirs]


def compile_command(port: Port, unit: Unit, out: Path) -> list[str]:
    """The compiler's command line for one file of a port."""
    flags = [*port.cpu, *COMMON_FLAGS, *_includes(), f"-DFW_DEVICE_ID={port.device_id:#x}u"]
    if unit.group == "plants" or (unit.group == "sim" and unit.source.name != "sim_libc.c"):
        flags += PLANT_FLAGS
    else:
        flags.append(port.core_optimisation)
    if unit.freestanding:
        flags += FREESTANDING
    if port.name == "posix" and unit.group == "port":
        flags.append("-D_GNU_SOURCE")
    return [port.compiler, *flags, "-c", str(unit.source), "-o", str(out)]


def link_command(port: Port, objects: list[Path], image: Path, map_file: Path) -> list[str]:
    """The linker's command line of a port."""
    cmd = [port.compiler, *port.cpu, "-Wl,--gc-sections", f"-Wl,-Map={map_file}"]
    if port.arm:
        cmd += ["-nostartfiles", f"-T{FIRMWARE / port.linker_script}",
                f"-L{FIRMWARE / 'ports' / 'cortex-m'}"]
    return [*cmd, *map(str, objects), *port.libraries, "-o", str(image)]


def check_toolchain(ports: Iterable[Port]) -> None:
    """Raise :class:`FirmwareBuildError` when a compiler or newlib the ports need is
    missing, with the command that installs it."""
    needs_arm = [p.name for p in ports if p.arm]
    if not needs_arm:
        return
    if shutil.which(ARM_GCC) is None:
        raise FirmwareBuildError(f"{ARM_GCC} not found on PATH (it builds the ports "
                                 f"{', '.join(needs_arm)}): run '{APT_TOOLCHAIN}' or "
                                 f"'make firmware' as root")
    found = subprocess.run([ARM_GCC, *PORTS["mps2-an385"].cpu, "-print-file-name=libc_nano.a"],
                           capture_output=True, text=True).stdout.strip()
    if not os.path.isabs(found):
        raise FirmwareBuildError(f"newlib for {ARM_GCC} not found (the emulated ports' "
                                 f"simulated gimbals need its libm): run '{APT_TOOLCHAIN}'")


def _digest(port: Port, port_units: list[Unit]) -> str:
    h = hashlib.sha256()
    for unit in port_units:
        h.update(" ".join(compile_command(port, unit, Path("x.o"))).encode())
        h.update(unit.source.read_bytes())
    headers = [*FIRMWARE.rglob("*.h"), *PLANT_DIR.glob("*.h"), *GENERATED.glob("*.h")]
    for path in sorted(headers) + ([FIRMWARE / port.linker_script] if port.arm else []):
        h.update(str(path).encode())
        h.update(path.read_bytes())
    if port.arm:
        h.update((FIRMWARE / "ports" / "cortex-m" / "sections.ld").read_bytes())
    h.update(" ".join(link_command(port, [], Path("x"), Path("x.map"))).encode())
    h.update(subprocess.run([port.compiler, "--version"], capture_output=True,
                            text=True).stdout.encode())
    return h.hexdigest()


def run(cmd: list[str], what: str) -> None:
    """Run a compiler or linker; :class:`FirmwareBuildError` with its output on failure."""
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise FirmwareBuildError(f"{what} failed:\n{' '.join(cmd)}\n{result.stderr.strip()}")


def build_port(port: Port, if_stale: bool = True) -> Path:
    """Build one port into build/firmware/<name>/ (the generated headers must be there,
    :func:`build`); returns the ELF.

    Parameters
    ----------
    port : Port
        The port.
    if_stale : bool
        Do nothing when the ELF is there and built from the same inputs.
    """
    port_units = units(port)
    folder = BUILD / port.name
    image = folder / port.image_name
    digest = _digest(port, port_units)
    stamp = folder / STAMP
    if if_stale and image.exists() and stamp.exists() and stamp.read_text().strip() == digest:
        return image
    objects_dir = folder / "obj"
    if objects_dir.exists():
        shutil.rmtree(objects_dir)
    objects_dir.mkdir(parents=True)
    objects = [objects_dir / u.object_name for u in port_units]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        for future in [pool.submit(run, compile_command(port, u, o), f"{port.name}: "
                                   f"compiling {u.source.relative_to(ROOT)}")
                       for u, o in zip(port_units, objects, strict=True)]:
            future.result()
    map_file = folder / "firmware.map"
    run(link_command(port, objects, image, map_file), f"{port.name}: linking")
    report = size_report(port, map_file)
    (folder / "size.json").write_text(json.dumps(report, indent=2) + "\n")
    (folder / "size.txt").write_text(size_text(report))
    stamp.write_text(digest + "\n")
    return image


# -- the size report -------------------------------------------------------------------------

_OUTPUT = re.compile(r"^(\.[\w.]+)\b")
_INPUT = re.compile(r"^ (\S+)?\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S+)$")
_NAME_ONLY = re.compile(r"^ (\.\S+)$")
_OUTPUT_SIZE = re.compile(r"^\S+\s+0x[0-9a-f]+\s+0x([0-9a-f]+)")
FLASH_SECTIONS = (".isr_vector", ".text", ".ARM.exidx", ".rodata", ".data")
RAM_SECTIONS = (".data", ".bss", ".stack")


def _group_of(obj: str) -> str:
    name = Path(obj.split("(")[0]).name
    prefix = name.split("__")[0]
    return prefix if prefix in GROUPS[:-1] else "libraries"


def size_report(port: Port, map_file: Path) -> dict:
    """Flash and RAM of a port's image from its map file (bytes): the totals from the output
    sections, the share of each group (core, port, sim, plants, libraries) from the input
    sections (merged strings are counted before merging, so the groups may add up to a
    little more than the total). Flash: code, read-only data, the vector table and the
    initial values of .data; RAM: .data, .bss and the stack reserve (under port)."""
    flash = dict.fromkeys(GROUPS, 0)
    ram = dict.fromkeys(GROUPS, 0)
    outputs: dict[str, int] = {}
    section, pending = "", ""
    lines = map_file.read_text().splitlines()
    start = next((i for i, line in enumerate(lines)
                  if line.startswith("Linker script and memory map")), len(lines))
    for line in lines[start + 1:]:
        m = _OUTPUT.match(line)
        if m:
            section = m.group(1)
            size = _OUTPUT_SIZE.match(line)
            if size:
                outputs[section] = int(size.group(1), 16)
            continue
        m = _NAME_ONLY.match(line)
        if m:
            pending = m.group(1)
            continue
        m = _INPUT.match(line)
        named = m is not None and (m.group(1) is not None or pending)
        pending = ""
        if not named:
            continue
        size, obj = int(m.group(3), 16), m.group(4)
        if size == 0 or not (obj.endswith(".o") or obj.endswith(")")):
            continue
        group = _group_of(obj)
        if section in FLASH_SECTIONS:
            flash[group] += size
        if section in RAM_SECTIONS:
            ram[group] += size
    stack = outputs.get(".stack", 0)
    ram["port"] += stack
    flash["total"] = sum(outputs.get(s, 0) for s in FLASH_SECTIONS)
    ram["total"] = sum(outputs.get(s, 0) for s in RAM_SECTIONS)
    return {"port": port.name, "description": port.description, "flash": flash, "ram": ram,
            "stack_reserve": stack}


def size_text(report: dict) -> str:
    """The size report for people."""
    lines = [f"{report['port']}: {report['description']}", "",
             f"{'':10s} {'flash':>9s} {'RAM':>9s}   (bytes, from firmware.map)"]
    for group in (*GROUPS, "total"):
        lines.append(f"{group:10s} {report['flash'][group]:9d} {report['ram'][group]:9d}")
    if report["stack_reserve"]:
        lines.append(f"(RAM includes the stack reserve of {report['stack_reserve']} bytes, "
                     "counted under port)")
    return "\n".join(lines) + "\n"


# -- everything ------------------------------------------------------------------------------

def build(names: Iterable[str] | None = None, if_stale: bool = True,
          progress=print) -> list[Path]:
    """Generate the headers and build the ports ``names`` (default: all); their ELFs.

    Raises
    ------
    FirmwareBuildError
        On an unknown port, a missing tool, or a failed compile or link.
    """
    names = list(PORTS) if names is None else list(names)
    unknown = [n for n in names if n not in PORTS]
    if unknown:
        raise FirmwareBuildError(f"unknown port {', '.join(unknown)}; the ports: "
                                 f"{', '.join(PORTS)}")
    ports = [PORTS[n] for n in names]
    check_toolchain(ports)
    generate.generate(GENERATED)
    images = []
    for i, port in enumerate(ports, 1):
        progress(f"[firmware {i}/{len(ports)}] {port.name}")
        images.append(build_port(port, if_stale))
    return images
