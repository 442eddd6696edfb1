"""Validation quirks and work limits (issue: robustness).

Each quirk test failed before the table of allowed values: bool taken as a
number, numpy numbers refused, "1e3" called "not a number", absurd
anthropometrics accepted, a corrupt FMU reported as an internal error,
overrides unchecked. Each work limit refuses one past it with exit code
2, one line naming the limit, and no output file.
"""

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nrm.experiments.inversion import check_sampling, invert
from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.formulas.analytic import check_reps, closed_form_nrm
from nrm.frontends.cli import main
from nrm.limits import limit
from nrm.prediction import predict
from nrm.subject import PERSON2, Subject, plausibility_warnings

ROOT = Path(__file__).resolve().parent.parent
SUBJECT = ["--m-max", "120", "--t-fat", "7", "--fit-min", "0.58",
           "--shoulder-height", "0.68", "--body-mass", "60"]


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def with_option(option, value):
    i = SUBJECT.index(option)
    return SUBJECT[:i + 1] + [value] + SUBJECT[i + 2:]


def one_line_error(capsys, argv, *fragments):
    code, out, err = run(capsys, *argv)
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert "internal error" not in err, err
    for f in fragments:
        assert f in err, err
    return err


# --- numbers and types -------------------------------------------------------------

@pytest.mark.parametrize("field", ["M_max", "T_fat", "fit_min", "T_s", "shoulder_height",
                                   "body_mass"])
def test_bool_is_not_a_number_for_subject(field):
    values = dict(M_max=120.0, T_fat=7.0, fit_min=0.58)
    values[field] = True
    with pytest.raises(ValueError, match=f"{field} = True is not a number"):
        Subject(**values)


def test_numpy_numbers_are_numbers_for_subject():
    s = Subject(np.float32(120.5), np.int64(7), np.float64(0.58), T_s=np.float32(0.11),
                shoulder_height=np.float16(0.68), body_mass=np.int32(60))
    assert (s.M_max, s.T_fat, s.T_s, s.body_mass) == (120.5, 7.0, float(np.float32(0.11)), 60.0)
    assert all(type(getattr(s, f)) is float for f in ("M_max", "T_fat", "fit_min", "T_s",
                                                      "shoulder_height", "body_mass"))
    assert s == Subject(120.5, 7.0, 0.58, T_s=float(np.float32(0.11)),
                        shoulder_height=float(np.float16(0.68)), body_mass=60.0)


def test_invert_takes_numpy_reps_and_loads():
    a = invert(PERSON2, np.float32(30.0), reps=np.int64(2), sample_interval=np.float64(0.1))
    b = invert(PERSON2, 30.0, reps=2, sample_interval=0.1)
    assert a.a_peak == b.a_peak and a.time.size == b.time.size == 81
    with pytest.raises(ValueError, match="reps = True is not a whole number"):
        invert(PERSON2, 30.0, reps=True)
    with pytest.raises(ValueError, match="load_kg = True is not a number"):
        invert(PERSON2, True)


def test_simulated_and_closed_form_take_numpy_reps():
    assert check_reps(np.int64(10)) == 10 and type(check_reps(np.int64(10))) is int
    assert closed_form_nrm(PERSON2, np.int32(10)) == closed_form_nrm(PERSON2, 10)
    assert simulated_nrm(PERSON2, np.int64(3)).load_kg == simulated_nrm(PERSON2, 3).load_kg


def test_reps_1e3_is_1000_and_2_5_is_not_a_whole_number(capsys):
    code, out, err = run(capsys, "predict", *SUBJECT, "--reps", "1e3", "--method",
                         "closed-form")
    assert code == 0, err
    assert re.search(r"repetitions N\s+1000\n", out)
    one_line_error(capsys, ["predict", *SUBJECT, "--reps", "2.5"],
                   "--reps: 2.5 is not a whole number; allowed: whole numbers 1..1000")
    one_line_error(capsys, ["predict", *SUBJECT, "--reps", "ten"], "'ten' is not a number")


@pytest.mark.parametrize("option, value, allowed", [
    ("--m-max", "1e-300", "[1, 5000] N.m"),
    ("--m-max", "0.5", "[1, 5000] N.m"),
    ("--shoulder-height", "1e-9", "[0.3, 1.5] m"),
    ("--shoulder-height", "3", "[0.3, 1.5] m"),
    ("--body-mass", "1e-9", "[10, 400] kg"),
    ("--t-fat", "1e-300", "[0.01, 100000] s"),
    ("--t-fat", "nan", "[0.01, 100000] s"),
])
def test_absurd_subjects_are_input_errors(capsys, option, value, allowed):
    one_line_error(capsys, ["predict", *with_option(option, value), "--reps", "10"],
                   f"{option}: {value} is out of range; allowed: {allowed}")


def test_corrupt_nrm_fmu_is_a_clear_error(tmp_path, fmu_path):
    """A file that is no FMU, or a damaged one: one line, exit 2, no
    "internal error: BadZipFile" (in a fresh process: NRM_FMU is read once)."""
    junk = tmp_path / "junk.fmu"
    junk.write_bytes(b"not a zip archive\n")
    damaged = tmp_path / "damaged.fmu"
    data = bytearray(fmu_path.read_bytes())
    data[len(data) // 3] ^= 0xFF
    damaged.write_bytes(bytes(data))
    for path, why in ((junk, "not a readable zip archive"), (damaged, "is damaged")):
        env = dict(os.environ, NRM_FMU=str(path))
        r = subprocess.run([sys.executable, "-m", "nrm.frontends.cli", "predict", *SUBJECT,
                            "--reps", "10", "--method", "simulate"], env=env,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and "internal error" not in r.stderr, r.stderr
        assert f"NRM_FMU = {path} is not an FMU" in r.stderr and why in r.stderr, r.stderr


# --- overrides ------------------------------------------------------------------------

def test_unknown_override_names_it_and_the_allowed_keys():
    with pytest.raises(ValueError) as e:
        Subject(120, 7, 0.58, overrides={"Omgea": 1.0})
    text = str(e.value)
    assert "'Omgea'" in text and "allowed keys:" in text
    assert "Omega" in text and "fv_curve" in text and "T_rec" in text


@pytest.mark.parametrize("key, value, allowed", [
    ("Omega", 0.0, "[0.01, 50] rad/s"),
    ("fl_bar", 0.0, "(0, 1]"),
    ("fv_bar", 0, "(0, 1]"),
    ("Theta", 0.0, "[0.01, 500] kg.m2"),
    ("r_load", 0.0, "[0.01, 5] m"),
    ("T_rec", math.inf, "[0.01, 1e+06] s"),
    ("A1", True, "not a number"),
])
def test_override_out_of_range_is_refused_with_the_range(key, value, allowed):
    with pytest.raises(ValueError, match=re.escape(f"overrides['{key}'] = {value!r}")) as e:
        Subject(120, 7, 0.58, overrides={key: value})
    assert allowed in str(e.value)


def test_subject_fields_cannot_be_overridden_and_curves_take_bools_only():
    with pytest.raises(ValueError, match="a Subject field: give M_max"):
        Subject(120, 7, 0.58, overrides={"M_max": 100.0})
    with pytest.raises(ValueError, match="a Subject field: give shoulder_height"):
        Subject(120, 7, 0.58, overrides={"h_S": 0.7})
    with pytest.raises(ValueError, match=r"overrides\['fv_curve'\] = 1 .*True or False"):
        Subject(120, 7, 0.58, overrides={"fv_curve": 1})
    assert Subject(120, 7, 0.58, overrides={"fv_curve": np.True_}).overrides == {
        "fv_curve": True}


def test_closed_form_with_curves_is_flagged_by_predict():
    """The closed form uses fl_bar/fv_bar whatever the curves say (38.7
    against about 43 kg simulated with fv_curve): predict says so."""
    s = Subject(PERSON2.M_max, PERSON2.T_fat, PERSON2.fit_min, overrides={"fv_curve": True})
    r = predict(s, 10, method="closed-form")
    assert r.closed_form_kg == closed_form_nrm(PERSON2, 10).load_kg
    assert any("fv_curve on: the closed form (eq. 21) assumes constant" in w
               for w in r.warnings), r.warnings
    assert not any("closed form (eq. 21) assumes" in w
                   for w in predict(PERSON2, 10, method="closed-form").warnings)


def test_implausible_values_warn_in_predict(capsys):
    s = Subject(2000.0, 0.5, 0.58, shoulder_height=1.4)
    warnings = plausibility_warnings(s)
    assert len(warnings) == 3 and s.warnings() == warnings
    assert "M_max = 2000 N.m is implausible (plausible: [30, 600] N.m)" in warnings[0]
    assert plausibility_warnings(PERSON2) == []
    code, out, err = run(capsys, "predict", *with_option("--m-max", "2000"), "--reps", "10",
                         "--method", "closed-form")
    assert code == 0 and "warning: M_max = 2000 N.m is implausible" in out, (out, err)


# --- work limits ------------------------------------------------------------------------

def test_simulation_steps_limit_at_its_edge():
    """T_fat = 0.4 s, T_rec = 4 s: 200 grid steps per 4 s repetition, so
    N = 1000 is exactly the 200000 allowed; T_fat = 0.39 s is past it."""
    ok = Subject(120, 0.4, 0.58)
    assert ok.simulation_steps(1000) == limit("simulation_steps").hi == 200000
    assert check_reps(1000, ok) == 1000
    past = Subject(120, 0.39, 0.58)
    with pytest.raises(ValueError, match=r"allowed: at most 200000 steps \(simulation_steps\), "
                                         r"so N <= 970 here"):
        check_reps(1000, past)
    with pytest.raises(ValueError, match="simulation_steps"):
        simulated_nrm(past, 1000)


def test_invert_samples_limit_at_its_edge():
    assert check_sampling(PERSON2, 100, 0.004)[2] == 100000
    with pytest.raises(ValueError, match=r"100001 output samples; allowed: at most 100000 "
                                         r"\(invert_samples\)"):
        check_sampling(PERSON2, 100, 400.0 / 100001)


@pytest.mark.parametrize("argv, fragment", [
    (["predict", *SUBJECT, "--reps", "1001"], "allowed: whole numbers 1..1000"),
    (["predict", *with_option("--t-fat", "0.39"), "--reps", "1000"],
     "allowed: at most 200000 steps (simulation_steps)"),
    (["invert", *SUBJECT, "--load", "30", "--reps", "100", "--interval", "0.0039"],
     "allowed: at most 100000 (invert_samples)"),
    (["invert", *with_option("--t-fat", "0.39"), "--load", "3", "--reps", "1000",
      "--interval", "10"], "(simulation_steps)"),
    (["mvc", "emulate", *SUBJECT[:6], "--duration", "1000", "--rate", "100.1"],
     "allowed: at most 100000 (mvc_samples)"),
    (["curve", *with_option("--t-fat", "3.3"), "--max-reps", "200"],
     "allowed: at most 500000 (curve_steps)"),
    (["curve", *SUBJECT, "--max-reps", "201"], "allowed: whole numbers 3..200"),
    (["virtual-test", *SUBJECT, "--load", "30", "--max-reps", "51"],
     "allowed: at most 20000 (virtual_set_steps)"),
    (["virtual-test", *SUBJECT, "--find-nrm", "51"], "(virtual_set_steps)"),
    (["virtual-test", *SUBJECT, "--load", "30", "--max-reps", "1001"],
     "allowed: whole numbers 1..1000"),
    (["device-study", *SUBJECT, "--reps", "51", "--vary", "F_coulomb=0:1:2"],
     "(virtual_set_steps)"),
    (["device-study", *SUBJECT, "--reps", "5", "--vary", "F_coulomb=0:1:51"],
     "1..50"),
    (["device-study", *SUBJECT, "--reps", "5", "--vary", "F_coulomb=0:1:20",
      "--vary", "c_visc=0:1:11"], "at most 200"),
])
def test_work_limits_refuse_one_past_with_one_line(capsys, tmp_path, argv, fragment):
    out = tmp_path / "out.csv"
    if argv[0] in ("invert", "mvc", "device-study"):
        argv = [*argv, "-o", out]
    one_line_error(capsys, argv, fragment)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def packages(tmp_path_factory, fmu_path, trainer_path, controller_path):
    import ssp_packages as sp
    return sp.build(tmp_path_factory.mktemp("ssp"), sp.fmus(fmu_path, trainer_path,
                                                            controller_path))


@pytest.mark.parametrize("extra, fragment", [
    (["--stop-time", "3000", "--step", "0.24"],
     "12500 steps; allowed: at most 12000 (ssp_steps)"),
    (["--stop-time", "3001", "--step", "1"], "--stop-time: 3001 is out of range; "
                                             "allowed: (0, 3000] s"),
])
def test_ssp_run_limits(capsys, tmp_path, packages, extra, fragment):
    out = tmp_path / "r.csv"
    one_line_error(capsys, ["ssp", "run", packages["LumbarInverse"], *extra, "-o", out],
                   fragment)
    assert list(tmp_path.iterdir()) == []


def test_integers_too_large_for_a_float_are_out_of_range(capsys):
    """10**400 cannot be converted to a float (OverflowError): the table
    reports it as out of range, for real and for integer entries, through
    the API and the command line."""
    huge = 10 ** 400
    for name, value in (("M_max", huge), ("M_max", -huge), ("reps", huge), ("T_fat", huge)):
        with pytest.raises(ValueError, match=rf"{name} = -?<whole number of 401 digits>.* is "
                                             "out of range; allowed: "):
            limit(name).check(value)
    assert not limit("M_max").contains(huge)
    with pytest.raises(ValueError, match="out of range"):
        Subject(M_max=huge, T_fat=7.0, fit_min=0.58)
    with pytest.raises(ValueError, match="out of range"):
        check_reps(huge)
    code, out, err = run(capsys, "predict", "--reps", "1" + "0" * 400, *SUBJECT)
    assert code == 2 and out == ""
    assert "out of range; allowed: whole numbers 1..1000" in err
    assert "internal error" not in err and len(err.strip().splitlines()) == 1
    code, out, err = run(capsys, "predict", "--reps", "10", *with_option("--m-max", "9" * 400))
    assert code == 2 and "out of range" in err and "internal error" not in err
