"""Shared fixtures: the FMU is built once per test session, in a subprocess."""

import pytest

from nrm.fmu_build import build_in_subprocess
from nrm.session import FmuSession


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
