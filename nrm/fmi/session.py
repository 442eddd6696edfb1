"""One FMU session per process: extract once, instantiate once, reset between runs.

:class:`FmuSession` wraps fmpy's low-level ``FMU2Slave`` for the
LumbarExtensor FMU (or any FMI 2.0 co-simulation FMU with Real, Integer and
Boolean variables). The FMU archive is unzipped once, its library loaded
once and its instance reused through ``fmi2Reset``; messages the FMU logs
are collected, and a call that fails raises with the FMU's own message.

:meth:`FmuSession.close` frees the instance, unloads the FMU's library and
deletes the extraction folder; a session still open at interpreter exit is
closed then.

Threads: one FMU instance runs one thing at a time, and a run is a sequence
of calls (reset, set, step, get) that must not interleave with another
thread's. Every session therefore has a re-entrant :attr:`FmuSession.lock`:
each method holds it for its own calls (so no two FMI calls on the instance
ever overlap, which crashed the process in ``fmi2Reset``), the one-call runs
(:meth:`~FmuSession.simulate`, :meth:`~FmuSession.final`) hold it for the
whole run, and a caller that makes a run of several calls holds it around
them (``with session.lock: ...``), as :func:`nrm.experiments.repetition_maximum.simulated_nrm`
does for its whole search. A lock rather than one session per thread: the
Python FMU's model runs under the interpreter's global lock, so threads
could not run two of its instances at once anyway, and every further
instance would cost its own initialization and cache. A native FMU (C)
runs without that lock: threads that each open their own
:class:`FmuSession` of it run in parallel.

Either kind of FMU works here (see :mod:`nrm.fmi.kinds`): the session
drives the FMI 2.0 API and never looks inside the model. Per-call overhead
matters for the native FMU, whose model runs in microseconds: the runs of
the N-RM search (:meth:`FmuSession.run_from`) and a new subject's
initialization (:meth:`FmuSession.initial_state`) call the FMI functions
directly with value-reference arrays prepared once per list of names.
"""

import atexit
import ctypes
import functools
import shutil
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_fmpy_lock = threading.Lock()
_shared_lock = threading.Lock()


def _locked(method):
    """Run ``method`` holding the session's lock (see the module notes)."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        with self.lock:
            return method(self, *args, **kwargs)
    return wrapper


class FmuError(RuntimeError):
    """An FMI call failed; ``status`` is the FMI status, ``messages`` the log."""

    def __init__(self, message, status=None, messages=()):
        super().__init__(message)
        self.status = status
        self.messages = list(messages)


class FmuValueError(FmuError, ValueError):
    """The FMU rejected a parameter or input value (fmi2Error on a set call)."""


@dataclass
class Trajectory:
    """Sampled outputs of one run: ``time`` [s] and one array per variable.

    Index it by variable name: ``traj["a_req"]``.
    """

    time: np.ndarray
    values: dict = field(default_factory=dict)

    def __getitem__(self, name):
        return self.values[name]


class FmuSession:
    """An extracted FMU with one instance, reused for many runs.

    Parameters
    ----------
    fmu_path : str or Path
        The ``.fmu`` file.
    instance_name : str
        Name given to ``fmi2Instantiate``.
    debug_logging : bool
        Ask the FMU for all its messages, not just errors.
    """

    def __init__(self, fmu_path, instance_name="nrm", debug_logging=False):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(fmu_path)
        self.model_description = read_model_description(str(self.path))
        self.variables = {v.name: v for v in self.model_description.modelVariables}
        self.messages = []
        self._callbacks = self._make_callbacks()
        #: Held for every call on the instance and for whole runs (re-entrant).
        self.lock = threading.RLock()
        self._fmu = None
        self._instantiated = False
        self._closed = False
        self._fresh = True
        self._initial = None       # (key, FMU state) of initial_state()
        self._plans = {}           # run_from's value references and array types
        self._set_plans = {}       # initial_state's, per list of names
        self.time = 0.0
        self.unzip_dir = extract(str(self.path))
        try:
            with _fmpy_lock:
                self._fmu = FMU2Slave(
                    guid=self.model_description.guid, unzipDirectory=self.unzip_dir,
                    modelIdentifier=self.model_description.coSimulation.modelIdentifier,
                    instanceName=instance_name)
                try:
                    self._fmu.instantiate(callbacks=self._callbacks,
                                          loggingOn=debug_logging)
                except Exception:
                    logged = [m for _, _, m in self.messages]
                    raise FmuError(logged[-1] if logged else "fmi2Instantiate failed",
                                   messages=logged) from None
                self._instantiated = True
        except BaseException:
            self.close()
            raise
        # Closed at exit if still open; close() takes this off again (not
        # while atexit runs it, which older Python 3.10 releases mishandle).
        self._at_exit = lambda: self.close(_at_exit=True)
        atexit.register(self._at_exit)

    # --- plumbing --------------------------------------------------------

    def _make_callbacks(self):
        # Not fmpy.logging.addLoggerProxy: it keeps one process-wide logger,
        # so every session (or simulate_fmu call) redirects all messages to
        # its own, and a closed session's freed callback would be called.
        # The FMU's native bridge calls logger(..., "%s", text): a callback
        # with one fixed argument more reads the text (the first variadic
        # argument travels like a fixed one on x86-64, aarch64 Linux and
        # Win64); pythonfmu's own binaries pass the text as the format.
        from fmpy import fmi2

        def logger(env, instance, status, category, message, argument):
            if message == b"%s" and argument:
                message = ctypes.string_at(argument)
            self.messages.append((int(status), (category or b"").decode(errors="replace"),
                                  (message or b"").decode(errors="replace")))

        self._logger = ctypes.CFUNCTYPE(
            None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
            ctypes.c_char_p, ctypes.c_void_p)(logger)  # kept alive with the session
        callbacks = fmi2.fmi2CallbackFunctions()
        callbacks.logger = ctypes.cast(self._logger, fmi2.fmi2CallbackLoggerTYPE)
        callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
        callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
        return callbacks

    def _call(self, what, function, *args, value_error=False):
        from fmpy.fmi1 import FMICallException

        with self.lock:
            first = len(self.messages)
            try:
                return function(*args)
            except FMICallException as e:
                logged = [m for _, _, m in self.messages[first:]]
                text = logged[-1] if logged else f"{what} failed with status {e.status}"
                cls = FmuValueError if value_error else FmuError
                raise cls(text, status=e.status, messages=logged) from None

    def _by_type(self, names):
        groups = {}
        for name in names:
            var = self.variables.get(name)
            if var is None:
                raise KeyError(f"the FMU has no variable {name!r}")
            groups.setdefault(var.type, []).append(var)
        return groups

    # --- values ----------------------------------------------------------

    @_locked
    def set(self, values):
        """Set parameters or inputs from a ``{name: value}`` mapping (SI units).

        Raises
        ------
        FmuValueError
            (a ValueError) naming the variable and its allowed range, if the
            FMU rejects a value.
        """
        groups = self._by_type(values)
        setters = {"Real": self._fmu.setReal, "Integer": self._fmu.setInteger,
                   "Boolean": self._fmu.setBoolean}
        for vtype, variables in groups.items():
            vrs = [v.valueReference for v in variables]
            vals = [values[v.name] for v in variables]
            if vtype == "Real":
                vals = [float(x) for x in vals]
            elif vtype == "Integer":
                vals = [int(x) for x in vals]
            else:
                vals = [bool(x) for x in vals]
            self._call("set", setters[vtype], vrs, vals, value_error=True)

    @_locked
    def get(self, names):
        """Read variables; returns ``{name: value}``."""
        groups = self._by_type(names)
        getters = {"Real": self._fmu.getReal, "Integer": self._fmu.getInteger,
                   "Boolean": self._fmu.getBoolean}
        out = {}
        for vtype, variables in groups.items():
            vals = self._call("get", getters[vtype], [v.valueReference for v in variables])
            for v, x in zip(variables, vals):
                out[v.name] = bool(x) if vtype == "Boolean" else x
        return {n: out[n] for n in names}

    _KINDS = {"Real": ("fmi2GetReal", "fmi2SetReal", ctypes.c_double, float),
              "Integer": ("fmi2GetInteger", "fmi2SetInteger", ctypes.c_int, int),
              "Boolean": ("fmi2GetBoolean", "fmi2SetBoolean", ctypes.c_int, bool)}

    def _prepared(self, names, setting):
        """``[(FMI function, value references, count, array type, positions
        in names, converter)]``: the calls :meth:`get` or :meth:`set` makes
        for ``names``, one per type in the order of :meth:`_by_type`."""
        groups = {}
        for position, name in enumerate(names):
            var = self.variables.get(name)
            if var is None:
                raise KeyError(f"the FMU has no variable {name!r}")
            groups.setdefault(var.type, []).append((position, var.valueReference))
        calls = []
        for vtype, members in groups.items():
            get_name, set_name, ctype, convert = self._KINDS[vtype]
            vrs = [vr for _, vr in members]
            calls.append((self._fmu._functions[set_name if setting else get_name],
                          (ctypes.c_uint * len(vrs))(*vrs), len(vrs), ctype * len(vrs),
                          [p for p, _ in members], convert))
        return calls

    def getter(self, names):
        """``get() -> [value, ...]``: :meth:`get` of ``names`` as a list in
        their order, through value-reference arrays prepared here (the same
        FMI calls and values: float, int, bool). For a master's every step;
        the caller holds :attr:`lock` around its run."""
        calls = [(function, vrs, n, array(), positions, convert is bool)
                 for function, vrs, n, array, positions, convert in self._prepared(names, False)]
        component, out = self._fmu.component, [None] * len(names)

        def get():
            for function, vrs, n, buffer, positions, boolean in calls:
                first = len(self.messages)
                code = function(component, vrs, n, buffer)
                if code > 1:
                    self._check("get", code, first)
                if boolean:
                    for p, x in zip(positions, buffer):
                        out[p] = bool(x)
                else:
                    for p, x in zip(positions, buffer):
                        out[p] = x
            return out
        return get

    def setter(self, names):
        """``set(values)``: :meth:`set` of ``names`` to ``values`` (a
        sequence in their order), as :meth:`getter` prepares its calls."""
        calls = self._prepared(names, True)
        component = self._fmu.component

        def set_values(values):
            for function, vrs, n, array, positions, convert in calls:
                data = array(*[convert(values[p]) for p in positions])
                first = len(self.messages)
                code = function(component, vrs, n, data)
                if code > 1:
                    self._check("set", code, first, value_error=True)
        return set_values

    def stepper(self):
        """``step(t, h)``: fmi2DoStep from ``t`` by ``h`` [s], as
        :meth:`step` calls it (the caller keeps :attr:`time`)."""
        function, component = self._fmu._functions["fmi2DoStep"], self._fmu.component

        def do_step(t, h):
            first = len(self.messages)
            code = function(component, t, h, 1)
            if code > 1:
                self._check("fmi2DoStep", code, first)
        return do_step

    # --- runs ------------------------------------------------------------

    @_locked
    def start(self, parameters=None, inputs=None, start_time=0.0):
        """Reset the instance and initialize it with the given values."""
        self.enter_initialization(parameters, inputs, start_time)
        self.exit_initialization()

    @_locked
    def enter_initialization(self, parameters=None, inputs=None, start_time=0.0):
        """Reset the instance, enter initialization mode at ``start_time``
        [s] and set the given values; :meth:`exit_initialization` ends it
        (a master exchanges connected values in between)."""
        if not self._fresh:
            self._call("fmi2Reset", self._fmu.reset)
        self._fresh = False
        self.messages.clear()
        self._call("fmi2SetupExperiment", self._fmu.setupExperiment, None, start_time)
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)
        values = dict(parameters or {})
        values.update(inputs or {})
        if values:
            self.set(values)
        self.time = start_time

    @_locked
    def exit_initialization(self):
        """Leave initialization mode (fmi2ExitInitializationMode)."""
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode,
                   value_error=True)

    @_locked
    def step(self, step_size):
        """Advance by ``step_size`` seconds."""
        self._call("fmi2DoStep", self._fmu.doStep, self.time, step_size)
        self.time += step_size

    @_locked
    def simulate(self, parameters, stop_time, output_interval, outputs,
                 inputs=None, input_function=None, start_time=0.0):
        """Run from ``start_time`` to ``stop_time`` [s], sampling ``outputs``
        every ``output_interval`` [s].

        ``input_function(t)``, if given, returns a ``{name: value}`` mapping
        of inputs to hold over the step that starts at ``t``.
        """
        span = stop_time - start_time
        n = int(round(span / output_interval)) if output_interval > 0 else 0
        if n < 1 or abs(n * output_interval - span) > 1e-9 * max(1.0, abs(span)):
            raise ValueError(f"stop_time - start_time = {span!r} s must be a positive "
                             f"multiple of output_interval = {output_interval!r} s")
        self.start(parameters, inputs, start_time=start_time)
        times = start_time + np.arange(n + 1) * output_interval
        columns = {name: np.empty(n + 1) for name in outputs}
        row = self.get(outputs)
        for name in outputs:
            columns[name][0] = row[name]
        for i in range(n):
            if input_function is not None:
                self.set(input_function(times[i]))
            self._call("fmi2DoStep", self._fmu.doStep, times[i], output_interval)
            row = self.get(outputs)
            for name in outputs:
                columns[name][i + 1] = row[name]
        self.time = times[-1]
        return Trajectory(times, columns)

    @_locked
    def final(self, parameters, stop_time, outputs, inputs=None, start_time=0.0):
        """Run from ``start_time`` to ``stop_time`` [s] in one communication
        step; return the outputs there."""
        self.start(parameters, inputs, start_time=start_time)
        self.step(stop_time - start_time)
        return self.get(outputs)

    # --- FMU state -------------------------------------------------------

    @_locked
    def get_state(self):
        """Opaque FMU state (fmi2GetFMUstate); free it with :meth:`free_state`."""
        return self._call("fmi2GetFMUstate", self._fmu.getFMUstate)

    @_locked
    def set_state(self, state):
        self._call("fmi2SetFMUstate", self._fmu.setFMUstate, state)

    @_locked
    def initial_state(self, parameters, inputs=None, start_time=0.0):
        """FMU state right after initialization with these values.

        Cached for the last set of values asked for, so repeated runs of
        one subject skip reset and initialization; the session owns (and
        frees) the state. With threads, hold :attr:`lock` from this call
        until the last run from the state: another thread's call for other
        values frees it.

        A new set of values costs one reset, initialization and
        fmi2GetFMUstate, made directly with value-reference arrays prepared
        once per list of names (the N-RM search does this once per subject:
        the per-call overhead of the generic path is what a native FMU's
        search time would be made of). Raises as :meth:`start` does.
        """
        values = dict(parameters)
        values.update(inputs or {})
        key = (tuple(values.items()), start_time)
        if self._initial is not None and self._initial[0] == key:
            return self._initial[1]
        self._drop_initial()
        self._fast_start(values, start_time)
        state = ctypes.c_void_p()       # fmi2FMUstate
        self._check("fmi2GetFMUstate", self._fmu._functions["fmi2GetFMUstate"](
            self._fmu.component, ctypes.byref(state)), len(self.messages))
        self._initial = (key, state)
        return state

    def _setters(self, names):
        """The prepared set calls for ``names``: ``(function name, value
        references, array type, positions in names, converter)`` per type."""
        plan = self._set_plans.get(names)
        if plan is None:
            kinds = {"Real": ("fmi2SetReal", ctypes.c_double, float),
                     "Integer": ("fmi2SetInteger", ctypes.c_int, int),
                     "Boolean": ("fmi2SetBoolean", ctypes.c_int, bool)}
            plan = []
            for vtype, variables in self._by_type(names).items():
                fname, ctype, convert = kinds[vtype]
                vrs = [v.valueReference for v in variables]
                plan.append((fname, (ctypes.c_uint * len(vrs))(*vrs), ctype * len(vrs),
                             [names.index(v.name) for v in variables], convert))
            self._set_plans[names] = plan
        return plan

    def _check(self, what, code, first, value_error=False):
        """Raise as :meth:`_call` does if ``code`` is worse than fmi2Warning."""
        if code > 1:
            logged = [m for _, _, m in self.messages[first:]]
            text = logged[-1] if logged else f"{what} failed with status {code}"
            cls = FmuValueError if value_error else FmuError
            raise cls(text, status=code, messages=logged)

    def _fast_start(self, values, start_time):
        """:meth:`start` with ``values`` (parameters and inputs), through the
        prepared calls of :meth:`_setters`."""
        names = tuple(values)
        plan = self._setters(names)
        functions, component = self._fmu._functions, self._fmu.component
        if not self._fresh:
            self._check("fmi2Reset", functions["fmi2Reset"](component), len(self.messages))
        self._fresh = False
        self.messages.clear()
        self._check("fmi2SetupExperiment", functions["fmi2SetupExperiment"](
            component, 0, 0.0, start_time, 0, 0.0), 0)
        self._check("fmi2EnterInitializationMode",
                    functions["fmi2EnterInitializationMode"](component), 0)
        ordered = list(values.values())
        for fname, vrs, array, positions, convert in plan:
            data = array(*[convert(ordered[i]) for i in positions])
            self._check("set", functions[fname](component, vrs, len(positions), data), 0,
                        value_error=True)
        self.time = start_time
        self._check("fmi2ExitInitializationMode",
                    functions["fmi2ExitInitializationMode"](component), 0, value_error=True)

    def _drop_initial(self):
        if self._initial is not None:
            state, self._initial = self._initial[1], None
            try:
                self.free_state(state)
            except FmuError:
                pass

    @_locked
    def restore(self, state, time):
        """Continue from a saved state taken at ``time`` [s]."""
        self.set_state(state)
        self.time = time

    @_locked
    def run_from(self, state, time, inputs, step_size, outputs):
        """One run from a saved state: restore ``state`` (taken at ``time``
        [s]), set the Real ``inputs`` (``{name: value}``), advance by
        ``step_size`` [s] in one step and return the Real ``outputs``
        (``{name: value}``).

        The same calls as :meth:`restore`, :meth:`set`, :meth:`step` and
        :meth:`get`, made directly with the value references and arrays
        prepared once per list of names: the N-RM search makes this run a
        few times per subject. Raises as those do.
        """
        names = tuple(inputs)
        plan = self._plans.get((names, tuple(outputs)))
        if plan is None:
            for name in names + tuple(outputs):
                var = self.variables.get(name)
                if var is None or var.type != "Real":
                    raise KeyError(f"the FMU has no Real variable {name!r}")
            vr_in = [self.variables[n].valueReference for n in names]
            vr_out = [self.variables[n].valueReference for n in outputs]
            plan = ((ctypes.c_uint * len(vr_in))(*vr_in), len(vr_in),
                    (ctypes.c_uint * len(vr_out))(*vr_out), len(vr_out),
                    ctypes.c_double * len(vr_in), ctypes.c_double * len(vr_out))
            self._plans[(names, tuple(outputs))] = plan
        vr_in, n_in, vr_out, n_out, in_type, out_type = plan
        functions, component = self._fmu._functions, self._fmu.component
        first = len(self.messages)
        values = in_type(*[float(inputs[n]) for n in names])
        result = out_type()
        code = functions["fmi2SetFMUstate"](component, state)
        what, value_error = "fmi2SetFMUstate", False
        if code <= 1:
            code = functions["fmi2SetReal"](component, vr_in, n_in, values)
            what, value_error = "set", True
        if code <= 1:
            code = functions["fmi2DoStep"](component, time, step_size, 1)
            what, value_error = "fmi2DoStep", False
        if code <= 1:
            code = functions["fmi2GetReal"](component, vr_out, n_out, result)
            what = "get"
        if code > 1:                # worse than fmi2Warning
            # The instance is in error until reset: the cached initial
            # state must not be restored into it (restoring keeps the error).
            self._drop_initial()
            self._check(what, code, first, value_error)
        self.time = time + step_size
        return dict(zip(outputs, result))

    @_locked
    def free_state(self, state):
        self._check("fmi2FreeFMUstate", self._fmu._functions["fmi2FreeFMUstate"](
            self._fmu.component, ctypes.byref(state)), len(self.messages))

    @_locked
    def serialize_state(self, state):
        return bytes(self._call("fmi2SerializeFMUstate", self._fmu.serializeFMUstate, state))

    @_locked
    def deserialize_state(self, data):
        return self._call("fmi2DeSerializeFMUstate", self._fmu.deSerializeFMUstate,
                          bytes(data))

    @_locked
    def close(self, _at_exit=False):
        """Free the instance, unload the library, delete the extraction folder.

        Idempotent; FMU states of this session become invalid. Also run at
        interpreter exit for a session still open.
        """
        if self._closed:
            return
        self._closed = True
        at_exit = getattr(self, "_at_exit", None)
        if at_exit is not None and not _at_exit:
            atexit.unregister(at_exit)
        self._at_exit = None
        self._initial = None
        fmu, self._fmu = self._fmu, None
        if fmu is not None:
            with _fmpy_lock:
                if self._instantiated:
                    try:
                        fmu.fmi2FreeInstance(fmu.component)
                    except Exception:
                        pass
                # Linux: our native bridge, safe to unload. Elsewhere the binary
                # is pythonfmu's, whose unloading would finalize this Python.
                if sys.platform.startswith("linux"):
                    try:
                        fmu.freeLibrary()
                    except Exception:
                        pass
        if self.unzip_dir:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)


_shared = {}


def _default_key(kind=None):
    """What the default FMU's location depends on (see nrm.fmi.cache)."""
    from nrm.fmi.cache import kind_key
    return ("default", kind) + kind_key()


#: How often each thread asked :func:`shared_session` for the default FMU.
_asked = threading.local()


def default_fmu_asks():
    """How many times this thread has asked for the default FMU's shared
    session (a command compares the count before and after it ran)."""
    return getattr(_asked, "count", 0)


def default_fmu_used(since=None):
    """The path of the default LumbarExtensor FMU if this process has a
    shared session on it (for the current environment), else None; with
    ``since`` (a :func:`default_fmu_asks` count), None also when this thread
    has not asked for it since then (an earlier command opened it)."""
    if since is not None and default_fmu_asks() == since:
        return None
    session = _shared.get(_default_key())
    return None if session is None or session._closed else session.path


def shared_session(fmu_path=None, kind=None):
    """The process-wide session for an FMU (default: the cached LumbarExtensor
    of the kind asked for, see :func:`nrm.fmi.cache.requested_kind`).

    Created on first use and reused afterwards: one unzip, one library load
    and one instance per process, shared by its threads (see the module
    notes on :attr:`FmuSession.lock`). The default FMU is located once (its
    sources are hashed to find the cached build) for the same environment.
    ``kind`` (``"native"`` or ``"python"``) applies to the default FMU only.
    """
    alias = None
    if fmu_path is None:
        _asked.count = default_fmu_asks() + 1
        alias = _default_key(kind)
        session = _shared.get(alias)
        if session is not None and not session._closed:
            return session
        from nrm.fmi.cache import fmu_path as locate
        fmu_path = locate(kind=kind)
    key = str(Path(fmu_path).resolve())
    with _shared_lock:          # two threads asking first get one session
        session = _shared.get(key)
        if session is None or session._closed:
            session = _shared[key] = FmuSession(fmu_path)
        if alias is not None:
            _shared[alias] = session
    return session
