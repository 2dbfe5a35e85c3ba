/* The linear (3.23)/(3.33) and simplified non-linear (3.20)-(3.22)/(3.30)-(3.32) models
 * (models/simplified.py): input filter -> (gain function) -> low-pass -> integrator, the
 * position held inside the travel. State [u_f, w, theta]. */
#include <math.h>

#include "plant_internal.h"

int filtered_init(Plant *plant)
{
    const PlantParams *p = &plant->p;
    int linear = plant->kind == PLANT_LINEAR;
    double a = plant->filter_pole;
    plant->n = 3;
    plant->lowpass_pole = 2.0 * M_PI * (linear ? p->linear_lowpass_hz : p->simplified_lowpass_hz);
    if (!(p->R > 0)) return plant_fail(plant, "motor.R must be positive");
    if (!(plant->lowpass_pole > 0))
        return plant_fail(plant, "%s.lowpass_hz must be positive", linear ? "linear" : "simplified");
    if (!(p->dead_zone >= 0) && !linear) return plant_fail(plant, "input.dead_zone must be >= 0");
    if (p->effects & (PLANT_EFFECT_HARNESS_SPRING | PLANT_EFFECT_TORQUE_BIAS |
                      PLANT_EFFECT_STRIBECK_FRICTION | PLANT_EFFECT_COGGING | PLANT_EFFECT_VIBRATION))
        return plant_fail(plant, "the torque effects need a model with a torque balance; "
                          "the %s model has none", linear ? "linear" : "simplified");
    /* linear: exact for any interval, one step per interval (models/simplified.py) */
    plant->max_step = linear ? INFINITY : p->max_step;
    if (!(plant->max_step > 0)) return plant_fail(plant, "max_step must be positive");
    plant->forcing_index = 1;
    plant->input_vector[0] = a;
    plant->input_vector[1] = plant->input_vector[2] = 0.0;
    /* no dead zone in the linear model (3.23)/(3.33) */
    plant->n_levels = 0;
    if (!linear && p->dead_zone > 0.0) plant->levels[plant->n_levels++] = p->dead_zone;
    double c = plant->lowpass_pole;
    double A[PLANT_MAX_STATES][PLANT_MAX_STATES] = {{0.0}};
    A[0][0] = -a;                                  /* (3.13)/(3.24) */
    A[1][0] = linear ? c * p->linear_gain : 0.0;   /* (3.23)/(3.33): gain G */
    A[1][1] = -c;                                  /* (3.21)/(3.31) low-pass */
    A[2][1] = 1.0;                                 /* the integrator 1/s */
    for (int g = 0; g < 2; g++) {
        int rc = plant_make_part(plant, g, A);
        if (rc != 0) return rc;
    }
    return 0;
}

/* (3.22)/(3.32): gamma = gain(u_a) u_a, the gain held at its domain's edges */
static double gamma_of(const Plant *plant, double u_a)
{
    if (u_a > 0.0) return plant_poly(&plant->p.gain_positive, u_a) * u_a;
    if (u_a < 0.0) return plant_poly(&plant->p.gain_negative, u_a) * u_a;
    return 0.0;
}

double filtered_forcing(Plant *plant, const double *x)
{
    if (plant->kind == PLANT_LINEAR) return 0.0;
    return plant->gate_open ? plant->lowpass_pole * gamma_of(plant, x[0]) : 0.0;
}

/* the mechanical stops (Sect. 2.2): position held in the travel, the rate zeroed */
void filtered_constrain(Plant *plant, double *x)
{
    double theta = x[2], w = x[1];
    if (theta < plant->p.lower && w <= 0.0) { x[1] = 0.0; x[2] = plant->p.lower; }
    else if (theta > plant->p.upper && w >= 0.0) { x[1] = 0.0; x[2] = plant->p.upper; }
}

void filtered_reset(Plant *plant, double position)
{
    plant->x[0] = 0.0;
    plant->x[1] = 0.0;
    plant->x[2] = position;
    plant->u = 0.0;
}

/* the quasi-static armature current (u_a - K w)/R of (3.1c) with L -> 0 */
double filtered_current(const Plant *plant)
{
    return (plant_applied_voltage(plant) - plant->p.K * plant->x[1]) / plant->p.R;
}
