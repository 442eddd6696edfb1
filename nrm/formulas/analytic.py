"""Closed-form formulas of the seed paper: eqs. (13), (21) and (22).

These are analysis formulas on top of the FMU, used to fit MVC recordings
and to predict the N-RM without simulation. Units are SI: moments in N.m,
times in s, loads in kg.
"""

import math
from dataclasses import dataclass

import numpy as np

FIT_TILDE_CHOICES = ("fit_min", "stationary")


def mvc_moment(t, M_max, T_s, fit_min, T_fat):
    """Measured isometric MVC moment, eq. (13) [N.m].

    ``M_max (1 - exp(-t/T_s)) (fit_min + (1 - fit_min) exp(-t/T_fat))``:
    the sensor lag (time constant ``T_s`` [s]) written as a product with
    the fatigue curve (``fit_min``, ``T_fat`` [s]).

    Parameters
    ----------
    t : array_like
        Time since the start of the contraction [s].
    M_max : float
        Maximum isometric moment [N.m].
    T_s, fit_min, T_fat : float
        Sensor time constant [s], minimal fitness, fatigue time constant [s].
    """
    t = np.asarray(t, dtype=float)
    return M_max * -np.expm1(-t / T_s) * (fit_min + (1.0 - fit_min) * np.exp(-t / T_fat))


def mvc_moment_jacobian(t, M_max, T_s, fit_min, T_fat):
    """Partial derivatives of eq. (13) w.r.t. (M_max, T_s, fit_min, T_fat).

    Returns an array of shape ``(len(t), 4)``.
    """
    t = np.asarray(t, dtype=float)
    lag = -np.expm1(-t / T_s)
    decay = np.exp(-t / T_fat)
    fat = fit_min + (1.0 - fit_min) * decay
    jac = np.empty((t.size, 4))
    jac[:, 0] = lag * fat
    jac[:, 1] = M_max * fat * (-t / T_s ** 2) * np.exp(-t / T_s)
    jac[:, 2] = M_max * lag * (1.0 - decay)
    jac[:, 3] = M_max * lag * (1.0 - fit_min) * decay * t / T_fat ** 2
    return jac


def mvc_moment_exact_lag(t, M_max, T_s, fit_min, T_fat):
    """Measured MVC moment with the exact sensor lag, eq. (12) solved [N.m].

    Eq. (13) multiplies the lag and the fatigue curve, which holds for
    ``T_s << T_fat``. Solving eq. (12) driven by the fatigue curve instead
    gives ``M_max [fit_min (1 - e^(-t/T_s)) + (1 - fit_min)
    (e^(-t/T_fat) - e^(-t/T_s)) / (1 - T_s/T_fat)]``, what the FMU's
    isometric mode produces. Fitting eq. (13) to it biases M_max up and
    fit_min down by about ``(1 - fit_min) (T_s/T_fat) / (1 - T_s/T_fat)``.
    """
    t = np.asarray(t, dtype=float)
    ratio = T_s / T_fat
    if abs(1.0 - ratio) < 1e-9:
        transfer = t / T_s * np.exp(-t / T_s)
    else:
        transfer = (np.exp(-t / T_fat) - np.exp(-t / T_s)) / (1.0 - ratio)
    return M_max * (fit_min * -np.expm1(-t / T_s) + (1.0 - fit_min) * transfer)


#: Within this of T_s = T_fat, the exact-lag curve's partials are taken by
#: central differences: the closed forms below cancel there, to about
#: 1e-16 / (1 - T_s/T_fat)^2.
EXACT_LAG_NEAR_EQUAL = 1e-4


def mvc_moment_exact_lag_jacobian(t, M_max, T_s, fit_min, T_fat):
    """Partial derivatives of :func:`mvc_moment_exact_lag` w.r.t. (M_max
    [N.m], T_s [s], fit_min, T_fat [s]), shape ``(len(t), 4)`` [N.m per unit].

    With L = 1 - e^(-t/T_s), D = e^(-t/T_fat) - e^(-t/T_s) and q = T_fat /
    (T_fat - T_s) the curve is M_max (fit_min L + (1 - fit_min) D q); where
    T_s and T_fat are within :data:`EXACT_LAG_NEAR_EQUAL` of each other,
    central differences of the curve (relative step 1e-6).
    """
    t = np.asarray(t, dtype=float)
    theta = np.array([M_max, T_s, fit_min, T_fat], dtype=float)
    jac = np.empty((t.size, 4))
    if abs(1.0 - T_s / T_fat) < EXACT_LAG_NEAR_EQUAL:
        for i in range(4):
            step = 1e-6 * max(abs(theta[i]), 1e-3)
            up, down = theta.copy(), theta.copy()
            up[i] += step
            down[i] -= step
            jac[:, i] = (mvc_moment_exact_lag(t, *up) - mvc_moment_exact_lag(t, *down)) / (
                2 * step)
        return jac
    e_s, e_f = np.exp(-t / T_s), np.exp(-t / T_fat)
    lag, d = -np.expm1(-t / T_s), e_f - e_s
    q = T_fat / (T_fat - T_s)
    d_ts = -t / T_s ** 2 * e_s                  # dL/dT_s = dD/dT_s
    jac[:, 0] = fit_min * lag + (1.0 - fit_min) * d * q
    jac[:, 1] = M_max * (fit_min * d_ts + (1.0 - fit_min) * (d_ts * q + d * q * q / T_fat))
    jac[:, 2] = M_max * (lag - d * q)
    jac[:, 3] = M_max * (1.0 - fit_min) * (t / T_fat ** 2 * e_f * q - d * q * q * T_s / T_fat ** 2)
    return jac


@dataclass(frozen=True)
class ClosedFormNRM:
    """Result of eq. (21).

    Attributes
    ----------
    reps : int
        N, the number of repetitions.
    load_kg : float
        The predicted N-RM m~ [kg].
    t_m : float
        Duration of N repetitions, N 2 pi / Omega [s].
    fit_tilde : float
        The corrected minimal fitness used.
    lam, eta_abs : float
        lambda and |eta| of the paper at that load (dimensionless).
    """

    reps: int
    load_kg: float
    t_m: float
    fit_tilde: float
    lam: float
    eta_abs: float


def _log_K(fit_tilde, log1p=math.log1p):
    """log K of eq. (21), K = (1 - f) exp(1/f - 1), without overflow
    (exp(1/f - 1) overflows for f < 0.00141); ``log1p``: numpy's for arrays."""
    return log1p(-fit_tilde) + (1.0 / fit_tilde - 1.0)


#: Eq. (21) evaluates fit~ below this at this value: 1/fit~ and t_m/tau would
#: overflow for subnormal fit~, and the N-RM's limit as fit~ -> 0 is reached
#: to double precision long before (fit~ = 1e-300 and 1e-200 agree to 2e-14).
FIT_TILDE_FLOOR = 1e-300


def paper_groups(M_max, T_fat, fit_tilde, Theta, r_load, A1, Omega, fl, fv, g):
    """The paper's dimensionless groups of eqs. (19)-(21), the one place they
    are written: ``(per_kg, eta, tau)`` with lambda = ``per_kg`` m for a load
    m [kg] (lambda = r_load m g / (M_max fl fv), so ``per_kg`` in 1/kg),
    |eta| = Theta A1 Omega^2 / (M_max fl fv) and tau = T_fat fit~ [s].
    Floats or numpy arrays (broadcast)."""
    scale = M_max * fl * fv
    return r_load * g / scale, Theta * A1 * Omega * Omega / scale, T_fat * fit_tilde


def _eq21_lambda(t_m, T_fat, f, eta, tau, log, log1p, lambertw_of_exp):
    """lambda at the N-RM, eq. (21): tau/(T_fat + t_m) W(z) + fit~ - |eta|,
    with W(z) from log z (K and z would overflow for small fit~). The
    functions ``log``, ``log1p`` and ``lambertw_of_exp`` are math's or
    numpy's (arrays)."""
    log_z = log((T_fat + t_m) / tau) + _log_K(f, log1p) - (f - eta) * t_m / tau
    return tau / (T_fat + t_m) * lambertw_of_exp(log_z) + (f - eta)


def eq21(reps, M_max, T_fat, fit_tilde, Theta, r_load, A1, Omega, fl, fv, g):
    """Eq. (21) for one subject: ``(t_m [s], N-RM [kg], lambda, |eta|)`` (the
    parameters as :func:`paper_groups` takes them; no range checks)."""
    fit_tilde = max(fit_tilde, FIT_TILDE_FLOOR)
    t_m = reps * 2.0 * math.pi / Omega
    per_kg, eta, tau = paper_groups(M_max, T_fat, fit_tilde, Theta, r_load, A1, Omega, fl, fv,
                                    g)
    lam = _eq21_lambda(t_m, T_fat, fit_tilde, eta, tau, math.log, math.log1p,
                       _lambertw_of_exp)
    return t_m, lam / per_kg, lam, eta


def eq21_array(reps, M_max, T_fat, fit_tilde, Theta, r_load, A1, Omega, fl, fv, g):
    """The N-RM [kg] of :func:`eq21` for arrays of M_max [N.m], T_fat [s] and
    fit~ (numpy, broadcast; no range checks): a Monte Carlo's draws at once.
    fit~ below :data:`FIT_TILDE_FLOOR` is evaluated there, as by eq21."""
    fit_tilde = np.maximum(fit_tilde, FIT_TILDE_FLOOR)
    t_m = reps * 2.0 * math.pi / Omega
    per_kg, eta, tau = paper_groups(M_max, T_fat, fit_tilde, Theta, r_load, A1, Omega, fl, fv,
                                    g)
    return _eq21_lambda(t_m, T_fat, fit_tilde, eta, tau, np.log, np.log1p,
                        _lambertw_of_exp_array) / per_kg


def _lambertw_of_exp(log_z):
    """W(exp(log_z)) on the principal branch, for any real log_z.

    Newton's method on u = log W, which solves exp(u) + u = log_z (W e^W = z
    in logarithms): convex and increasing in u, so it converges from any
    start, and it never forms z itself.
    """
    if math.isinf(log_z):
        return math.inf if log_z > 0 else 0.0        # W(inf) = inf, W(0) = 0
    if log_z > 1.0:
        u = math.log(log_z - math.log(log_z))       # W ~ L - ln L for large z
    elif log_z > -1.0:
        u = log_z * 0.5 - 0.45                       # W(1) = 0.567, u ~ -0.57
    else:
        u = log_z                                    # W(z) ~ z for small z
    for _ in range(100):
        w = math.exp(u)
        step = (w + u - log_z) / (w + 1.0)
        u -= step
        if abs(step) < 4e-16:
            break
    return math.exp(u)


def _lambertw_of_exp_array(log_z):
    """W(exp(log_z)) elementwise on the principal branch, any real log_z."""
    from scipy.special import lambertw

    log_z = np.asarray(log_z, dtype=float)
    shape = log_z.shape
    log_z = log_z.reshape(-1)
    big = log_z > 700.0
    w = np.asarray(lambertw(np.exp(np.where(big, 0.0, log_z))).real)
    if np.any(big):
        L = log_z[big]                               # w + ln w = L by Newton
        x = L - np.log(L)
        for _ in range(50):
            step = (x + np.log(x) - L) / (1.0 + 1.0 / x)
            x = x - step
            if np.all(np.abs(step) <= 1e-15 * x):
                break
        w[big] = x
    return w.reshape(shape)


def stationary_fitness(lam, fit_min, T_fat, T_rec):
    """Stationary fitness of eq. (17) for a constant f_fat = ``lam``.

    The root in (fit_min, 1] of
    ``(fit_min - fit) lam / T_fat + (1 - fit)(fit - lam) / T_rec = 0``.
    """
    # -fit^2/T_rec + fit (1 + lam)/T_rec - lam/T_fat ... as a quadratic:
    a = -1.0 / T_rec
    b = (1.0 + lam) / T_rec - lam / T_fat
    c = fit_min * lam / T_fat - lam / T_rec
    disc = b * b - 4.0 * a * c
    roots = [(-b + sgn * math.sqrt(max(disc, 0.0))) / (2.0 * a) for sgn in (1.0, -1.0)]
    inside = [r for r in roots if fit_min - 1e-12 <= r <= 1.0 + 1e-12]
    return max(inside) if inside else fit_min


def closed_form_nrm(subject, reps, fit_tilde="fit_min"):
    """N-RM from eq. (21) with the principal branch of Lambert W.

    Parameters
    ----------
    subject : nrm.subject.Subject
        MVC parameters, anthropometrics and Table 2 constants.
    reps : int
        Number of repetitions N (>= 1).
    fit_tilde : {"fit_min", "stationary"} or float
        The corrected minimal fitness fit~_min of eq. (19). The paper does
        not say how it computed it; ``"fit_min"`` (default) uses fit_min
        itself and reproduces Table 1 and Figure 6. ``"stationary"`` makes
        the stationary fitness of eq. (19) equal that of eq. (17) with
        recovery (T_rec) at the predicted load, solved by fixed-point
        iteration. A number is used as given.

    Returns
    -------
    ClosedFormNRM
        ``load_kg`` is the N-RM [kg]; it can be <= 0 for a subject too weak
        to move the device for N repetitions.
    """
    reps = check_reps(reps)
    p = subject.fmu_parameters()
    args = dict(M_max=p["M_max"], T_fat=p["T_fat"], Theta=p["Theta"],
                r_load=p["r_load"], A1=p["A1"], Omega=p["Omega"],
                fl=p["fl_bar"], fv=p["fv_bar"], g=p["g"])
    if isinstance(fit_tilde, str):
        if fit_tilde not in FIT_TILDE_CHOICES:
            raise ValueError(f"fit_tilde = {fit_tilde!r} is unknown; allowed: "
                             f"{', '.join(FIT_TILDE_CHOICES)} or a number in (0, 1)")
        value = p["fit_min"]
        if fit_tilde == "stationary":
            for _ in range(100):
                _, _, lam, _ = eq21(reps, fit_tilde=value, **args)
                new = stationary_fitness(max(lam, 0.0), p["fit_min"], p["T_fat"], p["T_rec"])
                if abs(new - value) < 1e-13:
                    break
                value = new
    else:
        value = float(fit_tilde)
        if not 0.0 < value < 1.0:
            raise ValueError(f"fit_tilde = {fit_tilde!r} is out of range; allowed: (0, 1)")
    t_m, load, lam, eta = eq21(reps, fit_tilde=value, **args)
    return ClosedFormNRM(reps=reps, load_kg=load, t_m=t_m, fit_tilde=value,
                         lam=lam, eta_abs=eta)


def check_reps(reps, subject=None):
    """Validate a number of repetitions N (a whole number, int or numpy
    integer, in the table's ``reps`` range, see :mod:`nrm.limits`).

    With ``subject`` also the work of one simulated run of N repetitions:
    its grid steps (:meth:`nrm.subject.Subject.simulation_steps`) must not
    exceed the table's ``simulation_steps``. ValueError names the limit.
    """
    from nrm.limits import limit
    reps = limit("reps").check(reps)
    if subject is not None:
        steps, most = subject.simulation_steps(reps), limit("simulation_steps").hi
        if steps > most:
            per = subject.simulation_steps(1)
            raise ValueError(
                f"reps = {reps} needs {steps} grid steps per simulated run for this "
                f"subject ({per} per repetition: T_fat, T_rec and 2 pi/Omega set the "
                f"grid); allowed: at most {most} steps (simulation_steps), so N <= "
                f"{most // per} here")
    return reps


def load_repetition_relation(n, b0, b1, b2):
    """Eq. (22): m(N)/m1 = b0 + b1 exp(-b2 N) (fractions of the 1-RM)."""
    return b0 + b1 * np.exp(-b2 * np.asarray(n, dtype=float))


def _subject_groups(subject, fit_tilde=None):
    """(fit~, :func:`paper_groups` of ``subject``); fit~ defaults to fit_min."""
    p = subject.fmu_parameters()
    f = p["fit_min"] if fit_tilde is None else float(fit_tilde)
    return f, paper_groups(p["M_max"], p["T_fat"], f, p["Theta"], p["r_load"], p["A1"],
                           p["Omega"], p["fl_bar"], p["fv_bar"], p["g"])


def top_envelope_log_slope(subject, load_kg, t, fit_tilde=None):
    """d ln a_top / d m at ``load_kg`` [1/kg]: how fast eq. (20)'s envelope
    at time ``t`` [s] grows with the load, relative to its value.

    Scalar and without scipy; used by the N-RM search for its second trial.
    """
    f, (per_kg, eta, tau) = _subject_groups(subject, fit_tilde)   # per_kg: d lambda / d m
    base = _log_K(f) - math.log(f)

    def log_top(lam):
        return math.log(lam + eta) - math.log(f * (1.0 + _lambertw_of_exp(base - lam * t / tau)))

    lam = max(per_kg * load_kg, 0.0)
    h = 1e-4 * max(lam, 1e-3)
    return (log_top(lam + h) - log_top(max(lam - h, 0.0))) / (lam + h - max(lam - h, 0.0)) * per_kg


def top_envelope(subject, load_kg, t, fit_tilde=None):
    """Approximate top envelope a_top(t) of the activation, eq. (20).

    ``(lambda + |eta|) / fit~_ref(t)`` with the mean fitness of eq. (19)
    in closed form (Lambert W). ``t`` in s (array), ``load_kg`` in kg;
    ``fit_tilde`` defaults to fit_min.
    """
    f, (per_kg, eta, tau) = _subject_groups(subject, fit_tilde)
    lam = per_kg * load_kg
    # fit~ = f + D exp(-W(D/f)) with D = K exp(-lam t/tau); as W e^W = z this
    # is f (1 + W(D/f)), evaluated from log(D/f) so that K cannot overflow.
    log_z = _log_K(f) - lam * np.asarray(t, dtype=float) / tau - math.log(f)
    fit_mean = f * (1.0 + _lambertw_of_exp_array(log_z))
    return (lam + eta) / fit_mean


def closed_form_nrm_array(M_max, T_fat, fit_min, Theta, r_load, reps=10, A1=None, Omega=None,
                          fl_bar=None, fv_bar=None, g=None):
    """Eq. (21) for many subjects at once (numpy arrays, broadcast).

    The vectorised form of :func:`closed_form_nrm` with ``fit_tilde =
    fit_min`` (the default): for a cohort or a Monte Carlo study.

    Parameters
    ----------
    M_max : array_like
        Maximum isometric moment [N.m], > 0.
    T_fat : array_like
        Fatigue time constant [s], > 0.
    fit_min : array_like
        Minimal fitness (used as fit~_min), in (0, 1).
    Theta : array_like
        Trunk inertia [kg.m2] (Table 2: 0.26 m_P h_S^2).
    r_load : array_like
        Moment arm of the load [m] (Table 2: 0.22 h_S), > 0.
    reps : int or array_like
        N, whole numbers >= 1.
    A1, Omega, fl_bar, fv_bar, g : array_like
        Amplitude [rad] and angular frequency [rad/s] of the motion, the
        constant force-length and force-velocity factors, gravity [m/s2]
        (None: Table 2's, the defaults of the table of allowed values).

    Returns
    -------
    numpy.ndarray
        The N-RM [kg] per subject; <= 0 for a subject too weak for N
        repetitions.

    Raises
    ------
    ValueError
        Naming the first argument with a value out of its range.
    """
    from nrm.limits import default
    A1, Omega, fl_bar, fv_bar, g = (default(name) if x is None else x for name, x in (
        ("A1", A1), ("Omega", Omega), ("fl_bar", fl_bar), ("fv_bar", fv_bar), ("g", g)))
    M_max, T_fat, f, Theta, r_load, reps, A1, Omega, fl_bar, fv_bar, g = (
        np.asarray(x, dtype=float) for x in
        (M_max, T_fat, fit_min, Theta, r_load, reps, A1, Omega, fl_bar, fv_bar, g))
    for name, x, ok, allowed in (
            ("M_max", M_max, M_max > 0, "(0, inf) N.m"),
            ("T_fat", T_fat, T_fat > 0, "(0, inf) s"),
            ("fit_min", f, (f > 0) & (f < 1), "(0, 1)"),
            ("Theta", Theta, Theta >= 0, "[0, inf) kg.m2"),
            ("r_load", r_load, r_load > 0, "(0, inf) m"),
            ("reps", reps, (reps >= 1) & (reps == np.floor(reps)), "whole numbers >= 1"),
            ("Omega", Omega, Omega > 0, "(0, inf) rad/s"),
            ("fl_bar", fl_bar, fl_bar > 0, "(0, 1]"),
            ("fv_bar", fv_bar, fv_bar > 0, "(0, 1]"),
            ("g", g, g > 0, "(0, inf) m/s2")):
        bad = ~(ok & np.isfinite(x))
        if np.any(bad):
            value = x[bad].flat[0] if x.ndim else float(x)
            raise ValueError(f"{name} = {value!r} is out of range; allowed: {allowed}")
    return eq21_array(reps, M_max, T_fat, f, Theta, r_load, A1, Omega, fl_bar, fv_bar, g)
