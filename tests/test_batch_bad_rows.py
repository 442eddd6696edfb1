"""Bad numbers in a cohort's cells are row errors, never batch errors.

A cohort cell that is not a number, is not finite, is outside the table of
allowed values, or asks for more simulation work than the table's
``simulation_steps`` gives that subject's rows ``status=error`` and a
one-line message naming the column and the table's allowed values; the
other subjects are computed as usual. An API cohort of dicts takes each
value as :class:`~nrm.subject.Subject` takes it (numpy numbers are
numbers, bool is not). Everything here computes in-process
(``workers=0``): no cluster starts.
"""

import csv
import math
from fractions import Fraction

import numpy as np
import pytest

from nrm.frontends.batch import MAX_LOCAL_WORKERS, MAX_REPS, MAX_ROWS, MAX_SUBJECTS, \
    SCHEDULER_TIMEOUT, run_batch
from nrm.frontends.cli import main
from nrm.limits import limit
from nrm.prediction import predict
from nrm.subject import Subject

GOOD = {"id": "good", "M_max": "120", "T_fat": "7", "fit_min": "0.58",
        "shoulder_height": "0.68", "body_mass": "60"}
COLUMNS = ["id", "M_max", "T_fat", "fit_min", "shoulder_height", "body_mass", "T_s", "T_rec"]
ENTRY = {"M_max": "M_max", "T_fat": "T_fat", "fit_min": "fit_min", "T_s": "T_s",
         "T_rec": "T_rec", "shoulder_height": "h_S", "body_mass": "m_P"}

#: (column, cell text, what the message says besides the column).
BAD_CELLS = [
    ("M_max", "nan", "out of range"),
    ("M_max", "inf", "out of range"),
    ("M_max", "-inf", "out of range"),
    ("M_max", "1e309", "out of range"),            # overflows to inf when read
    ("M_max", "-0", "out of range"),
    ("M_max", "1" + "0" * 400, "out of range"),     # a 401-digit integer
    ("M_max", "1e-300", "out of range"),
    ("M_max", "0x10", "not a number"),
    ("M_max", "12,5", "not a number"),              # a decimal comma (quoted cell)
    ("M_max", "true", "not a number"),
    ("M_max", "\u221e", "not a number"),            # the infinity sign
    ("M_max", "x" * 5000, "not a number"),          # a huge field, cut in the message
    ("T_fat", "1e-300", "out of range"),
    ("T_fat", "NaN", "out of range"),
    ("fit_min", "1", "out of range"),
    ("fit_min", "0", "out of range"),
    ("shoulder_height", "-0.0", "out of range"),
    ("body_mass", "1e309", "out of range"),
    ("body_mass", "-3", "out of range"),            # quoted as typed: -3 kg, not -3.0
    ("T_s", "0", "out of range"),
    ("T_s", "inf", "out of range"),
    ("T_rec", "nan", "out of range"),
    ("T_rec", "-1", "out of range"),
    ("T_rec", "1e309", "out of range"),
    ("body_mass", "   ", "is missing"),
]


def _write(path, rows, columns=COLUMNS):
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([r.get(c, "") for c in columns])
    return path


def _results(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _expected_good(reps=10):
    s = Subject(M_max=120.0, T_fat=7.0, fit_min=0.58, shoulder_height=0.68, body_mass=60.0)
    p = predict(s, reps)
    return p.closed_form_kg, p.simulated_kg


@pytest.mark.parametrize("column, text, what", BAD_CELLS,
                         ids=[f"{c}={t[:12]}" for c, t, _ in BAD_CELLS])
def test_a_bad_cell_is_that_rows_error_in_the_results_file(tmp_path, capsys, column, text,
                                                           what):
    cohort = _write(tmp_path / "cohort.csv", [GOOD, dict(GOOD, id="bad", **{column: text})])
    out = tmp_path / "results.csv"
    code = main(["batch", str(cohort), "-o", str(out), "--workers", "0"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "Traceback" not in captured.err
    rows = {r["id"]: r for r in _results(out)}
    assert set(rows) == {"good", "bad"}
    bad, good = rows["bad"], rows["good"]
    assert bad["status"] == "error" and bad["closed_form_kg"] == bad["simulated_kg"] == ""
    message = bad["message"]
    # The error names the cohort's line (header line 1, the good row line 2).
    assert message.startswith(f"cohort line 3: {column} ") and what in message, message
    if text in ("1e309", "-3"):
        assert f"{column} = {text} " in message, message      # as typed, not "inf" or "-3.0"
    if what != "is missing":
        allowed = limit(ENTRY[column]).allowed()
        if column == "T_rec":
            # The column replaces Table 2's 10 T_fat: the FMU's 0 (derive) is
            # no value there, an empty cell is.
            allowed = allowed.removeprefix("0 or ") + " (an empty cell: Table 2's 10 T_fat)"
        assert f"allowed: {allowed}" in message, message
    assert len(message) <= 400 and "\n" not in message
    assert good["status"] == "ok"
    assert (float(good["closed_form_kg"]), float(good["simulated_kg"])) == _expected_good()


#: Values an API cohort of dicts may hold for M_max.
API_VALUES = [120, 120.0, np.float32(120.5), np.float64(120.5), np.int64(120), np.int32(120),
              Fraction(241, 2), "120.5", True, False, np.True_, None, [120.0], 10 ** 400,
              -(10 ** 400), float("nan"), np.float32("inf"), -0.0, np.float16(0.5), 1e309]


@pytest.mark.parametrize("value", API_VALUES, ids=[repr(v)[:20] for v in API_VALUES])
def test_api_cohort_values_are_taken_as_subject_takes_them(value):
    """Each value is either refused by both Subject and the batch (an error
    row naming M_max), or taken by both with the same closed form."""
    row = {"id": "x", "M_max": value, "T_fat": 7.0, "fit_min": 0.58,
           "shoulder_height": 0.68, "body_mass": 60.0}
    [result] = run_batch([row], reps=10, method="closed-form", workers=0)
    direct = value if not isinstance(value, str) else float(value)
    try:
        subject = Subject(M_max=direct, T_fat=7.0, fit_min=0.58)
    except ValueError:
        assert result.status == "error", result
        assert result.message.startswith("M_max "), result.message
        if value is not None:
            assert f"allowed: {limit('M_max').allowed()}" in result.message, result.message
        return
    assert value is not None
    assert result.status == "ok", result.message
    assert result.closed_form_kg == predict(subject, 10, method="closed-form").closed_form_kg


def test_bool_and_huge_values_are_refused_in_every_column():
    base = {"M_max": 120.0, "T_fat": 7.0, "fit_min": 0.58, "shoulder_height": 0.68,
            "body_mass": 60.0, "T_s": 0.11, "T_rec": 70.0}
    rows = [{"id": "ok", **base}]
    for column in base:
        for k, bad in enumerate((True, np.True_, 10 ** 400, np.float64("nan"))):
            rows.append(dict(base, id=f"{column}-{k}", **{column: bad}))
    results = {r.id: r for r in run_batch(rows, reps=10, method="closed-form", workers=0)}
    assert results.pop("ok").status == "ok"
    assert len(results) == 4 * len(base)
    for ident, r in results.items():
        column = ident.rsplit("-", 1)[0]
        assert r.status == "error", r
        assert r.message.startswith(f"{column} = ") and "allowed:" in r.message, r.message


def test_a_row_beyond_the_simulation_work_limit_is_an_error_not_a_hang():
    """T_fat = 0.01 s (T_rec = 0.1 s) puts 8000 grid steps into each 4 s
    repetition: N = 30 would be 240000 steps per run, past the table's
    simulation_steps. That row is an error naming the limit; the closed
    form alone is cheap and still computed; the other subject is computed."""
    tiny = {"id": "tiny", "M_max": 120.0, "T_fat": 0.01, "fit_min": 0.58,
            "shoulder_height": 0.68, "body_mass": 60.0}
    good = {"id": "good", "M_max": 120.0, "T_fat": 7.0, "fit_min": 0.58,
            "shoulder_height": 0.68, "body_mass": 60.0}
    subject = Subject(M_max=120.0, T_fat=0.01, fit_min=0.58)
    most = limit("simulation_steps").hi
    assert subject.simulation_steps(30) > most      # an independent precondition
    period = 2 * math.pi / (math.pi / 2)
    assert subject.simulation_steps(1) == math.ceil(period * 20 / 0.01)
    rows = {r.id: r for r in run_batch([tiny, good], reps=30, workers=0)}
    bad = rows["tiny"]
    assert bad.status == "error" and bad.simulated_kg is None
    assert "simulation_steps" in bad.message and f"at most {most} steps" in bad.message
    assert rows["good"].status == "ok" and rows["good"].simulated_kg > 0
    [closed] = run_batch([tiny], reps=30, method="closed-form", workers=0)
    assert closed.status == "ok" and closed.closed_form_kg is not None


def test_the_batch_limits_are_the_tables():
    assert MAX_SUBJECTS == limit("batch_subjects").hi == 100_000
    assert MAX_REPS == limit("batch_reps").hi == 200
    assert MAX_ROWS == limit("batch_rows").hi == 1_000_000
    assert MAX_LOCAL_WORKERS == limit("batch_workers").hi == 256
    assert SCHEDULER_TIMEOUT == limit("scheduler_timeout").default == 10.0
    for name in ("batch_subjects", "batch_reps", "batch_rows"):
        assert limit(name).group == "work"


@pytest.mark.parametrize("kwargs, message", [
    (dict(workers=MAX_LOCAL_WORKERS + 1),
     f"workers = {MAX_LOCAL_WORKERS + 1} is out of range; allowed: whole numbers 0..256"),
    (dict(workers=-1), "workers = -1 is out of range"),
    (dict(workers=True), "workers = True is not a whole number"),
    (dict(workers=1.5), "workers = 1.5 is not a whole number"),
    (dict(scheduler_timeout=0), "scheduler_timeout = 0 s is out of range; allowed: (0, 3600] s"),
    (dict(scheduler_timeout=float("nan")), "scheduler_timeout = nan s is out of range"),
    (dict(scheduler_timeout=3601), "scheduler_timeout = 3601 s is out of range"),
])
def test_api_options_are_checked_against_the_table(kwargs, message):
    row = {"id": "x", "M_max": 120.0, "T_fat": 7.0, "fit_min": 0.58,
           "shoulder_height": 0.68, "body_mass": 60.0}
    with pytest.raises(ValueError) as e:
        run_batch([row], **kwargs)
    assert message in str(e.value)


def test_numpy_workers_count_is_taken():
    row = {"id": "x", "M_max": 120.0, "T_fat": 7.0, "fit_min": 0.58,
           "shoulder_height": 0.68, "body_mass": 60.0}
    [r] = run_batch([row], reps=10, method="closed-form", workers=np.int64(0))
    assert r.status == "ok"


def test_an_empty_cohort_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"the cohort has no subjects; allowed: 1 to 100000"):
        run_batch([], workers=0)
    header = _write(tmp_path / "header.csv", [])
    with pytest.raises(ValueError, match=r"header.csv has no subjects"):
        run_batch(header, workers=0, output=tmp_path / "out.csv")
    assert not (tmp_path / "out.csv").exists()


def test_a_subnormal_fit_min_is_computed_like_a_tiny_one():
    """fit_min = 1.1e-308 is allowed (the table's (0, 1)); its N-RM is that
    of fit_min = 1e-300 (10.30 kg for person 2 at N = 10, as the CLI
    prints); eq. (21) once gave nan there and the search handed m = nan
    to the FMU."""
    rows = [{"id": f"f{k}", "M_max": 119.82, "T_fat": 6.99, "fit_min": f,
             "shoulder_height": 0.68, "body_mass": 60.0}
            for k, f in enumerate((1e-300, 1.1125369292536007e-308))]
    tiny, subnormal = run_batch(rows, reps=10, workers=0)
    assert tiny.status == "ok"
    assert subnormal.status == "ok", subnormal.message
    assert subnormal.closed_form_kg == pytest.approx(tiny.closed_form_kg, rel=1e-6)


@pytest.mark.parametrize("end", ["\r\n", "\r"], ids=["crlf", "cr"])
def test_other_line_ends_read_as_newlines(tmp_path, end):
    """A cohort saved with Windows (CR LF) or classic Mac (CR) line ends is
    read as with LF ones; a CR inside a quoted cell stays in the cell."""
    lf = _write(tmp_path / "lf.csv", [GOOD, dict(GOOD, id="second", M_max="150")])
    other = tmp_path / "other.csv"
    other.write_bytes(lf.read_bytes().replace(b"\n", end.encode()))
    assert run_batch(other, method="closed-form", workers=0) == \
        run_batch(lf, method="closed-form", workers=0)
    quoted = tmp_path / "quoted.csv"
    quoted.write_bytes(lf.read_bytes().replace(b"good,", b'"go\rod",'))
    ids = [r.id for r in run_batch(quoted, method="closed-form", workers=0)]
    assert ids == ["go\rod", "second"]


@pytest.mark.parametrize("line, cells", [
    ("b,120,7,0,58,0.68,60", 7), ("b,120,7,0.58,0.68,60,x,y", 8),
    ('"b,c",120,7,0.58,0.68,60', 6)], ids=["decimal-comma", "extra-cells", "quoted-comma"])
def test_a_row_of_too_many_cells_says_so_and_names_the_decimal_comma(tmp_path, line, cells):
    """An unquoted decimal comma splits a number into two cells: the row's
    error says how many cells it has and what a decimal comma does; a
    quoted comma is part of its cell."""
    path = tmp_path / "c.csv"
    path.write_text("id,M_max,T_fat,fit_min,shoulder_height,body_mass\n"
                    "a,120,7,0.58,0.68,60\n" + line + "\n")
    rows = run_batch(path, reps=1, method="closed-form", workers=0)
    assert rows[0].status == "ok"
    if cells == 6:
        assert rows[1].status == "ok" and rows[1].id == "b,c"
        return
    assert rows[1].status == "error"
    assert rows[1].message == (f"cohort line 3: {cells} cells for 6 columns; a decimal comma "
                               "(0,68) splits a number into two cells: write 0.68, and quote a "
                               "cell that holds a comma"), rows[1].message


def test_a_row_of_too_many_cells_is_named_by_its_id_column_not_its_first_cell(tmp_path):
    """The id column need not be first: a row of too many cells (the decimal
    comma after the id) is reported under its own id, so two such rows with
    the same first cell are not taken for a repeated id."""
    path = tmp_path / "c.csv"
    path.write_text("T_fat,id,M_max,fit_min,shoulder_height,body_mass\n"
                    "7,a,120,0.58,0.68,60\n"
                    "7,b,120,0,58,0.68,60\n"
                    "7,c,120,0.58,0,68,60\n")
    rows = run_batch(path, reps=1, method="closed-form", workers=0)
    assert [r.id for r in rows] == ["a", "b", "c"], [(r.id, r.message) for r in rows]
    assert rows[0].status == "ok"
    assert [r.message[:36] for r in rows[1:]] == [
        "cohort line 3: 7 cells for 6 columns", "cohort line 4: 7 cells for 6 columns"]
