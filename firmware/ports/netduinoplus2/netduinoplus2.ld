/* Netduino Plus 2 (STM32F405RG, Cortex-M4F) as QEMU models it: 1 MB of flash at
 * 0x08000000 (aliased at 0, where the core reads the vector table), 128 KB of SRAM at
 * 0x20000000. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 1M
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}
STACK_SIZE = 16K;
INCLUDE sections.ld
