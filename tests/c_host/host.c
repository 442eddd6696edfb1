/*
 * A minimal non-Python FMI 2.0 co-simulation host, to show that the
 * LumbarExtensor FMU runs outside Python (no LD_PRELOAD: the FMU's binary
 * finds libpython itself) and that a C host sees fmi2Error with a
 * formatted, logged message. It unloads the FMU's binary at the end.
 *
 * usage: host <extracted FMU dir> [GUID to pass instead of the model's]
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    char buf[2048];
    va_list args;
    (void)env;
    va_start(args, message);
    vsnprintf(buf, sizeof buf, message, args);
    va_end(args);
    printf("LOG status=%d category=%s instance=%s: %s\n", (int)status,
           category ? category : "", name ? name : "", buf);
}

#define GET(f) f##TYPE *f = (f##TYPE *)dlsym(lib, #f); \
    if (!f) { printf("missing %s\n", #f); return 1; }

static int vr_of(const char *dir, const char *name) {
    /* Find valueReference of a variable in modelDescription.xml (crude). */
    char path[4096], line[4096], key[256];
    FILE *f;
    int vr = -1;
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    snprintf(key, sizeof key, "<ScalarVariable name=\"%s\"", name);
    f = fopen(path, "r");
    if (!f) return -1;
    while (fgets(line, sizeof line, f)) {
        char *p = strstr(line, key);
        if (p) {
            char *q = strstr(line, "valueReference=\"");
            if (q) vr = atoi(q + 16);
            break;
        }
    }
    fclose(f);
    return vr;
}

static int guid_of(const char *dir, char *guid, size_t size) {
    /* The fmiModelDescription's guid attribute (crude). */
    char path[4096], line[4096];
    FILE *f;
    int found = 0;
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    f = fopen(path, "r");
    if (!f) return 0;
    while (!found && fgets(line, sizeof line, f)) {
        char *p = strstr(line, " guid=\"");
        if (p) {
            char *q = strchr(p + 7, '"');
            if (q && (size_t)(q - (p + 7)) < size) {
                memcpy(guid, p + 7, (size_t)(q - (p + 7)));
                guid[q - (p + 7)] = '\0';
                found = 1;
            }
        }
    }
    fclose(f);
    return found;
}

static int mappings_of(const char *path) {
    /* Lines of /proc/self/maps that map `path`. */
    char line[8192];
    int n = 0;
    FILE *f = fopen("/proc/self/maps", "r");
    if (!f) return -1;
    while (fgets(line, sizeof line, f))
        if (strstr(line, path)) n++;
    fclose(f);
    return n;
}

int main(int argc, char **argv) {
    char lib_path[4096], resources[4096], guid[256] = "";
    void *lib;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    fmi2ValueReference vr_m, vr_reps, vr_t, vr_fit_min;
    fmi2Real m = 39.0, t_exh = 0, bad = 1.5;
    fmi2Integer reps = -1;
    fmi2Status st;
    if (argc < 2) return 2;
    snprintf(lib_path, sizeof lib_path, "%s/binaries/linux64/LumbarExtensor.so", argv[1]);
    snprintf(resources, sizeof resources, "file://%s/resources", argv[1]);
    lib = dlopen(lib_path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("dlopen failed: %s\n", dlerror()); return 1; }
    GET(fmi2Instantiate) GET(fmi2SetupExperiment) GET(fmi2EnterInitializationMode)
    GET(fmi2ExitInitializationMode) GET(fmi2DoStep) GET(fmi2SetReal) GET(fmi2GetReal)
    GET(fmi2GetInteger) GET(fmi2Reset) GET(fmi2Terminate) GET(fmi2FreeInstance)
    vr_m = vr_of(argv[1], "m");
    vr_reps = vr_of(argv[1], "reps");
    vr_t = vr_of(argv[1], "t_exhausted");
    vr_fit_min = vr_of(argv[1], "fit_min");
    if (argc > 2) snprintf(guid, sizeof guid, "%s", argv[2]);
    else if (!guid_of(argv[1], guid, sizeof guid)) { printf("no guid\n"); return 1; }
    c = fmi2Instantiate("c_host", fmi2CoSimulation, guid, resources, &cb, fmi2False, fmi2False);
    if (!c) { printf("instantiate failed\n"); return 1; }
    fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0);
    fmi2EnterInitializationMode(c);
    fmi2SetReal(c, &vr_m, 1, &m);
    fmi2ExitInitializationMode(c);
    st = fmi2DoStep(c, 0.0, 48.0, fmi2True);
    fmi2GetInteger(c, &vr_reps, 1, &reps);
    fmi2GetReal(c, &vr_t, 1, &t_exh);
    printf("RUN status=%d reps=%d t_exhausted=%.6f\n", (int)st, (int)reps, t_exh);
    fmi2Reset(c);
    fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0);
    fmi2EnterInitializationMode(c);
    st = fmi2SetReal(c, &vr_fit_min, 1, &bad);
    printf("BAD status=%d\n", (int)st);
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    if (dlclose(lib) != 0) { printf("dlclose failed: %s\n", dlerror()); return 1; }
    printf("UNLOADED mappings=%d\n", mappings_of("/binaries/linux64/LumbarExtensor.so"));
    return 0;
}
