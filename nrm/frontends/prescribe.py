"""``nrm prescribe``: a training-load table from the individual N-RM, beside
the population formulas (registered by :func:`nrm.frontends.cli.build_parser`
through :func:`add_commands`).

For each N of the table: the individual N-RM [kg] by eq. (21) and by the
iterative simulation, their 95 % intervals and the lower 95 % bound (the
lower end, from the fit's uncertainty only; only when theta comes from an
MVC recording, ``--mvc``), the
load as a percentage of the individual 1-RM, and the Epley, Brzycki and
Mayhew et al. (1992) N-RMs anchored at that individual 1-RM. SI units;
errors as in the rest of the CLI (one line on stderr, exit code 2); output
files are checked before any computation, all their bytes are rendered
before any is written, and they are written all or none (temporary files
beside the targets, flushed to disk, renamed into place; the ones already
in place removed again if a later one fails). The work (the simulated
searches' grid steps) is estimated and checked against the table's
``prescribe_steps`` before any is done.

A prescription is *unreliable* (:attr:`Prescription.reliable` False; the
text prints an ``UNRELIABLE:`` line, the JSON ``"reliable": false``, the
report a banner) when the recording, its fit, the predictions or their
intervals carry any warning, when an interval could not be computed, or
when a prescribed N (the chosen N of ``--percent-1rm``, every N of
``--reps``) is a set longer than 2.5 times the MVC (extrapolation; such
rows are marked ``*``). The exit code stays 0 unless ``--strict`` is
given, then an unreliable prescription exits with :data:`EXIT_UNRELIABLE`
(3) after its outputs are written.
"""

import math
from dataclasses import dataclass, field

from nrm.experiments.uncertainty import CONSERVATIVE_LABEL, CONSERVATIVE_NOTE
from nrm.formulas.analytic import closed_form_nrm
from nrm.formulas.population import (
    INTENDED_MAX_REPS, population_loads, population_reps,
)
from nrm.limits import is_number, is_whole, limit

#: Largest N of a table or of the --percent-1rm search (the table's entry).
MAX_REPS = int(limit("prescribe_max_reps").hi)
#: At most this many rows in one table (the table's entry).
MAX_ROWS = int(limit("prescribe_rows").hi)
#: --percent-1rm: rows on each side of the chosen N.
SPAN = 2
#: Simulated searches per row with an MVC fit: the estimate and the
#: linearised interval's 8 (nrm.experiments.uncertainty).
SEARCHES_WITH_FIT = 9
METHODS = ("both", "closed-form", "simulate")
#: What every interval leaves out (the paper's Table 1: predicted against
#: measured 10-RM, mean absolute difference 25 %, median 17 %).
MODEL_NOTE = ("the 95 % intervals and the " + CONSERVATIVE_LABEL + " cover the uncertainty "
              "of the MVC fit only, not that of the model: the seed paper's predicted 10-RM "
              "differed from the measured one by 25 % on average (median 17 %); it is not a "
              "safety margin: start below it and adjust by observation")
#: The seed paper's mean absolute error of the predicted 10-RM (Table 1):
#: the recommended starting load lies this fraction below the lower bound.
MODEL_ERROR = 0.25
#: Exit code of ``nrm prescribe --strict`` for an unreliable prescription.
EXIT_UNRELIABLE = 3
#: The population formulas are for comparison, not alternatives.
POPULATION_NOTE = ("Epley, Brzycki and Mayhew et al. are population averages (free-weight "
                   "sets of healthy, mostly young people), anchored at this patient's "
                   "individual 1-RM: they show what the usual tables would give for the same "
                   "1-RM, for comparison; they are not alternative prescriptions")
#: Longest --patient-id.
PATIENT_ID_MAX = 64


@dataclass(frozen=True)
class PrescriptionRow:
    """One N of the table (loads in kg; None where not computed/defined).

    Attributes
    ----------
    reps : int
    closed_form_kg, simulated_kg : float or None
        Individual N-RM by eq. (21) / by the simulation [kg].
    closed_form_kg_ci, simulated_kg_ci : list of two float or None
        Their 95 % intervals [kg] (only with a fit).
    conservative_kg : float or None
        The lower 95 % bound [kg], the lower end of the interval(s), from the
        fit's uncertainty only (only with a fit; not a safety margin).
    percent_1rm : float
        The anchor method's N-RM in percent of its 1-RM.
    epley_kg, brzycki_kg, mayhew_kg : float or None
        The population formulas' N-RM at the individual 1-RM [kg].
    extrapolated : bool
        The set (N 2 pi / Omega [s]) lasts more than
        :data:`nrm.prediction.EXTRAPOLATION_FACTOR` times the MVC: the
        fatigue model is extrapolated (marked ``*``).
    intervals_valid : bool or None
        Whether the intervals could be computed (None without a fit).
    """

    reps: int
    closed_form_kg: float | None
    simulated_kg: float | None
    closed_form_kg_ci: list | None
    simulated_kg_ci: list | None
    conservative_kg: float | None
    percent_1rm: float
    epley_kg: float | None
    brzycki_kg: float | None
    mayhew_kg: float | None
    extrapolated: bool = False
    intervals_valid: bool | None = None

    def as_dict(self):
        return {"reps": self.reps, "closed_form_kg": self.closed_form_kg,
                "simulated_kg": self.simulated_kg,
                "closed_form_kg_ci": self.closed_form_kg_ci,
                "simulated_kg_ci": self.simulated_kg_ci,
                "conservative_kg": self.conservative_kg, "percent_1rm": self.percent_1rm,
                "epley_kg": self.epley_kg, "brzycki_kg": self.brzycki_kg,
                "mayhew_kg": self.mayhew_kg, "extrapolated": self.extrapolated,
                "intervals_valid": self.intervals_valid}


@dataclass(frozen=True)
class Prescription:
    """A load table for one patient.

    Attributes
    ----------
    subject : nrm.subject.Subject
    method : {"both", "closed-form", "simulate"}
    anchor : {"simulate", "closed-form"}
        The method whose 1-RM anchors the percentages and the population
        formulas (the simulation unless only the closed form was asked).
    one_rm_kg : float
        The individual 1-RM by the anchor method [kg].
    rows : list of PrescriptionRow
    curve : list of (int, float or None, float or None)
        (N, closed-form kg, simulated kg) for N = 1 .. the plot's range; the
        simulated N-RM only at N = 1 and the rows' N (taken from them, not
        searched again), None elsewhere.
    target_percent : float or None
        ``--percent-1rm``'s P, or None.
    population_reps : dict or None
        With a target: the N each population formula gives for it
        (``{"epley": N, "brzycki": N, "mayhew": N}``, real numbers, None
        where undefined), :func:`nrm.formulas.population.population_reps`.
    chosen_reps : int or None
        The N whose N-RM is closest to P % of the 1-RM.
    fit : nrm.experiments.mvc.MvcFit or None
        The MVC fit theta came from (intervals only with it).
    warnings, notes : list of str
        Warnings: the recording's (``recording_warnings``), the fit's, the
        predictions' and the intervals' (extrapolation is no warning but a
        row mark and a note).
    population_reps : dict or None
    mvc_duration : float
        The MVC contraction the extrapolation limit refers to [s].
    rep_time : float
        One repetition, 2 pi / Omega [s].
    """

    subject: object
    method: str
    anchor: str
    one_rm_kg: float
    rows: list
    curve: list
    target_percent: float | None
    chosen_reps: int | None
    fit: object = None
    warnings: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    population_reps: dict | None = None
    mvc_duration: float = 20.0
    rep_time: float = 4.0
    weight_step: float | None = None

    @property
    def extrapolation_reps(self):
        """The N beyond which a set lasts more than EXTRAPOLATION_FACTOR times
        the MVC (a real number: sets of more repetitions are extrapolated)."""
        from nrm.prediction import EXTRAPOLATION_FACTOR
        return EXTRAPOLATION_FACTOR * self.mvc_duration / self.rep_time

    @property
    def prescribed_rows(self):
        """The rows asked for: the chosen N of a target, else every row."""
        if self.chosen_reps is not None:
            return [r for r in self.rows if r.reps == self.chosen_reps]
        return list(self.rows)

    @property
    def unreliable_reasons(self):
        """Why the prescription is unreliable (empty: it is not)."""
        from nrm.prediction import EXTRAPOLATION_FACTOR
        why = []
        if self.warnings:
            from nrm.frontends.mvc_options import warning_names
            why.append(f"{len(self.warnings)} warning(s): {warning_names(self.warnings)}")
        invalid = [r.reps for r in self.rows if r.intervals_valid is False]
        if invalid:
            why.append("no valid 95 % interval for N = " + ", ".join(map(str, invalid)))
        far = [r.reps for r in self.prescribed_rows if r.extrapolated]
        if far:
            why.append(f"N = {_reps_text(far)} extrapolate the fatigue model (sets longer "
                       f"than {EXTRAPOLATION_FACTOR:g} times the {self.mvc_duration:.1f} s MVC)")
        return why

    @property
    def reliable(self):
        """True when no warning, every interval valid and no prescribed N
        extrapolated (:attr:`unreliable_reasons`)."""
        return not self.unreliable_reasons

    def plate_loads(self):
        """With ``weight_step``: each prescribed N's N-RM (the anchor
        method's) rounded down to a multiple of the step [kg], never above
        the predicted maximum (``{N: kg}``, None where there is no N-RM);
        else None."""
        if not self.weight_step:
            return None
        return {r.reps: None if _own(self, r) is None else _down(_own(self, r), self.weight_step)
                for r in self.prescribed_rows}

    def recommendation(self):
        """The recommended starting load for the prescribed N, as a dict.

        ``start_kg`` [kg] lies :data:`MODEL_ERROR` (the seed paper's mean
        error, 25 %) below the lower 95 % bound of the prescribed N (the
        lowest of a range: the longest set), or below the anchor method's
        N-RM without a fit; ``text`` says so in one sentence.
        """
        rows = self.prescribed_rows
        reps = [r.reps for r in rows]
        low = [r for r in rows if r.conservative_kg is not None]
        if low:
            row = min(low, key=lambda r: r.conservative_kg)
            basis_kg, basis = row.conservative_kg, "lower 95 % bound"
        else:
            row = min(rows, key=lambda r: _own(self, r))
            basis_kg, basis = _own(self, row), "predicted N-RM"
        step = self.weight_step or 0.5
        # Down to the machine's plates (0.5 kg without --weight-step); the
        # small tolerance keeps 20.0 kg from becoming 19.5 by rounding error.
        target = basis_kg * (1.0 - MODEL_ERROR)
        start = _down(target, step)
        sets = (f"{reps[0]}-repetition sets" if len(reps) == 1
                else f"sets of {reps[0]}-{reps[-1]} repetitions")
        of = f"the {row.reps}-RM's {basis}" if len(reps) > 1 else f"the {basis}"
        paper = ("the model's predicted 10-RM differed from the measured one by 25 % on "
                 "average (median 17 %) in the seed paper")
        missing = "theta given directly" if self.fit is None else "none could be computed"
        why = (f"that bound covers only the recording's noise, while {paper}"
               if basis == "lower 95 % bound"
               else f"there is no interval ({missing}), and {paper}")
        below = f"{100 * MODEL_ERROR:.0f} % below {of} ({basis_kg:.1f} kg)"
        if self.weight_step and start <= 0:
            head = (f"No load on the machine's {step:g} kg steps fits the {sets}: "
                    f"{below} is {target:.1f} kg, less than one step")
        elif self.weight_step:
            head = (f"Start the {sets} at about {start:g} kg: {below} is {target:.1f} kg, "
                    f"rounded down to the machine's {step:g} kg steps")
        else:
            head = f"Start the {sets} at about {start:.1f} kg, {below}"
        text = (f"{head}: {why}; raise the load step by step while the "
                f"patient completes the {reps[-1]} repetitions with ease.")
        if not self.reliable:
            text = "The prediction is unreliable (see the reasons); if used at all: " + \
                text[0].lower() + text[1:]
        return {"reps": reps, "start_kg": start, "weight_step_kg": self.weight_step,
                "basis": basis, "basis_kg": basis_kg,
                "basis_reps": row.reps, "model_error": MODEL_ERROR, "text": text}

    def as_dict(self):
        s = self.subject
        return {"subject": {"M_max": s.M_max, "T_s": s.T_s, "fit_min": s.fit_min,
                            "T_fat": s.T_fat, "shoulder_height": s.shoulder_height,
                            "body_mass": s.body_mass},
                "method": self.method, "anchor": self.anchor, "one_rm_kg": self.one_rm_kg,
                "target_percent_1rm": self.target_percent, "chosen_reps": self.chosen_reps,
                "population_reps": None if self.population_reps is None
                else dict(self.population_reps),
                "rows": [r.as_dict() for r in self.rows],
                "conservative_note": f"conservative_kg is the {CONSERVATIVE_LABEL}: "
                + CONSERVATIVE_NOTE,
                "fit": None if self.fit is None else self.fit.as_dict(),
                "warnings": list(self.warnings), "notes": list(self.notes),
                "reliable": self.reliable, "unreliable_reasons": self.unreliable_reasons,
                "plate_loads_kg": None if self.plate_loads() is None
                else {str(k): v for k, v in self.plate_loads().items()},
                "mvc_duration_s": self.mvc_duration,
                "extrapolation_reps": self.extrapolation_reps,
                "recommendation": self.recommendation()}


def _down(kg, step):
    """``kg`` rounded down to a multiple of ``step`` [kg] (0.1 kg steps print 0.3)."""
    return max(0.0, round(math.floor(kg / step + 1e-9) * step, 9))


def _own(rx, row):
    return row.simulated_kg if rx.anchor == "simulate" else row.closed_form_kg


def _reps_text(reps):
    """[15, 16, 17] -> '15-17'; [4, 6] -> '4, 6'."""
    reps = sorted(reps)
    if len(reps) > 1 and reps == list(range(reps[0], reps[-1] + 1)):
        return f"{reps[0]}-{reps[-1]}"
    return ", ".join(map(str, reps))


def _anchor_nrm(subject, reps, anchor, fit_tilde, session):
    if anchor == "closed-form":
        return closed_form_nrm(subject, reps, fit_tilde=fit_tilde).load_kg
    from nrm.experiments.repetition_maximum import simulated_nrm
    start = max(closed_form_nrm(subject, reps).load_kg, 0.0)
    return simulated_nrm(subject, reps, start_kg=start, session=session).load_kg


def work_steps(subject, reps=None, method="both", fit=None, percent=False):
    """Estimated grid steps of the simulated N-RM searches of :func:`prescribe`.

    Each search counts as one inverse run over its N (``subject.simulation_steps``,
    as the table's ``simulation_steps`` and ``curve_steps`` count): the 1-RM,
    one search per row, or :data:`SEARCHES_WITH_FIT` with an MVC fit (the
    linearised interval); for ``percent`` the bisection's searches (at most
    ``ceil(log2(MAX_REPS)) + 1``) and ``2 SPAN + 1`` rows, each counted at
    N = :data:`MAX_REPS` (the chosen N is not known before). 0 for the
    closed form alone.
    """
    if method == "closed-form":
        return 0
    per_row = SEARCHES_WITH_FIT if fit is not None else 1
    steps = subject.simulation_steps(1)
    if percent:
        bisection = math.ceil(math.log2(MAX_REPS)) + 1
        steps += (bisection + (2 * SPAN + 1) * per_row) * subject.simulation_steps(MAX_REPS)
    else:
        steps += per_row * sum(subject.simulation_steps(n) for n in reps)
    return int(steps)


def _check_reps_list(reps):
    """``reps`` (one whole number or a sequence of them) as a list of int."""
    allowed = (f"whole numbers 1..{MAX_REPS}, one or a sequence of at most {MAX_ROWS} "
               "(prescribe_max_reps, prescribe_rows)")
    if is_number(reps) or isinstance(reps, bool):
        reps = [reps]
    try:
        values = list(reps)
    except TypeError:
        raise ValueError(f"reps = {reps!r} is not a whole number or a sequence of them; "
                         f"allowed: {allowed}") from None
    for n in values:
        if not is_whole(n):
            raise ValueError(f"reps: {n!r} is not a whole number; allowed: {allowed}")
        if not 1 <= n <= MAX_REPS:
            raise ValueError(f"reps: {int(n)} is out of range; allowed: {allowed}")
    if not 1 <= len(values) <= MAX_ROWS:
        raise ValueError(f"reps: {len(values)} values given; allowed: {allowed}")
    return [int(n) for n in values]


def prescribe(subject, reps=None, percent_1rm=None, method="both", fit=None,
              fit_tilde="fit_min", mvc_duration=20.0, session=None, recording_warnings=(),
              recording_notes=(), weight_step=None):
    """The load table for ``subject``.

    Parameters
    ----------
    subject : nrm.subject.Subject
        The patient (with theta = ``fit.theta`` when ``fit`` is given).
    reps : int or sequence of int, optional
        The N of the table (each 1 .. ``prescribe_max_reps`` = 100, at most
        ``prescribe_rows`` = 40 of them); one int is one row.
    percent_1rm : float, optional
        Instead of ``reps``: P in (0, 100] [%]; the table is the N whose
        individual N-RM is closest to P % of the individual 1-RM, and the two
        N on either side.
    method : {"both", "closed-form", "simulate"}
        Which individual N-RMs to compute; the simulated 1-RM anchors the
        table unless only the closed form is asked.
    fit : nrm.experiments.mvc.MvcFit, optional
        With it, every row gets 95 % intervals and a lower 95 % bound.
    fit_tilde, mvc_duration, session :
        As for :func:`nrm.prediction.predict`. Rows whose set lasts more than
        ``EXTRAPOLATION_FACTOR`` (2.5) times ``mvc_duration`` [s] are marked
        extrapolated and explained in one note (not a warning per row).
    recording_warnings : sequence of str
        The warnings of the recording the fit came from (detection,
        plausibility, model adequacy), listed first among the warnings.
    recording_notes : sequence of str
        The recording's notes (dropped lines, removed artefacts, a declared
        filter): listed first among the notes; they do not make the
        prescription unreliable.
    weight_step : float, optional
        The machine's load step [kg] (table entry ``weight_step``): the
        recommended starting load is rounded down to it (default 0.5 kg).

    Returns
    -------
    Prescription

    Raises
    ------
    ValueError
        Bad arguments, or more work than the table's ``prescribe_steps``
        (:func:`work_steps`), before any search.
    """
    from nrm.prediction import EXTRAPOLATION_TEXT, predict

    if method not in METHODS:
        raise ValueError(f"method = {method!r} is unknown; allowed: {', '.join(METHODS)}")
    if (reps is None) == (percent_1rm is None):
        raise ValueError("give either reps or percent_1rm")
    if percent_1rm is not None:
        percent_1rm = limit("percent_1rm").check(percent_1rm)
    else:
        reps = _check_reps_list(reps)
    steps = work_steps(subject, reps, method, fit, percent=percent_1rm is not None)
    most = limit("prescribe_steps").hi
    if steps > most:
        what = (f"--percent-1rm {percent_1rm:g}" if percent_1rm is not None
                else f"reps {min(reps)}..{max(reps)} ({len(reps)} rows)")
        raise ValueError(f"nrm prescribe: {what} for this subject gives {steps} grid steps of "
                         f"simulation; allowed: at most {most} (prescribe_steps)")
    anchor = "closed-form" if method == "closed-form" else "simulate"
    one_rm = _anchor_nrm(subject, 1, anchor, fit_tilde, session)
    if not one_rm > 0:
        raise ValueError(f"the individual 1-RM is {one_rm:.2f} kg: the subject cannot lift "
                         "the device once, no load can be prescribed")
    chosen, pop_reps = None, None
    if percent_1rm is not None:
        p = percent_1rm
        chosen = _closest_reps(p, lambda n: 100.0 * _anchor_nrm(subject, n, anchor, fit_tilde,
                                                                session) / one_rm)
        reps = list(range(max(1, chosen - SPAN), min(chosen + SPAN, MAX_REPS) + 1))
        pop_reps = population_reps(p / 100.0)

    if weight_step is not None:
        weight_step = limit("weight_step").check(weight_step, "weight_step")
    rows = []
    warnings = list(recording_warnings)
    for n in reps:
        pr = predict(subject, n, method=method, mvc_duration=mvc_duration,
                     fit_tilde=fit_tilde, session=session, fit=fit)
        far = False
        for w in pr.warnings:
            if EXTRAPOLATION_TEXT in w:     # a row mark and one note instead
                far = True
            elif w not in warnings:
                warnings.append(w)
        own = pr.simulated_kg if anchor == "simulate" else pr.closed_form_kg
        pop = population_loads(one_rm, n)
        rows.append(PrescriptionRow(n, pr.closed_form_kg, pr.simulated_kg,
                                    pr.closed_form_kg_ci, pr.simulated_kg_ci,
                                    pr.conservative_kg, 100.0 * own / one_rm,
                                    pop["epley"], pop["brzycki"], pop["mayhew"],
                                    extrapolated=far,
                                    intervals_valid=None if pr.uncertainty is None
                                    else bool(pr.uncertainty.valid)))
    rep_time = 2.0 * math.pi / subject.fmu_parameters()["Omega"]
    notes = []
    if any(r.extrapolated for r in rows):
        notes.append(extrapolation_note(subject, rows, mvc_duration, rep_time, fit_tilde,
                                        given=fit is None))
    if max(reps) > INTENDED_MAX_REPS:
        notes.append(f"Epley, Brzycki and Mayhew et al. are meant for sets of up to about "
                     f"{INTENDED_MAX_REPS} repetitions; beyond that they extrapolate")
    if fit is None:
        notes.append("no interval and no lower 95 % bound: theta was given directly; fit "
                     "an MVC recording (--mvc) to get them")
    notes.append(POPULATION_NOTE)
    notes.append(MODEL_NOTE)
    notes = list(recording_notes) + notes

    curve = _relation_curve(subject, rows, reps, method, anchor, one_rm, fit_tilde)
    return Prescription(subject, method, anchor, one_rm, rows, curve,
                        None if percent_1rm is None else float(percent_1rm), chosen,
                        fit, warnings, notes, pop_reps, float(mvc_duration), rep_time,
                        weight_step)


def _relation_curve(subject, rows, reps, method, anchor, one_rm, fit_tilde):
    """(N, closed-form kg, simulated kg) of the relation plot (simulated: the rows')."""
    simulated = {r.reps: r.simulated_kg for r in rows}
    if anchor == "simulate":
        simulated.setdefault(1, one_rm)
    curve = []
    for n in range(1, max(12, max(reps) + SPAN) + 1):
        cf = closed_form_nrm(subject, n, fit_tilde=fit_tilde).load_kg \
            if method != "simulate" else None
        sim = simulated.get(n) if method != "closed-form" else None
        curve.append((n, cf, sim))
    return curve


def extrapolation_note(subject, rows, mvc_duration, rep_time, fit_tilde="fit_min",
                       given=False):
    """One note on the rows marked ``*``: why their N-RM is extrapolated and
    why the table flattens there (the fatigue model's floor fit_min)."""
    from nrm.prediction import EXTRAPOLATION_FACTOR
    far = [r.reps for r in rows if r.extrapolated]
    longest = EXTRAPOLATION_FACTOR * mvc_duration
    floor = closed_form_nrm(subject, MAX_REPS, fit_tilde=fit_tilde).load_kg
    mvc = (f"the {mvc_duration:.1f} s MVC" if not given
           else f"the {mvc_duration:g} s MVC assumed (theta given directly)")
    need = max(far) * rep_time / EXTRAPOLATION_FACTOR
    return (f"* N = {_reps_text(far)}: sets of {min(far) * rep_time:.0f} s and more, longer "
            f"than {EXTRAPOLATION_FACTOR:g} times {mvc} ({longest:.0f} s), so their N-RM "
            "is an extrapolation of the fatigue model beyond what the recording shows. "
            f"Within a few T_fat (T_fat = {subject.T_fat:.2f} s) the model's fitness falls "
            f"to its floor fit_min = {subject.fit_min:.3f}; from there on a longer set "
            "barely lowers the load, so the individual relation flattens (eq. 21 gives "
            f"{floor:.1f} kg even at N = {MAX_REPS}): these rows are the model's floor, not "
            f"a measured endurance. To prescribe them, record an MVC of at least "
            f"{need:.0f} s")


def _closest_reps(p, percent):
    """The N in 1..MAX_REPS whose ``percent(N)`` (falling with N) is closest
    to ``p``, by bisection; ValueError when even MAX_REPS stays above ``p``."""
    cache = {1: 100.0}

    def at(n):
        if n not in cache:
            cache[n] = percent(n)
        return cache[n]

    if at(MAX_REPS) >= p:
        raise ValueError(f"percent_1rm = {p:g} is below this patient's individual relation: "
                         f"even {MAX_REPS} repetitions need {at(MAX_REPS):.1f} % of the 1-RM; "
                         f"allowed: at least {at(MAX_REPS):.1f} %, or give the repetitions")
    lo, hi = 1, MAX_REPS                # at(lo) >= p > at(hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if at(mid) >= p:
            lo = mid
        else:
            hi = mid
    return lo if abs(at(lo) - p) <= abs(at(hi) - p) else hi


# --- command line -------------------------------------------------------------------


@dataclass(frozen=True)
class MvcSource:
    """What ``--mvc`` gives: the fit, the raw recording (time [s], moment
    [N.m]) of the first trial, its detected contraction window
    ``(onset_s, release_s)`` in the recording's time or None, the duration
    of the fitted part [s], the baseline offset removed before the fit
    [N.m], the warnings, and the whole result (``RecordingFit`` or
    ``TrialsFit``) with the file names."""

    fit: object
    recording: object
    window: tuple | None
    duration_s: float
    baseline: float = 0.0
    warnings: list = field(default_factory=list)
    result: object = None
    files: tuple = ()
    notes: list = field(default_factory=list)

    @property
    def trials(self):
        """Each trial's ``RecordingFit`` (one for a single recording)."""
        if self.result is None:
            return ()
        return tuple(getattr(self.result, "trials", None) or (self.result,))
