/*
 * A minimal non-Python FMI 2.0 co-simulation host, to show that the
 * LumbarExtensor FMU runs outside Python (no LD_PRELOAD: the FMU's binary
 * finds libpython itself) and that a C host sees fmi2Error with a
 * formatted, logged message. It unloads the FMU's binary at the end.
 * (fmu_script.c beside it is the scripted host for any FMU of the project,
 * native or Python, built for linux64 and win64.)
 *
 * usage: host <extracted FMU dir> [GUID to pass instead of the model's, or -]
 *             [scenario]
 *
 * Scenarios (each prints lines the tests look for, then unloads; several,
 * comma-separated, run one after the other in one process, each after a
 * line "SCENARIO <name>"):
 *   run          (default) instantiate, a 48 s step, reset, a rejected value
 *   instantiate  instantiate only; exit status 0 whether it worked or not
 *   reject       calls the bridge itself refuses (NULL arrays, an unknown
 *                FMU state, fmi2CancelStep, ...), each after fmi2Reset: the
 *                status, the output `valid` and the next fmi2DoStep's status
 *   concurrent   two instances; the logger of instance A waits for a call on
 *                instance B made by another thread (what a host whose logger
 *                hands messages to a GUI thread does)
 *   reenter      a logger that calls fmi2GetReal on the instance that logs:
 *                a rejected fmi2SetReal and the next fmi2DoStep keep fmi2Error
 *   freeing      a logger that calls fmi2FreeInstance on the instance that
 *                logs, for held messages (a rejected fmi2SetReal) and for one
 *                of the bridge's own (fmi2CancelStep)
 *   hardening    a garbage instance pointer, a too-small serialization
 *                buffer, 64 random bytes and half a state to deserialize,
 *                fmi2SetupExperiment(startTime = -1), a non-file resource
 *                URI: each status, then `valid` and whether the run goes on
 *   race DIR2 ID2 DIR3 ID3  two more FMUs instantiated and run (as in pair)
 *                from two threads at once
 *   pair DIR2 ID2  a second FMU (extracted in DIR2, model identifier ID2;
 *                another build or another FMU) in the same process: both
 *                instantiate, run 20 s with m = 39 kg (where they have m)
 *                and print their outputs
 */
#include <dlfcn.h>
#include <errno.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"

/* --- the concurrent scenario's rendezvous --------------------------------- */

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static pthread_cond_t changed = PTHREAD_COND_INITIALIZER;
static int waiting_logger = 0;   /* 1: A's logger waits for a call on B to end */
static int logger_entered = 0;
static int b_call_done = 0;
static const char *logger_result = "not called";

static void wait_for_b(void) {
    struct timespec until;
    int rc = 0;
    clock_gettime(CLOCK_REALTIME, &until);
    until.tv_sec += 10;
    pthread_mutex_lock(&lock);
    logger_entered = 1;
    pthread_cond_broadcast(&changed);
    while (!b_call_done && rc != ETIMEDOUT)
        rc = pthread_cond_timedwait(&changed, &lock, &until);
    logger_result = b_call_done ? "ok" : "timeout";
    pthread_mutex_unlock(&lock);
}

/* The reenter scenario: the logger reads this instance's variable. */
static fmi2GetRealTYPE *reenter_get = NULL;
static fmi2Component reenter_c = NULL;
static fmi2ValueReference reenter_vr = 0;
static int reenter_calls = 0;

/* The freeing scenario: the logger frees the instance that logs. */
static fmi2FreeInstanceTYPE *freeing_free = NULL;
static fmi2Component freeing_c = NULL;
static int freeing_calls = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    char buf[2048];
    va_list args;
    (void)env;
    if (freeing_free && freeing_c) {
        fmi2Component c = freeing_c;
        freeing_c = NULL;
        freeing_calls++;
        freeing_free(c); /* fmi2FreeInstance from inside the logger */
    }
    if (reenter_get && reenter_c) {
        fmi2Real x = 0.0;
        reenter_calls++;
        reenter_get(reenter_c, &reenter_vr, 1, &x); /* a call back into the FMU */
    }
    va_start(args, message);
    vsnprintf(buf, sizeof buf, message, args);
    va_end(args);
    printf("LOG status=%d category=%s instance=%s: %s\n", (int)status,
           category ? category : "", name ? name : "", buf);
    fflush(stdout);
    if (waiting_logger && name && strcmp(name, "A") == 0) {
        waiting_logger = 0; /* only the first message */
        wait_for_b();
    }
}

#define GET(f) f##TYPE *f = (f##TYPE *)dlsym(lib, #f); \
    if (!f) { printf("missing %s\n", #f); return 1; }

/* The pair scenario: instantiate the FMU in `dir` (binary ID.so), run 20 s
   and print reps/t_exhausted/fit/M_load where it has them. */
static int run_other(const char *dir, const char *id, fmi2CallbackFunctions *cb,
                     fmi2Component *out, void **out_lib);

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

/* The concurrent scenario's second thread: a rejected value on instance A,
   whose error message goes to the logger above. */
struct bad_call {
    fmi2SetRealTYPE *set_real;
    fmi2Component a;
    fmi2ValueReference vr;
    fmi2Real value;
    fmi2Status status;
};

/* The race scenario: two other FMUs instantiated and run from two threads. */
struct other_run {
    const char *dir, *id;
    fmi2CallbackFunctions *cb;
    fmi2Component c;
    void *lib;
    int result;
};

static void *run_other_thread(void *arg) {
    struct other_run *r = (struct other_run *)arg;
    r->result = run_other(r->dir, r->id, r->cb, &r->c, &r->lib);
    return NULL;
}

static void *call_a(void *arg) {
    struct bad_call *call = (struct bad_call *)arg;
    call->status = call->set_real(call->a, &call->vr, 1, &call->value);
    return NULL;
}

static int run_scenario(int argc, char **argv, const char *scenario) {
    char lib_path[4096], resources[4096], guid[256] = "";
    void *lib;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    fmi2ValueReference vr_m, vr_reps, vr_t, vr_fit_min, vr_valid;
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
    GET(fmi2GetInteger) GET(fmi2GetBoolean) GET(fmi2SetString) GET(fmi2Reset)
    GET(fmi2Terminate) GET(fmi2FreeInstance) GET(fmi2SetFMUstate) GET(fmi2CancelStep)
    GET(fmi2GetDirectionalDerivative) GET(fmi2SetDebugLogging)
    vr_m = vr_of(argv[1], "m");
    vr_reps = vr_of(argv[1], "reps");
    vr_t = vr_of(argv[1], "t_exhausted");
    vr_fit_min = vr_of(argv[1], "fit_min");
    vr_valid = vr_of(argv[1], "valid");
    if (argc > 2 && strcmp(argv[2], "-") != 0) snprintf(guid, sizeof guid, "%s", argv[2]);
    else if (!guid_of(argv[1], guid, sizeof guid)) { printf("no guid\n"); return 1; }
    c = fmi2Instantiate(strcmp(scenario, "concurrent") == 0 ? "A" : "c_host",
                        fmi2CoSimulation, guid, resources, &cb, fmi2False, fmi2False);
    if (strcmp(scenario, "instantiate") == 0) {
        char line[8192];
        FILE *maps = fopen("/proc/self/maps", "r");
        printf("INSTANTIATE %s\n", c ? "ok" : "failed");
        while (maps && fgets(line, sizeof line, maps)) { /* the libpython loaded */
            char *p = strstr(line, " /");
            if (p && strstr(p, "libpython")) { printf("LIBPYTHON %s", p + 1); break; }
        }
        if (maps) fclose(maps);
        if (c) fmi2FreeInstance(c);
    } else if (!c) {
        printf("instantiate failed\n");
        return 1;
    } else if (strcmp(scenario, "run") == 0) {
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
    } else if (strcmp(scenario, "reject") == 0) {
        static const char *const names[] = {
            "SetReal-NULL-values", "GetReal-NULL-values", "SetString-NULL-string",
            "SetFMUstate-unknown", "CancelStep", "GetDirectionalDerivative",
        };
        fmi2String no_string[1] = {NULL};
        fmi2Real out[1] = {0.0};
        int unknown_state = 0;
        size_t k;
        for (k = 0; k < sizeof names / sizeof names[0]; k++) {
            fmi2Boolean valid_before = -1, valid_after = -1;
            fmi2Reset(c);
            fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0);
            fmi2EnterInitializationMode(c);
            fmi2ExitInitializationMode(c);
            fmi2GetBoolean(c, &vr_valid, 1, &valid_before);
            switch (k) {
            case 0: st = fmi2SetReal(c, &vr_m, 1, NULL); break;
            case 1: st = fmi2GetReal(c, &vr_t, 1, NULL); break;
            case 2: st = fmi2SetString(c, &vr_m, 1, no_string); break;
            case 3: st = fmi2SetFMUstate(c, (fmi2FMUstate)&unknown_state); break;
            case 4: st = fmi2CancelStep(c); break;
            default:
                st = fmi2GetDirectionalDerivative(c, &vr_t, 1, &vr_m, 1, &m, out);
                break;
            }
            fmi2GetBoolean(c, &vr_valid, 1, &valid_after);
            printf("REJECT %s status=%d valid_before=%d valid=%d step=%d\n", names[k],
                   (int)st, (int)valid_before, (int)valid_after,
                   (int)fmi2DoStep(c, 0.0, 1.0, fmi2True));
            fflush(stdout);
        }
        fmi2FreeInstance(c);
    } else if (strcmp(scenario, "concurrent") == 0) {
        pthread_t thread;
        struct bad_call call;
        fmi2Component b = fmi2Instantiate("B", fmi2CoSimulation, guid, resources, &cb,
                                          fmi2False, fmi2False);
        if (!b) { printf("instantiate failed\n"); return 1; }
        fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0);
        fmi2EnterInitializationMode(c);
        call.set_real = fmi2SetReal;
        call.a = c;
        call.vr = vr_fit_min;
        call.value = bad;
        call.status = fmi2OK;
        waiting_logger = 1;
        if (pthread_create(&thread, NULL, call_a, &call) != 0) {
            printf("pthread_create failed\n");
            return 1;
        }
        pthread_mutex_lock(&lock);      /* until A's logger has been called */
        while (!logger_entered) pthread_cond_wait(&changed, &lock);
        pthread_mutex_unlock(&lock);
        st = fmi2GetReal(b, &vr_t, 1, &t_exh);
        pthread_mutex_lock(&lock);
        b_call_done = 1;
        pthread_cond_broadcast(&changed);
        pthread_mutex_unlock(&lock);
        pthread_join(thread, NULL);
        printf("CONCURRENT a_status=%d b_status=%d logger=%s\n", (int)call.status, (int)st,
               logger_result);
        fmi2FreeInstance(b);
        fmi2FreeInstance(c);
    } else if (strcmp(scenario, "freeing") == 0) {
        /* held messages (flushed after the GIL is released) and a message of
           the bridge's own that invalidates: the logger frees the instance */
        fmi2Component c2;
        fmi2Status set, cancel;
        fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0);
        fmi2EnterInitializationMode(c);
        fmi2SetDebugLogging(c, fmi2True, 0, NULL);
        freeing_free = fmi2FreeInstance;
        freeing_c = c;
        set = fmi2SetReal(c, &vr_fit_min, 1, &bad);
        c2 = fmi2Instantiate("c_host", fmi2CoSimulation, guid, resources, &cb, fmi2False,
                             fmi2False);
        freeing_c = c2;
        cancel = c2 ? fmi2CancelStep(c2) : fmi2Fatal;
        printf("FREEING set=%d cancel=%d calls=%d after=%d\n", (int)set, (int)cancel,
               freeing_calls, (int)fmi2DoStep(c, 0.0, 1.0, fmi2True));
    } else if (strcmp(scenario, "reenter") == 0) {
        fmi2Boolean valid = fmi2True;
        fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0);
        fmi2EnterInitializationMode(c);
        reenter_get = fmi2GetReal;
        reenter_c = c;
        reenter_vr = vr_t;
        {
            fmi2Status set = fmi2SetReal(c, &vr_fit_min, 1, &bad);
            fmi2Status exit_ = fmi2ExitInitializationMode(c);
            st = fmi2DoStep(c, 0.0, 1.0, fmi2True);
            reenter_get = NULL;
            fmi2GetBoolean(c, &vr_valid, 1, &valid);
            printf("REENTER set=%d exit=%d step=%d valid=%d logger_calls=%d\n", (int)set,
                   (int)exit_, (int)st, (int)valid, reenter_calls);
        }
        fmi2FreeInstance(c);
    } else if (strcmp(scenario, "hardening") == 0) {
        GET(fmi2GetFMUstate) GET(fmi2SerializedFMUstateSize) GET(fmi2SerializeFMUstate)
        GET(fmi2DeSerializeFMUstate) GET(fmi2FreeFMUstate)
        fmi2FMUstate state = NULL, other = NULL;
        fmi2Byte small[8], random_bytes[64], *full;
        size_t size = 0, k;
        fmi2Boolean valid = fmi2False;
        double garbage[64];
        fmi2Component none;
        memset(garbage, 0xA5, sizeof garbage); /* not zeros: no magic by luck */
        fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0);
        fmi2EnterInitializationMode(c);
        fmi2SetReal(c, &vr_m, 1, &m);
        fmi2ExitInitializationMode(c);
        fmi2DoStep(c, 0.0, 1.0, fmi2True);
        /* a pointer that is no instance: an error, no crash */
        printf("GARBAGE step=%d get=%d status=%d\n",
               (int)fmi2DoStep((fmi2Component)garbage, 0.0, 1.0, fmi2True),
               (int)fmi2GetReal((fmi2Component)garbage, &vr_t, 1, &t_exh),
               (int)fmi2SetupExperiment((fmi2Component)(garbage + 7), fmi2False, 0, 0,
                                        fmi2False, 0));
        fmi2FreeInstance((fmi2Component)garbage); /* ignored */
        fmi2GetFMUstate(c, &state);
        fmi2SerializedFMUstateSize(c, state, &size);
        st = fmi2SerializeFMUstate(c, state, small, sizeof small);
        fmi2GetBoolean(c, &vr_valid, 1, &valid);
        printf("SMALL status=%d valid=%d step=%d\n", (int)st, (int)valid,
               (int)fmi2DoStep(c, 1.0, 1.0, fmi2True));
        full = (fmi2Byte *)malloc(size);
        fmi2SerializeFMUstate(c, state, full, size);
        srand(15);
        for (k = 0; k < sizeof random_bytes; k++) random_bytes[k] = (fmi2Byte)(rand() & 0xff);
        st = fmi2DeSerializeFMUstate(c, random_bytes, sizeof random_bytes, &other);
        fmi2GetBoolean(c, &vr_valid, 1, &valid);
        printf("RANDOM status=%d state=%s valid=%d step=%d\n", (int)st,
               other ? "set" : "null", (int)valid, (int)fmi2DoStep(c, 2.0, 1.0, fmi2True));
        st = fmi2DeSerializeFMUstate(c, full, size / 2, &other);
        fmi2GetBoolean(c, &vr_valid, 1, &valid);
        printf("HALF status=%d state=%s valid=%d step=%d\n", (int)st,
               other ? "set" : "null", (int)valid, (int)fmi2DoStep(c, 3.0, 1.0, fmi2True));
        st = fmi2DeSerializeFMUstate(c, full, size, &other);
        printf("WHOLE status=%d set=%d", (int)st, (int)fmi2SetFMUstate(c, other));
        st = fmi2DoStep(c, 1.0, 1.0, fmi2True); /* from the saved time */
        printf(" step=%d\n", (int)st);
        fmi2FreeFMUstate(c, &other);
        fmi2FreeFMUstate(c, &state);
        free(full);
        fmi2Reset(c);
        st = fmi2SetupExperiment(c, fmi2False, 0, -1.0, fmi2False, 0);
        printf("START status=%d\n", (int)st);
        fmi2FreeInstance(c);
        none = fmi2Instantiate("uri", fmi2CoSimulation, guid, "http://example.org/resources",
                               &cb, fmi2False, fmi2False);
        printf("URI %s\n", none ? "instantiated" : "refused");
        if (none) fmi2FreeInstance(none);
        none = fmi2Instantiate("uri", fmi2CoSimulation, guid, "resources", &cb, fmi2False,
                               fmi2False);
        printf("RELATIVE %s\n", none ? "instantiated" : "refused");
        if (none) fmi2FreeInstance(none);
    } else if (strcmp(scenario, "race") == 0) {
        /* two builds loaded at the same moment from two threads (the
           modules' swap is serialized): each runs its own code */
        struct other_run runs[2];
        pthread_t threads[2];
        int k;
        if (argc < 8) { printf("race needs DIR2 ID2 DIR3 ID3\n"); return 2; }
        for (k = 0; k < 2; k++) {
            runs[k].dir = argv[4 + 2 * k];
            runs[k].id = argv[5 + 2 * k];
            runs[k].cb = &cb;
            runs[k].c = NULL;
            runs[k].lib = NULL;
            runs[k].result = 1;
            pthread_create(&threads[k], NULL, run_other_thread, &runs[k]);
        }
        for (k = 0; k < 2; k++) pthread_join(threads[k], NULL);
        for (k = 0; k < 2; k++) {
            if (runs[k].result != 0) return 1;
            ((fmi2FreeInstanceTYPE *)dlsym(runs[k].lib, "fmi2FreeInstance"))(runs[k].c);
            dlclose(runs[k].lib);
        }
        fmi2FreeInstance(c);
    } else if (strcmp(scenario, "calls") == 0) {
        /* A stop time before the start, the calls after that fmi2Error, a
           Real set on the Integer `mode` and an Integer read of a Real. */
        fmi2ValueReference vr_mode = (fmi2ValueReference)vr_of(argv[1], "mode");
        fmi2Real one = 1.0;
        fmi2Integer got = 0;
        fmi2Status setup, again, enter, set, exit_;
        setup = fmi2SetupExperiment(c, fmi2False, 0, 10.0, fmi2True, 5.0);
        again = fmi2SetupExperiment(c, fmi2False, 0, 0.0, fmi2False, 0);
        enter = fmi2EnterInitializationMode(c);
        set = fmi2SetReal(c, &vr_m, 1, &m);
        exit_ = fmi2ExitInitializationMode(c);
        printf("ERRORSTATE setup=%d again=%d enter=%d set=%d exit=%d\n", (int)setup,
               (int)again, (int)enter, (int)set, (int)exit_);
        fmi2Reset(c);
        setup = fmi2SetupExperiment(c, fmi2False, 0, 10.0, fmi2True, 20.0);
        enter = fmi2EnterInitializationMode(c);
        set = fmi2SetReal(c, &vr_mode, 1, &one);
        printf("TYPES setup=%d enter=%d setreal_mode=%d\n", (int)setup, (int)enter,
               (int)set);
        fmi2Reset(c);
        printf("TYPES getinteger_m=%d\n", (int)fmi2GetInteger(c, &vr_m, 1, &got));
        fflush(stdout);
        fmi2FreeInstance(c);
    } else if (strcmp(scenario, "pair") == 0) {
        fmi2Component other = NULL;
        void *other_lib = NULL;
        if (argc < 6) { printf("pair needs DIR2 ID2\n"); return 2; }
        if (run_other(argv[4], argv[5], &cb, &other, &other_lib) != 0) return 1;
        fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0);
        fmi2EnterInitializationMode(c);
        fmi2SetReal(c, &vr_m, 1, &m);
        fmi2ExitInitializationMode(c);
        st = fmi2DoStep(c, 0.0, 20.0, fmi2True);
        fmi2GetReal(c, &vr_fit_min, 1, &t_exh);
        {
            fmi2ValueReference vr_fit = (fmi2ValueReference)vr_of(argv[1], "fit");
            fmi2Real fit = 0.0;
            fmi2GetReal(c, &vr_fit, 1, &fit);
            printf("FIRST status=%d fit=%.17g\n", (int)st, fit);
        }
        fmi2FreeInstance(c);
        {
            fmi2FreeInstanceTYPE *free_other =
                (fmi2FreeInstanceTYPE *)dlsym(other_lib, "fmi2FreeInstance");
            free_other(other);
            dlclose(other_lib);
        }
    } else {
        printf("unknown scenario %s\n", scenario);
        return 2;
    }
    if (dlclose(lib) != 0) { printf("dlclose failed: %s\n", dlerror()); return 1; }
    printf("UNLOADED mappings=%d\n", mappings_of("/binaries/linux64/LumbarExtensor.so"));
    return 0;
}

/* The scenario argument may name several, comma-separated ("run,reject"):
 * each loads, runs and unloads the FMU in turn in this one process, after a
 * line "SCENARIO <name>" (so a run under valgrind pays the embedded Python's
 * start once); the first that fails ends the host with its status. */
int main(int argc, char **argv) {
    char list[1024], *name, *comma;
    int status = 0, several;
    if (argc < 2) return 2;
    snprintf(list, sizeof list, "%s", argc > 3 ? argv[3] : "run");
    several = strchr(list, ',') != NULL;
    setvbuf(stdout, NULL, _IOLBF, 0);   /* in order with valgrind's stderr */
    for (name = list; status == 0 && name; name = comma ? comma + 1 : NULL) {
        comma = strchr(name, ',');
        if (comma) *comma = '\0';
        if (several) printf("SCENARIO %s\n", name);
        status = run_scenario(argc, argv, name);
    }
    return status;
}

static int run_other(const char *dir, const char *id, fmi2CallbackFunctions *cb,
                     fmi2Component *out, void **out_lib) {
    char lib_path[4096], resources[4096], guid[256];
    void *lib;
    fmi2Component c;
    fmi2Status st;
    fmi2Real m = 39.0, fit = 0.0;
    int vr_m = vr_of(dir, "m"), vr_fit = vr_of(dir, "fit");
    snprintf(lib_path, sizeof lib_path, "%s/binaries/linux64/%s.so", dir, id);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    lib = dlopen(lib_path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { printf("dlopen failed: %s\n", dlerror()); return 1; }
    GET(fmi2Instantiate) GET(fmi2SetupExperiment) GET(fmi2EnterInitializationMode)
    GET(fmi2ExitInitializationMode) GET(fmi2DoStep) GET(fmi2SetReal) GET(fmi2GetReal)
    if (!guid_of(dir, guid, sizeof guid)) { printf("no guid\n"); return 1; }
    c = fmi2Instantiate("other", fmi2CoSimulation, guid, resources, cb, fmi2False,
                        fmi2False);
    if (!c) { printf("OTHER instantiate failed\n"); return 1; }
    fmi2SetupExperiment(c, fmi2False, 0, 0, fmi2False, 0);
    fmi2EnterInitializationMode(c);
    if (vr_m >= 0) {
        fmi2ValueReference vr = (fmi2ValueReference)vr_m;
        fmi2SetReal(c, &vr, 1, &m);
    }
    fmi2ExitInitializationMode(c);
    st = fmi2DoStep(c, 0.0, 20.0, fmi2True);
    if (vr_fit >= 0) {
        fmi2ValueReference vr = (fmi2ValueReference)vr_fit;
        fmi2GetReal(c, &vr, 1, &fit);
    }
    printf("OTHER status=%d fit=%.17g\n", (int)st, fit);
    *out = c;
    *out_lib = lib;
    return 0;
}
