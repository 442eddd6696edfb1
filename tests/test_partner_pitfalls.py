"""Smaller things a device engineer met with the packages and the FMUs
(issue 15, point 7): a third-party FMU without units, a closed-loop
package run without its parameter set, a trunk creeping up against
friction, the packaged experiment at 5 ms, person 8's stack.

Engines other than fmpy run in subprocesses (tests/ssp_engines.py).
"""

import csv
import io
import math
import re
import zipfile

import pytest

from nrm.experiments import ssp
from nrm.experiments.cosim import System
from nrm.experiments.virtual_test import CONNECTIONS, virtual_test
from nrm.fmi.session import FmuError, FmuSession
from nrm.frontends.cli import main
from nrm.frontends.paper import TABLE1, subject_for_row

import ssp_engines as engines
import ssp_packages as sp

DEG = math.pi / 180
A1, OMEGA = 20 * DEG, math.pi / 2


@pytest.fixture(scope="module")
def packages(native_ssp):
    """The native packages (the product's default; the Python-FMU packages
    run in every engine in tests/test_ssp_engines.py)."""
    return native_ssp


# --- a third-party FMU that declares no units ------------------------------------------

def _unitless(fmu_bytes):
    """The FMU with no unit anywhere in its model description (as pythonfmu
    writes it by itself): no UnitDefinitions, no unit or displayUnit."""
    src = zipfile.ZipFile(io.BytesIO(fmu_bytes))
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for info in src.infolist():
            data = src.read(info.filename)
            if info.filename == "modelDescription.xml":
                text = re.sub(r"\s*<UnitDefinitions>.*?</UnitDefinitions>", "",
                              data.decode(), flags=re.S)
                data = re.sub(r' (unit|displayUnit)="[^"]*"', "", text).encode()
            z.writestr(info, data)
    return out.getvalue()


def _strip_trainer_connector_units(text):
    i = text.index('name="trainer"')
    j = text.index("</ssd:Component>", i)
    return text[:i] + re.sub(r' unit="[^"]*"', "", text[i:j]) + text[j:]


@pytest.mark.parametrize("form", ["connectors with units", "connectors without units"])
def test_a_package_with_an_fmu_without_units_is_accepted_and_runs(packages, tmp_path, capsys,
                                                                  form):
    """The trainer replaced by the same FMU declaring no units. The SSD may
    name the units on its connectors or leave them out: ``nrm ssp check``
    accepts both (it refused both), ``nrm ssp run``, libcosim and Ecos run
    them like the package with units."""
    package = packages["LumbarInverse"]
    fmu = _unitless(sp.entries(package)["resources/TrainerDevice.fmu"])
    assert b"unit=" not in zipfile.ZipFile(io.BytesIO(fmu)).read("modelDescription.xml")
    edit = _strip_trainer_connector_units if form == "connectors without units" else None
    foreign = sp.edited(package, tmp_path / "foreign.ssp", ssd=edit,
                        add={"resources/TrainerDevice.fmu": fmu})
    assert main(["ssp", "check", str(foreign)]) == 0, capsys.readouterr().err
    capsys.readouterr()
    ours = ssp.run_package(package, stop_time=48.0).final()
    theirs = ssp.run_package(foreign, stop_time=48.0)
    assert theirs.final()["trunk.reps"] == ours["trunk.reps"] == 10
    assert theirs.final()["trunk.t_exhausted"] == ours["trunk.t_exhausted"]
    header = ssp.csv_header(theirs)
    assert "trunk.M_ext [N.m]" not in header      # inputs are not columns
    assert ("trainer.M_load []" in header) is (edit is not None)
    error = engines.engine_error("libcosimpy", "import libcosimpy.CosimExecution")
    if error:
        pytest.skip(error)
    cosim = engines.run_driver(engines.LIBCOSIM, dict(
        ssp=str(foreign), read={"trunk": ["reps", "t_exhausted", "valid"]}, stop=48.0,
        step=None), tmp_path / "libcosim")
    assert cosim["ok"] and cosim["values"]["trunk"]["valid"] is True
    assert cosim["values"]["trunk"]["reps"] == 10
    assert cosim["values"]["trunk"]["t_exhausted"] == pytest.approx(ours["trunk.t_exhausted"],
                                                                  rel=1e-9)
    error = engines.engine_error("ecospy", "import ecospy")
    if error:
        pytest.skip(error)
    read = {"trunk::reps": "Integer", "trunk::t_exhausted": "Real", "trunk::valid": "Boolean"}
    ecos = engines.run_driver(engines.ECOS, dict(
        ssp=str(foreign), parameter_set="default", read=read, step=0.01, stop=48.0),
        tmp_path / "ecos")
    assert ecos["trunk::valid"] is True and ecos["trunk::reps"] == 10
    assert ecos["trunk::t_exhausted"] == pytest.approx(ours["trunk.t_exhausted"], rel=1e-9)


def test_a_connector_without_unit_is_still_refused_for_an_fmu_with_units(packages, tmp_path,
                                                                          capsys):
    bad = sp.edited(packages["LumbarInverse"], tmp_path / "bad.ssp",
                    ssd=_strip_trainer_connector_units)
    assert main(["ssp", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "ssc:Real without a unit; give the FMU variable's unit" in err
    assert len(err.strip().splitlines()) == 1


# --- mode 3 driven by a controller --------------------------------------------------------

def test_mode3_refuses_a_driven_activation(fmu_path):
    """Mode 3 computes the activation itself: an input a other than 0 is an
    fmi2Error naming it (before or after initialization), the run is then
    invalid; a = 0 is fine."""
    s = FmuSession(fmu_path, instance_name="mode3-a")
    try:
        s.start({"mode": 3}, {"a": 0.0, "m": 20.0})
        s.step(0.5)
        assert s.get(["valid"])["valid"] is True
        with pytest.raises(FmuError) as err:
            s.set({"a": 0.4})
        assert "input a = 0.4 is not used in mode 3" in str(err.value)
        assert "set mode = 1" in str(err.value)
        assert s.get(["valid"])["valid"] is False
        with pytest.raises(FmuError) as err:
            s.start({"mode": 3}, {"a": 0.25})
        assert "input a = 0.25 is not used in mode 3" in str(err.value)
        s.start({"mode": 1}, {"a": 0.4})          # mode 1 takes it
        s.step(0.5)
        assert s.get(["valid"])["valid"] is True
    finally:
        s.close()


def test_training_package_without_its_set_is_not_plausible(packages, tmp_path):
    """Ecos given a misspelt set name runs the FMUs' defaults: the trunk in
    mode 3 with the controller's a on its input. That no longer gives
    plausible results silently: the trunk reports valid = false."""
    error = engines.engine_error("ecospy", "import ecospy")
    if error:
        pytest.skip(error)
    read = {"trunk::valid": "Boolean", "trunk::mode": "Integer", "controller::a": "Real",
            "trunk::reps": "Integer"}
    out = engines.run_driver(engines.ECOS, dict(
        ssp=str(packages["LumbarTraining"]), parameter_set="defualt", read=read, step=0.01,
        stop=8.0), tmp_path / "ecos")
    assert out["trunk::mode"] == 3                       # the FMU's default
    assert out["trunk::valid"] is False
    named = engines.run_driver(engines.ECOS, dict(
        ssp=str(packages["LumbarTraining"]), parameter_set="default", read=read, step=0.01,
        stop=8.0), tmp_path / "named")
    assert named["trunk::mode"] == 1 and named["trunk::valid"] is True
    assert named["trunk::reps"] == 2


# --- mode 1 failure while the trunk creeps up -----------------------------------------------

def test_a_trunk_creeping_up_against_friction_fails_when_it_stalls(fmu_path, trainer_path,
                                                                   controller_path):
    """Person 2 at 43 kg with 20 N Coulomb friction, the controller never
    ending the set (stop = rom, tolerance pi): after its last top (21.42 s)
    the trunk only creeps upward under full activation, ever slower, and
    never reaches the top again. The failure is flagged where the documented
    criterion, computed here from the trajectory, puts the start of that
    effort (24.18 s, to one step; it was postponed to 36.93 s while the
    creep lasted)."""
    connections = list(CONNECTIONS)    # the virtual test's closed loop
    h = 0.01
    with System({"trunk": fmu_path, "trainer": trainer_path, "controller": controller_path},
                connections, {"trunk": {"mode": 1, "phi0": 0.0, "omega0": A1 * OMEGA},
                              "trainer": {"m_stack": 43.0, "F_coulomb": 20.0},
                              "controller": {"stop": 2, "rom_tolerance": math.pi}}) as system:
        res = system.run(45.0, h, [("trunk", "phi"), ("trunk", "omega"), ("trunk", "alpha"),
                                   ("controller", "a"), ("trunk", "exhausted"),
                                   ("trunk", "t_exhausted")])
    t, phi, omega, a = res.time, res["trunk", "phi"], res["trunk", "omega"], res["controller", "a"]
    alpha = res["trunk", "alpha"]
    t_exh = res["trunk", "t_exhausted"][-1]
    assert res["trunk", "exhausted"][-1]
    top = A1 - 5 * DEG
    # Independently from the trajectory (communication points): the
    # documented criterion, a = 1 over the step while the trunk is below the
    # top and does not rise, or rises ever slower and too slowly to coast to
    # the top, held for fail_time = 0.5 s.
    failing = (a[:-1] >= 1.0) & (phi[1:] < top) & (
        (omega[1:] <= 0.0) | ((alpha[1:] < 0.0) &
                              (omega[1:] ** 2 < 2.0 * -alpha[1:] * (top - phi[1:]))))
    start, expected = None, None
    for i, f in enumerate(failing):
        if not f:
            start = None
        elif start is None:
            start = t[i]
        if start is not None and t[i + 1] - start >= 0.5 - 1e-9:
            expected = start
            break
    assert expected is not None
    assert abs(t_exh - expected) <= h + 1e-9, (t_exh, expected)
    last_top = t[phi >= top][-1]
    assert last_top < t_exh < 30.0
    after = t > t_exh + 0.5
    assert phi[after].max() < top
    assert (a[after] == 1.0).mean() > 0.8 and omega[after].max() < 0.1


def test_a_fast_trunk_that_decelerates_to_the_top_is_not_failing(fmu_path):
    """Mode 1 with the force-velocity curve (fv_bar = 1), phi0 = -0.34 rad,
    omega0 = 1 rad/s, a = 1 and m = 78 kg: the net moment pulls down from the
    start, yet the trunk coasts to the top (A0 + A1 - rep_tolerance) at about
    0.78 s. No failure (it was flagged with t_exhausted = 0)."""
    session = FmuSession(fmu_path, instance_name="coast")
    try:
        top = A1 - 5 * DEG
        traj = session.simulate({"mode": 1, "fv_curve": True, "fv_bar": 1.0, "phi0": -0.34,
                                 "omega0": 1.0}, 1.2, 0.01,
                                ["phi", "alpha", "exhausted", "t_exhausted"],
                                inputs={"a": 1.0, "m": 78.0})
    finally:
        session.close()
    phi = traj["phi"]
    reached = traj.time[phi >= top]
    assert len(reached) and 0.6 < reached[0] < 0.9        # it reaches the top
    assert traj["alpha"][1] < 0.0                          # decelerating from the start
    assert not traj["exhausted"][-1] and traj["t_exhausted"][-1] == -1.0


# --- the packaged experiment at 5 ms ------------------------------------------------------

def test_the_packaged_experiment_runs_at_5_ms(packages, tmp_path, capsys):
    """60 s at the 5 ms the docs recommend are 12000 steps (refused at the
    old limit of 10000)."""
    out = tmp_path / "run.csv"
    assert main(["ssp", "run", str(packages["LumbarInverse"]), "--step", "0.005",
                 "-o", str(out)]) == 0, capsys.readouterr().err
    rows = list(csv.reader(out.open()))
    assert len(rows) == 1 + 12001 and float(rows[-1][0]) == pytest.approx(60.0)


# --- person 8 ------------------------------------------------------------------------------

def test_person8s_stack_gives_ten_repetitions_in_the_virtual_test(packages):
    """Person 8's packaged stack (12.72 kg: the midpoint of the simulated
    10-RM 12.92 kg and 11-RM 12.53 kg, rounded down) gives the 10
    repetitions ssp/README.md states also in nrm's virtual test (the 10-RM
    itself gave 9 there)."""
    m_stack = ssp.read_package(packages["LumbarTraining"]).parameter_sets[
        "person8"].parameters["m_stack"].value
    assert m_stack == 12.72
    subject = subject_for_row(next(r for r in TABLE1 if r[0] == 8))
    assert virtual_test(subject, m_stack).reps == 10
    assert virtual_test(subject, 12.92).reps == 9


def test_an_exported_set_follows_the_stack_rule(packages, tmp_path):
    """`nrm ssp export` for a new patient (Table 1 person 8) writes the stack
    the packaged set has (it wrote the bare simulated 10-RM, 12.92 kg: 9
    repetitions), and the exported set lifts 10 in nrm's master (that stack
    lifts 10 in the virtual test too: the test above)."""
    subject = subject_for_row(next(r for r in TABLE1 if r[0] == 8))
    path = packages["LumbarTraining"]
    packaged = ssp.read_package(path).parameter_sets["person8"].parameters["m_stack"].value
    out = tmp_path / "patient8.ssv"
    pset, m_stack = ssp.export_parameter_set(subject, out, package=path)
    assert m_stack == packaged == pset.parameters["m_stack"].value == 12.72
    final = ssp.run_package(path, parameter_set_file=out).final()
    assert final["controller.reps"] == 10 and final["controller.set_over"]
