/* fmi2_me_api.c -- the FMI 2.0 Model Exchange functions, written once over
 * any nrm model with a Model Exchange side (nrm_me.h, nrm_me_base.c).
 *
 * Values, validation and the error state are those of the co-simulation
 * FMU (nrm_model_base.c): a rejected call returns fmi2Error with a logged
 * message (category logStatusError) and the instance is invalid until
 * fmi2Reset. The host integrates the continuous states; the derivatives
 * are the extra Real variables (value references n_vars ...) of the Model
 * Exchange description. FMU states are not provided in Model Exchange
 * (canGetAndSetFMUstate is false): the host's solver owns the states.
 */
#include "fmi2Functions.h"
#include "nrm_model.h"
#include "nrm_me_base.h"
#include "nrm_limits.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <windows.h>
static SRWLOCK registry_lock = SRWLOCK_INIT;
#define LOCK() AcquireSRWLockExclusive(&registry_lock)
#define UNLOCK() ReleaseSRWLockExclusive(&registry_lock)
#else
#include <pthread.h>
static pthread_mutex_t registry_lock = PTHREAD_MUTEX_INITIALIZER;
#define LOCK() pthread_mutex_lock(&registry_lock)
#define UNLOCK() pthread_mutex_unlock(&registry_lock)
#endif

#define COMPONENT_MAGIC 0x6e726d4du /* "nrmM" */

typedef struct {
    unsigned magic;
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
    int logging_on;
    nrm_instance *m;
    nrm_me *me;
    int status;
} component;

static component **registry = NULL;
static size_t n_registry = 0, max_registry = 0;

static int register_component(component *c) {
    int ok = 1;
    LOCK();
    if (n_registry == max_registry) {
        size_t max = max_registry ? 2 * max_registry : 16;
        component **grown = (component **)realloc(registry, max * sizeof(component *));
        if (grown) { registry = grown; max_registry = max; }
        else ok = 0;
    }
    if (ok) registry[n_registry++] = c;
    UNLOCK();
    return ok;
}

static int unregister_component(const void *p) {
    size_t i;
    int found = 0;
    LOCK();
    for (i = 0; i < n_registry; i++)
        if ((const void *)registry[i] == p) {
            registry[i] = registry[--n_registry];
            found = 1;
            break;
        }
    if (n_registry == 0) {
        free(registry);
        registry = NULL;
        max_registry = 0;
    }
    UNLOCK();
    return found;
}

static component *live(const void *p) {
    size_t i;
    component *c = NULL;
    if (!p) return NULL;
    LOCK();
    for (i = 0; i < n_registry; i++)
        if ((const void *)registry[i] == p) { c = registry[i]; break; }
    UNLOCK();
    if (c && c->magic != COMPONENT_MAGIC) c = NULL;
    return c;
}

static char *dup_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *d = (char *)malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

static void log_error(component *c, const char *message) {
    c->status = fmi2Error;
    if (c->logger)
        c->logger(c->environment, c->name, fmi2Error, "logStatusError", "%s", message);
}

static void fail(component *c, const char *format, ...) {
    char message[NRM_MSG_SIZE + 256];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    nrm_invalidate(c->m, message);
    log_error(c, message);
}

static void refuse(component *c, const char *format, ...) {
    char message[NRM_MSG_SIZE + 256];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    log_error(c, message);
}

static fmi2Status model_error(component *c, const char *what) {
    fail(c, "%s: %s", what, c->m->msg);
    return fmi2Error;
}

static int not_failed(component *c, const char *what) {
    if (!c->m->failed) return 1;
    fail(c, "%s: the FMU is in error state since an earlier call was rejected (%s); call "
         "fmi2Reset", what, c->m->why);
    return 0;
}

#define COMPONENT(p) component *c = live(p); if (!c) return fmi2Error; c->status = fmi2OK

/* A Model Exchange call after initialization. */
#define RUNNING(p, what)                                                             \
    COMPONENT(p);                                                                    \
    if (!not_failed(c, what)) return fmi2Error;                                      \
    if (!c->me->started) {                                                           \
        fail(c, "%s: the FMU is not initialized (fmi2ExitInitializationMode failed " \
             "or was not called)", what);                                            \
        return fmi2Error;                                                            \
    }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void free_component(component *c) {
    nrm_me_free(c->me);
    nrm_free(c->m);
    free(c->name);
    free(c);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                              fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    const nrm_model *model = &nrm_this_model;
    component *c = (component *)calloc(1, sizeof(component));
    (void)visible;
    (void)fmuResourceLocation;
    if (c && functions) {
        c->logger = functions->logger;
        c->environment = functions->componentEnvironment;
    }
    if (c) c->name = dup_string(instanceName ? instanceName : "");
    if (!c || !c->name) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName ? instanceName : "",
                              fmi2Error, "logStatusError", "%s", "fmi2Instantiate: out of memory");
        free(c);
        return NULL;
    }
    c->logging_on = loggingOn != fmi2False;
    if (fmuType != fmi2ModelExchange) {
        refuse(c, "fmi2Instantiate: this FMU is the Model Exchange build; the co-simulation "
               "FMU of the same model is its own file");
    } else if (!fmuGUID || strcmp(fmuGUID, model->guid) != 0) {
        refuse(c, "fmi2Instantiate: fmuGUID %.300s does not match this FMU's GUID %s: the "
               "host read the modelDescription.xml of another build",
               fmuGUID ? fmuGUID : "(NULL)", model->guid);
    } else if (!(c->m = nrm_new(model)) || !(c->me = nrm_me_new(c->m, &nrm_this_me_model)) ||
               !register_component(c)) {
        refuse(c, "fmi2Instantiate: out of memory");
    } else {
        c->magic = COMPONENT_MAGIC;
        return c;
    }
    free_component(c);
    return NULL;
}

void fmi2FreeInstance(fmi2Component p) {
    component *c = live(p);
    if (!c || !unregister_component(c)) return;
    c->magic = 0;
    free_component(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component p, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    COMPONENT(p);
    if (nCategories > 0 && !categories) {
        fail(c, "fmi2SetDebugLogging: %lu categories but no array", (unsigned long)nCategories);
        return fmi2Error;
    }
    c->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component p, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    COMPONENT(p);
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (!not_failed(c, "fmi2SetupExperiment")) return fmi2Error;
    if (!(isfinite(startTime) && startTime >= 0.0)) {
        nrm_fail(c->m, "startTime = %r s is not allowed; allowed: %s", startTime,
                 COMMON_START_TIMES);
        return model_error(c, "fmi2SetupExperiment");
    }
    nrm_set_start(c->m, startTime);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component p) {
    COMPONENT(p);
    return not_failed(c, "fmi2EnterInitializationMode") ? fmi2OK : fmi2Error;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component p) {
    COMPONENT(p);
    if (nrm_initialize(c->m, c->m->t_setup) != NRM_OK ||
        nrm_me_start(c->me, c->m->t_setup) != NRM_OK)
        return model_error(c, "fmi2ExitInitializationMode");
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component p) {
    COMPONENT(p);
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component p) {
    COMPONENT(p);
    nrm_reset(c->m);
    nrm_me_reset(c->me);
    return fmi2OK;
}

/* --- values ------------------------------------------------------------ */

enum { T_REAL, T_INTEGER, T_BOOLEAN };
static const char *const kind_name[] = {"Real", "Integer", "Boolean"};

static int check_types(component *c, const char *what, int kind,
                       const fmi2ValueReference vr[], size_t nvr) {
    const nrm_model *m = c->m->model;
    size_t i, n = (size_t)m->n_vars + (size_t)c->me->mm->n_states;
    for (i = 0; i < nvr; i++) {
        int actual;
        if (vr[i] >= n) {
            fail(c, "%s: valueReference %u is not a variable of this FMU", what, (unsigned)vr[i]);
            return 0;
        }
        actual = vr[i] < (fmi2ValueReference)m->n_vars ? (int)m->vars[vr[i]].type : T_REAL;
        if (actual != kind) {
            fail(c, "%s: valueReference %u is %s; use fmi2Get%s", what, (unsigned)vr[i],
                 kind_name[actual], kind_name[actual]);
            return 0;
        }
    }
    return 1;
}

static fmi2Status get_values(fmi2Component p, int kind, const fmi2ValueReference vr[],
                             size_t nvr, void *values) {
    char what[32];
    size_t i;
    COMPONENT(p);
    snprintf(what, sizeof what, "fmi2Get%s", kind_name[kind]);
    if (nvr == 0) return fmi2OK;
    if (!vr || !values) {
        fail(c, "%s: NULL array for %lu values", what, (unsigned long)nvr);
        return fmi2Error;
    }
    if (!check_types(c, what, kind, vr, nvr)) return fmi2Error;
    if (!c->m->failed && nrm_me_refresh(c->me) != NRM_OK) return model_error(c, what);
    for (i = 0; i < nvr; i++) {
        double x;
        if (vr[i] >= (fmi2ValueReference)c->m->model->n_vars) {
            if (c->m->failed) x = NAN;
            else if (nrm_me_extra(c->me, (int)vr[i], &x) != NRM_OK) return model_error(c, what);
        } else {
            x = nrm_value(c->m, (int)vr[i]);
        }
        if (kind == T_REAL) ((fmi2Real *)values)[i] = x;
        else if (kind == T_INTEGER) ((fmi2Integer *)values)[i] = (fmi2Integer)x;
        else ((fmi2Boolean *)values)[i] = x != 0.0 ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

static fmi2Status set_values(fmi2Component p, int kind, const fmi2ValueReference vr[],
                             size_t nvr, const void *values) {
    char what[32];
    size_t i;
    const nrm_model *m;
    COMPONENT(p);
    m = c->m->model;
    snprintf(what, sizeof what, "fmi2Set%s", kind_name[kind]);
    if (nvr == 0) return fmi2OK;
    if (!vr || !values) {
        fail(c, "%s: NULL array for %lu values", what, (unsigned long)nvr);
        return fmi2Error;
    }
    if (!not_failed(c, what) || !check_types(c, what, kind, vr, nvr)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        nrm_kind k = vr[i] < (fmi2ValueReference)m->n_vars ? m->vars[vr[i]].kind : NRM_OUTPUT;
        if (k != NRM_PARAMETER && k != NRM_INPUT) {
            fail(c, "%s: valueReference %u cannot be set (not a parameter or input; set the "
                 "continuous states with fmi2SetContinuousStates)", what, (unsigned)vr[i]);
            return fmi2Error;
        }
    }
    for (i = 0; i < nvr; i++) {
        double x;
        if (kind == T_REAL) x = ((const fmi2Real *)values)[i];
        else if (kind == T_INTEGER) x = ((const fmi2Integer *)values)[i];
        else x = ((const fmi2Boolean *)values)[i] != fmi2False;
        if (nrm_set(c->m, (int)vr[i], x) != NRM_OK) fail(c, "invalid value: %s", c->m->msg);
    }
    c->me->dirty = 1;
    return (fmi2Status)c->status;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    return get_values(c, T_REAL, vr, nvr, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    return get_values(c, T_INTEGER, vr, nvr, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    return get_values(c, T_BOOLEAN, vr, nvr, value);
}
fmi2Status fmi2GetString(fmi2Component p, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    COMPONENT(p);
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    fail(c, "fmi2GetString: this FMU has no String variables");
    return fmi2Error;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    return set_values(c, T_REAL, vr, nvr, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return set_values(c, T_INTEGER, vr, nvr, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return set_values(c, T_BOOLEAN, vr, nvr, value);
}
fmi2Status fmi2SetString(fmi2Component p, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    COMPONENT(p);
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    fail(c, "fmi2SetString: this FMU has no String variables");
    return fmi2Error;
}

/* --- not provided in Model Exchange ------------------------------------ */

static fmi2Status no_states(fmi2Component p, const char *what) {
    COMPONENT(p);
    refuse(c, "%s: FMU states are provided by the co-simulation FMU only "
           "(canGetAndSetFMUstate is false for Model Exchange)", what);
    return fmi2Error;
}
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return no_states(c, "fmi2GetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return no_states(c, "fmi2SetFMUstate");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return no_states(c, "fmi2FreeFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s; (void)n;
    return no_states(c, "fmi2SerializedFMUstateSize");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s; (void)b; (void)n;
    return no_states(c, "fmi2SerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)s; (void)b; (void)n;
    return no_states(c, "fmi2DeSerializeFMUstate");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component p, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    RUNNING(p, "fmi2GetDirectionalDerivative");
    if ((nUnknown && (!vUnknown || !dvUnknown)) || (nKnown && (!vKnown || !dvKnown))) {
        fail(c, "fmi2GetDirectionalDerivative: NULL array");
        return fmi2Error;
    }
    if (nrm_me_refresh(c->me) != NRM_OK ||
        nrm_me_directional(c->me, vUnknown, nUnknown, vKnown, nKnown, dvKnown, dvUnknown)
            != NRM_OK)
        return model_error(c, "fmi2GetDirectionalDerivative");
    return fmi2OK;
}

/* --- Model Exchange ---------------------------------------------------- */

fmi2Status fmi2EnterEventMode(fmi2Component p) {
    RUNNING(p, "fmi2EnterEventMode");
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component p, fmi2EventInfo *info) {
    int x_changed, terminate;
    double next;
    RUNNING(p, "fmi2NewDiscreteStates");
    if (!info) {
        fail(c, "fmi2NewDiscreteStates: eventInfo is NULL");
        return fmi2Error;
    }
    if (nrm_me_event(c->me, &x_changed, &terminate, &next) != NRM_OK)
        return model_error(c, "fmi2NewDiscreteStates");
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = terminate ? fmi2True : fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = x_changed ? fmi2True : fmi2False;
    info->nextEventTimeDefined = isfinite(next) ? fmi2True : fmi2False;
    info->nextEventTime = isfinite(next) ? next : 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component p) {
    RUNNING(p, "fmi2EnterContinuousTimeMode");
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component p,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    RUNNING(p, "fmi2CompletedIntegratorStep");
    (void)noSetFMUStatePriorToCurrentPoint;
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component p, fmi2Real time) {
    COMPONENT(p);
    if (!not_failed(c, "fmi2SetTime")) return fmi2Error;
    if (nrm_me_set_time(c->me, time) != NRM_OK) return model_error(c, "fmi2SetTime");
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component p, const fmi2Real x[], size_t nx) {
    RUNNING(p, "fmi2SetContinuousStates");
    if (nx > 0 && !x) {
        fail(c, "fmi2SetContinuousStates: NULL array");
        return fmi2Error;
    }
    if (nrm_me_set_states(c->me, x, nx) != NRM_OK)
        return model_error(c, "fmi2SetContinuousStates");
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component p, fmi2Real dx[], size_t nx) {
    RUNNING(p, "fmi2GetDerivatives");
    if (nx > 0 && !dx) {
        fail(c, "fmi2GetDerivatives: NULL array");
        return fmi2Error;
    }
    if (nrm_me_derivatives(c->me, dx, nx) != NRM_OK) return model_error(c, "fmi2GetDerivatives");
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component p, fmi2Real z[], size_t nz) {
    RUNNING(p, "fmi2GetEventIndicators");
    if (nz > 0 && !z) {
        fail(c, "fmi2GetEventIndicators: NULL array");
        return fmi2Error;
    }
    if (nrm_me_indicators(c->me, z, nz) != NRM_OK)
        return model_error(c, "fmi2GetEventIndicators");
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component p, fmi2Real x[], size_t nx) {
    RUNNING(p, "fmi2GetContinuousStates");
    if (nx != (size_t)c->me->mm->n_states || (nx > 0 && !x)) {
        fail(c, "fmi2GetContinuousStates: %lu states asked for; this FMU has %d",
             (unsigned long)nx, c->me->mm->n_states);
        return fmi2Error;
    }
    memcpy(x, c->me->x, sizeof(double) * nx);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component p, fmi2Real nominal[], size_t nx) {
    COMPONENT(p);
    if (nx != (size_t)c->me->mm->n_states || (nx > 0 && !nominal)) {
        fail(c, "fmi2GetNominalsOfContinuousStates: %lu states asked for; this FMU has %d",
             (unsigned long)nx, c->me->mm->n_states);
        return fmi2Error;
    }
    c->me->mm->nominals(c->m, nominal);
    return fmi2OK;
}
