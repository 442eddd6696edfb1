"""The cohort of a batch: its CSV file or API list, read and checked row by row.

:func:`load_cohort` turns a cohort (a CSV path, or a list of dicts or
:class:`~nrm.subject.Subject`) into :class:`Item` s, one per subject, each
ready to compute, carrying its row-level error, or still to be checked (a cell out of the
table of allowed values, a duplicate id); a bad file (header, encoding) is
a ValueError at once. The cells of a cohort file's row that gives theta
are checked where the row is computed (:func:`checked`, on the batch's
worker): checking a row costs about a twentieth of a native 10-RM, and in
the client it would be serial work before any worker starts; such an Item
carries its cells until then. :func:`parse_reps` reads N. Units: M_max [N.m],
T_fat, T_s, T_rec [s], shoulder height [m], body mass [kg].
"""

import csv
import functools
import io
import math
import os
from dataclasses import dataclass, fields
from pathlib import Path

from nrm.frontends.batch_rows import cell_text, one_line
from nrm.limits import SUBJECT_FIELDS, is_number, limit, shown
from nrm.subject import Subject

#: Largest cohort one batch takes [subjects] (the table's ``batch_subjects``).
MAX_SUBJECTS = limit("batch_subjects").hi
#: Largest number of repetitions N a batch computes (``batch_reps``); each
#: subject's simulated runs must also stay within ``simulation_steps``.
MAX_REPS = limit("batch_reps").hi

COHORT_COLUMNS = ("id", "M_max", "T_fat", "fit_min", "shoulder_height", "body_mass")
OPTIONAL_COLUMNS = ("T_s", "T_rec", "mvc_csv")
THETA_COLUMNS = ("M_max", "T_fat", "fit_min", "T_s")
UNITS = {"M_max": "N.m", "T_fat": "s", "fit_min": "", "T_s": "s", "shoulder_height": "m",
         "body_mass": "kg", "T_rec": "s"}


@dataclass(frozen=True)
class Item:
    """A subject ready to compute, its row-level error, or (``cells``) a cohort
    file's row still to be checked (:func:`checked`)."""

    order: int
    id: str
    subject: object = None        # Subject; None with a recording or an error
    recording: object = None      # path of the MVC recording to fit first
    body: tuple = ()              # (shoulder_height, body_mass, overrides) for the fit
    fit_options: tuple = ()       # (name, value) pairs for fit_recording
    error: str | None = None
    line: int | None = None       # the cohort file's line (None: an API cohort)
    cells: tuple = ()             # the row's cells (text), not yet checked ...
    columns: tuple = ()           # ... under these columns (the file's header, one
    #                               tuple for all its rows: pickled once per chunk)


_ITEM_FIELDS = tuple(f.name for f in fields(Item))


def _item(*values):
    """The Item of its fields' values in order: as ``Item(*values)``, which
    has nothing to check, without the frozen ``__init__``'s one
    ``object.__setattr__`` per field (0.7 against 1.2 us; one per row of
    a cohort file of up to 100 000)."""
    item = object.__new__(Item)
    item.__dict__.update(zip(_ITEM_FIELDS, values))
    return item


def plain_subject(item):
    """The Subject of ``item`` when it is a cohort file's row still to be
    checked whose numbers are all plain and allowed (the common case, which
    :func:`checked` makes into a new Item), else None."""
    return _plain_subject(dict(zip(item.columns, item.cells))) if item.cells else None


def checked(item):
    """``item`` with its cells checked (:func:`load_cohort` leaves a row that
    gives theta unchecked): the Item ready to compute, or with its row-level
    error; never raises."""
    if not item.cells:
        return item
    row = dict(zip(item.columns, item.cells))
    subject = _plain_subject(row)
    if subject is not None:
        return Item(item.order, item.id, subject=subject, line=item.line)
    row["_line"] = item.line
    return _item_of(item.order, row, None)


#: The cohort columns every row without a recording needs, in the order of
#: Subject's fields of the same names (M_max, T_fat, fit_min, h_S, m_P).
_REQUIRED = tuple(c for c in SUBJECT_FIELDS if c != "T_s")


def _plain_subject(row):
    """The Subject of a cohort file's row (text cells, no ``mvc_csv``) whose
    numbers are all plain and allowed, as :func:`_item_of` makes it, or
    None: then :func:`_item_of` checks the row again and words its error.
    The common case, once per subject on a worker: one ``float()`` per cell
    and Subject's own range checks, instead of each cell's checks and
    messages made ready (a row with ``T_rec`` takes the full path)."""
    if row.get("T_rec", "").strip():
        return None
    try:
        m, t, f, h, b = map(float, map(row.__getitem__, _REQUIRED))
        t_s = row.get("T_s", "")
        if t_s.strip():
            return Subject(m, t, f, float(t_s), shoulder_height=h, body_mass=b)
        return Subject(m, t, f, shoulder_height=h, body_mass=b)
    except (KeyError, ValueError):
        return None


def read_recording(path):
    """Read an MVC recording for the batch (the one place that does).

    Parameters
    ----------
    path : str or Path
        A device export or a ``time_s,moment_Nm`` CSV, read as ``nrm mvc
        fit`` reads it (delimiter, decimal mark, columns and units from the
        header; time [s], moment [N.m]).

    Returns
    -------
    nrm.experiments.recording.RawRecording
        The samples as recorded; the contraction is detected (onset,
        baseline, release) and fitted on the worker.
    """
    from nrm.experiments.recording import read_recording as read
    return read(path)


#: Cohort column -> its entry in the table of allowed values.
_ENTRY_OF = {"M_max": "M_max", "T_fat": "T_fat", "fit_min": "fit_min", "T_s": "T_s",
             "T_rec": "T_rec", "shoulder_height": "h_S", "body_mass": "m_P"}
#: The T_rec column replaces Table 2's 10 T_fat (an empty cell keeps it):
#: the FMU's 0 = derive is no value here.
_T_REC_EMPTY = " (an empty cell: Table 2's 10 T_fat)"


@functools.lru_cache(maxsize=None)
def _column_range(name):
    """(whether a number is allowed in cohort column ``name``, the allowed
    values as text), from the table of allowed values (once per column: a
    cohort has up to 100 000 rows)."""
    entry = limit(_ENTRY_OF[name])
    if name == "T_rec":
        return (lambda x: x != 0 and entry.contains(x),
                entry.allowed().removeprefix("0 or ") + _T_REC_EMPTY)
    return entry.contains, entry.allowed()


def _number(row, name, required=True):
    """The number in a cohort cell (None if empty and not ``required``);
    ValueError with a row-level message naming the column and the table's
    allowed values. A text cell is read as a float (``nan``, ``inf`` and
    ``1e309`` too: the range check refuses them); a value from an API
    dict is taken as :class:`~nrm.subject.Subject` takes it: any real
    number (numpy's too, any size), not bool. The range is checked by
    ``Subject`` (or here, for ``T_rec``), from the same table."""
    value = row.get(name)
    if isinstance(value, str):
        value = value.strip()
    if value is None or value == "":
        if required:
            raise ValueError(f"{name} is missing")
        return None
    contains, allowed = _column_range(name)
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"{name} = {one_line(value, 40)!r} is not a number; "
                             f"allowed: {allowed}") from None
        if not math.isfinite(number) or not contains(number):
            # As typed: 1e309, not the inf it overflows to; -3, not -3.0.
            unit = limit(_ENTRY_OF[name]).unit_text()
            raise ValueError(f"{name} = {one_line(value, 40)}{unit} is out of "
                             f"range; allowed: {allowed}")
        return number
    if not is_number(value):
        raise ValueError(f"{name} = {one_line(shown(value), 40)} is not a number; "
                         f"allowed: {allowed}")
    return value


def _item_of(order, row, base):
    """A cohort row (a dict of cells) -> an Item, never raising."""
    ident = row.get("id")
    ident = "" if ident is None else str(ident).strip()
    try:
        if ident == "":
            raise ValueError("id is missing")
        h = _number(row, "shoulder_height")
        m = _number(row, "body_mass")
        overrides = {}
        t_rec = _number(row, "T_rec", required=False)
        if t_rec is not None:
            contains, allowed = _column_range("T_rec")
            if not contains(t_rec):     # a number from an API cohort
                raise ValueError(f"T_rec = {one_line(shown(t_rec), 40)} s is out of range; "
                                 f"allowed: {allowed}")
            overrides["T_rec"] = float(t_rec)
        mvc = row.get("mvc_csv")
        mvc = "" if mvc is None else str(mvc).strip()
        if mvc:
            given = [c for c in THETA_COLUMNS
                     if row.get(c) is not None and str(row.get(c)).strip()]
            if given:
                raise ValueError(f"give either {', '.join(THETA_COLUMNS)} or mvc_csv, not "
                                 f"both ({', '.join(given)} given with mvc_csv)")
            # The anthropometrics are checked now, theta after the fit.
            Subject(M_max=100.0, T_fat=10.0, fit_min=0.5, shoulder_height=h, body_mass=m,
                    overrides=overrides)
            path = Path(mvc)
            if not path.is_absolute():
                path = base / path
            return Item(order, ident, recording=str(path), body=(h, m, overrides),
                         line=row.get("_line"))
        kwargs = {name: _number(row, name) for name in ("M_max", "T_fat", "fit_min")}
        t_s = _number(row, "T_s", required=False)
        if t_s is not None:
            kwargs["T_s"] = t_s
        subject = Subject(shoulder_height=h, body_mass=m, overrides=overrides, **kwargs)
        return Item(order, ident, subject=subject, line=row.get("_line"))
    except ValueError as e:
        where = f"cohort line {row['_line']}: " if "_line" in row else ""
        return Item(order, ident, error=one_line(f"{where}{e}"), line=row.get("_line"))


def cohort_file(path):
    """A cohort CSV -> (its header, its rows that are not blank as (line,
    cells), the file's folder); ValueError for a file that is no cohort
    (header, encoding, separator)."""
    path = Path(path)
    if path.suffix.lower() in (".xlsx", ".xls", ".xlsm", ".ods"):
        raise ValueError(f"cohort {path} is a spreadsheet workbook; save the cohort as CSV "
                         f"(comma-separated, header {','.join(COHORT_COLUMNS)}); its "
                         "recordings (mvc_csv) may be .xlsx")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:   # a spreadsheet's BOM
            text = f.read()
    except UnicodeDecodeError:
        raise ValueError(f"cohort {path} is not UTF-8 text") from None
    except OSError as e:
        raise ValueError(f"cohort = {str(path)!r} cannot be read: {e.strerror}") from None
    reader = csv.reader(io.StringIO(text, newline=""))   # \n, \r\n or \r line ends
    try:
        header = [c.strip() for c in next(reader)]
    except StopIteration:
        raise ValueError(f"cohort {path} is empty; it needs the header "
                         f"{','.join(COHORT_COLUMNS)}") from None
    except csv.Error as e:
        raise ValueError(f"cohort {path}: {e}") from None
    # With mvc_csv, theta may come from the recordings only: its columns may
    # be left out (a row without a recording then says "M_max is missing").
    missing = [c for c in COHORT_COLUMNS if c not in header
               and not ("mvc_csv" in header and c in THETA_COLUMNS)]
    unknown = [c for c in header if c not in COHORT_COLUMNS + OPTIONAL_COLUMNS]
    dup = sorted({c for c in header if header.count(c) > 1})
    if len(header) == 1 and (";" in header[0] or "\t" in header[0]):
        sep = "';'" if ";" in header[0] else "tabs"
        raise ValueError(f"cohort {path}: its columns are separated by {sep}; the cohort "
                         f"is comma-separated: {','.join(COHORT_COLUMNS)}")
    if missing or unknown or dup:
        what = "; ".join(x for x in (
            f"missing column(s) {', '.join(missing)}" if missing else "",
            f"unknown column(s) {', '.join(unknown)}" if unknown else "",
            f"repeated column(s) {', '.join(dup)}" if dup else "") if x)
        raise ValueError(f"cohort {path}: {what}; columns: {','.join(COHORT_COLUMNS)} "
                         f"and optionally {','.join(OPTIONAL_COLUMNS)}")
    rows = []
    try:
        for cells in reader:
            if any(c.strip() for c in cells):       # not a blank line
                rows.append((reader.line_num, cells))
    except csv.Error as e:
        raise ValueError(f"cohort {path}, line {reader.line_num}: {e}") from None
    return tuple(header), rows, path.parent


def _too_many_cells(line, cells, header):
    return (f"cohort line {line}: {len(cells)} cells for {len(header)} "
            f"columns{_TOO_MANY_CELLS}")


def _file_items(header, rows, base):
    """A cohort file's rows ((line, cells) under ``header``) -> Items: a row
    that gives theta with its cells, for :func:`checked` where it is
    computed; any other checked now (:func:`_item_of`): one with a
    recording (the client reads it) or without an id."""
    at_id, width = header.index("id"), len(header)
    at_mvc = header.index("mvc_csv") if "mvc_csv" in header else width
    items = []
    for order, (line, cells) in enumerate(rows):
        if len(cells) > width:
            items.append(Item(order, cells[at_id].strip(), line=line,
                              error=_too_many_cells(line, cells, header)))
            continue
        ident = cells[at_id].strip() if at_id < len(cells) else ""
        if ident == "" or (at_mvc < len(cells) and cells[at_mvc].strip()):
            items.append(_item_of(order, dict(zip(header, cells), _line=line), base))
        else:        # Item(order, ident, line=line, cells=..., columns=header)
            items.append(_item(order, ident, None, None, (), (), None, line, tuple(cells),
                               header))
    return items


#: Said of a cohort row with more cells than the header has columns.
_TOO_MANY_CELLS = ("; a decimal comma (0,68) splits a number into two cells: write 0.68, "
                   "and quote a cell that holds a comma")


def load_cohort(cohort):
    """Cohort (CSV path, or list of dicts or Subjects) -> (items in cohort order,
    whether any subject has a recording)."""
    if isinstance(cohort, (str, os.PathLike)):
        header, rows, base = cohort_file(cohort)
        has_mvc = "mvc_csv" in header
    else:
        rows, base, has_mvc = _api_rows(cohort)
    if len(rows) > MAX_SUBJECTS:
        raise ValueError(f"the cohort has {len(rows)} subjects; allowed: at most {MAX_SUBJECTS}")
    if not rows:
        where = f"cohort {cohort}" if isinstance(cohort, (str, os.PathLike)) else "the cohort"
        raise ValueError(f"{where} has no subjects; allowed: 1 to {MAX_SUBJECTS} rows "
                         "under the header")
    if isinstance(cohort, (str, os.PathLike)):
        items = _file_items(header, rows, base)
    else:
        items = [Item(order, row["id"], subject=row["_subject"]) if "_subject" in row
                 else _item_of(order, row, base) for order, row in enumerate(rows)]
    return _unique_ids(items), has_mvc


def _api_rows(cohort):
    """An API cohort (a list of dicts or Subjects) -> (its rows as dicts,
    ``{"id", "_subject"}`` for a Subject; the current folder; whether a row
    has a recording); ValueError for an entry of another type or key."""
    try:
        entries = list(cohort)
    except TypeError:
        raise ValueError("cohort must be a CSV path or a list of dicts or Subjects") from None
    rows, has_mvc = [], False
    for i, entry in enumerate(entries):
        if isinstance(entry, Subject):
            rows.append({"id": str(i + 1), "_subject": entry})
        elif isinstance(entry, dict):
            row = dict(entry)
            row.setdefault("id", str(i + 1))
            unknown = [k for k in row if k not in COHORT_COLUMNS + OPTIONAL_COLUMNS]
            if unknown:
                raise ValueError(f"cohort[{i}]: unknown key(s) {', '.join(map(str, unknown))}; "
                                 f"keys: {','.join(COHORT_COLUMNS + OPTIONAL_COLUMNS)}")
            has_mvc = has_mvc or bool(str(row.get("mvc_csv") or "").strip())
            rows.append(row)
        else:
            raise ValueError(f"cohort[{i}] is a {type(entry).__name__}; allowed: a dict "
                             "of cohort columns or a Subject")
    return rows, Path.cwd(), has_mvc


def _unique_ids(items):
    """``items`` (in cohort order), each group of rows with the same id (or
    without one) replaced by one error Item at the first of them: every
    occurrence is an error, reported once per (id, N)."""
    first = {}
    for item in items:
        if first.setdefault(item.id, item) is not item:
            break
    else:                   # no id twice: the common case, one look-up per row
        return items
    seen = {}
    for item in items:
        seen.setdefault(item.id, []).append(item)
    out = []
    for ident, group in seen.items():
        if len(group) == 1:
            out.append(group[0])
            continue
        # Named as every other row error names its row: by the cohort file's
        # line (an API cohort: its rows' 1-based numbers).
        if all(g.line for g in group):
            where = "cohort lines " + ", ".join(str(g.line) for g in group)
        else:
            where = "cohort rows " + ", ".join(f"#{g.order + 1}" for g in group)
        what = "id is missing" if ident == "" else f"id {ident!r} is not unique"
        out.append(Item(group[0].order, ident,
                         error=f"{what}: {where} (the rows are not computed)"))
    out.sort(key=lambda it: it.order)
    return out


def parse_reps(reps):
    """N as an int, a sequence of ints, or a text like ``"10"``, ``"1-20"`` or
    ``"5,10,12-15"`` -> a sorted tuple of distinct ints in [1, MAX_REPS]."""
    import numbers

    allowed = f"whole numbers in [1, {MAX_REPS}], e.g. 10, 1-20 or 5,10,12-15"
    if isinstance(reps, str):
        values = set()
        for part in reps.split(","):
            lo, sep, hi = part.strip().partition("-")
            try:
                a = int(lo)
                b = int(hi) if sep else a
            except ValueError:
                raise ValueError(f"reps = {reps!r} is not understood; allowed: {allowed}") from None
            if b < a:
                raise ValueError(f"reps = {reps!r}: {part.strip()} is an empty range; "
                                 f"allowed: {allowed}")
            # Bounds before expanding: "1-1000000000" must not build a huge list;
            # a set holds at most MAX_REPS values however many parts repeat.
            if a < 1 or b > MAX_REPS:
                raise ValueError(f"reps = {reps!r} is out of range; allowed: {allowed}")
            values.update(range(a, b + 1))
    elif isinstance(reps, numbers.Integral):
        values = [reps]
    else:
        try:
            source = iter(reps)
        except TypeError:
            raise ValueError(f"reps = {reps!r} is not understood; allowed: {allowed}") from None
        values = set()
        for v in source:            # checked one by one: range(1, 10**9) stops early
            if (isinstance(v, bool) or not isinstance(v, numbers.Integral)
                    or not 1 <= v <= MAX_REPS):
                raise ValueError(f"reps = {reps!r} is out of range; allowed: {allowed}")
            values.add(int(v))
    for v in values:
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or not 1 <= v <= MAX_REPS:
            raise ValueError(f"reps = {reps!r} is out of range; allowed: {allowed}")
    if not values:
        raise ValueError(f"reps = {reps!r} is empty; allowed: {allowed}")
    return tuple(sorted({int(v) for v in values}))


#: Table 1's ranges of theta (the nine persons' extremes) and assumed ranges of
#: the anthropometrics (``nrm paper``'s calibrated h_S span 0.60-0.72 m).
TABLE1_RANGES = {"M_max": (42.69, 285.06), "T_fat": (1.77, 37.40), "fit_min": (0.05, 0.70),
                 "shoulder_height": (0.58, 0.74), "body_mass": (50.0, 100.0)}


def random_cohort(n, seed=0):
    """``n`` random subjects, uniform in :data:`TABLE1_RANGES`, as cohort dicts
    (ids ``s1``, ``s2``, ...; T_s = 0.11 s), reproducible by ``seed``."""
    import random

    rng = random.Random(seed)
    return [dict({"id": f"s{i + 1}", "T_s": 0.11},
                 **{k: rng.uniform(lo, hi) for k, (lo, hi) in TABLE1_RANGES.items()})
            for i in range(n)]


def write_cohort(rows, path):
    """Write cohort dicts as a cohort CSV (floats exactly, by repr)."""
    columns = [c for c in COHORT_COLUMNS + OPTIONAL_COLUMNS if any(c in r for r in rows)]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        for r in rows:
            writer.writerow([cell_text(r.get(c)) for c in columns])
