/* nrm_me_base.h -- the Model Exchange side of an instance (nrm_me_base.c),
 * shared by the FMI 2.0 and FMI 3.0 layers. Times are host times [s]. */
#ifndef NRM_ME_BASE_H
#define NRM_ME_BASE_H

#include "nrm_me.h"

typedef struct nrm_me {
    nrm_instance *inst;
    const nrm_me_model *mm;
    double t;               /* host time set by the host [s] */
    double *x, *dx, *z;     /* states, their derivatives, event indicators */
    void *d;                /* the model's discrete state */
    double next_event;      /* local time of the next time event [s] (INFINITY: none) */
    int started;            /* nrm_me_start succeeded */
    int dirty;              /* outputs not yet computed for (t, x, inputs) */
} nrm_me;

nrm_me *nrm_me_new(nrm_instance *inst, const nrm_me_model *mm);
void nrm_me_free(nrm_me *me);
void nrm_me_reset(nrm_me *me);
/* After nrm_initialize(inst, t): initial states and discrete state. */
int nrm_me_start(nrm_me *me, double t);
/* The outputs for the current time, states and inputs, if not yet done. */
int nrm_me_refresh(nrm_me *me);
/* After the host set values: the model's inputs_set hook, then dirty. */
void nrm_me_inputs_set(nrm_me *me);
int nrm_me_set_time(nrm_me *me, double t);
int nrm_me_set_states(nrm_me *me, const double *x, size_t n);
int nrm_me_derivatives(nrm_me *me, double *dx, size_t n);
int nrm_me_indicators(nrm_me *me, double *z, size_t n);
/* An event: *next_event is the host time of the next time event (INFINITY: none). */
int nrm_me_event(nrm_me *me, int *x_changed, int *terminate, double *next_event);
/* The value of a derivative or event indicator variable (vr >= n_vars). */
int nrm_me_extra(nrm_me *me, int vr, double *value);
int nrm_me_n_extra(const nrm_me_model *mm);
int nrm_me_directional(nrm_me *me, const unsigned *unknowns, size_t n_unknowns,
                       const unsigned *knowns, size_t n_knowns, const double *seed,
                       double *out);

#endif
