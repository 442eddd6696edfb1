"""The LumbarExtensor model: variables, validation and time stepping.

Everything the FMU does lives here and in :mod:`nrm_lumbar_physics`, in
plain Python (standard library only). The pythonfmu slave class is a thin
adapter around :class:`LumbarExtensorModel`.

Modes (Integer parameter ``mode``)
----------------------------------
1. dynamic: inputs ``a``, ``m`` and ``M_ext``; integrates ``phi`` and
   ``omega`` with RK4 sub-steps; the fitness (eq. 6, ``a`` held over the
   communication step) and the sensor lag (eq. 12, quadratic input over a
   sub-step) are solved exactly. The device's end stops ``phi_min`` /
   ``phi_max`` bound the motion. Counts repetitions and flags failure.
2. isometric MVC: the trunk is locked at ``phi0``; input ``a``; output
   ``M_meas``, the measured moment through the sensor lag (eq. 12). Solved
   exactly for piecewise-constant ``a``.
3. inverse: for the load and the reference motion
   ``phi_ref = A0 + A1 sin(Omega (t - t_start))`` computes the required
   activation (eqs. 16-18), its running peak, exhaustion and completed
   repetitions. Integrated on the FMU's own time grid, so results do not
   depend on the communication step.

Times: the FMU starts at fmi2SetupExperiment's ``startTime`` (``t_start``);
the reference motion, repetitions and the mode 3 grid count from there, and
``t_exhausted`` is reported on the host's clock.
"""

import math

from nrm_limits import effective_T_rec, table2_r_load, table2_theta
from nrm_limits import default as _default, fmu_range as _range, limit as _limit
from nrm_fmi_common import ModelBase, ModelError, Var, fmt_bound as _fmt
from nrm_lumbar_states import DYNAMIC, INVERSE, ISOMETRIC, MIN_SUBSTEP, LumbarStateChecks
from nrm_lumbar_physics import (
    TWO_PI, force_length, force_length_slope, force_velocity,
    force_velocity_slope, hermite, inverse_fitness_rate, isometric_fitness,
    isometric_step, load_moment, muscle_moment, quadratic_lag_step,
    reference_motion, regula_falsi, required_f_fat, sinusoid_lag, trunk_acceleration,
)

MODES = {DYNAMIC: "dynamic", ISOMETRIC: "isometric MVC", INVERSE: "inverse"}
#: Mode 3 integrates eq. (17) with RK4 on at least this many grid steps per
#: repetition (peak error about 2e-9 relative for Table 1's subjects) ...
GRID_PER_REPETITION = 16
#: ... and at least this many per fatigue or recovery time constant, so that
#: the accuracy holds for fast fatigue and slow exercise alike.
GRID_PER_TIME_CONSTANT = 20
#: Mode 1 keeps h times the fastest mechanical rate (force-velocity damping,
#: force-length stiffness) at or below this.
MECHANICAL_STEP_FACTOR = 0.1
#: Mode 1 refuses a communication step that needs more sub-steps than this.
MAX_SUBSTEPS_PER_STEP = 1e7
#: Mode 3 refuses a communication step of more grid steps than this (the
#: table's fmu_grid_steps).
MAX_GRID_STEPS_PER_STEP = _limit("fmu_grid_steps").hi
#: t_exhausted until exhaustion (or failure) [s].
NOT_EXHAUSTED = -1.0

# Person 2 of the seed paper (Table 1) with h_S = 0.68 m, m_P = 60 kg and the
# constants of Table 2.
_H_S, _M_P = _default("h_S"), _default("m_P")
DEG = math.pi / 180.0


P, C, I, O = "parameter", "calculated", "input", "output"
VARIABLES = [
    Var("mode", P, "Integer", INVERSE, "1",
        "Operating mode: 1 dynamic (input a), 2 isometric MVC, "
        "3 inverse (required activation for the reference motion) [1]",
        lo=1, hi=3, choices=MODES),
    Var("M_max", P, "Real", _default("M_max"), "N.m",
        "Maximum isometric moment of the lumbar extensors, M_max = r_L F_max",
        **_range("M_max")),
    Var("r_L", P, "Real", _default("r_L"), "m",
        "Moment arm of the lumbar extensor muscles (Table 2: 0.065 m)",
        **_range("r_L")),
    Var("fit_min", P, "Real", _default("fit_min"), "1",
        "Minimal fitness reached under sustained full activation, eq. (6)",
        **_range("fit_min")),
    Var("T_fat", P, "Real", _default("T_fat"), "s", "Fatigue time constant, eq. (6)",
        **_range("T_fat")),
    Var("T_rec", P, "Real", _default("T_rec"), "s",
        "Recovery time constant, eq. (6); 0: 10 T_fat (Table 2), see T_rec_eff",
        **_range("T_rec")),
    Var("T_s", P, "Real", _default("T_s"), "s",
        "Time constant of the moment measurement system, eq. (12)",
        **_range("T_s")),
    Var("h_S", P, "Real", _default("h_S"), "m",
        "Sitting shoulder height of the subject, seat to shoulder; gives "
        "Theta and r_load by Table 2 where those are 0", **_range("h_S")),
    Var("m_P", P, "Real", _default("m_P"), "kg",
        "Body mass of the subject; gives Theta by Table 2 where Theta is 0",
        **_range("m_P")),
    Var("Theta", P, "Real", _default("Theta"), "kg.m2",
        "Inertia of the trunk (body only) about the joint; 0: Table 2's "
        "0.26 m_P h_S^2. The device's own inertia goes into Theta_device",
        **_range("Theta")),
    Var("Theta_device", P, "Real", _default("Theta_device"), "kg.m2",
        "Inertia of the device reflected to the joint (lever, cam, weight "
        "stack), added to the trunk's; 0 if a coupled trainer FMU models it "
        "or for the paper's Table 2", **_range("Theta_device")),
    Var("r_load", P, "Real", _default("r_load"), "m",
        "Effective moment arm of the own load m; 0: Table 2's 0.22 h_S",
        **_range("r_load")),
    Var("g", P, "Real", _default("g"), "m/s2", "Gravitational acceleration",
        **_range("g")),
    Var("phi0", P, "Real", _default("phi0"), "rad",
        "Initial extension angle (mode 1); the locked angle in mode 2. "
        "phi = 0 is the middle of the exercise, A0 = 0 by default",
        **_range("phi0")),
    Var("omega0", P, "Real", _default("omega0"), "rad/s",
        "Initial angular velocity in mode 1", **_range("omega0")),
    Var("phi_min", P, "Real", _default("phi_min"), "rad",
        "End stop of the device in flexion (mode 1 cannot go below)",
        **_range("phi_min")),
    Var("phi_max", P, "Real", _default("phi_max"), "rad",
        "End stop of the device in extension (mode 1 cannot go above)",
        **_range("phi_max")),
    Var("A0", P, "Real", _default("A0"), "rad",
        "Offset of the reference motion phi_ref = A0 + A1 sin(Omega (t - t_start))",
        **_range("A0")),
    Var("A1", P, "Real", _default("A1"), "rad",
        "Amplitude of the reference motion (Table 2: 20 deg)",
        **_range("A1")),
    Var("Omega", P, "Real", _default("Omega"), "rad/s",
        "Angular frequency of the reference motion (Table 2: pi/2, "
        "a 4 s repetition)", **_range("Omega")),
    Var("rep_tolerance", P, "Real", _default("rep_tolerance"), "rad",
        "Mode 1: a repetition counts when phi has come within this of "
        "A0 + A1 and of A0 - A1 and rises through A0", **_range("rep_tolerance")),
    Var("fail_time", P, "Real", _default("fail_time"), "s",
        "Mode 1: failure when a = 1 is held this long while the trunk is "
        "below A0 + A1 - rep_tolerance and not rising, or rising ever slower "
        "and too slowly to coast to the top (omega^2 / (2 |alpha|) short of it)",
        **_range("fail_time")),
    Var("fl_curve", P, "Boolean", False, "1",
        "true: force-length factor from eq. (7); false: the constant fl_bar [1]"),
    Var("fl_bar", P, "Real", _default("fl_bar"), "1",
        "Constant force-length factor used when fl_curve = false (Table 2)",
        **_range("fl_bar")),
    Var("fv_curve", P, "Boolean", False, "1",
        "true: force-velocity factor from eq. (8); false: the constant fv_bar "
        "while moving and 1 in the isometric mode [1]"),
    Var("fv_bar", P, "Real", _default("fv_bar"), "1",
        "Constant force-velocity factor used when fv_curve = false (Table 2)",
        **_range("fv_bar")),
    Var("l0", P, "Real", _default("l0"), "m",
        "Muscle length at phi = 0 in eq. (7), l = l0 - r_L phi (assumed)",
        **_range("l0")),
    Var("l_opt", P, "Real", _default("l_opt"), "m",
        "Optimal muscle length in eq. (7) (assumed)", **_range("l_opt")),
    Var("epsilon", P, "Real", _default("epsilon"), "1",
        "Shape factor of the force-length relation, eq. (7) (assumed)",
        **_range("epsilon")),
    Var("fv_a0", P, "Real", _default("fv_a0"), "1",
        "Coefficient a0 of eq. (8) (assumed; with a1..a3: f_fv(0) = 1)",
        **_range("fv_a0")),
    Var("fv_a1", P, "Real", _default("fv_a1"), "1",
        "Coefficient a1 of eq. (8) (assumed)", **_range("fv_a1")),
    Var("fv_a2", P, "Real", _default("fv_a2"), "1",
        "Coefficient a2 of eq. (8) (assumed; negative: extension, which "
        "shortens the extensors, lowers their force)", **_range("fv_a2")),
    Var("fv_a3", P, "Real", _default("fv_a3"), "1",
        "Coefficient a3 of eq. (8) (assumed)", **_range("fv_a3")),
    Var("v_m", P, "Real", _default("v_m"), "m/s",
        "Maximum contraction velocity in eq. (8) (assumed)", **_range("v_m")),
    Var("dt_max", P, "Real", _default("dt_max"), "s",
        "Largest internal RK4 step in mode 1 (smaller where the force-"
        "velocity or force-length curve needs it; mode 2 is exact, mode 3 "
        "has its own grid)", **_range("dt_max")),
    Var("Theta_total", C, "Real", table2_theta(_M_P, _H_S), "kg.m2",
        "Inertia used by the model: Theta (or 0.26 m_P h_S^2) + Theta_device"),
    Var("r_load_eff", C, "Real", table2_r_load(_H_S), "m",
        "Moment arm used for the own load m: r_load, or 0.22 h_S"),
    Var("a", I, "Real", _default("a"), "1",
        "Muscle activation (modes 1 and 2; set 1 for an MVC); 0, rest, until set; "
        "mode 3 refuses any other value than 0 (fmi2Error)",
        **_range("a")),
    Var("m", I, "Real", _default("m"), "kg",
        "Own training load of the FMU, acting through r_load_eff. ADDS to "
        "M_ext: leave it 0 when a coupled trainer delivers the load through M_ext",
        **_range("m")),
    Var("M_ext", I, "Real", _default("M_ext"), "N.m",
        "External moment from a coupled device, added to the own load's; "
        "positive flexes the trunk (acts like the load), negative assists "
        "extension", **_range("M_ext")),
    Var("phi", O, "Real", 0.0, "rad",
        "Extension angle (mode 3: phi_ref; mode 2: phi0)"),
    Var("omega", O, "Real", 0.0, "rad/s", "Angular velocity of the trunk"),
    Var("alpha", O, "Real", 0.0, "rad/s2",
        "Angular acceleration of the trunk (0 while held by an end stop)"),
    Var("fit", O, "Real", 1.0, "1", "Muscle fitness, eq. (6) / (17)",
        lo=0.0, hi=1.0),
    Var("M_m", O, "Real", 0.0, "N.m", "Moment of the lumbar extensors, eq. (2)"),
    Var("F_m", O, "Real", 0.0, "N", "Force of the lumbar extensors, M_m / r_L"),
    Var("M_meas", O, "Real", 0.0, "N.m",
        "Measured moment: M_m through the sensor lag, eq. (12)"),
    Var("M_load", O, "Real", 0.0, "N.m", "Own load moment r_load_eff m g, eq. (3)"),
    Var("M_stop", O, "Real", 0.0, "N.m",
        "Reaction moment of the end stops (mode 1) or of the lock (mode 2) on "
        "the trunk; positive extends"),
    Var("f_fat", O, "Real", 0.0, "1", "Fatigue factor a fit, eq. (5) / (16)"),
    Var("a_req", O, "Real", 0.0, "1",
        "Activation: required activation in mode 3 (eq. 18), the input a "
        "otherwise"),
    Var("a_peak", O, "Real", 0.0, "1",
        "Running peak of a_req since the start, including peaks between "
        "communication points"),
    Var("exhausted", O, "Boolean", False, "1",
        "Mode 3: the required activation has reached 1; mode 1: failure "
        "(a = 1 held fail_time s below the top without rising, or rising "
        "ever slower and too slowly to coast to the top) [1]"),
    Var("reps", O, "Integer", 0, "1",
        "Repetitions completed (before exhaustion or failure): mode 3 whole "
        "periods 2 pi/Omega, mode 1 counted from the motion [1]"),
    Var("t_exhausted", O, "Real", NOT_EXHAUSTED, "s",
        "Time of exhaustion (mode 3) or start of the failed effort (mode 1); "
        "-1 while not exhausted"),
    Var("valid", O, "Boolean", True, "1",
        "false from any rejected call until fmi2Reset; the Real outputs are "
        "then NaN and reps -1 [1]"),
    # Last, so that the value references of the variables before stay as they were.
    Var("T_rec_eff", C, "Real", effective_T_rec(_default("T_fat"), _default("T_rec")),
        "s",
        "Recovery time constant used by the model: T_rec, or 10 T_fat (Table 2)"),
]


def derived_parameters(v):
    """Theta_total [kg.m2] and r_load_eff [m] from the parameter values ``v``
    (and, set in ``v``, T_rec_eff [s])."""
    v["T_rec_eff"] = effective_T_rec(v["T_fat"], v["T_rec"])
    theta = v["Theta"] if v["Theta"] > 0.0 else table2_theta(v["m_P"], v["h_S"])
    r_load = v["r_load"] if v["r_load"] > 0.0 else table2_r_load(v["h_S"])
    return theta + v["Theta_device"], r_load


class LumbarExtensorModel(LumbarStateChecks, ModelBase):
    """State machine of the FMU: values, initialization and stepping.

    Values, validity, the clock and the FMU state come from
    :class:`nrm_fmi_common.ModelBase`; this class adds the checks across
    parameters, the three modes and the outputs.
    """

    VARIABLES = VARIABLES
    #: mode 3's table of F over one period of its grid (see _grid_points)
    _table = None

    def _after_set(self, var):
        if var.kind == P:
            self.v["Theta_total"], self.v["r_load_eff"] = derived_parameters(self.v)

    def _check_value(self, var, value):
        if var.name == "a" and self.initialized and self.v["mode"] == INVERSE:
            self._refuse_activation(value)

    def _refuse_activation(self, a):
        # Mode 3 computes the activation itself: a driven a means a
        # closed loop run without its parameter set (mode 1), which would
        # otherwise give plausible numbers that ignore the controller.
        if a != 0.0:
            raise ModelError(f"input a = {a!r} is not used in mode 3 (inverse: the FMU "
                             "computes the activation the reference motion needs); set "
                             "mode = 1 to drive the trunk with a, or leave a at 0")

    def _check_all(self):
        super()._check_all()
        v = self.v
        if v["mode"] == INVERSE:
            self._refuse_activation(v["a"])
        if not v["phi_min"] < v["phi_max"]:
            raise ModelError(f"phi_min = {v['phi_min']!r} rad must be below "
                             f"phi_max = {v['phi_max']!r} rad")
        if not v["phi_min"] <= v["phi0"] <= v["phi_max"]:
            raise ModelError(f"phi0 = {v['phi0']!r} rad is outside the end "
                             f"stops; allowed: [phi_min, phi_max] = "
                             f"[{_fmt(v['phi_min'])}, {_fmt(v['phi_max'])}] rad")
        tol = 4.0 * math.ulp(math.pi)       # rounding of A0 +/- A1
        if v["mode"] == INVERSE and not (
                v["phi_min"] <= v["A0"] - v["A1"] + tol
                and v["A0"] + v["A1"] - tol <= v["phi_max"]):
            raise ModelError(
                f"the reference motion A0 +/- A1 = [{v['A0'] - v['A1']!r}, "
                f"{v['A0'] + v['A1']!r}] rad leaves the end stops "
                f"[{v['phi_min']!r}, {v['phi_max']!r}] rad")
        if v["mode"] == DYNAMIC and v["rep_tolerance"] < v["A1"] and not (
                v["A0"] + v["A1"] - v["rep_tolerance"] <= v["phi_max"] + tol
                and v["A0"] - v["A1"] + v["rep_tolerance"] >= v["phi_min"] - tol):
            raise ModelError(
                f"repetitions could never be counted: A0 +/- (A1 - rep_tolerance) = "
                f"[{v['A0'] - v['A1'] + v['rep_tolerance']!r}, "
                f"{v['A0'] + v['A1'] - v['rep_tolerance']!r}] rad lies beyond the end "
                f"stops [{v['phi_min']!r}, {v['phi_max']!r}] rad")
        if v["fv_curve"]:
            # eq. (8) is monotonic in omega: its extremes over the velocities
            # the mode meets lie at the ends of their range.
            if v["mode"] == INVERSE:
                w = v["A1"] * v["Omega"]
                where = (f"omega = +/-A1 Omega = +/-{w!r} rad/s", (-w, w))
            elif v["mode"] == DYNAMIC:
                where = (f"omega0 = {v['omega0']!r} rad/s", (v["omega0"],))
            else:
                where = ("omega = 0 (isometric)", (0.0,))
            for omega in where[1] + (0.0,):
                fv = force_velocity(omega, v["r_L"], v["v_m"], v["fv_a0"],
                                    v["fv_a1"], v["fv_a2"], v["fv_a3"])
                if fv <= 0.0:
                    raise ModelError(f"the force-velocity factor of eq. (8) is "
                                     f"{fv!r} at {where[0]}; it must be > 0 there: "
                                     "check fv_a0..fv_a3 and v_m")

    def _mechanical_rate(self):
        """Fastest rate [1/s] of mode 1's mechanics: the force-velocity
        curve's damping and the force-length curve's stiffness, at full
        activation and fitness."""
        v = self.v
        theta = v["Theta_total"]
        fl_max = 1.0 if v["fl_curve"] else v["fl_bar"]
        if v["fv_curve"]:
            fv_max = abs(v["fv_a0"]) + abs(v["fv_a1"]) * math.pi / 2.0
            damping = v["M_max"] * fl_max * abs(v["fv_a1"] * v["fv_a2"]) * v["r_L"] / v["v_m"]
        else:
            fv_max, damping = v["fv_bar"], 0.0
        stiffness = 0.0
        if v["fl_curve"]:
            slope = math.sqrt(2.0 / math.e) * v["r_L"] / (v["l_opt"] * v["epsilon"])
            stiffness = math.sqrt(v["M_max"] * fv_max * slope / theta)
        return max(damping / theta, stiffness)

    # --- muscle factors --------------------------------------------------

    def _fl(self, phi):
        v = self.v
        if not v["fl_curve"]:
            return v["fl_bar"]
        return force_length(phi, v["r_L"], v["l0"], v["l_opt"], v["epsilon"])

    def _fv(self, omega):
        """f_fv of eq. (8), floored at 0: a muscle pulls, it never pushes."""
        v = self.v
        if not v["fv_curve"]:
            return v["fv_bar"]
        return max(0.0, force_velocity(omega, v["r_L"], v["v_m"], v["fv_a0"],
                                       v["fv_a1"], v["fv_a2"], v["fv_a3"]))

    def _fv_isometric(self):
        # Table 2's constant describes the moving exercise; at rest the
        # force-velocity factor takes its isometric value.
        return self._fv(0.0) if self.v["fv_curve"] else 1.0

    # --- initialization --------------------------------------------------

    def _initialize(self):
        v, s = self.v, self.s
        v["Theta_total"], v["r_load_eff"] = derived_parameters(v)
        mode = v["mode"]
        s.update(mode=mode, exh=False, t_exh=0.0, reps=0)
        if mode == INVERSE:
            period = TWO_PI / v["Omega"]
            n = max(GRID_PER_REPETITION, math.ceil(
                period * GRID_PER_TIME_CONSTANT / min(v["T_fat"], v["T_rec_eff"])))
            s["h"] = period / n
            s["n_per"] = n
            s["fit_min"], s["T_fat"], s["T_rec"] = v["fit_min"], v["T_fat"], v["T_rec_eff"]
            s["t0"] = 0.0
            self._start_segment(0.0, 1.0, 0.0)
            s["peak"] = s["Fc"]
        else:
            if mode == DYNAMIC:
                rate = self._mechanical_rate()
                h1 = v["dt_max"]
                if rate > 0.0:
                    h1 = min(h1, MECHANICAL_STEP_FACTOR / rate)
                if h1 < MIN_SUBSTEP:
                    raise ModelError(
                        f"mode 1 would need RK4 sub-steps of {h1:.3g} s (below "
                        f"{MIN_SUBSTEP:g} s) for these force-velocity/force-length "
                        f"curve parameters and Theta_total = {v['Theta_total']!r} kg.m2; "
                        "raise Theta, v_m or epsilon, or lower M_max, |fv_a1 fv_a2| or r_L")
                s["h1"] = h1
            s["x"] = [v["phi0"], v["omega0"] if mode == DYNAMIC else 0.0, 1.0, 0.0]
            s["peak"] = v["a"]
            s["top"] = s["bottom"] = False
            s["sat_since"] = None
            s["alpha"], s["stop"] = self._acceleration_and_stop(
                v["phi0"], s["x"][1], 1.0) if mode == DYNAMIC else (0.0, 0.0)

    # --- stepping --------------------------------------------------------

    def _advance(self, tl, h):
        """One communication step of ``h`` s from local time ``tl`` s."""
        s = self.s
        if s["mode"] == DYNAMIC and h / s["h1"] > MAX_SUBSTEPS_PER_STEP:
            raise ModelError(f"communication step {h!r} s would take more than "
                             f"{MAX_SUBSTEPS_PER_STEP:.0e} RK4 sub-steps of "
                             f"{s['h1']:.3g} s; use shorter steps")
        if s["mode"] == INVERSE and h / s["h"] > MAX_GRID_STEPS_PER_STEP:
            raise ModelError(f"communication step {h!r} s would take more than "
                             f"{MAX_GRID_STEPS_PER_STEP} grid steps of {s['h']:.3g} s "
                             "(fmu_grid_steps); use shorter steps")
        if s["mode"] == INVERSE:
            self._step_inverse(tl, tl + h)
        elif s["mode"] == ISOMETRIC:
            self._step_isometric(h)
        else:
            self._step_dynamic(tl, h)

    # isometric (mode 2) ---------------------------------------------------

    def _isometric_gain(self):
        v = self.v
        return v["M_max"] * self._fl(v["phi0"]) * self._fv_isometric()

    def _step_isometric(self, h):
        v, s = self.v, self.s
        x = s["x"]
        if h > 0.0:
            x[2], x[3] = isometric_step(x[2], x[3], v["a"], h, v["fit_min"],
                                        v["T_fat"], v["T_rec_eff"],
                                        self._isometric_gain(), v["T_s"])
        s["peak"] = max(s["peak"], v["a"])

    # dynamic (mode 1) -----------------------------------------------------

    def _acceleration_and_stop(self, phi, omega, fit):
        """Mode 1's angular acceleration [rad/s2] and end-stop reaction [N.m]
        at a state: at a stop that the net moment pushes into, the stop
        holds the trunk (acceleration 0, reaction minus the net moment)."""
        v = self.v
        M_m = muscle_moment(v["M_max"], v["a"], fit, self._fl(phi), self._fv(omega))
        M_load = load_moment(v["m"], v["r_load_eff"], v["g"])
        net = M_m - M_load - v["M_ext"]
        if (phi >= v["phi_max"] and omega >= 0.0 and net > 0.0) or (
                phi <= v["phi_min"] and omega <= 0.0 and net < 0.0):
            return 0.0, -net
        return trunk_acceleration(M_m, M_load, v["M_ext"], v["Theta_total"]), 0.0

    def _step_dynamic(self, t0, H):
        """Mode 1 over ``H`` s from local time ``t0``: RK4 for phi and omega
        with the exact fitness of eq. (6) at every stage (``a`` is held over
        the communication step), the exact sensor lag for the quadratic
        through the sub-step's muscle moments, rigid inelastic end stops,
        repetition counting and the failure criterion."""
        v, s = self.v, self.s
        if H <= 0.0:
            return
        a, M_max, theta, T_s = v["a"], v["M_max"], v["Theta_total"], v["T_s"]
        M_resist = load_moment(v["m"], v["r_load_eff"], v["g"]) + v["M_ext"]
        k, fit_inf = isometric_fitness(a, v["fit_min"], v["T_fat"], v["T_rec_eff"])
        # The fitness is exact, but the muscle moment it drives changes at
        # the rate k: the RK4 of the mechanics resolves that too.
        h_max = min(s["h1"], MECHANICAL_STEP_FACTOR / k)
        # The curves also change along the motion: resolve how fast the trunk
        # moves through them (from the state at the start of the step, with
        # a factor 2 of margin).
        phi0_, omega0_ = s["x"][0], s["x"][1]
        pace = 0.0
        if v["fl_curve"]:
            pace = 2.0 * abs(omega0_) * v["r_L"] / (v["l_opt"] * v["epsilon"])
        if v["fv_curve"]:
            acc_ = abs(self._acceleration_and_stop(phi0_, omega0_, s["x"][2])[0])
            pace = max(pace, 2.0 * acc_ * abs(v["fv_a2"]) * v["r_L"] / v["v_m"])
        if pace > 0.0:
            h_max = min(h_max, max(MECHANICAL_STEP_FACTOR / pace, MIN_SUBSTEP))
        n = max(1, math.ceil(H / h_max - 1e-9))
        h = H / n
        E_half = math.exp(-0.5 * k * h)
        lo, hi = v["phi_min"], v["phi_max"]
        top = v["A0"] + v["A1"] - v["rep_tolerance"]
        bottom = v["A0"] - v["A1"] + v["rep_tolerance"]
        mid = v["A0"]
        fl, fv = self._fl, self._fv

        def moment(phi, omega, fit):
            return muscle_moment(M_max, a, fit, fl(phi), fv(omega))

        phi, omega, fit, M_meas = s["x"]
        Mm0 = moment(phi, omega, fit)
        acc0 = trunk_acceleration(Mm0, M_resist, 0.0, theta)
        stop = s["stop"]
        for i in range(n):
            fit_m = fit_inf + (fit - fit_inf) * E_half
            fit1 = fit_inf + (fit_m - fit_inf) * E_half
            om2 = omega + 0.5 * h * acc0
            acc2 = trunk_acceleration(moment(phi + 0.5 * h * omega, om2, fit_m), M_resist, 0.0, theta)
            om3 = omega + 0.5 * h * acc2
            acc3 = trunk_acceleration(moment(phi + 0.5 * h * om2, om3, fit_m), M_resist, 0.0, theta)
            om4 = omega + h * acc3
            acc4 = trunk_acceleration(moment(phi + h * om3, om4, fit1), M_resist, 0.0, theta)
            phi1 = phi + h / 6.0 * (omega + 2.0 * om2 + 2.0 * om3 + om4)
            omega1 = omega + h / 6.0 * (acc0 + 2.0 * acc2 + 2.0 * acc3 + acc4)
            # The end stops are rigid and inelastic: the trunk stops there.
            at_stop = 0
            if phi1 >= hi:
                phi1, omega1, at_stop = hi, min(omega1, 0.0), 1
            elif phi1 <= lo:
                phi1, omega1, at_stop = lo, max(omega1, 0.0), -1
            Mm1 = moment(phi1, omega1, fit1)
            acc1 = trunk_acceleration(Mm1, M_resist, 0.0, theta)
            stop = 0.0
            if (at_stop == 1 and acc1 > 0.0) or (at_stop == -1 and acc1 < 0.0):
                stop = -(Mm1 - M_resist)     # the stop holds the trunk
            # Sensor lag: exact for the parabola through the muscle moments
            # at the start, the Hermite midpoint and the end of the sub-step.
            phi_m = 0.5 * (phi + phi1) + 0.125 * h * (omega - omega1)
            om_m = 0.5 * (omega + omega1) + 0.125 * h * (acc0 - acc1)
            M_meas = quadratic_lag_step(M_meas, Mm0, moment(phi_m, om_m, fit_m), Mm1, h, T_s)
            t1 = t0 + (i + 1) * h
            if not s["exh"]:
                # Repetitions: top and bottom of the range reached, then up through A0.
                if phi1 >= top:
                    s["top"] = True
                if phi1 <= bottom:
                    s["bottom"] = True
                if s["top"] and s["bottom"] and phi < mid <= phi1:
                    s["reps"] += 1
                    s["top"] = s["bottom"] = False
                # Failure: full activation that does not lift the trunk, or
                # lifts it ever slower and too slowly to coast to the top
                # (the net moment pulls down and omega^2 / (2 |alpha|) falls
                # short of the distance to the top: a trunk creeping up
                # against friction would never reach it).
                if a >= 1.0 and phi1 < top and (
                        omega1 <= 0.0 or
                        (acc1 < 0.0 and omega1 * omega1 < 2.0 * -acc1 * (top - phi1))):
                    if s["sat_since"] is None:
                        s["sat_since"] = t1 - h      # the sub-step it began in
                    elif t1 - s["sat_since"] >= v["fail_time"] - 1e-12:
                        s["exh"], s["t_exh"] = True, s["sat_since"]
                else:
                    s["sat_since"] = None
            phi, omega, fit, Mm0, acc0 = phi1, omega1, fit1, Mm1, acc1
        if not all(math.isfinite(xi) for xi in (phi, omega, fit, M_meas)):
            raise ModelError(f"numerical failure in mode 1 near t = "
                             f"{s['t'] + H!r} s (phi {phi!r}, omega {omega!r})")
        s["x"] = [phi, omega, fit, M_meas]
        s["stop"] = stop
        s["alpha"] = 0.0 if stop != 0.0 else acc0
        s["peak"] = max(s["peak"], a)

    # inverse (mode 3) -----------------------------------------------------

    def _F(self, t, with_slope=True):
        """Required f_fat (eq. 16) and its time derivative at local ``t``."""
        s = self.s
        if s["const"]:  # constant f_fl, f_fv: F = c0 + c1 sin(Omega t)
            c1, w = s["c1"], s["w"]
            if not with_slope:
                return s["c0"] + c1 * math.sin(w * t), 0.0
            return s["c0"] + c1 * math.sin(w * t), c1 * w * math.cos(w * t)
        v = self.v
        theta = v["Theta_total"]
        phi, omega, alpha, jerk = reference_motion(t, v["A0"], v["A1"], v["Omega"])
        fl, fv = self._fl(phi), self._fv(omega)
        F = required_f_fat(alpha, s["M_resist"], theta, v["M_max"], fl, fv)
        if not with_slope:
            return F, 0.0
        N = theta * alpha + s["M_resist"]    # F = N / D, eq. (16)
        D = v["M_max"] * fl * fv
        dD = 0.0
        if v["fl_curve"]:
            dD += (v["M_max"] * fv * omega
                   * force_length_slope(phi, v["r_L"], v["l0"], v["l_opt"], v["epsilon"]))
        if v["fv_curve"]:
            dD += (v["M_max"] * fl * alpha
                   * force_velocity_slope(omega, v["r_L"], v["v_m"], v["fv_a0"],
                                          v["fv_a1"], v["fv_a2"], v["fv_a3"]))
        return F, (theta * jerk * D - N * dD) / (D * D)

    def _rate(self, fit, F):
        s = self.s
        return inverse_fitness_rate(fit, F, s["fit_min"], s["T_fat"], s["T_rec"])

    def _start_segment(self, t0, fit0, M_meas0):
        """Begin a grid segment at local time ``t0`` with the current inputs."""
        v, s = self.v, self.s
        s["m_in"], s["Mext_in"] = v["m"], v["M_ext"]
        s["M_resist"] = load_moment(v["m"], v["r_load_eff"], v["g"]) + v["M_ext"]
        s["const"] = not (v["fl_curve"] or v["fv_curve"])
        if s["const"]:  # eq. (16) = c0 + c1 sin(Omega t)
            args = (v["Theta_total"], v["M_max"], v["fl_bar"], v["fv_bar"])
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
            raise ModelError(f"numerical failure in mode 3 near t = "
                             f"{self.s['t_start'] + t0 + dt!r} s: "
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
            if not self.s["const"]:

                def slope(s):
                    fit, dfit = hermite(s, dt, fit0, fit1, d0, d1)
                    F, dF = self._F(t0 + s * dt)
                    return dF * fit - F * dfit

            else:                   # the same with hermite and _F written out
                c0, c1, w = self.s["c0"], self.s["c1"], self.s["w"]
                sin, cos = math.sin, math.cos

                def slope(s):
                    s2 = s * s
                    s3 = s2 * s
                    fit = ((2.0 * s3 - 3.0 * s2 + 1.0) * fit0 + (s3 - 2.0 * s2 + s) * dt * d0
                           + (-2.0 * s3 + 3.0 * s2) * fit1 + (s3 - s2) * dt * d1)
                    dfit = ((6.0 * s2 - 6.0 * s) * (fit0 - fit1) / dt
                            + (3.0 * s2 - 4.0 * s + 1.0) * d0 + (3.0 * s2 - 2.0 * s) * d1)
                    x = w * (t0 + s * dt)
                    return c1 * w * cos(x) * fit - (c0 + c1 * sin(x)) * dfit

            s_max = regula_falsi(slope, 0.0, 1.0, g0, g1)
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

        s_cross = regula_falsi(excess, 0.0, s_peak, F0 - fit0, excess(s_peak))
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
        if s["const"]:
            return self._integrate_const(self._points(times), commit)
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

    def _points(self, times):
        """``(t1, F(midpoint), F(t1), dF/dt(t1))`` for steps ending at ``times``
        from the committed point, with constant factors."""
        s = self.s
        c0, c1, w = s["c0"], s["c1"], s["w"]
        sin, cos = math.sin, math.cos
        tc = s["tc"]
        for t1 in times:
            x = w * (tc + (t1 - tc))
            yield (t1, c0 + c1 * sin(w * (tc + 0.5 * (t1 - tc))), c0 + c1 * sin(x),
                   c1 * w * cos(x))
            tc = t1

    def _grid_points(self, k, n):
        """:meth:`_points` for the grid steps k+1 .. k+n of the segment.

        F(t) = c0 + c1 sin(w t) repeats every period, and so does the grid
        (``n_per`` steps per period): its values at the steps' midpoints and
        ends come from a table of one period, made once per segment.
        """
        s = self.s
        tg, h, n_per = s["tg"], s["h"], s["n_per"]
        key = (tg, h, n_per, s["c0"], s["c1"], s["w"])
        if self._table is None or self._table[0] != key:
            c0, c1, w = key[3:]
            mid, end, slope = [], [], []
            for j in range(n_per):
                t0, t1 = tg + j * h, tg + (j + 1) * h
                mid.append(c0 + c1 * math.sin(w * (t0 + 0.5 * (t1 - t0))))
                end.append(c0 + c1 * math.sin(w * t1))
                slope.append(c1 * w * math.cos(w * t1))
            self._table = (key, mid, end, slope)
        _, mid, end, slope = self._table
        j0 = k % n_per                       # the table row of step k+1
        copies = (j0 + n) // n_per + 1
        return zip([tg + K * h for K in range(k + 1, k + n + 1)],
                   (mid * copies)[j0:j0 + n], (end * copies)[j0:j0 + n],
                   (slope * copies)[j0:j0 + n])

    def _integrate_const(self, points, commit):
        """:meth:`_integrate` for constant f_fl and f_fv (F = c0 + c1 sin(w t)).

        The same RK4 step as :meth:`_rk4` with :func:`inverse_fitness_rate`,
        in one loop: the bulk of a mode 3 run, and the N-RM search's cost. ``points`` gives each
        step's end time and F at its midpoint and end (:meth:`_points`,
        :meth:`_grid_points`).
        """
        s = self.s
        fm, Tf, Tr = s["fit_min"], s["T_fat"], s["T_rec"]
        isfinite, rate = math.isfinite, inverse_fitness_rate
        tc, fit0, F0, dF0, d0 = s["tc"], s["fitc"], s["Fc"], s["dFc"], s["dfitc"]
        peak, exh, t_exh = s["peak"], s["exh"], s["t_exh"]
        scan = self._scan
        g0 = dF0 * fit0 - F0 * d0              # sign of da/dt at tc
        for t1, Fm, F1, dF1 in points:
            dt = t1 - tc
            half = 0.5 * dt
            # k2, k3, k4 and the end rate: eq. (17), a = F/fit held in [0, 1]
            k2 = rate(fit0 + half * d0, Fm, fm, Tf, Tr)
            k3 = rate(fit0 + half * k2, Fm, fm, Tf, Tr)
            k4 = rate(fit0 + dt * k3, F1, fm, Tf, Tr)
            fit1 = fit0 + dt / 6.0 * (d0 + 2.0 * k2 + 2.0 * k3 + k4)
            if not (fit1 > 0.0 and isfinite(fit1)):
                raise ModelError(f"numerical failure in mode 3 near t = "
                                 f"{s['t_start'] + tc + dt!r} s: fitness {fit1}")
            a1 = F1 / fit1
            d1 = rate(fit1, F1, fm, Tf, Tr)
            if a1 > peak:
                peak = a1
            g1 = dF1 * fit1 - F1 * d1          # sign of da/dt at t1
            if (g0 > 0.0 and g1 < 0.0) or (not exh and (a1 >= 1.0 or F0 >= fit0)):
                p, t_cross = scan(tc, dt, fit0, fit1, F0, F1, dF0, dF1, d0, d1, exh)
                if p > peak:
                    peak = p
                if t_cross is not None:
                    exh, t_exh = True, t_cross
            tc, fit0, F0, dF0, d0, g0 = t1, fit1, F1, dF1, d1, g1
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
        # The slack for the clock's rounding is at most a thousandth of a
        # grid step: with tc at most two grid steps behind (a checked state)
        # a step of H s commits at most H / h + 3 grid steps.
        slack = min(1e-9 * max(1.0, abs(t_end)), 1e-3 * h)
        n = int(math.floor((t_end + slack - tg) / h)) - k
        if n > 0:
            if s["const"] and "n_per" in s:
                self._integrate_const(self._grid_points(k, n), True)
            else:
                self._integrate(tg + (k + i) * h for i in range(1, n + 1))
            s["k"] = k + n

    def _lag_at(self, t):
        v, s = self.v, self.s
        c = s["M_resist"]
        b = -v["Theta_total"] * v["A1"] * v["Omega"] ** 2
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
        t = s["t"] - s["t_start"]                # local time
        mode = s["mode"]
        M_resist = load_moment(v["m"], v["r_load_eff"], v["g"]) + v["M_ext"]
        v["M_load"] = M_resist - v["M_ext"]
        if mode == INVERSE:
            fit, F, peak, exh, t_exh = self._inverse_outputs(t)
            phi, omega, alpha, _ = reference_motion(t, v["A0"], v["A1"], v["Omega"])
            a = F / fit
            v["phi"], v["omega"], v["alpha"], v["fit"] = phi, omega, alpha, fit
            v["f_fat"], v["a_req"], v["a_peak"] = F, a, max(peak, a)
            v["M_m"] = muscle_moment(v["M_max"], a, fit, self._fl(phi), self._fv(omega))
            v["M_meas"] = self._lag_at(t)
            v["M_stop"] = 0.0
            t_count = t_exh if exh else t
            v["reps"] = int(math.floor(t_count * v["Omega"] / TWO_PI + 1e-9))
        else:
            phi, omega, fit, M_meas = s["x"]
            a = v["a"]
            if mode == ISOMETRIC:
                M_m = self._isometric_gain() * a * fit
                v["M_stop"], v["alpha"] = -(M_m - M_resist), 0.0   # the lock holds
            else:
                M_m = muscle_moment(v["M_max"], a, fit, self._fl(phi), self._fv(omega))
                v["M_stop"], v["alpha"] = s["stop"], s["alpha"]
            v["phi"], v["omega"], v["fit"], v["M_meas"] = phi, omega, fit, M_meas
            v["M_m"], v["f_fat"], v["a_req"] = M_m, a * fit, a
            v["a_peak"] = s["peak"]
            exh, t_exh = s["exh"], s["t_exh"]
            v["reps"] = s["reps"]
        v["F_m"] = v["M_m"] / v["r_L"]
        v["exhausted"] = bool(exh)
        v["t_exhausted"] = s["t_start"] + t_exh if exh else NOT_EXHAUSTED
        v["valid"] = self.failed is None
