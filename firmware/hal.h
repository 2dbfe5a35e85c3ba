/* The one hardware boundary of the gimbal firmware (docs/firmware.md).
 *
 * The core (firmware/core/) calls only the functions below; a port (firmware/ports/<name>/)
 * implements them for one board. The core in turn offers the port three entry points
 * (firmware/core/fw.h): fw_rx_isr() for the UART receive interrupt, fw_tick_isr() for the
 * control-tick timer interrupt, and fw_main() for the main loop.
 *
 * Contexts: "main" is the main loop (fw_main and what it calls); "ISR" is an interrupt
 * handler. Unless a contract says otherwise, a function is called from main only, must not
 * block for longer than stated, and must not call back into the core.
 *
 * Axes: 0 is the inner gimbal, 1 the outer (the protocol's gimbal numbers).
 */
#ifndef GIMBAL_HAL_H
#define GIMBAL_HAL_H

#include <stdbool.h>
#include <stdint.h>

#define HAL_AXES 2

/* What the board is: fixed at build time, read once at boot. */
typedef struct {
    uint32_t counts_per_rev;    /* encoder counts per revolution (HELLO_REPLY) */
    float amps_per_count;       /* current sensor resolution, A per count (HELLO_REPLY) */
    int16_t current_max_counts; /* the current sensor's full scale (counts): a reading at
                                   +-this is beyond its range (over-current) */
    float rate_alpha;           /* alpha-beta rate filter gains at the control period */
    float rate_beta;
    float drive_limit[HAL_AXES]; /* V: the drive's own range per axis (+-) */
    uint32_t device_id;         /* HELLO_REPLY's device id */
} HalBoard;

/* -- set-up --------------------------------------------------------------------------- */

/* Clocks, pins and peripherals; drives off (disabled, 0 V); interrupts may be enabled on
 * return (the core's ring buffer and tick counter are ready before this is called).
 * Main, once, before anything else. */
void hal_init(void);

/* The board's constants (pointer valid for ever). Any context. */
const HalBoard *hal_board(void);

/* -- time ----------------------------------------------------------------------------- */

/* Microseconds since boot, wrapping at 2^32 (71.6 minutes); monotonic, resolution 1 us or
 * better, never stops while interrupts are masked for a few us. Any context, < 2 us. */
uint32_t hal_time_us(void);

/* (Re)start the control tick: from now on call fw_tick_isr() every period_us
 * microseconds (period_us >= 100), on an absolute schedule (no drift from ISR latency).
 * The first call comes period_us after this one. Main. */
void hal_tick_start(uint32_t period_us);

/* Wait for work: return after the next interrupt (UART byte, tick), or at once if one is
 * already pending. Must not sleep through an interrupt that happened after the core's last
 * look: a port checks fw_work_pending() with interrupts masked before it sleeps (WFI).
 * Main; may return early for no reason. */
void hal_idle(void);

/* Refresh the hardware watchdog (IWDG), if the board has one. The main loop calls it
 * every pass; a board without one does nothing. Main, < 1 us. */
void hal_watchdog_kick(void);

/* -- the serial link ------------------------------------------------------------------ */

/* Send n bytes in order. Returns when every byte is handed to the UART (it may still be
 * shifting out the last one); at 1 Mbaud a 47-byte TELEMETRY takes 0.47 ms. A port with no
 * PC connected may drop the bytes. Main; blocks for at most the bytes' wire time.
 * Receiving: the port's receive interrupt (or DMA completion) calls fw_rx_isr(byte) once
 * per byte, in order, and nothing else. */
void hal_uart_write(const uint8_t *data, uint32_t n);

/* -- the drives ----------------------------------------------------------------------- */

/* Set the H-bridge output of an axis (V, within +-drive_limit; the core clamps first).
 * Takes effect within one PWM period (< 50 us). Main. */
void hal_drive_set(unsigned axis, float volts);

/* Enable (true) or disable (false) both H-bridges. Disabled means no current can flow
 * whatever hal_drive_set said; the boot state. Main, takes effect at once. */
void hal_drive_enable(bool on);

/* -- the sensors ---------------------------------------------------------------------- */

/* The axis's absolute position in encoder counts (rad = counts * 2 pi / counts_per_rev),
 * read now. Main, < 5 us. */
int32_t hal_encoder_counts(unsigned axis);

/* The axis's motor current in sensor counts (A = counts * amps_per_count), saturated at
 * +-current_max_counts, the latest conversion (at most one PWM period old). Main, < 5 us. */
int16_t hal_current_counts(unsigned axis);

/* Whether the axis's limit switch (either end) is pressed now. Main, < 1 us. */
bool hal_limit_switch(unsigned axis);

/* Whether the emergency-stop input is active now. Main, < 1 us. */
bool hal_estop_pressed(void);

/* -- diagnostics ---------------------------------------------------------------------- */

/* Note what happened: a static text and one number. A port without a console ignores it;
 * must not block for long (the posix port writes a line to standard error). Main. */
void hal_log(const char *text, int32_t value);

#endif
