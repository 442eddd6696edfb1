"""The one-page patient report of ``nrm prescribe -o report.html`` and its
figures (matplotlib, Agg backend, PNG).

The report is one self-contained HTML file: no scripts, no fonts, style
sheets or images from elsewhere; the figures are embedded as base64 PNG
data URIs, and a print style sheet fits it on one A4 page.
"""

import base64
import html
import io
import math
from datetime import timezone

import numpy as np

from nrm.formulas.population import FORMULAS, LABELS
from nrm.frontends.plots import mark_artefacts, pyplot
from nrm.prediction import EXTRAPOLATION_FACTOR


def _png(fig):
    """The figure as PNG bytes; the figure is closed whatever happens."""
    try:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        return buf.getvalue()
    finally:
        pyplot().close(fig)


def anchor_caption(rx):
    """What the population curves are anchored at, and what they give at N = 1."""
    which = "simulated" if rx.anchor == "simulate" else "closed-form"
    at_one = ", ".join(f"{LABELS[k].split(' ')[0]} {100 * f(1.0):.1f} %"
                       for k, (f, _, _) in FORMULAS.items())
    return (f"population formulas anchored at the {which} 1-RM {rx.one_rm_kg:.1f} kg; "
            f"at N = 1 they give {at_one} of it")


def relation_png(rx, size=(6.4, 3.6)):
    """PNG bytes of :func:`relation_figure` (the figure is closed)."""
    return _png(relation_figure(rx, size))


def relation_figure(rx, size=(6.4, 3.6)):
    """A matplotlib figure: the individual N-RM [kg] against N, the table's loads with
    their intervals, and the population formulas anchored at the individual
    1-RM (Epley, Brzycki, Mayhew et al.), with the target N labelled and
    the N beyond the extrapolation limit (sets longer than 2.5 times the
    MVC) shaded.

    Parameters
    ----------
    rx : nrm.frontends.prescribe.Prescription
    size : (float, float)
        Figure size [inch].

    Returns
    -------
    matplotlib.figure.Figure
        The caller closes it (:func:`relation_png` does).
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=size)
    try:
        _draw_relation(ax, rx)
    except BaseException:
        plt.close(fig)
        raise
    fig.tight_layout()
    return fig


def _draw_relation(ax, rx):
    from matplotlib.ticker import MaxNLocator
    reps = np.array([c[0] for c in rx.curve])
    if rx.curve[0][1] is not None:
        ax.plot(reps, [c[1] for c in rx.curve], "o-", ms=3, lw=1, color="C0",
                label="individual, closed form eq. (21)")
    sim = [(c[0], c[2]) for c in rx.curve if c[2] is not None]
    if sim:     # the 1-RM and the table's rows (not searched again for the plot)
        # Lines only between consecutive N: no straight line across N not computed.
        runs, run = [], [sim[0]]
        for a in sim[1:]:
            if a[0] == run[-1][0] + 1:
                run.append(a)
            else:
                runs.append(run)
                run = [a]
        runs.append(run)
        for i, run in enumerate(runs):
            ax.plot([c[0] for c in run], [c[1] for c in run], "s-", ms=3.5, lw=1, mfc="none",
                    color="C2", label="individual, simulation (FMU)" if i == 0 else None)
    n = np.linspace(1.0, reps[-1], 300)
    styles = {"epley": ("C1", "--"), "brzycki": ("C4", "-."), "mayhew": ("C3", ":")}
    for name, (f, lo, hi) in FORMULAS.items():
        m = n[n < hi] if hi is not None else n
        color, ls = styles[name]
        ax.plot(m, rx.one_rm_kg * f(m), color=color, ls=ls, lw=1.5,
                label=f"{LABELS[name]} (population)", gid=name)
    rows = [r for r in rx.rows if r.conservative_kg is not None]
    if rows:
        ax.plot([r.reps for r in rows], [r.conservative_kg for r in rows], "v", color="k",
                ms=5, label="lower 95 % bound (fit uncertainty only)")
    right = reps[-1] + 0.5
    ax.set_xlim(0.5, right)
    limit = rx.extrapolation_reps
    if limit < right:
        ax.axvspan(max(limit, 0.5), right, color="0.5", alpha=0.18, lw=0, gid="extrapolated",
                   label=f"extrapolated: sets > {EXTRAPOLATION_FACTOR:g} x the {rx.mvc_duration:.0f} s MVC")
    if rx.chosen_reps is not None:
        ax.axvline(rx.chosen_reps, color="0.35", lw=0.9, ls="-", gid="target")
        ax.annotate(f"N = {rx.chosen_reps}\n({rx.target_percent:g} % of 1-RM)",
                    xy=(rx.chosen_reps, 0.5), xycoords=("data", "axes fraction"),
                    xytext=(3, 0), textcoords="offset points", fontsize=7, color="0.2",
                    bbox=dict(boxstyle="square,pad=0.15", fc="white", ec="none", alpha=0.8))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=3))
    ax.set_xlabel("repetitions N")
    ax.set_ylabel("N-RM [kg]")
    ax.set_title("Load-repetition relation; " + anchor_caption(rx).replace(
        "; at N = 1", ";\nat N = 1"), fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.5, loc="upper right")


def trials_png(trials, fit, average=None, size=(6.4, 2.8)):
    """PNG bytes of :func:`trials_figure` (the figure is closed)."""
    return _png(trials_figure(trials, fit, average, size))


def trials_figure(trials, fit, average=None, size=(6.4, 2.8)):
    """A matplotlib figure: every trial's fitted contraction (time since its
    onset [s], moment with its baseline removed [N.m]; line gid ``trial1``,
    ``trial2``, ...), the onset-aligned average curve if given, and the joint
    fit (eq. 13 or the exact lag, by ``fit.model``).

    Parameters
    ----------
    trials : sequence of nrm.experiments.recording.RecordingFit
    fit : nrm.experiments.mvc.MvcFit
        The joint fit.
    average : nrm.experiments.mvc.MvcRecording, optional
    size : (float, float)
        Figure size [inch].

    Returns
    -------
    matplotlib.figure.Figure
        The caller closes it (:func:`trials_png` does).
    """
    from nrm.formulas.analytic import mvc_moment, mvc_moment_exact_lag
    plt = pyplot()
    fig, ax = plt.subplots(figsize=size)
    try:
        end = 0.0
        for i, t in enumerate(trials, 1):
            rec = t.detection.recording
            ax.plot(rec.time, rec.moment, ".", ms=1.2, color=f"C{(i - 1) % 10}", alpha=0.5,
                    label=f"trial {i}", gid=f"trial{i}")
            end = max(end, float(rec.time[-1]))
        if average is not None:
            ax.plot(average.time, average.moment, color="k", lw=0.9,
                    label="average (onset-aligned)", gid="average")
        t = np.linspace(0.0, end, 800)
        curve = mvc_moment if fit.model == "eq13" else mvc_moment_exact_lag
        ax.plot(t, curve(t, *fit.theta), "C3", lw=1.8, gid="fit",
                label=f"joint fit ({'eq. 13' if fit.model == 'eq13' else 'exact sensor lag'})")
        ax.set_xlabel("time since the onset [s]")
        ax.set_ylabel("moment - baseline [N.m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left", ncol=2)
        fig.tight_layout()
    except BaseException:
        plt.close(fig)
        raise
    return fig


def recording_png(recording, fit, window=None, baseline=0.0, size=(6.4, 2.8),
                  artefacts=None):
    """PNG bytes: the raw MVC moment [N.m] over time [s], the detected
    contraction window ``(onset_s, release_s)`` if given, and the fitted
    curve (eq. 13 or the exact lag, by ``fit.model``) from the onset on,
    raised by the removed ``baseline`` offset [N.m] to the raw scale; the
    ``artefacts`` (spikes, dropouts, clipping) marked when given."""
    from nrm.formulas.analytic import mvc_moment, mvc_moment_exact_lag
    plt = pyplot()
    fig, ax = plt.subplots(figsize=size)
    ax.plot(recording.time, recording.moment, ".", ms=1.5, color="0.55", label="recording")
    mark_artefacts(ax, recording.time, recording.moment, artefacts, baseline + fit.M_max)
    onset, release = (0.0, float(recording.time[-1])) if window is None else window
    if window is not None:
        ax.axvspan(onset, release, color="C0", alpha=0.08, label="detected contraction")
    t = np.linspace(0.0, release - onset, 800)
    curve = mvc_moment if fit.model == "eq13" else mvc_moment_exact_lag
    ax.plot(onset + t, baseline + curve(t, *fit.theta), "C3", lw=1.8,
            label=f"fit ({'eq. 13' if fit.model == 'eq13' else 'exact sensor lag'})")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("moment [N.m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower center")     # the release stays visible on the right
    fig.tight_layout()
    return _png(fig)


def _img(png, alt):
    data = base64.b64encode(png).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{html.escape(alt)}">'


def _kg(x):
    return "&ndash;" if x is None else f"{x:.1f}"


def _ci(ci):
    """An interval cell's text; the CSS keeps it on one line (class ci)."""
    return "&ndash;" if ci is None else f"{ci[0]:.1f}&ndash;{ci[1]:.1f}"


CSS = """
body { font-family: sans-serif; font-size: 10pt; margin: 1.5em auto; max-width: 48em;
       color: #111; }
h1 { font-size: 15pt; margin: 0 0 0.2em 0; }
h2 { font-size: 11pt; margin: 0.9em 0 0.3em 0; border-bottom: 1px solid #999; }
table { border-collapse: collapse; margin: 0.2em 0; }
th, td { padding: 0.1em 0.5em; text-align: right; border-bottom: 1px solid #ddd; }
td.ci { white-space: nowrap; }
th { background: #eee; }
td.name, th.name { text-align: left; }
tr.chosen td { font-weight: bold; background: #fff6d5; }
.meta { color: #444; font-size: 9pt; }
.warn { color: #8a1c00; }
.caveat { border-left: 3px solid #8a1c00; padding-left: 0.5em; }
.banner { border: 3px solid #b00000; color: #b00000; padding: 0.4em 0.6em; margin: 0.5em 0;
          font-weight: bold; }
.banner ul { margin: 0.2em 0 0 1.2em; padding: 0; font-weight: normal; }
.advice { border: 1px solid #555; padding: 0.3em 0.5em; font-size: 10.5pt; }
.ident { font-size: 11pt; margin: 0.2em 0; }
tr.chosen.unreliable td { background: none; text-decoration: underline wavy #b00000; }
tr.far td { color: #555; font-style: italic; }
img { max-width: 100%; height: auto; display: block; }
.figs { display: flex; gap: 0.5em; flex-wrap: wrap; }
.figs img { max-width: 49%; }
@page { size: A4; margin: 12mm; }
@media print {
  body { margin: 0; max-width: none; font-size: 8.5pt; }
  h2 { break-after: avoid; }
  table, img, ul { break-inside: avoid; }
  .figs img { max-width: 49%; }
}
"""


def patient_report_html(rx, recording=None, window=None, warnings=None, title=None,
                        baseline=0.0, patient_id=None, date=None, source=None):
    """The patient report as one self-contained HTML page.

    Parameters
    ----------
    rx : nrm.frontends.prescribe.Prescription
        The load table (and, in ``rx.fit``, the MVC fit if there was one).
    recording : nrm.experiments.mvc.MvcRecording, optional
        The raw recording (time [s], moment [N.m]); shown with the fit.
    window : (float, float), optional
        The detected contraction ``(onset_s, release_s)`` in the
        recording's time [s]; the fit's time origin is the onset.
    warnings : list of str, optional
        Default: the prescription's warnings (``rx.warnings``).
    title : str, optional
    baseline : float
        The sensor offset [N.m] removed before the fit (drawn back onto the
        raw recording); 0 without baseline detection.
    patient_id : str, optional
        Shown in the header.
    date : str, optional
        The assessment's ISO date (YYYY-MM-DD); default today.
    source : nrm.frontends.prescribe.MvcSource, optional
        The recording file(s) and every trial's detection; with several
        trials the figure shows all of them and the joint fit.

    Returns
    -------
    str
    """
    import datetime
    if warnings is None:
        warnings = list(rx.warnings)
    title = title or "Individual training load (N-repetition maximum)"
    date = date or datetime.date.today().isoformat()
    trials = () if source is None else source.trials
    files = () if source is None else source.files
    parts = _header(rx, title, patient_id, date, files)
    parts += _fit_section(rx, trials, window, baseline)
    parts.append(_figures(rx, trials, source, recording, window, baseline))
    parts.append("<h2>Warnings</h2>")
    if warnings:
        parts.append("<ul class=\"warn\">" + "".join(f"<li>{html.escape(w)}</li>"
                                                    for w in warnings) + "</ul>")
    else:
        parts.append("<p>None.</p>")
    parts += _prescription_section(rx)
    parts.append("</body>\n</html>\n")
    return "\n".join(parts)


def _header(rx, title, patient_id, date, files):
    """The page's head, its title, the patient line and, when unreliable, the banner."""
    import datetime

    from nrm import __version__
    esc, s = html.escape, rx.subject
    now = datetime.datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    page_title = " - ".join(x for x in (title, patient_id, date) if x)
    parts = [f"<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
             f"<title>{esc(page_title)}</title>\n<style>{CSS}</style>\n</head>\n<body>",
             f"<h1>{esc(title)}</h1>"]
    ident = [f"Patient: <b>{esc(patient_id)}</b>" if patient_id else "Patient: &ndash;",
             f"date: <b>{esc(date)}</b>"]
    if files:
        ident.append(("recording" if len(files) == 1 else f"{len(files)} recordings (trials)")
                     + ": " + ", ".join(f"<code>{esc(f)}</code>" for f in files))
    else:
        ident.append("no recording (parameters entered directly)")
    parts.append("<p class=\"ident\">" + "; ".join(ident) + "</p>")
    parts.append(f"<p class=\"meta\">nrm {esc(__version__)}, generated {esc(now)}. Sitting "
                 f"shoulder height h<sub>S</sub> = {s.shoulder_height:g} m, body mass "
                 f"m<sub>P</sub> = {s.body_mass:g} kg; lumbar extension, sinusoidal motion, "
                 f"{rx.rep_time:.3g} s per repetition.</p>")
    if not rx.reliable:
        parts.append("<div class=\"banner\">UNRELIABLE PREDICTION: do not use these loads "
                     "before the reasons below are resolved (check or repeat the recording; "
                     "for extrapolated N record a longer MVC). Reasons:<ul>"
                     + "".join(f"<li>{esc(r)}</li>" for r in rx.unreliable_reasons)
                     + ("<li>the warnings are listed below</li>" if rx.warnings else "")
                     + "</ul></div>")
    return parts


def _fit_section(rx, trials, window, baseline):
    """The MVC's parameters (with their 95 % intervals after a fit) and the trials."""
    esc, s, fit = html.escape, rx.subject, rx.fit
    parts = []
    parts.append("<h2>Isometric MVC and fitted parameters</h2>")
    names = (("M_max", "M<sub>max</sub>", "N&middot;m", 2), ("T_s", "T<sub>s</sub>", "s", 3),
             ("fit_min", "fit<sub>min</sub>", "", 3), ("T_fat", "T<sub>fat</sub>", "s", 2))
    head = "<tr><th class=\"name\">parameter</th><th>value</th><th>unit</th>"
    head += "<th>95 % interval</th></tr>" if fit is not None else "</tr>"
    rows = [head]
    for key, label, unit, d in names:
        value = getattr(s, key)
        row = f"<tr><td class=\"name\">{label}</td><td>{value:.{d}f}</td><td>{unit}</td>"
        if fit is not None:
            lo, hi = fit.ci95[key]
            row += f"<td class=\"ci\">{lo:.{d}f}&ndash;{hi:.{d}f}</td>"
        rows.append(row + "</tr>")
    parts.append("<table>" + "".join(rows) + "</table>")
    if fit is not None:
        kind = (f"Joint fit of {len(trials)} trials (shared parameters, each trial with its "
                "own onset and baseline)" if len(trials) > 1 else "Fit")
        detected = "" if window is None or len(trials) > 1 else (
            f" Detected contraction {window[0]:.2f}&ndash;{window[1]:.2f} s of the recording"
            f", baseline {baseline:.1f} N&middot;m removed.")
        parts.append(f"<p class=\"meta\">{kind}: {fit.n_samples} samples, model "
                     f"{esc(fit.model)}, residual RMS {fit.residual_rms:.2f} N&middot;m; "
                     f"extrapolation limit {EXTRAPOLATION_FACTOR * rx.mvc_duration:.0f} s ({EXTRAPOLATION_FACTOR:g} times the "
                     f"{rx.mvc_duration:.1f} s contraction), N &le; "
                     f"{math.floor(rx.extrapolation_reps)}.{detected}</p>")
    else:
        parts.append("<p class=\"meta\">Parameters entered directly (no recording): no "
                     "intervals and no lower 95 % bound.</p>")
    if len(trials) > 1:
        head = ("<tr><th>trial</th><th class=\"name\">file</th><th>onset [s]</th>"
                "<th>release [s]</th><th>contraction [s]</th><th>baseline [N&middot;m]</th>"
                "<th>noise SD [N&middot;m]</th><th>M<sub>max</sub></th>"
                "<th>fit<sub>min</sub></th><th>T<sub>fat</sub> [s]</th></tr>")
        body = []
        for i, t in enumerate(trials, 1):
            d = t.detection
            release = "end" if d.release is None else f"{d.release:.2f}"
            noise = "&ndash;" if d.noise is None else f"{d.noise:.2f}"
            body.append(f"<tr><td>{i}</td><td class=\"name\"><code>{esc(str(t.raw.source))}"
                        f"</code></td><td>{d.onset:.2f}</td><td>{release}</td>"
                        f"<td>{d.duration:.2f}</td>"
                        f"<td>{d.baseline if d.has_baseline else 0.0:.1f}</td><td>{noise}</td>"
                        f"<td>{t.fit.M_max:.1f}</td><td>{t.fit.fit_min:.3f}</td>"
                        f"<td>{t.fit.T_fat:.2f}</td></tr>")
        parts.append("<p class=\"meta\">Each trial detected and fitted alone:</p>"
                     "<table>" + head + "".join(body) + "</table>")

    return parts


def _figures(rx, trials, source, recording, window, baseline):
    """The recording (or the trials) with the fit, and the load-repetition relation."""
    fit = rx.fit
    figs = []
    if len(trials) > 1:
        figs.append(_img(trials_png(trials, fit, getattr(source.result, "average_recording",
                                                         None)),
                         f"the {len(trials)} MVC trials and the joint fit"))
    elif recording is not None and fit is not None:
        found = getattr(trials[0], "artefacts", None) if trials else None
        figs.append(_img(recording_png(recording, fit, window, baseline, artefacts=found),
                         "MVC recording and fit"))
    figs.append(_img(relation_png(rx), "load-repetition relation"))
    return "<div class=\"figs\">" + "".join(figs) + "</div>"



def _prescription_section(rx):
    """The recommendation, the target, the notes and the load table."""
    from nrm.experiments.uncertainty import CONSERVATIVE_LABEL, CONSERVATIVE_NOTE
    from nrm.frontends.prescribe import MODEL_NOTE, POPULATION_NOTE
    esc, fit = html.escape, rx.fit
    parts = []
    parts.append("<h2>Prescription (loads in kg)</h2>")
    parts.append(f"<p class=\"advice\">{esc(rx.recommendation()['text'])}</p>")
    which = "simulated" if rx.anchor == "simulate" else "closed-form"
    if rx.target_percent is not None:
        parts.append(f"<p>Target {rx.target_percent:g} % of the individual 1-RM "
                     f"({which}, {rx.one_rm_kg:.1f} kg): N = {rx.chosen_reps} (highlighted"
                     f"{'; unreliable' if not rx.reliable else ''}).</p>")
        if rx.population_reps is not None:
            given = ", ".join(f"{esc(LABELS[k])} N = "
                              f"{'&ndash;' if v is None else f'{v:.1f}'}"
                              for k, v in rx.population_reps.items())
            parts.append(f"<p>For the same {rx.target_percent:g} % the population formulas "
                         f"give: {given}.</p>")
    else:
        parts.append(f"<p>Individual 1-RM ({which}): {rx.one_rm_kg:.1f} kg.</p>")
    parts.append(f"<p>{esc(POPULATION_NOTE[0].upper() + POPULATION_NOTE[1:])}. The "
                 f"{esc(anchor_caption(rx))} (they describe sets to fatigue, not the 1-RM "
                 "test itself).</p>")
    if fit is not None:
        parts.append(f"<p class=\"caveat\">The {esc(CONSERVATIVE_LABEL)} is the lower end of "
                     "the 95 % interval (of the lower one when both methods are shown). "
                     f"{esc(CONSERVATIVE_NOTE[0].upper() + CONSERVATIVE_NOTE[1:])}.</p>")
    else:
        parts.append("<p class=\"caveat\">No interval: the parameters were entered directly. "
                     "The model's own error remains: in the seed paper the predicted 10-RM "
                     "differed from the measured one by 25 % on average (median 17 %); start "
                     "below the prediction and adjust to the patient.</p>")
    head = ("<tr><th>N</th><th>closed form</th><th>95 %</th><th>simulated</th><th>95 %</th>"
            f"<th>{esc(CONSERVATIVE_LABEL)}</th><th>% 1-RM</th><th>Epley</th><th>Brzycki</th>"
            "<th>Mayhew</th></tr>")
    body = []
    for r in rx.rows:
        cls = []
        if r.reps == rx.chosen_reps:
            cls.append("chosen")
            if not rx.reliable:
                cls.append("unreliable")
        if r.extrapolated:
            cls.append("far")
        attr = f" class=\"{' '.join(cls)}\"" if cls else ""
        n = f"{r.reps}*" if r.extrapolated else f"{r.reps}"
        ci = "<td class=\"ci\">"
        body.append(f"<tr{attr}><td>{n}</td><td>{_kg(r.closed_form_kg)}</td>"
                    f"{ci}{_ci(r.closed_form_kg_ci)}</td><td>{_kg(r.simulated_kg)}</td>"
                    f"{ci}{_ci(r.simulated_kg_ci)}</td><td>{_kg(r.conservative_kg)}</td>"
                    f"<td>{r.percent_1rm:.1f}</td><td>{_kg(r.epley_kg)}</td>"
                    f"<td>{_kg(r.brzycki_kg)}</td><td>{_kg(r.mayhew_kg)}</td></tr>")
    parts.append("<table>" + head + "".join(body) + "</table>")
    # The model-error and population notes stand above the table already.
    notes = [n for n in rx.notes if n not in (MODEL_NOTE, POPULATION_NOTE)]
    if notes:
        parts.append("<p>" + " ".join(esc(n[0].upper() + n[1:]) + "." for n in notes)
                     + "</p>")
    return parts
