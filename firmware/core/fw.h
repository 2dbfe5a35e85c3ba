/* The core's entry points for a port (firmware/hal.h is the other direction). */
#ifndef GIMBAL_FW_H
#define GIMBAL_FW_H

#include <stdbool.h>
#include <stdint.h>

/* The firmware's version (HELLO_REPLY). */
#define FW_VERSION 1

/* UART receive interrupt: one received byte. ISR; stores it in the ring buffer only. */
void fw_rx_isr(uint8_t byte);

/* Control-tick timer interrupt. ISR; counts the tick only: the main loop runs it. */
void fw_tick_isr(void);

/* Whether the main loop has work (a byte or a tick waiting). Any context; hal_idle() asks
 * it with interrupts masked before it sleeps. */
bool fw_work_pending(void);

/* The firmware: hal_init(), boot, then the main loop for ever. */
void fw_main(void);

/* The main loop's parts, for a port that runs its own loop (posix): boot once, then call
 * fw_poll() whenever there may be work; it returns when nothing is waiting. */
void fw_boot(void);
void fw_poll(void);

/* Counters since boot (diagnostics; the posix port prints them when it stops). */
typedef struct {
    uint32_t frames_received;  /* valid frames */
    uint32_t bad_frames;       /* candidates dropped: COBS, short, CRC, long */
    uint32_t frames_sent;
    uint32_t retransmissions;  /* SETPOINT/SAMPLE repeats answered from the reply cache */
    uint32_t setpoints;        /* new SETPOINTs applied */
    uint32_t ticks;            /* control ticks run */
    uint32_t ticks_skipped;    /* ticks dropped because the main loop fell behind */
    uint32_t rx_overflows;     /* bytes lost: the receive ring was full */
} FwStats;

const FwStats *fw_stats(void);

#endif
