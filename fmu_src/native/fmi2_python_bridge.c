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
 *      fmi2_python_bridge.c fmi2_python_values.c bridge_slave.c bridge_libpython.c
 *      fmi2_common.c nrm_registry.c -o <modelIdentifier>.so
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
        r = bridge_call_method(builtins, "exec", 2, a);
        if (r) {
            py.DecRef(r);
            a[0] = py.UnicodeFromString("load");
            load = bridge_call_method(globals, "__getitem__", 1, a);
        }
    }
    if (load) {
        a[0] = py.UnicodeDecodeFSDefault(resources);
        a[1] = py.UnicodeFromString(name);
        module = bridge_call_method(load, "__call__", 2, a);
    }
    bridge_decref(load); bridge_decref(globals); bridge_decref(exec_); bridge_decref(builtins);
    return module;
}

/* 1 if the class `cls` derives from a class named Fmi2Slave and is defined
   in the module `module_name`; 0 otherwise (also for non-classes). */
static int is_slave_class(PyObject *cls, const char *module_name) {
    PyObject *mro = bridge_checked(py.GetAttrString(cls, "__mro__"));
    PyObject *home = mro ? bridge_checked(py.GetAttrString(cls, "__module__")) : NULL;
    const char *u = home ? py.UnicodeAsUTF8AndSize(home, NULL) : NULL;
    int found = 0;
    if (u && strcmp(u, module_name) == 0) {
        Py_ssize_t i, n = py.SequenceSize(mro);
        for (i = 1; i < n && !found; i++) { /* [0] is the class itself */
            PyObject *base = bridge_checked(py.SequenceGetItem(mro, i));
            PyObject *name = base ? bridge_checked(py.GetAttrString(base, "__name__")) : NULL;
            const char *bn = name ? py.UnicodeAsUTF8AndSize(name, NULL) : NULL;
            found = bn && strcmp(bn, "Fmi2Slave") == 0;
            bridge_decref(name);
            bridge_decref(base);
        }
    }
    py.ErrClear();
    bridge_decref(home);
    bridge_decref(mro);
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
            bridge_exception_text(text, sizeof text);
            bridge_emitf(b, fmi2Error, "fmi2Instantiate: the slave_class of module %s: %s",
                         module_name, text);
        }
        return cls;
    }
    py.ErrClear();
    dict = py.GetAttrString(module, "__dict__");
    values = dict ? bridge_call_method(dict, "values", 0, NULL) : NULL;
    list = values ? py.SequenceList(values) : NULL;
    n = list ? py.SequenceSize(list) : 0;
    for (i = 0; i < n; i++) {
        PyObject *v = py.SequenceGetItem(list, i);
        if (v && is_slave_class(v, module_name)) {
            if (found) several = 1;
            else { found = v; continue; }
        }
        bridge_decref(v);
    }
    py.ErrClear();
    bridge_decref(list); bridge_decref(values); bridge_decref(dict);
    if (!found || several) {
        bridge_emitf(b, fmi2Error, "fmi2Instantiate: module %s defines %s Fmi2Slave subclass; "
                     "name the slave class in its attribute slave_class", module_name,
                     found ? "more than one" : "no");
        bridge_decref(found);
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
    if (!file) { bridge_out_of_memory(b, "fmi2Instantiate"); return NULL; }
    module_name = read_first_line(file);
    free(file);
    if (!module_name || !*module_name) {
        if (module_name || errno != ENOMEM)
            bridge_emitf(b, fmi2Error, "fmi2Instantiate: cannot read the slave module's name "
                         "from resources/slavemodule.txt: %s",
                         module_name ? "the file is empty" : strerror(errno));
        else
            bridge_out_of_memory(b, "fmi2Instantiate");
        free(module_name);
        return NULL;
    }
    module = import_slave_module(resources, module_name);
    if (!module) {
        char text[1800];
        bridge_exception_text(text, sizeof text);
        bridge_emitf(b, fmi2Error, "fmi2Instantiate: cannot import the slave module %s: %s",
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
    if (ok) { v = (make); ok = v && py.DictSetItemString(kwargs, key, v) == 0; bridge_decref(v); }
    KW("instance_name", py.UnicodeFromString(b->name))
    KW("resources", py.UnicodeDecodeFSDefault(resources))
    KW("visible", py.BoolFromLong(visible != fmi2False))
    KW("logging_on", py.BoolFromLong(loggingOn != fmi2False))
    KW("guid", py.UnicodeFromString(guid ? guid : ""))
#undef KW
    if (ok) slave = py.Call(cls, args, kwargs);
    if (!slave) {
        char text[1800];
        bridge_exception_text(text, sizeof text);
        bridge_emitf(b, fmi2Error, "fmi2Instantiate: %s", text);
    }
done:
    bridge_decref(args); bridge_decref(kwargs); bridge_decref(cls); bridge_decref(module);
    free(module_name);
    return slave;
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
    bridge_flush_messages(b); /* none are left, unless a path forgot to */
    bridge_free_strings(b);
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
        bridge_out_of_memory(b, "fmi2Instantiate");
        free(b);
        return NULL;
    }
    b->logging_on = loggingOn != fmi2False;
    if (fmuType != fmi2CoSimulation) {
        bridge_emitf(b, fmi2Error, "fmi2Instantiate: this FMU supports co-simulation only");
        free_bridge(b);
        return NULL;
    }
    resources = resource_folder(fmuResourceLocation, &oom);
    if (!resources) {
        if (oom) bridge_out_of_memory(b, "fmi2Instantiate");
        else bridge_emitf(b, fmi2Error, "fmi2Instantiate: fmuResourceLocation \"%s\" is not a "
                          "local file URI or path", fmuResourceLocation ? fmuResourceLocation : "");
        free_bridge(b);
        return NULL;
    }
    if (!check_location(fmuResourceLocation, resources, fmuGUID, why, sizeof why) ||
        !load_python(resources, why, sizeof why)) {
        bridge_emitf(b, fmi2Error, "fmi2Instantiate: %s", why);
        free(resources);
        free_bridge(b);
        return NULL;
    }
    gil = py.GILStateEnsure();
    b->holding = 1;
    b->slave = create_slave(b, resources, fmuGUID, visible, loggingOn);
    if (b->slave) {
        bridge_drain_log(b);
        if (b->status >= fmi2Error) { /* the constructor logged an error */
            py.DecRef(b->slave);
            b->slave = NULL;
        }
    }
    b->holding = 0;
    py.GILStateRelease(gil);
    bridge_flush_messages(b);
    free(resources);
    if (b->slave) {
        b->magic = BRIDGE_MAGIC;
        if (!nrm_registry_add(b)) {
            gil = py.GILStateEnsure();
            py.DecRef(b->slave);
            py.GILStateRelease(gil);
            b->slave = NULL;
            bridge_out_of_memory(b, "fmi2Instantiate");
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
            bridge_decref(s->object);
            bridge_decref(s->bytes);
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
        bridge_emitf(b, fmi2Error, "fmi2SetDebugLogging: %zu categories but no array", nCategories);
        return fmi2Error;
    }
    if (!nrm_copy_strings(categories, nCategories, &copy)) {
        bridge_out_of_memory(b, "fmi2SetDebugLogging");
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
    a[1] = stopTimeDefined ? py.FloatFromDouble(stopTime) : bridge_none();
    a[2] = toleranceDefined ? py.FloatFromDouble(tolerance) : bridge_none();
    return bridge_simple_call(b, "fmi2SetupExperiment", "setup_experiment", 3, a);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BRIDGE(c);
    ENTER("fmi2EnterInitializationMode");
    return bridge_simple_call(b, "fmi2EnterInitializationMode", "enter_initialization_mode", 0,
                              NULL);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BRIDGE(c);
    ENTER("fmi2ExitInitializationMode");
    return bridge_simple_call(b, "fmi2ExitInitializationMode", "exit_initialization_mode", 0, NULL);
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BRIDGE(c);
    /* A host that cleans up at its own interpreter's exit (CPython reports
       itself as no longer initialized while it still runs that code) has
       nothing left to terminate: not an error. */
    if (!b->slave || !py.IsInitialized()) return fmi2OK;
    ENTER("fmi2Terminate");
    return bridge_simple_call(b, "fmi2Terminate", "terminate", 0, NULL);
}

fmi2Status fmi2Reset(fmi2Component c) {
    BRIDGE(c);
    ENTER("fmi2Reset");
    return bridge_simple_call(b, "fmi2Reset", "reset", 0, NULL);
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
    r = bridge_call_method(b->slave, "do_step", 3, a);
    if (!r) {
        bridge_report_exception(b, "fmi2DoStep");
    } else {
        int done = py.IsTrue(r);
        if (done < 0) bridge_report_exception(b, "fmi2DoStep");
        else if (!done && b->status < fmi2Discard) b->status = fmi2Discard;
        py.DecRef(r);
    }
    return bridge_leave(b);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BRIDGE(c);
    b->status = fmi2OK;
    bridge_emitf(b, fmi2Error, "fmi2CancelStep: asynchronous stepping not supported");
    return fmi2Error;
}

/* --- not supported and the status (the functions: fmi2_common.c) --------------- */

const unsigned nrm_fmi2_magic = BRIDGE_MAGIC;

fmi2Status nrm_fmi2_not_supported(fmi2Component c, const char *function) {
    BRIDGE(c);
    b->status = fmi2OK;
    bridge_emitf(b, fmi2Error, "%s: not supported by this FMU", function);
    return fmi2Error;
}
