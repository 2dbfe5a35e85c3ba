/* The simulated gimbals (sim_gimbal.h). */
#include "sim_gimbal.h"

#include <math.h>

#include "gimbal_params.h"
#include "plant.h"
#include "rig_board.h"

#define TWO_PI 6.28318530717958647692
/* The integration grid (us): the plants advance in steps of this length, a drive output
 * that changes splits the step there (the grid restarts at the change), and a sensor read
 * between two grid points carries the position on at its rate. One grid step costs about
 * as much as one of the C FMU's internal steps, whatever its length; on an emulated
 * Cortex-M, where a double is done in software, the C FMU's 1 ms would take most of the
 * CPU (docs/firmware.md: the cost, and what the longer step changes). */
#ifndef SIM_GRID_US
#define SIM_GRID_US 2500u
#endif
/* a drive change this soon after the last split (us) acts from that split */
#define SIM_MIN_SPLIT_US 20u

typedef struct {
    Plant plant;
    double voltage;          /* V, the drive's output while enabled */
    double rad_per_count;
    double amps_per_count;
    int16_t full_scale;      /* current counts */
    double switch_lower, switch_upper;   /* rad: where the limit switches close */
} SimAxis;

static SimAxis axes[HAL_AXES];
static bool enabled;
/* a drive change not yet integrated through (sim_advance) */
static struct {
    bool pending;
    uint32_t at_us;
    double voltage[HAL_AXES];
    bool enabled;
} change;
static uint32_t sim_us;      /* device time the plants are integrated to */

static const HalBoard board = RIG_BOARD(FW_DEVICE_ID);   /* the port's id, from the build */

const HalBoard *sim_board(void) { return &board; }

static void set_axis(SimAxis *a, double counts, double lsb, double limit, double margin,
                     double lower, double upper)
{
    a->rad_per_count = TWO_PI / counts;
    a->amps_per_count = lsb;
    a->full_scale = (int16_t)floor(limit / lsb + 1e-9);
    a->switch_lower = lower - margin;
    a->switch_upper = upper + margin;
    a->voltage = 0.0;
}

int sim_init(const double initial[HAL_AXES], uint32_t now_us, const char **why)
{
    set_axis(&axes[0], INNER_SENSORS_ENCODER_COUNTS, INNER_SENSORS_CURRENT_LSB,
             INNER_DRIVE_CURRENT_SENSOR_LIMIT, INNER_SENSORS_LIMIT_SWITCH_MARGIN,
             INNER_TRAVEL_LOWER, INNER_TRAVEL_UPPER);
    set_axis(&axes[1], OUTER_SENSORS_ENCODER_COUNTS, OUTER_SENSORS_CURRENT_LSB,
             OUTER_DRIVE_CURRENT_SENSOR_LIMIT, OUTER_SENSORS_LIMIT_SWITCH_MARGIN,
             OUTER_TRAVEL_LOWER, OUTER_TRAVEL_UPPER);
    for (int i = 0; i < HAL_AXES; i++) {
        Plant *plant = &axes[i].plant;
        PlantParams params = *plant_params_thesis(i);
        params.max_step = SIM_GRID_US * 1e-6;
        if (plant_init(plant, PLANT_NONLINEAR, &params) != 0 ||
            plant_reset(plant, isnan(initial[i]) ? 0.5 * (plant->p.lower + plant->p.upper)
                                                 : initial[i]) != 0) {
            *why = plant_error(plant);
            return -1;
        }
    }
    enabled = false;
    change.pending = false;
    sim_us = now_us;
    return 0;
}

/* Whole grid steps up to now_us. The plants' largest internal step (max_step) is the grid
 * step: every grid step is one integrator step with the same cached coefficients. */
static void grid_steps_to(uint32_t now_us)
{
    uint32_t elapsed = now_us - sim_us;
    if (elapsed > 0x80000000u) return;   /* not after the last advance */
    uint32_t steps = elapsed / SIM_GRID_US;
    sim_us += steps * SIM_GRID_US;
    for (uint32_t k = 0; k < steps; k++)
        for (int i = 0; i < HAL_AXES; i++)
            plant_step(&axes[i].plant, enabled ? axes[i].voltage : 0.0, axes[i].plant.p.max_step);
}

/* Exactly up to at_us, where the drive outputs change: the grid restarts there. */
static void split_at(uint32_t at_us)
{
    grid_steps_to(at_us);
    uint32_t rest = at_us - sim_us;
    if (rest < SIM_MIN_SPLIT_US || rest > 0x80000000u) return;
    sim_us = at_us;
    for (int i = 0; i < HAL_AXES; i++)
        plant_step(&axes[i].plant, enabled ? axes[i].voltage : 0.0, rest * 1e-6);
}

/* A drive change is integrated through when the plants next advance past it, not when it
 * is set: a SETPOINT's reply then leaves before the simulation's work for it is done (it
 * changes nothing the device sees: the voltage acts from the moment it was set). */
void sim_advance(uint32_t now_us)
{
    if (change.pending && (int32_t)(now_us - change.at_us) >= 0) {
        split_at(change.at_us);
        for (int i = 0; i < HAL_AXES; i++) axes[i].voltage = change.voltage[i];
        enabled = change.enabled;
        change.pending = false;
    }
    grid_steps_to(now_us);
}

/* Note a drive change at now_us (a change in the last SIM_MIN_SPLIT_US joins it). */
static void change_at(uint32_t now_us)
{
    if (change.pending && now_us - change.at_us >= SIM_MIN_SPLIT_US) sim_advance(now_us);
    if (!change.pending) {
        change.pending = true;
        change.at_us = now_us;
        for (int i = 0; i < HAL_AXES; i++) change.voltage[i] = axes[i].voltage;
        change.enabled = enabled;
    }
}

/* The position at now_us: the last grid step's, carried on at its rate (< one grid step) */
static double position_at(unsigned axis, uint32_t now_us)
{
    sim_advance(now_us);
    const Plant *plant = &axes[axis].plant;
    uint32_t ahead = now_us - sim_us;
    if (ahead > SIM_GRID_US) ahead = 0;
    return plant_position(plant) + plant_rate(plant) * (ahead * 1e-6);
}

void sim_drive_set(unsigned axis, float volts, uint32_t now_us)
{
    double set = change.pending ? change.voltage[axis] : axes[axis].voltage;
    if (set == (double)volts) return;
    change_at(now_us);
    change.voltage[axis] = volts;
}

void sim_drive_enable(bool on, uint32_t now_us)
{
    if (on == (change.pending ? change.enabled : enabled)) return;
    change_at(now_us);
    change.enabled = on;
}

int32_t sim_encoder_counts(unsigned axis, uint32_t now_us)
{
    /* round half to even, as the Python encoder (models/sensors.py) rounds */
    return (int32_t)rint(position_at(axis, now_us) / axes[axis].rad_per_count);
}

int16_t sim_current_counts(unsigned axis, uint32_t now_us)
{
    sim_advance(now_us);
    const SimAxis *a = &axes[axis];
    double counts = rint(plant_current(&a->plant) / a->amps_per_count);
    if (counts > a->full_scale) return a->full_scale;
    if (counts < -a->full_scale) return (int16_t)-a->full_scale;
    return (int16_t)counts;
}

bool sim_limit_switch(unsigned axis, uint32_t now_us)
{
    double position = position_at(axis, now_us);
    return position < axes[axis].switch_lower || position > axes[axis].switch_upper;
}

double sim_position(unsigned axis) { return plant_position(&axes[axis].plant); }
double sim_current(unsigned axis) { return plant_current(&axes[axis].plant); }
