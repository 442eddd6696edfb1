/* fmi3_instance.h -- the FMI 3.0 instance shared by fmi3_api.c (creation,
 * the run, values, FMU states) and fmi3_me.c (Model Exchange and the
 * functions this FMU does not provide). Private to the binary (not
 * exported: -fvisibility=hidden, and only FMI3_Export functions leave the
 * DLL). */
#ifndef FMI3_INSTANCE_H
#define FMI3_INSTANCE_H

#include "fmi3Functions.h"
#include "nrm_model.h"
#ifdef NRM_WITH_ME
#include "nrm_me_base.h"
#endif

#define INSTANCE_MAGIC 0x6e726d33u /* "nrm3" */

typedef struct saved {
    struct saved *next;
    nrm_state *state;
} saved;

enum { CS = 0, ME = 1 };

typedef struct {
    unsigned magic;
    int type;                /* CS or ME */
    char *name;
    fmi3LogMessageCallback logger;
    fmi3InstanceEnvironment environment;
    int logging_on;
    nrm_instance *m;
    int init_mode;           /* between fmi3EnterInitializationMode and Exit */
    int terminated;
    int status;
    saved *states;
#ifdef NRM_WITH_ME
    nrm_me *me;
    int event_mode;
#endif
} instance;

/* The live instance behind a pointer (NULL: not one of ours). */
instance *nrm3_live(const void *p);
/* Log an error and make the instance invalid. */
void nrm3_fail(instance *c, const char *format, ...);
/* The host's mistake: fmi3Error with a message, the instance unchanged. */
void nrm3_refuse(instance *c, const char *format, ...);
/* "<what>: <the model's message>", invalid afterwards. */
fmi3Status nrm3_model_error(instance *c, const char *what);
/* 1 unless the instance is in the error state (then logged, 0). */
int nrm3_not_failed(instance *c, const char *what);

#define INSTANCE(p) instance *c = nrm3_live(p); if (!c) return fmi3Error; c->status = fmi3OK

#endif
