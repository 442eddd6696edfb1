"""Equations of the lumbar-extensor model, as plain functions of floats.

This module is the single home of the physics of the seed paper
("Model-based Prediction of the Individual N-Repetition Maximum with
Application to Physical Rehabilitation"). It uses only the Python standard
library (``math``) so that the FMU runs on any plain Python interpreter.

Units are SI throughout: moments in N.m, lengths in m, times in s, masses in
kg, angles in rad, angular velocities in rad/s. Fitness ``fit``, activation
``a`` and the factors ``f_fl``, ``f_fv`` and ``f_fat`` are dimensionless.

Sign conventions
----------------
* ``phi`` is the trunk extension angle [rad]; larger ``phi`` means more
  extended, smaller means more flexed.
* The muscle moment ``M_m`` extends the trunk (positive), the load moment
  ``M_load = r_load m g`` (eq. 3) and the external moment ``M_ext`` flex it.
"""

import math

TWO_PI = 2.0 * math.pi


# --- mechanics -------------------------------------------------------------

def load_moment(m, r_load, g):
    """Load moment of the training weight, eq. (3).

    Parameters
    ----------
    m : float
        Training load [kg].
    r_load : float
        Effective moment arm of the load about the joint [m].
    g : float
        Gravitational acceleration [m/s2].

    Returns
    -------
    float
        ``M_load = r_load m g`` [N.m], flexing the trunk.
    """
    return r_load * m * g


def trunk_acceleration(M_m, M_load, M_ext, Theta):
    """Angular acceleration of the trunk, eqs. (1) and (10).

    ``Theta dω/dt = M_m - M_load - M_ext`` with moments in N.m and the
    inertia ``Theta`` of trunk plus device in kg.m2; returns rad/s2.
    """
    return (M_m - M_load - M_ext) / Theta


def reference_motion(t, A0, A1, Omega):
    """Sinusoidal exercise reference, eq. (15), and its derivatives.

    Parameters
    ----------
    t : float
        Time [s].
    A0, A1 : float
        Offset and amplitude of the extension angle [rad].
    Omega : float
        Angular frequency of the exercise [rad/s]; one repetition lasts
        ``2 pi / Omega`` s.

    Returns
    -------
    tuple of float
        ``(phi [rad], omega [rad/s], alpha [rad/s2], jerk [rad/s3])``.
    """
    s = math.sin(Omega * t)
    c = math.cos(Omega * t)
    return (A0 + A1 * s, A1 * Omega * c, -A1 * Omega * Omega * s,
            -A1 * Omega * Omega * Omega * c)


# --- muscle ------------------------------------------------------------------

def muscle_length(phi, r_L, l0):
    """Length of the lumbar extensors at the extension angle ``phi`` [m].

    ``l = l0 - r_L phi``: the extensors lie behind the joint, so extension
    (larger ``phi``) shortens them. The paper prints ``l0 + r_L phi`` in
    eq. (7), which would lengthen them on extension and contradict eq. (8),
    where extension (``omega > 0``, shortening) must lower the force.
    """
    return l0 - r_L * phi


def force_length(phi, r_L, l0, l_opt, epsilon):
    """Force-length factor ``f_fl``, eq. (7) (dimensionless, in (0, 1]).

    The muscle length is ``l0 - r_L phi`` [m] (:func:`muscle_length`);
    ``l_opt`` [m] is the optimal length and ``epsilon`` the dimensionless
    shape factor.
    """
    x = (muscle_length(phi, r_L, l0) / l_opt - 1.0) / epsilon
    return math.exp(-x * x)


def force_length_slope(phi, r_L, l0, l_opt, epsilon):
    """Derivative ``d f_fl / d phi`` of eq. (7) [1/rad]."""
    x = (muscle_length(phi, r_L, l0) / l_opt - 1.0) / epsilon
    return 2.0 * x * math.exp(-x * x) * r_L / (l_opt * epsilon)


def force_velocity(omega, r_L, v_m, a0, a1, a2, a3):
    """Force-velocity factor ``f_fv``, eq. (8) (dimensionless).

    ``f_fv = a0 + a1 atan(a2 r_L omega / v_m + a3)`` with the angular
    velocity ``omega`` [rad/s], moment arm ``r_L`` [m] and maximum
    contraction velocity ``v_m`` [m/s]. ``r_L omega`` is the extensors'
    shortening velocity [m/s] (see :func:`muscle_length`): with ``a2 < 0``
    extension lowers the force, flexion (lengthening) raises it.
    """
    return a0 + a1 * math.atan(a2 * r_L * omega / v_m + a3)


def force_velocity_slope(omega, r_L, v_m, a0, a1, a2, a3):
    """Derivative ``d f_fv / d omega`` of eq. (8) [s/rad]."""
    u = a2 * r_L * omega / v_m + a3
    return a1 * a2 * r_L / v_m / (1.0 + u * u)


def muscle_moment(M_max, a, fit, f_fl, f_fv):
    """Moment of the lumbar extensors, eqs. (2), (4) and (5) [N.m].

    ``M_m = r_L F_max f_fat f_fl f_fv`` with ``M_max = r_L F_max`` [N.m] and
    ``f_fat = a fit``.
    """
    return M_max * a * fit * f_fl * f_fv


def fitness_rate(fit, a, fit_min, T_fat, T_rec):
    """Rate of change of the muscle fitness, eqs. (6) and (11) [1/s].

    Fatigue towards ``fit_min`` with time constant ``T_fat`` [s] while the
    muscle is active, recovery towards 1 with ``T_rec`` [s] while it rests.
    """
    return (fit_min - fit) * a / T_fat + (1.0 - fit) * (1.0 - a) / T_rec


def inverse_fitness_rate(fit, f_fat, fit_min, T_fat, T_rec):
    """Fitness rate along a prescribed motion, eq. (17) [1/s].

    Eq. (6) with the activation replaced by ``a = f_fat / fit`` (eq. 18),
    limited to what a muscle can deliver, [0, 1]. Until the required
    activation first reaches 1 (exhaustion) this is eq. (17) exactly. After
    it the muscle works at full activation while the motion would need
    more; eq. (17) taken literally there drives fit to zero in finite time
    whenever fit_min < T_fat / T_rec (persons 3 and 5 of Table 1). A
    negative requirement (a load too light to need the extensors) means
    no activation, not a negative one.
    """
    a = f_fat / fit
    if a > 1.0:
        a = 1.0
    elif a < 0.0:
        a = 0.0
    return fitness_rate(fit, a, fit_min, T_fat, T_rec)


def required_f_fat(alpha, M_resist, Theta, M_max, f_fl, f_fv):
    """Required ``f_fat = a fit`` for a prescribed motion, eq. (16).

    ``f_fat = (Theta alpha + M_resist) / (M_max f_fl f_fv)`` where
    ``alpha`` [rad/s2] is the reference acceleration and ``M_resist`` [N.m]
    the moment resisting extension (load plus external moment).
    """
    return (Theta * alpha + M_resist) / (M_max * f_fl * f_fv)


# --- measurement -------------------------------------------------------------

def _exp_difference(k, T_s, h):
    """``(exp(-k h) - exp(-h/T_s)) / (1/T_s - k)``, without cancellation."""
    c = 1.0 / T_s - k
    x = c * h
    if abs(x) < 1e-12:
        return h * math.exp(-k * h)
    if x > 0.0:
        return math.exp(-k * h) * (-math.expm1(-x)) / c
    return math.exp(-h / T_s) * math.expm1(x) / c


def isometric_step(fit0, M0, a, h, fit_min, T_fat, T_rec, gain, T_s):
    """Exact solution of eqs. (6) and (12) over ``h`` s at constant ``a``.

    In the isometric MVC the trunk does not move, so the muscle moment is
    ``gain a fit`` with ``gain = M_max f_fl(phi0) f_fv(0)`` [N.m]. With the
    activation ``a`` held constant, fitness and measured moment follow
    linear ODEs whose solution is written in closed form here: the result
    is independent of how a run is cut into steps.

    Parameters
    ----------
    fit0 : float
        Fitness at the start of the step (dimensionless).
    M0 : float
        Measured moment at the start of the step [N.m].
    a : float
        Constant activation over the step, in [0, 1].
    h : float
        Step length [s].
    fit_min, T_fat, T_rec : float
        Fatigue parameters of eq. (6) (dimensionless, s, s).
    gain : float
        Isometric moment at ``a fit = 1`` [N.m].
    T_s : float
        Time constant of the measurement system [s].

    Returns
    -------
    tuple of float
        ``(fit, M_meas [N.m])`` at the end of the step.
    """
    k, fit_inf = isometric_fitness(a, fit_min, T_fat, T_rec)
    d = fit0 - fit_inf
    fit1 = fit_inf + d * math.exp(-k * h)
    G = gain * a
    M1 = (M0 * math.exp(-h / T_s) + G * fit_inf * (-math.expm1(-h / T_s))
          + G * d / T_s * _exp_difference(k, T_s, h))
    return fit1, M1


def quadratic_lag_step(M0, u0, u_mid, u1, h, T_s):
    """Exact step of the sensor lag, eq. (12), for a quadratic input.

    The true moment is taken as the parabola through ``u0``, ``u_mid`` and
    ``u1`` [N.m] at the start, middle and end of the step of ``h`` s; the
    lag ``dM/dt = (u - M) / T_s`` is then solved exactly, so the step is
    stable and accurate for any ``T_s`` > 0 (a fixed-step RK4 of eq. (12)
    blows up once ``h`` exceeds about 2.8 ``T_s``).

    Returns the measured moment [N.m] at the end of the step.
    """
    c = 2.0 * (u0 - 2.0 * u_mid + u1) / (h * h)       # u = u0 + b t + c t^2
    b = (u1 - u0) / h - c * h
    E = math.exp(-h / T_s)
    # particular solution p(t) = u(t) - T_s u'(t) + 2 T_s^2 c
    p0 = u0 - T_s * b + 2.0 * T_s * T_s * c
    p1 = u1 - T_s * (b + 2.0 * c * h) + 2.0 * T_s * T_s * c
    return p1 + (M0 - p0) * E


def isometric_fitness(a, fit_min, T_fat, T_rec):
    """Rate constant [1/s] and limit of eq. (6) at a constant activation.

    With ``a`` held constant eq. (6) is linear in ``fit``:
    ``fit(t) = fit_inf + (fit(0) - fit_inf) exp(-k t)``. Returns
    ``(k, fit_inf)``.
    """
    k = a / T_fat + (1.0 - a) / T_rec
    return k, (a * fit_min / T_fat + (1.0 - a) / T_rec) / k


def sinusoid_lag(t, t0, M0, c, b, Omega, T_s):
    """Exact response of eq. (12) to the input ``c + b sin(Omega t)``.

    Parameters
    ----------
    t, t0 : float
        Time of the answer and time of the known value [s].
    M0 : float
        Measured moment at ``t0`` [N.m].
    c, b : float
        Constant part and amplitude of the true moment [N.m].
    Omega : float
        Angular frequency [rad/s].
    T_s : float
        Sensor time constant [s].

    Returns
    -------
    float
        Measured moment at ``t`` [N.m].
    """
    w = Omega * T_s
    den = 1.0 + w * w

    def particular(tt):
        return c + b * (math.sin(Omega * tt) - w * math.cos(Omega * tt)) / den

    return particular(t) + (M0 - particular(t0)) * math.exp(-(t - t0) / T_s)


# --- numerics ----------------------------------------------------------------

def hermite(s, h, y0, y1, d0, d1):
    """Cubic Hermite interpolant on a step of length ``h`` at ``s`` in [0, 1].

    Returns the value and its time derivative from end values ``y0``, ``y1``
    and end slopes ``d0``, ``d1`` (per second).
    """
    s2 = s * s
    s3 = s2 * s
    y = ((2.0 * s3 - 3.0 * s2 + 1.0) * y0 + (s3 - 2.0 * s2 + s) * h * d0
         + (-2.0 * s3 + 3.0 * s2) * y1 + (s3 - s2) * h * d1)
    dy = ((6.0 * s2 - 6.0 * s) * (y0 - y1) / h + (3.0 * s2 - 4.0 * s + 1.0) * d0
          + (3.0 * s2 - 2.0 * s) * d1)
    return y, dy


def regula_falsi(fun, lo, hi, f_lo, f_hi, tol=1e-13):
    """Root of ``fun`` in [lo, hi], where ``f_lo`` and ``f_hi`` (the values
    at the ends) have opposite signs or one is zero, by the Illinois variant
    of regula falsi; to ``tol`` relative to max(1, |root|)."""
    if f_lo == 0.0:
        return lo
    if f_hi == 0.0:
        return hi
    side = 0
    x = hi
    for _ in range(200):
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        f = fun(x)
        if f == 0.0:
            return x
        if (f > 0.0) == (f_hi > 0.0):
            hi, f_hi = x, f
            if side == 1:
                f_lo *= 0.5
            side = 1
        else:
            lo, f_lo = x, f
            if side == -1:
                f_hi *= 0.5
            side = -1
        if hi - lo < tol * max(1.0, abs(x)):
            break
    return x
