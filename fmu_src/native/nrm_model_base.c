/* nrm_model_base.c -- the C mirror of ModelBase (fmu_src/common/nrm_fmi_common.py).
 *
 * Values, validation of set values with the Python messages, the error
 * state (Real outputs NaN, Integer outputs -1 once a call was rejected),
 * the start preview, initialize/step with the same clock checks, and FMU
 * states: saved, restored (all or nothing, outputs recomputed), serialized
 * and checked like input when deserialized. C99, libc and libm only.
 */
#include "nrm_model.h"
#include "nrm_limits.h"

#include <fenv.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The serialized state's magic (as the Python FMUs'), and the native
   format (the Python FMUs write format nrm_fmi_slave.STATE_FORMAT, JSON). */
static const char STATE_MAGIC[] = "nrm-fmu-state\n";
#define MAGIC_SIZE 14
#define NATIVE_STATE_FORMAT 2
#define HEAD_SIZE (MAGIC_SIZE + 2 + 8 + 8)

struct nrm_private {
    int preview;            /* 0: not computed, 1: valid, -1: does not initialize */
    double *preview_v;      /* values at the start for the values set so far */
    int valid_var;          /* index of the Boolean output "valid", or -1 */
    int busy;               /* inside a preview */
};

struct nrm_state {
    const nrm_model *model;
    int initialized, failed, terminated;
    double t_setup, t, t_start, tl, n;
    char why[NRM_MSG_SIZE];
    double *v, *s;
};

/* ------------------------------------------------------------------ */
/* Numbers as Python prints them                                      */
/* ------------------------------------------------------------------ */

double nrm_ulp(double x) {
    x = fabs(x);
    if (!isfinite(x)) return NAN;
    return nextafter(x, INFINITY) - x;
}

/* The mantissa of tmp ([-]d[.ddd]e[+-]XX) one unit up in its last digit;
   0 if that carries out of its first digit. */
static int digit_up(char *tmp) {
    char *q = strpbrk(tmp, "eE");
    if (!q) return 0;
    while (--q >= tmp) {
        if (*q < '0' || *q > '9') continue;
        if (*q != '9') { (*q)++; return 1; }
        *q = '0';
    }
    return 0;
}

char *nrm_repr(double x, char *buf) {
    char tmp[48], digits[24];
    int p, nd = 0, e = 0, i, pos = 0, e2;
    const char *q;
    if (isnan(x)) { strcpy(buf, "nan"); return buf; }
    if (isinf(x)) { strcpy(buf, x > 0 ? "inf" : "-inf"); return buf; }
    if (x == 0.0) { strcpy(buf, signbit(x) ? "-0.0" : "0.0"); return buf; }
    for (p = 1; p <= 17; p++) {
        double y;
        snprintf(tmp, sizeof tmp, "%.*e", p - 1, x);
        y = strtod(tmp, NULL);
        if (y == x) break;
        /* At a power of two the doubles below lie twice as close as those
           above: the nearest p digits (below x) may read back as the double
           below while p digits one unit up read back as x, which Python's
           repr then takes (2^-24: 5.960464477539063e-08). */
        if (p < 17 && fabs(y) < fabs(x) && frexp(x, &e2) == (x < 0 ? -0.5 : 0.5) &&
            digit_up(tmp) && strtod(tmp, NULL) == x)
            break;
    }
    /* tmp: [-]d[.ddd]e[+-]XX (any decimal point character) */
    for (q = tmp; *q && *q != 'e' && *q != 'E'; q++)
        if (*q >= '0' && *q <= '9' && nd < 20) digits[nd++] = *q;
    digits[nd] = '\0';
    if (*q) e = atoi(q + 1);
    while (nd > 1 && digits[nd - 1] == '0') digits[--nd] = '\0';
    if (x < 0) buf[pos++] = '-';
    if (e >= -4 && e < 16) {
        if (e >= 0) {
            for (i = 0; i <= e; i++) buf[pos++] = i < nd ? digits[i] : '0';
            buf[pos++] = '.';
            if (nd > e + 1) for (i = e + 1; i < nd; i++) buf[pos++] = digits[i];
            else buf[pos++] = '0';
        } else {
            buf[pos++] = '0';
            buf[pos++] = '.';
            for (i = 0; i < -e - 1; i++) buf[pos++] = '0';
            for (i = 0; i < nd; i++) buf[pos++] = digits[i];
        }
        buf[pos] = '\0';
    } else {
        buf[pos++] = digits[0];
        if (nd > 1) {
            buf[pos++] = '.';
            for (i = 1; i < nd; i++) buf[pos++] = digits[i];
        }
        snprintf(buf + pos, 16, "e%c%02d", e < 0 ? '-' : '+', e < 0 ? -e : e);
    }
    return buf;
}

/* A number printed by snprintf with the decimal point of the C locale: the
   host may run with another LC_NUMERIC (a decimal comma), the Python twin's
   messages never do. The locale's decimal point is read off snprintf's own
   0.5 (localeconv writes a static struct: not for two threads at once). */
static void c_decimal_point(char *text) {
    char probe[16], dp[8];
    size_t n;
    char *p;
    snprintf(probe, sizeof probe, "%.1f", 0.5);
    n = strlen(probe) - 2;              /* "0" decimal point "5" */
    if (n == 0 || n >= sizeof dp || (n == 1 && probe[1] == '.')) return;
    memcpy(dp, probe + 1, n);
    dp[n] = '\0';
    while ((p = strstr(text, dp)) != NULL) {
        *p = '.';
        memmove(p + 1, p + n, strlen(p + n) + 1);
    }
}

/* fmt_bound: %.6g, inf and -inf. */
static char *fmt_bound(double x, char *buf) {
    if (x == INFINITY) strcpy(buf, "inf");
    else if (x == -INFINITY) strcpy(buf, "-inf");
    else { snprintf(buf, 32, "%.6g", x); c_decimal_point(buf); }
    return buf;
}

/* vsnprintf with %r (repr) and %b (fmt_bound) for doubles. */
static void format_message(char *out, size_t size, const char *format, va_list args) {
    size_t pos = 0;
    const char *p = format;
    char piece[NRM_MSG_SIZE], spec[32];
    if (size == 0) return;
    out[0] = '\0';
    while (*p && pos + 1 < size) {
        if (*p != '%') { out[pos++] = *p++; continue; }
        if (p[1] == '%') { out[pos++] = '%'; p += 2; continue; }
        {
            const char *start = p++;
            size_t n;
            int longs = 0;
            while (*p && strchr("-+ #0123456789.", *p)) p++;
            while (*p == 'l' || *p == 'z') { longs += *p == 'l' ? 1 : 4; p++; }
            n = (size_t)(p - start) + 1;
            if (n >= sizeof spec || !*p) break;
            memcpy(spec, start, n);
            spec[n] = '\0';
            switch (*p) {
            case 'r': nrm_repr(va_arg(args, double), piece); break;
            case 'b': fmt_bound(va_arg(args, double), piece); break;
            case 's': { const char *s = va_arg(args, const char *);
                        snprintf(piece, sizeof piece, spec, s ? s : "(null)"); break; }
            case 'c': snprintf(piece, sizeof piece, spec, va_arg(args, int)); break;
            case 'd': case 'i': case 'u': case 'x':
                if (longs >= 4) snprintf(piece, sizeof piece, spec, va_arg(args, size_t));
                else if (longs == 2) snprintf(piece, sizeof piece, spec, va_arg(args, long long));
                else if (longs == 1) snprintf(piece, sizeof piece, spec, va_arg(args, long));
                else snprintf(piece, sizeof piece, spec, va_arg(args, int));
                break;
            case 'g': case 'e': case 'f': case 'G': case 'E':
                snprintf(piece, sizeof piece, spec, va_arg(args, double));
                c_decimal_point(piece);
                break;
            default: piece[0] = '\0'; break;
            }
            p++;
            n = strlen(piece);
            if (pos + n >= size) n = size - 1 - pos;
            memcpy(out + pos, piece, n);
            pos += n;
        }
    }
    out[pos] = '\0';
}

int nrm_fail(nrm_instance *inst, const char *format, ...) {
    char text[NRM_MSG_SIZE];
    va_list args;
    va_start(args, format);
    format_message(text, sizeof text, format, args);
    va_end(args);
    memcpy(inst->msg, text, sizeof text);
    return NRM_ERROR;
}

static const char *unit_text(const nrm_var *d) {
    return strcmp(d->unit, "1") == 0 ? "" : d->unit;
}

/* " unit" or "" */
static void unit_suffix(const nrm_var *d, char *buf) {
    const char *u = unit_text(d);
    if (*u) snprintf(buf, 40, " %s", u);
    else buf[0] = '\0';
}

int nrm_check_range(nrm_instance *inst, const char *key, double x, double lo,
                    double hi, const char *unit) {
    char u[40] = "";
    if (lo <= x && x <= hi) return NRM_OK;
    if (unit && *unit && strcmp(unit, "1") != 0) snprintf(u, sizeof u, " %s", unit);
    return nrm_fail(inst, "FMU state: %s = %r%s is out of range; allowed: [%b, %b]%s",
                    key, x, u, lo, hi, u);
}

/* Var.allowed() */
static void allowed_text(const nrm_var *d, char *buf, size_t size) {
    char a[32], b[32];
    if (d->type == NRM_BOOLEAN) { snprintf(buf, size, "true or false"); return; }
    if (d->n_choices > 0) {
        size_t pos = 0;
        int i;
        buf[0] = '\0';
        for (i = 0; i < d->n_choices && pos < size; i++) {
            const char *sep = i == 0 ? "" : (i == d->n_choices - 1 ? " or " : ", ");
            pos += (size_t)snprintf(buf + pos, size - pos, "%s%d (%s)", sep,
                                    d->choice_values[i], d->choice_names[i]);
        }
        return;
    }
    snprintf(buf, size, "%s%s%s, %s%s",
             d->zero_ok ? "0 or " : "",
             d->open_lo || d->lo == -INFINITY ? "(" : "[", fmt_bound(d->lo, a),
             fmt_bound(d->hi, b), d->open_hi || d->hi == INFINITY ? ")" : "]");
}

int nrm_var_index(const nrm_model *model, const char *name) {
    int i;
    for (i = 0; i < model->n_vars; i++)
        if (strcmp(model->vars[i].name, name) == 0) return i;
    return -1;
}

int nrm_validate(nrm_instance *inst, int var, double value, double *out) {
    const nrm_var *d = &inst->model->vars[var];
    char allowed[512], u[40];
    int too_low, too_high;
    if (d->type == NRM_BOOLEAN) { *out = value != 0.0; return NRM_OK; }
    allowed_text(d, allowed, sizeof allowed);
    unit_suffix(d, u);
    if (d->type == NRM_INTEGER) {
        int i, known = d->n_choices == 0;
        for (i = 0; i < d->n_choices; i++) known |= d->choice_values[i] == (int)value;
        if (!known)
            return nrm_fail(inst, "%s = %d is unknown; allowed: %s", d->name, (int)value,
                            allowed);
        too_low = value < d->lo || (d->open_lo && value == d->lo);
        too_high = value > d->hi || (d->open_hi && value == d->hi);
        if (too_low || too_high)
            return nrm_fail(inst, "%s = %d%s is out of range; allowed: %s%s", d->name,
                            (int)value, u, allowed, u);
        *out = value;
        return NRM_OK;
    }
    if (!isfinite(value))
        return nrm_fail(inst, "%s = %r is not a finite number; allowed: %s%s", d->name,
                        value, allowed, u);
    if (d->zero_ok && value == 0.0) { *out = 0.0; return NRM_OK; }
    if (!d->open_lo && isfinite(d->lo) && value < d->lo &&
        d->lo - value <= COMMON_CLAMP_ULPS * nrm_ulp(fmax(1.0, fabs(d->lo))))
        value = d->lo;
    if (!d->open_hi && isfinite(d->hi) && value > d->hi &&
        value - d->hi <= COMMON_CLAMP_ULPS * nrm_ulp(fmax(1.0, fabs(d->hi))))
        value = d->hi;
    too_low = value < d->lo || (d->open_lo && value == d->lo);
    too_high = value > d->hi || (d->open_hi && value == d->hi);
    if (too_low || too_high)
        return nrm_fail(inst, "%s = %r%s is out of range; allowed: %s%s", d->name, value,
                        u, allowed, u);
    *out = value;
    return NRM_OK;
}

/* Python raises ZeroDivisionError where C divides by zero: a hook that
   divided by zero fails with Python's message (the host's own floating-
   point flags are kept). */
typedef struct { fexcept_t saved; } fp_guard;

static void fp_enter(fp_guard *g) {
    fegetexceptflag(&g->saved, FE_DIVBYZERO);
    feclearexcept(FE_DIVBYZERO);
}

static int fp_leave(nrm_instance *inst, fp_guard *g, int rc) {
    int divided = fetestexcept(FE_DIVBYZERO) != 0;
    fesetexceptflag(&g->saved, FE_DIVBYZERO);
    if (divided)
        return nrm_fail(inst, "internal error ZeroDivisionError: float division by zero");
    return rc;
}

/* ------------------------------------------------------------------ */
/* Instances                                                          */
/* ------------------------------------------------------------------ */

nrm_instance *nrm_new(const nrm_model *model) {
    nrm_instance *inst = (nrm_instance *)calloc(1, sizeof(nrm_instance));
    if (!inst) return NULL;
    inst->model = model;
    inst->v = (double *)calloc((size_t)model->n_vars, sizeof(double));
    inst->s = (double *)calloc((size_t)(model->n_slots > 0 ? model->n_slots : 1),
                               sizeof(double));
    inst->work = model->work_size ? calloc(1, model->work_size) : NULL;
    inst->priv = (struct nrm_private *)calloc(1, sizeof(struct nrm_private));
    if (inst->priv)
        inst->priv->preview_v = (double *)calloc((size_t)model->n_vars, sizeof(double));
    if (!inst->v || !inst->s || (model->work_size && !inst->work) || !inst->priv ||
        !inst->priv->preview_v) {
        nrm_free(inst);
        return NULL;
    }
    inst->priv->valid_var = nrm_var_index(model, "valid");
    nrm_reset(inst);
    return inst;
}

void nrm_free(nrm_instance *inst) {
    if (!inst) return;
    free(inst->v);
    free(inst->s);
    free(inst->work);
    if (inst->priv) free(inst->priv->preview_v);
    free(inst->priv);
    free(inst);
}

static void clear_clock(nrm_instance *inst) {
    inst->t = inst->t_start = inst->tl = inst->n = 0.0;
    memset(inst->s, 0, sizeof(double) * (size_t)inst->model->n_slots);
}

void nrm_reset(nrm_instance *inst) {
    const nrm_model *m = inst->model;
    int i;
    for (i = 0; i < m->n_vars; i++) inst->v[i] = m->vars[i].start;
    clear_clock(inst);
    inst->initialized = 0;
    inst->t_setup = 0.0;
    inst->priv->preview = 0;
    inst->failed = 0;
    inst->why[0] = '\0';
    if (m->after_reset) m->after_reset(inst);
}

void nrm_set_start(nrm_instance *inst, double t_setup) {
    inst->t_setup = t_setup;
    inst->priv->preview = 0;
}

void nrm_invalidate(nrm_instance *inst, const char *why) {
    if (!inst->failed) {
        inst->failed = 1;
        snprintf(inst->why, sizeof inst->why, "%s", why);
    }
    if (inst->priv->valid_var >= 0) inst->v[inst->priv->valid_var] = 0.0;
}

/* ModelBase._preview: the outputs and calculated values an initialization
   gives for the values set so far; the instance stays as it was. */
static int preview(nrm_instance *inst) {
    struct nrm_private *p = inst->priv;
    const nrm_model *m = inst->model;
    if (p->preview == 0 && !p->busy) {
        size_t nv = sizeof(double) * (size_t)m->n_vars;
        size_t ns = sizeof(double) * (size_t)m->n_slots;
        double *v = (double *)malloc(nv), *s = (double *)malloc(ns ? ns : 1);
        double clock[4];
        char msg[NRM_MSG_SIZE];
        if (!v || !s) { free(v); free(s); return 0; }
        memcpy(v, inst->v, nv);
        memcpy(s, inst->s, ns);
        clock[0] = inst->t; clock[1] = inst->t_start; clock[2] = inst->tl; clock[3] = inst->n;
        memcpy(msg, inst->msg, sizeof msg);
        p->busy = 1;
        if (nrm_initialize(inst, inst->t_setup) == NRM_OK) {
            memcpy(p->preview_v, inst->v, nv);
            p->preview = 1;
        } else {
            p->preview = -1;
        }
        p->busy = 0;
        memcpy(inst->v, v, nv);
        memcpy(inst->s, s, ns);
        inst->t = clock[0]; inst->t_start = clock[1]; inst->tl = clock[2]; inst->n = clock[3];
        memcpy(inst->msg, msg, sizeof msg);
        inst->initialized = 0;
        free(v);
        free(s);
    }
    return p->preview == 1;
}

double nrm_value(nrm_instance *inst, int var) {
    const nrm_var *d = &inst->model->vars[var];
    if (inst->failed && d->kind == NRM_OUTPUT) {
        if (d->type == NRM_REAL) return NAN;
        if (d->type == NRM_INTEGER) return -1.0;
    }
    if (!inst->failed && !inst->initialized &&
        (d->kind == NRM_OUTPUT || d->kind == NRM_CALCULATED) && preview(inst))
        return inst->priv->preview_v[var];
    return inst->v[var];
}

int nrm_set(nrm_instance *inst, int var, double value) {
    const nrm_model *m = inst->model;
    const nrm_var *d = &m->vars[var];
    double x;
    if (d->kind == NRM_OUTPUT || d->kind == NRM_CALCULATED)
        return nrm_fail(inst, "%s is not a parameter or input", d->name);
    if (d->kind == NRM_PARAMETER && inst->initialized)
        return nrm_fail(inst, "parameter %s is fixed after initialization; set it before "
                        "fmi2ExitInitializationMode or after fmi2Reset", d->name);
    if (nrm_validate(inst, var, value, &x) != NRM_OK) return NRM_ERROR;
    if (m->check_value && m->check_value(inst, var, x) != NRM_OK) return NRM_ERROR;
    inst->v[var] = x;
    inst->priv->preview = 0;
    if (m->after_set) m->after_set(inst, var);
    return NRM_OK;
}

/* ModelBase._check_all: every parameter and input validated again, then the
   model's checks across values. */
static int check_all(nrm_instance *inst) {
    const nrm_model *m = inst->model;
    int i;
    for (i = 0; i < m->n_vars; i++) {
        nrm_kind k = m->vars[i].kind;
        if ((k == NRM_PARAMETER || k == NRM_INPUT) &&
            nrm_validate(inst, i, inst->v[i], &inst->v[i]) != NRM_OK)
            return NRM_ERROR;
    }
    return m->check_all ? m->check_all(inst) : NRM_OK;
}

int nrm_initialize(nrm_instance *inst, double t_start) {
    const nrm_model *m = inst->model;
    if (inst->failed)
        return nrm_fail(inst, "an earlier call was rejected (%s); call fmi2Reset and set "
                        "valid values", inst->why);
    if (!(isfinite(t_start) && t_start >= 0.0))
        return nrm_fail(inst, "startTime = %r s is not allowed; allowed: %s", t_start,
                        COMMON_START_TIMES);
    {
        fp_guard g;
        int rc;
        fp_enter(&g);
        rc = check_all(inst);
        if (rc == NRM_OK) {
            clear_clock(inst);
            inst->t = inst->t_start = t_start;
            rc = m->initialize(inst);
        }
        rc = fp_leave(inst, &g, rc);
        if (rc != NRM_OK) return NRM_ERROR;
        inst->initialized = 1;
        fp_enter(&g);
        rc = m->publish(inst);
        return fp_leave(inst, &g, rc);
    }
}

int nrm_step(nrm_instance *inst, double t, double h) {
    double tl = inst->tl, n, tolerance;
    if (inst->failed)
        return nrm_fail(inst, "the FMU is in error state since an earlier call was "
                        "rejected (%s); call fmi2Reset", inst->why);
    n = inst->n + 1.0;
    tolerance = 1e-9 * fmax(1.0, tl) + (4.0 + 0.5 * n) * nrm_ulp(fmax(1.0, fabs(inst->t)));
    if (!(isfinite(t) && fabs(t - inst->t) <= tolerance))
        return nrm_fail(inst, "communication point t = %r s does not match the FMU time "
                        "%r s", t, inst->t);
    if (!(h >= 0.0 && isfinite(h)))
        return nrm_fail(inst, "communication step %r s must be >= 0 and finite", h);
    if (tl + h > COMMON_MAX_RUN_TIME || n > COMMON_MAX_STEPS)
        return nrm_fail(inst, "a run is limited to %g s of simulated time and %lld "
                        "communication steps (fmu_run_time, fmu_steps); the step from %r "
                        "s by %r s goes past them: start a new run (fmi2Reset)",
                        (double)COMMON_MAX_RUN_TIME, (long long)COMMON_MAX_STEPS, tl, h);
    {
        fp_guard g;
        int rc;
        fp_enter(&g);
        rc = inst->model->advance(inst, tl, h);
        if (fp_leave(inst, &g, rc) != NRM_OK) return NRM_ERROR;
        inst->n = n;
        inst->tl = tl + h;
        inst->t = inst->t_start + inst->tl;
        fp_enter(&g);
        rc = inst->model->publish(inst);
        return fp_leave(inst, &g, rc);
    }
}

/* ------------------------------------------------------------------ */
/* FMU states                                                         */
/* ------------------------------------------------------------------ */

static nrm_state *state_new(const nrm_model *m) {
    nrm_state *st = (nrm_state *)calloc(1, sizeof(nrm_state));
    if (!st) return NULL;
    st->model = m;
    st->v = (double *)calloc((size_t)m->n_vars, sizeof(double));
    st->s = (double *)calloc((size_t)(m->n_slots > 0 ? m->n_slots : 1), sizeof(double));
    if (!st->v || !st->s) { nrm_state_free(st); return NULL; }
    return st;
}

void nrm_state_free(nrm_state *st) {
    if (!st) return;
    free(st->v);
    free(st->s);
    free(st);
}

int nrm_state_save_into(const nrm_instance *inst, int terminated, nrm_state *st) {
    const nrm_model *m = inst->model;
    if (st->model != m) return NRM_ERROR;
    st->initialized = inst->initialized;
    st->failed = inst->failed;
    st->terminated = terminated;
    st->t_setup = inst->t_setup;
    st->t = inst->t; st->t_start = inst->t_start; st->tl = inst->tl; st->n = inst->n;
    memcpy(st->why, inst->why, sizeof st->why);
    memcpy(st->v, inst->v, sizeof(double) * (size_t)m->n_vars);
    memcpy(st->s, inst->s, sizeof(double) * (size_t)m->n_slots);
    return NRM_OK;
}

nrm_state *nrm_state_save(const nrm_instance *inst, int terminated) {
    nrm_state *st = state_new(inst->model);
    if (st) nrm_state_save_into(inst, terminated, st);
    return st;
}

static int publish_guarded(nrm_instance *inst) {
    fp_guard g;
    int rc;
    fp_enter(&g);
    rc = inst->model->publish(inst);
    return fp_leave(inst, &g, rc);
}

int nrm_state_restore(nrm_instance *inst, const nrm_state *st, int *terminated) {
    const nrm_model *m = inst->model;
    nrm_state *old;
    if (st->model != m) return nrm_fail(inst, "not an FMU state of this FMU");
    old = nrm_state_save(inst, 0);
    if (!old) return nrm_fail(inst, "out of memory");
    memcpy(inst->v, st->v, sizeof(double) * (size_t)m->n_vars);
    memcpy(inst->s, st->s, sizeof(double) * (size_t)m->n_slots);
    inst->t = st->t; inst->t_start = st->t_start; inst->tl = st->tl; inst->n = st->n;
    inst->initialized = st->initialized;
    inst->failed = st->failed;
    memcpy(inst->why, st->why, sizeof inst->why);
    inst->t_setup = st->t_setup;
    inst->priv->preview = 0;
    if (inst->priv->valid_var >= 0) inst->v[inst->priv->valid_var] = !inst->failed;
    if (inst->initialized && !inst->failed && publish_guarded(inst) != NRM_OK) {
        char msg[NRM_MSG_SIZE];
        memcpy(msg, inst->msg, sizeof msg);
        nrm_state_restore(inst, old, terminated);   /* all or nothing */
        memcpy(inst->msg, msg, sizeof msg);
        nrm_state_free(old);
        return NRM_ERROR;
    }
    nrm_state_free(old);
    *terminated = st->terminated;
    return NRM_OK;
}

/* --- serialization -------------------------------------------------- */

static uint64_t fnv1a(const unsigned char *p, size_t n) {
    uint64_t h = 14695981039346656037ULL;
    size_t i;
    for (i = 0; i < n; i++) { h ^= p[i]; h *= 1099511628211ULL; }
    return h;
}

static size_t payload_size(const nrm_state *st) {
    const nrm_model *m = st->model;
    return 4 + strlen(m->name) + 4 + strlen(m->guid) + 3 + 4 + strlen(st->why) + 5 * 8
           + 4 + 8 * (size_t)m->n_vars + 4 + 8 * (size_t)m->n_slots;
}

size_t nrm_state_size(const nrm_state *st) { return HEAD_SIZE + payload_size(st); }

static unsigned char *put_u32(unsigned char *p, uint32_t x) {
    int i;
    for (i = 0; i < 4; i++) p[i] = (unsigned char)(x >> (8 * i));
    return p + 4;
}

static unsigned char *put_f64(unsigned char *p, double x) {
    uint64_t u;
    int i;
    memcpy(&u, &x, 8);
    for (i = 0; i < 8; i++) p[i] = (unsigned char)(u >> (8 * i));
    return p + 8;
}

static unsigned char *put_text(unsigned char *p, const char *s) {
    size_t n = strlen(s);
    p = put_u32(p, (uint32_t)n);
    memcpy(p, s, n);
    return p + n;
}

void nrm_state_encode(const nrm_state *st, unsigned char *buf) {
    const nrm_model *m = st->model;
    size_t n = payload_size(st);
    unsigned char *p = buf + HEAD_SIZE;
    uint64_t h;
    int i;
    memcpy(buf, STATE_MAGIC, MAGIC_SIZE);
    buf[MAGIC_SIZE] = 0;
    buf[MAGIC_SIZE + 1] = NATIVE_STATE_FORMAT;
    for (i = 0; i < 8; i++) buf[MAGIC_SIZE + 2 + i] = (unsigned char)((uint64_t)n >> (56 - 8 * i));
    p = put_text(p, m->name);
    p = put_text(p, m->guid);
    *p++ = (unsigned char)st->initialized;
    *p++ = (unsigned char)st->failed;
    *p++ = (unsigned char)st->terminated;
    p = put_text(p, st->why);
    p = put_f64(p, st->t_setup);
    p = put_f64(p, st->t);
    p = put_f64(p, st->t_start);
    p = put_f64(p, st->tl);
    p = put_f64(p, st->n);
    p = put_u32(p, (uint32_t)m->n_vars);
    for (i = 0; i < m->n_vars; i++) p = put_f64(p, st->v[i]);
    p = put_u32(p, (uint32_t)m->n_slots);
    for (i = 0; i < m->n_slots; i++) p = put_f64(p, st->s[i]);
    h = fnv1a(buf + HEAD_SIZE, n);
    for (i = 0; i < 8; i++) buf[MAGIC_SIZE + 10 + i] = (unsigned char)(h >> (56 - 8 * i));
}

typedef struct { const unsigned char *p, *end; int bad; } reader;

static uint32_t get_u32(reader *r) {
    uint32_t x = 0;
    int i;
    if (r->end - r->p < 4) { r->bad = 1; return 0; }
    for (i = 0; i < 4; i++) x |= (uint32_t)r->p[i] << (8 * i);
    r->p += 4;
    return x;
}

static double get_f64(reader *r) {
    uint64_t u = 0;
    double x;
    int i;
    if (r->end - r->p < 8) { r->bad = 1; return 0.0; }
    for (i = 0; i < 8; i++) u |= (uint64_t)r->p[i] << (8 * i);
    r->p += 8;
    memcpy(&x, &u, 8);
    return x;
}

static int get_byte(reader *r) {
    if (r->p >= r->end) { r->bad = 1; return 0; }
    return *r->p++;
}

/* A text of at most max - 1 bytes into buf. */
static void get_text(reader *r, char *buf, size_t max) {
    uint32_t n = get_u32(r);
    if (r->bad || n >= max || (size_t)(r->end - r->p) < n) { r->bad = 1; buf[0] = '\0'; return; }
    memcpy(buf, r->p, n);
    buf[n] = '\0';
    r->p += n;
}

static int whole(double x) { return isfinite(x) && x == floor(x) && fabs(x) <= 9007199254740992.0; }

/* _state_value: a value of the saved state, checked. */
static int state_value(nrm_instance *inst, int i, double x, double *out) {
    const nrm_var *d = &inst->model->vars[i];
    if (d->type == NRM_BOOLEAN && x != 0.0 && x != 1.0)
        return nrm_fail(inst, "FMU state: %s = %r is not a Boolean", d->name, x);
    if (d->type == NRM_INTEGER && !(whole(x) && fabs(x) <= 2147483647.0))
        return nrm_fail(inst, "FMU state: %s = %r is not an Integer", d->name, x);
    if (d->type == NRM_REAL && !isfinite(x))
        return nrm_fail(inst, "FMU state: %s = %r is not a finite number", d->name, x);
    if (d->kind == NRM_PARAMETER || d->kind == NRM_INPUT) {
        if (nrm_validate(inst, i, x, out) != NRM_OK) {
            char msg[NRM_MSG_SIZE];
            memcpy(msg, inst->msg, sizeof msg);
            return nrm_fail(inst, "FMU state: %s", msg);
        }
        return NRM_OK;
    }
    *out = x;
    return NRM_OK;
}

/* The slots of a saved, initialized, valid state against the fresh
   initialization `ref` (its values, clock, kinds, fixed slots). */
static int check_slots(nrm_instance *ref, const nrm_state *st, nrm_instance *inst) {
    const nrm_model *m = ref->model;
    static const char *const keys[3] = {"t", "t_start", "tl"};
    double times[3];
    int i;
    times[0] = st->t; times[1] = st->t_start; times[2] = st->tl;
    for (i = 0; i < 3; i++)
        if (!isfinite(times[i]) || times[i] < 0.0)
            return nrm_fail(inst, "FMU state: time %s = %r s is not allowed; allowed: "
                            "[0, inf) s", keys[i], times[i]);
    if (nrm_check_range(inst, "tl", st->tl, 0.0, COMMON_MAX_RUN_TIME, "s") != NRM_OK)
        return NRM_ERROR;
    if (st->t != st->t_start + st->tl)
        return nrm_fail(inst, "FMU state: time t = %r s is not t_start + tl = %r s", st->t,
                        st->t_start + st->tl);
    if (!whole(st->n) || st->n < (st->tl > 0.0 ? 1.0 : 0.0) || st->n > COMMON_MAX_STEPS) {
        char n_text[40];        /* Python's n is an int: 3, not 3.0 */
        if (whole(st->n)) snprintf(n_text, sizeof n_text, "%lld", (long long)st->n);
        else nrm_repr(st->n, n_text);
        return nrm_fail(inst, "FMU state: step count n = %s must be a whole number in "
                        "%s..%lld at local time tl = %r s", n_text, st->tl > 0.0 ? "1" : "0",
                        (long long)COMMON_MAX_STEPS, st->tl);
    }
    if (m->state_reference && m->state_reference(ref, st->s) != NRM_OK) {
        memcpy(inst->msg, ref->msg, sizeof inst->msg);
        return NRM_ERROR;
    }
    if (nrm_initialize(ref, st->t_start) != NRM_OK)
        return nrm_fail(inst, "FMU state: its values do not initialize: %s", ref->msg);
    ref->tl = st->tl; ref->t = st->t; ref->n = st->n;
    for (i = 0; i < m->n_slots; i++) {
        const nrm_slot *k = &m->slots[i];
        double x = st->s[i], want = ref->s[i];
        int ok = 1;
        switch (k->kind) {
        case NRM_SLOT_REAL: ok = isfinite(x) || memcmp(&x, &want, sizeof x) == 0; break;
        case NRM_SLOT_WHOLE: ok = whole(x); break;
        case NRM_SLOT_FLAG: ok = x == 0.0 || x == 1.0; break;
        case NRM_SLOT_OPTIONAL: ok = isfinite(x) || isnan(x); break;
        }
        if (!ok)
            return nrm_fail(inst, "FMU state: %s = %r is not of its kind (%s)", k->name, x,
                            k->kind == NRM_SLOT_WHOLE ? "a whole number" :
                            k->kind == NRM_SLOT_FLAG ? "false or true" : "a finite number");
        if (k->fixed && !(x == want || (isnan(x) && isnan(want))))
            return nrm_fail(inst, "FMU state: %s = %r does not follow from the parameters "
                            "(%r)", k->name, x, want);
    }
    memcpy(ref->s, st->s, sizeof(double) * (size_t)m->n_slots);
    if (m->check_state) {
        fp_guard g;
        int rc;
        fp_enter(&g);
        rc = fp_leave(ref, &g, m->check_state(ref));
        if (rc != NRM_OK) {
            memcpy(inst->msg, ref->msg, sizeof inst->msg);
            return NRM_ERROR;
        }
    }
    return NRM_OK;
}

/* check_state and the slave's _checked_state: st normalized in place. */
static int check_state(nrm_instance *inst, nrm_state *st) {
    const nrm_model *m = inst->model;
    nrm_instance *ref;
    int i, rc = NRM_OK;
    if (!(isfinite(st->t_setup) && st->t_setup >= 0.0))
        return nrm_fail(inst, "startTime = %r s is not allowed; allowed: %s", st->t_setup,
                        COMMON_START_TIMES);
    for (i = 0; i < m->n_vars; i++)
        if (state_value(inst, i, st->v[i], &st->v[i]) != NRM_OK) return NRM_ERROR;
    ref = nrm_new(m);
    if (!ref) return nrm_fail(inst, "out of memory");
    for (i = 0; i < m->n_vars; i++) {
        nrm_kind k = m->vars[i].kind;
        if (k == NRM_PARAMETER || k == NRM_INPUT) ref->v[i] = st->v[i];
    }
    for (i = 0; i < m->n_vars; i++)
        if (m->vars[i].kind == NRM_PARAMETER && m->after_set) m->after_set(ref, i);
    for (i = 0; i < m->n_vars; i++) {
        if (m->vars[i].kind == NRM_CALCULATED) st->v[i] = ref->v[i];
        else if (m->vars[i].kind == NRM_OUTPUT) st->v[i] = m->vars[i].start;
    }
    if (st->failed || !st->initialized) {
        st->t = st->t_start = st->tl = st->n = 0.0;
        memset(st->s, 0, sizeof(double) * (size_t)m->n_slots);
    } else {
        rc = check_slots(ref, st, inst);
        if (rc == NRM_OK && st->t_start != st->t_setup)
            rc = nrm_fail(inst, "startTime = %r s differs from the model's %r s",
                          st->t_setup, st->t_start);
    }
    nrm_free(ref);
    return rc;
}

static void python_text(const char *s, char *buf, size_t size) {
    snprintf(buf, size, "'%s'", s);
}

nrm_state *nrm_state_decode(nrm_instance *inst, const unsigned char *data, size_t size) {
    const nrm_model *m = inst->model;
    nrm_state *st;
    reader r;
    char name[128], guid[128], a[160], b[160];
    uint64_t length = 0, sum = 0;
    int i, format;
    if (size < HEAD_SIZE || memcmp(data, STATE_MAGIC, MAGIC_SIZE) != 0) {
        nrm_fail(inst, "the %lld bytes are not a serialized state of an nrm FMU (no "
                 "header)", (long long)size);
        return NULL;
    }
    format = data[MAGIC_SIZE] << 8 | data[MAGIC_SIZE + 1];
    if (format != NATIVE_STATE_FORMAT) {
        nrm_fail(inst, "serialized state format %d is not supported; allowed: %d", format,
                 NATIVE_STATE_FORMAT);
        return NULL;
    }
    for (i = 0; i < 8; i++) length = length << 8 | data[MAGIC_SIZE + 2 + i];
    for (i = 0; i < 8; i++) sum = sum << 8 | data[MAGIC_SIZE + 10 + i];
    if (length != (uint64_t)(size - HEAD_SIZE)) {
        nrm_fail(inst, "the serialized state is cut or padded: %lld bytes of payload, its "
                 "header says %llu", (long long)(size - HEAD_SIZE),
                 (unsigned long long)length);
        return NULL;
    }
    if (fnv1a(data + HEAD_SIZE, size - HEAD_SIZE) != sum) {
        nrm_fail(inst, "the serialized state is damaged (its checksum does not match)");
        return NULL;
    }
    st = state_new(m);
    if (!st) { nrm_fail(inst, "out of memory"); return NULL; }
    r.p = data + HEAD_SIZE;
    r.end = data + size;
    r.bad = 0;
    get_text(&r, name, sizeof name);
    get_text(&r, guid, sizeof guid);
    if (r.bad) {
        nrm_fail(inst, "the serialized state has no FMU name and GUID");
        nrm_state_free(st);
        return NULL;
    }
    if (strcmp(name, m->name) != 0 || strcmp(guid, m->guid) != 0) {
        python_text(name, a, sizeof a);
        python_text(guid, b, sizeof b);
        nrm_fail(inst, "the state was saved by %s with GUID %s, not by this FMU (%s, GUID "
                 "%s)", a, b, m->name, m->guid);
        nrm_state_free(st);
        return NULL;
    }
    st->initialized = get_byte(&r);
    st->failed = get_byte(&r);
    st->terminated = get_byte(&r);
    get_text(&r, st->why, sizeof st->why);
    st->t_setup = get_f64(&r);
    st->t = get_f64(&r);
    st->t_start = get_f64(&r);
    st->tl = get_f64(&r);
    st->n = get_f64(&r);
    if (!r.bad && get_u32(&r) != (uint32_t)m->n_vars) r.bad = 1;
    for (i = 0; !r.bad && i < m->n_vars; i++) st->v[i] = get_f64(&r);
    if (!r.bad && get_u32(&r) != (uint32_t)m->n_slots) r.bad = 1;
    for (i = 0; !r.bad && i < m->n_slots; i++) st->s[i] = get_f64(&r);
    if (r.bad || r.p != r.end || st->initialized > 1 || st->failed > 1 ||
        st->terminated > 1 || (st->failed != (st->why[0] != '\0'))) {
        nrm_fail(inst, "not an FMU state of this FMU (%s)",
                 r.bad || r.p != r.end ? "its parts are missing" : "bad flags");
        nrm_state_free(st);
        return NULL;
    }
    if (check_state(inst, st) != NRM_OK) {
        nrm_state_free(st);
        return NULL;
    }
    return st;
}
