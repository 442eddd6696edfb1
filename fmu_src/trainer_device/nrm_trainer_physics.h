/* Equations of the TrainerDevice FMU, as plain functions of doubles.
 *
 * The C twin of nrm_trainer_physics.py, function for function with the same
 * names and the same order of operations (so that both give the same
 * doubles). SI units throughout: angles in rad, lengths in m, speeds in m/s,
 * forces in N. Sign conventions those of the LumbarExtensor FMU: phi larger =
 * more extended; extending the trunk lifts the stack.
 */
#ifndef NRM_TRAINER_PHYSICS_H
#define NRM_TRAINER_PHYSICS_H

/* Load arm of the cam r(phi) = r0 (1 + slope phi + curvature phi^2) [m]
 * (returned) and its slope dr/dphi = r0 (slope + 2 curvature phi) [m/rad]
 * (in *dr, if dr is not NULL). */
double cam_arm(double phi, double r0, double slope, double curvature, double *dr);

/* Smallest arm r(phi) [m] for phi in [lo, hi] [rad]: the ends and, for a
 * quadratic cam, its vertex if that lies inside. */
double cam_arm_minimum(double r0, double slope, double curvature, double lo, double hi);

/* Stack height above its datum, the integral of r dphi from datum to phi
 * [m] (closed form for the polynomial arm). */
double cable_length(double phi, double datum, double r0, double slope, double curvature);

/* Friction of the stack guide [N] at the stack speed v [m/s]:
 * F_coulomb tanh(v / v_eps) + c_visc v (positive while the stack rises). */
double friction_force(double v, double F_coulomb, double v_eps, double c_visc);

/* Acceleration of the stack [m/s2]: d/dt (r(phi) omega) = r alpha + r' omega^2,
 * with r [m], r' [m/rad], omega [rad/s], alpha [rad/s2]. */
double stack_acceleration(double r, double dr, double omega, double alpha);

#endif
