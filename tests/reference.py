"""Independent reference computations for the tests (scipy, not fmu_src).

Everything here is written from the paper's equations again, on purpose
without importing the model code under test.
"""

import math

import numpy as np
from scipy.integrate import solve_ivp

# Person 2 of the paper (Table 1, MVC fit of Fig. 3) and Table 2.
PERSON2 = dict(M_max=119.82, T_s=0.11, fit_min=0.58, T_fat=6.99)
H_S, M_P = 0.68, 60.0
#: The seed paper's Table 2 ("Parameter values used for simulation"), its
#: header and value rows as printed (tab-separated); TABLE2 is read from it.
TABLE2_PAPER = (
    "\\bar{f}_{fl} [-]\t\\bar{f}_{fv} [-]\tr_{load} [m]\tT_{rec} [s]\t\u0398 [kgm \u00b2]\t"
    "r_L [m]\tA_1 [rad]\t\u03a9 [1/s]\n"
    "1.0\t0.9\t$0.22h_S$\t$10T_{fat}$\t$0.26mPh_S^2$\t0.065\t$20 \\frac{\\pi}{180}$\t"
    "$\\frac{\\pi}{2}$")


def table2(h_S=H_S, m_P=M_P, T_fat=PERSON2["T_fat"]):
    """Table 2's values for a person, read from :data:`TABLE2_PAPER`'s
    value row (each cell a number, a multiple of h_S, T_fat or m_P h_S^2,
    or a fraction of pi), with g = 9.81 m/s^2."""
    import re
    names = ("fl_bar", "fv_bar", "r_load", "T_rec", "Theta", "r_L", "A1", "Omega")
    cells = TABLE2_PAPER.split("\n")[1].split("\t")
    out = {}
    for name, cell in zip(names, cells):
        c = cell.strip("$ ")
        if m := re.fullmatch(r"([\d.]+)h_S", c):
            v = float(m[1]) * h_S
        elif m := re.fullmatch(r"([\d.]+)T_\{fat\}", c):
            v = float(m[1]) * T_fat
        elif m := re.fullmatch(r"([\d.]+)mPh_S\^2", c):
            v = float(m[1]) * m_P * h_S ** 2
        elif m := re.fullmatch(r"([\d.]+) ?\\frac\{\\pi\}\{(\d+)\}", c):
            v = float(m[1]) * math.pi / float(m[2])
        elif m := re.fullmatch(r"\\frac\{\\pi\}\{(\d+)\}", c):
            v = math.pi / float(m[1])
        else:
            v = float(c)
        out[name] = v
    out["g"] = 9.81
    return out


TABLE2 = table2()


def central_jacobian(f, t, x, rel):
    """The Jacobian of ``f(t, *x)`` by central differences, step ``rel * x[i]``
    for column i (an independent check of the models' analytic Jacobians)."""
    x = np.asarray(x, dtype=float)
    J = np.empty((np.size(t), x.size))
    for i in range(x.size):
        h = rel * x[i]
        up, down = x.copy(), x.copy()
        up[i] += h
        down[i] -= h
        J[:, i] = (f(t, *up) - f(t, *down)) / (2 * h)
    return J


def mvc_eq13(t, M_max, T_s, fit_min, T_fat):
    """Eq. (13): the measured MVC moment in product form [N.m]."""
    t = np.asarray(t, dtype=float)
    return M_max * (1 - np.exp(-t / T_s)) * (fit_min + (1 - fit_min) * np.exp(-t / T_fat))


def inverse_reference(m, t_end, M_max=119.82, fit_min=0.58, T_fat=6.99,
                      T_rec=69.9, Theta=TABLE2["Theta"], r_load=TABLE2["r_load"],
                      g=9.81, A1=TABLE2["A1"], Omega=TABLE2["Omega"], fl=1.0, fv=0.9):
    """Integrate eq. (17) with solve_ivp (rtol 1e-11); find where a = 1.

    Returns a dict with the dense solution, ``t_exh`` (first time the
    required activation reaches 1, or None) and ``fit_end``.
    """
    lam = r_load * m * g / (M_max * fl * fv)
    eta = -Theta * A1 * Omega ** 2 / (M_max * fl * fv)

    def F(t):
        return lam + eta * np.sin(Omega * t)

    def rhs(t, y):
        fit = y[0]
        # The FMU's documented reading: eq. (17) with the activation the
        # muscle can deliver, in [0, 1] (the same as eq. 17 until a = 1).
        a = min(max(F(t) / fit, 0.0), 1.0)
        return [(fit_min - fit) * a / T_fat + (1 - fit) * (1 - a) / T_rec]

    def reach_one(t, y):
        return F(t) / y[0] - 1.0
    reach_one.terminal = False
    reach_one.direction = 1

    sol = solve_ivp(rhs, (0, t_end), [1.0], method="DOP853", rtol=1e-11,
                    atol=1e-13, dense_output=True, events=reach_one,
                    max_step=0.02)
    events = sol.t_events[0]
    t_exh = float(events[0]) if len(events) else None
    return {"sol": sol, "t_exh": t_exh, "fit_end": float(sol.y[0, -1]), "F": F}


def closed_form_by_integration(reps, M_max, T_fat, fit_tilde, Theta, r_load,
                               A1=TABLE2["A1"], Omega=TABLE2["Omega"], fl=1.0, fv=0.9,
                               g=9.81):
    """The N-RM of eq. (21) computed numerically from eq. (19).

    Integrate eq. (19) with the constant mean part lambda of f_fat and
    find, by brentq on the load, the load whose fitness at t_m = N 2 pi /
    Omega equals lambda + |eta| (where the top envelope reaches 1).
    """
    from scipy.optimize import brentq
    t_m = reps * 2 * math.pi / Omega
    scale = M_max * fl * fv
    eta = Theta * A1 * Omega ** 2 / scale

    def fit_at_tm(lam):
        sol = solve_ivp(lambda t, y: [(fit_tilde - y[0]) * lam / (y[0] * T_fat)],
                        (0, t_m), [1.0], method="DOP853", rtol=1e-13, atol=1e-14)
        return sol.y[0, -1]

    lam = brentq(lambda lam: fit_at_tm(lam) - (lam + eta), 1e-9, 1.0 - eta, xtol=1e-15,
                 rtol=1e-14)
    return lam * scale / (r_load * g)


def iterative_nrm_reference(reps, m_lo, m_hi, **kwargs):
    """Largest load with a(t) <= 1 on [0, N T] by solve_ivp + brentq."""
    from scipy.optimize import brentq
    t_end = reps * 2 * math.pi / TABLE2["Omega"]

    def peak_excess(m):
        return true_peak(inverse_reference(m, t_end, **kwargs), t_end) - 1.0

    return brentq(peak_excess, m_lo, m_hi, xtol=1e-6)


def true_peak(ref, t_end):
    """Peak of a(t) on [0, t_end] of an :func:`inverse_reference` solution:
    the largest of 400 samples per second, refined by a bounded search."""
    from scipy.optimize import minimize_scalar
    F, sol = ref["F"], ref["sol"]
    grid = np.linspace(0, t_end, int(t_end * 400) + 1)
    a = F(grid) / sol.sol(grid)[0]
    i = int(np.argmax(a))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    res = minimize_scalar(lambda t: -F(t) / sol.sol(t)[0], bounds=(lo, hi),
                          method="bounded", options={"xatol": 1e-10})
    return max(-res.fun, a.max())


def dynamic_reference(t_end, a, m=0.0, M_ext=0.0, M_max=119.82, fit_min=0.58,
                      T_fat=6.99, T_rec=69.9, T_s=0.11, Theta=TABLE2["Theta"],
                      r_load=TABLE2["r_load"], g=9.81, phi0=0.0, omega0=0.0,
                      fl_curve=False, fv_curve=False, fl_bar=1.0, fv_bar=0.9,
                      r_L=0.065, l0=0.12, l_opt=0.12, epsilon=0.5,
                      fv_a=(0.5, 2 / math.pi, -2.0, 1.0), v_m=0.6):
    """Mode 1 without end stops, written again from eqs. (1)-(12) with
    ``l = l0 - r_L phi`` in eq. (7): solve_ivp (Radau, rtol 1e-10), constant
    activation ``a``. Returns the state (phi, omega, fit, M_meas) at t_end."""
    def f_fl(phi):
        if not fl_curve:
            return fl_bar
        x = ((l0 - r_L * phi) / l_opt - 1) / epsilon
        return math.exp(-x * x)

    def f_fv(omega):
        if not fv_curve:
            return fv_bar
        a0, a1, a2, a3 = fv_a
        return a0 + a1 * math.atan(a2 * r_L * omega / v_m + a3)

    def rhs(t, y):
        phi, omega, fit, M = y
        M_m = M_max * a * fit * f_fl(phi) * f_fv(omega)
        return [omega, (M_m - r_load * m * g - M_ext) / Theta,
                (fit_min - fit) * a / T_fat + (1 - fit) * (1 - a) / T_rec,
                (M_m - M) / T_s]

    sol = solve_ivp(rhs, (0, t_end), [phi0, omega0, 1.0, 0.0], method="Radau",
                    rtol=1e-10, atol=1e-12)
    return sol.y[:, -1]


def inverse_peak(m, reps, M_max, fit_min, T_fat, Theta, r_load, T_rec=None,
                 A1=TABLE2["A1"], Omega=TABLE2["Omega"], fl=1.0, fv=0.9, g=9.81):
    """Peak required activation over ``reps`` repetitions at load ``m`` [kg].

    Eqs. (16)-(18) for phi_ref = A1 sin(Omega t) with constant f_fl, f_fv:
    f_fat(t) = lambda + eta sin(Omega t) (eq. 16 divided by M_max f_fl f_fv,
    eta < 0), eq. (17) for the fitness with the activation the muscle can
    deliver (a in [0, 1]) and a = f_fat / fit (eq. 18). Integrated by
    solve_ivp (DOP853, rtol 1e-11) with a scalar right-hand side; the peak
    of a(t) is the largest of 100 samples per second of the dense solution,
    refined by a bounded scalar search around it.
    """
    from scipy.optimize import minimize_scalar
    T_rec = 10.0 * T_fat if T_rec is None else T_rec
    scale = M_max * fl * fv
    lam = r_load * m * g / scale
    eta = -Theta * A1 * Omega ** 2 / scale
    t_end = reps * 2.0 * math.pi / Omega
    sin = math.sin

    def rhs(t, y):
        fit = y[0]
        a = (lam + eta * sin(Omega * t)) / fit
        a = 0.0 if a < 0.0 else (1.0 if a > 1.0 else a)
        return [(fit_min - fit) * a / T_fat + (1.0 - fit) * (1.0 - a) / T_rec]

    sol = solve_ivp(rhs, (0.0, t_end), [1.0], method="DOP853", rtol=1e-11, atol=1e-13,
                    dense_output=True)
    grid = np.linspace(0.0, t_end, int(t_end * 100) + 1)
    a = (lam + eta * np.sin(Omega * grid)) / sol.sol(grid)[0]
    i = int(np.argmax(a))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = minimize_scalar(lambda t: -(lam + eta * sin(Omega * t)) / sol.sol(t)[0],
                          bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
    return max(-res.fun, float(a[i]))


def nrm_reference(reps, m_lo, m_hi, xtol=1e-4, **subject):
    """The iterative N-RM [kg] independently: the load where the peak
    activation over ``reps`` repetitions (:func:`inverse_peak`) is 1, by
    brentq on [m_lo, m_hi] (which must bracket it)."""
    from scipy.optimize import brentq
    return brentq(lambda m: inverse_peak(m, reps, **subject) - 1.0, m_lo, m_hi, xtol=xtol)
