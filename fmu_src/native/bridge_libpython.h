/*
 * bridge_libpython.h - what the FMU bridge (fmi2_python_bridge.c) and its
 * libpython loader (bridge_libpython.c) share: the Python C-API resolved at
 * run time, the small C utilities, the resource location checks and
 * load_python. Include after defining _GNU_SOURCE. Every symbol is hidden
 * (the build uses -fvisibility=hidden): only the fmi2 functions are exported.
 */
#ifndef BRIDGE_LIBPYTHON_H
#define BRIDGE_LIBPYTHON_H

#include <dlfcn.h>
#include <stddef.h>
#include <sys/types.h>
#include <wchar.h>

/* glibc 2.34 moved the dl* functions into libc under the new version
   GLIBC_2.34. Bind to the old versions (still provided by every newer glibc,
   found in libdl on older ones) so the binary loads on older distributions. */
#if defined(__GLIBC__) && !defined(BRIDGE_NO_SYMVER)
#if defined(__x86_64__)
#define BRIDGE_DL_VERSION "GLIBC_2.2.5"
#elif defined(__aarch64__)
#define BRIDGE_DL_VERSION "GLIBC_2.17"
#endif
#ifdef BRIDGE_DL_VERSION
__asm__(".symver dlopen,dlopen@" BRIDGE_DL_VERSION);
__asm__(".symver dlsym,dlsym@" BRIDGE_DL_VERSION);
__asm__(".symver dlerror,dlerror@" BRIDGE_DL_VERSION);
__asm__(".symver dladdr,dladdr@" BRIDGE_DL_VERSION);
#endif
#endif

typedef struct PyObjectOpaque PyObject; /* never dereferenced here */
typedef ssize_t Py_ssize_t;
typedef int PyGILState_STATE;
#define BRIDGE_PY_EQ 2 /* Py_EQ */

struct bridge_py {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void *(*EvalSaveThread)(void);
    PyGILState_STATE (*GILStateEnsure)(void);
    void (*GILStateRelease)(PyGILState_STATE);
    const char *(*GetVersion)(void);
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    PyObject *(*ImportModule)(const char *);
    PyObject *(*SysGetObject)(const char *);
    PyObject *(*ListNew)(Py_ssize_t);
    int (*ListSetItem)(PyObject *, Py_ssize_t, PyObject *);
    int (*ListInsert)(PyObject *, Py_ssize_t, PyObject *);
    int (*SequenceCheck)(PyObject *);
    Py_ssize_t (*SequenceSize)(PyObject *);
    PyObject *(*SequenceGetItem)(PyObject *, Py_ssize_t);
    PyObject *(*SequenceList)(PyObject *);
    int (*SequenceDelItem)(PyObject *, Py_ssize_t);
    int (*RichCompareBool)(PyObject *, PyObject *, int);
    PyObject *(*GetAttrString)(PyObject *, const char *);
    PyObject *(*GetAttr)(PyObject *, PyObject *);
    PyObject *(*Call)(PyObject *, PyObject *, PyObject *);
    PyObject *(*CallObject)(PyObject *, PyObject *);
    PyObject *(*Str)(PyObject *);
    PyObject *(*Type)(PyObject *);
    int (*IsTrue)(PyObject *);
    PyObject *(*TupleNew)(Py_ssize_t);
    int (*TupleSetItem)(PyObject *, Py_ssize_t, PyObject *);
    PyObject *(*DictNew)(void);
    int (*DictSetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*UnicodeFromString)(const char *);
    PyObject *(*UnicodeDecodeFSDefault)(const char *);
    const char *(*UnicodeAsUTF8AndSize)(PyObject *, Py_ssize_t *);
    PyObject *(*FloatFromDouble)(double);
    double (*FloatAsDouble)(PyObject *);
    PyObject *(*LongFromLong)(long);
    PyObject *(*LongFromUnsignedLong)(unsigned long);
    long (*LongAsLong)(PyObject *);
    PyObject *(*BoolFromLong)(long);
    PyObject *(*BytesFromStringAndSize)(const char *, Py_ssize_t);
    int (*BytesAsStringAndSize)(PyObject *, char **, Py_ssize_t *);
    PyObject *(*ErrOccurred)(void);
    void (*ErrFetch)(PyObject **, PyObject **, PyObject **);
    void (*ErrRestore)(PyObject *, PyObject *, PyObject *);
    void (*ErrNormalizeException)(PyObject **, PyObject **, PyObject **);
    void (*ErrClear)(void);
    int (*ErrExceptionMatches)(PyObject *);
    PyObject *None; /* the data symbol _Py_NoneStruct */
    PyObject **ExcAttributeError; /* the data symbol PyExc_AttributeError */
    /* optional: deprecated since 3.11, used only if present */
    void (*SetPythonHome)(const wchar_t *);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    void (*RawFree)(void *);
};

/* The C-API, resolved by load_python. */
extern struct bridge_py py;

char *dup_string(const char *s);
char *join_path(const char *dir, const char *name);
/* First line of a text file, without surrounding white space; NULL with
   errno set if the file cannot be read (ENOENT: absent, ENOMEM). */
char *read_first_line(const char *path);
/* fmuResourceLocation -> local folder path, or NULL (*oom set on
   allocation failure). */
char *resource_folder(const char *uri, int *oom);
/* The resource location and GUID checked before anything process-wide;
   0 with a message in `why`. */
int check_location(const char *uri, const char *resources, const char *guid,
                   char *why, size_t why_size);
/* Resolve the C-API and start the interpreter if nobody has; 0 with a
   message in `why`. */
int load_python(const char *resources, char *why, size_t why_size);

#endif
