"""The LumbarExtensor model: variables, validation and time stepping.

Everything the FMU does lives here and in :mod:`nrm_lumbar_physics`, in
plain Python (standard library only). The pythonfmu slave class is a thin
adapter around :class:`LumbarExtensorModel`.

Modes (Integer parameter ``mode``)
----------------------------------
1. dynamic: inputs ``a`` and ``m`` (and ``M_ext``); integrates ``phi``,
   ``omega``, ``fit`` and ``M_meas`` with fixed-step RK4 sub-steps; the
   device's end stops ``phi_min`` / ``phi_max`` bound the motion.
2. isometric MVC: the trunk is locked at ``phi0``; input ``a``; output
   ``M_meas``, the measured moment through the sensor lag (eq. 12). Solved
   exactly for piecewise-constant ``a``.
3. inverse: for the load and the reference motion
   ``phi_ref = A0 + A1 sin(Omega t)`` computes the required activation
   (eqs. 16-18), its running peak, exhaustion and completed repetitions.
   Integrated on the FMU's own time grid, so results do not depend on the
   communication step.
"""

import math

from nrm_lumbar_physics import (
    TWO_PI, force_length, force_length_slope, force_velocity,
    force_velocity_slope, fitness_rate, hermite, inverse_fitness_rate,
    isometric_step, load_moment, muscle_moment, reference_motion,
    required_f_fat, sensor_rate, sinusoid_lag, trunk_acceleration,
)

DYNAMIC, ISOMETRIC, INVERSE = 1, 2, 3
#: Mode 3 integrates eq. (17) with RK4 on this many grid steps per repetition
#: (peak error about 2e-9 relative for Table 1's subjects).
GRID_PER_REPETITION = 16
MODES = {DYNAMIC: "dynamic", ISOMETRIC: "isometric MVC", INVERSE: "inverse"}

# Person 2 of the seed paper (Table 1) with h_S = 0.68 m, m_P = 60 kg and the
# constants of Table 2.
_H_S, _M_P = 0.68, 60.0
INF = math.inf


class Var:
    """One FMU variable: name, kind, type, default, unit, bounds, text.

    ``lo``/``hi`` are the physical bounds; ``open_lo``/``open_hi`` say
    whether the bound itself is excluded.
    """

    __slots__ = ("name", "kind", "type", "default", "unit", "lo", "hi",
                 "open_lo", "open_hi", "description")

    def __init__(self, name, kind, vtype, default, unit, description,
                 lo=-INF, hi=INF, open_lo=False, open_hi=False):
        self.name = name
        self.kind = kind          # "parameter", "input" or "output"
        self.type = vtype         # "Real", "Integer" or "Boolean"
        self.default = default
        self.unit = unit
        self.lo, self.hi = lo, hi
        self.open_lo, self.open_hi = open_lo, open_hi
        self.description = description

    def allowed(self):
        """Human-readable allowed range, e.g. ``(0, 1)`` or ``[0, inf)``."""
        if self.type == "Integer" and self.name == "mode":
            return "1 (dynamic), 2 (isometric MVC) or 3 (inverse)"
        left = "(" if self.open_lo or self.lo == -INF else "["
        right = ")" if self.open_hi or self.hi == INF else "]"
        return f"{left}{_fmt(self.lo)}, {_fmt(self.hi)}{right}"

    def check(self, value):
        """Return an error message if ``value`` is outside the bounds."""
        if self.type == "Boolean":
            return None
        if isinstance(value, float) and not math.isfinite(value):
            return (f"{self.name} = {value} is not a finite number; "
                    f"allowed: {self.allowed()} {self.unit}".rstrip())
        if self.name == "mode" and value not in MODES:
            return f"mode = {value} is unknown; allowed: {self.allowed()}"
        too_low = value < self.lo or (self.open_lo and value == self.lo)
        too_high = value > self.hi or (self.open_hi and value == self.hi)
        if too_low or too_high:
            unit = "" if self.unit == "1" else f" {self.unit}"
            return (f"{self.name} = {_fmt(value)}{unit} is out of range; "
                    f"allowed: {self.allowed()}{unit}")
        return None


def _fmt(x):
    if x == INF:
        return "inf"
    if x == -INF:
        return "-inf"
    return f"{x:.6g}"


P, I, O = "parameter", "input", "output"
VARIABLES = [
    Var("mode", P, "Integer", INVERSE, "1",
        "Operating mode: 1 dynamic (input a), 2 isometric MVC, "
        "3 inverse (required activation for the reference motion) [1]",
        lo=1, hi=3),
    Var("M_max", P, "Real", 119.82, "N.m",
        "Maximum isometric moment of the lumbar extensors, M_max = r_L F_max",
        lo=0.0, hi=5000.0, open_lo=True),
    Var("r_L", P, "Real", 0.065, "m",
        "Moment arm of the lumbar extensor muscles", lo=0.0, hi=1.0,
        open_lo=True),
    Var("fit_min", P, "Real", 0.58, "1",
        "Minimal fitness reached under sustained full activation, eq. (6)",
        lo=0.0, hi=1.0, open_lo=True, open_hi=True),
    Var("T_fat", P, "Real", 6.99, "s", "Fatigue time constant, eq. (6)",
        lo=0.0, open_lo=True),
    Var("T_rec", P, "Real", 69.9, "s",
        "Recovery time constant, eq. (6) (Table 2: 10 T_fat)",
        lo=0.0, open_lo=True),
    Var("T_s", P, "Real", 0.11, "s",
        "Time constant of the moment measurement system, eq. (12)",
        lo=0.0, open_lo=True),
    Var("Theta", P, "Real", 0.26 * _M_P * _H_S ** 2, "kg.m2",
        "Inertia of trunk and device about the joint (Table 2: 0.26 m_P h_S^2)",
        lo=0.0, open_lo=True),
    Var("r_load", P, "Real", 0.22 * _H_S, "m",
        "Effective moment arm of the load (Table 2: 0.22 h_S)",
        lo=0.0, hi=5.0, open_lo=True),
    Var("g", P, "Real", 9.81, "m/s2", "Gravitational acceleration",
        lo=0.0, hi=100.0, open_lo=True),
    Var("phi0", P, "Real", 0.0, "rad",
        "Initial extension angle; the locked angle in mode 2",
        lo=-math.pi, hi=math.pi),
    Var("omega0", P, "Real", 0.0, "rad/s",
        "Initial angular velocity in mode 1", lo=-100.0, hi=100.0),
    Var("phi_min", P, "Real", -0.7, "rad",
        "End stop of the device in flexion (mode 1 cannot go below)",
        lo=-math.pi, hi=math.pi),
    Var("phi_max", P, "Real", 0.7, "rad",
        "End stop of the device in extension (mode 1 cannot go above)",
        lo=-math.pi, hi=math.pi),
    Var("A0", P, "Real", 0.0, "rad",
        "Offset of the reference motion phi_ref = A0 + A1 sin(Omega t)",
        lo=-math.pi, hi=math.pi),
    Var("A1", P, "Real", 20.0 * math.pi / 180.0, "rad",
        "Amplitude of the reference motion (Table 2: 20 deg)",
        lo=0.0, hi=math.pi),
    Var("Omega", P, "Real", math.pi / 2.0, "rad/s",
        "Angular frequency of the reference motion (Table 2: pi/2, "
        "a 4 s repetition)", lo=0.0, hi=100.0, open_lo=True),
    Var("fl_curve", P, "Boolean", False, "1",
        "true: force-length factor from eq. (7); false: the constant fl_bar [1]"),
    Var("fl_bar", P, "Real", 1.0, "1",
        "Constant force-length factor used when fl_curve = false (Table 2)",
        lo=0.0, hi=1.0, open_lo=True),
    Var("fv_curve", P, "Boolean", False, "1",
        "true: force-velocity factor from eq. (8); false: the constant fv_bar "
        "while moving and 1 in the isometric mode [1]"),
    Var("fv_bar", P, "Real", 0.9, "1",
        "Constant force-velocity factor used when fv_curve = false (Table 2)",
        lo=0.0, hi=1.0, open_lo=True),
    Var("l0", P, "Real", 0.12, "m",
        "Muscle length at phi = 0 in eq. (7) (assumed)", lo=0.0, hi=2.0,
        open_lo=True),
    Var("l_opt", P, "Real", 0.12, "m",
        "Optimal muscle length in eq. (7) (assumed)", lo=0.0, hi=2.0,
        open_lo=True),
    Var("epsilon", P, "Real", 0.5, "1",
        "Shape factor of the force-length relation, eq. (7) (assumed)",
        lo=0.0, hi=10.0, open_lo=True),
    Var("fv_a0", P, "Real", 0.5, "1",
        "Coefficient a0 of eq. (8) (assumed; with a1..a3: f_fv(0) = 1)",
        lo=-10.0, hi=10.0),
    Var("fv_a1", P, "Real", 2.0 / math.pi, "1",
        "Coefficient a1 of eq. (8) (assumed)", lo=-10.0, hi=10.0),
    Var("fv_a2", P, "Real", -2.0, "1",
        "Coefficient a2 of eq. (8) (assumed; negative: extension shortens "
        "the extensors and lowers their force)", lo=-100.0, hi=100.0),
    Var("fv_a3", P, "Real", 1.0, "1",
        "Coefficient a3 of eq. (8) (assumed)", lo=-100.0, hi=100.0),
    Var("v_m", P, "Real", 0.6, "m/s",
        "Maximum contraction velocity in eq. (8) (assumed)", lo=0.0,
        hi=100.0, open_lo=True),
    Var("dt_max", P, "Real", 0.01, "s",
        "Largest internal RK4 step in mode 1 (mode 3 uses 1/16 repetition; "
        "mode 2 is exact)", lo=1e-6, hi=1.0),
    Var("a", I, "Real", 1.0, "1",
        "Muscle activation (modes 1 and 2; 1 for an MVC)", lo=0.0, hi=1.0),
    Var("m", I, "Real", 39.5, "kg", "Training load on the device",
        lo=0.0, hi=1000.0),
    Var("M_ext", I, "Real", 0.0, "N.m",
        "Extra external moment from a coupled device; positive flexes the "
        "trunk (acts like the load), negative assists extension",
        lo=-1e5, hi=1e5),
    Var("phi", O, "Real", 0.0, "rad",
        "Extension angle (mode 3: phi_ref; mode 2: phi0)"),
    Var("omega", O, "Real", 0.0, "rad/s", "Angular velocity of the trunk"),
    Var("fit", O, "Real", 1.0, "1", "Muscle fitness, eq. (6) / (17)",
        lo=0.0, hi=1.0),
    Var("M_m", O, "Real", 0.0, "N.m", "Moment of the lumbar extensors, eq. (2)"),
    Var("M_meas", O, "Real", 0.0, "N.m",
        "Measured moment: M_m through the sensor lag, eq. (12)"),
    Var("M_load", O, "Real", 0.0, "N.m", "Load moment r_load m g, eq. (3)"),
    Var("f_fat", O, "Real", 0.0, "1", "Fatigue factor a fit, eq. (5) / (16)"),
    Var("a_req", O, "Real", 0.0, "1",
        "Activation: required activation in mode 3 (eq. 18), the input a "
        "otherwise"),
    Var("a_peak", O, "Real", 0.0, "1",
        "Running peak of a_req since the start, including peaks between "
        "communication points"),
    Var("exhausted", O, "Boolean", False, "1",
        "Mode 3: the required activation has reached 1 [1]"),
    Var("reps", O, "Integer", 0, "1",
        "Mode 3: repetitions completed (before exhaustion, if exhausted) [1]"),
    Var("t_exhausted", O, "Real", 0.0, "s",
        "Mode 3: time the required activation first reached 1 (0 until then)"),
]
VARIABLE_BY_NAME = {v.name: v for v in VARIABLES}
PARAMETERS = [v.name for v in VARIABLES if v.kind == P]
INPUTS = [v.name for v in VARIABLES if v.kind == I]
OUTPUTS = [v.name for v in VARIABLES if v.kind == O]


class ModelError(Exception):
    """An invalid setting or a numerical failure; the message names it."""


class LumbarExtensorModel:
    """State machine of the FMU: values, initialization and stepping.

    All values live in ``self.v`` (a dict keyed by variable name); the
    integrator state lives in ``self.s``. Both are plain data, so the whole
    model state can be saved and restored as a dict (FMU state handling).
    """

    def __init__(self):
        self.v = {var.name: var.default for var in VARIABLES}
        self.s = {}
        self.initialized = False
        self.failed = None

    # --- setting values --------------------------------------------------

    def set(self, name, value):
        """Set variable ``name``; raise ModelError naming it if invalid."""
        var = VARIABLE_BY_NAME.get(name)
        if var is None or var.kind == O:
            raise ModelError(f"{name} is not a parameter or input")
        if var.kind == P and self.initialized:
            raise ModelError(f"parameter {name} is fixed after initialization; "
                             "set it before fmi2ExitInitializationMode or "
                             "after fmi2Reset")
        if var.type == "Real":
            value = float(value)
        elif var.type == "Integer":
            value = int(value)
        else:
            value = bool(value)
        problem = var.check(value)
        if problem:
            raise ModelError(problem)
        self.v[name] = value

    def _check_all(self):
        v = self.v
        for var in VARIABLES:
            if var.kind != O:
                problem = var.check(v[var.name])
                if problem:
                    raise ModelError(problem)
        if not v["phi_min"] < v["phi_max"]:
            raise ModelError(f"phi_min = {_fmt(v['phi_min'])} rad must be below "
                             f"phi_max = {_fmt(v['phi_max'])} rad")
        if not v["phi_min"] <= v["phi0"] <= v["phi_max"]:
            raise ModelError(f"phi0 = {_fmt(v['phi0'])} rad is outside the end "
                             f"stops; allowed: [phi_min, phi_max] = "
                             f"[{_fmt(v['phi_min'])}, {_fmt(v['phi_max'])}] rad")
        if v["mode"] == INVERSE and not (
                v["phi_min"] <= v["A0"] - v["A1"]
                and v["A0"] + v["A1"] <= v["phi_max"]):
            raise ModelError(
                f"the reference motion A0 +/- A1 = [{_fmt(v['A0'] - v['A1'])}, "
                f"{_fmt(v['A0'] + v['A1'])}] rad leaves the end stops "
                f"[{_fmt(v['phi_min'])}, {_fmt(v['phi_max'])}] rad")
        if v["fv_curve"] and v["mode"] != ISOMETRIC:
            fv = self._fv(v["omega0"])
            if fv <= 0.0:
                raise ModelError(f"the force-velocity factor of eq. (8) is "
                                 f"{_fmt(fv)} at omega0; check fv_a0..fv_a3")

    # --- muscle factors --------------------------------------------------

    def _fl(self, phi):
        v = self.v
        if not v["fl_curve"]:
            return v["fl_bar"]
        return force_length(phi, v["r_L"], v["l0"], v["l_opt"], v["epsilon"])

    def _fv(self, omega):
        v = self.v
        if not v["fv_curve"]:
            return v["fv_bar"]
        return force_velocity(omega, v["r_L"], v["v_m"], v["fv_a0"],
                              v["fv_a1"], v["fv_a2"], v["fv_a3"])

    def _fv_isometric(self):
        # Table 2's constant describes the moving exercise; at rest the
        # force-velocity factor takes its isometric value.
        return self._fv(0.0) if self.v["fv_curve"] else 1.0

    # --- initialization --------------------------------------------------

    def initialize(self, t0=0.0):
        """Check all settings and set the initial state at time ``t0`` [s]."""
        self._check_all()
        v = self.v
        mode = v["mode"]
        s = {"t": t0, "mode": mode}
        self.s = s
        if mode == INVERSE:
            s["h"] = TWO_PI / v["Omega"] / GRID_PER_REPETITION
            s["fit_min"], s["T_fat"], s["T_rec"] = v["fit_min"], v["T_fat"], v["T_rec"]
            s["t0"] = t0
            self._start_segment(t0, 1.0, 0.0)
            s["peak"] = s["Fc"]
            s["exh"] = False
            s["t_exh"] = 0.0
        else:
            s["x"] = [v["phi0"], v["omega0"] if mode == DYNAMIC else 0.0, 1.0, 0.0]
            s["peak"] = v["a"]
        self.initialized = True
        self.failed = None
        self._publish()

    # --- stepping --------------------------------------------------------

    def step(self, t, h):
        """Advance from communication point ``t`` by ``h`` seconds."""
        if self.failed:
            raise ModelError(f"the FMU is in error state ({self.failed}); "
                             "call fmi2Reset")
        s = self.s
        if abs(t - s["t"]) > 1e-9 * max(1.0, abs(t)):
            raise ModelError(f"communication point t = {t:.9g} s does not "
                             f"match the FMU time {s['t']:.9g} s")
        if not (h >= 0.0 and math.isfinite(h)):
            raise ModelError(f"communication step {h} s must be >= 0")
        try:
            if s["mode"] == INVERSE:
                self._step_inverse(t, t + h)
            elif s["mode"] == ISOMETRIC:
                self._step_isometric(h)
            else:
                self._step_dynamic(h)
            s["t"] = t + h
            self._publish()
        except ModelError as e:
            self.failed = str(e)
            raise

    # isometric (mode 2) ---------------------------------------------------

    def _isometric_gain(self):
        v = self.v
        return v["M_max"] * self._fl(v["phi0"]) * self._fv_isometric()

    def _step_isometric(self, h):
        v, s = self.v, self.s
        x = s["x"]
        if h > 0.0:
            x[2], x[3] = isometric_step(x[2], x[3], v["a"], h, v["fit_min"],
                                        v["T_fat"], v["T_rec"],
                                        self._isometric_gain(), v["T_s"])
        s["peak"] = max(s["peak"], v["a"])

    # dynamic (mode 1) -----------------------------------------------------

    def _dynamic_rates(self, x, a, M_load, M_ext):
        v = self.v
        phi, omega, fit, M_meas = x
        M_m = muscle_moment(v["M_max"], a, fit, self._fl(phi), self._fv(omega))
        return (omega, trunk_acceleration(M_m, M_load, M_ext, v["Theta"]),
                fitness_rate(fit, a, v["fit_min"], v["T_fat"], v["T_rec"]),
                sensor_rate(M_m, M_meas, v["T_s"]))

    def _step_dynamic(self, H):
        v, s = self.v, self.s
        if H <= 0.0:
            return
        n = max(1, math.ceil(H / v["dt_max"] - 1e-9))
        h = H / n
        a, M_ext = v["a"], v["M_ext"]
        M_load = load_moment(v["m"], v["r_load"], v["g"])
        lo, hi = v["phi_min"], v["phi_max"]
        x = s["x"]
        rates = self._dynamic_rates
        for _ in range(n):
            k1 = rates(x, a, M_load, M_ext)
            k2 = rates([x[i] + 0.5 * h * k1[i] for i in range(4)], a, M_load, M_ext)
            k3 = rates([x[i] + 0.5 * h * k2[i] for i in range(4)], a, M_load, M_ext)
            k4 = rates([x[i] + h * k3[i] for i in range(4)], a, M_load, M_ext)
            x = [x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                 for i in range(4)]
            # The end stops are rigid and inelastic: the trunk stops there.
            if x[0] >= hi:
                x[0] = hi
                x[1] = min(x[1], 0.0)
            elif x[0] <= lo:
                x[0] = lo
                x[1] = max(x[1], 0.0)
        if not all(math.isfinite(xi) for xi in x) or x[2] <= 0.0:
            raise ModelError(f"numerical failure in mode 1 near t = "
                             f"{s['t'] + H:.6g} s (state {x})")
        s["x"] = x
        s["peak"] = max(s["peak"], a)

    # inverse (mode 3) -----------------------------------------------------

    def _F(self, t, with_slope=True):
        """Required f_fat (eq. 16) and its time derivative at ``t``."""
        s = self.s
        if s["const"]:  # constant f_fl, f_fv: F = c0 + c1 sin(Omega t)
            c1, w = s["c1"], s["w"]
            if not with_slope:
                return s["c0"] + c1 * math.sin(w * t), 0.0
            return s["c0"] + c1 * math.sin(w * t), c1 * w * math.cos(w * t)
        v = self.v
        phi, omega, alpha, jerk = reference_motion(t, v["A0"], v["A1"], v["Omega"])
        fl, fv = self._fl(phi), self._fv(omega)
        F = required_f_fat(alpha, s["M_resist"], v["Theta"], v["M_max"], fl, fv)
        if not with_slope:
            return F, 0.0
        N = v["Theta"] * alpha + s["M_resist"]    # F = N / D, eq. (16)
        D = v["M_max"] * fl * fv
        dD = 0.0
        if v["fl_curve"]:
            dD += (v["M_max"] * fv * omega
                   * force_length_slope(phi, v["r_L"], v["l0"], v["l_opt"], v["epsilon"]))
        if v["fv_curve"]:
            dD += (v["M_max"] * fl * alpha
                   * force_velocity_slope(omega, v["r_L"], v["v_m"], v["fv_a0"],
                                          v["fv_a1"], v["fv_a2"], v["fv_a3"]))
        return F, (v["Theta"] * jerk * D - N * dD) / (D * D)

    def _rate(self, fit, F):
        s = self.s
        return inverse_fitness_rate(fit, F, s["fit_min"], s["T_fat"], s["T_rec"])

    def _start_segment(self, t0, fit0, M_meas0):
        """Begin a grid segment at ``t0`` with the current inputs."""
        v, s = self.v, self.s
        s["m_in"], s["Mext_in"] = v["m"], v["M_ext"]
        s["M_resist"] = load_moment(v["m"], v["r_load"], v["g"]) + v["M_ext"]
        s["const"] = not (v["fl_curve"] or v["fv_curve"])
        if s["const"]:  # eq. (16) = c0 + c1 sin(Omega t)
            args = (v["Theta"], v["M_max"], v["fl_bar"], v["fv_bar"])
            s["c0"] = required_f_fat(0.0, s["M_resist"], *args)
            s["c1"] = required_f_fat(-v["A1"] * v["Omega"] ** 2, 0.0, *args)
            s["w"] = v["Omega"]
        s["tg"], s["k"] = t0, 0
        s["tc"], s["fitc"] = t0, fit0
        F, dF = self._F(t0)
        s["Fc"], s["dFc"], s["dfitc"] = F, dF, self._rate(fit0, F)
        s["t_M"], s["M0"] = t0, M_meas0

    def _rk4(self, t0, fit0, F0, dfit0, dt):
        """One RK4 step of eq. (17); returns fit, F, dF and dfit at t0+dt."""
        s = self.s
        fm, Tf, Tr = s["fit_min"], s["T_fat"], s["T_rec"]
        rate = inverse_fitness_rate
        if s["const"]:  # _F's constant-factor branch, inlined for speed
            c0, c1, w = s["c0"], s["c1"], s["w"]
            Fm = c0 + c1 * math.sin(w * (t0 + 0.5 * dt))
            x = w * (t0 + dt)
            F1, dF1 = c0 + c1 * math.sin(x), c1 * w * math.cos(x)
        else:
            Fm = self._F(t0 + 0.5 * dt, with_slope=False)[0]
            F1, dF1 = self._F(t0 + dt)
        k2 = rate(fit0 + 0.5 * dt * dfit0, Fm, fm, Tf, Tr)
        k3 = rate(fit0 + 0.5 * dt * k2, Fm, fm, Tf, Tr)
        k4 = rate(fit0 + dt * k3, F1, fm, Tf, Tr)
        fit1 = fit0 + dt / 6.0 * (dfit0 + 2.0 * k2 + 2.0 * k3 + k4)
        if not (fit1 > 0.0 and math.isfinite(fit1)):
            raise ModelError(f"numerical failure in mode 3 near t = {t0 + dt:.6g} s: "
                             f"fitness {fit1}")
        return fit1, F1, dF1, rate(fit1, F1, fm, Tf, Tr)

    def _scan(self, t0, dt, fit0, fit1, F0, F1, dF0, dF1, d0, d1, exhausted):
        """Peak of a = F/fit on the step and the first time a reaches 1.

        Uses the exact F(t) and the cubic Hermite interpolant of fit, so a
        peak between grid or communication points is found.
        Returns ``(peak, t_cross or None)``.
        """
        a0, a1 = F0 / fit0, F1 / fit1
        peak, s_peak = (a0, 0.0) if a0 >= a1 else (a1, 1.0)
        g0 = dF0 * fit0 - F0 * d0          # sign of da/dt at t0
        g1 = dF1 * fit1 - F1 * d1          # sign of da/dt at t1
        if g0 > 0.0 and g1 < 0.0:          # interior maximum: root of da/dt

            def slope(s):
                fit, dfit = hermite(s, dt, fit0, fit1, d0, d1)
                F, dF = self._F(t0 + s * dt)
                return dF * fit - F * dfit

            s_max = _root(slope, 0.0, 1.0, g0, g1)
            # The peak's time comes from the interpolant; its value from an
            # RK4 step to that time, as accurate as the grid points.
            fit, F_max = self._rk4(t0, fit0, F0, d0, s_max * dt)[:2]
            a_max = F_max / fit
            if a_max > peak:
                peak, s_peak = a_max, s_max
        if peak < 1.0 or exhausted:
            return peak, None
        if a0 >= 1.0:
            return peak, t0

        def excess(s):                      # a - 1, times fit (> 0)
            return self._F(t0 + s * dt, with_slope=False)[0] - hermite(
                s, dt, fit0, fit1, d0, d1)[0]

        s_cross = _root(excess, 0.0, s_peak, F0 - fit0, excess(s_peak))
        return peak, t0 + s_cross * dt

    def _integrate(self, times, commit=True):
        """RK4 steps of eq. (17) from the committed point through ``times``.

        Tracks the peak of a(t) and the first time it reaches 1 on every
        step; the full scan (interior maximum, crossing) runs only on steps
        that can have one. With ``commit`` the end state becomes the new
        committed point. Returns ``(fit, F, peak, exhausted, t_exhausted)``
        at the last time.
        """
        s = self.s
        tc, fit0, F0, dF0, d0 = s["tc"], s["fitc"], s["Fc"], s["dFc"], s["dfitc"]
        peak, exh, t_exh = s["peak"], s["exh"], s["t_exh"]
        rk4, scan = self._rk4, self._scan
        for t1 in times:
            fit1, F1, dF1, d1 = rk4(tc, fit0, F0, d0, t1 - tc)
            a1 = F1 / fit1
            if a1 > peak:
                peak = a1
            if ((dF0 * fit0 - F0 * d0 > 0.0 and dF1 * fit1 - F1 * d1 < 0.0)
                    or (not exh and (a1 >= 1.0 or F0 >= fit0))):
                p, t_cross = scan(tc, t1 - tc, fit0, fit1, F0, F1, dF0, dF1, d0, d1, exh)
                if p > peak:
                    peak = p
                if t_cross is not None:
                    exh, t_exh = True, t_cross
            tc, fit0, F0, dF0, d0 = t1, fit1, F1, dF1, d1
        if commit:
            s["tc"], s["fitc"], s["Fc"], s["dFc"], s["dfitc"] = tc, fit0, F0, dF0, d0
            s["peak"], s["exh"], s["t_exh"] = peak, exh, t_exh
        return fit0, F0, peak, exh, t_exh

    def _step_inverse(self, t, t_end):
        v, s = self.v, self.s
        if (v["m"], v["M_ext"]) != (s["m_in"], s["Mext_in"]):
            # Inputs changed at t: finish the old segment exactly at t.
            if t > s["tc"]:
                self._integrate([t])
            M_t = self._lag_at(t)
            self._start_segment(t, s["fitc"], M_t)
            if t == s["t0"]:
                # Inputs set before the first step count as initial values.
                s["peak"] = s["Fc"] / s["fitc"]
        # Commit every grid step that ends at or before t_end.
        h, tg, k = s["h"], s["tg"], s["k"]
        n = int(math.floor((t_end + 1e-9 * max(1.0, abs(t_end)) - tg) / h)) - k
        if n > 0:
            self._integrate(tg + (k + i) * h for i in range(1, n + 1))
            s["k"] = k + n

    def _lag_at(self, t):
        v, s = self.v, self.s
        c = s["M_resist"]
        b = -v["Theta"] * v["A1"] * v["Omega"] ** 2
        return sinusoid_lag(t, s["t_M"], s["M0"], c, b, v["Omega"], v["T_s"])

    def _inverse_outputs(self, t):
        """Outputs at ``t``, from the committed state plus a partial step."""
        s = self.s
        if t - s["tc"] > 1e-12 * max(1.0, abs(t)):
            return self._integrate([t], commit=False)
        return s["fitc"], s["Fc"], s["peak"], s["exh"], s["t_exh"]

    # --- outputs ---------------------------------------------------------

    def _publish(self):
        v, s = self.v, self.s
        t = s["t"]
        mode = s["mode"]
        v["M_load"] = load_moment(v["m"], v["r_load"], v["g"])
        if mode == INVERSE:
            fit, F, peak, exh, t_exh = self._inverse_outputs(t)
            phi, omega, _, _ = reference_motion(t, v["A0"], v["A1"], v["Omega"])
            a = F / fit
            v["phi"], v["omega"], v["fit"] = phi, omega, fit
            v["f_fat"], v["a_req"], v["a_peak"] = F, a, max(peak, a)
            v["M_m"] = muscle_moment(v["M_max"], a, fit, self._fl(phi), self._fv(omega))
            v["M_meas"] = self._lag_at(t)
            v["exhausted"] = bool(exh)
            v["t_exhausted"] = t_exh if exh else 0.0
            t_count = t_exh if exh else t
            v["reps"] = int(math.floor(t_count * v["Omega"] / TWO_PI + 1e-9))
        else:
            phi, omega, fit, M_meas = s["x"]
            a = v["a"]
            if mode == ISOMETRIC:
                M_m = self._isometric_gain() * a * fit
            else:
                M_m = muscle_moment(v["M_max"], a, fit, self._fl(phi), self._fv(omega))
            v["phi"], v["omega"], v["fit"], v["M_meas"] = phi, omega, fit, M_meas
            v["M_m"], v["f_fat"], v["a_req"] = M_m, a * fit, a
            v["a_peak"] = s["peak"]
            v["exhausted"], v["reps"], v["t_exhausted"] = False, 0, 0.0

    # --- state handling --------------------------------------------------

    def get_state(self):
        """The complete model state as plain data (JSON-serializable)."""
        return {"v": dict(self.v), "s": _copy(self.s),
                "initialized": self.initialized, "failed": self.failed}

    def set_state(self, state):
        """Restore a state returned by :meth:`get_state`."""
        self.v = dict(state["v"])
        self.s = _copy(state["s"])
        self.initialized = bool(state["initialized"])
        self.failed = state["failed"]


def _root(fun, lo, hi, f_lo, f_hi, tol=1e-13):
    """Root of ``fun`` in [lo, hi] (f_lo < 0 < f_hi or the reverse), by the
    Illinois variant of regula falsi; to ``tol`` in the argument."""
    if f_lo == 0.0:
        return lo
    if f_hi == 0.0:
        return hi
    side = 0
    x = hi
    for _ in range(100):
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        f = fun(x)
        if f == 0.0 or hi - lo < tol:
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
        if abs(hi - lo) < tol:
            break
    return x


def _copy(d):
    return {k: (list(x) if isinstance(x, list) else x) for k, x in d.items()}
