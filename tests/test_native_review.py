"""Checks of the native (C) FMUs that the equality tests' bound lets pass.

* Bit for bit on linux64: the C does the Python twin's double operations in
  the same order and calls the same libm, so the outputs are equal, not just
  within 1e-9 of their range; an order-of-operation difference (one ulp
  somewhere) shows here and nowhere else. In particular Python's ``x ** 2``
  is libm's ``pow(x, 2.0)``, which differs from ``x * x`` by an ulp for
  about one x in a thousand.
* Messages under a host's LC_NUMERIC: a host (Simulink, Dymola, any GUI that
  calls setlocale(LC_ALL, "")) may run with a decimal comma; the FMU's
  messages are the Python twin's, which never depend on the locale.
"""

import json
import math
import os
import random
import subprocess
import sys

import pytest

from nrm.fmi.session import FmuError, FmuSession
from fmu_src.common import nrm_limits
from test_native_fmu import random_set, trajectory
from test_native_trainer_controller import (
    CONTROLLER_EVENTS, CONTROLLER_REAL, TRAINER_OUT, _box, _controller_inputs, _draw,
    _start_both, _trainer_parameters)


@pytest.fixture(scope="module")
def twins(fmu_path, native_fmu_path):
    pair = (FmuSession(fmu_path, instance_name="python-review"),
            FmuSession(native_fmu_path, instance_name="native-review"))
    yield pair
    for s in pair:
        s.close()


def _same(x, y):
    if isinstance(x, float) and math.isnan(x):
        return isinstance(y, float) and math.isnan(y)
    return x == y and (not isinstance(x, float) or math.copysign(1.0, x) ==
                       math.copysign(1.0, y))


def _first_difference(a, b):
    """``None`` if the two runs are equal bit for bit, else where they differ."""
    if isinstance(a, tuple) or isinstance(b, tuple):
        return None if a == b else (a, b)
    if len(a) != len(b):
        return ("length", len(a), len(b))
    for i, (ra, rb) in enumerate(zip(a, b)):
        if isinstance(ra, tuple) or isinstance(rb, tuple):
            if ra != rb:
                return (i, ra, rb)
            continue
        for name in ra:
            if not _same(ra[name], rb[name]):
                return (i, name, ra[name], rb[name])
    return None


# --- squares as Python takes them ------------------------------------------------

def _square_differs(x):
    return x ** 2 != x * x


def test_x_squared_is_pow_and_differs_from_x_times_x_somewhere():
    """The premise: Python's float ``x ** 2`` is not always ``x * x``."""
    rng = random.Random(5)
    assert any(_square_differs(rng.uniform(0.3, 1.5)) for _ in range(100000))


def test_theta_total_from_h_S_squared_equals_the_python_twins(twins):
    """Theta_total = 0.26 m_P h_S ** 2 (Theta = 0): equal to the last bit
    for an h_S where h_S ** 2 and h_S * h_S differ in the result."""
    rng = random.Random(16)
    e = nrm_limits.limit("h_S")
    m_P = 60.0
    found = []
    while len(found) < 3:
        h = rng.uniform(e.lo, e.hi)
        if 0.26 * m_P * h ** 2 != 0.26 * m_P * (h * h):
            found.append(h)
    for h in found:
        got = []
        for s in twins:
            s.enter_initialization({"mode": 3, "Theta": 0.0, "m_P": m_P, "h_S": h})
            got.append(s.get(["Theta_total"])["Theta_total"])
        assert got[0] == 0.26 * m_P * h ** 2
        assert got[1] == got[0], (h, got)


def test_mode_3_with_an_Omega_whose_square_is_not_Omega_times_Omega(twins):
    """Mode 3's c1 = -A1 Omega ** 2 Theta_total / (M_max fl_bar fv_bar) and
    the sensor's b = -Theta_total A1 Omega ** 2: the run equals the Python
    twin's bit for bit for an Omega where Omega ** 2 != Omega * Omega."""
    rng = random.Random(17)
    omegas = []
    while len(omegas) < 3:
        w = rng.uniform(0.5, 4.0)
        if _square_differs(w):
            omegas.append(w)
    for w in omegas:
        p = {"mode": 3, "Omega": w, "Theta": 2.0}
        runs = []
        for s in twins:
            s.start(p, {"m": 20.0})
            rows = [s.get(["a_req", "f_fat", "M_meas", "a_peak"])]
            for _ in range(8):
                s.step(0.35)
                rows.append(s.get(["a_req", "f_fat", "M_meas", "a_peak"]))
            runs.append(rows)
        assert _first_difference(*runs) is None, (w, _first_difference(*runs))


@pytest.mark.parametrize("mode", [1, 2, 3])
def test_outputs_equal_the_python_twins_bit_for_bit_on_linux(twins, mode):
    """The random parameter sets of test_native_fmu.py (other seeds), every
    output at every communication point equal to the last bit."""
    rng = random.Random(7100 + mode)
    accepted = 0
    for trial in range(60):
        p, inputs = random_set(rng, mode)
        start = rng.choice([0.0, rng.uniform(0.0, 1e4)])
        a = trajectory(twins[0], p, inputs, start)
        b = trajectory(twins[1], p, inputs, start)
        assert _first_difference(a, b) is None, (mode, trial, p, inputs,
                                                 _first_difference(a, b))
        accepted += not isinstance(a, tuple)
        if accepted >= 12:
            break
    assert accepted >= 12


@pytest.fixture(scope="module")
def device_twins(trainer_path, controller_path, native_trainer_path, native_controller_path):
    pairs = {}
    for name, py, nat in (("TrainerDevice", trainer_path, native_trainer_path),
                          ("ActivationController", controller_path, native_controller_path)):
        pairs[name] = (FmuSession(py, instance_name=f"py-review-{name}"),
                       FmuSession(nat, instance_name=f"c-review-{name}"))
    yield pairs
    for pair in pairs.values():
        for s in pair:
            s.close()


def test_trainer_equals_its_python_twin_bit_for_bit_on_linux(device_twins):
    pair = device_twins["TrainerDevice"]
    box = _box(pair[0])
    rng = random.Random(7200)
    accepted = 0
    for _ in range(200):
        if accepted >= 15:
            break
        p = _trainer_parameters(rng, box)
        lo, hi = p["phi_min"], p["phi_max"]
        if _start_both(pair, p, {"phi": min(max(0.0, lo), hi) if lo < hi else 0.0}):
            continue
        accepted += 1
        scale = rng.choice([1e-3, 1.0, 30.0])
        for _ in range(20):
            x = {"phi": rng.uniform(lo, hi),
                 "omega": max(-100.0, min(100.0, rng.gauss(0.0, scale))),
                 "alpha": rng.gauss(0.0, 50.0 * scale)}
            for s in pair:
                s.set(x)
            py, nat = (s.get(TRAINER_OUT + ["valid"]) for s in pair)
            assert _first_difference([py], [nat]) is None, (p, x, py, nat)
            for s in pair:
                s.step(0.01)
    assert accepted >= 15


def test_controller_equals_its_python_twin_bit_for_bit_on_linux(device_twins):
    pair = device_twins["ActivationController"]
    box = _box(pair[0])
    rng = random.Random(7300)
    accepted = 0
    for k in range(100):
        if accepted >= 10:
            break
        p = {n: _draw(rng, *spec) for n, spec in box.items()}
        p["stop"] = 1 + k % 2
        p.update(Omega=rng.uniform(0.5, 4.0), A1=rng.uniform(0.05, 0.6),
                 T_fat=rng.uniform(3.0, 60.0), fit_min=rng.uniform(0.1, 0.9),
                 rom_tolerance=rng.uniform(0.02, 0.3))
        level = rng.uniform(0.3, 1.05) * p["M_max"] * p["fl_bar"] * p["fv_bar"]
        period = 2 * math.pi / p["Omega"]
        h = min(0.02, period / 4 * rng.uniform(0.3, 1.0))
        n = min(600, int(3.0 * period / h) + 1)
        if _start_both(pair, p, _controller_inputs(rng, p, 0.0, level)) is not None:
            continue
        accepted += 1
        for i in range(n + 1):
            py, nat = (s.get(CONTROLLER_REAL + CONTROLLER_EVENTS) for s in pair)
            assert _first_difference([py], [nat]) is None, (k, i, p, py, nat)
            if i == n:
                break
            for s in pair:
                s.step(h)
            x = _controller_inputs(rng, p, (i + 1) * h, level)
            for s in pair:
                s.set(x)
    assert accepted >= 10


# --- numbers in messages as Python's repr ----------------------------------------

@pytest.mark.parametrize("x", [2.0 ** -24, 2.0 ** -44, 2.0 ** 89, -2.0 ** 122, 0.1, 1e-06])
def test_rejected_values_are_printed_as_pythons_repr(twins, x):
    """At a power of two the doubles below lie twice as close as those above:
    the shortest round trip (Python's repr) can then be the digits one unit
    above the nearest ones (2^-24 is 5.960464477539063e-08, not the 17
    digits 5.9604644775390625e-08)."""
    got = []
    for s in twins:
        s.enter_initialization({"mode": 3})
        with pytest.raises(FmuError) as e:
            s.set({"M_max": x})
        got.append(str(e.value))
    assert f"M_max = {x!r} N.m is out of range" in got[0]
    assert got[1] == got[0]


# --- messages under the host's LC_NUMERIC ----------------------------------------

LOCALE = "de_DE.UTF-8"

#: (parameters, values set, call) whose messages print bounds and numbers
#: with %g (fmt_bound, the mode 1 sub-step and the run-limit messages).
CASES = [
    ({"mode": 3}, {"r_L": -1.0}, None),
    ({"mode": 3}, {"T_rec": 0.001}, None),
    ({"mode": 3}, {"phi0": 1.0}, "init"),
    ({"mode": 1, "fv_curve": True, "M_max": 5000.0, "v_m": 0.01, "Theta": 0.01}, {}, "init"),
    ({"mode": 2}, {}, "long step"),
]

SCRIPT = r"""
import json, locale, sys
from nrm.fmi.session import FmuError, FmuSession
if sys.argv[2]:
    locale.setlocale(locale.LC_NUMERIC, sys.argv[2])
s = FmuSession(sys.argv[1], instance_name="locale")
out = []
for parameters, values, call in json.loads(sys.argv[3]):
    try:
        s.enter_initialization(parameters)
        s.set(values)
        if call:
            s.exit_initialization()
        if call == "long step":
            s.step(2e7)
        out.append(None)
    except FmuError as e:
        out.append(str(e))
s.close()
print(json.dumps({"numeric": locale.setlocale(locale.LC_NUMERIC),
                  "decimal_point": locale.localeconv()["decimal_point"], "messages": out}))
"""


def _messages(path, env, locale_name):
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(path), locale_name,
                        json.dumps(CASES)], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_messages_do_not_follow_the_hosts_decimal_comma(fmu_path, native_fmu_path,
                                                         comma_locale):
    from nrm.fmi.native_gen import SOURCE_DIR
    env = dict(os.environ, LOCPATH=str(comma_locale),
               PYTHONPATH=str(SOURCE_DIR.parent))
    want = _messages(fmu_path, env, "")["messages"]
    assert all(want) and any("." in m for m in want)
    got = _messages(native_fmu_path, env, LOCALE)
    assert got["numeric"] == LOCALE          # the host's locale is in force,
    assert got["decimal_point"] == ","       # with its decimal comma
    assert got["messages"] == want
