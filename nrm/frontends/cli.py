"""The ``nrm`` command line: N-RM prediction from an isometric MVC.

Every quantity is in SI units (N.m, kg, s, rad, m). Any error prints one
short message on stderr and exits with code 2; nothing prints a traceback.
Every output path is checked before any work and every file is written
atomically (:mod:`nrm.frontends.output`); docs/bad-inputs.md lists what
each kind of bad input gives.
"""

import sys
import threading
from pathlib import Path

from nrm import __version__
from nrm.frontends.errors import CliError
from nrm.frontends.options import (
    POSITIVE_REPS, LazyParser, Parser, add_body, add_fmu_kind_option, add_theta, limit_type,
    print_json,
    subject_from_args,
)
from nrm.frontends.output import FIGURE_SUFFIXES, atomic_outputs, check_output
from nrm.frontends.termination import TERMINATED, Terminated, check_terminated, on_sigterm


def _add_prescribe_options(p):
    from nrm.frontends.prescribe_cli import build_options
    build_options(p)


def _check_work(name, count, what, noun):
    """Refuse a command whose ``count`` of ``noun`` (samples, steps) exceeds
    the table's work limit ``name``, before any work: one line naming it."""
    from nrm.limits import limit
    most = limit(name).hi
    if count > most:
        raise CliError(f"{what} gives {count:.6g} {noun}; allowed: at most {most} ({name})")


def _fmu_kind_used():
    """``"native"`` or ``"python"``: the kind of the LumbarExtensor FMU this
    command ran, or None if it ran none (a formula alone)."""
    from nrm.fmi.cache import fmu_kind_of
    from nrm.fmi.session import default_fmu_used
    path = default_fmu_used(since=getattr(_PARSERS, "fmu_asks", None))
    return None if path is None else fmu_kind_of(path)


def _kg(x):
    return "-" if x is None else f"{x:.2f} kg"


# --- commands -----------------------------------------------------------------

def cmd_predict(args):
    from nrm.frontends.mvc_options import fit_from_args
    from nrm.prediction import predict

    mvc = fit_from_args(args, "predict")
    fit = None if mvc is None else mvc.fit
    mvc_duration = 20.0 if mvc is None else round(mvc.duration, 2)   # the contraction [s]
    subject = subject_from_args(args, None if mvc is None else mvc.theta)
    result = predict(subject, args.reps, method=args.method, mvc_duration=mvc_duration,
                     fit_tilde=args.fit_tilde, fit=fit)
    out = result.as_dict()
    out["method"] = args.method
    out["fmu_kind"] = _fmu_kind_used()
    out["subject"] = {"M_max": subject.M_max, "T_s": subject.T_s,
                      "fit_min": subject.fit_min, "T_fat": subject.T_fat,
                      "shoulder_height": subject.shoulder_height,
                      "body_mass": subject.body_mass}
    if mvc is not None:
        # The fit once: "mvc" holds it (its parameters, intervals, model)
        # with the recording, the detection and, for trials, "joint".
        out["mvc"] = mvc.as_dict()
        from nrm.frontends.mvc_options import merge_warnings
        out["warnings"] = merge_warnings(mvc.warnings, out["warnings"])
        out["notes"] = list(mvc.notes)
        # Any warning on the recording, its fit or the extrapolation: unreliable.
        out["reliable"] = not out["warnings"]
    if args.json:
        print_json(out)
        return
    if mvc is not None:
        from nrm.frontends.mvc_options import describe, fit_summary
        for line in describe(mvc):
            print(line)
        kind = "joint fit of the trials" if hasattr(mvc, "trials") else "MVC fit"
        print(f"{kind} ({fit.n_samples} samples): {fit_summary(fit)}")
    print(f"{'repetitions N':<28}{result.reps}")
    print(f"{'set duration':<28}{result.set_duration:.1f} s")
    print(f"{'N-RM, closed form (eq. 21)':<28}{_kg(result.closed_form_kg)}")
    print(f"{'N-RM, iterative simulation':<28}{_kg(result.simulated_kg)}")
    for label, ci in (("closed form", result.closed_form_kg_ci),
                      ("simulation", result.simulated_kg_ci)):
        if ci is not None:
            print(f"{'95 % interval, ' + label:<28}{ci[0]:.2f} - {ci[1]:.2f} kg")
    if result.conservative_kg is not None:
        from nrm.experiments.uncertainty import CONSERVATIVE_LABEL
        print(f"{CONSERVATIVE_LABEL:<41}{_kg(result.conservative_kg)}")
    if result.uncertainty is not None:
        from nrm.experiments.uncertainty import CONSERVATIVE_NOTE
        print(f"note: {CONSERVATIVE_NOTE}")
    for w in out["warnings"]:
        print(f"warning: {w}")
    if mvc is not None:
        from nrm.frontends.mvc_options import note_lines
        for line in note_lines(mvc):
            print(line)
    if mvc is not None and not out["reliable"]:
        from nrm.frontends.mvc_options import unreliable_line
        print(unreliable_line(mvc.warnings, out["warnings"]))


def cmd_mvc_emulate(args):
    from nrm.experiments.mvc import emulate_mvc
    from nrm.subject import Subject

    to_stdout = args.output == "-"          # the convention: standard output
    output = None if to_stdout else check_output(args.output, "-o")
    _check_work("mvc_samples", args.duration * args.rate,
                f"nrm mvc emulate: --duration {args.duration:g} s x --rate {args.rate:g} Hz",
                "samples")
    subject = Subject(M_max=args.m_max, T_fat=args.t_fat, fit_min=args.fit_min, T_s=args.t_s)
    recording = emulate_mvc(subject, duration=args.duration, rate=args.rate,
                            noise=args.noise, seed=args.seed)
    if to_stdout:
        recording.to_csv(sys.stdout)
        return
    with atomic_outputs([output]) as (tmp,):
        recording.to_csv(tmp)
    print(f"wrote {args.output}: {recording.time.size} samples of time_s,moment_Nm "
          f"({args.duration:g} s at {args.rate:g} Hz, noise SD {args.noise:g} N.m)")


def cmd_mvc_fit(args):
    from nrm.frontends.mvc_options import describe, fit_files, model_note

    plot = check_output(args.plot, "--plot",
                        inputs=[("the input recording", f) for f in args.file],
                        suffixes=FIGURE_SUFFIXES)
    result = fit_files(args.file, args)
    trials = getattr(result, "trials", None)
    if plot is not None:
        from nrm.frontends.plots import plot_mvc
        with atomic_outputs([plot]) as (tmp,):
            plot_mvc(result, None, tmp)
    if args.json:
        print_json(result.as_dict())
        return
    for line in describe(result):
        print(line)
    units = {"M_max": "N.m", "T_s": "s", "fit_min": "", "T_fat": "s"}

    def table(fit, title):
        print(f"{title} ({fit.n_samples} samples, model {fit.model}):")
        for name in ("M_max", "T_s", "fit_min", "T_fat"):
            lo, hi = fit.ci95[name]
            print(f"  {name:<8} {getattr(fit, name):10.4f} +/- {fit.stderr[name]:.4f} "
                  f"{units[name]:<4} 95% CI [{lo:.4f}, {hi:.4f}]")
        print(f"  residual RMS {fit.residual_rms:.3f} N.m")
        print(f"  {model_note(fit)}")

    if trials:
        table(result.joint, f"joint fit of {len(trials)} trials (shared theta)")
        table(result.average, "fit of the onset-aligned average curve")
        print("between trials (each fitted alone): mean, SD; Q against the trials' own "
              f"standard errors (disagree above {result.chi2_critical:.3g})")
        for name in ("M_max", "T_s", "fit_min", "T_fat"):
            print(f"  {name:<8} {result.mean[name]:10.4f} SD {result.sd[name]:.4f} "
                  f"{units[name]:<4} Q {result.chi2[name]:.3g}")
    else:
        table(result.fit, f"MVC fit of {args.file[0]}")
    for w in result.warnings:
        print(f"warning: {w}")
    from nrm.frontends.mvc_options import note_lines
    for line in note_lines(result):
        print(line)


def cmd_invert(args):
    from nrm.experiments.inversion import invert

    output = check_output(args.output, "-o")
    plot = check_output(args.plot, "--plot", others=[("-o", output)], suffixes=FIGURE_SUFFIXES)
    subject = subject_from_args(args)
    inv = invert(subject, args.load, reps=args.reps, sample_interval=args.interval)
    # Both files to temporaries first, then both into place: a failing
    # figure leaves no CSV either.
    with atomic_outputs([output, plot]) as (tmp_csv, tmp_plot):
        with open(tmp_csv, "x", newline="") as f:
            f.write("time_s,activation,fitness,phi_ref_rad\n")
            for row in zip(inv.time, inv.activation, inv.fitness, inv.phi_ref):
                f.write(",".join(repr(float(x)) for x in row) + "\n")
        if plot is not None:
            from nrm.formulas.analytic import top_envelope
            from nrm.frontends.plots import plot_inversion
            plot_inversion(inv, tmp_plot,
                           envelope=lambda t: top_envelope(subject, args.load, t),
                           repetition_time=subject.repetition_time)
    summary = {"load_kg": inv.load_kg, "reps_simulated": args.reps, "a_peak": inv.a_peak,
               "exhausted": inv.exhausted, "t_exhausted_s": inv.t_exhausted,
               "reps_completed": inv.reps_completed, "output": str(args.output)}
    if args.json:
        print_json(summary)
        return
    state = (f"a(t) first reaches 1 at {inv.t_exhausted:.2f} s, after {inv.reps_completed} "
             "complete repetitions" if inv.exhausted else
             f"a(t) stays below 1 (peak {inv.a_peak:.3f})")
    print(f"wrote {args.output}: {inv.time.size} samples of time_s,activation,fitness,phi_ref_rad")
    print(f"load {inv.load_kg:.2f} kg, {args.reps} repetitions: {state}")


def cmd_curve(args):
    from nrm.experiments.load_repetition import load_repetition_curve

    plot = check_output(args.plot, "--plot", suffixes=FIGURE_SUFFIXES)
    subject = subject_from_args(args)
    if not args.closed_form_only:
        _check_work("curve_steps", sum(subject.simulation_steps(n)
                                       for n in range(1, args.max_reps + 1)),
                    f"nrm curve: --max-reps {args.max_reps} for this subject",
                    "grid steps of simulation (N = 1..max, one run each)")
    curve = load_repetition_curve(subject, args.max_reps, simulate=not args.closed_form_only)
    if plot is not None:
        from nrm.frontends.plots import plot_relation
        with atomic_outputs([plot]) as (tmp,):
            plot_relation(curve, tmp)
    out = {"points": [{"reps": p.reps, "closed_form_kg": p.closed_form_kg,
                       "simulated_kg": p.simulated_kg} for p in curve.points],
           "relation": curve.relation.as_dict(),
           "relation_simulated": curve.relation_simulated.as_dict()
           if curve.relation_simulated else None}
    if args.json:
        print_json(out)
        return
    table = curve.percent_table()
    print(f"{'N':>3}  {'closed form':>12}  {'% 1-RM':>7}  {'simulated':>12}  {'% 1-RM':>7}")
    for p, (_, pc, ps) in zip(curve.points, table):
        print(f"{p.reps:>3}  {_kg(p.closed_form_kg):>12}  {pc:7.1f}  {_kg(p.simulated_kg):>12}  "
              f"{'-' if ps is None else f'{ps:.1f}':>7}")
    r = curve.relation
    print(f"eq. (22): m(N)/m1 = {100 * r.b0:.1f} % + {100 * r.b1:.1f} % exp(-{r.b2:.3f} N)")


def cmd_demo(args):
    from nrm.frontends.demo import run_demo
    from nrm.frontends.output import check_output_folder
    summary = run_demo(check_output_folder(args.out, "--out"))
    print(summary)


def cmd_paper(args):
    from nrm.frontends.paper import PAPER_CORRELATION, PAPER_RELATION, reproduce

    rep = reproduce()
    if args.json:
        print_json(rep.as_dict())
        return
    print(f"Table 1 (10-RM); assumed m_P = {rep.body_mass:g} kg for everyone, h_S chosen per "
          "person so that eq. (21) gives the published m~; T_s = 0.11 s")
    print(f"{'#':>2} {'h_S [m]':>8} {'m~ paper':>9} {'m~ ours':>8} {'m_sim paper':>12} "
          f"{'m_sim ours':>11} {'dev':>7} {'m exp':>6}")
    for r in rep.rows:
        dev = 100 * (r.simulated_kg / r.paper_simulated_kg - 1)
        print(f"{r.person:>2} {r.shoulder_height:8.3f} {r.paper_closed_form_kg:9.1f} "
              f"{r.closed_form_kg:8.2f} {r.paper_simulated_kg:12.1f} {r.simulated_kg:11.2f} "
              f"{dev:+6.2f}% {r.experimental_kg:6.1f}")
    print(f"correlation of predicted with experimental 10-RM: paper r = {PAPER_CORRELATION:.2f}, "
          f"ours r = {rep.correlation:.3f} (m~), {rep.correlation_simulated:.3f} (m_sim)")
    o, p = rep.relation, PAPER_RELATION
    print(f"person 2 relation: paper {p['b0']:.1f} % + {p['b1']:.1f} % exp(-{p['b2']:.2f} N); "
          f"ours {o['b0']:.1f} % + {o['b1']:.1f} % exp(-{o['b2']:.3f} N)")


def _ssp_output(args, command, inputs=(), suffixes=None):
    """Check ``-o`` of ``nrm ssp COMMAND`` before any work (see
    :func:`nrm.frontends.output.check_output`)."""
    try:
        return check_output(args.output, "-o", inputs=inputs, suffixes=suffixes)
    except CliError as e:
        raise CliError(f"nrm ssp {command}: {e}") from None


def cmd_ssp_run(args):
    from nrm.experiments.ssp import csv_bytes, run_package

    output = _ssp_output(args, "run", inputs=[("the input package", args.file),
                                              ("the --parameter-set-file",
                                               args.parameter_set_file)])
    run = run_package(args.file, parameter_set=args.parameter_set,
                      parameter_set_file=args.parameter_set_file,
                      stop_time=args.stop_time, step=args.step)
    with atomic_outputs([output]) as (tmp,):
        with open(tmp, "xb") as f:
            f.write(csv_bytes(run))
    final = run.final()
    summary = {"package": run.package, "parameter_set": run.parameter_set,
               "parameter_set_name": run.parameter_set_name, "start_time_s": run.start_time,
               "stop_time_s": run.stop_time, "step_s": run.step, "rows": int(run.time.size),
               "outputs": len(run.columns), "output": str(args.output), "final": final}
    if args.json:
        print_json(summary)
        return
    print(f"wrote {args.output}: {run.time.size} rows of time and {len(run.columns)} outputs, "
          f"{run.start_time:g}-{run.stop_time:g} s in steps of {run.step:g} s, parameter set "
          f"{run.parameter_set} ({run.parameter_set_name})")
    for key, value in final.items():
        if key.split(".", 1)[1] in SSP_SUMMARY:
            print(f"  {key:<24} {value:.6g}" if isinstance(value, float) else
                  f"  {key:<24} {value}")


#: Outputs `nrm ssp run` prints at the end of a run (all are in the CSV).
SSP_SUMMARY = ("reps", "exhausted", "t_exhausted", "set_over", "stop_cause", "t_over", "fit")


def cmd_ssp_check(args):
    from nrm.experiments.ssp import read_package

    pkg = read_package(args.file)
    out = {"package": pkg.path.name, "name": pkg.name,
           "components": {c.name: c.source for c in pkg.components.values()},
           "connections": [{"from": ".".join(l.src), "to": ".".join(l.dst),
                            "factor": l.factor, "offset": l.offset} for l in pkg.links],
           "start_time_s": pkg.start_time, "stop_time_s": pkg.stop_time, "step_s": pkg.step,
           "bound_parameter_set": pkg.bound, "parameter_sets": list(pkg.parameter_sets)}
    if args.json:
        print_json(out)
        return
    print(f"{pkg.path.name}: SSP 1.0 system {pkg.name!r}, valid (schemas, engine subset, FMUs)")
    for c in pkg.components.values():
        print(f"  component {c.name:<12} {c.source}")
    for l in pkg.links:
        t = f"  (x {l.factor:g} + {l.offset:g})" if l.transformed else ""
        print(f"  connection {'.'.join(l.src)} -> {'.'.join(l.dst)}{t}")
    step = "none" if pkg.step is None else f"{pkg.step:g} s"
    stop = "none" if pkg.stop_time is None else f"{pkg.stop_time:g} s"
    print(f"  experiment {pkg.start_time:g} s to {stop}, step {step}")
    print(f"  parameter sets {', '.join(pkg.parameter_sets)}; bound: {pkg.bound}")


def cmd_ssp_select(args):
    from nrm.experiments.ssp import retarget

    if (args.parameter_set is None) == (args.parameter_set_file is None):
        raise CliError("nrm ssp select: give --parameter-set NAME or --parameter-set-file FILE.ssv")
    output = _ssp_output(args, "select", suffixes=(".ssp",),
                         inputs=[("the input package", args.file),
                                 ("the --parameter-set-file", args.parameter_set_file)])
    with atomic_outputs([output]) as (tmp,):
        retarget(args.file, tmp, name=args.parameter_set, file=args.parameter_set_file)
    out = output.resolve()
    chosen = args.parameter_set or Path(args.parameter_set_file).name
    print(f"wrote {args.output}: {Path(args.file).name} with every ParameterBinding on {chosen}")
    return out


def cmd_ssp_export(args):
    from nrm.experiments.ssp import parameter_set_data
    from nrm.frontends.mvc_options import describe, fit_from_args, fit_summary

    output = _ssp_output(args, "export", suffixes=(".ssv",),
                         inputs=[("the --mvc recording", m) for m in (args.mvc or [])]
                         + [("the --package", args.package)])
    mvc = fit_from_args(args, "ssp export")
    fit = mvc.fit
    subject = subject_from_args(args, mvc.theta)
    pset, m_stack, data = parameter_set_data(subject, output, package=args.package,
                                             m_stack=args.stack_mass, reps=args.reps,
                                             name=args.name)
    with atomic_outputs([output]) as (tmp,):
        with open(tmp, "xb") as f:
            f.write(data)
    out = {"output": str(args.output), "name": pset.name, "m_stack_kg": m_stack,
           "fit": fit.as_dict(), "mvc": mvc.as_dict(), "parameters": len(pset.parameters),
           "package": args.package, "warnings": list(mvc.warnings),
           "notes": list(mvc.notes)}
    if args.json:
        print_json(out)
        return
    for line in describe(mvc):
        print(line)
    print(f"MVC fit ({fit.n_samples} samples): {fit_summary(fit)}")
    how = ("given" if args.stack_mass is not None
           else f"between the simulated {args.reps}- and {args.reps + 1}-RM")
    print(f"wrote {args.output}: parameter set {pset.name!r}, {len(pset.parameters)} "
          f"parameters, weight stack {m_stack:.2f} kg ({how})")
    for w in mvc.warnings:
        print(f"warning: {w}")
    from nrm.frontends.mvc_options import note_lines
    for line in note_lines(mvc):
        print(line)


# --- parser -------------------------------------------------------------------

def build_parser():
    parser = Parser(prog="nrm", description=(
        "Predict a patient's individual N-repetition maximum (N-RM) for lumbar-extensor "
        "training from an isometric MVC, with the LumbarExtensor FMU. SI units throughout."))
    parser.add_argument("--version", action="version", version=f"nrm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True

    _add_predict(sub)
    _add_mvc(sub)
    _add_invert_curve_demo_paper(sub)
    from nrm.frontends.virtual_cli import add_commands as add_virtual_test_commands
    add_virtual_test_commands(sub)      # virtual-test, device-study
    parser_class, sub._parser_class = sub._parser_class, LazyParser
    try:                                # prescribe: its options when it is used
        pr = sub.add_parser("prescribe", help="training-load table from the individual "
                            "N-RM, beside Epley, Brzycki and Mayhew; patient report")
    finally:
        sub._parser_class = parser_class
    pr.builder = _add_prescribe_options
    from nrm.frontends.batch_cli import add_commands as add_batch_commands
    add_batch_commands(sub)             # batch

    _add_ssp(sub)
    return parser


def _add_predict(sub):
    from nrm.frontends.mvc_options import add_mvc_options
    p = sub.add_parser("predict", help="predict the N-RM [kg] from theta or an MVC recording")
    add_theta(p, required=False)
    add_body(p)
    add_mvc_options(p)
    p.add_argument("--reps", type=POSITIVE_REPS, required=True, help="repetitions N")
    p.add_argument("--method", choices=("both", "closed-form", "simulate"), default="both",
                   help="closed form eq. (21), iterative simulation, or both (default)")
    p.add_argument("--fit-tilde", choices=("fit_min", "stationary"), default="fit_min",
                   help="corrected minimal fitness of eq. (21) (default fit_min, as the paper)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_fmu_kind_option(p)
    p.set_defaults(func=cmd_predict)


def _add_mvc(sub):
    from nrm.frontends.mvc_options import add_recording_options
    mvc = sub.add_parser("mvc", help="emulate or fit an isometric MVC recording")
    mvc_sub = mvc.add_subparsers(dest="mvc_command", metavar="ACTION", parser_class=Parser)
    mvc_sub.required = True
    e = mvc_sub.add_parser("emulate", help="emulate an MVC with the FMU (isometric mode)")
    add_theta(e)
    e.add_argument("--duration", type=limit_type("mvc_duration"), default=20.0,
                   help="recording length [s] (default 20)")
    e.add_argument("--rate", type=limit_type("mvc_rate"), default=100.0,
                   help="sampling rate [Hz] (default 100)")
    e.add_argument("--noise", type=limit_type("mvc_noise"), default=0.0,
                   help="Gaussian noise SD [N.m] (default 0)")
    e.add_argument("--seed", type=limit_type("seed"),
                   default=None, help="noise seed")
    e.add_argument("-o", "--output", required=True, metavar="FILE.csv",
                   help="CSV to write, header time_s,moment_Nm ('-': standard output)")
    add_fmu_kind_option(e)
    e.set_defaults(func=cmd_mvc_emulate)
    f = mvc_sub.add_parser("fit", help="fit eq. (13) to a recording")
    f.add_argument("file", metavar="FILE.csv", nargs="+",
                   help="recording(s): time [s or ms] and moment [N.m, kN.m or ft.lbf] "
                        "columns with a header (e.g. time_s,moment_Nm); several files are "
                        "repeated trials, fitted jointly")
    add_recording_options(f)
    f.add_argument("--json", action="store_true", help="print one JSON object")
    f.add_argument("--plot", metavar="FILE.png",
                   help="write a figure: the raw recording, the detected contraction and "
                        "the fit (like the paper's Fig. 3)")
    f.set_defaults(func=cmd_mvc_fit)


def _add_invert_curve_demo_paper(sub):
    i = sub.add_parser("invert", help="required activation a(t) for a load (model inversion)")
    add_theta(i)
    add_body(i)
    i.add_argument("--load", type=limit_type("m"), required=True,
                   help="training load [kg]")
    i.add_argument("--reps", type=POSITIVE_REPS, default=12,
                   help="repetitions to simulate (default 12)")
    i.add_argument("--interval", type=limit_type("invert_interval"), default=0.02,
                   help="output sampling interval [s] (default 0.02)")
    i.add_argument("-o", "--output", required=True, metavar="FILE.csv",
                   help="CSV to write: time_s,activation,fitness,phi_ref_rad")
    i.add_argument("--plot", metavar="FILE.png", help="write a figure like the paper's Fig. 4")
    i.add_argument("--json", action="store_true", help="print a JSON summary")
    add_fmu_kind_option(i)
    i.set_defaults(func=cmd_invert)

    c = sub.add_parser("curve", help="N-RM for N = 1..max and the relation of eq. (22)")
    add_theta(c)
    add_body(c)
    c.add_argument("--max-reps", type=limit_type("curve_max_reps"), default=12,
                   help="largest N (default 12)")
    c.add_argument("--closed-form-only", action="store_true",
                   help="skip the iterative simulation")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.add_argument("--plot", metavar="FILE.png", help="write a figure like the paper's Fig. 6")
    add_fmu_kind_option(c)
    c.set_defaults(func=cmd_curve)

    d = sub.add_parser("demo", help="the whole method on the paper's person 2, with figures")
    d.add_argument("--out", default="nrm-demo", metavar="DIR",
                   help="folder for figures and summary (default ./nrm-demo); a new "
                        "folder appears only when complete, in a folder that exists")
    add_fmu_kind_option(d)
    d.set_defaults(func=cmd_demo)

    q = sub.add_parser("paper", help="reproduce Table 1, Fig. 5's r and Fig. 6's relation")
    q.add_argument("--json", action="store_true", help="print one JSON object")
    add_fmu_kind_option(q)
    q.set_defaults(func=cmd_paper)


def _add_ssp(sub):
    from nrm.frontends.mvc_options import add_mvc_options
    s = sub.add_parser("ssp", help="run, check and parametrize SSP 1.0 packages "
                       "(LumbarTraining.ssp, LumbarInverse.ssp)")
    s_sub = s.add_subparsers(dest="ssp_command", metavar="ACTION", parser_class=Parser)
    s_sub.required = True
    r = s_sub.add_parser("run", help="run a package with nrm's fixed-step master; CSV of "
                         "every output connector")
    r.add_argument("file", metavar="FILE.ssp", help="the SSP package")
    r.add_argument("--parameter-set", metavar="NAME",
                   help="a .ssv of the package by file name without .ssv (e.g. person3; "
                        "default: the one its ParameterBindings name)")
    r.add_argument("--parameter-set-file", metavar="FILE.ssv",
                   help="use this parameter set file instead (e.g. from 'nrm ssp export')")
    r.add_argument("--stop-time", type=limit_type("ssp_stop_time"), default=None, metavar="S",
                   help="stop time [s] (default: the package's DefaultExperiment stopTime)")
    r.add_argument("--step", type=limit_type("ssp_step"), default=None, metavar="S",
                   help="communication step [s] (default: the package's fixed step, "
                        "DefaultExperiment annotation com.opensimulationplatform); keep "
                        "it at 0.1 s or below for the closed loop, where coarser steps let "
                        "the trunk lose the motion while the controller counts on")
    r.add_argument("-o", "--output", required=True, metavar="RESULT.csv",
                   help="CSV to write: 'time [s]' and 'component.variable [unit]' columns")
    r.add_argument("--json", action="store_true", help="print a JSON summary")
    r.set_defaults(func=cmd_ssp_run)
    k = s_sub.add_parser("check", help="check a package (schemas, engine subset, FMUs)")
    k.add_argument("file", metavar="FILE.ssp", help="the SSP package")
    k.add_argument("--json", action="store_true", help="print one JSON object")
    k.set_defaults(func=cmd_ssp_check)
    e = s_sub.add_parser("select", help="copy a package with every ParameterBinding on "
                         "another parameter set (for engines that apply only the bound one)")
    e.add_argument("file", metavar="FILE.ssp", help="the SSP package")
    e.add_argument("--parameter-set", metavar="NAME", help="a .ssv of the package, by name")
    e.add_argument("--parameter-set-file", metavar="FILE.ssv",
                   help="a parameter set file to add to the package (resources/) and bind")
    e.add_argument("-o", "--output", required=True, metavar="OUT.ssp", help="package to write")
    e.set_defaults(func=cmd_ssp_select)
    x = s_sub.add_parser("export", help="write a new patient's parameter set (.ssv) from "
                         "an MVC recording")
    add_mvc_options(x, required=True)
    add_body(x)
    x.add_argument("--package", metavar="FILE.ssp", default=None,
                   help="write the set for this package: its bound set with the patient's "
                        "values, checked against it (default: the LumbarTraining layout "
                        "with nrm's FMUs)")
    x.add_argument("--reps", type=POSITIVE_REPS, default=10, metavar="N",
                   help="weight stack for N repetitions (default 10): the midpoint "
                        "of the patient's simulated N-RM and (N+1)-RM, or the N-RM less "
                        "0.5 %% where they lie within 0.4 %%, rounded down to 0.01 kg")
    x.add_argument("--stack-mass", type=limit_type("m_stack"), default=None, metavar="KG",
                   help="weight stack m_stack [kg] instead of the simulated N-RM")
    x.add_argument("--name", metavar="NAME", default=None,
                   help="ssv:ParameterSet name (default: the output file name without .ssv)")
    x.add_argument("-o", "--output", required=True, metavar="subject.ssv",
                   help="parameter set file to write")
    x.add_argument("--json", action="store_true", help="print one JSON object")
    add_fmu_kind_option(x)
    x.set_defaults(func=cmd_ssp_export)


#: The parser of :func:`main`, built once per thread (building it, about 20
#: ms, is most of a refused command's time when main is called in-process;
#: parsing leaves it unchanged). A parse that stops inside a command's
#: first build (Ctrl-C while its modules import) drops it: that command's
#: options may be half added.
_PARSERS = threading.local()


def main(argv=None):
    import signal
    TERMINATED.clear()
    parser = getattr(_PARSERS, "parser", None)
    if parser is None:
        parser = _PARSERS.parser = build_parser()
    try:
        previous = signal.signal(signal.SIGTERM, on_sigterm)
    except ValueError:            # not the main thread: leave signals alone
        previous = None
    try:
        return _main(parser, argv)
    except Terminated as e:
        detail = " ".join(str(e).split())
        print(f"nrm: terminated{'; ' + detail if detail else ''}", file=sys.stderr)
        return 143
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(parser, argv):
    selected = False
    try:
        try:
            args = parser.parse_args(argv)
        except (CliError, SystemExit):      # a usage error, --help: the parser is whole
            raise
        except BaseException:
            _PARSERS.__dict__.pop("parser", None)
            raise
        session = sys.modules.get("nrm.fmi.session")      # (not imported for a formula)
        _PARSERS.fmu_asks = session.default_fmu_asks() if session else 0
        if getattr(args, "fmu_kind", None) is not None:
            from nrm.fmi.cache import select_kind
            select_kind(args.fmu_kind)      # for this command only (see finally)
            selected = True
        args.func(args)
    except CliError as e:
        check_terminated()
        print(f"error: {e}", file=sys.stderr)
        return 2
    except (ValueError, OSError, RuntimeError) as e:
        check_terminated()
        text = " ".join(str(e).split()) or type(e).__name__
        print(f"nrm: error: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:     # a command may say what was kept, as on SIGTERM
        detail = " ".join(str(e).split())
        print(f"nrm: interrupted{'; ' + detail if detail else ''}", file=sys.stderr)
        return 2
    except Exception as e:  # a bug, but still no traceback for the user
        check_terminated()
        print(f"nrm: internal error: {type(e).__name__}: {' '.join(str(e).split())}",
              file=sys.stderr)
        return 2
    finally:
        if selected:
            from nrm.fmi.cache import select_kind
            select_kind(None)
    return getattr(args, "exit_status", 0)     # a command may set another (prescribe --strict)


if __name__ == "__main__":
    # Run as ``python -m nrm.frontends.cli``: use the package's module, not this
    # copy of it named __main__, so that the commands' modules, which import
    # nrm.frontends.cli, see the same SIGTERM exception and flag.
    from nrm.frontends.cli import main as package_main
    sys.exit(package_main())
