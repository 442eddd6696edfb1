"""A failed build leaves the destination folder exactly as it was.

The build writes the FMU to a temporary file beside the destination and
``os.replace``s it into place only when complete. Each test here makes a
build fail (a failure injected by monkeypatching nrm.fmi.build in the build
process: ``python -c DRIVER``) and checks the folder afterwards, once when
it held no FMU and once when it held a good one.
"""

import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
import pytest

from nrm.fmi import build as fmu_build
from nrm.fmi.build import MODEL_IDENTIFIER, build_in_subprocess

# Runs the build's command line with one step made to fail. argv: failure,
# output, the test run's built FMU. "writing" fails after 5 entries have
# gone into the temporary file in the destination folder, "interrupt" does
# the same with a KeyboardInterrupt, "pythonfmu" fails before anything is
# written there. All three take the documentation folder (README, the
# rendered index.html with its figure) from the built FMU instead of
# rendering it again, and the two that fail while writing also the native
# bridge's binary instead of compiling it again: neither is what they
# check (both are made in the build's temporary folder, never in the
# destination); the build's other steps all run.
DRIVER = textwrap.dedent("""
    import os, sys, zipfile
    from pathlib import Path
    import nrm.fmi.build as b

    failure, output, built = sys.argv[1], Path(sys.argv[2]), sys.argv[3]

    def documentation_of_the_built_fmu(folder, spec, readme_filter=None):
        with zipfile.ZipFile(built) as z:
            for name in z.namelist():
                if name.startswith("documentation/") and not name.endswith("/"):
                    (Path(folder) / name.split("/", 1)[1]).write_bytes(z.read(name))

    b.documentation = documentation_of_the_built_fmu
    if failure in ("writing", "interrupt"):
        real, count = b._zip_info, [0]

        def bridge_of_the_built_fmu(out_path):
            with zipfile.ZipFile(built) as z:
                Path(out_path).write_bytes(z.read(b.spec_of(b.MODEL_IDENTIFIER).linux_binary))
            return True

        b._compile_bridge = bridge_of_the_built_fmu

        def failing(name, date_time):
            count[0] += 1
            if count[0] == 6:
                seen = sorted(p.name for p in output.parent.iterdir())
                print("FOLDER AT FAILURE:", seen, file=sys.stderr, flush=True)
                if failure == "interrupt":
                    raise KeyboardInterrupt
                raise RuntimeError("injected failure while writing the FMU")
            return real(name, date_time)

        b._zip_info = failing
    elif failure == "pythonfmu":
        from pythonfmu.builder import FmuBuilder

        def failing(*args, **kwargs):
            raise RuntimeError("injected failure in pythonfmu")

        FmuBuilder.build_FMU = staticmethod(failing)
    else:
        raise SystemExit(f"unknown failure {failure}")
    from nrm.fmi.build_cli import main
    sys.exit(main(["--output", str(output)]))
""")


def _snapshot(folder):
    """Every file below ``folder``: {relative path: (bytes, mtime_ns, mode)}."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns, p.stat().st_mode)
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _failing_build(failure, output, built):
    env = dict(os.environ)
    root = str(fmu_build.SOURCE_DIR.parent)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return subprocess.run([sys.executable, "-c", DRIVER, failure, str(output), str(built)],
                          capture_output=True, text=True, env=env, timeout=300)


@pytest.mark.parametrize("failure", ["writing", "interrupt", "pythonfmu"])
@pytest.mark.parametrize("before", ["no FMU", "good FMU"])
def test_failed_build_leaves_dist_as_it_was(fmu_path, tmp_path, failure, before):
    dist = tmp_path / "dist"
    dist.mkdir()
    output = dist / f"{MODEL_IDENTIFIER}.fmu"
    (dist / "notes.txt").write_text("a partner's file, untouched\n")
    if before == "good FMU":
        shutil.copy2(fmu_path, output)
    expected = _snapshot(dist)

    run = _failing_build(failure, output, fmu_path)

    assert run.returncode != 0, "the injected failure must fail the build"
    marker = {"writing": "injected failure while writing the FMU",
              "interrupt": "KeyboardInterrupt",
              "pythonfmu": "injected failure in pythonfmu"}[failure]
    assert marker in run.stderr, run.stderr[-2000:]
    # dist/ holds exactly what it held before ...
    assert _snapshot(dist) == expected
    if failure != "pythonfmu":
        # ... although the failure struck while a temporary FMU was in it.
        at_failure = [line for line in run.stderr.splitlines()
                      if line.startswith("FOLDER AT FAILURE:")]
        assert at_failure and ".tmp'" in at_failure[0], run.stderr[-2000:]
    if before == "good FMU":
        with zipfile.ZipFile(output) as z:
            assert z.testzip() is None


def test_successful_build_replaces_the_fmu_and_leaves_nothing_else(tmp_path):
    dist = tmp_path / "dist"
    dist.mkdir()
    output = dist / f"{MODEL_IDENTIFIER}.fmu"
    output.write_bytes(b"not an FMU")
    build_in_subprocess(output)
    assert sorted(p.name for p in dist.iterdir()) == [output.name]
    with zipfile.ZipFile(output) as z:
        assert z.testzip() is None and "modelDescription.xml" in z.namelist()
    # Readable like any file the user writes (not the 0600 of a mkstemp file).
    umask = os.umask(0)
    os.umask(umask)
    assert output.stat().st_mode & 0o777 == 0o666 & ~umask


def test_build_into_a_new_folder(python_rebuild):
    """The build made ``new/sub/`` for its FMU (conftest's ``python_rebuild``,
    which tests/test_build_reproducible.py compares with the first build)
    and left nothing else there."""
    output = python_rebuild
    assert output.parent.parent.name == "new" and output.parent.name == "sub"
    assert sorted(p.name for p in output.parent.iterdir()) == [output.name]
