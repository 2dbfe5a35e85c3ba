/*
 * model.h - the interface between the FMI 2.0 layer (fmi2_layer.c, written once for every
 * C FMU of the set) and one model's C file (its equations, integrator or control law).
 *
 * The layer owns the variables: their values live in arrays indexed by value reference,
 * one per FMI type (Values below), initialised to the start values of the generated
 * variable table (<Model>_variables.c, from fmus/catalog.py via fmus/c_build.py). It does
 * every FMI check (arguments, value references, call order, NaN inputs refused), the
 * logging and the FMU state. A model only provides the Model table below:
 *
 *   size      bytes of the model's own struct. It must be plain data (no pointers): the
 *             layer saves, restores and serialises FMU states by copying it byte for byte.
 *   create    build the model from the parameter values into `m` (at
 *             fmi2ExitInitializationMode, or when a host reads an output in initialisation
 *             mode, as the pythonfmu FMUs do: fmus/base.py). `m` is zeroed the first time;
 *             a later create (a parameter set after the model was built) gets the previous
 *             model, so set every field that must not persist. Return 0, or nonzero with the
 *             reason written into err (model_error): the layer logs "initialisation failed:
 *             <reason>" and the call returns fmi2Error.
 *   step      advance over [t, t + h] with the inputs in v; 0, or nonzero with the reason
 *             (the layer logs "step failed: <reason>" and fmi2DoStep returns fmi2Error).
 *   outputs   write the outputs (v->r[VR_...]) from the model; called after create and
 *             after every step.
 *   on_set    optional (NULL: none): the host set variable `vr` while the model exists (a
 *             tunable parameter changed mid-run, an input).
 *
 * The per-FMU generated header model_config.h gives the model its value references
 * (VR_<NAME>, the name upper-cased, other characters as '_') and the parameter tables
 * generated from the TOML files; a model's C file includes "model.h" and "model_config.h".
 */
#ifndef GIMBAL_MODEL_H
#define GIMBAL_MODEL_H

#include <stddef.h>

#include "fmi2Functions.h"

enum { TYPE_REAL, TYPE_INTEGER, TYPE_BOOLEAN, TYPE_STRING };
enum { CAUSALITY_PARAMETER, CAUSALITY_INPUT, CAUSALITY_OUTPUT };
enum { VARIABILITY_FIXED, VARIABILITY_TUNABLE, VARIABILITY_DISCRETE, VARIABILITY_CONTINUOUS };

/* One variable of the model description; its value reference is its index in the table. */
typedef struct {
    const char *name;
    int type, causality, variability;
    double start;             /* Real, Integer and Boolean (0/1) start values */
    const char *start_string; /* String start value (NULL for other types) */
} Variable;

/* The values, by value reference (each array has MODEL_N_VARIABLES entries; only the entry
 * of a variable's own type is used). */
typedef struct {
    fmi2Real *r;
    fmi2Integer *i;
    fmi2Boolean *b;      /* 0 or 1 */
    fmi2String *s;       /* never NULL for a String variable */
    const fmi2Boolean *set; /* the host set it (a parameter set to its start value acts) */
    double start_time;   /* of fmi2SetupExperiment (0 by default) */
} Values;

typedef struct {
    size_t size;
    int (*create)(void *m, const Values *v, char *err, size_t n);
    int (*step)(void *m, const Values *v, double t, double h, char *err, size_t n);
    void (*outputs)(const void *m, Values *v);
    void (*on_set)(void *m, const Values *v, fmi2ValueReference vr);
} Model;

/* The symbols below stay inside the binary (only the fmi2 functions are exported): two C
 * FMUs in one process never bind to each other's MODEL, whatever the compiler flags. */
#if defined(__GNUC__) && !defined(_WIN32)
#define MODEL_HIDDEN __attribute__((visibility("hidden")))
#else
#define MODEL_HIDDEN
#endif

/* Writes the formatted reason into err (n bytes) and returns 1, for create and step. */
MODEL_HIDDEN int model_error(char *err, size_t n, const char *format, ...);

/* Generated per FMU (<Model>_variables.c) */
MODEL_HIDDEN extern const char MODEL_IDENTIFIER[];
MODEL_HIDDEN extern const char MODEL_GUID[];
MODEL_HIDDEN extern const Variable MODEL_VARIABLES[];
MODEL_HIDDEN extern const size_t MODEL_N_VARIABLES;
MODEL_HIDDEN extern const double MODEL_FIXED_STEP; /* the communication step the FMU requires; 0: any */

/* Defined by the model's C file */
MODEL_HIDDEN extern const Model MODEL;

#endif
