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


class MeInstance:
    """A Model Exchange FMU (FMI 2.0) in continuous-time mode as a
    right-hand side: inputs by name, states in the FMU's order."""

    def __init__(self, path, params, unzipdir, inputs):
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        types = {v.name: v.type for v in md.modelVariables}
        unzip = extract(str(path), unzipdir=str(unzipdir))
        self.fmu = FMU2Model(guid=md.guid, unzipDirectory=unzip,
                             modelIdentifier=md.modelExchange.modelIdentifier,
                             instanceName=md.modelName)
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
        self.n = len(md.derivatives)
        self.nz = md.numberOfEventIndicators
        self._x = (ctypes.c_double * self.n)()
        self._dx = (ctypes.c_double * self.n)()
        self._z = (ctypes.c_double * max(1, self.nz))()
        self._in = [self.vr[name] for name in inputs]
        self.fmu.getContinuousStates(self._x, self.n)
        self.x0 = list(self._x)

    def _set(self, t, x, inputs):
        self.fmu.setTime(t)
        if inputs:
            self.fmu.setReal(self._in, list(inputs))
        self._x[:] = list(x)
        self.fmu.setContinuousStates(self._x, self.n)

    def derivatives(self, t, x, inputs):
        self._set(t, x, inputs)
        self.fmu.getDerivatives(self._dx, self.n)
        return list(self._dx)

    def outputs(self, t, x, inputs, names):
        self._set(t, x, inputs)
        return self.fmu.getReal([self.vr[n] for n in names])

    def indicators(self, t, x, inputs):
        self._set(t, x, inputs)
        self.fmu.getEventIndicators(self._z, self.nz)
        return list(self._z)[:self.nz]

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def closed_loop_set(me_path, subject, load_kg, max_reps, unzipdir, omega_n=6.0, zeta=1.0,
                    rtol=1e-8, max_step=0.05, controller_me=None):
    """One set of the closed loop at stack mass ``load_kg`` [kg]: returns
    ``(reps, t_end [s], phi range [rad])``. ``controller_me``: the
    ActivationController's Model Exchange FMU to take the law, fit_est and
    the end of the set from (default: the law written out here)."""
    p = subject.fmu_parameters()
    r0 = p["r_load"]
    phi_min, phi_max = -0.7, 0.7
    trunk_params = dict(p, mode=1, phi0=p["A0"], omega0=p["A1"] * p["Omega"],
                        phi_min=phi_min, phi_max=phi_max, m=0.0)
    trunk = MeInstance(me_path, trunk_params, unzipdir / "trunk", ("a", "M_ext"))
    ctl = None
    try:
        theta = trunk.fmu.getReal([trunk.vr["Theta_total"]])[0]
        if controller_me is not None:
            ctl_params = {k: p[k] for k in ("A0", "A1", "Omega", "M_max", "fit_min", "T_fat",
                                            "T_rec", "fl_bar", "fv_bar")}
            ctl_params.update(Theta=theta, omega_n=omega_n, zeta=zeta)
            ctl = MeInstance(controller_me, ctl_params, unzipdir / "controller",
                             ("phi", "omega", "M_resist"))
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
            if ctl is None:
                a_ff, a_fb, M_ext = control(t, y)
                a = min(1.0, max(0.0, a_ff + a_fb))
                fit_est = y[6]
                dfit_est = ((fit_min - fit_est) * a / T_fat
                            + (1.0 - fit_est) * (1.0 - a) / T_rec)
            else:
                M_ext = r0 * tension(y[0], y[1], y[4], y[5])
                u = (y[0], y[1], M_ext)
                a = ctl.outputs(t, y[6:7], u, ["a"])[0]
                dfit_est = ctl.derivatives(t, y[6:7], u)[0]
            dx = trunk.derivatives(t, y[:4], (a, M_ext))
            T = M_ext / r0
            acc_s = (T - m * g) / m if m > 0.0 else 0.0
            return dx + [y[5], acc_s, dfit_est]

        def saturated(t, y):
            if ctl is not None:      # the FMU's own indicators: saturation, command
                M_ext = r0 * tension(y[0], y[1], y[4], y[5])
                z = ctl.indicators(t, y[6:7], (y[0], y[1], M_ext))
                return min(z[0], z[1])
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
        if ctl is not None:
            ctl.close()


def closed_loop_nrm(me_path, subject, reps, lo, hi, unzipdir, tolerance=0.02,
                    controller_me=None):
    """The heaviest stack mass [kg] in [lo, hi] whose closed-loop set
    reaches ``reps`` repetitions, by bisection to ``tolerance`` [kg]."""
    n = [0]

    def reaches(mass):
        n[0] += 1
        r, _, _ = closed_loop_set(me_path, subject, mass, reps, unzipdir / f"r{n[0]}",
                                  controller_me=controller_me)
        return r >= reps

    assert reaches(lo), f"the set does not reach {reps} repetitions at {lo} kg"
    assert not reaches(hi), f"the set reaches {reps} repetitions at {hi} kg"
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        if reaches(mid):
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)

