/* The ActivationController model in C: control law, stop criteria, stepping
 * (see nrm_controller_model.h; the Python twin nrm_controller_model.py
 * documents the model). Physics (eq. 6, 15, 16) from the LumbarExtensor's
 * nrm_lumbar_physics.c. */
#include <math.h>

#include "nrm_model.h"
#include "nrm_controller_model.h"
#include "nrm_lumbar_physics.h"

/* The scan for a_ff's peak and its first crossing of 1 over a step uses
 * sub-intervals no longer than this many radians of the reference motion
 * (or of the fitness time constant). */
#define SCAN_ANGLE MODEL_SCAN_ANGLE
/* t_over until the set is over [s]. */
#define NOT_OVER MODEL_NOT_OVER

static double pymax(double a, double b) { return b > a ? b : a; }

/* a / b where Python divides: a zero divisor raises ZeroDivisionError in
 * the Python twin (the instance ends in fmi2Error, "internal error
 * ZeroDivisionError: float division by zero"); here it sets the fault flag
 * of the call, which the hook reports the same way. The base's guard
 * (FE_DIVBYZERO) sees x / 0 only; 0 / 0 raises FE_INVALID, as do
 * operations Python lets pass (inf - inf), so the divisions that can meet
 * a zero are checked here: the nominal gain M_max fl_bar fv_bar and
 * fit_est, which underflow to 0 at the bottom of the table's box. */
static double pydiv(const ctl_values *v, double a, double b)
{
    if (b == 0.0) {
        if (v->fault)
            *v->fault = 1;
        return NAN;
    }
    return a / b;
}
static double pymin(double a, double b) { return b < a ? b : a; }

/* Tolerance for comparing the local time t with a point x [s] of the
 * reference motion (communication points accumulate rounding). */
static double close_tol(double t, double x)
{
    return 1e-9 * pymax(pymax(1.0, fabs(t)), fabs(x));
}

double ctl_effective_T_rec(const ctl_values *v)
{
    return v->T_rec > 0.0 ? v->T_rec : NRM_T_REC_PER_T_FAT * v->T_fat;
}

double ctl_gain(const ctl_values *v)
{
    return v->M_max * v->fl_bar * v->fv_bar;
}

double ctl_F(const ctl_values *v, double t, double M_resist, double *dF)
{
    double phi, omega, alpha, jerk;
    double G;
    reference_motion(t, v->A0, v->A1, v->Omega, &phi, &omega, &alpha, &jerk);
    G = ctl_gain(v);
    if (G == 0.0) {                     /* required_f_fat divides by it */
        pydiv(v, 1.0, 0.0);
        if (dF)
            *dF = NAN;
        return NAN;
    }
    if (dF)
        *dF = v->Theta * jerk / G;
    return required_f_fat(alpha, M_resist, v->Theta, v->M_max, v->fl_bar, v->fv_bar);
}

void ctl_rising_window(const ctl_values *v, long long k, double *start, double *end)
{
    double T = TWO_PI / v->Omega;
    *end = (double)(k - 1) * T + 0.25 * T;
    *start = pymax(0.0, *end - 0.5 * T);
}

int ctl_rom_sample(const ctl_values *v, double t, double phi, ctl_state *s, double *end)
{
    double top, start, stop;
    if (phi < v->A0 - v->A1 - v->rom_tolerance) {
        *end = t;                       /* the trunk sinks below the range */
        return 1;
    }
    if (phi > v->A0 + v->A1 + v->rom_tolerance) {
        *end = t;                       /* or leaves it upwards */
        return 1;
    }
    top = v->A0 + v->A1 - v->rom_tolerance;
    for (;;) {
        ctl_rising_window(v, s->rom_k, &start, &stop);
        if (t < start - close_tol(t, start))
            return 0;
        if (phi >= top)
            s->rom_hit = 1;
        if (t < stop - close_tol(t, stop))
            return 0;
        /* First communication point at or after the top's time: judged. */
        if (!s->rom_hit) {
            *end = t;
            return 1;
        }
        s->rom_k += 1;
        s->rom_hit = 0;
        s->rom_tops += 1;
    }
}

double ctl_evaluate(const ctl_values *v, ctl_state *s, double t, double t_start,
                    int commit, ctl_outputs *out)
{
    double phi_r, omega_r, alpha_r, jerk, fit, M, D, a_ff, command, a, t_count, end;
    int over, cause, reps;
    double t_over, peak;
    ctl_state work = *s;                /* the rom bookkeeping, changed on a copy */
    reference_motion(t, v->A0, v->A1, v->Omega, &phi_r, &omega_r, &alpha_r, &jerk);
    fit = s->fit;
    M = v->M_resist;
    D = ctl_gain(v) * fit;
    a_ff = pydiv(v, ctl_F(v, t, M, NULL), fit);
    over = s->over;
    cause = s->cause;
    t_over = s->t_over;
    peak = s->peak;
    /* Until the first step: the motion the initialization set (frozen at
     * fmi2ExitInitializationMode); then the prediction of the last step. */
    command = a_ff + pydiv(v, s->feedback, D);   /* not clipped */
    if (!over) {
        peak = pymax(peak, a_ff);
        if (v->stop == CTL_SATURATION && (a_ff >= 1.0 || command >= 1.0)) {
            over = 1;
            cause = CTL_SATURATION;
            t_over = t;
        }
    }
    a = over ? 0.0 : pymin(pymax(command, 0.0), 1.0);
    if (commit && !over && v->stop == CTL_ROM) {
        /* The sample measured now ends the set from the next step on (the
         * command of this step is already out). */
        if (ctl_rom_sample(v, t, v->phi, &work, &end)) {
            over = 1;
            cause = CTL_ROM;
            t_over = end;
        }
    }
    if (commit) {
        s->over = over;
        s->cause = cause;
        s->t_over = t_over;
        s->rom_k = work.rom_k;
        s->rom_hit = work.rom_hit;
        s->rom_tops = work.rom_tops;
        s->peak = peak;
    }
    t_count = over ? t_over : t;
    reps = (int)floor(t_count * v->Omega / TWO_PI + 1e-9);
    if (v->stop == CTL_ROM && (long long)reps > work.rom_tops)
        reps = (int)work.rom_tops;
    if (out) {
        out->a = a;
        out->a_ff = a_ff;
        out->a_ff_peak = peak;
        out->phi_ref = phi_r;
        out->omega_ref = omega_r;
        out->alpha_ref = alpha_r;
        out->fit_est = fit;
        out->reps = reps;
        out->set_over = over;
        out->stop_cause = cause;
        out->t_over = over ? t_start + t_over : NOT_OVER;
    }
    return a;
}

/* --- the scan over one step ------------------------------------------------ */

typedef struct {
    const ctl_values *v;
    double t0, f0, k, fit_inf, M;
} scan_ctx;

static double scan_fit(const scan_ctx *c, double t, double *dfit)
{
    double e = (c->f0 - c->fit_inf) * exp(-c->k * (t - c->t0));
    if (dfit)
        *dfit = -c->k * e;
    return c->fit_inf + e;
}

static double scan_ratio(const scan_ctx *c, double t)
{
    double F = ctl_F(c->v, t, c->M, NULL);
    return pydiv(c->v, F, scan_fit(c, t, NULL));
}

static double scan_slope(double t, void *ctx)       /* sign of d a_ff / dt */
{
    const scan_ctx *c = (const scan_ctx *)ctx;
    double dF, df;
    double F = ctl_F(c->v, t, c->M, &dF);
    double f = scan_fit(c, t, &df);
    return dF * f - F * df;
}

static double scan_excess(double t, void *ctx)      /* a_ff - 1, times fit */
{
    const scan_ctx *c = (const scan_ctx *)ctx;
    return ctl_F(c->v, t, c->M, NULL) - scan_fit(c, t, NULL);
}

int ctl_scan(const ctl_values *v, const ctl_state *s, double t0, double h, double a,
             double M, int crossing, double *peak_out, double *t_cross)
{
    scan_ctx c;
    double n, i, u0, p0, r0, peak = -INFINITY;
    c.v = v;
    c.t0 = t0;
    c.M = M;
    isometric_fitness(a, v->fit_min, v->T_fat, v->T_rec_eff, &c.k, &c.fit_inf);
    c.f0 = s->fit;
    n = pymax(1.0, ceil(h * pymax(v->Omega, c.k) / SCAN_ANGLE));
    u0 = t0;
    p0 = scan_slope(t0, &c);
    r0 = scan_ratio(&c, t0);
    for (i = 1.0; i <= n; i += 1.0) {
        double u1 = t0 + h * i / n;
        double p1 = scan_slope(u1, &c), r1 = scan_ratio(&c, u1);
        double best, at;
        if (r0 >= r1) {
            best = r0;
            at = u0;
        } else {
            best = r1;
            at = u1;
        }
        if (p0 > 0.0 && p1 < 0.0) {     /* interior maximum */
            double um = regula_falsi(scan_slope, &c, u0, u1, p0, p1, 1e-13);
            double rm = scan_ratio(&c, um);
            if (rm > best) {
                best = rm;
                at = um;
            }
        }
        if (crossing && best >= 1.0) {
            /* a_ff rises to best at at (one maximum per sub-interval): it
             * crosses 1 once before. */
            double e0 = scan_excess(u0, &c);
            if (e0 >= 0.0) {
                *peak_out = pymax(peak, r0);
                *t_cross = u0;
                return 1;
            }
            *t_cross = regula_falsi(scan_excess, &c, u0, at, e0, scan_excess(at, &c), 1e-13);
            *peak_out = pymax(peak, 1.0);
            return 1;
        }
        peak = pymax(peak, best);
        u0 = u1;
        p0 = p1;
        r0 = r1;
    }
    *peak_out = peak;
    return 0;
}

/* --- initialization and stepping ------------------------------------------- */

void ctl_initialize(ctl_values *v, ctl_state *s)
{
    v->T_rec_eff = ctl_effective_T_rec(v);
    s->fit = 1.0;
    s->over = 0;
    s->cause = CTL_RUNNING;
    s->t_over = 0.0;
    s->rom_k = 1;
    s->rom_hit = 0;
    s->rom_tops = 0;
    s->peak = -INFINITY;
    s->feedback = ctl_feedback(v, 0.0, v->phi, v->omega);
}

double ctl_feedback(const ctl_values *v, double t, double phi, double omega)
{
    double wn = v->omega_n, phi_r, omega_r, alpha_r, jerk;
    reference_motion(t, v->A0, v->A1, v->Omega, &phi_r, &omega_r, &alpha_r, &jerk);
    return v->Theta * (wn * wn * (phi_r - phi) + 2.0 * v->zeta * wn * (omega_r - omega));
}

double ctl_predicted_feedback(const ctl_values *v, double tl, double h, double a,
                              double fit)
{
    double alpha = (ctl_gain(v) * fit * a - v->M_resist) / v->Theta;
    return ctl_feedback(v, tl + h, v->phi + v->omega * h + 0.5 * alpha * h * h,
                        v->omega + alpha * h);
}

int ctl_step_too_long(const ctl_values *v, double h, double *quarter)
{
    *quarter = 0.25 * TWO_PI / v->Omega;
    /* A sample judges the window it closes only: with longer steps one
     * sample would stand for the tops of several repetitions. */
    return v->stop == CTL_ROM && h > *quarter + close_tol(h, *quarter);
}

void ctl_advance(const ctl_values *v, ctl_state *s, double tl, double h)
{
    double a, fit_tl, k, fit_inf;
    a = ctl_evaluate(v, s, tl, 0.0, 1, NULL);
    fit_tl = s->fit;
    if (h > 0.0) {
        s->feedback = ctl_predicted_feedback(v, tl, h, a, fit_tl);
        if (!s->over) {
            double peak, t_cross;
            int hit = ctl_scan(v, s, tl, h, a, v->M_resist, v->stop == CTL_SATURATION,
                               &peak, &t_cross);
            s->peak = pymax(s->peak, peak);
            if (hit) {
                s->over = 1;
                s->cause = CTL_SATURATION;
                s->t_over = t_cross;
            }
        }
        isometric_fitness(a, v->fit_min, v->T_fat, v->T_rec_eff, &k, &fit_inf);
        s->fit = fit_inf + (s->fit - fit_inf) * exp(-k * h);
    }
}

/* --- the model of the FMU (nrm_model.h) ---------------------------------------
 *
 * The methods of ActivationControllerModel that the base calls, over the
 * functions above: the values and slots go into ctl_values / ctl_state and
 * back. */

/* The slots of self.s (besides the clock), in this order. */
enum { S_fit, S_over, S_cause, S_t_over, S_rom_k, S_rom_hit, S_rom_tops, S_peak,
       S_feedback, N_SLOTS };

static const nrm_slot slots[N_SLOTS] = {
    {"fit", NRM_SLOT_REAL, 0},
    {"over", NRM_SLOT_FLAG, 0},
    {"cause", NRM_SLOT_WHOLE, 0},
    {"t_over", NRM_SLOT_REAL, 0},
    {"rom[0]", NRM_SLOT_WHOLE, 0},
    {"rom[1]", NRM_SLOT_FLAG, 0},
    {"rom[2]", NRM_SLOT_WHOLE, 0},
    {"peak", NRM_SLOT_REAL, 0},         /* -inf (None) until the first step */
    {"feedback", NRM_SLOT_REAL, 0},
};

#define ZERO_DIVISION "internal error ZeroDivisionError: float division by zero"

static void get_values(const double *x, ctl_values *v, int *fault)
{
    v->fault = fault;
    v->A0 = x[V_A0];
    v->A1 = x[V_A1];
    v->Omega = x[V_Omega];
    v->M_max = x[V_M_max];
    v->fit_min = x[V_fit_min];
    v->T_fat = x[V_T_fat];
    v->T_rec = x[V_T_rec];
    v->Theta = x[V_Theta];
    v->fl_bar = x[V_fl_bar];
    v->fv_bar = x[V_fv_bar];
    v->omega_n = x[V_omega_n];
    v->zeta = x[V_zeta];
    v->stop = (int)x[V_stop];
    v->rom_tolerance = x[V_rom_tolerance];
    v->phi = x[V_phi];
    v->omega = x[V_omega];
    v->M_resist = x[V_M_resist];
    v->T_rec_eff = x[V_T_rec_eff];
}

static void get_state(const double *x, ctl_state *s)
{
    s->fit = x[S_fit];
    s->over = x[S_over] != 0.0;
    s->cause = (int)x[S_cause];
    s->t_over = x[S_t_over];
    s->rom_k = (long long)x[S_rom_k];
    s->rom_hit = x[S_rom_hit] != 0.0;
    s->rom_tops = (long long)x[S_rom_tops];
    s->peak = x[S_peak];
    s->feedback = x[S_feedback];
}

static void put_state(const ctl_state *s, double *x)
{
    x[S_fit] = s->fit;
    x[S_over] = s->over ? 1.0 : 0.0;
    x[S_cause] = (double)s->cause;
    x[S_t_over] = s->t_over;
    x[S_rom_k] = (double)s->rom_k;
    x[S_rom_hit] = s->rom_hit ? 1.0 : 0.0;
    x[S_rom_tops] = (double)s->rom_tops;
    x[S_peak] = s->peak;
    x[S_feedback] = s->feedback;
}

static int publish(nrm_instance *inst)
{
    ctl_values v;
    ctl_state s;
    ctl_outputs o;
    double *x = inst->v;
    int fault = 0;
    get_values(x, &v, &fault);
    get_state(inst->s, &s);
    ctl_evaluate(&v, &s, inst->tl, inst->t_start, 0, &o);
    if (fault)
        return nrm_fail(inst, ZERO_DIVISION);
    x[V_a] = o.a;
    x[V_a_ff] = o.a_ff;
    x[V_a_ff_peak] = o.a_ff_peak;
    x[V_phi_ref] = o.phi_ref;
    x[V_omega_ref] = o.omega_ref;
    x[V_alpha_ref] = o.alpha_ref;
    x[V_fit_est] = o.fit_est;
    x[V_reps] = (double)o.reps;
    x[V_set_over] = o.set_over ? 1.0 : 0.0;
    x[V_stop_cause] = (double)o.stop_cause;
    x[V_t_over] = o.t_over;
    x[V_valid] = inst->failed ? 0.0 : 1.0;
    return NRM_OK;
}

static void after_set(nrm_instance *inst, int var)
{
    nrm_kind kind = inst->model->vars[var].kind;
    if (kind == NRM_PARAMETER) {
        ctl_values v;
        get_values(inst->v, &v, NULL);
        inst->v[V_T_rec_eff] = ctl_effective_T_rec(&v);
    }
    if (inst->initialized && kind == NRM_INPUT)
        publish(inst);
}

static int initialize(nrm_instance *inst)
{
    ctl_values v;
    ctl_state s;
    get_values(inst->v, &v, NULL);
    ctl_initialize(&v, &s);
    inst->v[V_T_rec_eff] = v.T_rec_eff;
    put_state(&s, inst->s);
    return NRM_OK;
}

static int advance(nrm_instance *inst, double tl, double h)
{
    ctl_values v;
    ctl_state s;
    double quarter;
    int fault = 0;
    get_values(inst->v, &v, &fault);
    if (ctl_step_too_long(&v, h, &quarter))
        return nrm_fail(inst, "communication step %r s is longer than a quarter period "
                        "of the reference (%g s) allowed with stop = rom (the range is "
                        "judged at the communication points)", h, quarter);
    get_state(inst->s, &s);
    ctl_advance(&v, &s, tl, h);
    put_state(&s, inst->s);
    return fault ? nrm_fail(inst, ZERO_DIVISION) : NRM_OK;
}

/* _check_state: ranges and consistency of the saved slots. */
static int check_state(nrm_instance *ref)
{
    ctl_values v;
    ctl_state s;
    const nrm_var *lim = &ref->model->vars[V_M_resist];
    double tl = ref->tl, bound;
    const char *flag[2] = {"False", "True"};
    int fault = 0;
    get_values(ref->v, &v, &fault);
    get_state(ref->s, &s);
    if (nrm_check_range(ref, "fit_est", s.fit, v.fit_min * (1.0 - 1e-6), 1.0, "1"))
        return NRM_ERROR;
    if (!(s.cause == CTL_RUNNING || s.cause == CTL_SATURATION || s.cause == CTL_ROM)
        || s.over != (s.cause != CTL_RUNNING))
        return nrm_fail(ref, "FMU state: stop_cause = %lld with set_over = %s is not "
                        "allowed", (long long)ref->s[S_cause], flag[s.over]);
    if (nrm_check_range(ref, "t_over", s.t_over, 0.0, tl + 1e-9 * pymax(1.0, tl), "s"))
        return NRM_ERROR;
    if (s.rom_k < 1 || !(0 <= s.rom_tops && s.rom_tops < s.rom_k))
        return nrm_fail(ref, "FMU state: rom = [%lld, %s, %lld] is not [window >= 1, top "
                        "reached, tops < window]", s.rom_k, flag[s.rom_hit], s.rom_tops);
    if (v.stop == CTL_SATURATION && !(s.rom_k == 1 && !s.rom_hit && s.rom_tops == 0))
        return nrm_fail(ref, "FMU state: rom = [%lld, %s, %lld] with stop = saturation",
                        s.rom_k, flag[s.rom_hit], s.rom_tops);
    if (v.stop == CTL_ROM && !s.over) {
        double windows = tl * v.Omega / TWO_PI;
        if (!((double)s.rom_k >= windows - 3.0 && (double)s.rom_k <= windows + 3.0))
            return nrm_fail(ref, "FMU state: rom window = %lld is out of range; allowed: "
                            "[%b, %b]", s.rom_k, windows - 3.0, windows + 3.0);
    }
    /* a_ff = (Theta alpha + M_resist) / (M_max fl_bar fv_bar fit_est) for
     * any allowed M_resist; -inf (None) until the first step. */
    bound = pydiv(&v, v.Theta * v.A1 * pow(v.Omega, 2.0) + pymax(fabs(lim->lo), fabs(lim->hi)),
                  ctl_gain(&v) * v.fit_min * (1.0 - 1e-6));
    if (fault)
        return nrm_fail(ref, ZERO_DIVISION);
    if (s.peak == -INFINITY && ref->n == 0.0)
        return NRM_OK;
    return nrm_check_range(ref, "a_ff_peak", s.peak, -bound, bound, "1");
}

const nrm_model nrm_this_model = {
    NRM_MODEL_NAME, NRM_GUID, nrm_vars, NRM_N_VARS,
    slots, N_SLOTS,
    0,
    NULL, NULL, after_set, NULL, initialize, advance, publish,
    NULL, check_state
};
