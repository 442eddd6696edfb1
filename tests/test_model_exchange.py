"""Model Exchange builds of the native LumbarExtensor (dist/native/me/ for
FMI 2.0, dist/native/fmi3/me/ for FMI 3.0).

The host's solver integrates the trunk's states: here fmpy's CVode
(``simulate_fmu(..., fmi_type="ModelExchange")``) against the co-simulation
FMU, whose own integrators (exact fitness and sensor lag, RK4 sub-steps,
mode 3's grid) are the reference:

* mode 3: the time of exhaustion within 0.02 s;
* mode 2: ``M_meas`` within 1e-4 relative to its peak at every output point;
* mode 1: ``phi`` within 1e-3 rad over 2 s at a constant activation and load;

plus the events (end stops, repetitions), directional derivatives against
central finite differences of the FMU's own derivatives and outputs, and
bad input giving an error with the message.
"""

import ctypes
import math
import zipfile

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

STATES = ("phi", "omega", "fit", "M_meas")
VERSIONS = ("2.0", "3.0")
#: CVode's relative tolerance in the comparisons.
RTOL = 1e-8


@pytest.fixture(scope="module")
def me_paths(native3_dir):
    return {"2.0": native3_dir / "me" / "LumbarExtensor.fmu",
            "3.0": native3_dir / "fmi3" / "me" / "LumbarExtensor.fmu"}


def me_run(path, start, stop, outputs, interval=0.01):
    return simulate_fmu(str(path), fmi_type="ModelExchange", start_values=start,
                        stop_time=stop, output_interval=interval, relative_tolerance=RTOL,
                        output=list(outputs))


def on_grid(me, cs, name):
    """``me[name]`` at ``cs``'s time points (fmpy adds rows at events: the
    value after the event is taken)."""
    t = me["time"]
    idx = np.searchsorted(t, cs["time"], side="right") - 1
    assert np.allclose(t[idx], cs["time"], rtol=0, atol=1e-9)
    return me[name][idx]


def cs_run(path, start, stop, outputs, step=0.01):
    return simulate_fmu(str(path), start_values=start, stop_time=stop, output_interval=step,
                        step_size=step, output=list(outputs))


@pytest.mark.parametrize("version", VERSIONS)
def test_description(me_paths, native_fmu_path, version):
    path = me_paths[version]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == version
    assert md.modelExchange is not None and md.coSimulation is None
    if version == "2.0":
        assert md.modelExchange.providesDirectionalDerivative
    else:   # the FMI 3.0 schema's name (fmpy 0.3 reads the FMI 2.0 one)
        with zipfile.ZipFile(path) as z:
            assert 'providesDirectionalDerivatives="true"' in z.read(
                "modelDescription.xml").decode()
    assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in STATES]
    assert [d.variable.derivative.name for d in md.derivatives] == list(STATES)
    assert md.numberOfEventIndicators == 12
    cs = read_model_description(str(native_fmu_path))
    names = {v.name for v in md.modelVariables}
    assert {v.name for v in cs.modelVariables} <= names
    assert md.guid != cs.guid       # another description, another GUID


# --- agreement with co-simulation ----------------------------------------------

@pytest.mark.parametrize("version", VERSIONS)
def test_mode3_exhaustion_time(me_paths, native_fmu_path, version):
    start = {"mode": 3, "m": 40.0}
    out = ("t_exhausted", "exhausted", "a_peak", "reps")
    cs = cs_run(native_fmu_path, start, 80.0, out)
    me = me_run(me_paths[version], start, 80.0, out, interval=0.05)
    assert cs["exhausted"][-1] and me["exhausted"][-1]
    t_cs, t_me = cs["t_exhausted"][-1], me["t_exhausted"][-1]
    assert 5.0 < t_cs < 80.0
    assert abs(t_me - t_cs) <= 0.02, (t_me, t_cs)
    assert me["reps"][-1] == cs["reps"][-1]
    assert abs(me["a_peak"][-1] - cs["a_peak"][-1]) <= 1e-4 * cs["a_peak"][-1]


@pytest.mark.parametrize("version", VERSIONS)
def test_mode2_measured_moment(me_paths, native_fmu_path, version):
    start = {"mode": 2, "a": 1.0}
    cs = cs_run(native_fmu_path, start, 30.0, ("M_meas", "fit"), step=0.05)
    me = me_run(me_paths[version], start, 30.0, ("M_meas", "fit"), interval=0.05)
    peak = np.max(np.abs(cs["M_meas"]))
    assert peak > 10.0
    assert np.max(np.abs(on_grid(me, cs, "M_meas") - cs["M_meas"])) <= 1e-4 * peak
    assert np.max(np.abs(on_grid(me, cs, "fit") - cs["fit"])) <= 1e-6


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("start", [{"mode": 1, "a": 0.3, "m": 10.0, "phi0": -0.3},
                                   {"mode": 1, "a": 0.2, "m": 0.0, "fl_curve": True,
                                    "fv_curve": True, "omega0": 0.5}])
def test_mode1_angle(me_paths, native_fmu_path, version, start):
    out = ("phi", "omega", "fit", "M_meas")
    cs = cs_run(native_fmu_path, start, 2.0, out, step=0.01)
    me = me_run(me_paths[version], start, 2.0, out, interval=0.01)
    assert np.ptp(cs["phi"]) > 0.05                  # the trunk does move
    assert np.max(np.abs(on_grid(me, cs, "phi") - cs["phi"])) <= 1e-3
    assert np.max(np.abs(on_grid(me, cs, "fit") - cs["fit"])) <= 1e-6


@pytest.mark.parametrize("version", VERSIONS)
def test_end_stop_holds_the_trunk(me_paths, native_fmu_path, version):
    """Strong activation: the trunk runs into phi_max and rests there with
    omega = 0, the stop taking the surplus moment (M_stop = -(M_m - M_load -
    M_ext) < 0), as in co-simulation."""
    start = {"mode": 1, "a": 0.9, "m": 0.0}
    out = ("phi", "omega", "M_stop", "alpha")
    cs = cs_run(native_fmu_path, start, 3.0, out)
    me = me_run(me_paths[version], start, 3.0, out)
    md = read_model_description(str(me_paths[version]))
    phi_max = float(next(v.start for v in md.modelVariables if v.name == "phi_max"))
    assert me["phi"][-1] == phi_max and me["omega"][-1] == 0.0
    assert np.all(me["phi"] <= phi_max)
    assert me["M_stop"][-1] < 0 and me["alpha"][-1] == 0.0
    assert cs["phi"][-1] == phi_max
    assert abs(me["M_stop"][-1] - cs["M_stop"][-1]) <= 1e-4 * abs(cs["M_stop"][-1])


# --- directional derivatives ----------------------------------------------------

class LowLevel:
    """One Model Exchange instance in continuous-time mode (fmpy's low-level API)."""

    def __init__(self, path, version, start, tmp):
        md = read_model_description(str(path))
        self.md, self.version = md, version
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        unzip = extract(str(path), unzipdir=str(tmp))
        kw = dict(unzipDirectory=unzip, modelIdentifier=md.modelExchange.modelIdentifier,
                  instanceName="me")
        if version == "2.0":
            from fmpy.fmi2 import FMU2Model
            self.fmu = FMU2Model(guid=md.guid, **kw)
            self.fmu.instantiate()
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
        else:
            from fmpy.fmi3 import FMU3Model
            self.fmu = FMU3Model(guid=md.instantiationToken, **kw)
            self.fmu.instantiate()
            self.fmu.enterInitializationMode(startTime=0.0)
        for name, value in start.items():
            self.set(name, value)
        self.fmu.exitInitializationMode()
        if version == "2.0":
            self.fmu.newDiscreteStates()
        else:
            self.fmu.updateDiscreteStates()
        self.fmu.enterContinuousTimeMode()
        self.n = len(md.derivatives)

    def set(self, name, value):
        v = next(v for v in self.md.modelVariables if v.name == name)
        if self.version == "2.0":
            {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
             "Boolean": self.fmu.setBoolean}[v.type]([v.valueReference], [value])
        else:
            {"Float64": self.fmu.setFloat64, "Int32": self.fmu.setInt32,
             "Boolean": self.fmu.setBoolean}[v.type]([v.valueReference], [value])

    def get(self, names):
        vrs = [self.vr[n] for n in names]
        return (self.fmu.getReal(vrs) if self.version == "2.0" else self.fmu.getFloat64(vrs))

    def states(self, x=None):
        arr = (ctypes.c_double * self.n)()
        if x is None:
            self.fmu.getContinuousStates(arr, self.n)
            return list(arr)
        arr[:] = list(x)
        self.fmu.setContinuousStates(arr, self.n)

    def derivatives(self):
        arr = (ctypes.c_double * self.n)()
        if self.version == "2.0":
            self.fmu.getDerivatives(arr, self.n)
        else:
            self.fmu.getContinuousStateDerivatives(arr, self.n)
        return list(arr)

    def directional(self, unknowns, known):
        u = [self.vr[n] for n in unknowns]
        return list(self.fmu.getDirectionalDerivative(u, [self.vr[known]], [1.0]))

    def central_difference(self, read, known, x0, inputs):
        """d read() / d known by central differences (step 1e-6 max(1, |value|)),
        the independent check of :meth:`directional`: ``known`` a state
        (its value from ``x0``) or an input (from ``inputs``); after each
        evaluation the states are ``x0`` and the inputs ``inputs`` again."""
        base = x0[STATES.index(known)] if known in STATES else inputs[known]
        h = 1e-6 * max(1.0, abs(base))

        def evaluate(value):
            if known in STATES:
                x = list(x0)
                x[STATES.index(known)] = value
                self.states(x)
            else:
                self.set(known, value)
            out = np.array(read())
            self.states(x0)
            for name, val in inputs.items():
                self.set(name, val)
            return out

        return (evaluate(base + h) - evaluate(base - h)) / (2 * h)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


DD_OUTPUTS = ("M_m", "F_m", "alpha", "f_fat", "phi", "M_meas")
DD_KNOWNS = ("phi", "omega", "fit", "M_meas", "a", "m", "M_ext")


@pytest.mark.parametrize("version", VERSIONS)
def test_directional_derivatives_central_differences(me_paths, version, tmp_path):
    start = {"mode": 1, "a": 0.4, "m": 8.0, "M_ext": 3.0, "fl_curve": True,
             "fv_curve": True, "phi0": 0.1, "omega0": 0.4}
    fmu = LowLevel(me_paths[version], version, start, tmp_path / "x")
    try:
        x0 = [0.12, 0.37, 0.83, 41.0]
        fmu.states(x0)
        inputs = {"a": 0.4, "m": 8.0, "M_ext": 3.0}
        unknowns = [f"der({s})" for s in STATES] + list(DD_OUTPUTS)
        for known in DD_KNOWNS:
            analytic = fmu.directional(unknowns, known)
            fd = fmu.central_difference(
                lambda: fmu.derivatives() + list(fmu.get(list(DD_OUTPUTS))), known, x0, inputs)
            for name, a, f in zip(unknowns, analytic, fd):
                assert abs(a - f) <= 1e-6 * max(1.0, abs(f)), (name, known, a, f)
        # the derivatives are not all trivial
        assert abs(fmu.directional(["der(omega)"], "phi")[0]) > 1e-3
        assert abs(fmu.directional(["der(omega)"], "omega")[0]) > 1e-3
    finally:
        fmu.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_directional_derivatives_refused_outside_mode_1(me_paths, version, tmp_path):
    fmu = LowLevel(me_paths[version], version, {"mode": 3}, tmp_path / "y")
    try:
        with pytest.raises(FMICallException):
            fmu.directional(["der(fit)"], "fit")
    finally:
        fmu.fmu.freeInstance()


@pytest.mark.parametrize("version", VERSIONS)
def test_bad_input_is_an_error_with_nan_outputs(me_paths, version, tmp_path):
    fmu = LowLevel(me_paths[version], version, {"mode": 1}, tmp_path / "z")
    try:
        with pytest.raises(FMICallException):
            fmu.set("a", 1.5)
        assert math.isnan(fmu.get(["M_m"])[0])
        with pytest.raises(FMICallException):
            fmu.derivatives()
    finally:
        fmu.fmu.freeInstance()


# --- the acausal-style closed loop (tests/me_closed_loop.py) ------------------------

#: The trainer with its stack's own mass: in co-simulation the TrainerDevice
#: adds the stack's inertial force from the trunk's alpha, one step late.
STACK = {"stack_inertia": True}


@pytest.fixture(scope="module")
def python_bench(fmu_path, trainer_path, controller_path):
    from nrm.experiments.virtual_test import VirtualBench
    bench = VirtualBench({"trunk": fmu_path, "trainer": trainer_path,
                          "controller": controller_path})
    yield bench
    bench.close()


@pytest.fixture(scope="module")
def virtual_10rm(python_bench, build_once):
    """``nrm virtual-test``'s 10-RM (kg) for Person 2 with the stack's
    inertia, computed once per test run for all workers (the tests that
    compare with it may run on different ones)."""
    from nrm.experiments.virtual_test import virtual_nrm
    from nrm.subject import PERSON2

    def make(path):
        result = virtual_nrm(PERSON2, 10, trainer=STACK, tolerance=0.01, bench=python_bench)
        path.write_text(repr(float(result.load_kg)))

    return float(build_once("model_exchange/virtual_10rm_kg.txt", make).read_text())


@pytest.mark.parametrize("law", ["written out", "controller ME FMU"])
def test_closed_loop_10rm_agrees_with_virtual_test(me_paths, native3_dir, virtual_10rm,
                                                   python_bench, tmp_path, law):
    """Trunk (ME) + stack mass on a stiff cable + the controller's law (as
    the test writes it, or the ActivationController's own Model Exchange
    FMU), one solver: its 10-RM is that of ``nrm virtual-test``
    (co-simulation at 10 ms with the stack's inertia in the trainer) within
    1 %: the set reaches 10 repetitions at 0.99 of it and not at 1.01 of it
    (the search's bracket, which it asserts), and the bisection inside it
    lands within 1 %."""
    from me_closed_loop import closed_loop_nrm
    from nrm.experiments.virtual_test import virtual_nrm
    from nrm.subject import PERSON2
    cs_kg = virtual_10rm
    controller = (native3_dir / "me" / "ActivationController.fmu"
                  if law == "controller ME FMU" else None)
    me = closed_loop_nrm(me_paths["2.0"], PERSON2, 10, 0.99 * cs_kg, 1.01 * cs_kg,
                         tmp_path, tolerance=0.01, controller_me=controller)
    print(f"closed-loop ME 10-RM ({law}) {me:.4f} kg, virtual-test {cs_kg:.4f} kg")
    assert abs(me - cs_kg) <= 0.01 * cs_kg
    if controller is not None:
        return
    # the stack's inertia matters at this precision: without it the 10-RM moves
    plain = virtual_nrm(PERSON2, 10, tolerance=0.01, bench=python_bench)
    assert plain.load_kg - cs_kg > 0.005 * cs_kg


def test_closed_loop_stable_where_cosimulation_at_200ms_is_not(me_paths, python_bench,
                                                             tmp_path):
    """At 30 kg the co-simulated set completes its repetitions at 10 ms; at
    200 ms (beyond the documented 150 ms limit) the one-step delay of the
    inertia and the sampled feedback drop the trunk onto its end stop and
    the set ends without a repetition. The Model Exchange loop, with solver
    steps up to 200 ms, follows the reference motion."""
    from me_closed_loop import closed_loop_set
    from nrm.subject import PERSON2
    outputs = [("trunk", "phi"), ("controller", "reps"), ("controller", "set_over")]

    def cosim(step):
        python_bench.system.parameters = python_bench.parameters(PERSON2, 30.0, trainer=STACK)
        r = python_bench.system.run(16.0, step, outputs)
        return r[("trunk", "phi")], r[("controller", "reps")][-1]

    A1 = PERSON2.parameter("A1")
    phi, reps = cosim(0.01)
    assert reps == 4 and np.max(np.abs(phi)) <= A1 * 1.01
    phi, reps = cosim(0.2)
    assert reps == 0 and np.min(phi) <= PERSON2.parameter("A0") - 0.6   # on the end stop
    reps, t_end, (lo, hi) = closed_loop_set(me_paths["2.0"], PERSON2, 30.0, 4, tmp_path / "s",
                                            max_step=0.2)
    assert reps == 4
    assert abs(hi - A1) <= 0.01 * A1 and abs(lo + A1) <= 0.01 * A1


@pytest.mark.parametrize("version", VERSIONS)
def test_controller_model_exchange(native3_dir, version, tmp_path):
    """The ActivationController's Model Exchange FMU: fmpy validates it; its
    state is fit_est; at a constant load and a motion on the reference its
    set ends by saturation as the co-simulation FMU's (held inputs) does."""
    path = native3_dir / ("me" if version == "2.0" else "fmi3/me") / "ActivationController.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert [d.variable.derivative.name for d in md.derivatives] == ["fit_est"]
    assert md.numberOfEventIndicators == 4
    start = {"M_resist": 40.0}
    out = ("set_over", "t_over", "reps", "fit_est", "a_ff_peak")
    me = me_run(path, start, 60.0, out, interval=0.05)
    cs = cs_run(native3_dir / "fmi3" / "ActivationController.fmu", start, 60.0, out,
                step=0.001)
    assert me["set_over"][-1] and cs["set_over"][-1]
    assert abs(me["t_over"][-1] - cs["t_over"][-1]) <= 0.02
    assert me["reps"][-1] == cs["reps"][-1]
    # the rom criterion judges communication points: co-simulation only
    fmu = None
    with pytest.raises(FMICallException):
        fmu = LowLevel(path, version, {"stop": 2}, tmp_path / "rom")
    if fmu is not None:
        fmu.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_trainer_model_exchange(native3_dir, version, tmp_path):
    """The TrainerDevice's Model Exchange FMU: no state, the outputs of the
    co-simulation FMU for the same inputs, and its two event indicators
    (cable slack at phi_rest, cable force at 0) where they change sign."""
    path = native3_dir / ("me" if version == "2.0" else "fmi3/me") / "TrainerDevice.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.derivatives == [] and md.numberOfEventIndicators == 2
    out = ("M_load", "F_cable", "x_stack", "Theta_reflected")
    cases = [{"phi": 0.2, "omega": 0.5, "alpha": -3.0, "stack_inertia": True},
             {"phi": -0.4, "omega": -1.0, "alpha": 0.0, "phi_rest": -0.3},
             {"phi": 0.1, "omega": 2.0, "alpha": 1.0, "F_coulomb": 30.0, "cam_slope": 0.2}]
    for start in cases:
        me = me_run(path, start, 0.2, out, interval=0.1)
        cs = cs_run(native3_dir / "fmi3" / "TrainerDevice.fmu", start, 0.2, out, step=0.1)
        for name in out:
            assert me[name][-1] == cs[name][-1], (start, name)
    from fmpy.fmi2 import FMU2Model  # noqa: F401  (the low-level API below)
    for start, signs in (({"phi": -0.4, "phi_rest": -0.3}, (-1, 1)),
                         ({"phi": 0.2, "alpha": -400.0, "stack_inertia": True}, (1, -1))):
        fmu = LowLevel(path, version, start, tmp_path / f"z{len(start)}")
        try:
            z = (ctypes.c_double * 2)()
            fmu.fmu.getEventIndicators(z, 2)
            assert tuple(int(np.sign(v)) for v in z) == signs, list(z)
        finally:
            fmu.close()
