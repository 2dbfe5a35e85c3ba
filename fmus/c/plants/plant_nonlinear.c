/* The non-linear gimbal models (models/nonlinear.py): input filter, dead zone, DC motor
 * (3.1)-(3.2), end stops (3.11), a load torque T_LG ((3.16)-(3.19) inner, (3.27)-(3.29)
 * outer, or none in the calibration base model), stick-slip friction and the effects.
 * State [u_f, i_a, omega, theta]; the torques of (3.10) are the forcing of the rate row. */
#include <math.h>
#include <string.h>

#include "plant_internal.h"

enum { LOAD_NONE = 0, LOAD_INNER = 1, LOAD_OUTER = 2 };
#define STUCK 0
#define HAS_TORQUE (PLANT_EFFECT_HARNESS_SPRING | PLANT_EFFECT_TORQUE_BIAS | \
                    PLANT_EFFECT_STRIBECK_FRICTION | PLANT_EFFECT_COGGING | PLANT_EFFECT_VIBRATION)

static const double ZERO_EDGE[1] = {0.0};

void nonlinear_edges(const Plant *plant, int gate_open, const double **edges, int *n)
{
    static double none[1];
    if (plant->load == LOAD_INNER && !gate_open) {          /* the bands of (3.18) */
        *edges = plant->p.t0_edges; *n = plant->p.n_t0_edges;
    } else if (plant->load == LOAD_OUTER) {                 /* (3.27) */
        if (gate_open) { *edges = ZERO_EDGE; *n = 1; }
        else { *edges = plant->rest_edges; *n = 2; }
    } else {
        *edges = none; *n = 0;
    }
}

static double load_torque(const Plant *plant, double u_a, double omega, int band)
{
    if (plant->load == LOAD_INNER) return inner_load_torque(plant, u_a, omega, band);
    if (plant->load == LOAD_OUTER) return outer_load_torque(plant, u_a, omega, band);
    return 0.0;
}

int nonlinear_init(Plant *plant)
{
    PlantParams *p = &plant->p;
    plant->n = 4;
    plant->load = p->load_model == PLANT_LOAD_COULOMB ? LOAD_NONE
                  : p->axis == PLANT_AXIS_OUTER ? LOAD_OUTER : LOAD_INNER;
    /* friction_of(): Coulomb friction only in the base model, Stribeck with its effect */
    if (p->load_model != PLANT_LOAD_COULOMB) p->coulomb = 0.0;
    if (!(p->effects & PLANT_EFFECT_STRIBECK_FRICTION)) {
        p->stribeck_torque = 0.0;
        p->stribeck_velocity = 1.0;
    }
    plant->sticks = friction_breakaway(plant) > 0.0;
    const char *bad = NULL;
    if (!(p->dead_zone >= 0)) bad = "input.dead_zone must be >= 0";
    else if (!(p->R > 0)) bad = "motor.R must be positive";
    else if (!(p->L > 0)) bad = "motor.L must be positive";
    else if (!(p->K > 0)) bad = "motor.K must be positive";
    else if (!(p->J > 0)) bad = "motor.J must be positive";
    else if (!(p->B >= 0)) bad = "motor.B must be >= 0";
    else if (!(p->stop_stiffness >= 0)) bad = "limit_stop.stiffness must be >= 0";
    else if (!(p->stop_damping >= 0)) bad = "limit_stop.damping must be >= 0";
    else if (!(p->coulomb >= 0)) bad = "friction.coulomb must be >= 0";
    else if (!(p->stribeck_torque >= 0)) bad = "effects.stribeck_friction.torque must be >= 0";
    else if (!(p->stribeck_velocity > 0)) bad = "effects.stribeck_friction.velocity must be > 0";
    else if (!(p->max_step > 0)) bad = "max_step must be positive";
    else if (plant->load == LOAD_INNER &&
             (p->n_t0_values != p->n_t0_edges + 1 || p->t1_positive.n == 0 || p->t1_negative.n == 0))
        bad = "the inner load torque (3.16)-(3.19) needs nonlinear.t0 and nonlinear.t1";
    else if (plant->load == LOAD_OUTER &&
             (p->n_band_rows != 4 * (p->n_band_edges + 1) || p->n_rising_row != 4 ||
              p->n_falling_row != 4 || !(p->rate_threshold > 0)))
        bad = "the outer load torque (3.27)-(3.29) needs nonlinear.bands and nonlinear.schedule";
    if (bad) return plant_fail(plant, "%s", bad);
    /* stable_step(): |lambda h| <= 1 for the Stribeck slope, 0.2 rad per step of the
     * oscillation of a position-dependent torque */
    double slope = friction_slope(plant), stiffness = effects_stiffness(plant);
    double stable = slope <= 0 ? INFINITY : p->J / slope;
    if (stiffness > 0) {
        double s = 0.2 * sqrt(p->J / stiffness);
        if (s < stable) stable = s;
    }
    plant->max_step = p->max_step < stable ? p->max_step : stable;
    plant->forcing_index = 2;
    plant->input_vector[0] = plant->filter_pole;
    /* voltage levels where the model changes: the dead zone and the bands of (3.29) */
    plant->n_levels = 0;
    if (p->dead_zone > 0.0) plant->levels[plant->n_levels++] = p->dead_zone;
    if (plant->load == LOAD_OUTER) {
        for (int i = 0; i < p->n_band_edges; i++) plant->levels[plant->n_levels++] = p->band_edges[i];
        plant->hold_damping = p->hold_torque / p->rate_threshold;
        plant->rest_edges[0] = -p->rate_threshold;
        plant->rest_edges[1] = p->rate_threshold;
    }
    double a = plant->filter_pole, R = p->R, L = p->L, K = p->K, J = p->J, B = p->B;
    for (int stuck = 0; stuck < 1 + plant->sticks; stuck++)
        for (int g = 0; g < 2; g++) {
            double A[PLANT_MAX_STATES][PLANT_MAX_STATES] = {{0.0}};
            A[0][0] = -a;                          /* (3.13)/(3.24) */
            A[1][0] = g ? 1.0 / L : 0.0;           /* (3.1c), u_a = u_f */
            A[1][1] = -R / L;
            A[1][2] = -K / L;
            if (!stuck) {
                A[2][1] = K / J;                   /* (3.1d) without T_L */
                A[2][2] = -B / J;
            } else {
                /* stuck: rate held (the row keeps the eigenvalues distinct), restored
                 * exactly after each step */
                A[2][2] = -1.0;
            }
            A[3][2] = 1.0;                         /* (3.3) */
            int rc = plant_make_part(plant, g + 2 * stuck, A);
            if (rc != 0) return rc;
        }
    return 0;
}

int nonlinear_mode(const Plant *plant)
{
    return plant->gate_open + (plant->sticks && plant->slip == STUCK ? 2 : 0);
}

static int stop_band(const Plant *plant, double theta)
{
    return theta < plant->p.lower ? 0 : theta > plant->p.upper ? 2 : 1;
}

/* every torque on the gimbal but friction, at rest at x */
static double static_torque(const Plant *plant, const double *x)
{
    const PlantParams *p = &plant->p;
    double u_a = plant->gate_open ? x[0] : 0.0, theta = x[3];
    double torque = p->K * x[1] + load_torque(plant, u_a, 0.0, PLANT_NO_BAND);
    if (!(p->lower <= theta && theta <= p->upper))
        torque -= plant_limit_stop_torque(theta, 0.0, p->lower, p->upper, p->stop_stiffness,
                                          p->stop_damping, -1);
    if (p->effects & HAS_TORQUE) torque += effects_torque(plant, theta, 0.0) + plant->time_torque;
    return torque;
}

int nonlinear_region(Plant *plant, const double *x)
{
    const double *edges;
    int n;
    nonlinear_edges(plant, plant->gate_open, &edges, &n);
    int rate = plant_bisect_right(edges, n, x[2]), stop = stop_band(plant, x[3]);
    if (!plant->sticks) return PLANT_REGION(rate, stop, 0);
    int slip = plant->slip, f;
    if (slip == STUCK) {
        double torque = static_torque(plant, x);
        f = friction_holds(plant, torque) ? 0 : torque > 0 ? 2 : -2;
    } else {
        f = slip * x[2] >= 0.0 ? slip : -slip;
    }
    return PLANT_REGION(rate, stop, f);
}

static double generic_switch_fraction(const Plant *plant, const double *x0, const double *x1)
{
    double first = 1.0, travel[2] = {plant->p.lower, plant->p.upper};
    const double *edges;
    int n;
    nonlinear_edges(plant, plant->gate_open, &edges, &n);
    for (int k = 0; k < 2; k++) {
        int i = k == 0 ? 2 : 3, m = k == 0 ? n : 2;
        const double *e = k == 0 ? edges : travel;
        double v0 = x0[i], v1 = x1[i];
        if (v0 == v1) continue;
        double low = v0 < v1 ? v0 : v1, high = v0 < v1 ? v1 : v0;
        /* the stop bands are theta < lower and theta > upper: the upper end is left
         * upwards from theta = upper */
        for (int j = 0; j < m; j++)
            if (k == 1 && j == 1 ? (low <= e[j] && e[j] < high) : (low < e[j] && e[j] <= high)) {
                double f = (e[j] - v0) / (v1 - v0);
                if (f < first) first = f;
            }
    }
    return first;
}

double nonlinear_switch_fraction(Plant *plant, const double *x0, const double *x1)
{
    if (!plant->sticks) return generic_switch_fraction(plant, x0, x1);
    int slip = plant->slip;
    if (slip == STUCK) {
        /* only a break-away ends a stuck step: the static torque reaches +-F_break */
        plant->event_is_friction = 1;
        double t0 = static_torque(plant, x0), t1 = static_torque(plant, x1);
        double limit = t1 > 0 ? friction_breakaway(plant) : -friction_breakaway(plant);
        return t1 != t0 ? (limit - t0) / (t1 - t0) : 1.0;
    }
    double first = generic_switch_fraction(plant, x0, x1);
    double w0 = x0[2], w1 = x1[2];
    double stop = slip * w1 < 0.0 ? w0 / (w0 - w1) : 1.0;
    /* a stop only where the rate passes zero (not when the bracket's end sits exactly on
     * a band or stop edge, first = stop = 1) */
    plant->event_is_friction = slip * w1 < 0.0 && stop <= first;
    return stop < first ? stop : first;
}

static int band_at_rest(const Plant *plant, int slip)
{
    const double *edges;
    int n;
    nonlinear_edges(plant, plant->gate_open, &edges, &n);
    return slip < 0 ? plant_bisect_left(edges, n, 0.0) : plant_bisect_right(edges, n, 0.0);
}

/* the sliding gimbal's rate passes zero at x (set to 0): it sticks if friction holds the
 * torque there, else slides on the other way (nonlinear.py _stop_sliding) */
static void stop_sliding(Plant *plant, double *x)
{
    x[2] = 0.0;
    double torque = static_torque(plant, x);
    if (friction_holds(plant, torque)) {
        plant->slip = STUCK;
        plant->stuck_at = x[3];
    } else {
        plant->slip = torque > 0 ? 1 : -1;
    }
}

int nonlinear_cross(Plant *plant, double *x, const double *x1)
{
    int region;
    if (!(plant->sticks && plant->event_is_friction)) {
        region = nonlinear_region(plant, x1);
        if (plant->sticks)  /* a band or an end stop: the friction state goes on */
            region = PLANT_REGION(PLANT_REGION_RATE(region), PLANT_REGION_STOP(region), plant->slip);
        plant->region = region;
        return region;
    }
    if (plant->slip == STUCK) { /* break-away */
        x[2] = 0.0;
        x[3] = plant->stuck_at;
        plant->slip = static_torque(plant, x) > 0 ? 1 : -1;
    } else {
        stop_sliding(plant, x); /* the rate passes 0 */
    }
    region = PLANT_REGION(band_at_rest(plant, plant->slip), stop_band(plant, x[3]), plant->slip);
    plant->region = region;
    return region;
}

int nonlinear_has_substep_hook(const Plant *plant)
{
    return plant->load == LOAD_OUTER || plant->sticks;
}

void nonlinear_on_substep(Plant *plant, const double *x)
{
    /* (3.28): the band is the segment's, the conditions use the step's start */
    if (plant->load == LOAD_OUTER)
        outer_load_update(plant, plant->segment_u_a, plant->filter_pole * (plant->u - x[0]), x[2]);
    /* a torque that jumped between steps breaks the gimbal away at once */
    if (plant->sticks && plant->slip == STUCK) {
        double torque = static_torque(plant, x);
        if (!friction_holds(plant, torque)) plant->slip = torque > 0 ? 1 : -1;
    }
}

/* the end of an internal step (nonlinear.py _constrain): a stuck gimbal stays where it
 * stuck; a sliding one whose rate passed zero unsplit (within 1e-9 of the step's ends)
 * stops there, so that its friction state never stays opposite to its rate */
void nonlinear_constrain(Plant *plant, double *x)
{
    if (!plant->sticks) return;
    if (plant->slip == STUCK) { x[2] = 0.0; x[3] = plant->stuck_at; }
    else if (plant->slip * x[2] < 0.0) stop_sliding(plant, x);
}

double nonlinear_forcing(Plant *plant, const double *x)
{
    const PlantParams *p = &plant->p;
    int slip = plant->slip;
    if (plant->sticks && slip == STUCK) return 0.0;
    double u_a = plant->gate_open ? x[0] : 0.0, omega = x[2], theta = x[3];
    int rate_band = PLANT_REGION_RATE(plant->region), stop = PLANT_REGION_STOP(plant->region);
    double stop_torque = 0.0;
    if (stop != 1)  /* beyond a limit switch, (3.11) */
        stop_torque = plant_limit_stop_torque(theta, omega, p->lower, p->upper,
                                              p->stop_stiffness, p->stop_damping, stop == 0);
    double torque = load_torque(plant, u_a, omega, rate_band) - stop_torque;
    if (p->effects & HAS_TORQUE) torque += effects_torque(plant, theta, omega) + plant->time_torque;
    if (plant->sticks) torque -= slip * friction_sliding(plant, omega);
    return torque / p->J;
}

void nonlinear_reset(Plant *plant, double position)
{
    plant->x[0] = plant->x[1] = plant->x[2] = 0.0;
    plant->x[3] = position;
    plant->u = 0.0;
    if (plant->load == LOAD_OUTER) outer_load_reset(plant);
    plant->slip = STUCK;
    plant->stuck_at = position;
    if (plant->sticks) {
        plant->gate_open = 0;
        double torque = static_torque(plant, plant->x);
        plant->slip = friction_holds(plant, torque) ? STUCK : torque > 0 ? 1 : -1;
    }
}

int nonlinear_extra_size(const Plant *plant)
{
    return (plant->load == LOAD_OUTER ? 4 : 0) + (plant->sticks ? 1 : 0);
}

void nonlinear_get_extra(const Plant *plant, double *out)
{
    int k = 0;
    if (plant->load == LOAD_OUTER)
        for (int i = 0; i < 4; i++) out[k++] = plant->load_t[i];
    if (plant->sticks) out[k++] = plant->slip;
}

int nonlinear_set_extra(Plant *plant, const double *state, int size)
{
    if (size != nonlinear_extra_size(plant))
        return plant_fail(plant, "%d state entries of the load and friction, expected %d", size,
                          nonlinear_extra_size(plant));
    int k = 0;
    if (plant->load == LOAD_OUTER)
        for (int i = 0; i < 4; i++) plant->load_t[i] = state[k++];
    if (plant->sticks) {
        plant->slip = (int)state[k++];
        plant->stuck_at = plant->x[3];
    }
    return 0;
}
