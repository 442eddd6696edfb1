"""Saved FMU states are checked like input, in all three FMUs (through
fmpy): fmi2DeSerializeFMUstate refuses bytes that are not a state of this
FMU -- random bytes, half a state, a damaged checksum, values outside the
table's ranges (fit_min = 7, Omega = 1e6), an unknown mode, a grid step
that would make a step unbounded (h = 1e-9, 1e-300) -- with fmi2Error and a
message, and the instance runs on as before.

The states are crafted as a partner's tool could: the documented format
(magic, version, length, SHA-256 of the JSON payload) rebuilt here with
hashlib, so that the checks behind the checksum are reached.

Also through fmpy: a logger that calls back into the instance keeps
fmi2Error, refused start times fail at fmi2SetupExperiment, and the
bridge's own checks (garbage pointer, short buffer, non-file URI).
"""

import hashlib
import json
import math
import random
import struct

import pytest

from fmu_state_helpers import assert_refused, assert_round_trip, saved_bytes
from nrm.fmi.session import FmuError, FmuSession

MAGIC = b"nrm-fmu-state\n"
HEAD = len(MAGIC) + 10 + 32

#: This file is about the Python FMU: ``session`` and nrm's own lookup give it.
pytestmark = pytest.mark.usefixtures("python_fmu_kind")


@pytest.fixture(scope="module")
def session(python_session):
    """The Python LumbarExtensor FMU's shared instance."""
    return python_session


def decode(data):
    version, length = struct.unpack(">HQ", data[len(MAGIC):len(MAGIC) + 10])
    assert data.startswith(MAGIC) and version == 1 and length == len(data) - HEAD
    assert hashlib.sha256(data[HEAD:]).digest() == data[HEAD - 32:HEAD]
    return json.loads(data[HEAD:])


def encode(outer, version=1):
    payload = json.dumps(outer).encode()
    return MAGIC + struct.pack(">HQ", version, len(payload)) + \
        hashlib.sha256(payload).digest() + payload


def crafted(data, edit):
    outer = decode(data)
    edit(outer["state"]["model"])
    return encode(outer)


def _set(where, key, value):
    def edit(model):
        model[where][key] = value
    return edit


LUMBAR_NAMES = ["fit", "a_req", "a_peak", "M_meas", "reps"]


@pytest.fixture()
def lumbar_bytes(session):
    session.start({"mode": 3, "m": 30.0})
    return saved_bytes(session, 2.0)


def test_a_good_state_round_trips(session, lumbar_bytes):
    assert_round_trip(session, lumbar_bytes, 2.0, 3.0, LUMBAR_NAMES)


@pytest.mark.parametrize("make, match", [
    (lambda d: bytes(random.Random(64).randrange(256) for _ in range(64)), "no header"),
    (lambda d: d[:len(d) // 2], "cut or padded"),
    (lambda d: d[:-3] + b"  }", "damaged"),
    (lambda d: encode(decode(d), version=2), "format 2 is not supported"),
    (lambda d: crafted(d, _set("v", "fit_min", 7.0)), r"fit_min = 7.0 is out of range; "
                                                      r"allowed: \(0, 1\)"),
    (lambda d: crafted(d, _set("v", "mode", 7)), "mode = 7 is unknown"),
    (lambda d: crafted(d, _set("v", "Omega", 1e6)), r"Omega = 1000000.0 rad/s is out of"),
    (lambda d: crafted(d, _set("s", "h", 1e-9)), "h = 1e-09 does not follow"),
    (lambda d: crafted(d, _set("s", "h", 1e-300)), "h = 1e-300 does not follow"),
    (lambda d: crafted(d, _set("s", "fitc", 4.05)), "fitc = 4.05 is out of range"),
    (lambda d: crafted(d, _set("s", "tg", -1e9)), "tg = -1000000000.0 s is out of range"),
    (lambda d: crafted(d, _set("s", "k", 10 ** 9)), "grid step k"),
    (lambda d: crafted(d, _set("s", "tl", 1e3)), "t = 2.0 s is not t_start"),
    (lambda d: crafted(d, _set("s", "tl", 1e9)), r"tl = 1000000000.0 s is out of range; "
                                                 r"allowed: \[0, 1e\+07\] s"),
    (lambda d: crafted(d, _set("s", "Fc", 9.0)), "Fc = 9.0 does not follow"),
    (lambda d: crafted(d, _set("s", "k", "7")), "k = '7' is not of type int"),
    (lambda d: crafted(d, _set("v", "valid", 1)), "valid = 1 is not a Boolean"),
    (lambda d: crafted(d, lambda m: m["v"].pop("fit_min")), "other variables"),
])
def test_lumbar_extensor_refuses_bad_states(session, lumbar_bytes, make, match):
    assert_refused(session, make(lumbar_bytes), match, LUMBAR_NAMES)


def test_mode1_refuses_an_absurd_velocity(session):
    session.start({"mode": 1, "a": 0.4, "m": 20.0})
    session.step(0.5)
    state = session.get_state()
    data = session.serialize_state(state)
    session.free_state(state)

    def fast(model):
        model["s"]["x"][1] = 1e6
    assert_refused(session, crafted(data, fast), r"omega = 1000000.0 rad/s is out of range",
                   ["phi", "omega", "fit"], step=0.1)


def test_a_state_of_another_fmu_is_refused(session, lumbar_bytes, trainer_path):
    trainer = FmuSession(trainer_path, instance_name="state-checks")
    try:
        trainer.start()
        trainer.step(0.1)
        assert_refused(trainer, lumbar_bytes, "saved by 'LumbarExtensor'", ["M_load"])
    finally:
        trainer.close()


def test_trainer_device_refuses_bad_states(trainer_path):
    trainer = FmuSession(trainer_path, instance_name="state-checks")
    try:
        trainer.start()
        trainer.step(0.1)
        state = trainer.get_state()
        data = trainer.serialize_state(state)
        trainer.free_state(state)
        for bad, match in [(data[:100], "no header|cut or padded"),
                           (crafted(data, _set("v", "m_stack", -5.0)), "m_stack = -5.0"),
                           (crafted(data, _set("s", "tl", -1.0)), r"tl = -1.0 s is not")]:
            assert_refused(trainer, bad, match, ["M_load"], step=0.1)
    finally:
        trainer.close()


@pytest.fixture
def controller_state(controller_path):
    """A controller (stop = rom) 1 s into a set, and its serialized state."""
    ctl = FmuSession(controller_path, instance_name="state-checks")
    try:
        ctl.start({"stop": 2}, {"M_resist": 20.0})
        for _ in range(10):
            ctl.step(0.1)
        state = ctl.get_state()
        data = ctl.serialize_state(state)
        ctl.free_state(state)
        yield ctl, data
    finally:
        ctl.close()


def test_activation_controller_refuses_bad_states(controller_state):
    ctl, data = controller_state

    def rom(model):
        model["s"]["rom"] = [100, False, 0]   # the loop would walk 100 windows
    names = ["a", "fit_est", "reps"]
    for bad, match in [(bytes(64), "no header"),
                       (crafted(data, _set("s", "fit", 7.0)), "fit_est = 7.0"),
                       (crafted(data, _set("s", "cause", 9)), "stop_cause = 9"),
                       (crafted(data, _set("v", "fit_min", 7.0)), "fit_min = 7.0"),
                       (crafted(data, rom), "rom window")]:
        assert_refused(ctl, bad, match, names, step=0.1)


# --- bounded work and bounded values (review of issue 15) --------------------------


T_LATE = 9.9e6      # within the table's fmu_run_time (1e7 s)


def _late(T):
    """Mode 3's state moved, consistently, to local time T: a new grid
    segment at T, F and its rates from eq. (16)/(17) written out here."""
    def edit(model):
        s = model["s"]
        s.update(tl=T, t=s["t_start"] + T, tc=T, tg=T, k=0, t_M=T, t_exh=0.0)
        c0, c1, w = s["c0"], s["c1"], s["w"]
        F = c0 + c1 * math.sin(w * T)
        a = min(max(F / s["fitc"], 0.0), 1.0)
        f = s["fitc"]
        s["Fc"], s["dFc"] = F, c1 * w * math.cos(w * T)
        # the state's own constants (T_rec there is the one in effect)
        s["dfitc"] = (s["fit_min"] - f) * a / s["T_fat"] + (1.0 - f) * (1.0 - a) / s["T_rec"]
        s["peak"] = min(s["peak"], 0.99)
    return edit


def test_a_consistent_late_state_is_refused_beyond_the_run_limit(session, lumbar_bytes):
    """A state that passed every consistency check at tl = 1e15 s made the
    next 0.01 s step take 29 s and 320 MB: tl is bounded by fmu_run_time."""
    assert_refused(session, crafted(lumbar_bytes, _late(1e15)),
                   r"tl = 1000000000000000.0 s is out of range; allowed: \[0, 1e\+07\] s",
                   LUMBAR_NAMES)


def test_a_consistent_state_within_the_run_limit_steps_normally(session, lumbar_bytes):
    state = session.deserialize_state(crafted(lumbar_bytes, _late(T_LATE)))
    try:
        session.set_state(state)
        session.time = T_LATE
        session.step(0.01)
        got = session.get(["valid", "reps", "fit"])
        assert got["valid"] is True and got["fit"] <= 1.0
    finally:
        session.free_state(state)


def test_steps_past_the_run_limit_or_too_many_grid_steps_fail(fmu_path):
    """One honest mode 3 step of 1e8 s gave MemoryError: a step of more
    than fmu_grid_steps grid steps, or past fmu_run_time, is refused."""
    for h, match in [(2e6, r"more than 1000000 grid steps"),
                     (2e7, r"limited to 1e\+07 s of simulated time")]:
        s = FmuSession(fmu_path, instance_name="limits")
        try:
            s.start({"mode": 3, "m": 30.0})
            with pytest.raises(FmuError, match=match):
                s.step(h)
        finally:
            s.close()


def _mode1_bytes(session):
    session.start({"mode": 1, "a": 0.4, "m": 20.0})
    session.step(0.5)
    state = session.get_state()
    data = session.serialize_state(state)
    session.free_state(state)
    return data


def _x3(value):
    def edit(model):
        model["s"]["x"][3] = value
    return edit


def test_mode1_refuses_values_no_run_reaches(session):
    """valid = true was reported with reps = 3e6 after 0.5 s, M_meas = 1e300,
    alpha = -1e300, M_stop = 1e300; n = 1e6 with reps = 5e9 broke reading."""
    data = _mode1_bytes(session)

    def many(model):
        model["s"]["n"], model["s"]["reps"] = 10 ** 6, 5 * 10 ** 9

    names = ["phi", "omega", "fit", "reps"]
    for bad, match in [
            (crafted(data, _set("s", "reps", 3_000_000)), r"reps = 3000000 is out of range; "
                                                          r"allowed: \[0, 5001\]"),
            (crafted(data, many), r"reps = 5000000000 is out of range"),
            (crafted(data, _x3(1e300)), r"M_meas = 1e\+300 N.m is out of range"),
            (crafted(data, _set("s", "alpha", -1e300)), r"alpha = -1e\+300 rad/s2 is out"),
            (crafted(data, _set("s", "stop", 1e300)), r"M_stop = 1e\+300 N.m is out"),
            (crafted(data, _set("s", "stop", 5.0)), r"end-stop moment 5.0 N.m needs"),
            (crafted(data, _set("s", "n", 0)), r"step count n = 0 must be a whole "
                                               r"number in 1..1000000000"),
            (crafted(data, _set("s", "n", 10 ** 10)), r"step count n = 10000000000")]:
        assert_refused(session, bad, match, names, step=0.1)


def test_mode3_refuses_an_absurd_peak_or_sensor_value(session, lumbar_bytes):
    """peak = 1e300 read as a_peak = 1e300 with exhausted = false, M0 = 1e300
    as M_meas = 1.27e292."""
    for bad, match in [(crafted(lumbar_bytes, _set("s", "peak", 1e300)),
                        r"a_peak = 1e\+300 is out of range"),
                       (crafted(lumbar_bytes, _set("s", "M0", 1e300)),
                        r"M0 = 1e\+300 N.m is out of range")]:
        assert_refused(session, bad, match, LUMBAR_NAMES)


def test_the_controller_refuses_an_absurd_peak_or_a_late_window(controller_state):
    ctl, data = controller_state
    def late(model):
        # consistent with the rom windows' check; fmi2SetFMUstate had
        # not returned after 90 s
        s, v = model["s"], model["v"]
        tl = 1e18
        s.update(tl=tl, t=s["t_start"] + tl)
        s["rom"] = [int(tl * v["Omega"] / (2 * math.pi)), False, 0]

    names = ["a", "fit_est", "reps"]
    for bad, match in [(crafted(data, _set("s", "peak", 1e300)),
                        r"a_ff_peak = 1e\+300 is out of range"),
                       (crafted(data, late), r"tl = 1e\+18 s is out of range")]:
        assert_refused(ctl, bad, match, names, step=0.1)


def test_non_finite_numbers_and_saved_outputs_are_not_taken(session, lumbar_bytes):
    """An 'uninitialized' state carried fit = NaN, M_meas = inf and reps =
    123456 into the outputs with valid = true. NaN and Infinity are refused
    in the JSON; an uninitialized state's outputs are those of the start
    for its values."""
    def uninit(values):
        def edit(model):
            model["initialized"] = False
            model["v"].update(values)
        return edit

    for value in (math.nan, math.inf):
        assert_refused(session, crafted(lumbar_bytes, uninit({"fit": value})),
                       r"not valid JSON: (NaN|Infinity) is not a finite number",
                       LUMBAR_NAMES)
    # What an instance with the state's values reports before its
    # initialization ends (the outputs of the start, never the bytes').
    session.enter_initialization({"mode": 3, "m": 30.0})
    start = session.get(["fit", "a_peak", "reps"])
    session.exit_initialization()
    assert start["fit"] == 1.0 and start["reps"] == 0 and 0.0 <= start["a_peak"] < 1.0
    state = session.deserialize_state(
        crafted(lumbar_bytes, uninit({"fit": 0.3, "a_peak": 1e300, "reps": 123456})))
    try:
        session.set_state(state)
        assert session.get(["fit", "a_peak", "reps"]) == start
    finally:
        session.free_state(state)
    session.start({"mode": 3, "m": 30.0})


# --- statuses through fmpy: a logger that calls back, the start time ------------------

def test_a_logger_that_calls_back_keeps_the_error_in_fmpy(fmu_path, tmp_path):
    """fmpy with a logger that reads the instance's time output from inside
    the callback (a GUI refreshing its display): the rejected
    fmi2SetReal(fit_min = 1.5) and the next calls still return fmi2Error."""
    import ctypes

    from fmpy import extract, fmi2, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu_path), str(tmp_path / "x")),
                    modelIdentifier="LumbarExtensor", instanceName="reenter")
    statuses, calls = [], []
    real = (fmi2.fmi2Real * 1)()
    ref = (fmi2.fmi2ValueReference * 1)(vr["t_exhausted"])

    def logger(env, name, status, category, message, argument):
        calls.append(status)
        fmu.fmi2GetReal(fmu.component, ref, 1, real)  # back into the instance
    proto = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                             ctypes.c_char_p, ctypes.c_char_p, ctypes.c_void_p)(logger)
    callbacks = fmi2.fmi2CallbackFunctions()
    callbacks.logger = ctypes.cast(proto, fmi2.fmi2CallbackLoggerTYPE)
    callbacks.allocateMemory = fmi2.fmi2CallbackAllocateMemoryTYPE(fmi2.calloc)
    callbacks.freeMemory = fmi2.fmi2CallbackFreeMemoryTYPE(fmi2.free)
    fmu.instantiate(callbacks=callbacks)
    try:
        def status(call, *args):
            try:
                return call(fmu.component, *args)
            except FMICallException as e:      # fmpy raises on fmi2Error
                return e.status
        fmu.fmi2SetupExperiment(fmu.component, fmi2.fmi2False, 0.0, 0.0, fmi2.fmi2False, 0.0)
        fmu.fmi2EnterInitializationMode(fmu.component)
        value = (fmi2.fmi2Real * 1)(1.5)
        statuses.append(status(fmu.fmi2SetReal, (fmi2.fmi2ValueReference * 1)(vr["fit_min"]),
                               1, value))
        statuses.append(status(fmu.fmi2ExitInitializationMode))
        statuses.append(status(fmu.fmi2DoStep, 0.0, 1.0, fmi2.fmi2True))
    finally:
        fmu.fmi2FreeInstance(fmu.component)
        fmu.freeLibrary()
    assert statuses == [fmi2.fmi2Error] * 3 and len(calls) >= 3, (statuses, calls)


@pytest.mark.parametrize("start", [-1.0, float("nan"), float("inf")])
def test_a_refused_start_time_fails_at_setup_experiment(session, start):
    with pytest.raises(FmuError, match=r"fmi2SetupExperiment: startTime = .* s is not "
                                       r"allowed; allowed: \[0, inf\) s"):
        session.start({"mode": 3}, start_time=start)


def test_hostile_calls_through_fmpy(session, fmu_path):
    """The bridge's own checks, called through fmpy's bindings: a garbage
    instance pointer is fmi2Error (no crash), a too-small serialization
    buffer is fmi2Error and the instance stays valid and running, a
    non-file resource URI is refused at fmi2Instantiate."""
    import ctypes

    from fmpy import fmi2
    from fmpy.fmi1 import FMICallException

    fmu = session._fmu

    def status(call, *args):
        try:
            return call(*args)
        except FMICallException as e:
            return e.status
    garbage = ctypes.create_string_buffer(b"\xa5" * 256, 256)   # not zeros: no magic by luck
    assert status(fmu.fmi2DoStep, ctypes.cast(garbage, ctypes.c_void_p), 0.0, 1.0,
                  fmi2.fmi2True) == fmi2.fmi2Error
    assert status(fmu.fmi2Reset, ctypes.c_void_p(0x1000)) == fmi2.fmi2Error
    session.start({"mode": 3, "m": 30.0})
    session.step(1.0)
    state = session.get_state()
    small = (fmi2.fmi2Byte * 8)()
    assert status(fmu.fmi2SerializeFMUstate, fmu.component, state, small, 8) == fmi2.fmi2Error
    assert "the state needs" in session.messages[-1][2]
    assert session.get(["valid"])["valid"] is True
    session.step(1.0)
    session.free_state(state)
    callbacks = session._callbacks
    for location in (b"http://example.org/resources", b"resources", b"ftp:/x"):
        c = fmu.fmi2Instantiate(b"uri", fmi2.fmi2CoSimulation,
                                session.model_description.guid.encode(), location,
                                ctypes.byref(callbacks), fmi2.fmi2False, fmi2.fmi2False)
        assert not c, location
        assert "is not a local file URI or path" in session.messages[-1][2]


def test_a_host_mistake_with_states_leaves_the_run_valid(session, fmu_path):
    """A state of another instance, a freed state, NULL arguments and a size
    no buffer has are the host's mistakes: fmi2Error with a message, and
    the instance stays valid and running (they used to invalidate it)."""
    import ctypes

    from fmpy import fmi2
    from fmpy.fmi1 import FMICallException

    def status(call, *args):
        try:
            return call(*args)
        except FMICallException as e:
            return e.status

    other = FmuSession(fmu_path, instance_name="other")
    try:
        other.start({"mode": 3, "m": 30.0})
        other.step(1.0)
        foreign = other.get_state()
        session.start({"mode": 3, "m": 30.0})
        session.step(1.0)
        freed = session.get_state()
        session.free_state(freed)
        fmu, c = session._fmu, session._fmu.component
        size = ctypes.c_size_t()
        new = fmi2.fmi2FMUstate()
        data = (fmi2.fmi2Byte * 64)()
        calls = [
            ("fmi2SetFMUstate", lambda: fmu.fmi2SetFMUstate(c, foreign)),
            ("fmi2SetFMUstate", lambda: fmu.fmi2SetFMUstate(c, freed)),
            ("fmi2SerializedFMUstateSize",
             lambda: fmu.fmi2SerializedFMUstateSize(c, foreign, ctypes.byref(size))),
            ("fmi2SerializeFMUstate", lambda: fmu.fmi2SerializeFMUstate(c, freed, data, 64)),
            ("fmi2FreeFMUstate", lambda: fmu.fmi2FreeFMUstate(c, ctypes.byref(foreign))),
            ("fmi2GetFMUstate", lambda: fmu.fmi2GetFMUstate(c, None)),
            ("fmi2DeSerializeFMUstate", lambda: fmu.fmi2DeSerializeFMUstate(c, data, 64, None)),
            ("more than any buffer",
             lambda: fmu.fmi2DeSerializeFMUstate(c, data, 2 ** 64 - 1, ctypes.byref(new))),
            ("MemoryError",
             lambda: fmu.fmi2DeSerializeFMUstate(c, data, 2 ** 62, ctypes.byref(new))),
        ]
        for what, call in calls:
            assert status(call) == fmi2.fmi2Error, what
            assert what in session.messages[-1][2]
            assert session.get(["valid"])["valid"] is True, what
            session.step(0.5)
        assert not new
        other.free_state(foreign)
    finally:
        other.close()


def _fmi_status(call, *args, **kwargs):
    from fmpy.fmi1 import FMICallException
    try:
        call(*args, **kwargs)
    except FMICallException as e:
        return e.status
    return 0


def test_a_stop_time_before_the_start_time_is_refused(session):
    """fmi2SetupExperiment(startTime = 10, stopTime = 5) is fmi2Error naming
    both times; a stop time at or after the start, or none, is fine."""
    fmu = session._fmu
    session.start({"mode": 3})
    fmu.reset()
    session.messages.clear()
    assert _fmi_status(fmu.setupExperiment, startTime=10.0, stopTime=5.0) == 3
    assert ("fmi2SetupExperiment: stopTime = 5.0 s is before startTime = 10.0 s"
            in session.messages[-1][2])
    fmu.reset()
    assert _fmi_status(fmu.setupExperiment, startTime=10.0, stopTime=float("nan")) == 3
    for stop in (10.0, 20.0, None):
        fmu.reset()
        assert _fmi_status(fmu.setupExperiment, startTime=10.0, stopTime=stop) == 0
    session.start({"mode": 3}, start_time=10.0)
    session.step(1.0)


@pytest.mark.parametrize("bad", [{"startTime": -1.0}, {"startTime": 10.0, "stopTime": 5.0}])
def test_after_a_failed_setup_experiment_the_instance_is_in_error_state(session, bad):
    """After fmi2Error the instance is in error state (FMI 2.0, 2.1.3): a
    second fmi2SetupExperiment, fmi2EnterInitializationMode, a setter and
    fmi2ExitInitializationMode are fmi2Error naming the first rejection,
    valid reads false (the getters answer); fmi2Reset makes the instance usable again."""
    fmu = session._fmu
    session.start({"mode": 3})
    fmu.reset()
    session.messages.clear()
    assert _fmi_status(fmu.setupExperiment, **bad) == 3
    first = session.messages[-1][2]
    assert _fmi_status(fmu.setupExperiment, startTime=0.0) == 3
    assert "is in error state since an earlier call was rejected" in session.messages[-1][2]
    assert _fmi_status(fmu.enterInitializationMode) == 3
    message = session.messages[-1][2]
    assert message.startswith("fmi2EnterInitializationMode: the FMU is in error state")
    assert first.split(": ", 1)[1] in message and "call fmi2Reset" in message
    assert _fmi_status(fmu.setReal, [session.variables["m"].valueReference], [30.0]) == 3
    assert session.messages[-1][2].startswith("fmi2SetReal: the FMU is in error state")
    assert _fmi_status(fmu.exitInitializationMode) == 3
    assert session.get(["valid"])["valid"] is False
    session.start({"mode": 3, "m": 30.0})
    session.step(1.0)
    assert session.get(["valid"])["valid"] is True


@pytest.mark.parametrize("which", ["lumbar", "trainer", "controller"])
def test_a_value_of_the_wrong_type_names_the_variable_and_the_call(
        which, fmu_path, trainer_path, controller_path):
    """fmi2SetReal/fmi2GetReal on an Integer (mode, stop, reps) or Boolean
    variable, fmi2SetInteger on a Real: fmi2Error with the variable's name,
    its type and the call to use, never an "internal error"."""
    path = {"lumbar": fmu_path, "trainer": trainer_path, "controller": controller_path}[which]
    integer = {"lumbar": "mode", "trainer": "m_stack", "controller": "stop"}[which]
    s = FmuSession(path, instance_name="types")
    try:
        fmu = s._fmu
        variables = s.variables
        real = next(v for v in variables.values() if v.type == "Real"
                    and v.causality == "parameter")
        boolean = next(v for v in variables.values() if v.type == "Boolean")
        ints = [v for v in variables.values() if v.type == "Integer"]
        cases = [(fmu.setInteger, [real.valueReference], [1], real, "Real", "fmi2SetReal"),
                 (fmu.getInteger, [real.valueReference], None, real, "Real", "fmi2GetReal"),
                 (fmu.setReal, [boolean.valueReference], [1.0], boolean, "Boolean",
                  "fmi2SetBoolean")]
        for v in ints:
            cases += [(fmu.setReal, [v.valueReference], [1.5], v, "Integer", "fmi2SetInteger"),
                      (fmu.getReal, [v.valueReference], None, v, "Integer", "fmi2GetInteger")]
        assert which == "trainer" or any(v.name == integer for v in ints)
        for call, vrs, values, var, kind, use in cases:
            s.start()
            s.messages.clear()
            args = (vrs,) if values is None else (vrs, values)
            assert _fmi_status(call, *args) == 3, (var.name, call)
            message = s.messages[-1][2]
            article = "an" if kind == "Integer" else "a"
            assert (f"{var.name} (valueReference {var.valueReference}) is {article} "
                    f"{kind}; use {use}") in message, message
            assert "internal error" not in message
    finally:
        s.close()
