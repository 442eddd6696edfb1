"""``nrm virtual-test`` and ``nrm device-study``: the coupled trunk, trainer
and controller FMUs on the command line (registered by
:func:`nrm.frontends.cli.build_parser`). SI units; errors as in the rest
of the CLI: one line on stderr, exit code 2; files are written only when
complete (a temporary file beside the target, renamed into place).
"""

from nrm.frontends.errors import CliError
from nrm.frontends.options import (
    POSITIVE_REPS, LazyParser, add_body, add_fmu_kind_option, add_theta, limit_type, print_json,
    subject_from_args,
)
from nrm.frontends.output import FIGURE_SUFFIXES, atomic_outputs, check_output


def _add_subject(p):
    from nrm.frontends.mvc_options import add_mvc_options
    add_theta(p, required=False)
    add_body(p)
    add_mvc_options(p)


def _subject_of(args):
    from nrm.frontends.mvc_options import fit_from_args
    mvc = fit_from_args(args, args.command)
    return subject_from_args(args, None if mvc is None else mvc.theta)


#: trainer option -> TrainerDevice parameter
TRAINER_OPTIONS = {"r0": "r0", "cam_slope": "cam_slope", "cam_curvature": "cam_curvature",
                   "friction": "F_coulomb", "viscous": "c_visc",
                   "lever_inertia": "Theta_lever"}


def _add_trainer(p):
    g = p.add_argument_group(
        "trainer (TrainerDevice parameters; default: the ideal trainer, the paper's "
        "constant load moment r_load m g)")
    g.add_argument("--r0", type=limit_type("r0"), metavar="M",
                   help="load arm of the cam at phi = 0 [m] (default: the subject's "
                        "r_load = 0.22 h_S)")
    g.add_argument("--cam-slope", type=limit_type("cam_slope"),
                   metavar="K",
                   help="cam slope: arm r(phi) = r0 (1 + K phi + C phi^2) [1/rad]; "
                        "negative: the arm shrinks as the trunk extends (default 0)")
    g.add_argument("--cam-curvature", type=limit_type("cam_curvature"),
                   metavar="C",
                   help="cam curvature C [1/rad2] (default 0)")
    g.add_argument("--friction", type=limit_type("F_coulomb"), metavar="N",
                   help="Coulomb friction of the stack guide, smoothed [N] (default 0)")
    g.add_argument("--viscous", type=limit_type("c_visc"),
                   metavar="C",
                   help="viscous friction of the stack guide [N.s/m] (default 0)")
    g.add_argument("--stack-inertia", action="store_true",
                   help="include the stack's inertia m_stack (r alpha + r' omega^2) in "
                        "the cable force (default: the stack is a weight only)")
    g.add_argument("--lever-inertia", type=limit_type("Theta_lever"),
                   metavar="KG.M2",
                   help="inertia of the lever and pad about the joint [kg.m2] (default 0)")


def _trainer_of(args):
    tr = {name: getattr(args, opt) for opt, name in TRAINER_OPTIONS.items()
          if getattr(args, opt) is not None}
    if args.stack_inertia:
        tr["stack_inertia"] = True
    return tr


def _add_run_options(p, step_default):
    from nrm.experiments.virtual_test import MAX_STEP
    p.add_argument("--stop", choices=("saturation", "rom"), default="saturation",
                   help="end of the set: saturation (the activation the motion needs "
                        "reaches 1, the paper's criterion, default) or rom (the trunk "
                        "misses the range of motion, the therapist's)")
    p.add_argument("--rom-tolerance", type=limit_type("rom_tolerance_deg"),
                   default=5.0, metavar="DEG",
                   help="--stop rom: how far the trunk may miss the range [deg] (default 5)")
    p.add_argument("--step", type=limit_type("virtual_step"), default=step_default,
                   metavar="S",
                   help=f"coupling step of the co-simulation [s] (default {step_default:g}; "
                        f"at most {MAX_STEP:g})")
    p.add_argument("--tolerance", type=limit_type("search_tolerance"),
                   default=0.02, metavar="KG", help="width of the N-RM search's final bracket [kg] "
                                      "(default 0.02)")


def _check_set(subject, reps, step, what):
    """Refuse, before any work, a set longer than the table's
    ``virtual_set_steps`` coupling steps (reps x 2 pi/Omega / step)."""
    import math
    from nrm.limits import limit
    steps = math.ceil(reps * subject.repetition_time / step - 1e-9)
    most = limit("virtual_set_steps").hi
    if steps > most:
        raise CliError(f"{what} {reps} at --step {step:g} s is a set of {steps} coupling "
                       f"steps; allowed: at most {most} (virtual_set_steps): fewer "
                       "repetitions or a longer --step")


def _write_all(outputs):
    """Write every ``(target, write)`` of ``outputs`` (``target`` checked
    by :func:`nrm.frontends.output.check_output`, or ``None``):
    ``write(tmp)`` to a temporary file beside each target; only when all
    are complete are they renamed into place (:func:`atomic_outputs`)."""
    with atomic_outputs([target for target, _ in outputs]) as temporaries:
        for tmp, (_, write) in zip(temporaries, outputs):
            if tmp is not None:
                write(tmp)


# --- nrm virtual-test ---------------------------------------------------------------

def cmd_virtual_test(args):
    from nrm.experiments.virtual_test import virtual_nrm, virtual_test

    plot = check_output(args.plot, "--plot", inputs=[("the --mvc recording", m) for m in (args.mvc or [])],
                        suffixes=FIGURE_SUFFIXES)
    if args.load is None and args.find_nrm is None:
        raise CliError("nrm virtual-test: give --load KG (one set) or --find-nrm N "
                       "(the virtual N-RM)")
    subject = _subject_of(args)
    if args.find_nrm is not None and args.find_nrm > args.max_reps:
        _check_set(subject, args.find_nrm, args.step, "nrm virtual-test: --find-nrm")
    else:
        _check_set(subject, args.max_reps, args.step, "nrm virtual-test: --max-reps")
    trainer = _trainer_of(args)
    common = dict(stop=args.stop, rom_tolerance_deg=args.rom_tolerance, trainer=trainer,
                  step=args.step)
    search = None
    if args.find_nrm is not None:
        search = virtual_nrm(subject, args.find_nrm, tolerance=args.tolerance,
                             start_kg=args.load, **common)
        load, max_reps = search.load_kg, max(args.max_reps, args.find_nrm)
    else:
        load, max_reps = args.load, args.max_reps
    result = virtual_test(subject, load, max_reps=max_reps, **common)
    if plot is not None:
        from nrm.frontends.virtual_plots import plot_virtual_test
        _write_all([(plot, lambda p: plot_virtual_test(result, p))])
    out = result.summary()
    out["subject"] = {"M_max": subject.M_max, "T_s": subject.T_s, "fit_min": subject.fit_min,
                      "T_fat": subject.T_fat, "shoulder_height": subject.shoulder_height,
                      "body_mass": subject.body_mass}
    if search is not None:
        out.update({k: v for k, v in search.summary().items() if k != "reps"},
                   nrm_reps=search.reps)
    if plot is not None:
        out["plot"] = str(plot)
    if args.json:
        print_json(out)
        return
    if search is not None:
        hi = "-" if search.bracket[1] is None else f"{search.bracket[1]:.3f}"
        print(f"{'virtual N-RM':<22}{search.load_kg:.2f} kg for N = {search.reps} "
              f"(bracket {search.bracket[0]:.3f}-{hi} kg, {search.evaluations} sets, "
              f"start {search.start_kg:.2f} kg)")
        if not search.feasible:
            print(f"warning: {search.message}")
    print(f"{'load':<22}{result.load_kg:.2f} kg (stop = {result.stop}, coupling step "
          f"{1000 * result.step:g} ms)")
    print(f"{'repetitions':<22}{result.reps}")
    print(f"{'end of the set':<22}{result.t_end:.3f} s ({result.cause})")
    print(f"{'trunk FMU':<22}{result.trunk_reps} repetitions, failure "
          f"{'yes' if result.trunk_failed else 'no'}, fit at the end {result.fit_end:.4f}")


# --- nrm device-study ---------------------------------------------------------------

def _write_csv(study, path):
    with open(path, "x", newline="") as f:
        f.write(",".join(study.columns()) + "\n")
        for row in study.table():
            f.write(",".join(repr(float(x)) if isinstance(x, float) else str(x)
                             for x in row) + "\n")


def cmd_device_study(args):
    from nrm.experiments.device_study import device_study, parse_vary

    mvc = [("the --mvc recording", m) for m in (args.mvc or [])]
    table = check_output(args.output, "-o", inputs=mvc)
    plot = check_output(args.plot, "--plot", inputs=mvc, others=[("-o", table)],
                        suffixes=FIGURE_SUFFIXES)
    if (args.reps is None) == (args.load is None):
        raise CliError("nrm device-study: give either --reps N (the virtual N-RM) or "
                       "--load KG (the repetitions at that load)")
    vary = [parse_vary(text) for text in args.vary]
    subject = _subject_of(args)
    _check_set(subject, args.reps or args.max_reps, args.step,
               "nrm device-study: --reps" if args.reps else "nrm device-study: --max-reps")
    study = device_study(subject, vary, reps=args.reps, load_kg=args.load,
                         trainer=_trainer_of(args), stop=args.stop,
                         rom_tolerance_deg=args.rom_tolerance, step=args.step,
                         tolerance=args.tolerance, max_reps=args.max_reps)
    from nrm.frontends.virtual_plots import plot_device_study
    _write_all([(table, lambda p: _write_csv(study, p)),
                (plot, lambda p: plot_device_study(study, p))])
    if args.json:
        out = study.as_dict()
        out.update(output=str(table) if table else None, plot=str(plot) if plot else None)
        print_json(out)
        return
    cols = study.columns()
    print("  ".join(f"{c:>12}" for c in cols))
    for row in study.table():
        print("  ".join(f"{x:>12.4g}" if isinstance(x, float) else f"{x!s:>12}" for x in row))
    what = (f"virtual {study.reps}-RM {study.ideal:.2f} kg" if study.quantity == "nrm"
            else f"{study.ideal} repetitions at {study.load_kg:g} kg")
    print(f"ideal trainer: {what}")
    for f, label in ((table, "table"), (plot, "figure")):
        if f is not None:
            print(f"wrote {label} {f}")


# --- parser ---------------------------------------------------------------------------

def add_commands(sub):
    """Add ``virtual-test`` and ``device-study`` to the subparsers ``sub``."""
    parser_class, sub._parser_class = sub._parser_class, LazyParser
    try:
        v = sub.add_parser("virtual-test",
                           help="virtual N-RM test: trunk, trainer and controller FMUs coupled")
        d = sub.add_parser("device-study",
                           help="virtual N-RM (or repetitions at a load) over trainer "
                                "parameters")
    finally:
        sub._parser_class = parser_class
    v.builder, d.builder = _build_virtual_test, _build_device_study


def _build_virtual_test(v):
    from nrm.experiments.virtual_test import DEFAULT_MAX_REPS, DEFAULT_STEP, MAX_REPS

    _add_subject(v)
    v.add_argument("--load", type=limit_type("m_stack"), metavar="KG",
                   help="stack mass of the set [kg] (with --find-nrm: the first trial)")
    v.add_argument("--find-nrm", type=POSITIVE_REPS, metavar="N",
                   help="search the virtual N-RM [kg] for N repetitions")
    v.add_argument("--max-reps", type=limit_type("virtual_max_reps"),
                   default=DEFAULT_MAX_REPS, metavar="N",
                   help=f"end the set after this many repetitions (default "
                        f"{DEFAULT_MAX_REPS})")
    _add_trainer(v)
    _add_run_options(v, DEFAULT_STEP)
    v.add_argument("--json", action="store_true", help="print one JSON object")
    v.add_argument("--plot", metavar="FIG.png",
                   help="write a figure of phi, phi_ref, a and fit over time")
    add_fmu_kind_option(v)
    v.set_defaults(func=cmd_virtual_test)


def _build_device_study(d):
    from nrm.experiments.device_study import MAX_COUNT, MAX_POINTS
    from nrm.experiments.virtual_test import DEFAULT_MAX_REPS, DEFAULT_STEP, MAX_REPS

    _add_subject(d)
    d.add_argument("--reps", type=POSITIVE_REPS, metavar="N",
                   help="N: the study's virtual N-RM [kg]")
    d.add_argument("--load", type=limit_type("m_stack"), metavar="KG",
                   help="instead of --reps: the repetitions reached at this load [kg]")
    d.add_argument("--vary", action="append", required=True,
                   metavar="PARAM=START:STOP:COUNT",
                   help="a Real TrainerDevice parameter by its FMU name (e.g. F_coulomb "
                        "[N], c_visc [N.s/m], cam_slope [1/rad], Theta_lever [kg.m2]) "
                        f"over COUNT (1..{MAX_COUNT}) values from START to STOP in SI "
                        f"units; repeat for a grid (at most {MAX_POINTS} points); not g, "
                        "v_eps, phi_min, phi_max or phi_rest (no design parameters)")
    d.add_argument("--max-reps", type=limit_type("virtual_max_reps"),
                   default=DEFAULT_MAX_REPS, metavar="N",
                   help=f"with --load: end each set after this many repetitions (default "
                        f"{DEFAULT_MAX_REPS})")
    _add_trainer(d)
    _add_run_options(d, DEFAULT_STEP)
    d.add_argument("-o", "--output", metavar="TABLE.csv",
                   help="write the table, one row per grid point")
    d.add_argument("--plot", metavar="FIG.png", help="write the design-review figure")
    d.add_argument("--json", action="store_true", help="print one JSON object")
    add_fmu_kind_option(d)
    d.set_defaults(func=cmd_device_study)
