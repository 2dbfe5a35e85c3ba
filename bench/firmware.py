"""The gimbal firmware's goals, measured in one run (docs/performance.md, "The gimbal
firmware"):

* the core's flash and RAM on a Cortex-M3 at -Os: the core-m3 image (the core linked with
  an empty HAL, firmware/ports/core-m3) from its map file, against 32 KB and 8 KB;
* the core's cost in instructions on a Cortex-M3 (the timing budget of docs/firmware.md):
  bench/firmware_cost.c on the core-m3 port's empty HAL, in QEMU's mps2-an385 with
  ``-icount shift=0`` (one instruction per emulated nanosecond), load-independent;
* the SETPOINT round trip's p99 against the posix build and against the virtual gimbal
  (``gimbal emulate``), side by side: both devices on pseudo-terminals, the hardware FMU's
  pattern at 100 Hz (a SETPOINT at the start of each 10 ms step, a SAMPLE 4 ms before its
  end) through the one PC client, GimbalLink, in alternating blocks so that both see the
  same machine load; with ``--emulated`` also the QEMU boards (TCP), for information.

    .venv/bin/python bench/firmware.py [--steps 3000] [--block 250] [--emulated]

Needs the built firmware (make firmware).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from firmware.build import BUILD, Unit, compile_command, link_command, run, units  # noqa: E402
from firmware.ports import PORTS  # noqa: E402
from hardware import protocol as p  # noqa: E402
from hardware.link import GimbalLink  # noqa: E402
from hardware.realtime import raise_priority  # noqa: E402
from orchestration.emulator_process import EmulatorProcess  # noqa: E402
from orchestration.firmware_process import FirmwareProcess  # noqa: E402

FLASH_GOAL, RAM_GOAL = 32 * 1024, 8 * 1024
PERIOD, SAMPLE_LEAD = 0.01, 0.004
WIDE = (-100.0, 100.0)


def core_size() -> dict:
    report = json.loads((BUILD / "core-m3" / "size.json").read_text())
    return {"flash": report["flash"], "ram": report["ram"],
            "stack": report["stack_reserve"]}


COST_SOURCE = ROOT / "bench" / "firmware_cost.c"


def core_cost(folder: Path) -> dict[str, int]:
    """Instructions per control tick, SETPOINT, SAMPLE and received byte (bench/firmware_cost.c
    built on the core-m3 port, run in QEMU with -icount)."""
    port = PORTS["core-m3"]
    sources = units(port)
    sources.append(Unit(COST_SOURCE, "port", True))
    objects = []
    for unit in sources:
        objects.append(folder / unit.object_name)
        run(compile_command(port, unit, objects[-1]), f"compiling {unit.source.name}")
    image = folder / "cost.elf"
    run(link_command(port, objects, image, folder / "cost.map"), "linking the cost image")
    out = folder / "cost.txt"
    qemu = subprocess.Popen(["qemu-system-arm", "-M", "mps2-an385", "-icount",
                             "shift=0,sleep=off", "-display", "none", "-monitor", "none",
                             "-nodefaults", "-serial", f"file:{out}",
                             "-kernel", str(image)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120.0
        while "done" not in (out.read_text() if out.exists() else ""):
            if time.monotonic() > deadline or qemu.poll() is not None:
                raise SystemExit(f"the cost image did not finish: {out.read_text()!r}")
            time.sleep(0.1)
    finally:
        qemu.terminate()
        qemu.wait(10)
    return {name: int(value) for name, value in
            (line.split() for line in out.read_text().splitlines() if line != "done")}


def open_link(url: str) -> GimbalLink:
    """A session at 100 Hz (watchdog off; a reply timeout of 1 s: a round trip is measured
    here, not judged)."""
    link = GimbalLink(url, timeout=1.0)
    link.open()
    link.handshake()
    link.disable()
    link.configure(p.Configuration(round(PERIOD * 1e6), 0, 24.0, *WIDE, *WIDE))
    link.clear_fault()
    link.enable()
    return link


@contextlib.contextmanager
def opened(url: str):
    """:func:`open_link`, disabled and closed afterwards."""
    link = open_link(url)
    try:
        yield link
    finally:
        link.disable(best_effort=True)
        link.close()


def block(link: GimbalLink, steps: int) -> list[float]:
    """``steps`` real-time steps; the SETPOINT round trips (s)."""
    trips = []
    start = time.perf_counter()
    for k in range(steps):
        time.sleep(max(0.0, start + k * PERIOD - time.perf_counter()))
        link.exchange(0.0, 0.0)
        trips.append(link.last_round_trip)
        time.sleep(max(0.0, start + (k + 1) * PERIOD - SAMPLE_LEAD - time.perf_counter()))
        link.sample()
    return trips


def quantiles(trips: list[float]) -> dict:
    trips = sorted(trips)
    return {q: trips[min(len(trips) - 1, int(q * len(trips)))] for q in (0.5, 0.99, 0.999)}


def main_bench(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=3000, help="steps per device")
    parser.add_argument("--block", type=int, default=250, help="steps per block")
    parser.add_argument("--emulated", action="store_true",
                        help="also the QEMU boards (mps2-an385, netduinoplus2)")
    args = parser.parse_args(argv)
    print(raise_priority())

    size = core_size()
    flash, ram = size["flash"], size["ram"]
    print(f"core on a Cortex-M3 (-Os), from build/firmware/core-m3/firmware.map:\n"
          f"  the core's objects: flash {flash['core']} B, RAM {ram['core']} B\n"
          f"  the whole image (the core, libgcc's routines it calls {flash['libraries']} B, "
          f"startup, time base, empty HAL; RAM with a {size['stack']} B stack): flash "
          f"{flash['total']} B = {flash['total'] / FLASH_GOAL:.2f} of 32 KB, RAM "
          f"{ram['total']} B = {ram['total'] / RAM_GOAL:.2f} of 8 KB")

    with tempfile.TemporaryDirectory() as tmp, ExitStack() as stack:
        folder = Path(tmp)
        cost = core_cost(folder)
        print("the core's instructions on a Cortex-M3 (QEMU -icount, means): "
              f"control tick {cost['tick']}, SETPOINT {cost['setpoint']} and SAMPLE "
              f"{cost['sample']} from their first byte to the TELEMETRY encoded, a received "
              f"byte {cost['byte']} (plus the interrupt's entry and exit)")
        (folder / "device.toml").write_text('[device]\nwatchdog = 0.0\n')
        devices = {
            "virtual gimbal": stack.enter_context(
                EmulatorProcess(folder / "device.toml", folder / "device.log")).url,
            "posix firmware": stack.enter_context(
                FirmwareProcess("posix", log=(folder / "posix.log").open("w"))).url,
        }
        if args.emulated:
            for port in ("mps2-an385", "netduinoplus2"):
                devices[f"{port} firmware"] = stack.enter_context(FirmwareProcess(port)).url
        links = {name: stack.enter_context(opened(url)) for name, url in devices.items()}
        trips: dict[str, list[float]] = {name: [] for name in links}
        for b in range(max(1, args.steps // args.block)):
            for name, link in links.items():   # alternating blocks: the same load for each
                trips[name] += block(link, args.block)
            print(f"  block {b + 1}: " + ", ".join(f"{n} p99 {quantiles(t)[0.99] * 1e3:.2f} ms"
                                                   for n, t in trips.items()), flush=True)
        print(f"SETPOINT round trip at 100 Hz with the end-of-step SAMPLE, "
              f"{len(trips['virtual gimbal'])} steps each (ms):")
        for name, t in trips.items():
            q = quantiles(t)
            print(f"  {name:24s} median {q[0.5] * 1e3:6.2f}  p99 {q[0.99] * 1e3:6.2f}  "
                  f"p99.9 {q[0.999] * 1e3:6.2f}  max {max(t) * 1e3:6.2f}")
        ratio = quantiles(trips["posix firmware"])[0.99] / quantiles(trips["virtual gimbal"])[0.99]
        print(f"p99 posix firmware / virtual gimbal: {ratio:.2f} (goal: at most 1)")
    return 0


if __name__ == "__main__":
    sys.exit(main_bench())
