/*
 * plant_fmu.c - the plant FMUs (Inner/Outer x Nonlinear/Simplified/Linear): the C plants of
 * plant.h behind the FMI layer, as fmus/plant.py PlantSlave does it with models.Plant.
 *
 * Parameters: the thesis parameters of the FMU's axis (plant_params_thesis, generated from
 * models/data/<axis>.toml by fmus/c_plant_params.py; in a calibrated plant, build.py
 * --calibrated, the calibrated file's in their place), overridden by every model parameter
 * the host set (even at its start value); setting a parameter of an effect the thesis model
 * does not have adds the effect with all its parameters (the others at their values, 0 by
 * default); setting a parameter the thesis model does not have (friction.coulomb) fails
 * initialisation, as in the pythonfmu FMU. `parameter_file` (a TOML parameter file) is not
 * read by the C FMU: a non-empty one fails initialisation (docs/fmu_hosts.md).
 *
 * The plant is reset at rest at initial_position and stepped over each communication step
 * with the voltage input; the outputs are position (quantised like an encoder of
 * encoder_counts counts per revolution unless 0), rate, current and applied voltage.
 *
 * model_config.h defines PLANT_FMU_AXIS, PLANT_FMU_KIND and the table PLANT_PARAMETERS.
 * The Plant is plain data (its parameters inside): the layer copies it for FMU states.
 */
#include <string.h>

#include "model.h"
#include "plant.h"
#include "model_config.h"

typedef struct {
    Plant plant;
    int encoder_counts; /* 0: exact position */
} PlantFmu;

static int create(void *model, const Values *v, char *err, size_t n)
{
    PlantFmu *m = model;
    PlantParams params = *plant_params_thesis(PLANT_FMU_AXIS);
    int effects_added[PLANT_N_EFFECTS] = {0};

    if (v->s[VR_PARAMETER_FILE][0] != '\0')
        return model_error(err, n, "parameter_file '%s': the C FMU does not read parameter "
                           "files; set the model parameters instead, or use the pythonfmu "
                           "FMU (docs/fmu_hosts.md)", v->s[VR_PARAMETER_FILE]);
    for (int k = 0; k < PLANT_N_PARAMETERS; k++) {
        const PlantParameter *q = &PLANT_PARAMETERS[k];
        if (v->set[q->vr] && !q->in_base && q->effect < 0)
            return model_error(err, n, "%s: not a parameter of the model of the built-in "
                               "(thesis) parameters; set only the parameters that model has "
                               "(friction.coulomb belongs to a parameter file with "
                               "load_torque = \"coulomb\")", q->key);
    }
    /* an effect the thesis model lacks: added with all its parameters (models/effects.py) */
    for (int k = 0; k < PLANT_N_PARAMETERS; k++) {
        const PlantParameter *q = &PLANT_PARAMETERS[k];
        if (v->set[q->vr] && !q->in_base && q->effect >= 0)
            effects_added[q->effect] = 1;
    }
    for (int k = 0; k < PLANT_N_PARAMETERS; k++) {
        const PlantParameter *q = &PLANT_PARAMETERS[k];
        int added = !q->in_base && q->effect >= 0 && effects_added[q->effect];
        if (v->set[q->vr] || added) {
            double value = v->r[q->vr];
            int rc = plant_params_set(&params, q->key, &value, 1);
            if (rc != 0)
                return model_error(err, n, "%s: the C plant cannot set this parameter (%d)",
                                   q->key, rc);
        }
    }
    params.max_step = v->r[VR_MAX_STEP];
    if (plant_init(&m->plant, PLANT_FMU_KIND, &params) != 0 ||
        plant_reset(&m->plant, v->r[VR_INITIAL_POSITION]) != 0)
        return model_error(err, n, "%s", plant_error(&m->plant));
    m->encoder_counts = v->i[VR_ENCODER_COUNTS];
    if (m->encoder_counts < 0)
        return model_error(err, n, "encoder counts per revolution must be >= 1, got %d",
                           m->encoder_counts);
    return 0;
}

static int step(void *model, const Values *v, double t, double h, char *err, size_t n)
{
    PlantFmu *m = model;
    (void)t;
    if (plant_step(&m->plant, v->r[VR_VOLTAGE], h) != 0)
        return model_error(err, n, "%s", plant_error(&m->plant));
    return 0;
}

static void outputs(const void *model, Values *v)
{
    const PlantFmu *m = model;
    double position = plant_position(&m->plant);
    v->r[VR_POSITION] = m->encoder_counts ? plant_encoder_quantize(position, m->encoder_counts)
                                          : position;
    v->r[VR_RATE] = plant_rate(&m->plant);
    v->r[VR_CURRENT] = plant_current(&m->plant);
    v->r[VR_APPLIED_VOLTAGE] = plant_applied_voltage(&m->plant);
}

const Model MODEL = {sizeof(PlantFmu), create, step, outputs, NULL};
