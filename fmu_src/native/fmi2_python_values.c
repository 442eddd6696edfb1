/* fmi2_python_values.c -- the FMI 2.0 values and FMU states of the Python
 * FMUs' bridge: each call passes the host's arrays to the slave's methods
 * (get_real ..., _get_fmu_state, _fmu_state_to_bytes ...) and checks what
 * comes back. The instance, the call layer and the rules are those of
 * fmi2_python_bridge.c and bridge_slave.c. */
#define _GNU_SOURCE /* no scanf/strtol used (glibc 2.38 versions them anew
                        under _GNU_SOURCE) */

#include <math.h> /* NAN only: no libm function is called */
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bridge_slave.h"
#include "fmi2_common.h"

/* --- values ------------------------------------------------------------------ */

enum { REAL, INTEGER, BOOLEAN, STRING };
static const char *const kind_name[] = {"Real", "Integer", "Boolean", "String"};
static const char *const getter[] = {"get_real", "get_integer", "get_boolean", "get_string"};
static const char *const setter[] = {"set_real", "set_integer", "set_boolean", "set_string"};

static PyObject *vr_list(const fmi2ValueReference vr[], size_t nvr) {
    size_t i;
    PyObject *list = py.ListNew((Py_ssize_t)nvr);
    if (!list) return NULL;
    for (i = 0; i < nvr; i++) {
        PyObject *v = py.LongFromUnsignedLong((unsigned long)vr[i]);
        if (!v) { py.DecRef(list); return NULL; }
        py.ListSetItem(list, (Py_ssize_t)i, v);
    }
    return list;
}

/* What a failed get leaves in the caller's array: NaN, 0, false, "". */
static void fill_failed(int kind, void *values, size_t nvr) {
    size_t i;
    if (!values) return;
    for (i = 0; i < nvr; i++) {
        switch (kind) {
        case REAL: ((fmi2Real *)values)[i] = (fmi2Real)NAN; break;
        case INTEGER: ((fmi2Integer *)values)[i] = 0; break;
        case BOOLEAN: ((fmi2Boolean *)values)[i] = fmi2False; break;
        default: ((fmi2String *)values)[i] = ""; break; /* static: always valid */
        }
    }
}

static fmi2Status get_values(fmi2Component c, int kind, const fmi2ValueReference vr[],
                             size_t nvr, void *values) {
    char function[32];
    PyObject *a[1], *r;
    char **strings = NULL;
    size_t i;
    int failed = 0;
    BRIDGE(c);
    snprintf(function, sizeof function, "fmi2Get%s", kind_name[kind]);
    if (nvr == 0) { b->status = fmi2OK; return fmi2OK; }
    if (!vr || !values) {
        b->status = fmi2OK;
        fill_failed(kind, values, nvr);
        bridge_emitf(b, fmi2Error, "%s: NULL array for %zu values", function, nvr);
        return fmi2Error;
    }
    if (!bridge_enter(b, function)) {
        fill_failed(kind, values, nvr);
        return fmi2Error;
    }
    a[0] = vr_list(vr, nvr);
    r = bridge_call_method(b->slave, getter[kind], 1, a);
    if (!r) {
        fill_failed(kind, values, nvr);
        bridge_report_exception(b, function);
        return bridge_leave(b);
    }
    if (!py.SequenceCheck(r) || py.SequenceSize(r) != (Py_ssize_t)nvr) {
        char type[64];
        Py_ssize_t n = py.SequenceCheck(r) ? py.SequenceSize(r) : -1;
        py.ErrClear();
        bridge_type_name(r, type, sizeof type);
        if (n >= 0)
            bridge_emitf(b, fmi2Error, "%s: %s returned %zd values for %zu value references",
                         function, getter[kind], n, nvr);
        else
            bridge_emitf(b, fmi2Error, "%s: %s returned a %s, not a list of %zu values",
                         function, getter[kind], type, nvr);
        py.DecRef(r);
        fill_failed(kind, values, nvr);
        return bridge_leave(b);
    }
    if (kind == STRING) {
        strings = (char **)calloc(nvr, sizeof(char *));
        if (!strings) {
            bridge_out_of_memory(b, function);
            py.DecRef(r);
            fill_failed(kind, values, nvr);
            return bridge_leave(b);
        }
    }
    for (i = 0; i < nvr; i++) {
        PyObject *item = py.SequenceGetItem(r, (Py_ssize_t)i);
        int bad = item == NULL;
        if (!bad && kind == REAL) {
            double x = py.FloatAsDouble(item);
            bad = x == -1.0 && py.ErrOccurred();
            if (!bad) ((fmi2Real *)values)[i] = x;
        } else if (!bad && (kind == INTEGER || kind == BOOLEAN)) {
            long x = py.LongAsLong(item);
            bad = x == -1 && py.ErrOccurred();
            if (!bad && kind == INTEGER && (x < -2147483647L - 1 || x > 2147483647L)) {
                bridge_emitf(b, fmi2Error, "%s: value %ld for valueReference %u does not fit "
                             "an fmi2Integer", function, x, (unsigned)vr[i]);
                bridge_decref(item);
                failed = 1;
                break;
            }
            if (!bad && kind == INTEGER) ((fmi2Integer *)values)[i] = (fmi2Integer)x;
            if (!bad && kind == BOOLEAN) ((fmi2Boolean *)values)[i] = x ? fmi2True : fmi2False;
        } else if (!bad) {
            Py_ssize_t len;
            const char *u = py.UnicodeAsUTF8AndSize(item, &len);
            bad = u == NULL;
            if (!bad) {
                strings[i] = (char *)malloc((size_t)len + 1);
                if (!strings[i]) {
                    bridge_out_of_memory(b, function);
                    bridge_decref(item);
                    failed = 1;
                    break;
                }
                memcpy(strings[i], u, (size_t)len + 1);
            }
        }
        if (bad) {
            char type[64];
            py.ErrClear();
            bridge_type_name(item, type, sizeof type);
            bridge_emitf(b, fmi2Error, "%s: %s returned a %s for valueReference %u, not a%s %s",
                         function, getter[kind], type, (unsigned)vr[i],
                         kind == INTEGER ? "n" : "", kind_name[kind]);
            bridge_decref(item);
            failed = 1;
            break;
        }
        py.DecRef(item);
    }
    py.DecRef(r);
    if (kind == STRING) {
        if (!failed) {
            bridge_free_strings(b);
            b->strings = strings;
            b->n_strings = nvr;
            for (i = 0; i < nvr; i++) ((fmi2String *)values)[i] = strings[i];
        } else {
            size_t j;
            for (j = 0; j < nvr; j++) free(strings[j]);
            free(strings);
        }
    }
    if (failed) fill_failed(kind, values, nvr);
    return bridge_leave(b);
}

static fmi2Status set_values(fmi2Component c, int kind, const fmi2ValueReference vr[],
                             size_t nvr, const void *values) {
    char function[32];
    PyObject *a[2], *list;
    size_t i;
    BRIDGE(c);
    snprintf(function, sizeof function, "fmi2Set%s", kind_name[kind]);
    if (nvr == 0) { b->status = fmi2OK; return fmi2OK; }
    if (!vr || !values) {
        b->status = fmi2OK;
        bridge_emitf(b, fmi2Error, "%s: NULL array for %zu values", function, nvr);
        return fmi2Error;
    }
    if (kind == STRING)
        for (i = 0; i < nvr; i++)
            if (!((const fmi2String *)values)[i]) {
                b->status = fmi2OK;
                bridge_emitf(b, fmi2Error, "%s: NULL string for valueReference %u", function,
                             (unsigned)vr[i]);
                return fmi2Error;
            }
    ENTER(function);
    list = py.ListNew((Py_ssize_t)nvr);
    for (i = 0; list && i < nvr; i++) {
        PyObject *v;
        switch (kind) {
        case REAL: v = py.FloatFromDouble(((const fmi2Real *)values)[i]); break;
        case INTEGER: v = py.LongFromLong(((const fmi2Integer *)values)[i]); break;
        case BOOLEAN: v = py.BoolFromLong(((const fmi2Boolean *)values)[i] != fmi2False); break;
        default: v = py.UnicodeFromString(((const fmi2String *)values)[i]); break;
        }
        if (!v) { py.DecRef(list); list = NULL; break; }
        py.ListSetItem(list, (Py_ssize_t)i, v);
    }
    a[0] = vr_list(vr, nvr);
    a[1] = list;
    return bridge_simple_call(b, function, setter[kind], 2, a);
}

NRM_FMI2_TYPED_VALUES(get_values, set_values)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    return get_values(c, STRING, vr, nvr, (void *)value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    return set_values(c, STRING, vr, nvr, (const void *)value);
}

/* --- FMU state ------------------------------------------------------------------ */

static State *find_state(Bridge *b, fmi2FMUstate state, State ***link) {
    State **p;
    for (p = &b->states; *p; p = &(*p)->next)
        if ((void *)*p == (void *)state) {
            if (link) *link = p;
            return *p;
        }
    return NULL;
}

/* Store `object` (a new reference, stolen) in *state: into the state it
   already points to, or a new one. Unknown non-NULL *state: fmi2Error,
   unless `lenient` (then a new state). */
static void store_state(Bridge *b, const char *function, fmi2FMUstate *state,
                        PyObject *object, int lenient) {
    State *s = *state ? find_state(b, *state, NULL) : NULL;
    if (*state && !s && !lenient) {
        bridge_host_error(b, "%s: *FMUstate is not an FMU state of this instance "
                          "(set it to NULL for a new one)", function);
        py.DecRef(object);
        return;
    }
    if (!s) {
        s = (State *)calloc(1, sizeof(State));
        if (!s) {
            bridge_out_of_memory(b, function);
            py.DecRef(object);
            return;
        }
        s->next = b->states;
        b->states = s;
    }
    bridge_decref(s->object);
    bridge_decref(s->bytes);
    s->object = object;
    s->bytes = NULL;
    *state = (fmi2FMUstate)s;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    PyObject *r;
    BRIDGE(c);
    if (!state) {
        b->status = fmi2OK;
        bridge_host_error(b, "fmi2GetFMUstate: FMUstate is NULL");
        return fmi2Error;
    }
    ENTER("fmi2GetFMUstate");
    r = bridge_call_method(b->slave, "_get_fmu_state", 0, NULL);
    if (!r) bridge_report_exception(b, "fmi2GetFMUstate");
    else store_state(b, "fmi2GetFMUstate", state, r, 0);
    return bridge_leave(b);
}

static State *known_state(Bridge *b, const char *function, fmi2FMUstate state) {
    State *s = state ? find_state(b, state, NULL) : NULL;
    if (!s) bridge_host_error(b, "%s: not an FMU state of this instance (the instance is "
                              "unchanged)", function);
    return s;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    State *s;
    PyObject *a[1];
    BRIDGE(c);
    b->status = fmi2OK;
    if (!(s = known_state(b, "fmi2SetFMUstate", state))) return fmi2Error;
    ENTER("fmi2SetFMUstate");
    py.IncRef(s->object);
    a[0] = s->object;
    return bridge_simple_call(b, "fmi2SetFMUstate", "_set_fmu_state", 1, a);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    State *s, **link = NULL;
    BRIDGE(c);
    b->status = fmi2OK;
    if (!state || !*state) return fmi2OK; /* nothing to free */
    s = find_state(b, *state, &link);
    if (!s) {
        bridge_host_error(b, "fmi2FreeFMUstate: not an FMU state of this instance");
        return fmi2Error;
    }
    *link = s->next;
    *state = NULL;
    if (py.IsInitialized()) {
        PyGILState_STATE gil = py.GILStateEnsure();
        bridge_decref(s->object);
        bridge_decref(s->bytes);
        py.GILStateRelease(gil);
    }
    free(s);
    return fmi2OK;
}

/* s->bytes := _fmu_state_to_bytes(s->object); 0 with a message on failure. */
static int state_bytes(Bridge *b, const char *function, State *s, int refresh) {
    PyObject *a[1], *r;
    char *data;
    Py_ssize_t n;
    if (s->bytes && !refresh) return 1;
    py.IncRef(s->object);
    a[0] = s->object;
    r = bridge_call_method(b->slave, "_fmu_state_to_bytes", 1, a);
    if (!r) { bridge_report_exception(b, function); return 0; }
    if (py.BytesAsStringAndSize(r, &data, &n) != 0) {
        char type[64];
        py.ErrClear();
        bridge_type_name(r, type, sizeof type);
        bridge_emitf(b, fmi2Error, "%s: _fmu_state_to_bytes returned a %s, not bytes",
                     function, type);
        py.DecRef(r);
        return 0;
    }
    bridge_decref(s->bytes);
    s->bytes = r;
    return 1;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    State *s;
    char *data;
    Py_ssize_t n;
    BRIDGE(c);
    b->status = fmi2OK;
    if (!(s = known_state(b, "fmi2SerializedFMUstateSize", state))) return fmi2Error;
    if (!size) {
        bridge_host_error(b, "fmi2SerializedFMUstateSize: size is NULL");
        return fmi2Error;
    }
    ENTER("fmi2SerializedFMUstateSize");
    if (state_bytes(b, "fmi2SerializedFMUstateSize", s, 1) &&
        py.BytesAsStringAndSize(s->bytes, &data, &n) == 0)
        *size = (size_t)n;
    return bridge_leave(b);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    State *s;
    char *data;
    Py_ssize_t n;
    BRIDGE(c);
    b->status = fmi2OK;
    if (!(s = known_state(b, "fmi2SerializeFMUstate", state))) return fmi2Error;
    ENTER("fmi2SerializeFMUstate");
    if (state_bytes(b, "fmi2SerializeFMUstate", s, 0) &&
        py.BytesAsStringAndSize(s->bytes, &data, &n) == 0) {
        if ((size_t)n > size || (n > 0 && !bytes)) {
            /* The host's mistake, not the run's: an error, the instance
               stays valid (bridge_emit, not bridge_emitf). */
            char message[200];
            snprintf(message, sizeof message, "fmi2SerializeFMUstate: the state needs "
                     "%zd bytes, the buffer has %zu (ask fmi2SerializedFMUstateSize); "
                     "nothing written, the instance is unchanged", n,
                     bytes ? size : (size_t)0);
            bridge_emit(b, fmi2Error, NULL, message);
        }
        else if (n > 0)
            memcpy(bytes, data, (size_t)n);
    }
    return bridge_leave(b);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *state) {
    PyObject *a[1], *r;
    BRIDGE(c);
    b->status = fmi2OK;
    if (!state || (size > 0 && !serializedState)) {
        bridge_host_error(b, "fmi2DeSerializeFMUstate: NULL argument");
        return fmi2Error;
    }
    if (size > ((size_t)-1 >> 1)) {
        /* (Py_ssize_t)size would be negative */
        bridge_host_error(b, "fmi2DeSerializeFMUstate: size = %zu bytes is more than any "
                          "buffer can hold; the instance is unchanged", size);
        return fmi2Error;
    }
    ENTER("fmi2DeSerializeFMUstate");
    a[0] = py.BytesFromStringAndSize(size ? serializedState : "", (Py_ssize_t)size);
    r = a[0] ? bridge_call_method(b->slave, "_fmu_state_from_bytes", 1, a) : NULL;
    if (!r) {
        /* Refusing bytes never ends the run, even if the bridge's own
           handling fails (out of memory): a message, no invalidation. */
        char text[2000];
        bridge_exception_text(text, sizeof text);
        bridge_drain_log(b);
        bridge_host_error(b, "fmi2DeSerializeFMUstate: %s; the instance is unchanged", text);
    } else if (r == py.None) {
        /* The slave refused the bytes (its message says why): no state,
           *state untouched, the instance as it was. */
        py.DecRef(r);
        bridge_drain_log(b);
        if (b->status < fmi2Error)
            bridge_emit(b, fmi2Error, NULL, "fmi2DeSerializeFMUstate: the bytes are not a "
                        "state of this FMU");
    } else {
        store_state(b, "fmi2DeSerializeFMUstate", state, r, 1);
    }
    return bridge_leave(b);
}
