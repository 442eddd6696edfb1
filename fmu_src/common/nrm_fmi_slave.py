"""The pythonfmu slave shared by every nrm FMU (:class:`ModelSlave`).

It wraps a model of :mod:`nrm_fmi_common` (a :class:`~nrm_fmi_common.ModelBase`
with its table of :class:`~nrm_fmi_common.Var`): registers the variables,
turns every problem into a logged fmi2Error (never an exception out of a
call), makes the instance invalid until reset (or a valid state is
restored) after a rejected call, passes the start time, handles FMU state
(checked like input when restored or deserialized, serialized with a
magic, a version and a checksum), checks the GUID and writes a model
description with units, bounds, output dependencies and InitialUnknowns.
Standard library and pythonfmu only.
"""

import hashlib
import json
import math
import os
import struct
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

import nrm_fmi_common
from nrm_fmi_common import INF, START_TIMES, ModelError, module_guid

STATE_MAGIC = b"nrm-fmu-state\n"
STATE_FORMAT = 1
#: The start times the FMUs accept (-1 is the time outputs' "not yet").

class _CheckedState:
    """An FMU state the slave made (fmi2GetFMUstate) or checked
    (fmi2DeSerializeFMUstate): restored without checking it again. The host
    holds only the native bridge's opaque pointer to it, so it cannot be
    changed from outside; ``_set_fmu_state`` refuses any other object."""

    __slots__ = ("owner", "guid", "data")

    def __init__(self, slave, data):
        self.owner, self.guid, self.data = type(slave), slave.guid, data


def _no_constant(name):
    """json.loads' hook for NaN and Infinity: a saved state has none."""
    raise ValueError(f"{name} is not a finite number")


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
    def _source_files(cls):
        """The files whose sources define the GUID: nrm_fmi_common's, this
        module's, the subclass's own (where its ``make_model`` is defined) and those of
        ``guid_modules``. Taken from the code, not from ``sys.modules``: the
        native bridge keeps each FMU's modules private to it (two builds in
        one process each run their own), so a module's name need not lead
        to this FMU's copy."""
        files = [os.path.abspath(nrm_fmi_common.__file__), os.path.abspath(__file__),
                 os.path.abspath(cls.make_model.__code__.co_filename)]
        return files + [os.path.abspath(m.__file__) for m in cls.guid_modules
                        if os.path.abspath(m.__file__) not in files]

    @classmethod
    def fmu_guid(cls, resources=None):
        """The GUID of the FMU whose resources folder is ``resources``.

        Hashes the FMU's own copies of the modules in ``resources`` where
        present, else the modules' files (at build time).
        """
        files = []
        for path in cls._source_files():
            own = os.path.join(resources, os.path.basename(path)) if resources else ""
            files.append(own if own and os.path.isfile(own) else path)
        return module_guid(cls.__name__, files)

    def make_model(self):
        raise NotImplementedError

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        resources = kwargs.get("resources")
        self.guid = self.fmu_guid(resources)
        given = kwargs.get("guid")
        if given is not None and given != self.guid:
            raise ValueError(
                f"fmuGUID {given!r} does not match this FMU's GUID {self.guid}: "
                "the host read the modelDescription.xml of another build")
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

    def _not_failed(self):
        """After an fmi2Error the instance is in error state (FMI 2.0,
        2.1.3): the calls of a run's set-up and the setters are refused too
        (the getters answer, for diagnosis), until fmi2Reset or the restore
        of a state saved while valid."""
        if self.model.failed is not None:
            raise ModelError(f"the FMU is in error state since an earlier call "
                             f"was rejected ({self.model.failed}); call fmi2Reset "
                             "or restore a state saved while valid")

    def setup_experiment(self, start_time=0.0, stop_time=None, *args, **kwargs):
        def setup():
            self._not_failed()
            t = float(start_time)
            if not (math.isfinite(t) and t >= 0.0):
                raise ModelError(f"startTime = {start_time!r} s is not allowed; "
                                 f"allowed: {START_TIMES}")
            if stop_time is not None and not float(stop_time) >= t:
                raise ModelError(f"stopTime = {stop_time!r} s is before startTime = "
                                 f"{start_time!r} s; allowed: stopTime >= startTime "
                                 "(or stopTimeDefined = false)")
            self._t_start = t
            self.model.t_start = t
            self.model._preview_cache = None
        self._guard("fmi2SetupExperiment", setup)

    def enter_initialization_mode(self, *args, **kwargs):
        self._guard("fmi2EnterInitializationMode", self._not_failed)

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

    def _check_types(self, what, vrs):
        """ModelError for a value reference that is not a variable of this
        FMU or not of the type ``what`` (fmi2GetReal, fmi2SetInteger, ...)
        handles, naming the variable, its type and the call to use."""
        kind = what[len("fmi2Get"):]
        unknown = [vr for vr in vrs if vr not in self.vars]
        if unknown:
            raise ModelError(f"valueReference {unknown[0]!r} is not a variable of "
                             "this FMU")
        for vr in vrs:
            var = self.vars[vr]
            actual = next((t for t, cls in _TYPES.items() if isinstance(var, cls)), None)
            if actual is not None and actual != kind:
                article = "an" if actual[0] in "AEIOU" else "a"
                raise ModelError(f"{var.name} (valueReference {vr}) is {article} "
                                 f"{actual}; use {what[:len('fmi2Get')]}{actual}")

    def _get(self, what, base, vrs, failed):
        def get():
            self._check_types(what, vrs)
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
            self._not_failed()
            self._check_types(what, vrs)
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

    def _refuse(self, message):
        """Log ``message`` as fmi2Error; the instance stays as it was (a
        rejected FMU state must not end the live run)."""
        self.log(message, Fmi2Status.error, "logStatusError")

    def _checked_state(self, state):
        """The slave-level ``state`` checked: a normalized copy, else
        ModelError naming the problem."""
        if not isinstance(state, dict) or set(state) != {"model", "t_start", "terminated"}:
            raise ModelError("not an FMU state of this FMU")
        t_start, terminated = state["t_start"], state["terminated"]
        if type(t_start) is not float or not (math.isfinite(t_start) and t_start >= 0.0):
            raise ModelError(f"startTime = {t_start!r} s is not allowed; allowed: "
                             f"{START_TIMES}")
        if not isinstance(terminated, bool):
            raise ModelError("not an FMU state of this FMU (bad flags)")
        model = self.model.check_state(state["model"])
        s = model["s"]
        if s and s["t_start"] != t_start:
            raise ModelError(f"startTime = {t_start!r} s differs from the model's "
                             f"{s['t_start']!r} s")
        return {"model": model, "t_start": t_start, "terminated": terminated}

    def _get_fmu_state(self):
        def get():
            return _CheckedState(self, {"model": self.model.get_state(),
                                        "t_start": float(self._t_start),
                                        "terminated": self._terminated})
        return self._guard("fmi2GetFMUstate", get, failed={})

    def _set_fmu_state(self, state):
        """Restore ``state`` after the checks of :meth:`_checked_state`; a
        state that fails them is refused (fmi2Error) and the instance runs
        on as before. A state saved while valid makes the instance valid
        again (FMI 2.0, 2.1.3); one saved while invalid stays invalid."""
        try:
            # The bridge passes only the objects fmi2GetFMUstate and
            # fmi2DeSerializeFMUstate returned (the host holds opaque
            # pointers to them): each made or checked by this slave.
            if not (isinstance(state, _CheckedState) and state.owner is type(self)
                    and state.guid == self.guid):
                raise ModelError("not an FMU state of this FMU")
            state = state.data
            self.model.set_state(state["model"], checked=True)
        except ModelError as e:
            self._refuse(f"fmi2SetFMUstate: the state is refused, the instance is "
                         f"unchanged: {e}")
            return
        except Exception as e:  # never let an exception reach the bridge
            self._refuse(f"fmi2SetFMUstate: the state is refused, the instance is "
                         f"unchanged: internal error {type(e).__name__}: {e}")
            return
        self._t_start = state["t_start"]
        self._terminated = state["terminated"]

    def _fmu_state_to_bytes(self, state):
        """``state`` as bytes: STATE_MAGIC, the format version (2 bytes), the
        payload's length (8 bytes, big-endian) and SHA-256, then the
        payload, UTF-8 JSON naming the FMU and its GUID."""
        if isinstance(state, _CheckedState):
            state = state.data
        payload = json.dumps({"fmu": type(self).__name__, "guid": self.guid,
                              "state": state}, allow_nan=False).encode("utf-8")
        return (STATE_MAGIC + struct.pack(">HQ", STATE_FORMAT, len(payload))
                + hashlib.sha256(payload).digest() + payload)

    def _fmu_state_from_bytes(self, data):
        """The state in ``data`` (see :meth:`_fmu_state_to_bytes`), checked
        like a state to restore; None (with a logged fmi2Error, the
        instance unchanged) if anything is wrong."""
        try:
            return _CheckedState(self, self._checked_state(self._decode_state(bytes(data))))
        except ModelError as e:
            self._refuse(f"fmi2DeSerializeFMUstate: {e}")
        except Exception as e:  # never let an exception reach the bridge
            self._refuse(f"fmi2DeSerializeFMUstate: internal error "
                         f"{type(e).__name__}: {e}")
        return None

    def _decode_state(self, data):
        head = len(STATE_MAGIC) + 10 + 32
        if len(data) < head or not data.startswith(STATE_MAGIC):
            raise ModelError(f"the {len(data)} bytes are not a serialized state of an "
                             "nrm FMU (no header)")
        version, length = struct.unpack(">HQ", data[len(STATE_MAGIC):len(STATE_MAGIC) + 10])
        if version != STATE_FORMAT:
            raise ModelError(f"serialized state format {version} is not supported; "
                             f"allowed: {STATE_FORMAT}")
        payload = data[head:]
        if len(payload) != length:
            raise ModelError(f"the serialized state is cut or padded: {len(payload)} "
                             f"bytes of payload, its header says {length}")
        if hashlib.sha256(payload).digest() != data[head - 32:head]:
            raise ModelError("the serialized state is damaged (its SHA-256 does not match)")
        try:
            outer = json.loads(payload.decode("utf-8"), parse_constant=_no_constant)
        except (ValueError, RecursionError) as e:
            raise ModelError(f"the serialized state is not valid JSON: {e}") from None
        if not isinstance(outer, dict) or set(outer) != {"fmu", "guid", "state"}:
            raise ModelError("the serialized state has no FMU name and GUID")
        if outer["fmu"] != type(self).__name__ or outer["guid"] != self.guid:
            raise ModelError(f"the state was saved by {outer['fmu']!r} with GUID "
                             f"{outer['guid']!r}, not by this FMU ({type(self).__name__}, "
                             f"GUID {self.guid})")
        return outer["state"]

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
