"""Reading MVC recordings: device exports (CSV text or .xlsx) to SI samples.

:func:`read_recording` reads a device's export (or a file nrm wrote) into
a :class:`RawRecording`: time [s], moment [N.m], and what was detected
about the file (delimiter, decimal mark, columns, units, dropped rows).
:func:`read_file_bytes` is the one place that opens a recording: regular
files only, of bounded size.

Units: time in s (files may hold ms), moment in N.m (files may hold kN.m
or ft.lbf; 1 ft.lbf = 0.3048 m x 4.4482216152605 N = 1.3558179483314004 N.m).
"""

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nrm.experiments.mvc import set_samples
from nrm.experiments.units import (
    MOMENT_UNIT_HELP, MOMENT_UNITS, TIME_UNIT_HELP, TIME_UNITS, MOMENT_SPELLINGS,
    TIME_SPELLINGS, canonical_spelling, canonical_unit,
)
from nrm.limits import limit

_TIME_NAMES = {"time", "t", "zeit", "timestamp", "time stamp", "elapsed", "elapsed time",
               "elapsed_time", "sec", "seconds"}
_MOMENT_WORDS = ("moment", "torque", "drehmoment")
_MOMENT_NAMES = {"m", "m_meas", "mmeas", "tq"}

#: Largest share of data rows with a bad cell (blank, text, NaN, inf, absurd) that
#: are dropped with a warning (table entry recording_bad_rows); more is an error.
MAX_BAD_ROWS = limit("recording_bad_rows").hi
_HINT = ("name them in the header as in time_s,moment_Nm (the project's own header "
         "time_s,moment_Nm), or give them")


@dataclass(frozen=True)
class RawRecording:
    """A recording as read from a file, converted to SI units.

    Attributes
    ----------
    time : numpy.ndarray
        Time stamps [s], strictly increasing, any origin and spacing.
    moment : numpy.ndarray
        Moment [N.m].
    source : str
        File name (or ``"<memory>"``).
    delimiter : str
        ``","``, ``";"`` or ``"\\t"``.
    decimal : str
        Decimal mark, ``"."`` or ``","``.
    time_column, moment_column : str
        Header names of the columns used.
    time_unit : str
        ``"s"`` or ``"ms"`` (as in the file; ``time`` is in s).
    moment_unit : str
        ``"Nm"``, ``"kNm"`` or ``"ftlb"`` (as in the file; ``moment`` is in N.m).
    bom : bool
        The file started with a UTF-8 byte-order mark.
    how : dict
        For each of ``time_column``, ``moment_column``, ``time_unit``,
        ``moment_unit``: ``"given"``, ``"header"`` or ``"default"``.
    dropped_lines : tuple of int
        Line numbers of the file whose rows were dropped (a bad cell, or a
        summary line after the data).
    warnings : tuple of str
        What reading the file noted (dropped rows).
    """

    time: np.ndarray
    moment: np.ndarray
    source: str = "<memory>"
    delimiter: str = ","
    decimal: str = "."
    time_column: str = "time_s"
    moment_column: str = "moment_Nm"
    time_unit: str = "s"
    moment_unit: str = "Nm"
    bom: bool = False
    how: dict = field(default_factory=dict)
    dropped_lines: tuple = ()
    warnings: tuple = ()

    def __post_init__(self):
        set_samples(self, f"{self.source}: the recording", f"{self.source}: time stamps")

    @classmethod
    def of(cls, recording):
        """A :class:`RawRecording` of an :class:`MvcRecording` (time [s], moment [N.m])."""
        return cls(recording.time, recording.moment)

    @property
    def sample_interval(self):
        """Median spacing of the time stamps [s]."""
        return float(np.median(np.diff(self.time)))

    def as_dict(self):
        """File format as detected (no samples)."""
        return {"source": self.source, "samples": int(self.time.size),
                "delimiter": {",": "comma", ";": "semicolon", "\t": "tab"}[self.delimiter],
                "decimal": self.decimal, "bom": self.bom,
                "time_column": self.time_column, "moment_column": self.moment_column,
                "time_unit": self.time_unit, "moment_unit": self.moment_unit,
                "detected_by": dict(self.how), "dropped_lines": list(self.dropped_lines),
                "start_s": float(self.time[0]), "end_s": float(self.time[-1]),
                "sample_interval_s": self.sample_interval}


# --- reading ------------------------------------------------------------------



def _split_name(header):
    """Header cell -> (base name, unit text or None)."""
    h = header.strip().strip('"').strip("'").strip()
    m = re.match(r"^(.*?)\s*[\[(]\s*([^\])]*?)\s*[\])]\s*$", h)
    if m:
        return m.group(1).strip(), m.group(2)
    m = re.match(r"^(.*?)\s*[_/ ]\s*([^_/ ]+)$", h)
    if m and (canonical_spelling(m.group(2), TIME_SPELLINGS)
              or canonical_spelling(m.group(2), MOMENT_SPELLINGS)):
        return m.group(1).strip(), m.group(2)
    return h, None


def _classify(header):
    """'time', 'moment' or None, and the canonical unit found (or None)."""
    base, unit_text = _split_name(header)
    b = base.lower()
    t_unit = canonical_spelling(unit_text, TIME_SPELLINGS) if unit_text else None
    m_unit = canonical_spelling(unit_text, MOMENT_SPELLINGS) if unit_text else None
    if b in _TIME_NAMES or "time" in b:
        return "time", t_unit
    if b in _MOMENT_NAMES or any(w in b for w in _MOMENT_WORDS):
        return "moment", m_unit
    if t_unit:
        return "time", t_unit
    if m_unit:
        return "moment", m_unit
    return None, None


def _number(text, decimal):
    s = text.strip().strip('"').strip()
    if decimal == ",":
        if "." in s and "," in s:
            raise ValueError("thousands separators")
        s = s.replace(",", ".")
    return float(s)


def _is_numeric_row(cells, decimal):
    try:
        for c in cells:
            if c.strip():
                _number(c, decimal)
        return any(c.strip() for c in cells)
    except ValueError:
        return False


def _pick_column(name, headers, kind, option, source):
    """Column index for a given name or 1-based number."""
    text = str(name).strip()
    if text.isdigit() and 1 <= int(text) <= len(headers):
        return int(text) - 1
    low = [h.strip().strip('"').strip().lower() for h in headers]
    if text.lower() in low:
        return low.index(text.lower())
    raise ValueError(f"{source}: {option} = {name!r} is not a column; allowed: "
                     f"{', '.join(repr(h) for h in headers)} or their numbers 1-{len(headers)}")


def read_recording(path, time_column=None, moment_column=None, time_unit=None,
                   moment_unit=None, sheet=None):
    """Read an MVC recording exported by a device (or written by nrm).

    The file is text (UTF-8, with or without a byte-order mark; UTF-16
    with one; else Latin-1; a binary file is refused as "not a text file") with a header line naming the columns, then one row per
    sample. Lines before the header that are not numbers (a device's
    metadata) and blank lines are skipped; the header is the last
    non-numeric line before the first row of numbers.

    * Delimiter: comma, semicolon or tab, the one that splits the header
      and the rows into the same number (>= 2) of fields.
    * Decimal mark: a point, or a comma where the delimiter is a semicolon
      or tab (``1,25``); thousands separators are refused.
    * Columns: the time column is the one named ``time``, ``t``, ``zeit``,
      ``timestamp`` (or containing "time"), the moment column the one
      named ``moment``, ``torque``, ``M`` (or containing those words), or
      the only column with a time or moment unit. Units come from the
      header: ``Time [s]``, ``Moment (Nm)``, ``time_ms``, ``torque_ftlb``,
      ``kN.m`` etc. Where a column or unit cannot be told from the header
      the error says which argument to give.
    * Time stamps: any origin (e.g. session time from 100 s, negative
      pre-trigger times) and uneven spacing; they must increase strictly.
    * Bad cells: a row with a missing, blank, text, non-finite (NaN,
      inf) or absurd (beyond +-1e9 as written, table entry
      ``recording_value``) time or moment is dropped with a note naming its line, as
      long as at most 1 % of the rows are (table entry
      ``recording_bad_rows``); more is an error naming the first bad line.
      Lines after the last row whose time is a number (a device's summary,
      ``Mittelwert;80,3``) are dropped with a warning.

    Every error names the file and, where one line is at fault, its number.

    A file without a header (only numbers) is refused unless both columns
    are given as numbers (``"1"``, ``"2"``) and both units are given.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    time_column, moment_column : str, optional
        Header name (case-insensitive) or 1-based column number of the time
        and the moment; default: detected from the header.
    time_unit : str, optional
        Unit of the time column, ``"s"`` or ``"ms"`` (any spelling of
        :data:`TIME_UNIT_HELP`, any case); default: from the header.
    moment_unit : str, optional
        Unit of the moment column, ``"Nm"``, ``"kNm"`` or ``"ftlb"`` (N.m,
        kN.m, ft.lbf; any spelling of :data:`MOMENT_UNIT_HELP`, any case);
        default: from the header.
    sheet : str, optional
        Of an ``.xlsx`` workbook (read with openpyxl, its cells as a CSV's
        fields): the sheet's name or 1-based number; default: the first.

    Returns
    -------
    RawRecording
        Time [s] and moment [N.m], plus what was detected.
    """
    time_unit, moment_unit = _given_units(time_unit, moment_unit)
    path = Path(path)
    source = str(path)
    text_lines, bom = _text_lines(path, source, sheet)
    lines = [(i + 1, ln) for i, ln in enumerate(text_lines) if ln.strip()]
    if not lines:
        raise ValueError(f"{source}: the file is empty")
    delim = _delimiter(source, lines)
    rows = _split_rows(source, lines, delim)
    decimal = _decimal(rows, delim)
    first, headers = _header(source, rows, decimal, delim, time_column, moment_column,
                             time_unit, moment_unit)
    how = {}
    it, im = _columns(source, headers, time_column, moment_column, how)
    tu = _unit_of(source, headers, it, time_unit, TIME_SPELLINGS, "time",
                  "time_unit (--time-unit)", "s, ms", how)
    mu = _unit_of(source, headers, im, moment_unit, MOMENT_SPELLINGS, "moment",
                  "moment_unit (--moment-unit)", "Nm, kNm, ftlb", how)
    t, m, good_lines, dropped, warnings = _samples(source, rows[first:], it, im, headers,
                                                   decimal)
    t = np.array(t, dtype=float) * TIME_UNITS[tu]
    m = np.array(m, dtype=float) * MOMENT_UNITS[mu]
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise ValueError(f"{source}: line {good_lines[i + 1]}: time stamps must increase "
                         f"strictly; {t[i + 1]:g} s does not follow {t[i]:g} s "
                         f"(line {good_lines[i]})")
    return RawRecording(t, m, source=source, delimiter=delim, decimal=decimal,
                        time_column=headers[it], moment_column=headers[im], time_unit=tu,
                        moment_unit=mu, bom=bom, how=how,
                        dropped_lines=dropped,
                        warnings=tuple(warnings))




def _given_units(time_unit, moment_unit):
    """The given units in their canonical names (None stays None)."""
    if time_unit is not None:
        unit = canonical_unit(time_unit, "time")
        if unit is None:
            raise ValueError(f"time_unit = {time_unit!r} is unknown; allowed: {TIME_UNIT_HELP}")
        time_unit = unit
    if moment_unit is not None:
        unit = canonical_unit(moment_unit, "moment")
        if unit is None:
            raise ValueError(f"moment_unit = {moment_unit!r} is unknown; allowed: "
                             f"{MOMENT_UNIT_HELP}")
        moment_unit = unit
    return time_unit, moment_unit


def _text_lines(path, source, sheet):
    """(text lines, UTF-8 BOM?) of a recording file or of a workbook's sheet."""
    from nrm.experiments.spreadsheet import refused_format, workbook_lines
    data = read_file_bytes(path)
    refused = refused_format(path, data)
    if refused:
        raise ValueError(refused)
    bom = data.startswith(b"\xef\xbb\xbf")
    if path.suffix.lower() == ".xlsx":
        text_lines = workbook_lines(source, data, sheet)
    elif sheet is not None:
        raise ValueError(f"{source}: sheet = {sheet!r} is only for .xlsx workbooks")
    elif data.startswith((b"\xff\xfe", b"\xfe\xff")):
        try:
            text_lines = data.decode("utf-16").splitlines()
        except UnicodeDecodeError:
            raise ValueError(f"{source}: not UTF-16 text after its byte-order mark") from None
    else:
        try:
            text_lines = data.decode("utf-8-sig").splitlines()
        except UnicodeDecodeError:
            text_lines = data.decode("latin-1").splitlines()
    return text_lines, bom


def _delimiter(source, lines):
    # Delimiter: the one giving the same field count >= 2 on most of the first lines.
    sample = [ln for _, ln in lines[:50]]
    best = None
    for delim in (";", "\t", ","):
        counts = [ln.count(delim) for ln in sample]
        tail = counts[len(counts) // 2:]
        mode = max(set(tail), key=tail.count)
        if mode >= 1:
            share = sum(c == mode for c in counts) / len(counts)
            if best is None or share > best[1] + 1e-9:
                best = (delim, share)
    if best is None:
        raise ValueError(f"{source}: no comma, semicolon or tab between the columns; "
                         "allowed delimiters: comma, semicolon, tab")
    delim = best[0]
    return best[0]


def _split_rows(source, lines, delim):
    """(line number, cells) of each line; the csv module splits them, so quoted
    fields may hold the delimiter."""
    # Split with the csv module: quoted fields may hold the delimiter.
    rows = []
    for no, ln in lines:
        try:
            rows.append((no, next(csv.reader([ln], delimiter=delim))))
        except csv.Error as e:
            raise ValueError(f"{source}: line {no}: {e}") from None

    return rows


def _decimal(rows, delim):
    # Decimal mark: a comma only with ';' or tab, when the numbers use it.
    decimal = "."
    if delim != ",":
        for _, cells in rows[-20:]:
            if any("," in c for c in cells):
                decimal = ","
                break
    return decimal


def _header(source, rows, decimal, delim, time_column, moment_column, time_unit, moment_unit):
    """(index of the first row of numbers, the column names)."""
    first = next((k for k, (_, cells) in enumerate(rows) if _is_numeric_row(cells, decimal)), None)
    if first is None:
        raise ValueError(f"{source}: no rows of numbers found (delimiter {delim!r}, decimal "
                         f"mark {decimal!r}; thousands separators are not allowed)")
    if first == 0:
        if (time_column is not None and moment_column is not None and time_unit
                and moment_unit and str(time_column).isdigit() and str(moment_column).isdigit()):
            headers = [str(i + 1) for i in range(len(rows[0][1]))]
        else:
            raise ValueError(f"{source}: line {rows[0][0]} holds numbers, not column names: "
                             "the file needs a header line naming the time and moment columns "
                             "with their units (e.g. the header time_s,moment_Nm), or give both "
                             "columns by number and both units")
    else:
        headers = [c.strip().strip('"').strip() for c in rows[first - 1][1]]
        units = [canonical_spelling(h.strip("[]() "), TIME_SPELLINGS)
                 or canonical_spelling(h.strip("[]() "), MOMENT_SPELLINGS) for h in headers]
        if first >= 2 and any(units) and all(u or not h for u, h in zip(units, headers)):
            # A row of units under the row of names: "Time;Moment" then "s;Nm".
            names = [c.strip().strip('"').strip() for c in rows[first - 2][1]]
            if len(names) == len(headers):
                headers = [f"{n} [{u.strip('[]() ')}]" if u else n
                           for n, u in zip(names, headers)]
    return first, headers


def _columns(source, headers, time_column, moment_column, how):
    """Indices of the time and the moment column (``how`` notes how each was found)."""
    kinds = [_classify(h) for h in headers]
    it = _column_of(source, headers, kinds, "time", time_column, how)
    im = _column_of(source, headers, kinds, "moment", moment_column, how, other=it)
    if it == im:
        raise ValueError(f"{source}: the time and the moment are the same column "
                         f"{headers[it]!r}; give time_column and moment_column")
    return it, im


def _column_of(source, headers, kinds, kind, given, how, other=None):
    """The index of the time or moment column: given, or the one header of
    that kind (not ``other``, the column already taken)."""
    option = f"{kind}_column (--{kind}-column)"
    if given is not None:
        how[f"{kind}_column"] = "given"
        return _pick_column(given, headers, kind, option, source)
    cands = [i for i, (k, _) in enumerate(kinds) if k == kind and i != other]
    if len(cands) != 1:
        what = "none of the columns" if not cands else "several of the columns"
        verb = "looks" if not cands else "look"
        raise ValueError(f"{source}: {what} {', '.join(repr(h) for h in headers)} "
                         f"{verb} like the {kind}: " + _HINT +
                         f" as {kind}_column (--{kind}-column NAME)")
    how[f"{kind}_column"] = "header"
    return cands[0]


def _unit_of(source, headers, index, given, spellings, kind, option, allowed, how):
    """The unit of column ``index``: given, or from its header."""
    if given is not None:
        how[f"{kind}_unit"] = "given"
        return given
    _, unit_text = _split_name(headers[index])
    unit = canonical_spelling(unit_text, spellings) if unit_text else None
    if unit is None:
        said = f" ({unit_text!r} is not one)" if unit_text else ""
        raise ValueError(f"{source}: the unit of the {kind} column {headers[index]!r} is "
                         f"not in its name{said}: write it in the header (e.g. "
                         f"header time_s,moment_Nm) or give {option}; allowed: {allowed}")
    how[f"{kind}_unit"] = "header"
    return unit


def _samples(source, data_rows, it, im, headers, decimal):
    """(times, moments, their line numbers, the dropped line numbers, notes)."""
    # Samples. A row with a bad cell (missing, blank, text, NaN, inf, beyond 1e9) is
    # dropped with a warning while they are few (MAX_BAD_ROWS of the rows);
    # lines after the last row of numbers whose time is no number (a
    # device's summary, "Mittelwert;80,3") are dropped with a warning.
    last = max((k for k, (_, cells) in enumerate(data_rows)
                if len(cells) > it and _finite(cells[it], decimal)), default=len(data_rows) - 1)
    trailer = [no for no, _ in data_rows[last + 1:]]
    t, m, good_lines, bad = [], [], [], []
    most = limit("recording_value").hi
    for no, cells in data_rows[:last + 1]:
        why = None
        if len(cells) <= max(it, im):
            why = (f"{len(cells)} field(s), the {headers[it]!r} and {headers[im]!r} "
                   f"columns need {max(it, im) + 1}")
        else:
            try:
                tv, mv = _number(cells[it], decimal), _number(cells[im], decimal)
            except ValueError:
                why = (f"{cells[it].strip()!r}, {cells[im].strip()!r} are not two numbers "
                       f"(time, moment; decimal mark {decimal!r})")
            else:
                if not (math.isfinite(tv) and math.isfinite(mv)):
                    why = f"{cells[it].strip()!r}, {cells[im].strip()!r} holds a non-finite value"
                elif abs(tv) > most or abs(mv) > most:
                    name, v = (headers[it], tv) if abs(tv) > most else (headers[im], mv)
                    why = (f"{name} {v:.4g} is beyond +-{most:g} (recording_value): not a "
                           f"{'time' if v is tv else 'moment'} in its unit")
        if why is None:
            t.append(tv)
            m.append(mv)
            good_lines.append(no)
        else:
            bad.append((no, why))
    n_rows = last + 1
    if bad and len(bad) > MAX_BAD_ROWS * n_rows:
        no, why = bad[0]
        raise ValueError(f"{source}: line {no}: {why}; {len(bad)} of {n_rows} rows are bad, "
                         f"more than {100 * MAX_BAD_ROWS:g} % (recording_bad_rows) that would be "
                         "dropped")
    warnings = []
    if bad:
        warnings.append(f"{source}: dropped {len(bad)} of {n_rows} rows with a blank, text, "
                        f"non-finite or absurd (beyond +-{most:g}) cell, as bad samples: "
                        f"line(s) {_lines_text([no for no, _ in bad])}")
    if trailer:
        warnings.append(f"{source}: dropped {len(trailer)} line(s) after the data that are not "
                        f"samples (a summary?): line(s) {_lines_text(trailer)}")
    return t, m, good_lines, tuple(sorted([no for no, _ in bad] + trailer)), warnings


def _finite(text, decimal):
    try:
        return math.isfinite(_number(text, decimal))
    except ValueError:
        return False


def _lines_text(numbers, most=10):
    text = ", ".join(str(n) for n in numbers[:most])
    return text + (f" and {len(numbers) - most} more" if len(numbers) > most else "")


def read_file_bytes(path, most=None):
    """The bytes of ``path``: a regular file (not a device such as
    /dev/zero, a pipe or a folder) of at most ``most`` bytes (default: the
    table's ``recording_file_size``); ValueError "cannot read PATH: ..."
    instead of an OSError."""
    import os
    import stat
    most = int(limit("recording_file_size").hi) if most is None else most
    try:
        # stat before opening: opening a pipe would wait for its writer.
        mode = os.stat(path).st_mode
        if stat.S_ISDIR(mode):
            raise IsADirectoryError(21, "Is a directory")
        if not stat.S_ISREG(mode):
            raise ValueError(f"cannot read {path}: not a regular file (a device, pipe or "
                             "socket); save the recording to a file")
        with open(path, "rb") as f:
            data = f.read(most + 1)
    except FileNotFoundError:
        raise ValueError(f"cannot read {path}: no such file") from None
    except OSError as e:
        raise ValueError(f"cannot read {path}: {e.strerror or type(e).__name__}") from None
    if len(data) > most:
        raise ValueError(f"cannot read {path}: larger than {most / 1e6:g} MB "
                         "(recording_file_size); is it the recording?")
    return data
