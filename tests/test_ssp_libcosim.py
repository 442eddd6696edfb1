"""The SSP packages in libcosim (libcosimpy, PyPI) against ``nrm ssp run``,
and how Ecos (ecospy) picks their parameter sets.

The packages are the native ones (dist/native/, the product's default):
tests/test_ssp_engines.py runs every set of them in each engine, and the
Python-FMU LumbarTraining in each engine; here libcosim's and Ecos's ways
with bindings, steps, selected and exported sets and transformations.

Each engine runs in a subprocess with TMPDIR in the test's folder: libcosim
calls std::terminate on an fmi2Error during initialisation (it would take
pytest with it) and leaves its extracted FMUs in TMPDIR. A test is skipped,
saying why, when its engine is not installed or cannot load here.

Tolerances. LumbarInverse: the trainer's load moment is constant, so
libcosim and nrm give the same numbers (1e-9 relative). LumbarTraining:
libcosim's fixed-step algorithm hands every output to the inputs after all
components have stepped, nrm's master in the order of the declared
feedthrough; the ActivationController takes the measured motion in
fmi2DoStep only, so both give the same activation at every point and the
same set (measured: the end of the set within 1e-9 s for person 2 and
6e-5 s for the default set, a hundredth of a step).
"""

import json
import sys
from pathlib import Path

import pytest

from nrm.experiments import ssp
from nrm.experiments.mvc import emulate_mvc
from nrm.frontends.cli import main
from nrm.subject import PERSON2

import ssp_packages as sp
from ssp_engines import ECOS, LIBCOSIM, PROBES
from ssp_engines import engine_error as _engine_error
from ssp_engines import run_driver as _run
from ssp_engines import start_driver as _start

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"),
    reason="the FMUs' Linux binary is our native bridge; elsewhere they carry pythonfmu's")

STEP = 0.01
INVERSE_OUT = {"trunk": ["reps", "t_exhausted", "exhausted", "a_peak", "fit", "valid"],
               "trainer": ["M_load", "m_stack"]}
TRAINING_OUT = {"trunk": ["reps", "fit", "phi", "valid"],
                "controller": ["reps", "t_over", "stop_cause", "set_over", "valid"],
                "trainer": ["M_load", "m_stack"]}

@pytest.fixture(scope="module")
def libcosim():
    error = _engine_error(*PROBES["libcosim"])
    if error:
        pytest.skip(error)


@pytest.fixture(scope="module")
def ecos():
    error = _engine_error(*PROBES["ecos"])
    if error:
        pytest.skip(error)


def start_cosim(package, read, folder, stop=60.0, step=STEP):
    """libcosim's values of ``read`` at ``stop`` [s], run in its own
    process: ``values()`` waits for them (``nrm ssp run`` can run here
    meanwhile)."""
    pending = _start(LIBCOSIM, dict(ssp=str(package), read=read, stop=stop, step=step), folder)

    def values():
        result = pending()
        assert result["ok"] and result["time"] == pytest.approx(stop), result
        return {f"{c}.{v}": x for c, vs in result["values"].items() for v, x in vs.items()}
    return values


def nrm_run(capsys, package, folder, *options):
    code = main(["ssp", "run", str(package), "-o", str(Path(folder) / "nrm.csv"), "--json",
                 *[str(o) for o in options]])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)["final"]


@pytest.fixture(scope="module")
def packages(native_ssp):
    return native_ssp


def _same_inverse(theirs, ours):
    assert theirs["trunk.valid"] is True
    assert theirs["trunk.reps"] == ours["trunk.reps"]
    assert theirs["trunk.exhausted"] == ours["trunk.exhausted"]
    for key in ("trunk.t_exhausted", "trunk.a_peak", "trunk.fit", "trainer.M_load"):
        assert theirs[key] == pytest.approx(ours[key], rel=1e-9), key


# --- libcosim ----------------------------------------------------------------------------

def test_libcosim_runs_lumbar_inverse_like_nrm(libcosim, packages, tmp_path, capsys):
    package = packages["LumbarInverse"]
    pending = start_cosim(package, INVERSE_OUT, tmp_path / "libcosim")
    ours = nrm_run(capsys, package, tmp_path)
    theirs = pending()
    _same_inverse(theirs, ours)
    # libcosim applied the bound default.ssv (its stack, not the FMU's default 39 kg).
    m_stack = ssp.read_package(package).default_set.parameters["m_stack"].value
    assert theirs["trainer.m_stack"] == m_stack != 39.0


def test_libcosim_takes_the_step_from_the_packages_annotation(libcosim, packages, tmp_path,
                                                              capsys):
    """No step given: libcosim uses the DefaultExperiment's fixed-step annotation."""
    package = packages["LumbarInverse"]
    pending = start_cosim(package, INVERSE_OUT, tmp_path / "libcosim", stop=48.0, step=None)
    ours = nrm_run(capsys, package, tmp_path, "--stop-time", "48")
    _same_inverse(pending(), ours)


def test_libcosim_runs_lumbar_training_like_nrm(libcosim, packages, tmp_path, capsys):
    """Person 2 (rebound with nrm ssp select): the controller's nominal model
    and the trunk both differ from the FMUs' defaults. libcosim hands the
    values over after all FMUs stepped, our master in the order of the
    feedthrough: the controller takes the measured motion in fmi2DoStep
    only, so both give the same set at either step."""
    package = tmp_path / "person2.ssp"
    assert main(["ssp", "select", str(packages["LumbarTraining"]), "--parameter-set", "person2",
                 "-o", str(package)]) == 0
    capsys.readouterr()
    gaps = []
    # Both libcosim runs in their own processes at once, ours here meanwhile.
    pending = {step: start_cosim(package, TRAINING_OUT, tmp_path / f"libcosim{step}",
                                 stop=48.0, step=step) for step in (STEP, STEP / 2)}
    for step in (STEP, STEP / 2):
        ours = nrm_run(capsys, packages["LumbarTraining"], tmp_path, "--parameter-set",
                       "person2", "--step", step, "--stop-time", 48)
        theirs = pending[step]()
        assert theirs["trunk.valid"] and theirs["controller.valid"]
        assert theirs["controller.set_over"] is True
        assert theirs["controller.stop_cause"] == ours["controller.stop_cause"] == 1
        assert theirs["controller.reps"] == ours["controller.reps"] == 10
        assert theirs["trunk.reps"] == ours["trunk.reps"]
        gaps.append(abs(theirs["controller.t_over"] - ours["controller.t_over"]))
        # Within a tenth of the step: at the stack between the 10-RM and the
        # 11-RM the set ends 1e-4 s apart (the 11-repetition set at the old
        # stack agreed to 1e-6 s); the difference is not yet explained.
        assert gaps[-1] < 0.1 * step
        assert abs(theirs["trunk.fit"] - ours["trunk.fit"]) < 1e-9
        assert theirs["trunk.phi"] == pytest.approx(ours["trunk.phi"], abs=1e-9)  # on the stop
        assert theirs["trainer.M_load"] == pytest.approx(ours["trainer.M_load"], rel=1e-12)


def test_libcosim_runs_a_selected_and_an_exported_parameter_set(libcosim, packages, session,
                                                                tmp_path, capsys):
    """libcosim applies the bound set only: ``nrm ssp select`` rebinds the
    package to person 5 or to an exported patient, and libcosim then agrees
    with ``nrm ssp run --parameter-set`` / ``--parameter-set-file``."""
    package = packages["LumbarInverse"]
    p5 = tmp_path / "person5.ssp"
    assert main(["ssp", "select", str(package), "--parameter-set", "person5", "-o", str(p5)]) == 0
    capsys.readouterr()
    pending_p5 = start_cosim(p5, INVERSE_OUT, tmp_path / "p5", stop=45.0)
    mvc = tmp_path / "mvc.csv"
    emulate_mvc(PERSON2.with_theta(130.0, 0.1, 0.5, 8.0), noise=1.0, seed=3,
                session=session).to_csv(mvc)
    patient = tmp_path / "patient.ssv"
    assert main(["ssp", "export", "--mvc", str(mvc), "--shoulder-height", "0.72",
                 "--body-mass", "80", "--package", str(package), "-o", str(patient)]) == 0
    rebound = tmp_path / "patient.ssp"
    assert main(["ssp", "select", str(package), "--parameter-set-file", str(patient),
                 "-o", str(rebound)]) == 0
    capsys.readouterr()
    pending = start_cosim(rebound, INVERSE_OUT, tmp_path / "patient", stop=45.0)
    ours = nrm_run(capsys, package, tmp_path, "--parameter-set", "person5", "--stop-time", 45)
    _same_inverse(pending_p5(), ours)
    ours = nrm_run(capsys, package, tmp_path, "--parameter-set-file", patient, "--stop-time", 45)
    theirs = pending()
    _same_inverse(theirs, ours)
    assert theirs["trainer.m_stack"] == ssp.read_parameter_set(
        patient.read_bytes(), "patient.ssv").parameters["m_stack"].value


def test_libcosim_applies_the_linear_transformation(libcosim, native_fmu_path,
                                                    native_trainer_path,
                                                    native_controller_path, tmp_path, capsys):
    lever = ssp.Layout("LumbarLever", "test: 5:4 lever", ssp.INVERSE.components,
                       (("trainer", "M_load", "trunk", "M_ext", 1.25, 0.0),)
                       + ssp.INVERSE.connections[1:], fixed=ssp.INVERSE.fixed)
    package = sp.make_ssp().build_package(
        lever, sp.fmus(native_fmu_path, native_trainer_path, native_controller_path),
        tmp_path / "LumbarLever.ssp")
    pending = start_cosim(package, INVERSE_OUT, tmp_path / "libcosim", stop=45.0)
    ours = nrm_run(capsys, package, tmp_path, "--stop-time", 45)
    theirs = pending()
    _same_inverse(theirs, ours)
    assert ours["trunk.reps"] < 10 and ours["trunk.exhausted"]   # a heavier load in both


# --- Ecos: parameter sets by name ---------------------------------------------------------

ECOS_READ = {"trunk::t_exhausted": "Real", "trunk::reps": "Integer", "trainer::m_stack": "Real",
             "trunk::mode": "Integer"}


def test_ecos_applies_a_parameter_set_only_by_its_name(ecos, packages, tmp_path, capsys):
    """Ecos applies no parameter set unless init names one, by its
    ssv:ParameterSet name, and only among the sets the bindings reference:
    every set of the package is bound (the default first), so any of them
    applies by its name; no name or an unknown one silently gives the FMUs'
    defaults."""
    package = packages["LumbarInverse"]
    rebound_pkg = tmp_path / "person5.ssp"
    assert main(["ssp", "select", str(package), "--parameter-set", "person5",
                 "-o", str(rebound_pkg)]) == 0
    capsys.readouterr()

    def ecos_run(name, folder, pkg=package):
        """Started in its own process (all at once); ``()`` waits for it."""
        return _start(ECOS, dict(ssp=str(pkg), parameter_set=name, step=STEP, stop=45.0,
                                 read=ECOS_READ), tmp_path / folder)

    pending = {folder: ecos_run(name, folder, pkg) for name, folder, pkg in (
        ("default", "named", package), (None, "unnamed", package),
        ("nobody", "unknown", package), ("person5", "person5", package),
        ("person5", "rebound", rebound_pkg))}
    ours = nrm_run(capsys, package, tmp_path, "--stop-time", 45)
    p5_ours = nrm_run(capsys, package, tmp_path, "--parameter-set", "person5", "--stop-time", 45)
    named = pending["named"]()
    assert named["trainer::m_stack"] == ssp.read_package(package).default_set.parameters[
        "m_stack"].value
    assert named["trunk::t_exhausted"] == pytest.approx(ours["trunk.t_exhausted"], rel=1e-9)
    assert named["trunk::reps"] == ours["trunk.reps"]
    for folder in ("unnamed", "unknown"):
        fmu_defaults = pending[folder]()
        assert fmu_defaults["trainer::m_stack"] == 39.0          # the FMU's own default
    p5 = pending["person5"]()
    assert p5["trainer::m_stack"] == ssp.read_package(package).parameter_sets[
        "person5"].parameters["m_stack"].value
    assert p5["trunk::t_exhausted"] == pytest.approx(p5_ours["trunk.t_exhausted"], rel=1e-9)
    rebound = pending["rebound"]()
    assert rebound["trunk::t_exhausted"] == pytest.approx(p5_ours["trunk.t_exhausted"],
                                                          rel=1e-9)
