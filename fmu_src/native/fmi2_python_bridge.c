/*
 * fmi2_python_bridge.c - a generic FMI 2.0 co-simulation binary that embeds
 * CPython and drives a pythonfmu-style slave class (Linux).
 *
 * The FMU's Python code lives in its resources folder; resources/slavemodule.txt
 * names the module, whose attribute `slave_class` names the class (else its
 * one Fmi2Slave subclass is used). This file knows nothing about any
 * particular model. See README.md beside it for the design, the slave
 * protocol and how libpython is found.
 *
 * Built without Python.h and without linking libpython: the few C-API
 * functions used are all part of CPython's stable ABI, declared in
 * bridge_libpython.h as function pointers on an opaque PyObject and resolved
 * at run time with dlsym (bridge_libpython.c, which also finds libpython),
 * so one binary serves CPython 3.10 and newer.
 *
 * Build (see nrm/fmi/build.py):
 *   cc -shared -fPIC -O2 -std=c99 -fvisibility=hidden -D_FORTIFY_SOURCE=2
 *      -I<FMI 2.0 headers> [-DBRIDGE_MULTIARCH='"x86_64-linux-gnu"']
 *      fmi2_python_bridge.c bridge_slave.c bridge_libpython.c fmi2_common.c
 *      nrm_registry.c -o <modelIdentifier>.so
 *      -Wl,--no-as-needed -l:libdl.so.2     (or -ldl with a shared libdl)
 *
 * Rules kept throughout, so that the library can be dlclose'd at any time and
 * the process exits cleanly: no static constructors or destructors, no atexit
 * handlers, no threads, no thread-local storage, never Py_Finalize, never
 * dlclose of libpython, no Python object that points into this library.
 */
#define _GNU_SOURCE /* RTLD_DEFAULT, dladdr; no scanf/strtol used (glibc 2.38
                        versions them anew under _GNU_SOURCE) */

#include <dlfcn.h>
#include <errno.h>
#include <math.h> /* NAN only: no libm function is called */
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"
#include "bridge_slave.h"
#include "fmi2_common.h"

/* --- entering and leaving a call -------------------------------------------- */

#define BRIDGE(c) Bridge *b = live_bridge(c); if (!b) return fmi2Error
#define ENTER(function) if (!enter(b, function)) return fmi2Error

static int enter(Bridge *b, const char *function) {
    b->status = fmi2OK;
    if (!b->slave || !py.IsInitialized()) {
        emitf(b, fmi2Error, "%s: the Python interpreter is no longer running", function);
        return 0;
    }
    b->gil = py.GILStateEnsure();
    b->holding = 1;
    return 1;
}

/* Drain the slave's log, release the GIL, then call the host's logger. */
static fmi2Status leave(Bridge *b) {
    int status;
    drain_log(b);
    b->holding = 0;
    py.GILStateRelease(b->gil);
    /* The logger may call into this instance, which starts a status of its
       own: this call returns the one it set. */
    status = b->status;
    flush_messages(b);
    return (fmi2Status)status;
}

/* A method whose result only matters as "no exception". */
static fmi2Status simple_call(Bridge *b, const char *function, const char *method,
                              int n, PyObject *items[]) {
    PyObject *r;
    r = call_method(b->slave, method, n, items);
    if (!r) report_exception(b, function);
    decref(r);
    return leave(b);
}

/* ------------------------------------------------------------------------ */
/* FMI 2.0 functions                                                        */
/* ------------------------------------------------------------------------ */

static void free_strings(Bridge *b) {
    size_t i;
    for (i = 0; i < b->n_strings; i++) free(b->strings[i]);
    free(b->strings);
    b->strings = NULL;
    b->n_strings = 0;
}

static void free_categories(Bridge *b) {
    nrm_free_strings(b->categories, b->n_categories);
    b->categories = NULL;
    b->n_categories = 0;
}

/* Frees the C side; Python references must already be dropped. */
static void free_bridge(Bridge *b) {
    State *s = b->states;
    while (s) {
        State *next = s->next;
        free(s);
        s = next;
    }
    flush_messages(b); /* none are left, unless a path forgot to */
    free_strings(b);
    free_categories(b);
    free(b->name);
    free(b);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType,
                              fmi2String fmuGUID, fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    char why[2400];
    char *resources;
    int oom;
    PyGILState_STATE gil;
    Bridge *b = (Bridge *)calloc(1, sizeof(Bridge));
    if (!b) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment,
                              instanceName ? instanceName : "", fmi2Error,
                              "logStatusError", "%s", "fmi2Instantiate: out of memory");
        return NULL;
    }
    if (functions) {
        b->logger = functions->logger;
        b->environment = functions->componentEnvironment;
    }
    b->name = nrm_dup_string(instanceName ? instanceName : "");
    if (!b->name) {
        b->name = (char *)"";
        out_of_memory(b, "fmi2Instantiate");
        free(b);
        return NULL;
    }
    b->logging_on = loggingOn != fmi2False;
    if (fmuType != fmi2CoSimulation) {
        emitf(b, fmi2Error, "fmi2Instantiate: this FMU supports co-simulation only");
        free_bridge(b);
        return NULL;
    }
    resources = resource_folder(fmuResourceLocation, &oom);
    if (!resources) {
        if (oom) out_of_memory(b, "fmi2Instantiate");
        else emitf(b, fmi2Error, "fmi2Instantiate: fmuResourceLocation \"%s\" is not a "
                   "local file URI or path", fmuResourceLocation ? fmuResourceLocation : "");
        free_bridge(b);
        return NULL;
    }
    if (!check_location(fmuResourceLocation, resources, fmuGUID, why, sizeof why) ||
        !load_python(resources, why, sizeof why)) {
        emitf(b, fmi2Error, "fmi2Instantiate: %s", why);
        free(resources);
        free_bridge(b);
        return NULL;
    }
    gil = py.GILStateEnsure();
    b->holding = 1;
    b->slave = create_slave(b, resources, fmuGUID, visible, loggingOn);
    if (b->slave) {
        drain_log(b);
        if (b->status >= fmi2Error) { /* the constructor logged an error */
            py.DecRef(b->slave);
            b->slave = NULL;
        }
    }
    b->holding = 0;
    py.GILStateRelease(gil);
    flush_messages(b);
    free(resources);
    if (b->slave) {
        b->magic = BRIDGE_MAGIC;
        if (!nrm_registry_add(b)) {
            gil = py.GILStateEnsure();
            py.DecRef(b->slave);
            py.GILStateRelease(gil);
            b->slave = NULL;
            out_of_memory(b, "fmi2Instantiate");
        }
    }
    if (!b->slave) {
        free_bridge(b);
        return NULL;
    }
    return b;
}

void fmi2FreeInstance(fmi2Component c) {
    Bridge *b = live_bridge(c);
    State *s;
    if (!b || !nrm_registry_remove(b)) return; /* not a live instance */
    if (b->slave && py.IsInitialized()) {
        PyGILState_STATE gil = py.GILStateEnsure();
        for (s = b->states; s; s = s->next) {
            decref(s->object);
            decref(s->bytes);
        }
        py.DecRef(b->slave);
        py.GILStateRelease(gil);
    } /* else the interpreter is gone, and the objects with it */
    free_bridge(b);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn,
                               size_t nCategories, const fmi2String categories[]) {
    char **copy = NULL;
    BRIDGE(c);
    b->status = fmi2OK;
    if (nCategories > 0 && !categories) {
        emitf(b, fmi2Error, "fmi2SetDebugLogging: %zu categories but no array", nCategories);
        return fmi2Error;
    }
    if (!nrm_copy_strings(categories, nCategories, &copy)) {
        out_of_memory(b, "fmi2SetDebugLogging");
        return fmi2Error;
    }
    free_categories(b);
    b->categories = copy;
    b->n_categories = nCategories;
    b->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    PyObject *a[3];
    BRIDGE(c);
    ENTER("fmi2SetupExperiment");
    a[0] = py.FloatFromDouble(startTime);
    a[1] = stopTimeDefined ? py.FloatFromDouble(stopTime) : none();
    a[2] = toleranceDefined ? py.FloatFromDouble(tolerance) : none();
    return simple_call(b, "fmi2SetupExperiment", "setup_experiment", 3, a);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BRIDGE(c);
    ENTER("fmi2EnterInitializationMode");
    return simple_call(b, "fmi2EnterInitializationMode", "enter_initialization_mode", 0, NULL);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BRIDGE(c);
    ENTER("fmi2ExitInitializationMode");
    return simple_call(b, "fmi2ExitInitializationMode", "exit_initialization_mode", 0, NULL);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BRIDGE(c);
    /* A host that cleans up at its own interpreter's exit (CPython reports
       itself as no longer initialized while it still runs that code) has
       nothing left to terminate: not an error. */
    if (!b->slave || !py.IsInitialized()) return fmi2OK;
    ENTER("fmi2Terminate");
    return simple_call(b, "fmi2Terminate", "terminate", 0, NULL);
}

fmi2Status fmi2Reset(fmi2Component c) {
    BRIDGE(c);
    ENTER("fmi2Reset");
    return simple_call(b, "fmi2Reset", "reset", 0, NULL);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    PyObject *a[3], *r;
    BRIDGE(c);
    ENTER("fmi2DoStep");
    a[0] = py.FloatFromDouble(currentCommunicationPoint);
    a[1] = py.FloatFromDouble(communicationStepSize);
    a[2] = py.BoolFromLong(noSetFMUStatePriorToCurrentPoint != fmi2False);
    r = call_method(b->slave, "do_step", 3, a);
    if (!r) {
        report_exception(b, "fmi2DoStep");
    } else {
        int done = py.IsTrue(r);
        if (done < 0) report_exception(b, "fmi2DoStep");
        else if (!done && b->status < fmi2Discard) b->status = fmi2Discard;
        py.DecRef(r);
    }
    return leave(b);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BRIDGE(c);
    b->status = fmi2OK;
    emitf(b, fmi2Error, "fmi2CancelStep: asynchronous stepping not supported");
    return fmi2Error;
}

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
        emitf(b, fmi2Error, "%s: NULL array for %zu values", function, nvr);
        return fmi2Error;
    }
    if (!enter(b, function)) {
        fill_failed(kind, values, nvr);
        return fmi2Error;
    }
    a[0] = vr_list(vr, nvr);
    r = call_method(b->slave, getter[kind], 1, a);
    if (!r) {
        fill_failed(kind, values, nvr);
        report_exception(b, function);
        return leave(b);
    }
    if (!py.SequenceCheck(r) || py.SequenceSize(r) != (Py_ssize_t)nvr) {
        char type[64];
        Py_ssize_t n = py.SequenceCheck(r) ? py.SequenceSize(r) : -1;
        py.ErrClear();
        type_name(r, type, sizeof type);
        if (n >= 0)
            emitf(b, fmi2Error, "%s: %s returned %zd values for %zu value references",
                  function, getter[kind], n, nvr);
        else
            emitf(b, fmi2Error, "%s: %s returned a %s, not a list of %zu values",
                  function, getter[kind], type, nvr);
        py.DecRef(r);
        fill_failed(kind, values, nvr);
        return leave(b);
    }
    if (kind == STRING) {
        strings = (char **)calloc(nvr, sizeof(char *));
        if (!strings) {
            out_of_memory(b, function);
            py.DecRef(r);
            fill_failed(kind, values, nvr);
            return leave(b);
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
                emitf(b, fmi2Error, "%s: value %ld for valueReference %u does not fit "
                      "an fmi2Integer", function, x, (unsigned)vr[i]);
                decref(item);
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
                    out_of_memory(b, function);
                    decref(item);
                    failed = 1;
                    break;
                }
                memcpy(strings[i], u, (size_t)len + 1);
            }
        }
        if (bad) {
            char type[64];
            py.ErrClear();
            type_name(item, type, sizeof type);
            emitf(b, fmi2Error, "%s: %s returned a %s for valueReference %u, not a%s %s",
                  function, getter[kind], type, (unsigned)vr[i],
                  kind == INTEGER ? "n" : "", kind_name[kind]);
            decref(item);
            failed = 1;
            break;
        }
        py.DecRef(item);
    }
    py.DecRef(r);
    if (kind == STRING) {
        if (!failed) {
            free_strings(b);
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
    return leave(b);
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
        emitf(b, fmi2Error, "%s: NULL array for %zu values", function, nvr);
        return fmi2Error;
    }
    if (kind == STRING)
        for (i = 0; i < nvr; i++)
            if (!((const fmi2String *)values)[i]) {
                b->status = fmi2OK;
                emitf(b, fmi2Error, "%s: NULL string for valueReference %u", function,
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
    return simple_call(b, function, setter[kind], 2, a);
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
        host_error(b, "%s: *FMUstate is not an FMU state of this instance "
                   "(set it to NULL for a new one)", function);
        py.DecRef(object);
        return;
    }
    if (!s) {
        s = (State *)calloc(1, sizeof(State));
        if (!s) {
            out_of_memory(b, function);
            py.DecRef(object);
            return;
        }
        s->next = b->states;
        b->states = s;
    }
    decref(s->object);
    decref(s->bytes);
    s->object = object;
    s->bytes = NULL;
    *state = (fmi2FMUstate)s;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    PyObject *r;
    BRIDGE(c);
    if (!state) {
        b->status = fmi2OK;
        host_error(b, "fmi2GetFMUstate: FMUstate is NULL");
        return fmi2Error;
    }
    ENTER("fmi2GetFMUstate");
    r = call_method(b->slave, "_get_fmu_state", 0, NULL);
    if (!r) report_exception(b, "fmi2GetFMUstate");
    else store_state(b, "fmi2GetFMUstate", state, r, 0);
    return leave(b);
}

static State *known_state(Bridge *b, const char *function, fmi2FMUstate state) {
    State *s = state ? find_state(b, state, NULL) : NULL;
    if (!s) host_error(b, "%s: not an FMU state of this instance (the instance is "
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
    return simple_call(b, "fmi2SetFMUstate", "_set_fmu_state", 1, a);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    State *s, **link = NULL;
    BRIDGE(c);
    b->status = fmi2OK;
    if (!state || !*state) return fmi2OK; /* nothing to free */
    s = find_state(b, *state, &link);
    if (!s) {
        host_error(b, "fmi2FreeFMUstate: not an FMU state of this instance");
        return fmi2Error;
    }
    *link = s->next;
    *state = NULL;
    if (py.IsInitialized()) {
        PyGILState_STATE gil = py.GILStateEnsure();
        decref(s->object);
        decref(s->bytes);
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
    r = call_method(b->slave, "_fmu_state_to_bytes", 1, a);
    if (!r) { report_exception(b, function); return 0; }
    if (py.BytesAsStringAndSize(r, &data, &n) != 0) {
        char type[64];
        py.ErrClear();
        type_name(r, type, sizeof type);
        emitf(b, fmi2Error, "%s: _fmu_state_to_bytes returned a %s, not bytes",
              function, type);
        py.DecRef(r);
        return 0;
    }
    decref(s->bytes);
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
        host_error(b, "fmi2SerializedFMUstateSize: size is NULL");
        return fmi2Error;
    }
    ENTER("fmi2SerializedFMUstateSize");
    if (state_bytes(b, "fmi2SerializedFMUstateSize", s, 1) &&
        py.BytesAsStringAndSize(s->bytes, &data, &n) == 0)
        *size = (size_t)n;
    return leave(b);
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
               stays valid (emit, not emitf). */
            char message[200];
            snprintf(message, sizeof message, "fmi2SerializeFMUstate: the state needs "
                     "%zd bytes, the buffer has %zu (ask fmi2SerializedFMUstateSize); "
                     "nothing written, the instance is unchanged", n,
                     bytes ? size : (size_t)0);
            emit(b, fmi2Error, NULL, message);
        }
        else if (n > 0)
            memcpy(bytes, data, (size_t)n);
    }
    return leave(b);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *state) {
    PyObject *a[1], *r;
    BRIDGE(c);
    b->status = fmi2OK;
    if (!state || (size > 0 && !serializedState)) {
        host_error(b, "fmi2DeSerializeFMUstate: NULL argument");
        return fmi2Error;
    }
    if (size > ((size_t)-1 >> 1)) {
        /* (Py_ssize_t)size would be negative */
        host_error(b, "fmi2DeSerializeFMUstate: size = %zu bytes is more than any "
                   "buffer can hold; the instance is unchanged", size);
        return fmi2Error;
    }
    ENTER("fmi2DeSerializeFMUstate");
    a[0] = py.BytesFromStringAndSize(size ? serializedState : "", (Py_ssize_t)size);
    r = a[0] ? call_method(b->slave, "_fmu_state_from_bytes", 1, a) : NULL;
    if (!r) {
        /* Refusing bytes never ends the run, even if the bridge's own
           handling fails (out of memory): a message, no invalidation. */
        char text[2000];
        exception_text(text, sizeof text);
        drain_log(b);
        host_error(b, "fmi2DeSerializeFMUstate: %s; the instance is unchanged", text);
    } else if (r == py.None) {
        /* The slave refused the bytes (its message says why): no state,
           *state untouched, the instance as it was. */
        py.DecRef(r);
        drain_log(b);
        if (b->status < fmi2Error)
            emit(b, fmi2Error, NULL, "fmi2DeSerializeFMUstate: the bytes are not a "
                 "state of this FMU");
    } else {
        store_state(b, "fmi2DeSerializeFMUstate", state, r, 1);
    }
    return leave(b);
}

/* --- not supported (the functions: fmi2_common.c) ------------------------------ */

fmi2Status nrm_fmi2_not_supported(fmi2Component c, const char *function) {
    BRIDGE(c);
    b->status = fmi2OK;
    emitf(b, fmi2Error, "%s: not supported by this FMU", function);
    return fmi2Error;
}
