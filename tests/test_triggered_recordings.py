"""Triggered recordings (no rest before the onset) and slow relaxations,
as a clinic's device exports them (from a user trial of issue 18).

The true curve is the FMU's own MVC (person with M_max = 150 N.m,
T_fat = 8 s, fit_min = 0.5, T_s = 0.11 s, emulated noise-free at 1 kHz for
25 s); the test adds what devices do and checks that nrm does not call a
wrong result reliable. The true theta is known, so the figures are not taken
from the code under test.
"""

import numpy as np
import pytest

from nrm.experiments.mvc import emulate_mvc
from nrm.experiments.recording import fit_recording
from nrm.subject import Subject

TRUE = dict(M_max=150.0, T_fat=8.0, fit_min=0.5, T_s=0.11)


@pytest.fixture(scope="module")
def true_curve():
    rec = emulate_mvc(Subject(**TRUE, shoulder_height=0.70, body_mass=75.0),
                      duration=25.0, rate=1000.0)
    return np.asarray(rec.time), np.asarray(rec.moment)


def _write(path, t, m):
    with open(path, "w") as f:
        f.write("time_s,moment_Nm\n")
        for a, b in zip(t, m):
            f.write(f"{a:.6f},{b:.6f}\n")
    return path


@pytest.mark.parametrize("offset,pre_trigger", [(35.0, 0.0), (-10.0, 0.0), (35.0, 0.05)])
def test_a_device_offset_without_rest_before_or_after_is_unreliable(
        tmp_path, true_curve, offset, pre_trigger):
    """A device that starts recording at its trigger and stops at the release
    leaves no rest to measure its offset (a zeroing error, the trunk's
    weight on the lever). The offset then enters M_max in full (+35 N.m
    gives M_max 185 instead of 150 N.m and a 10-RM 50 % too high), so the
    prediction must not be called reliable: the first sample of a recording
    that starts at the onset should be near zero, here it is the offset.
    With 50 ms of pre-trigger samples (too few for a baseline) it is the
    same; with 0.5 s of rest after the release nrm does warn today."""
    t, m = true_curve
    n_pre = int(round(pre_trigger * 1000))
    t = np.concatenate([np.arange(1, n_pre + 1) / 1000.0, n_pre / 1000.0 + t])
    m = np.concatenate([np.zeros(n_pre), m])
    rng = np.random.default_rng(0)
    path = _write(tmp_path / "triggered.csv", t, m + offset + 1.5 * rng.standard_normal(m.size))
    fit = fit_recording(path)
    err = fit.fit.M_max / TRUE["M_max"] - 1
    assert abs(err) > 0.05  # the offset is in the fit (this is the premise)
    assert not fit.reliable, (
        f"M_max {fit.fit.M_max:.1f} N.m (true 150) marked reliable; notes: {fit.notes}")
    # The warning names the level the recording starts at (the offset plus
    # at most the first samples' rise, 150 N.m (1 - exp(-5 ms / 0.11 s)) = 7 N.m).
    warning = next(w for w in fit.warnings if "a device offset cannot be removed" in w)
    first = float(warning.split("starts at ")[1].split(" N.m")[0])
    assert offset - 3 < first < offset + 10, warning


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_a_triggered_recording_without_offset_stays_reliable(tmp_path, rate):
    """nrm's own files (and a device without offset) start at the onset and
    hold only the contraction; the sensor's lag starts from 0, so the first
    samples are the start of the rise. At 100 Hz the fifth sample is already
    150 N.m (1 - exp(-50 ms / 0.11 s)) = 55 N.m: a level alone would read as
    an offset, the rise's start (about 0) does not."""
    rec = emulate_mvc(Subject(**TRUE, shoulder_height=0.70, body_mass=75.0),
                      duration=25.0, rate=rate, noise=1.5, seed=3)
    t, m = np.asarray(rec.time), np.asarray(rec.moment)
    assert np.median(m[:5]) > (30.0 if rate == 100.0 else 2.0)  # premise
    fit = fit_recording(_write(tmp_path / "own.csv", t, m))
    assert fit.reliable, fit.warnings
    assert fit.fit.M_max == pytest.approx(TRUE["M_max"], rel=0.03)


def test_a_slow_relaxation_does_not_move_the_release(tmp_path, true_curve):
    """A patient who relaxes slowly (time constant 3 s) after a 25 s MVC: the
    release is where the effort stops (25 s after the onset), not 1.5 s
    later in the tail, which then enters the fit (10-RM 5 % low)."""
    t, m = true_curve
    rate = 1000.0
    pre = np.arange(1, 2001) / rate
    tc = pre[-1] + t
    tr = tc[-1] + np.arange(1, 4001) / rate
    mr = m[-1] * np.exp(-(tr - tc[-1]) / 3.0)
    tt = np.concatenate([pre, tc, tr])
    mm = np.concatenate([np.zeros(pre.size), m, mr]) + 5.0
    mm = mm + 1.5 * np.random.default_rng(0).standard_normal(mm.size)
    fit = fit_recording(_write(tmp_path / "slow.csv", tt, mm))
    assert fit.detection.release == pytest.approx(tc[-1], abs=0.3)
