"""Equations of the TrainerDevice FMU, as plain functions of floats.

A back-extension trainer as a device engineer models it: a weight stack of
mass ``m_stack`` [kg] hangs on a cable that runs over a cam on the device's
lever; the trunk pushes the lever, which turns with the trunk's extension
angle ``phi`` [rad]. Standard library only (``math``); SI units throughout.

Sign conventions (those of the LumbarExtensor FMU)
--------------------------------------------------
* ``phi`` larger = more extended. Extending the trunk lifts the stack:
  the stack height ``x`` grows with ``phi`` (dx = r(phi) dphi).
* The moment the device puts on the trunk, ``M_load``, is positive where
  it flexes the trunk (it acts like the paper's load moment r_load m g).
"""

import math


def cam_arm(phi, r0, slope, curvature):
    """Load arm of the cam r(phi) = r0 (1 + slope phi + curvature phi^2) [m]
    and its slope dr/dphi = r0 (slope + 2 curvature phi) [m/rad].

    Written so that with slope = curvature = 0 the arm is r0 exactly.
    """
    return (r0 * (1.0 + phi * (slope + curvature * phi)),
            r0 * (slope + 2.0 * curvature * phi))


def cam_arm_minimum(r0, slope, curvature, lo, hi):
    """Smallest arm r(phi) [m] for phi in [lo, hi] [rad] (ends and, for a
    quadratic cam, its vertex if that lies inside)."""
    candidates = [lo, hi]
    if curvature != 0.0:
        vertex = -slope / (2.0 * curvature)
        if lo < vertex < hi:
            candidates.append(vertex)
    return min(cam_arm(p, r0, slope, curvature)[0] for p in candidates)


def cable_length(phi, datum, r0, slope, curvature):
    """Stack height above its datum, x = integral of r dphi from ``datum``
    to ``phi`` [m] (closed form for the polynomial arm)."""
    d = phi - datum
    d2 = phi * phi - datum * datum
    d3 = phi * phi * phi - datum * datum * datum
    return r0 * (d + 0.5 * slope * d2 + curvature * d3 / 3.0)


def friction_force(v, F_coulomb, v_eps, c_visc):
    """Friction of the stack guide [N] at the stack speed ``v`` [m/s],
    smoothed Coulomb plus viscous: F_coulomb tanh(v / v_eps) + c_visc v.
    Positive while the stack rises, so it adds to the cable force then
    (it opposes the stack's motion)."""
    return F_coulomb * math.tanh(v / v_eps) + c_visc * v


def stack_acceleration(r, dr, omega, alpha):
    """Acceleration of the stack [m/s2]: d/dt (r(phi) omega) = r alpha + r' omega^2."""
    return r * alpha + dr * omega * omega
