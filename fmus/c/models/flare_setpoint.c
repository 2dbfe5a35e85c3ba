/*
 * flare_setpoint.c - FlareSetpoint: the set points of both gimbals from the thesis
 * polynomials (2.9) (inner) and (2.10) (outer), as models/flare.py FlareSetpoint and
 * fmus/setpoint.py SetpointSlave: each polynomial evaluated at min(max(t, 0), duration) and
 * clipped to its gimbal's travel (the soft limit inside the ends it runs into,
 * flare.toml [setpoint] travel_margin); the rates and accelerations are the exact first and second
 * derivatives, 0 where the set point holds. Outputs after a step ending at t are the set
 * points at t and their rates and accelerations at t + lead (the preview).
 *
 * The coefficients (flare.toml [polynomials]) and where each set point may stand (the
 * travels of inner.toml and outer.toml with the soft limit, models.flare.FlareSetpoint) are
 * generated into model_config.h. The physical flare (physical = true: the
 * flare (2.1)-(2.6) simulated and fitted, scipy in the pythonfmu FMU) is not in the C FMU:
 * it refuses it at initialisation.
 */
#include <math.h>

#include "model.h"
#include "model_config.h"

#define INNER_N FLARE_POLYNOMIALS_INNER_N
#define OUTER_N FLARE_POLYNOMIALS_OUTER_N

typedef struct {
    double duration, lead;
    double final_inner, final_outer; /* the set points held from duration on */
    double inner_rate[INNER_N], outer_rate[OUTER_N]; /* derivatives, highest power first */
    double inner_acceleration[INNER_N], outer_acceleration[OUTER_N]; /* second ones */
    double time; /* of the last communication point */
} Setpoint;

static double horner(const double *c, int n, double x)
{
    double result = 0.0;
    for (int k = 0; k < n; k++) result = result * x + c[k];
    return result;
}

static double clip(double value, double lower, double upper)
{
    return value < lower ? lower : value > upper ? upper : value;
}

/* the derivative of a polynomial (highest power first); n - 1 coefficients, or one 0 */
static int derivative(const double *c, int n, double *out)
{
    if (n == 1) {
        out[0] = 0.0;
        return 1;
    }
    for (int k = 0; k < n - 1; k++) out[k] = c[k] * (double)(n - 1 - k);
    return n - 1;
}

static int n_rate(int n) { return n > 1 ? n - 1 : 1; }

/* (2.9), (2.10) clipped to the travels */
static void clipped(double t, double *inner, double *outer)
{
    *inner = clip(horner(FLARE_POLYNOMIALS_INNER, INNER_N, t), INNER_RANGE_LOWER,
                  INNER_RANGE_UPPER);
    *outer = clip(horner(FLARE_POLYNOMIALS_OUTER, OUTER_N, t), OUTER_RANGE_LOWER,
                  OUTER_RANGE_UPPER);
}

static int create(void *model, const Values *v, char *err, size_t n)
{
    Setpoint *m = model;
    if (v->b[VR_PHYSICAL])
        return model_error(err, n, "physical = true (the flare (2.1)-(2.6) simulated for the "
                           "ejection parameters) is not supported by the C FMU, which has the "
                           "thesis polynomials (2.9)/(2.10) only: use the pythonfmu "
                           "FlareSetpoint (docs/fmu_hosts.md)");
    m->duration = v->r[VR_DURATION];
    if (!(0.0 < m->duration && m->duration < INFINITY))
        return model_error(err, n, "duration must be finite and > 0 s, got %.17g",
                           m->duration);
    m->lead = v->r[VR_LEAD];
    if (!(0.0 <= m->lead && m->lead < INFINITY))
        return model_error(err, n, "lead must be a finite number of seconds >= 0, got %.17g",
                           m->lead);
    clipped(m->duration, &m->final_inner, &m->final_outer);
    derivative(FLARE_POLYNOMIALS_INNER, INNER_N, m->inner_rate);
    derivative(FLARE_POLYNOMIALS_OUTER, OUTER_N, m->outer_rate);
    derivative(m->inner_rate, n_rate(INNER_N), m->inner_acceleration);
    derivative(m->outer_rate, n_rate(OUTER_N), m->outer_acceleration);
    m->time = v->start_time;
    return 0;
}

/* the rate of a clipped polynomial set point at t: 0 where it is held at an end of the
 * travel (beyond it, or on it and moving out) */
static double rate_within(const double *c, int n, const double *d, double lower,
                          double upper, double t)
{
    double value = horner(c, n, t), rate = horner(d, n_rate(n), t);
    if (value > upper || value < lower || (value == upper && rate > 0.0) ||
        (value == lower && rate < 0.0))
        return 0.0;
    return rate;
}

static int step(void *model, const Values *v, double t, double h, char *err, size_t n)
{
    Setpoint *m = model;
    (void)v, (void)err, (void)n;
    m->time = t + h;
    return 0;
}

static void outputs(const void *model, Values *v)
{
    const Setpoint *m = model;
    double t = m->time, ahead = m->time + m->lead, inner, outer;
    if (t >= m->duration) {
        inner = m->final_inner;
        outer = m->final_outer;
    } else {
        clipped(t > 0.0 ? t : 0.0, &inner, &outer);
    }
    v->r[VR_INNER] = inner;
    v->r[VR_OUTER] = outer;
    v->r[VR_INNER_RATE] = v->r[VR_OUTER_RATE] = 0.0;
    v->r[VR_INNER_ACCELERATION] = v->r[VR_OUTER_ACCELERATION] = 0.0;
    if (0.0 <= ahead && ahead < m->duration) {
        v->r[VR_INNER_RATE] = rate_within(FLARE_POLYNOMIALS_INNER, INNER_N, m->inner_rate,
                                          INNER_RANGE_LOWER, INNER_RANGE_UPPER, ahead);
        v->r[VR_OUTER_RATE] = rate_within(FLARE_POLYNOMIALS_OUTER, OUTER_N, m->outer_rate,
                                          OUTER_RANGE_LOWER, OUTER_RANGE_UPPER, ahead);
        /* the second derivative where the set point moves (models/flare.py acceleration) */
        if (v->r[VR_INNER_RATE] != 0.0)
            v->r[VR_INNER_ACCELERATION] =
                horner(m->inner_acceleration, n_rate(n_rate(INNER_N)), ahead);
        if (v->r[VR_OUTER_RATE] != 0.0)
            v->r[VR_OUTER_ACCELERATION] =
                horner(m->outer_acceleration, n_rate(n_rate(OUTER_N)), ahead);
    }
}

const Model MODEL = {sizeof(Setpoint), create, step, outputs, NULL};
