/* What every Cortex-M port shares: the device time and the control tick on SysTick, and
 * hal_idle() on WFI.
 *
 * SysTick counts the processor clock down from its reload value and interrupts at zero. A
 * control period longer than SysTick's 24 bits is split into equal sub-periods, the
 * interrupt counting them. The device time is the cycles of the completed SysTick periods
 * plus the current count, in microseconds. */
#include <stdbool.h>

#include "cm.h"
#include "fw.h"
#include "hal.h"

static uint32_t cycles_per_us;
static uint32_t reload;              /* SysTick reload: sub-period in cycles, minus 1 */
static uint32_t subperiods, subcount; /* sub-periods per control tick, and so far */
static volatile uint64_t base_cycles; /* cycles at the last SysTick wrap */
static volatile bool ticking;         /* hal_tick_start has run: the wraps are ticks */

void cm_time_init(uint32_t cpu_hz)
{
    cycles_per_us = cpu_hz / 1000000u;
    base_cycles = 0;
    reload = SYST_MAX_RELOAD;
    subperiods = 1;
    SYST_CSR = 0;
    SYST_RVR = reload;
    SYST_CVR = 0;
    ticking = false;   /* the time base runs (its interrupt counts the wraps), no tick yet */
    SYST_CSR = SYST_CSR_ENABLE | SYST_CSR_TICKINT | SYST_CSR_CLKSOURCE;
}

void SysTick_Handler(void)
{
    base_cycles += (uint64_t)reload + 1u;
    if (++subcount >= subperiods) {
        subcount = 0;
        if (ticking) fw_tick_isr();
    }
}

/* cycles since boot; interrupts masked by the caller */
static uint64_t cycles_now(void)
{
    uint32_t value = SYST_CVR;
    uint64_t base = base_cycles;
    if (SCB_ICSR & SCB_ICSR_PENDSTSET) {   /* wrapped, the interrupt not yet taken */
        value = SYST_CVR;
        base += (uint64_t)reload + 1u;
    }
    return base + (reload - value);
}

uint32_t hal_time_us(void)
{
    uint32_t primask = irq_save();
    uint64_t cycles = cycles_now();
    irq_restore(primask);
    return (uint32_t)(cycles / cycles_per_us);
}

void hal_tick_start(uint32_t period_us)
{
    uint64_t cycles = (uint64_t)period_us * cycles_per_us;
    uint32_t n = (uint32_t)(cycles / ((uint64_t)SYST_MAX_RELOAD + 1u)) + 1u;
    uint32_t primask = irq_save();
    base_cycles = cycles_now();          /* the time so far, kept across the restart */
    SYST_CSR = 0;
    if (SCB_ICSR & SCB_ICSR_PENDSTSET) SCB_ICSR = 1u << 25;   /* PENDSTCLR: counted above */
    reload = (uint32_t)(cycles / n) - 1u;
    subperiods = n;
    subcount = 0;
    SYST_RVR = reload;
    SYST_CVR = 0;                        /* the count restarts from the reload value */
    ticking = true;
    SYST_CSR = SYST_CSR_ENABLE | SYST_CSR_TICKINT | SYST_CSR_CLKSOURCE;
    irq_restore(primask);
}

void hal_idle(void)
{
    uint32_t primask = irq_save();
    /* WFI wakes on a pending interrupt even while PRIMASK masks it */
    if (!fw_work_pending()) __asm__ volatile("dsb\n wfi" ::: "memory");
    irq_restore(primask);
}
