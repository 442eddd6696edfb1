/* The TrainerDevice model in C: variables, validation and outputs.
 *
 * The C twin of nrm_trainer_model.py (which documents the model), function
 * for function: datum, device_outputs and the methods of
 * TrainerDeviceModel as the hooks of nrm_model.h (after_reset, check_value,
 * after_set, check_all, initialize, advance, publish) with the helpers
 * check_phi and refresh. The variable table and the constants come from the
 * generated nrm_vars.h / nrm_limits.h; the equations from
 * nrm_trainer_physics.c. Memoryless: no state slots besides the clock.
 */
#include <math.h>
#include <string.h>

#include "nrm_model.h"
#include "nrm_vars.h"
#include "nrm_trainer_physics.h"

static double pymax(double a, double b) { return b > a ? b : a; }

/* Angle [rad] where x_stack = 0: the stack's lowest position in the
 * device's range, max(phi_rest, phi_min). */
static double datum(const double *v)
{
    return pymax(v[V_phi_rest], v[V_phi_min]);
}

/* All Real outputs into v, from the parameters in v and the inputs. */
static void device_outputs(double *v, double phi, double omega, double alpha)
{
    double dr, r = cam_arm(phi, v[V_r0], v[V_cam_slope], v[V_cam_curvature], &dr);
    double m = v[V_m_stack];
    double lever = v[V_Theta_lever] * alpha;
    double speed, extra, force, moment;
    v[V_r_arm] = r;
    if (phi < v[V_phi_rest]) {          /* resting on the bottom stop, cable slack */
        v[V_M_load] = 0.0 + lever;
        v[V_F_cable] = 0.0;
        v[V_x_stack] = 0.0;
        v[V_v_stack] = 0.0;
        v[V_Theta_reflected] = v[V_Theta_lever];
        return;
    }
    speed = r * omega;
    extra = friction_force(speed, v[V_F_coulomb], v[V_v_eps], v[V_c_visc]);
    if (v[V_stack_inertia] != 0.0)
        extra += m * stack_acceleration(r, dr, omega, alpha);
    force = m * v[V_g] + extra;
    if (force >= 0.0) {
        /* r m g first, as the paper's (and LumbarExtensor's) load moment:
         * without friction and inertia M_load is r0 m_stack g bit for bit. */
        moment = r * m * v[V_g] + r * extra;
    } else {                            /* a cable cannot push */
        force = moment = 0.0;
    }
    v[V_M_load] = moment + lever;
    v[V_F_cable] = force;
    v[V_x_stack] = cable_length(phi, datum(v), v[V_r0], v[V_cam_slope], v[V_cam_curvature]);
    v[V_v_stack] = speed;
    v[V_Theta_reflected] = m * r * r + v[V_Theta_lever];
}

static int check_phi(nrm_instance *inst, double phi)
{
    const double *v = inst->v;
    if (!(v[V_phi_min] <= phi && phi <= v[V_phi_max]))
        return nrm_fail(inst, "phi = %r rad is outside the device's range of motion; "
                        "allowed: [phi_min, phi_max] = [%b, %b] rad",
                        phi, v[V_phi_min], v[V_phi_max]);
    return NRM_OK;
}

static int check_all(nrm_instance *inst)
{
    const double *v = inst->v;
    double r_min;
    if (!(v[V_phi_min] < v[V_phi_max]))
        return nrm_fail(inst, "phi_min = %r rad must be below phi_max = %r rad",
                        v[V_phi_min], v[V_phi_max]);
    r_min = cam_arm_minimum(v[V_r0], v[V_cam_slope], v[V_cam_curvature],
                            v[V_phi_min], v[V_phi_max]);
    if (!(r_min > 0.0))
        return nrm_fail(inst, "the cam's load arm r(phi) = r0 (1 + cam_slope phi + "
                        "cam_curvature phi^2) falls to %r m in [phi_min, phi_max] = "
                        "[%b, %b] rad (cam_slope = %r 1/rad, cam_curvature = %r "
                        "1/rad2); it must stay positive", r_min, v[V_phi_min],
                        v[V_phi_max], v[V_cam_slope], v[V_cam_curvature]);
    if (!(v[V_phi_rest] < v[V_phi_max]))
        return nrm_fail(inst, "phi_rest = %r rad must be below phi_max = %r rad (else "
                        "the stack never leaves its rest)", v[V_phi_rest], v[V_phi_max]);
    return check_phi(inst, v[V_phi]);
}

static int publish(nrm_instance *inst)
{
    double *v = inst->v;
    device_outputs(v, v[V_phi], v[V_omega], v[V_alpha]);
    v[V_valid] = inst->failed ? 0.0 : 1.0;
    return NRM_OK;
}

/* Before initialization: outputs for the values set so far, if they are
 * consistent (initialization reports what is not). */
static void refresh(nrm_instance *inst)
{
    char msg[NRM_MSG_SIZE];
    int ok;
    memcpy(msg, inst->msg, sizeof msg);  /* not an error of the call */
    ok = check_all(inst) == NRM_OK;
    memcpy(inst->msg, msg, sizeof msg);
    if (ok)
        publish(inst);
}

static void after_reset(nrm_instance *inst)
{
    refresh(inst);
}

static int check_value(nrm_instance *inst, int var, double value)
{
    if (inst->initialized && var == V_phi)
        return check_phi(inst, value);
    return NRM_OK;
}

static void after_set(nrm_instance *inst, int var)
{
    (void)var;
    if (inst->initialized)
        publish(inst);
    else
        refresh(inst);
}

static int initialize(nrm_instance *inst)
{
    (void)inst;
    return NRM_OK;
}

static int advance(nrm_instance *inst, double tl, double h)
{
    (void)inst;
    (void)tl;
    (void)h;
    return NRM_OK;                      /* memoryless: outputs follow the inputs */
}

const nrm_model nrm_this_model = {
    NRM_MODEL_NAME, NRM_GUID, nrm_vars, NRM_N_VARS,
    NULL, 0,                            /* no state slots */
    0,
    after_reset, check_value, after_set, check_all, initialize, advance, publish,
    NULL, NULL
};
