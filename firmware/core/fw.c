/* The main loop: drain the receive ring through the wire layer into the device, run the
 * control ticks the timer interrupt counted, refresh the hardware watchdog, sleep. */
#include "fw.h"

#include "device.h"
#include "hal.h"
#include "ring.h"
#include "wire.h"

/* ticks the main loop may owe before it drops the backlog instead of running it */
#define MAX_TICK_BACKLOG 4u

static Ring rx;
static WireDecoder decoder;
static volatile uint32_t ticks_requested;   /* written by the tick ISR only */
static uint32_t ticks_run;

void fw_rx_isr(uint8_t byte) { ring_push(&rx, byte); }

void fw_tick_isr(void) { ticks_requested = ticks_requested + 1; }

bool fw_work_pending(void)
{
    return !ring_empty(&rx) || ticks_requested != ticks_run;
}

const FwStats *fw_stats(void)
{
    FwStats *s = device_stats();
    s->rx_overflows = rx.overflows;
    return s;
}

void fw_boot(void)
{
    ring_init(&rx);
    wire_decoder_init(&decoder);
    ticks_requested = ticks_run = 0;
    hal_init();
    device_boot(hal_time_us());
}

void fw_poll(void)
{
    uint8_t byte;
    WireFrame frame;
    while (ring_pop(&rx, &byte)) {
        int result = wire_feed(&decoder, byte, &frame);
        if (result == WIRE_FRAME) device_frame(&frame, hal_time_us());
        else if (result != WIRE_NOTHING) device_bad_frame(result, hal_time_us());
    }
    uint32_t owed = ticks_requested - ticks_run;
    if (owed > MAX_TICK_BACKLOG) {
        device_stats()->ticks_skipped += owed - 1;
        ticks_run += owed - 1;
        owed = 1;
    }
    if (owed) {
        ticks_run++;
        device_tick(hal_time_us());
    }
    hal_watchdog_kick();
}

void fw_main(void)
{
    fw_boot();
    for (;;) {
        fw_poll();
        if (!fw_work_pending()) hal_idle();
    }
}
