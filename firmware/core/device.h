/* The device state machine of docs/protocol.md ("Device behaviour"): the handshake,
 * CONFIGURE, ENABLE, DISABLE, the ESTOP latch, CLEAR_FAULT, the watchdog, retransmissions
 * answered from a reply cache, the soft limits, over-current and the limit switches, and
 * the fixed-period control tick. Main-loop context only. */
#ifndef GIMBAL_DEVICE_H
#define GIMBAL_DEVICE_H

#include <stdint.h>

#include "fw.h"
#include "wire.h"

/* Power-on: defaults, drives off, EVENT RESET, the first sample. */
void device_boot(uint32_t now_us);

/* A valid frame from the PC, received at now_us. */
void device_frame(const WireFrame *frame, uint32_t now_us);

/* A candidate dropped by the wire layer (reason: WIRE_ERR_*). */
void device_bad_frame(int reason, uint32_t now_us);

/* One control tick at now_us: sample, rate filter, protections, watchdog, drive outputs. */
void device_tick(uint32_t now_us);

/* The counters (fw_stats). */
FwStats *device_stats(void);

#endif
