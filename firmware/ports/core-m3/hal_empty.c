/* An empty HAL on a Cortex-M3: the core linked with nothing behind it, so that the image's
 * size is what the core costs (with the Cortex-M startup, SysTick time base and
 * libgcc's routines it calls). Built, never run; bench/firmware_cost.c runs the core on it
 * under QEMU to count its instructions. */
#include "cm.h"
#include "fw.h"
#include "hal.h"

static const HalBoard board = {
    .counts_per_rev = 1u << 17, .amps_per_count = 0.002f, .current_max_counts = 2047,
    .rate_alpha = 0.5f, .rate_beta = 0.1f, .drive_limit = {24.0f, 24.0f}, .device_id = 0,
};

void hal_init(void) { cm_time_init(25000000u); }
const HalBoard *hal_board(void) { return &board; }
void hal_uart_write(const uint8_t *data, uint32_t n) { (void)data; (void)n; }
void hal_drive_set(unsigned axis, float volts) { (void)axis; (void)volts; }
void hal_drive_enable(bool on) { (void)on; }
int32_t hal_encoder_counts(unsigned axis) { (void)axis; return 0; }
int16_t hal_current_counts(unsigned axis) { (void)axis; return 0; }
bool hal_limit_switch(unsigned axis) { (void)axis; return false; }
bool hal_estop_pressed(void) { return false; }
void port_irq_handler(void) { fw_rx_isr(0); }
