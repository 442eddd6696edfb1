"""What the SSP test files share: the packages over the native FMUs, the
MVC recording the export reads, and ``nrm`` called in-process."""

import re

import pytest

from nrm.experiments.mvc import emulate_mvc
from nrm.frontends.cli import main
from nrm.subject import PERSON2

import ssp_packages as sp


@pytest.fixture(scope="module")
def fmu_map(native_fmu_path, native_trainer_path, native_controller_path):
    """The packages hold the native FMUs, nrm's default kind (the packages
    over the Python FMUs: tests/test_ssp_engines.py)."""
    return sp.fmus(native_fmu_path, native_trainer_path, native_controller_path)


@pytest.fixture(scope="module")
def packages(native_ssp):
    """The two packages over ``fmu_map``, packed once per run (read-only)."""
    return native_ssp


@pytest.fixture(scope="module")
def training(packages):
    return packages["LumbarTraining"]


@pytest.fixture(scope="module")
def inverse(packages):
    return packages["LumbarInverse"]


@pytest.fixture(scope="module")
def mvc_csv(tmp_path_factory, session):
    path = tmp_path_factory.mktemp("mvc") / "mvc.csv"
    emulate_mvc(PERSON2, session=session).to_csv(path)
    return path


def cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def ssv_text(package, stem):
    return sp.entries(package)[f"resources/{stem}.ssv"].decode()


def with_value(text, name, value):
    """``.ssv`` text with parameter ``name``'s value replaced."""
    pattern = rf'(<ssv:Parameter name="{re.escape(name)}">\s*<ssv:\w+ value=")[^"]*'
    new, n = re.subn(pattern, lambda m: m.group(1) + value, text)
    assert n == 1, name
    return new


def value_of(text, name):
    m = re.search(rf'<ssv:Parameter name="{re.escape(name)}">\s*<ssv:\w+ value="([^"]*)"', text)
    return m.group(1)
