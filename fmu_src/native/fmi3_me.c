/* fmi3_me.c -- the FMI 3.0 Model Exchange functions over an nrm model with
 * a Model Exchange side (nrm_me.h, built with -DNRM_WITH_ME; without it
 * they refuse), and the FMI 3.0 functions this FMU does not provide. The
 * instance and its messages are nrm_fmi_base.c's (fmi3_instance.h). */
#include "fmi3_instance.h"

#include <math.h>
#include <string.h>

/* --- not supported ----------------------------------------------------- */

static fmi3Status not_supported(fmi3Instance p, const char *what) {
    INSTANCE(p);
    fail(c, "%s: not supported by this FMU", what);
    return fmi3Error;
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance p, fmi3ValueReference vr,
                                               size_t *n) {
    (void)vr; (void)n;
    return not_supported(p, "fmi3GetNumberOfVariableDependencies");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance p, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return not_supported(p, "fmi3GetVariableDependencies");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance p, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return not_supported(p, "fmi3GetAdjointDerivative");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance p) {
    return not_supported(p, "fmi3EnterConfigurationMode");
}
fmi3Status fmi3ExitConfigurationMode(fmi3Instance p) {
    return not_supported(p, "fmi3ExitConfigurationMode");
}
fmi3Status fmi3GetIntervalDecimal(fmi3Instance p, const fmi3ValueReference vr[], size_t n,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)intervals; (void)q;
    return not_supported(p, "fmi3GetIntervalDecimal");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance p, const fmi3ValueReference vr[], size_t n,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions; (void)q;
    return not_supported(p, "fmi3GetIntervalFraction");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance p, const fmi3ValueReference vr[], size_t n,
                               fmi3Float64 shifts[]) {
    (void)vr; (void)n; (void)shifts;
    return not_supported(p, "fmi3GetShiftDecimal");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance p, const fmi3ValueReference vr[], size_t n,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    return not_supported(p, "fmi3GetShiftFraction");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance p, const fmi3ValueReference vr[], size_t n,
                                  const fmi3Float64 intervals[]) {
    (void)vr; (void)n; (void)intervals;
    return not_supported(p, "fmi3SetIntervalDecimal");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance p, const fmi3ValueReference vr[], size_t n,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    return not_supported(p, "fmi3SetIntervalFraction");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance p, const fmi3ValueReference vr[], size_t n,
                               const fmi3Float64 shifts[]) {
    (void)vr; (void)n; (void)shifts;
    return not_supported(p, "fmi3SetShiftDecimal");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance p, const fmi3ValueReference vr[], size_t n,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)n; (void)counters; (void)resolutions;
    return not_supported(p, "fmi3SetShiftFraction");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance p) {
    INSTANCE(p);
    return fmi3OK;
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance p, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return not_supported(p, "fmi3GetOutputDerivatives");
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance p, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return not_supported(p, "fmi3ActivateModelPartition");
}

/* --- Model Exchange ---------------------------------------------------- */

#ifdef NRM_WITH_ME
#define ME_INSTANCE(p, what)                                                  \
    INSTANCE(p);                                                              \
    if (c->type != ME || !c->me) {                                            \
        fail(c, "%s: not a Model Exchange instance", what);                   \
        return fmi3Error;                                                     \
    }                                                                         \
    if (!not_failed(c, what)) return fmi3Error;                               \
    if (!c->me->started) {                                                    \
        fail(c, "%s: the FMU is not initialized (fmi3ExitInitializationMode " \
             "failed or was not called)", what);                              \
        return fmi3Error;                                                     \
    }

fmi3Status fmi3EnterEventMode(fmi3Instance p) {
    ME_INSTANCE(p, "fmi3EnterEventMode");
    c->event_mode = 1;
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance p, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    int x_changed, terminate;
    double next;
    ME_INSTANCE(p, "fmi3UpdateDiscreteStates");
    if (nrm_me_event(c->me, &x_changed, &terminate, &next) != NRM_OK)
        return model_error(c, "fmi3UpdateDiscreteStates");
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = terminate ? fmi3True : fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged)
        *valuesOfContinuousStatesChanged = x_changed ? fmi3True : fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = isfinite(next) ? fmi3True : fmi3False;
    if (nextEventTime) *nextEventTime = isfinite(next) ? next : 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance p) {
    ME_INSTANCE(p, "fmi3EnterContinuousTimeMode");
    c->event_mode = 0;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance p,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    ME_INSTANCE(p, "fmi3CompletedIntegratorStep");
    (void)noSetFMUStatePriorToCurrentPoint;
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance p, fmi3Float64 time) {
    ME_INSTANCE(p, "fmi3SetTime");
    if (nrm_me_set_time(c->me, time) != NRM_OK) return model_error(c, "fmi3SetTime");
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance p, const fmi3Float64 x[], size_t nx) {
    ME_INSTANCE(p, "fmi3SetContinuousStates");
    if (nx > 0 && !x) {
        fail(c, "fmi3SetContinuousStates: NULL array");
        return fmi3Error;
    }
    if (nrm_me_set_states(c->me, x, nx) != NRM_OK)
        return model_error(c, "fmi3SetContinuousStates");
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance p, fmi3Float64 x[], size_t nx) {
    ME_INSTANCE(p, "fmi3GetContinuousStates");
    if (nx != (size_t)c->me->mm->n_states || (nx > 0 && !x)) {
        fail(c, "fmi3GetContinuousStates: %lu states asked for; this FMU has %d",
             (unsigned long)nx, c->me->mm->n_states);
        return fmi3Error;
    }
    memcpy(x, c->me->x, sizeof(double) * nx);
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance p, fmi3Float64 dx[], size_t nx) {
    ME_INSTANCE(p, "fmi3GetContinuousStateDerivatives");
    if (nx > 0 && !dx) {
        fail(c, "fmi3GetContinuousStateDerivatives: NULL array");
        return fmi3Error;
    }
    if (nrm_me_derivatives(c->me, dx, nx) != NRM_OK)
        return model_error(c, "fmi3GetContinuousStateDerivatives");
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance p, fmi3Float64 z[], size_t nz) {
    ME_INSTANCE(p, "fmi3GetEventIndicators");
    if (nz > 0 && !z) {
        fail(c, "fmi3GetEventIndicators: NULL array");
        return fmi3Error;
    }
    if (nrm_me_indicators(c->me, z, nz) != NRM_OK)
        return model_error(c, "fmi3GetEventIndicators");
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance p, fmi3Float64 nominals[],
                                             size_t nx) {
    INSTANCE(p);
    if (c->type != ME || nx != (size_t)c->me->mm->n_states || (nx > 0 && !nominals)) {
        fail(c, "fmi3GetNominalsOfContinuousStates: %lu states asked for", (unsigned long)nx);
        return fmi3Error;
    }
    c->me->mm->nominals(c->m, nominals);
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance p, size_t *n) {
    INSTANCE(p);
    if (!n) return fmi3Error;
    *n = c->type == ME ? (size_t)c->me->mm->n_indicators : 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance p, size_t *n) {
    INSTANCE(p);
    if (!n) return fmi3Error;
    *n = c->type == ME ? (size_t)c->me->mm->n_states : 0;
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance p, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    ME_INSTANCE(p, "fmi3GetDirectionalDerivative");
    if (nSeed != nKnowns || nSensitivity != nUnknowns || (nUnknowns && (!unknowns || !sensitivity))
        || (nKnowns && (!knowns || !seed))) {
        fail(c, "fmi3GetDirectionalDerivative: the arrays do not match (nSeed = nKnowns, "
             "nSensitivity = nUnknowns)");
        return fmi3Error;
    }
    if (nrm_me_refresh(c->me) != NRM_OK ||
        nrm_me_directional(c->me, unknowns, nUnknowns, knowns, nKnowns, seed, sensitivity)
            != NRM_OK)
        return model_error(c, "fmi3GetDirectionalDerivative");
    return fmi3OK;
}

#else /* co-simulation only */

fmi3Status fmi3EnterEventMode(fmi3Instance p) {
    return not_supported(p, "fmi3EnterEventMode");
}
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance p, fmi3Boolean *a, fmi3Boolean *b,
                                    fmi3Boolean *d, fmi3Boolean *e, fmi3Boolean *f,
                                    fmi3Float64 *g) {
    (void)a; (void)b; (void)d; (void)e; (void)f; (void)g;
    return not_supported(p, "fmi3UpdateDiscreteStates");
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance p) {
    return not_supported(p, "fmi3EnterContinuousTimeMode");
}
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance p, fmi3Boolean a, fmi3Boolean *b,
                                       fmi3Boolean *d) {
    (void)a; (void)b; (void)d;
    return not_supported(p, "fmi3CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance p, fmi3Float64 time) {
    (void)time;
    return not_supported(p, "fmi3SetTime");
}
fmi3Status fmi3SetContinuousStates(fmi3Instance p, const fmi3Float64 x[], size_t nx) {
    (void)x; (void)nx;
    return not_supported(p, "fmi3SetContinuousStates");
}
fmi3Status fmi3GetContinuousStates(fmi3Instance p, fmi3Float64 x[], size_t nx) {
    (void)x; (void)nx;
    return not_supported(p, "fmi3GetContinuousStates");
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance p, fmi3Float64 dx[], size_t nx) {
    (void)dx; (void)nx;
    return not_supported(p, "fmi3GetContinuousStateDerivatives");
}
fmi3Status fmi3GetEventIndicators(fmi3Instance p, fmi3Float64 z[], size_t nz) {
    (void)z; (void)nz;
    return not_supported(p, "fmi3GetEventIndicators");
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance p, fmi3Float64 n[], size_t nx) {
    (void)n; (void)nx;
    return not_supported(p, "fmi3GetNominalsOfContinuousStates");
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance p, size_t *n) {
    INSTANCE(p);
    if (n) *n = 0;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance p, size_t *n) {
    INSTANCE(p);
    if (n) *n = 0;
    return fmi3OK;
}
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance p, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return not_supported(p, "fmi3GetDirectionalDerivative");
}
#endif
