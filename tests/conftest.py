"""Shared fixtures: the FMUs are built once per test session, in subprocesses,
into one temporary folder (``NRM_FMU_DIR`` points there for the session)."""

import pytest

from nrm.fmi.build import build_in_subprocess
from nrm.fmi.session import FmuSession


@pytest.fixture(scope="session")
def fmu_path(tmp_path_factory):
    """dist-like FMU built from the working tree into a temporary folder."""
    return build_in_subprocess(tmp_path_factory.mktemp("fmu") / "LumbarExtensor.fmu")


@pytest.fixture(scope="session")
def trainer_path(fmu_path):
    """TrainerDevice.fmu built from the working tree beside ``fmu_path``."""
    return build_in_subprocess(fmu_path.parent / "TrainerDevice.fmu", name="TrainerDevice")


@pytest.fixture(scope="session")
def controller_path(fmu_path):
    """ActivationController.fmu built from the working tree beside ``fmu_path``."""
    return build_in_subprocess(fmu_path.parent / "ActivationController.fmu",
                               name="ActivationController")


@pytest.fixture(scope="session")
def native_fmu_path(fmu_path):
    """The native (C) LumbarExtensor.fmu built from the working tree, with
    ``fmu_path`` as its Python twin (``python build_fmu.py --native``)."""
    from nrm.fmi.native_build import build_native_in_subprocess
    return build_native_in_subprocess(fmu_path.parent / "native" / "LumbarExtensor.fmu",
                                      "LumbarExtensor", twin=fmu_path)


@pytest.fixture(scope="session")
def native_trainer_path(native_fmu_path, trainer_path):
    """The native TrainerDevice.fmu beside ``native_fmu_path``, with
    ``trainer_path`` as its Python twin."""
    from nrm.fmi.native_build import build_native_in_subprocess
    return build_native_in_subprocess(native_fmu_path.parent / "TrainerDevice.fmu",
                                      "TrainerDevice", twin=trainer_path)


@pytest.fixture(scope="session")
def native_controller_path(native_fmu_path, controller_path):
    """The native ActivationController.fmu beside ``native_fmu_path``, with
    ``controller_path`` as its Python twin."""
    from nrm.fmi.native_build import build_native_in_subprocess
    return build_native_in_subprocess(native_fmu_path.parent / "ActivationController.fmu",
                                      "ActivationController", twin=controller_path)


@pytest.fixture(scope="session")
def native_dir(native_fmu_path, native_trainer_path, native_controller_path):
    """``native/`` beside ``fmu_path`` with the three native FMUs, laid out
    as ``build_fmu.py --native`` lays out dist/ (for NRM_FMU_DIR)."""
    return native_fmu_path.parent


@pytest.fixture(scope="session")
def native3_dir(fmu_path, trainer_path, controller_path):
    """The FMI 3.0 co-simulation and the Model Exchange (FMI 2.0 and 3.0)
    native FMUs built from the working tree, once per session: the folder
    holding ``fmi3/``, ``me/`` and ``fmi3/me/`` as ``build_fmu.py --native``
    writes them."""
    from nrm.fmi.native_fmi3 import build_in_subprocess as build3
    out = fmu_path.parent / "native3"
    build3(out, twins={"LumbarExtensor": fmu_path, "TrainerDevice": trainer_path,
                       "ActivationController": controller_path})
    return out


@pytest.fixture(scope="session")
def session(fmu_path):
    """One extracted FMU and one instance for the whole test session."""
    s = FmuSession(fmu_path, instance_name="tests")
    yield s
    s.close()


@pytest.fixture(scope="session", autouse=True)
def use_test_fmu(fmu_path, trainer_path, controller_path):
    """Make nrm's own FMU lookup (CLI, shared session, ``nrm.fmi.cache.fmu_path``
    for every FMU) use the test builds: the Python FMUs, which the tests
    were written against (tests/test_fmu_kinds.py runs every command on
    both kinds, and the native FMUs are held equal to these)."""
    import os
    new = {"NRM_FMU": str(fmu_path), "NRM_FMU_DIR": str(fmu_path.parent),
           "NRM_FMU_KIND": "python"}
    old = {name: os.environ.get(name) for name in new}
    os.environ.update(new)
    yield
    for name, value in old.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
