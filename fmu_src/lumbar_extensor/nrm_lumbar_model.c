/* nrm_lumbar_model.c -- the LumbarExtensor model in C: nrm_lumbar_model.py
 * method by method (the Python model is the readable reference, see its
 * docstrings for the modes, the events and the state checks; the tests
 * hold the two equal). The variable table and every bound and constant
 * come from the generated nrm_vars.h / nrm_limits.h; the shared behaviour
 * (validation, error state, clock, FMU states) from nrm_model_base.c.
 *
 * Python's self.s becomes the slot array inst->s (S_<key>); a Python
 * method self._name(...) becomes the static function name(inst, ...).
 * Python's x ** 2 is libm's pow(x, 2.0), which differs from x * x by an ulp
 * for about one x in a thousand: it is written pow(x, 2.0) here too. */
#include "nrm_model.h"
#include "nrm_vars.h"
#include "nrm_limits.h"
#include "nrm_lumbar_physics.h"

#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#define DYNAMIC MODEL_DYNAMIC
#define ISOMETRIC MODEL_ISOMETRIC
#define INVERSE MODEL_INVERSE

/* The keys of self.s (without the clock), and in which modes they exist
   (bit 1: mode 1, bit 2: mode 2, bit 4: mode 3). */
enum {
    S_mode, S_exh, S_t_exh, S_reps,
    /* mode 3 */
    S_h, S_n_per, S_fit_min, S_T_fat, S_T_rec, S_t0, S_m_in, S_Mext_in, S_M_resist,
    S_const, S_c0, S_c1, S_w, S_tg, S_k, S_tc, S_fitc, S_Fc, S_dFc, S_dfitc, S_t_M,
    S_M0, S_peak,
    /* modes 1 and 2 (x = [phi, omega, fit, M_meas]) */
    S_h1, S_x_phi, S_x_omega, S_x_fit, S_x_M_meas, S_top, S_bottom, S_sat_since,
    S_alpha, S_stop,
    N_SLOTS
};

#define R NRM_SLOT_REAL
#define W NRM_SLOT_WHOLE
#define F NRM_SLOT_FLAG
static const nrm_slot slots[N_SLOTS] = {
    {"mode", W, 1}, {"exh", F, 0}, {"t_exh", R, 0}, {"reps", W, 0},
    {"h", R, 1}, {"n_per", W, 1}, {"fit_min", R, 1}, {"T_fat", R, 1}, {"T_rec", R, 1},
    {"t0", R, 1}, {"m_in", R, 1}, {"Mext_in", R, 1}, {"M_resist", R, 1},
    {"const", F, 1}, {"c0", R, 1}, {"c1", R, 1}, {"w", R, 1}, {"tg", R, 0}, {"k", W, 0},
    {"tc", R, 0}, {"fitc", R, 0}, {"Fc", R, 0}, {"dFc", R, 0}, {"dfitc", R, 0},
    {"t_M", R, 0}, {"M0", R, 0}, {"peak", R, 0},
    {"h1", R, 1}, {"x[0]", R, 0}, {"x[1]", R, 0}, {"x[2]", R, 0}, {"x[3]", R, 0},
    {"top", F, 0}, {"bottom", F, 0}, {"sat_since", NRM_SLOT_OPTIONAL, 0},
    {"alpha", R, 0}, {"stop", R, 0},
};
#undef R
#undef W
#undef F

static const unsigned char slot_modes[N_SLOTS] = {
    7, 7, 7, 7,
    4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 7, /* peak: all */
    1, 3, 3, 3, 3, 3, 3, 3, 3, 3,
};

#define NONE NAN    /* Python's None (sat_since) */

static double pmin(double a, double b) { return b < a ? b : a; }   /* Python's min */
static double pmax(double a, double b) { return b > a ? b : a; }   /* Python's max */

/* ------------------------------------------------------------------ */
/* Values                                                             */
/* ------------------------------------------------------------------ */

static void derived_parameters(double *v, double *theta_total, double *r_load_eff) {
    double theta, r_load;
    v[V_T_rec_eff] = v[V_T_rec] > 0.0 ? v[V_T_rec] : NRM_T_REC_PER_T_FAT * v[V_T_fat];
    theta = v[V_Theta] > 0.0 ? v[V_Theta] : NRM_THETA_PER_M_P_H_S2 * v[V_m_P] * pow(v[V_h_S], 2.0);
    r_load = v[V_r_load] > 0.0 ? v[V_r_load] : NRM_R_LOAD_PER_H_S * v[V_h_S];
    *theta_total = theta + v[V_Theta_device];
    *r_load_eff = r_load;
}

static void after_set(nrm_instance *inst, int var) {
    if (nrm_vars[var].kind == NRM_PARAMETER)
        derived_parameters(inst->v, &inst->v[V_Theta_total], &inst->v[V_r_load_eff]);
}

static int refuse_activation(nrm_instance *inst, double a) {
    if (a != 0.0)
        return nrm_fail(inst, "input a = %r is not used in mode 3 (inverse: the FMU computes "
                        "the activation the reference motion needs); set mode = 1 to drive "
                        "the trunk with a, or leave a at 0", a);
    return NRM_OK;
}

static int check_value(nrm_instance *inst, int var, double value) {
    if (var == V_a && inst->initialized && inst->v[V_mode] == INVERSE)
        return refuse_activation(inst, value);
    return NRM_OK;
}

static int check_all(nrm_instance *inst) {
    const double *v = inst->v;
    double tol = 4.0 * nrm_ulp(NRM_PI);
    int mode = (int)v[V_mode];
    if (mode == INVERSE && refuse_activation(inst, v[V_a]) != NRM_OK) return NRM_ERROR;
    if (!(v[V_phi_min] < v[V_phi_max]))
        return nrm_fail(inst, "phi_min = %r rad must be below phi_max = %r rad",
                        v[V_phi_min], v[V_phi_max]);
    if (!(v[V_phi_min] <= v[V_phi0] && v[V_phi0] <= v[V_phi_max]))
        return nrm_fail(inst, "phi0 = %r rad is outside the end stops; allowed: "
                        "[phi_min, phi_max] = [%b, %b] rad", v[V_phi0], v[V_phi_min],
                        v[V_phi_max]);
    if (mode == INVERSE && !(v[V_phi_min] <= v[V_A0] - v[V_A1] + tol &&
                             v[V_A0] + v[V_A1] - tol <= v[V_phi_max]))
        return nrm_fail(inst, "the reference motion A0 +/- A1 = [%r, %r] rad leaves the end "
                        "stops [%r, %r] rad", v[V_A0] - v[V_A1], v[V_A0] + v[V_A1],
                        v[V_phi_min], v[V_phi_max]);
    if (mode == DYNAMIC && v[V_rep_tolerance] < v[V_A1] &&
        !(v[V_A0] + v[V_A1] - v[V_rep_tolerance] <= v[V_phi_max] + tol &&
          v[V_A0] - v[V_A1] + v[V_rep_tolerance] >= v[V_phi_min] - tol))
        return nrm_fail(inst, "repetitions could never be counted: A0 +/- (A1 - "
                        "rep_tolerance) = [%r, %r] rad lies beyond the end stops [%r, %r] rad",
                        v[V_A0] - v[V_A1] + v[V_rep_tolerance],
                        v[V_A0] + v[V_A1] - v[V_rep_tolerance], v[V_phi_min], v[V_phi_max]);
    if (v[V_fv_curve] != 0.0) {
        double omegas[3], w = v[V_A1] * v[V_Omega];
        char where[160], num[32];
        int n = 0, i;
        if (mode == INVERSE) {
            snprintf(where, sizeof where, "omega = +/-A1 Omega = +/-%s rad/s", nrm_repr(w, num));
            omegas[n++] = -w;
            omegas[n++] = w;
        } else if (mode == DYNAMIC) {
            snprintf(where, sizeof where, "omega0 = %s rad/s", nrm_repr(v[V_omega0], num));
            omegas[n++] = v[V_omega0];
        } else {
            snprintf(where, sizeof where, "omega = 0 (isometric)");
            omegas[n++] = 0.0;
        }
        omegas[n++] = 0.0;
        for (i = 0; i < n; i++) {
            double fv = force_velocity(omegas[i], v[V_r_L], v[V_v_m], v[V_fv_a0], v[V_fv_a1],
                                       v[V_fv_a2], v[V_fv_a3]);
            if (fv <= 0.0)
                return nrm_fail(inst, "the force-velocity factor of eq. (8) is %r at %s; it "
                                "must be > 0 there: check fv_a0..fv_a3 and v_m", fv, where);
        }
    }
    return NRM_OK;
}

static double mechanical_rate(const double *v) {
    double theta = v[V_Theta_total];
    double fl_max = v[V_fl_curve] != 0.0 ? 1.0 : v[V_fl_bar];
    double fv_max, damping, stiffness = 0.0;
    if (v[V_fv_curve] != 0.0) {
        fv_max = fabs(v[V_fv_a0]) + fabs(v[V_fv_a1]) * NRM_PI / 2.0;
        damping = v[V_M_max] * fl_max * fabs(v[V_fv_a1] * v[V_fv_a2]) * v[V_r_L] / v[V_v_m];
    } else {
        fv_max = v[V_fv_bar];
        damping = 0.0;
    }
    if (v[V_fl_curve] != 0.0) {
        double slope = sqrt(2.0 / NRM_E) * v[V_r_L] / (v[V_l_opt] * v[V_epsilon]);
        stiffness = sqrt(v[V_M_max] * fv_max * slope / theta);
    }
    return pmax(damping / theta, stiffness);
}

/* --- muscle factors ------------------------------------------------- */

static double fl(const double *v, double phi) {
    if (v[V_fl_curve] == 0.0) return v[V_fl_bar];
    return force_length(phi, v[V_r_L], v[V_l0], v[V_l_opt], v[V_epsilon]);
}

static double fv(const double *v, double omega) {
    if (v[V_fv_curve] == 0.0) return v[V_fv_bar];
    return pmax(0.0, force_velocity(omega, v[V_r_L], v[V_v_m], v[V_fv_a0], v[V_fv_a1],
                                    v[V_fv_a2], v[V_fv_a3]));
}

static double fv_isometric(const double *v) { return v[V_fv_curve] != 0.0 ? fv(v, 0.0) : 1.0; }

/* ------------------------------------------------------------------ */
/* Mode 3 (inverse)                                                   */
/* ------------------------------------------------------------------ */

/* _F: required f_fat (eq. 16) and its time derivative at local t. */
static void F_of(const nrm_instance *inst, double t, int with_slope, double *F, double *dF) {
    const double *v = inst->v, *s = inst->s;
    double theta, phi, omega, alpha, jerk, fl_, fv_, N, D, dD = 0.0;
    if (s[S_const] != 0.0) {
        double c1 = s[S_c1], w = s[S_w];
        *F = s[S_c0] + c1 * sin(w * t);
        *dF = with_slope ? c1 * w * cos(w * t) : 0.0;
        return;
    }
    theta = v[V_Theta_total];
    reference_motion(t, v[V_A0], v[V_A1], v[V_Omega], &phi, &omega, &alpha, &jerk);
    fl_ = fl(v, phi);
    fv_ = fv(v, omega);
    *F = required_f_fat(alpha, s[S_M_resist], theta, v[V_M_max], fl_, fv_);
    if (!with_slope) { *dF = 0.0; return; }
    N = theta * alpha + s[S_M_resist];
    D = v[V_M_max] * fl_ * fv_;
    if (v[V_fl_curve] != 0.0)
        dD += (v[V_M_max] * fv_ * omega
               * force_length_slope(phi, v[V_r_L], v[V_l0], v[V_l_opt], v[V_epsilon]));
    if (v[V_fv_curve] != 0.0)
        dD += (v[V_M_max] * fl_ * alpha
               * force_velocity_slope(omega, v[V_r_L], v[V_v_m], v[V_fv_a0], v[V_fv_a1],
                                      v[V_fv_a2], v[V_fv_a3]));
    *dF = (theta * jerk * D - N * dD) / (D * D);
}

static double rate(const nrm_instance *inst, double fit, double F) {
    const double *s = inst->s;
    return inverse_fitness_rate(fit, F, s[S_fit_min], s[S_T_fat], s[S_T_rec]);
}

static void start_segment(nrm_instance *inst, double t0, double fit0, double M_meas0) {
    const double *v = inst->v;
    double *s = inst->s, F, dF;
    s[S_m_in] = v[V_m];
    s[S_Mext_in] = v[V_M_ext];
    s[S_M_resist] = load_moment(v[V_m], v[V_r_load_eff], v[V_g]) + v[V_M_ext];
    s[S_const] = !(v[V_fl_curve] != 0.0 || v[V_fv_curve] != 0.0);
    if (s[S_const] != 0.0) {
        s[S_c0] = required_f_fat(0.0, s[S_M_resist], v[V_Theta_total], v[V_M_max],
                                 v[V_fl_bar], v[V_fv_bar]);
        s[S_c1] = required_f_fat(-v[V_A1] * pow(v[V_Omega], 2.0), 0.0,
                                 v[V_Theta_total], v[V_M_max], v[V_fl_bar], v[V_fv_bar]);
        s[S_w] = v[V_Omega];
    }
    s[S_tg] = t0;
    s[S_k] = 0.0;
    s[S_tc] = t0;
    s[S_fitc] = fit0;
    F_of(inst, t0, 1, &F, &dF);
    s[S_Fc] = F;
    s[S_dFc] = dF;
    s[S_dfitc] = rate(inst, fit0, F);
    s[S_t_M] = t0;
    s[S_M0] = M_meas0;
}

/* The RK4 step of eq. (17) from (t0, fit0, rate d0) over dt with F at the
   midpoint (Fm) and the end (F1): fit and rate at the end. */
static int rk4_core(nrm_instance *inst, double t0, double fit0, double d0, double dt,
                    double Fm, double F1, double *fit1, double *d1) {
    double k2 = rate(inst, fit0 + 0.5 * dt * d0, Fm);
    double k3 = rate(inst, fit0 + 0.5 * dt * k2, Fm);
    double k4 = rate(inst, fit0 + dt * k3, F1);
    double f = fit0 + dt / 6.0 * (d0 + 2.0 * k2 + 2.0 * k3 + k4);
    if (!(f > 0.0 && isfinite(f)))
        return nrm_fail(inst, "numerical failure in mode 3 near t = %r s: fitness %r",
                        inst->t_start + t0 + dt, f);
    *fit1 = f;
    *d1 = rate(inst, f, F1);
    return NRM_OK;
}

/* _rk4: one RK4 step of eq. (17); fit, F, dF and dfit at t0 + dt. */
static int rk4(nrm_instance *inst, double t0, double fit0, double F0, double dfit0,
               double dt, double *fit1, double *F1, double *dF1, double *d1) {
    const double *s = inst->s;
    double Fm, dummy;
    (void)F0;
    if (s[S_const] != 0.0) {
        double c0 = s[S_c0], c1 = s[S_c1], w = s[S_w], x;
        Fm = c0 + c1 * sin(w * (t0 + 0.5 * dt));
        x = w * (t0 + dt);
        *F1 = c0 + c1 * sin(x);
        *dF1 = c1 * w * cos(x);
    } else {
        F_of(inst, t0 + 0.5 * dt, 0, &Fm, &dummy);
        F_of(inst, t0 + dt, 1, F1, dF1);
    }
    return rk4_core(inst, t0, fit0, dfit0, dt, Fm, *F1, fit1, d1);
}

typedef struct {
    nrm_instance *inst;
    double t0, dt, fit0, fit1, d0, d1;
} scan_ctx;

/* d a / dt times fit^2 along the Hermite interpolant (its sign) */
static double scan_slope(double x, void *p) {
    scan_ctx *c = (scan_ctx *)p;
    double fit, dfit, F, dF;
    hermite(x, c->dt, c->fit0, c->fit1, c->d0, c->d1, &fit, &dfit);
    F_of(c->inst, c->t0 + x * c->dt, 1, &F, &dF);
    return dF * fit - F * dfit;
}

/* a - 1, times fit */
static double scan_excess(double x, void *p) {
    scan_ctx *c = (scan_ctx *)p;
    double fit, dfit, F, dF;
    F_of(c->inst, c->t0 + x * c->dt, 0, &F, &dF);
    hermite(x, c->dt, c->fit0, c->fit1, c->d0, c->d1, &fit, &dfit);
    return F - fit;
}

/* _scan: peak of a = F/fit on the step and the first time a reaches 1
   (*t_cross NaN if none). */
static int scan(nrm_instance *inst, double t0, double dt, double fit0, double fit1,
                double F0, double F1, double dF0, double dF1, double d0, double d1,
                int exhausted, double *peak_out, double *t_cross) {
    double a0 = F0 / fit0, a1 = F1 / fit1, peak, s_peak, g0, g1;
    scan_ctx c;
    c.inst = inst; c.t0 = t0; c.dt = dt; c.fit0 = fit0; c.fit1 = fit1; c.d0 = d0; c.d1 = d1;
    if (a0 >= a1) { peak = a0; s_peak = 0.0; }
    else { peak = a1; s_peak = 1.0; }
    g0 = dF0 * fit0 - F0 * d0;
    g1 = dF1 * fit1 - F1 * d1;
    *t_cross = NONE;
    if (g0 > 0.0 && g1 < 0.0) {
        double s_max = regula_falsi(scan_slope, &c, 0.0, 1.0, g0, g1, 1e-13);
        double fit, F_max, dF, dd, a_max;
        if (rk4(inst, t0, fit0, F0, d0, s_max * dt, &fit, &F_max, &dF, &dd) != NRM_OK)
            return NRM_ERROR;
        a_max = F_max / fit;
        if (a_max > peak) { peak = a_max; s_peak = s_max; }
    }
    *peak_out = peak;
    if (peak < 1.0 || exhausted) return NRM_OK;
    if (a0 >= 1.0) { *t_cross = t0; return NRM_OK; }
    {
        double s_cross = regula_falsi(scan_excess, &c, 0.0, s_peak, F0 - fit0,
                                      scan_excess(s_peak, &c), 1e-13);
        *t_cross = t0 + s_cross * dt;
    }
    return NRM_OK;
}

/* The times an integration runs through: one time, or the grid steps
   k+1 .. k+n of the segment. */
typedef struct {
    int grid;
    double t;               /* one time */
    double k, n, i;         /* grid steps */
} times_src;

static int next_time(const nrm_instance *inst, times_src *ts, double *t1) {
    if (!ts->grid) {
        if (ts->i > 0.0) return 0;
        ts->i = 1.0;
        *t1 = ts->t;
        return 1;
    }
    if (ts->i >= ts->n) return 0;
    ts->i += 1.0;
    *t1 = inst->s[S_tg] + (ts->k + ts->i) * inst->s[S_h];
    return 1;
}

/* The points of _integrate_const: _points (from the committed point, for
   times) or _grid_points (the grid's values from one period). */
static int next_point(const nrm_instance *inst, times_src *ts, double *tc, double *t1,
                      double *Fm, double *F1, double *dF1) {
    const double *s = inst->s;
    double c0 = s[S_c0], c1 = s[S_c1], w = s[S_w];
    if (ts->grid) {
        double K, j, tg = s[S_tg], h = s[S_h], a, b;
        if (ts->i >= ts->n) return 0;
        ts->i += 1.0;
        K = ts->k + ts->i;
        j = fmod(K - 1.0, s[S_n_per]);
        a = tg + j * h;
        b = tg + (j + 1.0) * h;
        *t1 = tg + K * h;
        *Fm = c0 + c1 * sin(w * (a + 0.5 * (b - a)));
        *F1 = c0 + c1 * sin(w * b);
        *dF1 = c1 * w * cos(w * b);
        return 1;
    } else {
        double x;
        if (!next_time(inst, ts, t1)) return 0;
        x = w * (*tc + (*t1 - *tc));
        *Fm = c0 + c1 * sin(w * (*tc + 0.5 * (*t1 - *tc)));
        *F1 = c0 + c1 * sin(x);
        *dF1 = c1 * w * cos(x);
        *tc = *t1;
        return 1;
    }
}

typedef struct { double fit, F, peak; int exh; double t_exh; } inverse_out;

/* _integrate_const: RK4 steps with constant f_fl and f_fv. */
static int integrate_const(nrm_instance *inst, times_src *ts, int commit, inverse_out *out) {
    double *s = inst->s;
    double tc = s[S_tc], fit0 = s[S_fitc], F0 = s[S_Fc], dF0 = s[S_dFc], d0 = s[S_dfitc];
    double peak = s[S_peak], t_exh = s[S_t_exh], g0, t1, Fm, F1, dF1, src_tc = s[S_tc];
    int exh = s[S_exh] != 0.0;
    g0 = dF0 * fit0 - F0 * d0;
    while (next_point(inst, ts, &src_tc, &t1, &Fm, &F1, &dF1)) {
        double dt = t1 - tc, fit1, d1, a1, g1;
        if (rk4_core(inst, tc, fit0, d0, dt, Fm, F1, &fit1, &d1) != NRM_OK) return NRM_ERROR;
        a1 = F1 / fit1;
        if (a1 > peak) peak = a1;
        g1 = dF1 * fit1 - F1 * d1;
        if ((g0 > 0.0 && g1 < 0.0) || (!exh && (a1 >= 1.0 || F0 >= fit0))) {
            double p, t_cross;
            if (scan(inst, tc, dt, fit0, fit1, F0, F1, dF0, dF1, d0, d1, exh, &p, &t_cross)
                != NRM_OK)
                return NRM_ERROR;
            if (p > peak) peak = p;
            if (!isnan(t_cross)) { exh = 1; t_exh = t_cross; }
        }
        tc = t1; fit0 = fit1; F0 = F1; dF0 = dF1; d0 = d1; g0 = g1;
    }
    if (commit) {
        s[S_tc] = tc; s[S_fitc] = fit0; s[S_Fc] = F0; s[S_dFc] = dF0; s[S_dfitc] = d0;
        s[S_peak] = peak; s[S_exh] = exh; s[S_t_exh] = t_exh;
    }
    out->fit = fit0; out->F = F0; out->peak = peak; out->exh = exh; out->t_exh = t_exh;
    return NRM_OK;
}

/* _integrate: RK4 steps of eq. (17) from the committed point. */
static int integrate(nrm_instance *inst, times_src *ts, int commit, inverse_out *out) {
    double *s = inst->s;
    double tc, fit0, F0, dF0, d0, peak, t_exh, t1;
    int exh;
    if (s[S_const] != 0.0) return integrate_const(inst, ts, commit, out);
    tc = s[S_tc]; fit0 = s[S_fitc]; F0 = s[S_Fc]; dF0 = s[S_dFc]; d0 = s[S_dfitc];
    peak = s[S_peak]; exh = s[S_exh] != 0.0; t_exh = s[S_t_exh];
    while (next_time(inst, ts, &t1)) {
        double fit1, F1, dF1, d1, a1;
        if (rk4(inst, tc, fit0, F0, d0, t1 - tc, &fit1, &F1, &dF1, &d1) != NRM_OK)
            return NRM_ERROR;
        a1 = F1 / fit1;
        if (a1 > peak) peak = a1;
        if ((dF0 * fit0 - F0 * d0 > 0.0 && dF1 * fit1 - F1 * d1 < 0.0) ||
            (!exh && (a1 >= 1.0 || F0 >= fit0))) {
            double p, t_cross;
            if (scan(inst, tc, t1 - tc, fit0, fit1, F0, F1, dF0, dF1, d0, d1, exh, &p,
                     &t_cross) != NRM_OK)
                return NRM_ERROR;
            if (p > peak) peak = p;
            if (!isnan(t_cross)) { exh = 1; t_exh = t_cross; }
        }
        tc = t1; fit0 = fit1; F0 = F1; dF0 = dF1; d0 = d1;
    }
    if (commit) {
        s[S_tc] = tc; s[S_fitc] = fit0; s[S_Fc] = F0; s[S_dFc] = dF0; s[S_dfitc] = d0;
        s[S_peak] = peak; s[S_exh] = exh; s[S_t_exh] = t_exh;
    }
    out->fit = fit0; out->F = F0; out->peak = peak; out->exh = exh; out->t_exh = t_exh;
    return NRM_OK;
}

static int integrate_to(nrm_instance *inst, double t, int commit, inverse_out *out) {
    times_src ts = {0, 0.0, 0.0, 0.0, 0.0};
    ts.t = t;
    return integrate(inst, &ts, commit, out);
}

static double lag_at(const nrm_instance *inst, double t) {
    const double *v = inst->v, *s = inst->s;
    double c = s[S_M_resist];
    double b = -v[V_Theta_total] * v[V_A1] * pow(v[V_Omega], 2.0);
    return sinusoid_lag(t, s[S_t_M], s[S_M0], c, b, v[V_Omega], v[V_T_s]);
}

static int step_inverse(nrm_instance *inst, double t, double t_end) {
    const double *v = inst->v;
    double *s = inst->s, h, tg, k, slack, n;
    inverse_out out;
    if (v[V_m] != s[S_m_in] || v[V_M_ext] != s[S_Mext_in]) {
        double M_t;
        if (t > s[S_tc] && integrate_to(inst, t, 1, &out) != NRM_OK) return NRM_ERROR;
        M_t = lag_at(inst, t);
        start_segment(inst, t, s[S_fitc], M_t);
        if (t == s[S_t0]) s[S_peak] = s[S_Fc] / s[S_fitc];
    }
    h = s[S_h]; tg = s[S_tg]; k = s[S_k];
    slack = pmin(1e-9 * pmax(1.0, fabs(t_end)), 1e-3 * h);
    n = floor((t_end + slack - tg) / h) - k;
    if (n > 0.0) {
        times_src ts = {1, 0.0, 0.0, 0.0, 0.0};
        ts.k = k;
        ts.n = n;
        if (integrate(inst, &ts, 1, &out) != NRM_OK) return NRM_ERROR;
        s[S_k] = k + n;
    }
    return NRM_OK;
}

static int inverse_outputs(nrm_instance *inst, double t, inverse_out *out) {
    const double *s = inst->s;
    if (t - s[S_tc] > 1e-12 * pmax(1.0, fabs(t))) return integrate_to(inst, t, 0, out);
    out->fit = s[S_fitc]; out->F = s[S_Fc]; out->peak = s[S_peak];
    out->exh = s[S_exh] != 0.0; out->t_exh = s[S_t_exh];
    return NRM_OK;
}

/* ------------------------------------------------------------------ */
/* Modes 1 and 2                                                      */
/* ------------------------------------------------------------------ */

static double isometric_gain(const double *v) {
    return v[V_M_max] * fl(v, v[V_phi0]) * fv_isometric(v);
}

static void step_isometric(nrm_instance *inst, double h) {
    const double *v = inst->v;
    double *s = inst->s;
    if (h > 0.0)
        isometric_step(s[S_x_fit], s[S_x_M_meas], v[V_a], h, v[V_fit_min], v[V_T_fat],
                       v[V_T_rec_eff], isometric_gain(v), v[V_T_s], &s[S_x_fit],
                       &s[S_x_M_meas]);
    s[S_peak] = pmax(s[S_peak], v[V_a]);
}

static double moment(const double *v, double a, double phi, double omega, double fit) {
    return muscle_moment(v[V_M_max], a, fit, fl(v, phi), fv(v, omega));
}

/* _acceleration_and_stop */
static void acceleration_and_stop(const double *v, double phi, double omega, double fit,
                                  double *alpha, double *stop) {
    double M_m = moment(v, v[V_a], phi, omega, fit);
    double net = M_m - load_moment(v[V_m], v[V_r_load_eff], v[V_g]) - v[V_M_ext];
    if ((phi >= v[V_phi_max] && omega >= 0.0 && net > 0.0) ||
        (phi <= v[V_phi_min] && omega <= 0.0 && net < 0.0)) {
        *alpha = 0.0;
        *stop = -net;
        return;
    }
    *alpha = net / v[V_Theta_total];
    *stop = 0.0;
}

/* Repetitions and the failure criterion after a sub-step ending at t1. */
static void count_and_fail(nrm_instance *inst, double phi, double phi1, double omega1,
                           double acc1, double t1, double h, double top, double bottom,
                           double mid, double a) {
    double *s = inst->s;
    if (phi1 >= top) s[S_top] = 1.0;
    if (phi1 <= bottom) s[S_bottom] = 1.0;
    if (s[S_top] != 0.0 && s[S_bottom] != 0.0 && phi < mid && mid <= phi1) {
        s[S_reps] += 1.0;
        s[S_top] = s[S_bottom] = 0.0;
    }
    if (a >= 1.0 && phi1 < top &&
        (omega1 <= 0.0 || (acc1 < 0.0 && omega1 * omega1 < 2.0 * -acc1 * (top - phi1)))) {
        if (isnan(s[S_sat_since])) s[S_sat_since] = t1 - h;
        else if (t1 - s[S_sat_since] >= inst->v[V_fail_time] - 1e-12) {
            s[S_exh] = 1.0;
            s[S_t_exh] = s[S_sat_since];
        }
    } else {
        s[S_sat_since] = NONE;
    }
}

static int step_dynamic(nrm_instance *inst, double t0, double H) {
    const double *v = inst->v;
    double *s = inst->s;
    double a = v[V_a], theta = v[V_Theta_total], T_s = v[V_T_s], M_resist, k, fit_inf;
    double h_max, phi0_, omega0_, pace = 0.0, n, h, E_half, lo, hi, top, bottom, mid;
    double phi, omega, fit, M_meas, Mm0, acc0, stop, i;
    if (H <= 0.0) return NRM_OK;
    M_resist = load_moment(v[V_m], v[V_r_load_eff], v[V_g]) + v[V_M_ext];
    isometric_fitness(a, v[V_fit_min], v[V_T_fat], v[V_T_rec_eff], &k, &fit_inf);
    h_max = pmin(s[S_h1], MODEL_MECHANICAL_STEP_FACTOR / k);
    phi0_ = s[S_x_phi];
    omega0_ = s[S_x_omega];
    if (v[V_fl_curve] != 0.0)
        pace = 2.0 * fabs(omega0_) * v[V_r_L] / (v[V_l_opt] * v[V_epsilon]);
    if (v[V_fv_curve] != 0.0) {
        double acc_, stop_;
        acceleration_and_stop(v, phi0_, omega0_, s[S_x_fit], &acc_, &stop_);
        acc_ = fabs(acc_);
        pace = pmax(pace, 2.0 * acc_ * fabs(v[V_fv_a2]) * v[V_r_L] / v[V_v_m]);
    }
    if (pace > 0.0)
        h_max = pmin(h_max, pmax(MODEL_MECHANICAL_STEP_FACTOR / pace, MODEL_MIN_SUBSTEP));
    n = pmax(1.0, ceil(H / h_max - 1e-9));
    h = H / n;
    E_half = exp(-0.5 * k * h);
    lo = v[V_phi_min];
    hi = v[V_phi_max];
    top = v[V_A0] + v[V_A1] - v[V_rep_tolerance];
    bottom = v[V_A0] - v[V_A1] + v[V_rep_tolerance];
    mid = v[V_A0];
    phi = s[S_x_phi]; omega = s[S_x_omega]; fit = s[S_x_fit]; M_meas = s[S_x_M_meas];
    Mm0 = moment(v, a, phi, omega, fit);
    acc0 = (Mm0 - M_resist) / theta;
    stop = s[S_stop];
    for (i = 0.0; i < n; i += 1.0) {
        double fit_m = fit_inf + (fit - fit_inf) * E_half;
        double fit1 = fit_inf + (fit_m - fit_inf) * E_half;
        double om2 = omega + 0.5 * h * acc0;
        double acc2 = (moment(v, a, phi + 0.5 * h * omega, om2, fit_m) - M_resist) / theta;
        double om3 = omega + 0.5 * h * acc2;
        double acc3 = (moment(v, a, phi + 0.5 * h * om2, om3, fit_m) - M_resist) / theta;
        double om4 = omega + h * acc3;
        double acc4 = (moment(v, a, phi + h * om3, om4, fit1) - M_resist) / theta;
        double phi1 = phi + h / 6.0 * (omega + 2.0 * om2 + 2.0 * om3 + om4);
        double omega1 = omega + h / 6.0 * (acc0 + 2.0 * acc2 + 2.0 * acc3 + acc4);
        double Mm1, acc1, phi_m, om_m, t1;
        int at_stop = 0;
        if (phi1 >= hi) { phi1 = hi; omega1 = pmin(omega1, 0.0); at_stop = 1; }
        else if (phi1 <= lo) { phi1 = lo; omega1 = pmax(omega1, 0.0); at_stop = -1; }
        Mm1 = moment(v, a, phi1, omega1, fit1);
        acc1 = (Mm1 - M_resist) / theta;
        stop = 0.0;
        if ((at_stop == 1 && acc1 > 0.0) || (at_stop == -1 && acc1 < 0.0))
            stop = -(Mm1 - M_resist);
        phi_m = 0.5 * (phi + phi1) + 0.125 * h * (omega - omega1);
        om_m = 0.5 * (omega + omega1) + 0.125 * h * (acc0 - acc1);
        M_meas = quadratic_lag_step(M_meas, Mm0, moment(v, a, phi_m, om_m, fit_m), Mm1, h, T_s);
        t1 = t0 + (i + 1.0) * h;
        if (s[S_exh] == 0.0)
            count_and_fail(inst, phi, phi1, omega1, acc1, t1, h, top, bottom, mid, a);
        phi = phi1; omega = omega1; fit = fit1; Mm0 = Mm1; acc0 = acc1;
    }
    if (!(isfinite(phi) && isfinite(omega) && isfinite(fit) && isfinite(M_meas)))
        return nrm_fail(inst, "numerical failure in mode 1 near t = %r s (phi %r, omega %r)",
                        inst->t + H, phi, omega);
    s[S_x_phi] = phi; s[S_x_omega] = omega; s[S_x_fit] = fit; s[S_x_M_meas] = M_meas;
    s[S_stop] = stop;
    s[S_alpha] = stop != 0.0 ? 0.0 : acc0;
    s[S_peak] = pmax(s[S_peak], a);
    return NRM_OK;
}

/* ------------------------------------------------------------------ */
/* The hooks                                                          */
/* ------------------------------------------------------------------ */

static int initialize(nrm_instance *inst) {
    double *v = inst->v, *s = inst->s;
    int mode;
    derived_parameters(v, &v[V_Theta_total], &v[V_r_load_eff]);
    mode = (int)v[V_mode];
    s[S_mode] = mode;
    s[S_exh] = 0.0;
    s[S_t_exh] = 0.0;
    s[S_reps] = 0.0;
    if (mode == INVERSE) {
        double period = TWO_PI / v[V_Omega];
        double n = pmax((double)MODEL_GRID_PER_REPETITION,
                        ceil(period * MODEL_GRID_PER_TIME_CONSTANT /
                             pmin(v[V_T_fat], v[V_T_rec_eff])));
        s[S_h] = period / n;
        s[S_n_per] = n;
        s[S_fit_min] = v[V_fit_min];
        s[S_T_fat] = v[V_T_fat];
        s[S_T_rec] = v[V_T_rec_eff];
        s[S_t0] = 0.0;
        start_segment(inst, 0.0, 1.0, 0.0);
        s[S_peak] = s[S_Fc];
    } else {
        if (mode == DYNAMIC) {
            double rate_ = mechanical_rate(v), h1 = v[V_dt_max];
            if (rate_ > 0.0) h1 = pmin(h1, MODEL_MECHANICAL_STEP_FACTOR / rate_);
            if (h1 < MODEL_MIN_SUBSTEP)
                return nrm_fail(inst, "mode 1 would need RK4 sub-steps of %.3g s (below %g s) "
                                "for these force-velocity/force-length curve parameters and "
                                "Theta_total = %r kg.m2; raise Theta, v_m or epsilon, or "
                                "lower M_max, |fv_a1 fv_a2| or r_L", h1,
                                (double)MODEL_MIN_SUBSTEP, v[V_Theta_total]);
            s[S_h1] = h1;
        }
        s[S_x_phi] = v[V_phi0];
        s[S_x_omega] = mode == DYNAMIC ? v[V_omega0] : 0.0;
        s[S_x_fit] = 1.0;
        s[S_x_M_meas] = 0.0;
        s[S_peak] = v[V_a];
        s[S_top] = s[S_bottom] = 0.0;
        s[S_sat_since] = NONE;
        if (mode == DYNAMIC)
            acceleration_and_stop(v, v[V_phi0], s[S_x_omega], 1.0, &s[S_alpha], &s[S_stop]);
        else
            s[S_alpha] = s[S_stop] = 0.0;
    }
    return NRM_OK;
}

static int advance(nrm_instance *inst, double tl, double h) {
    const double *s = inst->s;
    int mode = (int)s[S_mode];
    if (mode == DYNAMIC && h / s[S_h1] > MODEL_MAX_SUBSTEPS_PER_STEP)
        return nrm_fail(inst, "communication step %r s would take more than %.0e RK4 "
                        "sub-steps of %.3g s; use shorter steps", h,
                        (double)MODEL_MAX_SUBSTEPS_PER_STEP, s[S_h1]);
    if (mode == INVERSE && h / s[S_h] > MODEL_MAX_GRID_STEPS_PER_STEP)
        return nrm_fail(inst, "communication step %r s would take more than %lld grid steps "
                        "of %.3g s (fmu_grid_steps); use shorter steps", h,
                        (long long)MODEL_MAX_GRID_STEPS_PER_STEP, s[S_h]);
    if (mode == INVERSE) return step_inverse(inst, tl, tl + h);
    if (mode == ISOMETRIC) { step_isometric(inst, h); return NRM_OK; }
    return step_dynamic(inst, tl, h);
}

static int publish(nrm_instance *inst) {
    double *v = inst->v;
    const double *s = inst->s;
    double t = inst->t - inst->t_start;
    double M_resist = load_moment(v[V_m], v[V_r_load_eff], v[V_g]) + v[V_M_ext];
    int mode = (int)s[S_mode], exh;
    double t_exh;
    v[V_M_load] = M_resist - v[V_M_ext];
    if (mode == INVERSE) {
        inverse_out o;
        double phi, omega, alpha, jerk, a, t_count;
        if (inverse_outputs(inst, t, &o) != NRM_OK) return NRM_ERROR;
        reference_motion(t, v[V_A0], v[V_A1], v[V_Omega], &phi, &omega, &alpha, &jerk);
        a = o.F / o.fit;
        v[V_phi] = phi; v[V_omega] = omega; v[V_alpha] = alpha; v[V_fit] = o.fit;
        v[V_f_fat] = o.F; v[V_a_req] = a; v[V_a_peak] = pmax(o.peak, a);
        v[V_M_m] = muscle_moment(v[V_M_max], a, o.fit, fl(v, phi), fv(v, omega));
        v[V_M_meas] = lag_at(inst, t);
        v[V_M_stop] = 0.0;
        t_count = o.exh ? o.t_exh : t;
        v[V_reps] = floor(t_count * v[V_Omega] / TWO_PI + 1e-9);
        exh = o.exh;
        t_exh = o.t_exh;
    } else {
        double a = v[V_a], M_m;
        if (mode == ISOMETRIC) {
            M_m = isometric_gain(v) * a * s[S_x_fit];
            v[V_M_stop] = -(M_m - M_resist);
            v[V_alpha] = 0.0;
        } else {
            M_m = muscle_moment(v[V_M_max], a, s[S_x_fit], fl(v, s[S_x_phi]),
                                fv(v, s[S_x_omega]));
            v[V_M_stop] = s[S_stop];
            v[V_alpha] = s[S_alpha];
        }
        v[V_phi] = s[S_x_phi]; v[V_omega] = s[S_x_omega]; v[V_fit] = s[S_x_fit];
        v[V_M_meas] = s[S_x_M_meas];
        v[V_M_m] = M_m; v[V_f_fat] = a * s[S_x_fit]; v[V_a_req] = a;
        v[V_a_peak] = s[S_peak];
        exh = s[S_exh] != 0.0;
        t_exh = s[S_t_exh];
        v[V_reps] = s[S_reps];
    }
    v[V_F_m] = v[V_M_m] / v[V_r_L];
    v[V_exhausted] = exh;
    v[V_t_exhausted] = exh ? inst->t_start + t_exh : MODEL_NOT_EXHAUSTED;
    v[V_valid] = !inst->failed;
    return NRM_OK;
}

/* --- state checks --------------------------------------------------- */

static int state_reference(nrm_instance *ref, const double *s) {
    static const int vars[2] = {V_m, V_M_ext};
    static const int keys[2] = {S_m_in, S_Mext_in};
    int i;
    if ((int)ref->v[V_mode] != INVERSE) return NRM_OK;
    for (i = 0; i < 2; i++) {
        if (nrm_validate(ref, vars[i], s[keys[i]], &ref->v[vars[i]]) != NRM_OK) {
            char msg[NRM_MSG_SIZE];
            memcpy(msg, ref->msg, sizeof msg);
            return nrm_fail(ref, "FMU state: %s: %s", slots[keys[i]].name, msg);
        }
    }
    return NRM_OK;
}

static void moment_bounds(const double *v, double *B_m, double *B_r) {
    double f = v[V_fv_curve] != 0.0 ? fabs(v[V_fv_a0]) + fabs(v[V_fv_a1]) * 0.5 * NRM_PI
                                    : v[V_fv_bar];
    const nrm_var *m = &nrm_vars[V_m], *M_ext = &nrm_vars[V_M_ext];
    *B_r = load_moment(pmax(fabs(m->lo), fabs(m->hi)), v[V_r_load_eff], v[V_g])
           + pmax(fabs(M_ext->lo), fabs(M_ext->hi));
    *B_m = v[V_M_max] * f;
}

static int check_inverse_state(nrm_instance *ref, double late, double fit_lo, double B_r) {
    const double *v = ref->v, *s = ref->s;
    double h = s[S_h], tl = ref->tl, F, dF, d, b, want[3], got[3];
    static const char *const names[3] = {"Fc", "dFc", "dfitc"};
    int i, first;
    if (nrm_check_range(ref, "tc", s[S_tc], 0.0, late, "s") != NRM_OK ||
        nrm_check_range(ref, "tg", s[S_tg], 0.0, s[S_tc], "s") != NRM_OK ||
        nrm_check_range(ref, "t_M", s[S_t_M], 0.0, late, "s") != NRM_OK)
        return NRM_ERROR;
    if (s[S_k] < 0.0 || fabs(s[S_tg] + s[S_k] * h - s[S_tc]) > 1e-9 * pmax(1.0, tl))
        return nrm_fail(ref, "FMU state: grid step k = %.0f does not match tc = %r s, tg = "
                        "%r s, h = %r s", s[S_k], s[S_tc], s[S_tg], h);
    if (tl - s[S_tc] > 2.0 * h)
        return nrm_fail(ref, "FMU state: the committed time tc = %r s lags the FMU time %r "
                        "s by more than a grid step", s[S_tc], tl);
    if (nrm_check_range(ref, "fitc", s[S_fitc], fit_lo, 1.0, "1") != NRM_OK) return NRM_ERROR;
    F_of(ref, s[S_tc], 1, &F, &dF);
    d = rate(ref, s[S_fitc], s[S_Fc]);
    want[0] = F; want[1] = dF; want[2] = d;
    got[0] = s[S_Fc]; got[1] = s[S_dFc]; got[2] = s[S_dfitc];
    for (i = 0; i < 3; i++)
        if (fabs(got[i] - want[i]) > 1e-6 * (1.0 + fabs(want[i])))
            return nrm_fail(ref, "FMU state: %s = %r does not follow from the state (%r)",
                            names[i], got[i], want[i]);
    b = v[V_Theta_total] * v[V_A1] * pow(v[V_Omega], 2.0);
    if (nrm_check_range(ref, "M0", s[S_M0], -(B_r + b), B_r + b, "N.m") != NRM_OK)
        return NRM_ERROR;
    first = s[S_k] == 0.0 && s[S_tc] == s[S_tg] && s[S_peak] == s[S_Fc] / s[S_fitc];
    if (s[S_exh] == 0.0 && !first)
        return nrm_check_range(ref, "a_peak", s[S_peak], -INFINITY, 1.0 + 1e-9, "1");
    if (s[S_exh] != 0.0)
        return nrm_check_range(ref, "a_peak", s[S_peak], 1.0 - 1e-6, INFINITY, "1");
    return NRM_OK;
}

static int check_motion_state(nrm_instance *ref, double late, double fit_lo, double B_m,
                              double B_r) {
    const double *v = ref->v, *s = ref->s;
    double phi = s[S_x_phi], omega = s[S_x_omega], fit = s[S_x_fit], tl = ref->tl;
    int mode = (int)s[S_mode];
    double reps_hi = mode == ISOMETRIC ? 0.0 :
        pmin((double)MODEL_INT_MAX, ref->n + (double)(long long)(tl / MODEL_MIN_SUBSTEP));
    if (mode == ISOMETRIC && (phi != v[V_phi0] || omega != 0.0))
        return nrm_fail(ref, "FMU state: the locked trunk is at phi = %r rad, omega = %r "
                        "rad/s, not phi0 = %r rad", phi, omega, v[V_phi0]);
    if (nrm_check_range(ref, "phi", phi, v[V_phi_min], v[V_phi_max], "rad") != NRM_OK ||
        nrm_check_range(ref, "omega", omega, nrm_vars[V_omega0].lo, nrm_vars[V_omega0].hi,
                        "rad/s") != NRM_OK ||
        nrm_check_range(ref, "fit", fit, fit_lo, 1.0, "1") != NRM_OK ||
        nrm_check_range(ref, "a_peak", s[S_peak], 0.0, 1.0, "1") != NRM_OK ||
        nrm_check_range(ref, "reps", s[S_reps], 0.0, reps_hi, "") != NRM_OK ||
        nrm_check_range(ref, "M_meas", s[S_x_M_meas], -2.0 * B_m, 2.0 * B_m, "N.m") != NRM_OK ||
        nrm_check_range(ref, "M_stop", s[S_stop], -(B_m + B_r), B_m + B_r, "N.m") != NRM_OK ||
        nrm_check_range(ref, "alpha", s[S_alpha], -(B_m + B_r) / v[V_Theta_total],
                        (B_m + B_r) / v[V_Theta_total], "rad/s2") != NRM_OK)
        return NRM_ERROR;
    if (s[S_stop] != 0.0 && (s[S_alpha] != 0.0 || !(phi == v[V_phi_min] || phi == v[V_phi_max])))
        return nrm_fail(ref, "FMU state: an end-stop moment %r N.m needs the trunk at a stop "
                        "(phi = %r rad) and alpha = 0 (alpha = %r rad/s2)", s[S_stop], phi,
                        s[S_alpha]);
    if (!isnan(s[S_sat_since]))
        return nrm_check_range(ref, "sat_since", s[S_sat_since], 0.0, late, "s");
    return NRM_OK;
}

static int check_state(nrm_instance *ref) {
    const double *v = ref->v, *s = ref->s;
    double tl = ref->tl, late = tl + 1e-9 * pmax(1.0, tl);
    double fit_lo = v[V_fit_min] * (1.0 - 1e-6), B_m, B_r;
    int mode = (int)s[S_mode], i, bit = mode == DYNAMIC ? 1 : mode == ISOMETRIC ? 2 : 4;
    /* the keys of another mode (and c0, c1, w without constant factors) hold 0 */
    for (i = 0; i < N_SLOTS; i++) {
        int used = (slot_modes[i] & bit) != 0;
        if ((i == S_c0 || i == S_c1 || i == S_w) && s[S_const] == 0.0) used = 0;
        if (i == S_h1 && mode != DYNAMIC) used = 0;
        if (!used && !(s[i] == 0.0 && !signbit(s[i])))
            return nrm_fail(ref, "FMU state: not a state of this mode (keys ['%s'])",
                            slots[i].name);
    }
    moment_bounds(v, &B_m, &B_r);
    if (mode == INVERSE) {
        if (check_inverse_state(ref, late, fit_lo, B_r) != NRM_OK) return NRM_ERROR;
    } else if (check_motion_state(ref, late, fit_lo, B_m, B_r) != NRM_OK) {
        return NRM_ERROR;
    }
    return nrm_check_range(ref, "t_exhausted", s[S_t_exh], 0.0, late, "s");
}

const nrm_model nrm_this_model = {
    NRM_MODEL_NAME, NRM_GUID, nrm_vars, NRM_N_VARS, slots, N_SLOTS, 0,
    NULL,               /* after_reset */
    check_value,
    after_set,
    check_all,
    initialize,
    advance,
    publish,
    state_reference,
    check_state,
};
