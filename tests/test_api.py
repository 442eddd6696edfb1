"""``import nrm`` offers the main API by name, loaded lazily (PEP 562): the
names are the objects of their modules, and neither ``import nrm`` nor
``nrm --help`` imports numpy (checked in a fresh interpreter)."""

import importlib
import json
import subprocess
import sys

import pytest

import nrm

HEAVY = ("numpy", "scipy", "fmpy", "dask", "distributed", "matplotlib")

PROBE = """
import json, sys
{code}
print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {heavy!r})))
"""


def _heavy_after(code):
    out = subprocess.run([sys.executable, "-c", PROBE.format(code=code, heavy=HEAVY)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("name", ["predict", "Subject", "simulated_nrm", "closed_form_nrm",
                                  "fit_mvc", "run_batch", "virtual_nrm", "prescribe"])
def test_the_main_api_is_offered_by_name(name):
    assert name in nrm.__all__ and name in dir(nrm)
    assert getattr(nrm, name) is getattr(importlib.import_module(nrm.API[name]), name)


def test_every_name_of_the_api_resolves():
    for name, module in nrm.API.items():
        assert getattr(nrm, name) is getattr(importlib.import_module(module), name), name


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'predikt'"):
        nrm.predikt


def test_import_nrm_imports_nothing_heavy():
    assert _heavy_after("import nrm\nnrm.__version__") == []


def test_nrm_help_imports_nothing_heavy():
    code = ("from nrm.frontends.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass")
    assert _heavy_after(code) == []


def test_using_a_name_loads_its_module():
    """The probe can fail: the first use of an API name does import numpy."""
    assert "numpy" in _heavy_after("import nrm\nnrm.closed_form_nrm")
