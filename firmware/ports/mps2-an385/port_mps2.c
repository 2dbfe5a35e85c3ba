/* The mps2-an385 port: QEMU's ARM MPS2 board with the AN385 image (Cortex-M3 at 25 MHz).
 * The serial line is UART0, a CMSDK APB UART (ARM DDI0479C; QEMU hw/char/cmsdk-apb-uart.c)
 * at 0x40004000, receive interrupt IRQ 0; the gimbals are the simulated ones
 * (firmware/sim): QEMU models no PWM, encoder or ADC. */
#include "cm.h"
#include "fw.h"
#include "hal.h"

#define CPU_HZ 25000000u
#define BAUD 1000000u
#define UART0 0x40004000u
#define UART_DATA REG32(UART0 + 0x00u)
#define UART_STATE REG32(UART0 + 0x04u)
#define UART_CTRL REG32(UART0 + 0x08u)
#define UART_INTSTATUS REG32(UART0 + 0x0Cu)   /* write 1 to clear */
#define UART_BAUDDIV REG32(UART0 + 0x10u)
#define STATE_TXFULL (1u << 0)
#define STATE_RXFULL (1u << 1)
#define CTRL_TX_EN (1u << 0)
#define CTRL_RX_EN (1u << 1)
#define CTRL_RX_INTEN (1u << 3)
#define INT_RX (1u << 1)
#define UART0_RX_IRQ 0u

void hal_init(void)
{
    cm_sim_board_init(CPU_HZ);
    UART_BAUDDIV = CPU_HZ / BAUD;
    UART_CTRL = CTRL_TX_EN | CTRL_RX_EN | CTRL_RX_INTEN;
    nvic_enable(UART0_RX_IRQ);
}

void port_irq_handler(void)
{
    unsigned irq = (SCB_ICSR & 0x1FFu) - 16u;
    if (irq != UART0_RX_IRQ) {
        Default_Handler();
        return;
    }
    UART_INTSTATUS = INT_RX;   /* first: a byte arriving during the loop raises it again */
    while (UART_STATE & STATE_RXFULL) fw_rx_isr((uint8_t)UART_DATA);
}

void hal_uart_write(const uint8_t *data, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++) {
        while (UART_STATE & STATE_TXFULL) {}
        UART_DATA = data[i];
    }
}

