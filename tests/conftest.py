"""Shared fixtures: the FMU is built once per test session, in a subprocess."""

import pytest

from nrm.fmi.build import build_in_subprocess
from nrm.fmi.session import FmuSession


@pytest.fixture(scope="session")
def fmu_path(tmp_path_factory):
    """dist-like FMU built from the working tree into a temporary folder."""
    return build_in_subprocess(tmp_path_factory.mktemp("fmu") / "LumbarExtensor.fmu")


@pytest.fixture(scope="session")
def session(fmu_path):
    """One extracted FMU and one instance for the whole test session."""
    s = FmuSession(fmu_path, instance_name="tests")
    yield s
    s.close()


@pytest.fixture(scope="session", autouse=True)
def use_test_fmu(fmu_path):
    """Make nrm's own FMU lookup (CLI, shared session) use the test build."""
    import os
    old = os.environ.get("NRM_FMU")
    os.environ["NRM_FMU"] = str(fmu_path)
    yield
    if old is None:
        os.environ.pop("NRM_FMU", None)
    else:
        os.environ["NRM_FMU"] = old
