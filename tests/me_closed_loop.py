"""An acausal-style closed loop over the trunk's Model Exchange interface:
the trunk (LumbarExtensor ME FMU, FMI 2.0, through fmpy's low-level API),
a weight stack with its own mass hanging on a stiff, damped cable from the
device's cam, and the ActivationController's control law, all integrated
by one solver (scipy's LSODA) -- no communication step, no delay.

States: the trunk's [phi, omega, fit, M_meas] (the FMU's), the stack's
position and speed [x_s, v_s] [m, m/s] and the controller's fitness
estimate fit_est [1]. The cable pulls with T = k s + c s' (s = r0 (phi -
phi_datum) - x_s its stretch [m]; a cable cannot push) and acts on the
trunk as M_ext = r0 T [N.m]; the stack obeys m x_s'' = T - m g. The
controller is the ActivationController's law in continuous time (its
docstring, eq. 15/16/18): a = clip(a_ff + Theta (omega_n^2 (phi_ref - phi)
+ 2 zeta omega_n (omega_ref - omega)) / D, 0, 1), D = M_max fl_bar fv_bar
fit_est, a_ff = (Theta alpha_ref + M_resist) / D with M_resist = M_ext,
fit_est' = eq. (6) with the nominal parameters. The set ends when a_ff
(or the unclipped command) reaches 1, an event located by the solver;
the repetitions are the whole periods before the end.

Used by tests/test_model_exchange.py; SI units.
"""

import ctypes
import math

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model
from scipy.integrate import solve_ivp

#: Cable stiffness: the stack's natural frequency on it [rad/s], and its damping ratio.
CABLE_OMEGA = 150.0
CABLE_ZETA = 0.7


class TrunkME:
    """The LumbarExtensor Model Exchange FMU (FMI 2.0) as a right-hand side."""

    def __init__(self, path, params, unzipdir):
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        types = {v.name: v.type for v in md.modelVariables}
        unzip = extract(str(path), unzipdir=str(unzipdir))
        self.fmu = FMU2Model(guid=md.guid, unzipDirectory=unzip,
                             modelIdentifier=md.modelExchange.modelIdentifier,
                             instanceName="trunk")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in params.items():
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Boolean": self.fmu.setBoolean}[types[name]]
            setter([self.vr[name]], [value])
        self.fmu.exitInitializationMode()
        self.fmu.newDiscreteStates()
        self.fmu.enterContinuousTimeMode()
        self.n = 4
        self._x = (ctypes.c_double * 4)()
        self._dx = (ctypes.c_double * 4)()
        self._in = [self.vr["a"], self.vr["M_ext"]]
        self.fmu.getContinuousStates(self._x, 4)
        self.x0 = list(self._x)
        self.theta_total = self.fmu.getReal([self.vr["Theta_total"]])[0]

    def derivatives(self, t, x, a, M_ext):
        self.fmu.setTime(t)
        self.fmu.setReal(self._in, [a, M_ext])
        self._x[:] = list(x)
        self.fmu.setContinuousStates(self._x, 4)
        self.fmu.getDerivatives(self._dx, 4)
        return list(self._dx)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def closed_loop_set(me_path, subject, load_kg, max_reps, unzipdir, omega_n=6.0, zeta=1.0,
                    rtol=1e-8, max_step=0.05):
    """One set of the closed loop at stack mass ``load_kg`` [kg]: returns
    ``(reps, t_end [s], phi range [rad])``."""
    p = subject.fmu_parameters()
    r0 = p["r_load"]
    phi_min, phi_max = -0.7, 0.7
    trunk_params = dict(p, mode=1, phi0=p["A0"], omega0=p["A1"] * p["Omega"],
                        phi_min=phi_min, phi_max=phi_max, m=0.0)
    trunk = TrunkME(me_path, trunk_params, unzipdir)
    try:
        theta = trunk.theta_total
        M_max, fl, fv, g = p["M_max"], p["fl_bar"], p["fv_bar"], p["g"]
        fit_min, T_fat, T_rec = p["fit_min"], p["T_fat"], p["T_rec"]
        A0, A1, W = p["A0"], p["A1"], p["Omega"]
        m = float(load_kg)
        k = m * CABLE_OMEGA ** 2
        c = 2.0 * CABLE_ZETA * m * CABLE_OMEGA
        period = 2.0 * math.pi / W

        def tension(phi, omega, xs, vs):
            if m == 0.0:
                return 0.0
            s = r0 * (phi - phi_min) - xs
            return max(0.0, k * s + c * (r0 * omega - vs))

        def control(t, y):
            phi, omega = y[0], y[1]
            fit_est = y[6]
            M_ext = r0 * tension(phi, omega, y[4], y[5])
            D = M_max * fl * fv * fit_est
            s, co = math.sin(W * t), math.cos(W * t)
            phi_ref, omega_ref, alpha_ref = A0 + A1 * s, A1 * W * co, -A1 * W * W * s
            a_ff = (theta * alpha_ref + M_ext) / D
            a_fb = theta * (omega_n ** 2 * (phi_ref - phi)
                            + 2.0 * zeta * omega_n * (omega_ref - omega)) / D
            return a_ff, a_fb, M_ext

        def rhs(t, y):
            a_ff, a_fb, M_ext = control(t, y)
            a = min(1.0, max(0.0, a_ff + a_fb))
            dx = trunk.derivatives(t, y[:4], a, M_ext)
            T = M_ext / r0
            acc_s = (T - m * g) / m if m > 0.0 else 0.0
            fit_est = y[6]
            dfit_est = (fit_min - fit_est) * a / T_fat + (1.0 - fit_est) * (1.0 - a) / T_rec
            return dx + [y[5], acc_s, dfit_est]

        def saturated(t, y):
            a_ff, a_fb, _ = control(t, y)
            return 1.0 - max(a_ff, a_ff + a_fb)
        saturated.terminal = True
        saturated.direction = -1

        x0 = trunk.x0
        stretch = m * g / k if m > 0.0 else 0.0
        xs0 = r0 * (x0[0] - phi_min) - stretch
        y0 = list(x0) + [xs0, r0 * x0[1], 1.0]
        t_stop = (max_reps + 0.5) * period
        sol = solve_ivp(rhs, (0.0, t_stop), y0, method="LSODA", rtol=rtol, atol=1e-9,
                        events=[saturated], max_step=max_step)
        assert sol.success, sol.message
        t_end = float(sol.t_events[0][0]) if len(sol.t_events[0]) else float(sol.t[-1])
        reps = int(math.floor(t_end / period + 1e-9))
        phi = sol.y[0]
        return min(reps, max_reps), t_end, (float(phi.min()), float(phi.max()))
    finally:
        trunk.close()


def closed_loop_nrm(me_path, subject, reps, lo, hi, unzipdir, tolerance=0.02):
    """The heaviest stack mass [kg] in [lo, hi] whose closed-loop set
    reaches ``reps`` repetitions, by bisection to ``tolerance`` [kg]."""
    n = [0]

    def reaches(mass):
        n[0] += 1
        r, _, _ = closed_loop_set(me_path, subject, mass, reps, unzipdir / f"r{n[0]}")
        return r >= reps

    assert reaches(lo) and not reaches(hi)
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        if reaches(mid):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)

