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
 * fmi2Error too but leave the instance as it was. The bookkeeping (registry,
 * messages, FMU states) is nrm_fmi_base.c's, shared with the other API
 * files.
 */
#include "fmi2Functions.h"
#include "fmi2_common.h"
#include "nrm_fmi_base.h"
#include "nrm_limits.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

typedef nrm_fmu component;

static void log_error(nrm_fmu *c, const char *message) {
    ((fmi2CallbackLogger)c->logger)(c->environment, c->name, fmi2Error, "logStatusError", "%s",
                                    message);
}

#define MAGIC 0x6e726d43u /* "nrmC" */

const unsigned nrm_fmi2_magic = MAGIC; /* for fmi2_common.c */

static const nrm_fmi_api api = {
    MAGIC, "fmi2", "FMUstate",
    "fmi2Reset or restore a state saved while valid", log_error, NULL
};

#define fail nrm_fmu_fail
#define refuse nrm_fmu_refuse
#define not_failed nrm_fmu_not_failed
#define COMPONENT(p) component *c = nrm_fmu_enter(&api, p); if (!c) return fmi2Error

/* "fmi2DoStep at t = 1.5 s" and the like: the model's message after the
   call's name. */
static fmi2Status model_error(component *c, const char *what) {
    return (fmi2Status)nrm_fmu_model_error(c, what);
}

/* ------------------------------------------------------------------ */
/* Creation                                                           */
/* ------------------------------------------------------------------ */

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                              fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    const nrm_model *model = &nrm_this_model;
    component *c = nrm_fmu_new(&api, NRM_CS, instanceName);
    (void)visible;
    (void)fmuResourceLocation; /* the native FMUs need no resources */
    if (!c) {
        nrm_fmi2_out_of_memory(functions, instanceName);
        return NULL;
    }
    if (functions) {
        c->logger = (void (*)(void))functions->logger;
        c->environment = functions->componentEnvironment;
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
    } else if (!(c->m = nrm_new(model)) || !nrm_fmu_register(c)) {
        refuse(c, "fmi2Instantiate: out of memory");
    } else {
        return c;
    }
    nrm_fmu_free(c);
    return NULL;
}

void fmi2FreeInstance(fmi2Component p) { nrm_fmu_free_instance(&api, p); }

fmi2Status fmi2SetDebugLogging(fmi2Component p, fmi2Boolean loggingOn,
                               size_t nCategories, const fmi2String categories[]) {
    COMPONENT(p);
    return (fmi2Status)nrm_fmu_set_debug_logging(c, loggingOn != fmi2False, nCategories,
                                                 categories);
}

/* ------------------------------------------------------------------ */
/* The run                                                            */
/* ------------------------------------------------------------------ */

fmi2Status fmi2SetupExperiment(fmi2Component p, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    COMPONENT(p);
    (void)toleranceDefined;
    (void)tolerance;
    return (fmi2Status)nrm_fmu_setup(c, "fmi2SetupExperiment", startTime, stopTimeDefined,
                                     stopTime);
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
    return (fmi2Status)nrm_fmu_step(c, what, currentCommunicationPoint, communicationStepSize);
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
        fail(c, "%s: NULL array for %llu values", what, (unsigned long long)nvr);
        return fmi2Error;
    }
    if (!check_types(c, what, kind, vr, nvr)) {
        fill_failed(kind, values, nvr, -1);
        return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        double x = nrm_value(c->m, (int)vr[i]);
        nrm_fmu_put(kind, sizeof(fmi2Boolean), values, i, x);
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
        fail(c, "%s: NULL array for %llu values", what, (unsigned long long)nvr);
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
    return (fmi2Status)nrm_fmu_set_each(c, kind, sizeof(fmi2Boolean), vr, nvr, values);
}

NRM_FMI2_TYPED_VALUES(get_values, set_values)

fmi2Status fmi2GetString(fmi2Component p, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    COMPONENT(p);
    if (nvr == 0) return fmi2OK;
    fill_failed(K_STRING, value, nvr, 0);
    if (!vr || !value)
        fail(c, "fmi2GetString: NULL array for %llu values", (unsigned long long)nvr);
    else check_types(c, "fmi2GetString", K_STRING, vr, nvr);
    return fmi2Error;
}
fmi2Status fmi2SetString(fmi2Component p, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    COMPONENT(p);
    if (nvr == 0) return fmi2OK;
    if (!vr || !value)
        fail(c, "fmi2SetString: NULL array for %llu values", (unsigned long long)nvr);
    else if (not_failed(c, "fmi2SetString")) check_types(c, "fmi2SetString", K_STRING, vr, nvr);
    return fmi2Error;
}

/* ------------------------------------------------------------------ */
/* FMU states                                                         */
/* ------------------------------------------------------------------ */

fmi2Status fmi2GetFMUstate(fmi2Component p, fmi2FMUstate *state) {
    COMPONENT(p);
    return (fmi2Status)nrm_fmu_get_state(c, "fmi2GetFMUstate", state);
}

fmi2Status fmi2SetFMUstate(fmi2Component p, fmi2FMUstate state) {
    COMPONENT(p);
    return (fmi2Status)nrm_fmu_set_state(c, "fmi2SetFMUstate", state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component p, fmi2FMUstate *state) {
    COMPONENT(p);
    return (fmi2Status)nrm_fmu_free_state(c, "fmi2FreeFMUstate", state);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component p, fmi2FMUstate state, size_t *size) {
    COMPONENT(p);
    return (fmi2Status)nrm_fmu_state_size(c, "fmi2SerializedFMUstateSize", state, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component p, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    COMPONENT(p);
    return (fmi2Status)nrm_fmu_serialize(c, "fmi2SerializeFMUstate", state,
                                         (unsigned char *)bytes, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component p, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *state) {
    COMPONENT(p);
    return (fmi2Status)nrm_fmu_deserialize(c, "fmi2DeSerializeFMUstate",
                                           (const unsigned char *)serializedState, size, state);
}

/* The derivative functions and the status of asynchronous steps:
   fmi2_common.c. */
fmi2Status nrm_fmi2_not_supported(fmi2Component p, const char *what) {
    COMPONENT(p);
    fail(c, "%s: not supported by this FMU", what);
    return fmi2Error;
}
