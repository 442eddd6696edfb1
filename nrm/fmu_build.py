"""Build the LumbarExtensor FMU from ``fmu_src/`` with pythonfmu.

The build runs pythonfmu (FMI 2.0 co-simulation, no external tool, state
handling and serialization enabled), replaces pythonfmu's Linux binary by a
small status shim compiled from ``fmu_src/shim`` (so that invalid input
yields fmi2Error instead of fmi2Discard or fmi2Fatal), and adds a
``documentation/`` folder with the equations and the variable table.

Use ``python build_fmu.py`` (or ``python -m nrm.fmu_build``); Python code
should call :func:`build_in_subprocess`, which keeps the FMU's modules out
of the calling process (a process that imported them would run those
instead of the ones inside the FMU).
"""

import argparse
import hashlib
import html
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
import zipfile
from pathlib import Path

import fmu_src

MODEL_IDENTIFIER = "LumbarExtensor"
SCRIPT = "nrm_lumbar_extensor.py"
PROJECT_FILES = ("nrm_lumbar_model.py", "nrm_lumbar_physics.py")
INNER_LINUX_BINARY = f"{MODEL_IDENTIFIER}_pythonfmu.so"
SOURCE_DIR = Path(fmu_src.__file__).resolve().parent


def source_files():
    """Every file the FMU is built from, in a fixed order."""
    files = [SOURCE_DIR / SCRIPT] + [SOURCE_DIR / f for f in PROJECT_FILES]
    files += sorted((SOURCE_DIR / "shim").glob("*.c"))
    files += sorted((SOURCE_DIR / "documentation").glob("*"))
    return [f for f in files if f.is_file()]


def source_hash():
    """Hash of the FMU sources and of the pythonfmu version (hex, 16 chars)."""
    import pythonfmu
    digest = hashlib.sha256(f"pythonfmu {pythonfmu.__version__}\n".encode())
    for f in source_files():
        digest.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def _compiler():
    for candidate in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)
    return None


def _compile_shim(out_path):
    """Compile the status shim; return False (with a warning) if impossible."""
    if not sys.platform.startswith("linux"):
        warnings.warn("the fmi2Error status shim is built on Linux only; "
                      "this FMU reports invalid input as fmi2Discard", stacklevel=2)
        return False
    cc = _compiler()
    if cc is None:
        warnings.warn("no C compiler found (set CC): the FMU is built without "
                      "its status shim and reports invalid input as fmi2Discard", stacklevel=2)
        return False
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", f"-I{headers}",
           f'-DINNER_NAME="{INNER_LINUX_BINARY}"',
           str(SOURCE_DIR / "shim" / "fmi2_status_shim.c"), "-o", str(out_path), "-ldl"]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"compiling the status shim failed:\n{result.stderr}")
    return True


def _documentation(folder):
    """Copy the FMU documentation and generate its variable table."""
    from nrm_lumbar_model import VARIABLES  # imported in the build process only
    for f in (SOURCE_DIR / "documentation").glob("*"):
        if f.is_file():
            shutil.copy2(f, folder / f.name)
    rows = []
    for v in VARIABLES:
        rng = v.allowed() if v.kind != "output" else ""
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in (
            v.name, v.kind, v.type, v.unit, v.default if v.kind != "output" else "",
            rng, v.description)) + "</tr>")
    readme = (SOURCE_DIR / "documentation" / "README.md").read_text(encoding="utf-8")
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{MODEL_IDENTIFIER} FMU</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:auto}}
td,th{{border:1px solid #999;padding:2px 6px;vertical-align:top}}
table{{border-collapse:collapse}}</style></head><body>
<h1>{MODEL_IDENTIFIER}</h1>
<pre style="white-space:pre-wrap">{html.escape(readme)}</pre>
<h2>Variables</h2>
<table><tr><th>name</th><th>causality</th><th>type</th><th>unit</th>
<th>default</th><th>allowed</th><th>description</th></tr>
{chr(10).join(rows)}
</table></body></html>
"""
    (folder / "index.html").write_text(page, encoding="utf-8")


def build(output, shim=True):
    """Build the FMU into the file ``output``; return its path.

    Imports the FMU's modules into this process: call it in a process of
    its own (see :func:`build_in_subprocess`).
    """
    from pythonfmu.builder import FmuBuilder

    output = Path(output).resolve()
    output.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="nrm_fmu_") as tmp:
        tmp = Path(tmp)
        docs = tmp / "documentation"
        docs.mkdir()
        sys.path.insert(0, str(SOURCE_DIR))
        _documentation(docs)
        raw = FmuBuilder.build_FMU(
            SOURCE_DIR / SCRIPT, dest=tmp / f"{MODEL_IDENTIFIER}.fmu",
            project_files=[SOURCE_DIR / f for f in PROJECT_FILES],
            documentation_folder=docs,
            needsExecutionTool=False, canGetAndSetFMUstate=True,
            canSerializeFMUstate=True)
        shim_path = tmp / "shim.so"
        with_shim = shim and _compile_shim(shim_path)
        linux = f"binaries/linux64/{MODEL_IDENTIFIER}.so"
        partial = tmp / "out.fmu"
        with zipfile.ZipFile(raw) as src, zipfile.ZipFile(
                partial, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                data = src.read(item.filename)
                if with_shim and item.filename == linux:
                    dst.writestr(f"binaries/linux64/{INNER_LINUX_BINARY}", data)
                    dst.write(shim_path, linux)
                elif "__pycache__" not in item.filename:
                    dst.writestr(item, data)
        shutil.move(str(partial), str(output))
    return output


def build_in_subprocess(output, shim=True):
    """Build the FMU in a fresh Python process; return its path."""
    cmd = [sys.executable, "-m", "nrm.fmu_build", "--output", str(output)]
    if not shim:
        cmd.append("--no-shim")
    root = str(SOURCE_DIR.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    result = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if result.returncode != 0:
        raise RuntimeError(f"building the FMU failed:\n{result.stderr.strip()}")
    return Path(output)


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="build_fmu.py",
        description="Build the LumbarExtensor FMI 2.0 co-simulation FMU.")
    parser.add_argument("--output", "-o", default=f"dist/{MODEL_IDENTIFIER}.fmu",
                        help="FMU file to write (default: dist/LumbarExtensor.fmu)")
    parser.add_argument("--no-shim", action="store_true",
                        help="keep pythonfmu's own binary (invalid input then "
                             "gives fmi2Discard, not fmi2Error)")
    args = parser.parse_args(argv)
    path = build(args.output, shim=not args.no_shim)
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
