/* The drive and sensor functions of hal.h on the simulated gimbals (sim_gimbal.h), shared
 * by the posix and emulated ports; each reads the port's hal_time_us(). The e-stop input
 * is sim_estop, which a port may set (the posix port toggles it on SIGUSR1). */
#include "hal.h"
#include "sim_gimbal.h"

volatile bool sim_estop;

const HalBoard *hal_board(void) { return sim_board(); }

void hal_drive_set(unsigned axis, float volts) { sim_drive_set(axis, volts, hal_time_us()); }

void hal_drive_enable(bool on) { sim_drive_enable(on, hal_time_us()); }

int32_t hal_encoder_counts(unsigned axis) { return sim_encoder_counts(axis, hal_time_us()); }

int16_t hal_current_counts(unsigned axis) { return sim_current_counts(axis, hal_time_us()); }

bool hal_limit_switch(unsigned axis) { return sim_limit_switch(axis, hal_time_us()); }

bool hal_estop_pressed(void) { return sim_estop; }
