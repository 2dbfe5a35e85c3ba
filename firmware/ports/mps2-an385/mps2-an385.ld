/* ARM MPS2 with the AN385 FPGA image (Cortex-M3), as QEMU models it: 4 MB of ZBT SSRAM at
 * 0 (code and the vector table), 4 MB at 0x20000000 (data). */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
STACK_SIZE = 16K;
INCLUDE sections.ld
