/* fmu_script_base.c -- the scripted FMI 2.0 host's plumbing (fmu_script.h):
 * the FMU's functions, its model description, the output and values. */
#include "fmu_script.h"

/* --- the FMU's functions ---------------------------------------------------- */



char lib_path[4400], fmu_dir[4096], resources_uri[4200], guid[256];

int api_load(Api *api) {
    memset(api, 0, sizeof *api);
    api->lib = lib_open(lib_path);
    if (!api->lib) {
        printf("LOAD failed %s: %s\n", lib_path, lib_error());
        return -1;
    }
#define LOOKUP(f)                                                  \
    api->f = (f##TYPE *)lib_symbol(api->lib, #f);                  \
    if (!api->f) { printf("LOAD missing %s\n", #f); return -1; }
    FMI2_FUNCTIONS(LOOKUP)
#undef LOOKUP
    return 0;
}

/* --- the model description (a crude scan, enough for our own FMUs) ----------- */


Variable *variables = NULL;
size_t n_variables = 0;

char *read_file(const char *path) {
    FILE *f = fopen(path, "rb");
    char *text;
    long size;
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    size = ftell(f);
    fseek(f, 0, SEEK_SET);
    text = (char *)malloc((size_t)size + 1);
    if (text && fread(text, 1, (size_t)size, f) != (size_t)size) { free(text); text = NULL; }
    if (text) text[size] = '\0';
    fclose(f);
    return text;
}

static int attribute(const char *from, const char *end, const char *key, char *out,
                     size_t size) {
    const char *p = strstr(from, key), *q;
    if (!p || (end && p > end)) return 0;
    p += strlen(key);
    q = strchr(p, '"');
    if (!q || (size_t)(q - p) >= size) return 0;
    memcpy(out, p, (size_t)(q - p));
    out[q - p] = '\0';
    return 1;
}

int read_model_description(void) {
    char path[4200], number[32];
    char *text, *p;
    snprintf(path, sizeof path, "%s/modelDescription.xml", fmu_dir);
    text = read_file(path);
    if (!text) { printf("no %s\n", path); return -1; }
    if (!attribute(text, NULL, " guid=\"", guid, sizeof guid)) { free(text); return -1; }
    for (p = strstr(text, "<ScalarVariable"); p; p = strstr(p + 1, "<ScalarVariable")) {
        const char *close = strstr(p, "</ScalarVariable>");
        Variable v;
        const char *t;
        if (!close) break;
        memset(&v, 0, sizeof v);
        if (!attribute(p, close, " name=\"", v.name, sizeof v.name) ||
            !attribute(p, close, "valueReference=\"", number, sizeof number))
            continue;
        v.vr = (fmi2ValueReference)strtoul(number, NULL, 10);
        for (t = p; t < close && *t; t++) {
            if (*t != '<' || t == p) continue;
            if (!strncmp(t, "<Real", 5)) v.type = 'R';
            else if (!strncmp(t, "<Integer", 8) || !strncmp(t, "<Enumeration", 12)) v.type = 'I';
            else if (!strncmp(t, "<Boolean", 8)) v.type = 'B';
            else if (!strncmp(t, "<String", 7)) v.type = 'S';
            if (v.type) break;
        }
        variables = (Variable *)realloc(variables, (n_variables + 1) * sizeof *variables);
        variables[n_variables++] = v;
    }
    free(text);
    return 0;
}

/* --- output: stdout, or a buffer per thread ------------------------------------ */




void say(Context *x, const char *format, ...) {
    va_list args;
    va_start(args, format);
    if (x && x->out) {
        Buffer *b = x->out;
        char line[8192];
        int n = vsnprintf(line, sizeof line, format, args);
        size_t len = n < 0 ? 0 : (size_t)n >= sizeof line ? sizeof line - 1 : (size_t)n;
        if (b->length + len + 1 > b->size) {
            b->size = 2 * (b->length + len + 1);
            b->text = (char *)realloc(b->text, b->size);
        }
        memcpy(b->text + b->length, line, len + 1);
        b->length += len;
    } else {
        vprintf(format, args);
        fflush(stdout);
    }
    va_end(args);
}

void log_message(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    char text[4096];
    va_list args;
    va_start(args, message);
    if (message) vsnprintf(text, sizeof text, message, args);
    else snprintf(text, sizeof text, "(NULL message)");
    va_end(args);
    say((Context *)env, "LOG status=%d category=%s instance=%s: %s\n", (int)status,
        category ? category : "(NULL)", name ? name : "(NULL)", text);
}

/* --- values ------------------------------------------------------------------- */

/* The host's own numbers use '.' whatever locale the script sets (the
   locale command is there to see whether the FMU's messages do too). */
char decimal_point(void) {
    const char *p = localeconv()->decimal_point;
    return p && p[0] ? p[0] : '.';
}

void format_real(char *out, size_t size, double v) {
    char point = decimal_point(), *p;
    if (isnan(v)) snprintf(out, size, "nan");
    else if (isinf(v)) snprintf(out, size, v > 0 ? "inf" : "-inf");
    else snprintf(out, size, "%.17g", v);
    if (point != '.' && (p = strchr(out, point)) != NULL) *p = '.';
}

double parse_real(const char *s) {
    char text[128], *p;
    if (!strcmp(s, "nan")) return NAN;
    if (!strcmp(s, "-nan")) return -NAN;
    if (!strcmp(s, "inf")) return INFINITY;
    if (!strcmp(s, "-inf")) return -INFINITY;
    snprintf(text, sizeof text, "%s", s);
    if ((p = strchr(text, '.')) != NULL) *p = decimal_point();
    return strtod(text, NULL);
}


int parse_spec(const char *text, Spec *spec) {
    size_t k;
    const char *name = text;
    memset(spec, 0, sizeof *spec);
    spec->name = text;
    if (text[0] && text[1] == ':') {
        spec->type = text[0];
        if (!strcmp(text + 2, "NULL")) spec->null_vr = 1;
        else spec->vr = (fmi2ValueReference)strtoul(text + 2, NULL, 10);
        return strchr("RIBS", spec->type) ? 0 : -1;
    }
    if (text[0] && text[1] == '@') {
        spec->type = text[0];
        name = text + 2;
    }
    for (k = 0; k < n_variables; k++)
        if (!strcmp(variables[k].name, name)) {
            spec->vr = variables[k].vr;
            if (!spec->type) spec->type = variables[k].type;
            return strchr("RIBS", spec->type) ? 0 : -1;
        }
    return -1;
}

fmi2Status set_value(Context *x, fmi2Component c, const Spec *s, const char *value) {
    const fmi2ValueReference *vr = s->null_vr ? NULL : &s->vr;
    int null = !strcmp(value, "NULL");
    fmi2Real r = parse_real(value);
    fmi2Integer i = (fmi2Integer)strtol(value, NULL, 10);
    fmi2Boolean b = !strcmp(value, "true") || !strcmp(value, "1");
    fmi2String str = value;
    switch (s->type) {
    case 'R': return x->api->fmi2SetReal(c, vr, 1, null ? NULL : &r);
    case 'I': return x->api->fmi2SetInteger(c, vr, 1, null ? NULL : &i);
    case 'B': return x->api->fmi2SetBoolean(c, vr, 1, null ? NULL : &b);
    default: return x->api->fmi2SetString(c, vr, 1, null ? NULL : &str);
    }
}

/* The value as text into out (printed whatever the status). */
fmi2Status get_value(Context *x, fmi2Component c, const Spec *s, int null, char *out,
                            size_t size) {
    const fmi2ValueReference *vr = s->null_vr ? NULL : &s->vr;
    fmi2Real r = -12345.0;
    fmi2Integer i = -12345;
    fmi2Boolean b = 77;
    fmi2String str = NULL;
    fmi2Status st;
    switch (s->type) {
    case 'R':
        st = x->api->fmi2GetReal(c, vr, 1, null ? NULL : &r);
        format_real(out, size, r);
        break;
    case 'I':
        st = x->api->fmi2GetInteger(c, vr, 1, null ? NULL : &i);
        snprintf(out, size, "%ld", (long)i);
        break;
    case 'B':
        st = x->api->fmi2GetBoolean(c, vr, 1, null ? NULL : &b);
        snprintf(out, size, "%d", (int)b);
        break;
    default:
        st = x->api->fmi2GetString(c, vr, 1, null ? NULL : &str);
        snprintf(out, size, "\"%s\"", str ? str : "(NULL)");
        break;
    }
    if (st > fmi2Warning && !null) snprintf(out, size, "?");
    return st;
}
