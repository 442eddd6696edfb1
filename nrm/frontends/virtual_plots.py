"""Figures of the virtual N-RM test and the device design study (PNG)."""

import numpy as np

from nrm.frontends.plots import pyplot


def plot_virtual_test(result, path, title=None):
    """The set: phi and phi_ref [deg], the activation a and its
    feed-forward a_ff [1], the fitness fit and the controller's fit_est [1]
    over time [s], with the end of the set marked. The format follows the
    file name's suffix (png, pdf, svg). Returns per axes the labels shown."""
    plt = pyplot()
    tr = result.trajectories
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(8, 7), sharex=True,
                                        gridspec_kw={"height_ratios": [1.3, 1, 1]})
    ax1.plot(tr.time, np.degrees(tr.phi), "C0", lw=1.6, label="phi (trunk)")
    ax1.plot(tr.time, np.degrees(tr.phi_ref), "k--", lw=0.9, label="phi_ref (controller)")
    ax1.set_ylabel("extension angle [deg]")
    lo, hi = ax1.get_ylim()
    ax1.set_ylim(lo, hi + 0.45 * (hi - lo))      # room for the legend
    ax2.plot(tr.time, tr.a, "C3", lw=1.2, label="a (command)")
    ax2.plot(tr.time, tr.a_ff, "C1", lw=1, alpha=0.8, label="a_ff (needed by the motion)")
    ax2.axhline(1.0, color="0.3", lw=0.8)
    ax2.set_ylabel("activation [1]")
    ax3.plot(tr.time, tr.fit, "C2", lw=1.4, label="fit (trunk)")
    ax3.plot(tr.time, tr.fit_est, "C4--", lw=1, label="fit_est (controller)")
    ax3.set_ylabel("fitness [1]")
    ax3.set_xlabel("time t [s]")
    for ax in (ax1, ax2, ax3):
        ax.axvline(result.t_end, color="C3", ls=":", lw=1)
        ax.grid(alpha=0.3)
    ax1.legend(loc="upper left", fontsize=8, ncol=2)
    ax2.legend(loc="lower right", fontsize=8)
    ax3.legend(loc="upper right", fontsize=8)
    ax1.set_title(title or (f"Virtual set at {result.load_kg:.2f} kg: {result.reps} repetitions, "
                            f"ended by {result.cause} at {result.t_end:.2f} s "
                            f"(stop = {result.stop})"), fontsize=10)
    return _save(fig, path)


def _describe(fig):
    """What a figure shows, for tests: per axes its labels and line labels."""
    return [{"xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(), "title": ax.get_title(),
             "lines": [ln.get_label() for ln in ax.get_lines()
                       if not ln.get_label().startswith("_")]}
            for ax in fig.get_axes()]


def _save(fig, path):
    """Lay out, save (PNG/PDF/SVG by ``path``'s suffix, 120 dpi) and close
    ``fig``, closed also when saving fails; returns :func:`_describe`'s list."""
    plt = pyplot()
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=120)
        return _describe(fig)
    finally:
        plt.close(fig)


def _label(p):
    return f"{p.name} [{p.unit}]" if p.unit and p.unit != "1" else p.name


def plot_device_study(study, path, title=None):
    """The study's quantity over the first varied parameter, one line per
    value (combination) of the others, with the ideal trainer as a dashed
    reference and, for the N-RM, its change against it [%] on the right.
    Returns per axes the labels shown."""
    plt = pyplot()
    first, others = study.parameters[0], study.parameters[1:]
    fig, ax = plt.subplots(figsize=(8, 5))
    groups = {}
    for row in study.rows:
        key = tuple(row.values[p.name] for p in others)
        y = row.nrm_kg if study.quantity == "nrm" else row.reps
        groups.setdefault(key, []).append((row.values[first.name], y))
    for i, (key, pts) in enumerate(groups.items()):
        pts.sort()
        label = ", ".join(f"{p.name} = {x:g}{' ' + p.unit if p.unit and p.unit != '1' else ''}"
                          for p, x in zip(others, key)) or None
        ax.plot([x for x, _ in pts], [y for _, y in pts], "o-", color=f"C{i % 10}", ms=4,
                label=label, drawstyle="default" if study.quantity == "nrm" else "steps-mid")
    # Rows that are no ordinary result (the search failed, or hit the ceiling).
    for status, marker in (("too weak", "x"), ("at ceiling", "^")):
        pts = [(row.values[first.name], row.nrm_kg if study.quantity == "nrm" else row.reps)
               for row in study.rows if getattr(row, "status", "ok") == status]
        if pts:
            what = ("search failed: too weak, no load" if status == "too weak" else
                    "at the load ceiling" if study.quantity == "nrm" else
                    "max_reps reached (a lower bound)")
            ax.plot([x for x, _ in pts], [y for _, y in pts], ls="none", marker=marker,
                    ms=10, mew=2, color="red", label=f"{status}: {what}", zorder=5)
    if study.quantity == "nrm":
        ylabel = f"virtual {study.reps}-RM [kg]"
        ref = f"ideal trainer: {study.ideal:.2f} kg"
    else:
        ylabel = f"repetitions at {study.load_kg:g} kg [1]"
        ref = f"ideal trainer: {study.ideal}"
    ax.axhline(study.ideal, color="0.3", ls="--", lw=1, label=ref)
    ax.set_xlabel(_label(first))
    ax.set_ylabel(ylabel)
    if study.quantity == "nrm" and study.ideal > 0:
        lo, hi = ax.get_ylim()
        right = ax.twinx()
        right.set_ylim(100.0 * (lo / study.ideal - 1.0), 100.0 * (hi / study.ideal - 1.0))
        right.set_ylabel("change against the ideal trainer [%]")
    else:
        ax.yaxis.get_major_locator().set_params(integer=True)
    base = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                     for k, v in study.trainer.items())
    s = study.subject
    who = (f"M_max {s['M_max']:g} N.m, T_fat {s['T_fat']:g} s, fit_min {s['fit_min']:g}, "
           f"h_S {s['shoulder_height']:.3g} m, m_P {s['body_mass']:g} kg") if s else ""
    what = (f"Virtual {study.reps}-RM" if study.quantity == "nrm"
            else f"Repetitions at {study.load_kg:g} kg")
    ax.set_title(title or (f"{what} over trainer parameters (stop = {study.stop}, coupling "
                           f"step {1000 * study.step:g} ms)\nsubject: {who}"
                           + (f"\nbase design: {base}" if base else "")), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)
