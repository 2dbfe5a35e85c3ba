/*
 * controller.c - the six controller FMUs (Ch. 4), as controllers/laws.py and
 * fmus/controller.py ControllerSlave: one sample per communication step (T = 10 ms),
 * computed in doStep from the inputs at the step's start and held over the step; before
 * the first step (initialisation) the output is the first sample's command for the inputs
 * set so far (controllers.Controller.first_output), which a host that propagates values in
 * initialisation applies from the start; with delayed_host (a Jacobi host, which applies
 * each output a step late) the first doStep takes that sample as the first and computes the
 * second.
 *
 *   linear           (4.2) inner P, (4.5)-(4.7) outer lead-lag: u = C(s) theta_e
 *   gain_scheduling  (4.10)/(4.14): c = C_PD theta_e, u = c g_inv(c), g_inv (4.8)-(4.9)
 *                    inner, (4.12)-(4.13) outer
 *   final            (4.16)-(4.20) inner, (4.21)-(4.25) outer: c = C_FF theta_sp +
 *                    C_PD theta_e, u = c (inner) or c r_inv(c) (outer), plus the extension
 *                    (controllers.laws.Extension, an addition to the thesis): integral
 *                    action and feed-forward of the set point's rate, acceleration (with
 *                    the rate's steps as pulses of one sample) and friction, the dead
 *                    zone's inverse while the set point rests (uD), through the
 *                    inverse of the input filter (tF)
 *
 * with C_PD = kP + kD s / (s/kN + 1) (4.10a), C_FF = kFF s / (s + 2 pi f_c) (4.16a), the
 * output clamped to the drive's +-voltage limit (Sect. 2.2). The continuous forms are
 * discretised here by Tustin from the gains (tunable parameters), as
 * controllers/discrete.py does with scipy, and run in transposed direct form II.
 *
 * Gains: the thesis table the `tuning` parameter names (generated into model_config.h from
 * controllers/data/<axis>.toml), overridden by every gain parameter the host set; a gain set
 * during the run rebuilds the law from all the gain parameters from the next sample on,
 * keeping the filter states. `tuning_file` (a TOML tuning file) is not read by the C FMU:
 * a non-empty one fails initialisation (docs/fmu_hosts.md).
 *
 * model_config.h defines CONTROLLER_AXIS_OUTER (0 or 1), CONTROLLER_STRATEGY (one of the
 * STRATEGY_ values), the gain table and the parameter file's constants (CTRL_...).
 */
#include <math.h>
#include <string.h>

#include "model.h"
#include "model_config.h"

#define MAX_COEFFICIENTS 4 /* b and a of a filter of order up to 3 */

typedef struct {
    int n; /* coefficients in b and a; n - 1 states */
    double b[MAX_COEFFICIENTS], a[MAX_COEFFICIENTS], z[MAX_COEFFICIENTS - 1];
} Filter;

typedef struct {
    double gains[CONTROLLER_N_GAINS]; /* in use, in the order of CONTROLLER_GAIN_VRS */
    Filter main;                      /* linear: C(s); otherwise C_PD */
    Filter ff;                        /* final: C_FF */
    double last_output, integral, previous_rate, previous_acceleration, previous_feed_forward;
    /* final: the stale-measurement guard (controllers.laws.FinalController.update) */
    double previous_setpoint, previous_measured, fresh_error;
    int repeats, holding;
    int sensor_moved; /* the reading changed since the reset: the guard is armed */
    int started; /* the first sample reset the filters */
    int retune;  /* a gain was set during the run */
} Controller;

/* -- polynomials in s, highest power first ---------------------------------------------- */

typedef struct {
    int n;
    double c[MAX_COEFFICIENTS];
} Poly;

static Poly poly_mul(const Poly *p, const Poly *q)
{
    Poly out = {p->n + q->n - 1, {0.0}};
    for (int i = 0; i < p->n; i++)
        for (int j = 0; j < q->n; j++) out.c[i + j] += p->c[i] * q->c[j];
    return out;
}

/* Tustin of a first-order num(s)/den(s) (the PD (4.10a) and the feed-forward (4.16a)) by
 * scipy's route, operation for operation, so that the coefficients are scipy's to the bit:
 * the normalised transfer function, its state space (tf2ss), the generalised bilinear
 * transform with alpha = 1/2 (cont2discrete) and back (ss2tf). */
static void tustin_first_order(const Poly *num, const Poly *den, double T, Filter *f)
{
    const double d0 = den->c[0];
    double n0 = num->n == 2 ? num->c[0] / d0 : 0.0, n1 = num->c[num->n - 1] / d0;
    const double d1 = den->c[1] / d0;
    if (fabs(n0) <= 1e-14) n0 = 0.0; /* scipy's normalize drops a leading zero */
    const double A = -d1, B = 1.0, C = n1 - n0 * d1, D = n0;
    const double ima = 1.0 - (0.5 * T) * A;
    const double ad = (1.0 + (0.5 * T) * A) / ima, bd = (T * B) / ima, cd = C / ima;
    const double dd = D + 0.5 * (C * bd);
    f->n = 2;
    f->b[0] = 1.0 + (dd - 1.0);
    f->b[1] = -(ad - bd * cd) + (dd - 1.0) * (-ad);
    f->a[0] = 1.0;
    f->a[1] = -ad;
}

/* Tustin (bilinear) discretisation of num(s)/den(s) at period T (controllers/discrete.py
 * tustin): s = (2/T) (1 - z^-1)/(1 + z^-1), b and a normalised to a[0] = 1, one length.
 * A static gain stays a static gain. */
static void tustin(const Poly *num, const Poly *den, double T, Filter *f)
{
    int order, n;
    double num_s[MAX_COEFFICIENTS] = {0.0}, den_s[MAX_COEFFICIENTS] = {0.0}; /* by power */
    double k = 2.0 / T, a0;
    if (num->n == 1 && den->n == 1) {
        f->n = 1;
        f->b[0] = num->c[0] / den->c[0];
        f->a[0] = 1.0;
        return;
    }
    n = num->n > den->n ? num->n : den->n;
    if (n == 2 && den->n == 2) {
        tustin_first_order(num, den, T, f);
        return;
    }
    order = n - 1;
    for (int i = 0; i < num->n; i++) num_s[num->n - 1 - i] = num->c[i];
    for (int i = 0; i < den->n; i++) den_s[den->n - 1 - i] = den->c[i];
    f->n = n;
    for (int i = 0; i < n; i++) f->b[i] = f->a[i] = 0.0;
    /* sum over powers p of coefficient_p k^p (1 - w)^p (1 + w)^(order - p), w = z^-1 */
    for (int p = 0; p <= order; p++) {
        Poly term = {1, {1.0}};
        const Poly minus = {2, {1.0, -1.0}}, plus = {2, {1.0, 1.0}}; /* in powers of w */
        double kp = pow(k, p);
        for (int j = 0; j < p; j++) term = poly_mul(&term, &minus);
        for (int j = p; j < order; j++) term = poly_mul(&term, &plus);
        for (int i = 0; i < n; i++) {
            f->b[i] += num_s[p] * kp * term.c[i];
            f->a[i] += den_s[p] * kp * term.c[i];
        }
    }
    a0 = f->a[0];
    for (int i = 0; i < n; i++) {
        f->b[i] /= a0;
        f->a[i] /= a0;
    }
}

/* Steady state for a constant input x0 (controllers/discrete.py DiscreteFilter.reset,
 * scipy.signal.lfilter_zi): z solves (I - A^T) z = b[1:] - a[1:] b[0], A the companion
 * matrix of a, times x0. Gaussian elimination with partial pivoting. */
static void filter_reset(Filter *f, double x0)
{
    int m = f->n - 1;
    double M[MAX_COEFFICIENTS - 1][MAX_COEFFICIENTS - 1], B[MAX_COEFFICIENTS - 1];
    double sum_a = 0.0;
    if (m == 0) return;
    for (int i = 0; i < f->n; i++) sum_a += f->a[i];
    if (!(fabs(sum_a) > 1e-12)) {
        for (int i = 0; i < m; i++) f->z[i] = 0.0;
        return;
    }
    for (int i = 0; i < m; i++) {
        for (int j = 0; j < m; j++) M[i][j] = (i == j ? 1.0 : 0.0);
        M[i][0] -= -f->a[i + 1]; /* companion(a).T: first column -a[1:] */
        if (i + 1 < m) M[i][i + 1] -= 1.0; /* and the superdiagonal ones */
        B[i] = f->b[i + 1] - f->a[i + 1] * f->b[0];
    }
    for (int col = 0; col < m; col++) {
        int pivot = col;
        for (int i = col + 1; i < m; i++)
            if (fabs(M[i][col]) > fabs(M[pivot][col])) pivot = i;
        if (pivot != col) {
            for (int j = 0; j < m; j++) {
                double t = M[col][j];
                M[col][j] = M[pivot][j];
                M[pivot][j] = t;
            }
            double t = B[col];
            B[col] = B[pivot];
            B[pivot] = t;
        }
        for (int i = col + 1; i < m; i++) {
            double l = M[i][col] / M[col][col];
            for (int j = col; j < m; j++) M[i][j] -= l * M[col][j];
            B[i] -= l * B[col];
        }
    }
    for (int i = m - 1; i >= 0; i--) {
        double s = B[i];
        for (int j = i + 1; j < m; j++) s -= M[i][j] * f->z[j];
        f->z[i] = s / M[i][i];
    }
    for (int i = 0; i < m; i++) f->z[i] = f->z[i] * x0;
}

/* y[k] = sum b_i x[k-i] - sum_{i>=1} a_i y[k-i], transposed direct form II */
static double filter_call(Filter *f, double x)
{
    int n = f->n - 1;
    double y = f->b[0] * x + (n > 0 ? f->z[0] : 0.0);
    for (int i = 0; i < n; i++)
        f->z[i] = f->b[i + 1] * x - f->a[i + 1] * y + (i + 1 < n ? f->z[i + 1] : 0.0);
    return y;
}

/* -- inverse gains ---------------------------------------------------------------------- */

static inline double horner(const double *c, int n, double x)
{
    double result = 0.0;
    for (int k = 0; k < n; k++) result = result * x + c[k];
    return result;
}

static inline double min2(double a, double b) { return b < a ? b : a; } /* Python's min(a, b) */
static inline double max2(double a, double b) { return b > a ? b : a; } /* Python's max(a, b) */

#if CONTROLLER_STRATEGY == STRATEGY_LINEAR || \
    (CONTROLLER_STRATEGY == STRATEGY_FINAL && !CONTROLLER_AXIS_OUTER)
/* no inverse gain */
#elif CONTROLLER_AXIS_OUTER
/* (4.12)-(4.13): r_inv(c), the extended scheduling of the outer gimbal */
static double inverse_gain(double c)
{
    if (c < 0.0)
        return min2(max2(horner(CTRL_INVERSE_GAIN_NEGATIVE, CTRL_INVERSE_GAIN_NEGATIVE_N, c),
                         CTRL_INVERSE_GAIN_NEGATIVE_MINIMUM),
                    CTRL_INVERSE_GAIN_NEGATIVE_MAXIMUM);
    if (c == 0.0) return CTRL_INVERSE_GAIN_AT_ZERO;
    if (c >= CTRL_INVERSE_GAIN_EXTENSION_START) return CTRL_INVERSE_GAIN_EXTENSION;
    return min2(max2(horner(CTRL_INVERSE_GAIN_POSITIVE, CTRL_INVERSE_GAIN_POSITIVE_N, c),
                     CTRL_INVERSE_GAIN_POSITIVE_MINIMUM),
                CTRL_INVERSE_GAIN_POSITIVE_MAXIMUM);
}
#else
/* (4.8)-(4.9): v_inv(c) limited to [minimum, maximum] */
static double inverse_gain(double c)
{
    double gain;
    if (c > CTRL_INVERSE_GAIN_THRESHOLD)
        gain = horner(CTRL_INVERSE_GAIN_POSITIVE, CTRL_INVERSE_GAIN_POSITIVE_N, c);
    else if (c < -CTRL_INVERSE_GAIN_THRESHOLD)
        gain = horner(CTRL_INVERSE_GAIN_NEGATIVE, CTRL_INVERSE_GAIN_NEGATIVE_N, c);
    else
        gain = CTRL_INVERSE_GAIN_INSIDE;
    return min2(max2(gain, CTRL_INVERSE_GAIN_MINIMUM), CTRL_INVERSE_GAIN_MAXIMUM);
}
#endif

/* -- the laws --------------------------------------------------------------------------- */

/* Filter coefficients from the gains in use (the filter states are kept). */
static void discretise(Controller *m)
{
    const double *g = m->gains;
    const double T = CTRL_SAMPLE_PERIOD;
    Filter main = m->main, ff = m->ff;
#if CONTROLLER_STRATEGY == STRATEGY_LINEAR
    /* (4.5): P (1 + tz s) / prod(1 + tp s); P alone for (4.2) */
    Poly den = {1, {1.0}}, num;
    for (int i = 0; i < CONTROLLER_POLE_TIME_CONSTANTS_N; i++) {
        const Poly pole = {2, {CONTROLLER_POLE_TIME_CONSTANTS[i], 1.0}};
        den = poly_mul(&den, &pole);
    }
    if (CONTROLLER_ZERO_TIME_CONSTANT != 0.0) {
        num.n = 2;
        num.c[0] = g[GAIN_GAIN] * CONTROLLER_ZERO_TIME_CONSTANT;
        num.c[1] = g[GAIN_GAIN];
    } else {
        num.n = 1;
        num.c[0] = g[GAIN_GAIN];
    }
    tustin(&num, &den, T, &main);
#else
    /* (4.10a)/(4.14a)/(4.16b): kP + kD s / (s/kN + 1) = ((kP/kN + kD) s + kP) / (s/kN + 1) */
    const Poly pd_num = {2, {g[GAIN_KP] / g[GAIN_KN] + g[GAIN_KD], g[GAIN_KP]}};
    const Poly pd_den = {2, {1.0 / g[GAIN_KN], 1.0}};
    tustin(&pd_num, &pd_den, T, &main);
#if CONTROLLER_STRATEGY == STRATEGY_FINAL
    /* (4.16a)/(4.21b): kFF s / (s + 2 pi f_c) */
    const Poly ff_num = {2, {g[GAIN_KFF], 0.0}};
    const Poly ff_den = {2, {1.0, 2.0 * CONTROLLER_PI * g[GAIN_FF_CORNER_HZ]}};
    tustin(&ff_num, &ff_den, T, &ff);
#endif
#endif
    memcpy(main.z, m->main.z, sizeof main.z);
    memcpy(ff.z, m->ff.z, sizeof ff.z);
    m->main = main;
    m->ff = ff;
}

static double clamp_voltage(double u)
{
    if (isnan(u)) return u;
    return u > DRIVE_VOLTAGE_LIMIT ? DRIVE_VOLTAGE_LIMIT
                                   : u < -DRIVE_VOLTAGE_LIMIT ? -DRIVE_VOLTAGE_LIMIT : u;
}

static void reset(Controller *m, double setpoint, double measured)
{
    filter_reset(&m->main, setpoint - measured);
#if CONTROLLER_STRATEGY == STRATEGY_FINAL
    filter_reset(&m->ff, setpoint); /* high-pass in steady state: no kick from the angle */
#endif
    m->last_output = 0.0;
    m->integral = 0.0;
    m->previous_rate = 0.0; /* the gimbal at rest */
    m->previous_acceleration = 0.0;
    m->previous_feed_forward = 0.0;
    m->previous_setpoint = setpoint;
    m->previous_measured = measured;
    m->fresh_error = setpoint - measured;
    m->repeats = 0;
    m->sensor_moved = 0;
}

#if CONTROLLER_STRATEGY == STRATEGY_FINAL
static int extension_active(const Controller *m)
{
    const double *g = m->gains;
    return g[GAIN_KV] != 0.0 || g[GAIN_KA] != 0.0 || g[GAIN_UC] != 0.0 || g[GAIN_KI] != 0.0 ||
           g[GAIN_UD] != 0.0;
}
#endif

static double law(Controller *m, double setpoint, double error, double setpoint_rate,
                  double setpoint_acceleration)
{
#if CONTROLLER_STRATEGY == STRATEGY_LINEAR
    (void)setpoint, (void)setpoint_rate, (void)setpoint_acceleration;
    return filter_call(&m->main, error);
#elif CONTROLLER_STRATEGY == STRATEGY_GAIN_SCHEDULING
    (void)setpoint, (void)setpoint_rate, (void)setpoint_acceleration;
    double c = filter_call(&m->main, error);
    return c * inverse_gain(c);
#else
    const double *g = m->gains;
    const double T = CTRL_SAMPLE_PERIOD;
    double c = filter_call(&m->ff, setpoint);
    double feedback = filter_call(&m->main, error);
    c = c + feedback;
#if CONTROLLER_AXIS_OUTER
    double u = c * inverse_gain(c); /* gain scheduling kept on the outer gimbal, Sect. 4.4.2 */
#else
    double u = c;
#endif
    /* the extension: inactive (the thesis law) with all its gains zero */
    if (!extension_active(m)) return u;
    if (!m->holding)
        m->integral = min2(CONTROLLER_INTEGRAL_LIMIT,
                           max2(-CONTROLLER_INTEGRAL_LIMIT,
                                m->integral + g[GAIN_KI] * T * error));
    /* the rate's step its acceleration does not explain (trapezoid rule): a pulse */
    double jump = setpoint_rate - m->previous_rate -
                  0.5 * T * (setpoint_acceleration + m->previous_acceleration);
    double acceleration = setpoint_acceleration + jump / T;
    m->previous_rate = setpoint_rate;
    m->previous_acceleration = setpoint_acceleration;
    double friction = min2(1.0, max2(-1.0, setpoint_rate / CONTROLLER_FRICTION_RATE_SCALE));
    /* the motor's inverse along the path, and the input filter's (tF) in front of it */
    double f = g[GAIN_KV] * setpoint_rate + g[GAIN_KA] * acceleration + g[GAIN_UC] * friction;
    /* the dead zone's inverse while the set point rests, in the PD's direction */
    if (g[GAIN_UD] != 0.0) {
        double rest = 1.0 - min2(1.0, (fabs(setpoint_rate) +
                                       CONTROLLER_REST_HORIZON * fabs(setpoint_acceleration)) /
                                          CONTROLLER_FRICTION_RATE_SCALE);
        f += g[GAIN_UD] * rest *
             min2(1.0, max2(-1.0, feedback / CONTROLLER_REST_FEEDBACK_SCALE));
    }
    double change = f - m->previous_feed_forward;
    m->previous_feed_forward = f;
    return u + m->integral + f + g[GAIN_TF] * change / T;
#endif
}

/* -- the model -------------------------------------------------------------------------- */

/* The gains: the `tuning` table's, each one the host set overriding it (all of them once a
 * gain was set during the run: retune). */
static int choose_gains(Controller *m, const Values *v, int all, char *err, size_t n)
{
    const char *tuning = v->s[VR_TUNING];
    int row = -1;
    for (int k = 0; k < CONTROLLER_N_TUNINGS; k++)
        if (strcmp(tuning, CONTROLLER_TUNINGS[k]) == 0) row = k;
    if (row < 0)
        return model_error(err, n, "tuning '%s' is not one of %s", tuning,
                           CONTROLLER_TUNINGS_TEXT);
    if (v->s[VR_TUNING_FILE][0] != '\0')
        return model_error(err, n, "tuning_file '%s': the C FMU does not read tuning files; "
                           "set the gain parameters instead, or use the pythonfmu FMU "
                           "(docs/fmu_hosts.md)", v->s[VR_TUNING_FILE]);
    for (int k = 0; k < CONTROLLER_N_GAINS; k++) {
        fmi2ValueReference vr = CONTROLLER_GAIN_VRS[k];
        m->gains[k] = k < CONTROLLER_N_THESIS_GAINS ? CONTROLLER_TUNING_GAINS[row][k] : 0.0;
        if (all || v->set[vr]) m->gains[k] = v->r[vr];
    }
    return 0;
}

static int create(void *model, const Values *v, char *err, size_t n)
{
    Controller *m = model;
    if (choose_gains(m, v, m->retune, err, n)) return 1;
    memset(&m->main, 0, sizeof m->main);
    memset(&m->ff, 0, sizeof m->ff);
    discretise(m);
    m->last_output = m->integral = m->previous_rate = m->previous_acceleration = 0.0;
    m->previous_feed_forward = 0.0;
    m->previous_setpoint = m->previous_measured = m->fresh_error = 0.0;
    m->repeats = m->holding = m->sensor_moved = 0;
    m->started = 0;
    return 0;
}

/* the inputs of the law: set point, measured position, its rate and acceleration (0 for
 * the controllers that do not have them) */
typedef struct {
    double setpoint, measured, rate, acceleration;
} Inputs;

static Inputs inputs(const Values *v)
{
    Inputs in = {v->r[VR_SETPOINT], v->r[VR_POSITION], 0.0, 0.0};
#ifdef VR_SETPOINT_RATE
    in.rate = v->r[VR_SETPOINT_RATE];
#endif
#ifdef VR_SETPOINT_ACCELERATION
    in.acceleration = v->r[VR_SETPOINT_ACCELERATION];
#endif
    return in;
}

/* One sample; on the final controller with its extension, the stale-measurement guard:
 * a reading that repeats exactly while the set point moved by more than
 * CONTROLLER_STALE_STEP is a frozen sensor (once the reading has changed since the reset:
 * until the gimbal has turned by one count its encoder repeats), and for at most
 * CONTROLLER_STALE_HOLD_LIMIT samples the feedback works on the mean of the fresh errors
 * (an exponential average over CONTROLLER_STALE_ERROR_SAMPLES) with the integral held. */
static double sample(Controller *m, const Inputs *in)
{
    double error = in->setpoint - in->measured;
#if CONTROLLER_STRATEGY == STRATEGY_FINAL
    if (extension_active(m) && CONTROLLER_STALE_STEP > 0.0) {
        int moved = fabs(in->setpoint - m->previous_setpoint) > CONTROLLER_STALE_STEP;
        int changed = in->measured != m->previous_measured;
        m->sensor_moved = m->sensor_moved || changed;
        m->repeats = (m->sensor_moved && !changed && moved) ? m->repeats + 1 : 0;
        m->holding = m->repeats > 0 && m->repeats <= CONTROLLER_STALE_HOLD_LIMIT;
        if (m->holding)
            error = m->fresh_error;
        else
            m->fresh_error += (error - m->fresh_error) / CONTROLLER_STALE_ERROR_SAMPLES;
        m->previous_setpoint = in->setpoint;
        m->previous_measured = in->measured;
    }
#endif
    double u = clamp_voltage(law(m, in->setpoint, error, in->rate, in->acceleration));
    m->holding = 0;
    return u;
}

static int step(void *model, const Values *v, double t, double h, char *err, size_t n)
{
    Controller *m = model;
    const Inputs in = inputs(v);
    (void)t, (void)h;
    if (!m->started) {
        /* bumpless start on the first sample's inputs (the inputs at initialisation may
         * still be their start values, before the master propagated outputs) */
        reset(m, in.setpoint, in.measured);
        m->started = 1;
        /* a Jacobi host applied the first sample from initialisation: compute the second */
        if (v->b[VR_DELAYED_HOST]) m->last_output = sample(m, &in);
    }
    if (m->retune) {
        /* new gains, same filter states: the law changes from this sample on */
        if (choose_gains(m, v, 1, err, n)) return 1;
        discretise(m);
        m->retune = 0;
    }
    m->last_output = sample(m, &in);
    return 0;
}

static void outputs(const void *model, Values *v)
{
    const Controller *m = model;
    if (!m->started) {
        /* the first sample's command for the inputs so far, the state left as it is */
        Controller first = *m;
        const Inputs in = inputs(v);
        reset(&first, in.setpoint, in.measured);
        v->r[VR_VOLTAGE] = sample(&first, &in);
        return;
    }
    v->r[VR_VOLTAGE] = m->last_output;
}

static void on_set(void *model, const Values *v, fmi2ValueReference vr)
{
    Controller *m = model;
    (void)v;
    for (int k = 0; k < CONTROLLER_N_GAINS; k++)
        if (CONTROLLER_GAIN_VRS[k] == vr) m->retune = 1;
}

const Model MODEL = {sizeof(Controller), create, step, outputs, on_set};
