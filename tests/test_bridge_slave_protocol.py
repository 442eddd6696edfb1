"""The native bridge's slave protocol (``fmu_src/native``), as a host sees it.

A probe slave (not a model) behind the LumbarExtensor binary, driven through
fmpy's FMU2Slave: statuses, messages, log categories, reset, setup arguments
and FMU states, calls from other threads, the rejections the bridge makes
itself and failed gets, also with a slave that misbehaves on purpose.
(tests/test_native_bridge.py: process exit, loading and the binary.)
"""

import ctypes
import json
import math
import re
import sys
import threading
import zipfile
from pathlib import Path

import pytest
from fmpy import extract, fmi2, read_model_description
from fmpy.fmi2 import FMU2Slave


pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the native bridge is the Linux binary")

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                          ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p)


# --- the slave protocol, with a probe slave -----------------------------------------------

PROBE = '''
"""A slave that exercises the native bridge's protocol (not a model)."""
import json

slave_class = "Probe"
constructed = []


class Msg:
    def __init__(self, status, category, msg):
        self.status, self.category, self.msg = status, category, msg


class Probe:
    def __init__(self, **kwargs):
        if kwargs["guid"] == "raise":
            raise RuntimeError("refusing GUID raise")
        constructed.append(kwargs["instance_name"])
        self.kwargs = kwargs
        self.invalid = []  # what the bridge passed to _invalidate, until reset
        if kwargs["guid"] != "no-invalidate":
            self._invalidate = self._record_invalid
        self.queue = [Msg(0, "logA", "constructed")]
        if kwargs["guid"] == "log-error":
            self.queue.append(Msg(3, "logStatusError", "constructor logged an error"))
        self.setup = (None, None, None)
        self.resets = 0
        self.mode = 0
        self.x = 0.0
        self.no_prior = None

    def _get_log_queue(self):
        return self.queue

    def _record_invalid(self, message):  # as ModelSlave: invalid until reset
        if self.kwargs["guid"] == "invalidate-raises":
            raise RuntimeError("cannot invalidate")
        self.invalid.append(message)

    def setup_experiment(self, start, stop, tol):
        self.setup = (start, stop, tol)

    def enter_initialization_mode(self):
        self.queue.append(Msg(0, "logB", "entering"))

    def exit_initialization_mode(self):
        pass

    def do_step(self, t, h, no_prior):
        self.no_prior = no_prior
        if self.invalid:
            self.queue.append(Msg(3, None, "invalid until reset"))
            return False
        if self.mode == 1:
            return False
        if self.mode == 2:
            return 1 / 0
        if self.mode == 3:
            self.queue.append(Msg(1, "logStatusWarning", "a warning"))
        if self.mode == 4:
            self.queue.append(Msg(3, None, "an error, no category"))
        if self.mode == 5:
            self.queue.append(Msg(0, "logA", "A %s %d 100%"))
            self.queue.append(Msg(0, "logB", "B"))
            self.queue.append(Msg(0, None, "no category"))
        self.x += h
        return True

    def terminate(self):
        pass

    def reset(self):
        self.resets += 1
        self.x = 0.0
        self.invalid.clear()

    def get_real(self, vrs):
        if 99 in vrs:
            return [0.0] * (len(vrs) + 1)
        table = {0: self.x, 1: self.setup[0],
                 2: -1.0 if self.setup[1] is None else self.setup[1],
                 3: -1.0 if self.setup[2] is None else self.setup[2], 96: "x"}
        return [table[vr] for vr in vrs]

    def get_integer(self, vrs):
        table = {0: self.mode, 1: len(constructed), 2: self.resets, 3: len(self.invalid),
                 95: 2 ** 40, 98: "seven"}
        return [table[vr] for vr in vrs]

    def get_boolean(self, vrs):
        table = {0: self.kwargs["logging_on"], 1: self.kwargs["visible"],
                 2: bool(self.no_prior), 3: not self.invalid}
        return [table[vr] for vr in vrs]

    def get_string(self, vrs):
        table = {0: self.kwargs["instance_name"], 1: self.kwargs["guid"],
                 2: self.kwargs["resources"], 3: "grüße", 97: b"bytes",
                 4: self.invalid[-1] if self.invalid else ""}
        return [table[vr] for vr in vrs]

    def set_real(self, vrs, values):
        for vr, v in zip(vrs, values):
            if vr != 0:
                raise KeyError(vr)
            self.x = v

    def set_integer(self, vrs, values):
        self.mode = values[0]

    def set_boolean(self, vrs, values):
        pass

    def set_string(self, vrs, values):
        self.queue.append(Msg(0, "logA", "strings " + "|".join(values)))

    def _get_fmu_state(self):
        return {"x": self.x}

    def _set_fmu_state(self, state):
        self.x = state["x"]

    @staticmethod
    def _fmu_state_to_bytes(state):
        return json.dumps(state).encode()

    @staticmethod
    def _fmu_state_from_bytes(data):
        return json.loads(data.decode())
'''


class Host:
    """An fmpy-loaded FMU folder with a logger that keeps every message and
    raw calls that return the FMI status."""

    def __init__(self, folder, guid="probe", name="probe", logging_on=False,
                 model_identifier="LumbarExtensor"):
        self.messages = []
        self._logger = LOGGER(self._log)
        self.callbacks = fmi2.fmi2CallbackFunctions()
        self.callbacks.logger = ctypes.cast(self._logger, fmi2.fmi2CallbackLoggerTYPE)
        self.callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
        self.callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
        self.fmu = FMU2Slave(guid=guid, unzipDirectory=str(folder),
                             modelIdentifier=model_identifier, instanceName=name)
        try:
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=logging_on)
        except Exception:
            pass
        self.component = self.fmu.component

    def _log(self, env, name, status, category, fmt, arg):
        text = ctypes.string_at(arg) if fmt == b"%s" and arg else fmt
        self.messages.append((status, (category or b"").decode(), text.decode(),
                              (name or b"").decode()))

    def raw(self, function, argtypes, *args):
        f = getattr(self.fmu.dll, function)
        f.argtypes, f.restype = [ctypes.c_void_p] + argtypes, ctypes.c_int
        return f(self.component, *args)

    def step(self, t=0.0, h=1.0):
        return self.raw("fmi2DoStep", [ctypes.c_double, ctypes.c_double, ctypes.c_int], t, h, 1)

    def values(self, kind, vrs):
        ctype = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int,
                 "String": ctypes.c_char_p}[kind]
        refs = (ctypes.c_uint * len(vrs))(*vrs)
        out = (ctype * len(vrs))()
        status = self.raw(f"fmi2Get{kind}", [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p],
                          refs, len(vrs), out)
        return status, list(out)

    def set_integer(self, vr, value):
        refs, vals = (ctypes.c_uint * 1)(vr), (ctypes.c_int * 1)(value)
        return self.raw("fmi2SetInteger", [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p],
                        refs, 1, vals)

    def start(self, **setup):
        self.fmu.setupExperiment(**setup)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def unload(self):
        if self.component is not None:
            self.fmu.fmi2FreeInstance(self.component)
            self.component = None
        self.fmu.freeLibrary()


@pytest.fixture(scope="module")
def probe_folder(fmu_path, tmp_path_factory):
    """An FMU folder with the LumbarExtensor binary and the probe slave."""
    folder = tmp_path_factory.mktemp("probe fmu %41")  # a space and a % to escape
    with zipfile.ZipFile(fmu_path) as z:
        for name in z.namelist():
            if name.startswith("binaries/linux64/") or name == "resources/libpython.txt":
                z.extract(name, folder)
    resources = folder / "resources"
    resources.mkdir(exist_ok=True)
    (resources / "nrm_bridge_probe_slave.py").write_text(PROBE)
    (resources / "slavemodule.txt").write_text("nrm_bridge_probe_slave\n")
    return folder


@pytest.fixture
def probe(probe_folder):
    host = Host(probe_folder)
    assert host.component is not None, host.messages
    yield host
    host.unload()


def test_guid_mismatch_refuses_to_instantiate(fmu_path, tmp_path):
    """Needs the adapter's GUID check (the FMUs' shared slave in fmu_src/common compares
    the ``guid`` keyword argument the bridge passes); fails until it does."""
    md = read_model_description(str(fmu_path))
    folder = extract(str(fmu_path), unzipdir=str(tmp_path / "fmu"))
    host = Host(folder, guid="{00000000-0000-0000-0000-000000000000}",
                model_identifier=md.coSimulation.modelIdentifier)
    assert host.component is None
    assert host.fmu is not None
    errors = [m for m in host.messages if m[0] == ERROR]
    assert len(errors) == 1, host.messages
    assert "fmi2Instantiate" in errors[0][2] and "GUID" in errors[0][2]
    assert "00000000-0000-0000-0000-000000000000" in errors[0][2]
    host.unload()


def test_probe_gets_its_keyword_arguments(probe_folder):
    host = Host(probe_folder, guid="g-1", name="named", logging_on=True)
    try:
        assert host.values("String", [0, 1, 2, 3]) == (
            OK, [b"named", b"g-1", str(probe_folder / "resources").encode(),
                 "grüße".encode()])
        assert host.values("Boolean", [0, 1]) == (OK, [1, 0])
        # The resources folder went onto sys.path for the import only.
        assert str(probe_folder / "resources") not in sys.path
        # Logging on: the constructor's message arrived, with the instance name.
        assert (OK, "logA", "constructed", "named") in host.messages
    finally:
        host.unload()


def test_constructor_exception_fails_instantiate_with_its_message(probe_folder):
    host = Host(probe_folder, guid="raise")
    assert host.component is None
    assert [(s, c) for s, c, _, _ in host.messages] == [(ERROR, "logStatusError")]
    assert "RuntimeError: refusing GUID raise" in host.messages[0][2]
    host.unload()
    host = Host(probe_folder, guid="log-error")
    assert host.component is None
    assert any("constructor logged an error" in m[2] for m in host.messages)
    host.unload()


def test_step_statuses(probe):
    probe.start()
    assert probe.step() == OK
    assert probe.set_integer(0, 1) == OK
    assert probe.step() == DISCARD and not [m for m in probe.messages if m[0] >= ERROR]
    probe.set_integer(0, 3)
    assert probe.step() == WARNING
    probe.set_integer(0, 4)
    assert probe.step() == ERROR
    assert probe.messages[-1][:3] == (ERROR, "logStatusError", "an error, no category")
    probe.set_integer(0, 2)
    assert probe.step() == ERROR
    status, category, text, name = probe.messages[-1]
    assert (status, category, name) == (ERROR, "logStatusError", "probe")
    assert text.startswith("fmi2DoStep: ZeroDivisionError: division by zero")
    # An exception is fmi2Error, not fmi2Fatal: the bridge goes on, and has
    # told the slave (_invalidate), which refuses to step until fmi2Reset.
    assert probe.values("Boolean", [3]) == (OK, [0])
    assert probe.values("String", [4]) == (OK, [text.encode()])
    probe.set_integer(0, 0)
    assert probe.step() == ERROR
    assert probe.values("Real", [0]) == (OK, [3.0])  # three steps were taken
    assert probe.values("Boolean", [2]) == (OK, [1])  # noSetFMUStatePriorToCurrentPoint
    assert probe.raw("fmi2Reset", []) == OK
    probe.start()
    assert probe.step() == OK and probe.values("Real", [0]) == (OK, [1.0])


def test_calls_from_other_threads(probe):
    """fmpy calls with the GIL released; any thread may drive the FMU, the
    GIL is taken in every call."""
    probe.start()
    statuses = []
    workers = [threading.Thread(target=lambda: statuses.append(probe.step()))
               for _ in range(4)]
    for w in workers:
        w.start()
        w.join(60)
    assert statuses == [OK] * 4
    assert probe.values("Real", [0]) == (OK, [4.0])


def test_getter_results_are_checked(probe):
    status, _ = probe.values("Real", [0, 99])
    assert status == ERROR and "get_real returned 3 values for 2" in probe.messages[-1][2]
    status, _ = probe.values("Integer", [98])
    assert status == ERROR and "get_integer returned a str" in probe.messages[-1][2]
    status, _ = probe.values("String", [97])
    assert status == ERROR and "get_string returned a bytes" in probe.messages[-1][2]
    refs, vals = (ctypes.c_uint * 1)(5), (ctypes.c_double * 1)(1.0)
    assert probe.raw("fmi2SetReal", [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p],
                     refs, 1, vals) == ERROR
    assert re.fullmatch(r"fmi2SetReal: KeyError: 5 \(nrm_bridge_probe_slave\.py:\d+\)",
                        probe.messages[-1][2]), probe.messages[-1]
    assert probe.values("Real", [0]) == (OK, [0.0])


def test_setup_experiment_arguments_and_reset_keeps_the_object(probe):
    probe.start(startTime=2.5, stopTime=9.0, tolerance=1e-6)
    assert probe.values("Real", [1, 2, 3]) == (OK, [2.5, 9.0, 1e-6])
    _, (built,) = probe.values("Integer", [1])
    probe.step(2.5, 1.0)
    assert probe.raw("fmi2Reset", []) == OK
    assert probe.values("Integer", [1, 2]) == (OK, [built, 1])  # reset(), not a new slave
    probe.start(startTime=0.0)
    assert probe.values("Real", [0, 1, 2, 3]) == (OK, [0.0, 0.0, -1.0, -1.0])


def test_log_categories(probe):
    probe.start()
    probe.set_integer(0, 5)
    probe.messages.clear()
    probe.step()
    assert probe.messages == []  # logging off: only errors reach the host
    cats = (ctypes.c_char_p * 1)(b"logA")
    assert probe.raw("fmi2SetDebugLogging", [ctypes.c_int, ctypes.c_size_t, ctypes.c_void_p],
                     1, 1, cats) == OK
    probe.step()
    assert [m[2] for m in probe.messages] == ["A %s %d 100%"]  # passed through "%s"
    probe.messages.clear()
    assert probe.raw("fmi2SetDebugLogging", [ctypes.c_int, ctypes.c_size_t, ctypes.c_void_p],
                     1, 0, None) == OK
    probe.step()
    assert [(m[1], m[2]) for m in probe.messages] == [
        ("logA", "A %s %d 100%"), ("logB", "B"), ("logAll", "no category")]
    probe.messages.clear()
    probe.set_integer(0, 4)
    assert probe.raw("fmi2SetDebugLogging", [ctypes.c_int, ctypes.c_size_t, ctypes.c_void_p],
                     0, 1, cats) == OK
    assert probe.step() == ERROR and len(probe.messages) == 1  # errors always


def test_fmu_states(probe):
    probe.start()
    probe.step(0.0, 1.0)
    state = ctypes.c_void_p()
    get = [ctypes.c_void_p]
    assert probe.raw("fmi2GetFMUstate", get, ctypes.byref(state)) == OK and state.value
    first = state.value
    probe.step(1.0, 1.0)
    # *state set: the state is replaced, in place.
    assert probe.raw("fmi2GetFMUstate", get, ctypes.byref(state)) == OK
    assert state.value == first
    probe.step(2.0, 1.0)
    assert probe.raw("fmi2SetFMUstate", [ctypes.c_void_p], state) == OK
    assert probe.values("Real", [0]) == (OK, [2.0])
    size = ctypes.c_size_t()
    assert probe.raw("fmi2SerializedFMUstateSize", [ctypes.c_void_p, ctypes.c_void_p],
                     state, ctypes.byref(size)) == OK
    buf = ctypes.create_string_buffer(size.value)
    assert probe.raw("fmi2SerializeFMUstate", [ctypes.c_void_p, ctypes.c_void_p,
                                               ctypes.c_size_t], state, buf, size) == OK
    assert json.loads(buf.raw) == {"x": 2.0}
    small = ctypes.create_string_buffer(2)
    assert probe.raw("fmi2SerializeFMUstate", [ctypes.c_void_p, ctypes.c_void_p,
                                               ctypes.c_size_t], state, small, 2) == ERROR
    other = ctypes.c_void_p()
    data = json.dumps({"x": 7.0}).encode()
    assert probe.raw("fmi2DeSerializeFMUstate", [ctypes.c_char_p, ctypes.c_size_t,
                                                 ctypes.c_void_p],
                     data, len(data), ctypes.byref(other)) == OK
    assert probe.raw("fmi2SetFMUstate", [ctypes.c_void_p], other) == OK
    assert probe.values("Real", [0]) == (OK, [7.0])
    for s in (state, other):
        assert probe.raw("fmi2FreeFMUstate", [ctypes.c_void_p], ctypes.byref(s)) == OK
        assert s.value is None
    # A freed (or foreign) state is refused, not dereferenced.
    assert probe.raw("fmi2SetFMUstate", [ctypes.c_void_p], first) == ERROR
    assert "not an FMU state of this instance" in probe.messages[-1][2]
    # States still held at fmi2FreeInstance are freed with the instance.
    assert probe.raw("fmi2GetFMUstate", get, ctypes.byref(ctypes.c_void_p())) == OK


def test_unsupported_and_status_functions(probe):
    value = ctypes.c_int(7)
    assert probe.raw("fmi2GetBooleanStatus", [ctypes.c_int, ctypes.c_void_p],
                     3, ctypes.byref(value)) == OK and value.value == 0  # fmi2Terminated
    assert probe.raw("fmi2GetStatus", [ctypes.c_int, ctypes.c_void_p],
                     0, ctypes.byref(value)) == DISCARD
    real = ctypes.c_double()
    assert probe.raw("fmi2GetRealStatus", [ctypes.c_int, ctypes.c_void_p],
                     2, ctypes.byref(real)) == DISCARD
    assert probe.raw("fmi2CancelStep", []) == ERROR
    assert "asynchronous stepping not supported" in probe.messages[-1][2]
    assert probe.raw("fmi2GetDirectionalDerivative",
                     [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p, ctypes.c_size_t,
                      ctypes.c_void_p, ctypes.c_void_p], None, 0, None, 0, None, None) == ERROR
    assert "not supported" in probe.messages[-1][2]
    for f in ("fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives"):
        assert probe.raw(f, [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p,
                             ctypes.c_void_p], None, 0, None, None) == ERROR
    # A NULL component is an error, not a crash.
    step = probe.fmu.dll.fmi2DoStep
    step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    step.restype = ctypes.c_int
    assert step(None, 0.0, 1.0, 1) == ERROR
    for f, expected in (("fmi2GetVersion", b"2.0"), ("fmi2GetTypesPlatform", b"default")):
        function = getattr(probe.fmu.dll, f)
        function.argtypes, function.restype = [], ctypes.c_char_p
        assert function() == expected


def test_set_string_reaches_the_slave(probe):
    refs = (ctypes.c_uint * 2)(0, 1)
    vals = (ctypes.c_char_p * 2)("ä".encode(), b"b")
    ctypes_args = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
    probe.raw("fmi2SetDebugLogging", [ctypes.c_int, ctypes.c_size_t, ctypes.c_void_p], 1, 0, None)
    assert probe.raw("fmi2SetString", ctypes_args, refs, 2, vals) == OK
    assert probe.messages[-1][2] == "strings ä|b"
    vals = (ctypes.c_char_p * 2)(b"a", None)
    assert probe.raw("fmi2SetString", ctypes_args, refs, 2, vals) == ERROR


def test_model_exchange_is_refused(probe_folder):
    host = Host(probe_folder)
    try:
        inst = host.fmu.dll.fmi2Instantiate
        inst.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                         ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
        inst.restype = ctypes.c_void_p
        uri = (Path(probe_folder) / "resources").as_uri().encode()
        assert inst(b"me", 0, b"probe", uri, ctypes.byref(host.callbacks), 0, 0) is None
        assert "co-simulation only" in host.messages[-1][2]
    finally:
        host.unload()


# --- rejections made in the bridge itself ----------------------------------------------

_ARRAY = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
_one_vr = lambda: (ctypes.c_uint * 1)(0)  # noqa: E731
REJECTIONS = {
    "fmi2SetReal NULL values":
        lambda h: h.raw("fmi2SetReal", _ARRAY, _one_vr(), 1, None),
    "fmi2GetReal NULL values":
        lambda h: h.raw("fmi2GetReal", _ARRAY, _one_vr(), 1, None),
    "fmi2GetInteger NULL references":
        lambda h: h.raw("fmi2GetInteger", _ARRAY, None, 1, (ctypes.c_int * 1)()),
    "fmi2SetBoolean NULL values":
        lambda h: h.raw("fmi2SetBoolean", _ARRAY, _one_vr(), 1, None),
    "fmi2SetString NULL string":
        lambda h: h.raw("fmi2SetString", _ARRAY, _one_vr(), 1, (ctypes.c_char_p * 1)(None)),
    "fmi2SetDebugLogging NULL categories":
        lambda h: h.raw("fmi2SetDebugLogging", [ctypes.c_int, ctypes.c_size_t,
                                                ctypes.c_void_p], 1, 2, None),
    "fmi2CancelStep":
        lambda h: h.raw("fmi2CancelStep", []),
    "fmi2GetDirectionalDerivative":
        lambda h: h.raw("fmi2GetDirectionalDerivative",
                        [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p, ctypes.c_size_t,
                         ctypes.c_void_p, ctypes.c_void_p], None, 0, None, 0, None, None),
    "fmi2SetRealInputDerivatives":
        lambda h: h.raw("fmi2SetRealInputDerivatives", [ctypes.c_void_p, ctypes.c_size_t,
                                                        ctypes.c_void_p, ctypes.c_void_p],
                        None, 0, None, None),
    "fmi2GetReal wrong length":
        lambda h: h.values("Real", [0, 99])[0],
    "fmi2GetInteger out of range":
        lambda h: h.values("Integer", [95])[0],
    "fmi2SetReal exception":
        lambda h: h.raw("fmi2SetReal", _ARRAY, (ctypes.c_uint * 1)(5), 1,
                        (ctypes.c_double * 1)(1.0)),
}


#: The host's mistakes with FMU states: fmi2Error, but the run goes on.
STATE_MISTAKES = {
    "fmi2GetFMUstate NULL":
        lambda h: h.raw("fmi2GetFMUstate", [ctypes.c_void_p], None),
    "fmi2SetFMUstate unknown state":
        lambda h: h.raw("fmi2SetFMUstate", [ctypes.c_void_p], 4096),
    "fmi2FreeFMUstate unknown state":
        lambda h: h.raw("fmi2FreeFMUstate", [ctypes.c_void_p],
                        ctypes.byref(ctypes.c_void_p(4096))),
    "fmi2SerializedFMUstateSize unknown state":
        lambda h: h.raw("fmi2SerializedFMUstateSize", [ctypes.c_void_p, ctypes.c_void_p],
                        4096, ctypes.byref(ctypes.c_size_t())),
    "fmi2DeSerializeFMUstate NULL":
        lambda h: h.raw("fmi2DeSerializeFMUstate",
                        [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_void_p], b"{}", 2, None),
}

@pytest.mark.parametrize("what", sorted(REJECTIONS))
def test_a_rejection_in_the_bridge_invalidates_the_slave(probe, what):
    """Every fmi2Error the bridge itself reports (NULL arrays, unknown FMU
    states, unsupported functions, bad getter results, exceptions) reaches the
    slave's _invalidate(message), so that the instance stays invalid (here:
    the probe's `valid` false and its steps failing) until fmi2Reset."""
    probe.start()
    assert probe.step() == OK
    probe.messages.clear()
    assert REJECTIONS[what](probe) == ERROR
    errors = [m[2] for m in probe.messages if m[0] >= ERROR]
    assert len(errors) == 1, probe.messages
    assert probe.values("Boolean", [3]) == (OK, [0])
    assert probe.values("Integer", [3]) == (OK, [1])  # told once
    assert probe.values("String", [4]) == (OK, [errors[0].encode()])
    assert probe.step() == ERROR
    assert probe.messages[-1][2] == "invalid until reset"


@pytest.mark.parametrize("what", sorted(STATE_MISTAKES))
def test_a_host_mistake_with_states_does_not_invalidate(probe, what):
    """An unknown or freed state, a NULL argument in the state functions: the
    host's mistake, not the run's -- fmi2Error with one message, and the
    instance stays valid and steps on (they used to invalidate it)."""
    probe.start()
    assert probe.step() == OK
    probe.messages.clear()
    assert STATE_MISTAKES[what](probe) == ERROR
    errors = [m[2] for m in probe.messages if m[0] >= ERROR]
    assert len(errors) == 1, probe.messages
    assert probe.values("Boolean", [3]) == (OK, [1])
    assert probe.step() == OK
    assert probe.raw("fmi2Reset", []) == OK
    assert probe.values("Boolean", [3]) == (OK, [1])
    probe.start()
    assert probe.step() == OK


def test_a_slave_without_invalidate_is_left_alone(probe_folder):
    host = Host(probe_folder, guid="no-invalidate")
    try:
        host.start()
        assert REJECTIONS["fmi2SetReal NULL values"](host) == ERROR
        assert REJECTIONS["fmi2CancelStep"](host) == ERROR
        assert [m[2] for m in host.messages] == [
            "fmi2SetReal: NULL array for 1 values",
            "fmi2CancelStep: asynchronous stepping not supported"]
        assert host.step() == OK
    finally:
        host.unload()


def test_an_invalidate_that_raises_is_reported_once(probe_folder):
    host = Host(probe_folder, guid="invalidate-raises")
    try:
        host.start()
        assert REJECTIONS["fmi2SetReal NULL values"](host) == ERROR
        texts = [m[2] for m in host.messages]
        assert len(texts) == 2 and texts[0] == "fmi2SetReal: NULL array for 1 values", texts
        assert re.fullmatch(r"fmi2SetReal: NULL array for 1 values: the slave's _invalidate "
                            r"failed: RuntimeError: cannot invalidate "
                            r"\(nrm_bridge_probe_slave\.py:\d+\)", texts[1]), texts
        assert all(m[0] == ERROR for m in host.messages)
        assert host.step() == OK
    finally:
        host.unload()


# --- failed gets --------------------------------------------------------------------------

def _prefilled(host, kind, vrs, sentinel, n=None):
    ctype = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int,
             "String": ctypes.c_char_p}[kind]
    n = len(vrs) if n is None else n
    refs = (ctypes.c_uint * n)(*vrs) if vrs is not None else None
    out = (ctype * n)(*[sentinel] * n)
    status = host.raw(f"fmi2Get{kind}", _ARRAY, refs, n, out)
    return status, list(out)


def test_a_failed_get_leaves_defined_values(probe):
    """Whatever went wrong (an exception, a wrong length, a wrong type, an
    out-of-range integer, NULL references), the caller's array holds NaN for
    Reals, 0 for Integers, false for Booleans and "" for Strings, never what
    was there before nor part of a result."""
    for vrs in ([0, 99], [0, 96], [96, 0], [0, 50]):
        status, out = _prefilled(probe, "Real", vrs, 123.0)
        assert status == ERROR and all(math.isnan(x) for x in out), (vrs, out)
    status, out = _prefilled(probe, "Real", None, 123.0, n=2)
    assert status == ERROR and all(math.isnan(x) for x in out), out
    for vrs in ([98], [0, 95], [0, 98], [0, 50]):
        assert _prefilled(probe, "Integer", vrs, 7777) == (ERROR, [0] * len(vrs)), vrs
    assert _prefilled(probe, "Boolean", [0, 50], 5) == (ERROR, [0, 0])
    assert _prefilled(probe, "String", [0, 97], b"junk") == (ERROR, [b"", b""])
    assert _prefilled(probe, "String", [0, 50], b"junk") == (ERROR, [b"", b""])
    # A good get after all that is untouched by it.
    assert _prefilled(probe, "Real", [0], 123.0) == (OK, [0.0])
    assert _prefilled(probe, "String", [3], b"junk") == (OK, ["grüße".encode()])
