/* nrm_lumbar_me.c -- the LumbarExtensor model for Model Exchange: the
 * right-hand side, the event indicators and the event updates of the
 * equations that nrm_lumbar_model.c integrates itself in co-simulation
 * (the same physics functions, nrm_lumbar_physics.c; the same parameters,
 * validation and derived values, nrm_model_base.c and nrm_lumbar_model.c's
 * initialize).
 *
 * Continuous states x = [phi, omega, fit, M_meas] in every mode:
 *
 *   mode 1 (dynamic): phi' = omega, omega' = (M_m - M_load - M_ext) / Theta_total
 *           (both 0 while the trunk rests on an end stop), fit' = eq. (6) with
 *           the input a, M_meas' = (M_m - M_meas) / T_s (eq. 12);
 *   mode 2 (isometric): phi = phi0 and omega = 0 stay, fit' = eq. (6),
 *           M_meas' = (M_max f_fl(phi0) f_fv(0) a fit - M_meas) / T_s;
 *   mode 3 (inverse): phi' and omega' are the reference motion's omega_ref
 *           and alpha_ref (phi and omega follow phi_ref = A0 + A1 sin(Omega t)),
 *           fit' = eq. (17) with the required f_fat(t) of eq. (16) -- the
 *           inverse model is this ODE: the FMU's own grid and RK4 of
 *           co-simulation are gone, the host integrates it --, and
 *           M_meas' = (Theta alpha_ref + M_load + M_ext - M_meas) / T_s.
 *
 * Discontinuities are events (nrm_me_vars.h names the indicators): the end
 * stops (phi reaches phi_min/phi_max: the trunk stops there, omega = 0,
 * and rests while the net moment presses it on; it leaves when the net
 * moment turns), the repetition thresholds (top, bottom, the rise through
 * A0), the force-velocity factor's limit at 0, the three sign changes the
 * failure criterion depends on (a time event fail_time after it starts
 * to hold gives exhaustion), in mode 3 the activation limits (f_fat/fit
 * reaching 1: exhaustion; f_fat reaching 0) and the activation's local
 * maxima (its running peak), and time events at every completed
 * repetition of the reference motion.
 */
#include "nrm_me.h"
#include "nrm_me_vars.h"
#include "nrm_limits.h"
#include "nrm_lumbar_physics.h"

#include <math.h>
#include <stddef.h>

#define DYNAMIC MODEL_DYNAMIC
#define ISOMETRIC MODEL_ISOMETRIC
#define INVERSE MODEL_INVERSE

typedef struct {
    int mode;
    int contact;        /* 0 free, +1 resting on phi_max, -1 on phi_min (mode 1) */
    int top, bottom;    /* repetition thresholds passed since the last count */
    int above_mid;      /* phi >= A0 at the last event */
    double reps;
    int exh;
    double t_exh;       /* local time of exhaustion or failure [s] */
    double sat_since;   /* local time the failure criterion started to hold (NaN: not) */
    double fail_at;     /* the time event that ends it as failure (INFINITY: none) */
    double peak;        /* running peak of the activation */
} disc;

static double pmax(double a, double b) { return b > a ? b : a; }

static double fl(const double *v, double phi) {
    if (v[V_fl_curve] == 0.0) return v[V_fl_bar];
    return force_length(phi, v[V_r_L], v[V_l0], v[V_l_opt], v[V_epsilon]);
}

static double fv_raw(const double *v, double omega) {
    return force_velocity(omega, v[V_r_L], v[V_v_m], v[V_fv_a0], v[V_fv_a1], v[V_fv_a2],
                          v[V_fv_a3]);
}

static double fv(const double *v, double omega) {
    if (v[V_fv_curve] == 0.0) return v[V_fv_bar];
    return pmax(0.0, fv_raw(v, omega));
}

static double resist(const double *v) {
    return load_moment(v[V_m], v[V_r_load_eff], v[V_g]) + v[V_M_ext];
}

static double moment(const double *v, double a, double phi, double omega, double fit) {
    return muscle_moment(v[V_M_max], a, fit, fl(v, phi), fv(v, omega));
}

static double isometric_gain(const double *v) {
    return v[V_M_max] * fl(v, v[V_phi0]) * (v[V_fv_curve] != 0.0 ? fv(v, 0.0) : 1.0);
}

/* Mode 3: the required f_fat of eq. (16) at local t and its time derivative. */
static void required(const double *v, double t, double *F, double *dF) {
    double phi, omega, alpha, jerk, fl_, fv_, N, D, dD = 0.0, theta = v[V_Theta_total];
    reference_motion(t, v[V_A0], v[V_A1], v[V_Omega], &phi, &omega, &alpha, &jerk);
    fl_ = fl(v, phi);
    fv_ = fv(v, omega);
    N = theta * alpha + resist(v);
    D = v[V_M_max] * fl_ * fv_;
    *F = required_f_fat(alpha, resist(v), theta, v[V_M_max], fl_, fv_);
    if (v[V_fl_curve] != 0.0)
        dD += v[V_M_max] * fv_ * omega
              * force_length_slope(phi, v[V_r_L], v[V_l0], v[V_l_opt], v[V_epsilon]);
    if (v[V_fv_curve] != 0.0 && fv_raw(v, omega) > 0.0)
        dD += v[V_M_max] * fl_ * alpha
              * force_velocity_slope(omega, v[V_r_L], v[V_v_m], v[V_fv_a0], v[V_fv_a1],
                                     v[V_fv_a2], v[V_fv_a3]);
    *dF = (theta * jerk * D - N * dD) / (D * D);
}

static double inverse_rate(const double *v, double fit, double F) {
    return inverse_fitness_rate(fit, F, v[V_fit_min], v[V_T_fat], v[V_T_rec_eff]);
}

static double repetition_period(const double *v) { return TWO_PI / v[V_Omega]; }

/* --- the failure criterion of mode 1 (as count_and_fail) ----------------- */

static double top_of(const double *v) { return v[V_A0] + v[V_A1] - v[V_rep_tolerance]; }

static int failing(const double *v, double phi, double omega, double acc) {
    double top = top_of(v);
    return v[V_a] >= 1.0 && phi < top &&
           (omega <= 0.0 || (acc < 0.0 && omega * omega < 2.0 * -acc * (top - phi)));
}

/* --- hooks --------------------------------------------------------------- */

static int start(nrm_instance *inst, double t, double *x, void *dp, double *next) {
    const double *v = inst->v;
    disc *d = (disc *)dp;
    int mode = (int)v[V_mode];
    (void)t;
    d->mode = mode;
    d->sat_since = NAN;
    d->fail_at = INFINITY;
    d->exh = 0;
    d->t_exh = 0.0;
    x[X_fit] = 1.0;
    x[X_M_meas] = 0.0;
    if (mode == INVERSE) {
        double phi, omega, alpha, jerk, F, dF;
        reference_motion(0.0, v[V_A0], v[V_A1], v[V_Omega], &phi, &omega, &alpha, &jerk);
        x[X_phi] = phi;
        x[X_omega] = omega;
        required(v, 0.0, &F, &dF);
        d->peak = F;
        if (F >= 1.0) { d->exh = 1; d->t_exh = 0.0; }
        *next = repetition_period(v);
        return NRM_OK;
    }
    x[X_phi] = v[V_phi0];
    x[X_omega] = mode == DYNAMIC ? v[V_omega0] : 0.0;
    d->peak = v[V_a];
    d->above_mid = x[X_phi] >= v[V_A0];
    *next = INFINITY;
    return NRM_OK;
}

static double net_moment(const double *v, const double *x) {
    return moment(v, v[V_a], x[X_phi], x[X_omega], x[X_fit]) - resist(v);
}

static int derivatives(nrm_instance *inst, double t, const double *x, const void *dp,
                       double *dx) {
    const double *v = inst->v;
    const disc *d = (const disc *)dp;
    double a = v[V_a];
    if (d->mode == INVERSE) {
        double phi, omega, alpha, jerk, F, dF;
        reference_motion(t, v[V_A0], v[V_A1], v[V_Omega], &phi, &omega, &alpha, &jerk);
        required(v, t, &F, &dF);
        dx[X_phi] = omega;
        dx[X_omega] = alpha;
        dx[X_fit] = inverse_rate(v, x[X_fit], F);
        dx[X_M_meas] = sensor_rate(v[V_Theta_total] * alpha + resist(v), x[X_M_meas], v[V_T_s]);
        return NRM_OK;
    }
    dx[X_fit] = fitness_rate(x[X_fit], a, v[V_fit_min], v[V_T_fat], v[V_T_rec_eff]);
    if (d->mode == ISOMETRIC) {
        dx[X_phi] = dx[X_omega] = 0.0;
        dx[X_M_meas] = sensor_rate(isometric_gain(v) * a * x[X_fit], x[X_M_meas], v[V_T_s]);
        return NRM_OK;
    }
    {
        double M_m = moment(v, a, x[X_phi], x[X_omega], x[X_fit]);
        double net = M_m - resist(v);
        dx[X_phi] = d->contact ? 0.0 : x[X_omega];
        dx[X_omega] = d->contact ? 0.0 : net / v[V_Theta_total];
        dx[X_M_meas] = sensor_rate(M_m, x[X_M_meas], v[V_T_s]);
    }
    return NRM_OK;
}

static int indicators(nrm_instance *inst, double t, const double *x, const void *dp,
                      double *z) {
    const double *v = inst->v;
    const disc *d = (const disc *)dp;
    int i;
    for (i = 0; i < NRM_N_INDICATORS; i++) z[i] = 1.0;
    if (d->mode == DYNAMIC) {
        double net = net_moment(v, x), acc = net / v[V_Theta_total], top = top_of(v);
        z[Z_stop_max] = d->contact == 1 ? net : v[V_phi_max] - x[X_phi];
        z[Z_stop_min] = d->contact == -1 ? -net : x[X_phi] - v[V_phi_min];
        z[Z_rep_top] = x[X_phi] - top;
        z[Z_rep_bottom] = x[X_phi] - (v[V_A0] - v[V_A1] + v[V_rep_tolerance]);
        z[Z_rep_mid] = x[X_phi] - v[V_A0];
        if (v[V_fv_curve] != 0.0) z[Z_fv_zero] = fv_raw(v, x[X_omega]);
        if (v[V_a] >= 1.0) {
            z[Z_fail_omega] = x[X_omega];
            z[Z_fail_alpha] = acc;
            z[Z_fail_coast] = x[X_omega] * x[X_omega] + 2.0 * acc * (top - x[X_phi]);
        }
    } else if (d->mode == INVERSE) {
        double F, dF, fit = x[X_fit];
        required(v, t, &F, &dF);
        z[Z_a_limit] = F - fit;
        z[Z_a_zero] = F;
        z[Z_a_peak] = dF * fit - F * inverse_rate(v, fit, F);
    }
    return NRM_OK;
}

static void dynamic_event(const double *v, double t, double *x, disc *d, int *x_changed) {
    double net = net_moment(v, x), acc, top = top_of(v), bottom, mid = v[V_A0];
    int above;
    /* end stops: leave when the net moment turns, stop on arrival */
    if (d->contact == 1 && net <= 0.0) d->contact = 0;
    if (d->contact == -1 && net >= 0.0) d->contact = 0;
    if (d->contact == 0 && x[X_phi] >= v[V_phi_max]) {
        x[X_phi] = v[V_phi_max];
        if (x[X_omega] >= 0.0) x[X_omega] = 0.0;
        if (x[X_omega] == 0.0 && net > 0.0) d->contact = 1;
        *x_changed = 1;
    } else if (d->contact == 0 && x[X_phi] <= v[V_phi_min]) {
        x[X_phi] = v[V_phi_min];
        if (x[X_omega] <= 0.0) x[X_omega] = 0.0;
        if (x[X_omega] == 0.0 && net < 0.0) d->contact = -1;
        *x_changed = 1;
    }
    if (d->exh) return;
    /* repetitions */
    bottom = v[V_A0] - v[V_A1] + v[V_rep_tolerance];
    if (x[X_phi] >= top) d->top = 1;
    if (x[X_phi] <= bottom) d->bottom = 1;
    above = x[X_phi] >= mid;
    if (d->top && d->bottom && !d->above_mid && above) {
        d->reps += 1.0;
        d->top = d->bottom = 0;
    }
    d->above_mid = above;
    /* failure: the criterion held for fail_time */
    acc = net / v[V_Theta_total];
    if (failing(v, x[X_phi], x[X_omega], acc)) {
        if (isnan(d->sat_since)) {
            d->sat_since = t;
            d->fail_at = t + v[V_fail_time];
        } else if (t >= d->fail_at - 1e-12) {
            d->exh = 1;
            d->t_exh = d->sat_since;
            d->fail_at = INFINITY;
        }
    } else {
        d->sat_since = NAN;
        d->fail_at = INFINITY;
    }
}

static int event(nrm_instance *inst, double t, double *x, void *dp, int *x_changed,
                 double *next, int *terminate) {
    const double *v = inst->v;
    disc *d = (disc *)dp;
    (void)terminate;
    if (d->mode == INVERSE) {
        double F, dF, a, period = repetition_period(v);
        required(v, t, &F, &dF);
        a = F / x[X_fit];
        d->peak = pmax(d->peak, a);
        if (!d->exh && a >= 1.0) { d->exh = 1; d->t_exh = t; }
        *next = (floor(t / period + 1e-9) + 1.0) * period;
        return NRM_OK;
    }
    d->peak = pmax(d->peak, v[V_a]);
    if (d->mode == DYNAMIC) {
        dynamic_event(v, t, x, d, x_changed);
        *next = d->fail_at;
    } else {
        *next = INFINITY;
    }
    return NRM_OK;
}

static int outputs(nrm_instance *inst, double t, const double *x, const void *dp) {
    double *v = inst->v;
    const disc *d = (const disc *)dp;
    double a = v[V_a], M_resist = resist(v), t_count;
    v[V_M_load] = M_resist - v[V_M_ext];
    v[V_fit] = x[X_fit];
    v[V_M_meas] = x[X_M_meas];
    if (d->mode == INVERSE) {
        double phi, omega, alpha, jerk, F, dF;
        reference_motion(t, v[V_A0], v[V_A1], v[V_Omega], &phi, &omega, &alpha, &jerk);
        required(v, t, &F, &dF);
        a = F / x[X_fit];
        v[V_alpha] = alpha;
        v[V_f_fat] = F;
        v[V_a_req] = a;
        v[V_a_peak] = pmax(d->peak, a);
        v[V_M_m] = muscle_moment(v[V_M_max], a, x[X_fit], fl(v, phi), fv(v, omega));
        v[V_M_stop] = 0.0;
        t_count = d->exh ? d->t_exh : t;
        v[V_reps] = floor(t_count * v[V_Omega] / TWO_PI + 1e-9);
    } else {
        double M_m;
        if (d->mode == ISOMETRIC) {
            M_m = isometric_gain(v) * a * x[X_fit];
            v[V_M_stop] = -(M_m - M_resist);
            v[V_alpha] = 0.0;
        } else {
            M_m = moment(v, a, x[X_phi], x[X_omega], x[X_fit]);
            v[V_M_stop] = d->contact ? -(M_m - M_resist) : 0.0;
            v[V_alpha] = d->contact ? 0.0 : (M_m - M_resist) / v[V_Theta_total];
        }
        v[V_M_m] = M_m;
        v[V_f_fat] = a * x[X_fit];
        v[V_a_req] = a;
        v[V_a_peak] = pmax(d->peak, a);
        v[V_reps] = d->reps;
    }
    v[V_F_m] = v[V_M_m] / v[V_r_L];
    v[V_exhausted] = d->exh;
    v[V_t_exhausted] = d->exh ? inst->t_start + d->t_exh : MODEL_NOT_EXHAUSTED;
    v[V_valid] = !inst->failed;
    return NRM_OK;
}

/* --- directional derivatives (mode 1) ------------------------------------- */

/* d M_m / d known */
static double moment_partial(const double *v, const double *x, int known) {
    double a = v[V_a], phi = x[X_phi], omega = x[X_omega], fit = x[X_fit];
    double fl_ = fl(v, phi), fv_ = fv(v, omega), M = v[V_M_max];
    if (known == V_phi)
        return v[V_fl_curve] != 0.0
               ? M * a * fit * fv_ * force_length_slope(phi, v[V_r_L], v[V_l0], v[V_l_opt],
                                                        v[V_epsilon])
               : 0.0;
    if (known == V_omega)
        return v[V_fv_curve] != 0.0 && fv_raw(v, omega) > 0.0
               ? M * a * fit * fl_ * force_velocity_slope(omega, v[V_r_L], v[V_v_m],
                                                          v[V_fv_a0], v[V_fv_a1],
                                                          v[V_fv_a2], v[V_fv_a3])
               : 0.0;
    if (known == V_fit) return M * a * fl_ * fv_;
    if (known == V_a) return M * fit * fl_ * fv_;
    return 0.0;
}

static int partial(nrm_instance *inst, double t, const double *x, const void *dp, int unknown,
                   int known, double *value) {
    const double *v = inst->v;
    const disc *d = (const disc *)dp;
    int n = inst->model->n_vars;
    double dM, dres = 0.0, dnet, a = v[V_a], fit = x[X_fit];
    (void)t;
    if (d->mode != DYNAMIC)
        return nrm_fail(inst, "directional derivatives are provided in mode 1 (dynamic)");
    if (!(known == V_phi || known == V_omega || known == V_fit || known == V_M_meas ||
          known == V_a || known == V_m || known == V_M_ext))
        return nrm_fail(inst, "directional derivative with respect to %s: provided for the "
                        "states phi, omega, fit, M_meas and the inputs a, m, M_ext",
                        known < n ? inst->model->vars[known].name : "?");
    dM = moment_partial(v, x, known);
    if (known == V_m) dres = v[V_r_load_eff] * v[V_g];
    if (known == V_M_ext) dres = 1.0;
    dnet = dM - dres;
    if (unknown == n + X_phi) { *value = d->contact ? 0.0 : (known == V_omega); return NRM_OK; }
    if (unknown == n + X_omega) {
        *value = d->contact ? 0.0 : dnet / v[V_Theta_total];
        return NRM_OK;
    }
    if (unknown == n + X_fit) {
        if (known == V_fit) *value = -a / v[V_T_fat] - (1.0 - a) / v[V_T_rec_eff];
        else if (known == V_a)
            *value = (v[V_fit_min] - fit) / v[V_T_fat] - (1.0 - fit) / v[V_T_rec_eff];
        else *value = 0.0;
        return NRM_OK;
    }
    if (unknown == n + X_M_meas) {
        *value = (dM - (known == V_M_meas)) / v[V_T_s];
        return NRM_OK;
    }
    if (unknown == V_phi || unknown == V_omega || unknown == V_fit || unknown == V_M_meas) {
        *value = unknown == known;
        return NRM_OK;
    }
    if (unknown == V_M_m) { *value = dM; return NRM_OK; }
    if (unknown == V_F_m) { *value = dM / v[V_r_L]; return NRM_OK; }
    if (unknown == V_alpha) { *value = d->contact ? 0.0 : dnet / v[V_Theta_total]; return NRM_OK; }
    if (unknown == V_M_stop) { *value = d->contact ? -dnet : 0.0; return NRM_OK; }
    if (unknown == V_f_fat) {
        *value = known == V_a ? fit : known == V_fit ? a : 0.0;
        return NRM_OK;
    }
    return nrm_fail(inst, "directional derivative of %s: provided for the state derivatives "
                    "and the outputs phi, omega, fit, M_meas, M_m, F_m, alpha, M_stop, f_fat",
                    unknown < n ? inst->model->vars[unknown].name : "?");
}

static void nominals(const nrm_instance *inst, double *nominal) {
    nominal[X_phi] = 1.0;
    nominal[X_omega] = 1.0;
    nominal[X_fit] = 1.0;
    nominal[X_M_meas] = inst->v[V_M_max];
}

const nrm_me_model nrm_this_me_model = {
    NRM_N_STATES, nrm_state_vars, nrm_state_names,
    NRM_N_INDICATORS, nrm_indicator_names, nrm_indicator_docs,
    sizeof(disc),
    start, derivatives, indicators, event, outputs, partial, nominals,
};
