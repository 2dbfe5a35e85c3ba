#include "rate_filter.h"

void rate_filter_init(RateFilter *f, float alpha, float beta, float period, float position)
{
    f->alpha = alpha;
    f->beta = beta;
    f->period = period;
    f->x = position;
    f->v = 0.0f;
}

void rate_filter_set_period(RateFilter *f, float period)
{
    f->period = period;
}

float rate_filter_update(RateFilter *f, float measured)
{
    float predicted = f->x + f->period * f->v;
    float residual = measured - predicted;
    f->x = predicted + f->alpha * residual;
    f->v += f->beta * residual / f->period;
    return f->v;
}
