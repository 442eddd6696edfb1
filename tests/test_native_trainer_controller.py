"""The native TrainerDevice and ActivationController FMUs (C, no Python
inside) against their Python twins, both driven through fmpy.

The Python FMUs are the readable reference: for random parameter sets
across the table's box (the min/max the Python twin declares) and random
inputs, every output of the native FMU equals the Python one's to at most
1e-9 of that output's range over the run (the C code keeps the Python
expressions' order of operations and calls the same libm functions, so on
linux64 the two agree bit for bit; the bound leaves room for a libm whose
sin/exp/tanh differ in the last bit, which the events must survive), and
the events -- repetitions, the end of the set, its cause -- fall on the
same communication point. Rejected values and inconsistent settings give
fmi2Error with the Python twin's message; the FMU states round-trip and
garbage is refused with the instance unchanged. Closed loop: the native
trio coupled by the project's master counts the same repetitions as the
Python trio.
"""

import hashlib
import json
import math
import random
import re
import shutil
import struct
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest
from fmpy.fmi2 import fmi2Error

from fmu_archive import assert_fmpy_validates
from fmu_state_helpers import assert_refused
from nrm.experiments.cosim import System
from nrm.experiments.virtual_test import CONNECTIONS
from nrm.fmi.session import FmuError, FmuSession, FmuValueError

#: The bound of the equality, relative to each output's range over a run.
BOUND = 1e-9
#: Accepted random parameter sets per model (rejected ones are compared too).
SETS = 20

FOLDERS = ("common", "lumbar_extensor", "trainer_device", "activation_controller")
MAGIC = b"nrm-fmu-state\n"
HEAD = len(MAGIC) + 2 + 8 + 8


# --- fixtures --------------------------------------------------------------------

@pytest.fixture(scope="module")
def paths(trainer_path, controller_path, native_trainer_path, native_controller_path):
    return {"TrainerDevice": (trainer_path, native_trainer_path),
            "ActivationController": (controller_path, native_controller_path)}


@pytest.fixture(scope="module")
def twins(paths):
    """One Python and one native session per model, reused (start resets)."""
    opened = {}
    try:
        for name, (py, nat) in paths.items():
            opened[name] = (FmuSession(py, instance_name=f"py-{name}"),
                            FmuSession(nat, instance_name=f"c-{name}"))
        yield opened
    finally:
        for pair in opened.values():
            for s in pair:
                s.close()


def _md(path):
    with zipfile.ZipFile(path) as z:
        return ElementTree.fromstring(z.read("modelDescription.xml")), z.namelist()


def _box(session):
    """{name: (lo, hi, type)} of the parameters the FMU declares, with
    their declared min/max (the table's box)."""
    box = {}
    for v in session.model_description.modelVariables:
        if v.causality != "parameter":
            continue
        lo = -math.inf if v.min is None else float(v.min)
        hi = math.inf if v.max is None else float(v.max)
        box[v.name] = (lo, hi, v.type)
    return box


def _draw(rng, lo, hi, vtype):
    if vtype == "Boolean":
        return rng.random() < 0.5
    if vtype == "Integer":
        return rng.randint(int(lo), int(hi))
    if lo > 0.0 and hi / lo > 100.0 and rng.random() < 0.7:
        return math.exp(rng.uniform(math.log(lo), math.log(hi)))     # all decades
    return rng.uniform(lo, hi)


# --- the archives ------------------------------------------------------------------

@pytest.mark.parametrize("name", ["TrainerDevice", "ActivationController"])
def test_fmpy_validates_the_native_fmu(paths, name):
    assert_fmpy_validates(paths[name][1])


@pytest.mark.parametrize("name", ["TrainerDevice", "ActivationController"])
def test_no_python_inside_and_only_the_c_runtime(paths, name, tmp_path):
    """Both binaries, no Python; the .so needs libc and libm only, the DLL
    KERNEL32 and msvcrt only (objdump)."""
    _, names = _md(paths[name][1])
    assert not [n for n in names if n.endswith((".py", ".pyc")) or n.startswith("resources/")]
    assert {f"binaries/linux64/{name}.so", f"binaries/win64/{name}.dll",
            "documentation/index.html", "documentation/native.txt"} <= set(names)
    with zipfile.ZipFile(paths[name][1]) as z:
        z.extractall(tmp_path)
    for tool, binary, pattern, allowed in [
            ("objdump", f"linux64/{name}.so", r"NEEDED\s+(\S+)", {"libc.so.6", "libm.so.6"}),
            ("x86_64-w64-mingw32-objdump", f"win64/{name}.dll", r"DLL Name:\s+(\S+)",
             {"kernel32.dll", "msvcrt.dll"})]:
        if not shutil.which(tool):
            pytest.skip(f"{tool} missing: {binary}'s imports are not checked")
        out = subprocess.run([tool, "-p", str(tmp_path / "binaries" / binary)],
                             capture_output=True, text=True, check=True).stdout
        found = {d.lower() for d in re.findall(pattern, out)}
        assert found and found <= allowed, (binary, found)


@pytest.mark.parametrize("name", ["TrainerDevice", "ActivationController"])
def test_rebuild_is_byte_identical(paths, name, native_rebuild):
    again = native_rebuild / f"{name}.fmu"
    assert again.read_bytes() == paths[name][1].read_bytes()


def test_no_c_source_types_a_bound_of_the_models_tables():
    """Beside the table's entries (test_native_fmu.py), the trainer's and
    controller's C take their variables' own bounds and defaults and their
    Python modules' constants from the generated nrm_vars.h: no literal in
    them equals a (non-trivial) one."""
    root = Path(__file__).resolve().parents[1] / "fmu_src"
    table = set()
    for module in ("nrm_trainer_model", "nrm_controller_model"):
        code = (f"import sys, json, math; sys.path[:0] = {[str(root / d) for d in FOLDERS]!r}; "
                f"import {module} as m; "
                "xs = [getattr(m, n) for n in dir(m) if n.isupper()]; "
                "xs += [x for v in m.VARIABLES for x in (v.lo, v.hi, v.default)]; "
                "print(json.dumps([float(x) for x in xs if isinstance(x, (int, float)) "
                "and not isinstance(x, bool) and math.isfinite(x)]))")
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        table |= set(json.loads(run.stdout))
    # Numbers of the equations themselves (Python's 1e-9 tolerances, 1/3,
    # the quarter period) are not bounds of the table.
    trivial = {0.0, 1.0, 2.0, 3.0, 0.5, 0.25, 1e-6, 1e-9, 1e-13}
    literal = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+)(?![\w.])")
    typed = {}
    for folder in ("trainer_device", "activation_controller"):
        for path in sorted((root / folder).glob("*.[ch]")):
            text = re.sub(r"/\*.*?\*/", "", path.read_text(), flags=re.S)
            for lit in literal.findall(text):
                if float(lit) in table - trivial:
                    typed.setdefault(path.name, []).append(lit)
    assert typed == {}


def _canonical(element):
    """An element as nested tuples (tag, sorted attributes, text, children)."""
    return (element.tag, tuple(sorted(element.attrib.items())),
            (element.text or "").strip(), tuple(_canonical(c) for c in element))


@pytest.mark.parametrize("name", ["TrainerDevice", "ActivationController"])
def test_model_description_equals_the_python_twins(paths, name):
    """Names, value references, causality, variability, units, ranges,
    start values, dependencies, unit definitions, the default experiment,
    the GUID and the co-simulation capabilities: all as the Python twin's."""
    py, _ = _md(paths[name][0])
    nat, _ = _md(paths[name][1])
    for tag in ("ModelVariables", "ModelStructure", "UnitDefinitions", "DefaultExperiment",
                "CoSimulation"):
        assert _canonical(nat.find(tag)) == _canonical(py.find(tag)), tag
    for attr in ("fmiVersion", "modelName", "guid", "description", "variableNamingConvention"):
        assert nat.get(attr) == py.get(attr), attr


# --- equal outputs and events for random parameter sets ------------------------------

TRAINER_OUT = ["M_load", "F_cable", "x_stack", "v_stack", "r_arm", "Theta_reflected"]
CONTROLLER_REAL = ["a", "a_ff", "a_ff_peak", "phi_ref", "omega_ref", "alpha_ref", "fit_est",
                   "t_over", "T_rec_eff"]
CONTROLLER_EVENTS = ["reps", "set_over", "stop_cause", "valid"]


def _start_both(pair, parameters, inputs, start_time=0.0):
    """Start both twins; returns None if both accept, else the message
    (both must refuse alike)."""
    results = []
    for s in pair:
        try:
            s.start(parameters, inputs, start_time=start_time)
            results.append(None)
        except FmuError as e:
            assert e.status == fmi2Error
            results.append(str(e))
    assert results[0] == results[1], (parameters, results)
    return results[0]


class _Spread:
    """Largest difference of each output over a run relative to its range."""

    def __init__(self):
        self.rows = {}

    def add(self, py, nat):
        for k, x in py.items():
            self.rows.setdefault(k, []).append((x, nat[k]))

    def worst(self):
        out = {}
        for k, rows in self.rows.items():
            xs = [x for x, _ in rows if math.isfinite(x)]
            span = (max(xs) - min(xs)) if xs else 0.0
            span = span or max((abs(x) for x in xs), default=0.0) or 1.0
            diffs = []
            for x, y in rows:
                if math.isnan(x) or math.isnan(y):
                    assert math.isnan(x) and math.isnan(y), (k, x, y)
                    continue
                diffs.append(abs(x - y) / span)
            out[k] = max(diffs, default=0.0)
        return out


def _trainer_parameters(rng, box):
    p = {n: _draw(rng, *spec) for n, spec in box.items() if n != "phi_rest"}
    if rng.random() < 0.6:
        # A device a partner builds: a range of motion and a cam with a
        # positive arm (the full box mostly gives an inconsistent cam).
        lo, hi = sorted(rng.uniform(-1.5, 1.5) for _ in range(2))
        p.update(phi_min=lo, phi_max=hi, cam_slope=rng.uniform(-0.5, 0.5),
                 cam_curvature=rng.uniform(-0.5, 0.5))
    p["phi_rest"] = (-math.pi if rng.random() < 0.5
                     else rng.uniform(p["phi_min"] - 0.2, p["phi_max"]))
    return p


def test_trainer_equals_its_python_twin_for_random_parameter_sets(twins):
    pair = twins["TrainerDevice"]
    box = _box(pair[0])
    rng = random.Random(2016)
    spread, accepted, refused = _Spread(), 0, 0
    for _ in range(400):
        if accepted >= SETS:
            break
        p = _trainer_parameters(rng, box)
        phi_min, phi_max = p["phi_min"], p["phi_max"]
        start = {"phi": min(max(0.0, phi_min), phi_max) if phi_min < phi_max else 0.0}
        if _start_both(pair, p, start) is not None:
            refused += 1
            continue
        accepted += 1
        scale = rng.choice([1e-3, 1.0, 30.0])
        for _ in range(60):
            x = {"phi": rng.uniform(phi_min, phi_max),
                 "omega": max(-100.0, min(100.0, rng.gauss(0.0, scale))),
                 "alpha": rng.gauss(0.0, 50.0 * scale)}
            for s in pair:
                s.set(x)
            py, nat = (s.get(TRAINER_OUT + ["valid"]) for s in pair)
            assert py["valid"] is nat["valid"] is True
            spread.add({k: py[k] for k in TRAINER_OUT}, {k: nat[k] for k in TRAINER_OUT})
            for s in pair:
                s.step(0.01)
    worst = spread.worst()
    print(f"\ntrainer: {accepted} sets, {refused} refused alike; worst |C - Python| / "
          f"range: {max(worst.values()):.3g} ({worst})")
    assert accepted >= SETS and refused > 0
    assert max(worst.values()) <= BOUND


def _controller_inputs(rng, p, t, level, fade=math.inf):
    """A trunk near the reference (amplitude, offset and velocity off by
    random amounts; from ``fade`` [s] on at half the amplitude) under a load
    moment of about ``level``."""
    w = p["Omega"] * t
    scale = 0.5 if t >= fade else 1.0
    phi = p["A0"] + rng.uniform(0.9, 1.05) * scale * p["A1"] * math.sin(w) \
        + rng.gauss(0.0, 0.01)
    omega = p["A1"] * p["Omega"] * math.cos(w) * rng.uniform(0.8, 1.2) + rng.gauss(0.0, 0.05)
    return {"phi": max(-math.pi, min(math.pi, phi)), "omega": max(-100.0, min(100.0, omega)),
            "M_resist": max(-1e5, min(1e5, level * rng.uniform(0.97, 1.03)))}


def test_controller_equals_its_python_twin_for_random_parameter_sets(twins):
    pair = twins["ActivationController"]
    box = _box(pair[0])
    rng = random.Random(1606)
    spread = _Spread()
    ended = {1: 0, 2: 0}
    accepted = refused = 0
    for k in range(200):
        if accepted >= SETS + 4:
            break
        p = {n: _draw(rng, *spec) for n, spec in box.items()}
        p["stop"] = 1 + k % 2
        if k % 3:
            # Near the paper's settings, where sets end within the run.
            p.update(Omega=rng.uniform(0.5, 4.0), A1=rng.uniform(0.05, 0.6),
                     T_fat=rng.uniform(3.0, 60.0), fit_min=rng.uniform(0.1, 0.9),
                     rom_tolerance=rng.uniform(0.02, 0.3))
        gain = p["M_max"] * p["fl_bar"] * p["fv_bar"]
        level = rng.uniform(0.3, 1.05) * gain
        period = 2 * math.pi / p["Omega"]
        h = min(0.02, period / 4 * rng.uniform(0.3, 1.0))
        n = min(1500, int(rng.uniform(2.0, 6.0) * period / h) + 1)
        t_start = rng.choice([0.0, 12.5])
        fade = rng.uniform(1.0, 3.0) * period if p["stop"] == 2 else math.inf
        if _start_both(pair, p, _controller_inputs(rng, p, 0.0, level), t_start) is not None:
            refused += 1            # e.g. M_max fl_bar fv_bar underflows to 0
            continue
        accepted += 1
        events = []
        for i in range(n + 1):
            py, nat = (s.get(CONTROLLER_REAL + CONTROLLER_EVENTS) for s in pair)
            events.append(([py[e] for e in CONTROLLER_EVENTS],
                           [nat[e] for e in CONTROLLER_EVENTS]))
            assert events[-1][0] == events[-1][1], (k, i, p, events[-1])
            spread.add({k_: py[k_] for k_ in CONTROLLER_REAL},
                       {k_: nat[k_] for k_ in CONTROLLER_REAL})
            if i == n:
                break
            for s in pair:
                s.step(h)
            x = _controller_inputs(rng, p, (i + 1) * h, level, fade)
            for s in pair:
                s.set(x)
        if py["set_over"]:
            ended[p["stop"]] += 1
    worst = spread.worst()
    print(f"\ncontroller: {accepted} sets ({refused} refused alike), ended by saturation "
          f"{ended[1]}, by rom {ended[2]}; worst |C - Python| / range: "
          f"{max(worst.values()):.3g} ({worst})")
    assert accepted >= SETS + 4 and ended[1] >= 3 and ended[2] >= 3
    assert max(worst.values()) <= BOUND


# --- rejected values -------------------------------------------------------------------

BAD_VALUES = {
    "TrainerDevice": [
        ("m_stack", -1.0), ("m_stack", 500.5), ("r0", 0.0), ("g", 0.0), ("v_eps", 0.0),
        ("c_visc", -0.5), ("F_coulomb", float("nan")), ("Theta_lever", -1e-3),
        ("phi_rest", 4.0), ("phi", float("inf")), ("omega", 101.0), ("alpha", -2e6),
        ("g", -0.0), ("r0", 2.000000001)],
    "ActivationController": [
        ("stop", 3), ("stop", 0), ("Omega", 0.0), ("fit_min", 1.0), ("M_max", -5.0),
        ("Theta", 0.001), ("omega_n", -1.0), ("rom_tolerance", 3.5),
        ("T_fat", float("nan")), ("M_resist", float("inf")), ("phi", -4.0),
        ("omega", 1e3), ("T_rec", 1e-3), ("fit_min", 0.0)],
}
INCONSISTENT = {
    "TrainerDevice": [dict(cam_slope=-2.0), dict(cam_curvature=-3.0),
                      dict(cam_slope=4.0, cam_curvature=4.0, phi_min=-0.9),
                      dict(phi_min=0.5, phi_max=0.5), dict(phi_rest=0.7), dict(phi=0.75)],
    # The nominal gain M_max fl_bar fv_bar underflows to 0: the Python twin
    # divides by it (ZeroDivisionError), the C model fails alike.
    "ActivationController": [dict(fl_bar=5e-324, fv_bar=5e-324),
                             dict(fl_bar=5e-324, fv_bar=5e-324, omega_n=0.0)],
}
PROBE = {"TrainerDevice": ["M_load", "r_arm", "valid"],
         "ActivationController": ["a", "a_ff", "reps", "stop_cause", "valid"]}


def _outcome(session, call):
    try:
        call()
        return None
    except FmuError as e:
        return (e.status, str(e), isinstance(e, FmuValueError))


@pytest.mark.parametrize("name", ["TrainerDevice", "ActivationController"])
def test_rejected_values_give_the_python_twins_fmi2error(twins, name):
    """In initialization mode and during the run: the same status and
    message, NaN/-1 outputs after it, and the setters refused until reset."""
    pair = twins[name]
    for var, value in BAD_VALUES[name]:
        for running in (False, True):
            if running and pair[0].variables[var].causality != "input":
                continue
            got = []
            for s in pair:
                if running:
                    s.start({})
                    s.step(0.1)
                else:
                    s.enter_initialization({})
                first = _outcome(s, lambda: s.set({var: value}))
                probe = s.get(PROBE[name])
                again = _outcome(s, lambda: s.set({var: 0.1 if var != "stop" else 1}))
                step = _outcome(s, lambda: s.step(0.1)) if running else None
                got.append((first, repr(probe), again, step))
            assert got[0] == got[1], (var, value, running)
            assert got[0][0][0] == fmi2Error and var in got[0][0][1]
            assert got[0][2] is not None and "error state" in got[0][2][1]
    for values in INCONSISTENT[name]:
        got = [(_outcome(s, lambda: s.start(values)), repr(s.get(PROBE[name]))) for s in pair]
        assert got[0] == got[1] and got[0][0][0] == fmi2Error, values


def test_trainer_refuses_phi_outside_the_device_range_while_running_like_the_twin(twins):
    """phi in [-pi, pi] but outside [phi_min, phi_max]: accepted while
    initializing (initialization reports it), refused once running."""
    got = []
    for s in twins["TrainerDevice"]:
        s.enter_initialization({"phi_min": -0.2, "phi_max": 0.4})
        early = _outcome(s, lambda: s.set({"phi": 0.75}))
        s.set({"phi": 0.1})
        s.exit_initialization()
        s.step(0.1)
        late = _outcome(s, lambda: s.set({"phi": 0.75}))
        got.append((early, late, repr(s.get(PROBE["TrainerDevice"]))))
    assert got[0] == got[1] and got[0][0] is None
    assert got[0][1][0] == fmi2Error and "phi = 0.75 rad is outside" in got[0][1][1]


@pytest.mark.parametrize("name", ["TrainerDevice", "ActivationController"])
def test_outputs_in_initialization_mode_equal_the_python_twins(twins, name):
    pair = twins[name]
    names = PROBE[name][:-1]
    sets = ({"TrainerDevice": [{"m_stack": 20.0}, {"phi": 0.3, "omega": 2.0},
                               {"phi_max": 0.1}, {"phi_max": 0.9}],
             "ActivationController": [{"M_resist": 30.0}, {"phi": 0.2, "omega": -1.0},
                                      {"omega_n": 0.0}, {"M_resist": 300.0}]})[name]
    for s in pair:
        s.enter_initialization({})
    for values in sets:
        for s in pair:
            s.set(values)
        assert pair[0].get(names) == pair[1].get(names), values
    for s in pair:
        s.exit_initialization()
    assert pair[0].get(names) == pair[1].get(names)


def test_controller_freezes_its_pd_term_at_initialization_like_the_twin(twins):
    pair = twins["ActivationController"]
    params = {"omega_n": 4.0, "zeta": 0.7, "Theta": 6.5, "M_max": 150.0}
    rows = []
    for s in pair:
        s.start(params, inputs={"M_resist": 30.0})
        row = [s.get(["a", "a_ff"])]
        s.set({"phi": -0.2, "omega": -0.3})
        row.append(s.get(["a", "a_ff"]))
        s.set({"M_resist": 40.0})
        row.append(s.get(["a", "a_ff"]))
        s.step(0.1)
        row.append(s.get(["a", "a_ff", "fit_est"]))
        rows.append(row)
    assert rows[0] == rows[1]
    assert rows[1][0] == rows[1][1] and rows[1][2]["a"] > rows[1][0]["a"]


def test_controller_rom_step_limit_like_the_twin(twins):
    pair = twins["ActivationController"]
    got = []
    for s in pair:
        s.start({"stop": 2}, {"phi": 0.3, "M_resist": 20.0})
        s.step(1.0)
        got.append((_outcome(s, lambda: s.step(8.0)), s.get(["valid"])))
    assert got[0] == got[1] and "quarter period" in got[0][0][1]


# --- FMU states ------------------------------------------------------------------------

def _decode(data):
    """A native serialized state as a dict (the documented layout)."""
    assert data.startswith(MAGIC)
    version, length = struct.unpack(">HQ", data[len(MAGIC):len(MAGIC) + 10])
    assert version == 2 and length == len(data) - HEAD
    p = HEAD

    def text():
        nonlocal p
        (n,) = struct.unpack("<I", data[p:p + 4])
        p += 4 + n
        return data[p - n:p]

    out = {"name": text(), "guid": text()}
    out["flags"] = list(data[p:p + 3])
    p += 3
    out["why"] = text()
    out["clock"] = list(struct.unpack("<5d", data[p:p + 40]))
    p += 40
    for part in ("v", "s"):
        (n,) = struct.unpack("<I", data[p:p + 4])
        out[part] = list(struct.unpack(f"<{n}d", data[p + 4:p + 4 + 8 * n]))
        p += 4 + 8 * n
    assert p == len(data)
    return out


def _fnv1a(payload):
    h = 14695981039346656037
    for b in payload:
        h = ((h ^ b) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def _encode(state):
    def text(b):
        return struct.pack("<I", len(b)) + b
    payload = (text(state["name"]) + text(state["guid"]) + bytes(state["flags"])
               + text(state["why"]) + struct.pack("<5d", *state["clock"])
               + struct.pack(f"<I{len(state['v'])}d", len(state["v"]), *state["v"])
               + struct.pack(f"<I{len(state['s'])}d", len(state["s"]), *state["s"]))
    return (MAGIC + struct.pack(">HQ", 2, len(payload))
            + struct.pack(">Q", _fnv1a(payload)) + payload)


def _refused(session, data, match, names, step=0.1):
    """Deserializing ``data`` fails with fmi2Error and ``match``; the run goes
    on unchanged."""
    assert_refused(session, data, match, names, step, status=fmi2Error)


def _index(session, name):
    return session.variables[name].valueReference


def test_native_controller_state_round_trip_and_garbage(twins):
    py, nat = twins["ActivationController"]
    names = ["a", "a_ff", "a_ff_peak", "fit_est", "reps", "set_over", "t_over"]
    runs = []
    for s in (py, nat):
        s.start({"stop": 2}, {"M_resist": 20.0})
        for _ in range(10):
            s.step(0.1)
        state = s.get_state()
        data = s.serialize_state(state)
        s.step(1.0)
        expect = s.get(names)
        s.set_state(state)
        s.time = 1.0
        s.step(1.0)
        assert s.get(names) == expect
        s.set_state(s.deserialize_state(data))
        s.time = 1.0
        s.step(1.0)
        assert s.get(names) == expect
        s.free_state(state)
        runs.append(expect)
        if s is nat:
            s.set_state(s.deserialize_state(data))
            s.time = 1.0
            raw = data
    assert runs[0] == runs[1]
    d = _decode(raw)
    slots = ["fit", "over", "cause", "t_over", "rom0", "rom1", "rom2", "peak", "feedback"]

    def edit(part, key, value):
        e = _decode(raw)
        i = slots.index(key) if part == "s" else _index(nat, key)
        e[part][i] = value
        return _encode(e)

    def late(e):
        tl = 1e18
        e["clock"][3] = tl
        e["clock"][1] = e["clock"][2] + tl
        e["s"][slots.index("rom0")] = float(int(tl * 1.5707963267948966 / (2 * math.pi)))
        return _encode(e)

    # A state moves only between FMUs of the same kind: each format is
    # refused by the other twin with a message, the run unchanged.
    py.start({"stop": 2}, {"M_resist": 20.0})
    py.step(0.1)
    python_state = py.get_state()
    python_raw = py.serialize_state(python_state)
    py.free_state(python_state)
    _refused(py, raw, "serialized state format 2 is not supported; allowed: 1", names)
    _refused(nat, python_raw, "serialized state format 1 is not supported; allowed: 2", names)
    other = dict(d, name=b"TrainerDevice")
    for bad, match in [
            (bytes(64), "no header"), (raw[:len(raw) // 2], "cut or padded"),
            (raw[:-1] + bytes([raw[-1] ^ 1]), "damaged"),
            (_encode(other), "saved by 'TrainerDevice'"),
            (edit("s", "fit", 7.0), "fit_est = 7.0 is out of range"),
            (edit("s", "cause", 9.0), "stop_cause = 9 with set_over = False"),
            (edit("s", "over", 0.5), "over = 0.5 is not of its kind"),
            (edit("s", "rom0", 100.0), "rom window = 100 is out of range"),
            (edit("s", "rom2", 5.0), r"rom = \[1, False, 5\] is not"),
            (edit("s", "peak", 1e300), r"a_ff_peak = 1e\+300 is out of range"),
            (edit("s", "peak", -math.inf), r"a_ff_peak = -inf is out of range"),
            (edit("s", "feedback", math.nan), "feedback = nan is not of its kind"),
            (edit("v", "fit_min", 7.0), r"fit_min = 7.0 is out of range; allowed: \(0, 1\)"),
            (edit("v", "stop", 3.0), "stop = 3 is unknown"),
            (late(_decode(raw)), r"tl = 1e\+18 s is out of range")]:
        _refused(nat, bad, match, names)


def _py_decode(data):
    """A Python twin's serialized state (format 1: JSON behind a SHA-256)."""
    head = len(MAGIC) + 10 + 32
    return json.loads(data[head:])


def _py_encode(outer):
    payload = json.dumps(outer).encode()
    return (MAGIC + struct.pack(">HQ", 1, len(payload)) + hashlib.sha256(payload).digest()
            + payload)


#: The controller's state slots: the native index and the Python key / kind.
CONTROLLER_SLOTS = {"fit": (0, "fit", float), "over": (1, "over", bool),
                    "cause": (2, "cause", int), "t_over": (3, "t_over", float),
                    "rom0": (4, ("rom", 0), int), "rom1": (5, ("rom", 1), bool),
                    "rom2": (6, ("rom", 2), int), "peak": (7, "peak", float),
                    "feedback": (8, "feedback", float)}


@pytest.mark.parametrize("edits", [
    [], [("s", "fit", 7.0)], [("s", "fit", 0.5799)], [("s", "fit", 0.58)],
    [("s", "cause", 9)], [("s", "cause", 1)], [("s", "over", True), ("s", "cause", 2)],
    [("s", "over", True), ("s", "cause", 2), ("s", "t_over", 0.5)],
    [("s", "t_over", -1.0)], [("s", "over", True), ("s", "cause", 1), ("s", "t_over", 5.0)],
    [("s", "rom0", 100)], [("s", "rom0", 0)], [("s", "rom0", 3)], [("s", "rom1", True)],
    [("s", "rom2", 5)], [("s", "rom2", 1), ("s", "rom0", 2)], [("s", "peak", 1e300)],
    [("s", "peak", -1e300)], [("s", "peak", 0.5)], [("s", "feedback", 1e10)],
    [("v", "fit_min", 7.0)], [("v", "Omega", 1e6)], [("v", "stop", 3)], [("v", "stop", 1)],
    [("v", "M_resist", 1e6)], [("v", "phi", 4.0)], [("v", "T_rec", 0.0)],
    [("v", "T_fat", 0.001)], [("v", "a", 0.75)], [("v", "T_rec_eff", 3.0)],
    [("clock", "tl", 1e8)], [("clock", "tl", 0.5)], [("clock", "n", 0)],
    [("clock", "n", 3)], [("clock", "t_start", 2.0)]],
    ids=lambda e: ",".join(f"{k}={v}" for _, k, v in e) or "unchanged")
def test_controller_states_are_checked_like_the_python_twins(twins, edits):
    """The same edit of a saved state (1 s into a stop = rom set) is accepted
    or refused by both twins alike, with the same message; an accepted
    state steps on to the same outputs."""
    got = _edited_state_outcomes(
        twins["ActivationController"], ({"stop": 2}, {"M_resist": 20.0}), edits,
        ["a", "a_ff", "a_ff_peak", "fit_est", "reps", "set_over", "stop_cause", "t_over"])
    assert got[0] == got[1]


@pytest.mark.parametrize("edits", [
    [], [("v", "m_stack", -5.0)], [("v", "phi", 0.9)], [("v", "cam_slope", -2.0)],
    [("v", "phi_rest", 0.8)], [("v", "stack_inertia", True)], [("v", "M_load", 1e9)],
    [("v", "g", 0.0)], [("clock", "tl", 1e8)], [("clock", "tl", 0.05)],
    [("clock", "n", 0)], [("clock", "n", 5.5)], [("clock", "t_start", 2.0)]],
    ids=lambda e: ",".join(f"{k}={v}" for _, k, v in e) or "unchanged")
def test_trainer_states_are_checked_like_the_python_twins(twins, edits):
    got = _edited_state_outcomes(
        twins["TrainerDevice"], ({"m_stack": 30.0, "cam_slope": 0.2}, {"phi": 0.1}), edits,
        TRAINER_OUT)
    assert got[0] == got[1]


def _edited_state_outcomes(pair, start, edits, names):
    """Both twins started with ``start`` (parameters, inputs) and stepped to
    1 s, their states saved, edited alike by ``edits`` ((part, key, value):
    part "s" a state slot, "v" a variable, "clock" t_start/tl/n) and
    deserialized: per twin the message of the refusal, or the outputs
    after the restore and one more step."""
    py, nat = pair
    raw = {}
    for s in (py, nat):
        s.start(*start)
        for _ in range(10):
            s.step(0.1)
        state = s.get_state()
        raw[s] = s.serialize_state(state)
        s.free_state(state)
    outer = _py_decode(raw[py])
    model = outer["state"]["model"]
    native = _decode(raw[nat])
    clock = {"t": 1, "t_start": 2, "tl": 3, "n": 4}
    for part, key, value in edits:
        if part == "s":
            index, where, kind = CONTROLLER_SLOTS[key]
            if isinstance(where, tuple):
                model["s"][where[0]][where[1]] = kind(value)
            else:
                model["s"][where] = kind(value)
            native["s"][index] = float(value)
        elif part == "v":
            var = py.variables[key]
            model["v"][key] = {"Real": float, "Integer": int, "Boolean": bool}[var.type](value)
            native["v"][var.valueReference] = float(value)
        else:
            model["s"][key] = value
            native["clock"][clock[key]] = float(value)
            if key == "t_start":
                outer["state"]["t_start"] = value
                native["clock"][0] = float(value)
            if key in ("tl", "t_start"):
                model["s"]["t"] = model["s"]["t_start"] + model["s"]["tl"]
                native["clock"][1] = native["clock"][2] + native["clock"][3]
    got = []
    for s, data in ((py, _py_encode(outer)), (nat, _encode(native))):
        try:
            state = s.deserialize_state(data)
        except FmuError as e:
            assert e.status == fmi2Error and s.get(["valid"])["valid"] is True
            got.append(str(e))
            continue
        s.set_state(state)
        s.free_state(state)
        s.time = model["s"]["t"]
        row = s.get(names)
        s.step(0.1)
        got.append((row, s.get(names)))
    return got


def test_native_trainer_state_round_trip_and_garbage(twins):
    _, nat = twins["TrainerDevice"]
    nat.start({"m_stack": 30.0, "cam_slope": 0.2}, {"phi": 0.1, "omega": 0.5})
    nat.step(0.1)
    state = nat.get_state()
    raw = nat.serialize_state(state)
    nat.free_state(state)
    nat.set_state(nat.deserialize_state(raw))
    nat.time = 0.1
    want = nat.get(TRAINER_OUT)

    def edit(key, value, part="v"):
        e = _decode(raw)
        e[part][_index(nat, key)] = value
        return _encode(e)

    clock = _decode(raw)
    clock["clock"][3] = -1.0
    for bad, match in [(raw[:100], "no header|cut or padded"),
                       (edit("m_stack", -5.0), "m_stack = -5.0 kg is out of range"),
                       (edit("phi", 0.9), "phi = 0.9 rad is outside the device's range"),
                       (edit("cam_slope", -2.0), "the cam's load arm"),
                       (_encode(clock), r"tl = -1.0 s is not allowed")]:
        _refused(nat, bad, match, TRAINER_OUT)
    assert nat.get(TRAINER_OUT) == want


# --- closed loop -----------------------------------------------------------------------

def _loop(lumbar, trainer, controller, m=39.5):
    with System({"trunk": lumbar, "trainer": trainer, "controller": controller},
                list(CONNECTIONS), {"trunk": {"mode": 1}, "trainer": {"m_stack": m}}) as system:
        return system.run(40.0, 0.01, [("trunk", "phi"), ("controller", "a"),
                                       ("controller", "reps"), ("controller", "set_over"),
                                       ("controller", "t_over")],
                          stop_when=lambda row: row[("controller", "set_over")])


def test_closed_loop_native_trio_counts_the_same_repetitions(
        fmu_path, trainer_path, controller_path, native_fmu_path, native_trainer_path,
        native_controller_path):
    """LumbarExtensor (mode 1) + TrainerDevice + ActivationController coupled
    by the project's master: the native trio and the Python trio end the set
    on the same communication point with the same repetitions; with only the
    trainer and controller native, the trajectories agree too."""
    python = _loop(fmu_path, trainer_path, controller_path)
    mixed = _loop(fmu_path, native_trainer_path, native_controller_path)
    native = _loop(native_fmu_path, native_trainer_path, native_controller_path)
    assert python.stopped_early and mixed.stopped_early and native.stopped_early
    for res in (mixed, native):
        assert len(res.time) == len(python.time)
        assert res["controller", "reps"][-1] == python["controller", "reps"][-1] > 0
        assert res["controller", "t_over"][-1] == pytest.approx(
            python["controller", "t_over"][-1], abs=1e-9)
    span = max(python["trunk", "phi"]) - min(python["trunk", "phi"])
    assert max(abs(x - y) for x, y in zip(mixed["trunk", "phi"], python["trunk", "phi"])) \
        <= BOUND * span
    print(f"\nclosed loop: {python['controller', 'reps'][-1]} repetitions, set over at "
          f"{python['controller', 't_over'][-1]:.6f} s (Python), "
          f"{native['controller', 't_over'][-1]:.6f} s (native)")


# --- threads ---------------------------------------------------------------------------

def test_threads_with_their_own_instances_match_serial_runs(native_trainer_path,
                                                                native_controller_path):
    """Two controllers and a trainer, each thread its own instance (fmpy
    releases the GIL in the FMU's calls, so they run at once): the outputs
    are bit-identical to the same runs one after the other."""
    import threading

    def run(path, inputs, names, out):
        s = FmuSession(path, instance_name=f"thread-{threading.get_ident()}")
        try:
            s.start({}, inputs(0.0))
            rows = []
            for i in range(1, 1501):
                s.step(0.01)
                s.set(inputs(0.01 * i))
                rows.append(tuple(s.get(names).values()))
            out.append(rows)
        finally:
            s.close()

    jobs = [(native_controller_path,
             lambda t: {"phi": 0.3 * math.sin(1.5 * t), "omega": 0.45 * math.cos(1.5 * t),
                        "M_resist": 58.0}, CONTROLLER_REAL + CONTROLLER_EVENTS),
            (native_controller_path,
             lambda t: {"phi": 0.2 * math.sin(1.5 * t), "omega": 0.3 * math.cos(1.5 * t),
                        "M_resist": 40.0}, CONTROLLER_REAL + CONTROLLER_EVENTS),
            (native_trainer_path,
             lambda t: {"phi": 0.6 * math.sin(t), "omega": 0.6 * math.cos(t),
                        "alpha": -0.6 * math.sin(t)}, TRAINER_OUT)]
    serial = []
    for job in jobs:
        out = []
        run(*job, out)
        serial.append(out[0])
    results = [[] for _ in jobs]
    threads = [threading.Thread(target=run, args=(*job, results[i]))
               for i, job in enumerate(jobs)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert [r[0] for r in results] == serial
