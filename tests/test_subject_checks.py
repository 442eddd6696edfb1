"""Subject takes a float inside its field's range as it is, and sends every
other value through the table's full check: the same values, types and
messages as that check gives (the fast path may change nothing but time)."""

import math

import numpy as np
import pytest

from nrm.limits import SUBJECT_FIELDS, limit
from nrm.subject import Subject

BASE = dict(M_max=120.0, T_fat=7.0, fit_min=0.58, T_s=0.11, shoulder_height=0.68,
            body_mass=60.0)


class Real(float):
    pass


@pytest.mark.parametrize("attr", list(SUBJECT_FIELDS))
@pytest.mark.parametrize("value", [math.nan, math.inf, -0.0, 0.0, 1e308, -1.0, 2, np.float64(0.3),
                                   np.float32(0.25), np.int64(1), True, "1", None, 10 ** 400,
                                   Real(0.5)])
def test_every_value_is_what_the_tables_check_makes_of_it(attr, value):
    entry = limit(SUBJECT_FIELDS[attr])
    try:
        expected = entry.check(value, attr)
    except ValueError as e:
        with pytest.raises(ValueError) as caught:
            Subject(**dict(BASE, **{attr: value}))
        assert str(caught.value) == str(e)
        return
    got = getattr(Subject(**dict(BASE, **{attr: value})), attr)
    assert type(got) is type(expected) is float and got == expected


@pytest.mark.parametrize("overrides", [None, [], "", 0, (), np.array([]), np.array([1.0, 2.0])])
def test_overrides_that_are_no_dict_are_refused_by_name(overrides):
    with pytest.raises(ValueError, match="must be a dict of LumbarExtensor parameter values"):
        Subject(**BASE, overrides=overrides)


def test_overrides_are_a_new_checked_dict():
    given = {}
    assert Subject(**BASE, overrides=given).overrides is not given
    given = {"T_rec": 50}
    s = Subject(**BASE, overrides=given)
    assert s.overrides == {"T_rec": 50.0} and s.overrides is not given
    assert type(s.overrides["T_rec"]) is float


# --- a cohort file's row: the batch's fast path and its full check ----------------------

_CELLS = ["", " ", "1", "0.58", " 0.58 ", "120", "7", "0.11", "0.68", "60", "-1", "0", "1e309",
          "nan", "inf", "1_0", "abc", "1,5", "0x10", "1e-3", "300", "2.5", "9999"]


def _row(rng, columns):
    row = {c: str(rng.choice(_CELLS)) for c in columns if rng.random() < 0.97}
    if rng.random() < 0.6:          # mostly valid rows, some cells changed
        base = dict(M_max="120", T_fat="7", fit_min="0.58", shoulder_height="0.68",
                    body_mass="60", T_s="0.11", T_rec="")
        base.update({k: v for k, v in row.items() if rng.random() < 0.2})
        row = {k: v for k, v in base.items() if k in columns}
    return row


@pytest.mark.parametrize("columns", [
    ("M_max", "T_fat", "fit_min", "shoulder_height", "body_mass"),
    ("M_max", "T_fat", "fit_min", "shoulder_height", "body_mass", "T_s"),
    ("M_max", "T_fat", "fit_min", "shoulder_height", "body_mass", "T_s", "T_rec")])
def test_a_cohort_rows_fast_check_gives_the_full_checks_item(columns):
    """``checked`` takes a row of plain allowed numbers by one float() per cell
    and Subject's range checks; every row (valid or not) must give the very
    Item of the full check, messages included."""
    from nrm.frontends.batch_cohort import Item, _item_of, checked

    rng = np.random.default_rng(7)
    fast = 0
    for k in range(3000):
        cells = dict(_row(rng, columns), id=f"s{k}")
        item = Item(k, f"s{k}", line=k + 2, cells=tuple(cells.values()), columns=tuple(cells))
        got, want = checked(item), _item_of(k, dict(cells, _line=k + 2), None)
        assert got == want, cells
        fast += want.error is None
    assert fast > 300           # the fast path was taken often enough to matter


@pytest.mark.parametrize("value, text", [
    (np.float64("nan"), "nan"), (np.float32("inf"), "inf"), (np.float64(-1.5), "-1.5"),
    (np.float32(-0.25), "-0.25"), (np.True_, "True"), (np.int64(-3), "-3")])
def test_a_numpy_value_is_shown_as_its_number_in_the_message(value, text):
    """numpy 2 writes np.float64(nan); a message shows the number, as it
    shows a float (the table's check, a Subject, a batch row, an override)."""
    with pytest.raises(ValueError) as caught:
        Subject(**dict(BASE, fit_min=value))
    assert str(caught.value).startswith(f"fit_min = {text} "), caught.value
    assert "np." not in str(caught.value)
    from nrm.frontends.batch import run_batch
    [row] = run_batch([dict(BASE, id="a", fit_min=value)], reps=1, method="closed-form",
                      workers=0)
    assert row.status == "error" and row.message.startswith(f"fit_min = {text} "), row.message
    with pytest.raises(ValueError) as caught:
        Subject(**BASE, overrides={"T_rec": value})
    assert "np." not in str(caught.value), caught.value


@pytest.mark.parametrize("value, text", [
    (np.str_("0.5"), "'0.5'"), (np.str_("a\nb"), "'a\\nb'"), (np.array("a\nb"), "'a\\nb'")])
def test_a_numpy_text_is_shown_quoted_on_one_line(value, text):
    """Only numpy's numbers are shown bare: a numpy text keeps its quotes
    (fit_min = 0.5 is not a number would contradict itself) and its newline
    escaped (a message is one line)."""
    for make in (lambda: Subject(**dict(BASE, fit_min=value)),
                 lambda: Subject(**BASE, overrides={"T_rec": value})):
        with pytest.raises(ValueError) as caught:
            make()
        message = str(caught.value)
        assert "\n" not in message and f"{text}" in message, message


@pytest.mark.parametrize("column, value, text", [
    ("T_rec", np.float64(-1.0), "T_rec = -1.0 s is out of range; allowed: "),
    ("body_mass", np.complex128(60), "body_mass = (60+0j) is not a number; allowed: ")])
def test_a_cohort_rows_numpy_value_is_shown_as_its_number(column, value, text):
    """The cohort's own checks (T_rec's range, a cell that is no real
    number) show a numpy value as its number too, on one line."""
    from nrm.frontends.batch import run_batch
    [row] = run_batch([dict(BASE, id="a", **{column: value})], reps=1,
                      method="closed-form", workers=0)
    assert row.status == "error" and row.message.startswith(text), row.message
    assert "\n" not in row.message
