"""Figures like the seed paper's Figures 3, 4 and 6 (matplotlib, PNG files)."""

import numpy as np

from nrm.formulas.analytic import mvc_moment


def pyplot():
    """matplotlib.pyplot with the Agg backend (files only, no window)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_mvc(recording, fit, path, title="Isometric MVC"):
    """Figure 3: MVC moment [N.m] over time [s] with the fitted curve.

    ``recording`` is an :class:`~nrm.experiments.mvc.MvcRecording` with its
    ``fit`` (the paper's figure), or a
    :class:`~nrm.experiments.recording.RecordingFit` /
    :class:`~nrm.experiments.trials.TrialsFit` (``fit`` None): then each
    recording on its own clock [s] with its baseline removed (the baseline
    level is given in the panel's title), the detected contraction (onset,
    release) shaded, the fit and M_max drawn, the legend outside the axes
    and, when the fit has warnings, a short note on the figure.
    """
    plt = pyplot()
    fig = mvc_figure(recording, fit, title)
    try:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    finally:
        plt.close(fig)


def mvc_figure(recording, fit, title="Isometric MVC"):
    """The figure of :func:`plot_mvc` (a matplotlib Figure, not saved)."""
    if hasattr(recording, "detection") or hasattr(recording, "trials"):
        return _recordings_figure(recording, title)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(recording.time, recording.moment, ".", ms=2, color="0.55", label="measured")
    t = np.linspace(0.0, recording.time[-1], 1000)
    ax.plot(t, _curve(fit)(t, *fit.theta), "C3", lw=2, label=_fit_label(fit))
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("moment M_meas [N.m]")
    ax.set_title(title)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    fig.tight_layout()
    return fig


def _fit_label(fit):
    name = "eq. (13)" if fit.model == "eq13" else "exact lag, eq. (12)"
    return (f"{name}: M_max = {fit.M_max:.1f} N.m, T_s = {fit.T_s:.3f} s,\n"
            f"fit_min = {fit.fit_min:.3f}, T_fat = {fit.T_fat:.2f} s")


def _curve(fit):
    from nrm.formulas.analytic import mvc_moment_exact_lag
    return mvc_moment if fit.model == "eq13" else mvc_moment_exact_lag


#: Warnings quoted on a figure: this many, each wrapped (never cut) at this width.
NOTE_WARNINGS, NOTE_CHARS = 3, 150


def warning_note(warnings, notes=()):
    """A short note for a figure: the number of warnings and the first few,
    each whole, wrapped into lines of at most :data:`NOTE_CHARS` characters,
    and the number of notes; None without either."""
    import textwrap
    warnings, notes = list(warnings), list(notes)
    if not warnings and not notes:
        return None
    lines = []
    if warnings:
        lines.append(f"{len(warnings)} warning(s), the prediction is unreliable "
                     "(see the text output):")
        for w in warnings[:NOTE_WARNINGS]:
            lines += textwrap.wrap(w, NOTE_CHARS, initial_indent="- ",
                                   subsequent_indent="  ")
        if len(warnings) > NOTE_WARNINGS:
            lines.append(f"- and {len(warnings) - NOTE_WARNINGS} more")
    if notes:
        lines.append(f"{len(notes)} note(s) (see the text output), e.g.: ")
        lines += textwrap.wrap(notes[0], NOTE_CHARS, initial_indent="- ",
                               subsequent_indent="  ")
    return "\n".join(lines)


def _s(x):
    """A time [s] with two decimals, never "-0.00"."""
    return f"{x:.2f}".replace("-0.00", "0.00")


def _recordings_figure(result, title):
    """Recording(s) with the baseline removed, the detected windows and the
    fit (one panel per trial); legend outside; a warning note."""
    plt = pyplot()
    trials = list(getattr(result, "trials", None) or [result])
    fit = result.fit
    note = warning_note(result.warnings, getattr(result, "notes", ()))
    reserve = 0.2 + 0.13 * note.count("\n") + 0.13 if note else 0.0   # [inch]
    height = 3.2 * len(trials) + 0.6 + reserve
    fig, axes = plt.subplots(len(trials), 1, figsize=(10, height), squeeze=False)
    for n, (ax, r) in enumerate(zip(axes[:, 0], trials), 1):
        raw, d = r.raw, r.detection
        base = d.baseline + d.drift * (raw.time - d.onset)
        y = raw.moment - base
        ax.plot(raw.time, y, ".", ms=2, color="0.55", label="recording, baseline removed")
        mark_artefacts(ax, raw.time, y, getattr(r, "artefacts", None), fit.M_max)
        end = d.release if d.release is not None else float(raw.time[-1])
        ax.axvspan(d.onset, end, color="C0", alpha=0.08, label="detected contraction")
        ax.axvline(d.onset, color="C0", lw=1, ls="--", label="onset")
        if d.release is not None:
            ax.axvline(d.release, color="C0", lw=1, ls=":", label="release")
        ax.axhline(0.0, color="C2", lw=1, label="baseline level")
        tc = np.linspace(0.0, d.duration, 800)
        ax.plot(d.onset + tc, _curve(fit)(tc, *fit.theta), "C3", lw=2,
                label=_fit_label(fit))
        ax.axhline(fit.M_max, color="C3", lw=0.8, ls="--", label="M_max")
        head = f"trial {n}: " if len(trials) > 1 else ""
        rel = "end" if d.release is None else f"{_s(d.release)} s"
        drift = f", drift {d.drift:.3g} N.m/s" if d.drift else ""
        base_text = (f"baseline {d.baseline:.2f} N.m{drift} removed" if d.has_baseline
                     else "no baseline")
        ax.set_title(f"{head}{title}: onset {_s(d.onset)} s, release {rel}; {base_text}",
                     fontsize=10)
        ax.set_ylabel("moment - baseline [N.m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0.0)
    axes[-1, 0].set_xlabel("time on the recording's clock [s]")
    fig.tight_layout(rect=(0, reserve / height, 1, 1))
    if note:
        fig.text(0.01, 0.01, note, fontsize=7, color="C3", va="bottom", ha="left",
                 wrap=True)
    return fig


def mark_artefacts(ax, t, y, found, top):
    """Spikes and dropouts (crosses, drawn at the axis' edge when beyond it;
    the axis spans the other samples and ``top``, the fitted M_max [N.m])
    and clipped runs (orange, shaded) of a recording (time [s], moment [N.m])."""
    if found is None:
        return
    spikes = found.spike_mask(t.size)
    clipped = found.clip_mask(t.size)
    if spikes.any():
        good = np.r_[y[~spikes], top]
        span = float(np.ptp(good)) or 1.0
        lo, hi = float(np.min(good)) - 0.1 * span, float(np.max(good)) + 0.1 * span
        ax.set_ylim(lo, hi)
        ax.plot(t[spikes], np.clip(y[spikes], lo, hi), "x", ms=6, color="C3",
                label="artefact (left out of the fit)")
    if clipped.any():
        ax.plot(t[clipped], y[clipped], ".", ms=3, color="C1",
                label="clipped (at the recording's max/min)")
        for a, b in found.clipped_high + found.clipped_low:
            ax.axvspan(t[a], t[b], color="C1", alpha=0.25, lw=0)


def plot_inversion(inversion, path, envelope=None, repetition_time=None, title=None):
    """Figure 4: required activation a(t), fitness fit(t) and, if given, the
    approximate top envelope a_top(t) of eq. (20) (callable of t [s])."""
    plt = pyplot()
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1.3]})
    t = inversion.time
    ax.plot(t, 100 * inversion.activation, "C0", label="a(t), eq. (18)")
    ax.plot(t, 100 * inversion.fitness, "C2", label="fit(t), eq. (17)")
    if envelope is not None:
        ax.plot(t, 100 * envelope(t), "C1--", label="a_top(t), eq. (20)")
    ax.axhline(100, color="C3", lw=1)
    if inversion.t_exhausted is not None:
        ax.axvline(inversion.t_exhausted, color="C3", ls=":", lw=1)
    ax.set_ylabel("[%]")
    ax.set_title(title or f"Model inversion at {inversion.load_kg:.1f} kg")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax2.plot(t, np.degrees(inversion.phi_ref), "k")
    ax2.set_ylabel("phi_ref [deg]")
    ax2.set_xlabel("time t [s]")
    if repetition_time:
        for k in np.arange(repetition_time, t[-1] + 1e-9, repetition_time):
            ax2.axvline(k, color="0.8", lw=0.8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)


def plot_relation(curve, path, title="Load-repetition relation"):
    """Figure 6: N-RM [kg] against N by eq. (21), simulation and eq. (22)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    reps = np.array([p.reps for p in curve.points])
    cf = np.array([p.closed_form_kg for p in curve.points])
    ax.plot(reps, cf, "o", color="C0", label="closed form, eq. (21)")
    if curve.points[0].simulated_kg is not None:
        sim = np.array([p.simulated_kg for p in curve.points])
        ax.plot(reps, sim, "s", mfc="none", color="C2", label="iterative simulation (FMU)")
    n = np.linspace(1, reps[-1], 200)
    rel = curve.relation
    ax.plot(n, cf[0] * rel.percent_of_1rm(n) / 100.0, "C3",
            label=(f"eq. (22): {100 * rel.b0:.1f} % + {100 * rel.b1:.1f} % "
                   f"exp(-{rel.b2:.2f} N) of the 1-RM"))
    # Mayhew et al. (1992) for comparison: %1RM = 52.2 + 41.9 exp(-0.055 N).
    ax.plot(n, cf[0] * (52.2 + 41.9 * np.exp(-0.055 * n)) / 100.0, "0.6", ls=":",
            label="Mayhew et al. 1992 (statistical)")
    ax.set_xlabel("repetitions N")
    ax.set_ylabel("N-RM load m [kg]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=120)
    finally:
        plt.close(fig)
