/* bridge_slave.c -- the Python call layer of the Python FMUs' bridge
 * (bridge_slave.h): messages to the host's logger (held while a call holds
 * the GIL), the Python helpers, the slave's log and its invalidation, and
 * entering and leaving a call.
 * The rules of fmi2_python_bridge.c hold here too. */
#define _GNU_SOURCE /* no scanf/strtol used (glibc 2.38 versions them anew
                        under _GNU_SOURCE) */

#include <errno.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bridge_slave.h"

static const char *status_category(int status) {
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static int category_enabled(const Bridge *b, const char *category) {
    size_t i;
    if (!b->logging_on) return 0;
    if (b->n_categories == 0) return 1;
    for (i = 0; i < b->n_categories; i++)
        if (strcmp(b->categories[i], category) == 0 || strcmp(b->categories[i], "logAll") == 0)
            return 1;
    return 0;
}

/* Keep a message for the logger until the GIL is released (copies). */
static void hold_message(Bridge *b, int status, const char *category, const char *message) {
    Pending *p;
    if (b->n_pending == b->max_pending) {
        size_t max = b->max_pending ? 2 * b->max_pending : 8;
        Pending *grown = (Pending *)realloc(b->pending, max * sizeof(Pending));
        if (!grown) { b->lost++; return; }
        b->pending = grown;
        b->max_pending = max;
    }
    p = &b->pending[b->n_pending];
    p->status = status;
    p->category = nrm_dup_string(category);
    p->message = nrm_dup_string(message);
    if (!p->category || !p->message) {
        free(p->category);
        free(p->message);
        b->lost++;
        return;
    }
    b->n_pending++;
}

/* Pass the held messages to the host's logger, in order; the GIL must not be
   held (a logger may wait for a thread that is in another instance's call).
   The list is detached first: the logger may call into this instance, or
   free it (fmi2FreeInstance from inside the logger): the logger, its
   environment and the name are copied, and after each call the instance is
   looked up again; once it is gone the rest of its messages are dropped. */
void bridge_flush_messages(Bridge *b) {
    Pending *list = b->pending;
    size_t i, n = b->n_pending, lost = b->lost;
    fmi2CallbackLogger logger = b->logger;
    fmi2ComponentEnvironment environment = b->environment;
    char *name = (n || lost) && b->name ? nrm_dup_string(b->name) : NULL;
    const char *who = name ? name : "";
    int live = 1;
    b->pending = NULL;
    b->n_pending = b->max_pending = 0;
    b->lost = 0;
    for (i = 0; i < n; i++) {
        if (logger && live) {
            logger(environment, who, (fmi2Status)list[i].status, list[i].category, "%s",
                   list[i].message);
            live = live_bridge(b) == b;
        }
        free(list[i].category);
        free(list[i].message);
    }
    free(list);
    if (lost && logger && live)
        logger(environment, who, fmi2Error, "logStatusError", "%s",
               "out of memory: messages of this call were lost");
    free(name);
}

/* Every message goes through here: it raises the call's status, and reaches
   the host if it is an error or logging is on for its category; while the
   call holds the GIL, only once it is released. */
void bridge_emit(Bridge *b, int status, const char *category, const char *message) {
    if (status < fmi2OK) status = fmi2OK;
    if (status > fmi2Fatal) status = fmi2Fatal;
    if (status > b->status) b->status = status;
    if (!category) category = status_category(status);
    if (!message) message = "";
    if (!b->logger) return;
    if (status < fmi2Error && !category_enabled(b, category)) return;
    if (b->holding) hold_message(b, status, category, message);
    else {
        /* the name is copied: the logger may free the instance */
        char *name = nrm_dup_string(b->name ? b->name : "");
        b->logger(b->environment, name ? name : "", (fmi2Status)status, category, "%s",
                  message);
        free(name);
    }
}

static void invalidate_slave(Bridge *b, const char *message);

/* A message of the bridge's own (not the slave's): an error or worse also
   makes the slave invalid (its _invalidate), as its own rejections do. */
void bridge_emitf(Bridge *b, int status, const char *format, ...) {
    char message[2048];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    bridge_emit(b, status, status_category(status), message);
    /* a logger called from bridge_emit may have freed the instance */
    if (status >= fmi2Error && live_bridge(b) == b) invalidate_slave(b, message);
}

/* The host's mistake, not the run's (a NULL argument, a state of another
   instance, a freed one, a size no state has): fmi2Error with a message, the
   instance stays valid and running. */
void bridge_host_error(Bridge *b, const char *format, ...) {
    char message[2048];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    bridge_emit(b, fmi2Error, NULL, message);
}

void bridge_out_of_memory(Bridge *b, const char *function) {
    bridge_emitf(b, fmi2Error, "%s: out of memory", function);
}

/* --- Python helpers (GIL held) -------------------------------------------- */

void bridge_decref(PyObject *o) {
    if (o) py.DecRef(o);
}

PyObject *bridge_none(void) {
    py.IncRef(py.None);
    return py.None;
}

/* `o`, clearing the error if it is NULL (for optional lookups). */
PyObject *bridge_checked(PyObject *o) {
    if (!o) py.ErrClear();
    return o;
}

/* UTF-8 text of str(o) into buf; never fails (clears errors). */
static void text_of(PyObject *o, char *buf, size_t size) {
    PyObject *s = o ? py.Str(o) : NULL;
    const char *u = s ? py.UnicodeAsUTF8AndSize(s, NULL) : NULL;
    if (u) snprintf(buf, size, "%s", u);
    else snprintf(buf, size, "?");
    if (!u) py.ErrClear();
    bridge_decref(s);
}

void bridge_type_name(PyObject *o, char *buf, size_t size) {
    PyObject *t = o ? bridge_checked(py.Type(o)) : NULL;
    PyObject *n = t ? bridge_checked(py.GetAttrString(t, "__name__")) : NULL;
    text_of(n, buf, size);
    bridge_decref(n);
    bridge_decref(t);
}

/* The pending Python exception as "Type: message (file.py:line)"; clears it. */
void bridge_exception_text(char *buf, size_t size) {
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    char name[128], message[1536], where[256] = "";
    py.ErrFetch(&type, &value, &tb);
    if (!type) {
        snprintf(buf, size, "unknown error");
        return;
    }
    py.ErrNormalizeException(&type, &value, &tb);
    {
        PyObject *n = py.GetAttrString(type, "__name__");
        text_of(n, name, sizeof name);
        bridge_decref(n);
        py.ErrClear();
    }
    if (value) text_of(value, message, sizeof message);
    else message[0] = '\0';
    if (tb) { /* innermost frame */
        PyObject *cur = tb, *next, *line, *frame, *code, *file;
        py.IncRef(cur);
        while ((next = bridge_checked(py.GetAttrString(cur, "tb_next"))) != NULL &&
               next != py.None) {
            py.DecRef(cur);
            cur = next;
        }
        bridge_decref(next);
        line = bridge_checked(py.GetAttrString(cur, "tb_lineno"));
        frame = bridge_checked(py.GetAttrString(cur, "tb_frame"));
        code = frame ? bridge_checked(py.GetAttrString(frame, "f_code")) : NULL;
        file = code ? bridge_checked(py.GetAttrString(code, "co_filename")) : NULL;
        if (line && file) {
            const char *f = py.UnicodeAsUTF8AndSize(file, NULL);
            long l = py.LongAsLong(line);
            if (f) {
                const char *slash = strrchr(f, '/');
                snprintf(where, sizeof where, " (%s:%ld)", slash ? slash + 1 : f, l);
            }
        }
        bridge_decref(file); bridge_decref(code); bridge_decref(frame);
        bridge_decref(line); bridge_decref(cur);
        py.ErrClear();
    }
    if (message[0]) snprintf(buf, size, "%s: %s%s", name, message, where);
    else snprintf(buf, size, "%s%s", name, where);
    bridge_decref(type); bridge_decref(value); bridge_decref(tb);
}

/* Tuple from `n` new references (stolen, also on failure); NULL if any is
   NULL or on failure. */
static PyObject *tuple_of(int n, PyObject *items[]) {
    PyObject *t = NULL;
    int i, ok = 1;
    for (i = 0; i < n; i++) if (!items[i]) ok = 0;
    if (ok) t = py.TupleNew(n);
    if (!t) {
        for (i = 0; i < n; i++) bridge_decref(items[i]);
        return NULL;
    }
    for (i = 0; i < n; i++) py.TupleSetItem(t, i, items[i]);
    return t;
}

PyObject *bridge_call_method(PyObject *obj, const char *name, int n, PyObject *items[]) {
    PyObject *method, *args, *result;
    args = tuple_of(n, items);
    if (!args) return NULL;
    method = py.GetAttrString(obj, name);
    result = method ? py.CallObject(method, args) : NULL;
    bridge_decref(method);
    py.DecRef(args);
    return result;
}

/* Pass the slave's queued messages to the host and clear the queue. */
void bridge_drain_log(Bridge *b) {
    PyObject *queue;
    Py_ssize_t i, n;
    if (!b->slave) return;
    queue = bridge_call_method(b->slave, "_get_log_queue", 0, NULL);
    if (!queue) {
        char text[1800];
        bridge_exception_text(text, sizeof text);
        bridge_emitf(b, fmi2Error, "cannot read the slave's log queue: %s", text);
        return;
    }
    n = py.SequenceSize(queue);
    if (n < 0) {
        py.ErrClear();
        bridge_emitf(b, fmi2Error, "the slave's log queue is not a list");
        py.DecRef(queue);
        return;
    }
    for (i = 0; i < n; i++) {
        PyObject *item = bridge_checked(py.SequenceGetItem(queue, i));
        PyObject *st = item ? bridge_checked(py.GetAttrString(item, "status")) : NULL;
        PyObject *cat = item ? bridge_checked(py.GetAttrString(item, "category")) : NULL;
        PyObject *msg = item ? bridge_checked(py.GetAttrString(item, "msg")) : NULL;
        PyObject *text = msg ? bridge_checked(py.Str(msg)) : NULL;
        const char *message = text ? py.UnicodeAsUTF8AndSize(text, NULL) : NULL;
        long status;
        char category[128];
        py.ErrClear();
        status = st ? py.LongAsLong(st) : fmi2Error;
        if (st && status == -1 && py.ErrOccurred()) status = fmi2Error;
        py.ErrClear();
        if (status < fmi2OK) status = fmi2OK;
        if (status > fmi2Fatal) status = fmi2Fatal;
        if (cat && cat != py.None) text_of(cat, category, sizeof category);
        else snprintf(category, sizeof category, "%s", status_category((int)status));
        py.ErrClear();
        bridge_emit(b, (int)status, category, message ? message : "(a log message without text)");
        bridge_decref(text); bridge_decref(msg); bridge_decref(cat);
        bridge_decref(st); bridge_decref(item);
    }
    if (n > 0) {
        PyObject *clear = py.GetAttrString(queue, "clear");
        PyObject *r = clear ? py.CallObject(clear, NULL) : NULL;
        if (!r) py.ErrClear();
        bridge_decref(r);
        bridge_decref(clear);
    }
    py.DecRef(queue);
}

/* Tell the slave that the bridge rejected a call: slave._invalidate(message),
   which keeps the instance invalid until fmi2Reset. A slave without the
   method is left alone (AttributeError ignored); an exception from it is
   logged. Takes the GIL if the call does not hold it yet; a pending Python
   exception is kept. */
static void invalidate_slave(Bridge *b, const char *message) {
    PyObject *type = NULL, *value = NULL, *tb = NULL, *method, *args, *a[1], *r;
    PyGILState_STATE gil = 0;
    int own;
    if (!b->slave || b->invalidating || !py.IsInitialized()) return;
    own = !b->holding;
    if (own) {
        gil = py.GILStateEnsure();
        b->holding = 1;
    }
    b->invalidating = 1;
    py.ErrFetch(&type, &value, &tb);
    method = py.GetAttrString(b->slave, "_invalidate");
    if (!method) {
        if (py.ErrExceptionMatches(*py.ExcAttributeError)) {
            py.ErrClear();
        } else {
            char text[1800];
            bridge_exception_text(text, sizeof text);
            bridge_emitf(b, fmi2Error, "%s: the slave's _invalidate failed: %s", message, text);
        }
    } else {
        a[0] = py.UnicodeFromString(message);
        if (!a[0]) { /* not UTF-8: keep the bytes as surrogates */
            py.ErrClear();
            a[0] = py.UnicodeDecodeFSDefault(message);
        }
        args = tuple_of(1, a);
        r = args ? py.CallObject(method, args) : NULL;
        bridge_decref(args);
        if (!r) {
            char text[1800];
            bridge_exception_text(text, sizeof text);
            bridge_emitf(b, fmi2Error, "%s: the slave's _invalidate failed: %s", message, text);
        }
        bridge_decref(r);
        py.DecRef(method);
    }
    if (own) bridge_drain_log(b); /* what _invalidate logged; else the call drains */
    py.ErrRestore(type, value, tb);
    b->invalidating = 0;
    if (own) {
        b->holding = 0;
        py.GILStateRelease(gil);
        bridge_flush_messages(b);
    }
}

/* The pending exception becomes the call's fmi2Error message. */
void bridge_report_exception(Bridge *b, const char *function) {
    char text[2000];
    bridge_exception_text(text, sizeof text);
    bridge_drain_log(b); /* what the slave logged came first */
    bridge_emitf(b, fmi2Error, "%s: %s", function, text);
}

/* --- entering and leaving a call -------------------------------------------- */

int bridge_enter(Bridge *b, const char *function) {
    b->status = fmi2OK;
    if (!b->slave || !py.IsInitialized()) {
        bridge_emitf(b, fmi2Error, "%s: the Python interpreter is no longer running", function);
        return 0;
    }
    b->gil = py.GILStateEnsure();
    b->holding = 1;
    return 1;
}

/* Drain the slave's log, release the GIL, then call the host's logger. */
fmi2Status bridge_leave(Bridge *b) {
    int status;
    bridge_drain_log(b);
    b->holding = 0;
    py.GILStateRelease(b->gil);
    /* The logger may call into this instance, which starts a status of its
       own: this call returns the one it set. */
    status = b->status;
    bridge_flush_messages(b);
    return (fmi2Status)status;
}

/* A method whose result only matters as "no exception". */
fmi2Status bridge_simple_call(Bridge *b, const char *function, const char *method,
                              int n, PyObject *items[]) {
    PyObject *r;
    r = bridge_call_method(b->slave, method, n, items);
    if (!r) bridge_report_exception(b, function);
    bridge_decref(r);
    return bridge_leave(b);
}

/* ------------------------------------------------------------------------ */
/* FMI 2.0 functions                                                        */
/* ------------------------------------------------------------------------ */

/* The strings of the last fmi2GetString. */
void bridge_free_strings(Bridge *b) {
    size_t i;
    for (i = 0; i < b->n_strings; i++) free(b->strings[i]);
    free(b->strings);
    b->strings = NULL;
    b->n_strings = 0;
}
