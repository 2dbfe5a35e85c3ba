/* Stick-slip friction (models/friction.py) and the torques of the effects
 * (models/effects.py). */
#include <math.h>

#include "plant_internal.h"

#ifndef M_E
#define M_E 2.7182818284590452354
#endif

/* F_break = Fc + Fs, the largest torque friction holds at rest */
double friction_breakaway(const Plant *plant)
{
    return plant->p.coulomb + plant->p.stribeck_torque;
}

/* sliding friction magnitude Fc + Fs exp(-(omega/ws)^2) */
double friction_sliding(const Plant *plant, double omega)
{
    const PlantParams *p = &plant->p;
    if (p->stribeck_torque == 0.0) return p->coulomb;
    double ratio = omega / p->stribeck_velocity;
    return p->coulomb + p->stribeck_torque * exp(-ratio * ratio);
}

/* largest |d sliding / d omega|, at omega = ws / sqrt(2) */
double friction_slope(const Plant *plant)
{
    return plant->p.stribeck_torque * sqrt(2.0 / M_E) / plant->p.stribeck_velocity;
}

int friction_holds(const Plant *plant, double torque)
{
    double b = friction_breakaway(plant);
    return -b <= torque && torque <= b;
}

/* harness spring -k (theta - theta0), torque bias, cogging A sin(n theta + phi) */
double effects_torque(const Plant *plant, double theta, double omega)
{
    const PlantParams *p = &plant->p;
    double total = 0.0;
    (void)omega;
    if (p->effects & PLANT_EFFECT_HARNESS_SPRING)
        total -= p->spring_stiffness * (theta - p->spring_rest);
    if (p->effects & PLANT_EFFECT_TORQUE_BIAS) total += p->bias_torque;
    if (p->effects & PLANT_EFFECT_COGGING)
        total += p->cogging_amplitude * sin(p->cogging_cycles * theta + p->cogging_phase);
    return total;
}

/* vibration A sin(2 pi f t + phi) */
double effects_time_torque(const Plant *plant, double t)
{
    const PlantParams *p = &plant->p;
    if (!(p->effects & PLANT_EFFECT_VIBRATION)) return 0.0;
    return p->vibration_amplitude *
           sin(2.0 * M_PI * p->vibration_frequency * t + p->vibration_phase);
}

/* largest |d torque / d theta| of the torque effects */
double effects_stiffness(const Plant *plant)
{
    const PlantParams *p = &plant->p;
    double k = p->effects & PLANT_EFFECT_HARNESS_SPRING ? p->spring_stiffness : 0.0;
    double a = p->effects & PLANT_EFFECT_COGGING ? p->cogging_amplitude * p->cogging_cycles : 0.0;
    return fabs(k) + fabs(a);
}
