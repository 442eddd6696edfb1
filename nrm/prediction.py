"""N-RM prediction for one subject: closed form, simulation, or both.

:func:`predict` is what a physiotherapist asks for: the load the patient
can lift exactly N times, by eq. (21) and/or by the iterative simulation,
with warnings when the answer rests on shaky ground. Given the MVC fit the
parameters came from, it also reports each method's 95 % interval
propagated from the fit's covariance (:mod:`nrm.experiments.uncertainty`)
and a conservative training load, the interval's lower end.
"""

from dataclasses import dataclass, field

from nrm.formulas.analytic import check_reps, closed_form_nrm
from nrm.experiments.repetition_maximum import simulated_nrm

METHODS = ("both", "closed-form", "simulate")
#: The paper's MVC lasted 20 s and it trusted sets up to about 45 s.
EXTRAPOLATION_FACTOR = 2.5
#: The end of the extrapolation warning (to recognise it).
EXTRAPOLATION_TEXT = "the prediction extrapolates the fatigue model; record a longer MVC"


@dataclass(frozen=True)
class Prediction:
    """Predicted N-RM [kg] by each method requested (None if not asked).

    Attributes
    ----------
    reps : int
        N.
    closed_form_kg, simulated_kg : float or None
        N-RM by eq. (21) and by the iterative simulation [kg].
    set_duration : float
        N 2 pi / Omega [s].
    warnings : list of str
    closed_form_kg_ci, simulated_kg_ci : list of two float, or None
        95 % intervals ``[low, high]`` [kg] propagated from the MVC fit;
        None without a fit or for a method not asked.
    conservative_kg : float or None
        The lower 95 % bound [kg] from the fit's uncertainty only (the lower
        end of the interval, of the lower of both when both methods were
        asked), at least 0; not a safety margin against the model's error
        (JSON ``conservative_note``). None without a fit or without a valid
        interval.
    uncertainty : nrm.experiments.uncertainty.NrmUncertainty or None
        The intervals in full (approach, draws, standard deviations).
    """

    reps: int
    closed_form_kg: float | None
    simulated_kg: float | None
    set_duration: float
    warnings: list = field(default_factory=list)
    closed_form_kg_ci: list | None = None
    simulated_kg_ci: list | None = None
    conservative_kg: float | None = None
    uncertainty: object = None

    def as_dict(self):
        out = {"reps": self.reps, "closed_form_kg": self.closed_form_kg,
               "simulated_kg": self.simulated_kg, "set_duration_s": self.set_duration,
               "warnings": list(self.warnings),
               "closed_form_kg_ci": _copy(self.closed_form_kg_ci),
               "simulated_kg_ci": _copy(self.simulated_kg_ci),
               "conservative_kg": self.conservative_kg}
        u = self.uncertainty
        if u is not None:
            from nrm.experiments.uncertainty import CONSERVATIVE_LABEL, CONSERVATIVE_NOTE
            out["conservative_note"] = f"conservative_kg is the {CONSERVATIVE_LABEL}: " \
                + CONSERVATIVE_NOTE
            out["intervals_valid"] = u.valid
            out["intervals"] = {name: iv.as_dict() for name, iv in
                                (("closed_form", u.closed_form), ("simulated", u.simulated))
                                if iv is not None}
        return out


def _copy(pair):
    return None if pair is None else [float(x) for x in pair]


def predict(subject, reps, method="both", mvc_duration=20.0, fit_tilde="fit_min",
            session=None, fit=None):
    """Predict the N-RM of ``subject``.

    Parameters
    ----------
    subject : nrm.subject.Subject
    reps : int
        N >= 1.
    method : {"both", "closed-form", "simulate"}
    mvc_duration : float
        Length of the MVC the parameters came from [s]; sets much longer
        than it (more than 2.5 times) are flagged as extrapolation.
    fit_tilde : see :func:`nrm.formulas.analytic.closed_form_nrm`.
    fit : nrm.experiments.mvc.MvcFit, optional
        The MVC fit ``subject``'s theta came from (``subject`` must carry
        ``fit.theta``). With it, each method asked gets a 95 % interval
        (closed form: Monte Carlo over the fit's covariance, 4000 draws
        with a fixed seed; simulation: linearisation by central
        differences, 8 more FMU searches) and the prediction a
        conservative load; see :func:`nrm.experiments.uncertainty.nrm_intervals`.

    Returns
    -------
    Prediction
    """
    reps = check_reps(reps)
    if method not in METHODS:
        raise ValueError(f"method = {method!r} is unknown; allowed: {', '.join(METHODS)}")
    warnings = subject.warnings()  # implausible values, curves the closed form ignores
    cf = closed_form_nrm(subject, reps, fit_tilde=fit_tilde)
    # A subject too weak for any load: 0 kg (eq. 21's negative value is in
    # the warning below), never a negative load.
    closed = max(cf.load_kg, 0.0) if method in ("both", "closed-form") else None
    simulated = None
    if method in ("both", "simulate"):
        result = simulated_nrm(subject, reps, start_kg=max(cf.load_kg, 0.0), session=session)
        simulated = result.load_kg
        if not result.feasible or result.capped:
            warnings.append(result.message)
    if cf.load_kg <= 0 and closed is not None:
        warnings.append(f"eq. (21) gives {cf.load_kg:.2f} kg: the subject cannot perform "
                        f"{reps} repetitions with any load")
    if cf.t_m > EXTRAPOLATION_FACTOR * mvc_duration:
        warnings.append(f"{reps} repetitions last {cf.t_m:.0f} s, more than "
                        f"{EXTRAPOLATION_FACTOR:g} times the {mvc_duration:g} s MVC: "
                        + EXTRAPOLATION_TEXT)
    if fit is None:
        return Prediction(reps, closed, simulated, cf.t_m, warnings)
    from nrm.experiments.uncertainty import nrm_intervals
    u = nrm_intervals(subject, reps, fit, method=method, fit_tilde=fit_tilde, session=session,
                      simulated_kg=simulated)
    warnings.extend(u.warnings)
    return Prediction(reps, closed, simulated, cf.t_m, warnings,
                      closed_form_kg_ci=None if u.closed_form is None else u.closed_form.bounds,
                      simulated_kg_ci=None if u.simulated is None else u.simulated.bounds,
                      conservative_kg=u.conservative_kg, uncertainty=u)
