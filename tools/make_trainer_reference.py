"""Write fmu_src/trainer_device/documentation/reference.csv, TrainerDevice's reference result.

A 47 kg stack on a cam r(phi) = r0 (1 + 0.3 phi - 0.2 phi^2), r0 = 0.1496 m,
with Coulomb (15 N, v_eps = 0.01 m/s) and viscous (5 N.s/m) friction, the
stack's inertia on, a lever of 0.05 kg.m2 and the stack resting below
phi_rest = -0.25 rad, driven by the paper's exercise motion
phi = A1 sin(Omega t) (A1 = 20 deg, Omega = pi/2) over two repetitions,
0-8 s every 0.05 s.

Computed independently of the FMU's code: the arm and its slope with
numpy's Polynomial, the stack height by numerical quadrature (scipy's
quad) of the arm from the datum max(phi_rest, phi_min) = phi_rest.
Columns: time [s], the inputs phi [rad], omega [rad/s], alpha [rad/s2] and
the outputs M_load [N.m], F_cable [N], x_stack [m], v_stack [m/s],
r_arm [m], Theta_reflected [kg.m2].

Run from the repository root: ``python tools/make_trainer_reference.py``.
"""

import math
from pathlib import Path

import numpy as np
from numpy.polynomial import Polynomial
from scipy.integrate import quad

PARAMETERS = dict(m_stack=47.0, r0=0.1496, cam_slope=0.3, cam_curvature=-0.2,
                  F_coulomb=15.0, v_eps=0.01, c_visc=5.0, stack_inertia=True,
                  Theta_lever=0.05, phi_rest=-0.25)
A1, OMEGA, G, T_END, DT = 20 * math.pi / 180, math.pi / 2, 9.81, 8.0, 0.05
COLUMNS = ("time", "phi", "omega", "alpha", "M_load", "F_cable", "x_stack",
           "v_stack", "r_arm", "Theta_reflected")


def outputs(p, phi, omega, alpha, g=G):
    """The trainer's outputs from the formulas of its documentation."""
    arm = Polynomial([p["r0"], p["r0"] * p["cam_slope"], p["r0"] * p["cam_curvature"]])
    r, dr = arm(phi), arm.deriv()(phi)
    lever = p["Theta_lever"] * alpha
    if phi < p["phi_rest"]:
        return dict(M_load=lever, F_cable=0.0, x_stack=0.0, v_stack=0.0, r_arm=r,
                    Theta_reflected=p["Theta_lever"])
    v = r * omega
    F = p["m_stack"] * g + p["F_coulomb"] * np.tanh(v / p["v_eps"]) + p["c_visc"] * v
    if p["stack_inertia"]:
        F += p["m_stack"] * (r * alpha + dr * omega ** 2)
    F = max(F, 0.0)
    datum = max(p["phi_rest"], p.get("phi_min", -0.7))
    x = quad(arm, datum, phi, epsabs=1e-14, epsrel=1e-12)[0]
    return dict(M_load=r * F + lever, F_cable=F, x_stack=x, v_stack=v, r_arm=r,
                Theta_reflected=p["m_stack"] * r ** 2 + p["Theta_lever"])


def main():
    rows = []
    for t in np.arange(0.0, T_END + 1e-9, DT):
        phi = A1 * math.sin(OMEGA * t)
        omega = A1 * OMEGA * math.cos(OMEGA * t)
        alpha = -A1 * OMEGA ** 2 * math.sin(OMEGA * t)
        out = outputs(PARAMETERS, phi, omega, alpha)
        rows.append([t, phi, omega, alpha] + [out[c] for c in COLUMNS[4:]])
    path = (Path(__file__).resolve().parents[1] / "fmu_src" / "trainer_device"
            / "documentation" / "reference.csv")
    with open(path, "w") as f:
        f.write(",".join(f'"{c}"' for c in COLUMNS) + "\n")
        for row in rows:
            f.write(",".join(f"{x:.15g}" for x in row) + "\n")
    print(f"wrote {path.name} ({len(rows)} rows)")


if __name__ == "__main__":
    main()
