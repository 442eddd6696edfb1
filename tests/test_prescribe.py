"""`nrm prescribe`: the load table, --percent-1rm, JSON, plot and the
self-contained HTML report, and its error contract (real FMU throughout)."""

import base64
import json
import math
import os
import re

import numpy as np
import pytest

from nrm.experiments.mvc import emulate_mvc
from nrm.frontends.cli import main
from nrm.frontends.prescribe import prescribe
from nrm.limits import limit
from nrm.subject import PERSON2, Subject
from reference import TABLE2, closed_form_by_integration, iterative_nrm_reference

THETA = ["--m-max", "119.82", "--t-fat", "6.99", "--fit-min", "0.58"]
BODY = ["--shoulder-height", "0.68", "--body-mass", "60"]
PNG = b"\x89PNG\r\n\x1a\n"


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def mvc_csv(tmp_path_factory, session):
    path = tmp_path_factory.mktemp("prescribe") / "mvc.csv"
    emulate_mvc(PERSON2, noise=2.0, seed=4, session=session).to_csv(path)
    return path


def _epley(w1, n):
    return w1 / (1 + n / 30)


def _brzycki(w1, n):
    return w1 * (37 - n) / 36


def _mayhew(w1, n):
    return w1 * (52.2 + 41.9 * math.exp(-0.055 * n)) / 100


def test_reps_range_table_from_theta(capsys):
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "15-18", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert [r["reps"] for r in data["rows"]] == [15, 16, 17, 18]
    w1 = data["one_rm_kg"]
    assert data["anchor"] == "simulate"
    # The simulated 1-RM against the independent solve_ivp + brentq search
    # (the FMU's search stops at a bracket of 0.02 kg).
    assert w1 == pytest.approx(iterative_nrm_reference(1, 40.0, 90.0), abs=0.03)
    for r in data["rows"]:
        n = r["reps"]
        # Independent integration of eq. (19) for the closed form.
        ref = closed_form_by_integration(n, 119.82, 6.99, 0.58, TABLE2["Theta"],
                                         TABLE2["r_load"])
        assert r["closed_form_kg"] == pytest.approx(ref, rel=1e-6)
        assert r["percent_1rm"] == pytest.approx(100 * r["simulated_kg"] / w1)
        assert r["epley_kg"] == pytest.approx(_epley(w1, n))
        assert r["brzycki_kg"] == pytest.approx(_brzycki(w1, n))
        assert r["mayhew_kg"] == pytest.approx(_mayhew(w1, n))
        # theta given directly: no interval, no conservative load.
        assert r["closed_form_kg_ci"] is None and r["simulated_kg_ci"] is None
        assert r["conservative_kg"] is None
    assert any("no interval and no lower 95 % bound" in n for n in data["notes"])
    assert any("up to about 10 repetitions" in n for n in data["notes"])
    # Extrapolation is no generic warning but a row mark and one note: every
    # set of 15..18 repetitions (4 s each) is longer than 2.5 x 20 s = 50 s.
    assert not any("extrapolates the fatigue model" in w for w in data["warnings"])
    assert all(r["extrapolated"] for r in data["rows"])
    far = [n for n in data["notes"] if n.startswith("* N = 15-18")]
    assert len(far) == 1 and "fit_min = 0.580" in far[0] and "flattens" in far[0]
    assert data["extrapolation_reps"] == pytest.approx(2.5 * 20.0 / 4.0)
    # Every N asked for is extrapolated: the prescription is unreliable.
    assert data["reliable"] is False
    assert any("N = 15-18 extrapolate" in r for r in data["unreliable_reasons"])
    assert set(data) >= {"subject", "method", "anchor", "one_rm_kg", "target_percent_1rm",
                         "chosen_reps", "rows", "fit", "warnings", "notes", "outputs"}
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "12")
    assert code == 0, err
    lines = out.splitlines()
    head = next(i for i, l in enumerate(lines) if l.lstrip().startswith("N "))
    assert lines[head + 1].split()[0] == "12"
    assert any(l.startswith("note: no interval") for l in lines)


def test_closed_form_anchor(capsys):
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "1-3", "--method",
                         "closed-form", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["anchor"] == "closed-form"
    assert data["rows"][0]["simulated_kg"] is None
    assert data["one_rm_kg"] == data["rows"][0]["closed_form_kg"]
    assert data["rows"][0]["percent_1rm"] == pytest.approx(100.0)
    assert data["rows"][0]["brzycki_kg"] == pytest.approx(data["one_rm_kg"])


def test_percent_1rm_picks_the_closest_n(capsys, mvc_csv):
    code, out, err = run(capsys, "prescribe", "--mvc", str(mvc_csv), *BODY,
                         "--percent-1rm", "70", "--json")
    assert code == 0, err
    data = json.loads(out)
    # The chosen N is the row closest to 70 %; the table brackets 70 % and
    # the percentages fall with N, so no N outside it is closer. Each row's
    # percentage is its own simulated load over the printed 1-RM.
    rows = data["rows"]
    best = data["chosen_reps"]
    assert data["target_percent_1rm"] == 70
    assert [r["reps"] for r in rows] == list(range(best - 2, best + 3))
    pct = [r["percent_1rm"] for r in rows]
    assert all(a > b for a, b in zip(pct, pct[1:]))
    assert pct[0] > 70 > pct[-1]
    assert min(rows, key=lambda r: abs(r["percent_1rm"] - 70))["reps"] == best
    assert pct[1] > 70 > pct[3] or abs(pct[2] - 70) < min(abs(pct[1] - 70), abs(pct[3] - 70))
    for r in rows:
        assert r["percent_1rm"] == pytest.approx(100 * r["simulated_kg"] / data["one_rm_kg"])
        for key, est in (("closed_form_kg_ci", "closed_form_kg"),
                         ("simulated_kg_ci", "simulated_kg")):
            assert len(r[key]) == 2 and r[key][0] < r[est] < r[key][1]
        assert r["conservative_kg"] == pytest.approx(min(r["closed_form_kg_ci"][0],
                                                         r["simulated_kg_ci"][0]))
    # conservative_kg keeps its name; the note says what it is.
    assert data["conservative_note"].startswith(
        "conservative_kg is the lower 95 % bound (fit uncertainty only)")
    assert "not a safety margin" in data["conservative_note"]
    # The simulated 1-RM of the fitted theta against the independent search.
    fit = data["fit"]
    assert data["one_rm_kg"] == pytest.approx(iterative_nrm_reference(
        1, 40.0, 90.0, M_max=fit["M_max"], fit_min=fit["fit_min"], T_fat=fit["T_fat"],
        T_rec=10 * fit["T_fat"]), abs=0.03)
    # The population formulas' N for 70 %, solved by hand: Epley 30 (1/0.7 - 1),
    # Brzycki 37 - 36 * 0.7, Mayhew ln(41.9 / 17.8) / 0.055.
    assert data["population_reps"]["epley"] == pytest.approx(12.857143, abs=1e-6)
    assert data["population_reps"]["brzycki"] == pytest.approx(11.8)
    assert data["population_reps"]["mayhew"] == pytest.approx(15.5652, abs=1e-4)
    # 100 % is the 1-RM itself.
    code, out, err = run(capsys, "prescribe", "--mvc", str(mvc_csv), *BODY,
                         "--percent-1rm", "100", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["chosen_reps"] == 1 and [r["reps"] for r in data["rows"]] == [1, 2, 3]


def test_percent_below_the_relation_is_an_error(capsys):
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--percent-1rm", "40")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert "percent_1rm = 40 is below this patient's individual relation" in err


def test_html_report_is_self_contained(capsys, mvc_csv, tmp_path):
    report, png = tmp_path / "report.html", tmp_path / "relation.png"
    code, out, err = run(capsys, "prescribe", "--mvc", str(mvc_csv), *BODY, "--reps", "8-10",
                         "-o", str(report), "--plot", str(png))
    assert code == 0, err
    assert f"wrote report {report}" in out and f"wrote plot {png}" in out
    assert png.read_bytes().startswith(PNG) and png.stat().st_size > 10000
    text = report.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", text, re.I)
    assert "<script" not in text.lower() and "<link" not in text.lower()
    assert "@media print" in text
    images = re.findall(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(images) == 2          # the recording with its fit, and the relation
    for b64 in images:
        assert base64.b64decode(b64).startswith(PNG)
    for n in (8, 9, 10):
        assert f"<td>{n}</td>" in text
    assert "95 % interval" in text and "conservative" not in text.lower()
    # The caveat stands beside the table in normal text, not in the small grey
    # notes after it: the bound is the fit's noise only, the model errs by 25 %.
    caveat = re.search(r'<p class="caveat">(.*?)</p>\s*<table>', text, re.S)
    assert caveat and "lower 95 % bound (fit uncertainty only)" in caveat.group(1)
    assert "25 % on average (median 17 %)" in caveat.group(1)
    assert "<th>lower 95 % bound (fit uncertainty only)</th>" in text
    # Person 2's repetition: 2 pi / Omega = 4 s.
    assert "sinusoidal motion, 4 s per repetition" in text
    # Only the two files: the temporary files were renamed into place.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["relation.png", "report.html"]


def test_report_from_theta_has_no_recording(capsys, tmp_path):
    report = tmp_path / "r.html"
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "10", "-o", str(report))
    assert code == 0, err
    text = report.read_text(encoding="utf-8")
    assert text.count('<img src="data:image/png;base64,') == 1
    assert "no intervals and no lower 95 % bound" in text


@pytest.mark.parametrize("argv, message", [
    (["--mvc", "MVC", *THETA[:2]], "--mvc conflicts with --m-max"),
    (["--mvc", "MVC", "--t-s", "0.1"], "--mvc conflicts with --t-s"),
    (["--m-max", "119.82"], "give --t-fat, --fit-min or --mvc FILE.csv"),
    (["--reps", "18-15"], "argument --reps: 18-15 is out of range"),
    (["--reps", "0"], "argument --reps: 0 is out of range"),
    (["--reps", "1-60"], "argument --reps: 1-60 is out of range"),
    (["--reps", "ten"], "argument --reps: 'ten' is not a repetition range"),
    (["--percent-1rm", "120"], "argument --percent-1rm: 120 is out of range"),
    (["--reps", "1" + "0" * 400], "is out of range"),
    (["--percent-1rm", "1" + "0" * 400], "is out of range"),
    (["--reps", "5", "--percent-1rm", "70"], "not allowed with argument"),
    ([], "one of the arguments --percent-1rm --reps is required"),
])
def test_bad_input_is_one_line_exit_2(capsys, mvc_csv, argv, message):
    argv = [str(mvc_csv) if a == "MVC" else a for a in argv]
    if "--mvc" not in argv and "--m-max" not in argv:
        argv = THETA + argv
    if not any(a in argv for a in ("--reps", "--percent-1rm")) and "required" not in message:
        argv += ["--reps", "10"]
    code, out, err = run(capsys, "prescribe", *argv, *BODY)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert message in err


def test_unwritable_outputs_fail_before_any_work(capsys, tmp_path, mvc_csv):
    png = tmp_path / "fig.png"
    missing = tmp_path / "no-such-folder" / "report.html"
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "10",
                         "--plot", str(png), "-o", str(missing))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "cannot write -o" in err and "does not exist" in err
    assert not png.exists() and not missing.parent.exists()
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "10", "-o", str(tmp_path))
    assert code == 2 and "it is a folder" in err
    before = mvc_csv.read_bytes()
    code, out, err = run(capsys, "prescribe", "--mvc", str(mvc_csv), *BODY, "--reps", "10",
                         "-o", str(mvc_csv))
    assert code == 2 and "is also --mvc" in err
    assert mvc_csv.read_bytes() == before
    if os.geteuid() != 0:            # root may write into a read-only folder
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "10",
                                 "-o", str(ro / "r.html"))
            assert code == 2 and "is not writable" in err
            assert list(ro.iterdir()) == []
        finally:
            ro.chmod(0o700)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name != "ro") == []


def test_api_arguments(session):
    with pytest.raises(ValueError, match="give either reps or percent_1rm"):
        prescribe(PERSON2, session=session)
    with pytest.raises(ValueError, match="give either reps or percent_1rm"):
        prescribe(PERSON2, reps=[10], percent_1rm=70, session=session)
    with pytest.raises(ValueError, match=r"reps: 0 is out of range; allowed: whole numbers "
                                         r"1..100"):
        prescribe(PERSON2, reps=[0], session=session)
    with pytest.raises(ValueError, match="method = 'all' is unknown"):
        prescribe(PERSON2, reps=[10], method="all", session=session)
    rx = prescribe(PERSON2, percent_1rm=70, method="closed-form", session=session)
    pct = {n: 100 * r for n, r in
           ((n, closed_form_by_integration(n, 119.82, 6.99, 0.58, TABLE2["Theta"],
                                           TABLE2["r_load"])) for n in range(1, 20))}
    one = pct[1]
    best = min(pct, key=lambda n: abs(100 * pct[n] / one - 70))
    assert rx.chosen_reps == best
    assert np.isclose(rx.one_rm_kg, one / 100, rtol=1e-6)


def test_report_with_a_detected_window(session, mvc_csv):
    """The report function takes the raw recording and the detected window
    (what a reader with onset detection gives): recording figure and the
    window in the text."""
    from nrm.experiments.mvc import MvcRecording, fit_mvc
    from nrm.frontends.report import patient_report_html
    rec = MvcRecording.from_csv(mvc_csv)
    fit = fit_mvc(rec, model="exact-lag")
    raw = MvcRecording(np.concatenate([np.arange(1, 200) / 100, rec.time + 2.0]),
                       np.concatenate([np.full(199, 5.0), rec.moment + 5.0]))
    subject = PERSON2.with_theta(*fit.theta)
    rx = prescribe(subject, reps=[10], fit=fit, session=session)
    text = patient_report_html(rx, recording=raw, window=(2.0, 22.0), baseline=5.0)
    assert text.count('<img src="data:image/png;base64,') == 2
    assert "Detected contraction 2.00&ndash;22.00 s" in text
    assert "baseline 5.0 N&middot;m removed" in text
    assert "<td>10</td>" in text
    # Interval cells stay on one line (they wrapped at the dash before).
    assert "td.ci { white-space: nowrap; }" in text
    row = next(line for line in text.split("<tr") if line.startswith("><td>10</td>")
               or line.startswith(' class="chosen"><td>10</td>') or "<td>10</td><td>" in line)
    assert row.count('<td class="ci">') == 2, row


def test_prescribe_reads_a_device_export_with_baseline_and_time_offset(capsys, session,
                                                                        tmp_path):
    """``--mvc`` goes through the shared reader: a semicolon/decimal-comma
    export whose clock starts at 100 s, with 2 s of baseline at +30 N.m,
    gives person 2's prescription, and the report shows the detected window."""
    c = emulate_mvc(PERSON2, duration=20.0, rate=100.0, session=session)
    n_pre = 200
    t = 100.0 + np.arange(n_pre + c.time.size) / 100.0
    m = np.r_[np.zeros(n_pre), c.moment] + 30.0 \
        + np.random.default_rng(5).normal(0.0, 1.0, t.size)
    path = tmp_path / "export.csv"
    path.write_text("Zeit [s];Drehmoment [Nm]\n" + "".join(
        f"{repr(float(a)).replace('.', ',')};{repr(float(b)).replace('.', ',')}\n"
        for a, b in zip(t, m)))
    report = tmp_path / "report.html"
    code, out, err = run(capsys, "prescribe", "--mvc", str(path), "--reps", "10",
                         "--method", "closed-form", "--json", "-o", str(report), *BODY)
    assert code == 0, err
    got = json.loads(out)
    # The fit of the contraction alone: M_max near 119.82 N.m (eq. 13's bias
    # is below 1 %), not the 25 % a +30 N.m baseline adds without detection.
    assert got["subject"]["M_max"] == pytest.approx(119.82, rel=0.03)
    row = got["rows"][0]
    assert row["closed_form_kg"] == pytest.approx(38.73, rel=0.03)
    html = report.read_text()
    assert re.search(r"Detected contraction 10[12]\.\d\d&ndash;12[12]\.\d\d s", html), html[:2000]
    assert re.search(r"baseline (29\.[89]|30\.[01]) N&middot;m removed", html)


def test_api_types(session):
    """One int is one row; floats, bools and strings are no repetitions; the
    target takes numpy floats and refuses bool."""
    one = prescribe(PERSON2, reps=10, method="closed-form", session=session)
    assert [r.reps for r in one.rows] == [10]
    assert [r.reps for r in prescribe(PERSON2, reps=np.int64(10), method="closed-form",
                                      session=session).rows] == [10]
    for bad in (2.9, [10, 2.9], True, [True], "10", [np.float64(10.0)]):
        with pytest.raises(ValueError, match=r"reps.* is not a whole number"):
            prescribe(PERSON2, reps=bad, method="closed-form", session=session)
    with pytest.raises(ValueError, match=r"reps: 41 values given; allowed: .*at most 40"):
        prescribe(PERSON2, reps=list(range(1, 42)), method="closed-form", session=session)
    with pytest.raises(ValueError, match="percent_1rm = True is not a number"):
        prescribe(PERSON2, percent_1rm=True, method="closed-form", session=session)
    a = prescribe(PERSON2, percent_1rm=np.float32(70), method="closed-form", session=session)
    b = prescribe(PERSON2, percent_1rm=70.0, method="closed-form", session=session)
    assert a.chosen_reps == b.chosen_reps


def test_work_limits_come_from_the_table(capsys):
    """--reps 61-100 with T_fat 1 s took a minute: the simulated searches'
    grid steps are estimated first and refused beyond prescribe_steps, the
    limit named in the one-line message; the table holds the largest N and
    the number of rows."""
    from nrm.frontends import prescribe as module
    assert module.MAX_REPS == limit("prescribe_max_reps").hi == 100
    assert module.MAX_ROWS == limit("prescribe_rows").hi == 40
    weak = ["--m-max", "119.82", "--t-fat", "0.5", "--fit-min", "0.58"]
    subject = Subject(M_max=119.82, T_fat=0.5, fit_min=0.58, shoulder_height=0.68,
                      body_mass=60.0)
    # Counted by hand: 160 grid steps per repetition (20 x 4 s / 0.5 s), the
    # 1-RM plus one search per N = 61..100.
    assert subject.simulation_steps(1) == 160
    steps = 160 + 160 * sum(range(61, 101))
    assert steps > limit("prescribe_steps").hi
    code, out, err = run(capsys, "prescribe", *weak, *BODY, "--reps", "61-100")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert (f"reps 61..100 (40 rows) for this subject gives {steps} grid steps of simulation; "
            f"allowed: at most {limit('prescribe_steps').hi} (prescribe_steps)") in err
    # The closed form alone does no simulation.
    code, out, err = run(capsys, "prescribe", *weak, *BODY, "--reps", "61-100",
                         "--method", "closed-form", "--json")
    assert code == 0, err
    assert module.work_steps(subject, [10, 11], "both", fit=None) == 160 * 22
    assert module.work_steps(subject, [10, 11], "both", fit=object()) == 160 + 9 * 160 * 21
    # --percent-1rm: 8 bisection searches and 5 rows, counted at N = 100.
    assert module.work_steps(subject, None, "both", percent=True) == 160 + 13 * 160 * 100


def test_relation_plot_reuses_the_rows(session, monkeypatch):
    """The plot's simulated points are the rows' and the 1-RM, not a search
    for every N from 1 to max + 2: count the searches."""
    from nrm.experiments import repetition_maximum
    calls = []
    real = repetition_maximum.simulated_nrm

    def counting(subject, reps, **kw):
        calls.append(reps)
        return real(subject, reps, **kw)
    monkeypatch.setattr(repetition_maximum, "simulated_nrm", counting)
    monkeypatch.setattr("nrm.prediction.simulated_nrm", counting)
    rx = prescribe(PERSON2, reps=[15, 16], session=session)
    assert sorted(calls) == [1, 15, 16]
    sim = {n: v for n, _, v in rx.curve if v is not None}
    assert sim == {1: rx.one_rm_kg, 15: rx.rows[0].simulated_kg, 16: rx.rows[1].simulated_kg}
    assert all(cf is not None for _, cf, _ in rx.curve) and len(rx.curve) == 18


def test_outputs_are_all_or_nothing(capsys, tmp_path, monkeypatch):
    """The report builder fails after the plot was rendered: no file is
    left, neither the PNG nor a temporary; a failing rename of the second
    file removes the first again."""
    import nrm.frontends.report as report
    png, html = tmp_path / "fig.png", tmp_path / "r.html"

    def broken(*a, **k):
        raise ValueError("report builder failed")
    monkeypatch.setattr(report, "patient_report_html", broken)
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "10",
                         "--method", "closed-form", "--plot", str(png), "-o", str(html))
    assert code == 2 and "report builder failed" in err
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    real_replace = os.replace

    def second_fails(src, dst):
        if str(dst).endswith(".html"):
            raise OSError("disk full")
        return real_replace(src, dst)
    monkeypatch.setattr(os, "replace", second_fails)
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "10",
                         "--method", "closed-form", "--plot", str(png), "-o", str(html))
    assert code == 2 and "disk full" in err
    assert list(tmp_path.iterdir()) == []


def test_figures_are_closed_when_saving_fails(session, monkeypatch):
    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure
    from nrm.frontends.report import relation_png
    rx = prescribe(PERSON2, reps=[10], method="closed-form", session=session)
    before = len(plt.get_fignums())

    def fail(self, *a, **k):
        raise OSError("cannot render")
    monkeypatch.setattr(Figure, "savefig", fail)
    with pytest.raises(OSError, match="cannot render"):
        relation_png(rx)
    assert len(plt.get_fignums()) == before


def test_text_output_labels_and_population_reps(capsys):
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--percent-1rm", "70",
                         "--method", "closed-form")
    assert code == 0, err
    assert "conserv" not in out and "low 95 %" in out
    assert "low 95 % = the lower 95 % bound (fit uncertainty only)" in out
    assert ("the population formulas give 70 % of the 1-RM at: Epley (1985) N = 12.9, "
            "Brzycki (1993) N = 11.8, Mayhew et al. (1992) N = 15.6") in out
    assert "25 % on average (median 17 %)" in out


def test_report_states_the_subjects_repetition_time(session):
    """A slower exercise motion, Omega = pi/3 rad/s: 2 pi / Omega = 6 s per
    repetition in the report, not a fixed 4 s."""
    from nrm.frontends.report import patient_report_html
    slow = Subject(M_max=119.82, T_fat=6.99, fit_min=0.58, shoulder_height=0.68,
                   body_mass=60.0, overrides={"Omega": math.pi / 3})
    rx = prescribe(slow, reps=[10], method="closed-form", session=session)
    text = patient_report_html(rx)
    assert "sinusoidal motion, 6 s per repetition" in text


# --- the patient file: reliability, header, trials, recommendation, plot ----------


def _export(path, contraction, pre_s, offset_nm, t0, seed):
    """A device export: ``pre_s`` of baseline at ``offset_nm`` before the
    contraction, the clock starting at ``t0`` [s], 1 N.m of noise."""
    rate = 100.0
    n_pre = int(round(pre_s * rate))
    t = t0 + np.arange(n_pre + contraction.time.size) / rate
    m = np.r_[np.zeros(n_pre), contraction.moment] + offset_nm \
        + np.random.default_rng(seed).normal(0.0, 1.0, t.size)
    path.write_text("time_s,moment_Nm\n" + "".join(f"{float(a)!r},{float(b)!r}\n"
                                                    for a, b in zip(t, m)))
    return path


@pytest.fixture(scope="module")
def two_people(tmp_path_factory, session):
    """Two 'trials' of different people (person 2 and a weaker one): the
    trials disagree far beyond their noise, a warning, so any prediction
    from them is unreliable."""
    folder = tmp_path_factory.mktemp("trials")
    weak = Subject(M_max=100.0, T_fat=9.0, fit_min=0.5)
    a = _export(folder / "trial_a.csv", emulate_mvc(PERSON2, session=session), 1.5, 10.0,
                50.0, 1)
    b = _export(folder / "trial_b.csv", emulate_mvc(weak, session=session), 2.5, -5.0,
                0.0, 2)
    return a, b


def _banner(text):
    return re.search(r'<div class="banner">(.*?)</div>', text, re.S)


def test_unreliable_prescription_is_flagged_in_text_json_report_and_strict(
        capsys, tmp_path, two_people):
    a, b = map(str, two_people)
    report = tmp_path / "r.html"
    argv = ["prescribe", "--mvc", a, b, *BODY, "--percent-1rm", "70"]
    code, out, err = run(capsys, *argv, "--json", "-o", str(report))
    assert code == 0, err                      # without --strict: exit 0
    data = json.loads(out)
    assert any("trials disagree" in w for w in data["warnings"])
    assert data["reliable"] is False
    assert data["unreliable_reasons"][0].startswith(f"{len(data['warnings'])} warning(s)")
    text = report.read_text()
    banner = _banner(text)
    # The banner stands at the top, before the first section.
    assert banner and "UNRELIABLE" in banner.group(1)
    assert text.index('<div class="banner">') < text.index("<h2>")
    assert 'class="chosen unreliable"' in text
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    lines = out.splitlines()
    assert sum(l.startswith("UNRELIABLE: ") for l in lines) == 1
    line = next(l for l in lines if l.startswith("UNRELIABLE"))
    # Each warning named (its text up to the first colon), not only counted.
    assert f"{len(data['warnings'])} warning(s): '" in line and "trials disagree" in line
    # --strict: exit 3, and still every output written (the report to review).
    report.unlink()
    code, out, err = run(capsys, *argv, "--strict", "-o", str(report))
    assert code == 3 and err == ""
    assert report.exists() and _banner(report.read_text())


def test_reliable_prescription_has_no_banner(capsys, tmp_path, mvc_csv):
    report = tmp_path / "r.html"
    code, out, err = run(capsys, "prescribe", "--mvc", str(mvc_csv), *BODY, "--percent-1rm",
                         "70", "--json", "--strict", "-o", str(report))
    assert code == 0, err
    data = json.loads(out)
    assert data["warnings"] == [] and data["reliable"] is True
    assert data["unreliable_reasons"] == []
    text = report.read_text()
    assert _banner(text) is None and "UNRELIABLE" not in text
    assert 'class="chosen"' in text
    code, out, err = run(capsys, "prescribe", "--mvc", str(mvc_csv), *BODY, "--percent-1rm",
                         "70")
    assert code == 0 and "UNRELIABLE" not in out


def test_extrapolated_rows_are_marked_with_one_note(capsys, tmp_path):
    """4 s per repetition and the 20 s MVC assumed: sets of 13 and 14
    repetitions (52 s, 56 s) exceed 2.5 x 20 s = 50 s, 12 (48 s) does not."""
    report = tmp_path / "r.html"
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "10-14",
                         "--method", "closed-form", "-o", str(report))
    assert code == 0, err
    lines = out.splitlines()
    head = next(i for i, l in enumerate(lines) if l.lstrip().startswith("N "))
    firsts = [lines[head + k].split()[0] for k in range(1, 6)]
    assert firsts == ["10", "11", "12", "13*", "14*"]
    notes = [l for l in lines if l.startswith("note: * N = 13-14")]
    assert len(notes) == 1
    assert "fit_min = 0.580" in notes[0] and "flattens" in notes[0]
    # The MVC it would need: 14 x 4 s / 2.5 = 22.4 s.
    assert "record an MVC of at least 22 s" in notes[0]
    assert not any("extrapolates the fatigue model" in l for l in lines)
    # The extrapolated N were asked for: unreliable, and --strict says so.
    assert any(l.startswith("UNRELIABLE: N = 13-14 extrapolate") for l in lines)
    text = report.read_text()
    for n in (10, 11, 12):
        assert f"<td>{n}</td>" in text
    for n in (13, 14):
        assert f'<tr class="far"><td>{n}*</td>' in text
    assert text.count("* N = 13-14") == 1
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "10-14",
                         "--method", "closed-form", "--strict")
    assert code == 3
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "10-12",
                         "--method", "closed-form", "--strict", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["reliable"] is True and not any(r["extrapolated"] for r in data["rows"])


def test_report_header_patient_date_files_and_every_trial(capsys, tmp_path, two_people):
    a, b = two_people
    report = tmp_path / "r.html"
    code, out, err = run(capsys, "prescribe", "--mvc", str(a), str(b), *BODY, "--reps", "10",
                         "--method", "closed-form", "--patient-id", "P-0042 <b>",
                         "--date", "2026-03-01", "-o", str(report), "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["patient_id"] == "P-0042 <b>" and data["date"] == "2026-03-01"
    assert data["recordings"] == [str(a), str(b)] and data["trials"] == 2
    text = report.read_text()
    ident = re.search(r'<p class="ident">(.*?)</p>', text, re.S).group(1)
    assert "Patient: <b>P-0042 &lt;b&gt;</b>" in ident      # escaped
    assert "date: <b>2026-03-01</b>" in ident
    assert "2 recordings (trials)" in ident and str(a) in ident and str(b) in ident
    assert "<title>Individual training load (N-repetition maximum) - P-0042 &lt;b&gt; - " \
           "2026-03-01</title>" in text
    # Each trial's detection: onset after 1.5 s and 2.5 s of baseline (on
    # clocks starting at 50 s and 0 s), baselines +10 and -5 N.m.
    trial_rows = re.findall(r"<tr><td>(\d)</td><td class=\"name\"><code>[^<]*</code></td>"
                            r"<td>([\d.]+)</td><td>[^<]*</td><td>[\d.]+</td>"
                            r"<td>(-?[\d.]+)</td>", text)
    assert [r[0] for r in trial_rows] == ["1", "2"]
    assert float(trial_rows[0][1]) == pytest.approx(51.5, abs=0.1)
    assert float(trial_rows[1][1]) == pytest.approx(2.5, abs=0.1)
    assert float(trial_rows[0][2]) == pytest.approx(10.0, abs=0.5)
    assert float(trial_rows[1][2]) == pytest.approx(-5.0, abs=0.5)
    assert 'alt="the 2 MVC trials and the joint fit"' in text
    assert "Joint fit of 2 trials" in text
    # Default date: today's; one recording says so.
    code, out, err = run(capsys, "prescribe", "--mvc", str(a), *BODY, "--reps", "10",
                         "--method", "closed-form", "-o", str(report))
    assert code == 0, err
    import datetime
    ident = re.search(r'<p class="ident">(.*?)</p>', report.read_text(), re.S).group(1)
    assert f"date: <b>{datetime.date.today().isoformat()}</b>" in ident
    assert f"recording: <code>{a}</code>" in ident and "Patient: &ndash;" in ident


@pytest.mark.parametrize("argv, message", [
    (["--date", "2026-02-30"], "argument --date: '2026-02-30' is not a date; allowed: an ISO "
                               "date YYYY-MM-DD"),
    (["--date", "1.3.2026"], "argument --date: '1.3.2026' is not a date"),
    (["--patient-id", "  "], "argument --patient-id: '  ' is not a patient ID; allowed: 1 to "
                             "64 printable characters"),
    (["--patient-id", "x" * 65], "is not a patient ID"),
    (["--patient-id", "a\tb"], "is not a patient ID"),
])
def test_bad_patient_id_or_date_is_one_line_exit_2(capsys, argv, message):
    code, out, err = run(capsys, "prescribe", *THETA, *BODY, "--reps", "10", *argv)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert message in err


def test_recommendation_sentence_and_population_explained(capsys, tmp_path, mvc_csv):
    report = tmp_path / "r.html"
    code, out, err = run(capsys, "prescribe", "--mvc", str(mvc_csv), *BODY,
                         "--percent-1rm", "70", "--json", "-o", str(report))
    assert code == 0, err
    data = json.loads(out)
    n = data["chosen_reps"]
    row = next(r for r in data["rows"] if r["reps"] == n)
    # 25 % (the paper's mean error) below the lower bound, rounded down to 0.5 kg.
    start = math.floor(2 * 0.75 * row["conservative_kg"]) / 2
    rec = data["recommendation"]
    assert rec["start_kg"] == pytest.approx(start) and rec["reps"] == [n]
    sentence = (f"Start the {n}-repetition sets at about {start:.1f} kg, 25 % below the lower "
                f"95 % bound ({row['conservative_kg']:.1f} kg)")
    assert rec["text"].startswith(sentence)
    assert "25 % on average (median 17 %)" in rec["text"]
    text = report.read_text()
    advice = re.search(r'<p class="advice">(.*?)</p>', text, re.S).group(1)
    assert advice.startswith(sentence)
    # The advice and the population columns' meaning come before the table.
    assert text.index('<p class="advice">') < text.index("<th>Epley</th>")
    pop = text.index("population averages")
    assert pop < text.index("<th>Epley</th>") and "not alternative prescriptions" in text
    # The model's error is said once beside the table, not again after it.
    assert "adjust by observation" not in text
    code, out, err = run(capsys, "prescribe", "--mvc", str(mvc_csv), *BODY,
                         "--percent-1rm", "70")
    assert f"recommendation: {sentence}" in out
    assert "note: Epley, Brzycki and Mayhew et al. are population averages" in out
    # A range: the longest set's bound, the lowest.
    code, out, err = run(capsys, "prescribe", "--mvc", str(mvc_csv), *BODY, "--reps", "8-10",
                         "--json")
    data = json.loads(out)
    low = min(data["rows"], key=lambda r: r["conservative_kg"])
    assert data["recommendation"]["text"].startswith(
        f"Start the sets of 8-10 repetitions at about "
        f"{math.floor(2 * 0.75 * low['conservative_kg']) / 2:.1f} kg, 25 % below the "
        f"{low['reps']}-RM's lower 95 % bound")


def test_relation_plot_ticks_target_label_shading_and_anchor(session):
    """Whole-N ticks, the target N labelled, the N beyond 2.5 x the MVC
    shaded, and the caption's values at N = 1 are the formulas' own
    (Epley 1/(1 + 1/30), Mayhew 52.2 + 41.9 exp(-0.055), Brzycki 1)."""
    import matplotlib.pyplot as plt
    from nrm.frontends.report import relation_figure
    rx = prescribe(PERSON2, percent_1rm=70, method="closed-form", session=session)
    wide = prescribe(PERSON2, reps=list(range(13, 19)), method="closed-form",
                     session=session)
    fig = relation_figure(rx)
    try:
        ax = fig.axes[0]
        left, right = ax.get_xlim()
        ticks = [t for t in ax.get_xticks() if left <= t <= right]
        assert ticks and all(float(t).is_integer() for t in ticks)
        target = [l for l in ax.lines if l.get_gid() == "target"]
        assert len(target) == 1 and target[0].get_xdata()[0] == rx.chosen_reps
        assert any(t.get_text().startswith(f"N = {rx.chosen_reps}\n(70 % of 1-RM)")
                   for t in ax.texts)
        title = ax.get_title()
        assert f"1-RM {rx.one_rm_kg:.1f} kg" in title
        epley, mayhew = 100 / (1 + 1 / 30), 52.2 + 41.9 * math.exp(-0.055)
        assert f"Epley {epley:.1f} %, Brzycki 100.0 %, Mayhew {mayhew:.1f} %" in title
        for gid, pct in (("epley", epley), ("mayhew", mayhew), ("brzycki", 100.0)):
            line = next(l for l in ax.lines if l.get_gid() == gid)
            assert line.get_xdata()[0] == 1.0
            assert line.get_ydata()[0] == pytest.approx(rx.one_rm_kg * pct / 100)
        # The curve ends at N = 12 < 12.5: nothing extrapolated to shade.
        assert not [p for p in ax.patches if p.get_gid() == "extrapolated"]
    finally:
        plt.close(fig)
    fig = relation_figure(wide)
    try:
        ax = fig.axes[0]
        span = [p for p in ax.patches if p.get_gid() == "extrapolated"]
        assert len(span) == 1
        x0 = span[0].get_x() if hasattr(span[0], "get_x") else span[0].get_xy()[0][0]
        assert x0 == pytest.approx(2.5 * 20.0 / 4.0)
        ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
        assert all(float(t).is_integer() for t in ticks)
    finally:
        plt.close(fig)


def test_trials_figure_draws_every_trial(two_people):
    """With several trials the report's figure shows each trial's contraction
    (not only trial 1's), the onset-aligned average and the joint fit."""
    import matplotlib.pyplot as plt
    from nrm.experiments.trials import fit_trials
    from nrm.frontends.report import trials_figure
    result = fit_trials(list(two_people))
    fig = trials_figure(result.trials, result.joint, result.average_recording)
    try:
        lines = {l.get_gid(): l for l in fig.axes[0].lines}
        assert set(lines) == {"trial1", "trial2", "average", "fit"}
        for i, t in enumerate(result.trials, 1):
            # Each trial from its own onset (t = 0), baseline removed: the
            # raw export had +10 and -5 N.m and a 1.5 s / 2.5 s delay.
            x, y = lines[f"trial{i}"].get_xdata(), lines[f"trial{i}"].get_ydata()
            assert 0.0 <= x[0] < 0.05 and x[-1] == pytest.approx(20.0, abs=0.1)
            # The end of each person's decline, eq. (13) by hand at t ~ 19.75 s.
            m_max, fit_min, t_fat = [(119.82, 0.58, 6.99), (100.0, 0.5, 9.0)][i - 1]
            end = m_max * (fit_min + (1 - fit_min) * math.exp(-x[-50:].mean() / t_fat))
            assert y[-50:].mean() == pytest.approx(end, rel=0.02)
    finally:
        plt.close(fig)


def test_weight_step_rounds_to_the_machines_plates():
    """--weight-step 2.5: the starting load is the largest multiple of 2.5 kg
    at or below 75 % of the basis (never rounded up), each prescribed N's
    load rounded down too (never above the predicted N-RM); without it the
    start is rounded down to 0.5 kg. The text names the unrounded 75 % load;
    a step above it says no load fits; 0.1 kg steps print without float
    noise."""
    subject = PERSON2.with_theta(119.82, 0.11, 0.58, 6.99)
    plain = prescribe(subject, reps=[8, 10], method="closed-form")
    rx = prescribe(subject, reps=[8, 10], method="closed-form", weight_step=2.5)
    basis = rx.recommendation()["basis_kg"]
    start = rx.recommendation()["start_kg"]
    assert start == 2.5 * math.floor(0.75 * basis / 2.5) and start <= 0.75 * basis
    assert plain.recommendation()["start_kg"] == 0.5 * math.floor(0.75 * basis / 0.5)
    plates = rx.plate_loads()
    for r in rx.rows:
        assert plates[r.reps] == 2.5 * math.floor(r.closed_form_kg / 2.5)
        assert 0 <= r.closed_form_kg - plates[r.reps] < 2.5
    assert plain.plate_loads() is None
    big = prescribe(subject, reps=[10], method="closed-form", weight_step=20).recommendation()
    target = 0.75 * big["basis_kg"]
    assert big["start_kg"] == 20 * math.floor(target / 20)
    assert f"is {target:.1f} kg, rounded down to the machine's 20 kg steps" in big["text"]
    huge = prescribe(subject, reps=[10], method="closed-form", weight_step=50).recommendation()
    assert huge["start_kg"] == 0 and "No load on the machine's 50 kg steps fits" in huge["text"]
    fine = prescribe(subject, reps=[10], method="closed-form", weight_step=0.1)
    assert all(len(repr(v).split(".")[-1]) <= 2 for v in fine.plate_loads().values())
    assert len(repr(fine.recommendation()["start_kg"]).split(".")[-1]) <= 2
    with pytest.raises(ValueError, match="weight_step = 0 kg is out of range"):
        prescribe(subject, reps=[10], method="closed-form", weight_step=0)
