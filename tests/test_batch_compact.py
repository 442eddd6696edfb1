"""The forms a batch keeps its subjects and rows in, made for speed, must
hold exactly what the plain forms hold: a cohort file's row as its cells
under the file's header (one tuple, pickled once per chunk), rows made
without the frozen ``__init__`` (:func:`~nrm.frontends.batch_rows.row_of`),
their lines written without a call per cell
(:func:`~nrm.frontends.batch_rows.lines_of`). The references are the
plain forms: the csv module's reading of the file, ``BatchRow(...)``
itself, and the csv module with ``cell_text`` per cell."""

import csv
import dataclasses
import io
import math
import pickle
import random

import numpy as np
import pytest

from batch_support import cohort, write
from nrm.frontends.batch_cohort import Item, checked, load_cohort
from nrm.frontends.batch_rows import (
    RECORDING_COLUMNS, ROW_FIELDS, BatchRow, cell_text, lines_of, result_columns, row_of,
)
from nrm.subject import PERSON2


def _mixed_cohort(tmp_path):
    """A cohort file with every kind of row: plain ones, cells the table
    refuses, a row with too many cells, a missing id, an id twice, a
    recording, and a T_rec column."""
    rows = cohort(30, seed=41)
    rows[3]["M_max"] = "nan"
    rows[5]["T_fat"] = "seven"
    rows[8]["id"] = ""
    rows[12]["id"] = rows[11]["id"]
    rows[14]["T_rec"] = 80.0
    rows[16].update(M_max="", T_fat="", fit_min="", T_s="", mvc_csv="rec.csv")
    columns = list(rows[0]) + ["T_rec", "mvc_csv"]
    path = write(rows, tmp_path / "cohort.csv", columns)
    with open(path, "a", newline="") as f:
        f.write("extra,120,7,0,58,0.68,60,0.11,,\n")          # a decimal comma: 11 cells
    return path


def test_a_chunk_of_items_pickles_back_equal_with_one_header(tmp_path):
    path = _mixed_cohort(tmp_path)
    items, _ = load_cohort(path)
    # A row still to be checked holds its cells under the header, as the
    # csv module reads them.
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = tuple(next(reader))
        lines = {reader.line_num: tuple(cells) for cells in reader}
    unchecked = [it for it in items if it.cells]
    assert len(unchecked) > 20
    for item in unchecked:
        assert (item.columns, item.cells) == (header, lines[item.line]), item
        assert (item.subject, item.recording, item.error) == (None, None, None)
    api, _ = load_cohort([PERSON2, {"M_max": 120.0, "T_fat": 7.0, "fit_min": 0.5,
                                    "shoulder_height": 0.68, "body_mass": 60.0},
                          {"M_max": "x", "T_fat": 7.0, "fit_min": 0.5,
                           "shoulder_height": 0.68, "body_mass": 60.0}])
    kinds = {"cells": 0, "error": 0, "recording": 0, "subject": 0}
    for item in items + api:
        kinds["cells" if item.cells else "error" if item.error else
              "recording" if item.recording else "subject"] += 1
    assert all(kinds.values()), kinds
    back = pickle.loads(pickle.dumps(items + api, protocol=pickle.HIGHEST_PROTOCOL))
    assert [type(b) for b in back] == [Item] * len(back)
    assert back == items + api
    for b, item in zip(back, items + api):
        assert dataclasses.astuple(b) == dataclasses.astuple(item)
        assert checked(b) == checked(item)
    with pytest.raises(dataclasses.FrozenInstanceError):
        back[0].id = "other"
    # The header travels once per chunk: every file row shares one tuple.
    headers = {id(b.columns) for b in back if b.cells}
    assert len(headers) == 1
    assert [b.order for b in back[:len(items)]] == [it.order for it in items]


def _values(rng):
    """One row's fields: each of the kinds a BatchRow's cells hold."""
    def number():
        return rng.choice([None, 0.0, -0.0, 1e-300, 12.345678901234567, math.inf, math.nan,
                           rng.uniform(-1e3, 1e3), 3, np.float64(rng.uniform(0, 99)),
                           np.float32(0.1), np.int64(7), np.float64("nan")])
    text = rng.choice(["", "ok", 'a "quoted", comma', "line\nbreak", "\u00b5s, \u00e9", " x "])
    return (rng.choice(["s1", "id,with,commas", '"q"', ""]), rng.randint(1, 60), number(),
            number(), rng.choice(["ok", "error"]), text, number(), number(), number(),
            number(), rng.choice([None, True, False]), number(), number(), number(),
            number(), rng.choice(["", "notes; more"]))


def test_row_of_is_the_rows_own_constructor():
    rng = random.Random(5)
    for _ in range(2000):
        values = _values(rng)
        row, plain = row_of(values), BatchRow(*values)
        assert type(row) is BatchRow
        assert dataclasses.astuple(row) == dataclasses.astuple(plain) == values
        assert repr(row) == repr(plain)
        assert hash(row) == hash(plain)
    with pytest.raises(dataclasses.FrozenInstanceError):
        row.status = "ok"
    for wrong in (values[:-1], values + ("",), ()):
        with pytest.raises(ValueError, match=f"{len(ROW_FIELDS)} fields"):
            row_of(wrong)


def test_a_row_without_a_fit_is_the_row_with_its_defaults():
    from nrm.frontends.batch_rows import NO_FIT
    head = ("s1", 10, 23.5, 23.41, "ok", "")
    assert row_of(head + NO_FIT) == BatchRow(*head)


def _plain_lines(rows, columns):
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    for row in rows:
        writer.writerow([cell_text(getattr(row, c)) for c in columns])
    return buf.getvalue()


@pytest.mark.parametrize("columns", [result_columns(False), result_columns(True), ("id",),
                                     ("message", "reps") + RECORDING_COLUMNS],
                         ids=["results", "with-recordings", "one-column", "reordered"])
def test_lines_of_writes_each_cell_as_cell_text(columns):
    rng = random.Random(9)
    rows = [BatchRow(*_values(rng)) for _ in range(3000)]
    assert lines_of(rows, columns) == _plain_lines(rows, columns)
    assert lines_of([], columns) == ""
