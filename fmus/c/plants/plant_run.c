/* The plants for hosts that call them from another language (models/compiled.py, the
 * ctypes binding that the pythonfmu plant FMUs and the calibration's fitting simulator
 * use): a step that returns the outputs in the same call, and whole sampled runs of many
 * parameter sets in one call. A call across the binding costs more than a plant's step,
 * so these keep the calls few; the physics is plant_step's.
 *
 * No allocation: the caller passes the Plant to work in and every buffer. */
#include <math.h>

#include "plant_internal.h"

int plant_step_outputs(Plant *plant, double *out, double voltage, double dt)
{
    int rc = plant_step(plant, voltage, dt);
    out[0] = plant_position(plant);
    out[1] = plant_rate(plant);
    out[2] = plant_current(plant);
    out[3] = plant_applied_voltage(plant);
    return rc;
}

/* the voltage reaching the input filter just before sample k: the command of row
 * floor(k - delay / dt) held by the zero-order hold (0 V before the run) */
static double filter_input(const Plant *plant, const double *voltage, int n, int k, double dt)
{
    double delay = plant->p.effects & PLANT_EFFECT_INPUT_DELAY ? plant->p.input_delay : 0.0;
    double row = floor((double)k - delay / dt - 1e-9);
    if (row < 0.0) return 0.0;
    return voltage[row < n ? (int)row : n - 1];
}

static void record(const Plant *plant, const double *voltage, int n, int k, double dt,
                   double *out)
{
    out[0] = plant_position(plant);
    out[1] = plant_rate(plant);
    out[2] = plant->x[0];
    out[3] = k > 0 ? filter_input(plant, voltage, n, k, dt) : 0.0;
}

int plant_run_sets(Plant *work, int kind, const PlantParams *sets, int n_sets, int n_runs,
                   int n_samples, double dt, const double *voltage, const double *start,
                   double *out, int *status)
{
    int failed = 0;
    for (int s = 0; s < n_sets; s++)
        for (int r = 0; r < n_runs; r++) {
            int t = s * n_runs + r;
            const double *u = voltage + (long)r * n_samples;
            double *o = out + (long)t * n_samples * PLANT_RUN_OUTPUTS;
            int k = 0, rc = plant_init(work, kind, &sets[s]);
            if (rc == 0) rc = plant_reset(work, start[r]);
            if (rc == 0) {
                record(work, u, n_samples, 0, dt, o);
                for (k = 1; k < n_samples; k++) {
                    rc = plant_step(work, u[k - 1], dt);
                    if (rc != 0) break;
                    record(work, u, n_samples, k, dt, o + (long)k * PLANT_RUN_OUTPUTS);
                }
            }
            status[t] = rc;
            if (rc != 0) {
                failed++;
                for (int j = 0; j < n_samples * PLANT_RUN_OUTPUTS; j++) o[j] = NAN;
            }
        }
    return failed;
}
