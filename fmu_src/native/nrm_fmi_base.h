/* nrm_fmi_base.h -- the instance and bookkeeping written once for every
 * native FMI API file over the nrm models: fmi2_api.c (FMI 2.0
 * co-simulation), fmi2_me_api.c (FMI 2.0 Model Exchange), fmi3_api.c and
 * fmi3_me.c (FMI 3.0). An API file keeps only what its standard spells
 * differently: its function signatures, its logger and its messages'
 * names (nrm_fmi_api).
 *
 * Statuses: FMI 2.0 and 3.0 number them alike (OK 0 ... Error 3), so the
 * shared functions return NRM_FMI_OK or NRM_FMI_ERROR and the API file
 * casts to its own status type. */
#ifndef NRM_FMI_BASE_H
#define NRM_FMI_BASE_H

#include <stddef.h>

#include "nrm_model.h"
#include "nrm_registry.h"

enum { NRM_FMI_OK = 0, NRM_FMI_ERROR = 3 };
enum { NRM_CS = 0, NRM_ME = 1 };

typedef struct nrm_fmu nrm_fmu;
struct nrm_me;

/* What differs between the API files. */
typedef struct {
    unsigned magic;            /* of this API's instances */
    const char *prefix;        /* "fmi2", "fmi3" */
    const char *state_word;    /* "FMUstate" (FMI 2.0), "FMUState" (FMI 3.0) */
    const char *recover;       /* how an invalid instance becomes valid again */
    /* Pass an error message to the host's logger (category logStatusError). */
    void (*log_error)(nrm_fmu *f, const char *message);
    /* Free the Model Exchange side (NULL: the API has none). */
    void (*free_me)(struct nrm_me *me);
} nrm_fmi_api;

/* A saved FMU state of an instance. */
typedef struct nrm_saved {
    struct nrm_saved *next;
    nrm_state *state;
} nrm_saved;

struct nrm_fmu {
    unsigned magic;            /* api->magic while the instance lives */
    const nrm_fmi_api *api;
    int type;                  /* NRM_CS or NRM_ME */
    char *name;
    void (*logger)(void);      /* the host's logger, of the API's type */
    void *environment;
    int logging_on;
    size_t n_categories;
    char **categories;
    nrm_instance *m;
    struct nrm_me *me;         /* Model Exchange side (NULL in co-simulation) */
    int init_mode;             /* FMI 3.0: between Enter- and ExitInitializationMode */
    int event_mode;            /* FMI 3.0 Model Exchange: in Event Mode */
    int terminated;
    int status;                /* highest status of the call under way */
    nrm_saved *states;
};

/* A new instance (not yet live) of `api` and `type`, its name a copy of
   `name`; NULL if out of memory. */
nrm_fmu *nrm_fmu_new(const nrm_fmi_api *api, int type, const char *name);
/* Make it live: registered, magic set; 0 if out of memory. */
int nrm_fmu_register(nrm_fmu *f);
/* The live instance of `api` behind p, its call status reset; NULL: not one of ours. */
nrm_fmu *nrm_fmu_enter(const nrm_fmi_api *api, const void *p);
/* Free an instance (live or not): unregistered, its states, model and name. */
void nrm_fmu_free(nrm_fmu *f);
void nrm_fmu_free_instance(const nrm_fmi_api *api, const void *p);

/* Log an error (the call's status becomes NRM_FMI_ERROR) and make the
   instance invalid (ModelSlave._error). printf-like. */
void nrm_fmu_fail(nrm_fmu *f, const char *format, ...);
/* The host's mistake: an error with a message, the instance unchanged. */
void nrm_fmu_refuse(nrm_fmu *f, const char *format, ...);
/* "<what>: <the model's message>", invalid afterwards; NRM_FMI_ERROR. */
int nrm_fmu_model_error(nrm_fmu *f, const char *what);
/* 1 unless the instance is in the error state (then logged, 0). */
int nrm_fmu_not_failed(nrm_fmu *f, const char *what);

/* <prefix>SetDebugLogging. */
int nrm_fmu_set_debug_logging(nrm_fmu *f, int logging_on, size_t n,
                              const char *const categories[]);
/* The checks of the start and stop time (fmi2SetupExperiment,
   fmi3EnterInitializationMode), then the start time set. */
int nrm_fmu_setup(nrm_fmu *f, const char *what, double start, int stop_defined, double stop);
/* A co-simulation step after the run's checks (terminated, initialized). */
int nrm_fmu_step(nrm_fmu *f, const char *what, double t, double h);

/* FMU states: the functions of both standards, `what` their name. */
int nrm_fmu_get_state(nrm_fmu *f, const char *what, void **state);
int nrm_fmu_set_state(nrm_fmu *f, const char *what, void *state);
int nrm_fmu_free_state(nrm_fmu *f, const char *what, void **state);
int nrm_fmu_state_size(nrm_fmu *f, const char *what, void *state, size_t *size);
int nrm_fmu_serialize(nrm_fmu *f, const char *what, void *state, unsigned char *bytes,
                      size_t size);
int nrm_fmu_deserialize(nrm_fmu *f, const char *what, const unsigned char *bytes,
                        size_t size, void **state);

/* Values: the kinds of both standards' getters and setters (those of
   nrm_type), and the size of the API's Boolean (FMI 2.0 an int, FMI 3.0 a
   bool). */
enum { NRM_FMI_REAL = 0, NRM_FMI_INTEGER = 1, NRM_FMI_BOOLEAN = 2 };

/* values[i] := x as the host's type of `kind`. */
void nrm_fmu_put(int kind, size_t boolean_size, void *values, size_t i, double x);
/* Set variable vr[i] to the host's values[i] for every i (each a parameter
   or input, already checked); as pythonfmu's setters, a rejected value is
   logged and the rest are still set. The call's status. */
int nrm_fmu_set_each(nrm_fmu *f, int kind, size_t boolean_size, const unsigned vr[], size_t nvr,
                     const void *values);

#endif
