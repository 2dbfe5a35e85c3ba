/* Reset and the vector table of the Cortex-M ports: copy .data, clear .bss, turn the FPU
 * on where there is one, call main(). Every interrupt a port does not handle goes to
 * Default_Handler, which turns the drives off and stops (a board's watchdog then resets
 * it). */
#include <stdint.h>

#include "cm.h"
#include "fw.h"
#include "hal.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

/* What a port need not write: the firmware as main, no console, no hardware watchdog
 * (weak: a port or a bench defines its own). */
__attribute__((weak)) int main(void)
{
    fw_main();
    return 0;
}

__attribute__((weak)) void hal_log(const char *text, int32_t value)
{
    (void)text;
    (void)value;
}

__attribute__((weak)) void hal_watchdog_kick(void) {}

void Reset_Handler(void);
void Default_Handler(void);
#define WEAK_DEFAULT __attribute__((weak, alias("Default_Handler")))
void NMI_Handler(void) WEAK_DEFAULT;
void HardFault_Handler(void) WEAK_DEFAULT;
void MemManage_Handler(void) WEAK_DEFAULT;
void BusFault_Handler(void) WEAK_DEFAULT;
void UsageFault_Handler(void) WEAK_DEFAULT;
void SVC_Handler(void) WEAK_DEFAULT;
void DebugMon_Handler(void) WEAK_DEFAULT;
void PendSV_Handler(void) WEAK_DEFAULT;
void SysTick_Handler(void) WEAK_DEFAULT;
/* the port's interrupts, by number: the port defines port_irq_handler */
void port_irq_handler(void);

#define N_IRQS 96

__attribute__((section(".isr_vector"), used))
void (*const vectors[16 + N_IRQS])(void) = {
    [0] = (void (*)(void))&_estack,
    [1] = Reset_Handler,
    [2] = NMI_Handler,
    [3] = HardFault_Handler,
    [4] = MemManage_Handler,
    [5] = BusFault_Handler,
    [6] = UsageFault_Handler,
    [11] = SVC_Handler,
    [12] = DebugMon_Handler,
    [14] = PendSV_Handler,
    [15] = SysTick_Handler,
    [16 ... 16 + N_IRQS - 1] = port_irq_handler,
};

void Reset_Handler(void)
{
    /* plain volatile loops: GCC must not turn them into memcpy/memset calls (built with
     * -fno-tree-loop-distribute-patterns as well) */
    volatile uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;) *dst++ = 0;
#if defined(__ARM_FP)
    SCB_CPACR |= 0xFu << 20;   /* CP10 and CP11: full access */
    __asm__ volatile("dsb\n isb");
#endif
    main();
    for (;;) {}
}

void Default_Handler(void)
{
    hal_drive_enable(false);
    for (;;) {}
}
