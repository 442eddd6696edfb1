"""Result rows of a cohort batch and their CSV file (written, resumed, sorted).

The results file is appended as chunks arrive and, when the batch is
complete, rewritten once in cohort order; :func:`check_resume` refuses to
continue a file of another batch.

One :class:`BatchRow` per subject and N. The file's columns are
:data:`RESULT_COLUMNS`, plus, when the cohort has MVC recordings,
:data:`FIT_COLUMNS` (the fitted theta) and :data:`RECORDING_COLUMNS`: the
prediction's reliability (``reliable``: no warning on the recording, its
fit or the prediction), the 95 % intervals [kg] and the recording's notes
(dropped lines, removed artefacts), each in its own column. Units: kg,
N.m, s.
"""

import csv
import io
import operator
import os
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

RESULT_COLUMNS = ("id", "reps", "closed_form_kg", "simulated_kg", "status", "message")
FIT_COLUMNS = ("M_max_fit", "T_s_fit", "fit_min_fit", "T_fat_fit")
RECORDING_COLUMNS = ("reliable", "closed_form_lo_kg", "closed_form_hi_kg", "simulated_lo_kg",
                     "simulated_hi_kg", "notes")


@dataclass(frozen=True)
class BatchRow:
    """One result row: one subject and one N.

    Attributes
    ----------
    id : str
        The subject's id from the cohort.
    reps : int
        N, the number of repetitions.
    closed_form_kg : float or None
        N-RM by eq. (21) [kg]; None if not asked for or on error.
    simulated_kg : float or None
        N-RM by the iterative simulation through the FMU [kg]; None if
        not asked for or on error.
    status : str
        ``"ok"`` or ``"error"``.
    message : str
        One line: the error, or the prediction's and the fit's warnings
        (empty if none).
    M_max_fit, T_s_fit, fit_min_fit, T_fat_fit : float or None
        The MVC fit's parameters [N.m, s, 1, s] where a recording was
        fitted, else None.
    reliable : bool or None
        With a recording: True when neither the recording, its fit nor the
        prediction has a warning (``message`` lists them); else None.
    closed_form_lo_kg, closed_form_hi_kg, simulated_lo_kg, simulated_hi_kg : float or None
        The 95 % intervals of the two N-RMs [kg] (from the fit's uncertainty).
    notes : str
        With a recording: its notes in one line (nothing that makes the row
        unreliable), e.g. dropped summary lines or removed spikes.
    """

    id: str
    reps: int
    closed_form_kg: float | None
    simulated_kg: float | None
    status: str
    message: str
    M_max_fit: float | None = None
    T_s_fit: float | None = None
    fit_min_fit: float | None = None
    T_fat_fit: float | None = None
    reliable: bool | None = None
    closed_form_lo_kg: float | None = None
    closed_form_hi_kg: float | None = None
    simulated_lo_kg: float | None = None
    simulated_hi_kg: float | None = None
    notes: str = ""

    def as_dict(self):
        return asdict(self)


#: BatchRow's fields, in order.
ROW_FIELDS = tuple(f.name for f in fields(BatchRow))
#: The fields after ``message`` of a row without a fit (their defaults).
NO_FIT = tuple(f.default for f in fields(BatchRow)[6:])


def row_of(values):
    """The :class:`BatchRow` of all its fields' values in order: as
    ``BatchRow(*values)``, which has nothing to check, without the frozen
    ``__init__``'s one ``object.__setattr__`` per field (a batch makes its
    rows by the hundred thousand, on the workers and again in the client):
    0.8 against 1.6 us. Such a row keeps its fields in a dict of its own,
    not one sharing its keys with the other rows: 288 bytes against 224,
    some 60 MiB more for the 1 000 000 rows a batch may have."""
    if len(values) != len(ROW_FIELDS):
        raise ValueError(f"a row has {len(ROW_FIELDS)} fields, not {len(values)}")
    row = object.__new__(BatchRow)
    row.__dict__.update(zip(ROW_FIELDS, values))
    return row


#: A message cell is cut to this many characters.
MAX_MESSAGE = 400


def one_line(text, limit=MAX_MESSAGE):
    """``text`` on one line (runs of white space as one blank), cut to ``limit``
    characters (a message cell)."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def error_rows(ident, reps, message, fit=()):
    """One error row per N of ``reps`` for subject ``ident`` (``fit``: the fitted
    theta, if any, in :data:`FIT_COLUMNS` order)."""
    fit = dict(zip(FIT_COLUMNS, fit)) if fit else {}
    return [BatchRow(ident, n, None, None, "error", one_line(message), **fit) for n in reps]


#: The message of a row whose computation raised (not a row-level error of the
#: subject's values): such rows are computed again on resume.
FAILED_PREFIX = "computing this subject failed:"


# --- rows as CSV ---------------------------------------------------------------

def result_columns(has_fit):
    """The results file's columns (with the fit's when the cohort has recordings)."""
    return RESULT_COLUMNS + (FIT_COLUMNS + RECORDING_COLUMNS if has_fit else ())


def cell_text(value):
    """A CSV cell: empty for None, floats exactly (by repr)."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def lines_of(rows, columns):
    """The results file's lines of ``rows`` (with their line ends), in the
    order of ``columns``."""
    buf = io.StringIO()
    cells = operator.attrgetter(*columns)
    if len(columns) == 1:                   # attrgetter of one name gives no tuple
        cells = lambda row, one=cells: (one(row),)          # noqa: E731
    csv.writer(buf, lineterminator="\n").writerows(
        ["" if v is None else repr(v) if isinstance(v, float) else str(v)
         for v in cells(row)] for row in rows)        # cell_text of each cell, inline
    return buf.getvalue()


def _row_of(cells, columns):
    values = dict(zip(columns, cells))

    def num(name):
        text = values.get(name, "")
        return float(text) if text != "" else None
    reliable = {"True": True, "False": False, "": None}[values.get("reliable", "")]
    return BatchRow(id=values["id"], reps=int(values["reps"]),
                    closed_form_kg=num("closed_form_kg"), simulated_kg=num("simulated_kg"),
                    status=values["status"], message=values["message"],
                    **{c: num(c) for c in FIT_COLUMNS + RECORDING_COLUMNS[1:5]},
                    reliable=reliable, notes=values.get("notes", ""))


def read_results(path, columns):
    """Rows of an earlier run; drops a trailing partial line (truncating the
    file there). Returns ``(rows, valid_length)``; raises ValueError if the
    path is not a regular file, the header differs or a complete line is
    not a row. The file is checked first and truncated only once it is
    known to be a results file of this batch's columns: a file that is
    refused is left byte for byte as it was."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"cannot resume {path}: it is not a regular file; give another "
                         "output file")
    with open(path, "rb") as f:
        data = f.read()
    end = data.rfind(b"\n") + 1        # 0 if no complete line
    if end == 0:
        if data and not (",".join(columns) + "\n").encode("utf-8").startswith(data):
            raise ValueError(f"cannot resume {path}: it is not a results file of this "
                             f"batch (its header is not {','.join(columns)}); give another "
                             "output file")
        rows = []
    else:
        lines = list(csv.reader(io.StringIO(data[:end].decode("utf-8", errors="replace"))))
        header = tuple(lines[0]) if lines else ()
        if header != columns and header and set(header) < set(columns):
            missing = [c for c in columns if c not in header]
            raise ValueError(f"cannot resume {path}: it was written by an earlier nrm, "
                             f"without the columns {', '.join(missing)}; give another "
                             "output file (or --force to start it again)")
        if header != columns:
            raise ValueError(f"cannot resume {path}: its header is {','.join(header)}, this "
                             f"batch writes {','.join(columns)}; give another output file")
        rows = []
        for k, cells in enumerate(lines[1:], start=2):
            try:
                if len(cells) != len(columns):
                    raise ValueError
                rows.append(_row_of(cells, columns))
            except (ValueError, KeyError):
                raise ValueError(f"cannot resume {path}: line {k} is not a result row "
                                 f"({len(cells)} cells); repair or remove it") from None
    if end < len(data):                # ours: drop the half-written last line
        with open(path, "r+b") as f:
            f.truncate(end)
            f.flush()
            os.fsync(f.fileno())
    return rows, end


class ResultWriter:
    """Appends whole chunks of rows to the results file: one write, one fsync."""

    def __init__(self, path, columns, fresh, truncate=False):
        self.path = Path(path)
        self.columns = columns
        flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | (os.O_TRUNC if truncate else 0)
        self.fd = os.open(self.path, flags, 0o644)
        if fresh:
            self._write(",".join(columns) + "\n")

    def _write(self, text):
        data = text.encode("utf-8")
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]
        os.fsync(self.fd)

    def append(self, rows, text=None):
        """Append ``rows``: ``text`` when given (their lines, as
        :func:`lines_of` makes them for these columns, e.g. on a worker)."""
        if rows:
            self._write(lines_of(rows, self.columns) if text is None else text)

    def close(self):
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def rewrite_sorted(path, columns, rows, text=None):
    """All rows in cohort order (``text``: their lines, when already made by
    :func:`lines_of`), atomically (:func:`nrm.frontends.output.atomic_outputs`:
    a temporary file with a random name in the same folder, fsync, rename,
    fsync of the folder, SIGINT/SIGTERM held during the rename). A symbolic
    link stays a link (its target is rewritten) and the file keeps its mode.
    Raises OSError if the file cannot be written (the old one is kept)."""
    from nrm.frontends.errors import CliError
    from nrm.frontends.output import atomic_outputs

    path = Path(path)
    if path.is_symlink():
        path = Path(os.path.realpath(path))
    try:
        mode = path.stat().st_mode & 0o7777
    except OSError:
        mode = None
    try:
        with atomic_outputs([path]) as (tmp,):
            with open(tmp, "x", newline="", encoding="utf-8") as f:
                f.write(",".join(columns) + "\n")
                f.write(lines_of(rows, columns) if text is None else text)
            if mode is not None:
                os.chmod(tmp, mode)
    except CliError as e:             # a full disk, a quota: the rows are in the old file
        raise OSError(str(e)) from None


# --- resuming -------------------------------------------------------------------

def ranges(numbers):
    """Sorted ints as a --reps text: 1-3,7."""
    out, numbers = [], sorted(numbers)
    for n in numbers:
        if out and n == out[-1][1] + 1:
            out[-1][1] = n
        else:
            out.append([n, n])
    return ",".join(f"{a}-{b}" if b > a else f"{a}" for a, b in out)


#: The notes of a row fitted from a recording start with this and the batch's
#: recording options (``contraction=2, filter_hz=40, sheet=MVC``) when any were given.
OPTIONS_NOTE = "recording options: "


def options_note(options):
    """The note of the recording options (a dict; None values are not given):
    ``"recording options: contraction=2, filter_hz=40"``, "" if none. The
    default sheet given explicitly (``sheet=1``, the first) is no option: a
    resume with it matches a run without it."""
    given = [f"{k}={options[k]}" for k in ("contraction", "filter_hz", "sheet")
             if options.get(k) is not None
             and not (k == "sheet" and str(options[k]).strip() == "1")]
    return OPTIONS_NOTE + ", ".join(given) if given else ""


def with_options_note(row, note):
    """``row`` with ``note`` (see :func:`options_note`) first in its notes."""
    if not note:
        return row
    return replace(row, notes=one_line("; ".join(filter(None, (note, row.notes)))))


def recorded_options(row):
    """The recording options a row's notes name ("" if none)."""
    if not row.notes.startswith(OPTIONS_NOTE):
        return ""
    return row.notes.split(";", 1)[0].strip()


def check_resume(output, existing, items, reps, method, noted=""):
    """Refuse to resume ``output`` if its rows come from another batch: ids not
    in this cohort, N this batch does not ask for, another method (seen in
    the columns its ok rows fill) or, for the subjects with a recording,
    other recording options (``noted``, see :func:`options_note`, against
    the rows' notes). More N than before is fine: only they are computed."""
    what = []
    with_recording = {it.id for it in items if it.recording}
    recorded = {recorded_options(r) for r in existing
                if r.id in with_recording} - {noted}
    if recorded:
        shown = "; ".join(sorted(o or "none" for o in recorded))
        what.append(f"its recordings were fitted with {shown}, this batch asks for "
                    f"{noted or 'no recording options'}")
    ids = {it.id for it in items}
    strangers = sorted({r.id for r in existing} - ids)
    if strangers:
        shown = ", ".join(strangers[:3]) + (f" and {len(strangers) - 3} more"
                                            if len(strangers) > 3 else "")
        what.append(f"it has rows of ids not in this cohort ({shown})")
    other = {r.reps for r in existing} - set(reps)
    if other:
        what.append(f"it has N = {ranges(other)}, which this batch (reps {ranges(reps)}) "
                    "does not ask for")
    filled = {("closed-form" if r.simulated_kg is None else
               "simulate" if r.closed_form_kg is None else "both")
              for r in existing if r.status == "ok"}
    if filled - {method}:
        what.append(f"its rows were computed with method {', '.join(sorted(filled))}, this "
                    f"batch asks for {method}")
    if what:
        raise ValueError(f"cannot resume {output}: {'; '.join(what)}; resume with the same "
                         "cohort and options, or give another output file (or --force)")
def same_file(a, b):
    """Whether paths ``a`` and ``b`` name the same file."""
    try:
        return Path(a).resolve() == Path(b).resolve()
    except OSError:
        return False
