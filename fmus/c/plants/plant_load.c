/* The load torques T_LG of the non-linear models (models/nonlinear.py), acting with the
 * motor torque (the sign reconstruction of models/nonlinear.py's notes). */
#include "plant_internal.h"

/* (3.16): T_LG = t0(u_a) omega^2 + t1(u_a) u_a; t0 from (3.17), with no voltage from the
 * rate bands of (3.18) (band: frozen band index, or PLANT_NO_BAND: the band of omega);
 * t1 the cubic (3.19), the product held at the edge of its domain. */
double inner_load_torque(const Plant *plant, double u_a, double omega, int band)
{
    const PlantParams *p = &plant->p;
    if (u_a > 0.0) {
        double u = plant_poly_edge_argument(&p->t1_positive, u_a);
        return p->t0_positive * omega * omega + plant_poly(&p->t1_positive, u) * u;
    }
    if (u_a < 0.0) {
        double u = plant_poly_edge_argument(&p->t1_negative, u_a);
        return p->t0_negative * omega * omega + plant_poly(&p->t1_negative, u) * u;
    }
    /* (3.18): band k covers [edges[k-1], edges[k]) */
    double w = band == PLANT_NO_BAND
                   ? p->t0_values[plant_bisect_right(p->t0_edges, p->n_t0_edges, omega)]
                   : p->t0_values[band];
    return w * omega * omega;
}

/* (3.27): with voltage t5 (omega < 0) or t6 omega; without, t1 omega + t2 below the rate
 * threshold, t3 omega^2 + t7 omega + t4 above it and a linear brake reaching the hold
 * torque at the threshold in between (band: 0, 1, 2 as the rate edges, or PLANT_NO_BAND) */
double outer_load_torque(const Plant *plant, double u_a, double omega, int band)
{
    const PlantParams *p = &plant->p;
    const double *t = plant->load_t; /* t2, t4, t5, t6 */
    double thr = p->rate_threshold;
    if (u_a != 0.0) {
        int negative = band == PLANT_NO_BAND ? omega < 0.0 : band == 0;
        return negative ? t[2] : t[3] * omega;
    }
    if (band == PLANT_NO_BAND) band = omega <= -thr ? 0 : omega >= thr ? 2 : 1;
    if (band == 0) return p->outer_t1 * omega + t[0];
    if (band == 2) return (p->outer_t3 * omega + p->outer_t7) * omega + t[1];
    return -plant->hold_damping * omega;
}

/* (3.29): [t2, t4, t5, t6] of the band of |u_a|, band k covering (edges[k-1], edges[k]] */
static void outer_band_row(Plant *plant, double u, double *row)
{
    const PlantParams *p = &plant->p;
    int band = plant_bisect_left(p->band_edges, p->n_band_edges, u);
    for (int i = 0; i < 4; i++) row[i] = p->band_rows[4 * band + i];
}

/* the schedule memory forgotten: the values of the lowest band */
void outer_load_reset(Plant *plant) { outer_band_row(plant, 0.0, plant->load_t); }

/* (3.28): choose [t2, t4, t5, t6] for the next internal step */
void outer_load_update(Plant *plant, double u_a, double du_dt, double omega)
{
    const PlantParams *p = &plant->p;
    double *t = plant->load_t;
    if (du_dt > p->rising_rate && omega < -p->rate_threshold) {
        t[1] = p->rising_row[1]; t[2] = p->rising_row[2]; t[3] = p->rising_row[3];
    } else if (du_dt < p->falling_rate && omega > p->rate_threshold) {
        t[0] = p->falling_row[0]; t[2] = p->falling_row[2]; t[3] = p->falling_row[3];
    } else {
        outer_band_row(plant, u_a < 0.0 ? -u_a : u_a, t);
    }
}
