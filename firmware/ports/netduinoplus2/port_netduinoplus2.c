/* The netduinoplus2 port: QEMU's Netduino Plus 2 (STM32F405RG, Cortex-M4F at 168 MHz). The
 * serial line is USART1 (RM0090 Sect. 30; QEMU hw/char/stm32f2xx_usart.c) at 0x40011000,
 * interrupt IRQ 37 on RXNE; the gimbals are the simulated ones (firmware/sim): QEMU's
 * STM32 models have no PWM, encoder timers or ADC. */
#include "cm.h"
#include "fw.h"
#include "hal.h"

#define CPU_HZ 168000000u
#define APB2_HZ 84000000u
#define BAUD 1000000u
#define RCC_APB2ENR REG32(0x40023844u)
#define RCC_APB2ENR_USART1EN (1u << 4)
#define USART1 0x40011000u
#define USART_SR REG32(USART1 + 0x00u)
#define USART_DR REG32(USART1 + 0x04u)
#define USART_BRR REG32(USART1 + 0x08u)
#define USART_CR1 REG32(USART1 + 0x0Cu)
#define SR_RXNE (1u << 5)
#define SR_TXE (1u << 7)
#define CR1_RE (1u << 2)
#define CR1_TE (1u << 3)
#define CR1_RXNEIE (1u << 5)
#define CR1_UE (1u << 13)
#define USART1_IRQ 37u

void hal_init(void)
{
    cm_sim_board_init(CPU_HZ);
    RCC_APB2ENR |= RCC_APB2ENR_USART1EN;
    USART_BRR = (APB2_HZ + BAUD / 2u) / BAUD;   /* 16x oversampling: 5.25 */
    USART_CR1 = CR1_UE | CR1_TE | CR1_RE | CR1_RXNEIE;   /* no TXE interrupt: TX polls */
    nvic_enable(USART1_IRQ);
}

void port_irq_handler(void)
{
    unsigned irq = (SCB_ICSR & 0x1FFu) - 16u;
    if (irq != USART1_IRQ) {
        Default_Handler();
        return;
    }
    while (USART_SR & SR_RXNE) fw_rx_isr((uint8_t)USART_DR);   /* reading DR clears RXNE */
}

void hal_uart_write(const uint8_t *data, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++) {
        while (!(USART_SR & SR_TXE)) {}
        USART_DR = data[i];
    }
}

