"""The chunks of a batch: their size rule, and how a cohort is cut into them.

About eight chunks per worker, bounded by the rows' cost; each worker's
first chunk small (rows come early), the last ones shrinking (the workers
end together); every subject in exactly one chunk, in cohort order.
"""

import pytest

from nrm.frontends import batch
from nrm.frontends.batch import chunk_rows


def test_chunk_rule():
    # About 8 chunks per worker, 20 to 500 rows each.
    assert chunk_rows(2000, 2) == 125
    assert chunk_rows(100, 2) == 20
    assert chunk_rows(10 ** 6, 4) == 500
    # Rows six times cheaper (the native FMU's): chunks of six times the rows
    # at the bounds, so that scheduling does not outweigh the work.
    assert chunk_rows(100, 2, cost=1 / 6) == 120
    assert chunk_rows(10 ** 6, 4, cost=1 / 6) == 3000
    assert chunk_rows(2000, 2, cost=1 / 6) == 125
    assert batch.CHUNKS_PER_WORKER == 8



@pytest.mark.parametrize("workers", [1, 2, 3, 7])
@pytest.mark.parametrize("subjects, reps", [(1, 1), (7, 1), (101, 1), (997, 1), (61, 3),
                                             (400, 2)])
def test_chunks_cover_every_row_once_small_first_then_shrinking(subjects, reps, workers):
    from nrm.frontends.batch_engine import chunks_of, first_chunk_rows
    todo = [(f"s{i}", tuple(range(1, reps + 1))) for i in range(subjects)]
    total = subjects * reps
    size = chunk_rows(total, workers, cost=1 / 6)
    first = first_chunk_rows(size, cost=1 / 6)
    assert 1 <= first <= size
    chunks = list(chunks_of(todo, size, workers, first))
    # Every subject once, in order, each chunk whole subjects, none empty.
    assert [s for chunk in chunks for s in chunk] == todo and all(chunks)
    rows = [sum(len(r) for _, r in chunk) for chunk in chunks]
    assert sum(rows) == total
    # A chunk is cut as soon as it reaches its target: at most one subject over.
    assert all(n < size + reps for n in rows)
    # The first chunk of each worker is the small one (the last may be short).
    assert all(first <= n < first + reps for n in rows[:workers][:len(rows) - 1])
    # After them, the chunks never grow again once they shrink (guided end).
    later = rows[workers:-1]
    peak = later.index(max(later)) if later else 0
    assert all(a >= b for a, b in zip(later[peak:], later[peak + 1:]))


def test_chunks_of_a_big_cohort_start_small_and_end_small():
    from nrm.frontends.batch_engine import chunks_of, first_chunk_rows
    todo = [(f"s{i}", (10,)) for i in range(100_000)]
    size = chunk_rows(100_000, 2, cost=1 / 6)
    first = first_chunk_rows(size, cost=1 / 6)
    assert (size, first) == (3000, 750)
    rows = [len(chunk) for chunk in chunks_of(todo, size, 2, first)]
    assert sum(rows) == 100_000 and rows[:2] == [750, 750] and max(rows) == 3000
    # The last chunks shrink to the first's size: the workers end together.
    assert rows[-4:-1] == [750, 750, 750] and rows[-1] <= 750
    tail = rows[rows.index(3000):-1]
    assert all(a >= b for a, b in zip(tail, tail[1:])) and tail[-5] < 3000
