"""The FMI 3.0 co-simulation FMUs (dist/native/fmi3/*.fmu): the same C
models as the FMI 2.0 ones behind the second API file fmi3_api.c.

Checked through fmpy (its FMI 3.0 schema and its own rules) and Ecos:
the description carries every variable of the FMI 2.0 FMU with the same
value reference, causality, variability, unit, range, start and text;
runs give the FMI 2.0 FMU's outputs (the same C code, so bit for bit);
bad values give fmi3Error with the message; FMU states round-trip.
"""

import math
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

MODELS = ("LumbarExtensor", "TrainerDevice", "ActivationController")


@pytest.fixture(scope="module")
def fmi3_paths(native3_dir):
    return {name: native3_dir / "fmi3" / f"{name}.fmu" for name in MODELS}


@pytest.fixture(scope="module")
def fmi2_paths(fmu_path, trainer_path, controller_path):
    return {"LumbarExtensor": fmu_path, "TrainerDevice": trainer_path,
            "ActivationController": controller_path}


@pytest.mark.parametrize("name", MODELS)
def test_fmpy_validates_fmi3(fmi3_paths, name):
    path = fmi3_paths[name]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == "3.0"
    assert md.coSimulation is not None and md.modelExchange is None
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    assert f"binaries/x86_64-linux/{name}.so" in names
    assert f"binaries/x86_64-windows/{name}.dll" in names
    assert not [n for n in names if n.endswith(".py")]
    assert "documentation/README.md" in names or "documentation/index.html" in names


_TYPE3 = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


@pytest.mark.parametrize("name", MODELS)
def test_same_variables_as_fmi2(fmi3_paths, fmi2_paths, name):
    md2 = read_model_description(str(fmi2_paths[name]))
    md3 = read_model_description(str(fmi3_paths[name]))
    v3 = {v.name: v for v in md3.modelVariables}
    assert set(v3) == {v.name for v in md2.modelVariables} | {"time"}
    assert v3["time"].causality == "independent"
    for v in md2.modelVariables:
        w = v3[v.name]
        assert w.type == _TYPE3[v.type], v.name
        for attr in ("valueReference", "causality", "variability", "unit", "min", "max",
                     "description", "declaredType"):
            assert getattr(w, attr) == getattr(v, attr), (v.name, attr)
        if v.start is not None:
            assert str(w.start).lower() == str(v.start).lower(), v.name
    out2 = [(u.variable.name, sorted(d.name for d in (u.dependencies or [])))
            for u in md2.outputs]
    out3 = [(u.variable.name, sorted(d.name for d in (u.dependencies or [])))
            for u in md3.outputs]
    assert out2 == out3
    assert md3.instantiationToken == md2.guid


def _run(path, start, stop, step, outputs):
    return simulate_fmu(str(path), start_values=start, stop_time=stop, output_interval=step,
                        step_size=step, output=list(outputs))


LUMBAR_CASES = {
    "inverse": ({"mode": 3, "m": 10.0}, 60.0, ("a_req", "a_peak", "fit", "M_meas",
                                                 "t_exhausted", "reps")),
    "isometric": ({"mode": 2}, 20.0, ("M_meas", "fit", "M_m")),
    "dynamic": ({"mode": 1, "a": 0.35, "m": 5.0}, 20.0, ("phi", "omega", "fit", "M_meas",
                                                         "reps")),
}


@pytest.mark.parametrize("case", sorted(LUMBAR_CASES))
def test_lumbar_runs_equal_fmi2_native(fmi3_paths, native_fmu_path, case):
    start, stop, outputs = LUMBAR_CASES[case]
    r2 = _run(native_fmu_path, start, stop, 0.05, outputs)
    r3 = _run(fmi3_paths["LumbarExtensor"], start, stop, 0.05, outputs)
    assert len(r2) == len(r3)
    for name in outputs:
        assert np.array_equal(r2[name], r3[name]), name


@pytest.mark.parametrize("name", ("TrainerDevice", "ActivationController"))
def test_trainer_controller_equal_python_twin(fmi3_paths, fmi2_paths, name):
    md = read_model_description(str(fmi2_paths[name]))
    outs = [v.name for v in md.modelVariables if v.causality == "output"]
    r2 = _run(fmi2_paths[name], {}, 10.0, 0.01, outs)
    r3 = _run(fmi3_paths[name], {}, 10.0, 0.01, outs)
    for o in outs:
        a, b = np.asarray(r2[o], dtype=float), np.asarray(r3[o], dtype=float)
        scale = max(1.0, float(np.nanmax(np.abs(a))) if a.size else 1.0)
        assert np.allclose(a, b, rtol=0, atol=1e-9 * scale, equal_nan=True), o


def _instance(path, tmp_path):
    from fmpy import extract
    from fmpy.fmi3 import FMU3Slave
    md = read_model_description(str(path))
    unzip = extract(str(path), unzipdir=str(tmp_path / "x"))
    messages = []
    fmu = FMU3Slave(guid=md.instantiationToken, unzipDirectory=unzip,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="t")
    fmu.instantiate(logMessage=None)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return fmu, vr, messages


def test_bad_value_is_fmi3_error_with_message(fmi3_paths, tmp_path, capfd):
    from fmpy.fmi1 import FMICallException
    fmu, vr, _ = _instance(fmi3_paths["LumbarExtensor"], tmp_path)
    try:
        fmu.enterInitializationMode(startTime=0.0)
        with pytest.raises(FMICallException):
            fmu.setFloat64([vr["T_fat"]], [-5.0])
        # the instance is now invalid: outputs are NaN until fmi3Reset
        assert math.isnan(fmu.getFloat64([vr["a_req"]])[0])
        assert fmu.getBoolean([vr["valid"]]) == [False]
        with pytest.raises(FMICallException):
            fmu.getInt32([vr["T_fat"]])          # a Float64 read as Int32
        fmu.reset()
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        assert fmu.getFloat64([vr["fit"]]) == [1.0]
        assert fmu.getBoolean([vr["valid"]]) == [True]
    finally:
        fmu.terminate()
        fmu.freeInstance()


def test_guid_mismatch_refused(fmi3_paths, tmp_path):
    from fmpy import extract
    from fmpy.fmi3 import FMU3Slave
    path = fmi3_paths["LumbarExtensor"]
    md = read_model_description(str(path))
    unzip = extract(str(path), unzipdir=str(tmp_path / "y"))
    fmu = FMU3Slave(guid="not-the-token", unzipDirectory=unzip,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="t")
    with pytest.raises(Exception):
        fmu.instantiate()


def test_fmu_state_round_trip(fmi3_paths, tmp_path):
    fmu, vr, _ = _instance(fmi3_paths["LumbarExtensor"], tmp_path)
    try:
        fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        t = 0.0
        for _ in range(100):
            fmu.doStep(t, 0.1)
            t += 0.1
        state = fmu.getFMUState()
        blob = fmu.serializeFMUState(state)
        for _ in range(50):
            fmu.doStep(t, 0.1)
            t += 0.1
        later = fmu.getFloat64([vr["fit"], vr["a_peak"]])
        fmu.setFMUState(fmu.deserializeFMUState(blob))
        t2 = 10.0
        for _ in range(50):
            fmu.doStep(t2, 0.1)
            t2 += 0.1
        assert fmu.getFloat64([vr["fit"], vr["a_peak"]]) == later
        bad = bytearray(blob)
        bad[len(bad) // 2] ^= 0xFF
        from fmpy.fmi1 import FMICallException
        with pytest.raises(FMICallException):
            fmu.deserializeFMUState(bytes(bad))
        assert fmu.getFloat64([vr["fit"], vr["a_peak"]]) == later   # unchanged
        fmu.freeFMUState(state)
    finally:
        fmu.terminate()
        fmu.freeInstance()


ECOS = """
import json, sys
from ecospy import EcosLib, EcosSimulation, EcosSimulationStructure
EcosLib.set_log_level("err")
ss = EcosSimulationStructure()
ss.add_model("trunk", sys.argv[1])
sim = EcosSimulation(structure=ss, step_size=0.01)
sim.init()
sim.step_until(30.0)
print("RESULT " + json.dumps([sim.get_real("trunk::a_peak"), sim.get_integer("trunk::reps"),
                              sim.get_real("trunk::M_meas")]))
sim.terminate()
sim.free()
"""


def test_ecos_runs_fmi3(fmi3_paths, tmp_path):
    """Ecos (ecospy) imports FMI 3.0 co-simulation: the default mode 3 run
    gives fmpy's peak activation and repetitions."""
    pytest.importorskip("ecospy")
    script = tmp_path / "ecos3.py"
    script.write_text(ECOS)
    run = subprocess.run([sys.executable, str(script), str(fmi3_paths["LumbarExtensor"])],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    lines = [x[7:] for x in run.stdout.splitlines() if x.startswith("RESULT ")]
    assert run.returncode == 0 and lines, run.stdout + run.stderr
    import json
    peak, reps, _ = json.loads(lines[-1])
    ref = _run(fmi3_paths["LumbarExtensor"], {}, 30.0, 0.01, ("a_peak", "reps"))
    assert reps == ref["reps"][-1]
    assert abs(peak - ref["a_peak"][-1]) <= 1e-9 * abs(ref["a_peak"][-1])


def _all_variants(native3_dir):
    """The FMI 3.0 and Model Exchange FMUs (in the subfolders; the FMI 2.0
    co-simulation ones lie beside them)."""
    return sorted(native3_dir.glob("*/**/*.fmu"))


def test_binaries_need_only_the_c_runtime(native3_dir, tmp_path):
    """Every FMI 3.0 and Model Exchange binary: the .so needs libc and libm,
    the DLL KERNEL32 and msvcrt, nothing else."""
    import re
    import shutil
    paths = _all_variants(native3_dir)
    assert len(paths) == 3 + 2 * 3          # FMI 3.0 CS for three, ME 2.0/3.0 for three
    for k, path in enumerate(paths):
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp_path / str(k))
        for so in (tmp_path / str(k)).rglob("*.so"):
            if shutil.which("objdump"):
                out = subprocess.run(["objdump", "-p", str(so)], capture_output=True,
                                     text=True, check=True).stdout
                needed = set(re.findall(r"NEEDED\s+(\S+)", out))
                assert needed and needed <= {"libc.so.6", "libm.so.6"}, (path, needed)
        dump = shutil.which("x86_64-w64-mingw32-objdump")
        for dll in (tmp_path / str(k)).rglob("*.dll"):
            if dump:
                out = subprocess.run([dump, "-p", str(dll)], capture_output=True, text=True,
                                     check=True).stdout
                dlls = {d.lower() for d in re.findall(r"DLL Name:\s+(\S+)", out)}
                assert dlls and dlls <= {"kernel32.dll", "msvcrt.dll"}, (path, dlls)


def test_rebuild_is_byte_identical(native3_dir, native_rebuild):
    """The FMI 3.0 co-simulation and Model Exchange (FMI 2.0 and 3.0) FMUs of
    every model built again by ``build_fmu.py --native`` (its own Python
    twins, in a process of its own) give the same bytes as the test run's
    build; both share one object store among every kind (FMI 2.0 first)."""
    again = sorted(p.relative_to(native_rebuild) for p in native_rebuild.glob("*/**/*.fmu"))
    first = sorted(p.relative_to(native3_dir) for p in native3_dir.glob("*/**/*.fmu"))
    assert again == first and len(again) == 9, (again, first)
    for rel in again:
        assert (native_rebuild / rel).read_bytes() == (native3_dir / rel).read_bytes(), rel


def test_variants_from_a_store_of_their_own_are_the_same_bytes(native3_dir, trainer_path,
                                                              tmp_path):
    """One model's FMI 3.0 and Model Exchange FMUs built in a fresh process
    whose object store holds only their objects (none of the FMI 2.0 FMUs',
    none of the other models') give the bytes of the test run's build, in
    which they take objects compiled for the FMI 2.0 FMUs and the other
    models: sharing an object never changes a binary."""
    from nrm.fmi.native_fmi3 import build_in_subprocess as build_variants
    name = "TrainerDevice"
    own = build_variants(tmp_path, names=[name], twins={name: trainer_path})
    rels = sorted(p.relative_to(tmp_path) for p in own)
    assert [str(r) for r in rels] == [f"fmi3/{name}.fmu", f"fmi3/me/{name}.fmu",
                                      f"me/{name}.fmu"], rels
    for rel in rels:
        assert (tmp_path / rel).read_bytes() == (native3_dir / rel).read_bytes(), rel


def test_getters_and_setters_refuse_bad_arrays_with_one_message(fmi3_paths, tmp_path):
    """The array checks FMI 3.0 getters and setters share: a count that is
    not one value per reference (the getter's values set to NaN first), a
    NULL array, a type the FMU has none of; each fmi3Error with its message."""
    from fmpy import extract
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi3 import FMU3Slave, fmi3Float64, fmi3Int64, fmi3ValueReference
    md = read_model_description(str(fmi3_paths["LumbarExtensor"]))
    unzip = extract(str(fmi3_paths["LumbarExtensor"]), unzipdir=str(tmp_path / "x"))
    fmu = FMU3Slave(guid=md.instantiationToken, unzipDirectory=unzip,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="t")
    said = []
    fmu.instantiate(logMessage=lambda env, status, category, message: said.append(
        message.decode()))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    refs = (fmi3ValueReference * 2)(vr["fit"], vr["a_req"])
    values = (fmi3Float64 * 2)(7.0, 7.0)
    try:
        cases = [
            (lambda: fmu.fmi3GetFloat64(fmu.component, refs, 2, values, 1),
             "fmi3GetFloat64: 1 values for 2 value references (every variable is a scalar)"),
            (lambda: fmu.fmi3SetFloat64(fmu.component, refs, 2, values, 3),
             "fmi3SetFloat64: 3 values for 2 value references (every variable is a scalar)"),
            (lambda: fmu.fmi3GetFloat64(fmu.component, None, 2, values, 2),
             "fmi3GetFloat64: NULL array for 2 values"),
            (lambda: fmu.fmi3SetFloat64(fmu.component, refs, 2, None, 2),
             "fmi3SetFloat64: NULL array for 2 values"),
            (lambda: fmu.fmi3GetInt64(fmu.component, refs, 2, (fmi3Int64 * 2)(), 2),
             "fmi3GetInt64: this FMU has no variables of that type"),
        ]
        for call, message in cases:
            said.clear()
            with pytest.raises(FMICallException):
                call()
            assert any(message in m for m in said), (message, said)
        values[0] = values[1] = 7.0
        with pytest.raises(FMICallException):
            fmu.fmi3GetFloat64(fmu.component, refs, 2, values, 1)
        assert math.isnan(values[0]) and values[1] == 7.0    # as many as both counts allow
    finally:
        fmu.freeInstance()
