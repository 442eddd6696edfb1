"""The LumbarExtensor's checks of a saved FMU state (a second concept beside
the model in :mod:`nrm_lumbar_model`, which mixes this class in): the keys
that follow from the parameters, the bounds of the moments and the ranges
and consistency of the integrator state of each mode. SI units.
"""

import math

from nrm_fmi_common import ModelError, check_range
from nrm_lumbar_physics import load_moment

#: The LumbarExtensor's modes (its variable ``mode``).
DYNAMIC, ISOMETRIC, INVERSE = 1, 2, 3
#: Mode 1 refuses parameter sets that would need sub-steps below this [s].
MIN_SUBSTEP = 1e-4
#: An fmi2Integer holds at most this.
INT_MAX = 2 ** 31 - 1


class LumbarStateChecks:
    """State checks of :class:`nrm_lumbar_model.LumbarExtensorModel`."""

    STATE_FIXED = ("mode", "h", "n_per", "h1", "fit_min", "T_fat", "T_rec", "const",
                   "c0", "c1", "w", "M_resist", "m_in", "Mext_in", "t0")

    def _state_reference(self, ref, s):
        # Mode 3's segment constants follow from the inputs it began with.
        for name, key in (("m", "m_in"), ("M_ext", "Mext_in")):
            if key in s:
                try:
                    ref.v[name] = self._by_name[name].validate(s[key])
                except (ModelError, TypeError, ValueError) as e:
                    raise ModelError(f"FMU state: {key}: {e}") from None

    def _moment_bounds(self):
        """``(B_m, B_r)``: bounds [N.m] of |M_m| (any angle, velocity,
        activation and fitness: f_fl <= 1, |f_fv| <= |a0| + |a1| pi/2) and of
        |M_resist| (any allowed m and M_ext) for the state checks."""
        v = self.v
        fv = (abs(v["fv_a0"]) + abs(v["fv_a1"]) * 0.5 * math.pi if v["fv_curve"]
              else v["fv_bar"])
        m, M_ext = self._by_name["m"], self._by_name["M_ext"]
        B_r = load_moment(max(abs(m.lo), abs(m.hi)), v["r_load_eff"], v["g"]) + max(
            abs(M_ext.lo), abs(M_ext.hi))
        return v["M_max"] * fv, B_r

    def _check_state(self, s):
        v = self.v
        tl = s["tl"]
        late = tl + 1e-9 * max(1.0, tl)          # rounding of the clock
        fit_lo = v["fit_min"] * (1.0 - 1e-6)
        B_m, B_r = self._moment_bounds()
        if s["mode"] == INVERSE:
            h = s["h"]
            check_range("tc", s["tc"], 0.0, late, "s")
            check_range("tg", s["tg"], 0.0, s["tc"], "s")
            check_range("t_M", s["t_M"], 0.0, late, "s")
            if s["k"] < 0 or abs(s["tg"] + s["k"] * h - s["tc"]) > 1e-9 * max(1.0, tl):
                raise ModelError(f"FMU state: grid step k = {s['k']!r} does not match "
                                 f"tc = {s['tc']!r} s, tg = {s['tg']!r} s, h = {h!r} s")
            if tl - s["tc"] > 2.0 * h:
                raise ModelError(f"FMU state: the committed time tc = {s['tc']!r} s "
                                 f"lags the FMU time {tl!r} s by more than a grid step")
            check_range("fitc", s["fitc"], fit_lo, 1.0, "1")
            F, dF = self._F(s["tc"])
            d = self._rate(s["fitc"], s["Fc"])
            for key, x, want in (("Fc", s["Fc"], F), ("dFc", s["dFc"], dF),
                                 ("dfitc", s["dfitc"], d)):
                if abs(x - want) > 1e-6 * (1.0 + abs(want)):
                    raise ModelError(f"FMU state: {key} = {x!r} does not follow from "
                                     f"the state ({want!r})")
            # The sensor lags the true moment c + b sin(Omega t) of each
            # segment: |M| <= |M_resist| + Theta_total A1 Omega^2.
            b = v["Theta_total"] * v["A1"] * v["Omega"] ** 2
            check_range("M0", s["M0"], -(B_r + b), B_r + b, "N.m")
            # Not exhausted: a has stayed below 1 (reaching it is the
            # exhaustion), but for the start value before the first step.
            first = s["k"] == 0 and s["tc"] == s["tg"] and s["peak"] == s["Fc"] / s["fitc"]
            if not s["exh"] and not first:
                check_range("a_peak", s["peak"], -math.inf, 1.0 + 1e-9, "1")
            elif s["exh"]:
                check_range("a_peak", s["peak"], 1.0 - 1e-6, math.inf, "1")
        else:
            phi, omega, fit, _ = s["x"]
            if s["mode"] == ISOMETRIC and (phi, omega) != (v["phi0"], 0.0):
                raise ModelError(f"FMU state: the locked trunk is at phi = {phi!r} rad, "
                                 f"omega = {omega!r} rad/s, not phi0 = {v['phi0']!r} rad")
            check_range("phi", phi, v["phi_min"], v["phi_max"], "rad")
            lim = self._by_name["omega0"]
            check_range("omega", omega, lim.lo, lim.hi, "rad/s")
            check_range("fit", fit, fit_lo, 1.0, "1")
            check_range("a_peak", s["peak"], 0.0, 1.0, "1")
            # One repetition per RK4 sub-step at most; a step of H s takes
            # at most H / MIN_SUBSTEP + 1 of them.
            check_range("reps", s["reps"], 0, 0 if s["mode"] == ISOMETRIC else min(
                INT_MAX, s["n"] + int(tl / MIN_SUBSTEP)))
            # The sensor lags M_m (mode 1: through parabolas, whose values
            # stay within 1.25 times the bound of their three points).
            check_range("M_meas", s["x"][3], -2.0 * B_m, 2.0 * B_m, "N.m")
            check_range("M_stop", s["stop"], -(B_m + B_r), B_m + B_r, "N.m")
            check_range("alpha", s["alpha"], -(B_m + B_r) / v["Theta_total"],
                        (B_m + B_r) / v["Theta_total"], "rad/s2")
            if s["stop"] != 0.0 and (s["alpha"] != 0.0 or phi not in (v["phi_min"],
                                                                       v["phi_max"])):
                raise ModelError(f"FMU state: an end-stop moment {s['stop']!r} N.m needs "
                                 f"the trunk at a stop (phi = {phi!r} rad) and alpha = 0 "
                                 f"(alpha = {s['alpha']!r} rad/s2)")
            if s["sat_since"] is not None:
                check_range("sat_since", s["sat_since"], 0.0, late, "s")
        check_range("t_exhausted", s["t_exh"], 0.0, late, "s")
