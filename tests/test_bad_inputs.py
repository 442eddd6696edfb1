"""The bad-input table: every row is one input a user may give by mistake or
on purpose, and what they get. ``docs/bad-inputs.md`` is generated from
:data:`ROWS` by ``tools/make_bad_inputs_doc.py`` (checked below).

CLI rows: exit code 2, exactly one short line on stderr that holds the
row's text, nothing on stdout, no traceback, no "internal error", and no
new, changed or half-written file anywhere (the input folder, the output
folder with its earlier good file, the read-only folder). API rows: a
``ValueError`` (or its documented subclass ``SspError``) whose message holds
the row's text, which names the argument.

To add rows (e.g. for a new command): append ``Row``s to :data:`ROWS`, run
``python tools/make_bad_inputs_doc.py`` and commit both files. Placeholders
in ``argv``: ``{in}`` the folder of the input files made by ``make_inputs``
of ``bad_input_files.py``, ``{out}`` an output folder holding ``previous.csv``,
``{ro}`` a read-only folder.
"""

import math
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Reasons of the rows that today's code fails on, for another part of the
#: work: they are ``xfail(strict=True)`` and turn into failures once fixed.
LIMITS = "limits table"            # a numeric range or a limit on work (issue 10, 1-2)


@dataclass(frozen=True)
class Row:
    """One bad input. ``argv`` (CLI) or ``call`` (API, ``call(files)``)."""
    id: str
    command: str
    input: str
    gets: str                      # text of the one stderr line / the ValueError
    argv: tuple = ()
    call: object = field(default=None, compare=False)
    xfail: str = None              # LIMITS: today's code fails the row
    today: str = ""                # what today's code does instead (xfail rows)
    timeout: float = None          # a separate process, killed after this [s]

    @property
    def is_api(self):
        return self.call is not None


THETA = ("--m-max", "119.82", "--t-fat", "6.99", "--fit-min", "0.58")
BODY = ("--shoulder-height", "0.68", "--body-mass", "60")
SUBJECT = THETA + BODY
STUDY = ("--load", "20", "--vary", "F_coulomb=0:10:2")


def _cli(id, command, input, argv, gets, **kw):
    return Row(id, "nrm " + command, input, gets, argv=tuple(command.split()) + tuple(argv),
               **kw)


def _api(id, command, input, call, gets, **kw):
    return Row(id, command, input, gets, call=call, **kw)


def _csv_rows(cmd, extra=()):
    """The hostile recordings, for a command that reads one (``{mvc}`` is
    where the file goes in ``extra``; a bare command takes it first)."""
    files = [
        ("empty", "empty file (0 bytes)", "the file is empty", None, ""),
        ("header-only", "header line only", "no rows of numbers found", None, ""),
        ("garbage", "binary garbage (all 256 byte values)", "garbage.csv: not a text file",
         None, ""),
        ("latin1", "not UTF-8 (a Latin-1 byte)", "latin1.csv", None, ""),
        ("long-line", "one 2 MB line", "long-line.csv", None, ""),
        ("nan", "a NaN moment", "non-finite", None, ""),
        ("inf", "an inf moment", "non-finite", None, ""),
        ("text", "a word where a number belongs", "line 22: '0.3', 'abc' are not two numbers",
         None, ""),
        ("one-column", "one column only", "no comma, semicolon or tab between the columns",
         None, ""),
        ("few", "3 samples", "at least 8 samples", None, ""),
        ("unsorted", "time stamps not increasing", "must increase strictly", None, ""),
        ("missing", "a file that does not exist", "missing.csv: no such file", None, ""),
    ]
    rows = []
    for name, what, gets, xf, today in files:
        path = f"{{in}}/{name}.csv"
        argv = tuple(path if a == "{mvc}" else a for a in extra) if extra else (path,)
        rows.append(_cli(f"{cmd.replace(' ', '-')}-csv-{name}", cmd, f"recording: {what}",
                         argv, gets, xfail=xf, today=today))
    return rows


ROWS = [
    # --- predict ---------------------------------------------------------------
    _cli("predict-nan", "predict", "--m-max nan", ("--m-max", "nan") + THETA[2:] + BODY
         + ("--reps", "10"), "--m-max: nan is out of range"),
    _cli("predict-inf", "predict", "--t-fat inf", THETA[:2] + ("--t-fat", "inf") + THETA[4:]
         + BODY + ("--reps", "10"), "--t-fat: inf is out of range"),
    _cli("predict-minus-inf", "predict", "--fit-min=-inf", THETA[:4] + ("--fit-min=-inf",)
         + BODY + ("--reps", "10"), "--fit-min: -inf is out of range"),
    _cli("predict-minus-inf-option", "predict", "--fit-min -inf (read as an option)",
         THETA[:4] + ("--fit-min", "-inf") + BODY + ("--reps", "10"),
         "argument --fit-min: expected one argument"),
    _cli("predict-1e309", "predict", "--m-max 1e309 (overflows to inf)",
         ("--m-max", "1e309") + THETA[2:] + BODY + ("--reps", "10"),
         "--m-max: 1e309 is out of range"),
    _cli("predict-minus-zero", "predict", "--body-mass -0", SUBJECT[:8] + ("--body-mass", "-0",
         "--reps", "10"), "--body-mass: -0 is out of range"),
    _cli("predict-string", "predict", "--m-max abc (a word)", ("--m-max", "abc") + THETA[2:]
         + BODY + ("--reps", "10"), "--m-max: 'abc' is not a number"),
    _cli("predict-reps-fraction", "predict", "--reps 10.5", SUBJECT + ("--reps", "10.5"),
         "--reps: 10.5 is not a whole number"),
    _cli("predict-reps-zero", "predict", "--reps 0", SUBJECT + ("--reps", "0"),
         "--reps: 0 is out of range"),
    _cli("predict-no-theta", "predict", "neither theta nor --mvc", BODY + ("--reps", "10"),
         "give --m-max, --t-fat, --fit-min or --mvc FILE.csv"),
    _cli("predict-mvc-and-theta", "predict", "--mvc and --m-max together",
         ("--mvc", "{in}/good.csv", "--m-max", "100") + BODY + ("--reps", "10"),
         "not both", timeout=60),
    _cli("predict-method", "predict", "--method guess", SUBJECT + ("--reps", "10", "--method",
         "guess"), "invalid choice: 'guess'"),
    _cli("predict-reps-huge", "predict", "--reps 100000 (23 s of work)",
         SUBJECT + ("--reps", "100000"), "--reps", timeout=10),
    _cli("predict-reps-huge-int", "predict", "--reps 10**20", SUBJECT + ("--reps", "1" + "0" * 20),
         "--reps", timeout=10),
    _cli("predict-tiny-m-max", "predict", "--m-max 1e-300", ("--m-max", "1e-300") + THETA[2:]
         + BODY + ("--reps", "10"), "--m-max", timeout=60),
    _cli("predict-tiny-shoulder", "predict", "--shoulder-height 1e-9",
         THETA + ("--shoulder-height", "1e-9", "--body-mass", "60", "--reps", "10"),
         "--shoulder-height", timeout=60),
    _cli("predict-tiny-t-fat", "predict", "--t-fat 1e-300",
         THETA[:2] + ("--t-fat", "1e-300") + THETA[4:] + BODY + ("--reps", "10"), "--t-fat",
         timeout=60),
    *_csv_rows("predict", ("--mvc", "{mvc}") + BODY + ("--reps", "10")),
    _cli("predict-mvc-dev-zero", "predict", "--mvc /dev/zero (a device, endless)",
         ("--mvc", "/dev/zero") + BODY + ("--reps", "10"),
         "cannot read /dev/zero: not a regular file"),
    _cli("predict-mvc-xls", "predict", "--mvc an Excel 97-2003 .xls file",
         ("--mvc", "{in}/old.xls") + BODY + ("--reps", "10"),
         "cannot be read; export the recording as CSV (comma, semicolon or tab) or as .xlsx"),
    _cli("predict-mvc-overflow", "predict", "--mvc with a moment of 1e301",
         ("--mvc", "{in}/overflow.csv") + BODY + ("--reps", "10"),
         "line 12: moment_Nm 1e+301 is beyond +-1e+09 (recording_value"),
    _cli("predict-mvc-sheet-csv", "predict", "--sheet with a CSV file",
         ("--mvc", "{in}/good.csv", "--sheet", "2") + BODY + ("--reps", "10"),
         "sheet = '2' is only for .xlsx workbooks"),
    _cli("predict-contraction-zero", "predict", "--contraction 0",
         ("--mvc", "{in}/good.csv", "--contraction", "0") + BODY + ("--reps", "10"),
         "--contraction: 0 is out of range; allowed: whole numbers 1..100"),
    _cli("predict-contraction-beyond", "predict", "--contraction 2 with one contraction",
         ("--mvc", "{in}/good.csv", "--contraction", "2") + BODY + ("--reps", "10"),
         "contraction = 2 is out of range; allowed: 1 (one contraction found)"),
    _cli("predict-filter-hz-nyquist", "predict", "--filter-hz at or above half the rate",
         ("--mvc", "{in}/good.csv", "--filter-hz", "50") + BODY + ("--reps", "10"),
         "filter_hz = 50 Hz is out of range; allowed: below half the sampling rate"),
    _cli("predict-filter-hz-negative", "predict", "--filter-hz -1",
         ("--mvc", "{in}/good.csv", "--filter-hz=-1") + BODY + ("--reps", "10"),
         "--filter-hz: -1 is out of range"),
    _cli("prescribe-out-pdf", "prescribe", "-o report.pdf (the report is HTML)",
         SUBJECT + ("--reps", "10", "-o", "{out}/report.pdf"),
         "report.pdf: the report is an HTML page; give a .html file"),
    _cli("prescribe-weight-step-zero", "prescribe", "--weight-step 0",
         SUBJECT + ("--reps", "10", "--weight-step", "0"), "--weight-step: 0 is out of range"),
    _cli("predict-mvc-folder", "predict", "--mvc names a folder", ("--mvc", "{in}") + BODY
         + ("--reps", "10"), "Is a directory"),

    # --- mvc emulate -----------------------------------------------------------
    _cli("emulate-out-no-folder", "mvc emulate", "-o in a folder that does not exist",
         THETA + ("-o", "{out}/none/mvc.csv"), "does not exist"),
    _cli("emulate-out-is-folder", "mvc emulate", "-o names a folder", THETA + ("-o", "{out}"),
         "it is a folder"),
    _cli("emulate-out-read-only", "mvc emulate", "-o in a read-only folder",
         THETA + ("-o", "{ro}/mvc.csv"), "cannot write in the folder"),
    _cli("emulate-out-pipe", "mvc emulate", "-o names a named pipe (or a device: /dev/null)",
         THETA + ("-o", "{in}/pipe.csv"), "is not a regular file"),
    _cli("emulate-out-empty", "mvc emulate", "-o '' (empty name)", THETA + ("-o", ""),
         "the file name is empty"),
    _cli("emulate-duration-nan", "mvc emulate", "--duration nan",
         THETA + ("--duration", "nan", "-o", "{out}/mvc.csv"), "--duration: nan is out of range"),
    _cli("emulate-rate-inf", "mvc emulate", "--rate inf",
         THETA + ("--rate", "inf", "-o", "{out}/mvc.csv"), "--rate: inf is out of range"),
    _cli("emulate-noise-negative", "mvc emulate", "--noise -1",
         THETA + ("--noise", "-1", "-o", "{out}/mvc.csv"), "--noise: -1 is out of range"),
    _cli("emulate-seed-huge", "mvc emulate", "--seed 2**64",
         THETA + ("--seed", str(2 ** 64), "-o", "{out}/mvc.csv"), "--seed: 18446744073709551616"),
    _cli("emulate-seed-string", "mvc emulate", "--seed x",
         THETA + ("--seed", "x", "-o", "{out}/mvc.csv"), "--seed: 'x' is not a number"),
    _cli("emulate-fraction-samples", "mvc emulate", "--duration 1 --rate 10.5 (10.5 samples)",
         THETA + ("--duration", "1", "--rate", "10.5", "-o", "{out}/mvc.csv"),
         "duration * rate = 10.5 must be a whole number"),
    _cli("emulate-no-output", "mvc emulate", "no -o", THETA, "required: -o/--output"),
    _cli("emulate-huge-work", "mvc emulate", "--duration 3600 --rate 100000 (3.6e8 samples)",
         THETA + ("--duration", "3600", "--rate", "100000", "-o", "{out}/mvc.csv"),
         "--duration", timeout=60),

    # --- mvc fit -----------------------------------------------------------------
    *_csv_rows("mvc fit"),
    _cli("fit-folder", "mvc fit", "FILE names a folder", ("{in}",), "Is a directory"),
    _cli("fit-wrong-header", "mvc fit", "recording with another header",
         ("{in}/wrong-header.csv",), "none of the columns 'time', 'force' looks like the moment"),
    _cli("fit-no-positive-moment", "mvc fit", "recording of zeros", ("{in}/zeros.csv",),
         "no contraction found"),
    _cli("fit-model", "mvc fit", "--model foo", ("{in}/good.csv", "--model", "foo"),
         "invalid choice: 'foo'"),
    _cli("fit-plot-is-input", "mvc fit", "--plot names the recording itself",
         ("{in}/rec.png", "--plot", "{in}/rec.png"), "is the input recording"),
    _cli("fit-plot-suffix", "mvc fit", "--plot fig.jpg", ("{in}/good.csv", "--plot",
         "{out}/fig.jpg"), "the figure must be a .png, .pdf or .svg file"),
    _cli("fit-plot-no-folder", "mvc fit", "--plot in a folder that does not exist",
         ("{in}/good.csv", "--plot", "{out}/none/fig.png"), "does not exist"),
    _cli("fit-plot-read-only", "mvc fit", "--plot in a read-only folder",
         ("{in}/good.csv", "--plot", "{ro}/fig.png"), "cannot write in the folder"),

    # --- invert ------------------------------------------------------------------
    _cli("invert-load-nan", "invert", "--load nan", SUBJECT + ("--load", "nan", "-o",
         "{out}/a.csv"), "--load: nan is out of range"),
    _cli("invert-load-negative", "invert", "--load -3", SUBJECT + ("--load", "-3", "-o",
         "{out}/a.csv"), "--load: -3 is out of range"),
    _cli("invert-reps-zero", "invert", "--reps 0", SUBJECT + ("--load", "30", "--reps", "0",
         "-o", "{out}/a.csv"), "--reps: 0 is out of range"),
    _cli("invert-interval-zero", "invert", "--interval 0", SUBJECT + ("--load", "30",
         "--interval", "0", "-o", "{out}/a.csv"), "--interval: 0 is out of range"),
    _cli("invert-out-and-plot-same", "invert", "-o and --plot the same file",
         SUBJECT + ("--load", "30", "-o", "{out}/a.png", "--plot", "{out}/a.png"),
         "is also given to -o"),
    _cli("invert-out-is-folder", "invert", "-o names a folder", SUBJECT + ("--load", "30",
         "-o", "{out}"), "it is a folder"),
    _cli("invert-out-read-only", "invert", "-o in a read-only folder", SUBJECT + ("--load",
         "30", "-o", "{ro}/a.csv"), "cannot write in the folder"),
    _cli("invert-plot-no-folder", "invert", "--plot in a folder that does not exist (-o fine)",
         SUBJECT + ("--load", "30", "-o", "{out}/a.csv", "--plot", "{out}/none/a.png"),
         "does not exist"),
    _cli("invert-plot-suffix", "invert", "--plot a.txt", SUBJECT + ("--load", "30", "-o",
         "{out}/a.csv", "--plot", "{out}/a.txt"), "the figure must be a .png, .pdf or .svg"),
    _cli("invert-tiny-interval", "invert", "--interval 1e-6 (MemoryError)",
         SUBJECT + ("--load", "30", "--interval", "1e-6", "-o", "{out}/a.csv"),
         "allowed: at most 100000 (invert_samples)", timeout=10),
    _cli("invert-huge-work", "invert", "--reps 100 --interval 1e-4 (minutes of work)",
         SUBJECT + ("--load", "30", "--reps", "100", "--interval", "1e-4", "-o", "{out}/a.csv"),
         "allowed: at most 100000 (invert_samples)", timeout=10),

    # --- curve ---------------------------------------------------------------------
    _cli("curve-max-reps-small", "curve", "--max-reps 2", SUBJECT + ("--max-reps", "2"),
         "--max-reps: 2 is out of range"),
    _cli("curve-max-reps-huge", "curve", "--max-reps 10**20", SUBJECT + ("--max-reps",
         "1" + "0" * 20), "--max-reps: 100000000000000000000 is out of range"),
    _cli("curve-string", "curve", "--fit-min half", THETA[:4] + ("--fit-min", "half") + BODY,
         "--fit-min: 'half' is not a number"),
    _cli("curve-plot-is-folder", "curve", "--plot names a folder", SUBJECT + ("--plot",
         "{in}/folder.png"), "it is a folder"),
    _cli("curve-plot-no-folder", "curve", "--plot in a folder that does not exist",
         SUBJECT + ("--plot", "{out}/none/c.png"), "does not exist"),

    # --- paper ---------------------------------------------------------------------
    _cli("paper-unknown-option", "paper", "an unknown option", ("--person", "2"),
         "unrecognized arguments: --person 2"),

    # --- demo ----------------------------------------------------------------------
    _cli("demo-out-is-file", "demo", "--out names a file", ("--out", "{in}/good.csv"),
         "is a file, not a folder"),
    _cli("demo-out-no-parent", "demo", "--out in a folder that does not exist",
         ("--out", "{out}/none/demo"), "does not exist"),
    _cli("demo-out-read-only", "demo", "--out is a read-only folder", ("--out", "{ro}"),
         "cannot write in this folder"),
    _cli("demo-out-in-read-only", "demo", "--out a new folder in a read-only folder",
         ("--out", "{ro}/demo"), "cannot write in the folder"),

    # --- virtual-test --------------------------------------------------------------
    _cli("virtual-no-load", "virtual-test", "neither --load nor --find-nrm", SUBJECT,
         "give --load KG (one set) or --find-nrm N"),
    _cli("virtual-mvc-and-theta", "virtual-test", "--mvc and --m-max together",
         ("--mvc", "{in}/good.csv", "--m-max", "100") + BODY + ("--load", "20"),
         "--mvc conflicts with --m-max"),
    _cli("virtual-load-nan", "virtual-test", "--load nan", SUBJECT + ("--load", "nan"),
         "--load: nan is out of range"),
    _cli("virtual-find-nrm-zero", "virtual-test", "--find-nrm 0", SUBJECT + ("--find-nrm", "0"),
         "--find-nrm: 0 is out of range"),
    _cli("virtual-step-zero", "virtual-test", "--step 0", SUBJECT + ("--load", "20", "--step",
         "0"), "--step: 0 is out of range"),
    _cli("virtual-cam-inf", "virtual-test", "--cam-slope inf", SUBJECT + ("--load", "20",
         "--cam-slope", "inf"), "--cam-slope: inf is out of range"),
    _cli("virtual-plot-suffix", "virtual-test", "--plot f.csv", SUBJECT + ("--load", "20",
         "--plot", "{out}/f.csv"), "the figure must be a .png, .pdf or .svg"),
    _cli("virtual-plot-is-mvc", "virtual-test", "--plot names the --mvc recording",
         ("--mvc", "{in}/rec.png") + BODY + ("--load", "20", "--plot", "{in}/rec.png"),
         "is the --mvc recording"),
    *[r for r in _csv_rows("virtual-test", ("--mvc", "{mvc}") + BODY + ("--load", "20"))
      if r.id.rsplit("-", 1)[-1] in ("empty", "garbage", "nan", "missing")],

    # --- device-study --------------------------------------------------------------
    _cli("study-reps-and-load", "device-study", "--reps and --load together",
         SUBJECT + ("--reps", "10") + STUDY, "give either --reps N"),
    _cli("study-mvc-and-theta", "device-study", "--mvc and theta together",
         ("--mvc", "{in}/good.csv") + SUBJECT + STUDY,
         "--mvc conflicts with --m-max, --t-fat, --fit-min"),
    _cli("study-vary-malformed", "device-study", "--vary F_coulomb",
         SUBJECT + ("--load", "20", "--vary", "F_coulomb"), "expected PARAM=START:STOP:COUNT"),
    _cli("study-vary-nan", "device-study", "--vary F_coulomb=nan:1:2",
         SUBJECT + ("--load", "20", "--vary", "F_coulomb=nan:1:2"), "must be finite numbers"),
    _cli("study-out-and-plot-same", "device-study", "-o and --plot the same file",
         SUBJECT + STUDY + ("-o", "{out}/s.png", "--plot", "{out}/s.png"),
         "is also given to -o"),
    _cli("study-out-is-mvc", "device-study", "-o names the --mvc recording",
         ("--mvc", "{in}/good.csv") + BODY + STUDY + ("-o", "{in}/good.csv"),
         "is the --mvc recording"),
    _cli("study-out-no-folder", "device-study", "-o in a folder that does not exist",
         SUBJECT + STUDY + ("-o", "{out}/none/s.csv"), "does not exist"),
    _cli("study-out-read-only", "device-study", "-o in a read-only folder",
         SUBJECT + STUDY + ("-o", "{ro}/s.csv"), "cannot write in the folder"),

    # --- ssp check (every ssp command reads packages the same way) ---------------
    _cli("ssp-not-zip", "ssp check", "a text file", ("{in}/not-zip.ssp",), "not a zip archive"),
    _cli("ssp-empty", "ssp check", "an empty file", ("{in}/empty.ssp",), "not a zip archive"),
    _cli("ssp-truncated", "ssp check", "the first half of a real package",
         ("{in}/truncated.ssp",), "truncated.ssp"),
    _cli("ssp-no-ssd", "ssp check", "a zip without SystemStructure.ssd", ("{in}/no-ssd.ssp",),
         "no SystemStructure.ssd"),
    _cli("ssp-not-xml", "ssp check", "SystemStructure.ssd not XML", ("{in}/not-xml.ssp",),
         "is not well-formed XML"),
    _cli("ssp-wrong-root", "ssp check", "SystemStructure.ssd with another root element",
         ("{in}/wrong-root.ssp",), "not ssd:SystemStructureDescription"),
    _cli("ssp-schema", "ssp check", "SystemStructure.ssd against the schema",
         ("{in}/schema.ssp",), "does not validate against the SSP 1.0 schema"),
    _cli("ssp-entity-bomb", "ssp check", "SystemStructure.ssd with an entity-expansion bomb",
         ("{in}/bomb.ssp",), "a DOCTYPE declaration (DTD, entities) is not allowed"),
    _cli("ssp-external-entity", "ssp check", "SystemStructure.ssd with an external entity",
         ("{in}/xxe.ssp",), "a DOCTYPE declaration (DTD, entities) is not allowed"),
    _cli("ssp-fmu-external-entity", "ssp check",
         "an FMU whose modelDescription.xml has an external entity", ("{in}/fmu-xxe.ssp",),
         "modelDescription.xml: a DOCTYPE declaration (DTD, entities) is not allowed"),
    _cli("ssp-zip-bomb", "ssp check", "a zip bomb: 300 kB that unpack to 300 MB",
         ("{in}/zip-bomb.ssp",), "unpacks to 300 MiB; allowed: at most 256 MiB"),
    _cli("ssp-fmu-zip-bomb", "ssp check", "an FMU in the package that unpacks to 300 MB",
         ("{in}/fmu-bomb.ssp",), "LumbarExtensor.fmu unpacks to 300 MiB"),
    _cli("ssp-missing", "ssp check", "a file that does not exist", ("{in}/none.ssp",),
         "no such file"),
    _cli("ssp-folder", "ssp check", "a folder", ("{in}",), "no such file"),

    # --- ssp run -------------------------------------------------------------------
    _cli("run-out-is-package", "ssp run", "-o names the package", ("{in}/pkg.ssp", "-o",
         "{in}/pkg.ssp"), "is the input package"),
    _cli("run-out-is-folder", "ssp run", "-o names a folder", ("{in}/pkg.ssp", "-o", "{out}"),
         "it is a folder"),
    _cli("run-out-read-only", "ssp run", "-o in a read-only folder",
         ("{in}/pkg.ssp", "-o", "{ro}/r.csv"), "cannot write in the folder"),
    _cli("run-ssv-bomb", "ssp run", "--parameter-set-file with an entity bomb",
         ("{in}/pkg.ssp", "--parameter-set-file", "{in}/bomb.ssv", "-o", "{out}/r.csv"),
         "a DOCTYPE declaration (DTD, entities) is not allowed"),
    _cli("run-ssv-external-entity", "ssp run", "--parameter-set-file with an external entity",
         ("{in}/pkg.ssp", "--parameter-set-file", "{in}/xxe.ssv", "-o", "{out}/r.csv"),
         "a DOCTYPE declaration (DTD, entities) is not allowed"),
    _cli("run-ssv-not-xml", "ssp run", "--parameter-set-file not XML",
         ("{in}/pkg.ssp", "--parameter-set-file", "{in}/garbage.csv", "-o", "{out}/r.csv"),
         "not well-formed XML"),
    _cli("run-ssv-nan", "ssp run", "a parameter value NaN",
         ("{in}/pkg.ssp", "--parameter-set-file", "{in}/nan.ssv", "-o", "{out}/r.csv"),
         "is not finite"),
    _cli("run-ssv-1e309", "ssp run", "a parameter value 1e309",
         ("{in}/pkg.ssp", "--parameter-set-file", "{in}/huge.ssv", "-o", "{out}/r.csv"),
         "is not finite"),
    _cli("run-ssv-word", "ssp run", "a parameter value that is a word",
         ("{in}/pkg.ssp", "--parameter-set-file", "{in}/word.ssv", "-o", "{out}/r.csv"),
         "does not validate against the SSP 1.0 schema"),
    _cli("run-ssv-missing", "ssp run", "--parameter-set-file that does not exist",
         ("{in}/pkg.ssp", "--parameter-set-file", "{in}/none.ssv", "-o", "{out}/r.csv"),
         "No such file"),
    _cli("run-both-sets", "ssp run", "--parameter-set and --parameter-set-file",
         ("{in}/pkg.ssp", "--parameter-set", "person2", "--parameter-set-file",
          "{in}/person2.ssv", "-o", "{out}/r.csv"), "not both"),
    _cli("run-unknown-set", "ssp run", "--parameter-set nobody",
         ("{in}/pkg.ssp", "--parameter-set", "nobody", "-o", "{out}/r.csv"),
         "has no parameter set 'nobody'"),
    _cli("run-stop-nan", "ssp run", "--stop-time nan", ("{in}/pkg.ssp", "--stop-time", "nan",
         "-o", "{out}/r.csv"), "--stop-time: nan is out of range"),
    _cli("run-step-negative", "ssp run", "--step -1", ("{in}/pkg.ssp", "--step", "-1", "-o",
         "{out}/r.csv"), "--step: -1 is out of range"),
    _cli("run-package-bomb", "ssp run", "a package with an entity bomb", ("{in}/bomb.ssp",
         "-o", "{out}/r.csv"), "a DOCTYPE declaration (DTD, entities) is not allowed"),

    # --- ssp select ------------------------------------------------------------------
    _cli("select-neither", "ssp select", "neither --parameter-set nor --parameter-set-file",
         ("{in}/pkg.ssp", "-o", "{out}/p.ssp"), "give --parameter-set NAME or"),
    _cli("select-both", "ssp select", "both --parameter-set and --parameter-set-file",
         ("{in}/pkg.ssp", "--parameter-set", "person2", "--parameter-set-file",
          "{in}/person2.ssv", "-o", "{out}/p.ssp"), "give --parameter-set NAME or"),
    _cli("select-out-is-package", "ssp select", "-o names the package",
         ("{in}/pkg.ssp", "--parameter-set", "person2", "-o", "{in}/pkg.ssp"),
         "is the input package"),
    _cli("select-out-suffix", "ssp select", "-o p.zip", ("{in}/pkg.ssp", "--parameter-set",
         "person2", "-o", "{out}/p.zip"), "must end in .ssp"),
    _cli("select-ssv-bomb", "ssp select", "--parameter-set-file with an entity bomb",
         ("{in}/pkg.ssp", "--parameter-set-file", "{in}/bomb.ssv", "-o", "{out}/p.ssp"),
         "a DOCTYPE declaration (DTD, entities) is not allowed"),

    # --- ssp export ------------------------------------------------------------------
    _cli("export-out-suffix", "ssp export", "-o subject.txt",
         ("--mvc", "{in}/good.csv") + BODY + ("-o", "{out}/subject.txt"), "must end in .ssv"),
    _cli("export-out-is-mvc", "ssp export", "-o names the --mvc recording",
         ("--mvc", "{in}/rec.ssv") + BODY + ("-o", "{in}/rec.ssv"), "is the --mvc recording"),
    _cli("export-out-read-only", "ssp export", "-o in a read-only folder",
         ("--mvc", "{in}/good.csv") + BODY + ("-o", "{ro}/s.ssv"), "cannot write in the folder"),
    _cli("export-package-missing", "ssp export", "--package that does not exist",
         ("--mvc", "{in}/good.csv") + BODY + ("--package", "{in}/none.ssp", "-o",
                                               "{out}/s.ssv"), "none.ssp: no such file"),
    _cli("export-package-bomb", "ssp export", "--package with an entity bomb",
         ("--mvc", "{in}/good.csv") + BODY + ("--package", "{in}/bomb.ssp", "-o",
                                               "{out}/s.ssv"), "a DOCTYPE declaration"),
    _cli("export-stack-nan", "ssp export", "--stack-mass nan",
         ("--mvc", "{in}/good.csv") + BODY + ("--stack-mass", "nan", "-o", "{out}/s.ssv"),
         "--stack-mass: nan is out of range"),
    _cli("export-mvc-nan", "ssp export", "--mvc with a NaN moment",
         ("--mvc", "{in}/nan.csv") + BODY + ("-o", "{out}/s.ssv"), "non-finite"),

    # --- no command ------------------------------------------------------------------
    _cli("unknown-command", "frobnicate", "an unknown command", (), "invalid choice: 'frobnicate'"),

    # --- the Python API ------------------------------------------------------------
    _api("api-from-csv-empty", "nrm.experiments.mvc.MvcRecording.from_csv", "an empty file",
         lambda f: _mvc().MvcRecording.from_csv(f["in"] / "empty.csv"),
         "the first line must be the header"),
    _api("api-from-csv-garbage", "nrm.experiments.mvc.MvcRecording.from_csv",
         "binary garbage", lambda f: _mvc().MvcRecording.from_csv(f["in"] / "garbage.csv"),
         "garbage.csv: not UTF-8 text"),
    _api("api-from-csv-long-line", "nrm.experiments.mvc.MvcRecording.from_csv",
         "one 2 MB line", lambda f: _mvc().MvcRecording.from_csv(f["in"] / "long-line.csv"),
         "long-line.csv: field larger than field limit"),
    _api("api-from-csv-missing", "nrm.experiments.mvc.MvcRecording.from_csv",
         "a file that does not exist",
         lambda f: _mvc().MvcRecording.from_csv(f["in"] / "missing.csv"),
         "missing.csv: no such file"),
    _api("api-read-recording-long-line", "nrm.experiments.recording.read_recording",
         "one 2 MB line", lambda f: _read_recording(f["in"] / "long-line.csv"),
         "long-line.csv: line 2: field larger than field limit"),
    _api("api-recording-nan", "nrm.experiments.mvc.MvcRecording", "a NaN moment",
         lambda f: _mvc().MvcRecording(np.arange(1.0, 11.0), [1.0] * 9 + [math.nan]),
         "non-finite"),
    _api("api-subject-nan", "nrm.subject.Subject", "M_max = nan",
         lambda f: _subject(M_max=math.nan), "M_max"),
    _api("api-subject-inf", "nrm.subject.Subject", "T_fat = inf",
         lambda f: _subject(T_fat=math.inf), "T_fat"),
    _api("api-subject-string", "nrm.subject.Subject", "M_max = '100' (a string)",
         lambda f: _subject(M_max="100"), "M_max"),
    _api("api-subject-bool", "nrm.subject.Subject", "M_max = True",
         lambda f: _subject(M_max=True), "M_max"),
    _api("api-emulate-duration", "nrm.experiments.mvc.emulate_mvc", "duration = inf",
         lambda f: _mvc().emulate_mvc(_person2(), duration=math.inf), "duration"),
    _api("api-emulate-noise", "nrm.experiments.mvc.emulate_mvc", "noise = nan",
         lambda f: _mvc().emulate_mvc(_person2(), noise=math.nan), "noise"),
    _api("api-invert-load", "nrm.experiments.inversion.invert", "load_kg = nan",
         lambda f: _inversion().invert(_person2(), math.nan), "load"),
    _api("api-invert-reps", "nrm.experiments.inversion.invert", "reps = '10' (a string)",
         lambda f: _inversion().invert(_person2(), 30.0, reps="10"), "reps"),
    _api("api-predict-method", "nrm.prediction.predict", "method = 'guess'",
         lambda f: _prediction().predict(_person2(), 10, method="guess"), "method"),
    _api("api-read-package-not-zip", "nrm.experiments.ssp.read_package", "a text file",
         lambda f: _ssp().read_package(f["in"] / "not-zip.ssp"), "not a zip archive"),
    _api("api-read-package-xxe", "nrm.experiments.ssp.read_package",
         "SystemStructure.ssd with an external entity",
         lambda f: _ssp().read_package(f["in"] / "xxe.ssp"), "DOCTYPE"),
    _api("api-parameter-set-bomb", "nrm.experiments.ssp.read_parameter_set",
         ".ssv with an entity bomb",
         lambda f: _ssp().read_parameter_set((f["in"] / "bomb.ssv").read_bytes(), "bomb.ssv"),
         "DOCTYPE"),
    _api("api-parameter-set-utf16-bomb", "nrm.experiments.ssp.read_parameter_set",
         ".ssv with an entity bomb, UTF-16",
         lambda f: _ssp().read_parameter_set((f["in"] / "bomb-utf16.ssv").read_bytes(),
                                             "bomb-utf16.ssv"), "DOCTYPE"),
    _api("api-export-suffix", "nrm.experiments.ssp.export_parameter_set",
         "output = 'subject.txt'",
         lambda f: _ssp().export_parameter_set(_person2(), f["out"] / "subject.txt",
                                               m_stack=30.0), "must end in .ssv"),

    # --- batch (bad numbers in a cohort's cells are row errors with
    # status=error, not command errors: tests/test_batch_bad_rows.py) -----------
    _cli("batch-cohort-empty", "batch", "cohort: empty file (0 bytes)",
         ("{in}/empty.csv", "-o", "{out}/results.csv", "--workers", "0"), "is empty"),
    _cli("batch-cohort-header-only", "batch", "cohort: header line only",
         ("{in}/cohort-header-only.csv", "-o", "{out}/results.csv", "--workers", "0"),
         "has no subjects; allowed: 1 to 100000 rows"),
    _cli("batch-cohort-missing-column", "batch", "cohort without the body_mass column",
         ("{in}/cohort-missing-column.csv", "-o", "{out}/results.csv", "--workers", "0"),
         "missing column(s) body_mass"),
    _cli("batch-cohort-xlsx", "batch", "cohort saved as an Excel workbook (.xlsx)",
         ("{in}/cohort.xlsx", "-o", "{out}/results.csv", "--workers", "0"),
         "is a spreadsheet workbook; save the cohort as CSV"),
    _cli("batch-cohort-semicolon", "batch", "cohort separated by semicolons",
         ("{in}/cohort-semicolon.csv", "-o", "{out}/results.csv", "--workers", "0"),
         "its columns are separated by ';'; the cohort is comma-separated"),
    _cli("batch-cohort-unknown-column", "batch", "cohort with a column 'colour'",
         ("{in}/cohort-unknown-column.csv", "-o", "{out}/results.csv", "--workers", "0"),
         "unknown column(s) colour"),
    _cli("batch-cohort-repeated-column", "batch", "cohort with the column M_max twice",
         ("{in}/cohort-repeated-column.csv", "-o", "{out}/results.csv", "--workers", "0"),
         "repeated column(s) M_max"),
    _cli("batch-cohort-recording", "batch", "a recording (time_s,moment_Nm) as the cohort",
         ("{in}/good.csv", "-o", "{out}/results.csv", "--workers", "0"),
         "missing column(s) id,"),
    _cli("batch-cohort-garbage", "batch", "cohort: binary garbage (all 256 byte values)",
         ("{in}/garbage.csv", "-o", "{out}/results.csv", "--workers", "0"), "is not UTF-8"),
    _cli("batch-cohort-latin1", "batch", "cohort: not UTF-8 (a Latin-1 byte in an id)",
         ("{in}/cohort-latin1.csv", "-o", "{out}/results.csv", "--workers", "0"),
         "is not UTF-8"),
    _cli("batch-cohort-huge-field", "batch", "cohort: one 2 MB cell",
         ("{in}/cohort-huge-field.csv", "-o", "{out}/results.csv", "--workers", "0"),
         "line 2: field larger than field limit"),
    _cli("batch-cohort-missing", "batch", "cohort: a file that does not exist",
         ("{in}/none.csv", "-o", "{out}/results.csv", "--workers", "0"),
         "cannot be read: No such file"),
    _cli("batch-cohort-folder", "batch", "cohort names a folder",
         ("{in}", "-o", "{out}/results.csv", "--workers", "0"), "cannot be read: Is a directory"),
    *[_cli(f"batch-reps-{name}", "batch", f"--reps {text}",
           ("{in}/cohort.csv", "-o", "{out}/results.csv", "--workers", "0", f"--reps={text}"),
           f"argument --reps: {text!r}{gets}")
      for name, text, gets in (
          ("zero-range", "0-3", " is out of range; allowed: whole numbers in [1, 200]"),
          ("empty-range", "5-3", ": 5-3 is an empty range"),
          ("over", "201", " is out of range"),
          ("range-over", "1-1000", " is out of range"),
          ("word", "abc", " is not understood"),
          ("nan", "nan", " is not understood"),
          ("inf", "inf", " is not understood"),
          ("negative", "-1", " is not understood"),
          ("fraction", "2.5", " is not understood"),
          ("open-range", "1-", " is not understood"),
          ("commas", ",,", " is not understood"),
          ("empty", "", " is not understood"),
          ("huge", "1" + "0" * 30, " is out of range"))],
    *[_cli(f"batch-workers-{name}", "batch", f"--workers {text}",
           ("{in}/cohort.csv", "-o", "{out}/results.csv", f"--workers={text}"),
           f"argument --workers: {gets}")
      for name, text, gets in (
          ("negative", "-1", "-1 is out of range; allowed: whole numbers 0..256"),
          ("over", "257", "257 is out of range; allowed: whole numbers 0..256"),
          ("fraction", "1.5", "1.5 is not a whole number"),
          ("nan", "nan", "nan is out of range"),
          ("word", "many", "'many' is not a number"))],
    _cli("batch-scheduler-timeout-zero", "batch", "--scheduler-timeout 0",
         ("{in}/cohort.csv", "-o", "{out}/results.csv", "--scheduler-timeout", "0"),
         "--scheduler-timeout: 0 is out of range; allowed: (0, 3600] s"),
    _cli("batch-scheduler-garbage", "batch", "--scheduler garbage (neither an address nor a file)",
         ("{in}/cohort.csv", "-o", "{out}/results.csv", "--scheduler", "garbage",
          "--scheduler-timeout", "2"), "scheduler file garbage not found", timeout=60),
    _cli("batch-scheduler-scheme", "batch", "--scheduler http://[::1 (unknown scheme)",
         ("{in}/cohort.csv", "-o", "{out}/results.csv", "--scheduler", "http://[::1",
          "--scheduler-timeout", "2"), "http:// is not a dask scheduler's address", timeout=60),
    _cli("batch-scheduler-port", "batch", "--scheduler tcp://localhost:x",
         ("{in}/cohort.csv", "-o", "{out}/results.csv", "--scheduler", "tcp://localhost:x",
          "--scheduler-timeout", "2"), "the port is missing or out of range", timeout=60),
    _cli("batch-scheduler-refused", "batch", "--scheduler tcp://127.0.0.1:1 (connection refused)",
         ("{in}/cohort.csv", "-o", "{out}/results.csv", "--scheduler", "tcp://127.0.0.1:1",
          "--scheduler-timeout", "2"), "the connection is refused", timeout=60),
    _cli("batch-scheduler-and-workers", "batch", "--scheduler with --workers",
         ("{in}/cohort.csv", "-o", "{out}/results.csv", "--scheduler", "tcp://127.0.0.1:1",
          "--workers", "2"), "give one of them"),
    _cli("batch-out-no-folder", "batch", "-o in a folder that does not exist",
         ("{in}/cohort.csv", "-o", "{out}/none/results.csv", "--workers", "0"),
         "does not exist"),
    _cli("batch-out-is-folder", "batch", "-o names a folder",
         ("{in}/cohort.csv", "-o", "{out}", "--workers", "0"), "is a folder"),
    _cli("batch-out-empty", "batch", "-o '' (empty name)",
         ("{in}/cohort.csv", "-o", "", "--workers", "0"), "the file name is empty"),
    _cli("batch-out-is-cohort", "batch", "-o names the cohort file",
         ("{in}/cohort.csv", "-o", "{in}/cohort.csv", "--workers", "0"), "is the cohort file"),
    _cli("batch-out-is-cohort-force", "batch", "-o names the cohort file, with --force",
         ("{in}/cohort.csv", "-o", "{in}/./cohort.csv", "--force", "--workers", "0"),
         "is the cohort file"),
    _cli("batch-out-exists", "batch", "-o exists, without --resume or --force",
         ("{in}/cohort.csv", "-o", "{out}/previous.csv", "--workers", "0"),
         "exists; continue it with resume (--resume) or overwrite it with force (--force)"),
    _cli("batch-resume-other-file", "batch", "--resume of a file that is not a results file",
         ("{in}/cohort.csv", "-o", "{out}/previous.csv", "--resume", "--workers", "0"),
         "cannot resume"),
    _cli("batch-resume-and-force", "batch", "--resume with --force",
         ("{in}/cohort.csv", "-o", "{out}/results.csv", "--resume", "--force"),
         "not allowed with argument --resume"),
    _cli("batch-out-read-only", "batch", "-o in a read-only folder",
         ("{in}/cohort.csv", "-o", "{ro}/results.csv", "--workers", "0"), "results.csv"),
    _cli("batch-no-output", "batch", "no -o", ("{in}/cohort.csv", "--workers", "0"),
         "required: -o/--output"),
    _cli("batch-method", "batch", "--method fast",
         ("{in}/cohort.csv", "-o", "{out}/results.csv", "--method", "fast"),
         "invalid choice: 'fast'"),
    _api("api-batch-empty", "nrm.frontends.batch.run_batch", "cohort = []",
         lambda f: _batch().run_batch([], workers=0), "the cohort has no subjects"),
    _api("api-batch-entry", "nrm.frontends.batch.run_batch", "cohort = [42]",
         lambda f: _batch().run_batch([42], workers=0), "cohort[0] is a int"),
    _api("api-batch-key", "nrm.frontends.batch.run_batch", "a cohort dict with a key 'mass'",
         lambda f: _batch().run_batch([{"id": "a", "mass": 60}], workers=0),
         "cohort[0]: unknown key(s) mass"),
    _api("api-batch-workers", "nrm.frontends.batch.run_batch", "workers = True",
         lambda f: _batch().run_batch([], workers=True), "workers = True is not a whole number"),
    _api("api-batch-reps", "nrm.frontends.batch.run_batch", "reps = 0",
         lambda f: _batch().run_batch([], reps=0), "reps = 0 is out of range"),
    _api("api-batch-timeout", "nrm.frontends.batch.run_batch", "scheduler_timeout = inf",
         lambda f: _batch().run_batch([], scheduler_timeout=math.inf),
         "scheduler_timeout = inf s is out of range; allowed: (0, 3600] s"),

    # --- prescribe ---------------------------------------------------------------
    _cli("prescribe-mvc-and-theta", "prescribe", "--mvc with --m-max, --t-fat, --fit-min",
         ("--mvc", "{in}/good.csv") + SUBJECT + ("--reps", "10"), "not both"),
    *[_cli(f"prescribe-reps-{name}", "prescribe", f"--reps {text}",
           SUBJECT + (f"--reps={text}",), f"argument --reps: {gets}")
      for name, text, gets in (
          ("nan", "nan", "'nan' is not a repetition range"),
          ("inf", "inf", "'inf' is not a repetition range"),
          ("word", "ten", "'ten' is not a repetition range"),
          ("zero", "0", "0 is out of range"),
          ("over", "101", "101 is out of range"),
          ("empty-range", "5-3", "5-3 is out of range"),
          ("too-many", "1-100", "1-100 is out of range"))],
    *[_cli(f"prescribe-percent-{name}", "prescribe", f"--percent-1rm {text}",
           SUBJECT + (f"--percent-1rm={text}",), f"argument --percent-1rm: {gets}")
      for name, text, gets in (
          ("nan", "nan", "nan is out of range; allowed: (0, 100] %"),
          ("inf", "inf", "inf is out of range"),
          ("word", "half", "'half' is not a number"),
          ("zero", "0", "0 is out of range"),
          ("over", "101", "101 is out of range"))],
    _cli("prescribe-reps-and-percent", "prescribe", "--reps with --percent-1rm",
         SUBJECT + ("--reps", "10", "--percent-1rm", "70"), "not allowed with argument"),
    _cli("prescribe-neither", "prescribe", "neither --reps nor --percent-1rm", SUBJECT,
         "one of the arguments --percent-1rm --reps is required"),
    _cli("prescribe-mvc-missing", "prescribe", "--mvc: a file that does not exist",
         ("--mvc", "{in}/none.csv") + BODY + ("--reps", "10"), "no such file"),
    _cli("prescribe-mvc-folder", "prescribe", "--mvc names a folder",
         ("--mvc", "{in}") + BODY + ("--reps", "10"), "Is a directory"),
    _cli("prescribe-mvc-garbage", "prescribe", "--mvc: binary garbage",
         ("--mvc", "{in}/garbage.csv") + BODY + ("--reps", "10"), "garbage.csv"),
    _cli("prescribe-mvc-empty", "prescribe", "--mvc: empty file (0 bytes)",
         ("--mvc", "{in}/empty.csv") + BODY + ("--reps", "10"), "empty.csv"),
    _cli("prescribe-out-no-folder", "prescribe", "-o in a folder that does not exist",
         SUBJECT + ("--reps", "10", "-o", "{out}/none/report.html"), "does not exist"),
    _cli("prescribe-plot-no-folder", "prescribe", "--plot in a folder that does not exist",
         SUBJECT + ("--reps", "10", "--plot", "{out}/none/fig.png"), "does not exist"),
    _cli("prescribe-same-path", "prescribe", "--plot and -o the same file",
         SUBJECT + ("--reps", "10", "--plot", "{out}/same.png", "-o", "{out}/same.png"),
         "is also -o"),
    _cli("prescribe-out-is-mvc", "prescribe", "-o names the --mvc recording",
         ("--mvc", "{in}/good.csv") + BODY + ("--reps", "10", "-o", "{in}/good.csv"),
         "good.csv"),
    _cli("prescribe-out-is-folder", "prescribe", "-o names a folder",
         SUBJECT + ("--reps", "10", "-o", "{out}"), "it is a folder"),
    _cli("prescribe-out-read-only", "prescribe", "-o in a read-only folder",
         SUBJECT + ("--reps", "10", "-o", "{ro}/report.html"), "is not writable"),
    _cli("prescribe-plot-suffix", "prescribe", "--plot fig.jpg",
         SUBJECT + ("--reps", "10", "--plot", "{out}/fig.jpg"), "the figure must be a .png file",
         timeout=120),
]


def _mvc():
    import nrm.experiments.mvc as m
    return m


def _ssp():
    import nrm.experiments.ssp as s
    return s


def _inversion():
    import nrm.experiments.inversion as i
    return i


def _prediction():
    import nrm.prediction as p
    return p


def _person2():
    from nrm.subject import PERSON2
    return PERSON2


def _read_recording(path):
    from nrm.experiments.recording import read_recording
    return read_recording(path)


def _subject(**kw):
    from nrm.subject import Subject
    args = dict(M_max=119.82, T_fat=6.99, fit_min=0.58, T_s=0.11)
    args.update(kw)
    return Subject(**args)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, fmu_path, trainer_path, controller_path):
    """The input files of the rows (bad_input_files.py) and an SSP package."""
    from bad_input_files import make_batch_inputs, make_inputs
    from ssp_packages import build, fmus
    pkg_dir = tmp_path_factory.mktemp("package")
    package = build(pkg_dir, fmus(fmu_path, trainer_path, controller_path),
                    names=("LumbarInverse",))["LumbarInverse"]
    folder = make_inputs(tmp_path_factory.mktemp("in"), package)
    make_batch_inputs(folder)
    return folder


@pytest.fixture(scope="module")
def read_only(tmp_path_factory):
    """A folder nobody can write in: a read-only tmpfs for root (who may
    write anywhere else), mode 0555 for anyone else; skipped if neither."""
    folder = tmp_path_factory.mktemp("ro")
    mounted = False
    if os.geteuid() == 0:
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs",
                               str(folder)], capture_output=True, text=True, timeout=10)
        mounted = proc.returncode == 0
        if not mounted:
            pytest.skip(f"cannot mount a read-only tmpfs: {proc.stderr.strip()}")
    else:
        folder.chmod(0o555)
    try:
        yield folder
    finally:
        if mounted:
            subprocess.run(["umount", str(folder)], capture_output=True, timeout=10)
        else:
            folder.chmod(0o755)


def snapshot(*folders):
    out = {}
    for folder in folders:
        for p in sorted(Path(folder).rglob("*")):
            out[str(p)] = (p.read_bytes() if p.is_file() else "folder" if p.is_dir()
                           else "other")
    return out


def _params():
    for row in ROWS:
        marks = [pytest.mark.xfail(strict=True, reason=row.xfail)] if row.xfail else []
        yield pytest.param(row, id=row.id, marks=marks)


@pytest.mark.parametrize("row", list(_params()))
def test_bad_input(row, inputs, tmp_path, capsys, request):
    out = tmp_path / "out"
    out.mkdir()
    (out / "previous.csv").write_text("time_s,moment_Nm\n0.01,1.0\n")
    files = {"in": inputs, "out": out}
    folders = [inputs, out]
    if any("{ro}" in a for a in row.argv):
        files["ro"] = request.getfixturevalue("read_only")
        folders.append(files["ro"])
    before = snapshot(*folders)
    if row.is_api:
        with pytest.raises(ValueError) as e:
            row.call(files)
        message = str(e.value)
        assert row.gets in message, message
        assert "\n" not in message.strip(), message
    else:
        argv = [a.format(**{k: str(v) for k, v in files.items()}) for a in row.argv]
        if row.timeout is None:
            from nrm.frontends.cli import main
            code = main(argv)
            stdout, stderr = capsys.readouterr()
        else:
            try:
                proc = subprocess.run([sys.executable, "-m", "nrm.frontends.cli", *argv],
                                      capture_output=True, text=True, timeout=row.timeout,
                                      cwd=tmp_path)
            except subprocess.TimeoutExpired:
                pytest.fail(f"still running after {row.timeout:g} s")
            code, stdout, stderr = proc.returncode, proc.stdout, proc.stderr
        lines = stderr.strip().splitlines()
        assert code == 2, (code, stderr)
        assert len(lines) == 1, stderr
        assert "Traceback" not in stderr and "internal error" not in stderr, stderr
        assert len(lines[0]) <= 400, lines[0]
        assert row.gets in lines[0], lines[0]
        assert stdout == "", stdout
        assert "SECRET-CONTENT" not in stderr
    # nothing new, changed or half-written anywhere
    assert snapshot(*folders) == before


def test_rows_are_unique_and_complete():
    ids = [r.id for r in ROWS]
    assert len(ids) == len(set(ids))
    for r in ROWS:
        assert r.input and r.gets and (r.argv or r.is_api), r.id
        assert (r.xfail is None) == (r.today == ""), r.id
    commands = {r.command.split()[1] for r in ROWS if not r.is_api}
    assert {"predict", "mvc", "invert", "curve", "paper", "demo", "virtual-test",
            "device-study", "ssp", "batch", "prescribe"} <= commands


def _doc_tool():
    import importlib.util
    spec = importlib.util.spec_from_file_location("make_bad_inputs_doc",
                                                  ROOT / "tools" / "make_bad_inputs_doc.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_document_is_generated_from_this_table():
    """docs/bad-inputs.md is exactly what tools/make_bad_inputs_doc.py makes
    of :data:`ROWS`: no row without a test, no test without a row."""
    expected = _doc_tool().render(ROWS)
    actual = (ROOT / "docs" / "bad-inputs.md").read_text()
    assert actual == expected, "run: python tools/make_bad_inputs_doc.py"


# --- nrm batch's API (the batch rows above; their input files: bad_input_files.py) --

def _batch():
    from nrm.frontends import batch
    return batch
