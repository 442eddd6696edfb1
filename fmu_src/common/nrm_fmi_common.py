"""FMI plumbing shared by every nrm FMU: variables, validation, the model base.

Each FMU of the project (LumbarExtensor, TrainerDevice,
ActivationController) is a plain-Python model class plus a thin
pythonfmu slave. What they have in common lives here, once, using only the
standard library and pythonfmu (which every FMU ships in its resources; only
:mod:`nrm_fmi_slave` imports it):

* :class:`Var`, one row of an FMU's table of allowed values (name, kind,
  type, default, SI unit, bounds, description) with its validation;
* :class:`ModelError`, the error every model raises for a rejected value;
* :class:`ModelBase`, the values, validity, clock and FMU state every
  model shares;
* the pythonfmu adapter :class:`nrm_fmi_slave.ModelSlave`: registers the variables of a
  model's table, turns every problem into a logged fmi2Error (never an
  exception out of a call), makes the instance invalid until reset (or a
  valid state is restored) after a rejected call (the model's Real
  outputs are NaN then), passes the start time, handles FMU state (checked
  like input when restored or deserialized), checks the GUID and writes a
  model description with units, bounds, output dependencies and
  InitialUnknowns.

A model used with :class:`ModelSlave` provides ``reset()``,
``set(name, value)``, ``value(name)``, ``invalidate(why)``,
``initialize(t_start)``, ``step(t, h)``, ``get_state()``,
``set_state(state)`` and the attribute ``initialized``.
"""

import copy
import hashlib
import math
import os
import uuid

from nrm_limits import limit as _limit

#: The longest simulated time of one run [s] and the most communication
#: steps (the table's fmu_run_time and fmu_steps): fmi2DoStep refuses to go
#: past them, and so a saved state within them is all a state can hold.
MAX_RUN_TIME = _limit("fmu_run_time").hi
MAX_STEPS = _limit("fmu_steps").hi

INF = math.inf
#: Serialized FMU states begin with these bytes and the format version.
START_TIMES = "[0, inf) s (-1 is the time outputs' \"not yet\")"
#: Values within this many ulps of a closed bound are taken as the bound.
CLAMP_ULPS = 4


class ModelError(Exception):
    """An invalid setting or a numerical failure; the message names it."""


def fmt_bound(x):
    """A bound for a message: short, exact for the usual round numbers."""
    if x == INF:
        return "inf"
    if x == -INF:
        return "-inf"
    return f"{x:.6g}"


class Var:
    """One FMU variable: name, kind, type, default, unit, bounds, text.

    ``kind`` is ``"parameter"``, ``"calculated"`` (a calculated parameter),
    ``"input"`` or ``"output"``; ``type`` is ``"Real"``, ``"Integer"`` or
    ``"Boolean"``. ``lo``/``hi`` are the allowed bounds; ``open_lo`` /
    ``open_hi`` say whether the bound itself is excluded; ``zero_ok``
    allows the value 0 besides ``[lo, hi]`` (0 selects a value derived from
    other parameters); ``choices`` maps the allowed Integer values to their
    names. ``dependencies`` (outputs only) names the inputs the output
    depends on directly at a communication point (default: none).
    """

    __slots__ = ("name", "kind", "type", "default", "unit", "lo", "hi",
                 "open_lo", "open_hi", "zero_ok", "choices", "description",
                 "dependencies")

    def __init__(self, name, kind, vtype, default, unit, description,
                 lo=-INF, hi=INF, open_lo=False, open_hi=False, zero_ok=False,
                 choices=None, dependencies=()):
        self.name = name
        self.kind = kind
        self.type = vtype
        self.default = default
        self.unit = unit
        self.lo, self.hi = lo, hi
        self.open_lo, self.open_hi = open_lo, open_hi
        self.zero_ok = zero_ok
        self.choices = choices
        self.description = description
        self.dependencies = tuple(dependencies)

    def allowed(self):
        """Human-readable allowed values, e.g. ``(0, 1)`` or ``0 or [0.01, 500]``."""
        if self.type == "Boolean":
            return "true or false"
        if self.choices:
            names = [f"{k} ({v})" for k, v in sorted(self.choices.items())]
            return ", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else names[0]
        left = "(" if self.open_lo or self.lo == -INF else "["
        right = ")" if self.open_hi or self.hi == INF else "]"
        text = f"{left}{fmt_bound(self.lo)}, {fmt_bound(self.hi)}{right}"
        return f"0 or {text}" if self.zero_ok else text

    def unit_text(self):
        return "" if self.unit == "1" else f" {self.unit}"

    def validate(self, value):
        """The value to store for ``value``; raise ModelError if not allowed.

        Values within ``CLAMP_ULPS`` ulps of a closed bound (relative to
        max(1, |bound|)) are taken as the bound: a controller's 1 + 2e-16
        is an activation of 1.
        """
        if self.type == "Boolean":
            return bool(value)
        unit = self.unit_text()
        if self.type == "Integer":
            value = int(value)
            if self.choices and value not in self.choices:
                raise ModelError(f"{self.name} = {value!r} is unknown; "
                                 f"allowed: {self.allowed()}")
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ModelError(f"{self.name} = {value!r} is not a finite number; "
                                 f"allowed: {self.allowed()}{unit}")
            if self.zero_ok and value == 0.0:
                return 0.0
            lo, hi = self.lo, self.hi
            if not self.open_lo and math.isfinite(lo) and value < lo:
                if lo - value <= CLAMP_ULPS * math.ulp(max(1.0, abs(lo))):
                    value = lo
            if not self.open_hi and math.isfinite(hi) and value > hi:
                if value - hi <= CLAMP_ULPS * math.ulp(max(1.0, abs(hi))):
                    value = hi
        too_low = value < self.lo or (self.open_lo and value == self.lo)
        too_high = value > self.hi or (self.open_hi and value == self.hi)
        if too_low or too_high:
            raise ModelError(f"{self.name} = {value!r}{unit} is out of range; "
                             f"allowed: {self.allowed()}{unit}")
        return value


def module_guid(name, module_files, salt=""):
    """GUID of an FMU: a UUID (version 5) of ``name`` and the hash of the
    Python files ``module_files`` (absolute paths, in a fixed order).

    The same sources always give the same GUID, so two builds give the same
    modelDescription.xml; a host that passes the GUID of another build to
    fmi2Instantiate is refused.
    """
    digest = hashlib.sha256(salt.encode())
    for path in module_files:
        with open(path, "rb") as f:
            digest.update(os.path.basename(path).encode() + b"\0" + f.read() + b"\0")
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"nrm:{name}:" + digest.hexdigest()))


class ModelBase:
    """What every nrm FMU model shares: values, validity, setting values,
    the clock and the FMU state.

    A subclass sets ``VARIABLES`` (its table of :class:`Var`) and
    implements ``_initialize()`` (after all values are checked; may add to
    ``self.s``), ``_advance(tl, h)`` (one communication step of ``h`` s
    from the local time ``tl`` s since the start) and ``_publish()`` (the
    outputs from the state). Optional hooks: ``_check_all()`` (extend it for
    checks across values), ``_check_value(var, value)`` and
    ``_after_set(var)``.

    All values live in ``self.v`` (a dict keyed by variable name), the
    integrator state in ``self.s``; both are plain data, so the whole state
    can be saved and restored (``get_state``/``set_state``). After any
    rejected call the model is invalid (``failed`` holds the first reason)
    until :meth:`reset`: Real outputs read NaN, Integer outputs -1, steps
    and initialization fail. Restoring a state saved while valid clears
    the error (FMI 2.0, 2.1.3); one saved while invalid restores it.
    Before initialization the outputs read those of the start for the
    values set so far (FMI 2.0 initialization mode: a master exchanges
    connected values there).
    """

    VARIABLES = ()

    def __init__(self):
        self._by_name = {v.name: v for v in self.VARIABLES}
        self._real_outputs = frozenset(v.name for v in self.VARIABLES
                                       if v.kind == "output" and v.type == "Real")
        self._integer_outputs = frozenset(v.name for v in self.VARIABLES
                                          if v.kind == "output" and v.type == "Integer")
        self._previewed = frozenset(v.name for v in self.VARIABLES
                                    if v.kind in ("output", "calculated"))
        self.reset()

    def reset(self):
        """Every variable back to its default, uninitialized (fmi2Reset)."""
        self.v = {var.name: var.default for var in self.VARIABLES}
        self.s = {}
        self.initialized = False
        self.t_start = 0.0                  # [s], fmi2SetupExperiment's startTime
        self._preview_cache = None
        self.failed = None
        self._after_reset()

    def _after_reset(self):
        pass

    # --- validity --------------------------------------------------------

    @property
    def valid(self):
        return self.failed is None

    def invalidate(self, why):
        """A call was rejected: outputs are NaN and steps fail until reset."""
        if self.failed is None:
            self.failed = why
        self.v["valid"] = False

    def value(self, name):
        """The value the FMU reports for ``name``; while invalid the Real
        outputs are NaN and the Integer ones -1. Before initialization the
        outputs and calculated values are those the values set so far give
        at the start (:meth:`_preview`), so that a master can exchange
        connected values in initialization mode."""
        if self.failed is not None:
            if name in self._real_outputs:
                return math.nan
            if name in self._integer_outputs:
                return -1
        if self.failed is None and not self.initialized and name in self._previewed:
            preview = self._preview()
            if preview is not None:
                return preview[name]
        return self.v[name]

    def _preview(self):
        """``{name: value}`` of the outputs and calculated values at the start
        for the values set so far (initialization mode), or None if they do
        not initialize yet; the model itself stays uninitialized."""
        if self._preview_cache is None:
            saved_v, saved_s = copy.deepcopy(self.v), copy.deepcopy(self.s)
            try:
                self.initialize(self.t_start)
                self._preview_cache = {n: self.v[n] for n in self._previewed}
            except Exception:
                self._preview_cache = False
            finally:
                self.v, self.s, self.initialized = saved_v, saved_s, False
        return self._preview_cache or None

    # --- setting values --------------------------------------------------

    def set(self, name, value):
        """Set variable ``name``; raise ModelError naming it if invalid."""
        var = self._by_name.get(name)
        if var is None or var.kind in ("output", "calculated"):
            raise ModelError(f"{name} is not a parameter or input")
        if var.kind == "parameter" and self.initialized:
            raise ModelError(f"parameter {name} is fixed after initialization; "
                             "set it before fmi2ExitInitializationMode or "
                             "after fmi2Reset")
        value = var.validate(value)
        self._check_value(var, value)
        self.v[name] = value
        self._preview_cache = None
        self._after_set(var)

    def _check_value(self, var, value):
        pass

    def _after_set(self, var):
        pass

    def _check_all(self):
        """Validate every parameter and input again (checks across values
        go in subclasses)."""
        v = self.v
        for var in self.VARIABLES:
            if var.kind in ("parameter", "input"):
                v[var.name] = var.validate(v[var.name])

    # --- the clock -------------------------------------------------------

    def initialize(self, t_start=0.0):
        """Check all settings and set the initial state at ``t_start`` [s]."""
        if self.failed is not None:
            raise ModelError(f"an earlier call was rejected ({self.failed}); "
                             "call fmi2Reset and set valid values")
        if not (math.isfinite(t_start) and t_start >= 0.0):
            raise ModelError(f"startTime = {t_start!r} s is not allowed; allowed: "
                             f"{START_TIMES}")
        self._check_all()
        # Local time tl is accumulated from 0: large clock values keep the
        # model's accuracy.
        self.s = {"t": t_start, "t_start": t_start, "tl": 0.0, "n": 0}
        self._initialize()
        self.initialized = True
        self._publish()

    def step(self, t, h):
        """Advance from communication point ``t`` [s] by ``h`` seconds."""
        if self.failed is not None:
            raise ModelError(f"the FMU is in error state since an earlier call "
                             f"was rejected ({self.failed}); call fmi2Reset")
        s = self.s
        tl = s["tl"]
        # A host that adds h to its clock at every step drifts by up to
        # half an ulp of t per step: allow for it.
        n = s["n"] + 1
        tolerance = (1e-9 * max(1.0, tl)
                     + (4.0 + 0.5 * n) * math.ulp(max(1.0, abs(s["t"]))))
        if not (math.isfinite(t) and abs(t - s["t"]) <= tolerance):
            raise ModelError(f"communication point t = {t!r} s does not "
                             f"match the FMU time {s['t']!r} s")
        if not (h >= 0.0 and math.isfinite(h)):
            raise ModelError(f"communication step {h!r} s must be >= 0 and finite")
        if tl + h > MAX_RUN_TIME or n > MAX_STEPS:
            raise ModelError(f"a run is limited to {MAX_RUN_TIME:g} s of simulated time "
                             f"and {MAX_STEPS} communication steps (fmu_run_time, "
                             f"fmu_steps); the step from {tl!r} s by {h!r} s goes past "
                             "them: start a new run (fmi2Reset)")
        self._advance(tl, h)
        s["n"] = n
        s["tl"] = tl + h
        s["t"] = s["t_start"] + s["tl"]
        self._publish()

    # --- state handling --------------------------------------------------

    #: Keys of ``self.s`` that follow from the parameters (and the inputs
    #: a segment started with): a restored state must hold exactly the
    #: values a fresh initialization computes for them.
    STATE_FIXED = ()

    def _state_out(self, s):
        """The state ``s`` as JSON-friendly data (subclasses convert)."""
        return {k: (list(x) if isinstance(x, list) else x) for k, x in s.items()}

    def _state_in(self, s):
        return {k: (list(x) if isinstance(x, list) else x) for k, x in s.items()}

    def get_state(self):
        """The complete model state as plain data (JSON-serializable)."""
        return {"v": dict(self.v), "s": self._state_out(self.s),
                "initialized": self.initialized, "failed": self.failed}

    def set_state(self, state, checked=False):
        """Restore a state returned by :meth:`get_state` (after
        :meth:`check_state` unless ``checked``: a state this model made or
        checked itself): ModelError, with the instance unchanged, if the
        state is not one this model can have.

        Recovery (FMI 2.0, section 2.1.3): a state saved while valid makes
        the instance valid again; one saved after a rejected call stays
        invalid (with the reason it was saved with).
        """
        if not checked:
            state = self.check_state(state)
        old = self.v, self.s, self.initialized, self.failed
        self.v, self.s = dict(state["v"]), self._state_in(dict(state["s"]))
        self.initialized = state["initialized"]
        self.failed = state["failed"]
        self._preview_cache = None
        self.v["valid"] = self.failed is None
        try:
            if self.initialized and self.failed is None:
                self._publish()     # the outputs follow from the checked state
        except BaseException:
            # All or nothing: the instance as it was before the call.
            self.v, self.s, self.initialized, self.failed = old
            raise

    def check_state(self, state):
        """``state`` checked like input: a normalized copy, or ModelError
        naming the first problem.

        The structure and types; every parameter and input in the table's
        range (and the checks across values of initialization); for an
        initialized, valid state the integrator state against a fresh
        initialization with the same values: the same keys and types, the
        keys of ``STATE_FIXED`` equal, and the model's own ranges and
        consistency (:meth:`_check_state`), so that no state makes a later
        step run longer or use more memory than the same step of a run.
        """
        if not isinstance(state, dict) or set(state) != {"v", "s", "initialized", "failed"}:
            raise ModelError("not an FMU state of this model (its parts are missing)")
        v, s = state["v"], state["s"]
        initialized, failed = state["initialized"], state["failed"]
        if not isinstance(v, dict) or set(v) != set(self._by_name):
            raise ModelError("not an FMU state of this model (other variables)")
        if not isinstance(s, dict):
            raise ModelError("not an FMU state of this model (no integrator state)")
        if not isinstance(initialized, bool) or not (failed is None or isinstance(failed, str)):
            raise ModelError("not an FMU state of this model (bad flags)")
        values = {}
        for var in self.VARIABLES:
            x = v[var.name]
            values[var.name] = _state_value(var, x)
        ref = type(self)()
        start = dict(ref.v)                 # the start values
        ref.v.update(values)
        for var in self.VARIABLES:
            if var.kind == "parameter":
                ref._after_set(var)
        for var in self.VARIABLES:
            if var.kind == "calculated":
                values[var.name] = ref.v[var.name]
            elif var.kind == "output":
                # Never taken from the bytes: a valid initialized state
                # recomputes them (set_state), any other reports the start
                # values (uninitialized) or NaN and -1 (invalid).
                values[var.name] = start[var.name]
        checked = {"v": values, "s": {}, "initialized": initialized, "failed": failed}
        if failed is not None or not initialized:
            # Never stepped from: an invalid instance steps no more, an
            # uninitialized one starts from its parameters.
            return checked
        s = self._state_in(dict(s))
        for key in ("t", "t_start", "tl"):
            if type(s.get(key)) is not float or not math.isfinite(s[key]) or s[key] < 0.0:
                raise ModelError(f"FMU state: time {key} = {s.get(key)!r} s is not "
                                 "allowed; allowed: [0, inf) s")
        check_range("tl", s["tl"], 0.0, MAX_RUN_TIME, "s")
        if s["t"] != s["t_start"] + s["tl"]:
            raise ModelError(f"FMU state: time t = {s['t']!r} s is not t_start + tl = "
                             f"{s['t_start'] + s['tl']!r} s")
        if type(s.get("n")) is not int or not (1 if s["tl"] > 0.0 else 0) <= s["n"] <= MAX_STEPS:
            raise ModelError(f"FMU state: step count n = {s.get('n')!r} must be a whole "
                             f"number in {'1' if s['tl'] > 0.0 else '0'}..{MAX_STEPS} "
                             f"at local time tl = {s['tl']!r} s")
        self._state_reference(ref, s)
        try:
            ref.initialize(s["t_start"])
        except ModelError as e:
            raise ModelError(f"FMU state: its values do not initialize: {e}") from None
        ref.s.update(tl=s["tl"], t=s["t"], n=s["n"])
        if set(s) != set(ref.s):
            odd = sorted(set(s) ^ set(ref.s))
            raise ModelError(f"FMU state: not a state of this mode (keys {odd})")
        for key, x in s.items():
            _same_kind(key, x, ref.s[key])
        for key in self.STATE_FIXED:
            if key in s and s[key] != ref.s[key]:
                raise ModelError(f"FMU state: {key} = {s[key]!r} does not follow from "
                                 f"the parameters ({ref.s[key]!r})")
        ref.s = s
        ref._check_state(s)
        checked["s"] = self._state_out(s)
        return checked

    def _state_reference(self, ref, s):
        """Prepare ``ref`` (a model with the state's values) so that its
        initialization computes ``STATE_FIXED`` as the state's run did."""

    def _check_state(self, s):
        """Ranges and consistency of the integrator state ``s`` (this
        model holds the state's values, ``s`` passed the checks of
        :meth:`check_state`); ModelError naming the first problem."""


def _state_value(var, x):
    """The value ``x`` of variable ``var`` in a saved state, checked."""
    kinds = {"Real": (float, int), "Integer": (int,), "Boolean": (bool,)}[var.type]
    if isinstance(x, bool) != (var.type == "Boolean") or not isinstance(x, kinds):
        raise ModelError(f"FMU state: {var.name} = {x!r} is not a{'n' if var.type == 'Integer' else ''} "
                         f"{var.type}")
    if var.type == "Real" and not math.isfinite(x):
        raise ModelError(f"FMU state: {var.name} = {x!r} is not a finite number")
    if var.kind in ("parameter", "input"):
        try:
            return var.validate(x)
        except ModelError as e:
            raise ModelError(f"FMU state: {e}") from None
    return float(x) if var.type == "Real" else x


def _same_kind(key, x, ref):
    """``x`` (a value of the saved integrator state) has the kind of the
    freshly initialized ``ref``: the same type (None may become a number),
    finite numbers, lists of the same length."""
    if isinstance(ref, list):
        if not isinstance(x, list) or len(x) != len(ref):
            raise ModelError(f"FMU state: {key} = {x!r} is not a list of {len(ref)}")
        for i, (a, b) in enumerate(zip(x, ref)):
            _same_kind(f"{key}[{i}]", a, b)
        return
    if ref is None and x is None:
        return
    want = float if ref is None else type(ref)
    if type(x) is not want:
        raise ModelError(f"FMU state: {key} = {x!r} is not of type {want.__name__}")
    if want is float and not math.isfinite(x) and x != ref:
        raise ModelError(f"FMU state: {key} = {x!r} is not a finite number")


def check_range(key, x, lo, hi, unit=""):
    """ModelError unless ``lo <= x <= hi`` (a check of a saved state)."""
    if not lo <= x <= hi:
        unit = f" {unit}" if unit and unit != "1" else ""
        raise ModelError(f"FMU state: {key} = {x!r}{unit} is out of range; allowed: "
                         f"[{fmt_bound(lo)}, {fmt_bound(hi)}]{unit}")
