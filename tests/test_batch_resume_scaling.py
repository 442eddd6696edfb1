"""Checking a results file before resuming must not cost cohort x rows.

``check_resume`` compares the rows of an interrupted results file with the
cohort. A batch may hold 100,000 subjects and 1,000,000 rows
(``MAX_SUBJECTS``, ``MAX_ROWS``); a check that walks the whole cohort once
per earlier row is 10^11 steps there, hours before the first subject is
computed. Seen on a 20,000-subject cohort with 9,984 earlier rows: the
refusal of a resume with another ``--method`` took 22 s in one process,
almost all of it in that check. The test counts how often the cohort is
walked (no clock): a fixed number of times, whatever the number of rows.
"""

from nrm.frontends.batch_cohort import Item
from nrm.frontends.batch_rows import BatchRow, check_resume


class CountingCohort(list):
    """A cohort (list of items) that counts the walks over it."""

    walks = 0

    def __iter__(self):
        type(self).walks += 1
        return super().__iter__()


def walks_for(n_rows):
    items = CountingCohort(Item(order=i, id=f"S{i}") for i in range(50))
    existing = [BatchRow(f"S{i % 50}", 1 + i // 50, 10.0, 10.5, "ok", "")
                for i in range(n_rows)]
    CountingCohort.walks = 0
    check_resume("results.csv", existing, items, range(1, 201), "both")
    return CountingCohort.walks


def test_check_resume_walks_the_cohort_a_fixed_number_of_times():
    few, many = walks_for(10), walks_for(1000)
    assert many == few, (f"the cohort is walked {few} times for 10 earlier rows, {many} "
                         "times for 1000: once per earlier row")
    assert many <= 3
