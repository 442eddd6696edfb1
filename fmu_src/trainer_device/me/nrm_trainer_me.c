/* nrm_trainer_me.c -- the TrainerDevice for Model Exchange. The device has
 * no continuous state of its own (its outputs are functions of the trunk's
 * phi, omega, alpha: nrm_trainer_model.c's publish, used as it is), but
 * two discontinuities, which are its event indicators (nrm_me_vars.h):
 * phi passing phi_rest (the stack lands on its bottom stop, the cable goes
 * slack) and the cable force m g + friction + inertia reaching 0 (a cable
 * cannot push). A host that integrates the stack's motion itself (an
 * acausal stack model) needs neither: this FMU is for hosts that want the
 * device's load moment with the events located. */
#include "nrm_me.h"
#include "nrm_me_vars.h"
#include "nrm_trainer_physics.h"

#include <math.h>

static int start(nrm_instance *inst, double t, double *x, void *d, double *next) {
    (void)inst; (void)t; (void)x; (void)d;
    *next = INFINITY;
    return NRM_OK;
}

static int derivatives(nrm_instance *inst, double t, const double *x, const void *d,
                       double *dx) {
    (void)inst; (void)t; (void)x; (void)d; (void)dx;
    return NRM_OK;
}

static int indicators(nrm_instance *inst, double t, const double *x, const void *d,
                      double *z) {
    const double *v = inst->v;
    double phi = v[V_phi], omega = v[V_omega], alpha = v[V_alpha], dr, r, extra;
    (void)t; (void)x; (void)d;
    r = cam_arm(phi, v[V_r0], v[V_cam_slope], v[V_cam_curvature], &dr);
    extra = friction_force(r * omega, v[V_F_coulomb], v[V_v_eps], v[V_c_visc]);
    if (v[V_stack_inertia] != 0.0)
        extra += v[V_m_stack] * stack_acceleration(r, dr, omega, alpha);
    z[Z_slack] = isfinite(v[V_phi_rest]) ? phi - v[V_phi_rest] : 1.0;
    z[Z_push] = v[V_m_stack] * v[V_g] + extra;
    if (v[V_m_stack] == 0.0) z[Z_push] = 1.0;
    return NRM_OK;
}

static int event(nrm_instance *inst, double t, double *x, void *d, int *x_changed,
                 double *next, int *terminate) {
    (void)inst; (void)t; (void)x; (void)d; (void)x_changed; (void)terminate;
    *next = INFINITY;
    return NRM_OK;
}

static int outputs(nrm_instance *inst, double t, const double *x, const void *d) {
    (void)t; (void)x; (void)d;
    return inst->model->publish(inst);
}

static void nominals(const nrm_instance *inst, double *nominal) {
    (void)inst; (void)nominal;
}

const nrm_me_model nrm_this_me_model = {
    NRM_N_STATES, nrm_state_vars, nrm_state_names,
    NRM_N_INDICATORS, nrm_indicator_names, nrm_indicator_docs,
    1,
    start, derivatives, indicators, event, outputs, NULL, nominals,
};
