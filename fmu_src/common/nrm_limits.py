"""The one table of allowed values of nrm (standard library only).

Every number nrm takes -- an FMU parameter or input, a field of
``nrm.subject.Subject``, a bound of the MVC fit, a command-line option, a
limit on the work of a command -- has one entry here: name, SI unit,
lower and upper bound (each open or closed), default, plausible range
(inside the allowed one: a value outside it is allowed but gives a
warning) and a description. The FMUs ship this file in their resources
and take their variables' ranges from it; ``nrm`` imports it from
``fmu_src`` for the Subject, the fit, the command line and the work
limits; ``tools/make_limits_docs.py`` writes it into the FMU
documentation and ``docs/limits.md``. So the ranges cannot drift apart.

Groups of entries:

* ``lumbar``: parameters and inputs of the LumbarExtensor FMU, by their
  FMU names (the TrainerDevice and ActivationController FMUs use the same
  entries for the quantities they share);
* ``trainer``: TrainerDevice parameters a command line option sets;
* ``fit``: the box of the MVC fit (eq. 14), physiological, narrower than
  the FMU's numerical one;
* ``options``: further command-line numbers (sampling, durations);
* ``work``: limits that keep every command under about 10 s and 1 GB on a
  two-core machine (measured worst cases in ``docs/limits.md``).
"""

import math
import numbers

INF = math.inf

#: Mode 3 of the LumbarExtensor integrates on at least this many grid steps
#: per repetition and per min(T_fat, T_rec) (nrm_lumbar_model's
#: GRID_PER_REPETITION and GRID_PER_TIME_CONSTANT; a test keeps them equal).
GRID_PER_REPETITION = 16
GRID_PER_TIME_CONSTANT = 20

# Table 2 of the paper, the one place of its rules (its constants -- A1,
# Omega, r_L, fl_bar, fv_bar, g -- are the defaults of their entries below).
#: T_rec = 10 T_fat (an FMU's T_rec = 0 means this).
T_REC_PER_T_FAT = 10.0
#: Theta = 0.26 m_P h_S^2: the trunk's inertia about the joint [kg.m2].
THETA_PER_M_P_H_S2 = 0.26
#: r_load = 0.22 h_S: the moment arm of the own load [m].
R_LOAD_PER_H_S = 0.22


def effective_T_rec(T_fat, T_rec):
    """The recovery time constant [s] an FMU uses: ``T_rec`` [s], or where
    it is 0, Table 2's ``T_REC_PER_T_FAT`` times ``T_fat`` [s]."""
    return T_rec if T_rec > 0.0 else T_REC_PER_T_FAT * T_fat


def table2_theta(m_P, h_S):
    """Table 2's trunk inertia 0.26 m_P h_S^2 [kg.m2] (body mass [kg],
    sitting shoulder height [m])."""
    return THETA_PER_M_P_H_S2 * m_P * h_S ** 2


def table2_r_load(h_S):
    """Table 2's moment arm of the own load 0.22 h_S [m] (h_S [m])."""
    return R_LOAD_PER_H_S * h_S


def _fmt(x):
    if x == INF:
        return "inf"
    if x == -INF:
        return "-inf"
    return f"{x:.6g}"


def shown(value):
    """A value as a message shows it: ``repr(value)``, but a numpy number as
    its number (``nan``, ``0.25``, ``True``: numpy 2 writes
    ``np.float64(nan)``), a numpy text as its text's repr (``'0.5'``, one
    line) and a whole number of more than 15 digits as its digit count
    (Python refuses to print ints of more than 4300 digits)."""
    if isinstance(value, numbers.Integral) and abs(value) >= 10 ** 15:
        digits = int(math.log10(abs(value))) + 1
        return f"{'-' if value < 0 else ''}<whole number of {digits} digits>"
    if type(value).__module__ == "numpy" and not getattr(value, "shape", ()):
        kind = getattr(getattr(value, "dtype", None), "kind", "")
        if kind and kind in "biufc":        # a number or a bool: as Python shows one
            return str(value)
        if kind and kind in "SU":           # a text: quoted, its newlines escaped
            return repr(value.item())
    return repr(value)


def is_number(value):
    """True for a real number: int, float, numpy's floats and integers;
    not bool (nor numpy's bool), not strings."""
    if type(value) is float or type(value) is int:     # the common case, without the ABCs
        return True
    return isinstance(value, numbers.Real) and not isinstance(value, bool) \
        and type(value).__name__ not in ("bool_", "bool")


def is_whole(value):
    """True for a whole number given as an integer type (int, numpy int)."""
    if type(value) is int:
        return True
    return is_number(value) and isinstance(value, numbers.Integral)


class Limit:
    """One entry of the table: the allowed and the plausible values of a
    quantity.

    ``lo``/``hi`` are the allowed bounds, ``open_lo``/``open_hi`` say
    whether the bound itself is excluded; ``plausible`` is ``(lo, hi)``
    (closed) inside them or None (every allowed value is plausible);
    ``integer`` entries take whole numbers only; ``zero_ok`` also allows 0
    (an FMU parameter whose 0 selects a value derived from others).
    """

    __slots__ = ("name", "unit", "lo", "hi", "open_lo", "open_hi", "default",
                 "plausible", "description", "group", "integer", "zero_ok")

    def __init__(self, name, unit, lo, hi, default, description, group,
                 open_lo=False, open_hi=False, plausible=None, integer=False,
                 zero_ok=False):
        self.name, self.unit, self.group = name, unit, group
        self.lo, self.hi = lo, hi
        self.open_lo, self.open_hi = open_lo, open_hi
        self.default, self.description = default, description
        self.plausible, self.integer, self.zero_ok = plausible, integer, zero_ok

    def unit_text(self):
        return "" if self.unit in ("1", "") else f" {self.unit}"

    def allowed(self, with_unit=True):
        """The allowed values as text, e.g. ``[0.01, 100000] s`` or
        ``whole numbers 1..1000``."""
        if self.integer:
            text = f"whole numbers {_fmt(self.lo)}..{_fmt(self.hi)}"
            return text
        left = "(" if self.open_lo or self.lo == -INF else "["
        right = ")" if self.open_hi or self.hi == INF else "]"
        text = f"{left}{_fmt(self.lo)}, {_fmt(self.hi)}{right}"
        if self.zero_ok:
            text = f"0 or {text}"
        return text + (self.unit_text() if with_unit else "")

    def plausible_text(self):
        if self.plausible is None:
            return ""
        lo, hi = self.plausible
        return f"[{_fmt(lo)}, {_fmt(hi)}]{self.unit_text()}"

    def contains(self, value):
        """Whether the number ``value`` is allowed (no type check); an
        integer too large for a float (10**400) is out of every range."""
        try:
            if not math.isfinite(value):
                return False
        except OverflowError:
            return False
        if self.zero_ok and value == 0:
            return True
        above = value > self.lo if self.open_lo else value >= self.lo
        below = value < self.hi if self.open_hi else value <= self.hi
        return above and below

    def check(self, value, name=None):
        """``value`` as float (int for integer entries); ValueError naming
        ``name`` (default: the entry's name) and the allowed values."""
        name = name or self.name
        given = value
        if self.integer:
            if not is_whole(value):
                raise ValueError(f"{name} = {shown(value)} is not a whole number; "
                                 f"allowed: {self.allowed()}")
            value = int(value)
        elif not is_number(value):
            raise ValueError(f"{name} = {shown(value)} is not a number; "
                             f"allowed: {self.allowed()}")
        else:
            try:
                value = float(value)
            except OverflowError:   # an int beyond the largest float
                value = math.inf if value > 0 else -math.inf
        if not self.contains(value):
            raise ValueError(f"{name} = {shown(given)}{self.unit_text()} is out of range; "
                             f"allowed: {self.allowed()}")
        return value

    def warning(self, value, name=None):
        """A warning text if the allowed ``value`` is outside the plausible
        range, else None."""
        if self.plausible is None or (self.zero_ok and value == 0):
            return None
        lo, hi = self.plausible
        if lo <= value <= hi:
            return None
        return (f"{name or self.name} = {value:g}{self.unit_text()} is implausible "
                f"(plausible: {self.plausible_text()}); check the input")

    def fmu_range(self):
        """Keyword arguments of an FMU ``Var``: lo, hi, open_lo, open_hi,
        zero_ok."""
        return dict(lo=self.lo, hi=self.hi, open_lo=self.open_lo,
                    open_hi=self.open_hi, zero_ok=self.zero_ok)


DEG = math.pi / 180.0
_H_S, _M_P = 0.68, 60.0
L, T, F, O, W = "lumbar", "trainer", "fit", "options", "work"

_ENTRIES = [
    # --- the subject (LumbarExtensor parameters; Subject's fields) -------
    Limit("M_max", "N.m", 1.0, 5000.0, 119.82,
          "Maximum isometric moment of the lumbar extensors", L,
          plausible=(30.0, 600.0)),
    Limit("fit_min", "1", 0.0, 1.0, 0.58,
          "Minimal fitness under sustained full activation, eq. (6)", L,
          open_lo=True, open_hi=True, plausible=(0.05, 0.95)),
    Limit("T_fat", "s", 0.01, 1e5, 6.99, "Fatigue time constant, eq. (6)", L,
          plausible=(1.0, 200.0)),
    Limit("T_rec", "s", 0.01, 1e6, 0.0,
          "Recovery time constant, eq. (6); 0: 10 T_fat (Table 2; FMU only; "
          "Subject overrides need a value)", L, plausible=(1.0, 2000.0), zero_ok=True),
    Limit("T_s", "s", 1e-6, 100.0, 0.11,
          "Time constant of the moment sensor, eq. (12)", L,
          plausible=(0.01, 1.0)),
    Limit("h_S", "m", 0.3, 1.5, _H_S,
          "Sitting shoulder height, seat to shoulder (Subject.shoulder_height)", L,
          plausible=(0.45, 0.9)),
    Limit("m_P", "kg", 10.0, 400.0, _M_P, "Body mass (Subject.body_mass)", L,
          plausible=(30.0, 200.0)),
    # --- further LumbarExtensor parameters -------------------------------
    Limit("r_L", "m", 0.005, 0.5, 0.065, "Moment arm of the lumbar extensors", L,
          plausible=(0.03, 0.12)),
    Limit("Theta", "kg.m2", 0.01, 500.0, 0.0,
          "Trunk inertia about the joint; 0: 0.26 m_P h_S^2 (FMU only; "
          "Subject overrides need a value)", L, zero_ok=True),
    Limit("Theta_device", "kg.m2", 0.0, 500.0, 0.0,
          "Device inertia reflected to the joint", L),
    Limit("r_load", "m", 0.01, 5.0, 0.0,
          "Moment arm of the own load; 0: 0.22 h_S (FMU only; Subject "
          "overrides need a value)", L, zero_ok=True),
    Limit("g", "m/s2", 0.0, 100.0, 9.81, "Gravitational acceleration", L,
          open_lo=True, plausible=(9.7, 9.9)),
    Limit("phi0", "rad", -math.pi, math.pi, 0.0,
          "Initial (mode 1) or locked (mode 2) extension angle", L),
    Limit("omega0", "rad/s", -100.0, 100.0, 0.0, "Initial angular velocity, mode 1", L),
    Limit("phi_min", "rad", -math.pi, math.pi, -0.7, "End stop in flexion", L),
    Limit("phi_max", "rad", -math.pi, math.pi, 0.7, "End stop in extension", L),
    Limit("A0", "rad", -math.pi, math.pi, 0.0, "Offset of the reference motion", L),
    Limit("A1", "rad", 0.0, math.pi, 20.0 * DEG,
          "Amplitude of the reference motion (Table 2: 20 deg)", L),
    Limit("Omega", "rad/s", 0.01, 50.0, math.pi / 2.0,
          "Angular frequency of the reference motion (Table 2: pi/2)", L,
          plausible=(0.2, 5.0)),
    Limit("rep_tolerance", "rad", 0.0, math.pi, 5.0 * DEG,
          "Mode 1: how near the range ends a repetition must come", L),
    Limit("fail_time", "s", 0.01, 100.0, 0.5,
          "Mode 1: full activation held this long without rising is failure", L),
    Limit("fl_bar", "1", 0.0, 1.0, 1.0,
          "Constant force-length factor (fl_curve = false)", L, open_lo=True),
    Limit("fv_bar", "1", 0.0, 1.0, 0.9,
          "Constant force-velocity factor (fv_curve = false)", L, open_lo=True),
    Limit("l0", "m", 0.01, 2.0, 0.12, "Muscle length at phi = 0, eq. (7)", L),
    Limit("l_opt", "m", 0.01, 2.0, 0.12, "Optimal muscle length, eq. (7)", L),
    Limit("epsilon", "1", 0.01, 10.0, 0.5, "Shape factor of eq. (7)", L),
    Limit("fv_a0", "1", -10.0, 10.0, 0.5, "Coefficient a0 of eq. (8)", L),
    Limit("fv_a1", "1", -10.0, 10.0, 2.0 / math.pi, "Coefficient a1 of eq. (8)", L),
    Limit("fv_a2", "1", -100.0, 100.0, -2.0, "Coefficient a2 of eq. (8)", L),
    Limit("fv_a3", "1", -100.0, 100.0, 1.0, "Coefficient a3 of eq. (8)", L),
    Limit("v_m", "m/s", 0.01, 100.0, 0.6, "Maximum contraction velocity, eq. (8)", L),
    Limit("dt_max", "s", 1e-4, 1.0, 0.01, "Largest RK4 step in mode 1", L),
    Limit("a", "1", 0.0, 1.0, 0.0, "Muscle activation (input)", L),
    Limit("m", "kg", 0.0, 1000.0, 0.0,
          "Training load (FMU input m; nrm invert --load, the N-RM search's "
          "heaviest load)", L),
    Limit("M_ext", "N.m", -1e5, 1e5, 0.0, "External moment from a coupled device", L),
    # --- TrainerDevice ---------------------------------------------------
    Limit("m_stack", "kg", 0.0, 500.0, 39.0,
          "Weight stack of the trainer (virtual-test/device-study --load, "
          "ssp export --stack-mass)", T),
    Limit("r0", "m", 0.01, 2.0, table2_r_load(_H_S), "Load arm of the cam at phi = 0", T),
    Limit("cam_slope", "1/rad", -20.0, 20.0, 0.0, "Relative slope of the cam", T),
    Limit("cam_curvature", "1/rad2", -50.0, 50.0, 0.0, "Relative curvature of the cam", T),
    Limit("F_coulomb", "N", 0.0, 1e4, 0.0, "Coulomb friction of the stack guide", T),
    Limit("c_visc", "N.s/m", 0.0, 1e4, 0.0, "Viscous friction of the stack guide", T),
    Limit("Theta_lever", "kg.m2", 0.0, 100.0, 0.0, "Inertia of lever and pad", T),
    # --- the MVC fit's box (eq. 14) --------------------------------------
    Limit("fit_M_max", "N.m", 1.0, 2000.0, 100.0, "MVC fit box: M_max", F),
    Limit("fit_T_s", "s", 0.005, 2.0, 0.1, "MVC fit box: T_s", F),
    Limit("fit_fit_min", "1", 0.05, 0.999, 0.5,
          "MVC fit box: fit_min (the paper's floor 0.05)", F),
    Limit("fit_T_fat", "s", 0.2, 500.0, 10.0, "MVC fit box: T_fat", F),
    Limit("recording_sample_interval", "s", 0.0, 0.1, None,
          "MVC recording: median sample interval (at least 10 Hz; a larger one "
          "is a time column in ms read as s)", F, open_lo=True),
    Limit("recording_duration", "s", 0.0, 600.0, None,
          "MVC recording: the detected contraction (an MVC lasts about 20 s)", F,
          open_lo=True),
    Limit("recording_bad_rows", "1", 0.0, 0.01, None,
          "MVC recording: share of data rows with a blank, text or non-finite "
          "cell that are dropped with a warning (more is an error)", F),
    Limit("recording_file_size", "B", 0.0, 64e6, None,
          "MVC recording: largest file read (a 20-min recording at 1 kHz is about 30 MB)",
          F),
    Limit("recording_value", "1", 0.0, 1e9, None,
          "MVC recording: largest magnitude of a time stamp or moment as written in the "
          "file (beyond it the column is not a time or a moment)", F),
    Limit("recording_contraction", "1", 1, 100, None,
          "MVC recording: which contraction of several to fit (--contraction K)", F,
          integer=True),
    Limit("filter_hz", "Hz", 0.0, 1e5, None,
          "MVC recording: the device's declared low-pass cut-off (--filter-hz), below "
          "half the sampling rate", F, open_lo=True),
    Limit("weight_step", "kg", 0.0, 50.0, None,
          "nrm prescribe --weight-step: the machine's smallest load increment (plates)", O,
          open_lo=True),
    # --- command-line numbers --------------------------------------------
    Limit("mvc_duration", "s", 0.0, 3600.0, 20.0, "nrm mvc emulate --duration", O,
          open_lo=True, plausible=(5.0, 120.0)),
    Limit("mvc_rate", "Hz", 0.0, 100000.0, 100.0, "nrm mvc emulate --rate", O,
          open_lo=True),
    Limit("mvc_noise", "N.m", 0.0, 1e4, 0.0, "nrm mvc emulate --noise (SD)", O),
    Limit("seed", "1", 0, 2 ** 32 - 1, None, "nrm mvc emulate --seed", O, integer=True),
    Limit("invert_interval", "s", 0.0, 10.0, 0.02, "nrm invert --interval", O,
          open_lo=True),
    Limit("percent_1rm", "%", 0.0, 100.0, None, "nrm prescribe --percent-1rm", O,
          open_lo=True),
    Limit("ssp_stop_time", "s", 0.0, 3000.0, None,
          "nrm ssp run --stop-time, and a run's simulated time (stop - start; "
          "with ssp_steps it bounds the work: 12000 rows, 300000 RK4 sub-steps)", W,
          open_lo=True),
    Limit("ssp_step", "s", 0.0, 10.0, None, "nrm ssp run --step", O, open_lo=True),
    Limit("virtual_step", "s", 0.0, 0.1, 0.01,
          "virtual-test/device-study --step (coupling step)", O, open_lo=True),
    Limit("rom_tolerance_deg", "deg", 0.0, 180.0, 5.0,
          "virtual-test/device-study --rom-tolerance", O),
    Limit("search_tolerance", "kg", 0.001, 1.0, 0.02,
          "virtual-test/device-study --tolerance (final bracket)", O),
    # --- work limits -----------------------------------------------------
    Limit("reps", "1", 1, 1000, 10,
          "Repetitions N (predict, invert, ssp export, virtual-test "
          "--find-nrm, device-study --reps)", W, integer=True, plausible=(1, 30)),
    Limit("fmu_run_time", "s", 0.0, 1e7, None,
          "Simulated time of one FMU run from its start time (all three FMUs; "
          "fmi2DoStep past it and FMU states beyond it are refused)", W),
    Limit("fmu_steps", "1", 0, 10 ** 9, None,
          "Communication steps of one FMU run (fmi2DoStep beyond it and FMU states "
          "counting more are refused)", W, integer=True),
    Limit("fmu_grid_steps", "1", 1, 10 ** 6, None,
          "LumbarExtensor mode 3: grid steps of one fmi2DoStep (one step of "
          "h s takes about h / grid step of them; a longer step is refused)", W,
          integer=True),
    Limit("simulation_steps", "1", 1, 200000, None,
          "Grid steps of one inverse run: N max(16, ceil(20 (2 pi/Omega) / "
          "min(T_fat, T_rec))); the N-RM search runs a few", W, integer=True),
    Limit("curve_max_reps", "1", 3, 200, 12, "nrm curve --max-reps", W, integer=True),
    Limit("curve_steps", "1", 1, 500000, None,
          "Grid steps of all the runs' N in nrm curve: sum over N = 1..max of "
          "N max(16, ...)", W, integer=True),
    Limit("invert_samples", "1", 1, 100000, None,
          "Output samples of nrm invert: N (2 pi/Omega) / --interval", W, integer=True),
    Limit("mvc_samples", "1", 8, 100000, 2000,
          "Samples of nrm mvc emulate: --duration x --rate", W, integer=True),
    Limit("ssp_steps", "1", 1, 12000, None,
          "Communication steps (CSV rows) of nrm ssp run: (stop - start) / step "
          "(the packages' 60 s at 5 ms)", W, integer=True),
    Limit("prescribe_max_reps", "1", 1, 100, 100,
          "nrm prescribe: largest N of a table (--reps) and of the --percent-1rm search",
          W, integer=True),
    Limit("prescribe_rows", "1", 1, 40, None, "nrm prescribe: rows of one table", W,
          integer=True),
    Limit("prescribe_steps", "1", 1, 400000, None,
          "Grid steps of nrm prescribe's simulated N-RM searches: sum over the searches "
          "of N max(16, ...) (the 1-RM; per row 1, or 9 with an MVC fit's interval; "
          "--percent-1rm: its bisection and 5 rows, counted at the largest N)", W,
          integer=True),
    Limit("virtual_max_reps", "1", 1, 1000, 30,
          "virtual-test/device-study --max-reps (end of a set)", W, integer=True),
    Limit("virtual_set_steps", "1", 1, 20000, None,
          "Coupling steps of one virtual set: repetitions x (2 pi/Omega) / --step "
          "(virtual-test, device-study)", W, integer=True),
    Limit("device_count", "1", 1, 50, None, "device-study: values per --vary", W,
          integer=True),
    Limit("device_points", "1", 1, 200, None, "device-study: grid points in all", W,
          integer=True),
    # --- nrm batch (nrm.frontends.batch; its MAX_* constants are these) ---
    Limit("batch_subjects", "1", 1, 100_000, None,
          "nrm batch: subjects (rows) of one cohort", W, integer=True),
    Limit("batch_reps", "1", 1, 200, 10,
          "nrm batch --reps: each N of 10, 1-20 or 5,10,12-15; each subject's "
          "simulated runs also within simulation_steps (else that row is an error)",
          W, integer=True),
    Limit("batch_rows", "1", 1, 1_000_000, None,
          "nrm batch: result rows, subjects x values of N (the API returns them "
          "all, about 200 bytes each)", W, integer=True),
    Limit("batch_workers", "1", 0, 256, None,
          "nrm batch --workers: worker processes of the local cluster (0: in the "
          "command's own process)", O, integer=True),
    Limit("scheduler_timeout", "s", 0.0, 3600.0, 10.0,
          "nrm batch --scheduler-timeout: wait for the scheduler to answer and "
          "to have a worker", O, open_lo=True),
]

LIMITS = {e.name: e for e in _ENTRIES}

#: Subject field -> table entry.
SUBJECT_FIELDS = {"M_max": "M_max", "T_fat": "T_fat", "fit_min": "fit_min",
                  "T_s": "T_s", "shoulder_height": "h_S", "body_mass": "m_P"}


def limit(name):
    """The entry ``name``; KeyError naming the entries if unknown."""
    try:
        return LIMITS[name]
    except KeyError:
        raise KeyError(f"no limit {name!r}; entries: {', '.join(LIMITS)}") from None


def fmu_range(name):
    """The ``Var`` range keywords of entry ``name`` (for the FMU tables)."""
    return limit(name).fmu_range()


def default(name):
    """The default of entry ``name``: the start value of the FMU variable
    of that name (the models take it from here, never type it again)."""
    return limit(name).default


def check(name, value, label=None):
    """``limit(name).check(value, label)``."""
    return limit(name).check(value, label)


def steps_per_repetition(Omega, T_fat, T_rec):
    """Mode 3 grid steps per repetition (the FMU's rule; ``T_rec`` = 0 is
    10 T_fat)."""
    period = 2.0 * math.pi / Omega
    return max(GRID_PER_REPETITION, math.ceil(
        period * GRID_PER_TIME_CONSTANT / min(T_fat, effective_T_rec(T_fat, T_rec))))


#: The FMU parameters Table 2 fixes as constants (their entries' defaults).
TABLE2_CONSTANTS = ("r_L", "A1", "Omega", "fl_bar", "fv_bar", "g")


def table2_parameters(T_fat, h_S, m_P):
    """Table 2 for a subject: ``T_rec`` = 10 T_fat [s], ``Theta`` = 0.26 m_P
    h_S^2 [kg.m2], ``r_load`` = 0.22 h_S [m] and the constants
    :data:`TABLE2_CONSTANTS` (r_L [m], A1 [rad], Omega [rad/s], fl_bar,
    fv_bar, g [m/s2])."""
    p = {"T_rec": T_REC_PER_T_FAT * T_fat, "Theta": table2_theta(m_P, h_S),
         "r_load": table2_r_load(h_S)}
    p.update({name: default(name) for name in TABLE2_CONSTANTS})
    return p
