/* fmi3_instance.h -- the FMI 3.0 instance shared by fmi3_api.c (creation,
 * the run, values, FMU states) and fmi3_me.c (Model Exchange and the
 * functions this FMU does not provide): the native instance of
 * nrm_fmi_base.h under FMI 3.0's names. Private to the binary (not
 * exported: -fvisibility=hidden, and only FMI3_Export functions leave the
 * DLL). */
#ifndef FMI3_INSTANCE_H
#define FMI3_INSTANCE_H

#include "fmi3Functions.h"
#include "nrm_fmi_base.h"
#ifdef NRM_WITH_ME
#include "nrm_me_base.h"
#endif

enum { CS = NRM_CS, ME = NRM_ME };

typedef nrm_fmu instance;

/* The FMI 3.0 API of this binary (fmi3_api.c). */
extern const nrm_fmi_api nrm3_api;

/* The shared helpers under their short names. */
#define fail nrm_fmu_fail
#define refuse nrm_fmu_refuse
#define not_failed nrm_fmu_not_failed
/* "<what>: <the model's message>", invalid afterwards. */
#define model_error(c, what) ((fmi3Status)nrm_fmu_model_error(c, what))

#define INSTANCE(p) instance *c = nrm_fmu_enter(&nrm3_api, p); if (!c) return fmi3Error

#endif
