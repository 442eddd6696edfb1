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
#include "fmi2_common.h"
#include "nrm_fmi_base.h"
#include "nrm_me_base.h"
#include "nrm_limits.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

typedef nrm_fmu component;

static void log_error(nrm_fmu *c, const char *message) {
    ((fmi2CallbackLogger)c->logger)(c->environment, c->name, fmi2Error, "logStatusError", "%s",
                                    message);
}

static const nrm_fmi_api api = {
    0x6e726d4du /* "nrmM" */, "fmi2", "FMUstate", "fmi2Reset", log_error, nrm_me_free
};

#define fail nrm_fmu_fail
#define refuse nrm_fmu_refuse
#define not_failed nrm_fmu_not_failed
#define COMPONENT(p) component *c = nrm_fmu_enter(&api, p); if (!c) return fmi2Error

static fmi2Status model_error(component *c, const char *what) {
    return (fmi2Status)nrm_fmu_model_error(c, what);
}

/* A Model Exchange call after initialization. */
#define RUNNING(p, what)                                                             \
    COMPONENT(p);                                                                    \
    if (!not_failed(c, what)) return fmi2Error;                                      \
    if (!c->me->started) {                                                           \
        fail(c, "%s: the FMU is not initialized (fmi2ExitInitializationMode failed " \
             "or was not called)", what);                                            \
        return fmi2Error;                                                            \
    }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                              fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    const nrm_model *model = &nrm_this_model;
    component *c = nrm_fmu_new(&api, NRM_ME, instanceName);
    (void)visible;
    (void)fmuResourceLocation;
    if (!c) {
        nrm_fmi2_out_of_memory(functions, instanceName);
        return NULL;
    }
    if (functions) {
        c->logger = (void (*)(void))functions->logger;
        c->environment = functions->componentEnvironment;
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
               !nrm_fmu_register(c)) {
        refuse(c, "fmi2Instantiate: out of memory");
    } else {
        return c;
    }
    nrm_fmu_free(c);
    return NULL;
}

void fmi2FreeInstance(fmi2Component p) { nrm_fmu_free_instance(&api, p); }

fmi2Status fmi2SetDebugLogging(fmi2Component p, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    COMPONENT(p);
    return (fmi2Status)nrm_fmu_set_debug_logging(c, loggingOn != fmi2False, nCategories,
                                                 categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component p, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    COMPONENT(p);
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    return (fmi2Status)nrm_fmu_setup(c, "fmi2SetupExperiment", startTime, 0, 0.0);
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
    nrm_fmu_set_each(c, kind, sizeof(fmi2Boolean), vr, nvr, values);
    nrm_me_inputs_set(c->me);
    return (fmi2Status)c->status;
}

NRM_FMI2_TYPED_VALUES(get_values, set_values)

fmi2Status fmi2GetString(fmi2Component p, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    COMPONENT(p);
    (void)vr; (void)value;
    if (nvr == 0) return fmi2OK;
    fail(c, "fmi2GetString: this FMU has no String variables");
    return fmi2Error;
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
