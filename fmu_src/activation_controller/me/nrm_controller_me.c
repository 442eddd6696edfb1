/* nrm_controller_me.c -- the ActivationController for Model Exchange: its
 * control law in continuous time, with the same functions as the
 * co-simulation model (nrm_controller_model.c: ctl_gain, ctl_F,
 * ctl_feedback).
 *
 * One continuous state, fit_est [1]: eq. (6) with the nominal parameters
 * and the controller's own output a. The command is the law of eq. (15)/(16)
 * on the motion measured now (no one-step prediction: in Model Exchange
 * the inputs phi, omega, M_resist are continuous and current):
 *
 *   a_ff = (Theta alpha_ref + M_resist) / (M_max fl_bar fv_bar fit_est)
 *   a    = clip(a_ff + Theta (omega_n^2 (phi_ref - phi)
 *                + 2 zeta omega_n (omega_ref - omega)) / D, 0, 1)
 *
 * Events (nrm_me_vars.h): a_ff reaching 1 and the unclipped command
 * reaching 1 end the set (stop = 1, saturation; a = 0 afterwards), the
 * command reaching 0 (the clip), the slope of a_ff changing sign (its
 * running peak), and time events at every completed repetition. The rom
 * criterion (stop = 2) judges the range at communication points; it is
 * provided by the co-simulation FMU only.
 */
#include "nrm_me.h"
#include "nrm_me_vars.h"
#include "nrm_limits.h"
#include "nrm_lumbar_physics.h"
#include "nrm_controller_model.h"

#include <math.h>

typedef struct {
    int over;
    double t_over;      /* local [s] */
    double peak;        /* running peak of a_ff (-inf before the start) */
} disc;

static double pmax(double a, double b) { return b > a ? b : a; }

static void values(const double *x, ctl_values *v) {
    v->fault = NULL;
    v->A0 = x[V_A0]; v->A1 = x[V_A1]; v->Omega = x[V_Omega];
    v->M_max = x[V_M_max]; v->fit_min = x[V_fit_min]; v->T_fat = x[V_T_fat];
    v->T_rec = x[V_T_rec]; v->Theta = x[V_Theta]; v->fl_bar = x[V_fl_bar];
    v->fv_bar = x[V_fv_bar]; v->omega_n = x[V_omega_n]; v->zeta = x[V_zeta];
    v->stop = (int)x[V_stop]; v->rom_tolerance = x[V_rom_tolerance];
    v->phi = x[V_phi]; v->omega = x[V_omega]; v->M_resist = x[V_M_resist];
    v->T_rec_eff = x[V_T_rec_eff];
}

/* a_ff, the unclipped command and the output a at local t. */
static void law(const nrm_instance *inst, double t, double fit, const disc *d, double *a_ff,
                double *command, double *a, double *dF) {
    ctl_values v;
    double F, D;
    values(inst->v, &v);
    F = ctl_F(&v, t, v.M_resist, dF);
    D = ctl_gain(&v) * fit;
    *a_ff = F / fit;
    *command = *a_ff + ctl_feedback(&v, t, v.phi, v.omega) / D;
    *a = d->over ? 0.0 : fmin(fmax(*command, 0.0), 1.0);
}

static double fit_rate(const double *v, double fit, double a) {
    return fitness_rate(fit, a, v[V_fit_min], v[V_T_fat], v[V_T_rec_eff]);
}

static double period(const double *v) { return TWO_PI / v[V_Omega]; }

static int start(nrm_instance *inst, double t, double *x, void *dp, double *next) {
    disc *d = (disc *)dp;
    (void)t;
    if ((int)inst->v[V_stop] != CTL_SATURATION)
        return nrm_fail(inst, "stop = %d (rom) judges the range of motion at communication "
                        "points and is provided by the co-simulation FMU only; the Model "
                        "Exchange FMU ends the set by stop = 1 (saturation)",
                        (int)inst->v[V_stop]);
    x[X_fit_est] = 1.0;
    d->over = 0;
    d->t_over = 0.0;
    d->peak = -INFINITY;
    *next = period(inst->v);
    return NRM_OK;
}

static int check_gain(nrm_instance *inst) {
    const double *v = inst->v;
    if (!(v[V_M_max] * v[V_fl_bar] * v[V_fv_bar] > 0.0))
        return nrm_fail(inst, "internal error ZeroDivisionError: float division by zero");
    return NRM_OK;
}

static int derivatives(nrm_instance *inst, double t, const double *x, const void *dp,
                       double *dx) {
    double a_ff, command, a, dF;
    if (check_gain(inst) != NRM_OK) return NRM_ERROR;
    law(inst, t, x[X_fit_est], (const disc *)dp, &a_ff, &command, &a, &dF);
    dx[X_fit_est] = fit_rate(inst->v, x[X_fit_est], a);
    return NRM_OK;
}

static int indicators(nrm_instance *inst, double t, const double *x, const void *dp,
                      double *z) {
    const disc *d = (const disc *)dp;
    double a_ff, command, a, dF, fit = x[X_fit_est], F;
    int i;
    for (i = 0; i < NRM_N_INDICATORS; i++) z[i] = 1.0;
    if (d->over) return NRM_OK;
    if (check_gain(inst) != NRM_OK) return NRM_ERROR;
    law(inst, t, fit, d, &a_ff, &command, &a, &dF);
    F = a_ff * fit;
    z[Z_saturation] = 1.0 - a_ff;
    z[Z_command] = 1.0 - command;
    z[Z_clip_zero] = command;
    z[Z_a_ff_peak] = dF * fit - F * fit_rate(inst->v, fit, a);
    return NRM_OK;
}

static int event(nrm_instance *inst, double t, double *x, void *dp, int *x_changed,
                 double *next, int *terminate) {
    disc *d = (disc *)dp;
    double a_ff, command, a, dF, P = period(inst->v);
    (void)x_changed; (void)terminate;
    if (check_gain(inst) != NRM_OK) return NRM_ERROR;
    law(inst, t, x[X_fit_est], d, &a_ff, &command, &a, &dF);
    if (!d->over) {
        d->peak = pmax(d->peak, a_ff);
        if (a_ff >= 1.0 || command >= 1.0) {
            d->over = 1;
            d->t_over = t;
        }
    }
    *next = d->over ? INFINITY : (floor(t / P + 1e-9) + 1.0) * P;
    return NRM_OK;
}

static int outputs(nrm_instance *inst, double t, const double *x, const void *dp) {
    double *v = inst->v;
    const disc *d = (const disc *)dp;
    double a_ff, command, a, dF, phi, omega, alpha, jerk, t_count;
    if (check_gain(inst) != NRM_OK) return NRM_ERROR;
    law(inst, t, x[X_fit_est], d, &a_ff, &command, &a, &dF);
    reference_motion(t, v[V_A0], v[V_A1], v[V_Omega], &phi, &omega, &alpha, &jerk);
    v[V_a] = a;
    v[V_a_ff] = a_ff;
    v[V_a_ff_peak] = d->over ? d->peak : pmax(d->peak, a_ff);
    v[V_phi_ref] = phi;
    v[V_omega_ref] = omega;
    v[V_alpha_ref] = alpha;
    v[V_fit_est] = x[X_fit_est];
    t_count = d->over ? d->t_over : t;
    v[V_reps] = floor(t_count * v[V_Omega] / TWO_PI + 1e-9);
    v[V_set_over] = d->over;
    v[V_stop_cause] = d->over ? CTL_SATURATION : CTL_RUNNING;
    v[V_t_over] = d->over ? inst->t_start + d->t_over : MODEL_NOT_OVER;
    v[V_valid] = !inst->failed;
    return NRM_OK;
}

static void nominals(const nrm_instance *inst, double *nominal) {
    (void)inst;
    nominal[X_fit_est] = 1.0;
}

const nrm_me_model nrm_this_me_model = {
    NRM_N_STATES, nrm_state_vars, nrm_state_names,
    NRM_N_INDICATORS, nrm_indicator_names, nrm_indicator_docs,
    sizeof(disc),
    start, derivatives, indicators, event, outputs, NULL, nominals,
};
