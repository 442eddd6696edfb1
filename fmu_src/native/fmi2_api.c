/* fmi2_api.c -- the FMI 2.0 co-simulation functions, written once over any
 * nrm model (nrm_model.h); the model of the binary is nrm_this_model.
 *
 * The behaviour is that of the Python FMUs (ModelSlave in
 * fmu_src/common/nrm_fmi_common.py behind fmi2_python_bridge.c): every
 * rejected call returns fmi2Error with a logged message (category
 * logStatusError, passed to the logger even with logging off) and makes
 * the instance invalid until fmi2Reset or the restore of a state saved
 * while valid; the host's own mistakes with FMU states (NULL pointers,
 * states of another instance, too small a buffer, refused bytes) are
 * fmi2Error too but leave the instance as it was. C99; the only platform
 * code is the lock of the registry of live instances.
 */
#include "fmi2Functions.h"
#include "nrm_model.h"
#include "nrm_limits.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#define WIN32_LEAN_AND_MEAN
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

#define COMPONENT_MAGIC 0x6e726d43u /* "nrmC" */

typedef struct saved {
    struct saved *next;
    nrm_state *state;
} saved;

typedef struct {
    unsigned magic;
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
    int logging_on;
    size_t n_categories;
    char **categories;
    nrm_instance *m;
    int terminated;
    int status;             /* highest status of the call under way */
    saved *states;
} component;

/* ------------------------------------------------------------------ */
/* Registry of live instances: any other pointer gives fmi2Error.     */
/* ------------------------------------------------------------------ */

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

/* ------------------------------------------------------------------ */
/* Messages                                                           */
/* ------------------------------------------------------------------ */

static char *dup_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *d = (char *)malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

/* Log an error; the call's status becomes fmi2Error. */
static void log_error(component *c, const char *message) {
    c->status = fmi2Error;
    if (c->logger)
        c->logger(c->environment, c->name, fmi2Error, "logStatusError", "%s", message);
}

/* ModelSlave._error: log and make the instance invalid. */
static void fail(component *c, const char *format, ...) {
    char message[NRM_MSG_SIZE + 256];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    nrm_invalidate(c->m, message);
    log_error(c, message);
}

/* The host's mistake: fmi2Error with a message, the instance unchanged. */
static void refuse(component *c, const char *format, ...) {
    char message[NRM_MSG_SIZE + 256];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    log_error(c, message);
}

/* "fmi2DoStep at t = 1.5 s" and the like: the model's message after the
   call's name. */
static fmi2Status model_error(component *c, const char *what) {
    fail(c, "%s: %s", what, c->m->msg);
    return fmi2Error;
}

/* ModelSlave._not_failed */
static int not_failed(component *c, const char *what) {
    if (!c->m->failed) return 1;
    fail(c, "%s: the FMU is in error state since an earlier call was rejected (%s); call "
         "fmi2Reset or restore a state saved while valid", what, c->m->why);
    return 0;
}

#define COMPONENT(p) component *c = live(p); if (!c) return fmi2Error; c->status = fmi2OK

/* ------------------------------------------------------------------ */
/* Creation                                                           */
/* ------------------------------------------------------------------ */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void free_component(component *c) {
    size_t i;
    saved *s, *next;
    for (s = c->states; s; s = next) {
        next = s->next;
        nrm_state_free(s->state);
        free(s);
    }
    for (i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->categories);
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
    (void)fmuResourceLocation; /* the native FMUs need no resources */
    if (c && functions) {
        c->logger = functions->logger;
        c->environment = functions->componentEnvironment;
    }
    if (c) c->name = dup_string(instanceName ? instanceName : "");
    if (!c || !c->name) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment,
                              instanceName ? instanceName : "", fmi2Error,
                              "logStatusError", "%s", "fmi2Instantiate: out of memory");
        free(c);
        return NULL;
    }
    c->logging_on = loggingOn != fmi2False;
    if (fmuType != fmi2CoSimulation) {
        refuse(c, "fmi2Instantiate: this FMU supports co-simulation only");
    } else if (!fmuGUID || !*fmuGUID) {
        refuse(c, "fmi2Instantiate: fmuGUID is %s; pass the guid of the FMU's "
               "modelDescription.xml", fmuGUID ? "empty" : "NULL");
    } else if (strcmp(fmuGUID, model->guid) != 0) {
        refuse(c, "fmi2Instantiate: fmuGUID %.300s does not match this FMU's GUID %s (its "
               "modelDescription.xml): the host read the modelDescription.xml of another "
               "build", fmuGUID,
               model->guid);
    } else if (!(c->m = nrm_new(model)) || !register_component(c)) {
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

fmi2Status fmi2SetDebugLogging(fmi2Component p, fmi2Boolean loggingOn,
                               size_t nCategories, const fmi2String categories[]) {
    size_t i;
    char **copy = NULL;
    COMPONENT(p);
    if (nCategories > 0 && !categories) {
        fail(c, "fmi2SetDebugLogging: %lu categories but no array", (unsigned long)nCategories);
        return fmi2Error;
    }
    if (nCategories > 0) {
        copy = (char **)calloc(nCategories, sizeof(char *));
        if (!copy) { fail(c, "fmi2SetDebugLogging: out of memory"); return fmi2Error; }
        for (i = 0; i < nCategories; i++) {
            copy[i] = dup_string(categories[i] ? categories[i] : "");
            if (!copy[i]) {
                while (i > 0) free(copy[--i]);
                free(copy);
                fail(c, "fmi2SetDebugLogging: out of memory");
                return fmi2Error;
            }
        }
    }
    for (i = 0; i < c->n_categories; i++) free(c->categories[i]);
    free(c->categories);
    c->categories = copy;
    c->n_categories = nCategories;
    c->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

/* ------------------------------------------------------------------ */
/* The run                                                            */
/* ------------------------------------------------------------------ */

fmi2Status fmi2SetupExperiment(fmi2Component p, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    char a[32], b[32];
    COMPONENT(p);
    (void)toleranceDefined;
    (void)tolerance;
    if (!not_failed(c, "fmi2SetupExperiment")) return fmi2Error;
    if (!(isfinite(startTime) && startTime >= 0.0)) {
        nrm_fail(c->m, "startTime = %r s is not allowed; allowed: %s", startTime,
                 COMMON_START_TIMES);
        return model_error(c, "fmi2SetupExperiment");
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        fail(c, "fmi2SetupExperiment: stopTime = %s s is before startTime = %s s; allowed: "
             "stopTime >= startTime (or stopTimeDefined = false)", nrm_repr(stopTime, a),
             nrm_repr(startTime, b));
        return fmi2Error;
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
    if (nrm_initialize(c->m, c->m->t_setup) != NRM_OK)
        return model_error(c, "fmi2ExitInitializationMode");
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component p) {
    COMPONENT(p);
    c->terminated = 1;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component p) {
    COMPONENT(p);
    nrm_reset(c->m);
    c->terminated = 0;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component p, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    char what[64], t[32];
    COMPONENT(p);
    (void)noSetFMUStatePriorToCurrentPoint;
    snprintf(what, sizeof what, "fmi2DoStep at t = %s s",
             nrm_repr(currentCommunicationPoint, t));
    if (c->terminated) {
        fail(c, "%s: the FMU was terminated (fmi2Terminate); call fmi2Reset to run again",
             what);
        return fmi2Error;
    }
    if (!c->m->initialized) {
        fail(c, "%s: the FMU is not initialized (fmi2ExitInitializationMode failed or was "
             "not called)", what);
        return fmi2Error;
    }
    if (nrm_step(c->m, currentCommunicationPoint, communicationStepSize) != NRM_OK)
        return model_error(c, what);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component p) {
    COMPONENT(p);
    fail(c, "fmi2CancelStep: asynchronous stepping not supported");
    return fmi2Error;
}

/* ------------------------------------------------------------------ */
/* Values                                                             */
/* ------------------------------------------------------------------ */

enum { K_REAL, K_INTEGER, K_BOOLEAN, K_STRING };
static const char *const kind_name[] = {"Real", "Integer", "Boolean", "String"};

static void fill_failed(int kind, void *values, size_t nvr, int integer_failed) {
    size_t i;
    if (!values) return;
    for (i = 0; i < nvr; i++) {
        switch (kind) {
        case K_REAL: ((fmi2Real *)values)[i] = (fmi2Real)NAN; break;
        case K_INTEGER: ((fmi2Integer *)values)[i] = integer_failed; break;
        case K_BOOLEAN: ((fmi2Boolean *)values)[i] = fmi2False; break;
        default: ((fmi2String *)values)[i] = ""; break;
        }
    }
}

/* ModelSlave._check_types: every value reference a variable of this FMU
   of the call's type. */
static int check_types(component *c, const char *what, int kind,
                       const fmi2ValueReference vr[], size_t nvr) {
    const nrm_model *m = c->m->model;
    size_t i;
    for (i = 0; i < nvr; i++)
        if (vr[i] >= (fmi2ValueReference)m->n_vars) {
            fail(c, "%s: valueReference %u is not a variable of this FMU", what,
                 (unsigned)vr[i]);
            return 0;
        }
    for (i = 0; i < nvr; i++) {
        int actual = (int)m->vars[vr[i]].type;  /* K_REAL, K_INTEGER, K_BOOLEAN */
        if (actual != kind) {
            fail(c, "%s: %s (valueReference %u) is %s %s; use %.7s%s", what,
                 m->vars[vr[i]].name, (unsigned)vr[i], actual == K_INTEGER ? "an" : "a",
                 kind_name[actual], what, kind_name[actual]);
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
        fill_failed(kind, values, nvr, 0);
        fail(c, "%s: NULL array for %lu values", what, (unsigned long)nvr);
        return fmi2Error;
    }
    if (!check_types(c, what, kind, vr, nvr)) {
        fill_failed(kind, values, nvr, -1);
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        double x = nrm_value(c->m, (int)vr[i]);
        if (kind == K_REAL) ((fmi2Real *)values)[i] = x;
        else if (kind == K_INTEGER) ((fmi2Integer *)values)[i] = (fmi2Integer)x;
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
        nrm_kind k = m->vars[vr[i]].kind;
        if (k != NRM_PARAMETER && k != NRM_INPUT) {
            fail(c, "%s: %s cannot be set (not a parameter or input)", what,
                 m->vars[vr[i]].name);
            return fmi2Error;
        }
    }
    /* As pythonfmu's setters: each value in turn; a rejected one is
       logged and the rest are still set. */
    for (i = 0; i < nvr; i++) {
        double x;
        if (kind == K_REAL) x = ((const fmi2Real *)values)[i];
        else if (kind == K_INTEGER) x = ((const fmi2Integer *)values)[i];
        else x = ((const fmi2Boolean *)values)[i] != fmi2False;
        if (nrm_set(c->m, (int)vr[i], x) != NRM_OK) fail(c, "invalid value: %s", c->m->msg);
    }
    return (fmi2Status)c->status;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    return get_values(c, K_REAL, vr, nvr, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    return get_values(c, K_INTEGER, vr, nvr, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    return get_values(c, K_BOOLEAN, vr, nvr, value);
}
fmi2Status fmi2GetString(fmi2Component p, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    COMPONENT(p);
    if (nvr == 0) return fmi2OK;
    fill_failed(K_STRING, value, nvr, 0);
    if (!vr || !value) fail(c, "fmi2GetString: NULL array for %lu values", (unsigned long)nvr);
    else check_types(c, "fmi2GetString", K_STRING, vr, nvr);
    return fmi2Error;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    return set_values(c, K_REAL, vr, nvr, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return set_values(c, K_INTEGER, vr, nvr, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return set_values(c, K_BOOLEAN, vr, nvr, value);
}
fmi2Status fmi2SetString(fmi2Component p, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    COMPONENT(p);
    if (nvr == 0) return fmi2OK;
    if (!vr || !value) fail(c, "fmi2SetString: NULL array for %lu values", (unsigned long)nvr);
    else if (not_failed(c, "fmi2SetString")) check_types(c, "fmi2SetString", K_STRING, vr, nvr);
    return fmi2Error;
}

/* ------------------------------------------------------------------ */
/* FMU states                                                         */
/* ------------------------------------------------------------------ */

static saved *find_state(component *c, const void *state, saved ***link) {
    saved **p;
    for (p = &c->states; *p; p = &(*p)->next)
        if ((const void *)*p == state) {
            if (link) *link = p;
            return *p;
        }
    return NULL;
}

/* Keep `st` in *state: in the state it points to, or a new one; an
   unknown non-NULL *state is refused unless `lenient`. */
static fmi2Status store_state(component *c, const char *what, fmi2FMUstate *state,
                              nrm_state *st, int lenient) {
    saved *s = *state ? find_state(c, *state, NULL) : NULL;
    if (*state && !s && !lenient) {
        nrm_state_free(st);
        refuse(c, "%s: *FMUstate is not an FMU state of this instance (set it to NULL for "
               "a new one)", what);
        return fmi2Error;
    }
    if (!s) {
        s = (saved *)calloc(1, sizeof(saved));
        if (!s) {
            nrm_state_free(st);
            fail(c, "%s: out of memory", what);
            return fmi2Error;
        }
        s->next = c->states;
        c->states = s;
    }
    nrm_state_free(s->state);
    s->state = st;
    *state = (fmi2FMUstate)s;
    return fmi2OK;
}

static saved *known_state(component *c, const char *what, fmi2FMUstate state) {
    saved *s = state ? find_state(c, state, NULL) : NULL;
    if (!s) refuse(c, "%s: not an FMU state of this instance (the instance is unchanged)",
                   what);
    return s;
}

fmi2Status fmi2GetFMUstate(fmi2Component p, fmi2FMUstate *state) {
    nrm_state *st;
    COMPONENT(p);
    if (!state) {
        refuse(c, "fmi2GetFMUstate: FMUstate is NULL");
        return fmi2Error;
    }
    st = nrm_state_save(c->m, c->terminated);
    if (!st) {
        fail(c, "fmi2GetFMUstate: out of memory");
        return fmi2Error;
    }
    return store_state(c, "fmi2GetFMUstate", state, st, 0);
}

fmi2Status fmi2SetFMUstate(fmi2Component p, fmi2FMUstate state) {
    saved *s;
    int terminated = 0;
    COMPONENT(p);
    if (!(s = known_state(c, "fmi2SetFMUstate", state))) return fmi2Error;
    if (nrm_state_restore(c->m, s->state, &terminated) != NRM_OK) {
        refuse(c, "fmi2SetFMUstate: the state is refused, the instance is unchanged: %s",
               c->m->msg);
        return fmi2Error;
    }
    c->terminated = terminated;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component p, fmi2FMUstate *state) {
    saved *s, **link = NULL;
    COMPONENT(p);
    if (!state || !*state) return fmi2OK;
    s = find_state(c, *state, &link);
    if (!s) {
        refuse(c, "fmi2FreeFMUstate: not an FMU state of this instance");
        return fmi2Error;
    }
    *link = s->next;
    *state = NULL;
    nrm_state_free(s->state);
    free(s);
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component p, fmi2FMUstate state, size_t *size) {
    saved *s;
    COMPONENT(p);
    if (!(s = known_state(c, "fmi2SerializedFMUstateSize", state))) return fmi2Error;
    if (!size) {
        refuse(c, "fmi2SerializedFMUstateSize: size is NULL");
        return fmi2Error;
    }
    *size = nrm_state_size(s->state);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component p, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    saved *s;
    size_t n;
    COMPONENT(p);
    if (!(s = known_state(c, "fmi2SerializeFMUstate", state))) return fmi2Error;
    n = nrm_state_size(s->state);
    if (n > size || !bytes) {
        refuse(c, "fmi2SerializeFMUstate: the state needs %lu bytes, the buffer has %lu (ask "
               "fmi2SerializedFMUstateSize); nothing written, the instance is unchanged",
               (unsigned long)n, (unsigned long)(bytes ? size : 0));
        return fmi2Error;
    }
    nrm_state_encode(s->state, (unsigned char *)bytes);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component p, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *state) {
    nrm_state *st;
    COMPONENT(p);
    if (!state || (size > 0 && !serializedState)) {
        refuse(c, "fmi2DeSerializeFMUstate: NULL argument");
        return fmi2Error;
    }
    st = nrm_state_decode(c->m, (const unsigned char *)serializedState, size);
    if (!st) {
        refuse(c, "fmi2DeSerializeFMUstate: %s", c->m->msg);
        return fmi2Error;
    }
    return store_state(c, "fmi2DeSerializeFMUstate", state, st, 1);
}

/* ------------------------------------------------------------------ */
/* Not supported                                                      */
/* ------------------------------------------------------------------ */

static fmi2Status not_supported(fmi2Component p, const char *what) {
    COMPONENT(p);
    fail(c, "%s: not supported by this FMU", what);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    return not_supported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return not_supported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return not_supported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return live(c) ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)s; (void)value;
    return live(c) ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return live(c) ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (!live(c)) return fmi2Error;
    if (s == fmi2Terminated && value) {
        *value = fmi2False; /* the FMU never asks to end the simulation */
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return live(c) ? fmi2Discard : fmi2Error;
}
