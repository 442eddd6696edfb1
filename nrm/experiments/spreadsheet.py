"""Recordings saved as workbooks: ``.xlsx`` read with openpyxl, other
spreadsheet and binary formats refused with one line.

:func:`workbook_lines` turns one sheet of an ``.xlsx`` file into the text
lines the CSV reader of :mod:`nrm.experiments.recording` parses (cells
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
EXPORT_HINT = "export the recording as CSV (comma, semicolon or tab) or as .xlsx"


def refused_format(path, data):
    """The one-line reason a file is not read (its suffix or its first
    bytes name a format other than CSV text or .xlsx), or None."""
    suffix = Path(path).suffix.lower()
    if suffix in REFUSED:
        return f"{path}: {REFUSED[suffix]} ({suffix}) cannot be read; {EXPORT_HINT}"
    if suffix == ".xlsx":
        return None
    for magic, what in _MAGIC:
        if data.startswith(magic):
            return f"{path}: the file is {what}, not text; {EXPORT_HINT}"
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
        lines = []
        for row in ws.iter_rows(values_only=True):
            cells = [_cell(v) for v in row]
            while cells and cells[-1] == "":
                cells.pop()
            lines.append("\t".join(cells))
        return lines
    finally:
        book.close()
