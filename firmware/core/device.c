/* The device state machine (device.h), from docs/protocol.md; hardware/device.py is the
 * Python device it must behave like (tests/firmware/test_firmware_device.py). */
#include "device.h"

#include <stdbool.h>
#include <stddef.h>

#include "hal.h"
#include "le.h"
#include "rate_filter.h"

#define TWO_PI 6.28318530717958647692
#define NO_GIMBAL 0xFF
#define MAX_FAULTS 8
/* a TELEMETRY frame on the wire is always this long or shorter (COBS adds one byte) */
#define TELEMETRY_WIRE (PROTO_HEADER_SIZE + PAYLOAD_TELEMETRY + PROTO_CRC_SIZE + 3)

typedef struct {
    int32_t counts;       /* the latest sample: encoder counts */
    int16_t current;      /* current counts */
    float rate;           /* rad/s, the rate filter's estimate at the last tick */
    float setpoint;       /* V, clamped, held by the drive while enabled */
    float applied;        /* V, what the drive outputs (soft limits, drive state) */
    float soft_lower, soft_upper;   /* rad */
    bool switch_seen;     /* limit switch pressed at the last tick */
    uint8_t over_ticks;   /* consecutive ticks with the current at full scale */
    RateFilter filter;
} Axis;

typedef struct {
    const HalBoard *board;
    float rad_per_count;
    uint32_t period_us, watchdog_us;
    float voltage_limit;
    bool configured, enabled, estop_seen;
    uint8_t faults[MAX_FAULTS];   /* latched faults, in the order they latched */
    uint8_t n_faults;
    uint8_t events_sent;          /* mod 256 */
    uint16_t seq;                 /* the next device seq */
    bool have_rx;
    uint16_t last_rx;             /* the seq of the last PC frame (EVENT's ack) */
    bool have_request;
    uint16_t last_request;        /* the seq of the last SETPOINT or SAMPLE */
    uint8_t cache[TELEMETRY_WIRE];   /* the TELEMETRY that answered it */
    uint8_t cache_length;
    uint32_t last_setpoint_us;
    uint32_t sample_us;           /* device time of the latest sample */
    Axis axes[HAL_AXES];
    FwStats stats;
} Device;

static Device dev;

FwStats *device_stats(void) { return &dev.stats; }

/* -- sending -------------------------------------------------------------------------- */

static size_t frame_out(uint8_t *wire, uint8_t type, uint16_t ack, const uint8_t *payload,
                        size_t length)
{
    size_t n = wire_encode(wire, type, dev.seq, ack, payload, length);
    dev.seq++;
    dev.stats.frames_sent++;
    return n;
}

static void send(uint8_t type, uint16_t ack, const uint8_t *payload, size_t length)
{
    uint8_t wire[WIRE_MAX_FRAME];
    hal_uart_write(wire, (uint32_t)frame_out(wire, type, ack, payload, length));
}

static void send_event(uint8_t code, uint8_t gimbal, float value, uint32_t t_us)
{
    uint8_t payload[PAYLOAD_EVENT];
    le_put32(payload, t_us);
    payload[4] = code;
    payload[5] = gimbal;
    le_put_f32(payload + 6, value);
    send(MSG_EVENT, dev.have_rx ? dev.last_rx : 0, payload, sizeof payload);
    dev.events_sent++;
    hal_log("EVENT", code);
}

static void send_error(const WireFrame *f, uint8_t code)
{
    uint8_t payload[PAYLOAD_ERROR] = {code, f->type};
    send(MSG_ERROR, f->seq, payload, sizeof payload);
    hal_log("ERROR for frame type", f->type);
}

/* -- status and faults ---------------------------------------------------------------- */

static bool latched(uint8_t fault)
{
    for (int i = 0; i < dev.n_faults; i++)
        if (dev.faults[i] == fault) return true;
    return false;
}

static uint16_t status(void)
{
    uint16_t s = 0;
    if (dev.configured) s |= STATUS_CONFIGURED;
    if (dev.enabled) s |= STATUS_ENABLED;
    if (dev.n_faults) s |= STATUS_FAULT;
    if (latched(FAULT_ESTOP)) s |= STATUS_ESTOP;
    if (latched(FAULT_WATCHDOG)) s |= STATUS_WATCHDOG;
    if (dev.axes[0].switch_seen) s |= STATUS_LIMIT_INNER;
    if (dev.axes[1].switch_seen) s |= STATUS_LIMIT_OUTER;
    if (latched(FAULT_OVERCURRENT)) s |= STATUS_OVERCURRENT;
    return s;
}

static void send_ack(const WireFrame *f, uint8_t result)
{
    uint8_t payload[PAYLOAD_ACK];
    payload[0] = f->type;
    payload[1] = result;
    le_put16(payload + 2, status());
    send(MSG_ACK, f->seq, payload, sizeof payload);
}

/* -- the drives ----------------------------------------------------------------------- */

static float position_of(const Axis *a)
{
    return (float)a->counts * dev.rad_per_count;
}

/* The drive output of an axis: its set-point through the drive state and the soft limits
 * (0 V when the gimbal is beyond a soft limit and the voltage drives it further out). */
static float gated(const Axis *a)
{
    if (!dev.enabled) return 0.0f;
    float position = position_of(a), v = a->setpoint;
    if ((position > a->soft_upper && v > 0.0f) || (position < a->soft_lower && v < 0.0f))
        return 0.0f;
    return v;
}

static void drives_apply(void)
{
    for (unsigned i = 0; i < HAL_AXES; i++) {
        Axis *a = &dev.axes[i];
        a->applied = gated(a);
        hal_drive_set(i, a->applied);
    }
    hal_drive_enable(dev.enabled);
}

static void drives_off(void)
{
    dev.enabled = false;
    for (int i = 0; i < HAL_AXES; i++) dev.axes[i].setpoint = 0.0f;
    drives_apply();
}

static void latch(uint8_t fault)
{
    if (!latched(fault) && dev.n_faults < MAX_FAULTS) dev.faults[dev.n_faults++] = fault;
    drives_off();
    hal_log("fault latched, drives off", fault);
}

static bool current_saturated(const Axis *a)
{
    int16_t c = a->current, full = dev.board->current_max_counts;
    return c >= full || c <= -full;
}

static bool cause_gone(uint8_t fault)
{
    switch (fault) {
    case FAULT_LIMIT_SWITCH:
        for (unsigned i = 0; i < HAL_AXES; i++)
            if (hal_limit_switch(i)) return false;
        return true;
    case FAULT_OVERCURRENT:
        for (unsigned i = 0; i < HAL_AXES; i++)
            if (current_saturated(&dev.axes[i])) return false;
        return true;
    case FAULT_ESTOP:
        return !hal_estop_pressed();
    default:
        return true;
    }
}

/* -- sampling and the control tick ----------------------------------------------------- */

static void read_sensors(uint32_t now_us)
{
    for (unsigned i = 0; i < HAL_AXES; i++) {
        dev.axes[i].counts = hal_encoder_counts(i);
        dev.axes[i].current = hal_current_counts(i);
    }
    dev.sample_us = now_us;
}

static void check_protections(uint32_t now_us)
{
    for (unsigned i = 0; i < HAL_AXES; i++) {
        Axis *a = &dev.axes[i];
        bool pressed = hal_limit_switch(i);
        if (pressed && !a->switch_seen) {
            send_event(EVENT_LIMIT_SWITCH, (uint8_t)i, position_of(a), now_us);
            latch(FAULT_LIMIT_SWITCH);
        }
        a->switch_seen = pressed;
        a->over_ticks = current_saturated(a) ? (uint8_t)(a->over_ticks + 1) : 0;
        if (a->over_ticks == DEV_OVERCURRENT_SAMPLES) {
            send_event(EVENT_OVERCURRENT, (uint8_t)i,
                       (float)a->current * dev.board->amps_per_count, now_us);
            latch(FAULT_OVERCURRENT);
        }
    }
    bool estop = hal_estop_pressed();
    if (estop && !dev.estop_seen) {
        send_event(EVENT_ESTOP, NO_GIMBAL, 0.0f, now_us);
        latch(FAULT_ESTOP);
    }
    dev.estop_seen = estop;
}

static void check_watchdog(uint32_t now_us)
{
    if (!dev.enabled || dev.watchdog_us == 0) return;
    if (now_us - dev.last_setpoint_us < dev.watchdog_us) return;
    hal_log("watchdog: no set-point for (us)", (int32_t)(now_us - dev.last_setpoint_us));
    send_event(EVENT_WATCHDOG, NO_GIMBAL, 0.0f, now_us);
    latch(FAULT_WATCHDOG);
}

void device_tick(uint32_t now_us)
{
    dev.stats.ticks++;
    read_sensors(now_us);
    for (int i = 0; i < HAL_AXES; i++) {
        Axis *a = &dev.axes[i];
        a->rate = rate_filter_update(&a->filter, position_of(a));
    }
    check_protections(now_us);
    check_watchdog(now_us);
    drives_apply();
}

/* -- requests ------------------------------------------------------------------------- */

static bool configuration_ok(const uint8_t *p)
{
    uint32_t period = le_get32(p);
    float limit = le_get_f32(p + 8);
    if (period < DEV_MIN_PERIOD_US) return false;
    if (!f32_finite(limit) || !(limit >= 0.0f && limit <= DEV_MAX_VOLTAGE_LIMIT)) return false;
    for (int i = 0; i < HAL_AXES; i++) {
        float lower = le_get_f32(p + 12 + 8 * i), upper = le_get_f32(p + 16 + 8 * i);
        if (!f32_finite(lower) || !f32_finite(upper) || !(lower < upper)) return false;
    }
    return true;
}

static void set_period(uint32_t period_us)
{
    if (period_us == dev.period_us) return;
    dev.period_us = period_us;
    for (int i = 0; i < HAL_AXES; i++)
        rate_filter_set_period(&dev.axes[i].filter, (float)period_us * 1e-6f);
    hal_tick_start(period_us);
}

static void on_hello(const WireFrame *f)
{
    uint16_t version = le_get16(f->payload);
    if (version != PROTO_VERSION) {
        send_error(f, ERR_VERSION);
        return;
    }
    dev.have_request = false;   /* the PC may restart at any seq */
    dev.cache_length = 0;
    uint8_t payload[PAYLOAD_HELLO_REPLY];
    le_put16(payload, PROTO_VERSION);
    for (int i = 0; i < 4; i++) payload[2 + i] = f->payload[2 + i];  /* the nonce */
    le_put16(payload + 6, FW_VERSION);
    le_put32(payload + 8, dev.board->counts_per_rev);
    le_put_f32(payload + 12, dev.board->amps_per_count);
    le_put32(payload + 16, dev.board->device_id);
    send(MSG_HELLO_REPLY, f->seq, payload, sizeof payload);
    hal_log("HELLO version", version);
}

static void on_configure(const WireFrame *f)
{
    if (dev.enabled || !configuration_ok(f->payload)) {
        hal_log("CONFIGURE refused", dev.enabled);
        send_ack(f, ERR_BAD_VALUE);
        return;
    }
    const uint8_t *p = f->payload;
    set_period(le_get32(p));
    dev.watchdog_us = le_get32(p + 4);
    dev.voltage_limit = le_get_f32(p + 8);
    for (int i = 0; i < HAL_AXES; i++) {
        dev.axes[i].soft_lower = le_get_f32(p + 12 + 8 * i);
        dev.axes[i].soft_upper = le_get_f32(p + 16 + 8 * i);
    }
    dev.configured = true;
    hal_log("CONFIGURE period (us)", (int32_t)dev.period_us);
    send_ack(f, ERR_OK);
}

static void on_enable(const WireFrame *f, uint32_t now_us)
{
    uint8_t result = ERR_OK;
    if (!dev.configured) {
        result = ERR_NOT_CONFIGURED;
    } else if (dev.n_faults) {
        result = ERR_FAULT_LATCHED;
    } else {
        dev.enabled = true;
        for (int i = 0; i < HAL_AXES; i++) dev.axes[i].setpoint = 0.0f;
        dev.last_setpoint_us = now_us;
        drives_apply();
    }
    hal_log("ENABLE", result);
    send_ack(f, result);
}

static void on_clear_fault(const WireFrame *f, uint32_t now_us)
{
    uint8_t kept = 0, cleared = 0;
    for (int i = 0; i < dev.n_faults; i++) {
        if (cause_gone(dev.faults[i])) cleared++;
        else dev.faults[kept++] = dev.faults[i];
    }
    dev.n_faults = kept;
    if (cleared) send_event(EVENT_FAULT_CLEARED, NO_GIMBAL, 0.0f, now_us);
    hal_log("CLEAR_FAULT: still latched", kept);
    send_ack(f, kept ? ERR_FAULT_LATCHED : ERR_OK);
}

static float clamp_setpoint(uint64_t bits, unsigned axis)
{
    if (!f64_bits_finite(bits)) return 0.0f;   /* fail safe */
    float v = (float)f64_from_bits(bits);
    float limit = dev.voltage_limit < dev.board->drive_limit[axis] ?
                  dev.voltage_limit : dev.board->drive_limit[axis];
    return v > limit ? limit : v < -limit ? -limit : v;
}

static void send_telemetry(const WireFrame *f)
{
    uint8_t payload[PAYLOAD_TELEMETRY];
    le_put32(payload, dev.sample_us);
    le_put16(payload + 4, status());
    payload[6] = dev.n_faults ? dev.faults[0] : FAULT_NONE;
    payload[7] = dev.events_sent;
    for (int i = 0; i < HAL_AXES; i++) {
        const Axis *a = &dev.axes[i];
        uint8_t *g = payload + 8 + 14 * i;
        le_put32(g, (uint32_t)a->counts);
        le_put_f32(g + 4, a->rate);
        le_put16(g + 8, (uint16_t)a->current);
        le_put_f32(g + 10, a->applied);
    }
    dev.cache_length = (uint8_t)frame_out(dev.cache, MSG_TELEMETRY, f->seq, payload,
                                          sizeof payload);
    hal_uart_write(dev.cache, dev.cache_length);
}

/* A SETPOINT or SAMPLE with the seq of the one before: resend its TELEMETRY unchanged. */
static bool answered_from_cache(const WireFrame *f, bool feeds_watchdog, uint32_t now_us)
{
    if (!dev.have_request || f->seq != dev.last_request) return false;
    dev.stats.retransmissions++;
    if (feeds_watchdog) dev.last_setpoint_us = now_us;
    if (dev.cache_length) hal_uart_write(dev.cache, dev.cache_length);
    hal_log("retransmission answered from the cache, seq", f->seq);
    return true;
}

static void on_setpoint(const WireFrame *f, uint32_t now_us)
{
    if (answered_from_cache(f, true, now_us)) return;
    dev.have_request = true;
    dev.last_request = f->seq;
    dev.stats.setpoints++;
    dev.last_setpoint_us = now_us;
    read_sensors(now_us);   /* the sample is taken at arrival, before the new voltages */
    for (unsigned i = 0; i < HAL_AXES; i++)
        dev.axes[i].setpoint = dev.enabled ? clamp_setpoint(le_get64(f->payload + 8 * i), i)
                                           : 0.0f;
    drives_apply();
    send_telemetry(f);
}

static void on_sample(const WireFrame *f, uint32_t now_us)
{
    if (answered_from_cache(f, false, now_us)) return;
    dev.have_request = true;
    dev.last_request = f->seq;
    read_sensors(now_us);
    drives_apply();   /* the soft-limit gate on the fresh position */
    send_telemetry(f);
}

static int expected_length(uint8_t type)
{
    switch (type) {
    case MSG_HELLO: return PAYLOAD_HELLO;
    case MSG_CONFIGURE: return PAYLOAD_CONFIGURE;
    case MSG_ENABLE: return PAYLOAD_ENABLE;
    case MSG_DISABLE: return PAYLOAD_DISABLE;
    case MSG_ESTOP: return PAYLOAD_ESTOP;
    case MSG_CLEAR_FAULT: return PAYLOAD_CLEAR_FAULT;
    case MSG_SETPOINT: return PAYLOAD_SETPOINT;
    case MSG_SAMPLE: return PAYLOAD_SAMPLE;
    default: return -1;   /* not a frame the PC sends */
    }
}

void device_frame(const WireFrame *f, uint32_t now_us)
{
    dev.stats.frames_received++;
    dev.have_rx = true;
    dev.last_rx = f->seq;
    int expected = expected_length(f->type);
    if (expected < 0) {
        send_error(f, ERR_UNKNOWN_TYPE);
        return;
    }
    if (f->length != expected) {
        send_error(f, ERR_BAD_LENGTH);
        return;
    }
    switch (f->type) {
    case MSG_HELLO: on_hello(f); break;
    case MSG_CONFIGURE: on_configure(f); break;
    case MSG_ENABLE: on_enable(f, now_us); break;
    case MSG_DISABLE:
        drives_off();
        hal_log("DISABLE", 0);
        send_ack(f, ERR_OK);
        break;
    case MSG_ESTOP:
        send_event(EVENT_ESTOP, NO_GIMBAL, 0.0f, now_us);
        latch(FAULT_ESTOP);
        send_ack(f, ERR_OK);
        break;
    case MSG_CLEAR_FAULT: on_clear_fault(f, now_us); break;
    case MSG_SETPOINT: on_setpoint(f, now_us); break;
    default: on_sample(f, now_us); break;
    }
}

void device_bad_frame(int reason, uint32_t now_us)
{
    (void)now_us;
    dev.stats.bad_frames++;
    hal_log("bad frame dropped, reason", reason);
}

/* -- boot ----------------------------------------------------------------------------- */

void device_boot(uint32_t now_us)
{
    /* every field, one by one: no memset in a freestanding core */
    dev.board = hal_board();
    dev.rad_per_count = (float)(TWO_PI / (double)dev.board->counts_per_rev);
    dev.period_us = DEV_DEFAULT_PERIOD_US;
    dev.watchdog_us = DEV_DEFAULT_WATCHDOG_US;
    dev.voltage_limit = DEV_MAX_VOLTAGE_LIMIT;
    dev.configured = dev.enabled = dev.estop_seen = false;
    dev.n_faults = 0;
    dev.events_sent = 0;
    dev.seq = 0;
    dev.have_rx = dev.have_request = false;
    dev.cache_length = 0;
    dev.last_setpoint_us = now_us;
    FwStats zero = {0};
    dev.stats = zero;
    read_sensors(now_us);
    for (int i = 0; i < HAL_AXES; i++) {
        Axis *a = &dev.axes[i];
        a->setpoint = a->applied = a->rate = 0.0f;
        a->soft_lower = -1e30f;
        a->soft_upper = 1e30f;
        a->switch_seen = false;
        a->over_ticks = 0;
        rate_filter_init(&a->filter, dev.board->rate_alpha, dev.board->rate_beta,
                         (float)dev.period_us * 1e-6f, position_of(a));
    }
    drives_off();
    hal_log("boot: firmware version", FW_VERSION);
    send_event(EVENT_RESET, NO_GIMBAL, 0.0f, now_us);
    check_protections(now_us);
    hal_tick_start(dev.period_us);
}
