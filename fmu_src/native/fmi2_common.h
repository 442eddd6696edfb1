/* fmi2_common.h -- what every FMI 2.0 binary of the project writes alike
 * (fmi2_common.c): the native co-simulation (fmi2_api.c) and Model
 * Exchange (fmi2_me_api.c) FMUs and the Python FMUs' bridge
 * (fmi2_python_bridge.c). Private to the binary. */
#ifndef FMI2_COMMON_H
#define FMI2_COMMON_H

#include "fmi2Functions.h"

/* fmi2Instantiate found no memory for the instance itself: tell the
   host's logger, if any. */
void nrm_fmi2_out_of_memory(const fmi2CallbackFunctions *functions, fmi2String instanceName);

/* Co-simulation only (fmi2_common.c without NRM_WITH_ME defines the
   derivative functions over it): "<what>: not supported by this FMU",
   defined by the API file. */
fmi2Status nrm_fmi2_not_supported(fmi2Component c, const char *what);

/* Co-simulation only (the status functions of fmi2_common.c without
   NRM_WITH_ME check with it): the magic of the binary's live instances,
   defined by the API file, so that the status functions tell a live
   instance from any other pointer as all the others do. */
extern const unsigned nrm_fmi2_magic;

/* fmi2Get/SetReal, Integer and Boolean over the API file's
   get(c, kind, vr, nvr, values) and set(...), kinds 0, 1, 2. */
#define NRM_FMI2_TYPED_VALUES(get, set)                                                     \
    fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,       \
                           fmi2Real value[]) {                                              \
        return get(c, 0, vr, nvr, value);                                                   \
    }                                                                                       \
    fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,    \
                              fmi2Integer value[]) {                                        \
        return get(c, 1, vr, nvr, value);                                                   \
    }                                                                                       \
    fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,    \
                              fmi2Boolean value[]) {                                        \
        return get(c, 2, vr, nvr, value);                                                   \
    }                                                                                       \
    fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,       \
                           const fmi2Real value[]) {                                        \
        return set(c, 0, vr, nvr, value);                                                   \
    }                                                                                       \
    fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,    \
                              const fmi2Integer value[]) {                                  \
        return set(c, 1, vr, nvr, value);                                                   \
    }                                                                                       \
    fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,    \
                              const fmi2Boolean value[]) {                                  \
        return set(c, 2, vr, nvr, value);                                                   \
    }

#endif
