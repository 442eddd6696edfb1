#!/usr/bin/env python3
"""Couple LumbarExtensor.fmu with a weight-stack trainer and a motion controller.

A co-simulation master written with fmpy's low-level FMI 2.0 calls only
(``fmpy.fmi2.FMU2Slave``); it needs ``pip install fmpy`` and the FMU, not the
``nrm`` package. Three parts meet at fixed communication points
t_k = k * step:

    controller --a--> LumbarExtensor FMU (mode 1) --phi, omega, alpha--> trainer
        ^                     ^                                            |
        +---- phi, omega -----+------------------- M_ext <-----------------+

* The **FMU** (mode 1, dynamic) integrates the trunk, eqs. (9)-(10):
  Theta_total domega/dt = M_m - M_load - M_ext, with the muscle moment
  M_m = M_max a fit f_fl f_fv and the fatigue of eq. (6). Its own load
  ``m`` is left at 0: the trainer delivers the load through ``M_ext``.
* The **trainer** (class ``WeightStackTrainer``) is a weight stack of mass
  m_stack [kg] lifted by a cable over a cam. The cam's moment arm is
  r(phi) = r0 (1 + k_cam phi) [m]; the stack rises with the speed
  v = r(phi) omega [m/s] when the trunk extends. The cable force is
  F = m_stack g + F_c tanh(v / v_eps) + c v (+ inertia, see below) [N] and
  the moment it puts on the trunk, M_ext = r(phi) F [N.m], flexes it
  (positive M_ext, the FMU's sign convention).
* The **controller** (class ``MotionController``) stands in for the
  patient's motor control: it makes the trunk follow the exercise motion
  phi_ref = A0 + A1 sin(Omega t) with a PD law on the FMU's outputs phi and
  omega plus a feed-forward activation from the required moment along
  phi_ref, clipped to the physiological range [0, 1].

The stack's inertia, reflected to the joint, is m_stack r(phi)^2 [kg.m2]
(the stack moves dx = r dphi). ``--inertia`` chooses how the FMU gets it:

* ``theta`` (default): the constant part m_stack r0^2 goes into the FMU's
  parameter ``Theta_device`` (added to the trunk's Theta; ``Theta_total``
  reports the sum). The FMU integrates it with the trunk inside its own
  RK4 sub-steps: no delay, no coupling error. A cam makes the reflected
  inertia depend on phi, which a fixed parameter cannot follow, so the
  remainder m_stack (r^2 - r0^2) alpha + m_stack r r' omega^2 (r' = dr/dphi;
  the second term comes from the stack's acceleration r' omega^2 on a
  changing arm) goes into M_ext from the FMU's output ``alpha`` at the
  communication point. Nothing is counted twice: the FMU has m_stack r0^2,
  M_ext only what differs from it (nothing without a cam).
* ``mext``: the whole inertial moment m_stack (r^2 alpha + r r' omega^2)
  goes into M_ext, from ``alpha`` at the communication point, i.e. one
  step late. This is how a trainer FMU with its own mass (Modelica,
  Simulink) couples. Such an explicit inertia coupling needs the reflected
  inertia below the trunk's (m_stack r^2 < Theta_total; here 1.05 against
  7.2 kg.m2) and it costs stability margin: the loop below is stable up to
  coupling steps of about 120 ms instead of 167 ms.
* ``off``: no stack inertia, as the paper (Table 2's Theta is the body's;
  the load is a moment only).

Prefer ``theta`` whenever the device's inertia is (nearly) constant; use
M_ext for what a parameter cannot express. Never give the same inertia
both ways.

``--ideal`` is the paper's constant load: no friction, constant arm r0 =
the FMU's ``r_load_eff`` (0.22 h_S), inertia off. Then M_ext =
r_load_eff m_stack g, the FMU's own load moment, and ``--load-via m`` runs
the same loop with the load in the FMU's input ``m`` (and M_ext = 0).
With 39 kg the loop follows the paper's inverse solution (mode 3): its
activation first reaches 1 at t = 42.98 s, after 10 repetitions, where
mode 3 reports exhaustion. The FMU's mode 1 counts a failure only when
full activation no longer lifts the trunk (``exhausted``, ``t_exhausted``
= start of that effort, -1 if none): at 39 kg the shortfall is under 1 %,
the trunk lags phi_ref by a few mrad and keeps going (14 repetitions in
60 s, no failure); 47 kg fails at 14.3 s after 3 repetitions.

Coupling step: the inputs are held over each step (zero-order hold), so
the results converge to first order in the step. The FMU itself does not
limit it (mode 1 sub-steps internally); the sampled PD controller does: it
is stable for wn h < 1 (wn = 6 rad/s: h < 167 ms). Steps up to 50 ms give
the 1 ms result within 0.02 rad and 2e-4 in fitness (tests/
test_coupling_example.py, test_coupling_step_study).

Without the controller (``--open-loop A``, a constant activation) the
trunk drifts to an end stop within seconds: the model has no stiffness in
phi, so it needs closed-loop control.

Error handling, as every master should do it: fmpy raises
``FMICallException`` when a call returns fmi2Discard, fmi2Error or
fmi2Fatal; the FMU logs a message naming the variable and its allowed
range first (printed here) and the master stops. The FMU's Boolean output
``valid`` turns false after any rejected call (its Real outputs are then
NaN); it is checked after every step too, which also catches binaries that
return fmi2OK for a rejected set call.

Examples (SI units: kg, m, s, rad, N, N.m)::

    python examples/couple_trainer_fmpy.py --ideal --load 39
    python examples/couple_trainer_fmpy.py --load 45 --friction 15 --viscous 5 \
        --cam-slope 0.3 --step 0.02 -o run.csv
    python examples/couple_trainer_fmpy.py --ideal --load-via m --load 39 \
        --open-loop 0.53 --param omega0=0 --stop-time 6
"""

import argparse
import csv
import ctypes
import json
import math
import shutil
import sys

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, calloc, free)
from fmpy.logging import addLoggerProxy

# --- the trainer ---------------------------------------------------------------

class WeightStackTrainer:
    """Weight stack on a cam: the moment it puts on the trunk.

    Parameters (SI units)
    ---------------------
    m_stack : stack mass [kg]
    r0 : cam moment arm at phi = 0 [m]
    k_cam : relative slope of the arm, r(phi) = r0 (1 + k_cam phi) [1/rad]
    F_c : Coulomb friction force of the stack guide [N]
    v_eps : speed [m/s] over which the friction is smoothed, tanh(v / v_eps)
    c : viscous friction coefficient [N.s/m]
    inertia : "theta", "mext" or "off" (see the module docstring)
    g : gravitational acceleration [m/s2]; use the FMU's parameter g, so
        that the stack weighs what the FMU's own load would
    """

    def __init__(self, m_stack, r0, k_cam=0.0, F_c=0.0, v_eps=0.01, c=0.0,
                 inertia="theta", g=9.81):
        self.m, self.r0, self.k = m_stack, r0, k_cam
        self.F_c, self.v_eps, self.c = F_c, v_eps, c
        self.inertia, self.g = inertia, g

    def arm(self, phi):
        """Moment arm r(phi) [m] and its slope dr/dphi [m/rad]."""
        return self.r0 * (1.0 + self.k * phi), self.r0 * self.k

    def theta_device(self):
        """Inertia [kg.m2] to give the FMU as Theta_device."""
        return self.m * self.r0 ** 2 if self.inertia == "theta" else 0.0

    def moment(self, phi, omega, alpha):
        """M_ext [N.m] (positive flexes the trunk) at the trunk's angle phi
        [rad], angular velocity omega [rad/s] and angular acceleration alpha
        [rad/s2]."""
        r, dr = self.arm(phi)
        if r <= 0.0:
            raise SystemExit(f"error: the cam's moment arm r = {r:.4g} m at phi = "
                             f"{phi:.4g} rad is not positive; lower |--cam-slope|")
        v = r * omega                                   # stack speed [m/s], + rising
        friction = self.F_c * math.tanh(v / self.v_eps) + self.c * v    # opposes v [N]
        force = self.m * self.g + friction              # cable force [N]
        moment = r * force
        if self.inertia == "mext":                      # m (r^2 alpha + r r' omega^2)
            moment += self.m * (r * r * alpha + r * dr * omega * omega)
        elif self.inertia == "theta":                   # FMU has m r0^2; add what differs
            moment += self.m * ((r * r - self.r0 ** 2) * alpha + r * dr * omega * omega)
        # A cable cannot push: a stack falling faster than free fall would
        # slacken it (it never happens in this exercise).
        return max(moment, 0.0)


# --- the controller --------------------------------------------------------------

class MotionController:
    """PD + feed-forward activation that makes the trunk follow phi_ref.

    Feedback uses the FMU's outputs phi and omega only. The feed-forward
    is the activation eq. (16) asks for along the reference motion:
    (Theta alpha_ref + M_trainer(phi_ref, omega_ref, alpha_ref)) /
    (M_max f_fv fit_hat), where fit_hat is the controller's own estimate of
    the fitness: eq. (6) solved for the activations it has commanded (held
    over each step), with the subject's fatigue parameters (as an MVC fit
    gives them). ``load_moment`` is the trainer's moment along the reference
    (it includes whatever inertia the FMU does not have). The PD gains put
    the closed loop's poles at the natural frequency ``wn`` [rad/s] with
    damping ``zeta`` for the inertia ``theta_loop`` the muscle accelerates.
    Sampled with a zero-order hold of step h, this loop is stable for
    wn h < 1 (zeta = 1): the coupling step limit is the controller's, not
    the FMU's.
    """

    def __init__(self, A0, A1, Omega, theta, gain, load_moment, fit_min, T_fat, T_rec,
                 wn=6.0, zeta=1.0, theta_loop=None):
        self.A0, self.A1, self.Omega = A0, A1, Omega
        self.theta = theta                  # inertia inside the FMU, Theta_total [kg.m2]
        self.gain = gain                    # M_max f_fl f_fv [N.m] per unit a fit
        self.load_moment = load_moment      # M(phi, omega, alpha) of the trainer [N.m]
        self.fit_min, self.T_fat, self.T_rec = fit_min, T_fat, T_rec
        theta_loop = theta if theta_loop is None else theta_loop   # all the muscle moves
        self.kp = theta_loop * wn * wn           # [N.m/rad]
        self.kd = 2.0 * zeta * wn * theta_loop   # [N.m.s/rad]
        self.fit_hat = 1.0

    def reference(self, t):
        """phi_ref [rad], omega_ref [rad/s], alpha_ref [rad/s2] at t [s]."""
        s, c = math.sin(self.Omega * t), math.cos(self.Omega * t)
        return (self.A0 + self.A1 * s, self.A1 * self.Omega * c,
                -self.A1 * self.Omega ** 2 * s)

    def activation(self, t, phi, omega):
        """The activation [1] to hold from t [s] on, from phi [rad], omega [rad/s]."""
        phi_r, omega_r, alpha_r = self.reference(t)
        moment = (self.theta * alpha_r + self.load_moment(phi_r, omega_r, alpha_r)
                  + self.kp * (phi_r - phi) + self.kd * (omega_r - omega))
        return min(max(moment / (self.gain * self.fit_hat), 0.0), 1.0)

    def held(self, a, h):
        """Advance fit_hat over h [s] with the activation a held (eq. 6, exact)."""
        k = a / self.T_fat + (1.0 - a) / self.T_rec
        fit_inf = (a * self.fit_min / self.T_fat + (1.0 - a) / self.T_rec) / k
        self.fit_hat = fit_inf + (self.fit_hat - fit_inf) * math.exp(-k * h)


# --- the FMU -----------------------------------------------------------------------

class Fmu:
    """LumbarExtensor through fmpy's FMU2Slave: names instead of value references."""

    def __init__(self, path, instance_name="trunk"):
        self.md = read_model_description(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self._groups = {}              # names -> their value references by type (_by_type)
        self.unzip_dir = extract(path)
        self.messages = []
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=instance_name)

        def logger(env, instance, status, category, message):
            self.messages.append(message.decode(errors="replace") if message else "")

        # Keep a reference to the callbacks: they must outlive the instance.
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(self.callbacks))   # formats the FMU's messages
        try:
            self.slave.instantiate(callbacks=self.callbacks)
        except Exception:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
            raise

    def call(self, what, function, *args):
        """Run one FMI call; on fmi2Discard/Error/Fatal stop with the FMU's message
        (``what`` names the call: a string, or a function giving it, so that a
        call made every step builds its message only when it fails)."""
        first = len(self.messages)
        try:
            return function(*args)
        except FMICallException as e:
            logged = "; ".join(self.messages[first:]) or "no message"
            what = what() if callable(what) else what
            raise SystemExit(f"error: {what} failed with status {e.status}: {logged}")

    def set(self, **values):
        """Set parameters or inputs by name, one FMI call per type."""
        for vtype, items in self._by_type(tuple(values)).items():
            setter = {"Real": self.slave.setReal, "Integer": self.slave.setInteger,
                      "Boolean": self.slave.setBoolean}[vtype]
            self.call(lambda: "setting " + ", ".join(f"{n} = {values[n]!r}" for n, _ in items),
                      setter, [vr for _, vr in items], [values[n] for n, _ in items])

    def get(self, *names):
        """Values of the named variables, in order, one FMI call per type."""
        out = {}
        for vtype, items in self._by_type(names).items():
            getter = {"Real": self.slave.getReal, "Integer": self.slave.getInteger,
                      "Boolean": self.slave.getBoolean}[vtype]
            values = self.call(lambda: "getting " + ", ".join(n for n, _ in items), getter,
                               [vr for _, vr in items])
            for (name, _), value in zip(items, values):
                out[name] = bool(value) if vtype == "Boolean" else value
        return [out[name] for name in names]

    def _by_type(self, names):
        """{type: [(name, value reference)]} of ``names`` (a tuple), looked up
        once per tuple (the master asks for the same names every step)."""
        if names not in self._groups:
            self._groups[names] = self._group(names)
        return self._groups[names]

    def _group(self, names):
        groups = {}
        for name in names:
            var = self.vars.get(name)
            if var is None:
                raise SystemExit(f"error: the FMU has no variable {name!r}; is it an "
                                 "older LumbarExtensor build than this example?")
            groups.setdefault(var.type, []).append((name, var.valueReference))
        return groups

    def close(self):
        """Free the instance, unload the binary and delete the extraction folder."""
        try:
            self.slave.terminate()
        except Exception:
            pass                       # already in error: free it all the same
        self.slave.freeInstance()
        self.slave.freeLibrary()
        shutil.rmtree(self.unzip_dir, ignore_errors=True)


# --- the master ----------------------------------------------------------------------

#: CSV columns: outputs at the communication point "time" [s] and the inputs
#: a, m, M_ext held from there over the next step (SI units).
COLUMNS = ["time", "phi_ref", "phi", "omega", "alpha", "a", "M_ext", "m", "fit", "M_m",
           "M_stop", "reps", "exhausted"]


def run(args):
    """Run the co-simulation; returns (summary dict, rows)."""
    h = args.step
    n_steps = round(args.stop_time / h)
    if n_steps < 1 or abs(n_steps * h - args.stop_time) > 1e-9 * max(1.0, args.stop_time):
        raise SystemExit(f"error: --stop-time {args.stop_time} s must be a positive "
                         f"multiple of --step {h} s")
    fmu = Fmu(args.fmu)
    try:
        return _run(args, fmu, h, n_steps)
    finally:
        fmu.close()              # also on errors: no instance or folder left behind


def _run(args, fmu, h, n_steps):
    fmu.call("fmi2SetupExperiment", fmu.slave.setupExperiment, None, 0.0)
    fmu.call("fmi2EnterInitializationMode", fmu.slave.enterInitializationMode)

    # Parameters: mode 1, the subject (Theta and r_load from h_S, m_P by
    # Table 2), the trunk starting on the reference motion (phi0 = A0,
    # omega0 = A1 Omega) unless --param says otherwise.
    params = dict(mode=1, h_S=args.h_s, m_P=args.m_p)
    for item in args.param:
        name, _, value = item.partition("=")
        var = fmu.vars.get(name)
        if var is None or var.causality != "parameter":
            raise SystemExit(f"error: --param {item}: the FMU has no parameter {name!r}")
        if name in ("mode", "Theta_device"):
            raise SystemExit(f"error: --param {item}: {name} belongs to this script "
                             "(mode 1; Theta_device from --inertia)")
        params[name] = {"Real": float, "Integer": int,
                        "Boolean": lambda x: x.lower() in ("1", "true")}[var.type](value)
    fmu.set(**params)
    A0, A1, Omega = fmu.get("A0", "A1", "Omega")
    start = {k: v for k, v in dict(phi0=A0, omega0=A1 * Omega).items() if k not in params}
    fmu.set(**start)
    phi0, omega0 = fmu.get("phi0", "omega0")

    # The trainer; r0 defaults to the FMU's own load arm r_load_eff, and the
    # stack weighs m_stack g with the FMU's g.
    r_load_eff, g = fmu.get("r_load_eff", "g")
    r0 = args.r0 if args.r0 is not None else r_load_eff
    trainer = WeightStackTrainer(args.load, r0, k_cam=args.cam_slope, F_c=args.friction,
                                 v_eps=args.v_eps, c=args.viscous, inertia=args.inertia, g=g)
    fmu.set(Theta_device=trainer.theta_device())

    theta_total, M_max, fl_bar, fv_bar, fit_min, T_fat, T_rec = fmu.get(
        "Theta_total", "M_max", "fl_bar", "fv_bar", "fit_min", "T_fat", "T_rec_eff")
    # The feed-forward needs the inertia inside the FMU (Theta_total); the
    # trainer's moment along the reference adds the stack's (all of it with
    # "mext", what differs from Theta_device with "theta"). The PD gains are
    # scaled with the whole inertia the muscle accelerates.
    theta_loop = theta_total + (args.load * r0 ** 2 if args.inertia == "mext" else 0.0)
    controller = MotionController(A0, A1, Omega, theta_total, M_max * fl_bar * fv_bar,
                                  trainer.moment, fit_min, T_fat, T_rec,
                                  wn=args.wn, zeta=args.zeta, theta_loop=theta_loop)

    def inputs(t, phi, omega, alpha):
        """The FMU's inputs a, m, M_ext to hold over the step from t."""
        if args.open_loop is not None:       # no controller: a constant activation
            a = args.open_loop
        else:
            a = controller.activation(t, phi, omega)
        if args.load_via == "m":             # the FMU's own load (only for --ideal)
            return a, args.load, 0.0
        return a, 0.0, trainer.moment(phi, omega, alpha)

    # The inputs at the start time belong to the initialization: the FMU
    # takes them as its initial values (a_peak starts at a, for example).
    a, m, M_ext = inputs(0.0, phi0, omega0, 0.0)
    fmu.set(a=a, m=m, M_ext=M_ext)
    fmu.call("fmi2ExitInitializationMode", fmu.slave.exitInitializationMode)

    names = ["phi", "omega", "alpha", "fit", "M_m", "M_stop", "reps", "exhausted", "valid"]
    rows = []

    def record(t):
        y = dict(zip(names, fmu.get(*names)))
        if not y["valid"]:
            raise SystemExit(f"error: the FMU reports valid = false at t = {t!r} s: "
                             + ("; ".join(fmu.messages) or "no message"))
        rows.append(dict(time=t, phi_ref=controller.reference(t)[0], a=a, M_ext=M_ext, m=m,
                         **{k: y[k] for k in COLUMNS if k in y}))
        return y

    y = record(0.0)
    t_saturated = -1.0
    for k in range(n_steps):
        t = k * h                                   # no drift of the master's clock
        a, m, M_ext = inputs(t, y["phi"], y["omega"], y["alpha"])
        if a >= 1.0 and t_saturated < 0.0:
            t_saturated = t
        fmu.set(a=a, m=m, M_ext=M_ext)
        rows[-1].update(a=a, m=m, M_ext=M_ext)      # the inputs held from t on
        fmu.call(f"fmi2DoStep at t = {t!r} s", fmu.slave.doStep, t, h)
        controller.held(a, h)
        y = record((k + 1) * h)
    reps, exhausted, t_exhausted, fit, Theta_total = fmu.get(
        "reps", "exhausted", "t_exhausted", "fit", "Theta_total")
    summary = dict(reps=reps, exhausted=exhausted, t_exhausted=t_exhausted, fit=fit,
                   t_saturated=t_saturated, phi_end=rows[-1]["phi"],
                   Theta_total=Theta_total, r0=r0, Theta_device=trainer.theta_device(),
                   step=h, stop_time=args.stop_time, load=args.load,
                   load_via=args.load_via, inertia=args.inertia)
    return summary, rows


def parse_args(argv=None):
    p = argparse.ArgumentParser(
        description="Couple LumbarExtensor.fmu (mode 1) with a weight-stack trainer on a "
                    "cam and a PD + feed-forward motion controller, through plain fmpy "
                    "FMI 2.0 calls with a fixed coupling step. SI units.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--fmu", default="dist/LumbarExtensor.fmu", help="path of the FMU")
    p.add_argument("--step", type=float, default=0.005, help="coupling step [s]")
    p.add_argument("--stop-time", type=float, default=60.0, help="stop time [s]")
    p.add_argument("--load", type=float, default=39.0, help="weight-stack mass m_stack [kg]")
    p.add_argument("--friction", type=float, default=0.0,
                   help="Coulomb friction force F_c of the stack [N]")
    p.add_argument("--v-eps", type=float, default=0.01,
                   help="smoothing speed v_eps of the Coulomb friction, tanh(v/v_eps) [m/s]")
    p.add_argument("--viscous", type=float, default=0.0,
                   help="viscous friction coefficient c of the stack [N.s/m]")
    p.add_argument("--cam-slope", type=float, default=0.0,
                   help="cam slope k_cam: moment arm r(phi) = r0 (1 + k_cam phi) [1/rad]")
    p.add_argument("--r0", type=float, default=None,
                   help="moment arm r0 of the cam at phi = 0 [m]; default: the FMU's "
                        "r_load_eff (0.22 h_S)")
    p.add_argument("--inertia", choices=("theta", "mext", "off"), default="theta",
                   help="stack inertia m_stack r^2 [kg.m2]: in the FMU's Theta_device "
                        "(theta), as a moment through M_ext from the FMU's alpha (mext), "
                        "or not at all (off, as the paper)")
    p.add_argument("--ideal", action="store_true",
                   help="the paper's constant load: no friction, constant arm r0 = "
                        "r_load_eff, inertia off")
    p.add_argument("--load-via", choices=("mext", "m"), default="mext",
                   help="deliver the load through the trainer and M_ext [N.m] (mext), or "
                        "through the FMU's own input m [kg] (m; only with --ideal)")
    p.add_argument("--h-s", type=float, default=0.68, help="sitting shoulder height h_S [m]")
    p.add_argument("--m-p", type=float, default=60.0, help="body mass m_P [kg]")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="any other FMU parameter in SI units, e.g. T_fat=6.99 (repeatable)")
    p.add_argument("--open-loop", type=float, metavar="A", default=None,
                   help="no controller: hold the activation A [1] constant (shows that "
                        "the trunk drifts to an end stop without feedback)")
    p.add_argument("--wn", type=float, default=6.0,
                   help="controller: closed-loop natural frequency [rad/s]")
    p.add_argument("--zeta", type=float, default=1.0, help="controller: damping ratio [1]")
    p.add_argument("-o", "--output", help="write the trajectory to this CSV file")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    args = p.parse_args(argv)
    if args.ideal:
        args.friction = args.viscous = args.cam_slope = 0.0
        args.r0, args.inertia = None, "off"
    if args.load_via == "m" and not args.ideal:
        p.error("--load-via m needs --ideal (the FMU's own load is the ideal trainer)")
    if args.step <= 0.0:
        p.error("--step must be positive")
    return args


def main(argv=None):
    args = parse_args(argv)
    summary, rows = run(args)
    if args.output:
        with open(args.output, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(COLUMNS)
            for row in rows:
                writer.writerow([int(row[k]) if k in ("reps", "exhausted") else row[k]
                                 for k in COLUMNS])
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"repetitions (FMU's reps): {summary['reps']}")
        if summary["exhausted"]:
            print(f"failed (FMU's exhausted): yes; the failed effort began at "
                  f"t_exhausted = {summary['t_exhausted']:.3f} s")
        else:
            print(f"failed (FMU's exhausted): no (t_exhausted = {summary['t_exhausted']:g})")
        print(f"final fitness: {summary['fit']:.6f}")
        if summary["t_saturated"] >= 0.0:
            print(f"activation first reached 1 at t = {summary['t_saturated']:.3f} s "
                  "(the paper's exhaustion: the motion needs more than the muscle has)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
