"""N-RM prediction: closed form, iterative search through the FMU, relation.

References: an independent integration of eq. (19) for the closed form, an
independent solve_ivp + brentq search for the iterative N-RM, and the
paper's Table 1 / Figure 6.
"""

import json
import math

import numpy as np
import pytest

from nrm.formulas.analytic import closed_form_nrm, stationary_fitness, top_envelope
from nrm.experiments.inversion import invert
from nrm.experiments.mvc import emulate_mvc
from nrm.frontends.cli import main
from nrm.frontends.paper import TABLE1, subject_for_row
from nrm.prediction import predict
from nrm.experiments.load_repetition import load_repetition_curve
from nrm.formulas.relation import fit_relation
from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.subject import PERSON2, Subject
from reference import (closed_form_by_integration, inverse_peak, inverse_reference,
                       iterative_nrm_reference, nrm_reference)


# --- closed form, eq. (21) ------------------------------------------------------

@pytest.mark.parametrize("row", [TABLE1[0], TABLE1[1], TABLE1[3], TABLE1[8]],
                         ids=lambda r: f"person{r[0]}")
@pytest.mark.parametrize("reps", [1, 5, 10, 12, 30])
def test_closed_form_matches_integration_of_eq19(row, reps):
    subject = Subject(row[1], row[2], row[3], shoulder_height=0.62, body_mass=70.0)
    p = subject.fmu_parameters()
    expected = closed_form_by_integration(reps, p["M_max"], p["T_fat"], p["fit_min"],
                                          p["Theta"], p["r_load"])
    assert closed_form_nrm(subject, reps).load_kg == pytest.approx(expected, rel=1e-6)


def test_closed_form_person2_is_the_papers_38_7_kg():
    # h_S = 0.68 m, m_P = 60 kg reproduce Table 1's m~ = 38.7 kg (to its rounding).
    assert closed_form_nrm(PERSON2, 10).load_kg == pytest.approx(38.7, abs=0.05)


def test_closed_form_fit_tilde_choices():
    base = closed_form_nrm(PERSON2, 10)
    stat = closed_form_nrm(PERSON2, 10, fit_tilde="stationary")
    # Recovery raises the stationary fitness above fit_min, so more load.
    assert stat.fit_tilde > PERSON2.fit_min
    assert stat.load_kg > base.load_kg
    # fit~ is where eq. (17) stands still for the constant f_fat = lambda
    # at the predicted load: its right-hand side, written out here, vanishes.
    assert PERSON2.fit_min < stat.fit_tilde < 1.0
    assert _eq17_rhs(stat.fit_tilde, stat.lam, 0.58, 6.99, 69.9) == pytest.approx(0.0, abs=1e-13)
    assert closed_form_nrm(PERSON2, 10, fit_tilde=0.58).load_kg == base.load_kg
    with pytest.raises(ValueError, match="fit_tilde"):
        closed_form_nrm(PERSON2, 10, fit_tilde="mean")
    with pytest.raises(ValueError, match="fit_tilde = 1.5 is out of range"):
        closed_form_nrm(PERSON2, 10, fit_tilde=1.5)


def _eq17_rhs(fit, lam, fit_min, T_fat, T_rec):
    """d fit / dt of eq. (17) for f_fat = lam, a = lam / fit [1/s]."""
    a = lam / fit
    return (fit_min - fit) * a / T_fat + (1.0 - fit) * (1.0 - a) / T_rec


@pytest.mark.parametrize("share", [0.01, 0.2, 0.5, 0.8, 0.99])
@pytest.mark.parametrize("fit_min, T_fat, T_rec", [(0.58, 6.99, 69.9), (0.05, 37.4, 374.0),
                                                   (0.7, 3.12, 31.2), (0.37, 5.77, 10.0)])
def test_stationary_fitness_is_where_eq17_stands_still(share, fit_min, T_fat, T_rec):
    """For lambda < fit_min the root is in (fit_min, 1), eq. (17) vanishes
    there and its slope is negative (a stable rest point the fitness tends
    to): checked with the right-hand side written out in the test, not
    with the quadratic."""
    lam = share * fit_min
    f = stationary_fitness(lam, fit_min, T_fat, T_rec)
    assert fit_min < f < 1.0
    assert _eq17_rhs(f, lam, fit_min, T_fat, T_rec) == pytest.approx(0.0, abs=1e-13)
    h = 1e-6
    assert _eq17_rhs(f + h, lam, fit_min, T_fat, T_rec) < 0 < _eq17_rhs(f - h, lam, fit_min,
                                                                          T_fat, T_rec)


@pytest.mark.parametrize("lam", [0.75, 0.9, 1.0])
def test_stationary_fitness_without_a_rest_point_is_fit_min(lam):
    """lambda above fit_min with T_rec = 10 T_fat: eq. (17) falls everywhere
    on [fit_min, 1] (no rest point a <= 1 allows); the documented answer is
    fit_min."""
    fit_min, T_fat, T_rec = 0.7, 3.12, 31.2
    grid = np.linspace(fit_min, 1.0, 1001)
    assert np.all(_eq17_rhs(grid, lam, fit_min, T_fat, T_rec) < 0)
    assert stationary_fitness(lam, fit_min, T_fat, T_rec) == fit_min


@pytest.mark.parametrize("reps", [0, -3, 2.5, True, "10"])
def test_bad_reps_is_a_value_error(reps):
    with pytest.raises(ValueError, match="reps .* allowed: whole numbers 1..1000"):
        closed_form_nrm(PERSON2, reps)


def test_top_envelope_reaches_one_at_t_m():
    cf = closed_form_nrm(PERSON2, 10)
    assert top_envelope(PERSON2, cf.load_kg, [cf.t_m])[0] == pytest.approx(1.0, rel=1e-12)


# --- iterative N-RM through the FMU --------------------------------------------------

@pytest.mark.parametrize("row", TABLE1, ids=lambda r: f"person{r[0]}")
def test_iterative_agrees_with_closed_form_on_table1(session, row):
    subject = subject_for_row(row)
    cf = closed_form_nrm(subject, 10).load_kg
    sim = simulated_nrm(subject, 10, session=session)
    assert sim.feasible
    assert sim.bracket[1] - sim.bracket[0] <= 0.01
    # The closed form neglects recovery (T_rec) and takes the envelope at t_m
    # although the last peak of a(t) comes a quarter repetition earlier: the
    # simulation may lift more, never less. How much more is split up in the
    # next test: the peak timing to 0.25 %, the rest is recovery, which for
    # Table 1 at N = 10 adds 0.3 % (person 4) to 3.4 % (persons 1 and 7).
    # So 4 % over the closed form, against the paper's own m_sim / m~ of
    # 1.6 % to 5.3 %; the N-RM itself is checked to 0.011 kg against an
    # independent solution in test_nrm_reference.py.
    assert sim.load_kg >= cf
    assert sim.load_kg <= 1.04 * cf


@pytest.mark.parametrize("row", TABLE1, ids=lambda r: f"person{r[0]}")
def test_gap_to_closed_form_is_peak_timing_plus_recovery(session, row):
    """Without recovery (T_rec = 1e6 s, the FMU's largest) the only thing
    eq. (21) leaves out is that a(t) peaks at t_m - T/4, a quarter
    repetition before t_m: the simulated N-RM is then eq. (19)'s N-RM for
    N - 1/4 repetitions (integrated independently) to 0.25 % (0.16 % seen:
    the oscillation of f_fat around its mean lambda, which eq. (19)
    averages out, costs a little fitness). Recovery can only add to that."""
    subject = subject_for_row(row)
    p = subject.fmu_parameters()
    no_rec = Subject(subject.M_max, subject.T_fat, subject.fit_min,
                     shoulder_height=subject.shoulder_height, body_mass=subject.body_mass,
                     overrides={"T_rec": 1e6})
    sim_no_rec = simulated_nrm(no_rec, 10, session=session).load_kg
    at_last_peak = closed_form_by_integration(10 - 0.25, p["M_max"], p["T_fat"], p["fit_min"],
                                              p["Theta"], p["r_load"])
    assert sim_no_rec == pytest.approx(at_last_peak, rel=0.0025)
    assert simulated_nrm(subject, 10, session=session).load_kg >= sim_no_rec - 0.01


def test_iterative_matches_independent_search(session):
    sim = simulated_nrm(PERSON2, 10, session=session)
    expected = iterative_nrm_reference(10, 38.0, 40.5)
    assert expected == pytest.approx(39.157, abs=0.01)
    assert sim.bracket[0] <= expected + 1e-3 and expected <= sim.bracket[1] + 1e-3


def test_iterative_result_is_what_the_inversion_shows(session):
    """Forward check: the N-RM keeps a(t) <= 1 for N repetitions; 0.01 kg more does not."""
    sim = simulated_nrm(PERSON2, 10, session=session)
    ok = invert(PERSON2, sim.bracket[0], reps=10, session=session)
    too_much = invert(PERSON2, sim.bracket[1], reps=10, session=session)
    assert ok.a_peak <= 1.0 and not ok.exhausted
    assert too_much.a_peak > 1.0 and too_much.exhausted
    assert too_much.reps_completed == 9
    # Sampled every 20 ms the series agrees with the FMU's own peak.
    assert ok.activation.max() == pytest.approx(ok.a_peak, abs=1e-4)


def test_iterative_edge_cases(session):
    one = simulated_nrm(PERSON2, 1, session=session)
    many = simulated_nrm(PERSON2, 60, session=session)
    ten = simulated_nrm(PERSON2, 10, session=session)
    assert one.load_kg > ten.load_kg > many.load_kg > 0
    assert one.load_kg >= closed_form_nrm(PERSON2, 1).load_kg
    weak = Subject(M_max=2.0, T_fat=5.0, fit_min=0.5)
    result = simulated_nrm(weak, 10, session=session)
    assert not result.feasible and result.load_kg == 0.0
    assert "too weak" in result.message
    assert result.evaluations <= 3


def test_search_is_economical(session):
    # Started from the closed form, a handful of FMU runs suffice.
    assert simulated_nrm(PERSON2, 10, session=session).evaluations <= 6


def test_prediction_warns_about_extrapolation(session):
    short = predict(PERSON2, 10, session=session)
    assert short.warnings == []
    long = predict(PERSON2, 20, session=session)
    assert any("extrapolates" in w for w in long.warnings)
    only = predict(PERSON2, 10, method="closed-form", session=session)
    assert only.simulated_kg is None and only.closed_form_kg == pytest.approx(38.733, abs=1e-3)


# --- load-repetition relation, eq. (22) ----------------------------------------------

def test_person2_relation_matches_figure6(session):
    curve = load_repetition_curve(PERSON2, 12, session=session)
    rel = curve.relation.as_dict()
    # Paper: 66.8 % + 50.2 % exp(-0.42 N), printed to 0.1 % and 0.01.
    assert rel["b0"] == pytest.approx(66.8, abs=0.3)
    assert rel["b1"] == pytest.approx(50.2, abs=0.3)
    assert rel["b2"] == pytest.approx(0.42, abs=0.005)
    assert curve.relation.rms < 0.002
    assert [p.reps for p in curve.points] == list(range(1, 13))
    cf = [p.closed_form_kg for p in curve.points]
    sim = [p.simulated_kg for p in curve.points]
    assert all(np.diff(cf) < 0) and all(np.diff(sim) < 0)
    assert all(s >= c for s, c in zip(sim, cf))
    table = curve.percent_table()
    assert table[0][1] == pytest.approx(100.0)
    # "About 67 % of the 1-RM would allow for more than 12 repetitions."
    assert 66 < table[-1][1] < 68


def test_fit_relation_recovers_exact_parameters():
    n = np.arange(1, 13)
    ratio = 0.668 + 0.502 * np.exp(-0.42 * n)
    fit = fit_relation(n, 50.0 * ratio / ratio[0])
    assert (fit.b0 * ratio[0], fit.b1 * ratio[0], fit.b2) == pytest.approx(
        (0.668, 0.502, 0.42), rel=1e-6)
    with pytest.raises(ValueError):
        fit_relation([2, 3, 4], [1, 2, 3])


def test_subject_validation():
    with pytest.raises(ValueError, match=r"fit_min = 1.2 is out of range; allowed: \(0, 1\)"):
        Subject(M_max=100, T_fat=5, fit_min=1.2)
    with pytest.raises(ValueError, match="shoulder_height"):
        Subject(M_max=100, T_fat=5, fit_min=0.5, shoulder_height=-1)
    with pytest.raises(ValueError, match="M_max"):
        Subject(M_max=math.nan, T_fat=5, fit_min=0.5)
    s = Subject(M_max=100, T_fat=5, fit_min=0.5, shoulder_height=0.6, body_mass=80)
    p = s.fmu_parameters()
    assert p["Theta"] == pytest.approx(0.26 * 80 * 0.36)
    assert p["r_load"] == pytest.approx(0.132)
    assert p["T_rec"] == pytest.approx(50.0)
    assert s.repetition_time == pytest.approx(4.0)


# --- infeasible cases: what predict says --------------------------------------------

WEAK = Subject(M_max=2.0, T_fat=5.0, fit_min=0.5)


def _weak_peak_at_zero_load(reps):
    p = WEAK.fmu_parameters()
    return inverse_peak(0.0, reps, M_max=p["M_max"], fit_min=p["fit_min"], T_fat=p["T_fat"],
                        T_rec=p["T_rec"], Theta=p["Theta"], r_load=p["r_load"])


@pytest.mark.parametrize("method", ["both", "closed-form", "simulate"])
def test_predict_warns_when_no_load_is_possible(session, method):
    """M_max = 2 N.m cannot even move the trunk's own inertia: the search
    says so with the peak activation at zero load (checked against the
    independent solution) and eq. (21)'s negative load is called what it is;
    each warning comes with the method that produced it."""
    result = predict(WEAK, 10, method=method, session=session)
    too_weak = [w for w in result.warnings if w.startswith("too weak for 10 repetitions")]
    negative = [w for w in result.warnings if w.startswith("eq. (21) gives -")]
    # M_max = 2 N.m lies inside the allowed range but outside the plausible one.
    implausible = [w for w in result.warnings if w.startswith("M_max = 2 N.m is implausible")]
    assert len(implausible) == 1
    assert len(result.warnings) == len(too_weak) + len(negative) + len(implausible)
    if method in ("both", "simulate"):
        assert result.simulated_kg == 0.0
        assert len(too_weak) == 1
        peak = float(too_weak[0].split("peaks at ")[1].split(" > 1")[0])
        # Exhausted from the first repetition on, the activation is clipped
        # at 1 and (the motion's own inertia needs no extensor half of each
        # repetition) at 0 all through the set: the FMU's fixed-step RK4 on
        # its 0.25 s grid crosses those kinks at low order, 0.24 % off the
        # reference here (6.198 against 6.183); the verdict does not depend
        # on it.
        assert peak == pytest.approx(_weak_peak_at_zero_load(10), rel=0.005)
        assert peak > 1.0
    else:
        assert result.simulated_kg is None and too_weak == []
    if method in ("both", "closed-form"):
        # Reported as 0 kg (no load), eq. (21)'s negative value in the warning.
        from nrm.formulas.analytic import closed_form_nrm
        raw = closed_form_nrm(WEAK, 10).load_kg
        assert result.closed_form_kg == 0.0 and raw < 0
        assert negative == [f"eq. (21) gives {raw:.2f} kg: the subject "
                            "cannot perform 10 repetitions with any load"]
    else:
        assert result.closed_form_kg is None and negative == []


def test_predict_cli_prints_the_infeasible_warnings(capsys):
    code = main(["predict", "--m-max", "2", "--t-fat", "5", "--fit-min", "0.5",
                 "--shoulder-height", "0.68", "--body-mass", "60", "--reps", "10"])
    out = capsys.readouterr().out
    assert code == 0
    warnings = [line for line in out.splitlines() if line.startswith("warning: ")]
    assert len(warnings) == 3
    assert warnings[0].startswith("warning: M_max = 2 N.m is implausible")
    assert warnings[1].startswith("warning: too weak for 10 repetitions")
    assert warnings[2].startswith("warning: eq. (21) gives -")
    assert "N-RM, iterative simulation  0.00 kg" in out


def test_predict_warns_when_the_search_hits_its_cap(session):
    strong = Subject(M_max=5000.0, T_fat=6.99, fit_min=0.58, shoulder_height=0.3)
    result = predict(strong, 10, session=session)
    assert result.closed_form_kg > 4000
    assert result.simulated_kg == 1000.0
    assert any("1000 kg" in w for w in result.warnings), result.warnings


# --- the CLI's text output, checked against numbers computed independently ---------

SUBJECT_ARGS = ["--m-max", "119.82", "--t-fat", "6.99", "--fit-min", "0.58",
                "--shoulder-height", "0.68", "--body-mass", "60"]


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    assert code == 0, err
    assert err == ""
    return out


def test_mvc_fit_text_output(capsys, tmp_path, session):
    """`mvc fit` on a noise-free emulated MVC, exact-lag model: the text
    shows theta itself (Table 1's person 2 to 4 decimals), and every printed
    number is the JSON output's, rounded as printed."""
    truth = {"M_max": 119.82, "T_s": 0.11, "fit_min": 0.58, "T_fat": 6.99}
    units = {"M_max": "N.m", "T_s": "s", "fit_min": "", "T_fat": "s"}
    for noise in (0.0, 2.0):
        csv = tmp_path / f"mvc{noise:g}.csv"
        emulate_mvc(PERSON2, noise=noise, seed=3, session=session).to_csv(csv)
        text = _run(capsys, "mvc", "fit", str(csv), "--model", "exact-lag")
        data = json.loads(_run(capsys, "mvc", "fit", str(csv), "--model", "exact-lag",
                               "--json"))
        lines = text.splitlines()
        assert lines[0].startswith(f"{csv}: 2000 samples")      # what was read and detected
        lines = lines[2:]
        assert lines[0] == f"MVC fit of {csv} (2000 samples, model exact-lag):"
        for line, name in zip(lines[1:5], ("M_max", "T_s", "fit_min", "T_fat")):
            words = line.split()
            assert words[0] == name
            value, stderr = float(words[1]), float(words[3])
            lo, hi = (float(x) for x in line.split("[")[1].rstrip("]").split(","))
            if noise == 0.0:
                assert value == pytest.approx(truth[name], abs=5e-5)
            else:       # 2 N.m of noise: a real standard error, 95 % interval by t
                assert stderr > 1e-3 and lo < truth[name] < hi
                assert hi - lo == pytest.approx(2 * 1.9612 * stderr, rel=1e-3, abs=2e-4)
            assert value == pytest.approx(data[name], abs=5e-5)
            assert stderr == pytest.approx(data["stderr"][name], abs=5e-5)
            assert (units[name] in words) if units[name] else len(words) == 8
            assert (lo, hi) == pytest.approx(tuple(data["ci95"][name]), abs=5e-5)
        assert lines[5] == f"  residual RMS {data['residual_rms']:.3f} N.m"
        # Noise-free the residual is the FMU's own error; else the noise's SD.
        assert float(lines[5].split()[2]) == pytest.approx(noise, abs=0.1)
        assert lines[6].startswith("  model exact-lag")
        assert len(lines) == 7                  # no warnings for a good fit


def test_curve_text_output(capsys):
    """`curve --max-reps 4` for person 2: the closed-form column is eq. (19)
    integrated independently, the simulated column the independent
    solve_ivp N-RM, the % columns those over N = 1, the relation line the
    JSON output's eq. (22) parameters."""
    text = _run(capsys, "curve", *SUBJECT_ARGS, "--max-reps", "4")
    data = json.loads(_run(capsys, "curve", *SUBJECT_ARGS, "--max-reps", "4", "--json"))
    lines = text.splitlines()
    assert lines[0].split() == ["N", "closed", "form", "%", "1-RM", "simulated", "%", "1-RM"]
    p = PERSON2.fmu_parameters()
    rows = [line.split() for line in lines[1:5]]
    cf = [float(r[1]) for r in rows]
    sim = [float(r[4]) for r in rows]
    for n, (r, point) in enumerate(zip(rows, data["points"]), start=1):
        assert int(r[0]) == n and r[2] == "kg" and r[5] == "kg"
        ref_cf = closed_form_by_integration(n, p["M_max"], p["T_fat"], p["fit_min"],
                                            p["Theta"], p["r_load"])
        assert cf[-1 + n] == pytest.approx(ref_cf, abs=0.0051)
        assert cf[-1 + n] == pytest.approx(point["closed_form_kg"], abs=0.0051)
        ref_sim = nrm_reference(n, 0.95 * point["simulated_kg"], 1.05 * point["simulated_kg"],
                                M_max=p["M_max"], fit_min=p["fit_min"], T_fat=p["T_fat"],
                                Theta=p["Theta"], r_load=p["r_load"])
        assert sim[n - 1] == pytest.approx(ref_sim, abs=0.0161)
        assert sim[n - 1] == pytest.approx(point["simulated_kg"], abs=0.0051)
        first = data["points"][0]
        assert float(r[3]) == pytest.approx(
            100 * point["closed_form_kg"] / first["closed_form_kg"], abs=0.051)
        assert float(r[6]) == pytest.approx(
            100 * point["simulated_kg"] / first["simulated_kg"], abs=0.051)
    rel = data["relation"]
    # as_dict() gives b0 and b1 in % of the 1-RM already.
    assert lines[5] == (f"eq. (22): m(N)/m1 = {rel['b0']:.1f} % + "
                        f"{rel['b1']:.1f} % exp(-{rel['b2']:.3f} N)")
    assert len(lines) == 6


def test_invert_text_output(capsys, tmp_path):
    """`invert`, exhausted and not: the time a(t) reaches 1 and the peak
    against the independent solve_ivp solution of eq. (17)."""
    csv = tmp_path / "a.csv"
    text = _run(capsys, "invert", *SUBJECT_ARGS, "--load", "39", "-o", str(csv))
    lines = text.splitlines()
    assert lines[0] == f"wrote {csv}: 2401 samples of time_s,activation,fitness,phi_ref_rad"
    assert len(csv.read_text().splitlines()) == 2402
    head = "load 39.00 kg, 12 repetitions: a(t) first reaches 1 at "
    assert lines[1].startswith(head) and lines[1].endswith(" s, after 10 complete repetitions")
    t_hit = float(lines[1][len(head):].split()[0])
    assert t_hit == pytest.approx(inverse_reference(39.0, 48.0)["t_exh"], abs=0.0051)
    assert len(lines) == 2

    text = _run(capsys, "invert", *SUBJECT_ARGS, "--load", "30", "--reps", "3", "-o", str(csv))
    lines = text.splitlines()
    assert lines[0] == f"wrote {csv}: 601 samples of time_s,activation,fitness,phi_ref_rad"
    head = "load 30.00 kg, 3 repetitions: a(t) stays below 1 (peak "
    assert lines[1].startswith(head) and lines[1].endswith(")")
    peak = float(lines[1][len(head):-1])
    p = PERSON2.fmu_parameters()
    assert peak == pytest.approx(inverse_peak(30.0, 3, M_max=p["M_max"], fit_min=p["fit_min"],
                                              T_fat=p["T_fat"], Theta=p["Theta"],
                                              r_load=p["r_load"]), abs=5.1e-4)


@pytest.mark.parametrize("fit_min", [1e-3, 1e-5, 1e-300])
def test_closed_form_for_a_tiny_fit_min(fit_min):
    """K = (1 - fit~) exp(1/fit~ - 1) overflowed below fit~ = 0.0014
    ("internal error: OverflowError" in the CLI); eq. (21) then needs W of
    a huge argument, its large-argument branch. Against the independent
    integration of eq. (19) at 1e-3, and continuous (and monotone) from
    fit_min = 0.0015, above the old overflow, down to the smallest."""
    subject = Subject(M_max=119.82, T_fat=6.99, fit_min=fit_min)
    cf = closed_form_nrm(subject, 10)
    assert math.isfinite(cf.load_kg) and cf.load_kg > 0
    if fit_min == 1e-3:
        p = subject.fmu_parameters()
        expected = closed_form_by_integration(10, p["M_max"], p["T_fat"], fit_min, p["Theta"],
                                              p["r_load"])
        assert cf.load_kg == pytest.approx(expected, rel=1e-6)
    above = closed_form_nrm(Subject(M_max=119.82, T_fat=6.99, fit_min=0.0015), 10).load_kg
    assert cf.load_kg <= above
    assert cf.load_kg == pytest.approx(above, rel=0.01)


def test_fit_relation_on_three_points_is_silent():
    """N = 1..3 (the CLI's smallest --max-reps) fixes eq. (22)'s three
    parameters exactly; scipy cannot estimate their covariance then and
    used to print an OptimizeWarning on stderr (two lines in the CLI)."""
    import warnings
    n = np.arange(1, 4)
    ratio = 0.668 + 0.502 * np.exp(-0.42 * n)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fit = fit_relation(n, 50.0 * ratio / ratio[0])
    assert fit.b2 == pytest.approx(0.42, rel=1e-4)
