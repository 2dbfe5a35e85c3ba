/*
 * pass_through.c - a trivial model for the project's FMI 2.0 layer (fmus/c/fmi2_layer.c,
 * fmus/c/model.h), for bench/cosim.py: the ceiling of the co-simulation master, five FMUs
 * with the demo's interface shapes whose steps cost next to nothing.
 *
 * Every Real output k takes the value of Real input k mod (number of inputs) at the step's
 * start; an FMU without inputs holds its outputs' start values. The inputs and outputs are
 * found in the generated variable table (MODEL_VARIABLES), so one C file serves every
 * shape (bench/cosim.py writes the tables).
 */
#include "model.h"

#define MAX_PORTS 8

typedef struct {
    int n_in, n_out;
    fmi2ValueReference in[MAX_PORTS], out[MAX_PORTS];
    double held[MAX_PORTS];
} PassThrough;

static int create(void *model, const Values *v, char *err, size_t n)
{
    PassThrough *m = model;
    size_t vr;
    int k;
    m->n_in = m->n_out = 0;
    for (vr = 0; vr < MODEL_N_VARIABLES; vr++) {
        const Variable *var = &MODEL_VARIABLES[vr];
        if (var->type != TYPE_REAL) continue;
        if (var->causality == CAUSALITY_INPUT) {
            if (m->n_in == MAX_PORTS) return model_error(err, n, "too many inputs");
            m->in[m->n_in++] = (fmi2ValueReference)vr;
        } else if (var->causality == CAUSALITY_OUTPUT) {
            if (m->n_out == MAX_PORTS) return model_error(err, n, "too many outputs");
            m->out[m->n_out++] = (fmi2ValueReference)vr;
        }
    }
    (void)v; /* outputs read NaN until the model exists: their start values from the table */
    for (k = 0; k < m->n_out; k++) m->held[k] = MODEL_VARIABLES[m->out[k]].start;
    return 0;
}

static int step(void *model, const Values *v, double t, double h, char *err, size_t n)
{
    PassThrough *m = model;
    int k;
    (void)t, (void)h, (void)err, (void)n;
    if (m->n_in > 0)
        for (k = 0; k < m->n_out; k++) m->held[k] = v->r[m->in[k % m->n_in]];
    return 0;
}

static void outputs(const void *model, Values *v)
{
    const PassThrough *m = model;
    int k;
    for (k = 0; k < m->n_out; k++) v->r[m->out[k]] = m->held[k];
}

const Model MODEL = {sizeof(PassThrough), create, step, outputs, NULL};
