"""``nrm prescribe`` on the command line (registered by
:func:`nrm.frontends.cli.build_parser` through :func:`add_commands`): the
options, the text and JSON output and the files (figure, patient report),
checked before any work and written all or none. The prescription itself:
:func:`nrm.frontends.prescribe.prescribe`.
"""

import datetime
import os
import re
import uuid
from pathlib import Path

from nrm.experiments.uncertainty import CONSERVATIVE_LABEL
from nrm.frontends.errors import CliError
from nrm.frontends.mvc_options import add_mvc_options
from nrm.frontends.options import (
    add_body, add_fmu_kind_option, add_theta, limit_type, print_json,
)
from nrm.frontends.prescribe import (
    EXIT_UNRELIABLE, MAX_REPS, MAX_ROWS, METHODS, PATIENT_ID_MAX, MvcSource, prescribe,
)
from nrm.limits import limit


def _reps_range(text):
    """``"15-18"`` or ``"12"`` -> list of N (argparse type), within the
    table's ``prescribe_max_reps`` and ``prescribe_rows``."""
    import argparse
    m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", text)
    allowed = (f"{limit('prescribe_max_reps').allowed()}, one N or a range A-B with A <= B "
               f"of at most {MAX_ROWS} values (e.g. 10 or 15-18)")
    if not m:
        raise argparse.ArgumentTypeError(f"{text!r} is not a repetition range; allowed: "
                                         f"{allowed}")
    a = int(m.group(1))
    b = int(m.group(2)) if m.group(2) else a
    if not (1 <= a <= b <= MAX_REPS and b - a + 1 <= MAX_ROWS):
        raise argparse.ArgumentTypeError(f"{text} is out of range; allowed: {allowed}")
    return list(range(a, b + 1))


def _fit_from_args(args):
    """Read and fit ``args.mvc`` (one recording or repeated trials) with the
    shared MVC options: device exports, onset/baseline/release detection,
    plausibility and adequacy warnings. None when theta is given instead."""
    from nrm.frontends.mvc_options import fit_from_args
    result = fit_from_args(args, "prescribe")
    if result is None:
        return None
    trials = getattr(result, "trials", None)
    first = trials[0] if trials else result        # the recording the report shows
    d = first.detection
    release = float(first.raw.time[-1]) if d.release is None else d.release
    return MvcSource(result.fit, first.raw, (d.onset, release), result.duration,
                     d.baseline if d.has_baseline else 0.0, list(result.warnings),
                     result, tuple(str(m) for m in args.mvc), list(result.notes))


def _patient_id(text):
    """``--patient-id``: 1..PATIENT_ID_MAX printable characters (argparse type)."""
    import argparse
    value = text.strip()
    allowed = (f"1 to {PATIENT_ID_MAX} printable characters (letters, digits, spaces, "
               "punctuation)")
    if not value or len(value) > PATIENT_ID_MAX or not value.isprintable():
        raise argparse.ArgumentTypeError(f"{text[:PATIENT_ID_MAX]!r} is not a patient ID; "
                                         f"allowed: {allowed}")
    return value


def _iso_date(text):
    """``--date``: an ISO calendar date YYYY-MM-DD (argparse type)."""
    import argparse
    if re.fullmatch(r"\d{4}-\d{2}-\d{2}", text.strip()):
        try:
            return datetime.date.fromisoformat(text.strip()).isoformat()
        except ValueError:
            pass
    raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a date; allowed: an ISO date "
                                     "YYYY-MM-DD (e.g. 2026-03-01)")


def _check_output(path, option, others):
    """Fail before any work when ``path`` cannot take the output of ``option``."""
    target = Path(path)
    folder = target.parent
    if not folder.is_dir():
        raise CliError(f"nrm prescribe: cannot write {option} {path}: folder {folder} "
                       "does not exist")
    if target.is_dir():
        raise CliError(f"nrm prescribe: cannot write {option} {path}: it is a folder; give a "
                       "file name")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CliError(f"nrm prescribe: cannot write {option} {path}: folder {folder} is not "
                       "writable")
    if target.exists() and not os.access(target, os.W_OK):
        raise CliError(f"nrm prescribe: cannot write {option} {path}: the file is not "
                       "writable")
    for other_option, other in others:
        if other is None:
            continue
        try:
            same = target.resolve() == Path(other).resolve()
        except OSError:
            same = False
        if same:
            raise CliError(f"nrm prescribe: {option} {path} is also {other_option}; give "
                           "another file name")


def _write_all(files):
    """Write ``files`` [(path, bytes)] all or none.

    Every file goes to a temporary file beside its target and is flushed to
    disk (fsync) before any target is touched; then each is renamed into
    place (os.replace). If writing a temporary fails, nothing is replaced;
    if a rename fails, the files already put in place are removed again.
    """
    staged = []
    try:
        for path, data in files:
            target = Path(path)
            tmp = target.parent / f".{target.name}.{uuid.uuid4().hex}.tmp"
            staged.append((tmp, target))
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise
    placed = []
    try:
        for tmp, target in staged:
            os.replace(tmp, target)
            placed.append(target)
    except BaseException:
        for target in placed:
            target.unlink(missing_ok=True)
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise


def _subject_and_source(args):
    from nrm.subject import Subject
    src = _fit_from_args(args)        # also refuses --mvc beside theta options
    if src is not None:
        M_max, T_s, fit_min, T_fat = src.fit.theta
    else:
        M_max, T_fat, fit_min, T_s = args.m_max, args.t_fat, args.fit_min, args.t_s
    subject = Subject(M_max=M_max, T_fat=T_fat, fit_min=fit_min, T_s=T_s,
                      shoulder_height=args.shoulder_height, body_mass=args.body_mass)
    return subject, src


def _fmt(x, digits=1):
    return "-" if x is None else f"{x:.{digits}f}"


def _fmt_ci(ci):
    return "-" if ci is None else f"{ci[0]:.1f}-{ci[1]:.1f}"


def table_lines(rx):
    """The text table of a :class:`Prescription` (loads in kg)."""
    head = (f"{'N':>3}  {'closed form':>10} {'95 % CI':>11} {'simulated':>9} {'95 % CI':>11} "
            f"{'low 95 %':>8} {'% 1-RM':>6} {'Epley':>6} {'Brzycki':>7} {'Mayhew':>6}")
    lines = [head]
    for r in rx.rows:
        mark = " <" if r.reps == rx.chosen_reps else ""
        n = f"{r.reps}*" if r.extrapolated else f"{r.reps} "
        lines.append(f"{n:>4}{_fmt(r.closed_form_kg, 2):>11} {_fmt_ci(r.closed_form_kg_ci):>11} "
                     f"{_fmt(r.simulated_kg, 2):>9} {_fmt_ci(r.simulated_kg_ci):>11} "
                     f"{_fmt(r.conservative_kg, 2):>8} {r.percent_1rm:6.1f} "
                     f"{_fmt(r.epley_kg):>6} {_fmt(r.brzycki_kg):>7} {_fmt(r.mayhew_kg):>6}{mark}")
    lines.append(f"low 95 % = the {CONSERVATIVE_LABEL}, not a safety margin (see the note)")
    plates = rx.plate_loads()
    if plates:
        lines.append(f"on the machine's {rx.weight_step:g} kg steps (rounded down): " + ", ".join(
            f"N = {n}: {'-' if v is None else f'{v:g}'} kg" for n, v in plates.items()))
    if any(r.extrapolated for r in rx.rows):
        lines.append("* = extrapolated beyond the MVC (see the note marked *)")
    return lines


def population_reps_text(rx):
    """With a target: the N each population formula gives for it, as text."""
    if rx.population_reps is None:
        return None
    from nrm.formulas.population import LABELS
    parts = [f"{LABELS[k]} N = {'-' if v is None else f'{v:.1f}'}"
             for k, v in rx.population_reps.items()]
    return (f"the population formulas give {rx.target_percent:g} % of the 1-RM at: "
            + ", ".join(parts))


def unreliable_line(rx):
    """The text output's ``UNRELIABLE:`` line, or None when reliable."""
    if rx.reliable:
        return None
    far = any(r.extrapolated for r in rx.prescribed_rows)
    return ("UNRELIABLE: " + "; ".join(rx.unreliable_reasons) + "; check the recording "
            "(or repeat it" + (", longer" if far else "") + ") before using the load")


def cmd_prescribe(args):
    from nrm.frontends.report import patient_report_html, relation_png

    others = [("--mvc", m) for m in (args.mvc or [])]
    if args.plot:
        if Path(args.plot).suffix.lower() != ".png":
            raise CliError(f"nrm prescribe: --plot {args.plot}: the figure must be a .png file "
                           "(the relation is drawn as a PNG image)")
        _check_output(args.plot, "--plot", others + [("-o", args.output)])
    if args.output:
        _check_output(args.output, "-o", others)
        if Path(args.output).suffix.lower() not in (".html", ".htm"):
            raise CliError(f"nrm prescribe: -o {args.output}: the report is an HTML page; "
                           "give a .html file (print it to PDF from the browser)")
    day = args.date or datetime.date.today().isoformat()
    subject, src = _subject_and_source(args)
    rx = prescribe(subject, reps=args.reps, percent_1rm=args.percent_1rm, method=args.method,
                   fit=None if src is None else src.fit, fit_tilde=args.fit_tilde,
                   mvc_duration=20.0 if src is None else src.duration_s,
                   recording_warnings=() if src is None else src.warnings,
                   recording_notes=() if src is None else src.notes,
                   weight_step=args.weight_step)
    # Every byte first, then all files or none.
    files, written = [], {}
    if args.plot:
        files.append((args.plot, relation_png(rx)))
        written["plot"] = str(args.plot)
    if args.output:
        html = patient_report_html(rx, recording=None if src is None else src.recording,
                                   window=None if src is None else src.window,
                                   warnings=rx.warnings,
                                   baseline=0.0 if src is None else src.baseline,
                                   patient_id=args.patient_id, date=day,
                                   source=src)
        files.append((args.output, html.encode("utf-8")))
        written["report"] = str(args.output)
    _write_all(files)
    if args.strict and not rx.reliable:
        args.exit_status = EXIT_UNRELIABLE
    if args.json:
        out = rx.as_dict()
        out["patient_id"] = args.patient_id
        out["date"] = day
        out["recordings"] = [] if src is None else list(src.files)
        out["trials"] = 0 if src is None else len(src.trials)
        if src is not None:
            out["mvc"] = src.result.as_dict()
        out["outputs"] = written
        print_json(out)
        return
    s = subject
    if args.patient_id:
        print(f"patient {args.patient_id}, {day}")
    if src is not None:
        from nrm.frontends.mvc_options import describe
        for line in describe(src.result):
            print(line)
        kind = (f"joint fit of {len(src.trials)} trials" if len(src.trials) > 1
                else "MVC fit")
        source = f"{kind} of {', '.join(src.files)} ({src.fit.model})"
    else:
        source = "theta given"
    print(f"theta ({source}): M_max = {s.M_max:.2f} N.m, T_s = {s.T_s:.3f} s, "
          f"fit_min = {s.fit_min:.3f}, T_fat = {s.T_fat:.2f} s; h_S = {s.shoulder_height:g} m, "
          f"m_P = {s.body_mass:g} kg")
    label = "simulated" if rx.anchor == "simulate" else "closed-form"
    print(f"individual 1-RM ({label}) {rx.one_rm_kg:.2f} kg; loads in kg; population "
          "formulas anchored at it")
    if rx.target_percent is not None:
        print(f"{rx.target_percent:g} % of the 1-RM: N = {rx.chosen_reps} (marked <)")
        print(population_reps_text(rx))
    for line in table_lines(rx):
        print(line)
    print(f"recommendation: {rx.recommendation()['text']}")
    for w in rx.warnings:
        print(f"warning: {w}")
    for n in rx.notes:
        print(f"note: {n}")
    line = unreliable_line(rx)
    if line:
        print(line)
    for label, path in written.items():
        print(f"wrote {label} {path}")


def add_commands(sub):
    """Add ``prescribe`` to the subparsers ``sub`` (``nrm``'s own parser adds
    it lazily, :func:`build_options` on first use)."""
    build_options(sub.add_parser("prescribe", help="training-load table from the "
                                 "individual N-RM, beside Epley, Brzycki and Mayhew; "
                                 "patient report"))


def build_options(p):
    """Add the options of ``nrm prescribe`` to the parser ``p``."""
    add_theta(p, required=False)
    add_body(p)
    add_mvc_options(p)
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--percent-1rm", type=limit_type("percent_1rm"), metavar="P",
                       help="the N whose individual N-RM is closest to P %% of the "
                            "individual 1-RM, and the table around it")
    which.add_argument("--reps", type=_reps_range, metavar="N|A-B",
                       help=f"the table's repetitions: one N or a range A-B (1..{MAX_REPS}, "
                            f"at most {MAX_ROWS} rows; the table's prescribe_max_reps and "
                            "prescribe_rows); refused before any work beyond prescribe_steps")
    p.add_argument("--method", choices=METHODS, default="both",
                   help="individual N-RM by the closed form eq. (21), the iterative "
                        "simulation, or both (default); the simulated 1-RM anchors the "
                        "table unless closed-form")
    p.add_argument("--fit-tilde", choices=("fit_min", "stationary"), default="fit_min",
                   help="corrected minimal fitness of eq. (21) (default fit_min, as the paper)")
    add_fmu_kind_option(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE.png",
                   help="write the individual relation against the population curves")
    p.add_argument("-o", "--output", metavar="REPORT.html",
                   help="write a self-contained one-page patient report (HTML, printable)")
    p.add_argument("--patient-id", type=_patient_id, metavar="ID", default=None,
                   help=f"patient identifier shown in the report's header, the text and "
                        f"the JSON (1 to {PATIENT_ID_MAX} printable characters)")
    p.add_argument("--date", type=_iso_date, metavar="YYYY-MM-DD", default=None,
                   help="date of the assessment shown in the report (ISO date; default: "
                        "today)")
    p.add_argument("--weight-step", metavar="KG", default=None,
                   type=limit_type("weight_step"),
                   help="the machine's load step [kg] (its plates): the recommended starting "
                        "load is rounded down to a multiple of it (default 0.5 kg; "
                        f"allowed: {limit('weight_step').allowed()})")
    p.add_argument("--strict", action="store_true",
                   help=f"exit with code {EXIT_UNRELIABLE} (after writing every output) when "
                        "the prescription is unreliable: any warning on the recording, its "
                        "fit, the predictions or their intervals, an interval that could "
                        "not be computed, or a prescribed N beyond 2.5 times the MVC; "
                        "without --strict the exit code is 0 and the output says "
                        "UNRELIABLE (JSON \"reliable\": false)")
    p.set_defaults(func=cmd_prescribe, exit_status=0)
