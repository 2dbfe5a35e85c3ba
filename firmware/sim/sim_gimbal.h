/* The simulated gimbals behind the HAL of the posix and emulated ports: the C plants the C
 * FMUs step (fmus/c/plants, the non-linear model of each axis with the parameter files'
 * values), driven by the held drive voltages and integrated up to the moment a sensor is
 * read, and the sensor chain a real board has: an encoder with the parameter file's counts
 * per revolution, a current converter with its resolution and full scale, and limit
 * switches a margin beyond each end of the travel.
 *
 * Not part of the core: this side uses the C library and libm (newlib on the ARM ports). */
#ifndef GIMBAL_SIM_GIMBAL_H
#define GIMBAL_SIM_GIMBAL_H

#include <stdbool.h>
#include <stdint.h>

#include "hal.h"

/* Power-on at now_us: each gimbal at rest at initial[axis] (rad); NaN: mid-travel.
 * Returns 0, or -1 with *why saying what is wrong (a position outside the travel). */
int sim_init(const double initial[HAL_AXES], uint32_t now_us, const char **why);

/* Integrate both plants up to now_us with the drive voltages held. */
void sim_advance(uint32_t now_us);

/* The board constants of the simulated rig (from the parameter files). */
const HalBoard *sim_board(void);

/* The drives and the sensors at now_us (each integrates up to it first). */
void sim_drive_set(unsigned axis, float volts, uint32_t now_us);
void sim_drive_enable(bool on, uint32_t now_us);
int32_t sim_encoder_counts(unsigned axis, uint32_t now_us);
int16_t sim_current_counts(unsigned axis, uint32_t now_us);
bool sim_limit_switch(unsigned axis, uint32_t now_us);

/* The e-stop input of the simulated rig (hal_estop_pressed). */
extern volatile bool sim_estop;

/* The true position (rad) and current (A), for diagnostics. */
double sim_position(unsigned axis);
double sim_current(unsigned axis);

#endif
