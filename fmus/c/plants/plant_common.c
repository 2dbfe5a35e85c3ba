/* What every gimbal plant shares (models/plant.py, models/integrator.py,
 * models/functions.py, models/sensors.py): the voltage clamp, the input filter
 * (3.13)/(3.24) with the exact instants where the dead-zone gate (3.14)/(3.25) switches,
 * the ETD2RK exponential integrator with its event search, the input_delay effect, the
 * flat state and the encoder.
 *
 * The operation order follows the Python code line by line: the C plants are tested
 * against it to 1e-9 (tests/fmus/test_c_plants.py), and after an event search a different
 * rounding could move a switching instant. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "plant_internal.h"

/* generated: PLANT_EVENT_TOLERANCE, PLANT_MAX_REFINEMENTS, PLANT_MAX_EVENTS and
 * PLANT_START_MARGIN, the values of models/integrator.py and models/plant.py */
#include "plant_params_data.h"

int plant_fail(Plant *plant, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(plant->error, sizeof plant->error, fmt, ap);
    va_end(ap);
    return -1;
}

const char *plant_error(const Plant *plant) { return plant->error; }
size_t plant_sizeof(void) { return sizeof(Plant); }
size_t plant_params_sizeof(void) { return sizeof(PlantParams); }

void plant_params_set_meta(PlantParams *params, int axis, int load_model)
{
    params->axis = axis;
    params->load_model = load_model;
}

/* -- models/functions.py ---------------------------------------------------------- */
double plant_horner(const double *c, int n, double x)
{
    double result = 0.0;
    for (int i = 0; i < n; i++) result = result * x + c[i];
    return result;
}

double plant_poly_edge_argument(const PlantPoly *poly, double u)
{
    return u < poly->low ? poly->low : u > poly->high ? poly->high : u;
}

double plant_poly(const PlantPoly *poly, double u)
{
    return plant_horner(poly->c, poly->n, plant_poly_edge_argument(poly, u));
}

int plant_bisect_right(const double *edges, int n, double x)
{
    int lo = 0, hi = n;
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (x < edges[mid]) hi = mid; else lo = mid + 1;
    }
    return lo;
}

int plant_bisect_left(const double *edges, int n, double x)
{
    int lo = 0, hi = n;
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (edges[mid] < x) lo = mid + 1; else hi = mid;
    }
    return lo;
}

/* (3.14)-(3.15), (3.25)-(3.26): pass u_f when |u_f| > dead zone */
double plant_dead_zone_gate(double u_f, double dead_zone)
{
    return (u_f > dead_zone || u_f < -dead_zone) ? u_f : 0.0;
}

/* (3.11) in restoring form with a damper beyond the switch; engaged_below: 1 lower stop,
 * 0 upper stop, -1 by theta */
double plant_limit_stop_torque(double theta, double omega, double lower, double upper,
                               double stiffness, double damping, int engaged_below)
{
    if (engaged_below < 0) {
        if (lower <= theta && theta <= upper) return 0.0;
        engaged_below = theta < lower;
    }
    double limit = engaged_below ? lower : upper;
    return stiffness * (theta - limit) + damping * omega;
}

/* -- models/sensors.py Encoder.quantize ------------------------------------------ */
double plant_encoder_quantize(double position, int counts_per_rev)
{
    double resolution = 2.0 * M_PI / counts_per_rev;
    /* Python round(): half to even */
    return nearbyint(position / resolution) * resolution;
}

/* -- the linear part of one mode: eigen-decomposition (integrator.py LinearPart) ---- */
/* Every plant's A is block lower triangular with 1x1 and 2x2 diagonal blocks (filter ->
 * armature and rate -> position), so its eigenvalues and eigenvectors have closed forms. */
static int invert(int n, double V[PLANT_MAX_STATES][PLANT_MAX_STATES],
                  double W[PLANT_MAX_STATES][PLANT_MAX_STATES])
{
    double M[PLANT_MAX_STATES][2 * PLANT_MAX_STATES];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            M[i][j] = V[i][j];
            M[i][n + j] = i == j ? 1.0 : 0.0;
        }
    for (int c = 0; c < n; c++) {
        int piv = c;
        for (int r = c + 1; r < n; r++)
            if (fabs(M[r][c]) > fabs(M[piv][c])) piv = r;
        if (M[piv][c] == 0.0) return -1;
        if (piv != c)
            for (int j = 0; j < 2 * n; j++) {
                double t = M[c][j]; M[c][j] = M[piv][j]; M[piv][j] = t;
            }
        double d = M[c][c];
        for (int j = 0; j < 2 * n; j++) M[c][j] /= d;
        for (int r = 0; r < n; r++) {
            if (r == c || M[r][c] == 0.0) continue;
            double f = M[r][c];
            for (int j = 0; j < 2 * n; j++) M[r][j] -= f * M[c][j];
        }
    }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) W[i][j] = M[i][n + j];
    return 0;
}

int plant_make_part(Plant *plant, int mode, double A[PLANT_MAX_STATES][PLANT_MAX_STATES])
{
    int n = plant->n;
    PlantLinearPart *part = &plant->parts[mode];
    int start[PLANT_MAX_STATES], size[PLANT_MAX_STATES], nb = 0;
    part->n = n;
    for (int i = 0; i < n;) {
        int m = 1;
        for (int j = i + 1; j < n; j++) if (A[i][j] != 0.0) m = 2;
        if (m == 2) {
            if (i + 1 >= n) return plant_fail(plant, "linear part not block triangular");
            for (int j = i + 2; j < n; j++)
                if (A[i][j] != 0.0 || A[i + 1][j] != 0.0)
                    return plant_fail(plant, "linear part not block triangular");
        }
        start[nb] = i; size[nb] = m; nb++; i += m;
    }
    int e = 0;
    double lam[PLANT_MAX_STATES];
    int block_of[PLANT_MAX_STATES];
    for (int b = 0; b < nb; b++) {
        int s = start[b];
        if (size[b] == 1) { lam[e] = A[s][s]; block_of[e++] = b; continue; }
        double p = A[s][s], q = A[s][s + 1], r = A[s + 1][s], t = A[s + 1][s + 1];
        double half = 0.5 * (p + t), d = 0.5 * (p - t), disc = d * d + q * r;
        if (disc < 0.0)
            return plant_fail(plant, "complex eigenvalues of the linear part: the Python "
                              "model falls back to expm, which the C plants do not have");
        double sq = sqrt(disc);
        double l1 = half >= 0.0 ? half + sq : half - sq;  /* the larger magnitude */
        double l2 = l1 != 0.0 ? (p * t - q * r) / l1 : 0.0;
        lam[e] = l1; block_of[e++] = b;
        lam[e] = l2; block_of[e++] = b;
    }
    double scale = 1.0;
    for (int i = 0; i < n; i++) if (fabs(lam[i]) > scale) scale = fabs(lam[i]);
    for (int i = 0; i < n; i++)
        for (int j = i + 1; j < n; j++)
            if (fabs(lam[i] - lam[j]) < 1e-9 * scale)
                return plant_fail(plant, "repeated eigenvalues of the linear part: the Python "
                                  "model falls back to expm, which the C plants do not have");
    for (int m = 0; m < n; m++) {
        double v[PLANT_MAX_STATES] = {0.0}, L = lam[m];
        int b = block_of[m], s = start[b];
        if (size[b] == 1) {
            v[s] = 1.0;
        } else {
            double p = A[s][s], q = A[s][s + 1], r = A[s + 1][s], t = A[s + 1][s + 1];
            double a0 = q, a1 = L - p, b0 = L - t, b1 = r;
            if (a0 * a0 + a1 * a1 >= b0 * b0 + b1 * b1) { v[s] = a0; v[s + 1] = a1; }
            else { v[s] = b0; v[s + 1] = b1; }
        }
        for (int bb = b + 1; bb < nb; bb++) {
            int s2 = start[bb];
            double rhs[2];
            for (int k = 0; k < size[bb]; k++) {
                rhs[k] = 0.0;
                for (int c = 0; c < s2; c++) rhs[k] -= A[s2 + k][c] * v[c];
            }
            if (size[bb] == 1) {
                v[s2] = rhs[0] / (A[s2][s2] - L);
            } else {
                double p = A[s2][s2] - L, q = A[s2][s2 + 1];
                double r = A[s2 + 1][s2], t = A[s2 + 1][s2 + 1] - L;
                double det = p * t - q * r;
                v[s2] = (rhs[0] * t - q * rhs[1]) / det;
                v[s2 + 1] = (p * rhs[1] - r * rhs[0]) / det;
            }
        }
        double norm = 0.0;
        for (int i = 0; i < n; i++) norm += v[i] * v[i];
        norm = sqrt(norm);
        for (int i = 0; i < n; i++) part->V[i][m] = v[i] / norm;
        part->lam[m] = L;
    }
    if (invert(n, part->V, part->W) != 0)
        return plant_fail(plant, "singular eigenvectors of the linear part");
    double nv = 0.0, nw = 0.0;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            nv += part->V[i][j] * part->V[i][j];
            nw += part->W[i][j] * part->W[i][j];
        }
    if (sqrt(nv) * sqrt(nw) > 1e8)
        return plant_fail(plant, "ill-conditioned eigenvectors of the linear part: the Python "
                          "model falls back to expm, which the C plants do not have");
    for (int i = 0; i < n; i++) {
        double s = 0.0;
        for (int j = 0; j < n; j++) s += part->W[i][j] * plant->input_vector[j];
        part->Wb[i] = s;
        part->Wk[i] = part->W[i][plant->forcing_index];
    }
    return 0;
}

/* phi1(z) = (e^z - 1)/z, phi2(z) = (e^z - 1 - z)/z^2 (integrator.py _phi12) */
static void phi12(double z, double *phi1, double *phi2)
{
    if (fabs(z) < 1e-4) {
        *phi1 = 1.0 + z / 2.0 + z * z / 6.0;
        *phi2 = 0.5 + z / 6.0 + z * z / 24.0;
    } else {
        *phi1 = expm1(z) / z;
        *phi2 = (expm1(z) - z) / (z * z);
    }
}

static const PlantCoefficients *coefficients(Plant *plant, int mode, double tau)
{
    for (int i = 0; i < plant->n_cache; i++)
        if (plant->cache[i].mode == mode && plant->cache[i].tau == tau) return &plant->cache[i];
    int slot = plant->n_cache < PLANT_CACHE ? plant->n_cache++ : plant->next_cache;
    if (plant->n_cache == PLANT_CACHE && slot == plant->next_cache)
        plant->next_cache = (plant->next_cache + 1) % PLANT_CACHE;
    PlantCoefficients *c = &plant->cache[slot];
    const PlantLinearPart *part = &plant->parts[mode];
    int n = plant->n;
    double ez[PLANT_MAX_STATES], p1[PLANT_MAX_STATES], p2[PLANT_MAX_STATES];
    c->mode = mode;
    c->tau = tau;
    for (int m = 0; m < n; m++) {
        double z = part->lam[m] * tau;
        ez[m] = exp(z);
        phi12(z, &p1[m], &p2[m]);
    }
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int m = 0; m < n; m++) s += part->V[i][m] * ez[m] * part->W[m][j];
            c->P[i][j] = s;
        }
        double sb = 0.0, sk = 0.0, sc = 0.0;
        for (int m = 0; m < n; m++) {
            sb += part->V[i][m] * (tau * p1[m] * part->Wb[m]);
            sk += part->V[i][m] * (tau * p1[m] * part->Wk[m]);
            sc += part->V[i][m] * (tau * p2[m] * part->Wk[m]);
        }
        c->b[i] = sb; c->k[i] = sk; c->c[i] = sc;
    }
    return c;
}

/* -- the system a model is to the integrator --------------------------------------- */
static double forcing(Plant *plant, const double *x)
{
    return plant->kind == PLANT_NONLINEAR ? nonlinear_forcing(plant, x)
                                          : filtered_forcing(plant, x);
}

static int region_of(Plant *plant, const double *x)
{
    return plant->kind == PLANT_NONLINEAR ? nonlinear_region(plant, x) : 0;
}

static int mode_of(const Plant *plant)
{
    return plant->kind == PLANT_NONLINEAR ? nonlinear_mode(plant) : plant->gate_open;
}

/* One ETD2RK step with cached coefficients (integrator.py _step3/_step4) */
static void step_cached(Plant *plant, const PlantCoefficients *c, const double *x, double u,
                        double *out)
{
    int n = plant->n;
    double f0 = forcing(plant, x), a[PLANT_MAX_STATES];
    for (int i = 0; i < n; i++) {
        double s = c->P[i][0] * x[0];
        for (int j = 1; j < n; j++) s += c->P[i][j] * x[j];
        a[i] = s + u * c->b[i] + f0 * c->k[i];
    }
    double df = forcing(plant, a) - f0;
    for (int i = 0; i < n; i++) out[i] = df != 0.0 ? a[i] + df * c->c[i] : a[i];
}

static void matvec(int n, const double M[PLANT_MAX_STATES][PLANT_MAX_STATES], const double *x,
                   double *out)
{
    for (int i = 0; i < n; i++) {
        double s = M[i][0] * x[0];
        for (int j = 1; j < n; j++) s += M[i][j] * x[j];
        out[i] = s;
    }
}

/* One ETD2RK step of an odd length in modal coordinates (LinearPart.step_once) */
static void step_once(Plant *plant, int mode, const double *x, double u, double tau,
                      double *out)
{
    const PlantLinearPart *part = &plant->parts[mode];
    int n = plant->n;
    double e1[PLANT_MAX_STATES], p1[PLANT_MAX_STATES], p2[PLANT_MAX_STATES];
    for (int m = 0; m < n; m++) {
        double z = part->lam[m] * tau, em1 = expm1(z);
        e1[m] = em1 + 1.0;
        if (fabs(z) < 1e-4) {
            p1[m] = tau * (1.0 + z / 2.0 + z * z / 6.0);
            p2[m] = tau * (0.5 + z / 6.0 + z * z / 24.0);
        } else {
            p1[m] = tau * em1 / z;
            p2[m] = tau * (em1 - z) / (z * z);
        }
    }
    double f0 = forcing(plant, x), zx[PLANT_MAX_STATES], za[PLANT_MAX_STATES];
    double xa[PLANT_MAX_STATES] = {0.0}; /* n entries written (zeroed for gcc -O2 -flto, which cannot see it) */
    matvec(n, part->W, x, zx);
    for (int m = 0; m < n; m++) za[m] = e1[m] * zx[m] + p1[m] * (u * part->Wb[m] + f0 * part->Wk[m]);
    matvec(n, part->V, za, xa);
    double df = forcing(plant, xa) - f0;
    if (df == 0.0) { memcpy(out, xa, sizeof(double) * n); return; }
    double zb[PLANT_MAX_STATES];
    for (int m = 0; m < n; m++) zb[m] = za[m] + df * p2[m] * part->Wk[m];
    matvec(n, part->V, zb, out);
}

/* Where the region r0 is first left in the step x -> x1 (integrator.py _locate): regula
 * falsi with the Illinois modification. Returns the fraction, or -1 for no split (xm = x1). */
static double locate(Plant *plant, int mode, const double *x, const double *x1, double u,
                     double length, int r0, double *xm)
{
    int n = plant->n;
    double lo = 0.0, hi = 1.0, x_lo[PLANT_MAX_STATES], x_hi[PLANT_MAX_STATES];
    double weight_lo = 1.0, weight_hi = 1.0;
    int kept = 0;
    memcpy(x_lo, x, sizeof(double) * n);
    memcpy(x_hi, x1, sizeof(double) * n);
    for (int it = 0; it < PLANT_MAX_REFINEMENTS; it++) {
        if ((hi - lo) * length <= PLANT_EVENT_TOLERANCE) break;
        double f = nonlinear_switch_fraction(plant, x_lo, x_hi);
        /* the step starts exactly on an edge and leaves at once: no split */
        if (f == 0.0 && lo == 0.0) break;
        if (0.0 < f && f < 1.0 && (weight_lo != 1.0 || weight_hi != 1.0)) {
            double ratio = 1.0 - 1.0 / f;
            f = weight_lo / (weight_lo - weight_hi * ratio);
        }
        if (!(0.0 < f && f < 1.0)) f = 0.5;
        double s = lo + (hi - lo) * f, xs[PLANT_MAX_STATES];
        plant->region = r0;
        step_once(plant, mode, x, u, s * length, xs);
        if (region_of(plant, xs) == r0) {
            lo = s; memcpy(x_lo, xs, sizeof(double) * n);
            weight_lo = 1.0;
            if (kept == -1) weight_hi *= 0.5;
            kept = -1;
        } else {
            hi = s; memcpy(x_hi, xs, sizeof(double) * n);
            weight_hi = 1.0;
            if (kept == 1) weight_lo *= 0.5;
            kept = 1;
        }
    }
    plant->region = r0;
    if (hi >= 1.0 - 1e-9 || hi <= 1e-9) { memcpy(xm, x1, sizeof(double) * n); return -1.0; }
    memcpy(xm, x_hi, sizeof(double) * n);
    return hi;
}

static void on_substep(Plant *plant, double *x)
{
    if (plant->kind == PLANT_NONLINEAR && nonlinear_has_substep_hook(plant))
        nonlinear_on_substep(plant, x);
}

static void constrain(Plant *plant, double *x)
{
    if (plant->kind == PLANT_NONLINEAR) nonlinear_constrain(plant, x);
    else filtered_constrain(plant, x);
}

/* ExponentialIntegrator.advance with the standard step tau */
static void advance(Plant *plant, double *x, double u, double duration, double tau)
{
    int n = plant->n;
    long steps = (long)(duration / tau + 1e-9);
    double rest = duration - steps * tau;
    if (rest <= 1e-9 * tau) rest = 0.0;
    for (long step = 0; step < steps + (rest > 0.0); step++) {
        double length = step < steps ? tau : rest, x1[PLANT_MAX_STATES];
        on_substep(plant, x);
        int mode = mode_of(plant);
        int r0 = region_of(plant, x);
        plant->region = r0;
        if (step < steps) step_cached(plant, coefficients(plant, mode, tau), x, u, x1);
        else step_once(plant, mode, x, u, length, x1);
        for (int ev = 0; ev < PLANT_MAX_EVENTS; ev++) {
            if (region_of(plant, x1) == r0) break;
            double xm[PLANT_MAX_STATES];
            double s = locate(plant, mode, x, x1, u, length, r0, xm);
            if (s < 0.0) break;
            r0 = nonlinear_cross(plant, xm, x1);
            mode = mode_of(plant);
            memcpy(x, xm, sizeof(double) * n);
            length = (1.0 - s) * length;
            step_once(plant, mode, x, u, length, x1);
        }
        constrain(plant, x1);
        memcpy(x, x1, sizeof(double) * n);
    }
}

/* -- Plant: the input filter and the dead-zone gate (plant.py) --------------------- */
static void substeps(double max_step, double duration, long *n, double *tau)
{
    double m = ceil(duration / max_step - 1e-9);
    *n = m < 1.0 ? 1 : (long)m;
    *tau = duration / *n;
}

static int compare(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Instants in (0, duration) where the filtered voltage crosses +-level (3.13)/(3.24) */
static int threshold_crossings(double u_f0, double u_i, double a, const double *levels,
                               int n_levels, double duration, double *times)
{
    double span = u_f0 - u_i;
    int count = 0;
    if (span == 0.0) return 0;
    for (int i = 0; i < n_levels; i++) {
        for (int sign = 0; sign < 2; sign++) {
            double level = sign ? -levels[i] : levels[i];
            double ratio = (level - u_i) / span;
            if (0.0 < ratio && ratio < 1.0) {
                double t = -log(ratio) / a;
                if (0.0 < t && t < duration) times[count++] = t;
            }
        }
    }
    qsort(times, count, sizeof(double), compare);
    return count;
}

static void step_held(Plant *plant, double u, double dt)
{
    double a = plant->filter_pole, dz = plant->p.dead_zone, u_f0 = plant->x[0];
    double times[2 * (PLANT_MAX_EDGES + 1) + 1], tau, t = 0.0;
    long n;
    plant->u = u;
    substeps(plant->max_step, dt, &n, &tau);
    int count = threshold_crossings(u_f0, u, a, plant->levels, plant->n_levels, dt, times);
    times[count++] = dt;
    for (int i = 0; i < count; i++) {
        double end = times[i];
        if (end - t <= 1e-12) continue;
        /* gate and voltage band decided at the segment's middle */
        double u_f_mid = u + (u_f0 - u) * exp(-a * 0.5 * (t + end));
        plant->gate_open = dz <= 0.0 || fabs(u_f_mid) > dz;
        plant->segment_u_a = plant->gate_open ? u_f_mid : 0.0;
        advance(plant, plant->x, u, end - t, tau);
        t = end;
    }
}

int plant_step(Plant *plant, double voltage, double dt)
{
    if (!(dt > 0.0)) return plant_fail(plant, "step length must be positive, got %g", dt);
    if (voltage != voltage) return plant_fail(plant, "commanded voltage is NaN");
    double limit = plant->p.voltage_limit;
    double u = voltage > limit ? limit : voltage < -limit ? -limit : voltage;
    if (plant->p.effects & PLANT_EFFECT_VIBRATION)
        plant->time_torque = effects_time_torque(plant, plant->clock + 0.5 * dt);
    double d = plant->p.input_delay;
    if (!(plant->p.effects & PLANT_EFFECT_INPUT_DELAY) || d <= 0.0) {
        step_held(plant, u, dt);
        plant->clock += dt;
        return 0;
    }
    /* the input_delay effect: the interval is split where a delayed command takes over */
    double t = plant->clock, end = plant->clock + dt;
    double eps = 1e-12 * (end > 1.0 ? end : 1.0);
    if (plant->n_pending >= PLANT_MAX_PENDING)
        return plant_fail(plant, "more than %d delayed commands pending", PLANT_MAX_PENDING);
    int tail = (plant->pending_head + plant->n_pending) % PLANT_MAX_PENDING;
    plant->pending_t[tail] = t + d;
    plant->pending_u[tail] = u;
    plant->n_pending++;
    while (t < end) {
        double change = plant->n_pending ? plant->pending_t[plant->pending_head] : end;
        double stop = change < end ? change : end;
        if (stop - t > eps) {
            step_held(plant, plant->delayed, stop - t);
            t = stop;
        }
        if (plant->n_pending && plant->pending_t[plant->pending_head] <= t + eps) {
            plant->delayed = plant->pending_u[plant->pending_head];
            plant->pending_head = (plant->pending_head + 1) % PLANT_MAX_PENDING;
            plant->n_pending--;
        } else if (stop >= end) {
            break;
        }
    }
    plant->clock = end;
    plant->u = u;
    return 0;
}

/* -- construction, reset, outputs, state ------------------------------------------- */
int plant_init(Plant *plant, int kind, const PlantParams *params)
{
    memset(plant, 0, sizeof *plant);
    plant->p = *params;
    plant->kind = kind;
    const PlantParams *p = &plant->p;
    plant->filter_pole = 2.0 * M_PI * p->filter_hz;
    if (!(p->voltage_limit > 0)) return plant_fail(plant, "drive.voltage_limit must be positive");
    if (!(plant->filter_pole > 0)) return plant_fail(plant, "input.filter_hz must be positive");
    if (!(p->lower < p->upper))
        return plant_fail(plant, "travel.lower must be below travel.upper");
    if ((p->effects & PLANT_EFFECT_INPUT_DELAY) && p->input_delay < 0)
        return plant_fail(plant, "effects.input_delay.delay must be >= 0");
    plant->keeps_clock = ((p->effects & PLANT_EFFECT_INPUT_DELAY) && p->input_delay > 0.0) ||
                         (p->effects & PLANT_EFFECT_VIBRATION);
    int rc;
    if (kind == PLANT_NONLINEAR) rc = nonlinear_init(plant);
    else if (kind == PLANT_LINEAR || kind == PLANT_SIMPLIFIED) rc = filtered_init(plant);
    else return plant_fail(plant, "unknown plant kind %d", kind);
    if (rc != 0) return rc;
    return plant_reset(plant, p->lower);
}

int plant_reset(Plant *plant, double position)
{
    const PlantParams *p = &plant->p;
    if (!(p->lower - PLANT_START_MARGIN <= position && position <= p->upper + PLANT_START_MARGIN))
        return plant_fail(plant, "initial position %.17g rad is outside the travel [%g, %g] rad",
                          position, p->lower, p->upper);
    plant->clock = 0.0;
    plant->delayed = 0.0;
    plant->n_pending = plant->pending_head = 0;
    if (plant->kind == PLANT_NONLINEAR) nonlinear_reset(plant, position);
    else filtered_reset(plant, position);
    return 0;
}

double plant_position(const Plant *plant) { return plant->x[plant->n - 1]; }
double plant_rate(const Plant *plant) { return plant->x[plant->n - 2]; }
double plant_applied_voltage(const Plant *plant)
{
    return plant_dead_zone_gate(plant->x[0], plant->kind == PLANT_LINEAR ? 0.0 : plant->p.dead_zone);
}
double plant_commanded_voltage(const Plant *plant) { return plant->u; }
double plant_current(const Plant *plant)
{
    double offset = plant->p.effects & PLANT_EFFECT_CURRENT_OFFSET ? plant->p.current_offset : 0.0;
    if (plant->kind == PLANT_NONLINEAR) return plant->x[1] + offset;
    return filtered_current(plant) + offset;
}

int plant_state_size(const Plant *plant)
{
    int size = plant->n + 1;
    if (plant->keeps_clock) size += 3 + 2 * plant->n_pending;
    if (plant->kind == PLANT_NONLINEAR) size += nonlinear_extra_size(plant);
    return size;
}

int plant_get_state(const Plant *plant, double *out, int capacity)
{
    int size = plant_state_size(plant), k = 0;
    if (capacity < size) return -1;
    for (int i = 0; i < plant->n; i++) out[k++] = plant->x[i];
    out[k++] = plant->u;
    if (plant->keeps_clock) {
        out[k++] = plant->clock;
        out[k++] = plant->delayed;
        out[k++] = plant->n_pending;
        for (int i = 0; i < plant->n_pending; i++) {
            int j = (plant->pending_head + i) % PLANT_MAX_PENDING;
            out[k++] = plant->pending_t[j];
            out[k++] = plant->pending_u[j];
        }
    }
    if (plant->kind == PLANT_NONLINEAR) nonlinear_get_extra(plant, out + k);
    return size;
}

int plant_set_state(Plant *plant, const double *state, int size)
{
    int k = 0, n = plant->n;
    if (size < n + 1) return plant_fail(plant, "state too short");
    for (int i = 0; i < n; i++) plant->x[i] = state[k++];
    plant->u = state[k++];
    if (plant->keeps_clock) {
        if (size < k + 3) return plant_fail(plant, "state too short");
        plant->clock = state[k++];
        plant->delayed = state[k++];
        int count = (int)state[k++];
        if (count < 0 || count > PLANT_MAX_PENDING || size < k + 2 * count)
            return plant_fail(plant, "bad count of delayed commands in the state");
        plant->pending_head = 0;
        plant->n_pending = count;
        for (int i = 0; i < count; i++) {
            plant->pending_t[i] = state[k++];
            plant->pending_u[i] = state[k++];
        }
    }
    if (plant->kind == PLANT_NONLINEAR) return nonlinear_set_extra(plant, state + k, size - k);
    if (size != k) return plant_fail(plant, "%d unexpected state entries", size - k);
    return 0;
}
