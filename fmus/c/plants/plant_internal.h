/* What the shared frame (plant_common.c) needs from each model, the C side of
 * models/integrator.py's SteppedSystem protocol. */
#ifndef GIMBAL_PLANT_INTERNAL_H
#define GIMBAL_PLANT_INTERNAL_H

#include "plant.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* A region (the branch of a piecewise forcing) as one int:
 * (rate band * 3 + stop band) * 5 + friction state + 2. */
#define PLANT_REGION(rate, stop, slip) (((rate) * 3 + (stop)) * 5 + (slip) + 2)
#define PLANT_REGION_RATE(r) ((r) / 15)
#define PLANT_REGION_STOP(r) (((r) / 5) % 3)
#define PLANT_REGION_SLIP(r) ((r) % 5 - 2)

/* plant_common.c */
double plant_horner(const double *c, int n, double x);
double plant_poly(const PlantPoly *poly, double u);          /* at the clipped argument */
double plant_poly_edge_argument(const PlantPoly *poly, double u);
int plant_bisect_right(const double *edges, int n, double x);
int plant_bisect_left(const double *edges, int n, double x);
double plant_dead_zone_gate(double u_f, double dead_zone);   /* (3.14)/(3.25) */
double plant_limit_stop_torque(double theta, double omega, double lower, double upper,
                               double stiffness, double damping, int engaged_below);
int plant_fail(Plant *plant, const char *fmt, ...);
int plant_make_part(Plant *plant, int mode, double A[PLANT_MAX_STATES][PLANT_MAX_STATES]);

/* plant_filtered.c: linear and simplified models */
int filtered_init(Plant *plant);
double filtered_forcing(Plant *plant, const double *x);
void filtered_constrain(Plant *plant, double *x);
void filtered_reset(Plant *plant, double position);
double filtered_current(const Plant *plant);

/* plant_nonlinear.c: the non-linear models */
int nonlinear_init(Plant *plant);
int nonlinear_mode(const Plant *plant);
double nonlinear_forcing(Plant *plant, const double *x);
int nonlinear_region(Plant *plant, const double *x);
double nonlinear_switch_fraction(Plant *plant, const double *x0, const double *x1);
int nonlinear_cross(Plant *plant, double *x, const double *x1);
int nonlinear_has_substep_hook(const Plant *plant);
void nonlinear_on_substep(Plant *plant, double *x);
void nonlinear_constrain(Plant *plant, double *x);
void nonlinear_reset(Plant *plant, double position);
void nonlinear_edges(const Plant *plant, int gate_open, const double **edges, int *n);
int nonlinear_extra_size(const Plant *plant);
void nonlinear_get_extra(const Plant *plant, double *out);
int nonlinear_set_extra(Plant *plant, const double *state, int size);

/* plant_load.c: the load torques T_LG (3.16)-(3.19), (3.27)-(3.29) */
double inner_load_torque(const Plant *plant, double u_a, double omega, int band);
double outer_load_torque(const Plant *plant, double u_a, double omega, int band);
void outer_load_reset(Plant *plant);
void outer_load_update(Plant *plant, double u_a, double du_dt, double omega);

/* plant_friction.c: stick-slip friction and the effects' torques */
double friction_breakaway(const Plant *plant);
double friction_sliding(const Plant *plant, double omega);
double friction_slope(const Plant *plant);
int friction_holds(const Plant *plant, double torque);
double effects_torque(const Plant *plant, double theta, double omega);
double effects_time_torque(const Plant *plant, double t);
double effects_stiffness(const Plant *plant);

#define PLANT_NO_BAND (-1)

#endif
