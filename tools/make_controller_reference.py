"""Write fmu_src/activation_controller/documentation/reference.csv, the
ActivationController's reference result.

The FMU's defaults (person 2, Table 2: M_max = 119.82 N.m, fit_min = 0.58,
T_fat = 6.99 s, T_rec = 0 (the default: T_rec_eff = 10 T_fat = 69.9 s), Theta = 0.26 * 60 * 0.68^2 kg.m2, fl_bar
= 1, fv_bar = 0.9; A1 = 20 deg, Omega = pi/2, stop = saturation) with
feed-forward only (omega_n = 0) and the held load moment M_resist =
0.1496 * 39.5 * 9.81 N.m (the paper's r_load m g for 39.5 kg), over the
default experiment (0-40 s, communication step 0.01 s). Rows every 0.5 s.

Feed-forward only, the PD term is 0: the controller's second saturation
condition (the unclipped command a_ff + a_fb reaching 1) is a_ff's own.
Computed independently of the FMU's code: on every communication step the
activation a_k = min(max(a_ff(t_k), 0), 1) is held and eq. (6) is
integrated numerically (scipy's DOP853, rtol 1e-12); the end of the set is
the first root of a_ff(t) = 1 inside a step, bracketed on a fine grid of
the step and refined with brentq. Columns: time [s], phi_ref [rad],
omega_ref [rad/s], a [1], a_ff [1], fit_est [1], reps [1], set_over [1],
t_over [s].

Run from the repository root: ``python tools/make_controller_reference.py``.
"""

import math
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

M_MAX, FIT_MIN, T_FAT, T_REC = 119.82, 0.58, 6.99, 69.9
THETA, FL, FV = 0.26 * 60 * 0.68 ** 2, 1.0, 0.9
A0, A1, OMEGA = 0.0, 20 * math.pi / 180, math.pi / 2
M_RESIST = 0.1496 * 39.5 * 9.81
H, T_END, EVERY = 0.01, 40.0, 50
COLUMNS = ("time", "phi_ref", "omega_ref", "a", "a_ff", "fit_est", "reps",
           "set_over", "t_over")


def F(t, M=M_RESIST):
    """a_ff times fit: (Theta alpha_ref + M_resist) / (M_max fl fv)."""
    return (THETA * (-A1 * OMEGA ** 2 * np.sin(OMEGA * t)) + M) / (M_MAX * FL * FV)


def held_step(fit0, a, t0, h):
    """Eq. (6) with a held over [t0, t0 + h]: dense solution."""
    return solve_ivp(lambda t, y: [(FIT_MIN - y[0]) * a / T_FAT
                                   + (1 - y[0]) * (1 - a) / T_REC],
                     (t0, t0 + h), [fit0], method="DOP853", rtol=1e-12, atol=1e-15,
                     dense_output=True).sol


def first_crossing(sol, t0, h, M=M_RESIST, n=200):
    """First t in [t0, t0 + h] with a_ff(t) >= 1, or None."""
    ts = np.linspace(t0, t0 + h, n + 1)
    g = F(ts, M) - sol(ts)[0]
    above = np.nonzero(g >= 0)[0]
    if len(above) == 0:
        return None
    i = above[0]
    if i == 0:
        return t0
    return brentq(lambda t: F(t, M) - sol(t)[0], ts[i - 1], ts[i], xtol=1e-14)


def run(h=H, t_end=T_END, M=M_RESIST):
    """Rows of the reference at every communication point."""
    n = int(round(t_end / h))
    fit, over, t_over = 1.0, False, -1.0
    rows = []
    for k in range(n + 1):
        t = k * h
        a_ff = F(t, M) / fit
        if not over and a_ff >= 1.0:
            over, t_over = True, t
        a = 0.0 if over else min(max(a_ff, 0.0), 1.0)
        t_count = t_over if over else t
        reps = math.floor(t_count * OMEGA / (2 * math.pi) + 1e-9)
        rows.append((t, A0 + A1 * math.sin(OMEGA * t), A1 * OMEGA * math.cos(OMEGA * t),
                     a, a_ff, fit, reps, int(over), t_over))
        if k == n:
            break
        sol = held_step(fit, a, t, h)
        if not over:
            tc = first_crossing(sol, t, h, M)
            if tc is not None:
                over, t_over = True, tc
        fit = sol(t + h)[0]
    return rows


def main():
    rows = run()
    path = (Path(__file__).resolve().parents[1] / "fmu_src" / "activation_controller"
            / "documentation" / "reference.csv")
    with open(path, "w") as f:
        f.write(",".join(f'"{c}"' for c in COLUMNS) + "\n")
        for row in rows[::EVERY]:
            f.write(",".join(f"{x:.15g}" for x in row) + "\n")
    over = [r for r in rows if r[7]]
    print(f"wrote {path.name} ({len(rows[::EVERY])} rows); set over at "
          f"{over[0][8] if over else None} s")


if __name__ == "__main__":
    main()
