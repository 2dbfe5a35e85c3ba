/* The core alone on a Cortex-M3 (mps2-an385's memory map): for its size only. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
STACK_SIZE = 1K;
INCLUDE sections.ld
