"""The one table of allowed values feeds the FMUs, their documentation,
Subject, the MVC fit and the command line: each is compared with the
table itself (``fmu_src/common/nrm_limits.py``), never with a copy."""

import html
import math
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from nrm.frontends.cli import main
from nrm.limits import LIMITS, SUBJECT_FIELDS, limit
from nrm.subject import OVERRIDE_KEYS, Subject

ROOT = Path(__file__).resolve().parent.parent
#: Per FMU: the variables whose ranges come from the table (the LumbarExtensor:
#: every parameter and input the table has; the others: what they share).
SHARED = {
    "trainer": {"m_stack", "r0", "cam_slope", "cam_curvature", "g", "phi_min", "phi_max",
                "F_coulomb", "c_visc", "Theta_lever"},
    "controller": {"A0", "A1", "Omega", "M_max", "fit_min", "T_fat", "T_rec", "fl_bar",
                   "fv_bar"},
}


def _declared(fmu):
    """``{name: (causality, min, max, Real start)}`` from the FMU's modelDescription.xml."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    out = {}
    for sv in root.find("ModelVariables"):
        typed = sv[0]
        lo, hi = typed.get("min"), typed.get("max")
        start = typed.get("start") if typed.tag == "Real" else None
        out[sv.get("name")] = (sv.get("causality"), lo and float(lo), hi and float(hi),
                               start and float(start))
    return out


def _expected(entry):
    """The min/max an FMU must declare for ``entry``: an open bound as the
    nearest double inside, a zero_ok entry from 0."""
    lo = 0.0 if entry.zero_ok else entry.lo
    if entry.open_lo and not entry.zero_ok:
        lo = math.nextafter(lo, math.inf)
    hi = math.nextafter(entry.hi, -math.inf) if entry.open_hi else entry.hi
    return lo, hi


@pytest.mark.parametrize("which", ["lumbar", "trainer", "controller"])
def test_model_description_ranges_are_the_table(which, fmu_path, trainer_path,
                                                 controller_path):
    fmu = {"lumbar": fmu_path, "trainer": trainer_path, "controller": controller_path}[which]
    declared = _declared(fmu)
    if which == "lumbar":
        names = {n for n, v in declared.items()
                 if v[0] in ("parameter", "input") and n in LIMITS}
        # every Real parameter and input of the LumbarExtensor is in the table
        reals = {n for n, v in declared.items() if v[0] in ("parameter", "input") and v[1] is not None and n != "mode"}
        assert reals == names
        assert len(names) >= 30
    else:
        names = SHARED[which]
    for name in sorted(names):
        _, lo, hi, start = declared[name]
        assert (lo, hi) == _expected(limit(name)), name
        if which == "lumbar":
            assert start == limit(name).default, name


@pytest.mark.parametrize("which", ["lumbar", "trainer", "controller"])
def test_declared_ranges_read_as_the_table_states_them(which, fmu_path, trainer_path,
                                                       controller_path):
    """An FMU's declared min/max, printed in a message (nrm ssp, device
    study), read as the table's text: fit_min's min="5e-324" is "(0", not
    4.94066e-324; a missing bound is inf, not None."""
    from nrm.fmi.bounds import range_text
    fmu = {"lumbar": fmu_path, "trainer": trainer_path, "controller": controller_path}[which]
    declared = _declared(fmu)
    names = SHARED.get(which) or {n for n, v in declared.items()
                                  if v[0] in ("parameter", "input") and n in LIMITS}
    opened = 0
    for name in sorted(names):
        entry = limit(name)
        if entry.zero_ok or entry.integer:
            continue
        _, lo, hi, _ = declared[name]
        assert range_text(lo, hi) == entry.allowed(with_unit=False), name
        opened += entry.open_lo or entry.open_hi
    assert opened >= 1
    assert range_text(None, None, "kg") == "(-inf, inf) kg"
    assert range_text(0.0, None) == "[0, inf)"


def test_the_fmu_refuses_just_outside_the_table_and_takes_its_bound(session):
    """M_max's lower bound moved to the table's 1 N.m: the FMU itself uses it."""
    from nrm.fmi.session import FmuError
    session.final({"mode": 3, "M_max": limit("M_max").lo}, 4.0, ["a_peak"])
    with pytest.raises(FmuError, match=re.escape("allowed: [1, 5000] N.m")):
        session.final({"mode": 3, "M_max": 0.999}, 4.0, ["a_peak"])


def test_generated_documentation_is_up_to_date():
    """tools/make_limits_docs.py --check: the FMUs' README tables and
    docs/limits.md equal what the table generates."""
    run = subprocess.run([sys.executable, str(ROOT / "tools" / "make_limits_docs.py"),
                          "--check"], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr


def _doc_rows(text):
    """``{name: allowed}`` of the generated table in a README."""
    section = text.split("<!-- limits:begin -->")[1].split("<!-- limits:end -->")[0]
    rows = {}
    for line in section.strip().splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        rows[cells[0]] = cells[4]
    return rows


@pytest.mark.parametrize("which", ["lumbar", "trainer", "controller"])
def test_fmu_documentation_shows_the_table(which, fmu_path, trainer_path, controller_path):
    """The README and index.html shipped in each FMU give every table
    quantity's allowed range as the table writes it."""
    fmu = {"lumbar": fmu_path, "trainer": trainer_path, "controller": controller_path}[which]
    with zipfile.ZipFile(fmu) as z:
        readme = z.read("documentation/README.md").decode()
        page = z.read("documentation/index.html").decode()
    rows = _doc_rows(readme)
    names = set(rows) & set(LIMITS) if which == "lumbar" else SHARED[which]
    assert len(names) >= (30 if which == "lumbar" else 9)
    cells = {}
    for tr in re.findall(r"<tr>(.*?)</tr>", page):
        tds = [html.unescape(t) for t in re.findall(r"<td>(.*?)</td>", tr)]
        if tds:
            cells[tds[0]] = tds[5]
    for name in names:
        allowed = limit(name).allowed(with_unit=False)
        assert rows[name] == allowed, name
        assert cells[name] == allowed, name
        if limit(name).plausible and which == "lumbar":
            assert limit(name).plausible_text() in readme


def test_mvc_fit_box_is_the_tables_and_inside_the_fmus():
    from nrm.experiments.mvc import BOUNDS
    for name, (lo, hi) in BOUNDS.items():
        fit = limit(f"fit_{name}")
        assert (lo, hi) == (fit.lo, fit.hi)
        assert limit(name).contains(lo) and limit(name).contains(hi), name


@pytest.mark.parametrize("attr", sorted(SUBJECT_FIELDS))
def test_subject_fields_follow_the_table(attr):
    entry = limit(SUBJECT_FIELDS[attr])
    base = dict(M_max=120.0, T_fat=7.0, fit_min=0.58)
    inside_lo = entry.lo if not entry.open_lo else math.nextafter(entry.lo, math.inf)
    inside_hi = entry.hi if not entry.open_hi else math.nextafter(entry.hi, -math.inf)
    for ok in (inside_lo, inside_hi):
        assert getattr(Subject(**dict(base, **{attr: ok})), attr) == ok
    for bad in (math.nextafter(inside_lo, -math.inf), math.nextafter(inside_hi, math.inf)):
        with pytest.raises(ValueError, match=re.escape(f"allowed: {entry.allowed()}")):
            Subject(**dict(base, **{attr: bad}))


@pytest.mark.parametrize("key", [k for k in OVERRIDE_KEYS if k in LIMITS])
def test_overrides_follow_the_table(key):
    entry = limit(key)
    hi = entry.hi if not entry.open_hi else math.nextafter(entry.hi, -math.inf)
    assert Subject(120.0, 7.0, 0.58, overrides={key: hi}).overrides[key] == hi
    with pytest.raises(ValueError, match=re.escape(f"overrides[{key!r}]")):
        Subject(120.0, 7.0, 0.58, overrides={key: math.nextafter(hi, math.inf)})


SUBJECT = ["--m-max", "120", "--t-fat", "7", "--fit-min", "0.58",
           "--shoulder-height", "0.68", "--body-mass", "60"]


def _without(option):
    i = SUBJECT.index(option)
    return SUBJECT[:i] + SUBJECT[i + 2:]


#: (command line before the value, option, table entry, command line after).
CLI_OPTIONS = [
    (["predict", *_without("--m-max"), "--reps", "10", "--m-max"], "M_max"),
    (["predict", *_without("--t-fat"), "--reps", "10", "--t-fat"], "T_fat"),
    (["predict", *_without("--fit-min"), "--reps", "10", "--fit-min"], "fit_min"),
    (["predict", *SUBJECT, "--reps", "10", "--t-s"], "T_s"),
    (["predict", *_without("--shoulder-height"), "--reps", "10", "--shoulder-height"], "h_S"),
    (["predict", *_without("--body-mass"), "--reps", "10", "--body-mass"], "m_P"),
    (["predict", *SUBJECT, "--reps"], "reps"),
    (["invert", *SUBJECT, "-o", "x.csv", "--load"], "m"),
    (["invert", *SUBJECT, "--load", "30", "-o", "x.csv", "--interval"], "invert_interval"),
    (["invert", *SUBJECT, "--load", "30", "-o", "x.csv", "--reps"], "reps"),
    (["curve", *SUBJECT, "--max-reps"], "curve_max_reps"),
    (["mvc", "emulate", *SUBJECT[:6], "-o", "x.csv", "--duration"], "mvc_duration"),
    (["mvc", "emulate", *SUBJECT[:6], "-o", "x.csv", "--rate"], "mvc_rate"),
    (["mvc", "emulate", *SUBJECT[:6], "-o", "x.csv", "--noise"], "mvc_noise"),
    (["mvc", "emulate", *SUBJECT[:6], "-o", "x.csv", "--seed"], "seed"),
    (["ssp", "run", "x.ssp", "-o", "x.csv", "--stop-time"], "ssp_stop_time"),
    (["ssp", "run", "x.ssp", "-o", "x.csv", "--step"], "ssp_step"),
    (["ssp", "export", "--mvc", "x.csv", *SUBJECT[6:], "-o", "x.ssv", "--stack-mass"], "m_stack"),
    (["virtual-test", *SUBJECT, "--load"], "m_stack"),
    (["virtual-test", *SUBJECT, "--load", "30", "--max-reps"], "virtual_max_reps"),
    (["virtual-test", *SUBJECT, "--load", "30", "--step"], "virtual_step"),
    (["virtual-test", *SUBJECT, "--load", "30", "--rom-tolerance"], "rom_tolerance_deg"),
    (["virtual-test", *SUBJECT, "--load", "30", "--tolerance"], "search_tolerance"),
    (["virtual-test", *SUBJECT, "--load", "30", "--r0"], "r0"),
    (["virtual-test", *SUBJECT, "--load", "30", "--cam-slope"], "cam_slope"),
    (["virtual-test", *SUBJECT, "--load", "30", "--cam-curvature"], "cam_curvature"),
    (["virtual-test", *SUBJECT, "--load", "30", "--friction"], "F_coulomb"),
    (["virtual-test", *SUBJECT, "--load", "30", "--viscous"], "c_visc"),
    (["virtual-test", *SUBJECT, "--load", "30", "--lever-inertia"], "Theta_lever"),
    (["device-study", *SUBJECT, "--vary", "F_coulomb=0:1:2", "--reps"], "reps"),
    (["device-study", *SUBJECT, "--vary", "F_coulomb=0:1:2", "--load"], "m_stack"),
    (["prescribe", *SUBJECT, "--percent-1rm"], "percent_1rm"),
    (["prescribe", *SUBJECT, "--reps"], "prescribe_max_reps"),
    (["prescribe", *_without("--m-max"), "--reps", "10", "--m-max"], "M_max"),
    (["prescribe", *_without("--t-fat"), "--reps", "10", "--t-fat"], "T_fat"),
    (["prescribe", *_without("--fit-min"), "--reps", "10", "--fit-min"], "fit_min"),
    (["prescribe", *SUBJECT, "--reps", "10", "--t-s"], "T_s"),
    (["prescribe", *_without("--shoulder-height"), "--reps", "10", "--shoulder-height"], "h_S"),
    (["prescribe", *_without("--body-mass"), "--reps", "10", "--body-mass"], "m_P"),
    (["batch", "cohort.csv", "-o", "results.csv", "--workers"], "batch_workers"),
    (["batch", "cohort.csv", "-o", "results.csv", "--scheduler-timeout"], "scheduler_timeout"),
]


def _past(value, direction):
    """A number just past ``value`` that survives printing as %r."""
    text = f"{value + direction * max(1e-9, 1e-6 * abs(value)):.12f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


@pytest.mark.parametrize("argv, name", CLI_OPTIONS, ids=[f"{a[0]}-{a[-1]}" for a, _ in CLI_OPTIONS])
def test_cli_options_take_their_range_from_the_table(capsys, argv, name):
    """One past each end of the table's range: exit 2, one line naming
    the option and the table's allowed values; the bound itself parses
    (the command may fail later for other reasons, never on the option)."""
    entry = limit(name)
    past = [str(entry.lo - 1) if entry.integer else _past(entry.lo, -1),
            str(entry.hi + 1) if entry.integer else _past(entry.hi, +1)]
    if entry.open_lo:
        past[0] = repr(entry.lo) if not entry.integer else past[0]
    for text in past:
        code = main([*argv, text])
        err = capsys.readouterr().err
        assert code == 2, (text, err)
        assert err.count("\n") == 1, err
        assert f"{argv[-1]}: {text} is out of range; allowed: {entry.allowed()}" in err, err


def test_work_limit_constants_of_the_experiments_are_the_tables():
    from nrm.experiments import device_study, virtual_test
    assert virtual_test.MAX_STEP == limit("virtual_step").hi
    assert virtual_test.MAX_REPS == limit("virtual_max_reps").hi
    assert virtual_test.MAX_LOAD == limit("m_stack").hi
    assert device_study.MAX_COUNT == limit("device_count").hi
    assert device_study.MAX_POINTS == limit("device_points").hi
    from nrm.frontends import batch
    assert batch.MAX_SUBJECTS == limit("batch_subjects").hi
    assert batch.MAX_REPS == limit("batch_reps").hi
    assert batch.MAX_ROWS == limit("batch_rows").hi
    assert batch.MAX_LOCAL_WORKERS == limit("batch_workers").hi
    assert batch.SCHEDULER_TIMEOUT == limit("scheduler_timeout").default


def test_the_tables_grid_rule_is_the_fmus():
    """nrm_limits' copy of mode 3's grid constants equals the model's (read
    from its source: the FMU's modules stay out of this process)."""
    import nrm.limits  # noqa: F401
    from fmu_src.common import nrm_limits
    source = (ROOT / "fmu_src" / "lumbar_extensor" / "nrm_lumbar_model.py").read_text()
    for name in ("GRID_PER_REPETITION", "GRID_PER_TIME_CONSTANT"):
        value = int(re.search(rf"^{name} = (\d+)$", source, re.M).group(1))
        assert getattr(nrm_limits, name) == value, name


def test_every_entry_is_well_formed():
    for name, e in LIMITS.items():
        assert e.name == name and e.description and e.group in (
            "lumbar", "trainer", "fit", "options", "work")
        assert e.lo < e.hi, name
        if e.default is not None:
            assert e.contains(e.default), name
        if e.plausible is not None:
            lo, hi = e.plausible
            assert e.contains(lo) and e.contains(hi) and lo < hi, name
            if e.default is not None and not (e.zero_ok and e.default == 0):
                assert lo <= e.default <= hi, name    # 0 of zero_ok: derived


MODEL_FILES = {"lumbar": "fmu_src/lumbar_extensor/nrm_lumbar_model.py",
               "trainer": "fmu_src/trainer_device/nrm_trainer_model.py",
               "controller": "fmu_src/activation_controller/nrm_controller_model.py"}
#: Variables of a table entry's name whose default is deliberately not the
#: entry's: the controller's nominal Theta is a value (the table's 0 means
#: "derive", which only the LumbarExtensor does).
OWN_DEFAULT = {("controller", "Theta")}


def _number(node):
    """The number a literal ``node`` (1e5, -0.7) stands for, else None."""
    import ast
    try:
        value = ast.literal_eval(node)
    except ValueError:
        return None
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) else None


@pytest.mark.parametrize("which", sorted(MODEL_FILES))
def test_no_default_or_range_of_the_table_is_typed_again_in_a_model(which):
    """In the three models' variable tables, a variable named like a table
    entry takes its default from the table (``_default(name)``), and no
    variable types as numbers a range the table has for its unit (the
    controller's M_resist took -1e5..1e5 by hand, the trainer's m_stack
    its 39 kg)."""
    import ast
    tree = ast.parse((ROOT / MODEL_FILES[which]).read_text())
    ranges = {(e.unit, e.lo, e.hi): e.name for e in LIMITS.values()}
    problems, seen = [], 0
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Var"):
            continue
        name, kind, unit = node.args[0].value, node.args[1], node.args[4].value
        output = isinstance(kind, ast.Name) and kind.id in ("O", "C")
        if name in LIMITS and not output and (which, name) not in OWN_DEFAULT:
            seen += 1
            default = node.args[3]
            if not (isinstance(default, ast.Call)
                    and getattr(default.func, "id", None) == "_default"
                    and [_a.value for _a in default.args] == [name]):
                problems.append(f"{name}: default {ast.unparse(default)} typed again")
        bounds = {k.arg: _number(k.value) for k in node.keywords if k.arg in ("lo", "hi")}
        if not output and None not in bounds.values() and len(bounds) == 2:
            entry = ranges.get((unit, float(bounds["lo"]), float(bounds["hi"])))
            if entry:
                problems.append(f"{name}: range {bounds['lo']}..{bounds['hi']} {unit} "
                                f"typed again (table entry {entry})")
    assert not problems, problems
    assert seen >= {"lumbar": 30, "trainer": 10, "controller": 9}[which]


@pytest.mark.parametrize("which", ["trainer", "controller"])
def test_shared_variables_start_at_the_tables_default(which, trainer_path, controller_path):
    declared = _declared({"trainer": trainer_path, "controller": controller_path}[which])
    for name in sorted(SHARED[which]):
        assert declared[name][3] == limit(name).default, name
    if which == "controller":
        assert declared["M_resist"][1:3] == _expected(limit("M_ext"))
    assert declared["omega"][1:3] == _expected(limit("omega0"))
