"""``nrm mvc fit`` and ``--mvc`` with real-looking recordings: the issue's
reproductions, detection in the output, warnings, trials, conflicts."""

import json
import subprocess
import sys

import numpy as np
import pytest

from nrm.experiments.mvc import MvcRecording, emulate_mvc
from nrm.frontends.cli import main
from nrm.subject import PERSON2

BODY = ["--shoulder-height", "0.68", "--body-mass", "60"]
RATE = 100.0


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def mvc(session):
    """Person 2, noise SD 2 N.m, as nrm writes it (t from 0.01 s to 20 s)."""
    return emulate_mvc(PERSON2, noise=2.0, seed=3, session=session)


def with_baseline(rec, start=-2.0, pre=2.0, post=2.0, offset=30.0, noise=2.0, seed=5):
    """A device's recording of ``rec``: ``pre`` s of baseline before the
    contraction (onset on a sample), ``post`` s after (the moment decays with
    0.11 s), the clock from ``start`` s, an ``offset`` [N.m], noise SD
    [N.m] on the baselines (``rec`` has its own)."""
    n_pre, n_post = int(pre * RATE), int(post * RATE)
    t = start + np.arange(n_pre + rec.time.size + n_post + 1) / RATE
    y = np.zeros(t.size)
    y[n_pre + 1:n_pre + 1 + rec.time.size] = rec.moment
    tail = np.arange(1, n_post + 1) / RATE
    y[n_pre + 1 + rec.time.size:] = rec.moment[-1] * np.exp(-tail / 0.11)
    outside = np.ones(t.size, dtype=bool)           # rec carries its own noise
    outside[n_pre + 1:n_pre + 1 + rec.time.size] = False
    y += offset + np.random.default_rng(seed).normal(0.0, noise, t.size) * outside
    return t, y, start + pre


def write(path, header, t, m, delimiter=",", decimal=".", bom=False):
    def cell(x):
        s = f"{x:.6f}"
        return s.replace(".", ",") if decimal == "," else s
    text = delimiter.join(header) + "\n" + "".join(
        f"{cell(a)}{delimiter}{cell(b)}\n" for a, b in zip(t, m))
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return path


def predict_json(capsys, path, *extra):
    code, out, err = run(capsys, "predict", "--mvc", path, *BODY, "--reps", "10",
                         "--method", "closed-form", "--json", *extra)
    assert code == 0, err
    return json.loads(out), err


@pytest.fixture(scope="module")
def own_10rm(mvc, tmp_path_factory):
    from nrm.experiments.mvc import fit_mvc
    from nrm.formulas.analytic import closed_form_nrm
    subject = PERSON2.with_theta(*fit_mvc(mvc).theta)
    return closed_form_nrm(subject, 10).load_kg


def test_time_stamps_from_100_s(capsys, tmp_path, mvc, own_10rm):
    """Issue: 225 kg instead of about 39 kg with session time from 100 s."""
    path = tmp_path / "late.csv"
    MvcRecording(mvc.time + 100.0, mvc.moment).to_csv(path)
    data, _ = predict_json(capsys, path)
    assert data["closed_form_kg"] == pytest.approx(own_10rm, rel=1e-6)
    assert 37 < data["closed_form_kg"] < 41
    assert data["mvc"]["detection"]["onset_s"] == pytest.approx(100.0)
    assert data["reliable"] is True and data["warnings"] == []


def test_baseline_offset_is_removed(capsys, tmp_path, mvc):
    """Issue: a +30 N.m sensor baseline inflated M_max by 25 % without a warning."""
    t, m, _ = with_baseline(mvc, start=0.0, offset=30.0)
    path = write(tmp_path / "offset.csv", ["time_s", "moment_Nm"], t, m)
    code, out, err = run(capsys, "mvc", "fit", path, "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["M_max"] == pytest.approx(119.82, rel=0.015)
    assert data["detection"]["baseline_Nm"] == pytest.approx(30.0, abs=0.5)


def test_negative_pre_trigger_times(capsys, tmp_path, mvc):
    """Issue: seven scipy RuntimeWarnings, then 'array must not contain infs or NaNs'."""
    t, m, onset = with_baseline(mvc, start=-2.0)
    path = write(tmp_path / "pretrigger.csv", ["Time [s]", "Moment (Nm)"], t, m)
    code = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m",
                           "nrm.frontends.cli", "mvc", "fit", str(path), "--json"],
                          capture_output=True, text=True, timeout=300)
    assert code.returncode == 0, code.stderr
    assert code.stderr == ""
    data = json.loads(code.stdout)
    assert data["detection"]["onset_s"] == pytest.approx(onset, abs=0.01)
    assert data["M_max"] == pytest.approx(119.82, rel=0.015)


def test_byte_order_mark_semicolon_and_decimal_comma(capsys, tmp_path, mvc, own_10rm):
    """Issue: a spreadsheet's UTF-8 BOM failed with 'first line must be the header'."""
    path = tmp_path / "bom.csv"
    mvc.to_csv(path)
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    data, _ = predict_json(capsys, path)
    assert data["closed_form_kg"] == pytest.approx(own_10rm, rel=1e-6)
    assert data["mvc"]["recording"]["bom"] is True
    assert data["mvc"]["recording"]["time_column"] == "time_s"
    excel = write(tmp_path / "excel.csv", ["Zeit [ms]", "Drehmoment [Nm]"], mvc.time * 1e3,
                  mvc.moment, delimiter=";", decimal=",", bom=True)
    data, _ = predict_json(capsys, excel)
    assert data["closed_form_kg"] == pytest.approx(own_10rm, rel=1e-4)
    assert data["mvc"]["recording"]["delimiter"] == "semicolon"
    assert data["mvc"]["recording"]["decimal"] == ","


@pytest.mark.parametrize("option, value", [("--m-max", "100"), ("--fit-min", "0.5"),
                                           ("--t-fat", "7"), ("--t-s", "0.11")])
def test_mvc_with_theta_options_is_an_error(capsys, tmp_path, mvc, option, value):
    """Issue: --mvc silently ignored --m-max/--fit-min given beside it."""
    path = tmp_path / "mvc.csv"
    mvc.to_csv(path)
    code, out, err = run(capsys, "predict", "--mvc", path, option, value, *BODY, "--reps", "10")
    assert code == 2 and out == ""
    assert err.strip().count("\n") == 0
    assert f"--mvc conflicts with {option}" in err


def test_theta_without_mvc_still_takes_the_t_s_default(capsys):
    code, out, err = run(capsys, "predict", "--m-max", "119.82", "--t-fat", "6.99",
                         "--fit-min", "0.58", *BODY, "--reps", "10", "--method",
                         "closed-form", "--json")
    assert code == 0, err
    assert json.loads(out)["subject"]["T_s"] == 0.11


def test_columns_and_units_on_the_command_line(capsys, tmp_path, mvc, own_10rm):
    path = write(tmp_path / "raw.csv", ["a", "b"], mvc.time * 1e3, mvc.moment / 1e3)
    code, _, err = run(capsys, "mvc", "fit", path)
    assert code == 2 and "--time-column" in err
    data, _ = predict_json(capsys, path, "--time-column", "a", "--moment-column", "b",
                           "--time-unit", "ms", "--moment-unit", "kNm")
    assert data["closed_form_kg"] == pytest.approx(own_10rm, rel=1e-4)
    assert data["mvc"]["recording"]["detected_by"]["time_unit"] == "given"


def test_text_output_reports_the_detection_and_plot(capsys, tmp_path, mvc):
    t, m, onset = with_baseline(mvc, start=10.0)
    path = write(tmp_path / "dev.csv", ["time_s", "torque_Nm"], t, m, delimiter="\t")
    png = tmp_path / "fit.png"
    code, out, err = run(capsys, "mvc", "fit", path, "--plot", png)
    assert code == 0, err
    import re
    assert "tab-separated" in out
    assert abs(float(re.search(r"onset (\S+) s", out).group(1)) - onset) < 0.01
    assert abs(float(re.search(r"release (\S+) s", out).group(1)) - 32.0) < 0.03
    found = re.search(r"baseline (\S+) N.m \(removed\), noise SD (\S+) N.m", out)
    assert abs(float(found.group(1)) - 30.0) < 0.5 and abs(float(found.group(2)) - 2.0) < 0.3
    assert png.stat().st_size > 20000


def test_unreliable_prediction(capsys, tmp_path, session):
    """A recording in kN.m read as N.m: implausible M_max, the prediction is
    marked unreliable in JSON and text."""
    rec = emulate_mvc(PERSON2, noise=2.0, seed=3, session=session)
    path = tmp_path / "knm.csv"
    MvcRecording(rec.time, rec.moment / 1000.0).to_csv(path)
    data, _ = predict_json(capsys, path)
    assert data["reliable"] is False
    assert any("implausible" in w for w in data["warnings"])
    code, out, err = run(capsys, "predict", "--mvc", path, *BODY, "--reps", "10",
                         "--method", "closed-form")
    assert code == 0, err
    assert "UNRELIABLE" in out


def test_extrapolation_uses_the_contraction_duration(capsys, tmp_path, session):
    """A 30 s recording whose contraction lasts 12 s: 10 repetitions (40 s)
    are more than 2.5 times the contraction, though not the recording."""
    rec = emulate_mvc(PERSON2, duration=12.0, noise=1.0, seed=1, session=session)
    t, m, _ = with_baseline(rec, start=0.0, pre=8.0, post=10.0, noise=1.0)
    path = write(tmp_path / "short.csv", ["time_s", "moment_Nm"], t, m)
    data, _ = predict_json(capsys, path)
    assert any("2.5 times the 12 s MVC" in w for w in data["warnings"]), data["warnings"]
    assert data["reliable"] is False


def test_three_trials_on_the_command_line(capsys, tmp_path, session):
    paths = []
    for k in range(3):
        rec = emulate_mvc(PERSON2, noise=2.0, seed=30 + k, session=session)
        t, m, _ = with_baseline(rec, start=60.0 * k, pre=1.0 + k, offset=5.0 * k, seed=40 + k)
        paths.append(write(tmp_path / f"T{k + 1}.csv", ["time_s", "moment_Nm"], t, m))
    code, out, err = run(capsys, "mvc", "fit", *paths, "--json")
    assert code == 0, err
    data = json.loads(out)
    assert len(data["trials"]) == 3 and data["disagree"] == []
    assert data["M_max"] == data["joint"]["M_max"] == pytest.approx(119.82, rel=0.015)
    assert set(data["spread"]["M_max"]) == {"mean", "sd", "chi2"}
    code, out, err = run(capsys, "mvc", "fit", *paths)
    assert "joint fit of 3 trials" in out and "onset-aligned average" in out
    data, _ = predict_json(capsys, paths[0])
    one = data["closed_form_kg"]
    code, out, err = run(capsys, "predict", "--mvc", *paths, *BODY, "--reps", "10",
                         "--method", "closed-form", "--json")
    assert code == 0, err
    assert json.loads(out)["closed_form_kg"] == pytest.approx(one, rel=0.03)


def test_no_contraction_is_a_cli_error(capsys, tmp_path):
    t = np.arange(1000) / RATE
    path = write(tmp_path / "flat.csv", ["time_s", "moment_Nm"], t,
                 3.0 + np.random.default_rng(0).normal(0, 1, t.size))
    code, out, err = run(capsys, "mvc", "fit", path)
    assert code == 2 and "no contraction found" in err and err.count("\n") == 1


def test_ssp_export_reads_device_recordings(capsys, tmp_path, mvc):
    t, m, _ = with_baseline(mvc, start=100.0)
    path = write(tmp_path / "dev.csv", ["time_s", "moment_Nm"], t, m)
    code, out, err = run(capsys, "ssp", "export", "--mvc", path, *BODY, "--stack-mass", "30",
                         "-o", tmp_path / "p.ssv", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["fit"]["M_max"] == pytest.approx(119.82, rel=0.015)
    assert data["mvc"]["detection"]["baseline_Nm"] == pytest.approx(30.0, abs=0.5)


# --- messy recordings ----------------------------------------------------------------

def test_time_in_ms_under_a_seconds_header(capsys, tmp_path, mvc):
    """A device writes ms under 'Zeit [s]': a 10 s sample interval, not a
    12070 s contraction fitted at the bounds."""
    t, m, _ = with_baseline(mvc, start=0.0)
    path = write(tmp_path / "ms.csv", ["Zeit [s]", "Drehmoment [Nm]"], 1000 * t, m,
                 delimiter=";", decimal=",")
    code, out, err = run(capsys, "mvc", "fit", path)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert "sample interval 10.00 s" in err and "is the time column in ms? give --time-unit ms" in err
    assert str(path) in err
    code, out, err = run(capsys, "mvc", "fit", path, "--time-unit", "ms", "--json")
    assert code == 0, err
    assert json.loads(out)["M_max"] == pytest.approx(119.82, rel=0.015)


def test_a_short_recording_warns_in_mvc_fit(capsys, tmp_path, session):
    """5 s of person 2 (T_fat 6.99 s): fit_min and T_fat are poorly identified."""
    short = tmp_path / "short.csv"
    emulate_mvc(PERSON2, duration=5.0, noise=1.0, seed=2, session=session).to_csv(short)
    code, out, err = run(capsys, "mvc", "fit", short)
    assert code == 0, err
    assert "warning: the contraction lasts 5.00 s, shorter than 2 T_fat" in out, out
    assert "poorly identified" in out
    full = tmp_path / "full.csv"
    emulate_mvc(PERSON2, duration=20.0, noise=1.0, seed=2, session=session).to_csv(full)
    code, out, err = run(capsys, "mvc", "fit", full)
    assert code == 0 and "poorly identified" not in out, out


def _lines(path, header, t, m):
    return [header] + [f"{float(a)!r},{float(b)!r}" for a, b in zip(t, m)]


def test_bad_cells_and_a_summary_line_are_dropped_with_a_note(capsys, tmp_path, mvc):
    lines = _lines(None, "time_s,moment_Nm", mvc.time, mvc.moment)
    lines[501] = f"{float(mvc.time[500])!r},"        # a blank cell (line 502)
    lines[1201] = f"{float(mvc.time[1200])!r},NaN"   # line 1202
    lines.append("Mittelwert,80.3")                  # line 2002
    path = tmp_path / "cells.csv"
    path.write_text("\n".join(lines) + "\n")
    code, out, err = run(capsys, "mvc", "fit", path, "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["recording"]["dropped_lines"] == [502, 1202, 2002]
    # Dropped rows are noted; they do not make the fit unreliable.
    assert any("dropped 2 of 2000 rows" in w and "502, 1202" in w for w in data["notes"])
    assert any("line(s) 2002" in w and "summary" in w for w in data["notes"])
    assert data["reliable"] and not any("dropped" in w for w in data["warnings"])
    clean = tmp_path / "clean.csv"
    keep = np.ones(mvc.time.size, dtype=bool)
    keep[[500, 1200]] = False
    MvcRecording(mvc.time[keep], mvc.moment[keep]).to_csv(clean)
    code, out, err = run(capsys, "mvc", "fit", clean, "--json")
    assert json.loads(out)["M_max"] == pytest.approx(data["M_max"], rel=1e-9)


def test_many_bad_cells_are_an_error_naming_the_file_and_line(capsys, tmp_path, mvc):
    lines = _lines(None, "time_s,moment_Nm", mvc.time, mvc.moment)
    for i in range(300, 330):                        # 30 of 2000 rows: 1.5 %
        lines[i] = f"{float(mvc.time[i - 1])!r},inf"
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    code, out, err = run(capsys, "mvc", "fit", path)
    assert code == 2 and err.count("\n") == 1, err
    assert f"{path}: line 301: " in err and "non-finite" in err and "30 of 2000 rows" in err


def _noise_only(path, seed):
    t = np.arange(2000) / RATE
    return write(path, ["time_s", "moment_Nm"], t,
                 5.0 + np.random.default_rng(seed).normal(0, 1, t.size))


def test_a_failed_trial_does_not_mention_a_reversed_sign(capsys, tmp_path, mvc):
    for seed in range(5):
        code, out, err = run(capsys, "mvc", "fit", _noise_only(tmp_path / f"n{seed}.csv", seed))
        assert code == 2 and "no contraction found" in err, err
        assert "sign" not in err, err
    t, m, _ = with_baseline(mvc, offset=0.0)
    code, out, err = run(capsys, "mvc", "fit", write(tmp_path / "neg.csv",
                                                     ["time_s", "moment_Nm"], t, -m))
    assert code == 2 and "is the moment's sign reversed?" in err, err


def test_a_trial_without_contraction_is_left_out(capsys, tmp_path, session):
    paths = []
    for k in range(2):
        rec = emulate_mvc(PERSON2, noise=2.0, seed=50 + k, session=session)
        t, m, _ = with_baseline(rec, seed=60 + k)
        paths.append(write(tmp_path / f"T{k + 1}.csv", ["time_s", "moment_Nm"], t, m))
    failed = _noise_only(tmp_path / "failed.csv", 7)
    code, out, err = run(capsys, "mvc", "fit", paths[0], failed, paths[1], "--json")
    assert code == 0, err
    data = json.loads(out)
    assert len(data["trials"]) == 2
    assert any(w.startswith("trial 2 left out:") and "no contraction" in w
               for w in data["warnings"]), data["warnings"]
    assert data["M_max"] == pytest.approx(119.82, rel=0.015)
    # One trial left: its own fit, with the warning.
    code, out, err = run(capsys, "mvc", "fit", failed, paths[1], "--json")
    assert code == 0, err
    data = json.loads(out)
    assert "trials" not in data and data["warnings"][0].startswith("trial 1 left out")
    code, out, err = run(capsys, "mvc", "fit", failed, _noise_only(tmp_path / "f2.csv", 8))
    assert code == 2 and "no contraction found in any of the 2 trials" in err, err


@pytest.mark.parametrize("gap", [120.0, 3.0])
def test_several_contractions_in_one_file_are_an_error(capsys, tmp_path, session, gap):
    rec = emulate_mvc(PERSON2, noise=1.0, seed=4, session=session)
    t, m, onset = with_baseline(rec, start=0.0, pre=2.0, post=gap)
    one = m[t >= 0]
    period = t[-1] - t[0] + 1 / RATE
    tt = np.concatenate([t + k * period for k in range(3)])
    mm = np.tile(one, 3)
    path = write(tmp_path / "three.csv", ["time_s", "moment_Nm"], tt, mm)
    code, out, err = run(capsys, "mvc", "fit", path)
    assert code == 2 and err.count("\n") == 1, err
    starts = [onset + k * period for k in range(3)]
    assert "3 contractions found, at " + ", ".join(f"{s:.1f}" for s in starts) + " s" in err, err
    assert "split the file or give them as separate trials" in err


def test_the_model_is_named_with_its_bias(capsys, tmp_path, session):
    """On the FMU's own noise-free file eq13 misses M_max by its product-form
    bias (the interval excludes the truth); exact-lag recovers it."""
    path = tmp_path / "own.csv"
    emulate_mvc(PERSON2, session=session).to_csv(path)
    code, out, err = run(capsys, "mvc", "fit", path)
    assert code == 0, err
    text = out
    code, out, err = run(capsys, "mvc", "fit", path, "--json")
    data = json.loads(out)
    # The product form's bias, written out here from the fitted values.
    ratio = data["T_s"] / data["T_fat"]
    bias = (1 - data["fit_min"]) * ratio / (1 - ratio)
    assert "model eq13" in text and f"{100 * bias:.2g} %" in text and "exact-lag" in text
    lo, hi = data["ci95"]["M_max"]
    assert not lo <= 119.82 <= hi
    assert data["M_max"] / 119.82 - 1 == pytest.approx(bias, rel=0.1)
    code, out, err = run(capsys, "mvc", "fit", path, "--model", "exact-lag", "--json")
    data = json.loads(out)
    assert data["M_max"] == pytest.approx(119.82, rel=1e-5) and data["model_bias"] == 0.0
    code, out, err = run(capsys, "mvc", "fit", path, "--model", "exact-lag")
    assert "model exact-lag" in out
    with pytest.raises(SystemExit):
        main(["mvc", "fit", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "the paper's product form" in text and "(1 - fit_min) T_s/T_fat" in text
    assert "what the FMU's isometric mode emulates" in text


def test_unreliable_says_what_the_warnings_are_about(capsys, tmp_path, mvc):
    path = tmp_path / "good.csv"
    mvc.to_csv(path)
    code, out, err = run(capsys, "predict", "--mvc", path, "--shoulder-height", "0.68",
                         "--body-mass", "250", "--reps", "10", "--method", "closed-form")
    assert code == 0, err
    line = next(x for x in out.splitlines() if x.startswith("UNRELIABLE"))
    assert "body" in line and "MVC" not in line, line
    # The warning named (its text up to the first colon), not "1 warning(s)".
    assert "warning(s)" not in line and "1 warning above, on the body data: 'body_mass" in line
    knm = tmp_path / "knm.csv"
    MvcRecording(mvc.time, mvc.moment / 1000.0).to_csv(knm)
    code, out, err = run(capsys, "predict", "--mvc", knm, *BODY, "--reps", "10",
                         "--method", "closed-form")
    line = next(x for x in out.splitlines() if x.startswith("UNRELIABLE"))
    assert "MVC recording" in line and "body" not in line, line


def test_file_errors_are_one_clear_line(capsys, tmp_path, mvc):
    code, out, err = run(capsys, "mvc", "fit", tmp_path / "nothere.csv")
    assert code == 2 and err == f"nrm: error: cannot read {tmp_path / 'nothere.csv'}: no such file\n"
    # The figure's folder is checked before any fitting: a recording that
    # cannot be fitted still gets the plot's message.
    flat = _noise_only(tmp_path / "flat.csv", 1)
    code, out, err = run(capsys, "mvc", "fit", flat, "--plot", tmp_path / "nodir" / "fig.png")
    assert code == 2 and "does not exist" in err and "no contraction" not in err, err


@pytest.mark.parametrize("spelling, factor", [
    ("Nm", 1.0), ("N.m", 1.0), ("N·m", 1.0), ("nm", 1.0), ("kNm", 1e-3), ("kN.m", 1e-3),
    ("ftlb", 1 / 1.3558179483314004), ("ft.lbf", 1 / 1.3558179483314004),
    ("FT-LB", 1 / 1.3558179483314004), ("lbf.ft", 1 / 1.3558179483314004)])
def test_moment_unit_spellings(capsys, tmp_path, mvc, spelling, factor):
    path = write(tmp_path / "u.csv", ["time", "moment"], mvc.time, mvc.moment * factor)
    code, out, err = run(capsys, "mvc", "fit", path, "--time-unit", "s", "--moment-unit",
                         spelling, "--json")
    assert code == 0, err
    assert json.loads(out)["M_max"] == pytest.approx(119.82, rel=0.015)


def test_help_names_units_and_formats(capsys):
    with pytest.raises(SystemExit):
        main(["mvc", "fit", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for word in ("semicolon", "tab", "decimal commas", "ft.lbf", "lbf.ft", "kN.m", "N.m",
                 "any case"):
        assert word in text, word


def test_mvc_figure_shows_the_baseline_free_moment_and_warnings(tmp_path, session):
    """A 30 N.m sensor offset: the plotted moment peaks near M_max, not 30 N.m
    above it; the legend sits outside the axes (not over the release); a
    warning note appears when the fit has warnings, and not otherwise."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from nrm.experiments.recording import fit_recording, read_recording
    from nrm.frontends.plots import mvc_figure
    for duration, warned in ((20.0, False), (6.0, True)):
        rec = emulate_mvc(PERSON2, duration=duration, noise=1.0, seed=8, session=session)
        t, m, _ = with_baseline(rec, offset=30.0, noise=1.0)
        path = write(tmp_path / f"d{duration:g}.csv", ["time_s", "moment_Nm"], t, m)
        result = fit_recording(read_recording(path))
        assert bool(result.warnings) is warned, result.warnings
        fig = mvc_figure(result, None)
        try:
            ax = fig.axes[0]
            measured = ax.get_lines()[0].get_ydata()
            assert np.max(measured) < result.fit.M_max + 5.0       # 119.8 + noise, not 150
            assert abs(np.median(measured[:100])) < 1.0            # the baseline at 0
            fig.canvas.draw()
            legend = ax.get_legend().get_window_extent()
            assert legend.x0 >= ax.get_window_extent().x1
            notes = [x.get_text() for x in fig.texts]
            assert any("warning(s)" in x for x in notes) is warned, notes
            import re
            level = re.search(r"baseline (\S+) N.m removed", ax.title.get_text())
            assert float(level.group(1)) == pytest.approx(30.0, abs=0.5)
        finally:
            plt.close(fig)


def test_predict_json_holds_the_fit_once(capsys, tmp_path, mvc):
    path = tmp_path / "good.csv"
    mvc.to_csv(path)
    data, _ = predict_json(capsys, path)
    assert "fit" not in data
    assert data["mvc"]["M_max"] == pytest.approx(119.82, rel=0.015)
    assert set(data["mvc"]["ci95"]) == {"M_max", "T_s", "fit_min", "T_fat"}
    assert data["mvc"]["model"] == "eq13" and "detection" in data["mvc"]


def test_emulate_to_standard_output(capsys, tmp_path, monkeypatch):
    """-o - writes the CSV to standard output (the convention), no file '-'."""
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "mvc", "emulate", "--m-max", "120", "--t-fat", "7",
                         "--fit-min", "0.6", "--duration", "1", "--rate", "10", "-o", "-")
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0] == "time_s,moment_Nm" and len(lines) == 11
    assert float(lines[1].split(",")[0]) == pytest.approx(0.1)
    assert not (tmp_path / "-").exists()
