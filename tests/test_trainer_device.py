"""The TrainerDevice FMU through fmpy, against references written again here.

The references use numpy's Polynomial for the cam (arm, slope, integral)
and the formulas of the FMU's documentation, not the FMU's own code.
"""

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from fmpy.fmi2 import fmi2Error
from numpy.polynomial import Polynomial

from fmu_archive import assert_fmpy_validates, model_description, shipped_imports
from nrm.fmi.session import FmuError, FmuSession, FmuValueError

G = 9.81
R0 = 0.22 * 0.68          # Table 2's r_load for h_S = 0.68 m
A1, OMEGA = 20 * math.pi / 180, math.pi / 2
REAL_OUTPUTS = ["M_load", "F_cable", "x_stack", "v_stack", "r_arm", "Theta_reflected"]
CONTRACT = {
    "parameter": {"m_stack": ("kg", 39.0), "r0": ("m", R0), "cam_slope": ("1/rad", 0.0),
                  "cam_curvature": ("1/rad2", 0.0), "phi_min": ("rad", -0.7),
                  "phi_max": ("rad", 0.7), "g": ("m/s2", 9.81), "F_coulomb": ("N", 0.0),
                  "v_eps": ("m/s", 0.01), "c_visc": ("N.s/m", 0.0),
                  "stack_inertia": (None, False), "Theta_lever": ("kg.m2", 0.0),
                  "phi_rest": ("rad", -math.pi)},
    "input": {"phi": ("rad", 0.0), "omega": ("rad/s", 0.0), "alpha": ("rad/s2", 0.0)},
    "output": {"M_load": "N.m", "F_cable": "N", "x_stack": "m", "v_stack": "m/s",
               "r_arm": "m", "Theta_reflected": "kg.m2", "valid": None},
}
DEPENDENCIES = {"M_load": {"phi", "omega", "alpha"}, "F_cable": {"phi", "omega", "alpha"},
                "x_stack": {"phi"}, "v_stack": {"phi", "omega"}, "r_arm": {"phi"},
                "Theta_reflected": {"phi"}, "valid": set()}
# A device with everything switched on (the documented reference case).
FULL = dict(m_stack=47.0, r0=0.1496, cam_slope=0.3, cam_curvature=-0.2, F_coulomb=15.0,
            v_eps=0.01, c_visc=5.0, stack_inertia=True, Theta_lever=0.05, phi_rest=-0.25)


@pytest.fixture(scope="module")
def trainer(trainer_path):
    s = FmuSession(trainer_path, instance_name="trainer-tests")
    yield s
    s.close()


def reference(p, phi, omega, alpha, g=G, phi_min=-0.7):
    """The documented outputs, computed again with numpy's Polynomial."""
    p = {**dict(m_stack=39.0, r0=R0, cam_slope=0.0, cam_curvature=0.0, F_coulomb=0.0,
                v_eps=0.01, c_visc=0.0, stack_inertia=False, Theta_lever=0.0,
                phi_rest=-math.pi), **p}
    arm = Polynomial([p["r0"], p["r0"] * p["cam_slope"], p["r0"] * p["cam_curvature"]])
    r, dr = arm(phi), arm.deriv()(phi)
    if phi < p["phi_rest"]:
        return dict(M_load=p["Theta_lever"] * alpha, F_cable=0.0, x_stack=0.0, v_stack=0.0,
                    r_arm=r, Theta_reflected=p["Theta_lever"])
    v = r * omega
    F = p["m_stack"] * g + p["F_coulomb"] * np.tanh(v / p["v_eps"]) + p["c_visc"] * v
    if p["stack_inertia"]:
        F += p["m_stack"] * (r * alpha + dr * omega ** 2)
    F = max(F, 0.0)
    X = arm.integ()
    datum = max(p["phi_rest"], phi_min)
    return dict(M_load=r * F + p["Theta_lever"] * alpha, F_cable=F, x_stack=X(phi) - X(datum),
                v_stack=v, r_arm=r, Theta_reflected=p["m_stack"] * r * r + p["Theta_lever"])


# --- model description ----------------------------------------------------------

def test_fmpy_validate_reports_no_problems(trainer_path):
    assert_fmpy_validates(trainer_path)


def test_variables_units_defaults_and_documentation(trainer_path):
    root, names = model_description(trainer_path)
    assert root.find("CoSimulation").get("modelIdentifier") == "TrainerDevice"
    assert "documentation/index.html" in names and "documentation/reference.csv" in names
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    by_name = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    for sv in by_name.values():
        assert sv.get("description"), sv.get("name")
        if sv[0].tag == "Real":
            assert sv[0].get("unit") in units, sv.get("name")
        else:
            assert "[1]" in sv.get("description"), sv.get("name")
    expected = {n for group in CONTRACT.values() for n in group}
    assert set(by_name) == expected
    for causality, group in CONTRACT.items():
        for name, spec in group.items():
            sv = by_name[name]
            assert sv.get("causality") == causality, name
            unit = spec if causality == "output" else spec[0]
            if unit is not None:
                assert sv[0].get("unit") == unit, name
            if causality != "output":
                start = sv[0].get("start")
                if isinstance(spec[1], bool):
                    assert start == str(spec[1]).lower(), name
                else:
                    assert float(start) == spec[1], name


def test_dependencies_exactly_as_declared(trainer_path):
    root, _ = model_description(trainer_path)
    variables = list(root.find("ModelVariables"))
    name_of = {str(i): sv.get("name") for i, sv in enumerate(variables, start=1)}
    structure = root.find("ModelStructure")
    declared = {}
    for unknown in structure.find("Outputs"):
        deps = unknown.get("dependencies")
        assert deps is not None
        declared[name_of[unknown.get("index")]] = {name_of[d] for d in deps.split()}
    assert declared == DEPENDENCIES
    initial = {name_of[u.get("index")] for u in structure.find("InitialUnknowns")}
    assert initial == set(DEPENDENCIES)


# --- errors -------------------------------------------------------------------

@pytest.mark.parametrize("name, value, text", [
    ("m_stack", -1.0, "m_stack = -1.0 kg is out of range; allowed: [0, 500] kg"),
    ("m_stack", 500.5, "m_stack = 500.5 kg is out of range; allowed: [0, 500] kg"),
    ("r0", 0.0, "r0 = 0.0 m is out of range; allowed: [0.01, 2] m"),
    ("g", 0.0, "g = 0.0 m/s2 is out of range; allowed: (0, 100] m/s2"),
    ("v_eps", 0.0, "v_eps = 0.0 m/s is out of range; allowed: [1e-06, 10] m/s"),
    ("c_visc", -0.5, "c_visc = -0.5 N.s/m is out of range; allowed: [0, 10000] N.s/m"),
    ("F_coulomb", float("nan"), "F_coulomb = nan is not a finite number; allowed: [0, 10000] N"),
    ("Theta_lever", -1e-3, "Theta_lever = -0.001 kg.m2 is out of range; allowed: [0, 100] kg.m2"),
    ("phi_rest", 4.0, "phi_rest = 4.0 rad is out of range"),
    ("phi", float("inf"), "phi = inf is not a finite number"),
    ("omega", 101.0, "omega = 101.0 rad/s is out of range; allowed: [-100, 100] rad/s"),
    ("alpha", -2e6, "alpha = -2000000.0 rad/s2 is out of range; allowed: [-1e+06, 1e+06] rad/s2"),
])
def test_bad_value_is_an_fmi2error_naming_it(trainer, name, value, text):
    with pytest.raises(FmuValueError) as err:
        trainer.start({name: value})
    assert err.value.status == fmi2Error
    assert text in str(err.value)
    # Nothing stored: after a reset the defaults run.
    trainer.start({})
    assert trainer.get(["valid"])["valid"] is True


@pytest.mark.parametrize("values, text", [
    (dict(cam_slope=-2.0), "the cam's load arm r(phi)"),             # r(0.7) < 0
    (dict(cam_curvature=-3.0), "falls to"),                           # r(+-0.7) < 0
    (dict(cam_slope=4.0, cam_curvature=4.0, phi_min=-0.9), "must stay positive"),  # vertex -0.5
    (dict(phi_min=0.5, phi_max=0.5), "phi_min = 0.5 rad must be below phi_max"),
    (dict(phi_rest=0.7), "phi_rest = 0.7 rad must be below phi_max"),
    (dict(phi=0.75), "phi = 0.75 rad is outside the device's range of motion; "
                     "allowed: [phi_min, phi_max] = [-0.7, 0.7] rad"),
])
def test_inconsistent_settings_fail_initialization(trainer, values, text):
    with pytest.raises(FmuError) as err:
        trainer.start(values)
    assert err.value.status == fmi2Error and text in str(err.value)


def test_cam_vertex_inside_the_range_is_checked(trainer):
    """r = r0 (1 + 4 phi + 4 phi^2) = r0 (1 + 2 phi)^2 touches 0 at -0.5
    only: both ends are positive, the vertex is not."""
    r = Polynomial([1.0, 4.0, 4.0])
    assert r(-0.9) > 0 and r(0.7) > 0 and r(-0.5) == 0
    with pytest.raises(FmuError, match="falls to 0.0 m"):
        trainer.start(dict(cam_slope=4.0, cam_curvature=4.0, phi_min=-0.9))
    trainer.start(dict(cam_slope=4.0, cam_curvature=4.0, phi_min=-0.45))


def test_rejected_input_poisons_the_run(trainer):
    trainer.start(FULL, {"phi": 0.1, "omega": 0.3})
    trainer.step(0.1)
    assert np.isfinite(trainer.get(["M_load"])["M_load"])
    with pytest.raises(FmuValueError) as err:
        trainer.set({"phi": 0.8})
    assert err.value.status == fmi2Error
    assert "phi = 0.8 rad is outside the device's range of motion" in str(err.value)
    out = trainer.get(REAL_OUTPUTS + ["valid"])
    assert out["valid"] is False
    assert all(math.isnan(out[n]) for n in REAL_OUTPUTS)
    with pytest.raises(FmuError, match="error state since an earlier call was rejected"):
        trainer.step(0.1)
    trainer.start(FULL)
    assert trainer.get(["valid"])["valid"] is True


def test_parameters_fixed_after_initialization(trainer):
    trainer.start({})
    with pytest.raises(FmuValueError, match="parameter m_stack is fixed after initialization"):
        trainer.set({"m_stack": 20.0})


# --- physics --------------------------------------------------------------------

POINTS = [(0.0, 0.0, 0.0), (0.3, 0.5, -1.2), (-0.6, -0.8, 3.0), (0.7, 1e-3, 0.0),
          (-0.7, 2.5, -40.0), (0.123456789, -0.031, 0.77)]


@pytest.mark.parametrize("m", [0.0, 1.25, 39.0, 39.5, 47.0, 123.4, 500.0])
def test_defaults_give_the_papers_load_moment_bit_for_bit(trainer, session, m):
    """Without friction, cam and inertia M_load is r0 m_stack g exactly at
    any (phi, omega, alpha), the same bits as LumbarExtensor's own load
    moment r_load m g."""
    trainer.start({"m_stack": m})
    lumbar = session.final({"mode": 3}, 1.0, ["M_load"], inputs={"m": m})["M_load"]
    for phi, omega, alpha in POINTS:
        trainer.set({"phi": phi, "omega": omega, "alpha": alpha})
        out = trainer.get(["M_load", "F_cable", "r_arm", "Theta_reflected"])
        assert out["M_load"] == R0 * m * G, (phi, omega, alpha)
        assert out["M_load"] == lumbar
        assert out["F_cable"] == m * G and out["r_arm"] == R0
        assert out["Theta_reflected"] == m * R0 * R0


@pytest.mark.parametrize("params", [
    dict(cam_slope=0.3),
    dict(cam_slope=-0.4, cam_curvature=0.9),
    dict(F_coulomb=15.0, v_eps=0.02),
    dict(c_visc=7.5),
    dict(stack_inertia=True),
    dict(stack_inertia=True, cam_slope=0.5, cam_curvature=-0.3),
    dict(Theta_lever=0.3),
    FULL,
], ids=["cam", "quadratic-cam", "coulomb", "viscous", "inertia", "inertia-cam",
        "lever", "everything"])
def test_cam_friction_and_inertia_against_an_independent_computation(trainer, params):
    trainer.start(params)
    for phi, omega, alpha in POINTS:
        trainer.set({"phi": phi, "omega": omega, "alpha": alpha})
        out = trainer.get(REAL_OUTPUTS)
        ref = reference(params, phi, omega, alpha)
        for name in REAL_OUTPUTS:
            assert out[name] == pytest.approx(ref[name], rel=1e-13, abs=1e-14), \
                (name, phi, omega, alpha)


def test_friction_opposes_the_stacks_motion(trainer):
    trainer.start(dict(F_coulomb=20.0, c_visc=4.0))
    F = {}
    for omega in (-1.0, 0.0, 1.0):
        trainer.set({"omega": omega})
        F[omega] = trainer.get(["F_cable"])["F_cable"]
    w = 39.0 * G
    assert F[0.0] == w
    assert F[1.0] > w + 19.99 and F[-1.0] < w - 19.99      # lifting is harder, lowering easier
    assert F[1.0] - w == pytest.approx(w - F[-1.0], rel=1e-14)


def test_slack_cable_below_phi_rest(trainer):
    """Below phi_rest the stack rests on its stop: F_cable = 0, no stack
    moment, speed or height, only the lever's inertia; from phi_rest up the
    cable is taut."""
    params = dict(FULL, phi_rest=-0.3)
    trainer.start(params, {"phi": -0.5, "omega": -0.6, "alpha": 2.0})
    out = trainer.get(REAL_OUTPUTS)
    assert out["F_cable"] == 0.0 and out["x_stack"] == 0.0 and out["v_stack"] == 0.0
    assert out["M_load"] == 0.05 * 2.0 and out["Theta_reflected"] == 0.05
    assert out["r_arm"] == pytest.approx(0.1496 * (1 - 0.3 * 0.5 - 0.2 * 0.25), rel=1e-14)
    below = math.nextafter(-0.3, -1.0)
    trainer.set({"phi": below, "omega": 0.5, "alpha": 0.0})
    assert trainer.get(["F_cable"])["F_cable"] == 0.0
    trainer.set({"phi": -0.3})
    out = trainer.get(REAL_OUTPUTS)
    ref = reference(params, -0.3, 0.5, 0.0)
    assert out["x_stack"] == 0.0 and out["F_cable"] > 47.0 * G
    assert out["M_load"] == pytest.approx(ref["M_load"], rel=1e-13)


def test_cable_cannot_push(trainer):
    """A stack that would have to fall faster than free fall leaves the
    cable slack: F_cable = 0 and only the lever's inertia acts."""
    trainer.start(dict(stack_inertia=True, Theta_lever=0.1), {"alpha": -100.0})
    out = trainer.get(["F_cable", "M_load"])        # r alpha = -14.96 m/s2 < -g
    assert out["F_cable"] == 0.0 and out["M_load"] == 0.1 * -100.0
    trainer.set({"alpha": -60.0})                  # -8.98 m/s2: still taut
    out = trainer.get(["F_cable", "M_load"])
    assert out["F_cable"] == pytest.approx(39.0 * (G - 0.1496 * 60.0), rel=1e-13)


def test_x_stack_is_the_integral_of_v_stack(trainer):
    """Along phi(t) = A1 sin(Omega t) on a quadratic cam: central
    differences of x_stack equal v_stack, and x_stack is 0 at the datum."""
    params = dict(cam_slope=0.4, cam_curvature=-0.5, phi_rest=-0.2)
    trainer.start(params)
    h = 1e-5
    for t in np.linspace(0.1, 3.9, 17):
        x = []
        for tt in (t - h, t + h):
            trainer.set({"phi": A1 * math.sin(OMEGA * tt)})
            x.append(trainer.get(["x_stack"])["x_stack"])
        phi, omega = A1 * math.sin(OMEGA * t), A1 * OMEGA * math.cos(OMEGA * t)
        trainer.set({"phi": phi, "omega": omega})
        out = trainer.get(["v_stack", "x_stack"])
        assert (x[1] - x[0]) / (2 * h) == pytest.approx(out["v_stack"], rel=1e-6, abs=1e-9), t
        if phi >= -0.2:
            assert out["x_stack"] >= 0.0
    trainer.set({"phi": -0.2})
    assert trainer.get(["x_stack"])["x_stack"] == 0.0
    # Without phi_rest the datum is phi_min: the lowest the device goes.
    trainer.start(dict(cam_slope=0.4), {"phi": -0.7})
    assert trainer.get(["x_stack"])["x_stack"] == 0.0
    trainer.set({"phi": 0.7})
    assert trainer.get(["x_stack"])["x_stack"] == pytest.approx(0.1496 * 1.4, rel=1e-14)


def test_outputs_follow_the_inputs_without_a_step_and_after_steps(trainer):
    """Memoryless: an input set is reflected at once, and a step changes nothing."""
    trainer.start(FULL, {"phi": 0.2, "omega": 0.4, "alpha": -0.3}, start_time=3.0)
    first = trainer.get(REAL_OUTPUTS)
    assert first == pytest.approx(reference(FULL, 0.2, 0.4, -0.3), rel=1e-13)
    trainer.step(0.25)
    trainer.step(1.0)
    assert trainer.get(REAL_OUTPUTS) == first
    trainer.set({"omega": -0.4})
    assert trainer.get(["v_stack"])["v_stack"] == -first["v_stack"]


def test_state_round_trip(trainer):
    trainer.start(FULL, {"phi": 0.1})
    state = trainer.get_state()
    before = trainer.get(REAL_OUTPUTS)
    trainer.set({"phi": -0.6, "alpha": 5.0})
    trainer.step(0.5)
    trainer.set_state(state)
    trainer.time = 0.0
    assert trainer.get(REAL_OUTPUTS) == before
    data = trainer.serialize_state(state)
    trainer.free_state(state)
    trainer.set_state(trainer.deserialize_state(data))
    assert trainer.get(REAL_OUTPUTS) == before


# --- the reference result ---------------------------------------------------------

def test_reference_result_with_plain_simulate_fmu(trainer_path, tmp_path):
    """documentation/reference.csv (tools/make_trainer_reference.py, scipy's
    quad for x_stack) reproduced by fmpy.simulate_fmu with the csv's inputs.
    simulate_fmu samples the outputs after fmi2DoStep and before it applies
    the next inputs, so for a memoryless FMU row k (k >= 1) holds the
    outputs of the inputs of row k - 1."""
    script = tmp_path / "partner.py"
    script.write_text(textwrap.dedent(f"""
        import io, zipfile
        import numpy as np
        from fmpy import simulate_fmu
        ref = np.genfromtxt(io.BytesIO(zipfile.ZipFile({str(trainer_path)!r}).read(
            "documentation/reference.csv")), delimiter=",", names=True)
        signals = np.array(list(zip(ref["time"], ref["phi"], ref["omega"], ref["alpha"])),
                           dtype=[("time", float), ("phi", float), ("omega", float),
                                  ("alpha", float)])
        start = {FULL!r}
        outputs = {REAL_OUTPUTS!r}
        res = simulate_fmu({str(trainer_path)!r}, start_values=start, input=signals,
                           stop_time=8.0, output_interval=0.05, output=outputs)
        assert len(res) == len(ref), (len(res), len(ref))
        np.testing.assert_allclose(res["time"], ref["time"], atol=1e-9)
        for name in outputs:
            np.testing.assert_allclose(res[name][0], ref[name][0], rtol=1e-12, atol=1e-13,
                                       err_msg=name)
            np.testing.assert_allclose(res[name][1:], ref[name][:-1], rtol=1e-12,
                                       atol=1e-13, err_msg=name)
        slack = ref["phi"] < -0.25
        assert slack.sum() > 10 and np.all(ref["F_cable"][slack] == 0)
        print("ok")
    """))
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip().endswith("ok")


# --- packaging -------------------------------------------------------------------

@pytest.mark.parametrize("which, own", [
    ("trainer", {"nrm_fmi_common", "nrm_fmi_slave", "nrm_limits", "nrm_trainer_device",
                 "nrm_trainer_model", "nrm_trainer_physics"}),
    ("controller", {"nrm_fmi_common", "nrm_fmi_slave", "nrm_limits", "nrm_activation_controller",
                    "nrm_controller_model", "nrm_lumbar_physics"}),
])
def test_fmu_sources_use_only_the_standard_library(trainer_path, controller_path, which, own):
    """Every import in the FMU's Python is the standard library, pythonfmu
    (shipped inside) or the FMU's own modules, all of which it ships."""
    path = trainer_path if which == "trainer" else controller_path
    imports = shipped_imports(path)
    assert set(imports) == own
    for name, roots in imports.items():
        for root in roots:
            assert root in own | {"pythonfmu"} or root in sys.stdlib_module_names, (name, root)


def test_three_fmus_in_one_process_after_an_extraction_is_gone(fmu_path, trainer_path,
                                                               controller_path, tmp_path):
    """The FMUs share nrm_fmi_common (and the controller the lumbar physics),
    which a process imports once, from the first FMU that needs it. After
    that FMU is closed and its extraction folder deleted, the others still
    instantiate (their GUIDs come from their own resources)."""
    script = tmp_path / "one_process.py"
    script.write_text(textwrap.dedent(f"""
        from fmpy import simulate_fmu
        for path in ({str(controller_path)!r}, {str(fmu_path)!r}, {str(trainer_path)!r},
                     {str(controller_path)!r}):
            res = simulate_fmu(path, stop_time=1.0, output_interval=0.5)
            assert len(res) == 3, path
        print("ok")
    """))
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip().endswith("ok")


# --- physics identities along a trajectory ------------------------------------------

def _trajectory(trainer, params, h=1e-3, t_end=6.0):
    """The FMU's outputs along the smooth phi(t) = 0.05 + 0.45 sin(1.3 t)
    (omega, alpha its exact derivatives), stepped by ``h``."""
    def motion(t):
        return {"phi": 0.05 + 0.45 * math.sin(1.3 * t),
                "omega": 0.45 * 1.3 * math.cos(1.3 * t),
                "alpha": -0.45 * 1.3 ** 2 * math.sin(1.3 * t)}
    trainer.start(params, motion(0.0))
    rows = []
    n = int(round(t_end / h))
    for k in range(n + 1):
        t = k * h
        u = motion(t)
        trainer.set(u)
        rows.append({**u, **trainer.get(["M_load", "F_cable", "v_stack"]), "time": t})
        if k < n:
            trainer.step(h)
    return {key: np.array([r[key] for r in rows]) for key in rows[0]}


def test_power_balance_along_a_trajectory(trainer):
    """Where the cable is taut the power the trunk delivers goes into the
    cable and the lever: M_load omega = F_cable v_stack + Theta_lever alpha
    omega (an identity between outputs, not the documented formulas)."""
    p = FULL
    tr = _trajectory(trainer, p, h=0.01)
    taut = (tr["F_cable"] > 0.0) & (tr["phi"] >= p["phi_rest"])
    assert taut.sum() > 300 and (~taut).sum() > 20      # slack below phi_rest too
    lhs = tr["M_load"] * tr["omega"]
    rhs = tr["F_cable"] * tr["v_stack"] + p["Theta_lever"] * tr["alpha"] * tr["omega"]
    scale = np.max(np.abs(lhs))
    np.testing.assert_allclose(lhs[taut], rhs[taut], rtol=1e-12, atol=1e-12 * scale)
    # Slack: the lever alone.
    np.testing.assert_allclose(tr["M_load"][~taut], p["Theta_lever"] * tr["alpha"][~taut],
                               rtol=1e-12, atol=1e-12)


def test_newton_for_the_stack_along_a_trajectory(trainer):
    """stack_inertia on, the cable taut: F_cable - m_stack g - F_friction =
    m_stack d(v_stack)/dt, the derivative by central finite differences of
    the FMU's own v_stack along the smooth trajectory (F_friction =
    F_coulomb tanh(v_stack / v_eps) + c_visc v_stack)."""
    p = FULL
    h = 1e-3
    tr = _trajectory(trainer, p, h=h)
    v = tr["v_stack"]
    dv = (v[2:] - v[:-2]) / (2 * h)
    F, phi = tr["F_cable"][1:-1], tr["phi"][1:-1]
    vm = v[1:-1]
    friction = p["F_coulomb"] * np.tanh(vm / p["v_eps"]) + p["c_visc"] * vm
    # Taut at the point and both neighbours (the finite difference spans them).
    taut = (F > 0.0) & (phi >= p["phi_rest"] + 0.01)
    assert taut.sum() > 3000 and np.ptp(dv[taut]) > 0.05
    lhs = F - p["m_stack"] * G - friction
    rhs = p["m_stack"] * dv
    # Central differences: error ~ h^2/6 |v'''| < 1e-6 m/s2 here.
    np.testing.assert_allclose(lhs[taut], rhs[taut], rtol=0, atol=p["m_stack"] * 2e-6)
    # Without stack_inertia the stack's acceleration is missing from F_cable.
    tr0 = _trajectory(trainer, {**p, "stack_inertia": False}, h=h)
    F0 = tr0["F_cable"][1:-1]
    off = F0 - p["m_stack"] * G - friction - rhs
    assert np.max(np.abs(off[taut])) > 1.0
