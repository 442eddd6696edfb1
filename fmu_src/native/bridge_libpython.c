/*
 * bridge_libpython.c - finding, loading and starting libpython for the FMU
 * bridge (fmi2_python_bridge.c), and the checks of the resource location
 * that come first. See README.md beside it ("Finding libpython").
 */
#define _GNU_SOURCE /* RTLD_DEFAULT, dladdr; no scanf/strtol used (glibc 2.38
                        versions them anew under _GNU_SOURCE) */

#include <dirent.h>
#include <errno.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bridge_libpython.h"

/* Debian-style multiarch directory searched for libpython, e.g.
   "x86_64-linux-gnu"; the build passes the compiler's -print-multiarch. */
#ifndef BRIDGE_MULTIARCH
#if defined(__x86_64__)
#define BRIDGE_MULTIARCH "x86_64-linux-gnu"
#elif defined(__aarch64__)
#define BRIDGE_MULTIARCH "aarch64-linux-gnu"
#else
#define BRIDGE_MULTIARCH ""
#endif
#endif

#define ENV_LIBPYTHON "NRM_FMU_LIBPYTHON"
#define ENV_SEARCH "NRM_FMU_LIBPYTHON_SEARCH"
#define PY_MINOR_MIN 10
/* Sonames tried on the loader path, newest first; the folders of the usual
   places are listed, so any newer libpython3.N.so.1.0 there is found. */
#define PY_MINOR_SONAME_MAX 19

/* ------------------------------------------------------------------------ */
/* The Python C-API, resolved at run time                                   */
/* ------------------------------------------------------------------------ */

struct bridge_py py;

#define SYM(field, name) { (void **)&py.field, name }
static const struct { void **slot; const char *name; } py_symbols[] = {
    SYM(IsInitialized, "Py_IsInitialized"),
    SYM(InitializeEx, "Py_InitializeEx"),
    SYM(EvalSaveThread, "PyEval_SaveThread"),
    SYM(GILStateEnsure, "PyGILState_Ensure"),
    SYM(GILStateRelease, "PyGILState_Release"),
    SYM(GetVersion, "Py_GetVersion"),
    SYM(IncRef, "Py_IncRef"),
    SYM(DecRef, "Py_DecRef"),
    SYM(ImportModule, "PyImport_ImportModule"),
    SYM(SysGetObject, "PySys_GetObject"),
    SYM(ListNew, "PyList_New"),
    SYM(ListSetItem, "PyList_SetItem"),
    SYM(ListInsert, "PyList_Insert"),
    SYM(SequenceCheck, "PySequence_Check"),
    SYM(SequenceSize, "PySequence_Size"),
    SYM(SequenceGetItem, "PySequence_GetItem"),
    SYM(SequenceList, "PySequence_List"),
    SYM(SequenceDelItem, "PySequence_DelItem"),
    SYM(RichCompareBool, "PyObject_RichCompareBool"),
    SYM(GetAttrString, "PyObject_GetAttrString"),
    SYM(GetAttr, "PyObject_GetAttr"),
    SYM(Call, "PyObject_Call"),
    SYM(CallObject, "PyObject_CallObject"),
    SYM(Str, "PyObject_Str"),
    SYM(Type, "PyObject_Type"),
    SYM(IsTrue, "PyObject_IsTrue"),
    SYM(TupleNew, "PyTuple_New"),
    SYM(TupleSetItem, "PyTuple_SetItem"),
    SYM(DictNew, "PyDict_New"),
    SYM(DictSetItemString, "PyDict_SetItemString"),
    SYM(UnicodeFromString, "PyUnicode_FromString"),
    SYM(UnicodeDecodeFSDefault, "PyUnicode_DecodeFSDefault"),
    SYM(UnicodeAsUTF8AndSize, "PyUnicode_AsUTF8AndSize"),
    SYM(FloatFromDouble, "PyFloat_FromDouble"),
    SYM(FloatAsDouble, "PyFloat_AsDouble"),
    SYM(LongFromLong, "PyLong_FromLong"),
    SYM(LongFromUnsignedLong, "PyLong_FromUnsignedLong"),
    SYM(LongAsLong, "PyLong_AsLong"),
    SYM(BoolFromLong, "PyBool_FromLong"),
    SYM(BytesFromStringAndSize, "PyBytes_FromStringAndSize"),
    SYM(BytesAsStringAndSize, "PyBytes_AsStringAndSize"),
    SYM(ErrOccurred, "PyErr_Occurred"),
    SYM(ErrFetch, "PyErr_Fetch"),
    SYM(ErrRestore, "PyErr_Restore"),
    SYM(ErrNormalizeException, "PyErr_NormalizeException"),
    SYM(ErrClear, "PyErr_Clear"),
    SYM(ErrExceptionMatches, "PyErr_ExceptionMatches"),
    SYM(None, "_Py_NoneStruct"),
    SYM(ExcAttributeError, "PyExc_AttributeError"),
};
#undef SYM

static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER;
static int python_ready = 0; /* API resolved, interpreter initialized */

/* ------------------------------------------------------------------------ */
/* Small C utilities                                                        */
/* ------------------------------------------------------------------------ */

char *dup_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *d = (char *)malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

char *join_path(const char *dir, const char *name) {
    size_t n = strlen(dir) + 1 + strlen(name) + 1;
    char *p = (char *)malloc(n);
    if (p) snprintf(p, n, "%s/%s", dir, name);
    return p;
}

/* First line of a text file, without surrounding white space; NULL with
   errno set if the file cannot be read (ENOENT: absent, ENOMEM). */
char *read_first_line(const char *path) {
    char buf[4096];
    char *start, *end, *line;
    FILE *f = fopen(path, "r");
    if (!f) return NULL;
    if (!fgets(buf, sizeof buf, f)) buf[0] = '\0';
    fclose(f);
    start = buf;
    while (*start == ' ' || *start == '\t' || *start == '\r' || *start == '\n') start++;
    end = start + strlen(start);
    while (end > start && (end[-1] == ' ' || end[-1] == '\t' || end[-1] == '\r' ||
                           end[-1] == '\n'))
        *--end = '\0';
    line = dup_string(start);
    if (!line) errno = ENOMEM;
    return line;
}

static int hex_digit(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* fmuResourceLocation -> local folder path: "file:///a/b%20c/" -> "/a/b c".
   Accepts file:///path, file://localhost/path, file:/path and a plain
   absolute path. Returns NULL for anything else: another scheme (http:...),
   a remote host, a relative path (or on allocation failure, *oom set). */
char *resource_folder(const char *uri, int *oom) {
    const char *p = uri;
    char *out, *q;
    size_t n;
    *oom = 0;
    if (!p || !*p) return NULL;
    if (strncmp(p, "file:", 5) == 0) {
        p += 5;
        if (strncmp(p, "//", 2) == 0) {
            p += 2;
            if (strncmp(p, "localhost/", 10) == 0) p += 9;
            else if (*p != '/') return NULL; /* a remote host */
        }
        if (*p != '/') return NULL;
    } else if (*p != '/') {
        return NULL; /* a scheme other than file:, or a relative path */
    }
    out = (char *)malloc(strlen(p) + 1);
    if (!out) { *oom = 1; return NULL; }
    for (q = out; *p; p++) {
        int hi, lo;
        if (*p == '%' && (hi = hex_digit(p[1])) >= 0 && (lo = hex_digit(p[2])) >= 0) {
            if (hi == 0 && lo == 0) { free(out); return NULL; } /* %00 */
            *q++ = (char)(hi * 16 + lo);
            p += 2;
        } else {
            *q++ = *p;
        }
    }
    *q = '\0';
    n = strlen(out);
    while (n > 1 && out[n - 1] == '/') out[--n] = '\0';
    return out;
}

/* "3.11.7 (main, ...)" -> 3, 11; parsed by hand (no strtol: newer glibc
   versions its family). */
static void parse_version(const char *v, int *major, int *minor) {
    *major = *minor = 0;
    while (v && *v >= '0' && *v <= '9') *major = *major * 10 + (*v++ - '0');
    if (v && *v == '.') {
        v++;
        while (*v >= '0' && *v <= '9') *minor = *minor * 10 + (*v++ - '0');
    }
}

/* The GUID in the fmiModelDescription start tag of the extracted FMU's
   modelDescription.xml beside `resources` into buf; 0 if there is none to
   read (a host may pass the resources of an FMU it unpacked differently). */
static int description_guid(const char *resources, char *buf, size_t size) {
    char text[8192], *tag, *p, *end;
    size_t n, len = strlen(resources);
    char *path = (char *)malloc(len + 32);
    FILE *f;
    if (!path) return 0;
    memcpy(path, resources, len + 1);
    p = strrchr(path, '/');
    if (!p || p == path) { free(path); return 0; }
    snprintf(p, 32, "/modelDescription.xml");
    f = fopen(path, "r");
    free(path);
    if (!f) return 0;
    n = fread(text, 1, sizeof text - 1, f);
    fclose(f);
    text[n] = '\0';
    tag = strstr(text, "<fmiModelDescription");
    if (!tag) return 0;
    end = strchr(tag, '>');
    for (p = tag; (p = strstr(p, "guid=")) != NULL && (!end || p < end); p += 5) {
        char quote;
        if (p[-1] != ' ' && p[-1] != '\t' && p[-1] != '\n' && p[-1] != '\r') continue;
        quote = p[5];
        if (quote != '"' && quote != '\'') return 0;
        end = strchr(p + 6, quote);
        if (!end || (size_t)(end - (p + 6)) >= size) return 0;
        memcpy(buf, p + 6, (size_t)(end - (p + 6)));
        buf[end - (p + 6)] = '\0';
        return 1;
    }
    return 0;
}

/* Before anything process-wide (loading libpython): the resources folder
   is this kind of FMU's (it names its slave module) and the GUID is the
   one of its modelDescription.xml where that can be read. */
int check_location(const char *uri, const char *resources, const char *guid,
                          char *why, size_t why_size) {
    char *file = join_path(resources, "slavemodule.txt");
    char own[256];
    int readable = file && access(file, R_OK) == 0;
    free(file);
    if (!readable) {
        snprintf(why, why_size, "fmuResourceLocation \"%.1000s\" is not the resources "
                 "folder of this FMU (no readable slavemodule.txt in %.1000s)", uri,
                 resources);
        return 0;
    }
    if (!guid || !*guid) {
        snprintf(why, why_size, "fmuGUID is %s; pass the guid of the FMU's "
                 "modelDescription.xml", guid ? "empty" : "NULL");
        return 0;
    }
    if (description_guid(resources, own, sizeof own) && strcmp(own, guid) != 0) {
        snprintf(why, why_size, "fmuGUID %.300s does not match this FMU's GUID %s (its "
                 "modelDescription.xml): the host read the modelDescription.xml of "
                 "another build", guid, own);
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------------ */
/* Finding and starting Python                                              */
/* ------------------------------------------------------------------------ */

static int bind_python(void *lib, const char *origin, char *why, size_t why_size) {
    size_t i;
    int major, minor;
    for (i = 0; i < sizeof py_symbols / sizeof py_symbols[0]; i++) {
        void *f = dlsym(lib, py_symbols[i].name);
        if (!f) {
            snprintf(why, why_size, "the Python library from %s lacks %s: it is not "
                     "CPython 3.%d or newer", origin, py_symbols[i].name, PY_MINOR_MIN);
            return 0;
        }
        *py_symbols[i].slot = f;
    }
    *(void **)&py.SetPythonHome = dlsym(lib, "Py_SetPythonHome");
    *(void **)&py.DecodeLocale = dlsym(lib, "Py_DecodeLocale");
    *(void **)&py.RawFree = dlsym(lib, "PyMem_RawFree");
    parse_version(py.GetVersion(), &major, &minor);
    if (major != 3 || minor < PY_MINOR_MIN) {
        snprintf(why, why_size, "the Python library from %s is version %d.%d; "
                 "this FMU needs Python 3.%d or newer", origin, major, minor, PY_MINOR_MIN);
        return 0;
    }
    return 1;
}

/* An embedded interpreter looks for its standard library from `python3` on
   PATH, which need not belong to the libpython loaded. Point it at the
   installation the library belongs to: the first parent folder P of the
   library's folder with P/lib/python3.X/os.py (or lib64). Left to Python if
   PYTHONHOME is set or nothing is found. */
static void set_python_home(void) {
    static const char *const libdirs[] = {"lib", "lib64"};
    char dir[1024], landmark[1200];
    Dl_info info;
    int major, minor, level;
    size_t k;
    const char *home = getenv("PYTHONHOME");
    if ((home && *home) || !py.SetPythonHome || !py.DecodeLocale || !py.RawFree) return;
    if (!dladdr(*(void **)&py.IsInitialized, &info) || !info.dli_fname ||
        info.dli_fname[0] != '/' || strlen(info.dli_fname) >= sizeof dir)
        return;
    parse_version(py.GetVersion(), &major, &minor);
    snprintf(dir, sizeof dir, "%s", info.dli_fname);
    for (level = 0; level < 4; level++) {
        char *slash = strrchr(dir, '/');
        if (!slash || slash == dir) return; /* never the root folder */
        *slash = '\0';
        if (level == 0) continue;           /* the library's own folder */
        for (k = 0; k < sizeof libdirs / sizeof libdirs[0]; k++) {
            snprintf(landmark, sizeof landmark, "%s/%s/python3.%d/os.py", dir,
                     libdirs[k], minor);
            if (access(landmark, R_OK) == 0) {
                wchar_t *w = py.DecodeLocale(dir, NULL);
                if (w) {
                    py.SetPythonHome(w); /* CPython >= 3.8 keeps a copy */
                    py.RawFree(w);
                }
                return;
            }
        }
    }
}

/* Python's own start-up exits the process ("No module named 'encodings'")
   if PYTHONHOME names no standard library; check first. PYTHONHOME is
   "prefix" or "prefix:exec_prefix"; the standard library is
   prefix/lib/python3.X/os.py (or lib64), or the zip prefix/lib/python3X.zip.
   Returns 1 if PYTHONHOME is unset, empty or usable; else 0 with a message. */
static int python_home_usable(const char *origin, char *why, size_t why_size) {
    static const char *const libdirs[] = {"lib", "lib64"};
    char prefix[1024], landmark[1200];
    const char *home = getenv("PYTHONHOME");
    const char *colon;
    size_t k, n;
    int major, minor;
    if (!home || !*home) return 1;
    colon = strchr(home, ':');
    n = colon ? (size_t)(colon - home) : strlen(home);
    parse_version(py.GetVersion(), &major, &minor);
    if (n > 0 && n < sizeof prefix) {
        memcpy(prefix, home, n);
        prefix[n] = '\0';
        for (k = 0; k < sizeof libdirs / sizeof libdirs[0]; k++) {
            snprintf(landmark, sizeof landmark, "%s/%s/python3.%d/os.py", prefix,
                     libdirs[k], minor);
            if (access(landmark, R_OK) == 0) return 1;
            snprintf(landmark, sizeof landmark, "%s/%s/python3%d.zip", prefix,
                     libdirs[k], minor);
            if (access(landmark, R_OK) == 0) return 1;
        }
    } else {
        snprintf(prefix, sizeof prefix, "%.*s", (int)(n < 200 ? n : 200), home);
    }
    snprintf(why, why_size, "PYTHONHOME=%s names no Python 3.%d standard library "
             "(%s/lib/python3.%d/os.py does not exist, nor lib64/...): unset PYTHONHOME "
             "or set it to the installation of the Python library from %s",
             home, minor, prefix, minor, origin);
    return 0;
}

static void *open_global(const char *path) {
    /* RTLD_GLOBAL: extension modules in lib-dynload need libpython's
       symbols. Never closed: the interpreter lives as long as the process. */
    return dlopen(path, RTLD_NOW | RTLD_GLOBAL);
}

/* The newest libpython3.N.so.1.0 (N >= PY_MINOR_MIN, no upper limit) in the
   folder `dir` that loads, or NULL. */
static void *newest_in_folder(const char *dir) {
    char path[1200];
    int best = -1, below = 1 << 30;
    void *lib = NULL;
    while (!lib) { /* the newest below `below`, then the next older one */
        DIR *d = opendir(dir);
        struct dirent *e;
        best = -1;
        if (!d) return NULL;
        while ((e = readdir(d)) != NULL) {
            const char *n = e->d_name, *q;
            int minor = 0, digits = 0;
            if (strncmp(n, "libpython3.", 11) != 0) continue;
            for (q = n + 11; *q >= '0' && *q <= '9' && digits < 6; q++, digits++)
                minor = minor * 10 + (*q - '0');
            if (!digits || strcmp(q, ".so.1.0") != 0) continue;
            if (minor >= PY_MINOR_MIN && minor < below && minor > best) best = minor;
        }
        closedir(d);
        if (best < 0) return NULL;
        snprintf(path, sizeof path, "%s/libpython3.%d.so.1.0", dir, best);
        lib = open_global(path);
        below = best;
    }
    return lib;
}

/* The usual places: the sonames 3.PY_MINOR_SONAME_MAX .. 3.PY_MINOR_MIN on
   the loader path, then the newest libpython3.N.so.1.0 in each usual
   folder; `folders` (colon-separated, from NRM_FMU_LIBPYTHON_SEARCH) replaces
   both if given. */
static void *search_usual_places(const char *folders, char *tried, size_t tried_size) {
    static const char *const dirs[] = {
        "/usr/local/lib", "/usr/lib64", "/usr/lib/" BRIDGE_MULTIARCH, "/usr/lib",
    };
    char path[512];
    size_t d;
    int minor;
    void *lib;
    if (folders) {
        const char *p = folders;
        while (*p) {
            const char *end = strchr(p, ':');
            size_t n = end ? (size_t)(end - p) : strlen(p);
            if (n > 0 && n < sizeof path) {
                memcpy(path, p, n);
                path[n] = '\0';
                if ((lib = newest_in_folder(path)) != NULL) return lib;
            }
            p += n + (end ? 1 : 0);
        }
        snprintf(tried, tried_size, "; searched libpython3.N.so.1.0 (N >= %d) in %s=%.300s",
                 PY_MINOR_MIN, ENV_SEARCH, folders);
        return NULL;
    }
    for (minor = PY_MINOR_SONAME_MAX; minor >= PY_MINOR_MIN; minor--) {
        snprintf(path, sizeof path, "libpython3.%d.so.1.0", minor);
        if ((lib = open_global(path)) != NULL) return lib;
    }
    for (d = 0; d < sizeof dirs / sizeof dirs[0]; d++) {
        if (strcmp(dirs[d], "/usr/lib/") == 0) continue; /* no multiarch dir */
        if ((lib = newest_in_folder(dirs[d])) != NULL) return lib;
    }
    snprintf(tried, tried_size, "; searched libpython3.%d..3.%d.so.1.0 on the loader "
             "path and libpython3.N.so.1.0 (N >= %d) in /usr/local/lib, /usr/lib64, "
             "/usr/lib/%s, /usr/lib", PY_MINOR_MIN, PY_MINOR_SONAME_MAX, PY_MINOR_MIN,
             BRIDGE_MULTIARCH);
    return NULL;
}

/* Resolve the C-API (order: host process, $NRM_FMU_LIBPYTHON, the build's
   resources/libpython.txt, the usual places); start the interpreter if
   nobody has. Returns 1, or 0 with a message in `why`. */
int load_python(const char *resources, char *why, size_t why_size) {
    char notes[1200] = "";
    char origin[1100];
    void *lib = NULL;
    const char *env;
    int ok;

    pthread_mutex_lock(&python_lock);
    if (python_ready) {
        pthread_mutex_unlock(&python_lock);
        return 1;
    }
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        lib = RTLD_DEFAULT;
        snprintf(origin, sizeof origin, "the host process");
    } else if ((env = getenv(ENV_LIBPYTHON)) != NULL && *env) {
        lib = open_global(env);
        if (!lib) {
            const char *err = dlerror();
            snprintf(why, why_size, "cannot load the Python library named by %s=%s: %s",
                     ENV_LIBPYTHON, env, err ? err : "unknown error");
            pthread_mutex_unlock(&python_lock);
            return 0;
        }
        snprintf(origin, sizeof origin, "%s=%s", ENV_LIBPYTHON, env);
    } else {
        char *record = join_path(resources, "libpython.txt");
        char *path = record ? read_first_line(record) : NULL;
        free(record);
        if (path && *path) {
            lib = open_global(path);
            if (lib) {
                snprintf(origin, sizeof origin, "resources/libpython.txt (%s)", path);
            } else {
                const char *err = dlerror();
                snprintf(notes, sizeof notes, "; the library the FMU was built with "
                         "(resources/libpython.txt) cannot be loaded: %s",
                         err ? err : "unknown error");
            }
        }
        free(path);
        if (!lib) {
            env = getenv(ENV_SEARCH);
            if (env && strcmp(env, "0") == 0) {
                size_t used = strlen(notes);
                snprintf(notes + used, sizeof notes - used,
                         "; the search of the usual places is off (%s=0)", ENV_SEARCH);
            } else {
                size_t used = strlen(notes);
                lib = search_usual_places(env && strchr(env, '/') ? env : NULL,
                                          notes + used, sizeof notes - used);
                if (lib) snprintf(origin, sizeof origin, "the usual places");
            }
        }
        if (!lib) {
            snprintf(why, why_size, "no Python shared library (libpython3.x.so.1.0, "
                     "Python 3.%d or newer) found%s. Set %s=/path/to/libpython3.x.so.1.0, "
                     "or install the python3 shared library package (Debian/Ubuntu: "
                     "libpython3.x, Fedora/RHEL: python3-libs)",
                     PY_MINOR_MIN, notes, ENV_LIBPYTHON);
            pthread_mutex_unlock(&python_lock);
            return 0;
        }
    }
    ok = bind_python(lib, origin, why, why_size);
    if (ok && !py.IsInitialized()) ok = python_home_usable(origin, why, why_size);
    if (ok && !py.IsInitialized()) {
        set_python_home();
        py.InitializeEx(0);        /* no signal handlers: the host owns them */
        py.EvalSaveThread();       /* release the GIL for every host thread */
    }
    python_ready = ok;
    pthread_mutex_unlock(&python_lock);
    return ok;
}

