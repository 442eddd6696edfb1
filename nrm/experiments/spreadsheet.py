"""Recordings saved as workbooks: ``.xlsx`` read with openpyxl, other
spreadsheet and binary formats refused with one line.

:func:`workbook_lines` turns one sheet of an ``.xlsx`` file into the text
lines the CSV reader of :mod:`nrm.experiments.recording_files` parses (cells
joined by tabs, numbers written back exactly, ``repr``), so a workbook's
header, metadata and unit rows are read exactly as a CSV's.
"""

import io
import math
from pathlib import Path

#: Suffixes of formats that are not read: export CSV or xlsx instead.
REFUSED = {".xls": "an Excel 97-2003 workbook", ".xlsm": "a macro-enabled workbook",
           ".xlsb": "a binary Excel workbook", ".ods": "an OpenDocument spreadsheet",
           ".numbers": "a Numbers document", ".mat": "a MATLAB file",
           ".c3d": "a C3D motion file", ".pdf": "a PDF document", ".docx": "a Word document",
           ".zip": "a zip archive", ".h5": "an HDF5 file", ".hdf5": "an HDF5 file"}
#: Magic bytes of binary containers a text reader would misread.
_MAGIC = ((b"PK\x03\x04", "a zip container (an .xlsx or .ods saved under another name?)"),
          (b"\xd0\xcf\x11\xe0", "an Excel 97-2003 (.xls) or other OLE file"),
          (b"%PDF", "a PDF document"))
#: A file whose first 64 kB hold a NUL byte, or more than this share of
#: other control bytes (not tab, line feed, form feed or carriage return),
#: is binary, not a text export.
BINARY_SHARE = 0.01
EXPORT_HINT = "export the recording as CSV (comma, semicolon or tab) or as .xlsx"
#: Columns of a sheet that are read (a recording needs two; more only
#: widen every row).
MAX_COLUMNS = 64
#: The reading of a sheet stops after this many empty rows in a row.
MAX_EMPTY_ROWS = 1000
#: A workbook may unpack to at most this many times the file size limit
#: (recording_file_size): sheet XML is several times its text's size.
UNPACKED_FACTOR = 8.0


def refused_format(path, data):
    """The one-line reason a file is not read (its suffix or its first
    bytes name a format other than CSV text or .xlsx, or they are binary:
    a NUL byte or more than :data:`BINARY_SHARE` control bytes), or None."""
    suffix = Path(path).suffix.lower()
    if suffix in REFUSED:
        return f"{path}: {REFUSED[suffix]} ({suffix}) cannot be read; {EXPORT_HINT}"
    if suffix == ".xlsx":
        return None
    for magic, what in _MAGIC:
        if data.startswith(magic):
            return f"{path}: the file is {what}, not text; {EXPORT_HINT}"
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        return None             # UTF-16 text (its byte-order mark)
    head = data[:65536]
    control = sum(head.count(bytes([c])) for c in range(32) if c not in (9, 10, 12, 13))
    if b"\0" in head or control > BINARY_SHARE * max(len(head), 1):
        return (f"{path}: not a text file ({control} control bytes in its first "
                f"{len(head)}); {EXPORT_HINT}")
    return None


def _cell(value):
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, int):
        return str(value)
    if hasattr(value, "isoformat"):
        return value.isoformat()
    return str(value).replace("\t", " ").replace("\n", " ")


def workbook_lines(path, data, sheet=None):
    """Text lines (tab-separated cells) of one sheet of an .xlsx workbook.

    Parameters
    ----------
    path : str or pathlib.Path
        For messages.
    data : bytes
        The file's bytes.
    sheet : str, optional
        The sheet's name or its 1-based number; default: the first sheet.

    Returns
    -------
    list of str
    """
    try:
        from openpyxl import load_workbook
    except ImportError:   # pragma: no cover - a dependency of nrm
        raise ValueError(f"{path}: reading .xlsx needs openpyxl (pip install openpyxl); "
                         f"or {EXPORT_HINT.replace('export', 'export it')}") from None
    _check_unpacked(path, data)
    try:
        book = load_workbook(io.BytesIO(data), read_only=True, data_only=True)
    except Exception as e:   # openpyxl raises many kinds for a damaged file
        raise ValueError(f"{path}: not a readable .xlsx workbook ({type(e).__name__}); "
                         f"{EXPORT_HINT}") from None
    try:
        names = book.sheetnames
        if sheet is None:
            ws = book.worksheets[0]
        elif str(sheet).strip() in names:
            ws = book[str(sheet).strip()]
        elif str(sheet).strip().isdigit() and 1 <= int(sheet) <= len(names):
            ws = book.worksheets[int(sheet) - 1]
        else:
            raise ValueError(f"{path}: sheet = {sheet!r} is not in the workbook; allowed: "
                             f"{', '.join(repr(n) for n in names)} or 1-{len(names)}")
        try:
            lines, dates, holes = _sheet_lines(ws)
        except Exception as e:   # a damaged sheet (truncated XML) fails while read
            raise ValueError(f"{path}: not a readable .xlsx workbook (sheet {ws.title!r}: "
                             f"{type(e).__name__}); {EXPORT_HINT}") from None
        title = ws.title
    finally:
        book.close()
    rows = sum(1 for line in lines if line)
    others = ", ".join(repr(n) for n in names)
    if rows == 0:
        raise ValueError(f"{path}: the sheet {title!r} is empty; the workbook's sheets: "
                         f"{others}; choose one with sheet=NAME (--sheet NAME) or {EXPORT_HINT}")
    if dates > rows // 2:
        raise ValueError(f"{path}: the sheet {title!r} holds Excel dates or times in its first "
                         f"column ({dates} of {rows} rows), not seconds: format the time "
                         f"column as numbers (seconds or ms), or {EXPORT_HINT}")
    if holes > max(1, rows // 100) and _has_formulas(data, title):
        raise ValueError(f"{path}: the sheet {title!r} holds formulas without computed values "
                         "(saved by a program that does not calculate them; "
                         f"{holes} empty cells in rows of numbers): open and save it in Excel, "
                         f"or {EXPORT_HINT}")
    if not any(_numeric_cells(line) >= 2 for line in lines):
        raise ValueError(f"{path}: the sheet {title!r} holds no rows of numbers (a recording "
                         f"needs a time and a moment column); the workbook's sheets: {others}; "
                         "choose the one with the recording with sheet=NAME (--sheet NAME)")
    return lines


def _numeric_cells(line):
    """How many of a sheet line's cells are numbers."""
    count = 0
    for cell in line.split("\t"):
        try:
            float(cell)
        except ValueError:
            continue
        count += 1
    return count


def _check_unpacked(path, data):
    import zipfile
    from nrm.limits import limit
    most = UNPACKED_FACTOR * limit("recording_file_size").hi
    try:
        total = sum(i.file_size for i in zipfile.ZipFile(io.BytesIO(data)).infolist())
    except Exception as e:
        raise ValueError(f"{path}: not a readable .xlsx workbook ({type(e).__name__}); "
                         f"{EXPORT_HINT}") from None
    if total > most:
        raise ValueError(f"{path}: the workbook unpacks to {total / 1e6:.0f} MB, more than "
                         f"{most / 1e6:.0f} MB ({UNPACKED_FACTOR:g} x recording_file_size); "
                         f"{EXPORT_HINT}")


def _sheet_lines(ws):
    """(lines, rows whose first cell is a date or time, empty cells inside
    rows of numbers) of a sheet: at most :data:`MAX_COLUMNS` columns, and
    the reading stops after :data:`MAX_EMPTY_ROWS` empty rows in a row (a
    stray cell far below the data is no reason to read a million rows)."""
    lines, dates, holes, empty = [], 0, 0, 0
    for row in ws.iter_rows(values_only=True, max_col=MAX_COLUMNS):
        cells = [_cell(v) for v in row]
        while cells and cells[-1] == "":
            cells.pop()
        if not cells:
            empty += 1
            if empty > MAX_EMPTY_ROWS:
                break
        else:
            empty = 0
            first = row[0]
            dates += hasattr(first, "isoformat") or type(first).__name__ == "timedelta"
            if isinstance(first, (int, float)) and not isinstance(first, bool):
                holes += sum(1 for v in row[1:len(cells)] if v is None)
                holes += len(cells) < 2
        lines.append("\t".join(cells))
    return lines, dates, holes


def _has_formulas(data, title):
    """Whether the sheet ``title`` holds formulas (its first 1000 rows)."""
    from openpyxl import load_workbook
    try:
        book = load_workbook(io.BytesIO(data), read_only=True, data_only=False)
        try:
            for k, row in enumerate(book[title].iter_rows(values_only=True,
                                                           max_col=MAX_COLUMNS)):
                if any(isinstance(v, str) and v.startswith("=") for v in row):
                    return True
                if k > 1000:
                    break
        finally:
            book.close()
    except Exception:
        return False
    return False
