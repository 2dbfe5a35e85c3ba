/* STM32F405/F407 (1 MB of flash at 0x08000000, 112 KB SRAM1 + 16 KB SRAM2 contiguous at
 * 0x20000000; the 64 KB CCM RAM is not used). */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x08000000, LENGTH = 1M
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}
STACK_SIZE = 4K;
INCLUDE sections.ld
