"""A partner's machine: the FMU in a fresh virtual environment with only fmpy.

No nrm, no scipy, no pythonfmu installed: ``python -m venv`` (without pip)
holding fmpy and the distributions it requires, nothing else -- the very
ones of this test environment, linked into the new venv's site-packages
(once per test session; the partner's ``pip install fmpy`` resolves to the
same releases, and no index is needed) -- and the FMU copied there and run
with plain ``fmpy.simulate_fmu`` in a subprocess of that environment's
Python, isolated (``-I``: no PYTHONPATH, no user site, not the current
folder). The subprocess reports its ``sys.modules`` after the run and where
each module was loaded from: no nrm or scipy, and the only pythonfmu (like
the model's modules) is the one shipped in the FMU's resources, under the
folder fmpy extracted the FMU to (its TMPDIR).
"""

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from reference import inverse_reference

FORBIDDEN = ("nrm", "scipy", "pythonfmu", "fmu_src")


def _clean_env(**extra):
    """The environment without anything that points Python at this project."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PYTHON", "NRM_")) and k not in ("VIRTUAL_ENV", "LD_PRELOAD")}
    env.update(extra)
    return env


def _requirements(name):
    """The distributions ``name`` needs on this machine (itself included,
    extras left out), as installed here: ``{normalised name: Distribution}``."""
    from importlib.metadata import distribution
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name
    found, todo = {}, [name]
    while todo:
        dist = distribution(todo.pop())
        key = canonicalize_name(dist.metadata["Name"])
        if key in found:
            continue
        found[key] = dist
        for text in dist.requires or []:
            req = Requirement(text)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return found


@pytest.fixture(scope="session")
def partner_python(tmp_path_factory):
    """Python of a fresh venv with fmpy (and its own dependencies) only."""
    folder = tmp_path_factory.mktemp("partner")
    venv = folder / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   capture_output=True, env=_clean_env(), timeout=300)
    python = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    site = Path(subprocess.run(
        [str(python), "-I", "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True, capture_output=True, text=True, env=_clean_env()).stdout.strip())
    dists = _requirements("fmpy")
    assert not set(dists) & set(FORBIDDEN), sorted(dists)
    for dist in dists.values():
        # each top-level package, module and .dist-info folder of the distribution
        tops = {f.parts[0] for f in dist.files} - {"..", "__pycache__"}
        for top in sorted(tops):
            if not (site / top).exists():
                (site / top).symlink_to(Path(dist.locate_file(top)).resolve())
    return python


# argv: FMU, JSON of simulate_fmu's keyword arguments, result file.
PARTNER = textwrap.dedent("""
    import importlib.util, json, sys, tempfile

    absent = {name: importlib.util.find_spec(name) is None
              for name in ("nrm", "scipy", "pythonfmu", "fmu_src")}
    import numpy as np
    import fmpy
    from fmpy import simulate_fmu

    result = simulate_fmu(sys.argv[1], **json.loads(sys.argv[2]))
    files = {name: getattr(module, "__file__", None)
             for name, module in list(sys.modules.items())}
    json.dump({
        "absent_before": absent,
        "imported": sorted(files),
        "files": files,
        "tmp": tempfile.gettempdir(),
        "fmpy": fmpy.__version__,
        "columns": {name: result[name].tolist() for name in result.dtype.names},
    }, open(sys.argv[3], "w"))
""")


def _simulate(partner_python, fmu_path, tmp_path, **kwargs):
    (tmp_path / "extract").mkdir()
    fmu = tmp_path / "LumbarExtensor.fmu"
    shutil.copy(fmu_path, fmu)
    script = tmp_path / "partner.py"
    script.write_text(PARTNER)
    out = tmp_path / "result.json"
    run = subprocess.run([str(partner_python), "-I", str(script), str(fmu), json.dumps(kwargs),
                          str(out)], capture_output=True, text=True, cwd=tmp_path, timeout=300,
                         env=_clean_env(TMPDIR=str(tmp_path / "extract")))
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(out.read_text())
    _check_modules(result, tmp_path / "extract")
    return result


def _check_modules(result, extract_root):
    # The venv has none of them ...
    assert all(result["absent_before"].values()), result["absent_before"]
    # ... none came in from outside the FMU ...
    assert Path(result["tmp"]).resolve() == extract_root.resolve()
    seen = [n for n in result["imported"] if n.split(".")[0] in FORBIDDEN]
    assert not [n for n in seen if n.split(".")[0] != "pythonfmu"], seen
    # ... and pythonfmu (and the model) ran from the FMU's resources, where
    # fmpy extracted it.
    # The FMU's own modules, its pythonfmu too, are private to its build:
    # _nrm_fmu_<hash>.<name>; none stays under its plain name.
    plain = {n: n.split(".", 1)[1] if n.startswith("_nrm_fmu_") else n
             for n in result["imported"]}
    shipped = [n for n in result["imported"]
               if plain[n].split(".")[0] == "pythonfmu" or plain[n].startswith("nrm_lumbar_")]
    assert {"pythonfmu", "nrm_lumbar_model"} <= {plain[n] for n in shipped}, \
        result["imported"]
    assert all(n.startswith("_nrm_fmu_") for n in shipped), shipped
    for name in shipped:
        path = Path(result["files"][name]).resolve()
        assert path.is_relative_to(extract_root.resolve()), (name, str(path))
        assert "resources" in path.relative_to(extract_root.resolve()).parts, (name, str(path))


def test_partner_dynamic_mode(partner_python, fmu_path, tmp_path):
    result = _simulate(partner_python, fmu_path, tmp_path, stop_time=10.0, output_interval=0.01,
                       start_values={"mode": 1, "a": 0.5, "m": 20.0},
                       output=["phi", "omega", "fit", "M_m"])
    cols = {k: np.asarray(v) for k, v in result["columns"].items()}
    assert len(cols["time"]) == 1001 and cols["time"][-1] == pytest.approx(10.0)
    for name in ("phi", "omega", "fit", "M_m"):
        assert np.all(np.isfinite(cols[name])), name
    fit = cols["fit"]
    assert fit[0] == 1.0 and fit[-1] < fit[0] and np.all(np.diff(fit) <= 0)
    assert np.all((fit > 0) & (fit <= 1))


def test_partner_inverse_mode_person2(partner_python, fmu_path, tmp_path):
    result = _simulate(partner_python, fmu_path, tmp_path, stop_time=48.0, output_interval=0.05,
                       start_values={"mode": 3, "m": 39.0},
                       output=["reps", "t_exhausted", "exhausted", "fit", "a_req"])
    cols = result["columns"]
    assert len(cols["time"]) == 961 and cols["time"][-1] == pytest.approx(48.0)
    assert cols["reps"][-1] == 10
    assert cols["exhausted"][-1] is True
    assert cols["t_exhausted"][-1] == pytest.approx(42.98, abs=5e-3)
    # The independent scipy integration of the test suite (tests/reference.py).
    assert cols["t_exhausted"][-1] == pytest.approx(inverse_reference(39.0, 48.0)["t_exh"],
                                                    abs=1e-3)
    assert all(np.isfinite(cols["fit"])) and all(np.isfinite(cols["a_req"]))
