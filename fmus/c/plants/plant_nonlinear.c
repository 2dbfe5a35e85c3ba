/* The non-linear gimbal models (models/nonlinear.py): input filter, dead zone, DC motor
 * (3.1)-(3.2), end stops (3.11), a load torque T_LG ((3.16)-(3.19) inner, (3.27)-(3.29)
 * outer, or none in the calibration base model), stick-slip friction and the effects.
 * State [u_f, i_a, omega, theta]; the torques of (3.10) are the forcing of the rate row. */
#include <math.h>
#include <string.h>

#include "plant_internal.h"

enum { LOAD_NONE = 0, LOAD_INNER = 1, LOAD_OUTER = 2 };
#define STUCK 0
#define NO_EDGE (-1)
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
    /* whether the load torque has rate edges to slide on (nonlinear.py slides) */
    plant->slides = plant->load == LOAD_OUTER || (plant->load == LOAD_INNER && p->n_t0_edges > 0);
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
    for (int pinned = 0; pinned < 1 + (plant->sticks || plant->slides); pinned++)
        for (int g = 0; g < 2; g++) {
            double A[PLANT_MAX_STATES][PLANT_MAX_STATES] = {{0.0}};
            A[0][0] = -a;                          /* (3.13)/(3.24) */
            A[1][0] = g ? 1.0 / L : 0.0;           /* (3.1c), u_a = u_f */
            A[1][1] = -R / L;
            A[1][2] = -K / L;
            if (!pinned) {
                A[2][1] = K / J;                   /* (3.1d) without T_L */
                A[2][2] = -B / J;
            } else {
                /* pinned: domega/dt = omega_p - omega, its forcing omega_p (the row keeps
                 * the eigenvalues distinct), the rate restored exactly after each step */
                A[2][2] = -1.0;
            }
            A[3][2] = 1.0;                         /* (3.3) */
            int rc = plant_make_part(plant, g + 2 * pinned, A);
            if (rc != 0) return rc;
        }
    return 0;
}

int nonlinear_mode(const Plant *plant)
{
    return plant->gate_open + (plant->pinned ? 2 : 0);
}

static int stop_band(const Plant *plant, double theta)
{
    return theta < plant->p.lower ? 0 : theta > plant->p.upper ? 2 : 1;
}

/* every torque on the gimbal but friction's and, without with_load, the load's, at x with
 * the rate omega, in the stop band of x (nonlinear.py _held_torque) */
static double held_torque(const Plant *plant, const double *x, double omega, int with_load)
{
    const PlantParams *p = &plant->p;
    double u_a = plant->gate_open ? x[0] : 0.0, theta = x[3];
    double torque = p->K * x[1] - p->B * omega;
    if (with_load) torque += load_torque(plant, u_a, omega, PLANT_NO_BAND);
    if (!(p->lower <= theta && theta <= p->upper))
        torque -= plant_limit_stop_torque(theta, omega, p->lower, p->upper, p->stop_stiffness,
                                          p->stop_damping, -1);
    if (p->effects & HAS_TORQUE) torque += effects_torque(plant, theta, omega) + plant->time_torque;
    return torque;
}

/* every torque on the gimbal but friction, at rest at x */
static double static_torque(const Plant *plant, const double *x)
{
    return held_torque(plant, x, 0.0, 1);
}

/* T_o of a gimbal on a rate edge at `rate`: every torque but the load's, sliding friction
 * included (nonlinear.py _torque_on_edge) */
static double torque_on_edge(const Plant *plant, const double *x, double rate)
{
    double torque = held_torque(plant, x, rate, 0);
    if (plant->sticks) torque -= plant->slip * friction_sliding(plant, rate);
    return torque;
}

/* T_o: every torque on the pinned gimbal but the pinning law's, at the pinned rate
 * (nonlinear.py pinned_torque); on an edge its negative is the load's equivalent torque */
static double pinned_torque(const Plant *plant, const double *x)
{
    if (plant->edge == NO_EDGE) return static_torque(plant, x);
    return torque_on_edge(plant, x, plant->pin_rate);
}

/* the interval of T_o the load holds on the rate edge `edge` at `rate`: the negated
 * one-sided load torques just below and just above it */
static void edge_limits(const Plant *plant, int edge, double rate, double *lo, double *hi)
{
    double u_a = plant->gate_open ? plant->segment_u_a : 0.0;
    *lo = -load_torque(plant, u_a, rate, edge);
    *hi = -load_torque(plant, u_a, rate, edge + 1);
}

/* the interval of T_o the pinning law holds: +-F_break stuck, edge_limits on an edge */
static void pin_limits(const Plant *plant, double *lo, double *hi)
{
    if (plant->edge == NO_EDGE) {
        *lo = -friction_breakaway(plant);
        *hi = friction_breakaway(plant);
    } else {
        edge_limits(plant, plant->edge, plant->pin_rate, lo, hi);
    }
}

/* friction holds up to and including F_break, the load on an edge strictly inside */
static int pin_holds(const Plant *plant, double torque, double lo, double hi)
{
    if (plant->edge == NO_EDGE) return friction_holds(plant, torque);
    return lo < torque && torque < hi;
}

/* after the friction state or the edge changed (nonlinear.py _pin_changed) */
static void pin_changed(Plant *plant)
{
    int stuck = plant->sticks && plant->slip == STUCK;
    if (plant->edge == NO_EDGE) plant->pin_rate = 0.0;
    plant->pinned = stuck || plant->edge != NO_EDGE;
}

int nonlinear_region(Plant *plant, const double *x)
{
    const double *edges;
    int n;
    nonlinear_edges(plant, plant->gate_open, &edges, &n);
    int rate = plant_bisect_right(edges, n, x[2]), stop = stop_band(plant, x[3]);
    if (!plant->sticks && !plant->pinned) return PLANT_REGION(rate, stop, 0);
    if (plant->pinned) {
        double torque = pinned_torque(plant, x), lo, hi;
        pin_limits(plant, &lo, &hi);
        int held = pin_holds(plant, torque, lo, hi) ? 0 : torque > 0.5 * (lo + hi) ? 2 : -2;
        if (plant->edge == NO_EDGE) return PLANT_REGION(rate, stop, held);
        return PLANT_REGION(plant->edge + 1, stop, held);
    }
    int slip = plant->slip;
    return PLANT_REGION(rate, stop, slip * x[2] >= 0.0 ? slip : -slip);
}

/* the first fraction where an end of the travel is met (the upper end is left upwards
 * from theta = upper) */
static double travel_fraction(const Plant *plant, const double *x0, const double *x1)
{
    double first = 1.0, v0 = x0[3], v1 = x1[3], lower = plant->p.lower, upper = plant->p.upper;
    if (v0 != v1) {
        double low = v0 < v1 ? v0 : v1, high = v0 < v1 ? v1 : v0;
        if (low < lower && lower <= high) {
            double f = (lower - v0) / (v1 - v0);
            if (f < first) first = f;
        }
        if (low <= upper && upper < high) {
            double f = (upper - v0) / (v1 - v0);
            if (f < first) first = f;
        }
    }
    return first;
}

static double generic_switch_fraction(const Plant *plant, const double *x0, const double *x1)
{
    double first = 1.0;
    const double *edges;
    int n;
    nonlinear_edges(plant, plant->gate_open, &edges, &n);
    double v0 = x0[2], v1 = x1[2];
    if (v0 != v1) {
        double low = v0 < v1 ? v0 : v1, high = v0 < v1 ? v1 : v0;
        for (int j = 0; j < n; j++)
            if (low < edges[j] && edges[j] <= high) {
                double f = (edges[j] - v0) / (v1 - v0);
                if (f < first) first = f;
            }
    }
    double travel = travel_fraction(plant, x0, x1);
    return travel < first ? travel : first;
}

double nonlinear_switch_fraction(Plant *plant, const double *x0, const double *x1)
{
    if (!plant->sticks && !plant->pinned) return generic_switch_fraction(plant, x0, x1);
    if (plant->pinned) {
        /* the pinned torque reaches an end of its interval (linear in between); on an edge
         * the position moves and may also meet an end of the travel */
        plant->event_is_friction = 1;
        double t0 = pinned_torque(plant, x0), t1 = pinned_torque(plant, x1), lo, hi;
        pin_limits(plant, &lo, &hi);
        double limit = t1 > 0.5 * (lo + hi) ? hi : lo;
        if (plant->edge == NO_EDGE) return t1 != t0 ? (limit - t0) / (t1 - t0) : 1.0;
        double first = travel_fraction(plant, x0, x1);
        if (pin_holds(plant, t1, lo, hi) || t1 == t0) return first;
        double f = (limit - t0) / (t1 - t0);
        return f < first ? f : first;
    }
    int slip = plant->slip;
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

/* the pinning law lets go at x under the pinned torque: the gimbal moves the way the
 * torque pushes; stuck, friction breaks away; on an edge the gimbal leaves it, downwards
 * from one ulp below (nonlinear.py _release) */
static void release(Plant *plant, double *x, double torque)
{
    double lo, hi;
    pin_limits(plant, &lo, &hi);
    int up = torque > 0.5 * (lo + hi);
    if (plant->edge == NO_EDGE) {
        plant->slip = up ? 1 : -1;
    } else {
        if (!up) x[2] = nextafter(plant->pin_rate, -INFINITY);
        plant->edge = NO_EDGE;
    }
    pin_changed(plant);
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
    pin_changed(plant);
}

/* the pinned gimbal at x let go if the pinning law no longer holds its pinned torque
 * (nonlinear.py _release_unless_held) */
static void release_unless_held(Plant *plant, double *x)
{
    double torque = pinned_torque(plant, x), lo, hi;
    pin_limits(plant, &lo, &hi);
    if (!pin_holds(plant, torque, lo, hi)) release(plant, x, torque);
}

/* `region` with the gimbal's friction state: the band or end stop it met, the state going on */
static int with_slip(const Plant *plant, int region)
{
    return PLANT_REGION(PLANT_REGION_RATE(region), PLANT_REGION_STOP(region), plant->slip);
}

/* the region a gimbal at rest at x enters as it slides in its friction state's direction
 * (nonlinear.py _region_from_rest) */
static int region_from_rest(const Plant *plant, const double *x)
{
    return PLANT_REGION(band_at_rest(plant, plant->slip), stop_band(plant, x[3]), plant->slip);
}

/* an event of the pinned gimbal at x (nonlinear.py _cross_pinned) */
static int cross_pinned(Plant *plant, double *x)
{
    int region;
    x[2] = plant->pin_rate;
    if (plant->edge == NO_EDGE) { /* break-away */
        x[3] = plant->stuck_at;
        release(plant, x, static_torque(plant, x));
        region = region_from_rest(plant, x);
    } else {
        release_unless_held(plant, x);
        region = nonlinear_region(plant, x);
        if (plant->sticks && !plant->pinned)  /* the friction state goes on */
            region = with_slip(plant, region);
    }
    plant->region = region;
    return region;
}

/* at a located crossing of a rate edge (x just past it): the gimbal slides on the edge if
 * both one-sided torques point into it (nonlinear.py _slide_onto_edge); returns the
 * region, x's rate set to the edge's, or -1 */
static int slide_onto_edge(Plant *plant, double *x)
{
    const double *edges;
    int n;
    nonlinear_edges(plant, plant->gate_open, &edges, &n);
    int old = PLANT_REGION_RATE(plant->region), now = plant_bisect_right(edges, n, x[2]);
    if (now - old != 1 && old - now != 1) return -1;
    int edge = old < now ? old : now;
    double rate = edges[edge], y[PLANT_MAX_STATES], lo, hi;
    /* friction's own rest state owns the rate 0 */
    if (plant->sticks && rate == 0.0) return -1;
    memcpy(y, x, sizeof y);
    y[2] = rate;
    edge_limits(plant, edge, rate, &lo, &hi);
    double torque = torque_on_edge(plant, y, rate);
    if (!(lo < torque && torque < hi)) return -1;
    plant->edge = edge;
    plant->pin_rate = rate;
    pin_changed(plant);
    x[2] = rate;
    plant->region = nonlinear_region(plant, x);
    return plant->region;
}

int nonlinear_cross(Plant *plant, double *x, const double *x1)
{
    int region;
    if (plant->pinned) return cross_pinned(plant, x);
    if (!(plant->sticks && plant->event_is_friction)) {
        if (plant->slides) {
            region = slide_onto_edge(plant, x);
            if (region >= 0) return region;
        }
        region = nonlinear_region(plant, x1);
        if (plant->sticks)  /* a band or an end stop: the friction state goes on */
            region = with_slip(plant, region);
        plant->region = region;
        return region;
    }
    stop_sliding(plant, x); /* the rate passes 0 */
    region = region_from_rest(plant, x);
    plant->region = region;
    return region;
}

int nonlinear_has_substep_hook(const Plant *plant)
{
    return plant->load == LOAD_OUTER || plant->sticks || plant->pinned;
}

void nonlinear_on_substep(Plant *plant, double *x)
{
    /* (3.28): the band is the segment's, the conditions use the step's start */
    if (plant->load == LOAD_OUTER)
        outer_load_update(plant, plant->segment_u_a, plant->filter_pole * (plant->u - x[0]), x[2]);
    if (!plant->pinned) return;
    if (plant->edge != NO_EDGE) {
        const double *edges;
        int n;
        nonlinear_edges(plant, plant->gate_open, &edges, &n);
        if (!(plant->edge < n && edges[plant->edge] == plant->pin_rate)) {
            /* the edge is gone (the dead-zone gate switched the law): free again */
            plant->edge = NO_EDGE;
            pin_changed(plant);
            return;
        }
    }
    /* a torque that jumped between steps lets go of the pinned gimbal at once */
    release_unless_held(plant, x);
}

/* the end of an internal step (nonlinear.py _constrain): a pinned gimbal has its pinned
 * rate, a stuck one its position where it stuck; a sliding one whose rate passed zero
 * unsplit (within 1e-9 of the step's ends) stops there, so that its friction state never
 * stays opposite to its rate */
void nonlinear_constrain(Plant *plant, double *x)
{
    if (plant->pinned) {
        x[2] = plant->pin_rate;
        if (plant->edge == NO_EDGE) x[3] = plant->stuck_at;
    } else if (plant->sticks && plant->slip * x[2] < 0.0) {
        stop_sliding(plant, x);
    }
}

double nonlinear_forcing(Plant *plant, const double *x)
{
    const PlantParams *p = &plant->p;
    if (plant->pinned) return plant->pin_rate;  /* domega/dt = omega_p - omega */
    double u_a = plant->gate_open ? x[0] : 0.0, omega = x[2], theta = x[3];
    int rate_band = PLANT_REGION_RATE(plant->region), stop = PLANT_REGION_STOP(plant->region);
    double stop_torque = 0.0;
    if (stop != 1)  /* beyond a limit switch, (3.11) */
        stop_torque = plant_limit_stop_torque(theta, omega, p->lower, p->upper,
                                              p->stop_stiffness, p->stop_damping, stop == 0);
    double torque = load_torque(plant, u_a, omega, rate_band) - stop_torque;
    if (p->effects & HAS_TORQUE) torque += effects_torque(plant, theta, omega) + plant->time_torque;
    if (plant->sticks) torque -= plant->slip * friction_sliding(plant, omega);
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
    plant->edge = NO_EDGE;
    if (plant->sticks) {
        plant->gate_open = 0;
        double torque = static_torque(plant, plant->x);
        plant->slip = friction_holds(plant, torque) ? STUCK : torque > 0 ? 1 : -1;
    }
    pin_changed(plant);
}

int nonlinear_extra_size(const Plant *plant)
{
    return (plant->load == LOAD_OUTER ? 4 : 0) + (plant->sticks ? 1 : 0) + (plant->slides ? 1 : 0);
}

void nonlinear_get_extra(const Plant *plant, double *out)
{
    int k = 0;
    if (plant->load == LOAD_OUTER)
        for (int i = 0; i < 4; i++) out[k++] = plant->load_t[i];
    if (plant->sticks) out[k++] = plant->slip;
    if (plant->slides) out[k++] = plant->edge;
}

int nonlinear_set_extra(Plant *plant, const double *state, int size)
{
    if (size != nonlinear_extra_size(plant))
        return plant_fail(plant, "%d state entries of the load, friction and slide, expected %d",
                          size, nonlinear_extra_size(plant));
    int k = 0;
    if (plant->load == LOAD_OUTER)
        for (int i = 0; i < 4; i++) plant->load_t[i] = state[k++];
    if (plant->sticks) {
        plant->slip = (int)state[k++];
        plant->stuck_at = plant->x[3];
    }
    if (plant->slides) {
        plant->edge = (int)state[k++];
        /* the edge's rate is the rate the state holds (nonlinear.py _set_extra_state) */
        plant->pin_rate = plant->x[2];
    }
    pin_changed(plant);
    return 0;
}
