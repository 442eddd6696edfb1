"""``nrm demo``: the whole method on the paper's person 2.

Emulates a noisy 20 s isometric MVC with the FMU, fits eq. (13), predicts
the 10-RM by eq. (21) and by iterative simulation, computes the
load-repetition relation (eq. 22) and writes figures like the paper's
Figures 3, 4 and 6 plus a text summary.
"""

from pathlib import Path

from nrm.formulas.analytic import top_envelope
from nrm.experiments.inversion import invert
from nrm.experiments.mvc import emulate_mvc, fit_mvc
from nrm.frontends.plots import plot_inversion, plot_mvc, plot_relation
from nrm.prediction import predict
from nrm.experiments.load_repetition import load_repetition_curve
from nrm.subject import PERSON2

NOISE_SD = 2.0   # N.m, about 2 % of M_max
SEED = 2
REPS = 10


#: The files ``nrm demo`` writes, in this order.
FILES = ("mvc.csv", "fig3_mvc.png", "fig4_inversion.png", "fig6_relation.png", "summary.txt")


def run_demo(out_dir):
    """Run the demo, write its files into ``out_dir``; return the summary text.

    Everything is computed first; then the files are written at once:
    if ``out_dir`` does not exist it is built as a hidden sibling folder and
    renamed into place when complete; if it exists, each of :data:`FILES`
    goes to a temporary file in it and all are renamed into place together
    (other files in the folder are left alone). A failed demo therefore
    leaves no half folder and no mix of old and new files.
    """
    from nrm.frontends.output import atomic_folder, atomic_outputs

    out = Path(out_dir)
    recording = emulate_mvc(PERSON2, duration=20.0, rate=100.0, noise=NOISE_SD, seed=SEED)
    fit = fit_mvc(recording)
    subject = PERSON2.with_theta(*fit.theta)
    prediction = predict(subject, REPS, mvc_duration=20.0)
    inversion = invert(subject, prediction.simulated_kg, reps=12)
    curve = load_repetition_curve(subject, 12)

    rel = curve.relation
    lines = [
        "nrm demo: person 2 of the seed paper (h_S = 0.68 m, m_P = 60 kg, Table 2 constants)",
        f"MVC: 20 s at 100 Hz from the LumbarExtensor FMU, noise SD {NOISE_SD:g} N.m, seed {SEED}",
        f"fit of eq. (13): M_max = {fit.M_max:.2f} N.m (paper 119.82), T_s = {fit.T_s:.3f} s "
        f"(0.11), fit_min = {fit.fit_min:.3f} (0.58), T_fat = {fit.T_fat:.2f} s (6.99); "
        f"residual RMS {fit.residual_rms:.2f} N.m",
        f"10-RM closed form (eq. 21): {prediction.closed_form_kg:.2f} kg (paper 38.7)",
        f"10-RM iterative simulation: {prediction.simulated_kg:.2f} kg (paper 39.5; "
        "experimental 40.0)",
        f"at that load a(t) first reaches 1 at {inversion.t_exhausted:.2f} s, after "
        f"{inversion.reps_completed} repetitions" if inversion.exhausted else
        f"at that load a(t) peaks at {inversion.a_peak:.4f}",
        f"relation (eq. 22): m(N)/m1 = {100 * rel.b0:.1f} % + {100 * rel.b1:.1f} % "
        f"exp(-{rel.b2:.3f} N)  (paper 66.8 % + 50.2 % exp(-0.42 N))",
        "N-RM by N: " + ", ".join(f"{p.reps}: {p.closed_form_kg:.1f}/{p.simulated_kg:.1f} kg"
                                  for p in curve.points) + " (closed form/simulated)",
    ]
    lines += [f"warning: {w}" for w in fit.warnings + prediction.warnings]
    lines.append(f"files in {out}: {', '.join(sorted(FILES))}")
    text = "\n".join(lines)

    def write_summary(path):
        with open(path, "x", encoding="utf-8") as f:
            f.write(text + "\n")

    writers = (
        recording.to_csv,
        lambda p: plot_mvc(recording, fit, p,
                           title=f"Isometric MVC, person 2 (emulated, noise SD {NOISE_SD:g} N.m)"),
        lambda p: plot_inversion(inversion, p,
                                 envelope=lambda t: top_envelope(subject,
                                                                 prediction.simulated_kg, t),
                                 repetition_time=subject.repetition_time,
                                 title=f"Required activation at the simulated 10-RM, "
                                       f"{prediction.simulated_kg:.2f} kg"),
        lambda p: plot_relation(curve, p, title="Load-repetition relation, person 2"),
        write_summary,
    )
    if out.is_dir():
        with atomic_outputs([out / name for name in FILES]) as temporaries:
            for write, tmp in zip(writers, temporaries):
                write(tmp)
    else:
        with atomic_folder(out) as stage:
            for write, name in zip(writers, FILES):
                write(stage / name)
    return text
