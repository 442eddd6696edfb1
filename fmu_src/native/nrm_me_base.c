/* nrm_me_base.c -- the Model Exchange side of an instance, written once
 * over any model that defines nrm_this_me_model (nrm_me.h); used by the
 * FMI 2.0 (fmi2_me_api.c) and FMI 3.0 (fmi3_api.c) layers.
 *
 * It keeps the time and the continuous states the host set, the model's
 * discrete state and the next time event, and computes the outputs lazily
 * (once per new time, states or inputs). The model's values, validation
 * and error state are the nrm_instance's (nrm_model_base.c).
 */
#include "nrm_me_base.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

nrm_me *nrm_me_new(nrm_instance *inst, const nrm_me_model *mm) {
    nrm_me *me = (nrm_me *)calloc(1, sizeof(nrm_me));
    size_t n = (size_t)(mm->n_states > 0 ? mm->n_states : 1);
    size_t nz = (size_t)(mm->n_indicators > 0 ? mm->n_indicators : 1);
    if (!me) return NULL;
    me->inst = inst;
    me->mm = mm;
    me->x = (double *)calloc(n, sizeof(double));
    me->dx = (double *)calloc(n, sizeof(double));
    me->z = (double *)calloc(nz, sizeof(double));
    me->d = calloc(1, mm->dsize ? mm->dsize : 1);
    if (!me->x || !me->dx || !me->z || !me->d) {
        nrm_me_free(me);
        return NULL;
    }
    me->next_event = INFINITY;
    return me;
}

void nrm_me_free(nrm_me *me) {
    if (!me) return;
    free(me->x);
    free(me->dx);
    free(me->z);
    free(me->d);
    free(me);
}

void nrm_me_reset(nrm_me *me) {
    memset(me->x, 0, sizeof(double) * (size_t)me->mm->n_states);
    memset(me->d, 0, me->mm->dsize ? me->mm->dsize : 1);
    me->t = 0.0;
    me->next_event = INFINITY;
    me->started = 0;
    me->dirty = 1;
}

/* The states' variables from x. */
static void put_states(nrm_me *me) {
    int i;
    for (i = 0; i < me->mm->n_states; i++) me->inst->v[me->mm->state_vars[i]] = me->x[i];
}

int nrm_me_start(nrm_me *me, double t) {
    nrm_instance *inst = me->inst;
    memset(me->d, 0, me->mm->dsize ? me->mm->dsize : 1);
    me->t = t;
    me->next_event = INFINITY;
    if (me->mm->start(inst, t - inst->t_start, me->x, me->d, &me->next_event) != NRM_OK)
        return NRM_ERROR;
    me->started = 1;
    me->dirty = 1;
    return nrm_me_refresh(me);
}

int nrm_me_refresh(nrm_me *me) {
    nrm_instance *inst = me->inst;
    if (!me->started || !me->dirty) return NRM_OK;
    put_states(me);
    if (me->mm->outputs(inst, me->t - inst->t_start, me->x, me->d) != NRM_OK) return NRM_ERROR;
    me->dirty = 0;
    return NRM_OK;
}

int nrm_me_set_time(nrm_me *me, double t) {
    if (!isfinite(t))
        return nrm_fail(me->inst, "time %r s is not finite", t);
    me->t = t;
    me->dirty = 1;
    return NRM_OK;
}

int nrm_me_set_states(nrm_me *me, const double *x, size_t n) {
    size_t i;
    if (n != (size_t)me->mm->n_states)
        return nrm_fail(me->inst, "%lu continuous states given; this FMU has %d",
                        (unsigned long)n, me->mm->n_states);
    for (i = 0; i < n; i++)
        if (!isfinite(x[i]))
            return nrm_fail(me->inst, "continuous state %s = %r is not finite",
                            me->mm->state_names[i], x[i]);
    memcpy(me->x, x, sizeof(double) * n);
    me->dirty = 1;
    return NRM_OK;
}

int nrm_me_derivatives(nrm_me *me, double *dx, size_t n) {
    nrm_instance *inst = me->inst;
    int i;
    if (n != (size_t)me->mm->n_states)
        return nrm_fail(inst, "%lu derivatives asked for; this FMU has %d continuous states",
                        (unsigned long)n, me->mm->n_states);
    if (me->mm->derivatives(inst, me->t - inst->t_start, me->x, me->d, me->dx) != NRM_OK)
        return NRM_ERROR;
    for (i = 0; i < me->mm->n_states; i++)
        if (!isfinite(me->dx[i]))
            return nrm_fail(inst, "numerical failure near t = %r s: the derivative of %s is "
                            "%r", me->t, me->mm->state_names[i], me->dx[i]);
    if (dx) memcpy(dx, me->dx, sizeof(double) * n);
    return NRM_OK;
}

int nrm_me_indicators(nrm_me *me, double *z, size_t n) {
    nrm_instance *inst = me->inst;
    if (n != (size_t)me->mm->n_indicators)
        return nrm_fail(inst, "%lu event indicators asked for; this FMU has %d",
                        (unsigned long)n, me->mm->n_indicators);
    if (n == 0) return NRM_OK;
    if (me->mm->indicators(inst, me->t - inst->t_start, me->x, me->d, me->z) != NRM_OK)
        return NRM_ERROR;
    if (z) memcpy(z, me->z, sizeof(double) * n);
    return NRM_OK;
}

int nrm_me_event(nrm_me *me, int *x_changed, int *terminate, double *next_event) {
    nrm_instance *inst = me->inst;
    double next = me->next_event;
    *x_changed = 0;
    *terminate = 0;
    if (me->mm->event(inst, me->t - inst->t_start, me->x, me->d, x_changed, &next,
                      terminate) != NRM_OK)
        return NRM_ERROR;
    me->next_event = next;
    me->dirty = 1;
    *next_event = isfinite(next) ? inst->t_start + next : INFINITY;
    return nrm_me_refresh(me);
}

/* The value of an extra variable (a derivative or an event indicator). */
int nrm_me_extra(nrm_me *me, int vr, double *value) {
    int n = me->inst->model->n_vars, ns = me->mm->n_states;
    if (vr < n + ns) {
        if (nrm_me_derivatives(me, NULL, (size_t)ns) != NRM_OK) return NRM_ERROR;
        *value = me->dx[vr - n];
        return NRM_OK;
    }
    if (nrm_me_indicators(me, NULL, (size_t)me->mm->n_indicators) != NRM_OK) return NRM_ERROR;
    *value = me->z[vr - n - ns];
    return NRM_OK;
}

int nrm_me_n_extra(const nrm_me_model *mm) { return mm->n_states + mm->n_indicators; }

int nrm_me_directional(nrm_me *me, const unsigned *unknowns, size_t n_unknowns,
                       const unsigned *knowns, size_t n_knowns, const double *seed,
                       double *out) {
    nrm_instance *inst = me->inst;
    int n = inst->model->n_vars, ns = me->mm->n_states;
    size_t i, j;
    if (!me->mm->partial)
        return nrm_fail(inst, "this FMU provides no directional derivatives");
    for (i = 0; i < n_unknowns; i++) {
        double sum = 0.0;
        if (unknowns[i] >= (unsigned)(n + ns))
            return nrm_fail(inst, "directional derivative: valueReference %u is not a "
                            "state derivative or output of this FMU", unknowns[i]);
        for (j = 0; j < n_knowns; j++) {
            double p;
            if (knowns[j] >= (unsigned)n)
                return nrm_fail(inst, "directional derivative: valueReference %u is not a "
                                "state or input of this FMU", knowns[j]);
            if (seed[j] == 0.0) continue;
            if (me->mm->partial(inst, me->t - inst->t_start, me->x, me->d, (int)unknowns[i],
                                (int)knowns[j], &p) != NRM_OK)
                return NRM_ERROR;
            sum += p * seed[j];
        }
        out[i] = sum;
    }
    return NRM_OK;
}
