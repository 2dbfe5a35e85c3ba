/*
 * status_shim.c - the linux64 binary of every FMU of the set: a thin FMI 2.0 layer in front
 * of pythonfmu 0.7's binary, which build.py ships beside it as MODEL_ID_pythonfmu.so.
 *
 * It exists for two things pythonfmu's binary cannot do (docs/fmu_hosts.md, "Status and
 * exit"):
 *
 * 1. Return fmi2Error. pythonfmu returns fmi2OK from every call whose Python method returns,
 *    fmi2Discard from a doStep whose do_step returns False, and fmi2Fatal (after releasing
 *    the instance's Python objects) when a Python exception escapes. The FMU's Python code
 *    therefore never raises: it logs the reason with status fmi2Error and returns. This
 *    layer passes the host's callbacks through its own logger, which records the worst
 *    status logged during each call; a call during which the FMU logged fmi2Error (or
 *    fmi2Fatal) returns fmi2Error (or fmi2Fatal) instead of a milder status.
 * 2. Finalize the interpreter before exit() destroys the C++ statics of extension modules
 *    (scipy's _uarray). pythonfmu's binary finalizes from its static destructor, which runs
 *    after them: 15-30 % of C-host runs then end with SIGSEGV. This layer registers the
 *    binary's finalizePythonInterpreter with atexit() after the Python code is loaded, so
 *    it runs before those destructors (atexit handlers run in reverse order of
 *    registration). It is a no-op where the host's process already had an interpreter
 *    (fmpy) and when the host already called finalizePythonInterpreter.
 *
 * pythonfmu filters its log messages on loggingOn, so this layer instantiates it with
 * logging on and filters itself: messages of status fmi2Warning and worse always reach the
 * host's logger, the others only while the host has logging on (categories are not
 * filtered). Everything else is passed through unchanged.
 *
 * Built by build.py: gcc -shared -fPIC -O2 -Wl,-z,nodelete -I<fmpy c-code> ... -ldl
 * (nodelete: the atexit handler must stay mapped until exit, and pythonfmu's binary is never
 * unloaded either).
 */
#define _GNU_SOURCE /* dladdr */

#include <dlfcn.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions callbacks; /* handed to pythonfmu: our logger, our environment */
    const fmi2CallbackFunctions *host;
    fmi2Boolean host_logging;
    fmi2Status worst; /* worst status logged during the current call */
} Shim;

static void *real_library = NULL;

static void *real(const char *name)
{
    if (real_library == NULL) {
        Dl_info info;
        static const char suffix[] = "_pythonfmu.so";
        if (dladdr((void *)&real, &info) == 0 || info.dli_fname == NULL) return NULL;
        size_t n = strlen(info.dli_fname);
        if (n < 3 || strcmp(info.dli_fname + n - 3, ".so") != 0) return NULL;
        char *path = malloc(n - 3 + sizeof suffix);
        if (path == NULL) return NULL;
        memcpy(path, info.dli_fname, n - 3);
        memcpy(path + n - 3, suffix, sizeof suffix);
        real_library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        free(path);
        if (real_library == NULL) return NULL;
    }
    return dlsym(real_library, name);
}

#define REAL(type, name) ((type *)real(name))

static void shim_logger(fmi2ComponentEnvironment environment, fmi2String instance,
                        fmi2Status status, fmi2String category, fmi2String message, ...)
{
    Shim *s = (Shim *)environment;
    if (status > s->worst) s->worst = status;
    if (s->host == NULL || s->host->logger == NULL) return;
    if (s->host_logging || status >= fmi2Warning) {
        /* passed on as pythonfmu passes it: as the format, without arguments (hosts such
         * as fmpy's callers do not format) */
        s->host->logger(s->host->componentEnvironment, instance, status, category, message);
    }
}

typedef void FinalizeTYPE(void);

static void finalize_interpreter(void)
{
    FinalizeTYPE *finalize = REAL(FinalizeTYPE, "finalizePythonInterpreter");
    if (finalize != NULL) finalize();
}

/* Registered after each load of Python code (instantiation, initialization): the last
 * registration, made after every extension module was imported, runs first. */
static void register_finalizer(void)
{
    atexit(finalize_interpreter);
}

static fmi2Status outcome(Shim *s, fmi2Status status)
{
    if (s->worst >= fmi2Error && status < s->worst) return s->worst;
    return status;
}

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export void finalizePythonInterpreter(void) { finalize_interpreter(); }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                                          fmi2String fmuGUID, fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn)
{
    fmi2InstantiateTYPE *instantiate = REAL(fmi2InstantiateTYPE, "fmi2Instantiate");
    if (instantiate == NULL) {
        if (functions != NULL && functions->logger != NULL)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                              "logStatusError", "%s: cannot load the pythonfmu binary "
                              "(binaries/linux64/<model>_pythonfmu.so): %s", "status_shim",
                              dlerror());
        return NULL;
    }
    Shim *s = calloc(1, sizeof *s);
    if (s == NULL) return NULL;
    s->host = functions;
    s->host_logging = loggingOn;
    if (functions != NULL) s->callbacks = *functions;
    s->callbacks.logger = shim_logger;
    s->callbacks.componentEnvironment = s;
    s->inner = instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &s->callbacks,
                           visible, fmi2True);
    if (s->inner == NULL) {
        free(s);
        return NULL;
    }
    register_finalizer();
    return s;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c)
{
    Shim *s = (Shim *)c;
    if (s == NULL) return;
    REAL(fmi2FreeInstanceTYPE, "fmi2FreeInstance")(s->inner);
    free(s);
}

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn,
                                           size_t nCategories, const fmi2String categories[])
{
    Shim *s = (Shim *)c;
    (void)nCategories;
    (void)categories;
    s->host_logging = loggingOn;
    return fmi2OK;
}

/* A call forwarded with the status outcome; BODY is the call of the real function. */
#define FORWARD(BODY)                                                                      \
    Shim *s = (Shim *)c;                                                                   \
    s->worst = fmi2OK;                                                                     \
    fmi2Status status = (BODY);                                                            \
    return outcome(s, status)

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                                           fmi2Real tolerance, fmi2Real startTime,
                                           fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    FORWARD(REAL(fmi2SetupExperimentTYPE, "fmi2SetupExperiment")(
        s->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime));
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    FORWARD(REAL(fmi2EnterInitializationModeTYPE, "fmi2EnterInitializationMode")(s->inner));
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Shim *s = (Shim *)c;
    s->worst = fmi2OK;
    fmi2Status status =
        REAL(fmi2ExitInitializationModeTYPE, "fmi2ExitInitializationMode")(s->inner);
    register_finalizer(); /* the model is built now: every module it needs is imported */
    return outcome(s, status);
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c)
{
    FORWARD(REAL(fmi2TerminateTYPE, "fmi2Terminate")(s->inner));
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c)
{
    FORWARD(REAL(fmi2ResetTYPE, "fmi2Reset")(s->inner));
}

#define GETSET(NAME, VT, CONST)                                                            \
    FMI2_Export fmi2Status NAME(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                                CONST VT value[])                                        \
    {                                                                                      \
        FORWARD(REAL(NAME##TYPE, #NAME)(s->inner, vr, nvr, value));                        \
    }

GETSET(fmi2GetReal, fmi2Real, )
GETSET(fmi2GetInteger, fmi2Integer, )
GETSET(fmi2GetBoolean, fmi2Boolean, )
GETSET(fmi2GetString, fmi2String, )
GETSET(fmi2SetReal, fmi2Real, const)
GETSET(fmi2SetInteger, fmi2Integer, const)
GETSET(fmi2SetBoolean, fmi2Boolean, const)
GETSET(fmi2SetString, fmi2String, const)

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FORWARD(REAL(fmi2GetFMUstateTYPE, "fmi2GetFMUstate")(s->inner, state));
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    FORWARD(REAL(fmi2SetFMUstateTYPE, "fmi2SetFMUstate")(s->inner, state));
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    FORWARD(REAL(fmi2FreeFMUstateTYPE, "fmi2FreeFMUstate")(s->inner, state));
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state,
                                                  size_t *size)
{
    FORWARD(REAL(fmi2SerializedFMUstateSizeTYPE, "fmi2SerializedFMUstateSize")(s->inner,
                                                                              state, size));
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state,
                                             fmi2Byte serializedState[], size_t size)
{
    FORWARD(REAL(fmi2SerializeFMUstateTYPE, "fmi2SerializeFMUstate")(s->inner, state,
                                                                    serializedState, size));
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c,
                                               const fmi2Byte serializedState[], size_t size,
                                               fmi2FMUstate *state)
{
    FORWARD(REAL(fmi2DeSerializeFMUstateTYPE, "fmi2DeSerializeFMUstate")(
        s->inner, serializedState, size, state));
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
                                                    const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown,
                                                    const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[],
                                                    fmi2Real dvUnknown[])
{
    FORWARD(REAL(fmi2GetDirectionalDerivativeTYPE, "fmi2GetDirectionalDerivative")(
        s->inner, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown));
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c,
                                                   const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[],
                                                   const fmi2Real value[])
{
    FORWARD(REAL(fmi2SetRealInputDerivativesTYPE, "fmi2SetRealInputDerivatives")(
        s->inner, vr, nvr, order, value));
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c,
                                                    const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[],
                                                    fmi2Real value[])
{
    FORWARD(REAL(fmi2GetRealOutputDerivativesTYPE, "fmi2GetRealOutputDerivatives")(
        s->inner, vr, nvr, order, value));
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize,
                                  fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint)
{
    FORWARD(REAL(fmi2DoStepTYPE, "fmi2DoStep")(s->inner, currentCommunicationPoint,
                                               communicationStepSize,
                                               noSetFMUStatePriorToCurrentCommunicationPoint));
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c)
{
    FORWARD(REAL(fmi2CancelStepTYPE, "fmi2CancelStep")(s->inner));
}

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind,
                                     fmi2Status *value)
{
    FORWARD(REAL(fmi2GetStatusTYPE, "fmi2GetStatus")(s->inner, kind, value));
}

#define STATUS(NAME, VT)                                                                   \
    FMI2_Export fmi2Status NAME(fmi2Component c, const fmi2StatusKind kind, VT *value)     \
    {                                                                                      \
        FORWARD(REAL(NAME##TYPE, #NAME)(s->inner, kind, value));                           \
    }

STATUS(fmi2GetRealStatus, fmi2Real)
STATUS(fmi2GetIntegerStatus, fmi2Integer)
STATUS(fmi2GetBooleanStatus, fmi2Boolean)
STATUS(fmi2GetStringStatus, fmi2String)
