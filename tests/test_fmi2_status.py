"""fmi2GetStatus and its variants (fmu_src/native/fmi2_common.c, shared by
the native co-simulation FMUs and the Python FMUs' bridge) tell a live
instance from any other pointer exactly as the other FMI functions do:
registered *and* carrying the API's magic. An instance registered but not
yet live (magic not yet set, or already cleared), one of another API, an
unknown pointer or NULL gets fmi2Error; a live one fmi2Discard (no
asynchronous step to report on) and fmi2GetBooleanStatus(fmi2Terminated)
fmi2OK.

The real fmi2_common.c and nrm_registry.c are compiled with a small C
program (``c_host/status_probe.c``) in the place of the API file, since a
built FMU offers no way to hold a pointer in those states from outside.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import fmpy
import pytest

from fmpy.fmi2 import fmi2Discard, fmi2Error, fmi2OK

HERE = Path(__file__).parent
NATIVE = HERE.parent / "fmu_src" / "native"
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux build")


@pytest.fixture(scope="module")
def statuses(tmp_path_factory):
    """{pointer kind: (GetStatus, GetRealStatus, GetIntegerStatus,
    GetBooleanStatus(fmi2Terminated), GetStringStatus)}."""
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        pytest.skip("needs a C compiler")
    probe = tmp_path_factory.mktemp("status_probe") / "probe"
    subprocess.run([cc, "-O1", "-Wall", "-Werror", "-std=c99",
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", f"-I{NATIVE}",
                    str(HERE / "c_host" / "status_probe.c"), str(NATIVE / "fmi2_common.c"),
                    str(NATIVE / "nrm_registry.c"), "-o", str(probe), "-pthread"],
                   check=True)
    out = subprocess.run([str(probe)], capture_output=True, text=True, check=True).stdout
    return {name: tuple(map(int, rest)) for name, *rest in
            (line.split() for line in out.splitlines())}


def test_a_live_instance_has_no_asynchronous_status(statuses):
    assert statuses["live"] == (fmi2Discard, fmi2Discard, fmi2Discard, fmi2OK, fmi2Discard)


@pytest.mark.parametrize("kind", ["not-yet-live", "foreign", "unregistered", "null",
                                  "removed"])
def test_any_other_pointer_gets_fmi2Error(statuses, kind):
    assert statuses[kind] == (fmi2Error,) * 5
