"""Checks that guard the restructuring of the FMU sources and of the
recording modules against what a move can silently break.

* The native C models read their numeric constants from headers generated
  from the Python models' module constants (``nrm/fmi/native_gen.py``): a
  constant moved to another Python module disappears from the header and
  the C build fails. Checked here without a compiler, for every model.
* The arithmetic of the Python FMU's eq. (17) stage and the trunk's
  acceleration is checked against the formulas written out here (the
  native twin is compiled from the same formulas, bit for bit).
* No private name is used through an imported module, and no function is
  over 120 lines nor any file over 900 (the developers' guide).
* Artefacts after the release (a 3-sample spike) move neither the release
  nor split the contraction; the batch checks its recording options up
  front and a resume refuses other recording options.
"""

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

_GENERATED = r"""
import json, re, sys
from pathlib import Path
from nrm.fmi import native_gen
from nrm.fmi.native_build import NATIVE_MODELS, SHARED_SOURCES, SOURCE_DIR
out = {}
limits = native_gen.limits_header()
for name, spec in NATIVE_MODELS.items():
    head, body = native_gen.vars_files(name, spec.table_module, "guid")
    defined = set(re.findall(r"#define\s+(\w+)", limits + head + body))
    used = set()
    for rel in tuple(SHARED_SOURCES) + tuple(spec.sources):
        text = (SOURCE_DIR / rel).read_text(encoding="utf-8")
        text = re.sub(r"/\*.*?\*/|//[^\n]*", " ", text, flags=re.S)   # not in comments
        used |= set(re.findall(r"\b((?:MODEL|COMMON)_[A-Z0-9_]+)\b", text))
        defined |= set(re.findall(r"#define\s+(\w+)", text))
    for h in SOURCE_DIR.rglob("*.h"):
        defined |= set(re.findall(r"#define\s+(\w+)", h.read_text(encoding="utf-8")))
    out[name] = sorted(used - defined)
print(json.dumps(out))
"""


def test_every_constant_the_c_models_use_is_generated_from_the_python_model():
    """A MODEL_/COMMON_ constant used by a C model (e.g. MODEL_INT_MAX in
    nrm_lumbar_model.c's state check) must come out of the generated
    headers: moving INT_MAX from nrm_lumbar_model.py to another module
    breaks the native build with 'MODEL_INT_MAX undeclared'."""
    result = subprocess.run([sys.executable, "-c", _GENERATED], capture_output=True,
                            text=True, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-2000:]
    missing = json.loads(result.stdout)
    assert missing == {name: [] for name in missing}, missing


_ARITH = r"""
import json, math, random, sys
from nrm.fmi.native_gen import _import
phys = _import("nrm_lumbar_physics")
rng = random.Random(19)
bad = []
for _ in range(20000):
    fit = rng.uniform(0.05, 1.0)
    F = rng.uniform(-0.2, 1.5) * fit
    fm, Tf, Tr = rng.uniform(0.05, 0.7), rng.uniform(1.0, 40.0), rng.uniform(10.0, 400.0)
    a = F / fit
    a = 1.0 if a > 1.0 else (0.0 if a < 0.0 else a)
    want = (fm - fit) * a / Tf + (1.0 - fit) * (1.0 - a) / Tr
    got = phys.inverse_fitness_rate(fit, F, fm, Tf, Tr)
    if got != want and not (math.isnan(got) and math.isnan(want)):
        bad.append(("eq17", fit, F, got, want))
    M, R, E, th = (rng.uniform(-300, 300), rng.uniform(-300, 300), rng.uniform(-50, 50),
                   rng.uniform(0.5, 20.0))
    if phys.trunk_acceleration(M, R, E, th) != (M - R - E) / th:
        bad.append(("eq10", M, R, E, th))
    if phys.trunk_acceleration(M, R, 0.0, th) != (M - R) / th:
        bad.append(("eq10-0", M, R, th))
print(json.dumps(bad[:5]))
"""


def test_eq17_stage_and_trunk_acceleration_keep_the_written_out_arithmetic():
    """Eq. (17)'s stage (a = F/fit held in [0, 1], then eq. 6) and eqs.
    (1)/(10) bit for bit as the formulas the C twin writes out."""
    result = subprocess.run([sys.executable, "-c", _ARITH], capture_output=True,
                            text=True, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-2000:]
    assert json.loads(result.stdout) == []


def _private_attribute_uses(root=ROOT / "nrm"):
    """(file, line, module, name) for ``alias._name`` where ``alias`` is an
    imported nrm module: a private name used across modules that
    ``from M import _name`` checks do not see."""
    import ast

    found = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("nrm.") and a.asname:
                        aliases[a.asname] = a.name
            elif isinstance(node, ast.ImportFrom) and node.module and (
                    node.module == "nrm" or node.module.startswith("nrm.")):
                for a in node.names:
                    target = f"{node.module}.{a.name}"
                    if (root.parent / (target.replace(".", "/") + ".py")).exists():
                        aliases[a.asname or a.name] = target
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                found.append((path.relative_to(root.parent).as_posix(), node.lineno,
                              aliases[node.value.id], node.attr))
    return found


def test_no_private_name_is_used_through_an_imported_module():
    """``_build._write_archive`` in nrm/fmi/native_build.py outlived the
    rename to ``write_archive``: every native build fails with
    AttributeError, and the layer test, which reads only ``from M import
    _x``, let it through."""
    assert _private_attribute_uses() == []


# --- artefacts after the release (issue 18: artefacts never move the onset or
# the release, and never split a contraction) -------------------------------

@pytest.mark.parametrize("pre", [2.0, 0.0], ids=["baseline-before", "triggered"])
@pytest.mark.parametrize("after", [0.3, 0.8], ids=["0.3s-after", "0.8s-after"])
def test_a_spike_after_the_release_does_not_move_the_release(pre, after):
    """A 3-sample spike (+200/+300/+150 N.m, the issue's artefact) in the
    rest after the release is read as the end of the contraction: the
    release moves to the spike (0.3-0.8 s late), with no note, and the
    relaxation to rest is fitted as contraction."""
    sys.path.insert(0, str(ROOT / "tests"))
    from clinic_recordings import recording
    from nrm.experiments.detection import detect_contraction
    from nrm.experiments.recording_files import RawRecording

    t, m, onset, release = recording(seed=3, pre=pre, post=3.0,
                                     spikes=((25.0 + after, (200.0, 300.0, 150.0)),))
    c = detect_contraction(RawRecording(t, m, "spike_after_release.csv"))
    assert abs(c.release - release) < 0.05, (c.release, release)


def test_a_spike_in_the_rest_after_the_release_does_not_make_two_contractions():
    """1.5 s after the release the same spike gives '2 contractions found'
    and the file is refused (the issue's 'a 3-sample spike in the baseline
    gives 2 contractions found', in the baseline after the release)."""
    sys.path.insert(0, str(ROOT / "tests"))
    from clinic_recordings import recording
    from nrm.experiments.detection import detect_contraction
    from nrm.experiments.recording_files import RawRecording

    t, m, onset, release = recording(seed=3, pre=2.0, post=3.0,
                                     spikes=((26.5, (200.0, 300.0, 150.0)),))
    c = detect_contraction(RawRecording(t, m, "spike_in_rest.csv"))
    assert abs(c.release - release) < 0.05, (c.release, release)


# --- the batch's recording options (issue 18, point 5) ---------------------

def _cohort_with_recordings(tmp_path):
    sys.path.insert(0, str(ROOT / "tests"))
    from clinic_recordings import recording, write

    for name, kw in (("p1.csv", {}), ("p2.csv", {"second": (30.0, 10.0)})):
        t, m, _, _ = recording(seed=1, **kw)
        write(tmp_path / name, t, m)
    cohort = tmp_path / "cohort.csv"
    cohort.write_text("id,M_max,T_fat,fit_min,shoulder_height,body_mass,mvc_csv\n"
                      "p1,,,,0.68,70,p1.csv\np2,,,,0.68,70,p2.csv\n")
    return cohort


@pytest.mark.parametrize("options, name", [({"contraction": 0}, "contraction"),
                                           ({"filter_hz": -1.0}, "filter_hz"),
                                           ({"contraction": "2"}, "contraction")])
def test_run_batch_refuses_a_bad_recording_option_up_front(tmp_path, options, name):
    """API rule: a ValueError naming the argument and its range. Today the
    batch runs and every recording's row becomes the same error row."""
    from nrm import run_batch

    cohort = _cohort_with_recordings(tmp_path)
    with pytest.raises(ValueError, match=name):
        run_batch(str(cohort), reps=10, method="closed-form", workers=0,
                  recording_options=options)


def test_resume_with_other_recording_options_is_refused(tmp_path):
    """'--resume: same cohort and options': rows fitted on contraction 1
    must not be continued as if fitted on contraction 2."""
    from nrm import run_batch

    cohort = _cohort_with_recordings(tmp_path)
    out = tmp_path / "results.csv"
    run_batch(str(cohort), reps=10, method="closed-form", workers=0, output=str(out),
              recording_options={"contraction": 1})
    with pytest.raises(ValueError):
        run_batch(str(cohort), reps=10, method="closed-form", workers=0, output=str(out),
                  resume=True, recording_options={"contraction": 2})


def test_no_function_over_120_lines_and_no_file_over_900():
    """The developers' guide's size rule, over nrm/ and fmu_src/ (run_batch
    grew back to 136 lines when the recording options joined the split batch)."""
    import ast

    long_functions, long_files = [], []
    for folder in ("nrm", "fmu_src"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            if text.count("\n") > 900:
                long_files.append((path.name, text.count("\n")))
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    length = node.end_lineno - node.lineno + 1
                    if length > 120:
                        long_functions.append((path.name, node.name, length))
    assert (long_functions, long_files) == ([], [])
