/* fmi3_api.c -- the FMI 3.0 functions, written once over any nrm model
 * (nrm_model.h): the second API file beside fmi2_api.c, over the same
 * models and the same base (nrm_model_base.c).
 *
 * Co-simulation behaves as the FMI 2.0 FMU does: every rejected call
 * returns fmi3Error with a logged message (category logStatusError, passed
 * to the logger even with logging off) and makes the instance invalid until
 * fmi3Reset or the restore of a state saved while valid; the host's own
 * mistakes with FMU states leave the instance as it was. Real variables
 * are Float64, Integer ones Int32, Boolean ones Boolean.
 *
 * Compiled with -DNRM_WITH_ME for a model that also defines
 * nrm_this_me_model (nrm_me.h): then fmi3InstantiateModelExchange gives an
 * instance whose continuous states the host integrates (nrm_me_base.c);
 * the derivatives and event indicators are the extra Float64 variables of
 * the Model Exchange description (value references from n_vars on). The
 * Model Exchange functions and those not provided are in fmi3_me.c.
 */
#include "fmi3_instance.h"
#include "nrm_limits.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static void log_error(nrm_fmu *c, const char *message) {
    ((fmi3LogMessageCallback)c->logger)(c->environment, fmi3Error, "logStatusError", message);
}

const nrm_fmi_api nrm3_api = {
    0x6e726d33u /* "nrm3" */, "fmi3", "FMUState",
    "fmi3Reset or restore a state saved while valid", log_error,
#ifdef NRM_WITH_ME
    nrm_me_free
#else
    NULL
#endif
};

/* --- creation ---------------------------------------------------------- */

const char *fmi3GetVersion(void) { return fmi3Version; }

static instance *instantiate(int type, fmi3String instanceName, fmi3String token,
                             fmi3Boolean loggingOn, fmi3InstanceEnvironment environment,
                             fmi3LogMessageCallback logMessage) {
    const nrm_model *model = &nrm_this_model;
    instance *c = nrm_fmu_new(&nrm3_api, type, instanceName);
    if (!c) {
        if (logMessage)
            logMessage(environment, fmi3Error, "logStatusError", "fmi3Instantiate: out of memory");
        return NULL;
    }
    c->logger = (void (*)(void))logMessage;
    c->environment = environment;
    c->logging_on = loggingOn;
    if (!token || !*token) {
        refuse(c, "fmi3Instantiate: instantiationToken is %s; pass the instantiationToken of "
               "the FMU's modelDescription.xml", token ? "empty" : "NULL");
    } else if (strcmp(token, model->guid) != 0) {
        refuse(c, "fmi3Instantiate: instantiationToken %.300s does not match this FMU's %s: "
               "the host read the modelDescription.xml of another build", token, model->guid);
    } else if (!(c->m = nrm_new(model))) {
        refuse(c, "fmi3Instantiate: out of memory");
#ifdef NRM_WITH_ME
    } else if (type == ME && !(c->me = nrm_me_new(c->m, &nrm_this_me_model))) {
        refuse(c, "fmi3Instantiate: out of memory");
#endif
    } else if (!nrm_fmu_register(c)) {
        refuse(c, "fmi3Instantiate: out of memory");
    } else {
        return c;
    }
    nrm_fmu_free(c);
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath;
    (void)visible;
#ifdef NRM_WITH_ME
    return instantiate(ME, instanceName, instantiationToken, loggingOn, instanceEnvironment,
                       logMessage);
#else
    (void)instantiationToken; (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
    (void)instanceName;
    return NULL;
#endif
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName,
                                         fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)intermediateUpdate;
#ifdef NRM_WITH_ME
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateCoSimulation: this FMU is the Model Exchange build; the "
                   "co-simulation FMU of the same model is its own file");
    (void)instanceName; (void)instantiationToken; (void)loggingOn; (void)eventModeUsed;
    (void)nRequiredIntermediateVariables;
    return NULL;
#else
    if (eventModeUsed || nRequiredIntermediateVariables > 0) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: event mode and intermediate variables "
                       "are not supported (hasEventMode is false)");
        return NULL;
    }
    return instantiate(CS, instanceName, instantiationToken, loggingOn, instanceEnvironment,
                       logMessage);
#endif
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn; (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: not supported by this FMU");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance p) { nrm_fmu_free_instance(&nrm3_api, p); }

fmi3Status fmi3SetDebugLogging(fmi3Instance p, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    INSTANCE(p);
    return (fmi3Status)nrm_fmu_set_debug_logging(c, loggingOn, nCategories, categories);
}

/* --- the run ----------------------------------------------------------- */

fmi3Status fmi3EnterInitializationMode(fmi3Instance p, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    INSTANCE(p);
    (void)toleranceDefined; (void)tolerance;
    if (nrm_fmu_setup(c, "fmi3EnterInitializationMode", startTime, stopTimeDefined, stopTime)
        != NRM_FMI_OK)
        return fmi3Error;
    c->init_mode = 1;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance p) {
    INSTANCE(p);
    c->init_mode = 0;
    if (nrm_initialize(c->m, c->m->t_setup) != NRM_OK)
        return model_error(c, "fmi3ExitInitializationMode");
#ifdef NRM_WITH_ME
    if (c->type == ME) {
        if (nrm_me_start(c->me, c->m->t_setup) != NRM_OK)
            return model_error(c, "fmi3ExitInitializationMode");
        c->event_mode = 1;   /* ME: Event Mode follows initialization */
    }
#endif
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance p) {
    INSTANCE(p);
    c->terminated = 1;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance p) {
    INSTANCE(p);
    nrm_reset(c->m);
#ifdef NRM_WITH_ME
    if (c->me) nrm_me_reset(c->me);
    c->event_mode = 0;
#endif
    c->terminated = 0;
    c->init_mode = 0;
    return fmi3OK;
}

fmi3Status fmi3EnterStepMode(fmi3Instance p) {
    INSTANCE(p);
    if (c->type != CS) {
        fail(c, "fmi3EnterStepMode: not a co-simulation instance");
        return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance p, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    char what[64], t[32];
    INSTANCE(p);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = c->m->t;
    snprintf(what, sizeof what, "fmi3DoStep at t = %s s", nrm_repr(currentCommunicationPoint, t));
    if (c->type != CS) {
        fail(c, "%s: not a co-simulation instance", what);
        return fmi3Error;
    }
    if (nrm_fmu_step(c, what, currentCommunicationPoint, communicationStepSize) != NRM_FMI_OK)
        return fmi3Error;
    if (lastSuccessfulTime) *lastSuccessfulTime = c->m->t;
    return fmi3OK;
}

/* --- values ------------------------------------------------------------ */

enum { T_FLOAT64, T_INT32, T_BOOLEAN, T_OTHER };
static const char *const type_name[] = {"Float64", "Int32", "Boolean", "other"};

/* The FMI 3.0 type of variable i (n_vars and above: the Model Exchange
   extras, Float64). */
static int var_type(const instance *c, size_t i) {
    const nrm_model *m = c->m->model;
    if (i < (size_t)m->n_vars) {
        switch (m->vars[i].type) {
        case NRM_REAL: return T_FLOAT64;
        case NRM_INTEGER: return T_INT32;
        default: return T_BOOLEAN;
        }
    }
    return T_FLOAT64;
}

/* The value reference of the independent variable time (after the
   model's variables and the Model Exchange extras). */
static size_t time_vr(const instance *c) {
    size_t n = (size_t)c->m->model->n_vars;
#ifdef NRM_WITH_ME
    if (c->me) n += (size_t)nrm_me_n_extra(c->me->mm);
#endif
    return n;
}

static size_t n_values(const instance *c) { return time_vr(c) + 1; }

static const char *var_name(const instance *c, size_t i) {
    const nrm_model *m = c->m->model;
    if (i < (size_t)m->n_vars) return m->vars[i].name;
    if (i == time_vr(c)) return "time";
    return "a derivative or event indicator";
}

static int check_types(instance *c, const char *what, int kind,
                       const fmi3ValueReference vr[], size_t nvr) {
    size_t i, n = n_values(c);
    for (i = 0; i < nvr; i++)
        if (vr[i] >= n) {
            fail(c, "%s: valueReference %u is not a variable of this FMU", what,
                 (unsigned)vr[i]);
            return 0;
        }
    for (i = 0; i < nvr; i++) {
        int actual = var_type(c, vr[i]);
        if (actual != kind) {
            fail(c, "%s: %s (valueReference %u) is %s; use fmi3Get%s/fmi3Set%s", what,
                 var_name(c, vr[i]), (unsigned)vr[i], type_name[actual], type_name[actual],
                 type_name[actual]);
            return 0;
        }
    }
    return 1;
}

static void fill_failed(int kind, void *values, size_t n) {
    size_t i;
    if (!values) return;
    for (i = 0; i < n; i++) {
        if (kind == T_FLOAT64) ((fmi3Float64 *)values)[i] = (fmi3Float64)NAN;
        else if (kind == T_INT32) ((fmi3Int32 *)values)[i] = -1;
        else if (kind == T_BOOLEAN) ((fmi3Boolean *)values)[i] = fmi3False;
    }
}

/* The checks a getter and a setter make of their arrays before any value:
 * a type this FMU has none of, a NULL array, a count that is not one value
 * per reference (every variable is a scalar). Nonzero when refused, logged;
 * a getter passes its values as ``fill`` to have them set to the failed
 * value first (as many as both counts allow). */
static int arrays_refused(instance *c, const char *what, int kind, const void *vr,
                          const void *values, size_t nvr, size_t nValues, void *fill) {
    if (kind == T_OTHER) {
        fail(c, "%s: this FMU has no variables of that type", what);
        return 1;
    }
    if (!vr || !values) {
        fail(c, "%s: NULL array for %lu values", what, (unsigned long)nvr);
        return 1;
    }
    if (nValues != nvr) {
        if (fill) fill_failed(kind, fill, nValues < nvr ? nValues : nvr);
        fail(c, "%s: %lu values for %lu value references (every variable is a scalar)",
             what, (unsigned long)nValues, (unsigned long)nvr);
        return 1;
    }
    return 0;
}

static fmi3Status get_values(fmi3Instance p, int kind, const fmi3ValueReference vr[],
                             size_t nvr, void *values, size_t nValues) {
    char what[32];
    size_t i;
    INSTANCE(p);
    snprintf(what, sizeof what, "fmi3Get%s", type_name[kind]);
    if (nvr == 0) return fmi3OK;
    if (arrays_refused(c, what, kind, vr, values, nvr, nValues, values)) return fmi3Error;
    if (kind == T_OTHER || !check_types(c, what, kind, vr, nvr)) {
        fill_failed(kind, values, nvr);
        return fmi3Error;
    }
#ifdef NRM_WITH_ME
    if (c->me && !c->m->failed && nrm_me_refresh(c->me) != NRM_OK) {
        fill_failed(kind, values, nvr);
        return model_error(c, what);
    }
#endif
    for (i = 0; i < nvr; i++) {
        double x;
        if (vr[i] == time_vr(c)) {
#ifdef NRM_WITH_ME
            x = c->me ? c->me->t : c->m->t;
#else
            x = c->m->t;
#endif
        } else if (vr[i] >= (fmi3ValueReference)c->m->model->n_vars) {
#ifdef NRM_WITH_ME
            if (c->m->failed) x = NAN;
            else if (nrm_me_extra(c->me, (int)vr[i], &x) != NRM_OK) {
                fill_failed(kind, values, nvr);
                return model_error(c, what);
            }
#else
            x = NAN;
#endif
        } else {
            x = nrm_value(c->m, (int)vr[i]);
        }
        nrm_fmu_put(kind, sizeof(fmi3Boolean), values, i, x);
    }
    return fmi3OK;
}

static fmi3Status set_values(fmi3Instance p, int kind, const fmi3ValueReference vr[],
                             size_t nvr, const void *values, size_t nValues) {
    char what[32];
    size_t i;
    const nrm_model *m;
    INSTANCE(p);
    m = c->m->model;
    snprintf(what, sizeof what, "fmi3Set%s", type_name[kind]);
    if (nvr == 0) return fmi3OK;
    if (arrays_refused(c, what, kind, vr, values, nvr, nValues, NULL)) return fmi3Error;
    if (!not_failed(c, what) || kind == T_OTHER || !check_types(c, what, kind, vr, nvr))
        return fmi3Error;
    for (i = 0; i < nvr; i++) {
        nrm_kind k = vr[i] < (fmi3ValueReference)m->n_vars ? m->vars[vr[i]].kind : NRM_OUTPUT;
        if (k != NRM_PARAMETER && k != NRM_INPUT) {
            fail(c, "%s: %s cannot be set (not a parameter or input)", what, var_name(c, vr[i]));
            return fmi3Error;
        }
    }
    nrm_fmu_set_each(c, kind, sizeof(fmi3Boolean), vr, nvr, values);
#ifdef NRM_WITH_ME
    if (c->me) nrm_me_inputs_set(c->me);
#endif
    return (fmi3Status)c->status;
}

fmi3Status fmi3GetFloat64(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Float64 values[], size_t nValues) {
    return get_values(p, T_FLOAT64, vr, nvr, values, nValues);
}
fmi3Status fmi3GetInt32(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Int32 values[], size_t nValues) {
    return get_values(p, T_INT32, vr, nvr, values, nValues);
}
fmi3Status fmi3GetBoolean(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                          fmi3Boolean values[], size_t nValues) {
    return get_values(p, T_BOOLEAN, vr, nvr, values, nValues);
}
fmi3Status fmi3SetFloat64(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    return set_values(p, T_FLOAT64, vr, nvr, values, nValues);
}
fmi3Status fmi3SetInt32(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Int32 values[], size_t nValues) {
    return set_values(p, T_INT32, vr, nvr, values, nValues);
}
fmi3Status fmi3SetBoolean(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    return set_values(p, T_BOOLEAN, vr, nvr, values, nValues);
}

/* The types this FMU has no variables of: every value reference is refused. */
static fmi3Status no_variables(fmi3Instance p, const char *what, size_t nvr);
#define NO_VARIABLES_OF(Type, CType)                                                    \
    fmi3Status fmi3Get##Type(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr, \
                             CType values[], size_t nValues) {                          \
        (void)vr; (void)values; (void)nValues;                                          \
        return no_variables(p, "fmi3Get" #Type, nvr);                                   \
    }                                                                                   \
    fmi3Status fmi3Set##Type(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr, \
                             const CType values[], size_t nValues) {                    \
        (void)vr; (void)values; (void)nValues;                                          \
        return no_variables(p, "fmi3Set" #Type, nvr);                                   \
    }
NO_VARIABLES_OF(Float32, fmi3Float32)
NO_VARIABLES_OF(Int8, fmi3Int8)
NO_VARIABLES_OF(UInt8, fmi3UInt8)
NO_VARIABLES_OF(Int16, fmi3Int16)
NO_VARIABLES_OF(UInt16, fmi3UInt16)
NO_VARIABLES_OF(UInt32, fmi3UInt32)
NO_VARIABLES_OF(Int64, fmi3Int64)
NO_VARIABLES_OF(UInt64, fmi3UInt64)
NO_VARIABLES_OF(String, fmi3String)

static fmi3Status no_variables(fmi3Instance p, const char *what, size_t nvr) {
    INSTANCE(p);
    if (nvr == 0) return fmi3OK;
    fail(c, "%s: this FMU has no variables of that type", what);
    return fmi3Error;
}

fmi3Status fmi3GetBinary(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    return no_variables(p, "fmi3GetBinary", nvr);
}
fmi3Status fmi3SetBinary(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)vr; (void)valueSizes; (void)values; (void)nValues;
    return no_variables(p, "fmi3SetBinary", nvr);
}
fmi3Status fmi3GetClock(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    (void)vr; (void)values;
    return no_variables(p, "fmi3GetClock", nvr);
}
fmi3Status fmi3SetClock(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    (void)vr; (void)values;
    return no_variables(p, "fmi3SetClock", nvr);
}

/* --- FMU states (co-simulation) ---------------------------------------- */

static int cs_only(instance *c, const char *what) {
    if (c->type == CS) return 1;
    refuse(c, "%s: FMU states are provided by the co-simulation FMU only "
           "(canGetAndSetFMUState is false for Model Exchange)", what);
    return 0;
}

fmi3Status fmi3GetFMUState(fmi3Instance p, fmi3FMUState *state) {
    INSTANCE(p);
    if (!cs_only(c, "fmi3GetFMUState")) return fmi3Error;
    return (fmi3Status)nrm_fmu_get_state(c, "fmi3GetFMUState", state);
}

fmi3Status fmi3SetFMUState(fmi3Instance p, fmi3FMUState state) {
    INSTANCE(p);
    if (!cs_only(c, "fmi3SetFMUState")) return fmi3Error;
    return (fmi3Status)nrm_fmu_set_state(c, "fmi3SetFMUState", state);
}

fmi3Status fmi3FreeFMUState(fmi3Instance p, fmi3FMUState *state) {
    INSTANCE(p);
    return (fmi3Status)nrm_fmu_free_state(c, "fmi3FreeFMUState", state);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance p, fmi3FMUState state, size_t *size) {
    INSTANCE(p);
    return (fmi3Status)nrm_fmu_state_size(c, "fmi3SerializedFMUStateSize", state, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance p, fmi3FMUState state, fmi3Byte bytes[],
                                 size_t size) {
    INSTANCE(p);
    return (fmi3Status)nrm_fmu_serialize(c, "fmi3SerializeFMUState", state, bytes, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance p, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *state) {
    INSTANCE(p);
    if (!cs_only(c, "fmi3DeserializeFMUState")) return fmi3Error;
    return (fmi3Status)nrm_fmu_deserialize(c, "fmi3DeserializeFMUState", serializedState, size,
                                           state);
}
