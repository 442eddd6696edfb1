"""The options shared by several commands: the MVC recording options of
every command that fits a recording (the FMU kind is in :mod:`nrm.frontends.options`).

``nrm mvc fit FILE...`` and the commands taking ``--mvc FILE...``
(``predict``, ``ssp export``, and any other through :func:`add_mvc_options`
and :func:`fit_from_args`) read device exports the same way: columns,
units, the model, one file or several trials. SI units: time [s], moment [N.m].
"""

from nrm.frontends.errors import CliError
from nrm.frontends.options import limit_type

#: The theta options that conflict with --mvc (dest -> option).
THETA_OPTIONS = {"m_max": "--m-max", "t_fat": "--t-fat", "fit_min": "--fit-min",
                 "t_s": "--t-s"}


#: Help of --fmu-kind, the same for every command that runs the FMUs.
def _unit_type(kind):
    """An argparse type: a unit spelling (any case) -> its canonical name."""
    import argparse

    from nrm.experiments.units import MOMENT_UNIT_HELP, TIME_UNIT_HELP, canonical_unit
    allowed = TIME_UNIT_HELP if kind == "time" else MOMENT_UNIT_HELP

    def parse(text):
        unit = canonical_unit(text, kind)
        if unit is None:
            raise argparse.ArgumentTypeError(f"{text!r} is not a {kind} unit; allowed: {allowed}")
        return unit
    parse.__name__ = f"{kind} unit"
    return parse


#: --model help: when to choose which.
MODEL_HELP = (
    "MVC model to fit. eq13 (default): the paper's product form of eq. (13), as its "
    "Table 1 was fitted; it is biased against a real first-order sensor: M_max high and "
    "fit_min low by about (1 - fit_min) T_s/T_fat (about 0.7 %% for T_s = 0.11 s, T_fat = "
    "7 s), more for a slow sensor or fast fatigue. exact-lag: the sensor lag of eq. (12) "
    "solved exactly, what the FMU's isometric mode emulates; choose it to recover theta "
    "without that bias (e.g. for files from 'nrm mvc emulate') or when T_s/T_fat is not small")


def add_recording_options(parser):
    """``--time-column``, ``--moment-column``, ``--time-unit``, ``--moment-unit``, ``--model``."""
    from nrm.experiments.units import MOMENT_UNIT_HELP, TIME_UNIT_HELP
    g = parser.add_argument_group(
        "MVC recording (device exports; detected from the header where unambiguous)",
        "A text file with a header line naming the columns: comma, semicolon or tab "
        "delimiters; decimal commas (1,25) with semicolon or tab; a UTF-8 byte-order mark; "
        "device metadata lines before the header; any time origin and uneven sampling. "
        "Rows with a blank, text, non-finite or absurd (beyond 1e9) cell (up to 1 % of "
        "the rows) and summary "
        "lines after the data are dropped with a note. An .xlsx workbook is read like a "
        "CSV (its first sheet, or --sheet); export other formats (.xls, .ods) as CSV or "
        "xlsx. Spikes and dropouts are left out of the fit with a note; clipping in the "
        "contraction makes the prediction unreliable.")
    g.add_argument("--time-column", metavar="NAME", default=None,
                   help="header name or 1-based number of the time column (default: "
                        "detected, e.g. time_s, 'Time [s]', time_ms)")
    g.add_argument("--moment-column", metavar="NAME", default=None,
                   help="header name or 1-based number of the moment column (default: "
                        "detected, e.g. moment_Nm, 'Moment (Nm)', torque_ftlb)")
    g.add_argument("--time-unit", type=_unit_type("time"), default=None, metavar="UNIT",
                   help=f"unit of the time column: {TIME_UNIT_HELP} (default: from the header)")
    g.add_argument("--moment-unit", type=_unit_type("moment"), default=None, metavar="UNIT",
                   help=f"unit of the moment column: {MOMENT_UNIT_HELP} (default: from the "
                        "header)")
    g.add_argument("--model", choices=("eq13", "exact-lag"), default="eq13",
                   help=MODEL_HELP)
    add_choice_options(g)
    return g


def add_choice_options(g, each=""):
    """``--sheet``, ``--contraction``, ``--filter-hz`` (the choices a
    recording's messages point to) on the parser or group ``g``; ``each``:
    words saying which recordings they apply to (e.g. "of every mvc_csv
    recording")."""
    for_each = f" ({each})" if each else ""
    g.add_argument("--sheet", metavar="NAME", default=None,
                   help="of an .xlsx workbook: the sheet's name or 1-based number (default: "
                        f"the first sheet){for_each}")
    g.add_argument("--contraction", metavar="K", type=limit_type("recording_contraction"),
                   default=None,
                   help="of several contractions in one recording, fit the K-th (1-based; "
                        f"{_allowed('recording_contraction')}; default: several are an "
                        f"error){for_each}")
    g.add_argument("--filter-hz", metavar="HZ", type=limit_type("filter_hz"),
                   default=None,
                   help="the device's low-pass filter cut-off [Hz], below half the sampling "
                        "rate: noted with the fit (correlated residuals are then expected; "
                        f"the AR(1) intervals cover them){for_each}")
    return g


def choice_options(args):
    """The ``sheet``, ``contraction`` and ``filter_hz`` of parsed ``args``."""
    return {name: getattr(args, name, None) for name in ("sheet", "contraction", "filter_hz")}


def _allowed(name):
    from nrm.limits import limit
    return "allowed: " + limit(name).allowed()


def add_mvc_options(parser, required=False):
    """``--mvc FILE...`` plus the recording options.

    Where the parser also has the theta options (``--m-max`` etc.), their
    conflict with ``--mvc`` is detected by :func:`fit_from_args`: the
    ``--t-s`` default is replaced by None here and restored there.
    """
    parser.add_argument(
        "--mvc", metavar="FILE.csv", nargs="+", required=required, default=None,
        help="MVC recording(s) to fit instead of giving theta: time [s or ms] and moment "
             "[N.m, kN.m or ft.lbf] columns; comma, semicolon or tab; several files are "
             "repeated trials, fitted jointly")
    add_recording_options(parser)
    t_s = next((a for a in parser._actions if a.dest == "t_s"), None)
    if t_s is not None:
        parser.set_defaults(t_s=None, _t_s_default=t_s.default)


def read_options(args):
    """The column and unit arguments of :func:`nrm.experiments.recording.read_recording`."""
    return {"time_column": args.time_column, "moment_column": args.moment_column,
            "time_unit": args.time_unit, "moment_unit": args.moment_unit,
            **choice_options(args)}


def fit_files(files, args):
    """Fit one recording (:class:`RecordingFit`) or several trials (:class:`TrialsFit`)."""
    from nrm.experiments.recording import fit_recording
    from nrm.experiments.trials import fit_trials
    files = list(files)
    if len(files) == 1:
        return fit_recording(files[0], model=args.model, **read_options(args))
    return fit_trials(files, model=args.model, **read_options(args))


def fit_from_args(args, command):
    """The MVC result of ``--mvc``, or None when theta is given instead.

    ``--mvc`` beside any of ``--m-max``, ``--t-fat``, ``--fit-min``,
    ``--t-s`` is a :class:`CliError` (exit 2). Without ``--mvc`` the
    ``--t-s`` default is restored and the missing theta options are an error.

    Returns
    -------
    RecordingFit, TrialsFit or None
        Both have ``theta``, ``fit`` (the MvcFit used), ``duration`` (the
        contraction [s]), ``warnings`` and ``as_dict()``.
    """
    if getattr(args, "t_s", 0) is None:
        args.t_s = None if args.mvc else getattr(args, "_t_s_default", 0.11)
    if args.mvc:
        given = [opt for dest, opt in THETA_OPTIONS.items() if getattr(args, dest, None) is not None]
        if given:
            raise CliError(f"nrm {command}: --mvc conflicts with {', '.join(given)}: give "
                           "either an MVC recording or theta, not both")
        return fit_files(args.mvc, args)
    missing = [opt for dest, opt in THETA_OPTIONS.items()
               if dest != "t_s" and hasattr(args, dest) and getattr(args, dest) is None]
    if missing:
        raise CliError(f"nrm {command}: give {', '.join(missing)} or --mvc FILE.csv")
    return None


def describe(result):
    """Text lines on what was read and detected (one recording or several trials)."""
    trials = getattr(result, "trials", None)
    lines = []
    for n, r in enumerate(trials or [result], 1):
        raw, d = r.raw, r.detection
        delim = {",": "comma", ";": "semicolon", "\t": "tab"}[raw.delimiter]
        head = f"trial {n}: " if trials else ""
        lines.append(
            f"{head}{raw.source}: {raw.time.size} samples, {delim}-separated, decimal "
            f"{raw.decimal!r}{', BOM' if raw.bom else ''}; time {raw.time_column!r} "
            f"[{raw.time_unit}], moment {raw.moment_column!r} [{raw.moment_unit}]")
        release = "none (the recording ends in the contraction)" if d.release is None \
            else f"{d.release:.3f} s"
        if d.has_baseline:
            base = (f"baseline {d.baseline:.3f} N.m"
                    f"{'' if d.baseline_before else ' after the release'} (removed"
                    f"{f', drift {d.drift:.3g} N.m/s' if d.drift else ''}), noise SD "
                    f"{d.noise:.3f} N.m")
        else:
            base = "no baseline before the contraction (time origin one sample before it)"
        lines.append(f"  onset {d.onset:.3f} s, release {release}, contraction "
                     f"{d.duration:.2f} s; {base}")
    return lines


def merge_warnings(mvc_warnings, other):
    """The MVC's warnings, then the others without repeats: an exact
    repeat, or "NAME = ... is implausible" about a parameter the MVC's
    warnings already call implausible (both quote the table's one range)."""
    out = list(mvc_warnings)
    flagged = {w.split(" = ")[0] for w in out if " is physiologically implausible" in w}
    for w in other:
        name = w.split(" = ")[0]
        if w in out or (" is implausible" in w and name in flagged):
            continue
        out.append(w)
    return out


#: What a prediction's own warnings are about: (words in the text, topic, advice).
_TOPICS = (
    (("body_mass", "shoulder_height"), "the body data", "the body mass and shoulder height"),
    (("repetitions last",), "the set's duration beyond the MVC recording",
     "whether fewer repetitions (or a longer MVC) fit the purpose"),
    (("interval", "draws"), "the uncertainty interval", None),
    (("M_max", "T_fat", "fit_min", "T_s"), "the parameters", "the recording"),
)


def unreliable_line(mvc_warnings, warnings):
    """The text ``UNRELIABLE: ...`` naming what the ``warnings`` (all of
    them, the MVC's first) are about, or None when there are none."""
    if not warnings:
        return None
    mvc_set = set(mvc_warnings)
    topics, advice = {}, []
    for w in warnings:
        if w in mvc_set:
            topic, tip = "the MVC recording and its fit", "the recording (or repeat it)"
        else:
            topic, tip = "the prediction", None
            for words, name, hint in _TOPICS:
                if any(x in w for x in words):
                    topic, tip = name, hint
                    break
        topics.setdefault(topic, []).append(w)
        if tip and tip not in advice:
            advice.append(tip)
    about = "; ".join(f"on {topic}: {warning_names(ws)}" for topic, ws in topics.items())
    check = f"check {' and '.join(advice)} before using the load" if advice else \
        "read them before using the load"
    return f"UNRELIABLE: {_count(len(warnings))} above, {about}; {check}"


def _count(n):
    return f"{n} warning{'s' if n != 1 else ''}"


def warning_name(text, most=90):
    """A warning's short name: its text up to the first colon (the rest is
    the detail and the advice), at most ``most`` characters (cut at a word)."""
    head = " ".join(str(text).split()).split(": ")[0].rstrip(" .;")
    if len(head) <= most:
        return head
    return head[:most].rsplit(" ", 1)[0] + " ..."


def warning_names(warnings):
    """The short names of ``warnings`` (:func:`warning_name`) in quotes, joined."""
    names = []
    for w in warnings:
        name = warning_name(w)
        if name not in names:
            names.append(name)
    return "; ".join(f"'{n}'" for n in names)


def note_lines(result):
    """``note: ...`` lines of an MVC result's notes (nothing that makes it unreliable)."""
    return [f"note: {n}" for n in getattr(result, "notes", ())]


def model_note(fit):
    """One line: which model was fitted and its known bias."""
    if fit.model == "eq13":
        return (f"model eq13 (the paper's product form, eq. 13): against a first-order sensor "
                f"M_max is biased high and fit_min low by about (1 - fit_min) T_s/T_fat = "
                f"{100 * fit.model_bias:.2g} %, more than its standard error when the noise "
                "is low; --model exact-lag removes that bias")
    return ("model exact-lag (the sensor lag of eq. 12 solved exactly, as the FMU emulates "
            "it): no product-form bias")


def fit_summary(fit):
    """One line: the four parameters."""
    return (f"M_max = {fit.M_max:.2f} N.m, T_s = {fit.T_s:.3f} s, fit_min = {fit.fit_min:.3f}, "
            f"T_fat = {fit.T_fat:.2f} s")
