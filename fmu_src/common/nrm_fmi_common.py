"""FMI plumbing shared by every nrm FMU: variables, validation, the slave.

Each FMU of the project (LumbarExtensor, TrainerDevice,
ActivationController) is a plain-Python model class plus a thin
pythonfmu slave. What they have in common lives here, once, using only the
standard library and pythonfmu (which every FMU ships in its resources):

* :class:`Var`, one row of an FMU's table of allowed values (name, kind,
  type, default, SI unit, bounds, description) with its validation;
* :class:`ModelError`, the error every model raises for a rejected value;
* :class:`ModelSlave`, the pythonfmu adapter: registers the variables of a
  model's table, turns every problem into a logged fmi2Error (never an
  exception out of a call), makes the instance invalid until reset after a
  rejected call (the model's Real outputs are NaN then), passes the start
  time, handles FMU state, checks the GUID and writes a model description
  with units, bounds, output dependencies and InitialUnknowns.

A model used with :class:`ModelSlave` provides ``reset()``,
``set(name, value)``, ``value(name)``, ``invalidate(why)``,
``initialize(t_start)``, ``step(t, h)``, ``get_state()``,
``set_state(state)`` and the attribute ``initialized``.
"""

import copy
import hashlib
import json
import math
import os
import uuid
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

INF = math.inf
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


#: Module name -> SHA-256 of the source file it was first loaded from, in
#: this process (see ModelSlave._check_loaded_modules).
_LOADED_SOURCES = {}


def _file_digest(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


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
    and initialization fail. Restoring a state never clears an error.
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
                             "[0, inf) s (-1 is the time outputs' \"not yet\")")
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
        s["n"] += 1
        tolerance = (1e-9 * max(1.0, tl)
                     + (4.0 + 0.5 * s["n"]) * math.ulp(max(1.0, abs(s["t"]))))
        if not (math.isfinite(t) and abs(t - s["t"]) <= tolerance):
            raise ModelError(f"communication point t = {t!r} s does not "
                             f"match the FMU time {s['t']!r} s")
        if not (h >= 0.0 and math.isfinite(h)):
            raise ModelError(f"communication step {h!r} s must be >= 0 and finite")
        self._advance(tl, h)
        s["tl"] = tl + h
        s["t"] = s["t_start"] + s["tl"]
        self._publish()

    # --- state handling --------------------------------------------------

    def _state_out(self, s):
        """The state ``s`` as JSON-friendly data (subclasses convert)."""
        return {k: (list(x) if isinstance(x, list) else x) for k, x in s.items()}

    def _state_in(self, s):
        return {k: (list(x) if isinstance(x, list) else x) for k, x in s.items()}

    def get_state(self):
        """The complete model state as plain data (JSON-serializable)."""
        return {"v": dict(self.v), "s": self._state_out(self.s),
                "initialized": self.initialized, "failed": self.failed}

    def set_state(self, state):
        """Restore a state returned by :meth:`get_state`; never clears an error."""
        v = dict(state["v"])
        if set(v) != set(self._by_name):
            raise ModelError("not an FMU state of this model (other variables)")
        self.v, self.s = v, self._state_in(dict(state["s"]))
        self.initialized = bool(state["initialized"])
        self._preview_cache = None
        # Only fmi2Reset clears an error: restoring a state saved before a
        # rejected call must not make the rejection disappear.
        self.failed = self.failed or state["failed"]
        self.v["valid"] = self.failed is None


# Base-unit exponents of every unit the FMUs use, FMI 2.0 UnitDefinitions.
UNITS = {
    "1": {},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N/m": {"kg": 1, "s": -2},
    "m": {"m": 1},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "1/rad": {"rad": -1},
    "1/rad2": {"rad": -2},
    "1/s2": {"s": -2},
}
DISPLAY_UNITS = {"rad": ("deg", 180.0 / math.pi),
                 "rad/s": ("deg/s", 180.0 / math.pi),
                 "rad/s2": ("deg/s2", 180.0 / math.pi)}

_CAUSALITY = {"parameter": Fmi2Causality.parameter,
              "calculated": Fmi2Causality.calculatedParameter,
              "input": Fmi2Causality.input,
              "output": Fmi2Causality.output}
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


class ModelSlave(Fmi2Slave):
    """pythonfmu adapter around a model with a :class:`Var` table.

    Subclasses set ``variables`` (the model's table), ``guid_modules``
    (the model's modules: their source files, this module's and the
    subclass's own define the GUID) and implement :meth:`make_model`. No exception ever leaves a method that the FMU's
    native bridge calls: it is logged as fmi2Error instead.
    """

    variables = ()
    guid_modules = ()

    @classmethod
    def _modules(cls):
        """The modules whose sources define the GUID: this one, the
        subclass's own and ``guid_modules``."""
        import sys
        modules = [sys.modules[__name__], sys.modules[cls.__module__]]
        return modules + [m for m in cls.guid_modules if m not in modules]

    @classmethod
    def fmu_guid(cls, resources=None):
        """The GUID of the FMU whose resources folder is ``resources``.

        Hashes the FMU's own copies of the modules in ``resources`` where
        present, else the modules' files (at build time). Not the loaded
        modules' files: a module shared by several FMUs (this one) is
        imported once per process, from the first FMU that needed it, whose
        extraction folder may be gone by now.
        """
        files = []
        for m in cls._modules():
            own = os.path.join(resources, os.path.basename(m.__file__)) if resources else ""
            files.append(own if own and os.path.isfile(own) else os.path.abspath(m.__file__))
        return module_guid(cls.__name__, files)

    @classmethod
    def _check_loaded_modules(cls, resources):
        """Refuse to run another FMU's version of a module.

        One process imports a module name once (the native bridge reuses an
        imported module, and so does pythonfmu's wrapper): two FMUs built
        from different versions of a shared module (this one, the lumbar
        physics) would run the first one's code. The source each module was
        loaded from is recorded at the first instance that uses it and
        compared with this FMU's own copy.
        """
        for m in cls._modules():
            loaded = _LOADED_SOURCES.get(m.__name__)
            if loaded is None:
                try:
                    loaded = _file_digest(m.__file__)
                except OSError:
                    continue
                _LOADED_SOURCES[m.__name__] = loaded
            own = os.path.join(resources, os.path.basename(m.__file__)) if resources else ""
            if own and os.path.isfile(own) and _file_digest(own) != loaded:
                raise ValueError(
                    f"module {m.__name__} is already loaded in this process from "
                    f"another FMU with a different version of it; {cls.__name__} "
                    "cannot run its own: use FMUs built from the same nrm sources "
                    "in one process, or separate processes")

    def make_model(self):
        raise NotImplementedError

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        resources = kwargs.get("resources")
        self.guid = self.fmu_guid(resources)
        self._check_loaded_modules(resources)
        given = kwargs.get("guid")
        if given is not None and given != self.guid:
            raise ValueError(
                f"fmuGUID {given!r} does not match this FMU's GUID {self.guid}: "
                "the host read the modelDescription.xml of another build, or another "
                "build of this FMU was loaded earlier in this process (its Python "
                "modules stay loaded: one build of an FMU per process)")
        self.model = self.make_model()
        self._t_start = 0.0
        self._terminated = False
        for var in self.variables:
            self.register_variable(self._fmi_variable(var), nested=False)

    def _fmi_variable(self, var):
        model = self.model
        name = var.name
        kwargs = dict(causality=_CAUSALITY[var.kind],
                      description=var.description,
                      getter=lambda: model.value(name))
        if var.kind in ("parameter", "calculated"):
            kwargs["variability"] = Fmi2Variability.fixed
        elif var.type != "Real":
            kwargs["variability"] = Fmi2Variability.discrete
        if var.kind in ("parameter", "input"):
            kwargs["setter"] = lambda value: self._set(name, value)
        return _TYPES[var.type](name, **kwargs)

    # --- error reporting -------------------------------------------------

    def _error(self, message):
        """Log ``message`` as fmi2Error; the instance is invalid until reset."""
        self.model.invalidate(message)
        self.log(message, Fmi2Status.error, "logStatusError")

    def _invalidate(self, message):
        """The native bridge rejected a call itself (say, a NULL array): the
        instance is invalid until reset, as for the slave's own rejections."""
        try:
            self.model.invalidate(str(message))
        except Exception:
            pass

    def _guard(self, what, call, failed=None):
        try:
            return call()
        except ModelError as e:
            self._error(f"{what}: {e}")
        except Exception as e:  # never let an exception reach the bridge
            self._error(f"{what}: internal error {type(e).__name__}: {e}")
        return failed

    def _set(self, name, value):
        try:
            self.model.set(name, value)
        except ModelError as e:
            self._error(f"invalid value: {e}")

    # --- FMI calls -------------------------------------------------------

    def setup_experiment(self, start_time=0.0, *args, **kwargs):
        def setup():
            t = float(start_time)
            if not math.isfinite(t):
                raise ModelError(f"startTime = {start_time!r} s is not a finite number")
            self._t_start = t
            self.model.t_start = t
            self.model._preview_cache = None
        self._guard("fmi2SetupExperiment", setup)

    def enter_initialization_mode(self, *args, **kwargs):
        self._guard("fmi2EnterInitializationMode", lambda: None)

    def exit_initialization_mode(self, *args, **kwargs):
        self._guard("fmi2ExitInitializationMode",
                    lambda: self.model.initialize(self._t_start))

    def do_step(self, current_time, step_size, *args):
        def step():
            if self._terminated:
                raise ModelError("the FMU was terminated (fmi2Terminate); "
                                 "call fmi2Reset to run again")
            if not self.model.initialized:
                raise ModelError("the FMU is not initialized "
                                 "(fmi2ExitInitializationMode failed or was not called)")
            self.model.step(current_time, step_size)
            return True
        return bool(self._guard(f"fmi2DoStep at t = {current_time!r} s",
                                step, failed=False))

    def terminate(self, *args, **kwargs):
        def terminate():
            self._terminated = True
        self._guard("fmi2Terminate", terminate)

    def reset(self, *args, **kwargs):
        def reset():
            self.model.reset()
            self._t_start = 0.0
            self._terminated = False
        self._guard("fmi2Reset", reset)

    def _get(self, what, base, vrs, failed):
        def get():
            unknown = [vr for vr in vrs if vr not in self.vars]
            if unknown:
                raise ModelError(f"valueReference {unknown[0]!r} is not a variable of "
                                 "this FMU")
            return base(vrs)
        result = self._guard(what, get)
        return result if result is not None else [failed] * len(vrs)

    def get_real(self, vrs):
        return self._get("fmi2GetReal", super().get_real, vrs, math.nan)

    def get_integer(self, vrs):
        return self._get("fmi2GetInteger", super().get_integer, vrs, -1)

    def get_boolean(self, vrs):
        return self._get("fmi2GetBoolean", super().get_boolean, vrs, False)

    def get_string(self, vrs):
        return self._get("fmi2GetString", super().get_string, vrs, "")

    def _put(self, what, base, vrs, values):
        def put():
            for vr in vrs:
                var = self.vars.get(vr)
                if var is None or var.setter is None:
                    name = var.name if var is not None else f"valueReference {vr}"
                    raise ModelError(f"{name} cannot be set (not a parameter or input)")
            base(vrs, values)
        self._guard(what, put)

    def set_real(self, vrs, values):
        self._put("fmi2SetReal", super().set_real, vrs, values)

    def set_integer(self, vrs, values):
        self._put("fmi2SetInteger", super().set_integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._put("fmi2SetBoolean", super().set_boolean, vrs, values)

    def set_string(self, vrs, values):
        self._put("fmi2SetString", super().set_string, vrs, values)

    # --- FMU state -------------------------------------------------------

    def _get_fmu_state(self):
        def get():
            state = self.model.get_state()
            state["t_start"] = self._t_start
            return state
        return self._guard("fmi2GetFMUstate", get, failed={})

    def _set_fmu_state(self, state):
        def restore():
            if not isinstance(state, dict) or "v" not in state or "s" not in state:
                raise ModelError("not an FMU state of this model")
            self.model.set_state(state)
            self._t_start = float(state.get("t_start", 0.0))
        self._guard("fmi2SetFMUstate", restore)

    @staticmethod
    def _fmu_state_to_bytes(state):
        return json.dumps(state).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data):
        try:
            return json.loads(data.decode("utf-8"))
        except Exception:
            return None  # rejected, with a logged message, by _set_fmu_state

    # --- model description -----------------------------------------------

    def to_xml(self, model_options=None):
        """pythonfmu's description plus units, bounds, the deterministic GUID,
        output dependencies and InitialUnknowns."""
        root = super().to_xml(model_options or {})
        root.set("guid", self.guid)
        # No time stamp: two builds of the same sources give the same file.
        root.attrib.pop("generationDateAndTime", None)
        used = {v.unit for v in self.variables if v.type == "Real"} | {"1"}
        units = Element("UnitDefinitions")
        for name, exponents in UNITS.items():
            if name not in used:
                continue
            unit = SubElement(units, "Unit", name=name)
            SubElement(unit, "BaseUnit", {k: str(e) for k, e in exponents.items()})
            if name in DISPLAY_UNITS:
                display, factor = DISPLAY_UNITS[name]
                SubElement(unit, "DisplayUnit", name=display, factor=repr(factor))
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)

        by_name = {var.name: var for var in self.variables}
        indices = {}
        for index, sv in enumerate(root.find("ModelVariables"), start=1):
            var = by_name[sv.get("name")]
            indices[var.name] = index
            typed = sv[0]
            if var.type == "Real":
                typed.set("unit", var.unit)
                if typed.get("start") is not None:
                    # pythonfmu writes 16 significant digits, which do not
                    # round-trip (pi/2 came back one ulp off): the exact repr.
                    typed.set("start", repr(float(self.model.value(var.name))))
                if var.unit in DISPLAY_UNITS:
                    typed.set("displayUnit", DISPLAY_UNITS[var.unit][0])
            if var.type in ("Real", "Integer"):
                # FMI bounds are inclusive: an open bound is declared as the
                # nearest allowed double, so a master that checks values
                # against the description never passes one the FMU rejects.
                lo, hi = (0.0 if var.zero_ok else var.lo), var.hi
                if var.type == "Real":
                    if var.open_lo and not var.zero_ok and math.isfinite(lo):
                        lo = math.nextafter(lo, INF)
                    if var.open_hi and math.isfinite(hi):
                        hi = math.nextafter(hi, -INF)
                fmt = repr if var.type == "Real" else str
                if math.isfinite(lo):
                    typed.set("min", fmt(lo))
                if math.isfinite(hi):
                    typed.set("max", fmt(hi))
            if var.kind == "parameter":
                sv.set("initial", "exact")
            elif var.kind == "calculated":
                sv.set("initial", "calculated")

        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        # An output depends directly (at a communication point) only on the
        # inputs its Var names; the rest change in fmi2DoStep alone.
        for unknown in outputs:
            var = self.variables[int(unknown.get("index")) - 1]
            deps = sorted(indices[name] for name in var.dependencies)
            unknown.set("dependencies", " ".join(str(i) for i in deps))
        initial = SubElement(structure, "InitialUnknowns")
        # At initialization the outputs and calculated parameters depend on
        # the parameters and the inputs' start values: no list, all knowns.
        unknowns = [indices[v.name] for v in self.variables
                    if v.kind in ("output", "calculated")]
        for index in sorted(unknowns):
            SubElement(initial, "Unknown", index=str(index))
        return root
