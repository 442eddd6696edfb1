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
