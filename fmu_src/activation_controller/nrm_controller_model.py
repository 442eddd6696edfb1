"""The ActivationController model: variables, validation and stepping.

The controller stands in for the patient's motor control. It produces the
muscle activation a(t) in [0, 1] that makes the trunk follow the exercise
motion ``phi_ref = A0 + A1 sin(Omega (t - t_start))`` (eq. 15):
feed-forward from its own nominal model of the subject plus PD feedback on
the measured ``phi`` and ``omega`` (never on the true fitness)::

    D     = M_max fl_bar fv_bar fit_est
    a_ff  = (Theta alpha_ref + M_resist) / D                  eq. (16), (18)
    a     = clip(a_ff + Theta (omega_n^2 (phi_ref - phi)
                 + 2 zeta omega_n (omega_ref - omega)) / D, 0, 1)

``fit_est`` integrates eq. (6) with the nominal parameters and the
controller's own output ``a``, held over each communication step (exact
exponential). The set ends by the criterion ``stop`` (1 saturation: a_ff
reaches 1, found exactly between communication points for the held
M_resist, or the unclipped command a_ff + a_fb reaches 1 at a communication
point; 2 rom: the trunk misses the range of motion, communication steps at
most a quarter period), after which a = 0.

The measured motion enters through fmi2DoStep only, so no master's order
changes the result (the set ends at the same step in a master that hands
values over after all FMUs stepped, libcosim's and Ecos', and in one that
sets them in the order of the declared feedthrough, nrm's): the step from
t to t + h holds the ``phi`` and ``omega`` measured at t, and at its end
the controller predicts the motion at t + h with its nominal model and the
activation it held (phi + omega h + alpha h^2 / 2, omega + alpha h) and
takes the PD term from that prediction. ``a`` at t + h is then known
before the measurement of t + h arrives; only the load moment
``M_resist`` acts at once (``a``, ``a_ff`` and the end of the set are
re-evaluated when it is set). Before the first step the command is the
control law for the motion measured at the start (the inputs set in
initialization; InitialUnknowns depend on every input). Physics (eq. 6, 15, 16) from
the LumbarExtensor's :mod:`nrm_lumbar_physics`, shipped with this FMU.
"""

import math

from nrm_limits import effective_T_rec, table2_theta
from nrm_limits import default as _default, fmu_range as _range, limit as _limit
from nrm_fmi_common import ModelBase, ModelError, Var, check_range
from nrm_lumbar_physics import (
    TWO_PI, isometric_fitness, reference_motion, regula_falsi, required_f_fat,
    trunk_acceleration,
)

SATURATION, ROM = 1, 2
STOPS = {SATURATION: "saturation", ROM: "rom"}
RUNNING = 0
#: t_over until the set is over [s].
NOT_OVER = -1.0
#: The scan for a_ff's peak and its first crossing of 1 over a step uses
#: sub-intervals no longer than this many radians of the reference motion
#: (or of the fitness time constant).
SCAN_ANGLE = 0.25
DEG = math.pi / 180.0
_H_S, _M_P = _default("h_S"), _default("m_P")

P, I, O = "parameter", "input", "output"
VARIABLES = [
    Var("A0", P, "Real", _default("A0"), "rad",
        "Offset of the reference motion phi_ref = A0 + A1 sin(Omega (t - t_start))",
        **_range("A0")),
    Var("A1", P, "Real", _default("A1"), "rad",
        "Amplitude of the reference motion (Table 2: 20 deg)", **_range("A1")),
    Var("Omega", P, "Real", _default("Omega"), "rad/s",
        "Angular frequency of the reference motion (Table 2: pi/2, a 4 s "
        "repetition)", **_range("Omega")),
    Var("M_max", P, "Real", _default("M_max"), "N.m",
        "Nominal maximum isometric moment of the subject", **_range("M_max")),
    Var("fit_min", P, "Real", _default("fit_min"), "1", "Nominal minimal fitness, eq. (6)",
        **_range("fit_min")),
    Var("T_fat", P, "Real", _default("T_fat"), "s", "Nominal fatigue time constant, eq. (6)",
        **_range("T_fat")),
    Var("T_rec", P, "Real", _default("T_rec"), "s",
        "Nominal recovery time constant, eq. (6); 0: 10 T_fat (Table 2), see T_rec_eff",
        **_range("T_rec")),
    Var("Theta", P, "Real", table2_theta(_M_P, _H_S), "kg.m2",
        "Nominal total inertia the muscle moves besides what M_resist "
        "carries: the trunk's (default 0.26 m_P h_S^2 for 60 kg, 0.68 m) plus "
        "LumbarExtensor.Theta_device; not a trainer inertia already in M_resist",
        lo=_limit("Theta").lo, hi=_limit("Theta").hi),
    Var("fl_bar", P, "Real", _default("fl_bar"), "1", "Nominal force-length factor (Table 2)",
        **_range("fl_bar")),
    Var("fv_bar", P, "Real", _default("fv_bar"), "1", "Nominal force-velocity factor (Table 2)",
        **_range("fv_bar")),
    Var("omega_n", P, "Real", 6.0, "rad/s",
        "Natural frequency of the PD feedback (0: feed-forward only)",
        lo=0.0, hi=1000.0),
    Var("zeta", P, "Real", 1.0, "1", "Damping ratio of the PD feedback",
        lo=0.0, hi=100.0),
    Var("stop", P, "Integer", SATURATION, "1",
        "End of the set: 1 saturation (a_ff reaches 1, the paper's "
        "criterion, or the unclipped command a_ff + PD feedback does), 2 rom "
        "(the trunk misses the range by more than rom_tolerance, the "
        "therapist's; steps at most a quarter period) [1]", lo=1, hi=2,
        choices=STOPS),
    Var("rom_tolerance", P, "Real", 5.0 * DEG, "rad",
        "stop = rom: how far the trunk may stay below A0 + A1 at the top and "
        "sink below A0 - A1", lo=0.0, hi=math.pi),
    Var("phi", I, "Real", 0.0, "rad", "Measured trunk extension angle",
        lo=-math.pi, hi=math.pi),
    Var("omega", I, "Real", 0.0, "rad/s", "Measured trunk angular velocity",
        **_range("omega0")),
    Var("M_resist", I, "Real", 0.0, "N.m",
        "Load moment the device applies (TrainerDevice.M_load, or r_load m g); "
        "positive flexes the trunk (the range of LumbarExtensor.M_ext)",
        **_range("M_ext")),
    Var("a", O, "Real", 0.0, "1",
        "Activation command in [0, 1] (0 after the set is over); its PD term "
        "from the motion measured at the previous communication point, "
        "predicted to this one", dependencies=("M_resist",)),
    Var("a_ff", O, "Real", 0.0, "1",
        "Feed-forward activation the reference motion needs, eq. (16)/(18) "
        "with fit_est (not clipped)", dependencies=("M_resist",)),
    Var("a_ff_peak", O, "Real", 0.0, "1",
        "Running peak of a_ff from the start until the set is over, "
        "including peaks between communication points", dependencies=("M_resist",)),
    Var("phi_ref", O, "Real", 0.0, "rad", "Reference angle, eq. (15)"),
    Var("omega_ref", O, "Real", 0.0, "rad/s", "Reference angular velocity"),
    Var("alpha_ref", O, "Real", 0.0, "rad/s2", "Reference angular acceleration"),
    Var("fit_est", O, "Real", 1.0, "1",
        "The controller's estimate of the fitness: eq. (6) with the nominal "
        "parameters and its own output a", lo=0.0, hi=1.0),
    Var("reps", O, "Integer", 0, "1",
        "Repetitions of 2 pi/Omega completed before the end of the set "
        "(stop = rom: those whose top was reached) [1]",
        dependencies=("M_resist",)),
    Var("set_over", O, "Boolean", False, "1",
        "The set is over (a = 0 from then on) [1]",
        dependencies=("M_resist",)),
    Var("stop_cause", O, "Integer", RUNNING, "1",
        "0 running, 1 saturation, 2 rom [1]", dependencies=("M_resist",)),
    Var("t_over", O, "Real", NOT_OVER, "s",
        "Time the set ended (host clock); -1 while running",
        dependencies=("M_resist",)),
    Var("valid", O, "Boolean", True, "1",
        "false from any rejected call until fmi2Reset; the Real outputs are "
        "then NaN, reps and stop_cause -1 [1]"),
    # Last, so that the value references of the variables before stay as they were.
    Var("T_rec_eff", "calculated", "Real",
        effective_T_rec(_default("T_fat"), _default("T_rec")), "s",
        "Nominal recovery time constant used: T_rec, or 10 T_fat (Table 2)"),
]


def _close(t, x):
    """Tolerance for comparing the local time ``t`` with a point ``x`` [s]
    of the reference motion (communication points accumulate rounding)."""
    return 1e-9 * max(1.0, abs(t), abs(x))


class ActivationControllerModel(ModelBase):
    """State machine of the FMU: values, initialization and stepping.

    ``self.v`` holds every variable's value, ``self.s`` the committed state
    at the current communication point (plain data: FMU state handling
    saves and restores both as a dict).
    """

    VARIABLES = VARIABLES

    def _after_set(self, var):
        if var.kind == P:
            self.v["T_rec_eff"] = effective_T_rec(self.v["T_fat"], self.v["T_rec"])
        if self.initialized and var.kind == I:
            self._publish()

    # --- the model -------------------------------------------------------

    def _gain(self):
        v = self.v
        return v["M_max"] * v["fl_bar"] * v["fv_bar"]

    def _F(self, t, M_resist):
        """Required f_fat (eq. 16) along the reference at local ``t`` and
        its time derivative [1/s]."""
        v = self.v
        _, _, alpha, jerk = reference_motion(t, v["A0"], v["A1"], v["Omega"])
        G = self._gain()
        return (required_f_fat(alpha, M_resist, v["Theta"], v["M_max"],
                               v["fl_bar"], v["fv_bar"]), v["Theta"] * jerk / G)

    def _rising_window(self, k):
        """Local times [start, end] of repetition k's rising half (1-based):
        from the reference's bottom before its top to the top, clipped at 0."""
        T = TWO_PI / self.v["Omega"]
        end = (k - 1) * T + 0.25 * T
        return max(0.0, end - 0.5 * T), end

    def _rom_sample(self, t, phi, rom):
        """Account the sample ``phi`` at local ``t`` for stop = rom.

        ``rom`` = [k, hit, tops] (current window, its top reached, tops
        reached so far) is updated in place. Returns the local time at which
        the set is over, or None.
        """
        v = self.v
        if phi < v["A0"] - v["A1"] - v["rom_tolerance"]:
            return t                            # the trunk sinks below the range
        if phi > v["A0"] + v["A1"] + v["rom_tolerance"]:
            return t                            # or leaves it upwards (a load too
                                                # light to control, stuck on a stop)
        top = v["A0"] + v["A1"] - v["rom_tolerance"]
        while True:
            start, end = self._rising_window(rom[0])
            if t < start - _close(t, start):
                return None
            if phi >= top:
                rom[1] = True
            if t < end - _close(t, end):
                return None
            # First communication point at or after the top's time: judged.
            if not rom[1]:
                return t
            rom[0], rom[1], rom[2] = rom[0] + 1, False, rom[2] + 1

    def _evaluate(self, t, commit):
        """Outputs at local ``t`` for the inputs set now; with ``commit``
        the end of the set and the rom bookkeeping become part of the state."""
        v, s = self.v, self.s
        phi_r, omega_r, alpha_r, _ = reference_motion(t, v["A0"], v["A1"], v["Omega"])
        fit = s["fit"]
        M = v["M_resist"]
        D = self._gain() * fit
        a_ff = self._F(t, M)[0] / fit
        over, cause, t_over = s["over"], s["cause"], s["t_over"]
        rom = list(s["rom"])
        peak = s["peak"]
        # Until the first step: the motion the initialization set (frozen at
        # fmi2ExitInitializationMode, so that a depends on M_resist only, as
        # declared); then the prediction of the last step.
        feedback = s["feedback"]
        command = a_ff + feedback / D               # not clipped
        if not over:
            peak = max(peak, a_ff)
            if v["stop"] == SATURATION:
                # The nominal model's need (a_ff) or the measured motion's
                # (the PD term on top) reaches the full activation.
                if a_ff >= 1.0 or command >= 1.0:
                    over, cause, t_over = True, SATURATION, t
        a = 0.0 if over else min(max(command, 0.0), 1.0)
        if commit and not over and v["stop"] == ROM:
            # The sample measured now ends the set from the next step on
            # (the command of this step is already out).
            end = self._rom_sample(t, v["phi"], rom)
            if end is not None:
                over, cause, t_over = True, ROM, end
        if commit:
            s["over"], s["cause"], s["t_over"] = over, cause, t_over
            s["rom"], s["peak"] = rom, peak
        t_count = t_over if over else t
        reps = int(math.floor(t_count * v["Omega"] / TWO_PI + 1e-9))
        if v["stop"] == ROM:
            reps = min(reps, rom[2])
        v.update(a=a, a_ff=a_ff, a_ff_peak=peak, phi_ref=phi_r, omega_ref=omega_r,
                 alpha_ref=alpha_r, fit_est=fit, reps=reps, set_over=over,
                 stop_cause=cause,
                 t_over=s["t_start"] + t_over if over else NOT_OVER,
                 valid=self.failed is None)
        return a

    def _scan(self, t0, h, a, M, crossing):
        """Peak of a_ff on [t0, t0 + h] and, with ``crossing``, the first
        time it reaches 1 (the scan ends there), for the input M_resist =
        ``M`` and the activation ``a`` held (fit_est exact). Returns
        ``(peak, t_cross or None)``."""
        v, s = self.v, self.s
        k, fit_inf = isometric_fitness(a, v["fit_min"], v["T_fat"], v["T_rec_eff"])
        f0 = s["fit"]

        def fit(t):
            e = (f0 - fit_inf) * math.exp(-k * (t - t0))
            return fit_inf + e, -k * e

        def ratio(t):
            F = self._F(t, M)[0]
            return F / fit(t)[0]

        def slope(t):                       # sign of d a_ff / dt
            F, dF = self._F(t, M)
            f, df = fit(t)
            return dF * f - F * df

        def excess(t):                      # a_ff - 1, times fit
            return self._F(t, M)[0] - fit(t)[0]

        n = max(1, math.ceil(h * max(v["Omega"], k) / SCAN_ANGLE))
        peak = -math.inf
        u0, p0, r0 = t0, slope(t0), ratio(t0)
        for i in range(1, n + 1):
            u1 = t0 + h * i / n
            p1, r1 = slope(u1), ratio(u1)
            best, at = (r0, u0) if r0 >= r1 else (r1, u1)
            if p0 > 0.0 and p1 < 0.0:       # interior maximum
                um = regula_falsi(slope, u0, u1, p0, p1)
                rm = ratio(um)
                if rm > best:
                    best, at = rm, um
            if crossing and best >= 1.0:
                # a_ff rises to ``best`` at ``at`` (one maximum per
                # sub-interval): it crosses 1 once before.
                e0 = excess(u0)
                if e0 >= 0.0:
                    return max(peak, r0), u0
                tc = regula_falsi(excess, u0, at, e0, excess(at))
                return max(peak, 1.0), tc
            peak = max(peak, best)
            u0, p0, r0 = u1, p1, r1
        return peak, None

    # --- initialization and stepping -------------------------------------

    def _initialize(self):
        self.v["T_rec_eff"] = effective_T_rec(self.v["T_fat"], self.v["T_rec"])
        self.s.update(fit=1.0, over=False, cause=RUNNING, t_over=0.0,
                      rom=[1, False, 0], peak=-math.inf,
                      feedback=self._feedback(0.0, self.v["phi"], self.v["omega"]))

    def _feedback(self, t, phi, omega):
        """The PD term [N.m] at local ``t`` for the trunk at ``phi`` [rad],
        ``omega`` [rad/s]."""
        v = self.v
        wn = v["omega_n"]
        phi_r, omega_r, _, _ = reference_motion(t, v["A0"], v["A1"], v["Omega"])
        return v["Theta"] * (wn * wn * (phi_r - phi) + 2.0 * v["zeta"] * wn * (omega_r - omega))

    def _predicted_feedback(self, tl, h, a, fit):
        """The PD term [N.m] at local ``tl + h`` for the motion measured at
        ``tl`` (the inputs held over the step), carried to ``tl + h`` by the
        nominal model with the activation ``a`` held and the fitness ``fit``
        at ``tl``: Theta alpha = M_max fl_bar fv_bar fit a - M_resist."""
        v = self.v
        alpha = trunk_acceleration(self._gain() * fit * a, v["M_resist"], 0.0, v["Theta"])
        return self._feedback(tl + h, v["phi"] + v["omega"] * h + 0.5 * alpha * h * h,
                              v["omega"] + alpha * h)

    def _advance(self, tl, h):
        v, s = self.v, self.s
        quarter = 0.25 * TWO_PI / v["Omega"]
        if v["stop"] == ROM and h > quarter + _close(h, quarter):
            # A sample judges the window it closes only: with longer steps
            # one sample would stand for the tops of several repetitions.
            raise ModelError(f"communication step {h!r} s is longer than a quarter "
                             f"period of the reference ({quarter:g} s) allowed with "
                             f"stop = rom (the range is judged at the communication "
                             f"points)")
        a = self._evaluate(tl, commit=True)
        fit_tl = s["fit"]
        if h > 0.0:
            s["feedback"] = self._predicted_feedback(tl, h, a, fit_tl)
            if not s["over"]:
                peak, t_cross = self._scan(tl, h, a, v["M_resist"],
                                           v["stop"] == SATURATION)
                s["peak"] = max(s["peak"], peak)
                if t_cross is not None:
                    s["over"], s["cause"], s["t_over"] = True, SATURATION, t_cross
            k, fit_inf = isometric_fitness(a, v["fit_min"], v["T_fat"], v["T_rec_eff"])
            s["fit"] = fit_inf + (s["fit"] - fit_inf) * math.exp(-k * h)

    def _publish(self):
        s = self.s
        self._evaluate(s["tl"], commit=False)

    # --- state checks ----------------------------------------------------

    def _check_state(self, s):
        v = self.v
        tl = s["tl"]
        check_range("fit_est", s["fit"], v["fit_min"] * (1.0 - 1e-6), 1.0, "1")
        if s["cause"] not in (RUNNING, SATURATION, ROM) or s["over"] != (s["cause"] != RUNNING):
            raise ModelError(f"FMU state: stop_cause = {s['cause']!r} with set_over = "
                             f"{s['over']!r} is not allowed")
        check_range("t_over", s["t_over"], 0.0, tl + 1e-9 * max(1.0, tl), "s")
        k, hit, tops = s["rom"]
        if type(hit) is not bool or k < 1 or not 0 <= tops < k:
            raise ModelError(f"FMU state: rom = {s['rom']!r} is not [window >= 1, "
                             "top reached, tops < window]")
        if v["stop"] == SATURATION and s["rom"] != [1, False, 0]:
            raise ModelError(f"FMU state: rom = {s['rom']!r} with stop = saturation")
        if v["stop"] == ROM and not s["over"]:
            windows = tl * v["Omega"] / TWO_PI
            check_range("rom window", k, windows - 3.0, windows + 3.0)
        # a_ff = (Theta alpha + M_resist) / (M_max fl_bar fv_bar fit_est) for
        # any allowed M_resist; -inf (None) until the first step.
        lim = self._by_name["M_resist"]
        bound = ((v["Theta"] * v["A1"] * v["Omega"] ** 2 + max(abs(lim.lo), abs(lim.hi)))
                 / (self._gain() * v["fit_min"] * (1.0 - 1e-6)))
        if s["peak"] == -math.inf and s["n"] == 0:
            return
        check_range("a_ff_peak", s["peak"], -bound, bound, "1")

    # --- state handling --------------------------------------------------

    def _state_out(self, s):
        s = super()._state_out(s)
        if s.get("peak") == -math.inf:
            s["peak"] = None                    # JSON has no infinity
        return s

    def _state_in(self, s):
        s = super()._state_in(s)
        if "peak" in s and s["peak"] is None:
            s["peak"] = -math.inf
        return s


