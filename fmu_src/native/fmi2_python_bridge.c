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
 *      fmi2_python_bridge.c bridge_libpython.c -o <modelIdentifier>.so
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
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"
#include "bridge_libpython.h"

/* ------------------------------------------------------------------------ */
/* Instances                                                                */
/* ------------------------------------------------------------------------ */

typedef struct State {
    struct State *next;
    PyObject *object; /* what _get_fmu_state returned */
    PyObject *bytes;  /* cached _fmu_state_to_bytes result, or NULL */
} State;

/* A message for the host's logger, held while the call holds the GIL. */
typedef struct {
    int status;
    char *category;
    char *message;
} Pending;

#define BRIDGE_MAGIC 0x6e726d46u /* "nrmF" */

typedef struct {
    unsigned magic;  /* BRIDGE_MAGIC while the instance lives */
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment environment;
    int logging_on;
    size_t n_categories;
    char **categories;
    PyObject *slave;
    State *states;
    char **strings; /* fmi2GetString results, valid until the next call */
    size_t n_strings;
    int status;     /* highest status of the call under way */
    PyGILState_STATE gil;
    int holding;    /* the call under way holds the GIL: messages wait */
    int invalidating; /* inside the slave's _invalidate */
    Pending *pending; /* messages for the logger once the GIL is released */
    size_t n_pending, max_pending;
    size_t lost;    /* messages that found no memory to wait in */
} Bridge;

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
    p->category = dup_string(category);
    p->message = dup_string(message);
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
   The list is detached first: the logger may call into this instance. */
static Bridge *live_bridge(const void *c);

/* The list is detached first: the logger may call into this instance, or
   free it (fmi2FreeInstance from inside the logger): the logger, its
   environment and the name are copied, and after each call the instance is
   looked up again; once it is gone the rest of its messages are dropped. */
static void flush_messages(Bridge *b) {
    Pending *list = b->pending;
    size_t i, n = b->n_pending, lost = b->lost;
    fmi2CallbackLogger logger = b->logger;
    fmi2ComponentEnvironment environment = b->environment;
    char *name = (n || lost) && b->name ? dup_string(b->name) : NULL;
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
static void emit(Bridge *b, int status, const char *category, const char *message) {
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
        char *name = dup_string(b->name ? b->name : "");
        b->logger(b->environment, name ? name : "", (fmi2Status)status, category, "%s",
                  message);
        free(name);
    }
}

static void invalidate_slave(Bridge *b, const char *message);

/* A message of the bridge's own (not the slave's): an error or worse also
   makes the slave invalid (its _invalidate), as its own rejections do. */
static void emitf(Bridge *b, int status, const char *format, ...) {
    char message[2048];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    emit(b, status, status_category(status), message);
    /* a logger called from emit may have freed the instance */
    if (status >= fmi2Error && live_bridge(b) == b) invalidate_slave(b, message);
}

/* The host's mistake, not the run's (a NULL argument, a state of another
   instance, a freed one, a size no state has): fmi2Error with a message, the
   instance stays valid and running. */
static void host_error(Bridge *b, const char *format, ...) {
    char message[2048];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    emit(b, fmi2Error, NULL, message);
}

static void out_of_memory(Bridge *b, const char *function) {
    emitf(b, fmi2Error, "%s: out of memory", function);
}

/* --- Python helpers (GIL held) -------------------------------------------- */

static void decref(PyObject *o) {
    if (o) py.DecRef(o);
}

static PyObject *none(void) {
    py.IncRef(py.None);
    return py.None;
}

/* `o`, clearing the error if it is NULL (for optional lookups). */
static PyObject *checked(PyObject *o) {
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
    decref(s);
}

static void type_name(PyObject *o, char *buf, size_t size) {
    PyObject *t = o ? checked(py.Type(o)) : NULL;
    PyObject *n = t ? checked(py.GetAttrString(t, "__name__")) : NULL;
    text_of(n, buf, size);
    decref(n);
    decref(t);
}

/* The pending Python exception as "Type: message (file.py:line)"; clears it. */
static void exception_text(char *buf, size_t size) {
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
        decref(n);
        py.ErrClear();
    }
    if (value) text_of(value, message, sizeof message);
    else message[0] = '\0';
    if (tb) { /* innermost frame */
        PyObject *cur = tb, *next, *line, *frame, *code, *file;
        py.IncRef(cur);
        while ((next = checked(py.GetAttrString(cur, "tb_next"))) != NULL &&
               next != py.None) {
            py.DecRef(cur);
            cur = next;
        }
        decref(next);
        line = checked(py.GetAttrString(cur, "tb_lineno"));
        frame = checked(py.GetAttrString(cur, "tb_frame"));
        code = frame ? checked(py.GetAttrString(frame, "f_code")) : NULL;
        file = code ? checked(py.GetAttrString(code, "co_filename")) : NULL;
        if (line && file) {
            const char *f = py.UnicodeAsUTF8AndSize(file, NULL);
            long l = py.LongAsLong(line);
            if (f) {
                const char *slash = strrchr(f, '/');
                snprintf(where, sizeof where, " (%s:%ld)", slash ? slash + 1 : f, l);
            }
        }
        decref(file); decref(code); decref(frame); decref(line); decref(cur);
        py.ErrClear();
    }
    if (message[0]) snprintf(buf, size, "%s: %s%s", name, message, where);
    else snprintf(buf, size, "%s%s", name, where);
    decref(type); decref(value); decref(tb);
}

/* Tuple from `n` new references (stolen, also on failure); NULL if any is
   NULL or on failure. */
static PyObject *tuple_of(int n, PyObject *items[]) {
    PyObject *t = NULL;
    int i, ok = 1;
    for (i = 0; i < n; i++) if (!items[i]) ok = 0;
    if (ok) t = py.TupleNew(n);
    if (!t) {
        for (i = 0; i < n; i++) decref(items[i]);
        return NULL;
    }
    for (i = 0; i < n; i++) py.TupleSetItem(t, i, items[i]);
    return t;
}

static PyObject *call_method(PyObject *obj, const char *name, int n, PyObject *items[]) {
    PyObject *method, *args, *result;
    args = tuple_of(n, items);
    if (!args) return NULL;
    method = py.GetAttrString(obj, name);
    result = method ? py.CallObject(method, args) : NULL;
    decref(method);
    py.DecRef(args);
    return result;
}

/* Pass the slave's queued messages to the host and clear the queue. */
static void drain_log(Bridge *b) {
    PyObject *queue;
    Py_ssize_t i, n;
    if (!b->slave) return;
    queue = call_method(b->slave, "_get_log_queue", 0, NULL);
    if (!queue) {
        char text[1800];
        exception_text(text, sizeof text);
        emitf(b, fmi2Error, "cannot read the slave's log queue: %s", text);
        return;
    }
    n = py.SequenceSize(queue);
    if (n < 0) {
        py.ErrClear();
        emitf(b, fmi2Error, "the slave's log queue is not a list");
        py.DecRef(queue);
        return;
    }
    for (i = 0; i < n; i++) {
        PyObject *item = checked(py.SequenceGetItem(queue, i));
        PyObject *st = item ? checked(py.GetAttrString(item, "status")) : NULL;
        PyObject *cat = item ? checked(py.GetAttrString(item, "category")) : NULL;
        PyObject *msg = item ? checked(py.GetAttrString(item, "msg")) : NULL;
        PyObject *text = msg ? checked(py.Str(msg)) : NULL;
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
        emit(b, (int)status, category, message ? message : "(a log message without text)");
        decref(text); decref(msg); decref(cat); decref(st); decref(item);
    }
    if (n > 0) {
        PyObject *clear = py.GetAttrString(queue, "clear");
        PyObject *r = clear ? py.CallObject(clear, NULL) : NULL;
        if (!r) py.ErrClear();
        decref(r);
        decref(clear);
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
            exception_text(text, sizeof text);
            emitf(b, fmi2Error, "%s: the slave's _invalidate failed: %s", message, text);
        }
    } else {
        a[0] = py.UnicodeFromString(message);
        if (!a[0]) { /* not UTF-8: keep the bytes as surrogates */
            py.ErrClear();
            a[0] = py.UnicodeDecodeFSDefault(message);
        }
        args = tuple_of(1, a);
        r = args ? py.CallObject(method, args) : NULL;
        decref(args);
        if (!r) {
            char text[1800];
            exception_text(text, sizeof text);
            emitf(b, fmi2Error, "%s: the slave's _invalidate failed: %s", message, text);
        }
        decref(r);
        py.DecRef(method);
    }
    if (own) drain_log(b); /* what _invalidate logged; else the call drains */
    py.ErrRestore(type, value, tb);
    b->invalidating = 0;
    if (own) {
        b->holding = 0;
        py.GILStateRelease(gil);
        flush_messages(b);
    }
}

/* The pending exception becomes the call's fmi2Error message. */
static void report_exception(Bridge *b, const char *function) {
    char text[2000];
    exception_text(text, sizeof text);
    drain_log(b); /* what the slave logged came first */
    emitf(b, fmi2Error, "%s: %s", function, text);
}

/* --- entering and leaving a call -------------------------------------------- */

/* Every live instance is in this registry: a call with any other pointer
   (NULL, freed, garbage) returns fmi2Error without touching it (its logger
   is unknown, so no message). */
static pthread_mutex_t registry_lock = PTHREAD_MUTEX_INITIALIZER;
static Bridge **registry = NULL;
static size_t n_registry = 0, max_registry = 0;

static int register_bridge(Bridge *b) {
    int ok = 1;
    pthread_mutex_lock(&registry_lock);
    if (n_registry == max_registry) {
        size_t max = max_registry ? 2 * max_registry : 16;
        Bridge **grown = (Bridge **)realloc(registry, max * sizeof(Bridge *));
        if (grown) { registry = grown; max_registry = max; }
        else ok = 0;
    }
    if (ok) registry[n_registry++] = b;
    pthread_mutex_unlock(&registry_lock);
    return ok;
}

/* Remove `c` from the registry; 1 if it was there. The array is freed with
   the last instance (nothing stays allocated once all are freed). */
static int unregister_bridge(const void *c) {
    size_t i;
    int found = 0;
    pthread_mutex_lock(&registry_lock);
    for (i = 0; i < n_registry; i++)
        if ((const void *)registry[i] == c) {
            registry[i] = registry[--n_registry];
            found = 1;
            break;
        }
    if (n_registry == 0) {
        free(registry);
        registry = NULL;
        max_registry = 0;
    }
    pthread_mutex_unlock(&registry_lock);
    return found;
}

/* `c` as a live instance, or NULL. */
static Bridge *live_bridge(const void *c) {
    size_t i;
    Bridge *b = NULL;
    if (!c) return NULL;
    pthread_mutex_lock(&registry_lock);
    for (i = 0; i < n_registry; i++)
        if ((const void *)registry[i] == c) { b = registry[i]; break; }
    pthread_mutex_unlock(&registry_lock);
    if (b && b->magic != BRIDGE_MAGIC) b = NULL;
    return b;
}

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

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

static void free_strings(Bridge *b) {
    size_t i;
    for (i = 0; i < b->n_strings; i++) free(b->strings[i]);
    free(b->strings);
    b->strings = NULL;
    b->n_strings = 0;
}

static void free_categories(Bridge *b) {
    size_t i;
    for (i = 0; i < b->n_categories; i++) free(b->categories[i]);
    free(b->categories);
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

/* Python code that imports the slave module privately (run by exec; see
   import_slave_module). The FMU's own modules -- the .py files in its
   resources folder and the packages there (pythonfmu) with all their
   submodules -- are imported afresh with the folder first on sys.path, then
   moved in sys.modules to names private to the build ("_nrm_fmu_<hash of
   all those files>.<name>"), and whatever was under their plain names
   before is put back: FMUs of different builds (and the host's own modules,
   its pythonfmu too) each keep their own in one process. Instances of one
   build share them. One process-wide lock (kept on sys, created atomically
   by dict.setdefault under the GIL) serializes the loads: an import
   releases the GIL, and two loads at once would swap each other's modules. */
static const char loader_code[] =
    "def load(resources, name):\n"
    "    import sys, threading\n"
    "    lock = sys.__dict__.setdefault('_nrm_fmu_load_lock', threading.RLock())\n"
    "    with lock:\n"
    "        return _load(resources, name)\n"
    "\n"
    "def _load(resources, name):\n"
    "    import hashlib, importlib, os, sys\n"
    "    entries = sorted(os.listdir(resources))\n"
    "    own = [f[:-3] for f in entries if f.endswith('.py') and f[:-3].isidentifier()]\n"
    "    packages = [f for f in entries if f.isidentifier()\n"
    "                and os.path.isfile(os.path.join(resources, f, '__init__.py'))]\n"
    "    digest = hashlib.sha256()\n"
    "    files = [n + '.py' for n in own]\n"
    "    for p in packages:\n"
    "        for folder, dirs, names in os.walk(os.path.join(resources, p)):\n"
    "            dirs[:] = sorted(d for d in dirs if d != '__pycache__')\n"
    "            files += sorted(os.path.relpath(os.path.join(folder, n), resources)\n"
    "                            for n in names if n.endswith('.py'))\n"
    "    for f in files:\n"
    "        with open(os.path.join(resources, f), 'rb') as h:\n"
    "            digest.update(f.replace(os.sep, '/').encode() + b'\\0' + h.read() + b'\\0')\n"
    "    prefix = '_nrm_fmu_' + digest.hexdigest()[:32] + '.'\n"
    "    done = sys.modules.get(prefix + name)\n"
    "    if done is not None:\n"
    "        return done\n"
    "    def ours(n):\n"
    "        return n in own or n.split('.')[0] in packages\n"
    "    saved = {n: sys.modules.pop(n) for n in list(sys.modules) if ours(n)}\n"
    "    sys.path.insert(0, resources)\n"
    "    importlib.invalidate_caches()\n"
    "    try:\n"
    "        return importlib.import_module(name)\n"
    "    finally:\n"
    "        for i, entry in enumerate(sys.path):\n"
    "            if entry == resources:\n"
    "                del sys.path[i]\n"
    "                break\n"
    "        for n in [n for n in list(sys.modules) if ours(n)]:\n"
    "            sys.modules[prefix + n] = sys.modules.pop(n)\n"
    "        sys.modules.update(saved)\n";

/* The slave module (new reference), imported privately by loader_code's
   load(resources, name); NULL with a Python exception set. */
static PyObject *import_slave_module(const char *resources, const char *name) {
    PyObject *builtins, *exec_ = NULL, *globals = NULL, *load = NULL, *module = NULL;
    PyObject *a[2];
    builtins = py.ImportModule("builtins");
    exec_ = builtins ? py.GetAttrString(builtins, "exec") : NULL;
    globals = exec_ ? py.DictNew() : NULL;
    if (globals) {
        PyObject *r;
        a[0] = py.UnicodeFromString(loader_code);
        py.IncRef(globals);
        a[1] = globals;
        r = call_method(builtins, "exec", 2, a);
        if (r) {
            py.DecRef(r);
            a[0] = py.UnicodeFromString("load");
            load = call_method(globals, "__getitem__", 1, a);
        }
    }
    if (load) {
        a[0] = py.UnicodeDecodeFSDefault(resources);
        a[1] = py.UnicodeFromString(name);
        module = call_method(load, "__call__", 2, a);
    }
    decref(load); decref(globals); decref(exec_); decref(builtins);
    return module;
}

/* 1 if the class `cls` derives from a class named Fmi2Slave and is defined
   in the module `module_name`; 0 otherwise (also for non-classes). */
static int is_slave_class(PyObject *cls, const char *module_name) {
    PyObject *mro = checked(py.GetAttrString(cls, "__mro__"));
    PyObject *home = mro ? checked(py.GetAttrString(cls, "__module__")) : NULL;
    const char *u = home ? py.UnicodeAsUTF8AndSize(home, NULL) : NULL;
    int found = 0;
    if (u && strcmp(u, module_name) == 0) {
        Py_ssize_t i, n = py.SequenceSize(mro);
        for (i = 1; i < n && !found; i++) { /* [0] is the class itself */
            PyObject *base = checked(py.SequenceGetItem(mro, i));
            PyObject *name = base ? checked(py.GetAttrString(base, "__name__")) : NULL;
            const char *bn = name ? py.UnicodeAsUTF8AndSize(name, NULL) : NULL;
            found = bn && strcmp(bn, "Fmi2Slave") == 0;
            decref(name);
            decref(base);
        }
    }
    py.ErrClear();
    decref(home);
    decref(mro);
    return found;
}

/* The slave class (new reference): the one the module's attribute
   slave_class names (a str, or the class itself); without that attribute
   the one class defined in the module that derives from Fmi2Slave, as
   pythonfmu's own wrapper looks for it. NULL with a logged message. */
static PyObject *find_slave_class(Bridge *b, PyObject *module, const char *module_name) {
    PyObject *named = py.GetAttrString(module, "slave_class");
    PyObject *dict, *values, *list = NULL, *found = NULL;
    Py_ssize_t i, n;
    int several = 0;
    if (named) {
        PyObject *cls;
        if (py.UnicodeAsUTF8AndSize(named, NULL)) {
            cls = py.GetAttr(module, named);
            py.DecRef(named);
        } else {
            py.ErrClear();
            cls = named;
        }
        if (!cls) {
            char text[1800];
            exception_text(text, sizeof text);
            emitf(b, fmi2Error, "fmi2Instantiate: the slave_class of module %s: %s",
                  module_name, text);
        }
        return cls;
    }
    py.ErrClear();
    dict = py.GetAttrString(module, "__dict__");
    values = dict ? call_method(dict, "values", 0, NULL) : NULL;
    list = values ? py.SequenceList(values) : NULL;
    n = list ? py.SequenceSize(list) : 0;
    for (i = 0; i < n; i++) {
        PyObject *v = py.SequenceGetItem(list, i);
        if (v && is_slave_class(v, module_name)) {
            if (found) several = 1;
            else { found = v; continue; }
        }
        decref(v);
    }
    py.ErrClear();
    decref(list); decref(values); decref(dict);
    if (!found || several) {
        emitf(b, fmi2Error, "fmi2Instantiate: module %s defines %s Fmi2Slave subclass; "
              "name the slave class in its attribute slave_class", module_name,
              found ? "more than one" : "no");
        decref(found);
        return NULL;
    }
    return found;
}

static PyObject *create_slave(Bridge *b, const char *resources, const char *guid,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    char *file, *module_name;
    PyObject *module = NULL, *cls = NULL, *kwargs = NULL;
    PyObject *args = NULL, *slave = NULL, *v;
    int ok;

    file = join_path(resources, "slavemodule.txt");
    if (!file) { out_of_memory(b, "fmi2Instantiate"); return NULL; }
    module_name = read_first_line(file);
    free(file);
    if (!module_name || !*module_name) {
        if (module_name || errno != ENOMEM)
            emitf(b, fmi2Error, "fmi2Instantiate: cannot read the slave module's name "
                  "from resources/slavemodule.txt: %s",
                  module_name ? "the file is empty" : strerror(errno));
        else
            out_of_memory(b, "fmi2Instantiate");
        free(module_name);
        return NULL;
    }
    module = import_slave_module(resources, module_name);
    if (!module) {
        char text[1800];
        exception_text(text, sizeof text);
        emitf(b, fmi2Error, "fmi2Instantiate: cannot import the slave module %s: %s",
              module_name, text);
        free(module_name);
        return NULL;
    }
    cls = find_slave_class(b, module, module_name);
    if (!cls) goto done;
    kwargs = py.DictNew();
    args = py.TupleNew(0);
    ok = kwargs && args;
#define KW(key, make) \
    if (ok) { v = (make); ok = v && py.DictSetItemString(kwargs, key, v) == 0; decref(v); }
    KW("instance_name", py.UnicodeFromString(b->name))
    KW("resources", py.UnicodeDecodeFSDefault(resources))
    KW("visible", py.BoolFromLong(visible != fmi2False))
    KW("logging_on", py.BoolFromLong(loggingOn != fmi2False))
    KW("guid", py.UnicodeFromString(guid ? guid : ""))
#undef KW
    if (ok) slave = py.Call(cls, args, kwargs);
    if (!slave) {
        char text[1800];
        exception_text(text, sizeof text);
        emitf(b, fmi2Error, "fmi2Instantiate: %s", text);
    }
done:
    decref(args); decref(kwargs); decref(cls); decref(module);
    free(module_name);
    return slave;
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
    b->name = dup_string(instanceName ? instanceName : "");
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
        if (!register_bridge(b)) {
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
    if (!b || !unregister_bridge(b)) return; /* not a live instance */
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
    size_t i;
    char **copy = NULL;
    BRIDGE(c);
    b->status = fmi2OK;
    if (nCategories > 0 && !categories) {
        emitf(b, fmi2Error, "fmi2SetDebugLogging: %zu categories but no array", nCategories);
        return fmi2Error;
    }
    if (nCategories > 0) {
        copy = (char **)calloc(nCategories, sizeof(char *));
        if (!copy) { out_of_memory(b, "fmi2SetDebugLogging"); return fmi2Error; }
        for (i = 0; i < nCategories; i++) {
            copy[i] = dup_string(categories[i] ? categories[i] : "");
            if (!copy[i]) {
                while (i > 0) free(copy[--i]);
                free(copy);
                out_of_memory(b, "fmi2SetDebugLogging");
                return fmi2Error;
            }
        }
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

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    return get_values(c, REAL, vr, nvr, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    return get_values(c, INTEGER, vr, nvr, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    return get_values(c, BOOLEAN, vr, nvr, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    return get_values(c, STRING, vr, nvr, (void *)value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    return set_values(c, REAL, vr, nvr, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return set_values(c, INTEGER, vr, nvr, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return set_values(c, BOOLEAN, vr, nvr, value);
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

/* --- not supported ---------------------------------------------------------------- */

static fmi2Status not_supported(fmi2Component c, const char *function) {
    BRIDGE(c);
    b->status = fmi2OK;
    emitf(b, fmi2Error, "%s: not supported by this FMU", function);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown; (void)nUnknown; (void)vKnown; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    return not_supported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return not_supported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return not_supported(c, "fmi2GetRealOutputDerivatives");
}

/* --- status of asynchronous steps (there are none) ------------------------------ */

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    return live_bridge(c) ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    (void)s; (void)value;
    return live_bridge(c) ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    return live_bridge(c) ? fmi2Discard : fmi2Error;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (!live_bridge(c)) return fmi2Error;
    if (s == fmi2Terminated && value) {
        *value = fmi2False; /* the FMU never asks to end the simulation */
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    return live_bridge(c) ? fmi2Discard : fmi2Error;
}
