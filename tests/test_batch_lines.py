"""Where a batch's rows are checked and written: on the workers.

A cohort row that gives theta is checked on the worker that computes it,
and the worker makes the rows' lines of the results file; the client
writes them as they come and, at the end, puts the chunks' lines in
cohort order without formatting a row again where the chunks allow it.
None of this may change a row, a message or a byte of the results file:
a batch on 2 local workers must give exactly what the in-process batch
(``workers=0``) gives, and the file must be the rows' own lines.
"""

import csv
import io
import random

import pytest

from batch_support import cohort, write
from nrm.frontends.batch import run_batch
from nrm.frontends.batch_rows import lines_of, result_columns

#: Rows whose cells the table refuses, each with what its message must say.
BAD = [({"M_max": "nan"}, "M_max = nan"), ({"fit_min": "1.5"}, "fit_min = 1.5"),
       ({"T_fat": "seven"}, "is not a number"), ({"body_mass": ""}, "body_mass is missing")]


def _cohort_with_errors(tmp_path, duplicate):
    """60 subjects with the BAD rows spread among them (and, with
    ``duplicate``, one id twice: an error the client finds itself)."""
    rows = cohort(60, seed=31)
    for k, (cells, _) in enumerate(BAD):
        rows[7 + 13 * k].update(cells)
    if duplicate:
        rows[41]["id"] = rows[28]["id"]
    return write(rows, tmp_path / "cohort.csv"), rows


@pytest.mark.parametrize("duplicate", [False, True], ids=["row-errors", "and-a-duplicate-id"])
def test_two_workers_give_the_in_process_rows_and_file(tmp_path, duplicate):
    path, rows = _cohort_with_errors(tmp_path, duplicate)
    here = run_batch(path, reps=(1, 3), workers=0, output=tmp_path / "serial.csv")
    there = run_batch(path, reps=(1, 3), workers=2, output=tmp_path / "cluster.csv")
    assert there == here
    serial_bytes = (tmp_path / "serial.csv").read_bytes()
    assert (tmp_path / "cluster.csv").read_bytes() == serial_bytes
    # The file is the returned rows' own lines, in cohort order then N.
    columns = result_columns(False)
    assert serial_bytes.decode() == ",".join(columns) + "\n" + lines_of(here, columns)
    errors = {r.id: r.message for r in here if r.status == "error"}
    for k, (_, said) in enumerate(BAD):
        assert said in errors[rows[7 + 13 * k]["id"]]
    if duplicate:
        assert "is not unique" in errors[rows[28]["id"]]
    assert sum(r.status == "ok" for r in here) == 2 * (60 - len(BAD) - 2 * duplicate)


def test_the_chunks_lines_are_put_in_cohort_order_or_not_used(tmp_path):
    """The end's rewrite takes the lines the chunks were written with, in the
    cohort order of their first rows, only when they hold exactly the rows
    in that order; otherwise it formats the rows again."""
    from nrm.frontends import batch

    path, _ = _cohort_with_errors(tmp_path, duplicate=False)
    rows = run_batch(path, reps=(1, 2), workers=0)
    columns = result_columns(False)
    items = [batch.load_cohort(path)[0][k] for k in range(60)]
    chunks = [rows[i:i + 14] for i in range(0, len(rows), 14)]    # 7 subjects each
    blocks = [(chunk, lines_of(chunk, columns)) for chunk in chunks]
    random.Random(5).shuffle(blocks)                              # as they arrived
    assert batch._sorted_text(blocks, items, rows) == lines_of(rows, columns)
    # A block whose rows are spread over the cohort cannot be placed whole.
    spread = [rows[0], rows[-1]]
    rest = [(chunk, lines_of(chunk, columns)) for chunk in [rows[1:-1]]]
    assert batch._sorted_text(rest + [(spread, lines_of(spread, columns))], items,
                              rows) is None
    # Rows missing from the blocks, or in another order within one, neither.
    assert batch._sorted_text(blocks[1:], items, rows) is None
    swapped = [(rows[1::-1] + rows[2:], lines_of(rows, columns))]
    assert batch._sorted_text(swapped, items, rows) is None
    assert batch._sorted_text([], items, rows) is None
    # The lines parse back to the rows' cells.
    parsed = list(csv.reader(io.StringIO(lines_of(rows, columns))))
    assert [(c[0], int(c[1])) for c in parsed] == [(r.id, r.reps) for r in rows]
