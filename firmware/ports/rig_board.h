/* The HalBoard of the rig the gimbal parameter files describe (gimbal_params.h, generated):
 * the encoder, the current sensor and its full scale, the rate filter's gains and the
 * drives' range. HELLO_REPLY has one encoder and one current scale for both gimbals, so
 * the two files must agree on them. */
#ifndef GIMBAL_RIG_BOARD_H
#define GIMBAL_RIG_BOARD_H

#include "gimbal_params.h"
#include "hal.h"

_Static_assert(INNER_SENSORS_ENCODER_COUNTS == OUTER_SENSORS_ENCODER_COUNTS,
               "the gimbals' encoders differ");
_Static_assert(INNER_SENSORS_CURRENT_LSB == OUTER_SENSORS_CURRENT_LSB,
               "the gimbals' current sensors differ");

/* the initialiser of a HalBoard with device id `id` */
#define RIG_BOARD(id) {                                                                   \
    .counts_per_rev = (uint32_t)INNER_SENSORS_ENCODER_COUNTS,                             \
    .amps_per_count = (float)INNER_SENSORS_CURRENT_LSB,                                   \
    .current_max_counts = (int16_t)(INNER_DRIVE_CURRENT_SENSOR_LIMIT /                    \
                                    INNER_SENSORS_CURRENT_LSB + 1e-9),                    \
    .rate_alpha = (float)INNER_SENSORS_RATE_FILTER_ALPHA,                                 \
    .rate_beta = (float)INNER_SENSORS_RATE_FILTER_BETA,                                   \
    .drive_limit = {(float)INNER_DRIVE_VOLTAGE_LIMIT, (float)OUTER_DRIVE_VOLTAGE_LIMIT},  \
    .device_id = (id),                                                                    \
}

#endif
