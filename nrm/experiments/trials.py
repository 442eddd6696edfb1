"""Repeated MVC trials: a joint fit, the averaged curve, the between-trial spread.

The paper concludes that the isometric measurement should be repeated and
the force-time curves averaged. :func:`fit_trials` detects each trial's
contraction on its own (onset, baseline; :func:`~nrm.experiments.recording.
detect_contraction`), fits each trial alone, fits all trials jointly with
one shared theta, fits the onset-aligned average curve, and tests whether
the trials agree within their noise.
"""

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.special import chdtri

from nrm.experiments.adequacy import plausibility_warnings
from nrm.experiments.detection import NoContractionError, with_detection_uncertainty
from nrm.experiments.mvc import (
    PARAMETERS, MvcRecording, fit_mvc, fit_samples, is_correlation_note,
)
from nrm.experiments.recording import fit_recording

#: Family-wise level of the agreement test (Bonferroni over its parameters).
AGREEMENT_LEVEL = 0.01
#: The person's parameters the agreement test judges. T_s is the sensor's
#: (one device for all trials): its spread is reported, not judged.
AGREEMENT_PARAMETERS = ("M_max", "fit_min", "T_fat")


@dataclass(frozen=True)
class TrialsFit:
    """Several MVC trials of one person, fitted.

    Attributes
    ----------
    trials : tuple of RecordingFit
        Each trial read, detected and fitted alone.
    joint : nrm.experiments.mvc.MvcFit
        One theta fitted to all trials' contractions (each with its own
        onset and baseline removed), unweighted least squares; its
        covariance includes each trial's onset and baseline uncertainty.
    average : nrm.experiments.mvc.MvcFit
        Fit of the onset-aligned average curve (the trials interpolated
        onto a common grid from the onset to the end of the shortest one).
    average_recording : MvcRecording
        That average curve (time since the onset [s], moment [N.m]).
    mean, sd : dict
        Mean and standard deviation (ddof 1) of each parameter over the
        single-trial fits [N.m, s, 1, s].
    chi2 : dict
        Per parameter, Cochran's Q = sum((theta_i - theta_w)^2 / se_i^2)
        about the inverse-variance weighted mean theta_w (n - 1 degrees of
        freedom): the spread between trials against their own standard errors.
    chi2_critical : float
        The chi-square quantile the Q of M_max, fit_min and T_fat are
        compared with (level 0.01 / 3 each).
    warnings : tuple of str
        Each trial's warnings (prefixed with its file), the joint fit's,
        and the disagreement warning: what makes a prediction unreliable.
    notes : tuple of str
        Each trial's notes (prefixed), and the joint fit's correlated
        residuals: noted, the prediction stays usable.
    """

    trials: tuple
    joint: object
    average: object
    average_recording: MvcRecording
    mean: dict
    sd: dict
    chi2: dict
    chi2_critical: float
    warnings: tuple = ()
    notes: tuple = ()

    @property
    def reliable(self):
        """True when no warning makes the prediction unreliable."""
        return not self.warnings

    @property
    def theta(self):
        """The joint fit's ``(M_max [N.m], T_s [s], fit_min, T_fat [s])``."""
        return self.joint.theta

    @property
    def fit(self):
        """The joint fit (what predictions use)."""
        return self.joint

    @property
    def duration(self):
        """The longest trial's contraction [s] (the joint fit has data that far)."""
        return max(t.duration for t in self.trials)

    @property
    def disagree(self):
        """Parameters whose between-trial spread exceeds the trials' noise."""
        return [k for k in AGREEMENT_PARAMETERS if self.chi2[k] > self.chi2_critical]

    def as_dict(self):
        out = self.joint.as_dict()
        out["warnings"] = list(self.warnings)
        out["notes"] = list(self.notes)
        out["reliable"] = self.reliable
        out["trials"] = [dict(t.as_dict(), file=t.raw.source) for t in self.trials]
        out["joint"] = self.joint.as_dict()
        out["average"] = self.average.as_dict()
        out["spread"] = {k: {"mean": self.mean[k], "sd": self.sd[k], "chi2": self.chi2[k]}
                         for k in PARAMETERS}
        out["chi2_critical"] = self.chi2_critical
        out["disagree"] = self.disagree
        return out


def fit_trials(sources, model="eq13", **read_options):
    """Fit several MVC trials of one person jointly.

    Parameters
    ----------
    sources : sequence of (str, pathlib.Path, RawRecording or MvcRecording)
        Two or more trials (files are read with ``read_options``: the
        column and unit arguments of :func:`~nrm.experiments.recording.read_recording`).
    model : {"eq13", "exact-lag"}

    Returns
    -------
    TrialsFit
        Or, when only one trial has a contraction, that trial's
        :class:`~nrm.experiments.recording.RecordingFit`. A trial in which
        no contraction is found (a failed attempt) is left out with a
        warning; none found in any trial is an error
        (:class:`~nrm.experiments.recording.NoContractionError`).

    Notes
    -----
    Agreement test: for each parameter, Cochran's Q (see
    :attr:`TrialsFit.chi2`) against the chi-square quantile with n - 1
    degrees of freedom at 1 - 0.01/3 (a 1 % family-wise level over M_max,
    fit_min and T_fat; T_s, the sensor's, is reported but not judged). Trials of one person recorded alike pass it; trials that
    differ by more than their fits' standard errors (another person, or a
    patient who did not try equally hard) fail it and are warned about.
    """
    sources = list(sources)
    if len(sources) < 2:
        raise ValueError(f"sources: {len(sources)} trial given; allowed: 2 or more")
    fits, numbers, left_out = [], [], []
    for n, s in enumerate(sources, 1):
        try:
            fits.append(fit_recording(s, model=model, **read_options))
            numbers.append(n)
        except NoContractionError as e:
            left_out.append(f"trial {n} left out: {e}")
        except ValueError as e:
            raise ValueError(f"trial {n}: {e}") from None
    if not fits:
        raise NoContractionError(f"no contraction found in any of the {len(sources)} trials: "
                                 + "; ".join(left_out))
    if len(fits) == 1:
        # One trial left: its own fit, with the others' failure as warnings.
        return replace(fits[0], warnings=tuple(left_out) + tuple(fits[0].warnings))
    recs = [f.detection.recording if f.used is None or f.used.all() else
            MvcRecording(f.detection.recording.time[f.used], f.detection.recording.moment[f.used])
            for f in fits]
    t_all = np.concatenate([r.time for r in recs])
    m_all = np.concatenate([r.moment for r in recs])
    x0 = np.median([f.theta for f in fits], axis=0)
    joint = with_detection_uncertainty(
        fit_samples(t_all, m_all, model=model, x0=x0),
        [(r.time, f.detection.baseline_sd, f.detection.onset_sd) for r, f in zip(recs, fits)])

    # Onset-aligned average on a common grid up to the shortest contraction.
    dt = float(np.median([np.median(np.diff(r.time)) for r in recs]))
    end = min(float(r.time[-1]) for r in recs)
    grid = np.arange(1, int(math.floor(end / dt + 1e-9)) + 1) * dt
    curves = [np.interp(grid, np.r_[0.0, r.time], np.r_[0.0, r.moment]) for r in recs]
    average_rec = MvcRecording(grid, np.mean(curves, axis=0))
    average = fit_mvc(average_rec, model=model)

    thetas = np.array([f.theta for f in fits])
    ses = np.array([[f.fit.stderr[k] for k in PARAMETERS] for f in fits])
    mean = {k: float(v) for k, v in zip(PARAMETERS, thetas.mean(axis=0))}
    sd = {k: float(v) for k, v in zip(PARAMETERS, thetas.std(axis=0, ddof=1))}
    chi2 = {}
    for i, k in enumerate(PARAMETERS):
        w = 1.0 / np.maximum(ses[:, i], 1e-300) ** 2
        centre = float(np.sum(w * thetas[:, i]) / np.sum(w))
        chi2[k] = float(np.sum(w * (thetas[:, i] - centre) ** 2))
    crit = float(chdtri(len(fits) - 1, AGREEMENT_LEVEL / len(AGREEMENT_PARAMETERS)))

    warnings = list(left_out)
    for n, f in zip(numbers, fits):
        warnings += [f"trial {n} ({f.raw.source}): {w}" for w in f.warnings]
    warnings += [f"joint fit: {w}" for w in joint.warnings if not is_correlation_note(w)]
    notes = [f"trial {n} ({f.raw.source}): {w}" for n, f in zip(numbers, fits) for w in f.notes]
    notes += [f"joint fit: {w}" for w in joint.warnings if is_correlation_note(w)]
    noise = [f.detection.noise for f in fits]
    # The joint fit's plausibility warnings, unless a trial says the same
    # (the same parameter implausible, or residuals beyond the noise).
    said = {_kind(w) for f in fits for w in f.warnings}
    warnings += [f"joint fit: {w}" for w in plausibility_warnings(
        joint, max(noise) if all(v is not None for v in noise) else None)
        if _kind(w) not in said]
    unjudged = [k for i, k in enumerate(PARAMETERS) if k in AGREEMENT_PARAMETERS
                and not np.all(np.isfinite(ses[:, i]) & (ses[:, i] > 0))]
    if unjudged:
        # A trial without a finite, positive standard error (a singular fit)
        # has no weight: the agreement test would pass whatever it says.
        warnings.append(f"the trials' agreement in {', '.join(unjudged)} could not be "
                        "judged: a trial's fit has no finite standard error there")
    bad = [k for k in AGREEMENT_PARAMETERS if chi2[k] > crit and k not in unjudged]
    if bad:
        parts = ", ".join(f"{k} {mean[k]:.4g} +/- {sd[k]:.3g} (Q = {chi2[k]:.3g})" for k in bad)
        warnings.append(
            f"the {len(fits)} trials disagree beyond their noise in {parts}; Q above "
            f"{crit:.3g} (chi-square, {len(fits) - 1} dof, level {AGREEMENT_LEVEL:g} over "
            "M_max, fit_min, T_fat): check that every trial is the same person's maximal effort")
    return TrialsFit(trials=tuple(fits), joint=joint, average=average,
                     average_recording=average_rec, mean=mean, sd=sd, chi2=chi2,
                     chi2_critical=crit, warnings=tuple(warnings), notes=tuple(notes))


def _kind(warning):
    """What a plausibility warning is about: the parameter, or the residuals."""
    if warning.startswith("the residual RMS"):
        return "residual"
    if " is physiologically implausible" in warning:
        return warning.split(" = ")[0]
    return warning
