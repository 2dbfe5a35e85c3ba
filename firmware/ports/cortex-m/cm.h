/* The Cortex-M3/M4 core peripherals the ports use (ARMv7-M Architecture Reference Manual,
 * B3: the System Control Space): SysTick, the NVIC, the SCB. */
#ifndef GIMBAL_CM_H
#define GIMBAL_CM_H

#include <stdint.h>

#define REG32(address) (*(volatile uint32_t *)(address))

/* SysTick (B3.3) */
#define SYST_CSR REG32(0xE000E010u)   /* control and status */
#define SYST_RVR REG32(0xE000E014u)   /* reload value, 24 bits */
#define SYST_CVR REG32(0xE000E018u)   /* current value (counts down) */
#define SYST_CSR_ENABLE (1u << 0)
#define SYST_CSR_TICKINT (1u << 1)
#define SYST_CSR_CLKSOURCE (1u << 2)  /* 1: the processor clock */
#define SYST_MAX_RELOAD 0x00FFFFFFu

/* SCB (B3.2) */
#define SCB_ICSR REG32(0xE000ED04u)
#define SCB_ICSR_PENDSTSET (1u << 26)  /* SysTick pending */
#define SCB_VTOR REG32(0xE000ED08u)
#define SCB_CPACR REG32(0xE000ED88u)   /* coprocessor access: CP10/CP11 are the FPU */

/* NVIC (B3.4) */
#define NVIC_ISER(n) REG32(0xE000E100u + 4u * (n))
#define NVIC_IPR8(irq) (*(volatile uint8_t *)(0xE000E400u + (irq)))

static inline void nvic_enable(unsigned irq)
{
    NVIC_ISER(irq / 32u) = 1u << (irq % 32u);
}

static inline uint32_t irq_save(void)
{
    uint32_t primask;
    __asm__ volatile("mrs %0, primask\n cpsid i" : "=r"(primask)::"memory");
    return primask;
}

static inline void irq_restore(uint32_t primask)
{
    __asm__ volatile("msr primask, %0" ::"r"(primask) : "memory");
}

/* Cortex-M common code (cm_common.c, startup.c) */
void cm_time_init(uint32_t cpu_hz);   /* before hal_tick_start */
/* drives off and stop: an interrupt nobody handles, a fault */
void Default_Handler(void);
/* the emulated boards (firmware/sim/sim_cortex_m.c): time base and simulated gimbals */
void cm_sim_board_init(uint32_t cpu_hz);

#endif
