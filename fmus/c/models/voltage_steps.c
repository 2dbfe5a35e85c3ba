/*
 * voltage_steps.c - VoltageSteps: the thesis's voltage step tests (Sect. 3.3, Figs 3.7, 3.11,
 * 3.18), as controllers/excitation.py StepTest and fmus/excitation.py StepTestSlave: after
 * `delay`, `cycles` times +amplitude for on_time, 0 for off_time, then (alternate)
 * -amplitude for on_time and 0 for off_time. The output after a step ending at t is the
 * voltage held from t on.
 */
#include <math.h>

#include "model.h"
#include "model_config.h"

typedef struct {
    double amplitude, on_time, off_time, delay, period;
    int cycles, alternate;
    double time; /* of the last communication point */
} StepTest;

static int check_duration(const char *name, double value, char *err, size_t n)
{
    if (!(isfinite(value) && value >= 0.0))
        return model_error(err, n, "%s must be a finite number >= 0, got %.17g", name, value);
    return 0;
}

static int create(void *model, const Values *v, char *err, size_t n)
{
    StepTest *m = model;
    m->amplitude = v->r[VR_AMPLITUDE];
    m->on_time = v->r[VR_ON_TIME];
    m->off_time = v->r[VR_OFF_TIME];
    m->delay = v->r[VR_DELAY];
    m->cycles = v->i[VR_CYCLES];
    m->alternate = v->b[VR_ALTERNATE];
    if (check_duration("on_time", m->on_time, err, n) ||
        check_duration("off_time", m->off_time, err, n) ||
        check_duration("delay", m->delay, err, n))
        return 1;
    if (m->on_time <= 0.0)
        return model_error(err, n, "on_time must be positive, got %.17g", m->on_time);
    if (m->cycles < 1) return model_error(err, n, "cycles must be >= 1, got %d", m->cycles);
    if (!isfinite(m->amplitude))
        return model_error(err, n, "amplitude must be finite, got %.17g", m->amplitude);
    m->period = (m->alternate ? 2.0 : 1.0) * (m->on_time + m->off_time);
    m->time = v->start_time;
    return 0;
}

/* The voltage held from time t on (right-continuous: a step starts at its instant). */
static double voltage(const StepTest *m, double t)
{
    /* shifted by a nanosecond: a communication point t0 + n h that lands on an edge up to
     * rounding counts as after the edge, whichever way the rounding went */
    double s = t - m->delay + 1e-9;
    double phase, half, sign = 1.0;
    if (s < 0.0 || s >= (double)m->cycles * m->period) return 0.0;
    phase = fmod(s, m->period);
    half = m->on_time + m->off_time;
    if (m->alternate && phase >= half) {
        phase -= half;
        sign = -1.0;
    }
    return phase < m->on_time ? sign * m->amplitude : 0.0;
}

static int step(void *model, const Values *v, double t, double h, char *err, size_t n)
{
    StepTest *m = model;
    (void)v, (void)err, (void)n;
    m->time = t + h;
    return 0;
}

static void outputs(const void *model, Values *v)
{
    const StepTest *m = model;
    v->r[VR_VOLTAGE] = voltage(m, m->time);
}

const Model MODEL = {sizeof(StepTest), create, step, outputs, NULL};
