"""The CLI's main called several times in one process (its parser is built
once per thread): each call answers as a fresh ``nrm`` process does, and a
command whose options were being added when it was interrupted still works
on the next call. Closed form only: no FMU is run."""

import contextlib
import io
import subprocess
import sys

import pytest

import nrm.frontends.cli as cli

BODY = ["--shoulder-height", "0.6", "--body-mass", "75"]
THETA = ["--m-max", "250", "--t-fat", "20", "--fit-min", "0.4"]
PRESCRIBE = ["prescribe", *THETA, *BODY, "--reps", "8-12", "--method", "closed-form",
             "--json"]


def _in_process(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(argv))
    return code, out.getvalue(), err.getvalue()


def _fresh(argv):
    p = subprocess.run([sys.executable, "-m", "nrm.frontends.cli", *argv],
                       capture_output=True, text=True, timeout=300)
    return p.returncode, p.stdout, p.stderr


def test_commands_in_one_process_answer_as_fresh_processes():
    commands = [
        ["predict", *THETA, "--t-s", "0.3", *BODY, "--reps", "10", "--method", "closed-form",
         "--fit-tilde", "stationary", "--json"],
        ["predict", *THETA, *BODY, "--reps", "10", "--method", "closed-form", "--json"],
        ["predict", *THETA, *BODY, "--reps", "0"],
        PRESCRIBE,
        ["prescribe", *THETA, *BODY, "--percent-1rm", "70", "--method", "closed-form", "--json"],
        ["curve", *THETA, *BODY, "--closed-form-only", "--json", "--max-reps", "3"],
    ]
    fresh = [_fresh(c) for c in commands]
    assert fresh[2][0] == 2 and fresh[0][1] != fresh[1][1]      # the checks can tell
    for order in (commands, commands[::-1]):
        for c in order:
            assert _in_process(c) == fresh[commands.index(c)], c


def test_an_interrupted_first_build_does_not_break_the_next_call(monkeypatch):
    monkeypatch.setattr(cli, "_PARSERS", type(cli._PARSERS)())
    parser = cli._PARSERS.parser = cli.build_parser()
    prescribe = next(a for a in parser._actions if a.dest == "command").choices["prescribe"]
    def interrupted(p):             # Ctrl-C while the command's modules import
        raise KeyboardInterrupt

    prescribe.builder = interrupted
    code, _, err = _in_process(PRESCRIBE)
    assert code == 2 and "interrupted" in err
    code, out, err = _in_process(PRESCRIBE)
    assert (code, err) == (0, "") and out.lstrip().startswith("{"), err


@pytest.mark.parametrize("argv", [["--version"], ["prescribe", "--help"]])
def test_help_and_version_keep_the_parser(argv):
    _in_process(["predict", "--reps", "0"])
    parser = cli._PARSERS.parser
    with pytest.raises(SystemExit), contextlib.redirect_stdout(io.StringIO()):
        cli.main(argv)
    assert cli._PARSERS.parser is parser


def test_a_formula_after_an_fmu_command_in_one_process_says_it_ran_no_fmu():
    """``fmu_kind`` is the kind of FMU this command ran: null for the closed
    form even when an earlier command in the process left the shared
    session open (it said "native" then)."""
    import json
    simulated = ["predict", *THETA, *BODY, "--reps", "10", "--json"]
    closed = ["predict", *THETA, *BODY, "--reps", "10", "--method", "closed-form", "--json"]
    code, out, _ = _in_process(simulated)
    assert code == 0 and json.loads(out)["fmu_kind"] in ("native", "python")
    code, out, _ = _in_process(closed)
    assert code == 0 and json.loads(out)["fmu_kind"] is None, out
    code, out, _ = _in_process(simulated)
    assert code == 0 and json.loads(out)["fmu_kind"] is not None, out
