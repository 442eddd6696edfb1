/* fmu_script.h -- the scripted FMI 2.0 host's plumbing (fmu_script_base.c):
 * loading the FMU's library and its functions, a crude scan of its
 * modelDescription.xml, the output (stdout or a buffer per thread), and
 * reading and writing values. The commands and scripts are fmu_script.c's
 * (see there for the script language). */
#ifndef FMU_SCRIPT_H
#define FMU_SCRIPT_H

#ifdef _WIN32
#define WIN32_LEAN_AND_MEAN
#define PSAPI_VERSION 2
#include <windows.h>
#include <psapi.h>
#else
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <pthread.h>
#include <unistd.h>
#endif
#include <locale.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifdef _WIN32
#define PLATFORM "win64"
#define LIB_SUFFIX ".dll"
typedef HMODULE Lib;
static inline Lib lib_open(const char *path) { return LoadLibraryA(path); }
static inline void *lib_symbol(Lib lib, const char *name) {
    return (void *)(INT_PTR)GetProcAddress(lib, name);
}
static inline int lib_close(Lib lib) { return FreeLibrary(lib) ? 0 : -1; }
static inline const char *lib_error(void) { return "LoadLibrary failed"; }
#else
#define PLATFORM "linux64"
#define LIB_SUFFIX ".so"
typedef void *Lib;
static inline Lib lib_open(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static inline void *lib_symbol(Lib lib, const char *name) { return dlsym(lib, name); }
static inline int lib_close(Lib lib) { return dlclose(lib); }
static inline const char *lib_error(void) { return dlerror(); }
#endif

#define FMI2_FUNCTIONS(X) X(fmi2GetTypesPlatform) X(fmi2GetVersion) X(fmi2SetDebugLogging) \
    X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetupExperiment)                       \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate)       \
    X(fmi2Reset) X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString)    \
    X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString)                 \
    X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate)                          \
    X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate)  \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives)                      \
    X(fmi2GetRealOutputDerivatives) X(fmi2DoStep) X(fmi2CancelStep)

typedef struct {
    Lib lib;
#define FIELD(f) f##TYPE *f;
    FMI2_FUNCTIONS(FIELD)
#undef FIELD
} Api;

typedef struct {
    char name[128];
    fmi2ValueReference vr;
    char type; /* R I B S */
} Variable;

typedef struct {
    char *text;
    size_t length, size;
} Buffer;

#define N_SLOTS 8

typedef struct {
    Api *api;
    fmi2Component c;
    fmi2FMUstate states[N_SLOTS];
    fmi2Byte *bytes[N_SLOTS];
    size_t n_bytes[N_SLOTS];
    double t;
    Buffer *out; /* NULL: stdout */
    fmi2CallbackFunctions callbacks;
} Context;

typedef struct {
    char type;
    int null_vr;
    fmi2ValueReference vr;
    const char *name;
} Spec;

/* The FMU's library, folder, resources URI and GUID (set by main). */
extern char lib_path[4400], fmu_dir[4096], resources_uri[4200], guid[256];
/* The variables of the model description (read_model_description). */
extern Variable *variables;
extern size_t n_variables;

int api_load(Api *api);
char *read_file(const char *path);
int read_model_description(void);
void say(Context *x, const char *format, ...);
void log_message(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category, fmi2String message, ...);
char decimal_point(void);
void format_real(char *out, size_t size, double v);
double parse_real(const char *s);
int parse_spec(const char *text, Spec *spec);
fmi2Status set_value(Context *x, fmi2Component c, const Spec *s, const char *value);
fmi2Status get_value(Context *x, fmi2Component c, const Spec *s, int null, char *out, size_t size);

#endif
