/* nrm_me.h -- what a native nrm model provides for Model Exchange.
 *
 * Co-simulation (nrm_model.h) asks a model to advance itself over a
 * communication step with its own integrator. Model Exchange asks for the
 * right-hand side instead: the host's solver integrates the continuous
 * states and locates the events. A model that offers Model Exchange
 * defines, besides nrm_this_model,
 *
 *     const nrm_me_model nrm_this_me_model = { ... };
 *
 * in its own C file (fmu_src/<model>/nrm_<model>_me.c); the FMI layers
 * (fmi2_me_api.c for FMI 2.0, fmi3_api.c for FMI 3.0) drive it over the
 * same nrm_instance as co-simulation does: values, validation, the error
 * state and nrm_initialize (which computes the derived parameters and the
 * model's slots) are shared; nrm_step and the model's advance hook are
 * never called in Model Exchange.
 *
 * Continuous states x[0 .. n_states-1] are variables of the model's table
 * (state_vars: their indices V_<name>); their derivatives and the event
 * indicators are extra variables that only the Model Exchange description
 * declares (value references n_vars .. n_vars + n_states - 1 for the
 * derivatives, then the event indicators). The discrete state (end-stop
 * contact, counters, flags, the time of the next time event) lives in a
 * block of dsize bytes, plain data.
 *
 * All hooks return NRM_OK or nrm_fail(inst, ...). C99, libc and libm only.
 */
#ifndef NRM_ME_H
#define NRM_ME_H

#include "nrm_model.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    int n_states;
    const int *state_vars;          /* variable index of each state */
    const char *const *state_names; /* for messages and the description */
    int n_indicators;
    const char *const *indicator_names;
    const char *const *indicator_docs;
    size_t dsize;                   /* bytes of the discrete state */

    /* After nrm_initialize at time t: the initial states x, the discrete
     * state d (zeroed before) and *next_event (INFINITY: none). */
    int (*start)(nrm_instance *inst, double t, double *x, void *d, double *next_event);
    /* dx/dt at (t, x). */
    int (*derivatives)(nrm_instance *inst, double t, const double *x, const void *d,
                       double *dx);
    /* The event indicators at (t, x): an event where one changes sign. */
    int (*indicators)(nrm_instance *inst, double t, const double *x, const void *d,
                      double *z);
    /* An event at t (a state event, a time event, or new inputs): update
     * d, possibly x (*x_changed = 1) and *next_event; *terminate = 1 asks
     * the host to end the run. */
    int (*event)(nrm_instance *inst, double t, double *x, void *d, int *x_changed,
                 double *next_event, int *terminate);
    /* The outputs inst->v[...] at (t, x, d) (the states' variables are set
     * by the FMI layer from x before the call). */
    int (*outputs)(nrm_instance *inst, double t, const double *x, const void *d);
    /* Optional (NULL: no directional derivatives): d unknown / d known at
     * (t, x, d), where unknown is a variable index or n_vars + i for the
     * derivative of state i, and known a state's or an input's variable
     * index; NRM_ERROR (with the message) for a pair it does not provide. */
    int (*partial)(nrm_instance *inst, double t, const double *x, const void *d, int unknown,
                   int known, double *value);
    /* Nominal magnitude of each state (for the host's error control). */
    void (*nominals)(const nrm_instance *inst, double *nominal);
} nrm_me_model;

/* The Model Exchange side of this binary's model. */
extern const nrm_me_model nrm_this_me_model;

#ifdef __cplusplus
}
#endif

#endif /* NRM_ME_H */
