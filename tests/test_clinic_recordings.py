"""Recordings as clinics export them, from the generator in
tests/clinic_recordings.py (not nrm's emulator): artefacts, clipping,
filtered exports, summary lines, .xlsx, hostile files, and the rate of
false alarms and of detections over 40 recordings of each kind."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import butter, lfilter

from clinic_recordings import TRUTH, recording, write

from nrm.experiments.detection import NoContractionError, detect_contraction
from nrm.experiments.recording import fit_recording
from nrm.experiments.recording_files import RawRecording, read_recording

N = 40
BODY = ["--shoulder-height", "0.68", "--body-mass", "60", "--reps", "10"]


def _fit(**kw):
    t, m, onset, release = recording(**kw)
    return fit_recording(RawRecording(t, m)), onset, release


#: A 1 kHz recording kept to 11 s of contraction (still two T_fat of 5 s): the
#: rates stay those of 40 recordings each at a fraction of the time.
KHZ = dict(rate=1000, duration=11.0, pre=1.0, post=1.0, theta=dict(TRUTH, T_fat=5.0))


def _clip_variant(s):
    """A sensor clipping at 100 N.m whose plateau is not exactly the
    recording's maximum: a spike on it, one sample above it, +-1 step of
    jitter (a 0.1 N.m resolution), or a device filter after the clipping."""
    t, m, onset, release = recording(seed=s, rate=250, clip=100.0)
    on = m >= 100.0
    kind = s % 4
    if kind == 0:
        i = int(np.searchsorted(t, onset + 1.0 + 0.05 * s))
        m[i:i + 3] += [250.0, 400.0, 200.0]
    elif kind == 1:
        m[int(np.searchsorted(t, onset + 1.0 + 0.05 * s))] += 3.0
    elif kind == 2:
        jitter = np.random.default_rng(s).integers(-1, 1, m.size) * 0.1
        m = np.where(on, 100.0 + jitter, np.round(m, 1))
    else:
        b, a = butter(2, 20.0 / 125.0)
        m = lfilter(b, a, m - m[0]) + m[0]
    return t, m


#: The rate table's recordings where the contraction's length is not what
#: is judged: 11 s of contraction, two T_fat of 5 s (the fatigue levels
#: off, as over 25 s with T_fat = 8 s), 1 s of baseline each side, at the
#: kind's own rate: half the samples to fit.
BRIEF = dict(duration=11.0, pre=1.0, post=1.0, theta=dict(TRUTH, T_fat=5.0))


def _kinds():
    """name -> (seed -> (t [s], m [N.m]))."""
    def make(**kw):
        return lambda s: recording(seed=s, **kw)[:2]
    return {
        "clean": lambda s: recording(seed=s, **BRIEF, rate=(100, 200, 250, 500, 1000)[s % 5]
                                     if s % 8 == 0 else (100, 200, 250)[s % 3])[:2],
        "filtered": lambda s: recording(seed=s, **BRIEF, **[
            dict(moving_average=5 + s % 10, rate=250), dict(butterworth=(2, 10 + s % 11), rate=250),
            dict(butterworth=(4, 20), rate=500)][s % 3])[:2],
        "filtered 1 kHz": lambda s: recording(seed=100 + s, **KHZ, **(
            dict(butterworth=(4, 10)) if s % 2 else dict(moving_average=20 + s % 31)))[:2],
        "tremor": lambda s: recording(seed=s, **BRIEF, noise=0.3, rate=(100, 250)[s % 2],
                                      tremor=((3.0, 10.0), (4.0, 8.0))[s // 2 % 2])[:2],
        "slow wavering": make(wavering=3.0),
        # A spike anywhere from the rise to the end of the contraction.
        "spike": lambda s: recording(seed=s, **BRIEF,
                                     spikes=[(0.5 + 0.25 * s, [250, 400, 200])])[:2],
        "long dropout": lambda s: recording(
            seed=s, dropouts=[(1 + 0.45 * (s % 20), (6, 20, 100)[s // 2 % 3])],
            **(dict(rate=100) if s % 2 else KHZ))[:2],
        "clipping": lambda s: recording(seed=s, **BRIEF, clip=100.0 + s % 10)[:2],
        "clipping, not at the max": _clip_variant,
        # The full 25 s: a drift is judged over the contraction's length.
        "drift": lambda s: recording(seed=s, drift=0.3 + 0.01 * s, post=0.0)[:2],
        "short": lambda s: recording(seed=s, duration=5 + s % 5)[:2],
        "two contractions": make(duration=12, second=(18.0, 12.0)),
    }


#: Kinds whose recordings are fine: at most 1 in 40 unreliable or refused.
FINE = ("clean", "filtered", "filtered 1 kHz", "tremor", "slow wavering", "spike",
        "long dropout")
#: Artefact kinds: the artefact noted in each, the fit within 1 % of M_max.
ARTEFACT = ("spike", "long dropout")
#: Kinds that must be unreliable or refused in at least 39 of 40.
BAD = ("clipping", "clipping, not at the max", "drift", "short", "two contractions")


def test_false_alarms_and_detections_over_40_recordings_each():
    """Clean, low-pass-filtered (moving average 5-50 samples, Butterworth
    2nd-4th order 10-20 Hz, at 250 Hz-1 kHz), tremor (8-10 Hz, 3-4 N.m)
    and slowly wavering (0.3-2 Hz, 3 N.m) recordings, spikes and dropouts of
    6-100 samples at 100 Hz and 1 kHz: at most 1 in 40 marked unreliable;
    spikes and dropouts noted in every recording, the fit within 1 % of
    M_max. Clipping (also when the plateau is not the recording's
    maximum), drift (no baseline after), a short contraction: unreliable
    in at least 39 of 40; two contractions: refused (or unreliable) in at
    least 39."""
    table = {}
    for kind, make in _kinds().items():
        unreliable = noted = refused = 0
        worst = 0.0
        for s in range(N):
            t, m = make(s)
            try:
                r = fit_recording(RawRecording(t, m))
            except ValueError:
                refused += 1
                continue
            unreliable += bool(r.warnings)
            noted += any("artefact" in n for n in r.notes)
            worst = max(worst, abs(r.fit.M_max / TRUTH["M_max"] - 1))
        table[kind] = (unreliable, refused, noted, worst)
    print("\nkind                      unreliable  refused  artefact noted  worst |M_max error|")
    for kind, (u, r, n, w) in table.items():
        print(f"{kind:<26}{u:>5}/{N}{r:>7}/{N}{n:>9}/{N}         {100 * w:.2f} %")
    for kind in FINE:
        assert table[kind][0] + table[kind][1] <= 1, (kind, table[kind])
    for kind in ARTEFACT:
        assert table[kind][2] == N and table[kind][3] < 0.01, (kind, table[kind])
    for kind in BAD:
        assert table[kind][0] + table[kind][1] >= N - 1, (kind, table[kind])


@pytest.mark.parametrize("where", [-1.0, 0.3, 12.5, 24.0])
def test_a_spike_never_moves_the_onset_or_release_nor_splits(where):
    """+250/+400/+200 N.m over 3 samples in the baseline, the rise, mid-way
    or near the end of a 25 s contraction: onset and release within 2
    samples of the truth, one contraction, the spike left out of the fit and
    named in a note; the prediction stays reliable."""
    for rate in (100.0, 1000.0):
        r, onset, release = _fit(rate=rate, spikes=[(where, [250.0, 400.0, 200.0])])
        assert abs(r.detection.onset - onset) < 2.5 / rate + 0.01
        assert abs(r.detection.release - release) < 2.5 / rate + 0.05
        assert len(r.artefacts.spikes) == 1 and not r.warnings
        assert any("removed 1 artefact" in n for n in r.notes)
        assert r.fit.M_max == pytest.approx(TRUTH["M_max"], rel=0.01)
        assert np.count_nonzero(~r.used) == (3 if 0 < where < 25 else 0)


def test_a_dropout_is_an_artefact_not_a_release():
    r, onset, release = _fit(dropouts=[(8.0, 3)])
    assert abs(r.detection.release - release) < 0.06 and not r.warnings
    assert r.artefacts.spikes and not r.artefacts.clipped_low


def test_clipping_is_excluded_and_makes_the_prediction_unreliable():
    """A sensor saturating at 100 N.m (the true peak 120 N.m): the run at the
    maximum is found and left out of the fit, which then recovers M_max
    within 3 % (with the clipped samples it is far off), and the
    prediction is unreliable, saying why."""
    r, _, _ = _fit(clip=100.0, noise=0.5)
    assert r.artefacts.clipped_high and not r.used.all()
    assert any("clipped at the recording's maximum 100 N.m" in w for w in r.warnings)
    assert r.fit.M_max == pytest.approx(TRUTH["M_max"], rel=0.03)
    from nrm.experiments.mvc import fit_mvc
    kept = fit_mvc(r.detection.recording)
    assert abs(kept.M_max / TRUTH["M_max"] - 1) > 0.05


def test_clipped_baseline_is_only_a_note():
    t, m, _, _ = recording(offset=0.0, noise=0.5)
    m = np.maximum(m, 0.0)        # the sensor's zero clips the baseline's noise
    r = fit_recording(RawRecording(t, m))
    assert r.artefacts.clipped_low and not r.warnings
    assert any("outside the contraction" in n for n in r.notes)


def test_contraction_k_picks_one_of_two():
    t, m, _, _ = recording(duration=12, second=(18.0, 12.0))
    with pytest.raises(ValueError, match="2 contractions found.*--contraction K"):
        fit_recording(RawRecording(t, m))
    first = fit_recording(RawRecording(t, m), contraction=1)
    second = fit_recording(RawRecording(t, m), contraction=2)
    assert first.detection.onset == pytest.approx(2.0, abs=0.02)
    assert second.detection.onset == pytest.approx(18.0, abs=0.02)
    for r in (first, second):
        assert r.fit.M_max == pytest.approx(TRUTH["M_max"], rel=0.01)
    with pytest.raises(ValueError, match="contraction = 3 is out of range; allowed: 1-2"):
        fit_recording(RawRecording(t, m), contraction=3)
    with pytest.raises(ValueError, match="contraction = 0 is out of range"):
        fit_recording(RawRecording(t, m), contraction=0)


def test_onset_threshold_with_false_trigger_noise():
    """A baseline with single-sample excursions of 4 noise SDs (false
    triggers) before the contraction does not move the onset; a 2 s bump
    of 3 SDs alone is no contraction in any of 10 seeds (the threshold is
    5 SDs; at 3 SDs most would be taken for one)."""
    t, m, onset, _ = recording(rate=200.0, noise=1.0, seed=4)
    for at in (0.5, 1.0, 1.5, 1.9):
        m[int(np.searchsorted(t, at))] += 4.0
    d = detect_contraction(RawRecording(t, m))
    assert abs(d.onset - onset) < 0.01
    tt = np.arange(0, 10, 0.01)
    for seed in range(10):
        rng = np.random.default_rng(seed)
        bump = rng.standard_normal(tt.size) + np.where((tt > 4) & (tt < 6), 3.0, 0.0)
        with pytest.raises(NoContractionError, match="within (5|10) noise SDs"):
            detect_contraction(RawRecording(tt, bump))


@pytest.mark.parametrize("style", ["csv", "device", "units-row", "xlsx"])
def test_device_exports_with_summary_lines_are_reliable(tmp_path, style):
    """Every export style, with summary lines after the data: the same fit
    as the samples themselves, the summary only a note."""
    t, m, _, _ = recording(seed=7)
    path = write(tmp_path / f"rec.{'xlsx' if style == 'xlsx' else 'csv'}", t, m, style,
                 summary=True)
    r = fit_recording(path)
    assert not r.warnings and any("after the data" in n for n in r.notes)
    assert r.fit.M_max == pytest.approx(fit_recording(RawRecording(t, m)).fit.M_max, rel=1e-3)


def test_xlsx_sheet_choice_and_other_formats(tmp_path):
    t, m, _, _ = recording(seed=8)
    path = write(tmp_path / "rec.xlsx", t, m, "xlsx")
    raw = read_recording(path, sheet="MVC")
    assert raw.time.size == t.size and np.allclose(raw.moment, m, rtol=1e-12)
    assert read_recording(path, sheet="1").time.size == t.size
    with pytest.raises(ValueError, match="sheet = 'Notes' .*|no rows of numbers"):
        read_recording(path, sheet="Notes")
    with pytest.raises(ValueError, match=r"sheet = 'x' is not in the workbook; allowed: 'MVC', "
                                         r"'Notes' or 1-2"):
        read_recording(path, sheet="x")
    (tmp_path / "old.xls").write_bytes(b"\xd0\xcf\x11\xe0" + bytes(100))
    with pytest.raises(ValueError, match=r"\(\.xls\) cannot be read; export the recording as "
                                         "CSV"):
        read_recording(tmp_path / "old.xls")
    (tmp_path / "renamed.csv").write_bytes(path and open(path, "rb").read())
    with pytest.raises(ValueError, match="a zip container"):
        read_recording(tmp_path / "renamed.csv")


def test_hostile_files(tmp_path):
    """/dev/zero and a pipe are refused at once (not regular files); a file
    beyond the size limit is refused unread; a moment of 1e301 is one
    message naming its line, with no numpy warning."""
    import warnings
    with pytest.raises(ValueError, match="not a regular file"):
        read_recording("/dev/zero")
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="not a regular file"):
        read_recording(fifo)
    from nrm.limits import limit
    big = tmp_path / "big.csv"
    with open(big, "wb") as f:
        f.truncate(int(limit("recording_file_size").hi) + 1)
    with pytest.raises(ValueError, match="larger than 64 MB"):
        read_recording(big)
    t, m, _, _ = recording(seed=9)
    m[500] = 1e301
    m[700] = np.inf
    path = write(tmp_path / "huge.csv", t, m)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # One absurd and one infinite sample: the same kind of bad sample,
        # both dropped with one note naming their lines.
        r = fit_recording(path)
        assert r.reliable and r.raw.dropped_lines == (502, 702)
        assert any("dropped 2 of" in n and "absurd" in n and "502, 702" in n for n in r.notes)
        m[100:200] = 1e301
        with pytest.raises(ValueError, match=r"line 102: moment_Nm 1e\+301 is beyond "
                                             r"\+-1e\+09 \(recording_value\).*102 of "):
            fit_recording(write(tmp_path / "huger.csv", t, m))


@pytest.mark.parametrize("junk", [bytes(range(256)) * 40, b"\x00" * 5000,
                                  b"time_s,moment_Nm\n" + bytes(range(1, 32)) * 300])
def test_binary_junk_is_not_a_text_file(tmp_path, junk):
    """Binary data under a .csv name: one line saying it is not a text file
    (it was parsed, giving an error about delimiters or numbers)."""
    path = tmp_path / "junk.csv"
    path.write_bytes(junk)
    with pytest.raises(ValueError, match=r"junk.csv: not a text file \(\d+ control bytes"):
        read_recording(path)


def test_a_utf16_export_is_read(tmp_path):
    t, m, _, _ = recording(seed=9)
    text = "time_s\tmoment_Nm\n" + "".join(f"{a:.6f}\t{b:.5f}\n" for a, b in zip(t, m))
    path = tmp_path / "utf16.csv"
    path.write_bytes(text.encode("utf-16"))
    assert np.allclose(read_recording(path).moment, m, atol=1e-5)


def _nrm(*args, cwd):
    return subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m",
                           "nrm.frontends.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def _nrm_in_process(*args, cwd):
    """As :func:`_nrm`, through the CLI's main in this process (no interpreter
    to start): ``returncode``, ``stdout``, ``stderr``; a RuntimeWarning fails
    the test, as ``-W error::RuntimeWarning`` fails the process, and any
    other warning the process would print is added to ``stderr``."""
    import io
    import types
    import warnings
    from contextlib import redirect_stderr, redirect_stdout

    from nrm.frontends.cli import main
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(cwd)
    try:
        with warnings.catch_warnings(record=True) as caught, redirect_stdout(out), \
                redirect_stderr(err):
            warnings.simplefilter("always")
            code = main([str(a) for a in args])
    finally:
        os.chdir(here)
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], caught
    # Other warnings a process would print (not the deprecations it hides)
    # join stderr, so a check of its one line sees them.
    shown = "".join(warnings.formatwarning(w.message, w.category, w.filename, w.lineno)
                    for w in caught if not issubclass(
                        w.category, (DeprecationWarning, PendingDeprecationWarning)))
    return types.SimpleNamespace(returncode=code, stdout=out.getvalue(),
                                 stderr=err.getvalue() + shown)


def test_cli_end_to_end_with_the_fmu(tmp_path):
    """nrm prescribe --strict on a device export with a summary line and a
    spike (simulated N-RM through the real FMU): exit 0, the notes printed
    as notes, the starting load a multiple of --weight-step; clipping makes
    --strict exit 3; /dev/zero, .xls and --filter-hz above Nyquist are one
    line and exit 2. The good run and /dev/zero as processes, the others
    through the CLI's main in this process."""
    t, m, _, _ = recording(seed=11, spikes=[(10.0, [250.0, 400.0, 200.0])])
    good = write(tmp_path / "good.csv", t, m, "device", summary=True)
    p = _nrm("prescribe", "--mvc", good, *BODY, "--strict", "--weight-step", "2.5", "--json",
             cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert out["reliable"] and out["warnings"] == []
    assert any("after the data" in n for n in out["notes"])
    assert any("removed 1 artefact" in n for n in out["notes"])
    start = out["recommendation"]["start_kg"]
    assert start > 0 and math.isclose(start / 2.5, round(start / 2.5), abs_tol=1e-9)
    t, m, _, _ = recording(seed=12, clip=100.0)
    clipped = write(tmp_path / "clipped.csv", t, m)
    p = _nrm_in_process("prescribe", "--mvc", clipped, *BODY, "--strict", "--method",
                        "closed-form", cwd=tmp_path)
    assert p.returncode == 3 and "UNRELIABLE" in p.stdout and "clipped" in p.stdout
    (tmp_path / "old.xls").write_bytes(b"\xd0\xcf\x11\xe0" + bytes(10))
    for run, args in ((_nrm, ["--mvc", "/dev/zero"]), (_nrm_in_process, ["--mvc", "old.xls"]),
                      (_nrm_in_process, ["--mvc", good, "--filter-hz", "5000"])):
        p = run("predict", *args, *BODY, "--method", "closed-form", cwd=tmp_path)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert "Traceback" not in p.stderr


def test_declared_filter_is_a_note():
    t, m, _, _ = recording(seed=13, butterworth=(2, 15), rate=250)
    r = fit_recording(RawRecording(t, m), filter_hz=15)
    assert not r.warnings and any("declared device filter: low-pass at 15 Hz" in n
                                  for n in r.notes)
    with pytest.raises(ValueError, match="filter_hz = 200 Hz is out of range; allowed: below "
                                         "half the sampling rate"):
        fit_recording(RawRecording(t, m), filter_hz=200)


def test_the_plot_shows_artefacts_clipping_and_whole_warnings(tmp_path):
    """The figure of a recording with a spike and clipping: the spike marked
    (at the axis' edge, the y range that of the good samples), the clipped
    runs shaded, and every quoted warning whole (wrapped, not cut)."""
    from nrm.frontends.plots import NOTE_CHARS, mvc_figure, warning_note
    t, m, _, _ = recording(seed=14, clip=105.0, spikes=[(12.0, [250.0, 400.0, 200.0])])
    r = fit_recording(RawRecording(t, m))
    assert r.warnings and r.artefacts.spikes and r.artefacts.clipped_high
    fig = mvc_figure(r, None)
    ax = fig.axes[0]
    labels = [h.get_label() for h in ax.get_legend().legend_handles]
    assert "artefact (left out of the fit)" in labels
    assert "clipped (at the recording's max/min)" in labels
    assert ax.get_ylim()[1] < 200.0           # not stretched to the 400 N.m spike
    note = warning_note(r.warnings, r.notes)
    flat = " ".join(line.strip("- ").strip() for line in note.splitlines())
    assert r.warnings[0] in flat and all(len(line) <= NOTE_CHARS for line in note.splitlines())
    assert any(text.get_text() == note for text in fig.texts)
    fig.savefig(tmp_path / "f.png")
    import matplotlib.pyplot as plt
    plt.close(fig)


def test_a_second_push_is_a_systematic_residual_pattern():
    """A patient who pushes again mid-contraction (+12 N.m over 4 s): the
    curve does not fit, which the whitened block test finds in 20 of 20
    recordings, while the same recordings low-pass filtered without the push
    pass it (correlation alone is no pattern)."""
    from nrm.experiments.adequacy import residual_pattern
    found = 0
    for s in range(20):
        t, m, onset, _ = recording(seed=s)
        push = (t > onset + 10) & (t < onset + 14)
        m = m + np.where(push, 12.0 * np.sin(np.pi * (t - onset - 10) / 4) ** 2, 0.0)
        r = fit_recording(RawRecording(t, m))
        found += any("systematic pattern" in w for w in r.warnings)
    assert found == 20
    for s in range(20):
        t, m, _, _ = recording(seed=100 + s, butterworth=(2, 12), rate=250)
        r = fit_recording(RawRecording(t, m))
        assert not any("systematic pattern" in w for w in r.warnings)
    # White noise alone: chi-square(10) below its 0.999 quantile.
    rng = np.random.default_rng(0)
    assert not residual_pattern(rng.standard_normal(4000), 0.0, 1.0).systematic


@pytest.mark.parametrize("resolution", [0.5, 1.0, 2.0])
def test_a_coarse_resolution_is_not_clipping(resolution):
    """A device that rounds to 0.5-2 N.m, with little noise, has a few equal
    samples at its smooth peak: no clipping, no warning, in 10 of 10; the
    same device saturating at 100-109 N.m is clipping in 10 of 10."""
    for s in range(10):
        t, m, _, _ = recording(seed=s, noise=0.2)
        r = fit_recording(RawRecording(t, np.round(m / resolution) * resolution))
        assert not r.artefacts.clipped_high and not r.warnings, r.warnings
        t, m, _, _ = recording(seed=s, noise=0.2, clip=100.0 + s)
        r = fit_recording(RawRecording(t, np.round(m / resolution) * resolution))
        assert r.artefacts.clipped_high and any("clipped" in w for w in r.warnings)


def test_batch_reads_xlsx_recordings(tmp_path):
    """A cohort whose recordings are .xlsx workbooks with a summary row: the
    batch fits them as mvc fit does; reliable, the summary only a note."""
    from nrm.frontends.batch import run_batch
    t, m, _, _ = recording(seed=15)
    write(tmp_path / "p1.xlsx", t, m, "xlsx", summary=True)
    rows = run_batch([dict(id="p1", shoulder_height=0.68, body_mass=60.0,
                           mvc_csv=str(tmp_path / "p1.xlsx"))], reps=10,
                     method="closed-form", workers=0)
    assert rows[0].status == "ok" and rows[0].reliable is True, rows[0]
    assert "after the data" in rows[0].notes
    # The notes in one format: none names the file (the row's mvc_csv does),
    # each starts with its own words.
    t, m, _, _ = recording(seed=15, spikes=[(10.0, [250.0, 400.0, 200.0])])
    m[300] = np.inf
    path = write(tmp_path / "p2.csv", t, m, "device", summary=True)
    row, = run_batch([dict(id="p2", shoulder_height=0.68, body_mass=60.0, mvc_csv=path)],
                     reps=10, method="closed-form", workers=0)
    notes = row.notes.split("; ")
    assert len(notes) == 3 and all(n.startswith(("dropped", "removed")) for n in notes), notes
    assert "p2.csv" not in row.notes
    assert rows[0].M_max_fit == pytest.approx(fit_recording(tmp_path / "p1.xlsx").fit.M_max)


@pytest.mark.parametrize("rate, where, kind, count", [
    (100, 12.0, "dropout", 6), (100, 12.0, "dropout", 20), (100, 12.0, "dropout", 50),
    (100, 12.0, "spike", 6), (100, 12.0, "spike", 8), (100, -1.0, "spike", 8),
    (1000, 12.0, "dropout", 30), (1000, 12.0, "dropout", 500), (1000, 12.0, "spike", 40)])
def test_a_long_dropout_or_spike_is_a_gap_not_the_release(rate, where, kind, count):
    """Dropouts to 0 and spikes of +300 N.m longer than the short-artefact
    run (5 samples or 20 ms), up to 0.5 s, mid-contraction or in the
    baseline: the release and onset stay where they are, the contraction
    is whole, the gap is left out of the fit and named in a note (not a
    clipped baseline), and the prediction stays reliable."""
    extra = (dict(dropouts=[(where, count)]) if kind == "dropout"
             else dict(spikes=[(where, [300.0] * count)]))
    r, onset, release = _fit(seed=3, rate=rate, **extra)
    assert abs(r.detection.onset - onset) < 2.5 / rate + 0.01
    assert abs(r.detection.release - release) < 2.5 / rate + 0.05
    assert not r.warnings, r.warnings
    assert any("removed 1 artefact" in n for n in r.notes), r.notes
    assert not any("clipped baseline" in n for n in r.notes)
    assert r.fit.M_max == pytest.approx(TRUTH["M_max"], rel=0.01)
    assert np.count_nonzero(~r.used) == (count if where > 0 else 0)


@pytest.mark.parametrize("variant", range(4))
def test_clipping_below_a_spike_or_a_sample_above_or_jittered_or_filtered(variant):
    """The plateau of a sensor clipping at 100 N.m is found when it is not
    exactly the recording's maximum (a spike on it, one sample of 103 N.m,
    +-1 step of jitter, a device filter after the clipping): named at about
    100 N.m and the prediction unreliable."""
    t, m = _clip_variant(variant)
    r = fit_recording(RawRecording(t, m))
    assert r.artefacts.clipped_high, variant
    assert r.artefacts.high == pytest.approx(100.0, abs=0.5)
    assert any("clipped at the recording's maximum" in w for w in r.warnings)


def test_a_tremor_or_a_slow_wavering_is_neither_an_artefact_nor_unreliable():
    """A physiological tremor (10 Hz, 3 N.m, and 8 Hz, 4 N.m, at 100 Hz,
    little noise) and a slow 0.3-2 Hz wavering of 3 N.m SD: no artefact
    removed, no warning."""
    for kw in (dict(tremor=(3.0, 10.0), noise=0.3, rate=100),
               dict(tremor=(4.0, 8.0), noise=0.3, rate=100), dict(wavering=3.0)):
        for s in range(3):
            r, _, _ = _fit(seed=s, **kw)
            assert not r.artefacts.spikes and not r.warnings, (kw, r.warnings)


def test_a_declared_filter_at_1_khz_is_not_unreliable():
    """A 4th-order 10 Hz Butterworth at 1 kHz, declared with filter_hz:
    M_max within 1 %, no warning (the rise the filter distorts is not
    judged against the shrunken baseline noise)."""
    for s in range(100, 106):
        r = fit_recording(RawRecording(*recording(seed=s, butterworth=(4, 10), **KHZ)[:2]),
                          filter_hz=10)
        assert not r.warnings, r.warnings
        assert r.fit.M_max == pytest.approx(TRUTH["M_max"], rel=0.01)


def test_the_artefact_detector_memory_is_linear_in_the_samples():
    """5 min at 4 kHz (1.2 million samples) with a spike: the detector's peak
    memory stays a few dozen arrays of the recording's size (not the
    samples times the window's width)."""
    import tracemalloc

    from nrm.experiments.artefacts import find_artefacts
    rate = 4000.0
    t = np.arange(0, 300.0, 1 / rate)
    m = 50 + np.random.default_rng(0).standard_normal(t.size)
    m[600_000:600_003] += 300.0
    tracemalloc.start()
    found = find_artefacts(t, m)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert found.spikes == ((600_000, 600_002),)
    assert peak < 40 * m.nbytes, peak / m.nbytes


def test_the_residual_pattern_test_whitens_correlated_noise():
    """AR(1) residuals (rho 0.95, as after a device filter) with no pattern:
    whitened with their rho, systematic in at most 1 of 20; judged as white
    (rho 0) the same residuals look systematic in most."""
    from nrm.experiments.adequacy import residual_pattern
    flagged = white = 0
    for s in range(20):
        e = np.random.default_rng(s).standard_normal(4000)
        r = np.empty_like(e)
        r[0] = e[0] / math.sqrt(1 - 0.95 ** 2)
        for i in range(1, e.size):
            r[i] = 0.95 * r[i - 1] + e[i]
        flagged += residual_pattern(r, 0.95, 50.0).systematic
        white += residual_pattern(r, 0.0, 50.0).systematic
    assert flagged <= 1 and white >= 15, (flagged, white)


def _workbook(path, rows, extra=None):
    from openpyxl import Workbook
    wb = Workbook()
    ws = wb.active
    for row in rows:
        ws.append(row)
    if extra:
        extra(ws)
    wb.save(path)
    return path


def test_hostile_and_odd_workbooks(tmp_path, monkeypatch):
    """A stray cell at XFD1 or XFD1048576 is read in bounded work (64
    columns; reading stops after 1000 empty rows); a truncated sheet, a
    workbook unpacking beyond its bound, dates in the time column, formulas
    without computed values and an empty sheet are each one ValueError
    saying so."""
    import datetime
    import zipfile

    from nrm.experiments import spreadsheet
    t, m, _, _ = recording(seed=1)
    data = [["time_s", "moment_Nm"]] + [[float(a), float(b)] for a, b in zip(t, m)]
    far = _workbook(tmp_path / "far.xlsx", data, lambda ws: ws.__setitem__("XFD1", "x"))
    assert read_recording(far).time.size == t.size
    bomb = _workbook(tmp_path / "bomb.xlsx", data[:20],
                     lambda ws: ws.__setitem__("XFD1048576", "x"))
    assert read_recording(bomb).time.size == 19
    corrupt = tmp_path / "corrupt.xlsx"
    with zipfile.ZipFile(far) as z, zipfile.ZipFile(corrupt, "w") as out:
        for item in z.infolist():
            body = z.read(item.filename)
            out.writestr(item, body[:len(body) // 2] if item.filename.endswith("sheet1.xml")
                         else body)
    with pytest.raises(ValueError, match=r"not a readable \.xlsx workbook \(sheet 'Sheet': "
                                         "ParseError"):
        read_recording(corrupt)
    base = datetime.datetime(2026, 1, 1, 10)
    dates = _workbook(tmp_path / "dates.xlsx", [["Time", "Torque [Nm]"]] + [
        [base + datetime.timedelta(seconds=float(a)), float(b)] for a, b in zip(t, m)])
    with pytest.raises(ValueError, match="holds Excel dates or times in its first column"):
        read_recording(dates)
    formulas = _workbook(tmp_path / "formula.xlsx", [["time_s", "moment_Nm"]] + [
        [float(a), f"=B{i + 2}*1" if i % 2 else float(b)] for i, (a, b) in enumerate(zip(t, m))])
    with pytest.raises(ValueError, match="formulas without computed values"):
        read_recording(formulas)
    empty = _workbook(tmp_path / "empty.xlsx", [])
    with pytest.raises(ValueError, match="the sheet 'Sheet' is empty"):
        read_recording(empty)
    monkeypatch.setattr(spreadsheet, "UNPACKED_FACTOR", 1e-5)
    with pytest.raises(ValueError, match=r"the workbook unpacks to \d+ MB, more than 0 MB"):
        read_recording(far)


def test_a_batch_survives_a_damaged_workbook(tmp_path):
    """A cohort with a truncated .xlsx recording between two good ones: the
    bad row is an error naming the file, the others are fitted."""
    import zipfile

    from nrm.frontends.batch import run_batch
    t, m, _, _ = recording(seed=15)
    write(tmp_path / "good.xlsx", t, m, "xlsx")
    with zipfile.ZipFile(tmp_path / "good.xlsx") as z, \
            zipfile.ZipFile(tmp_path / "bad.xlsx", "w") as out:
        for item in z.infolist():
            body = z.read(item.filename)
            out.writestr(item, body[:len(body) // 2] if item.filename.endswith("sheet1.xml")
                         else body)
    rows = run_batch([dict(id=f"p{k}", shoulder_height=0.68, body_mass=60.0,
                           mvc_csv=str(tmp_path / name))
                      for k, name in enumerate(("good.xlsx", "bad.xlsx", "good.xlsx"))],
                     reps=10, method="closed-form", workers=0)
    assert [r.status for r in rows] == ["ok", "error", "ok"], rows
    assert "bad.xlsx" in rows[1].message and "not a readable .xlsx workbook" in rows[1].message


def test_a_smooth_peak_at_2_khz_with_few_decimals_is_not_clipping():
    """A zero-phase 15 Hz Butterworth at 2 kHz written with 3 decimals: the
    smooth peak holds a few equal samples (ms long), which is no clipping
    (clipping needs 20 ms); no warning."""
    from scipy.signal import filtfilt
    b, a = butter(4, 15.0 / 1000.0)
    for s in range(2):
        t, m, _, _ = recording(seed=s, **dict(KHZ, rate=2000))
        r = fit_recording(RawRecording(t, np.round(filtfilt(b, a, m), 3)))
        assert not r.artefacts.clipped_high and not r.warnings, r.warnings


def test_a_dip_that_comes_back_is_not_the_release():
    """A patient who lets go to half the moment for 1.5 s mid-way and
    pushes again: the release stays the final drop (the contraction is not
    cut at the dip, the last 13 s are fitted)."""
    t, m, onset, release = recording(seed=5)
    dip = (t > onset + 10) & (t < onset + 11.5)
    m = np.where(dip, 0.5 * m, m)
    r = fit_recording(RawRecording(t, m))
    assert abs(r.detection.release - release) < 0.06
    assert r.detection.duration > 24.0


def _ten_rm(theta):
    """The closed-form 10-RM [kg] of theta = (M_max, T_s, fit_min, T_fat) (eq. 21)."""
    from nrm.formulas.analytic import closed_form_nrm
    from nrm.subject import Subject
    M_max, T_s, fit_min, T_fat = theta
    return closed_form_nrm(Subject(M_max=M_max, T_fat=T_fat, fit_min=fit_min, T_s=T_s),
                           10).load_kg


TRUE_10RM_THETA = (TRUTH["M_max"], TRUTH["T_s"], TRUTH["fit_min"], TRUTH["T_fat"])


@pytest.mark.parametrize("seed", [1, 2])
def test_a_triggered_recording_takes_its_baseline_after_the_release(seed):
    """A recording that starts at the contraction's onset (a trigger) with
    a +5 N.m offset: the level after the release is removed (the 10-RM was
    7.5 % high, marked reliable), with a note; cut before the release has
    settled (neither baseline), it is unreliable and says why."""
    t, m, _, release = recording(seed=seed, pre=0.0)
    r = fit_recording(RawRecording(t, m))
    assert r.detection.baseline == pytest.approx(5.0, abs=0.3)
    assert not r.detection.baseline_before and r.reliable
    assert abs(_ten_rm(r.theta) / _ten_rm(TRUE_10RM_THETA) - 1) < 0.01
    assert any("no baseline before the onset" in n for n in r.notes)
    assert json.loads(json.dumps(r.as_dict()))["detection"]["baseline_before_onset"] is False
    keep = t < release + 0.3
    r = fit_recording(RawRecording(t[keep], m[keep]))
    assert not r.reliable and any(w.startswith("no baseline:") for w in r.warnings)


@pytest.mark.parametrize("pre", [2.0, 0.0])
def test_a_slow_relaxation_after_the_release_is_no_baseline(pre):
    """A relaxation with a 0.6 s time constant (still falling 1-2 s after
    the release): not taken as a settled baseline (the line through it
    moved the 10-RM by -3.7 %), a note says so; without a baseline before
    the onset either, the prediction is unreliable."""
    t, m, _, _ = recording(seed=1, pre=pre, post=2.0, release_tau=0.6)
    r = fit_recording(RawRecording(t, m))
    assert any("does not settle" in n for n in r.notes)
    if pre:
        assert r.reliable and r.detection.drift == 0.0
        assert abs(_ten_rm(r.theta) / _ten_rm(TRUE_10RM_THETA) - 1) < 0.005
    else:
        assert not r.reliable and any(w.startswith("no baseline:") for w in r.warnings)


def test_a_dropout_at_the_release_does_not_move_it():
    """Three samples read as 0 at (or just before) the release of a 100 Hz
    recording: the release within 35 ms (3.5 samples) of the truth at every
    position and seed (the steepest drop's window started before the
    dropout: 45-65 ms early), the 10-RM within 0.5 %."""
    true = _ten_rm(TRUE_10RM_THETA)
    for seed in range(4):
        for at in (24.96, 24.98, 25.0, 25.01):
            t, m, _, release = recording(rate=100, dropouts=[(at, 3)], seed=seed)
            r = fit_recording(RawRecording(t, m))
            assert abs(r.detection.release - release) < 0.035, (seed, at)
            assert abs(_ten_rm(r.theta) / true - 1) < 0.005, (seed, at)


def test_no_artefact_on_the_rise_or_edges_of_a_clipped_recording():
    """A saturated sensor (clipped at 80, 100 or 105 N.m) at 100 Hz-1 kHz:
    the noise of a window mostly at the clip level is that of its live
    samples, so no sample of the rise or beside the plateau is an artefact
    (56 of 150 recordings had some). The detector as fit_recording runs it
    (on the recording as read, before the detection and the fit, which are
    not looked at here); for seed 0 at every rate and clip, fit_recording
    itself, which must fit the clipped recording and whose artefacts must
    be the detector's."""
    from nrm.experiments.artefacts import find_artefacts
    for rate in (100, 250, 1000):
        for seed in range(5):
            for clip in (80.0, 100.0, 105.0):
                t, m, _, _ = recording(seed=seed, rate=rate, clip=clip)
                raw = RawRecording(t, m)
                found = find_artefacts(raw.time, raw.moment)
                assert found.clipped_high and not found.spikes, (rate, seed, clip)
                if seed == 0:
                    fitted = fit_recording(raw).artefacts
                    assert repr(fitted) == repr(found), (rate, seed, clip)


def test_a_workbook_with_the_recording_on_its_second_sheet_names_its_sheets(tmp_path):
    """The first sheet holds only notes: the message names the workbook's
    sheets and --sheet (it spoke of delimiters); --sheet MVC reads it."""
    from openpyxl import load_workbook
    t, m, _, _ = recording(seed=8)
    path = write(tmp_path / "rec.xlsx", t, m, "xlsx")
    book = load_workbook(path)
    book.move_sheet("Notes", offset=-1)
    book.save(path)
    with pytest.raises(ValueError) as e:
        read_recording(path)
    text = str(e.value)
    assert "sheet 'Notes' holds no rows of numbers" in text and "'Notes', 'MVC'" in text
    assert "--sheet NAME" in text and "delimiter" not in text
    assert read_recording(path, sheet="MVC").time.size == t.size


def test_batch_takes_the_choices_the_recording_messages_name(tmp_path, capsys):
    """nrm batch --contraction K --sheet NAME --filter-hz HZ (the options the
    recordings' messages suggest, which the batch lacked): two contractions
    fit the K-th, an .xlsx is read from the named sheet, the filter is
    noted; without --contraction the row's message names the option."""
    import csv

    from openpyxl import load_workbook

    from nrm.frontends.cli import main
    t, m, _, _ = recording(duration=20, second=(26.0, 20.0))
    write(tmp_path / "two.csv", t, m)
    t, m, _, _ = recording(seed=8, duration=20, second=(26.0, 20.0))
    book_path = write(tmp_path / "rec.xlsx", t, m, "xlsx")
    book = load_workbook(book_path)
    book.move_sheet("Notes", offset=-1)
    book.save(book_path)
    cohort = tmp_path / "cohort.csv"
    cohort.write_text("id,M_max,T_fat,fit_min,shoulder_height,body_mass,mvc_csv\n"
                      "p1,,,,0.68,60,two.csv\np2,,,,0.68,60,rec.xlsx\n")

    def rows(*options):
        out = tmp_path / "out.csv"
        code = main(["batch", str(cohort), "-o", str(out), "--workers", "0", "--method",
                     "closed-form", "--force", *options])
        assert code == 0, capsys.readouterr().err
        with open(out) as f:
            return {r["id"]: r for r in csv.DictReader(f)}
    plain = rows()
    assert plain["p1"]["status"] == "error" and "--contraction K" in plain["p1"]["message"]
    assert plain["p2"]["status"] == "error" and "--sheet NAME" in plain["p2"]["message"]
    chosen = rows("--contraction", "2", "--sheet", "MVC", "--filter-hz", "40")
    for ident in ("p1", "p2"):
        r = chosen[ident]
        assert r["status"] == "ok" and r["reliable"].lower() == "true", r["message"]
        assert float(r["M_max_fit"]) == pytest.approx(TRUTH["M_max"], rel=0.01)
        assert "declared device filter: low-pass at 40 Hz" in r["notes"]
    with pytest.raises(SystemExit):
        main(["batch", "--help"])
    text = capsys.readouterr().out
    assert "--contraction K" in text and "of every mvc_csv recording" in text
