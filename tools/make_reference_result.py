"""Write fmu_src/lumbar_extensor/documentation/reference.csv, the FMU's reference result.

Mode 3 (inverse) with the FMU's defaults (person 2, h_S = 0.68 m,
m_P = 60 kg, Table 2) and the input m = 39.5 kg (the default own load is
0) over the default experiment (0-40 s),
computed independently of the FMU: scipy's DOP853 on eq. (17) (rtol 1e-12),
with the activation limited to [0, 1] as the FMU documents. Columns:
time [s], fit [1], a_req [1], a_peak [1], phi [rad].

Run from the repository root: ``python tools/make_reference_result.py``.
"""

import math
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar

M_max, fit_min, T_fat = 119.82, 0.58, 6.99
T_rec = 10 * T_fat
h_S, m_P, load, g = 0.68, 60.0, 39.5, 9.81
Theta, r_load = 0.26 * m_P * h_S ** 2, 0.22 * h_S
A1, Omega, fl, fv = 20 * math.pi / 180, math.pi / 2, 1.0, 0.9


def F(t):
    return (Theta * (-A1 * Omega ** 2 * np.sin(Omega * t)) + r_load * load * g) / (M_max * fl * fv)


def rhs(t, y):
    a = min(max(F(t) / y[0], 0.0), 1.0)
    return [(fit_min - y[0]) * a / T_fat + (1 - y[0]) * (1 - a) / T_rec]


def main():
    sol = solve_ivp(rhs, (0, 40), [1.0], method="DOP853", rtol=1e-12, atol=1e-14,
                    dense_output=True, max_step=0.01)
    times = np.arange(0, 40.0 + 1e-9, 0.5)
    fine = np.linspace(0, 40, 40 * 1000 + 1)
    a_fine = F(fine) / sol.sol(fine)[0]
    rows = []
    for t in times:
        fit = sol.sol(t)[0]
        upto = fine <= t + 1e-12
        i = int(np.argmax(a_fine[upto]))
        lo, hi = fine[max(i - 1, 0)], min(fine[min(i + 1, upto.sum() - 1)], t)
        peak = a_fine[upto].max()
        if hi > lo:
            res = minimize_scalar(lambda x: -F(x) / sol.sol(x)[0], bounds=(lo, hi),
                                  method="bounded", options={"xatol": 1e-12})
            peak = max(peak, -res.fun)
        rows.append((t, fit, F(t) / fit, peak, A1 * math.sin(Omega * t)))
    out = (Path(__file__).resolve().parents[1] / "fmu_src" / "lumbar_extensor"
           / "documentation" / "reference.csv")
    with open(out, "w") as f:
        f.write('"time","fit","a_req","a_peak","phi"\n')
        for row in rows:
            f.write(",".join(f"{x:.12g}" for x in row) + "\n")
    print(f"wrote {out} ({len(rows)} rows)")


if __name__ == "__main__":
    main()
