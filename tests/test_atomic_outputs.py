"""Every file the CLI writes is checked first and moved into place only when
complete: an error (an exception, Ctrl-C, SIGTERM, a full disk) leaves no
new or truncated file and never replaces a good file with a bad one."""

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from nrm.frontends import output as output_module
from nrm.frontends.cli import main
from nrm.frontends.errors import CliError
from nrm.frontends.output import atomic_folder, atomic_outputs, check_output

THETA = ["--m-max", "119.82", "--t-fat", "6.99", "--fit-min", "0.58"]
BODY = ["--shoulder-height", "0.68", "--body-mass", "60"]
GOOD = b"time_s,moment_Nm\n0.01,1.0\n"


def snapshot(folder):
    """``{relative path: bytes}`` of every file under ``folder``."""
    folder = Path(folder)
    return {str(p.relative_to(folder)): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code, err, text=None):
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err, err
    if text is not None:
        assert text in lines[0], lines[0]


class FullDisk:
    """A file object that takes ``room`` bytes, then fails as a full disk
    does (``OSError(ENOSPC)``), as the real one would on a small volume."""

    def __init__(self, f, room):
        self.f, self.room = f, room

    def write(self, data):
        size = len(data)
        if size > self.room:
            self.f.write(data[:self.room])
            self.room = 0
            self.f.flush()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= size
        return self.f.write(data)

    def __getattr__(self, name):
        return getattr(self.f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()


def full_disk_open(room):
    """An ``open`` whose files for writing hold ``room`` bytes at most."""
    import builtins

    def fake_open(file, mode="r", *args, **kwargs):
        f = builtins.open(file, mode, *args, **kwargs)
        return FullDisk(f, room) if any(c in mode for c in "wxa") else f
    return fake_open


# --- the helper itself -------------------------------------------------------

def test_outputs_appear_only_when_all_are_complete(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.png"
    a.write_bytes(GOOD)
    with pytest.raises(RuntimeError, match="second failed"):
        with atomic_outputs([a, b]) as (ta, tb):
            assert ta.parent == tmp_path and ta.suffix == ".csv" and tb.suffix == ".png"
            ta.write_bytes(b"new and complete")
            tb.write_bytes(b"half")
            raise RuntimeError("second failed")
    assert snapshot(tmp_path) == {"a.csv": GOOD}
    with atomic_outputs([a, None, b]) as (ta, none, tb):
        assert none is None
        ta.write_bytes(b"new a")
        tb.write_bytes(b"new b")
    assert snapshot(tmp_path) == {"a.csv": b"new a", "b.png": b"new b"}


@pytest.mark.parametrize("stop", [KeyboardInterrupt, SystemExit])
def test_an_interrupt_while_writing_leaves_the_old_file(tmp_path, stop):
    a = tmp_path / "a.csv"
    a.write_bytes(GOOD)
    with pytest.raises(stop):
        with atomic_outputs([a]) as (ta,):
            ta.write_bytes(b"partial")
            raise stop()
    assert snapshot(tmp_path) == {"a.csv": GOOD}


def test_a_target_left_unwritten_is_an_error(tmp_path):
    with pytest.raises(RuntimeError, match="was not written"):
        with atomic_outputs([tmp_path / "a.csv", tmp_path / "b.csv"]) as (ta, _):
            ta.write_bytes(b"only one")
    assert snapshot(tmp_path) == {}


def test_a_full_disk_is_one_line_naming_the_file(tmp_path):
    a = tmp_path / "a.csv"
    a.write_bytes(GOOD)
    with pytest.raises(CliError, match=r"cannot write .*a\.csv: No space left on device"):
        with atomic_outputs([a]) as (ta,):
            with open(ta, "wb") as f:
                FullDisk(f, 3).write(b"more than three bytes")
    assert snapshot(tmp_path) == {"a.csv": GOOD}


def test_the_files_are_synced_before_the_rename(tmp_path, monkeypatch):
    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(output_module.os, "fsync",
                        lambda fd: (events.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(output_module.os, "replace",
                        lambda a, b: (events.append("replace"), real_replace(a, b))[1])
    with atomic_outputs([tmp_path / "a.csv", tmp_path / "b.csv"]) as temporaries:
        for t in temporaries:
            t.write_bytes(b"x")
    # both files synced, then both renamed, then the folder synced
    assert events == ["fsync", "fsync", "replace", "replace", "fsync"]


@pytest.mark.parametrize("stop", [RuntimeError, KeyboardInterrupt])
def test_a_new_folder_appears_complete_or_not_at_all(tmp_path, stop):
    target = tmp_path / "demo"
    with pytest.raises(stop):
        with atomic_folder(target) as stage:
            assert stage.parent == tmp_path and stage.name.startswith(".demo.")
            (stage / "one.txt").write_text("1")
            raise stop("late failure")
    assert list(tmp_path.iterdir()) == []
    with atomic_folder(target) as stage:
        (stage / "one.txt").write_text("1")
    assert snapshot(tmp_path) == {"demo/one.txt": b"1"}


def test_checks_name_the_option_and_the_problem(tmp_path):
    (tmp_path / "dir.csv").mkdir()
    src = tmp_path / "in.csv"
    src.write_bytes(GOOD)
    cases = [
        (dict(path=tmp_path / "none" / "x.csv"), "the folder"),
        (dict(path=tmp_path / "dir.csv"), "it is a folder"),
        (dict(path=""), "the file name is empty"),
        (dict(path=src, inputs=[("the input recording", src)]), "is the input recording"),
        (dict(path=tmp_path / "sub" / ".." / "in.csv", inputs=[("the input", src)]),
         "is the input"),
        (dict(path=tmp_path / "f.txt", suffixes=(".png", ".pdf", ".svg")),
         "must be a .png, .pdf or .svg file"),
        (dict(path=tmp_path / "x.csv", others=[("-o", tmp_path / "x.csv")]),
         "is also given to -o"),
    ]
    (tmp_path / "sub").mkdir()
    for kwargs, text in cases:
        with pytest.raises(CliError, match=".*") as e:
            check_output(option="-o", **kwargs)
        assert text in str(e.value) and "\n" not in str(e.value), (kwargs, e.value)
    assert snapshot(tmp_path) == {"in.csv": GOOD}
    assert check_output(tmp_path / "new.csv", "-o") == tmp_path / "new.csv"
    assert check_output(None, "-o") is None


# --- the commands --------------------------------------------------------------

def test_mvc_emulate_on_a_full_disk_keeps_the_previous_recording(tmp_path, capsys,
                                                                  monkeypatch):
    """The issue's case: a full disk during ``mvc emulate`` left a truncated
    CSV over the previous one, and ``mvc fit`` accepted it."""
    import nrm.experiments.mvc as mvc
    csv = tmp_path / "mvc.csv"
    code, _, err = run(capsys, "mvc", "emulate", *THETA, "--noise", "1", "--seed", "1",
                       "-o", csv)
    assert code == 0, err
    good = csv.read_bytes()
    monkeypatch.setattr(mvc, "open", full_disk_open(len(good) // 3), raising=False)
    code, _, err = run(capsys, "mvc", "emulate", *THETA, "--m-max", "90", "-o", csv)
    one_line_error(code, err, "No space left on device")
    assert snapshot(tmp_path) == {"mvc.csv": good}
    monkeypatch.undo()
    code, out, err = run(capsys, "mvc", "fit", csv, "--json")
    assert code == 0, err
    fit = json.loads(out)           # the complete first recording: 20 s at 100 Hz
    assert fit["n_samples"] == 2000 and abs(fit["M_max"] - 119.82) < 2


@pytest.fixture
def tiny_volume(tmp_path):
    """A 64 KiB tmpfs (needs root and mount); skipped where it cannot mount."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    try:
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                              capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError) as e:
        pytest.skip(f"cannot mount a tmpfs: {e}")
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {proc.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True, timeout=20)


def test_a_really_full_disk(tiny_volume, capsys):
    """On a real 64 KiB volume: 20 s at 1000 Hz (about 800 kB) do not fit."""
    csv = tiny_volume / "mvc.csv"
    csv.write_bytes(GOOD)
    code, _, err = run(capsys, "mvc", "emulate", *THETA, "--rate", "1000", "-o", csv)
    one_line_error(code, err, "No space left on device")
    assert snapshot(tiny_volume) == {"mvc.csv": GOOD}
    code, _, err = run(capsys, "mvc", "emulate", *THETA, "--duration", "1", "-o", csv)
    assert code == 0, err
    assert csv.read_bytes().startswith(b"time_s,moment_Nm") and len(csv.read_bytes()) > 1000


def test_invert_writes_neither_file_when_the_figure_fails(tmp_path, capsys, monkeypatch):
    import nrm.frontends.plots as plots
    csv, png = tmp_path / "a.csv", tmp_path / "a.png"
    csv.write_bytes(GOOD)

    def failing_plot(inv, path, **kwargs):
        Path(path).write_bytes(b"\x89PNG half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(plots, "plot_inversion", failing_plot)
    code, _, err = run(capsys, "invert", *THETA, *BODY, "--load", "30", "--reps", "2",
                       "-o", csv, "--plot", png)
    one_line_error(code, err, "No space left on device")
    assert snapshot(tmp_path) == {"a.csv": GOOD}


def test_invert_checks_both_paths_before_computing(tmp_path, capsys, monkeypatch):
    import nrm.experiments.inversion as inversion

    def no_work(*a, **k):
        raise AssertionError("computed before checking the outputs")
    monkeypatch.setattr(inversion, "invert", no_work)
    for extra, text in (([ "-o", tmp_path / "x.csv", "--plot", tmp_path / "no" / "a.png"],
                         "--plot"),
                        (["-o", tmp_path / "x.png", "--plot", tmp_path / "x.png"],
                         "is also given to -o"),
                        (["-o", tmp_path, "--plot", tmp_path / "a.png"], "it is a folder"),
                        (["-o", tmp_path / "x.csv", "--plot", tmp_path / "a.jpg"],
                         "must be a .png")):
        code, _, err = run(capsys, "invert", *THETA, *BODY, "--load", "30", *extra)
        one_line_error(code, err, text)
    assert snapshot(tmp_path) == {}


@pytest.mark.parametrize("stop, code_expected, text", [
    (KeyboardInterrupt, 2, "nrm: interrupted"), ("sigterm", 143, "nrm: terminated")])
def test_an_interrupt_while_writing_leaves_nothing(tmp_path, capsys, monkeypatch,
                                                   stop, code_expected, text):
    import nrm.experiments.mvc as mvc
    from nrm.frontends import termination
    csv = tmp_path / "mvc.csv"
    csv.write_bytes(GOOD)

    def interrupted(self, path):
        Path(path).write_text("time_s,moment_Nm\n0.01,")
        if stop == "sigterm":
            termination.on_sigterm(15, None)
        raise stop()
    monkeypatch.setattr(mvc.MvcRecording, "to_csv", interrupted)
    code, _, err = run(capsys, "mvc", "emulate", *THETA, "-o", csv)
    assert code == code_expected and err.strip() == text, err
    assert snapshot(tmp_path) == {"mvc.csv": GOOD}


def test_a_real_sigterm_while_writing(tmp_path):
    """A separate process gets SIGTERM while it writes the CSV: exit 143,
    the previous file intact, no temporary left."""
    csv = tmp_path / "mvc.csv"
    csv.write_bytes(GOOD)
    script = (
        "import os, signal, sys\n"
        "import nrm.experiments.mvc as mvc\n"
        "from nrm.frontends.cli import main\n"
        "real = mvc.MvcRecording.to_csv\n"
        "def to_csv(self, path):\n"
        "    open(path, 'w').write('time_s,moment_Nm\\n0.0')\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    real(self, path)\n"
        "mvc.MvcRecording.to_csv = to_csv\n"
        "sys.exit(main(sys.argv[1:]))\n")
    proc = subprocess.run([sys.executable, "-c", script, "mvc", "emulate", *THETA,
                           "-o", str(csv)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 143 and proc.stderr.strip() == "nrm: terminated", proc.stderr
    assert snapshot(tmp_path) == {"mvc.csv": GOOD}


def test_mvc_fit_and_curve_figures_are_atomic(tmp_path, capsys, monkeypatch):
    import nrm.frontends.plots as plots
    csv = tmp_path / "mvc.csv"
    assert run(capsys, "mvc", "emulate", *THETA, "-o", csv)[0] == 0
    png = tmp_path / "fig.png"
    png.write_bytes(b"old figure")
    before = snapshot(tmp_path)

    def half(*args, **kwargs):
        Path(args[-1] if isinstance(args[-1], (str, Path)) else args[2]).write_bytes(b"half")
        raise RuntimeError("matplotlib failed")
    monkeypatch.setattr(plots, "plot_mvc", lambda rec, fit, path, **k: half(rec, fit, path))
    monkeypatch.setattr(plots, "plot_relation", lambda curve, path, **k: half(curve, path))
    code, _, err = run(capsys, "mvc", "fit", csv, "--plot", png)
    one_line_error(code, err, "matplotlib failed")
    code, _, err = run(capsys, "curve", *THETA, *BODY, "--closed-form-only", "--plot", png)
    one_line_error(code, err, "matplotlib failed")
    assert snapshot(tmp_path) == before
    code, _, err = run(capsys, "mvc", "fit", csv, "--plot", csv.with_suffix(".csv"))
    one_line_error(code, err, "must be a .png")


def test_demo_leaves_no_half_folder(tmp_path, capsys, monkeypatch):
    import nrm.frontends.demo as demo
    out = tmp_path / "d"

    def fails(*a, **k):
        raise RuntimeError("figure 6 failed")
    monkeypatch.setattr(demo, "plot_relation", fails)
    code, _, err = run(capsys, "demo", "--out", out)
    one_line_error(code, err, "figure 6 failed")
    assert list(tmp_path.iterdir()) == []
    # an existing folder: the old demo files stay as they were, others too
    out.mkdir()
    (out / "summary.txt").write_text("old summary\n")
    (out / "notes.txt").write_text("the user's\n")
    before = snapshot(tmp_path)
    code, _, err = run(capsys, "demo", "--out", out)
    one_line_error(code, err, "figure 6 failed")
    assert snapshot(tmp_path) == before
    monkeypatch.undo()
    code, out_text, err = run(capsys, "demo", "--out", out)
    assert code == 0, err
    after = snapshot(tmp_path)
    assert sorted(after) == sorted(f"d/{n}" for n in demo.FILES + ("notes.txt",))
    assert after["d/notes.txt"] == b"the user's\n"
    assert after["d/summary.txt"].decode() == out_text


def test_demo_out_is_checked_first(tmp_path, capsys, monkeypatch):
    import nrm.frontends.demo as demo
    monkeypatch.setattr(demo, "emulate_mvc", lambda *a, **k: pytest.fail("computed"))
    (tmp_path / "file").write_text("x")
    for out, text in ((tmp_path / "file", "is a file, not a folder"),
                      (tmp_path / "no" / "d", "does not exist")):
        code, _, err = run(capsys, "demo", "--out", out)
        one_line_error(code, err, text)
    assert snapshot(tmp_path) == {"file": b"x"}


def test_device_study_writes_both_or_neither(tmp_path, capsys, monkeypatch):
    import nrm.frontends.virtual_plots as virtual_plots
    table, fig = tmp_path / "t.csv", tmp_path / "f.png"
    table.write_bytes(b"old table\n")

    def fails(study, path, title=None):
        Path(path).write_bytes(b"half")
        raise RuntimeError("figure failed")
    monkeypatch.setattr(virtual_plots, "plot_device_study", fails)
    code, _, err = run(capsys, "device-study", *THETA, *BODY, "--load", "20", "--max-reps", "1",
                       "--vary", "F_coulomb=0:10:1", "--step", "0.05", "-o", table,
                       "--plot", fig)
    one_line_error(code, err, "figure failed")
    assert snapshot(tmp_path) == {"t.csv": b"old table\n"}


def test_ssp_outputs_are_checked_against_the_inputs(tmp_path, capsys):
    csv = tmp_path / "mvc.csv"
    assert run(capsys, "mvc", "emulate", *THETA, "-o", csv)[0] == 0
    before = snapshot(tmp_path)
    code, _, err = run(capsys, "ssp", "export", "--mvc", csv, *BODY, "-o", tmp_path / "x.ssp")
    one_line_error(code, err, "must end in .ssv")
    code, _, err = run(capsys, "ssp", "run", csv, "-o", csv)
    one_line_error(code, err, "is the input package")
    assert snapshot(tmp_path) == before


def test_no_signal_lands_between_the_renames(tmp_path, monkeypatch):
    """A SIGTERM sent while the first of two files is renamed is delivered
    only after the second: the files appear together or not at all."""
    import signal
    caught = []
    previous = signal.signal(signal.SIGTERM, lambda s, f: caught.append(
        sorted(p.name for p in tmp_path.iterdir())))
    real_replace = os.replace
    sent = []

    def replace_and_signal(a, b):
        real_replace(a, b)
        if not sent:
            sent.append(True)
            os.kill(os.getpid(), signal.SIGTERM)
    monkeypatch.setattr(output_module.os, "replace", replace_and_signal)
    try:
        with atomic_outputs([tmp_path / "a.csv", tmp_path / "b.png"]) as temporaries:
            for t in temporaries:
                t.write_bytes(b"x")
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert caught == [["a.csv", "b.png"]]


def test_a_device_is_no_output_and_a_link_stays_a_link(tmp_path, capsys):
    """``-o`` naming a device or a pipe (``/dev/null`` say, which root
    could replace) is refused, tried safely on a pipe; ``-o link.csv``
    writes the file the link points to."""
    pipe = tmp_path / "pipe.csv"
    os.mkfifo(pipe)
    code, _, err = run(capsys, "mvc", "emulate", *THETA, "-o", pipe)
    one_line_error(code, err, "is not a regular file")
    assert pipe.is_fifo()
    pipe.unlink()
    real = tmp_path / "real.csv"
    real.write_bytes(GOOD)
    (tmp_path / "link.csv").symlink_to(real)
    code, _, err = run(capsys, "mvc", "emulate", *THETA, "-o", tmp_path / "link.csv")
    assert code == 0, err
    assert (tmp_path / "link.csv").is_symlink()
    assert real.read_bytes().startswith(b"time_s,moment_Nm") and real.read_bytes() != GOOD
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.csv", "real.csv"]


def test_a_failing_second_rename_says_which_file_is_already_in_place(tmp_path,
                                                                       monkeypatch):
    """Two outputs: when the second rename fails (a disk error), the first
    target is already replaced; the message must say so, not 'nothing was
    written'."""
    a, b = tmp_path / "a.csv", tmp_path / "b.png"
    real_replace = os.replace
    calls = []

    def replace(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(errno.EIO, "Input/output error")
        return real_replace(src, dst)

    monkeypatch.setattr(output_module.os, "replace", replace)
    with pytest.raises(CliError) as info:
        with atomic_outputs([a, b]) as (ta, tb):
            Path(ta).write_text("x")
            Path(tb).write_text("y")
    text = str(info.value)
    assert "nothing was written" not in text
    assert f"already in place: {a}" in text
    assert a.read_text() == "x" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]
