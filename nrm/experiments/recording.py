"""Real MVC recordings: device exports, onset and release, baseline, plausibility.

A device's export is read by :func:`read_recording` into a
:class:`RawRecording` (time [s], moment [N.m], and what was detected about
the file; :mod:`nrm.experiments.recording_files`). :func:`detect_contraction`
finds the contraction in it (onset, release, baseline offset and noise;
:mod:`nrm.experiments.detection`) and returns it as an
:class:`~nrm.experiments.mvc.MvcRecording` with its own time origin (t = 0
at the onset) and the baseline removed. :func:`fit_recording` chains both
with :func:`~nrm.experiments.mvc.fit_mvc` and adds the plausibility and
model-adequacy warnings (:func:`plausibility_warnings`,
:func:`linearity_check`).

Units: time in s (files may hold ms), moment in N.m (files may hold kN.m
or ft.lbf; 1 ft.lbf = 0.3048 m x 4.4482216152605 N = 1.3558179483314004 N.m).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nrm.experiments.adequacy import (  # noqa: F401  (re-exported)
    LINEARITY_LEVEL, MIN_CONTRACTION, MIN_FATIGUE_SPANS, NOISE_FLOOR_FRACTION, PLAUSIBLE,
    RESIDUAL_NOISE_FACTOR, LinearityCheck, merge_linear, adequacy_warnings,
    duration_warnings, linearity_check, pattern_warnings, plausibility_warnings,
)
from nrm.experiments.detection import (  # noqa: F401  (re-exported)
    MAX_CONTRACTION, MAX_SAMPLE_INTERVAL, MIN_BASELINE_SAMPLES, MIN_POST_BASELINE, MIN_REST,
    ONSET_K, Contraction, NoContractionError, SeveralContractionsError, detect_contraction,
    with_detection_uncertainty,
)
from nrm.experiments.mvc import MvcRecording, fit_mvc
from nrm.experiments.recording_files import (  # noqa: F401  (re-exported)
    MAX_BAD_ROWS, RawRecording, read_file_bytes, read_recording,
)
from nrm.experiments.units import (  # noqa: F401  (re-exported)
    MOMENT_UNIT_HELP, MOMENT_UNITS, TIME_UNIT_HELP, TIME_UNITS, canonical_unit,
)
from nrm.limits import limit


# --- the whole chain --------------------------------------------------------------

@dataclass(frozen=True)
class RecordingFit:
    """A recording read, its contraction detected and fitted.

    Attributes
    ----------
    raw : RawRecording
        The recording as read (SI units) and its format.
    detection : Contraction
        Onset, release, baseline, noise and the contraction (with the
        artefacts replaced by straight lines between their neighbours).
    fit : nrm.experiments.mvc.MvcFit
        The fit of the contraction's samples in ``used`` (its warnings:
        parameters at a bound).
    linearity : LinearityCheck
        Exponential against straight line over the fatigue phase.
    warnings : tuple of str
        What makes the prediction unreliable: the detection's, clipping in
        the contraction, the fit's, plausibility, model adequacy (a linear
        decline, a systematic residual pattern), a short contraction.
    notes : tuple of str
        What was noted but leaves the prediction usable: dropped rows and
        summary lines, removed artefacts, a clipped baseline, correlated
        residuals (a device's filter; the intervals allow for them), a
        declared filter.
    artefacts : nrm.experiments.artefacts.Artefacts
        Spikes, dropouts and clipping found in the raw recording.
    used : numpy.ndarray of bool
        Which samples of ``detection.recording`` the fit used.
    filter_hz : float or None
        The device's declared low-pass cut-off [Hz].
    """

    raw: RawRecording
    detection: Contraction
    fit: object
    linearity: LinearityCheck
    warnings: tuple = ()
    notes: tuple = ()
    artefacts: object = None
    used: object = None
    filter_hz: float | None = None

    @property
    def theta(self):
        """``(M_max [N.m], T_s [s], fit_min, T_fat [s])``."""
        return self.fit.theta

    @property
    def duration(self):
        """Duration of the fitted contraction [s] (for the extrapolation check)."""
        return self.detection.duration

    @property
    def reliable(self):
        """True when nothing makes the prediction unreliable (no warning)."""
        return not self.warnings

    def as_dict(self):
        out = self.fit.as_dict()
        out["warnings"] = list(self.warnings)
        out["notes"] = list(self.notes)
        out["reliable"] = self.reliable
        out["recording"] = self.raw.as_dict()
        out["detection"] = self.detection.as_dict()
        out["linearity"] = self.linearity.as_dict()
        out["filter_hz"] = self.filter_hz
        if self.artefacts is not None:
            t = self.raw.time
            out["artefacts_s"] = [[float(t[a]), float(t[b])] for a, b in self.artefacts.spikes]
            out["clipped_s"] = [[float(t[a]), float(t[b])] for a, b in
                                self.artefacts.clipped_high + self.artefacts.clipped_low]
        return out


def _raw_of(source, sheet=None, **read_options):
    if isinstance(source, (str, Path)):
        return read_recording(source, sheet=sheet, **read_options)
    if isinstance(source, RawRecording):
        return source
    if isinstance(source, MvcRecording):
        return RawRecording.of(source)
    raise ValueError(f"source = {source!r} is not a file name or a recording")


def _detect(raw, k, contraction):
    """detect_contraction, or of several contractions the ``contraction``-th
    (1-based; cut out from mid-rest to mid-rest)."""
    from dataclasses import replace
    try:
        detection = detect_contraction(raw, k=k)
    except SeveralContractionsError as e:
        if contraction is None:
            raise
        spans = e.spans
        if contraction > len(spans):
            raise ValueError(f"{raw.source}: contraction = {contraction} is out of range; "
                             f"allowed: 1-{len(spans)} (the contractions found)") from None
        t = raw.time
        lo = t[0] if contraction == 1 else 0.5 * (spans[contraction - 2][1]
                                                  + spans[contraction - 1][0])
        hi = t[-1] if contraction == len(spans) else 0.5 * (spans[contraction - 1][1]
                                                            + spans[contraction][0])
        sel = (t >= lo) & (t <= hi)
        return detect_contraction(replace(raw, time=t[sel], moment=raw.moment[sel]), k=k)
    if contraction not in (None, 1):
        raise ValueError(f"{raw.source}: contraction = {contraction} is out of range; allowed: "
                         "1 (one contraction found)")
    return detection


def fit_recording(source, model="eq13", time_column=None, moment_column=None,
                  time_unit=None, moment_unit=None, k=ONSET_K, sheet=None, contraction=None,
                  filter_hz=None):
    """Read (if a path), detect the contraction, fit it, and judge the fit.

    Parameters
    ----------
    source : str, pathlib.Path, RawRecording or MvcRecording
        A file (read by :func:`read_recording` with the column, unit and
        sheet arguments) or samples (time [s], moment [N.m]).
    model : {"eq13", "exact-lag"}
        As :func:`nrm.experiments.mvc.fit_mvc`.
    time_column, moment_column, time_unit, moment_unit, sheet
        As :func:`read_recording` (files only).
    k : float
        Onset threshold in baseline noise SDs (:func:`detect_contraction`).
    contraction : int, optional
        Of several contractions in the recording, the one to fit (1-based,
        table entry ``recording_contraction``); default: several are an error.
    filter_hz : float, optional
        The device's low-pass cut-off [Hz] (table entry ``filter_hz``,
        below half the sampling rate): noted, and the residuals'
        correlation is expected.

    Returns
    -------
    RecordingFit

    Notes
    -----
    Spikes and dropouts (:mod:`nrm.experiments.artefacts`) are replaced by
    straight lines for the detection and left out of the fit; clipped
    samples are left out where the rest identifies theta. The standard
    errors, intervals and covariance include the detection's uncertainty
    (the onset's and the baseline's standard errors propagated linearly,
    :func:`with_detection_uncertainty`); without a baseline they are the
    fit's alone.
    """
    from dataclasses import replace

    from nrm.experiments.artefacts import (
        artefact_note, clipping_messages, filter_note, find_artefacts, fit_mask,
    )
    from nrm.experiments.mvc import is_correlation_note
    if contraction is not None:
        contraction = limit("recording_contraction").check(contraction, "contraction")
    raw = _raw_of(source, sheet=sheet, time_column=time_column, moment_column=moment_column,
                  time_unit=time_unit, moment_unit=moment_unit)
    if filter_hz is not None:
        filter_hz = limit("filter_hz").check(filter_hz, "filter_hz")
    found = find_artefacts(raw.time, raw.moment)
    clean = replace(raw, moment=found.repaired(raw.time, raw.moment))
    detection = _detect(clean, k, contraction)
    t = raw.time
    rec = detection.recording
    index = np.clip(np.searchsorted(t, rec.time + detection.onset - 1e-9 * max(
        1.0, abs(detection.onset))), 0, t.size - 1)
    used = fit_mask(rec.time, index, found, t.size)
    fitted = MvcRecording(rec.time[used], rec.moment[used]) if not used.all() else rec
    fit = with_detection_uncertainty(
        fit_mvc(fitted, model=model),
        [(fitted.time, detection.baseline_sd, detection.onset_sd)])
    adequacy, check = adequacy_warnings(fitted, fit)
    clip_warnings, clip_notes = clipping_messages(t, found, detection.onset, detection.release)
    fit_warnings = [w for w in fit.warnings if not is_correlation_note(w)]
    # One format for every note: the recording is named once (by the
    # caller), not in the reading's notes alone.
    prefix = f"{raw.source}: "
    read_notes = [w[len(prefix):] if w.startswith(prefix) else w for w in raw.warnings]
    notes = (read_notes + list(detection.notes)
             + [n for n in [artefact_note(t, found)] if n] + clip_notes
             + [w for w in fit.warnings if is_correlation_note(w)]
             + ([filter_note(filter_hz, raw)] if filter_hz is not None else []))
    warnings = (list(detection.warnings) + clip_warnings
                + merge_linear(fit_warnings, adequacy)
                + plausibility_warnings(fit, detection.noise, fitted, filter_hz)
                + pattern_warnings(fitted, fit)
                # A linear decline already says fit_min and T_fat are unreliable.
                + ([] if adequacy else duration_warnings(detection.duration, fit)))
    return RecordingFit(raw=raw, detection=detection, fit=fit, linearity=check,
                        warnings=tuple(warnings), notes=tuple(notes), artefacts=found,
                        used=used, filter_hz=filter_hz)
