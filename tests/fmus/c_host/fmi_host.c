/*
 * fmi_host.c - a minimal FMI 2.0 co-simulation host (Linux), used by tests/fmus/test_c_host.py
 * and docs/fmu_hosts.md to show how a non-Python tool loads the project's FMUs.
 *
 * Usage:
 *   fmi_host FMU_DIR MODEL_ID N_STEPS STEP_SIZE INPUT_VR INPUT_VALUE OUTPUT_VR
 *
 *   FMU_DIR      the unzipped FMU (holds modelDescription.xml, binaries/, resources/)
 *   MODEL_ID     the modelIdentifier: the binary is FMU_DIR/binaries/linux64/MODEL_ID.so
 *   N_STEPS      number of fmi2DoStep calls
 *   STEP_SIZE    communication step size in seconds
 *   INPUT_VR     value reference of a Real input, set to INPUT_VALUE before every step
 *                ("-": none, for an FMU without inputs; INPUT_VALUE is then ignored)
 *   OUTPUT_VR    value reference of a Real output, read after initialization and every step
 *
 * The input is set after fmi2SetupExperiment (its start value) and before every step.
 * Prints "t value" (%.17g) to stdout: one line at the start time (0), then one per step.
 * FMU log messages go to stderr. Exits non-zero with a message on any failed call.
 *
 * A pythonfmu FMU's binary does not link libpython: run it with LD_PRELOAD, PYTHONHOME and
 * PYTHONPATH set as docs/fmu_hosts.md describes (the C FMUs of build/fmus-c/ need nothing).
 *
 * Build: gcc -std=c99 -Wall -Wextra -Werror -I<fmi2 headers> fmi_host.c -o fmi_host -ldl
 * (fmpy ships the headers in <site-packages>/fmpy/c-code/).
 */
#define _XOPEN_SOURCE 700 /* realpath */

#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/* All the functions this host calls, looked up by their plain fmi2 names. */
typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInitializationMode;
    fmi2ExitInitializationModeTYPE *exitInitializationMode;
    fmi2SetRealTYPE *setReal;
    fmi2GetRealTYPE *getReal;
    fmi2DoStepTYPE *doStep;
    fmi2TerminateTYPE *terminate;
} Fmi2Api;

static const char *status_name(fmi2Status status)
{
    switch (status) {
    case fmi2OK: return "OK";
    case fmi2Warning: return "Warning";
    case fmi2Discard: return "Discard";
    case fmi2Error: return "Error";
    case fmi2Fatal: return "Fatal";
    case fmi2Pending: return "Pending";
    }
    return "?";
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    (void)env;
    fprintf(stderr, "[%s] %s (%s): ", status_name(status), instance ? instance : "?",
            category ? category : "");
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static int fail(const char *what)
{
    fprintf(stderr, "fmi_host: %s\n", what);
    return 1;
}

/* The status of the last failed call: after fmi2Fatal no FMI function may be called. */
static fmi2Status failed_status = fmi2OK;

/* fmi2OK and fmi2Warning let the simulation go on; anything else ends it. */
static int check(fmi2Status status, const char *call)
{
    if (status == fmi2OK || status == fmi2Warning) {
        return 0;
    }
    failed_status = status;
    fprintf(stderr, "fmi_host: %s returned %s\n", call, status_name(status));
    return 1;
}

/* dlsym() returns an object pointer; memcpy converts it to a function pointer portably. */
static int load_symbol(void *library, const char *name, void *function_pointer, size_t size)
{
    void *symbol = dlsym(library, name);
    if (symbol == NULL) {
        fprintf(stderr, "fmi_host: symbol %s not found: %s\n", name, dlerror());
        return 1;
    }
    memcpy(function_pointer, &symbol, size);
    return 0;
}

#define LOAD(api, field, name) load_symbol(library, name, &(api)->field, sizeof((api)->field))

static int load_api(void *library, Fmi2Api *api)
{
    return LOAD(api, instantiate, "fmi2Instantiate") ||
           LOAD(api, freeInstance, "fmi2FreeInstance") ||
           LOAD(api, setupExperiment, "fmi2SetupExperiment") ||
           LOAD(api, enterInitializationMode, "fmi2EnterInitializationMode") ||
           LOAD(api, exitInitializationMode, "fmi2ExitInitializationMode") ||
           LOAD(api, setReal, "fmi2SetReal") ||
           LOAD(api, getReal, "fmi2GetReal") ||
           LOAD(api, doStep, "fmi2DoStep") ||
           LOAD(api, terminate, "fmi2Terminate");
}

/* Copies the value of the first guid="..." attribute of FMU_DIR/modelDescription.xml. */
static int read_guid(const char *fmu_dir, char *guid, size_t size)
{
    char path[PATH_MAX];
    char *text;
    const char *start;
    const char *end;
    long length;
    FILE *file;

    snprintf(path, sizeof path, "%s/modelDescription.xml", fmu_dir);
    file = fopen(path, "rb");
    if (file == NULL) {
        fprintf(stderr, "fmi_host: cannot open %s: %s\n", path, strerror(errno));
        return 1;
    }
    if (fseek(file, 0, SEEK_END) != 0 || (length = ftell(file)) < 0 || fseek(file, 0, SEEK_SET)) {
        fclose(file);
        return fail("cannot size modelDescription.xml");
    }
    text = malloc((size_t)length + 1);
    if (text == NULL || fread(text, 1, (size_t)length, file) != (size_t)length) {
        free(text);
        fclose(file);
        return fail("cannot read modelDescription.xml");
    }
    fclose(file);
    text[length] = '\0';

    start = strstr(text, "guid=\"");
    end = start ? strchr(start + 6, '"') : NULL;
    if (end == NULL || (size_t)(end - start - 6) >= size) {
        free(text);
        return fail("no guid=\"...\" attribute in modelDescription.xml");
    }
    memcpy(guid, start + 6, (size_t)(end - start - 6));
    guid[end - start - 6] = '\0';
    free(text);
    return 0;
}

/* "file://" + absolute path of FMU_DIR/resources; spaces become %20 (the only escape
 * pythonfmu decodes). */
static int resource_uri(const char *fmu_dir, char *uri, size_t size)
{
    char absolute[PATH_MAX];
    size_t n = 0;
    const char *c;

    if (realpath(fmu_dir, absolute) == NULL) {
        fprintf(stderr, "fmi_host: %s: %s\n", fmu_dir, strerror(errno));
        return 1;
    }
    n = (size_t)snprintf(uri, size, "file://");
    for (c = absolute; *c != '\0' && n + 4 < size; c++) {
        if (*c == ' ') {
            memcpy(uri + n, "%20", 3);
            n += 3;
        } else {
            uri[n++] = *c;
        }
    }
    if (n + sizeof "/resources" > size) {
        return fail("resource path too long");
    }
    memcpy(uri + n, "/resources", sizeof "/resources");
    return 0;
}

static int parse_long(const char *text, const char *what, long *value)
{
    char *end;
    errno = 0;
    *value = strtol(text, &end, 10);
    if (errno != 0 || end == text || *end != '\0' || *value < 0) {
        fprintf(stderr, "fmi_host: bad %s: %s\n", what, text);
        return 1;
    }
    return 0;
}

static int parse_double(const char *text, const char *what, double *value)
{
    char *end;
    errno = 0;
    *value = strtod(text, &end);
    if (errno != 0 || end == text || *end != '\0') {
        fprintf(stderr, "fmi_host: bad %s: %s\n", what, text);
        return 1;
    }
    return 0;
}

/* After a failed call: frees the instance unless the FMU reported fmi2Fatal. */
static int release(const Fmi2Api *api, fmi2Component component)
{
    if (failed_status != fmi2Fatal) {
        api->freeInstance(component);
    }
    return 1;
}

/* pythonfmu's binary finalizes its embedded interpreter from a static destructor at process
 * exit (dlclose never unloads it: it has STB_GNU_UNIQUE symbols). By then the C++ static
 * destructors of scipy's _uarray extension have dropped their references and Py_Finalize
 * sometimes crashes (use after free). The set's FMUs avoid it themselves (their status
 * layer, fmus/shim/status_shim.c, registers the finalization with atexit); a host can still
 * finalize explicitly, once, after every instance is freed, as this one does unless
 * FMI_HOST_NO_FINALIZE is set (tests/fmus/test_c_host.py: a host that does not, like fmuCheck).
 * The symbol is pythonfmu's own, other FMUs do not have it. */
static void finalize_python(void *library)
{
    if (getenv("FMI_HOST_NO_FINALIZE") != NULL) return;
    void *symbol = dlsym(library, "finalizePythonInterpreter");
    void (*finalize)(void);
    if (symbol != NULL) {
        memcpy(&finalize, &symbol, sizeof finalize);
        finalize();
    }
}

static int simulate(const Fmi2Api *api, const char *instance_name, const char *guid,
                    const char *uri, long n_steps, double step_size, int has_input,
                    fmi2ValueReference input_vr, double input_value,
                    fmi2ValueReference output_vr)
{
    const double start_time = 0.0;
    const double stop_time = start_time + (double)n_steps * step_size;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component component;
    fmi2Real output;
    long i;

    /* loggingOn = fmi2True: with fmi2False pythonfmu drops every message, errors included. */
    component = api->instantiate(instance_name, fmi2CoSimulation, guid, uri, &callbacks,
                                 fmi2False, fmi2True);
    if (component == NULL) {
        return fail("fmi2Instantiate failed");
    }
    if (check(api->setupExperiment(component, fmi2False, 0.0, start_time, fmi2True, stop_time),
              "fmi2SetupExperiment") ||
        (has_input &&
         check(api->setReal(component, &input_vr, 1, &input_value), "fmi2SetReal")) ||
        check(api->enterInitializationMode(component), "fmi2EnterInitializationMode") ||
        check(api->exitInitializationMode(component), "fmi2ExitInitializationMode") ||
        check(api->getReal(component, &output_vr, 1, &output), "fmi2GetReal")) {
        return release(api, component);
    }
    printf("%.17g %.17g\n", start_time, output);

    for (i = 0; i < n_steps; i++) {
        const double t = start_time + (double)i * step_size;
        const double t_next = start_time + (double)(i + 1) * step_size;
        if ((has_input &&
             check(api->setReal(component, &input_vr, 1, &input_value), "fmi2SetReal")) ||
            check(api->doStep(component, t, t_next - t, fmi2True), "fmi2DoStep") ||
            check(api->getReal(component, &output_vr, 1, &output), "fmi2GetReal")) {
            return release(api, component);
        }
        printf("%.17g %.17g\n", t_next, output);
    }

    if (check(api->terminate(component), "fmi2Terminate")) {
        return release(api, component);
    }
    api->freeInstance(component);
    return 0;
}

int main(int argc, char **argv)
{
    char path[PATH_MAX];
    char guid[128];
    char uri[3 * PATH_MAX + 32];
    long n_steps, input_vr = 0, output_vr;
    int has_input = strcmp(argv[argc > 5 ? 5 : 0], "-") != 0;
    double step_size, input_value;
    Fmi2Api api;
    void *library;
    int result;

    if (argc != 8) {
        fprintf(stderr, "usage: %s FMU_DIR MODEL_ID N_STEPS STEP_SIZE INPUT_VR INPUT_VALUE "
                        "OUTPUT_VR\n", argv[0]);
        return 2;
    }
    if (parse_long(argv[3], "N_STEPS", &n_steps) || parse_double(argv[4], "STEP_SIZE", &step_size) ||
        (has_input && parse_long(argv[5], "INPUT_VR", &input_vr)) ||
        parse_double(argv[6], "INPUT_VALUE", &input_value) ||
        parse_long(argv[7], "OUTPUT_VR", &output_vr)) {
        return 2;
    }
    if (read_guid(argv[1], guid, sizeof guid) || resource_uri(argv[1], uri, sizeof uri)) {
        return 1;
    }

    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (library == NULL) {
        fprintf(stderr, "fmi_host: dlopen failed: %s\n", dlerror());
        return 1;
    }
    if (load_api(library, &api)) {
        dlclose(library);
        return 1;
    }

    result = simulate(&api, argv[2], guid, uri, n_steps, step_size, has_input,
                      (fmi2ValueReference)input_vr, input_value, (fmi2ValueReference)output_vr);
    if (fflush(stdout) != 0) {
        result = fail("cannot write to stdout");
    }
    finalize_python(library);
    dlclose(library);
    return result;
}
