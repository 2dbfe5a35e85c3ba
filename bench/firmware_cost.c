/* The core's cost in instructions on a Cortex-M3 (bench/firmware.py): the core on the empty
 * HAL of firmware/ports/core-m3, run by QEMU's mps2-an385 with -icount shift=0, where one
 * instruction is one nanosecond of the emulated clock, so that the device time (SysTick)
 * counts instructions. Each figure is the mean over many repetitions: a control tick, a
 * SETPOINT handled from its first byte to its TELEMETRY encoded (the bytes fed through the
 * receive interrupt's entry point), a SAMPLE likewise, one received byte. The results go to
 * UART0 as "name instructions" lines. */
#include <stdint.h>

#include "cm.h"
#include "device.h"
#include "fw.h"
#include "hal.h"
#include "le.h"
#include "wire.h"

#define UART0 0x40004000u
#define REPEAT 2000u

static void put(const char *s)
{
    for (; *s; s++) {
        while (REG32(UART0 + 4u) & 1u) {}
        REG32(UART0) = (uint8_t)*s;
    }
}

static void put_line(const char *name, uint32_t value)
{
    char digits[12];
    int i = 11;
    digits[i] = 0;
    do {
        digits[--i] = (char)('0' + value % 10u);
        value /= 10u;
    } while (value);
    put(name);
    put(" ");
    put(digits + i);
    put("\n");
}

/* ns since boot = instructions under -icount shift=0 (the device time is in us) */
static uint32_t now_ns(void) { return hal_time_us() * 1000u; }

static uint16_t seq = 1;

static void feed(uint8_t type, const uint8_t *payload, uint32_t length)
{
    uint8_t wire[WIRE_MAX_FRAME];
    uint32_t n = (uint32_t)wire_encode(wire, type, seq++, 0, payload, length);
    for (uint32_t i = 0; i < n; i++) fw_rx_isr(wire[i]);
}

static uint32_t per_request(uint8_t type, const uint8_t *payload, uint32_t length)
{
    uint32_t spent = 0;
    uint8_t wire[WIRE_MAX_FRAME];
    for (uint32_t k = 0; k < REPEAT; k++) {
        uint32_t n = (uint32_t)wire_encode(wire, type, seq++, 0, payload, length);
        uint32_t t0 = now_ns();
        for (uint32_t i = 0; i < n; i++) fw_rx_isr(wire[i]);
        fw_poll();
        spent += now_ns() - t0;
    }
    return spent / REPEAT;
}

int main(void)
{
    REG32(UART0 + 0x10u) = 16u;
    REG32(UART0 + 0x08u) = 1u;          /* TX on */
    fw_boot();
    uint8_t hello[6] = {1, 0, 1, 2, 3, 4};
    uint8_t config[28];
    le_put32(config, 10000u);
    le_put32(config + 4, 0u);
    le_put_f32(config + 8, 24.0f);
    for (int i = 0; i < 4; i++) le_put_f32(config + 12 + 4 * i, i % 2 ? 100.0f : -100.0f);
    feed(0x01, hello, sizeof hello);
    feed(0x02, config, sizeof config);
    feed(0x03, 0, 0);
    fw_poll();

    uint32_t t0 = now_ns();
    for (uint32_t k = 0; k < REPEAT; k++) device_tick(hal_time_us());
    put_line("tick", (now_ns() - t0) / REPEAT);

    uint8_t setpoint[16] = {0, 0, 0, 0, 0, 0, 0xe0, 0x3f, 0, 0, 0, 0, 0, 0, 0xd0, 0xbf};
    put_line("setpoint", per_request(0x10, setpoint, sizeof setpoint));
    put_line("sample", per_request(0x11, 0, 0));

    t0 = now_ns();
    for (uint32_t k = 0; k < 256u; k++) fw_rx_isr(0);   /* delimiters: nothing to decode */
    put_line("byte", (now_ns() - t0) / 256u);
    fw_poll();
    put("done\n");
    for (;;) {}
}
