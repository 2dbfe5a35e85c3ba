/*
 * fmi2_layer.c - the FMI 2.0 co-simulation layer of every C FMU of the set, written once.
 *
 * It gives a model (model.h) the semantics of the project's pythonfmu FMUs (fmus/base.py
 * and their status layer fmus/shim/status_shim.c):
 *   - values live per value reference, initialised to the start values; outputs read NaN
 *     until the model exists; in initialisation mode reading an output builds the model
 *     from the values set so far (outputs are initial unknowns), and setting an input
 *     there recomputes them;
 *   - the model is built at fmi2ExitInitializationMode (again if a parameter changed since);
 *     a model that cannot be built logs "initialisation failed: <reason>" and the call
 *     returns fmi2Error; every later fmi2DoStep fails with that reason;
 *   - a non-finite input is refused (fmi2Error, logged; the value is not stored);
 *   - a failed step is logged at error level and returns fmi2Error (never fmi2Fatal: the
 *     host can still terminate and free every FMU); an FMU with a fixed step refuses others;
 *   - messages of status fmi2Warning and worse always reach the host's logger, the others
 *     while logging is on (fmi2SetDebugLogging); categories as pythonfmu's (logStatusError,
 *     ..., logAll);
 *   - FMU states hold the values and the model's struct (model.h: plain data), and
 *     serialise to bytes for the same binary.
 * Beyond them it checks the arguments (NULL pointers, unknown value references, a variable
 * of another type) and the call order (e.g. fmi2DoStep before initialisation): fmi2Error
 * with a logged message. Directional derivatives, input interpolation, output derivatives
 * and asynchronous steps are not supported (fmi2Error), as the model description says.
 *
 * Build: gcc -std=c99 -O2 -ffp-contract=off -fPIC -shared -I. *.c -o <model>.so -lm
 * (docs/fmu_hosts.md).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

enum { MODE_INSTANTIATED, MODE_INITIALIZATION, MODE_STEP, MODE_TERMINATED };
static const char *const MODE_NAMES[] = {"instantiated", "initialisation mode",
                                         "step mode", "terminated"};

#define MESSAGE_SIZE 1024

typedef struct {
    char *name;
    fmi2CallbackFunctions callbacks;
    fmi2Boolean logging;
    int mode;
    fmi2Real *r;
    fmi2Integer *i;
    fmi2Boolean *b;
    char **s;
    fmi2Boolean *set;
    Values values;
    void *model;
    int built; /* the model exists (create succeeded) */
    int stale; /* a parameter changed since it was built */
    int failed;
    char failure[MESSAGE_SIZE];
    double start_time;
} Instance;

/* An FMU state: copies of the values and of the model's struct. */
typedef struct {
    fmi2Real *r;
    fmi2Integer *i;
    fmi2Boolean *b;
    char **s;
    int built;
    unsigned char *model;
} State;

static const char SERIAL_MAGIC[8] = {'G', 'I', 'M', 'B', 'A', 'L', 'C', '1'};

int model_error(char *err, size_t n, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vsnprintf(err, n, format, args);
    va_end(args);
    return 1;
}

/* -- logging ---------------------------------------------------------------------------- */

static const char *category_of(fmi2Status status)
{
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

/* Logs the formatted message. The host receives it as the format string, as pythonfmu's
 * binary passes it (hosts such as fmpy do not format): a '%' is doubled so that a host
 * that formats prints it. */
static void log_message(const Instance *c, fmi2Status status, const char *format, ...)
{
    char text[MESSAGE_SIZE], escaped[2 * MESSAGE_SIZE];
    va_list args;
    size_t k = 0;
    if (c == NULL || c->callbacks.logger == NULL) return;
    if (!c->logging && status < fmi2Warning) return;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    for (const char *p = text; *p != '\0' && k + 2 < sizeof escaped; p++) {
        if (*p == '%') escaped[k++] = '%';
        escaped[k++] = *p;
    }
    escaped[k] = '\0';
    c->callbacks.logger(c->callbacks.componentEnvironment, c->name, status,
                        category_of(status), escaped);
}

#define ERROR(c, ...) (log_message((c), fmi2Error, __VA_ARGS__), fmi2Error)

/* -- checks ----------------------------------------------------------------------------- */

static int check_instance(fmi2Component component, const char *call)
{
    (void)call;
    return component != NULL;
}

#define INSTANCE(call)                                                                     \
    Instance *c = (Instance *)component;                                                   \
    if (!check_instance(component, call)) return fmi2Error

static fmi2Status wrong_mode(const Instance *c, const char *call)
{
    return ERROR(c, "%s: %s called in %s (FMI 2.0 call order)", MODEL_IDENTIFIER, call,
                 MODE_NAMES[c->mode]);
}

static int check_vr(const Instance *c, const char *call, fmi2ValueReference vr, int type)
{
    static const char *const TYPE_NAMES[] = {"Real", "Integer", "Boolean", "String"};
    if (vr >= MODEL_N_VARIABLES) {
        log_message(c, fmi2Error, "%s: %s: unknown value reference %u (the FMU has 0 to %u)",
                    MODEL_IDENTIFIER, call, (unsigned)vr, (unsigned)MODEL_N_VARIABLES - 1);
        return 0;
    }
    if (MODEL_VARIABLES[vr].type != type) {
        log_message(c, fmi2Error, "%s: %s: value reference %u is %s, a %s, not a %s",
                    MODEL_IDENTIFIER, call, (unsigned)vr, MODEL_VARIABLES[vr].name,
                    TYPE_NAMES[MODEL_VARIABLES[vr].type], TYPE_NAMES[type]);
        return 0;
    }
    return 1;
}

/* -- the model -------------------------------------------------------------------------- */

static int initialize_model(Instance *c)
{
    char reason[MESSAGE_SIZE] = "";
    if (c->model == NULL) {
        c->model = calloc(1, MODEL.size > 0 ? MODEL.size : 1);
        if (c->model == NULL) {
            log_message(c, fmi2Error, "%s: initialisation failed: out of memory",
                        MODEL_IDENTIFIER);
            return 0;
        }
    }
    c->values.start_time = c->start_time;
    if (MODEL.create(c->model, &c->values, reason, sizeof reason) != 0) {
        c->built = 0;
        c->failed = 1;
        snprintf(c->failure, sizeof c->failure, "initialisation failed: %s", reason);
        log_message(c, fmi2Error, "%s: %s", MODEL_IDENTIFIER, c->failure);
        return 0;
    }
    c->built = 1;
    c->failed = 0;
    c->stale = 0;
    MODEL.outputs(c->model, &c->values);
    return 1;
}

static fmi2Status fail_step(Instance *c, const char *reason)
{
    if (reason != c->failure) snprintf(c->failure, sizeof c->failure, "%s", reason);
    c->failed = 1;
    return ERROR(c, "%s: step failed: %s", MODEL_IDENTIFIER, c->failure);
}

/* -- values ----------------------------------------------------------------------------- */

static char *copy_string(const char *text)
{
    size_t n = strlen(text) + 1;
    char *copy = malloc(n);
    if (copy != NULL) memcpy(copy, text, n);
    return copy;
}

static void free_values(fmi2Real *r, fmi2Integer *i, fmi2Boolean *b, char **s)
{
    if (s != NULL)
        for (size_t k = 0; k < MODEL_N_VARIABLES; k++) free(s[k]);
    free(r);
    free(i);
    free(b);
    free(s);
}

static int allocate_values(fmi2Real **r, fmi2Integer **i, fmi2Boolean **b, char ***s)
{
    size_t n = MODEL_N_VARIABLES > 0 ? MODEL_N_VARIABLES : 1;
    *r = calloc(n, sizeof **r);
    *i = calloc(n, sizeof **i);
    *b = calloc(n, sizeof **b);
    *s = calloc(n, sizeof **s);
    return *r != NULL && *i != NULL && *b != NULL && *s != NULL;
}

/* Start values (outputs NaN); 0 when out of memory. */
static int start_values(Instance *c)
{
    for (size_t k = 0; k < MODEL_N_VARIABLES; k++) {
        const Variable *v = &MODEL_VARIABLES[k];
        c->set[k] = fmi2False;
        free(c->s[k]);
        c->s[k] = NULL;
        switch (v->type) {
        case TYPE_REAL: c->r[k] = v->causality == CAUSALITY_OUTPUT ? NAN : v->start; break;
        case TYPE_INTEGER: c->i[k] = (fmi2Integer)v->start; break;
        case TYPE_BOOLEAN: c->b[k] = v->start != 0.0; break;
        case TYPE_STRING:
            c->s[k] = copy_string(v->start_string ? v->start_string : "");
            if (c->s[k] == NULL) return 0;
            break;
        }
    }
    return 1;
}

static void free_instance(Instance *c)
{
    if (c == NULL) return;
    free_values(c->r, c->i, c->b, c->s);
    free(c->set);
    free(c->model);
    free(c->name);
    free(c);
}

/* -- FMI functions ---------------------------------------------------------------------- */

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                          fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *c;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || instanceName == NULL) return NULL;
    c = calloc(1, sizeof *c);
    if (c == NULL) return NULL;
    c->callbacks = *functions;
    c->logging = loggingOn;
    c->name = copy_string(instanceName);
    c->set = calloc(MODEL_N_VARIABLES > 0 ? MODEL_N_VARIABLES : 1, sizeof *c->set);
    if (c->name == NULL || c->set == NULL || !allocate_values(&c->r, &c->i, &c->b, &c->s) ||
        !start_values(c)) {
        if (functions->logger != NULL)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "out of memory");
        free_instance(c);
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_message(c, fmi2Error, "%s: only co-simulation is supported (fmuType %d)",
                    MODEL_IDENTIFIER, (int)fmuType);
        free_instance(c);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        log_message(c, fmi2Error, "%s: GUID %s is not this binary's %s (a model description "
                    "of another build?)", MODEL_IDENTIFIER, fmuGUID ? fmuGUID : "(null)",
                    MODEL_GUID);
        free_instance(c);
        return NULL;
    }
    c->values.r = c->r;
    c->values.i = c->i;
    c->values.b = c->b;
    c->values.s = (fmi2String *)c->s;
    c->values.set = c->set;
    c->mode = MODE_INSTANTIATED;
    return c;
}

FMI2_Export void fmi2FreeInstance(fmi2Component component)
{
    free_instance((Instance *)component);
}

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn,
                                           size_t nCategories, const fmi2String categories[])
{
    INSTANCE("fmi2SetDebugLogging");
    (void)categories;
    (void)nCategories;
    c->logging = loggingOn;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined,
                                           fmi2Real tolerance, fmi2Real startTime,
                                           fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    INSTANCE("fmi2SetupExperiment");
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (c->mode != MODE_INSTANTIATED) return wrong_mode(c, "fmi2SetupExperiment");
    if (!isfinite(startTime)) return ERROR(c, "%s: start time %g is not finite",
                                           MODEL_IDENTIFIER, startTime);
    c->start_time = startTime;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component component)
{
    INSTANCE("fmi2EnterInitializationMode");
    if (c->mode != MODE_INSTANTIATED) return wrong_mode(c, "fmi2EnterInitializationMode");
    c->mode = MODE_INITIALIZATION;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component component)
{
    INSTANCE("fmi2ExitInitializationMode");
    if (c->mode != MODE_INITIALIZATION) return wrong_mode(c, "fmi2ExitInitializationMode");
    c->mode = MODE_STEP;
    if (!c->built || c->stale) {
        if (!initialize_model(c)) return fmi2Error;
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component component)
{
    INSTANCE("fmi2Terminate");
    if (c->mode != MODE_STEP) return wrong_mode(c, "fmi2Terminate");
    c->mode = MODE_TERMINATED;
    log_message(c, fmi2OK, "%s: terminated", MODEL_IDENTIFIER);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component component)
{
    INSTANCE("fmi2Reset");
    free(c->model);
    c->model = NULL;
    c->built = c->stale = c->failed = 0;
    c->failure[0] = '\0';
    c->start_time = 0.0;
    c->mode = MODE_INSTANTIATED;
    if (!start_values(c)) return ERROR(c, "%s: fmi2Reset: out of memory", MODEL_IDENTIFIER);
    return fmi2OK;
}

/* In initialisation mode an output read builds the model from the values set so far. */
static fmi2Status before_get(Instance *c, const fmi2ValueReference vr[], size_t nvr)
{
    if (c->mode != MODE_INITIALIZATION || (c->built && !c->stale)) return fmi2OK;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] < MODEL_N_VARIABLES && MODEL_VARIABLES[vr[k]].causality == CAUSALITY_OUTPUT)
            return initialize_model(c) ? fmi2OK : fmi2Error;
    }
    return fmi2OK;
}

#define GET_CHECKS(call, TYPE)                                                             \
    INSTANCE(call);                                                                        \
    fmi2Status status;                                                                     \
    if (nvr > 0 && (vr == NULL || value == NULL))                                          \
        return ERROR(c, "%s: %s: NULL array for %u values", MODEL_IDENTIFIER, call,        \
                     (unsigned)nvr);                                                       \
    for (size_t k = 0; k < nvr; k++)                                                       \
        if (!check_vr(c, call, vr[k], TYPE)) return fmi2Error;                             \
    status = before_get(c, vr, nvr)

FMI2_Export fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[],
                                   size_t nvr, fmi2Real value[])
{
    GET_CHECKS("fmi2GetReal", TYPE_REAL);
    for (size_t k = 0; k < nvr; k++) value[k] = c->r[vr[k]];
    return status;
}

FMI2_Export fmi2Status fmi2GetInteger(fmi2Component component, const fmi2ValueReference vr[],
                                      size_t nvr, fmi2Integer value[])
{
    GET_CHECKS("fmi2GetInteger", TYPE_INTEGER);
    for (size_t k = 0; k < nvr; k++) value[k] = c->i[vr[k]];
    return status;
}

FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component component, const fmi2ValueReference vr[],
                                      size_t nvr, fmi2Boolean value[])
{
    GET_CHECKS("fmi2GetBoolean", TYPE_BOOLEAN);
    for (size_t k = 0; k < nvr; k++) value[k] = c->b[vr[k]];
    return status;
}

FMI2_Export fmi2Status fmi2GetString(fmi2Component component, const fmi2ValueReference vr[],
                                     size_t nvr, fmi2String value[])
{
    GET_CHECKS("fmi2GetString", TYPE_STRING);
    for (size_t k = 0; k < nvr; k++) value[k] = c->s[vr[k]];
    return status;
}

/* Whether variable vr may be set now (FMI 2.0: outputs never; fixed parameters before the
 * end of initialisation; inputs and tunable parameters until terminated). */
static int settable(const Instance *c, const char *call, fmi2ValueReference vr)
{
    const Variable *v = &MODEL_VARIABLES[vr];
    const char *why = NULL;
    if (v->causality == CAUSALITY_OUTPUT) why = "it is an output";
    else if (c->mode == MODE_TERMINATED) why = "the FMU is terminated";
    else if (c->mode == MODE_STEP && v->variability == VARIABILITY_FIXED)
        why = "it is a fixed parameter and initialisation is over";
    if (why == NULL) return 1;
    log_message(c, fmi2Error, "%s: %s: cannot set %s: %s", MODEL_IDENTIFIER, call, v->name,
                why);
    return 0;
}

static void after_set(Instance *c, fmi2ValueReference vr)
{
    c->set[vr] = fmi2True;
    if (MODEL_VARIABLES[vr].causality == CAUSALITY_PARAMETER) c->stale = 1;
    if (c->built && MODEL.on_set != NULL) MODEL.on_set(c->model, &c->values, vr);
    /* in initialisation mode the outputs follow the inputs set there (a controller's
     * first sample, controller.c), as the pythonfmu FMUs' (fmus/base.py) */
    if (c->built && !c->stale && c->mode == MODE_INITIALIZATION &&
        MODEL_VARIABLES[vr].causality == CAUSALITY_INPUT)
        MODEL.outputs(c->model, &c->values);
}

#define SET_CHECKS(call, TYPE)                                                             \
    INSTANCE(call);                                                                        \
    fmi2Status status = fmi2OK;                                                            \
    if (nvr > 0 && (vr == NULL || value == NULL))                                          \
        return ERROR(c, "%s: %s: NULL array for %u values", MODEL_IDENTIFIER, call,        \
                     (unsigned)nvr);                                                       \
    for (size_t k = 0; k < nvr; k++)                                                       \
        if (!check_vr(c, call, vr[k], TYPE) || !settable(c, call, vr[k])) return fmi2Error

FMI2_Export fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[],
                                   size_t nvr, const fmi2Real value[])
{
    SET_CHECKS("fmi2SetReal", TYPE_REAL);
    for (size_t k = 0; k < nvr; k++) {
        if (MODEL_VARIABLES[vr[k]].causality == CAUSALITY_INPUT && !isfinite(value[k])) {
            /* refused, as the pythonfmu FMUs refuse it (fmus/base.py) */
            log_message(c, fmi2Error, "%s: input %s = %s refused: not a finite number",
                        MODEL_IDENTIFIER, MODEL_VARIABLES[vr[k]].name,
                        isnan(value[k]) ? "nan" : value[k] > 0 ? "inf" : "-inf");
            status = fmi2Error;
            continue;
        }
        c->r[vr[k]] = value[k];
        after_set(c, vr[k]);
    }
    return status;
}

FMI2_Export fmi2Status fmi2SetInteger(fmi2Component component, const fmi2ValueReference vr[],
                                      size_t nvr, const fmi2Integer value[])
{
    SET_CHECKS("fmi2SetInteger", TYPE_INTEGER);
    for (size_t k = 0; k < nvr; k++) {
        c->i[vr[k]] = value[k];
        after_set(c, vr[k]);
    }
    return status;
}

FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component component, const fmi2ValueReference vr[],
                                      size_t nvr, const fmi2Boolean value[])
{
    SET_CHECKS("fmi2SetBoolean", TYPE_BOOLEAN);
    for (size_t k = 0; k < nvr; k++) {
        c->b[vr[k]] = value[k] != fmi2False;
        after_set(c, vr[k]);
    }
    return status;
}

FMI2_Export fmi2Status fmi2SetString(fmi2Component component, const fmi2ValueReference vr[],
                                     size_t nvr, const fmi2String value[])
{
    SET_CHECKS("fmi2SetString", TYPE_STRING);
    for (size_t k = 0; k < nvr; k++) {
        char *copy = copy_string(value[k] != NULL ? value[k] : "");
        if (copy == NULL) return ERROR(c, "%s: fmi2SetString: out of memory", MODEL_IDENTIFIER);
        free(c->s[vr[k]]);
        c->s[vr[k]] = copy;
        after_set(c, vr[k]);
    }
    return status;
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component component, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize,
                                  fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint)
{
    char reason[MESSAGE_SIZE]; /* not zero-filled: this runs every step */
    const double t = currentCommunicationPoint, h = communicationStepSize;
    reason[0] = '\0';
    INSTANCE("fmi2DoStep");
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    if (c->mode != MODE_STEP) return wrong_mode(c, "fmi2DoStep");
    if (c->failed || !c->built) return fail_step(c, c->failed ? c->failure : "not initialised");
    if (!isfinite(t) || !isfinite(h) || h <= 0.0) {
        snprintf(reason, sizeof reason, "communication point %g and step %g: expected finite "
                 "numbers and a positive step", t, h);
        return fail_step(c, reason);
    }
    if (MODEL_FIXED_STEP > 0.0 && fabs(h - MODEL_FIXED_STEP) > 1e-9 * MODEL_FIXED_STEP) {
        snprintf(reason, sizeof reason, "communication step %g s differs from the sample "
                 "period %g s this FMU runs at (canHandleVariableCommunicationStepSize is "
                 "false)", h, MODEL_FIXED_STEP);
        return fail_step(c, reason);
    }
    if (MODEL.step(c->model, &c->values, t, h, reason, sizeof reason) != 0)
        return fail_step(c, reason);
    MODEL.outputs(c->model, &c->values);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component component)
{
    INSTANCE("fmi2CancelStep");
    return ERROR(c, "%s: fmi2CancelStep: steps are never asynchronous", MODEL_IDENTIFIER);
}

/* -- FMU state -------------------------------------------------------------------------- */

static void free_state(State *s)
{
    if (s == NULL) return;
    free_values(s->r, s->i, s->b, s->s);
    free(s->model);
    free(s);
}

/* A new state holding a copy of the instance's values and model (NULL: out of memory). */
static State *capture(const Instance *c)
{
    State *s = calloc(1, sizeof *s);
    if (s == NULL) return NULL;
    if (!allocate_values(&s->r, &s->i, &s->b, &s->s)) goto fail;
    memcpy(s->r, c->r, MODEL_N_VARIABLES * sizeof *s->r);
    memcpy(s->i, c->i, MODEL_N_VARIABLES * sizeof *s->i);
    memcpy(s->b, c->b, MODEL_N_VARIABLES * sizeof *s->b);
    for (size_t k = 0; k < MODEL_N_VARIABLES; k++)
        if (c->s[k] != NULL && (s->s[k] = copy_string(c->s[k])) == NULL) goto fail;
    s->built = c->built;
    if (c->built) {
        s->model = malloc(MODEL.size > 0 ? MODEL.size : 1);
        if (s->model == NULL) goto fail;
        memcpy(s->model, c->model, MODEL.size);
    }
    return s;
fail:
    free_state(s);
    return NULL;
}

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    INSTANCE("fmi2GetFMUstate");
    if (FMUstate == NULL) return ERROR(c, "%s: fmi2GetFMUstate: NULL state pointer",
                                       MODEL_IDENTIFIER);
    State *s = capture(c);
    if (s == NULL) return ERROR(c, "%s: fmi2GetFMUstate: out of memory", MODEL_IDENTIFIER);
    free_state((State *)*FMUstate); /* a state given back is overwritten */
    *FMUstate = s;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate FMUstate)
{
    INSTANCE("fmi2SetFMUstate");
    const State *s = (const State *)FMUstate;
    if (s == NULL) return ERROR(c, "%s: fmi2SetFMUstate: NULL state", MODEL_IDENTIFIER);
    for (size_t k = 0; k < MODEL_N_VARIABLES; k++) {
        if (s->s[k] != NULL) {
            char *copy = copy_string(s->s[k]);
            if (copy == NULL) return ERROR(c, "%s: fmi2SetFMUstate: out of memory",
                                           MODEL_IDENTIFIER);
            free(c->s[k]);
            c->s[k] = copy;
        }
    }
    memcpy(c->r, s->r, MODEL_N_VARIABLES * sizeof *c->r);
    memcpy(c->i, s->i, MODEL_N_VARIABLES * sizeof *c->i);
    memcpy(c->b, s->b, MODEL_N_VARIABLES * sizeof *c->b);
    if (s->built) { /* as fmus/base.py: a state without a model leaves the model as it is */
        if (c->model == NULL && (c->model = malloc(MODEL.size > 0 ? MODEL.size : 1)) == NULL)
            return ERROR(c, "%s: fmi2SetFMUstate: out of memory", MODEL_IDENTIFIER);
        memcpy(c->model, s->model, MODEL.size);
        c->built = 1;
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *FMUstate)
{
    INSTANCE("fmi2FreeFMUstate");
    if (FMUstate == NULL) return ERROR(c, "%s: fmi2FreeFMUstate: NULL state pointer",
                                       MODEL_IDENTIFIER);
    free_state((State *)*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

/* Serialised: magic, identifier, the sizes, then the values (Reals, Integers, Booleans as
 * their C types; each String as its length and bytes), the built flag and the model's
 * struct. Valid only for the binary that wrote it. */
static size_t serial_size(const State *s)
{
    size_t n = sizeof SERIAL_MAGIC + strlen(MODEL_IDENTIFIER) + 1 + 2 * sizeof(size_t);
    n += MODEL_N_VARIABLES * (sizeof(fmi2Real) + sizeof(fmi2Integer) + sizeof(fmi2Boolean));
    for (size_t k = 0; k < MODEL_N_VARIABLES; k++)
        n += sizeof(size_t) + (s->s[k] != NULL ? strlen(s->s[k]) : 0);
    n += sizeof(int) + (s->built ? MODEL.size : 0);
    return n;
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate FMUstate,
                                                  size_t *size)
{
    INSTANCE("fmi2SerializedFMUstateSize");
    if (FMUstate == NULL || size == NULL)
        return ERROR(c, "%s: fmi2SerializedFMUstateSize: NULL argument", MODEL_IDENTIFIER);
    *size = serial_size((const State *)FMUstate);
    return fmi2OK;
}

#define PUT(pointer, bytes)                                                                \
    do {                                                                                   \
        memcpy(out, (pointer), (bytes));                                                   \
        out += (bytes);                                                                    \
    } while (0)

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate FMUstate,
                                             fmi2Byte serializedState[], size_t size)
{
    INSTANCE("fmi2SerializeFMUstate");
    const State *s = (const State *)FMUstate;
    size_t sizes[2] = {MODEL_N_VARIABLES, MODEL.size};
    char *out = (char *)serializedState;
    if (s == NULL || serializedState == NULL)
        return ERROR(c, "%s: fmi2SerializeFMUstate: NULL argument", MODEL_IDENTIFIER);
    if (size < serial_size(s))
        return ERROR(c, "%s: fmi2SerializeFMUstate: buffer of %u bytes, %u needed",
                     MODEL_IDENTIFIER, (unsigned)size, (unsigned)serial_size(s));
    PUT(SERIAL_MAGIC, sizeof SERIAL_MAGIC);
    PUT(MODEL_IDENTIFIER, strlen(MODEL_IDENTIFIER) + 1);
    PUT(sizes, sizeof sizes);
    PUT(s->r, MODEL_N_VARIABLES * sizeof *s->r);
    PUT(s->i, MODEL_N_VARIABLES * sizeof *s->i);
    PUT(s->b, MODEL_N_VARIABLES * sizeof *s->b);
    for (size_t k = 0; k < MODEL_N_VARIABLES; k++) {
        size_t n = s->s[k] != NULL ? strlen(s->s[k]) : 0;
        PUT(&n, sizeof n);
        if (n > 0) PUT(s->s[k], n);
    }
    PUT(&s->built, sizeof s->built);
    if (s->built) PUT(s->model, MODEL.size);
    return fmi2OK;
}

#define TAKE(pointer, bytes)                                                               \
    do {                                                                                   \
        if ((size_t)(end - in) < (bytes)) goto truncated;                                  \
        memcpy((pointer), in, (bytes));                                                    \
        in += (bytes);                                                                     \
    } while (0)

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component component,
                                               const fmi2Byte serializedState[], size_t size,
                                               fmi2FMUstate *FMUstate)
{
    INSTANCE("fmi2DeSerializeFMUstate");
    const char *in = (const char *)serializedState, *end = in + size;
    char magic[sizeof SERIAL_MAGIC];
    size_t sizes[2];
    size_t id_length = strlen(MODEL_IDENTIFIER) + 1;
    State *s;
    if (serializedState == NULL || FMUstate == NULL)
        return ERROR(c, "%s: fmi2DeSerializeFMUstate: NULL argument", MODEL_IDENTIFIER);
    if (size < sizeof magic + id_length + sizeof sizes ||
        memcmp(in, SERIAL_MAGIC, sizeof magic) != 0 ||
        memcmp(in + sizeof magic, MODEL_IDENTIFIER, id_length) != 0)
        return ERROR(c, "%s: fmi2DeSerializeFMUstate: not a serialised state of this FMU",
                     MODEL_IDENTIFIER);
    in += sizeof magic + id_length;
    memcpy(sizes, in, sizeof sizes);
    in += sizeof sizes;
    if (sizes[0] != MODEL_N_VARIABLES || sizes[1] != MODEL.size)
        return ERROR(c, "%s: fmi2DeSerializeFMUstate: the state is of another build of this "
                     "FMU (%u variables, %u model bytes; this one has %u, %u)",
                     MODEL_IDENTIFIER, (unsigned)sizes[0], (unsigned)sizes[1],
                     (unsigned)MODEL_N_VARIABLES, (unsigned)MODEL.size);
    s = calloc(1, sizeof *s);
    if (s == NULL || !allocate_values(&s->r, &s->i, &s->b, &s->s)) goto memory;
    TAKE(s->r, MODEL_N_VARIABLES * sizeof *s->r);
    TAKE(s->i, MODEL_N_VARIABLES * sizeof *s->i);
    TAKE(s->b, MODEL_N_VARIABLES * sizeof *s->b);
    for (size_t k = 0; k < MODEL_N_VARIABLES; k++) {
        size_t n;
        TAKE(&n, sizeof n);
        if ((size_t)(end - in) < n) goto truncated;
        if (MODEL_VARIABLES[k].type == TYPE_STRING) {
            if ((s->s[k] = malloc(n + 1)) == NULL) goto memory;
            memcpy(s->s[k], in, n);
            s->s[k][n] = '\0';
        }
        in += n;
    }
    TAKE(&s->built, sizeof s->built);
    if (s->built) {
        if ((s->model = malloc(MODEL.size > 0 ? MODEL.size : 1)) == NULL) goto memory;
        TAKE(s->model, MODEL.size);
    }
    free_state((State *)*FMUstate);
    *FMUstate = s;
    return fmi2OK;
truncated:
    free_state(s);
    return ERROR(c, "%s: fmi2DeSerializeFMUstate: truncated state (%u bytes)",
                 MODEL_IDENTIFIER, (unsigned)size);
memory:
    free_state(s);
    return ERROR(c, "%s: fmi2DeSerializeFMUstate: out of memory", MODEL_IDENTIFIER);
}

/* -- not supported ---------------------------------------------------------------------- */

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component component,
                                                    const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown,
                                                    const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[],
                                                    fmi2Real dvUnknown[])
{
    INSTANCE("fmi2GetDirectionalDerivative");
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown,
        (void)dvUnknown;
    return ERROR(c, "%s: fmi2GetDirectionalDerivative is not supported "
                 "(providesDirectionalDerivative is false)", MODEL_IDENTIFIER);
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component component,
                                                   const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[],
                                                   const fmi2Real value[])
{
    INSTANCE("fmi2SetRealInputDerivatives");
    (void)vr, (void)nvr, (void)order, (void)value;
    return ERROR(c, "%s: fmi2SetRealInputDerivatives is not supported "
                 "(canInterpolateInputs is false)", MODEL_IDENTIFIER);
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component component,
                                                    const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[],
                                                    fmi2Real value[])
{
    INSTANCE("fmi2GetRealOutputDerivatives");
    (void)vr, (void)nvr, (void)order, (void)value;
    return ERROR(c, "%s: fmi2GetRealOutputDerivatives is not supported "
                 "(maxOutputDerivativeOrder is 0)", MODEL_IDENTIFIER);
}

#define NO_STATUS(NAME, VT)                                                                \
    FMI2_Export fmi2Status NAME(fmi2Component component, const fmi2StatusKind kind,        \
                                VT *value)                                                 \
    {                                                                                      \
        INSTANCE(#NAME);                                                                   \
        (void)c;                                                                           \
        (void)kind;                                                                        \
        (void)value;                                                                       \
        /* no asynchronous steps: no status to report (FMI 2.0: fmi2Discard) */           \
        return fmi2Discard;                                                                \
    }

NO_STATUS(fmi2GetStatus, fmi2Status)
NO_STATUS(fmi2GetRealStatus, fmi2Real)
NO_STATUS(fmi2GetIntegerStatus, fmi2Integer)
NO_STATUS(fmi2GetBooleanStatus, fmi2Boolean)
NO_STATUS(fmi2GetStringStatus, fmi2String)
