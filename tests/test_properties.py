"""Property-based tests (hypothesis) over the physiological box.

The box: Table 1's ranges, widened on both sides --
M_max 50-400 N.m (Table 1: 42.7-285), T_fat 2-60 s (1.8-37.4),
fit_min 0.1-0.95 (0.05-0.70), T_s 0.05-0.3 s (0.11), h_S 0.5-0.9 m,
m_P 40-120 kg; N from 1 to 30. Table 1's own extremes (fit_min 0.05,
T_fat 1.8 s, M_max 42.7 N.m) lie just outside and are covered by the
Table 1 tests in test_prediction.py and test_nrm_reference.py.

Every hypothesis test runs with ``derandomize=True`` and no example
database, so CI sees the same examples every time, with a bounded number of
examples and no per-example deadline (the FMU's first load is slow).
"""

import io
import itertools
import math
import warnings
from contextlib import redirect_stderr, redirect_stdout

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from nrm.experiments.mvc import MvcRecording, emulate_mvc, fit_mvc
from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.formulas.analytic import closed_form_nrm
from nrm.frontends.cli import main
from nrm.subject import Subject

BOX = {"M_max": (50.0, 400.0), "T_fat": (2.0, 60.0), "fit_min": (0.1, 0.95),
       "T_s": (0.05, 0.3), "shoulder_height": (0.5, 0.9), "body_mass": (40.0, 120.0)}


def _settings(n):
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow, HealthCheck.filter_too_much])


def _in(name):
    lo, hi = BOX[name]
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


SUBJECTS = st.builds(Subject, M_max=_in("M_max"), T_fat=_in("T_fat"), fit_min=_in("fit_min"),
                     T_s=_in("T_s"), shoulder_height=_in("shoulder_height"),
                     body_mass=_in("body_mass"))
REPS = st.integers(1, 30)


def _eta_abs(subject):
    """|eta| of eq. (16): the inertia share of f_fat (dimensionless)."""
    p = subject.fmu_parameters()
    return p["Theta"] * p["A1"] * p["Omega"] ** 2 / (p["M_max"] * p["fl_bar"] * p["fv_bar"])


def _lam(subject, load_kg):
    """lambda of eq. (16): the load's share of f_fat (dimensionless)."""
    p = subject.fmu_parameters()
    return p["r_load"] * load_kg * p["g"] / (p["M_max"] * p["fl_bar"] * p["fv_bar"])


# --- monotonicity of the N-RM ----------------------------------------------------

@_settings(300)
@given(subject=SUBJECTS, reps=REPS, factor=st.floats(1.01, 2.0))
def test_closed_form_falls_with_reps_and_rises_with_m_max(subject, reps, factor):
    here = closed_form_nrm(subject, reps).load_kg
    # Past the fatigue's time scale the N-RM levels off at its asymptote,
    # where successive values agree to rounding.
    assert closed_form_nrm(subject, reps + 1).load_kg <= here + 1e-9 * abs(here)
    stronger = subject.with_theta(subject.M_max * factor, subject.T_s, subject.fit_min,
                                  subject.T_fat)
    assert closed_form_nrm(stronger, reps).load_kg > here


@_settings(40)
@given(subject=SUBJECTS, reps=REPS, factor=st.floats(1.05, 2.0))
def test_simulated_nrm_falls_with_reps_and_rises_with_m_max(session, subject, reps, factor):
    """Each value is known to its bracket (0.01 kg): the true N-RMs lie in
    ``[lo, hi]``, so a larger N may not give a bracket wholly above, nor a
    larger M_max one wholly below."""
    here = simulated_nrm(subject, reps, session=session)
    more = simulated_nrm(subject, reps + 1, session=session)
    stronger = simulated_nrm(subject.with_theta(subject.M_max * factor, subject.T_s,
                                                subject.fit_min, subject.T_fat), reps,
                             session=session)
    if here.feasible:
        assert more.load_kg <= here.bracket[1]
        assert stronger.feasible and stronger.bracket[1] > here.load_kg
        if here.load_kg > 1.0:       # well above the trunk's own inertia: M_max helps
            assert stronger.load_kg > here.load_kg
    else:
        assert not more.feasible and more.load_kg == 0.0


# --- the fitness stays in [fit_min, 1] ---------------------------------------------

def _assert_fitness_in_range(fit, fit_min):
    assert np.all(np.isfinite(fit))
    assert fit.max() <= 1.0
    # The FMU's RK4 may undershoot an exact fit_min by rounding only.
    assert fit.min() >= fit_min * (1.0 - 1e-12)


@_settings(40)
@given(subject=SUBJECTS, reps=st.integers(1, 15), share=st.floats(0.0, 3.0))
def test_fitness_stays_in_range_along_inverse_runs(session, subject, reps, share):
    """Mode 3 at any load from none to three times the closed-form 1-RM
    (deep into exhaustion), sampled every 0.1 s."""
    load = min(share * max(closed_form_nrm(subject, 1).load_kg, 1.0), 1000.0)
    params = dict(subject.fmu_parameters(), mode=3)
    traj = session.simulate(params, reps * subject.repetition_time, 0.1, ["fit", "a_req"],
                            inputs={"m": load})
    _assert_fitness_in_range(traj["fit"], subject.fit_min)


@_settings(40)
@given(subject=SUBJECTS, duration=st.integers(1, 120), on=st.floats(0.5, 30.0),
       off=st.floats(0.0, 30.0), a=st.floats(0.0, 1.0))
def test_fitness_stays_in_range_along_mvc_runs(session, subject, duration, on, off, a):
    """Mode 2 with contractions of activation ``a`` for ``on`` s and rests
    of ``off`` s (fatigue and recovery in turn), sampled every 0.05 s."""
    period = on + off

    def drive(t):
        return {"a": a if (t % period) < on else 0.0}

    params = dict(subject.fmu_parameters(), mode=2)
    traj = session.simulate(params, float(duration), 0.05, ["fit", "M_meas"], inputs=drive(0.0),
                            input_function=drive)
    _assert_fitness_in_range(traj["fit"], subject.fit_min)
    assert np.all(np.isfinite(traj["M_meas"]))


# --- the iterative N-RM against the closed form ------------------------------------

@_settings(150)
@given(subject=SUBJECTS, reps=REPS)
def test_iterative_not_below_closed_form_where_the_moment_keeps_its_sign(session, subject,
                                                                         reps):
    """Where the load's share lambda of f_fat is at least the inertia's
    |eta| at the closed-form N-RM, the required moment never changes sign,
    a(t) is never held at 0 and eq. (19)'s mean drain lambda / fit is
    exact: the iterative N-RM is then not below the closed form by more than
    0.5 % (measured by the bracket's upper end, which the true N-RM never
    exceeds). Below lambda = |eta|, see the next test."""
    cf = closed_form_nrm(subject, reps).load_kg
    assume(cf > 0 and _lam(subject, cf) >= _eta_abs(subject))
    sim = simulated_nrm(subject, reps, session=session)
    assert sim.feasible
    assert sim.bracket[1] is not None and sim.bracket[1] >= 0.995 * cf


#: Box corners (h_S, m_P at their largest, M_max at its smallest) where
#: lambda < |eta| at the N-RM and the closed form lies above the iterative
#: N-RM: ``(M_max, T_fat, fit_min, h_S, m_P, N, closed form kg, iterative kg)``.
OVER_PREDICTED = [
    (50.0, 2.0, 0.1, 0.9, 120.0, 10, 0.656, 0.0),
    (50.0, 60.0, 0.1, 0.9, 120.0, 10, 7.511, 7.441),
    (50.0, 60.0, 0.1, 0.9, 120.0, 30, 4.339, 3.298),
]


@pytest.mark.parametrize("M_max, T_fat, fit_min, h_S, m_P, reps, cf_kg, sim_kg", OVER_PREDICTED)
def test_closed_form_over_predicts_where_the_moment_changes_sign(
        session, M_max, T_fat, fit_min, h_S, m_P, reps, cf_kg, sim_kg):
    """A weak subject with a heavy trunk: lambda < |eta|, so in part of each
    repetition the motion needs no extensor moment and a(t) is held at 0,
    not negative. The true mean drain exceeds eq. (19)'s lambda / fit and
    the closed form promises more than the model allows -- by 1 % at N =
    10 and 24 % at N = 30 at the slow-fatigue corner, and a positive load
    where the model allows none at the fast-fatigue one."""
    subject = Subject(M_max=M_max, T_fat=T_fat, fit_min=fit_min, T_s=0.11,
                      shoulder_height=h_S, body_mass=m_P)
    cf = closed_form_nrm(subject, reps).load_kg
    sim = simulated_nrm(subject, reps, session=session)
    assert cf == pytest.approx(cf_kg, abs=1e-3)
    assert _lam(subject, cf) < _eta_abs(subject)
    assert sim.load_kg == pytest.approx(sim_kg, abs=0.011)
    assert sim.bracket[1] < cf


def test_box_corners_where_the_closed_form_over_predicts(session):
    """All 64 corners of the box (T_s does not enter the N-RM: 32 distinct)
    at N = 1, 5, 10, 12, 30: every corner where the bracket's upper end lies
    below the closed form has lambda < |eta|, and they are exactly the
    corners listed in OVER_PREDICTED's family (M_max 50 N.m, fit_min 0.1,
    h_S 0.9 m, m_P 120 kg)."""
    found = set()
    for M_max, T_fat, fit_min, h_S, m_P in itertools.product(
            BOX["M_max"], BOX["T_fat"], BOX["fit_min"], BOX["shoulder_height"],
            BOX["body_mass"]):
        subject = Subject(M_max=M_max, T_fat=T_fat, fit_min=fit_min, T_s=0.11,
                          shoulder_height=h_S, body_mass=m_P)
        for reps in (1, 5, 10, 12, 30):
            cf = closed_form_nrm(subject, reps).load_kg
            if cf <= 0:
                continue
            sim = simulated_nrm(subject, reps, session=session)
            upper = sim.bracket[1]
            if upper is not None and upper < 0.995 * cf:
                assert _lam(subject, cf) < _eta_abs(subject)
                found.add((M_max, T_fat, fit_min, h_S, m_P, reps))
    assert {c[:5] for c in found} == {(50.0, 2.0, 0.1, 0.9, 120.0), (50.0, 60.0, 0.1, 0.9, 120.0)}
    assert {(c[:6]) for c in OVER_PREDICTED} <= found


# --- MVC emulate -> fit round trip ----------------------------------------------

THETA_NAMES = ("M_max", "T_s", "fit_min", "T_fat")


@_settings(25)
@given(subject=SUBJECTS)
def test_noise_free_mvc_round_trip_recovers_theta(session, subject):
    """The FMU's isometric mode is the exact sensor lag: fitting that model
    to a noise-free 20 s, 100 Hz emulation gives theta back to 1e-5."""
    fit = fit_mvc(emulate_mvc(subject, session=session), model="exact-lag")
    np.testing.assert_allclose(fit.theta, (subject.M_max, subject.T_s, subject.fit_min,
                                           subject.T_fat), rtol=1e-5)
    assert fit.warnings == []


@_settings(4)
@given(subject=SUBJECTS)
def test_noisy_mvc_round_trip_lands_in_the_95_percent_interval(session, subject):
    """Ten noisy emulations (SD 1 % of M_max) per subject: each parameter's
    95 % interval holds the truth in at least 7 of 10 (Binomial(10, 0.95)
    gives 6 or fewer with probability 0.1 %; a slowly fatiguing subject's
    T_fat and fit_min, poorly determined by a 20 s recording, are where the
    linearised intervals are weakest), and at least 34 of the 40. The FMU
    emulates the noise-free MVC once; each seed adds its noise as
    emulate_mvc does (the same recording as emulate_mvc's, checked on seed 0)."""
    truth = (subject.M_max, subject.T_s, subject.fit_min, subject.T_fat)
    noise = 0.01 * subject.M_max
    clean = emulate_mvc(subject, session=session)
    inside = np.zeros(4, dtype=int)
    for seed in range(10):
        recording = MvcRecording(clean.time, clean.moment + np.random.default_rng(seed).normal(
            0.0, noise, clean.moment.size))
        if seed == 0:
            emulated = emulate_mvc(subject, noise=noise, seed=seed, session=session)
            np.testing.assert_array_equal(recording.time, emulated.time)
            np.testing.assert_array_equal(recording.moment, emulated.moment)
        fit = fit_mvc(recording, model="exact-lag")
        for i, name in enumerate(THETA_NAMES):
            lo, hi = fit.ci95[name]
            inside[i] += lo <= truth[i] <= hi
    assert np.all(inside >= 7), inside
    assert inside.sum() >= 34, inside


# --- the CLI never shows a traceback ----------------------------------------------

def run_cli(argv):
    """``main(argv)`` in-process: ``(exit code, stdout, stderr lines)``.

    Python warnings count as the stderr lines they would print (two each:
    the message and the source line), since a user would see them there."""
    out, err = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught, redirect_stdout(out), \
            redirect_stderr(err):
        warnings.simplefilter("always")
        try:
            code = main(list(argv))
        except SystemExit as e:          # --help, --version
            code = e.code
    lines = err.getvalue().splitlines()
    for w in caught:
        lines += warnings.formatwarning(w.message, w.category, w.filename,
                                        w.lineno).splitlines()
    return code, out.getvalue(), lines


def _assert_clean(code, lines, argv):
    text = "\n".join(lines)
    assert code in (0, 2), (argv, code, text)
    assert "Traceback" not in text, (argv, text)
    assert "internal error" not in text, (argv, text)
    assert len(lines) <= 1, (argv, text)
    if code == 2:
        assert len(lines) == 1, (argv, text)


ODD_TEXT = ["", " ", "nan", "NaN", "-nan", "inf", "-inf", "+inf", "infinity", "1e3", "1e-300",
            "1e308", "1e309", "-1e309", "-0", "0", "0.0", "-1", "0x10", "1_000", "1,5",
            "\u0663", "\u00bd", " 10", "10 ", "--5", "True", "None", "\x00", "1e", ".", "e5",
            "5000.0000001", "4999.999", "2.5", "10000", "2147483648", "18446744073709551617"]
NUMBER_TEXT = st.one_of(
    st.sampled_from(ODD_TEXT),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e4, 1e4).map(lambda x: f"{x:g}"),
    st.integers(-10 ** 30, 10 ** 30).map(str),
    st.text(max_size=8),
)


def _number(text):
    """The value argparse would see, or None if it is not a number."""
    try:
        return float(text)
    except (ValueError, OverflowError):
        return None


THETA = {"--m-max": "119.82", "--t-fat": "6.99", "--fit-min": "0.58", "--t-s": "0.11"}
BODY = {"--shoulder-height": "0.68", "--body-mass": "60"}
TRAINER = ["--r0", "--cam-slope", "--cam-curvature", "--friction", "--viscous",
           "--lever-inertia"]

#: Values just inside and outside the bounds the CLI states, and the
#: smallest and largest doubles: where range checks and formulas break.
EDGES = ["5e-324", "2.2250738585072014e-308", "1e-300", "1e-15", "1e-9", "0.001", "0.0014",
         "0.9999999999999999", "1.0000000000000002", "2.9999999", "3.0000001", "499.9999",
         "500.0001", "999.99", "1000.01", "3599.9", "3600.1", "1.7976931348623157e+308",
         "-5e-324", "-1e-300"]
NUMBER_TEXT = st.one_of(
    st.sampled_from(ODD_TEXT + EDGES),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(0.0, 1e-2).map(repr),
    st.floats(-1e4, 1e4).map(lambda x: f"{x:g}"),
    st.integers(-10 ** 30, 10 ** 30).map(str),
    st.text(max_size=8),
)


@pytest.fixture(scope="module")
def cli_files(tmp_path_factory, session):
    """A good MVC recording and a folder for outputs."""
    folder = tmp_path_factory.mktemp("cli")
    mvc = folder / "mvc.csv"
    emulate_mvc(Subject(M_max=119.82, T_fat=6.99, fit_min=0.58), session=session).to_csv(mvc)
    return {"mvc": str(mvc), "out": folder}


def _argv(head, defaults, changed=None, tail=()):
    options = dict(defaults)
    options.update(changed or {})
    return list(head) + [f"{name}={value}" for name, value in options.items()] + list(tail)


def _cheap(values, limits):
    """False if a request this test should not run is asked for: ``limits``
    maps an option to the largest value run here, or a function of all
    values. The commands' work is bounded by the table's work limits
    (``fmu_src/common/nrm_limits.py``, a few seconds at worst), so the
    commands of :data:`COMMANDS` run every value hypothesis draws; only
    batch keeps two limits of its own (no local cluster; few N)."""
    for name, limit in limits.items():
        if callable(limit):
            if not limit(values):
                return False
            continue
        v = _number(values.get(name, "0"))
        if v is not None and math.isfinite(v) and v > limit:
            return False
    return True


#: ``name: (argv head, default options, tail, options to vary, test limits)``
#: for every command with numeric options; output files go to a scratch folder.
COMMANDS = {
    "predict": (["predict"], {**THETA, **BODY, "--reps": "10"}, [],
                list(THETA) + list(BODY) + ["--reps"], {}),
    "predict-closed-form": (["predict", "--method", "closed-form"], {**THETA, **BODY, "--reps": "10"},
                            [], ["--reps", "--fit-min", "--t-fat"], {}),
    "mvc-emulate": (["mvc", "emulate"], {**THETA, "--duration": "2", "--rate": "50"},
                    ["-o", "{out}/emulated.csv"],
                    list(THETA) + ["--duration", "--rate", "--noise", "--seed"], {}),
    "invert": (["invert"], {**THETA, **BODY, "--load": "30", "--reps": "2", "--interval": "0.1"},
               ["-o", "{out}/inv.csv"],
               list(THETA) + list(BODY) + ["--load", "--reps", "--interval"], {}),
    "curve": (["curve"], {**THETA, **BODY, "--max-reps": "4"}, [],
              list(THETA) + list(BODY) + ["--max-reps"], {}),
    "curve-closed-form": (["curve", "--closed-form-only"], {**THETA, **BODY, "--max-reps": "4"}, [],
                          ["--max-reps", "--fit-min"], {}),
    "virtual-test": (["virtual-test"], {**THETA, **BODY, "--load": "30", "--max-reps": "1",
                                        "--step": "0.1"}, [],
                     list(THETA) + list(BODY) + TRAINER + ["--load", "--max-reps", "--step",
                                                           "--rom-tolerance", "--tolerance"],
                     {}),
    "ssp-export": (["ssp", "export", "--mvc", "{mvc}"], dict(BODY), ["-o", "{out}/subject.ssv"],
                   list(BODY) + ["--reps", "--stack-mass"], {}),
}
CASES = [(command, option) for command, spec in COMMANDS.items() for option in spec[3]]


@pytest.mark.parametrize("command, option", CASES, ids=[f"{c}{o}" for c, o in CASES])
@_settings(8)
@given(value=NUMBER_TEXT)
def test_cli_any_number_no_traceback(cli_files, command, option, value):
    """Any text for one numeric option, the others valid: exit 0 or 2, at
    most one line on stderr (exactly one for 2), never a traceback or an
    "internal error"."""
    head, defaults, tail, _, limits = COMMANDS[command]
    changed = {option: value}
    assume(_cheap({**defaults, **changed}, limits))
    fill = {"out": str(cli_files["out"]), "mvc": cli_files["mvc"]}
    argv = _argv([h.format(**fill) for h in head], defaults, changed,
                 [t.format(**fill) for t in tail])
    code, _, lines = run_cli(argv)
    _assert_clean(code, lines, argv)


@_settings(30)
@given(name=st.one_of(st.text(max_size=12), st.sampled_from(["", ".", "..", "/", "\x00"])),
       model=st.sampled_from(["eq13", "exact-lag"]))
def test_cli_mvc_fit_any_file_name(cli_files, name, model):
    """Names inside a folder that does not exist, so nothing real is read."""
    argv = ["mvc", "fit", str(cli_files["out"] / "missing" / name), "--model", model]
    code, _, lines = run_cli(argv)
    _assert_clean(code, lines, argv)
    assert code == 2


@_settings(30)
@given(start=NUMBER_TEXT, stop=NUMBER_TEXT, count=NUMBER_TEXT,
       param=st.sampled_from(["F_coulomb", "c_visc", "cam_slope", "g", "bogus", ""]))
def test_cli_device_study_any_range(start, stop, count, param):
    n = _number(count)
    assume(n is None or not math.isfinite(n) or n <= 2)
    argv = ["device-study", *_argv([], {**THETA, **BODY, "--load": "30", "--max-reps": "1",
                                        "--step": "0.1"}),
            f"--vary={param}={start}:{stop}:{count}"]
    code, _, lines = run_cli(argv)
    _assert_clean(code, lines, argv)


@pytest.fixture(scope="module")
def ssp_package(tmp_path_factory, fmu_path, trainer_path, controller_path):
    """The project's closed-loop package LumbarTraining.ssp with the test FMUs."""
    import ssp_packages as sp
    built = sp.build(tmp_path_factory.mktemp("ssp"), sp.fmus(fmu_path, trainer_path,
                                                              controller_path),
                     names=("LumbarTraining",))
    return str(built["LumbarTraining"])


def _short_run(values):
    stop = _number(values.get("--stop-time", "2"))
    step = _number(values.get("--step", "0.05"))
    if stop is None or step is None or not (math.isfinite(stop) and math.isfinite(step)):
        return True
    return stop <= 0 or step <= 0 or (stop <= 8.0 and stop / step <= 400)


@pytest.mark.parametrize("option", ["--stop-time", "--step"])
@_settings(8)
@given(value=NUMBER_TEXT)
def test_cli_ssp_run_any_number(cli_files, ssp_package, option, value):
    changed = {option: value}
    assume(_short_run({"--stop-time": "2", "--step": "0.05", **changed}))
    argv = _argv(["ssp", "run", ssp_package], {"--stop-time": "2", "--step": "0.05"}, changed,
                 ["-o", str(cli_files["out"] / "run.csv")])
    code, _, lines = run_cli(argv)
    _assert_clean(code, lines, argv)


# --- every command's exit status, 50 runs out of 50 -----------------------------------

def _table(files):
    """``(argv, expected exit code)``: a valid and some invalid invocations
    of every command, all cheap. Interleaved, so that one run's rejected FMU
    call cannot leak into the next (the shared FMU session)."""
    out = files["out"]
    S = [*_argv([], THETA, {}), *_argv([], BODY, {})]
    return [
        (["--version"], 0),
        ([], 2),
        (["bogus"], 2),
        (["predict", *S, "--reps", "10", "--method", "closed-form"], 0),
        (["predict", *S, "--reps", "0"], 2),
        (["predict", *S[:-2], "--reps", "10"], 2),                 # no --body-mass
        (["predict", "--m-max", "119.82", "--t-fat", "1e-300", "--fit-min", "0.58",
          *_argv([], BODY, {}), "--reps", "1", "--method", "simulate"], 2),
        (["predict", *S, "--reps", "3", "--method", "simulate"], 0),
        (["mvc", "emulate", *_argv([], THETA, {}), "--duration", "1", "--rate", "20", "-o",
          str(out / "t.csv")], 0),
        (["mvc", "emulate", *_argv([], THETA, {}), "--duration", "0.1", "--rate", "20", "-o",
          str(out / "t.csv")], 2),
        (["mvc"], 2),
        (["mvc", "fit", files["mvc"]], 0),
        (["mvc", "fit", str(out / "nothing.csv")], 2),
        (["invert", *S, "--load", "30", "--reps", "1", "--interval", "2", "-o",
          str(out / "i.csv")], 0),
        (["invert", *S, "--load", "-1", "-o", str(out / "i.csv")], 2),
        (["invert", *S, "--load", "30", "--reps", "1", "-o", str(out / "no" / "i.csv")], 2),
        (["curve", *S, "--max-reps", "3", "--closed-form-only"], 0),
        (["curve", *S, "--max-reps", "2"], 2),
        (["demo", "--out", files["mvc"]], 2),                  # a file, not a folder
        (["demo", "--bogus"], 2),
        (["paper", "--bogus"], 2),
        (["virtual-test", *S, "--load", "30", "--max-reps", "1", "--step", "0.1"], 0),
        (["virtual-test", *S, "--load", "30", "--step", "1"], 2),
        (["device-study", *S, "--load", "30", "--vary", "bogus=0:1:2"], 2),
        (["device-study", *S, "--load", "30"], 2),                 # no --vary
        (["ssp"], 2),
        (["ssp", "check", str(out / "nothing.ssp")], 2),
        (["ssp", "run", str(out / "nothing.ssp"), "-o", str(out / "r.csv")], 2),
        (["ssp", "select", str(out / "nothing.ssp"), "-o", str(out / "s.ssp")], 2),
        (["ssp", "export", "--mvc", files["mvc"], *_argv([], BODY, {}), "--stack-mass", "-1",
          "-o", str(out / "p.ssv")], 2),
        (["ssp", "export", "--mvc", str(out / "nothing.csv"), *_argv([], BODY, {}),
          "-o", str(out / "p.ssv")], 2),
    ]


def _fifty_times(table):
    """Run every ``(argv, expected exit code)`` of ``table`` 50 times,
    interleaved: each run must give its code, nothing on stderr when good
    and one line when bad, never a traceback or an internal error."""
    wrong = []
    for run in range(50):
        for argv, expected in table:
            code, _, lines = run_cli(argv)
            if code != expected or len(lines) != (1 if expected == 2 else 0) or \
                    any("Traceback" in line or "internal error" in line for line in lines):
                wrong.append((run, argv, code, lines))
    assert wrong == [], wrong[:5]


def test_every_command_exit_status_fifty_times_out_of_fifty(cli_files):
    table = _table(cli_files)
    commands = {argv[0] for argv, _ in table if argv}
    assert commands >= {"predict", "mvc", "invert", "curve", "demo", "paper", "virtual-test",
                        "device-study", "ssp"}
    _fifty_times(table)


# --- prescribe and batch: any number, and their exit status ---------------------------
# batch runs in-process with --workers 0 (no cluster starts) on small cohorts;
# its bad cohort cells are row errors (status=error in the results file).

COHORT_COLUMNS = ["id", "M_max", "T_fat", "fit_min", "shoulder_height", "body_mass", "T_s",
                  "T_rec"]
PERSON2 = {"id": "p2", "M_max": "119.82", "T_fat": "6.99", "fit_min": "0.58",
           "shoulder_height": "0.68", "body_mass": "60", "T_s": "0.11", "T_rec": "69.9"}


def _write_cohort(path, rows):
    import csv
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f, lineterminator="\n", quoting=csv.QUOTE_ALL)
        writer.writerow(COHORT_COLUMNS)
        for row in rows:
            writer.writerow([row[c] for c in COHORT_COLUMNS])
    return str(path)


@pytest.fixture(scope="module")
def cohorts(cli_files):
    out = cli_files["out"]
    return {"cohort": _write_cohort(out / "cohort.csv", [PERSON2, dict(PERSON2, id="p2b",
                                                                       M_max="150")]),
            "bad": _write_cohort(out / "bad-cohort.csv", [PERSON2, dict(PERSON2, id="x",
                                                                        M_max="nan")]),
            "empty": _write_cohort(out / "empty-cohort.csv", [])}


def _no_cluster(values):
    """--workers must stay 0 (or be refused): 1..256 would start a local cluster."""
    n = _number(values.get("--workers", "0"))
    return n is None or not math.isfinite(n) or not n.is_integer() or not 1 <= n <= 256


def _few_simulated(values):
    """At most 60 simulated N-RMs per subject (N = 1-200 would be 200 searches)."""
    from nrm.frontends.batch import parse_reps
    try:
        return len(parse_reps(values.get("--reps", "10"))) <= 60
    except ValueError:
        return True


#: As COMMANDS, for prescribe and batch; ``{cohort}`` is a two-subject cohort.
NEW_COMMANDS = {
    "prescribe": (["prescribe"], {**THETA, **BODY, "--reps": "10"}, [],
                  list(THETA) + list(BODY) + ["--reps"], {}),
    "prescribe-percent": (["prescribe", "--method", "closed-form"],
                          {**THETA, **BODY, "--percent-1rm": "70"}, [],
                          ["--percent-1rm", "--m-max", "--fit-min", "--t-fat"], {}),
    "batch": (["batch", "{cohort}", "-o", "{out}/batch.csv", "--force", "--method",
               "closed-form"], {"--workers": "0", "--reps": "10", "--scheduler-timeout": "5"},
              [], ["--workers", "--reps", "--scheduler-timeout"], {"workers": _no_cluster}),
    "batch-simulate": (["batch", "{cohort}", "-o", "{out}/batch-sim.csv", "--force"],
                       {"--workers": "0", "--reps": "10"}, [], ["--reps"],
                       {"reps": _few_simulated}),
}
NEW_CASES = [(command, option) for command, spec in NEW_COMMANDS.items() for option in spec[3]]


@pytest.mark.parametrize("command, option", NEW_CASES, ids=[f"{c}{o}" for c, o in NEW_CASES])
@_settings(8)
@given(value=NUMBER_TEXT)
def test_cli_prescribe_and_batch_any_number_no_traceback(cli_files, cohorts, command, option,
                                                         value):
    """As test_cli_any_number_no_traceback, for prescribe and batch."""
    head, defaults, tail, _, limits = NEW_COMMANDS[command]
    changed = {option: value}
    assume(_cheap({**defaults, **changed}, limits))
    fill = {"out": str(cli_files["out"]), "mvc": cli_files["mvc"], "cohort": cohorts["cohort"]}
    argv = _argv([h.format(**fill) for h in head], defaults, changed,
                 [t.format(**fill) for t in tail])
    code, _, lines = run_cli(argv)
    _assert_clean(code, lines, argv)


CELL_TEXT = st.one_of(NUMBER_TEXT, st.text(max_size=30))


@pytest.mark.parametrize("column", COHORT_COLUMNS[1:])
@_settings(10)
@given(value=CELL_TEXT)
def test_batch_any_cohort_cell_is_a_row_result(cli_files, column, value):
    """Any text in one cell of a cohort row: exit 0, nothing on stderr, and
    one result row per subject; that subject's row is ok (the same result
    as the cell read as a float by Subject) or an error naming the column,
    and the other subject is ok. The time constants are varied with the
    closed form only (a valid tiny T_fat makes each simulated run long,
    though within the table's simulation_steps)."""
    import csv
    method = "closed-form" if column in ("T_fat", "T_rec") else "both"
    out = cli_files["out"]
    cohort = _write_cohort(out / "cells.csv", [PERSON2, dict(PERSON2, id="odd",
                                                             **{column: value})])
    results = out / "cells-results.csv"
    argv = ["batch", cohort, "-o", str(results), "--force", "--workers", "0", "--method",
            method]
    code, _, lines = run_cli(argv)
    assert (code, lines) == (0, []), (argv, code, lines)
    with open(results, newline="", encoding="utf-8") as f:
        rows = {r["id"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"p2", "odd"}
    assert rows["p2"]["status"] == "ok"
    odd = rows["odd"]
    assert odd["status"] in ("ok", "error")
    if odd["status"] == "error":
        # Usually the column's own check; an allowed value may also fail in the
        # computation (e.g. a subnormal fit_min, see test_batch_bad_rows.py).
        assert odd["message"].strip() and "\n" not in odd["message"], odd
    elif value.strip() == "":
        assert column in ("T_s", "T_rec"), odd          # optional: the default is used
    else:
        assert _number(value.strip()) is not None and math.isfinite(_number(value.strip()))
        assert odd["closed_form_kg"] != ""


def _new_table(files, cohorts):
    """``(argv, expected exit code)`` for prescribe and batch, all cheap."""
    out = files["out"]
    S = [*_argv([], THETA, {}), *_argv([], BODY, {})]
    results = str(out / "status.csv")
    B = ["--workers", "0"]
    return [
        (["prescribe", *S, "--reps", "10"], 0),
        (["prescribe", *S, "--reps", "0"], 2),
        (["prescribe", *S, "--percent-1rm", "70", "--method", "closed-form"], 0),
        (["prescribe", *S, "--percent-1rm", "101"], 2),
        (["prescribe", *S], 2),                                      # no --reps nor --percent
        (["prescribe", "--mvc", files["mvc"], *S, "--reps", "10"], 2),  # --mvc and theta
        (["prescribe", *S, "--reps", "8-12", "--method", "closed-form"], 0),
        (["prescribe", *S, "--reps", "10", "-o", str(out / "no" / "r.html")], 2),
        (["batch", cohorts["cohort"], "-o", results, "--force", *B], 0),
        (["batch", cohorts["cohort"], "-o", results, *B], 2),        # exists: no --force
        (["batch", cohorts["cohort"], "-o", results, "--resume", *B], 0),   # all done
        (["batch", cohorts["cohort"], "-o", results, "--force", "--reps", "0", *B], 2),
        (["batch", cohorts["cohort"], "-o", cohorts["cohort"], "--force", *B], 2),
        (["batch", cohorts["empty"], "-o", results, "--force", *B], 2),
        (["batch", cohorts["bad"], "-o", str(out / "bad.csv"), "--force", *B], 0),
        (["batch", cohorts["cohort"], "-o", str(out / "no" / "b.csv"), *B], 2),
        (["batch", cohorts["cohort"], "-o", results, "--force", "--workers", "257"], 2),
        (["batch", cohorts["cohort"], "-o", results, "--force", "--scheduler", "garbage"], 2),
    ]


def test_prescribe_and_batch_exit_status_fifty_times_out_of_fifty(cli_files, cohorts):
    table = _new_table(cli_files, cohorts)
    assert {argv[0] for argv, _ in table} == {"prescribe", "batch"}
    _fifty_times(table)
