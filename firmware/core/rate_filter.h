/* The alpha-beta rate filter of the rig's microprocessor (Sect. 2.2; models/sensors.py's
 * AlphaBetaFilter): run once per control tick, always with the tick's fixed period. */
#ifndef GIMBAL_RATE_FILTER_H
#define GIMBAL_RATE_FILTER_H

typedef struct {
    float alpha, beta;
    float period;   /* s: the control period, the filter's sample time */
    float x;        /* rad: position estimate */
    float v;        /* rad/s: rate estimate */
} RateFilter;

void rate_filter_init(RateFilter *f, float alpha, float beta, float period, float position);

/* A new control period (s); the estimates are kept. */
void rate_filter_set_period(RateFilter *f, float period);

/* One tick: predict x += T v, correct with the residual r: x += alpha r, v += beta r / T.
 * Returns the rate estimate (rad/s). */
float rate_filter_update(RateFilter *f, float measured);

#endif
