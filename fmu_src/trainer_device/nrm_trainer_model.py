"""The TrainerDevice model: variables, validation and outputs.

A weight-stack back-extension trainer (see :mod:`nrm_trainer_physics`):
a stack of mass ``m_stack`` on a cable over a cam with the load arm
r(phi) = r0 (1 + cam_slope phi + cam_curvature phi^2). The device is
memoryless in the trunk's motion: every output is an algebraic function of
the inputs ``phi``, ``omega`` and ``alpha`` at the same instant, recomputed
whenever an input is set, at initialization and in fmi2DoStep, and each
output declares the inputs it uses as its direct dependencies.

Cable force and load moment (phi >= phi_rest, cable taut)::

    v        = r omega                                  stack speed
    F_cable  = m_stack g + F_coulomb tanh(v / v_eps) + c_visc v
               [+ m_stack (r alpha + r' omega^2)   if stack_inertia]
    M_load   = r F_cable + Theta_lever alpha

A cable cannot push: where the expression for F_cable is negative (the
stack would have to fall faster than free fall) F_cable = 0 and the stack's
share of M_load is 0. Below ``phi_rest`` the stack rests on its bottom stop
and the cable is slack: F_cable = 0, v_stack = 0, x_stack = 0 and only the
lever's inertia acts, M_load = Theta_lever alpha.
"""

import math

from nrm_limits import default as _default, fmu_range as _range
from nrm_fmi_common import ModelBase, ModelError, Var, fmt_bound as _fmt
from nrm_trainer_physics import (
    cable_length, cam_arm, cam_arm_minimum, friction_force, stack_acceleration,
)

#: phi_rest at this value (the lower bound of its range): the stack never rests.
NEVER = -math.pi
_H_S = _default("h_S")

P, I, O = "parameter", "input", "output"
_ALL = ("phi", "omega", "alpha")
VARIABLES = [
    Var("m_stack", P, "Real", _default("m_stack"), "kg", "Selected mass of the weight stack",
        **_range("m_stack")),
    Var("r0", P, "Real", _default("r0"), "m",
        "Load arm of the cam at phi = 0 (default 0.22 h_S = 0.1496 m, "
        "Table 2's r_load for h_S = 0.68 m)", **_range("r0")),
    Var("cam_slope", P, "Real", _default("cam_slope"), "1/rad",
        "Relative slope of the cam: r(phi) = r0 (1 + cam_slope phi + "
        "cam_curvature phi^2); 0 with cam_curvature = 0: a constant arm",
        **_range("cam_slope")),
    Var("cam_curvature", P, "Real", _default("cam_curvature"), "1/rad2",
        "Relative curvature of the cam, see cam_slope", **_range("cam_curvature")),
    Var("phi_min", P, "Real", _default("phi_min"), "rad",
        "Lower end of the device's range of motion (flexion end stop); the "
        "input phi must stay in [phi_min, phi_max], the arm must be positive "
        "there", **_range("phi_min")),
    Var("phi_max", P, "Real", _default("phi_max"), "rad",
        "Upper end of the device's range of motion (extension end stop)",
        **_range("phi_max")),
    Var("phi_rest", P, "Real", NEVER, "rad",
        "Angle below which the stack rests on its bottom stop and the cable "
        "is slack (no moment from the stack); -pi (default): never",
        lo=-math.pi, hi=math.pi),
    Var("g", P, "Real", _default("g"), "m/s2", "Gravitational acceleration",
        **_range("g")),
    Var("F_coulomb", P, "Real", _default("F_coulomb"), "N",
        "Coulomb friction force of the stack guide, smoothed: "
        "F_coulomb tanh(v_stack / v_eps), opposing the stack's motion",
        **_range("F_coulomb")),
    Var("v_eps", P, "Real", 0.01, "m/s",
        "Stack speed over which the Coulomb friction is smoothed (tanh)",
        lo=1e-6, hi=10.0),
    Var("c_visc", P, "Real", _default("c_visc"), "N.s/m",
        "Viscous friction coefficient of the stack guide: c_visc v_stack",
        **_range("c_visc")),
    Var("stack_inertia", P, "Boolean", False, "1",
        "true: the cable force includes the stack's inertial force "
        "m_stack (r alpha + r' omega^2), r' = dr/dphi; false: the paper's "
        "load, a weight only [1]"),
    Var("Theta_lever", P, "Real", _default("Theta_lever"), "kg.m2",
        "Inertia of the lever and pad about the joint; adds "
        "Theta_lever alpha to M_load", **_range("Theta_lever")),
    Var("phi", I, "Real", 0.0, "rad",
        "Trunk extension angle (LumbarExtensor.phi); within [phi_min, phi_max]",
        lo=-math.pi, hi=math.pi),
    Var("omega", I, "Real", 0.0, "rad/s",
        "Trunk angular velocity (LumbarExtensor.omega)", **_range("omega0")),
    Var("alpha", I, "Real", 0.0, "rad/s2",
        "Trunk angular acceleration (LumbarExtensor.alpha); used by "
        "stack_inertia and Theta_lever only", lo=-1e6, hi=1e6),
    Var("M_load", O, "Real", 0.0, "N.m",
        "Moment of the device on the trunk, r_arm F_cable + Theta_lever alpha; "
        "positive flexes it (connect to LumbarExtensor.M_ext)",
        dependencies=_ALL),
    Var("F_cable", O, "Real", 0.0, "N",
        "Cable force on the cam (>= 0; 0 while the cable is slack)",
        dependencies=_ALL),
    Var("x_stack", O, "Real", 0.0, "m",
        "Height of the stack above its lowest position, integral of r dphi "
        "from max(phi_rest, phi_min); 0 while it rests", dependencies=("phi",)),
    Var("v_stack", O, "Real", 0.0, "m/s",
        "Speed of the stack r_arm omega, positive rising; 0 while it rests",
        dependencies=("phi", "omega")),
    Var("r_arm", O, "Real", 0.0, "m",
        "Load arm of the cam r(phi) (geometry; also while the cable is slack)",
        dependencies=("phi",)),
    Var("Theta_reflected", O, "Real", 0.0, "kg.m2",
        "Inertia of the device reflected to the joint, m_stack r_arm^2 + "
        "Theta_lever (Theta_lever while the stack rests)",
        dependencies=("phi",)),
    Var("valid", O, "Boolean", True, "1",
        "false from any rejected call until fmi2Reset; the Real outputs are "
        "then NaN [1]"),
]


def datum(v):
    """Angle [rad] where x_stack = 0: the stack's lowest position in the
    device's range, max(phi_rest, phi_min)."""
    return max(v["phi_rest"], v["phi_min"])


def device_outputs(v, phi, omega, alpha):
    """All Real outputs as a dict, from the parameters ``v`` and the inputs."""
    r, dr = cam_arm(phi, v["r0"], v["cam_slope"], v["cam_curvature"])
    m = v["m_stack"]
    lever = v["Theta_lever"] * alpha
    out = {"r_arm": r}
    if phi < v["phi_rest"]:          # resting on the bottom stop, cable slack
        out.update(M_load=0.0 + lever, F_cable=0.0, x_stack=0.0, v_stack=0.0,
                   Theta_reflected=v["Theta_lever"])
        return out
    speed = r * omega
    extra = friction_force(speed, v["F_coulomb"], v["v_eps"], v["c_visc"])
    if v["stack_inertia"]:
        extra += m * stack_acceleration(r, dr, omega, alpha)
    force = m * v["g"] + extra
    if force >= 0.0:
        # r m g first, as the paper's (and LumbarExtensor's) load moment:
        # without friction and inertia M_load is r0 m_stack g bit for bit.
        moment = r * m * v["g"] + r * extra
    else:                            # a cable cannot push
        force = moment = 0.0
    x = cable_length(phi, datum(v), v["r0"], v["cam_slope"], v["cam_curvature"])
    out.update(M_load=moment + lever, F_cable=force, x_stack=x, v_stack=speed,
               Theta_reflected=m * r * r + v["Theta_lever"])
    return out


class TrainerDeviceModel(ModelBase):
    """Values, validation and outputs of the FMU (no state of its own
    besides the time and the validity; values, validity, the clock and the
    FMU state come from :class:`nrm_fmi_common.ModelBase`)."""

    VARIABLES = VARIABLES

    def _after_reset(self):
        self.s = {"t": 0.0, "t_start": 0.0}
        self._refresh()

    def _check_value(self, var, value):
        if self.initialized and var.name == "phi":
            self._check_phi(value)

    def _after_set(self, var):
        if self.initialized:
            self._publish()
        else:
            self._refresh()

    def _check_phi(self, phi):
        v = self.v
        if not v["phi_min"] <= phi <= v["phi_max"]:
            raise ModelError(
                f"phi = {phi!r} rad is outside the device's range of motion; "
                f"allowed: [phi_min, phi_max] = [{_fmt(v['phi_min'])}, "
                f"{_fmt(v['phi_max'])}] rad")

    def _check_all(self):
        super()._check_all()
        v = self.v
        if not v["phi_min"] < v["phi_max"]:
            raise ModelError(f"phi_min = {v['phi_min']!r} rad must be below "
                             f"phi_max = {v['phi_max']!r} rad")
        r_min = cam_arm_minimum(v["r0"], v["cam_slope"], v["cam_curvature"],
                                v["phi_min"], v["phi_max"])
        if not r_min > 0.0:
            raise ModelError(
                f"the cam's load arm r(phi) = r0 (1 + cam_slope phi + "
                f"cam_curvature phi^2) falls to {r_min!r} m in [phi_min, "
                f"phi_max] = [{_fmt(v['phi_min'])}, {_fmt(v['phi_max'])}] rad "
                f"(cam_slope = {v['cam_slope']!r} 1/rad, cam_curvature = "
                f"{v['cam_curvature']!r} 1/rad2); it must stay positive")
        if not v["phi_rest"] < v["phi_max"]:
            raise ModelError(f"phi_rest = {v['phi_rest']!r} rad must be below "
                             f"phi_max = {v['phi_max']!r} rad (else the stack "
                             "never leaves its rest)")
        self._check_phi(v["phi"])

    def _refresh(self):
        """Before initialization: outputs for the values set so far, if
        they are consistent (initialization reports what is not)."""
        try:
            self._check_all()
        except ModelError:
            return
        self._publish()

    # --- initialization and stepping -------------------------------------

    def _initialize(self):
        pass

    def _advance(self, tl, h):
        pass                              # memoryless: outputs follow the inputs

    def _publish(self):
        v = self.v
        v.update(device_outputs(v, v["phi"], v["omega"], v["alpha"]))
        v["valid"] = self.failed is None
