/* Equations of the TrainerDevice FMU (see nrm_trainer_physics.h and the
 * Python twin nrm_trainer_physics.py, which documents the model). Each
 * expression keeps the Python one's order of operations. */
#include <math.h>
#include <stddef.h>

#include "nrm_trainer_physics.h"

double cam_arm(double phi, double r0, double slope, double curvature, double *dr)
{
    if (dr)
        *dr = r0 * (slope + 2.0 * curvature * phi);
    return r0 * (1.0 + phi * (slope + curvature * phi));
}

double cam_arm_minimum(double r0, double slope, double curvature, double lo, double hi)
{
    double candidates[3];
    int n = 0, i;
    double best;
    candidates[n++] = lo;
    candidates[n++] = hi;
    if (curvature != 0.0) {
        double vertex = -slope / (2.0 * curvature);
        if (lo < vertex && vertex < hi)
            candidates[n++] = vertex;
    }
    /* Python's min(): the first of equal values, a later one only if smaller. */
    best = cam_arm(candidates[0], r0, slope, curvature, NULL);
    for (i = 1; i < n; i++) {
        double r = cam_arm(candidates[i], r0, slope, curvature, NULL);
        if (r < best)
            best = r;
    }
    return best;
}

double cable_length(double phi, double datum, double r0, double slope, double curvature)
{
    double d = phi - datum;
    double d2 = phi * phi - datum * datum;
    double d3 = phi * phi * phi - datum * datum * datum;
    return r0 * (d + 0.5 * slope * d2 + curvature * d3 / 3.0);
}

double friction_force(double v, double F_coulomb, double v_eps, double c_visc)
{
    return F_coulomb * tanh(v / v_eps) + c_visc * v;
}

double stack_acceleration(double r, double dr, double omega, double alpha)
{
    return r * alpha + dr * omega * omega;
}
