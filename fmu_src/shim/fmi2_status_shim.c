/*
 * FMI 2.0 status shim for a pythonfmu FMU (Linux).
 *
 * pythonfmu's native wrapper can only answer fmi2OK, fmi2Discard (do_step
 * returned False) or fmi2Fatal (a Python exception, whose message is lost
 * and which leaves the instance unusable). The FMI standard wants fmi2Error
 * for an invalid parameter or input. This shim is the FMU's binary: it
 * loads the pythonfmu wrapper that lies beside it and forwards every FMI
 * call. While a call runs it watches the messages the Python slave logs;
 * a call during which the slave logged a message of status fmi2Error (or
 * worse) returns fmi2Error. Error messages always reach the importer's
 * logger; other messages only while debug logging is on (and, if the
 * importer chose categories, only for those).
 *
 * Build: cc -shared -fPIC -O2 -I<FMI 2.0 headers> -DINNER_NAME='"x.so"'
 *        fmi2_status_shim.c -o <modelIdentifier>.so -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef INNER_NAME
#error "define INNER_NAME, the file name of the pythonfmu wrapper"
#endif

#define MAX_CATEGORIES 32

typedef struct {
    fmi2GetTypesPlatformTYPE *GetTypesPlatform;
    fmi2GetVersionTYPE *GetVersion;
    fmi2SetDebugLoggingTYPE *SetDebugLogging;
    fmi2InstantiateTYPE *Instantiate;
    fmi2FreeInstanceTYPE *FreeInstance;
    fmi2SetupExperimentTYPE *SetupExperiment;
    fmi2EnterInitializationModeTYPE *EnterInitializationMode;
    fmi2ExitInitializationModeTYPE *ExitInitializationMode;
    fmi2TerminateTYPE *Terminate;
    fmi2ResetTYPE *Reset;
    fmi2GetRealTYPE *GetReal;
    fmi2GetIntegerTYPE *GetInteger;
    fmi2GetBooleanTYPE *GetBoolean;
    fmi2GetStringTYPE *GetString;
    fmi2SetRealTYPE *SetReal;
    fmi2SetIntegerTYPE *SetInteger;
    fmi2SetBooleanTYPE *SetBoolean;
    fmi2SetStringTYPE *SetString;
    fmi2GetFMUstateTYPE *GetFMUstate;
    fmi2SetFMUstateTYPE *SetFMUstate;
    fmi2FreeFMUstateTYPE *FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *GetRealOutputDerivatives;
    fmi2DoStepTYPE *DoStep;
    fmi2CancelStepTYPE *CancelStep;
    fmi2GetStatusTYPE *GetStatus;
    fmi2GetRealStatusTYPE *GetRealStatus;
    fmi2GetIntegerStatusTYPE *GetIntegerStatus;
    fmi2GetBooleanStatusTYPE *GetBooleanStatus;
    fmi2GetStringStatusTYPE *GetStringStatus;
} Api;

typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions outer;     /* the importer's callbacks */
    fmi2CallbackFunctions mine;      /* what the inner wrapper gets */
    int logging_on;
    size_t n_categories;
    char *categories[MAX_CATEGORIES];
    int error_logged;                /* set while a call runs */
    char instance_name[256];
} Shim;

static Api api;
static int api_loaded = 0;

static void *inner_symbol(void *lib, const char *name) {
    return dlsym(lib, name);
}

static int load_api(char *why, size_t why_size) {
    Dl_info info;
    char path[4096];
    char *slash;
    void *lib;
    if (api_loaded) return 1;
    if (!dladdr((void *)&load_api, &info) || !info.dli_fname) {
        snprintf(why, why_size, "cannot locate the FMU binary");
        return 0;
    }
    snprintf(path, sizeof path, "%s", info.dli_fname);
    slash = strrchr(path, '/');
    if (slash) slash[1] = '\0'; else path[0] = '\0';
    strncat(path, INNER_NAME, sizeof path - strlen(path) - 1);
    /* Kept loaded for the life of the process: pythonfmu's wrapper owns a
       thread and the Python interpreter state, which must not be torn down
       while the process may still use Python. */
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        snprintf(why, why_size, "cannot load %s: %s (a non-Python host needs "
                 "libpython, e.g. LD_PRELOAD=libpython3.x.so)", path, dlerror());
        return 0;
    }
#define LOAD(f) api.f = (fmi2##f##TYPE *)inner_symbol(lib, "fmi2" #f)
    LOAD(GetTypesPlatform); LOAD(GetVersion); LOAD(SetDebugLogging);
    LOAD(Instantiate); LOAD(FreeInstance); LOAD(SetupExperiment);
    LOAD(EnterInitializationMode); LOAD(ExitInitializationMode);
    LOAD(Terminate); LOAD(Reset);
    LOAD(GetReal); LOAD(GetInteger); LOAD(GetBoolean); LOAD(GetString);
    LOAD(SetReal); LOAD(SetInteger); LOAD(SetBoolean); LOAD(SetString);
    LOAD(GetFMUstate); LOAD(SetFMUstate); LOAD(FreeFMUstate);
    LOAD(SerializedFMUstateSize); LOAD(SerializeFMUstate);
    LOAD(DeSerializeFMUstate); LOAD(GetDirectionalDerivative);
    LOAD(SetRealInputDerivatives); LOAD(GetRealOutputDerivatives);
    LOAD(DoStep); LOAD(CancelStep); LOAD(GetStatus); LOAD(GetRealStatus);
    LOAD(GetIntegerStatus); LOAD(GetBooleanStatus); LOAD(GetStringStatus);
#undef LOAD
    if (!api.Instantiate || !api.FreeInstance || !api.DoStep) {
        snprintf(why, why_size, "%s is not an FMI 2.0 binary", path);
        return 0;
    }
    api_loaded = 1;
    return 1;
}

static int category_enabled(const Shim *s, fmi2String category) {
    size_t i;
    if (!s->logging_on) return 0;
    if (s->n_categories == 0) return 1;
    if (!category) return 0;
    for (i = 0; i < s->n_categories; i++)
        if (strcmp(s->categories[i], category) == 0) return 1;
    return 0;
}

/* Logger handed to the inner wrapper: pythonfmu passes the message as the
   format string, without arguments; it is forwarded verbatim. */
static void shim_logger(fmi2ComponentEnvironment env, fmi2String name,
                        fmi2Status status, fmi2String category,
                        fmi2String message, ...) {
    Shim *s = (Shim *)env;
    if (!s) return;
    if (status >= fmi2Error) s->error_logged = 1;
    if (s->outer.logger && (status >= fmi2Error || category_enabled(s, category)))
        s->outer.logger(s->outer.componentEnvironment, name, status,
                        category ? category : "", "%s", message ? message : "");
}

static void outer_log(const fmi2CallbackFunctions *cb, fmi2String name,
                      fmi2Status status, const char *message) {
    if (cb && cb->logger)
        cb->logger(cb->componentEnvironment, name ? name : "", status,
                   "logStatusError", "%s", message);
}

static fmi2Status mapped(Shim *s, fmi2Status status) {
    if (s->error_logged && status < fmi2Error) status = fmi2Error;
    return status;
}

#define SHIM(c) Shim *s = (Shim *)(c); if (!s) return fmi2Error; s->error_logged = 0
#define FWD(f, ...) do { if (!api.f) return fmi2Error; \
        return mapped(s, api.f(__VA_ARGS__)); } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                              fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    char why[4600];
    Shim *s;
    if (!load_api(why, sizeof why)) {
        outer_log(functions, instanceName, fmi2Fatal, why);
        return NULL;
    }
    s = (Shim *)calloc(1, sizeof(Shim));
    if (!s) return NULL;
    if (functions) s->outer = *functions;
    s->mine = s->outer;
    s->mine.logger = shim_logger;
    s->mine.componentEnvironment = s;
    s->logging_on = loggingOn;
    snprintf(s->instance_name, sizeof s->instance_name, "%s",
             instanceName ? instanceName : "");
    s->inner = api.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                               &s->mine, visible, fmi2True);
    if (!s->inner) {
        free(s);
        return NULL;
    }
    return s;
}

static void clear_categories(Shim *s) {
    size_t i;
    for (i = 0; i < s->n_categories; i++) free(s->categories[i]);
    s->n_categories = 0;
}

void fmi2FreeInstance(fmi2Component c) {
    Shim *s = (Shim *)c;
    if (!s) return;
    api.FreeInstance(s->inner);
    clear_categories(s);
    free(s);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn,
                               size_t nCategories, const fmi2String categories[]) {
    size_t i;
    SHIM(c);
    clear_categories(s);
    s->logging_on = loggingOn;
    for (i = 0; i < nCategories && i < MAX_CATEGORIES; i++) {
        s->categories[i] = strdup(categories[i] ? categories[i] : "");
        s->n_categories++;
    }
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    SHIM(c);
    FWD(SetupExperiment, s->inner, toleranceDefined, tolerance, startTime,
                             stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    SHIM(c); FWD(EnterInitializationMode, s->inner);
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    SHIM(c); FWD(ExitInitializationMode, s->inner);
}
fmi2Status fmi2Terminate(fmi2Component c) { SHIM(c); FWD(Terminate, s->inner); }
fmi2Status fmi2Reset(fmi2Component c) { SHIM(c); FWD(Reset, s->inner); }

#define GETSET(Kind, T)                                                          \
    fmi2Status fmi2Get##Kind(fmi2Component c, const fmi2ValueReference vr[],   \
                             size_t nvr, T value[]) {                          \
        SHIM(c); FWD(Get##Kind, s->inner, vr, nvr, value);         \
    }                                                                           \
    fmi2Status fmi2Set##Kind(fmi2Component c, const fmi2ValueReference vr[],   \
                             size_t nvr, const T value[]) {                    \
        SHIM(c); FWD(Set##Kind, s->inner, vr, nvr, value);         \
    }
GETSET(Real, fmi2Real)
GETSET(Integer, fmi2Integer)
GETSET(Boolean, fmi2Boolean)
GETSET(String, fmi2String)
#undef GETSET

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    SHIM(c); FWD(GetFMUstate, s->inner, state);
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    SHIM(c); FWD(SetFMUstate, s->inner, state);
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    SHIM(c); FWD(FreeFMUstate, s->inner, state);
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    SHIM(c); FWD(SerializedFMUstateSize, s->inner, state, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state,
                                 fmi2Byte bytes[], size_t size) {
    SHIM(c); FWD(SerializeFMUstate, s->inner, state, bytes, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[],
                                   size_t size, fmi2FMUstate *state) {
    SHIM(c); FWD(DeSerializeFMUstate, s->inner, bytes, size, state);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
                                        const fmi2ValueReference vUnknown[], size_t nUnknown,
                                        const fmi2ValueReference vKnown[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    SHIM(c);
    FWD(GetDirectionalDerivative, s->inner, vUnknown, nUnknown, vKnown, nKnown,
                                      dvKnown, dvUnknown);
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    SHIM(c); FWD(SetRealInputDerivatives, s->inner, vr, nvr, order, value);
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    SHIM(c); FWD(GetRealOutputDerivatives, s->inner, vr, nvr, order, value);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    SHIM(c);
    FWD(DoStep, s->inner, currentCommunicationPoint, communicationStepSize,
                    noSetFMUStatePriorToCurrentPoint);
}
fmi2Status fmi2CancelStep(fmi2Component c) { SHIM(c); FWD(CancelStep, s->inner); }

#define STATUS(Kind, T)                                                          \
    fmi2Status fmi2Get##Kind##Status(fmi2Component c, const fmi2StatusKind k,  \
                                     T *value) {                                \
        SHIM(c); FWD(Get##Kind##Status, s->inner, k, value);         \
    }
STATUS(, fmi2Status)
STATUS(Real, fmi2Real)
STATUS(Integer, fmi2Integer)
STATUS(Boolean, fmi2Boolean)
STATUS(String, fmi2String)
#undef STATUS
