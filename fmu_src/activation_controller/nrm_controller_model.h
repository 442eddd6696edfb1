/* The ActivationController's control law, stop criteria and stepping in C.
 *
 * The C twin of the methods of ActivationControllerModel in
 * nrm_controller_model.py (which documents the model), one function per
 * method with the method's name after "ctl": ctl_gain = _gain, ctl_F = _F,
 * ctl_rising_window = _rising_window, ctl_rom_sample = _rom_sample,
 * ctl_evaluate = _evaluate, ctl_scan = _scan, ctl_initialize = _initialize,
 * ctl_feedback = _feedback, ctl_predicted_feedback = _predicted_feedback,
 * ctl_advance = _advance. Every expression keeps the Python one's order of
 * operations, so both give the same doubles. SI units throughout.
 */
#ifndef NRM_CONTROLLER_MODEL_H
#define NRM_CONTROLLER_MODEL_H

#include <stddef.h>

#include "nrm_vars.h"

/* stop and stop_cause: the Python module's RUNNING, SATURATION, ROM. */
enum { CTL_RUNNING = MODEL_RUNNING, CTL_SATURATION = MODEL_SATURATION, CTL_ROM = MODEL_ROM };

/* Parameters and inputs (the FMU variables of the same names). */
typedef struct {
    double A0, A1, Omega;               /* rad, rad, rad/s */
    double M_max, fit_min, T_fat, T_rec; /* N.m, 1, s, s */
    double Theta, fl_bar, fv_bar;       /* kg.m2, 1, 1 */
    double omega_n, zeta;               /* rad/s, 1 */
    int stop;                           /* CTL_SATURATION or CTL_ROM */
    double rom_tolerance;               /* rad */
    double phi, omega, M_resist;        /* inputs: rad, rad/s, N.m */
    double T_rec_eff;                   /* calculated: s */
    int *fault;     /* set to 1 where the Python twin divides by zero (or NULL) */
} ctl_values;

/* The integrator state at a communication point (Python's self.s besides
 * the clock): fit = fit_est, over/cause/t_over (local s) the end of the
 * set, rom = [window, top reached, tops], peak (-inf until the first
 * step), feedback the PD term [N.m] of the current step. */
typedef struct {
    double fit;
    int over, cause;
    double t_over;
    long long rom_k;
    int rom_hit;
    long long rom_tops;
    double peak;
    double feedback;
} ctl_state;

typedef struct {
    double a, a_ff, a_ff_peak, phi_ref, omega_ref, alpha_ref, fit_est;
    int reps, set_over, stop_cause;
    double t_over;                      /* host clock, -1 while running */
} ctl_outputs;

double ctl_effective_T_rec(const ctl_values *v);
double ctl_gain(const ctl_values *v);
/* Required f_fat (eq. 16) along the reference at local t, and in *dF its
 * time derivative [1/s] (if dF is not NULL). */
double ctl_F(const ctl_values *v, double t, double M_resist, double *dF);
void ctl_rising_window(const ctl_values *v, long long k, double *start, double *end);
/* Returns 1 with *end the local time the set is over, else 0; updates s's rom. */
int ctl_rom_sample(const ctl_values *v, double t, double phi, ctl_state *s, double *end);
/* Outputs at local t (t_start the host's start time); with commit the end of
 * the set and the rom bookkeeping go into s. Returns a. */
double ctl_evaluate(const ctl_values *v, ctl_state *s, double t, double t_start,
                    int commit, ctl_outputs *out);
/* Peak of a_ff on [t0, t0 + h]; with crossing, returns 1 and *t_cross at the
 * first time it reaches 1, else 0. */
int ctl_scan(const ctl_values *v, const ctl_state *s, double t0, double h, double a,
             double M, int crossing, double *peak, double *t_cross);
double ctl_feedback(const ctl_values *v, double t, double phi, double omega);
double ctl_predicted_feedback(const ctl_values *v, double tl, double h, double a,
                              double fit);
void ctl_initialize(ctl_values *v, ctl_state *s);
/* Whether a step of h s is refused (stop = rom, longer than a quarter
 * period, which goes to *quarter [s]): the check of _advance. */
int ctl_step_too_long(const ctl_values *v, double h, double *quarter);
/* One communication step from local tl by h (after ctl_step_too_long). */
void ctl_advance(const ctl_values *v, ctl_state *s, double tl, double h);

#endif
