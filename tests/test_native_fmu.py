"""The native (C) LumbarExtensor FMU against its Python twin, through fmpy.

Both FMUs are built once per test session from the working tree
(``native_fmu_path``, ``fmu_path`` in conftest.py). Checked here:

* fmpy validates the native FMU; its modelDescription.xml is the Python
  twin's but for the generation tool; no Python file inside, both
  binaries, the documentation; the Linux binary needs only libc and libm,
  the Windows DLL only KERNEL32 and msvcrt;
* the generated C header holds exactly the table's bounds (nrm_limits.py)
  and the model's variable table, and no C source types one of them;
* for random parameter sets across the table's box, in every mode (with
  inputs changed during the run), every output agrees with the Python
  FMU's at every communication point to 1e-9 of the output's range over
  the run, and the events (exhausted, reps, valid) fall on the same point.
  Why 1e-9: the C code does the Python code's IEEE double operations in
  the same order (no fused multiply-add, -ffp-contract=off) and calls the
  same libm functions, so on Linux the runs are in fact equal bit for bit;
  the bound leaves room for another libm (sin, exp, atan may differ by an
  ulp, which an integration over thousands of steps can grow to ~1e-12
  relative) and stays far below the model's own discretization error
  (mode 3's grid: about 2e-9 of the peak activation);
* rejected values and calls give fmi2Error with the Python twin's message;
* FMU states serialize and restore (the run continues identically), and
  garbage or tampered bytes are refused with the instance unchanged;
* two builds are byte-identical.
"""

import math
import random
import re
import shutil
import struct
import subprocess
import sys
import zipfile

import pytest

from nrm.fmi.session import FmuError, FmuSession
from fmu_src.common import nrm_limits
from fmu_state_helpers import assert_round_trip, saved_bytes
from spawned import spawned

NAME = "LumbarExtensor"
#: Outputs agree to this fraction of their range over the run (see above).
REL_BOUND = 1e-9


@pytest.fixture(scope="module")
def python_fmu(fmu_path):
    s = FmuSession(fmu_path, instance_name="python-twin")
    yield s
    s.close()


@pytest.fixture(scope="module")
def native_fmu(native_fmu_path):
    s = FmuSession(native_fmu_path, instance_name="native")
    yield s
    s.close()


def _read(path, name):
    with zipfile.ZipFile(path) as z:
        return z.read(name)


# --- the package --------------------------------------------------------------

def test_fmpy_validates_the_native_fmu(native_fmu_path):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(native_fmu_path)) == []


def test_model_description_is_the_python_twins(fmu_path, native_fmu_path):
    py = _read(fmu_path, "modelDescription.xml").decode()
    nat = _read(native_fmu_path, "modelDescription.xml").decode()
    assert 'generationTool="nrm native C build' in nat
    tool = re.compile(r'generationTool="[^"]*"')
    assert tool.sub("", nat) == tool.sub("", py)


def test_contents_no_python_both_binaries_documentation(native_fmu_path):
    with zipfile.ZipFile(native_fmu_path) as z:
        names = z.namelist()
    assert not [n for n in names if n.endswith((".py", ".pyc")) or n.startswith("resources/")]
    assert f"binaries/linux64/{NAME}.so" in names
    assert f"binaries/win64/{NAME}.dll" in names
    assert {"documentation/index.html", "documentation/README.md",
            "documentation/native.txt"} <= set(names)


def test_binaries_need_only_the_c_runtime(native_fmu_path, tmp_path):
    with zipfile.ZipFile(native_fmu_path) as z:
        z.extractall(tmp_path)
    if not shutil.which("objdump"):
        pytest.skip("objdump (binutils) missing: the binaries' imports are not checked")
    out = subprocess.run(["objdump", "-p", str(tmp_path / f"binaries/linux64/{NAME}.so")],
                         capture_output=True, text=True, check=True).stdout
    needed = set(re.findall(r"NEEDED\s+(\S+)", out))
    assert needed and needed <= {"libc.so.6", "libm.so.6"}, needed
    dump = shutil.which("x86_64-w64-mingw32-objdump")
    if not dump:
        pytest.skip("x86_64-w64-mingw32-objdump missing (Debian package binutils-mingw-w64-"
                    "x86-64): the DLL's imports are not checked")
    out = subprocess.run([dump, "-p", str(tmp_path / f"binaries/win64/{NAME}.dll")],
                         capture_output=True, text=True, check=True).stdout
    dlls = {d.lower() for d in re.findall(r"DLL Name:\s+(\S+)", out)}
    assert dlls and dlls <= {"kernel32.dll", "msvcrt.dll"}, dlls


# --- the generated C tables ---------------------------------------------------

GEN = """
import json, sys
from nrm.fmi import native_gen
head, body = native_gen.vars_files("LumbarExtensor", "nrm_lumbar_model", "G")
import nrm_lumbar_model as m
rows = [[v.name, v.kind, v.type, repr(float(v.default)), v.unit, repr(float(v.lo)),
         repr(float(v.hi)), int(v.open_lo), int(v.open_hi), int(v.zero_ok)]
        for v in m.VARIABLES]
print(json.dumps({"limits": native_gen.limits_header(), "vars": body, "rows": rows}))
"""


@pytest.fixture(scope="module")
def generated():
    import json
    import os
    from nrm.fmi.native_gen import SOURCE_DIR
    env = dict(os.environ, PYTHONPATH=str(SOURCE_DIR.parent))
    out = subprocess.run([sys.executable, "-c", GEN], capture_output=True, text=True,
                         env=env, cwd=str(SOURCE_DIR.parent), check=True).stdout
    return json.loads(out)


def _c_value(text):
    text = text.strip().strip("()")
    if text in ("INFINITY", "-INFINITY"):
        return math.inf if text[0] != "-" else -math.inf
    return float(text.rstrip("L"))


def test_generated_limits_header_is_the_table(generated):
    found = dict(re.findall(r"#define LIM_(\w+) (.+)", generated["limits"]))
    assert len(found) >= 5 * len(nrm_limits.LIMITS)
    for name, e in nrm_limits.LIMITS.items():
        assert _c_value(found[f"{name}_LO"]) == float(e.lo), name
        assert _c_value(found[f"{name}_HI"]) == float(e.hi), name
        assert int(found[f"{name}_OPEN_LO"]) == e.open_lo
        assert int(found[f"{name}_OPEN_HI"]) == e.open_hi
        assert int(found[f"{name}_ZERO_OK"]) == e.zero_ok
        if e.default is not None:
            assert _c_value(found[f"{name}_DEFAULT"]) == float(e.default), name
    assert "#define NRM_T_REC_PER_T_FAT 10.0" in generated["limits"]


def test_generated_variable_table_is_the_python_one(generated):
    rows = re.findall(r'^    \{"(\w+)", NRM_(\w+), NRM_(\w+), (\S+), "([^"]*)", (\S+), (\S+), '
                      r'(\d), (\d), (\d),', generated["vars"], re.M)
    assert len(rows) == len(generated["rows"])
    for c, (name, kind, vtype, default, unit, lo, hi, olo, ohi, zok) in zip(
            rows, generated["rows"]):
        assert c[0] == name and c[1] == kind.upper() and c[2] == vtype.upper()
        assert _c_value(c[3].rstrip(",")) == float(default)
        assert c[4] == unit
        assert _c_value(c[5].rstrip(",")) == float(lo) and _c_value(c[6].rstrip(",")) == float(hi)
        assert (int(c[7]), int(c[8]), int(c[9])) == (olo, ohi, zok)


def test_no_c_source_types_a_bound_of_the_table():
    """The C takes every bound and default from the generated headers: no
    literal in the C sources equals a (non-trivial) bound or default of
    the table, and no generated file is kept beside the sources."""
    from nrm.fmi.native_gen import SOURCE_DIR
    sources = sorted(SOURCE_DIR.glob("*/*.[ch]"))      # the shared layer and every model
    assert not [p for p in SOURCE_DIR.rglob("nrm_limits.h")]
    assert not [p for p in SOURCE_DIR.rglob("nrm_vars.[ch]")]
    # Numbers the equations themselves use (Table 2's 0.26 and 0.22, RK4's
    # 6 and the like) are not bounds of the table.
    trivial = {0.0, 1.0, 2.0, 3.0, 4.0, 0.5, 6.0, 8.0, 10.0, 16.0, 0.125, 1e-3, 1e-6, 1e-9,
               1e-12, 1e-13, 0.26, 0.22, 100.0}
    table = set()
    for e in nrm_limits.LIMITS.values():
        for x in (e.lo, e.hi, e.default):
            if isinstance(x, (int, float)) and math.isfinite(x) and float(x) not in trivial:
                table.add(float(x))
    literal = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+)(?![\w.])")
    typed = {}
    for path in sources:
        if path.name.startswith(("bridge_", "fmi2_python")):
            continue        # the Python bridge has no table values
        text = re.sub(r"/\*.*?\*/", "", path.read_text(), flags=re.S)
        for lit in literal.findall(text):
            if float(lit) in table:
                typed.setdefault(path.name, []).append(lit)
    assert typed == {}


# --- equal to the Python FMU --------------------------------------------------

OUTPUTS = ["phi", "omega", "alpha", "fit", "M_m", "F_m", "M_meas", "M_load", "M_stop",
           "f_fat", "a_req", "a_peak", "exhausted", "reps", "t_exhausted", "valid",
           "Theta_total", "r_load_eff", "T_rec_eff"]
EVENTS = ("exhausted", "reps", "valid")
#: Accepted random parameter sets per mode.
SETS = 40


def _uniform(rng, name, log=False):
    e = nrm_limits.limit(name)
    lo, hi = e.lo, e.hi
    if log and lo > 0.0:
        x = math.exp(rng.uniform(math.log(lo), math.log(hi)))
    else:
        x = rng.uniform(lo, hi)
    if e.open_lo and x <= lo:
        x = math.nextafter(lo, math.inf)
    if e.open_hi and x >= hi:
        x = math.nextafter(hi, -math.inf)
    return min(max(x, lo), hi)


def random_set(rng, mode):
    """A parameter set across the table's box, with the cross-checks of
    initialization mostly met (phi_min < phi0 < phi_max, the reference
    motion inside the stops), and inputs for a run of bounded work."""
    p = {"mode": mode}
    for name in ("M_max", "fit_min", "T_fat", "T_s", "h_S", "m_P", "r_L", "l0", "l_opt",
                 "epsilon", "v_m", "dt_max"):
        p[name] = _uniform(rng, name, log=True)
    for name in ("g", "fl_bar", "fv_bar", "fv_a0", "fv_a1", "fv_a2", "fv_a3", "rep_tolerance",
                 "fail_time"):
        p[name] = _uniform(rng, name)
    p["fail_time"] = rng.uniform(0.01, 0.5)
    p["g"] = rng.choice([9.81, p["g"]])
    p["T_rec"] = rng.choice([0.0, _uniform(rng, "T_rec", log=True)])
    p["Theta"] = rng.choice([0.0, _uniform(rng, "Theta", log=True)])
    p["r_load"] = rng.choice([0.0, _uniform(rng, "r_load", log=True)])
    p["Theta_device"] = rng.choice([0.0, rng.uniform(0.0, 5.0)])
    p["Omega"] = math.exp(rng.uniform(math.log(0.2), math.log(5.0)))
    p["fl_curve"], p["fv_curve"] = rng.random() < 0.5, rng.random() < 0.5
    if rng.random() < 0.5:      # the paper's curve coefficients (f_fv(0) = 1)
        p.update(fv_a0=0.5, fv_a1=2.0 / math.pi, fv_a2=-2.0, fv_a3=1.0)
    lo, hi = sorted(rng.uniform(-math.pi, math.pi) for _ in range(2))
    p["phi_min"], p["phi_max"] = lo, hi
    p["A1"] = rng.uniform(0.0, 0.5 * (hi - lo))
    p["A0"] = rng.uniform(lo + p["A1"], hi - p["A1"])
    p["phi0"] = rng.uniform(lo, hi) if mode != 3 else p["A0"]
    p["omega0"] = rng.uniform(-2.0, 2.0) if rng.random() < 0.5 else 0.0
    r = p["r_load"] or 0.22 * p["h_S"]
    scale = p["M_max"] / (r * p["g"])
    inputs = {"m": min(1000.0, rng.choice([0.3, 0.6, 1.2]) * rng.random() * scale),
              "M_ext": rng.choice([0.0, rng.uniform(-0.3, 0.3) * p["M_max"]])}
    if mode != 3:
        inputs["a"] = rng.choice([1.0, rng.random()])
    return p, inputs


def run_length(p):
    """Run time [s] and communication step [s] with bounded work."""
    if p["mode"] == 3:
        T_rec = nrm_limits.effective_T_rec(p["T_fat"], p["T_rec"])
        period = 2.0 * math.pi / p["Omega"]
        h_grid = period / nrm_limits.steps_per_repetition(p["Omega"], p["T_fat"], T_rec)
        T = min(3.0 * period, 4000.0 * h_grid)
        return T, T / 60.0
    if p["mode"] == 1:
        return 1.5, 0.05
    return 20.0, 0.25


def trajectory(session, p, inputs, start_time=0.0):
    """The outputs at every communication point, or the rejection."""
    T, h = run_length(p)
    try:
        session.start(p, inputs, start_time=start_time)
    except FmuError as e:
        return ("refused", e.status, str(e))
    rows = [session.get(OUTPUTS)]
    n = int(round(T / h))
    for i in range(n):
        if i == n // 2:          # an input changes during the run
            change = {"m": inputs["m"] * 0.7}
            if p["mode"] != 3:
                change["a"] = 1.0 - inputs["a"] * 0.5
            session.set(change)
        try:
            session.step(h)
        except FmuError as e:
            rows.append(("failed", str(e)))
            break
        rows.append(session.get(OUTPUTS))
    return rows


def assert_equal_runs(a, b, where):
    if isinstance(a, tuple) or isinstance(b, tuple):
        assert a == b, where
        return
    assert len(a) == len(b), where
    good = [r for r in a if isinstance(r, dict)]
    for name in OUTPUTS:
        xs = [r[name] for r in good if not (isinstance(r[name], float) and math.isnan(r[name]))]
        span = (max(xs) - min(xs)) if xs else 0.0
        scale = span if span > 0.0 else max([abs(x) for x in xs] + [0.0])
        for i, (ra, rb) in enumerate(zip(a, b)):
            if isinstance(ra, tuple) or isinstance(rb, tuple):
                assert ra == rb, (where, i)
                continue
            x, y = ra[name], rb[name]
            if name in EVENTS:
                assert x == y, (where, name, i, x, y)
            elif isinstance(x, float) and math.isnan(x):
                assert math.isnan(y), (where, name, i)
            else:
                assert abs(x - y) <= REL_BOUND * scale, (where, name, i, x, y, scale)


@pytest.mark.parametrize("mode", [1, 2, 3])
def test_outputs_equal_python_fmu_for_random_sets(python_fmu, native_fmu, mode):
    rng = random.Random(1600 + mode)
    accepted = refused = 0
    events = set()
    for trial in range(150):
        p, inputs = random_set(rng, mode)
        start = rng.choice([0.0, rng.uniform(0.0, 1e4)])     # the host's clock
        a = trajectory(python_fmu, p, inputs, start)
        b = trajectory(native_fmu, p, inputs, start)
        assert_equal_runs(a, b, (mode, trial, start, p, inputs))
        if isinstance(a, tuple):
            refused += 1
            continue
        accepted += 1
        events |= {k for k in ("exhausted", "reps") if any(
            isinstance(r, dict) and r[k] for r in a)}
        if accepted >= SETS and (mode == 2 or events == {"exhausted", "reps"}):
            break
    assert accepted >= SETS, (accepted, refused)
    assert mode == 2 or events == {"exhausted", "reps"}


# --- rejected values and calls ---------------------------------------------------

def _attempt(session, action):
    try:
        action(session)
    except FmuError as e:
        return ("error", e.status, str(e))
    return ("ok",)


BAD = [
    ("M_max below range", lambda s: s.set({"M_max": -1.0})),
    ("M_max NaN", lambda s: s.set({"M_max": math.nan})),
    ("fit_min at its open bound", lambda s: s.set({"fit_min": 1.0})),
    ("unknown mode", lambda s: s.set({"mode": 7})),
    ("T_rec between 0 and its range", lambda s: s.set({"T_rec": 0.001})),
    ("stops crossed", lambda s: (s.set({"phi_min": 0.5, "phi_max": 0.1}),
                                 s.exit_initialization())),
    ("phi0 outside", lambda s: (s.set({"phi0": 1.0}), s.exit_initialization())),
    ("activation in mode 3", lambda s: (s.set({"a": 0.5}), s.exit_initialization())),
    ("motion beyond stops", lambda s: (s.set({"A0": 0.6}), s.exit_initialization())),
    ("fv <= 0", lambda s: (s.set({"fv_curve": True, "fv_a0": -5.0}), s.exit_initialization())),
    ("mode 1 sub-steps", lambda s: (s.set({"mode": 1, "fv_curve": True, "M_max": 5000.0,
                                           "v_m": 0.01, "Theta": 0.01}),
                                    s.exit_initialization())),
    ("parameter after init", lambda s: (s.exit_initialization(), s.set({"M_max": 100.0}))),
    ("activation set in mode 3", lambda s: (s.exit_initialization(), s.set({"a": 0.2}))),
    ("setter after an error", lambda s: (_swallow(lambda: s.set({"M_max": -1.0})),
                                         s.set({"M_max": 100.0}))),
    ("init after an error", lambda s: (_swallow(lambda: s.set({"g": 0.0})),
                                       s.exit_initialization())),
    ("wrong communication point", lambda s: (s.exit_initialization(),
                                             s._fmu.doStep(5.0, 1.0))),
    ("negative step", lambda s: (s.exit_initialization(), s._fmu.doStep(0.0, -1.0))),
    ("step before init", lambda s: s._fmu.doStep(0.0, 1.0)),
    ("step after terminate", lambda s: (s.exit_initialization(), s._fmu.terminate(),
                                        s._fmu.doStep(0.0, 1.0))),
    ("too long a step", lambda s: (s.exit_initialization(), s._fmu.doStep(0.0, 2e7))),
    ("output set", lambda s: s._fmu.setReal([s.variables["fit"].valueReference], [0.5])),
    ("unknown value reference", lambda s: s._fmu.getReal([999])),
    ("Real read as Integer", lambda s: s._fmu.getInteger([s.variables["M_max"].valueReference])),
    ("Integer set as Boolean", lambda s: s._fmu.setBoolean([s.variables["mode"].valueReference],
                                                           [True])),
    ("a String read", lambda s: s._fmu.getString([0])),
    ("NULL array read", lambda s: s._fmu.fmi2GetReal(s._fmu.component, None, 2, None)),
    ("NULL array set", lambda s: s._fmu.fmi2SetReal(s._fmu.component, None, 2, None)),
    ("cancel step", lambda s: s._fmu.cancelStep()),
    ("directional derivative", lambda s: s._fmu.fmi2GetDirectionalDerivative(
        s._fmu.component, None, 0, None, 0, None, None)),
    ("stop before start", lambda s: s._fmu.setupExperiment(startTime=5.0, stopTime=1.0)),
    ("negative start", lambda s: s._fmu.setupExperiment(startTime=-1.0)),
    ("unknown FMU state", lambda s: s._fmu.setFMUstate(__import__("ctypes").c_void_p(4096))),
    ("bytes that are no state", lambda s: s._fmu.deSerializeFMUstate(b"xyz")),
    ("step after a rejected step", lambda s: (s.exit_initialization(),
                                              _swallow_fmi(lambda: s._fmu.doStep(0.0, -1.0)),
                                              s._fmu.doStep(0.0, 1.0))),
]


def _swallow_fmi(call):
    from fmpy.fmi1 import FMICallException
    try:
        call()
    except FMICallException:
        pass


def _swallow(call):
    try:
        call()
    except FmuError:
        pass


def _wrap(session, action):
    from fmpy.fmi1 import FMICallException

    def call(s):
        try:
            action(s)
        except FMICallException as e:
            logged = [m for _, _, m in s.messages]
            raise FmuError(logged[-1] if logged else "", status=e.status) from None
    return _attempt(session, call)


@pytest.mark.parametrize("what, action", BAD, ids=[b[0] for b in BAD])
def test_rejections_give_the_python_twins_error(python_fmu, native_fmu, what, action):
    results = []
    for s in (python_fmu, native_fmu):
        s.enter_initialization({"mode": 3})
        result = _wrap(s, action)
        after = s.get(["valid", "fit", "a_req", "Theta_total"])
        results.append((result, after["valid"], math.isnan(after["fit"]),
                        repr(after["a_req"]), after["Theta_total"]))
    assert results[0][0][0] == "error", results[0]
    assert results[1] == results[0]


# --- FMU states ----------------------------------------------------------------------

NAMES = ["fit", "a_req", "a_peak", "M_meas", "reps", "exhausted", "t_exhausted"]
MAGIC = b"nrm-fmu-state\n"
HEAD = len(MAGIC) + 2 + 8 + 8


def fnv1a(data):
    h = 14695981039346656037
    for b in data:
        h = ((h ^ b) * 1099511628211) % 2 ** 64
    return h


def reseal(data):
    """``data`` with its checksum recomputed (a crafted state)."""
    return data[:len(MAGIC) + 10] + struct.pack(">Q", fnv1a(data[HEAD:])) + data[HEAD:]


def with_double(data, index, value):
    """The serialized state with the index-th double of its values (0 ..)
    or slots (after them) replaced; see fmu_src/native/README.md."""
    p = HEAD
    for _ in range(2):
        n = struct.unpack("<I", data[p:p + 4])[0]
        p += 4 + n
    p += 3
    n = struct.unpack("<I", data[p:p + 4])[0]
    p += 4 + n + 5 * 8
    nv = struct.unpack("<I", data[p:p + 4])[0]
    p += 4
    if index >= nv:
        p += 8 * nv + 4
        index -= nv
    q = p + 8 * index
    return reseal(data[:q] + struct.pack("<d", value) + data[q + 8:])


@pytest.fixture()
def native_state(native_fmu):
    native_fmu.start({"mode": 3}, {"m": 30.0})
    return saved_bytes(native_fmu, 2.0)


def test_state_round_trip(native_fmu, native_state):
    assert_round_trip(native_fmu, native_state, 2.0, 3.0, NAMES)


def _slot(name):
    """Index (after the 57 values) of a state slot of the C model."""
    src = (__import__("nrm.fmi.native_gen", fromlist=["x"]).SOURCE_DIR
           / "lumbar_extensor" / "nrm_lumbar_model.c").read_text()
    body = src[src.index("enum {\n    S_mode"):src.index("N_SLOTS\n};")]
    keys = re.findall(r"S_(\w+)", body)
    return 57 + keys.index(name)


@pytest.mark.parametrize("make, match", [
    (lambda d: bytes(random.Random(64).randrange(256) for _ in range(64)), "no header"),
    (lambda d: d[:len(d) // 2], "cut or padded"),
    (lambda d: d[:-3] + b"\x01\x02\x03", "damaged"),
    (lambda d: d[:len(MAGIC)] + b"\x00\x01" + d[len(MAGIC) + 2:], "format 1 is not supported"),
    (lambda d: with_double(d, 3, 7.0), r"fit_min = 7.0 is out of range; allowed: \(0, 1\)"),
    (lambda d: with_double(d, 0, 7.0), "mode = 7 is unknown"),
    (lambda d: with_double(d, 19, 1e6), r"Omega = 1000000.0 rad/s is out of"),
    (lambda d: with_double(d, _slot("h"), 1e-9), "h = 1e-09 does not follow"),
    (lambda d: with_double(d, _slot("fitc"), 4.05), "fitc = 4.05 is out of range"),
    (lambda d: with_double(d, _slot("tg"), -1e9), "tg = -1000000000.0 s is out of range"),
    (lambda d: with_double(d, _slot("k"), 1e9), "grid step k"),
    (lambda d: with_double(d, _slot("k"), 0.5), "k = 0.5 is not of its kind"),
    (lambda d: with_double(d, _slot("Fc"), 9.0), "Fc = 9.0 does not follow"),
    (lambda d: with_double(d, _slot("x_phi"), 0.3), "not a state of this mode"),
    (lambda d: with_double(d, 55, 0.5), "valid = 0.5 is not a Boolean"),
])
def test_garbage_states_are_refused(native_fmu, native_state, make, match):
    t = native_fmu.time
    state = native_fmu.get_state()
    before = native_fmu.get(NAMES)
    with pytest.raises(FmuError, match=match):
        native_fmu.deserialize_state(make(native_state))
    assert native_fmu.get(NAMES) == before
    assert native_fmu.get(["valid"])["valid"] is True
    native_fmu.step(1.0)
    after = native_fmu.get(NAMES)
    native_fmu.set_state(state)
    native_fmu.time = t
    native_fmu.step(1.0)
    assert native_fmu.get(NAMES) == after
    native_fmu.free_state(state)


def test_a_state_saved_while_valid_recovers_from_an_error(native_fmu):
    native_fmu.start({"mode": 3}, {"m": 20.0})
    native_fmu.step(1.0)
    state = native_fmu.get_state()
    with pytest.raises(FmuError, match="invalid value: m = -5.0 kg is out of range"):
        native_fmu.set({"m": -5.0})
    assert math.isnan(native_fmu.get(["fit"])["fit"])
    with pytest.raises(FmuError, match="in error state"):
        native_fmu.set({"m": 5.0})
    native_fmu.set_state(state)
    assert native_fmu.get(["valid"])["valid"] is True
    native_fmu.time = 1.0
    native_fmu.step(1.0)
    assert 0.0 < native_fmu.get(["fit"])["fit"] <= 1.0
    native_fmu.free_state(state)


# --- the build ---------------------------------------------------------------------

def test_rebuild_is_byte_identical(native_fmu_path, native_rebuild):
    again = native_rebuild / f"{NAME}.fmu"
    assert again.read_bytes() == native_fmu_path.read_bytes()


def test_missing_mingw_is_one_clear_line(tmp_path):
    import os
    from nrm.fmi.native_gen import SOURCE_DIR
    env = dict(os.environ, NRM_MINGW_CC="no-such-mingw-gcc", PYTHONPATH=str(SOURCE_DIR.parent))
    r = subprocess.run([sys.executable, str(SOURCE_DIR.parent / "build_fmu.py"), "--native",
                        "--dist", str(tmp_path)], capture_output=True, text=True, env=env)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "gcc-mingw-w64-x86-64" in lines[0], r.stderr
    assert "Traceback" not in r.stderr


# --- SSP packages over the native FMUs ---------------------------------------------

def test_ssp_packages_over_the_native_fmus(native_fmu_path, native_trainer_path,
                                           native_controller_path, fmu_path, trainer_path,
                                           controller_path, tmp_path):
    """``build_fmu.py --native --ssp`` writes LumbarTraining.ssp and
    LumbarInverse.ssp over the native FMUs: here ssp/make_ssp.py packs the
    session's three native FMUs; the packages pass the reader's checks and
    ``nrm ssp check``, hold no Python file, and ``nrm ssp run`` gives the
    Python packages' results (to the equality bound of the FMUs)."""
    import os
    from nrm.fmi.native_gen import SOURCE_DIR
    env = dict(os.environ, PYTHONPATH=str(SOURCE_DIR.parent))
    python_dir = tmp_path / "python"
    python_dir.mkdir()

    def started(args, name):
        """``args`` run as its own process (several at once), output in files."""
        with open(tmp_path / f"{name}.out", "w") as o, open(tmp_path / f"{name}.err", "w") as e:
            return spawned(subprocess.Popen(args, stdout=o, stderr=e, text=True, env=env)), name

    def finished(run):
        proc, name = run
        assert proc.wait(timeout=600) == 0, (tmp_path / f"{name}.err").read_text()

    makers = []
    for folder, paths in ((tmp_path, (native_fmu_path, native_trainer_path,
                                      native_controller_path)),
                          (python_dir, (fmu_path, trainer_path, controller_path))):
        for path in paths:
            shutil.copyfile(path, folder / path.name)
        makers.append(started([sys.executable, str(SOURCE_DIR.parent / "ssp" / "make_ssp.py"),
                               "--dist", str(folder)], f"make_ssp_{folder.name}"))
    for run in makers:
        finished(run)
    from nrm.experiments import ssp
    cli = [sys.executable, "-c",
           "import sys; from nrm.frontends.cli import main; sys.exit(main(sys.argv[1:]))"]
    commands = {}
    for package in ("LumbarTraining", "LumbarInverse"):
        path = tmp_path / f"{package}.ssp"
        # nrm ssp check and both runs at once, in their own processes.
        commands[package] = [
            started(cli + ["ssp", "check", str(path)], f"check_{package}"),
            started(cli + ["ssp", "run", str(path), "--stop-time", "4",
                           "-o", str(tmp_path / f"{package}.csv")], f"run_{package}"),
            started(cli + ["ssp", "run", str(python_dir / f"{package}.ssp"), "--stop-time", "4",
                           "-o", str(python_dir / f"{package}.csv")], f"twin_{package}")]
    for package in ("LumbarTraining", "LumbarInverse"):
        path = tmp_path / f"{package}.ssp"
        ssp.read_package(path)              # the reader's checks, FMU files included
        with zipfile.ZipFile(path) as z:
            fmus = [n for n in z.namelist() if n.endswith(".fmu")]
            assert fmus
            for n in fmus:
                inner = zipfile.ZipFile(__import__("io").BytesIO(z.read(n)))
                assert not [e for e in inner.namelist() if e.endswith(".py")], n
                assert 'generationTool="nrm native C build' in \
                    inner.read("modelDescription.xml").decode()
        for run in commands[package]:
            finished(run)
        csv, twin_csv = tmp_path / f"{package}.csv", python_dir / f"{package}.csv"
        native, python = (_csv_columns(p) for p in (csv, twin_csv))
        assert native.keys() == python.keys() and len(native["time [s]"]) > 100
        for name, xs in python.items():
            span = max(xs) - min(xs)
            assert all(abs(x - y) <= REL_BOUND * span for x, y in zip(xs, native[name])), name


def _csv_columns(path):
    import csv
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return {name: [float(r[i]) for r in rows[1:]] for i, name in enumerate(rows[0])}


class _Log:
    def __init__(self):
        self.messages = []


@pytest.mark.parametrize("guid", ["not-the-guid", ""])
def test_the_guid_is_checked_as_in_the_python_twin(fmu_path, native_fmu_path, guid):
    """fmi2Instantiate with another build's GUID (or none) fails with the
    Python twin's message."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    results = []
    for path in (fmu_path, native_fmu_path):
        log = _Log()
        callbacks = FmuSession._make_callbacks(log)
        md = read_model_description(str(path))
        fmu = FMU2Slave(guid=guid, unzipDirectory=extract(str(path)),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="guid")
        with pytest.raises(Exception):
            fmu.instantiate(callbacks=callbacks)
        results.append([m for _, _, m in log.messages])
    assert results[0] and results[1] == results[0]


def test_outputs_before_initialization_are_the_start_preview(python_fmu, native_fmu):
    """In initialization mode the outputs and calculated parameters are
    those the values set so far give at the start (as the Python twin)."""
    got = []
    for s in (python_fmu, native_fmu):
        s.enter_initialization({"mode": 3, "Theta": 3.0, "r_load": 0.2}, {"m": 40.0},
                               start_time=12.5)
        got.append(s.get(OUTPUTS))
        s.set({"m": 10.0})
        got.append(s.get(OUTPUTS))
    assert got[0]["a_req"] > 0.0 and got[0] != got[1]
    assert got[2:] == got[:2]


def _state_script(s, mode):
    """FMU-state operations a master does, with what is read after each."""
    inputs = {"m": 25.0} if mode == 3 else {"m": 5.0, "a": 0.8}
    seen = []

    def read(tag):
        seen.append((tag, s.get(OUTPUTS)))

    s.start({"mode": mode, "fl_curve": True, "fv_curve": mode != 2}, inputs, start_time=3.0)
    s.step(2.5)
    good = s.get_state()
    s.step(2.5)
    read("after 5 s")
    seen.append(("bad value", _attempt(s, lambda x: x.set({"m": -1.0}))))
    read("invalid")
    bad = s.get_state()
    s.set_state(good)
    s.time = 5.5
    read("restored")
    s.step(2.5)
    read("stepped again")
    s.set_state(bad)
    read("invalid again")
    seen.append(("step while invalid", _attempt(s, lambda x: x.step(1.0))))
    data = s.serialize_state(good)
    copy = s.deserialize_state(data)
    s.set_state(copy)
    s.time = 5.5
    s.step(2.5)
    read("from bytes")
    s._fmu.terminate()
    ended = s.get_state()
    s.set_state(good)
    s.time = 5.5
    s.set_state(ended)
    seen.append(("step after terminated state", _attempt(s, lambda x: x.step(1.0))))
    for st in (good, bad, copy, ended):
        s.free_state(st)
    return seen


@pytest.mark.parametrize("mode", [1, 2, 3])
def test_fmu_states_behave_as_in_the_python_twin(python_fmu, native_fmu, mode):
    a = _state_script(python_fmu, mode)
    b = _state_script(native_fmu, mode)
    assert [t for t, _ in a] == [t for t, _ in b]
    for (tag, x), (_, y) in zip(a, b):
        if isinstance(x, dict):
            for name in OUTPUTS:
                if isinstance(x[name], float) and math.isnan(x[name]):
                    assert math.isnan(y[name]), (tag, name)
                else:
                    assert x[name] == y[name], (tag, name, x[name], y[name])
        else:
            assert x == y, tag
    assert dict(a)["invalid again"]["valid"] is False
    assert dict(a)["from bytes"] == dict(a)["stepped again"]
