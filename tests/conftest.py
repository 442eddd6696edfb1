"""Shared fixtures: the FMUs are built once per test run, in subprocesses,
into one temporary folder (``NRM_FMU_DIR`` points there for the run).

The suite runs in parallel (pytest-xdist, see ``[tool.pytest.ini_options]``
in pyproject.toml). What is expensive to make and only read afterwards (the
built FMUs, and whatever a test module builds with :func:`built_once`) is
made once for the whole run, by whichever worker asks first, under a file
lock in a folder all workers share; the others wait and reuse it. Clusters
and FMU instances stay per worker.
"""

import contextlib
import os
import signal

import pytest

from nrm.fmi.build import build_in_subprocess, build_several_in_subprocess
from nrm.fmi.session import FmuSession

#: Fixtures whose tests share state in file order (a cluster whose workers
#: a test stops, say), or made once by :func:`built_once` in a single
#: long process that a second worker would only wait for, idle (the
#: valgrind run, the wine prefix's first start): their tests run on one
#: worker, in that order, and the fixture is made once.
#: ``(test file, fixture name)``.
SHARED_IN_ORDER = {
    ("test_batch.py", "client"),
    ("test_batch_cluster.py", "cluster"),
    ("test_batch_cluster.py", "lone_scheduler"),
    ("test_c_host.py", "valgrind_run"),
    ("test_native_host.py", "wine"),
}

#: Test files whose single tests are the longest of the run (``--durations``):
#: they are collected first, in this order, so that under xdist they start
#: at once and the run's tail is left to short tests. The other files follow
#: in their usual order; each file's tests stay together and in file order.
LONG_FIRST = (
    "test_ssp_engines.py", "test_ssp_libcosim.py", "test_uncertainty.py",
    "test_clinic_recordings.py", "test_properties.py", "test_fmi3.py",
    "test_virtual_test.py", "test_ssp.py",
)

#: The FMUs every test run needs, built side by side.
FMU_NAMES = ("LumbarExtensor", "TrainerDevice", "ActivationController")


def pytest_xdist_auto_num_workers(config):
    """``-n logical`` (pyproject.toml's addopts): one worker more than the
    logical CPUs this process may use. Much of the suite waits on other
    processes (FMU builds, wine, valgrind, clusters, engines started at
    once), and the extra worker fills those waits: on 2 cores 3 workers
    took 3:41 against about 4:00 for 2. ``PYTEST_XDIST_AUTO_NUM_WORKERS``
    overrides the count."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS") or config.option.numprocesses != "logical":
        return None
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return cpus + 1


def shared_folder(tmp_path_factory):
    """A folder that all workers of this test run share (the run's own
    temporary base; under xdist each worker's base is one level below it)."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent
    folder = base / "shared"
    folder.mkdir(exist_ok=True)
    return folder


@contextlib.contextmanager
def _locked(path):
    """An exclusive lock on file ``path`` across processes (POSIX ``flock``;
    where that is missing no lock is taken: every maker writes atomically,
    so parallel makers only repeat work)."""
    try:
        import fcntl
    except ImportError:                 # pragma: no cover - not POSIX
        yield
        return
    with open(path, "a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def built_once(tmp_path_factory, key, make):
    """The path ``key`` (relative) in the run's shared folder, made by
    ``make(path)`` (a file or a folder) the first time any worker asks for
    it. ``make`` must not depend on the worker; if it fails, the next caller
    tries again."""
    path = shared_folder(tmp_path_factory) / key
    path.parent.mkdir(parents=True, exist_ok=True)
    done = path.with_name(path.name + ".done")
    with _locked(path.with_name(path.name + ".lock")):
        if not done.exists():
            make(path)
            done.touch()
    return path


@pytest.fixture(scope="session")
def build_once(tmp_path_factory):
    """``build_once(key, make) -> path``: :func:`built_once` for a test
    module's own costly, read-only product (a compiled host, a prepared
    prefix), made once per run for all workers."""
    return lambda key, make: built_once(tmp_path_factory, key, make)


@pytest.hookimpl(tryfirst=True)     # before xdist reads the groups
def pytest_collection_modifyitems(config, items):
    """Put the tests of each fixture in ``SHARED_IN_ORDER`` in one xdist
    group, and the files of ``LONG_FIRST`` first (a stable sort: the same
    order on every worker)."""
    for item in items:
        for fixture in item.fixturenames:
            if (item.path.name, fixture) in SHARED_IN_ORDER:
                item.add_marker(pytest.mark.xdist_group(f"{item.path.name}::{fixture}"))
    rank = {name: i for i, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FIRST)))


@pytest.fixture(autouse=True)
def reap_spawned():
    """After each test, the processes it started at once (tests/spawned.py)
    and left running, because an assertion failed before their turn, are
    killed and reaped: none outlives its test."""
    yield
    from spawned import reap
    reap()


@pytest.fixture(scope="session", autouse=True)
def ctrl_c_as_on_a_terminal():
    """SIGINT at Python's usual handler for the run, and so at its default
    disposition in every child the tests start (a handled signal is reset to
    the default on exec). A test run started in the background from a
    non-interactive shell inherits SIGINT ignored, and Python keeps an
    inherited ignored SIGINT ignored: a Ctrl-C sent by a test would then be
    lost and the tests would check the calling shell, not nrm."""
    previous = signal.getsignal(signal.SIGINT)
    if previous is not signal.SIG_IGN:
        yield
        return
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    yield
    signal.signal(signal.SIGINT, previous)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """The three FMUs built from the working tree, once per test run, in
    one subprocess, as ``python build_fmu.py`` builds them (the native
    bridge compiled once for the three)."""
    def make(folder):
        folder.mkdir(exist_ok=True)
        build_several_in_subprocess({name: folder / f"{name}.fmu" for name in FMU_NAMES})
    return built_once(tmp_path_factory, "fmu", make)


@pytest.fixture(scope="session")
def fmu_path(fmu_dir):
    """dist-like FMU built from the working tree into a temporary folder."""
    return fmu_dir / "LumbarExtensor.fmu"


@pytest.fixture(scope="session")
def trainer_path(fmu_dir):
    """TrainerDevice.fmu built from the working tree beside ``fmu_path``."""
    return fmu_dir / "TrainerDevice.fmu"


@pytest.fixture(scope="session")
def controller_path(fmu_dir):
    """ActivationController.fmu built from the working tree beside ``fmu_path``."""
    return fmu_dir / "ActivationController.fmu"


@pytest.fixture(scope="session")
def native_dir(tmp_path_factory, fmu_path, trainer_path, controller_path):
    """``native/`` beside ``fmu_path`` with every native (C) FMU built from
    the working tree with the Python FMUs as their twins, once per run for
    all workers, laid out as ``build_fmu.py --native`` lays out dist/native/
    (for NRM_FMU_DIR): the FMI 2.0 co-simulation FMUs, and ``fmi3/``,
    ``me/`` and ``fmi3/me/`` (``native3_dir``); all built in one process,
    which compiles their common objects once, as ``build_fmu.py --native``
    does."""
    from nrm.fmi.native_fmi3 import build_in_subprocess as build_native
    twins = dict(zip(FMU_NAMES, (fmu_path, trainer_path, controller_path)))
    return built_once(tmp_path_factory, "fmu/native",
                      lambda path: build_native(path, twins=twins, every_kind=True))


@pytest.fixture(scope="session")
def native_fmu_path(native_dir):
    """The native (C) LumbarExtensor.fmu built from the working tree, with
    ``fmu_path`` as its Python twin (``python build_fmu.py --native``)."""
    return native_dir / "LumbarExtensor.fmu"


@pytest.fixture(scope="session")
def native_trainer_path(native_dir):
    """The native TrainerDevice.fmu beside ``native_fmu_path``, with
    ``trainer_path`` as its Python twin."""
    return native_dir / "TrainerDevice.fmu"


@pytest.fixture(scope="session")
def native_controller_path(native_dir):
    """The native ActivationController.fmu beside ``native_fmu_path``, with
    ``controller_path`` as its Python twin."""
    return native_dir / "ActivationController.fmu"


@pytest.fixture(scope="session")
def native3_dir(native_dir):
    """The folder holding the FMI 3.0 co-simulation and the Model Exchange
    (FMI 2.0 and 3.0) native FMUs built from the working tree in ``fmi3/``,
    ``me/`` and ``fmi3/me/`` as ``build_fmu.py --native`` writes them: the
    one build of ``native_dir``, which holds them beside the FMI 2.0
    co-simulation FMUs."""
    return native_dir


@pytest.fixture(scope="session")
def native_rebuild(tmp_path_factory):
    """The native FMUs built a second time by ``build_fmu.py --native`` (its
    own Python twins) into a folder of their own, in a fresh process, once
    per run for all workers: what the byte-identity tests compare with
    ``native_dir`` (built from the test run's Python FMUs); laid out as
    dist/native/."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent

    def make(folder):
        dist = folder.parent / (folder.name + "-dist")
        run = subprocess.run([sys.executable, str(root / "build_fmu.py"), "--native",
                              "--dist", str(dist)], capture_output=True, text=True, cwd=root)
        assert run.returncode == 0, run.stderr
        (dist / "native").rename(folder)
    return built_once(tmp_path_factory, "rebuild/native", make)


@pytest.fixture(scope="session")
def python_rebuild(tmp_path_factory):
    """LumbarExtensor.fmu built a second time from the working tree (a fresh
    build process, as ``fmu_path``'s) into the folder ``new/sub/``, which did
    not exist, once per run for all workers: tests/test_build_atomic.py
    checks what that folder holds, tests/test_build_reproducible.py compares
    the FMU with ``fmu_path``."""
    from nrm.fmi.build import MODEL_IDENTIFIER
    rel = f"new/sub/{MODEL_IDENTIFIER}.fmu"
    folder = built_once(tmp_path_factory, "rebuild/python",
                        lambda path: build_in_subprocess(path / rel))
    return folder / rel


def _packages(tmp_path_factory, key, fmus):
    """``{name: path}`` of LumbarTraining.ssp and LumbarInverse.ssp over
    ``fmus`` ({FMU name: path}), packed with ssp/make_ssp.py once per run."""
    import ssp_packages as sp
    folder = built_once(tmp_path_factory, key, lambda path: sp.build(path, fmus))
    return {name: folder / f"{name}.ssp" for name in ("LumbarTraining", "LumbarInverse")}


@pytest.fixture(scope="session")
def python_ssp(tmp_path_factory, fmu_path, trainer_path, controller_path):
    """The project's two SSP packages over the Python FMUs (``fmu_path`` and
    its siblings), read-only."""
    return _packages(tmp_path_factory, "ssp/python", {
        "LumbarExtensor": fmu_path, "TrainerDevice": trainer_path,
        "ActivationController": controller_path})


@pytest.fixture(scope="session")
def native_ssp(tmp_path_factory, native_fmu_path, native_trainer_path, native_controller_path):
    """The same over the native FMUs, as ``build_fmu.py --native`` writes
    dist/native/LumbarTraining.ssp and dist/native/LumbarInverse.ssp."""
    return _packages(tmp_path_factory, "ssp/native", {
        "LumbarExtensor": native_fmu_path, "TrainerDevice": native_trainer_path,
        "ActivationController": native_controller_path})


@pytest.fixture(scope="session")
def session(native_fmu_path):
    """One extracted FMU and one instance for the whole test session: the
    native LumbarExtensor, nrm's default kind (held equal to the Python FMU
    by tests/test_native_fmu.py). A test module about the Python FMU
    itself overrides it with :func:`python_session`."""
    s = FmuSession(native_fmu_path, instance_name="tests")
    yield s
    s.close()


@pytest.fixture(scope="session")
def python_session(fmu_path):
    """One extracted Python LumbarExtensor FMU and one instance for the
    whole test session."""
    s = FmuSession(fmu_path, instance_name="tests-python")
    yield s
    s.close()


@pytest.fixture(scope="session")
def comma_locale(tmp_path_factory):
    """LOCPATH of a de_DE.UTF-8 locale (decimal comma) compiled by localedef
    once per test run for all workers; skips where it cannot be compiled
    (no localedef, or no glibc locale sources: Debian package locales)."""
    import shutil
    import subprocess

    def make(folder):
        folder.mkdir(exist_ok=True)
        localedef = shutil.which("localedef")
        if localedef is None or not os.path.exists("/usr/share/i18n/locales/de_DE"):
            (folder / "compiled.txt").write_text("no")
            return
        run = subprocess.run([localedef, "-i", "de_DE", "-f", "UTF-8",
                              str(folder / "de_DE.UTF-8")], capture_output=True, text=True)
        # localedef with its sources must work: its failure is the test's.
        (folder / "compiled.txt").write_text("yes" if run.returncode == 0 else
                                             f"failed: {run.stderr.strip()}")

    folder = built_once(tmp_path_factory, "locale", make)
    said = (folder / "compiled.txt").read_text()
    if said == "no":
        pytest.skip("needs localedef and the de_DE locale source (glibc's locales data, "
                    "Debian package locales)")
    assert said == "yes", f"localedef de_DE.UTF-8 {said}"
    return folder


def _set_environment(new):
    """Set the variables ``new`` (None: unset); return their old values."""
    old = {name: os.environ.get(name) for name in new}
    for name, value in new.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
    return old


@pytest.fixture(scope="session", autouse=True)
def use_test_fmu(fmu_dir, native_dir, native_fmu_path):
    """Make nrm's own FMU lookup (CLI, shared session, ``nrm.fmi.cache.fmu_path``
    for every FMU) use the test builds: the native FMUs, nrm's default kind
    (held equal to the Python FMUs by tests/test_native_fmu.py and
    tests/test_native_trainer_controller.py; tests/test_fmu_kinds.py runs
    every command on both kinds). ``NRM_FMU_DIR`` holds both kinds, laid
    out as dist/, so an explicit ``fmu_kind="python"`` finds the Python
    build; tests about the Python FMU use :func:`python_fmu_kind`."""
    old = _set_environment({"NRM_FMU": str(native_fmu_path), "NRM_FMU_DIR": str(fmu_dir),
                            "NRM_FMU_KIND": "native"})
    yield
    _set_environment(old)


@pytest.fixture()
def python_fmu_kind(fmu_path):
    """For one test: nrm's own FMU lookup gives the Python FMUs (the test
    builds), as ``NRM_FMU_KIND=python`` does. For a module about the
    Python FMU: ``pytestmark = pytest.mark.usefixtures("python_fmu_kind")``
    with ``session`` overridden by ``python_session``."""
    old = _set_environment({"NRM_FMU": str(fmu_path), "NRM_FMU_KIND": "python"})
    yield
    _set_environment(old)
