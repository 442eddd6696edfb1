/*
 * A scripted FMI 2.0 co-simulation host in C99: loads one FMU's binary
 * (dlopen on Linux, LoadLibrary on Windows), runs the commands of a script
 * and prints every result in full precision (%.17g), so that two builds of
 * this host (linux64 and win64, the latter run under wine) and two FMUs
 * (the native one and its Python twin) can be compared line by line.
 *
 * usage: fmu_script <extracted FMU dir> <model identifier> [script file]
 *        (no script file: the script is read from stdin)
 *
 * One command a line, words separated by blanks, '#' starts a comment.
 * Each command prints "CALL <command>", then the messages the FMU logged
 * during it ("LOG status=S category=C instance=I: text"), then its result
 * ("-> <status>[ name=value ...]"; "STEP t=T -> ..." lines for run).
 *
 * tests/c_host/host.c is the other C host: the Python FMU's Linux bridge
 * only (libpython, the GIL, a logger that calls back); this one is for any
 * FMU of the project, native or Python, on linux64 and win64.
 *
 * This file holds the commands and the script runner; fmu_script_base.c
 * (fmu_script.h) loads the FMU and reads and writes its values.
 *
 *   instantiate [NAME [GUID [RESOURCES [me|nocb|nolog|noalloc]]]]
 *               GUID and RESOURCES: '-' the FMU's own, NULL, or the text;
 *               prints ok or null
 *   free | reset | terminate | enter | exit | cancel
 *   setup START [STOP|-] [TOLERANCE|-]
 *   debug on|off [CATEGORY...]
 *   set SPEC VALUE [SPEC VALUE ...]   one setter call a pair
 *   get SPEC [SPEC ...]               one getter call a variable
 *   getnull SPEC                      the getter with a NULL values array
 *   getall                            every variable, with its own getter
 *   step H | stepat T H               fmi2DoStep from the host's time / T
 *   run N H SPEC...                   N steps of H, the variables after each
 *   getstate K | setstate K|NULL|GARBAGE | freestate K|NULL
 *   getstatenull                      fmi2GetFMUstate(c, NULL)
 *   serialize K [SMALL]               bytes of state K into buffer K
 *   deserialize K [half|random N|flip I|zero N]  buffer K into state K
 *   dirder OUT IN | inder SPEC ORDER VALUE | outder SPEC ORDER
 *   version | types
 *   unload | load
 *   loadcycles N   N times: load, instantiate, one step, free, unload
 *   instcycles N   N times: instantiate, one step, free
 *   rss            the process's resident memory in KiB (0 if unknown)
 *   locale NAME    setlocale(LC_ALL, NAME), as a host application may; the
 *                  host's own numbers keep '.', the FMU's messages must too
 *   threads N ... end   the block once serially, then in N threads at once
 *                  (each with its own instance); prints whether every
 *                  thread's output equals the serial one, then that output
 *
 * SPEC is a variable's name, TYPE@name (another type's call on that
 * variable's valueReference, TYPE one of R I B S) or TYPE:VR (any value
 * reference); TYPE:NULL passes a NULL valueReference array.  VALUE: a
 * number, nan, inf, -inf, true, false, NULL (a NULL values array) or text.
 * A command prefixed with @NULL or @GARBAGE passes a NULL or a garbage
 * instance pointer instead of the instance.
 */
#include "fmu_script.h"

/* --- commands ----------------------------------------------------------------- */

static double garbage[64];

static int instantiate(Context *x, int argc, char **argv) {
    const char *name = argc > 1 ? argv[1] : "fmu_script";
    const char *g = argc > 2 ? argv[2] : "-", *r = argc > 3 ? argv[3] : "-";
    const char *how = argc > 4 ? argv[4] : "";
    fmi2CallbackFunctions cb = x->callbacks;
    fmi2Type type = strcmp(how, "me") ? fmi2CoSimulation : fmi2ModelExchange;
    if (x->c) { say(x, "CALL instantiate -> host error: free the instance first\n"); return -1; }
    if (!strcmp(how, "nolog")) cb.logger = NULL;
    if (!strcmp(how, "noalloc")) cb.allocateMemory = NULL;
    x->callbacks = cb;
    x->c = x->api->fmi2Instantiate(
        name, type, !strcmp(g, "NULL") ? NULL : !strcmp(g, "-") ? guid : g,
        !strcmp(r, "NULL") ? NULL : !strcmp(r, "-") ? resources_uri : r,
        strcmp(how, "nocb") ? &x->callbacks : NULL, fmi2False, fmi2False);
    x->t = 0.0;
    say(x, "-> %s\n", x->c ? "ok" : "null");
    return 0;
}

static void free_slot(Context *x, int k) {
    if (x->states[k] && x->c) x->api->fmi2FreeFMUstate(x->c, &x->states[k]);
    x->states[k] = NULL;
    free(x->bytes[k]);
    x->bytes[k] = NULL;
    x->n_bytes[k] = 0;
}

static int slot_of(const char *s) {
    int k = s ? atoi(s) : 0;
    return k >= 0 && k < N_SLOTS ? k : 0;
}

static int one_step_cycle(Context *x) {
    x->c = x->api->fmi2Instantiate("cycle", fmi2CoSimulation, guid, resources_uri,
                                   &x->callbacks, fmi2False, fmi2False);
    if (!x->c) return -1;
    x->api->fmi2SetupExperiment(x->c, fmi2False, 0, 0.0, fmi2False, 0);
    x->api->fmi2EnterInitializationMode(x->c);
    x->api->fmi2ExitInitializationMode(x->c);
    if (x->api->fmi2DoStep(x->c, 0.0, 0.5, fmi2True) > fmi2Warning) return -1;
    x->api->fmi2FreeInstance(x->c);
    x->c = NULL;
    return 0;
}

static long rss_kib(void) {
#ifdef _WIN32
    PROCESS_MEMORY_COUNTERS pmc;
    if (!GetProcessMemoryInfo(GetCurrentProcess(), &pmc, sizeof pmc)) return 0;
    return (long)(pmc.WorkingSetSize / 1024);
#else
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (!f) return 0;
    if (fscanf(f, "%ld %ld", &pages, &resident) != 2) resident = 0;
    fclose(f);
    return resident * (sysconf(_SC_PAGESIZE) / 1024);
#endif
}

/* Each command's handler: `c` is the instance the call gets (the context's,
   or NULL/garbage after @NULL/@GARBAGE). Returns 0, or -1 for a host error
   (the script stops). */
typedef int Handler(Context *x, fmi2Component c, int argc, char **argv);

static int status_line(Context *x, fmi2Status st) {
    say(x, "-> %d\n", (int)st);
    return 0;
}

static int no_variable(Context *x, const char *name) {
    say(x, "-> host error: no variable %s\n", name);
    return -1;
}

static int h_instantiate(Context *x, fmi2Component c, int argc, char **argv) {
    (void)c;
    return instantiate(x, argc, argv);
}

static int h_free(Context *x, fmi2Component c, int argc, char **argv) {
    int k;
    (void)argc; (void)argv;
    if (c == x->c)
        for (k = 0; k < N_SLOTS; k++) free_slot(x, k);
    x->api->fmi2FreeInstance(c);
    if (c == x->c) x->c = NULL;
    say(x, "-> done\n");
    return 0;
}

static int h_strings(Context *x, fmi2Component c, int argc, char **argv) {
    const char *s = !strcmp(argv[0], "version") ? x->api->fmi2GetVersion()
                                                 : x->api->fmi2GetTypesPlatform();
    (void)c; (void)argc;
    say(x, "-> \"%s\"\n", s ? s : "(NULL)");
    return 0;
}

static int h_simple(Context *x, fmi2Component c, int argc, char **argv) {
    const char *cmd = argv[0];
    Api *f = x->api;
    (void)argc;
    if (!strcmp(cmd, "reset")) return status_line(x, f->fmi2Reset(c));
    if (!strcmp(cmd, "terminate")) return status_line(x, f->fmi2Terminate(c));
    if (!strcmp(cmd, "enter")) return status_line(x, f->fmi2EnterInitializationMode(c));
    if (!strcmp(cmd, "exit")) return status_line(x, f->fmi2ExitInitializationMode(c));
    return status_line(x, f->fmi2CancelStep(c));
}

static int h_setup(Context *x, fmi2Component c, int argc, char **argv) {
    int has_stop = argc > 2 && strcmp(argv[2], "-");
    int has_tol = argc > 3 && strcmp(argv[3], "-");
    if (argc < 2) return -1;
    x->t = parse_real(argv[1]);
    return status_line(x, x->api->fmi2SetupExperiment(
        c, has_tol ? fmi2True : fmi2False, has_tol ? parse_real(argv[3]) : 0.0, x->t,
        has_stop ? fmi2True : fmi2False, has_stop ? parse_real(argv[2]) : 0.0));
}

static int h_debug(Context *x, fmi2Component c, int argc, char **argv) {
    if (argc < 2) return -1;
    return status_line(x, x->api->fmi2SetDebugLogging(
        c, !strcmp(argv[1], "on") ? fmi2True : fmi2False, (size_t)(argc - 2),
        argc > 2 ? (const fmi2String *)(argv + 2) : NULL));
}

static int h_set(Context *x, fmi2Component c, int argc, char **argv) {
    fmi2Status st = fmi2OK;
    int k;
    for (k = 1; k + 1 < argc; k += 2) {
        Spec s;
        fmi2Status one;
        if (parse_spec(argv[k], &s)) return no_variable(x, argv[k]);
        one = set_value(x, c, &s, argv[k + 1]);
        if (one > st) st = one;
    }
    return status_line(x, st);
}

/* " name=value" for the specs argv[0..n-1] (all variables if all) into
   line; the worst status. */
static int values_text(Context *x, fmi2Component c, int n, char **argv, int all, int null,
                       char *line, size_t size, fmi2Status *worst) {
    size_t used = 0;
    int k;
    char value[512];
    line[0] = '\0';
    for (k = 0; k < n; k++) {
        Spec s;
        fmi2Status one;
        if (all) {
            s.type = variables[k].type;
            s.vr = variables[k].vr;
            s.null_vr = 0;
            s.name = variables[k].name;
        } else if (parse_spec(argv[k], &s)) {
            return no_variable(x, argv[k]);
        }
        one = get_value(x, c, &s, null, value, sizeof value);
        if (one > *worst) *worst = one;
        used += (size_t)snprintf(line + used, size - used, " %s=%s", s.name, value);
        if (used >= size) used = size - 1;
    }
    return 0;
}

static int h_get(Context *x, fmi2Component c, int argc, char **argv) {
    char line[16384];
    fmi2Status st = fmi2OK;
    int all = !strcmp(argv[0], "getall");
    if (values_text(x, c, all ? (int)n_variables : argc - 1, argv + 1, all,
                    !strcmp(argv[0], "getnull"), line, sizeof line, &st))
        return -1;
    say(x, "-> %d%s\n", (int)st, line);
    return 0;
}

static int h_step(Context *x, fmi2Component c, int argc, char **argv) {
    int at = !strcmp(argv[0], "stepat");
    double t, h;
    fmi2Status st;
    if (argc < (at ? 3 : 2)) return -1;
    t = at ? parse_real(argv[1]) : x->t;
    h = parse_real(argv[at ? 2 : 1]);
    st = x->api->fmi2DoStep(c, t, h, fmi2True);
    if (st <= fmi2Warning) x->t = t + h;
    return status_line(x, st);
}

static int h_run(Context *x, fmi2Component c, int argc, char **argv) {
    int n, i;
    double h;
    if (argc < 3) return -1;
    n = atoi(argv[1]);
    h = parse_real(argv[2]);
    say(x, "-> begin\n");
    for (i = 0; i < n; i++) {
        char line[16384], t[64];
        fmi2Status st = x->api->fmi2DoStep(c, x->t, h, fmi2True), got = fmi2OK;
        if (st <= fmi2Warning) x->t += h;
        if (values_text(x, c, argc - 3, argv + 3, 0, 0, line, sizeof line, &got)) return -1;
        if (got > fmi2Warning) st = got;
        format_real(t, sizeof t, x->t);
        say(x, "STEP t=%s -> %d%s\n", t, (int)st, line);
        if (st > fmi2Warning) break;
    }
    return 0;
}

static int h_state(Context *x, fmi2Component c, int argc, char **argv) {
    const char *cmd = argv[0];
    Api *f = x->api;
    int k = slot_of(argc > 1 ? argv[1] : NULL);
    if (!strcmp(cmd, "getstatenull")) return status_line(x, f->fmi2GetFMUstate(c, NULL));
    if (!strcmp(cmd, "getstate")) {
        if (x->states[k]) f->fmi2FreeFMUstate(c, &x->states[k]);
        x->states[k] = NULL;
        return status_line(x, f->fmi2GetFMUstate(c, &x->states[k]));
    }
    if (argc < 2) return -1;
    if (!strcmp(cmd, "setstate"))
        return status_line(x, f->fmi2SetFMUstate(
            c, !strcmp(argv[1], "NULL") ? NULL
               : !strcmp(argv[1], "GARBAGE") ? (fmi2FMUstate)(garbage + 3) : x->states[k]));
    if (!strcmp(argv[1], "NULL")) return status_line(x, f->fmi2FreeFMUstate(c, NULL));
    return status_line(x, f->fmi2FreeFMUstate(c, &x->states[k]));
}

static int h_serialize(Context *x, fmi2Component c, int argc, char **argv) {
    size_t size = 0;
    int k;
    fmi2Status st;
    if (argc < 2) return -1;
    k = slot_of(argv[1]);
    st = x->api->fmi2SerializedFMUstateSize(c, x->states[k], &size);
    if (st <= fmi2Warning) {
        size_t want = argc > 2 && !strcmp(argv[2], "SMALL") ? size / 2 : size;
        free(x->bytes[k]);
        x->bytes[k] = (fmi2Byte *)calloc(size ? size : 1, 1);
        x->n_bytes[k] = size;
        st = x->api->fmi2SerializeFMUstate(c, x->states[k], x->bytes[k], want);
    }
    say(x, "-> %d size=%lu\n", (int)st, (unsigned long)size);
    return 0;
}

/* The bytes of buffer K (or made up: random N, zero N; cut: half; one byte
   changed: flip I) into state K. */
static int h_deserialize(Context *x, fmi2Component c, int argc, char **argv) {
    const char *how = argc > 2 ? argv[2] : "";
    size_t n = argc > 3 ? (size_t)atol(argv[3]) : 0, i;
    fmi2Byte *bytes;
    fmi2Status st;
    int k;
    if (argc < 2) return -1;
    k = slot_of(argv[1]);
    if (!strcmp(how, "random") || !strcmp(how, "zero")) {
        free(x->bytes[k]);
        x->bytes[k] = (fmi2Byte *)malloc(n ? n : 1);
        x->n_bytes[k] = n;
        srand(16);
        for (i = 0; i < n; i++)
            x->bytes[k][i] = !strcmp(how, "zero") ? 0 : (fmi2Byte)(rand() & 0xff);
    }
    n = x->n_bytes[k];
    bytes = (fmi2Byte *)malloc(n ? n : 1);
    if (n) memcpy(bytes, x->bytes[k], n);
    if (!strcmp(how, "half")) n /= 2;
    if (!strcmp(how, "flip") && argc > 3 && (size_t)atol(argv[3]) < n) bytes[atol(argv[3])] ^= 0x5a;
    if (x->states[k]) x->api->fmi2FreeFMUstate(c, &x->states[k]);
    x->states[k] = NULL;
    st = x->api->fmi2DeSerializeFMUstate(c, bytes, n, &x->states[k]);
    free(bytes);
    say(x, "-> %d state=%s\n", (int)st, x->states[k] ? "set" : "null");
    return 0;
}

static int h_derivatives(Context *x, fmi2Component c, int argc, char **argv) {
    const char *cmd = argv[0];
    Spec a, b;
    fmi2Real seed = 1.0, d = 0.0;
    fmi2Integer order;
    if (argc < 3 || parse_spec(argv[1], &a)) return -1;
    if (!strcmp(cmd, "dirder")) {
        if (parse_spec(argv[2], &b)) return -1;
        return status_line(x, x->api->fmi2GetDirectionalDerivative(c, &a.vr, 1, &b.vr, 1,
                                                                   &seed, &d));
    }
    order = atoi(argv[2]);
    if (!strcmp(cmd, "outder"))
        return status_line(x, x->api->fmi2GetRealOutputDerivatives(c, &a.vr, 1, &order, &d));
    if (argc < 4) return -1;
    d = parse_real(argv[3]);
    return status_line(x, x->api->fmi2SetRealInputDerivatives(c, &a.vr, 1, &order, &d));
}

static int h_locale(Context *x, fmi2Component c, int argc, char **argv) {
    const char *set;
    (void)c;
    if (argc < 2) return -1;
    set = setlocale(LC_ALL, argv[1]);
    say(x, "-> %s decimal_point=%c\n", set ? "ok" : "failed", decimal_point());
    return 0;
}

static int h_rss(Context *x, fmi2Component c, int argc, char **argv) {
    (void)c; (void)argc; (void)argv;
    say(x, "-> %ld\n", rss_kib());
    return 0;
}

static int h_library(Context *x, fmi2Component c, int argc, char **argv) {
    int load = !strcmp(argv[0], "load");
    (void)c; (void)argc;
    if (x->c) { say(x, "-> host error: free the instance first\n"); return -1; }
    if (load ? api_load(x->api) : lib_close(x->api->lib)) return -1;
    if (!load) memset(x->api, 0, sizeof *x->api);
    say(x, "-> done\n");
    return 0;
}

static int h_cycles(Context *x, fmi2Component c, int argc, char **argv) {
    int n, i, loads = !strcmp(argv[0], "loadcycles");
    long first = 0;
    (void)c;
    if (argc < 2) return -1;
    if (x->c) { say(x, "-> host error: free the instance first\n"); return -1; }
    n = atoi(argv[1]);
    for (i = 0; i < n; i++) {
        if (loads && (lib_close(x->api->lib) || api_load(x->api))) {
            say(x, "-> load failed\n");
            return -1;
        }
        if (one_step_cycle(x)) { say(x, "-> cycle %d failed\n", i); return -1; }
        if (i == 9 || (n < 10 && i == 0)) first = rss_kib();
    }
    say(x, "-> done rss_after_10=%ld rss_end=%ld\n", first, rss_kib());
    return 0;
}

static const struct { const char *name; Handler *handler; } COMMANDS[] = {
    {"instantiate", h_instantiate}, {"free", h_free}, {"version", h_strings},
    {"types", h_strings}, {"reset", h_simple}, {"terminate", h_simple}, {"enter", h_simple},
    {"exit", h_simple}, {"cancel", h_simple}, {"setup", h_setup}, {"debug", h_debug},
    {"set", h_set}, {"get", h_get}, {"getnull", h_get}, {"getall", h_get}, {"step", h_step},
    {"stepat", h_step}, {"run", h_run}, {"getstate", h_state}, {"getstatenull", h_state},
    {"setstate", h_state}, {"freestate", h_state}, {"serialize", h_serialize},
    {"deserialize", h_deserialize}, {"dirder", h_derivatives}, {"inder", h_derivatives},
    {"outder", h_derivatives}, {"locale", h_locale}, {"rss", h_rss}, {"load", h_library},
    {"unload", h_library},
    {"loadcycles", h_cycles}, {"instcycles", h_cycles},
};

static int command(Context *x, int argc, char **argv) {
    fmi2Component c = x->c;
    size_t k;
    if (!strcmp(argv[0], "@NULL") || !strcmp(argv[0], "@GARBAGE")) {
        c = !strcmp(argv[0], "@NULL") ? NULL : (fmi2Component)garbage;
        argv++;
        argc--;
        if (argc < 1) return -1;
    }
    for (k = 0; k < sizeof COMMANDS / sizeof COMMANDS[0]; k++)
        if (!strcmp(argv[0], COMMANDS[k].name)) return COMMANDS[k].handler(x, c, argc, argv);
    say(x, "-> host error: unknown command\n");
    return -1;
}

/* --- scripts -------------------------------------------------------------------- */

#define MAX_WORDS 64

/* The next word of *cursor (NULL at the end), cut off in place: strtok's
   hidden state is shared by all threads, and the threads command runs
   lines in several at once. */
static char *next_word(char **cursor, const char *separators) {
    char *start = *cursor + strspn(*cursor, separators), *end;
    if (*start == '\0') return NULL;
    end = start + strcspn(start, separators);
    *cursor = *end ? end + 1 : end;
    *end = '\0';
    return start;
}

static int run_line(Context *x, const char *text) {
    char line[4096], *words[MAX_WORDS], *p, *cursor = line;
    int n = 0;
    snprintf(line, sizeof line, "%s", text);
    if ((p = strchr(line, '#')) != NULL) *p = '\0';
    while (n < MAX_WORDS && (p = next_word(&cursor, " \t\r\n")) != NULL)
        words[n++] = p;
    if (n == 0) return 0;
    {
        char echo[4096] = "";
        size_t used = 0;
        int k;
        for (k = 0; k < n; k++) {
            used += (size_t)snprintf(echo + used, sizeof echo - used, k ? " %s" : "%s", words[k]);
            if (used >= sizeof echo) used = sizeof echo - 1;
        }
        say(x, "CALL %s\n", echo);
    }
    return command(x, n, words);
}

typedef struct {
    Context context;
    char **lines;
    int n_lines;
    int result;
} Block;

static void block_init(Block *b, Api *api, char **lines, int n, Buffer *out) {
    memset(b, 0, sizeof *b);
    b->context.api = api;
    b->context.out = out;
    b->context.callbacks.logger = log_message;
    b->context.callbacks.allocateMemory = calloc;
    b->context.callbacks.freeMemory = free;
    b->context.callbacks.componentEnvironment = &b->context;
    b->lines = lines;
    b->n_lines = n;
}

static void block_end(Block *b) {
    int k;
    for (k = 0; k < N_SLOTS; k++) free_slot(&b->context, k);
    if (b->context.c) b->context.api->fmi2FreeInstance(b->context.c);
    b->context.c = NULL;
}

static void block_run(Block *b) {
    int i;
    b->result = 0;
    for (i = 0; i < b->n_lines && b->result == 0; i++)
        b->result = run_line(&b->context, b->lines[i]);
    block_end(b);
}

#ifdef _WIN32
static DWORD WINAPI block_thread(LPVOID arg) { block_run((Block *)arg); return 0; }
#else
static void *block_thread(void *arg) { block_run((Block *)arg); return NULL; }
#endif

#define MAX_THREADS 16

static int run_threads(Api *api, int n, char **lines, int n_lines) {
    Buffer serial = {NULL, 0, 0}, outs[MAX_THREADS];
    Block blocks[MAX_THREADS + 1];
    int i, identical = 1, failed = 0;
#ifdef _WIN32
    HANDLE threads[MAX_THREADS];
#else
    pthread_t threads[MAX_THREADS];
#endif
    if (n < 1 || n > MAX_THREADS) return -1;
    memset(outs, 0, sizeof outs);
    block_init(&blocks[MAX_THREADS], api, lines, n_lines, &serial);
    block_run(&blocks[MAX_THREADS]);
    for (i = 0; i < n; i++) block_init(&blocks[i], api, lines, n_lines, &outs[i]);
    for (i = 0; i < n; i++) {
#ifdef _WIN32
        threads[i] = CreateThread(NULL, 0, block_thread, &blocks[i], 0, NULL);
        if (!threads[i]) return -1;
#else
        if (pthread_create(&threads[i], NULL, block_thread, &blocks[i])) return -1;
#endif
    }
    for (i = 0; i < n; i++) {
#ifdef _WIN32
        WaitForSingleObject(threads[i], INFINITE);
        CloseHandle(threads[i]);
#else
        pthread_join(threads[i], NULL);
#endif
        failed |= blocks[i].result;
        if (!outs[i].text || !serial.text || strcmp(outs[i].text, serial.text)) identical = 0;
    }
    printf("-> %d identical=%d lines=%d\n", failed || blocks[MAX_THREADS].result ? 3 : 0,
           identical, n_lines);
    printf("%s", serial.text ? serial.text : "");
    printf("END threads\n");
    fflush(stdout);
    free(serial.text);
    for (i = 0; i < n; i++) {
        if (!identical && outs[i].text) printf("THREAD %d OUTPUT\n%sEND thread\n", i, outs[i].text);
        free(outs[i].text);
    }
    return failed;
}

int main(int argc, char **argv) {
    Api api;
    Block main_block;
    char *text, **lines = NULL, *p, *cursor;
    int n_lines = 0, i, result = 0;
    if (argc < 3) {
        fprintf(stderr, "usage: fmu_script FMU_DIR MODEL_IDENTIFIER [SCRIPT]\n");
        return 2;
    }
    snprintf(fmu_dir, sizeof fmu_dir, "%s", argv[1]);
    snprintf(lib_path, sizeof lib_path, "%s/binaries/%s/%s%s", fmu_dir, PLATFORM, argv[2],
             LIB_SUFFIX);
    /* file:///abs/path/resources, or file:///Z:/path/resources for a drive path */
    snprintf(resources_uri, sizeof resources_uri, "file://%s%s/resources",
             fmu_dir[0] == '/' ? "" : "/", fmu_dir);
    for (p = resources_uri; *p; p++) if (*p == '\\') *p = '/';
    memset(garbage, 0xA5, sizeof garbage);
    if (read_model_description()) return 1;
    if (argc > 3) text = read_file(argv[3]);
    else {
        size_t size = 0, cap = 65536, got;
        text = (char *)malloc(cap);
        while (text && (got = fread(text + size, 1, cap - size - 1, stdin)) > 0) {
            size += got;
            if (size + 1 >= cap) text = (char *)realloc(text, cap *= 2);
        }
        if (text) text[size] = '\0';
    }
    if (!text) { printf("no script\n"); return 1; }
    for (cursor = text; (p = next_word(&cursor, "\n")) != NULL;) {
        lines = (char **)realloc(lines, (size_t)(n_lines + 1) * sizeof *lines);
        lines[n_lines++] = p;
    }
    if (api_load(&api)) return 1;
    printf("HOST %s %s\n", PLATFORM, argv[2]);
    block_init(&main_block, &api, NULL, 0, NULL);
    for (i = 0; i < n_lines && result == 0; i++) {
        char first[32] = "";
        int n;
        if (sscanf(lines[i], "%31s %d", first, &n) == 2 && !strcmp(first, "threads")) {
            int start = ++i;
            while (i < n_lines && strncmp(lines[i], "end", 3)) i++;
            if (main_block.context.c) {
                printf("threads: free the instance first\n");
                result = 1;
                break;
            }
            printf("CALL threads %d\n", n);
            result = run_threads(&api, n, lines + start, i - start);
            continue;
        }
        result = run_line(&main_block.context, lines[i]);
    }
    block_end(&main_block);
    if (api.lib && lib_close(api.lib)) { printf("unload failed\n"); result = 1; }
    printf("DONE %s\n", result ? "with a host error" : "ok");
    free(lines);
    free(text);
    free(variables);
    return result ? 1 : 0;
}
