"""The firmware's ports, declared once: what each is built from, with which compiler and
flags, and (for the emulated boards) the QEMU machine that runs it. firmware/build.py
builds them, orchestration/firmware_process.py runs them, and ``gimbal emulate --firmware``
offers the runnable ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parent
ROOT = FIRMWARE.parent

#: the core: freestanding C11, the same sources on every port
CORE_SOURCES = ("core/fw.c", "core/device.c", "core/wire.c", "core/rate_filter.c")
#: the simulated gimbals behind the HAL (posix and emulated ports) and the C plants they use
SIM_SOURCES = ("sim/sim_gimbal.c", "sim/hal_sim.c")
PLANT_DIR = ROOT / "fmus" / "c" / "plants"
#: the Cortex-M ports' common code
CORTEX_M_SOURCES = ("ports/cortex-m/startup.c", "ports/cortex-m/cm_common.c")

COMMON_FLAGS = ("-std=c11", "-Wall", "-Wextra", "-Werror", "-ffunction-sections",
                "-fdata-sections")
#: the core on every port: no hosted library, and no loop turned into a memset/memcpy call
FREESTANDING = ("-ffreestanding", "-fno-tree-loop-distribute-patterns")
#: the plants as the C FMUs compile them (no fused multiply-adds: the Python operation order)
PLANT_FLAGS = ("-O2", "-ffp-contract=off")
CORTEX_M3 = ("-mcpu=cortex-m3", "-mthumb")
CORTEX_M4F = ("-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16")
ARM_GCC = "arm-none-eabi-gcc"
#: the commands that install the tools (Debian), for the messages when one is missing
APT_TOOLCHAIN = "sudo apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi"
APT_QEMU = "sudo apt-get install qemu-system-arm"


@dataclass(frozen=True)
class Port:
    """One port of the firmware.

    Attributes
    ----------
    name : str
        The port's name (its folder under firmware/ports and build/firmware).
    description : str
        What it is, for people.
    compiler : str
        ``gcc`` (the host's) or ``arm-none-eabi-gcc``.
    cpu : tuple of str
        The target's flags, for compiling and linking.
    sources : tuple of str
        Its own sources, relative to firmware/.
    simulated : bool
        Whether the gimbals are the simulated ones (firmware/sim, the C plants).
    core_optimisation : str
        The core's optimisation flag.
    linker_script : str
        Relative to firmware/ (ARM ports), else "".
    libraries : tuple of str
        What the link adds at the end.
    device_id : int
        HELLO_REPLY's device id.
    qemu_machine : str
        ``qemu-system-arm -M`` of an emulated board, else "".
    runnable : bool
        Whether ``gimbal emulate --firmware`` can start it.
    """

    name: str
    description: str
    compiler: str
    cpu: tuple[str, ...]
    sources: tuple[str, ...]
    simulated: bool
    core_optimisation: str
    linker_script: str = ""
    libraries: tuple[str, ...] = ()
    device_id: int = 0
    qemu_machine: str = ""
    runnable: bool = True

    @property
    def arm(self) -> bool:
        return self.compiler == ARM_GCC

    @property
    def image_name(self) -> str:
        """The ELF's file name in build/firmware/<name>/."""
        return "gimbal-firmware" if not self.arm else "firmware.elf"


#: newlib on the ARM ports whose simulated gimbals need libm; no heap (firmware/sim/sim_libc.c)
NEWLIB = ("-specs=nano.specs", "-Wl,--wrap=vsnprintf")


def _emulated(name: str, description: str, cpu: tuple[str, ...], source: str,
              device_id: int) -> Port:
    """A board QEMU emulates (machine ``name``), with the simulated gimbals."""
    return Port(name, description, ARM_GCC, cpu,
                (*CORTEX_M_SOURCES, source, "sim/sim_cortex_m.c", "sim/sim_libc.c"),
                simulated=True, core_optimisation="-Os",
                linker_script=f"ports/{name}/{name}.ld",
                libraries=(*NEWLIB, "-lm", "-lc", "-lgcc"), device_id=device_id,
                qemu_machine=name)


PORTS: dict[str, Port] = {p.name: p for p in (
    Port("posix", "Linux process on a pseudo-terminal or TCP, simulated gimbals", "gcc", (),
         ("ports/posix/port_posix.c",), simulated=True, core_optimisation="-O2",
         libraries=("-lm",), device_id=0x46570001),
    _emulated("mps2-an385", "QEMU ARM MPS2 AN385 (Cortex-M3, 25 MHz), simulated gimbals",
              CORTEX_M3, "ports/mps2-an385/port_mps2.c", 0x46570002),
    _emulated("netduinoplus2", "QEMU Netduino Plus 2 (STM32F405, Cortex-M4F, 168 MHz), "
              "simulated gimbals", CORTEX_M4F, "ports/netduinoplus2/port_netduinoplus2.c",
              0x46570003),
    Port("stm32f4", "a real STM32F405/F407 board: PWM and encoder timers, ADC by DMA, USART "
         "receive interrupt, IWDG (compiled, not run here)", ARM_GCC, CORTEX_M4F,
         (*CORTEX_M_SOURCES, "ports/stm32f4/port_stm32f4.c", "ports/cortex-m/libc_min.c"),
         simulated=False, core_optimisation="-Os", linker_script="ports/stm32f4/stm32f4.ld",
         libraries=("-nostdlib", "-lgcc"), runnable=False),
    Port("core-m3", "the core alone on a Cortex-M3 (-Os) with an empty HAL: what the core "
         "costs (bench/firmware.py)", ARM_GCC, CORTEX_M3,
         (*CORTEX_M_SOURCES, "ports/core-m3/hal_empty.c", "ports/cortex-m/libc_min.c"),
         simulated=False, core_optimisation="-Os", linker_script="ports/core-m3/core-m3.ld",
         libraries=("-nostdlib", "-lgcc"), runnable=False),
)}

#: the ports ``gimbal emulate --firmware`` starts
RUNNABLE = tuple(name for name, p in PORTS.items() if p.runnable)
