/* nrm_fmi_base.c -- the instance bookkeeping of the native FMI API files,
 * written once (nrm_fmi_base.h): creation and the registry, messages and
 * the error state (ModelSlave._error of fmu_src/common/nrm_fmi_common.py),
 * the checks of the run's start and steps, and the FMU states. */
#include "nrm_fmi_base.h"
#include "nrm_limits.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* --- creation and the registry ----------------------------------------- */

nrm_fmu *nrm_fmu_new(const nrm_fmi_api *api, int type, const char *name) {
    nrm_fmu *f = (nrm_fmu *)calloc(1, sizeof(nrm_fmu));
    if (!f) return NULL;
    f->api = api;
    f->type = type;
    f->name = nrm_dup_string(name ? name : "");
    if (!f->name) {
        free(f);
        return NULL;
    }
    return f;
}

int nrm_fmu_register(nrm_fmu *f) {
    if (!nrm_registry_add(f)) return 0;
    f->magic = f->api->magic;
    return 1;
}

nrm_fmu *nrm_fmu_enter(const nrm_fmi_api *api, const void *p) {
    nrm_fmu *f = (nrm_fmu *)nrm_registry_live(p, api->magic);
    if (f) f->status = NRM_FMI_OK;
    return f;
}

void nrm_fmu_free(nrm_fmu *f) {
    nrm_saved *s, *next;
    for (s = f->states; s; s = next) {
        next = s->next;
        nrm_state_free(s->state);
        free(s);
    }
    nrm_free_strings(f->categories, f->n_categories);
    if (f->api->free_me) f->api->free_me(f->me);
    nrm_free(f->m);
    free(f->name);
    free(f);
}

void nrm_fmu_free_instance(const nrm_fmi_api *api, const void *p) {
    nrm_fmu *f = (nrm_fmu *)nrm_registry_live(p, api->magic);
    if (!f || !nrm_registry_remove(f)) return;
    f->magic = 0;
    nrm_fmu_free(f);
}

/* --- messages and the error state -------------------------------------- */

/* Log an error; the call's status becomes NRM_FMI_ERROR; with `invalidate`
   the instance becomes invalid too. */
static void log_error(nrm_fmu *f, int invalidate, const char *format, va_list args) {
    char message[NRM_MSG_SIZE + 256];
    vsnprintf(message, sizeof message, format, args);
    if (invalidate) nrm_invalidate(f->m, message);
    f->status = NRM_FMI_ERROR;
    if (f->logger) f->api->log_error(f, message);
}

void nrm_fmu_fail(nrm_fmu *f, const char *format, ...) {
    va_list args;
    va_start(args, format);
    log_error(f, 1, format, args);
    va_end(args);
}

void nrm_fmu_refuse(nrm_fmu *f, const char *format, ...) {
    va_list args;
    va_start(args, format);
    log_error(f, 0, format, args);
    va_end(args);
}

int nrm_fmu_model_error(nrm_fmu *f, const char *what) {
    nrm_fmu_fail(f, "%s: %s", what, f->m->msg);
    return NRM_FMI_ERROR;
}

int nrm_fmu_not_failed(nrm_fmu *f, const char *what) {
    if (!f->m->failed) return 1;
    nrm_fmu_fail(f, "%s: the FMU is in error state since an earlier call was rejected (%s); "
                 "call %s", what, f->m->why, f->api->recover);
    return 0;
}

int nrm_fmu_set_debug_logging(nrm_fmu *f, int logging_on, size_t n,
                              const char *const categories[]) {
    char **copy = NULL;
    char what[32];
    snprintf(what, sizeof what, "%sSetDebugLogging", f->api->prefix);
    if (n > 0 && !categories) {
        nrm_fmu_fail(f, "%s: %llu categories but no array", what, (unsigned long long)n);
        return NRM_FMI_ERROR;
    }
    if (!nrm_copy_strings(categories, n, &copy)) {
        nrm_fmu_fail(f, "%s: out of memory", what);
        return NRM_FMI_ERROR;
    }
    nrm_free_strings(f->categories, f->n_categories);
    f->categories = copy;
    f->n_categories = n;
    f->logging_on = logging_on;
    return NRM_FMI_OK;
}

/* --- values ----------------------------------------------------------- */

void nrm_fmu_put(int kind, size_t boolean_size, void *values, size_t i, double x) {
    if (kind == NRM_FMI_REAL) ((double *)values)[i] = x;
    else if (kind == NRM_FMI_INTEGER) ((int *)values)[i] = (int)x;
    else if (boolean_size == sizeof(_Bool)) ((_Bool *)values)[i] = x != 0.0;
    else ((int *)values)[i] = x != 0.0 ? 1 : 0;
}

/* The host's values[i] of `kind` as a double. */
static double take(int kind, size_t boolean_size, const void *values, size_t i) {
    if (kind == NRM_FMI_REAL) return ((const double *)values)[i];
    if (kind == NRM_FMI_INTEGER) return ((const int *)values)[i];
    if (boolean_size == sizeof(_Bool)) return ((const _Bool *)values)[i] ? 1.0 : 0.0;
    return ((const int *)values)[i] != 0;
}

int nrm_fmu_set_each(nrm_fmu *f, int kind, size_t boolean_size, const unsigned vr[], size_t nvr,
                     const void *values) {
    size_t i;
    for (i = 0; i < nvr; i++)
        if (nrm_set(f->m, (int)vr[i], take(kind, boolean_size, values, i)) != NRM_OK)
            nrm_fmu_fail(f, "invalid value: %s", f->m->msg);
    return f->status;
}

/* --- the run ----------------------------------------------------------- */

int nrm_fmu_setup(nrm_fmu *f, const char *what, double start, int stop_defined, double stop) {
    char a[32], b[32];
    if (!nrm_fmu_not_failed(f, what)) return NRM_FMI_ERROR;
    if (!(isfinite(start) && start >= 0.0)) {
        nrm_fail(f->m, "startTime = %r s is not allowed; allowed: %s", start,
                 COMMON_START_TIMES);
        return nrm_fmu_model_error(f, what);
    }
    if (stop_defined && !(stop >= start)) {
        nrm_fmu_fail(f, "%s: stopTime = %s s is before startTime = %s s; allowed: stopTime >= "
                     "startTime (or stopTimeDefined = false)", what, nrm_repr(stop, a),
                     nrm_repr(start, b));
        return NRM_FMI_ERROR;
    }
    nrm_set_start(f->m, start);
    return NRM_FMI_OK;
}

int nrm_fmu_step(nrm_fmu *f, const char *what, double t, double h) {
    const char *p = f->api->prefix;
    if (f->terminated) {
        nrm_fmu_fail(f, "%s: the FMU was terminated (%sTerminate); call %sReset to run again",
                     what, p, p);
        return NRM_FMI_ERROR;
    }
    if (!f->m->initialized) {
        nrm_fmu_fail(f, "%s: the FMU is not initialized (%sExitInitializationMode failed or "
                     "was not called)", what, p);
        return NRM_FMI_ERROR;
    }
    if (nrm_step(f->m, t, h) != NRM_OK) return nrm_fmu_model_error(f, what);
    return NRM_FMI_OK;
}

/* --- FMU states -------------------------------------------------------- */

static nrm_saved *find_state(nrm_fmu *f, const void *state, nrm_saved ***link) {
    nrm_saved **q;
    for (q = &f->states; *q; q = &(*q)->next)
        if ((const void *)*q == state) {
            if (link) *link = q;
            return *q;
        }
    return NULL;
}

/* Keep `st` in *state: in the state it points to, or a new one; an
   unknown non-NULL *state is refused unless `lenient`. */
static int store_state(nrm_fmu *f, const char *what, void **state, nrm_state *st,
                       int lenient) {
    nrm_saved *s = *state ? find_state(f, *state, NULL) : NULL;
    if (*state && !s && !lenient) {
        nrm_state_free(st);
        nrm_fmu_refuse(f, "%s: *%s is not an FMU state of this instance (set it to NULL for "
                       "a new one)", what, f->api->state_word);
        return NRM_FMI_ERROR;
    }
    if (!s) {
        s = (nrm_saved *)calloc(1, sizeof(nrm_saved));
        if (!s) {
            nrm_state_free(st);
            nrm_fmu_fail(f, "%s: out of memory", what);
            return NRM_FMI_ERROR;
        }
        s->next = f->states;
        f->states = s;
    }
    nrm_state_free(s->state);
    s->state = st;
    *state = s;
    return NRM_FMI_OK;
}

static nrm_saved *known_state(nrm_fmu *f, const char *what, const void *state) {
    nrm_saved *s = state ? find_state(f, state, NULL) : NULL;
    if (!s) nrm_fmu_refuse(f, "%s: not an FMU state of this instance (the instance is "
                           "unchanged)", what);
    return s;
}

int nrm_fmu_get_state(nrm_fmu *f, const char *what, void **state) {
    nrm_state *st;
    if (!state) {
        nrm_fmu_refuse(f, "%s: %s is NULL", what, f->api->state_word);
        return NRM_FMI_ERROR;
    }
    st = nrm_state_save(f->m, f->terminated);
    if (!st) {
        nrm_fmu_fail(f, "%s: out of memory", what);
        return NRM_FMI_ERROR;
    }
    return store_state(f, what, state, st, 0);
}

int nrm_fmu_set_state(nrm_fmu *f, const char *what, void *state) {
    nrm_saved *s;
    int terminated = 0;
    if (!(s = known_state(f, what, state))) return NRM_FMI_ERROR;
    if (nrm_state_restore(f->m, s->state, &terminated) != NRM_OK) {
        nrm_fmu_refuse(f, "%s: the state is refused, the instance is unchanged: %s", what,
                       f->m->msg);
        return NRM_FMI_ERROR;
    }
    f->terminated = terminated;
    return NRM_FMI_OK;
}

int nrm_fmu_free_state(nrm_fmu *f, const char *what, void **state) {
    nrm_saved *s, **link = NULL;
    if (!state || !*state) return NRM_FMI_OK;
    s = find_state(f, *state, &link);
    if (!s) {
        nrm_fmu_refuse(f, "%s: not an FMU state of this instance", what);
        return NRM_FMI_ERROR;
    }
    *link = s->next;
    *state = NULL;
    nrm_state_free(s->state);
    free(s);
    return NRM_FMI_OK;
}

int nrm_fmu_state_size(nrm_fmu *f, const char *what, void *state, size_t *size) {
    nrm_saved *s;
    if (!(s = known_state(f, what, state))) return NRM_FMI_ERROR;
    if (!size) {
        nrm_fmu_refuse(f, "%s: size is NULL", what);
        return NRM_FMI_ERROR;
    }
    *size = nrm_state_size(s->state);
    return NRM_FMI_OK;
}

int nrm_fmu_serialize(nrm_fmu *f, const char *what, void *state, unsigned char *bytes,
                      size_t size) {
    nrm_saved *s;
    size_t n;
    if (!(s = known_state(f, what, state))) return NRM_FMI_ERROR;
    n = nrm_state_size(s->state);
    if (n > size || !bytes) {
        nrm_fmu_refuse(f, "%s: the state needs %llu bytes, the buffer has %llu (ask "
                       "%sSerialized%sSize); nothing written, the instance is unchanged",
                       what, (unsigned long long)n, (unsigned long long)(bytes ? size : 0),
                       f->api->prefix, f->api->state_word);
        return NRM_FMI_ERROR;
    }
    nrm_state_encode(s->state, bytes);
    return NRM_FMI_OK;
}

int nrm_fmu_deserialize(nrm_fmu *f, const char *what, const unsigned char *bytes,
                        size_t size, void **state) {
    nrm_state *st;
    if (!state || (size > 0 && !bytes)) {
        nrm_fmu_refuse(f, "%s: NULL argument", what);
        return NRM_FMI_ERROR;
    }
    st = nrm_state_decode(f->m, bytes, size);
    if (!st) {
        nrm_fmu_refuse(f, "%s: %s", what, f->m->msg);
        return NRM_FMI_ERROR;
    }
    return store_state(f, what, state, st, 1);
}
