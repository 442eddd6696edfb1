"""A batch leaves the objects its process had before it out of the cyclic
garbage collector's walks while it runs (``gc.freeze``), and gives them back
after it, also when it fails; a process that froze objects of its own keeps
them frozen."""

import gc

import pytest

from batch_support import cohort, write
from nrm.frontends import batch_rows
from nrm.frontends.batch import run_batch


@pytest.fixture
def frozen_while_writing(monkeypatch):
    """The freeze count seen each time the batch appends rows to its file."""
    seen = []
    append = batch_rows.ResultWriter.append

    def spy(self, rows, text=None):
        seen.append(gc.get_freeze_count())
        return append(self, rows, text)

    monkeypatch.setattr(batch_rows.ResultWriter, "append", spy)
    return seen


def test_the_heap_is_frozen_during_the_batch_and_given_back(tmp_path, frozen_while_writing):
    assert gc.get_freeze_count() == 0
    before = len(gc.get_objects())
    path = write(cohort(12, seed=3), tmp_path / "c.csv")
    rows = run_batch(path, reps=(1, 2), method="closed-form", workers=0,
                     output=tmp_path / "r.csv")
    assert len(rows) == 24 and all(r.status == "ok" for r in rows)
    assert frozen_while_writing and min(frozen_while_writing) >= before // 2
    assert gc.get_freeze_count() == 0
    assert len(gc.get_objects()) >= before // 2        # all back in the collector's care


def test_a_failed_batch_gives_the_heap_back(tmp_path):
    path = write(cohort(3, seed=3), tmp_path / "c.csv")
    with pytest.raises(ValueError, match="reps"):
        run_batch(path, reps=0, workers=0)
    assert gc.get_freeze_count() == 0
    (tmp_path / "r.csv").write_text("not a results file\n")
    with pytest.raises(ValueError):
        run_batch(path, reps=1, workers=0, output=tmp_path / "r.csv", resume=True)
    assert gc.get_freeze_count() == 0


def test_objects_the_process_froze_itself_stay_frozen(tmp_path, frozen_while_writing):
    gc.freeze()
    try:
        mine = gc.get_freeze_count()
        path = write(cohort(4, seed=3), tmp_path / "c.csv")
        run_batch(path, reps=1, method="closed-form", workers=0, output=tmp_path / "r.csv")
        # Not given back (objects freed meanwhile leave the frozen ones).
        assert frozen_while_writing and gc.get_freeze_count() > mine // 2
    finally:
        gc.unfreeze()


def test_the_cohorts_items_and_the_rows_that_arrived_are_not_walked_again(tmp_path,
                                                                          monkeypatch):
    """The cohort's items, once read, and each chunk's rows, once kept, are
    frozen too: at each append to the results file the collector tracks no
    Item and no row but those of the chunk being appended."""
    from nrm.frontends.batch_cohort import Item
    from nrm.frontends.batch_rows import BatchRow

    seen = []
    append = batch_rows.ResultWriter.append

    def spy(self, rows, text=None):
        young = [o for o in gc.get_objects() if type(o) in (Item, BatchRow)]
        seen.append((len(rows), sum(type(o) is Item for o in young),
                     sum(type(o) is BatchRow for o in young)))
        return append(self, rows, text)

    monkeypatch.setattr(batch_rows.ResultWriter, "append", spy)
    path = write(cohort(400, seed=8), tmp_path / "c.csv")
    rows = run_batch(path, reps=1, method="simulate", workers=0, output=tmp_path / "r.csv")
    assert len(rows) == 400 and all(r.status == "ok" for r in rows)
    assert len(seen) >= 3, seen                   # several chunks
    for chunk, items, young_rows in seen:
        assert items == 0 and young_rows <= chunk, seen
    assert gc.get_freeze_count() == 0


def test_the_collector_is_paused_while_the_cohort_is_read_and_resumed_after(tmp_path,
                                                                             monkeypatch):
    from nrm.frontends import batch

    seen = []
    load = batch.load_cohort

    def spy(cohort):
        seen.append(gc.isenabled())
        return load(cohort)

    monkeypatch.setattr(batch, "load_cohort", spy)
    path = write(cohort(5, seed=3), tmp_path / "c.csv")
    run_batch(path, reps=1, method="closed-form", workers=0)
    assert seen == [False] and gc.isenabled()
    (tmp_path / "bad.csv").write_text("id;M_max\n")
    with pytest.raises(ValueError, match="separated"):
        run_batch(tmp_path / "bad.csv", reps=1, workers=0)
    assert seen == [False, False] and gc.isenabled()
    gc.disable()                   # a caller that paused it itself keeps it paused
    try:
        run_batch(path, reps=1, method="closed-form", workers=0)
        assert seen == [False] * 3 and not gc.isenabled()
    finally:
        gc.enable()
