/* fmi2_common.c -- the FMI 2.0 functions every FMI 2.0 binary of the
 * project writes alike (fmi2_common.h); compiled without NRM_WITH_ME, also
 * the co-simulation functions this project's FMUs do not provide (the
 * derivatives) or answer alike (the status of asynchronous steps: there are
 * none). */
#include "fmi2_common.h"
#include "nrm_registry.h"

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

void nrm_fmi2_out_of_memory(const fmi2CallbackFunctions *functions, fmi2String instanceName) {
    if (functions && functions->logger)
        functions->logger(functions->componentEnvironment, instanceName ? instanceName : "",
                          fmi2Error, "logStatusError", "%s", "fmi2Instantiate: out of memory");
}

#ifndef NRM_WITH_ME

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    return nrm_fmi2_not_supported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return nrm_fmi2_not_supported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return nrm_fmi2_not_supported(c, "fmi2GetRealOutputDerivatives");
}

/* `c` a live instance of this binary: registered and its magic set, as the
   API file's own functions check (not yet or no longer live, of another
   API, or any other pointer: 0). */
static int live(fmi2Component c) {
    return nrm_registry_live(c, nrm_fmi2_magic) != NULL;
}

/* A live instance has no asynchronous step to report on. */
static fmi2Status no_status(fmi2Component c) {
    return live(c) ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return no_status(c);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)s; (void)value;
    return no_status(c);
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return no_status(c);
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
    return no_status(c);
}

#endif
