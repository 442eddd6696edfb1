"""pythonfmu adapter of the LumbarExtensor FMU (FMI 2.0 co-simulation).

A thin layer: it registers the variables of :mod:`nrm_lumbar_model`,
forwards calls to :class:`LumbarExtensorModel` and turns every problem into
a logged message with status fmi2Error. No exception ever leaves a method
that the FMU's native wrapper calls: the wrapper would report it as
fmi2Fatal, lose the message and leave the instance unusable.

The module name is unique on purpose: two FMUs whose scripts share a module
name in one process would run the first one's code.
"""

import hashlib
import json
import math
import os
import uuid
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu import Boolean, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from nrm_lumbar_model import (
    VARIABLES, LumbarExtensorModel, ModelError,
)

#: The files whose contents define this FMU's GUID (beside this script, in
#: the source tree at build time and in the FMU's resources at run time).
GUID_FILES = ("nrm_lumbar_extensor.py", "nrm_lumbar_model.py", "nrm_lumbar_physics.py")
_guid_cache = []


def fmu_guid():
    """GUID of this FMU: a UUID (version 5) of the hash of its Python files.

    The same sources always give the same GUID, so two builds give the same
    modelDescription.xml; a host that passes the GUID of another build to
    fmi2Instantiate is refused.
    """
    if not _guid_cache:
        digest = hashlib.sha256()
        folder = os.path.dirname(os.path.abspath(__file__))
        for name in GUID_FILES:
            with open(os.path.join(folder, name), "rb") as f:
                digest.update(name.encode() + b"\0" + f.read() + b"\0")
        _guid_cache.append(str(uuid.uuid5(uuid.NAMESPACE_URL,
                                          "nrm:LumbarExtensor:" + digest.hexdigest())))
    return _guid_cache[0]

# Base-unit exponents of every unit used, FMI 2.0 UnitDefinitions.
UNITS = {
    "1": {},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "m": {"m": 1},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
}
DISPLAY_UNITS = {"rad": ("deg", 180.0 / math.pi),
                 "rad/s": ("deg/s", 180.0 / math.pi),
                 "rad/s2": ("deg/s2", 180.0 / math.pi)}

_CAUSALITY = {"parameter": Fmi2Causality.parameter,
              "calculated": Fmi2Causality.calculatedParameter,
              "input": Fmi2Causality.input,
              "output": Fmi2Causality.output}
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean}


#: The class the FMU's native bridge instantiates.
slave_class = "LumbarExtensor"


class LumbarExtensor(Fmi2Slave):

    author = "nrm project"
    description = ("Lumbar-extensor musculoskeletal model with muscle fatigue "
                   "for N-repetition-maximum prediction: dynamic, isometric "
                   "MVC and inverse modes (SI units)")
    version = "1.0.0"
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=40.0,
                                           step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.guid = fmu_guid()
        given = kwargs.get("guid")
        if given is not None and given != self.guid:
            raise ValueError(
                f"fmuGUID {given!r} does not match this FMU's GUID {self.guid}: "
                "the host read the modelDescription.xml of another build")
        self.model = LumbarExtensorModel()
        self._t_start = 0.0
        for var in VARIABLES:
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

    def _guard(self, what, call, failed=None):
        try:
            return call()
        except ModelError as e:
            self._error(f"{what}: {e}")
        except Exception as e:  # never let an exception reach the wrapper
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
        self._guard("fmi2SetupExperiment", setup)

    def enter_initialization_mode(self, *args, **kwargs):
        self._guard("fmi2EnterInitializationMode", lambda: None)

    def exit_initialization_mode(self, *args, **kwargs):
        self._guard("fmi2ExitInitializationMode",
                    lambda: self.model.initialize(self._t_start))

    def do_step(self, current_time, step_size, *args):
        def step():
            if not self.model.initialized:
                raise ModelError("the FMU is not initialized "
                                 "(fmi2ExitInitializationMode failed or was not called)")
            self.model.step(current_time, step_size)
            return True
        return bool(self._guard(f"fmi2DoStep at t = {current_time!r} s",
                                step, failed=False))

    def terminate(self, *args, **kwargs):
        self._guard("fmi2Terminate", lambda: None)

    def reset(self, *args, **kwargs):
        def reset():
            self.model.reset()
            self._t_start = 0.0
        self._guard("fmi2Reset", reset)

    def _get(self, what, base, vrs, zero):
        result = self._guard(what, lambda: base(vrs))
        return result if result is not None else [zero] * len(vrs)

    def get_real(self, vrs):
        return self._get("fmi2GetReal", super().get_real, vrs, 0.0)

    def get_integer(self, vrs):
        return self._get("fmi2GetInteger", super().get_integer, vrs, 0)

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
        root.set("guid", fmu_guid())
        # No time stamp: two builds of the same sources give the same file.
        root.attrib.pop("generationDateAndTime", None)
        units = Element("UnitDefinitions")
        for name, exponents in UNITS.items():
            unit = SubElement(units, "Unit", name=name)
            SubElement(unit, "BaseUnit", {k: str(e) for k, e in exponents.items()})
            if name in DISPLAY_UNITS:
                display, factor = DISPLAY_UNITS[name]
                SubElement(unit, "DisplayUnit", name=display, factor=repr(factor))
        root.insert(list(root).index(root.find("CoSimulation")) + 1, units)

        by_name = {var.name: var for var in VARIABLES}
        indices = {}
        for index, sv in enumerate(root.find("ModelVariables"), start=1):
            var = by_name[sv.get("name")]
            indices[var.name] = index
            typed = sv[0]
            if var.type == "Real":
                typed.set("unit", var.unit)
                if var.unit in DISPLAY_UNITS:
                    typed.set("displayUnit", DISPLAY_UNITS[var.unit][0])
            if var.type in ("Real", "Integer"):
                lo = 0.0 if var.zero_ok else var.lo
                fmt = repr if var.type == "Real" else str
                if math.isfinite(lo):
                    typed.set("min", fmt(lo))
                if math.isfinite(var.hi):
                    typed.set("max", fmt(var.hi))
            if var.kind == "parameter":
                sv.set("initial", "exact")
            elif var.kind == "calculated":
                sv.set("initial", "calculated")

        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        # Outputs change only in fmi2DoStep (and at initialization): none
        # depends directly on an input at the same communication point.
        for unknown in outputs:
            unknown.set("dependencies", "")
        initial = SubElement(structure, "InitialUnknowns")
        # At initialization the outputs and calculated parameters depend on
        # the parameters and the inputs' start values: no list, all knowns.
        unknowns = [indices[v.name] for v in VARIABLES if v.kind in ("output", "calculated")]
        for index in sorted(unknowns):
            SubElement(initial, "Unknown", index=str(index))
        return root
