"""Build the LumbarExtensor FMU from ``fmu_src/`` with pythonfmu.

The build runs pythonfmu (FMI 2.0 co-simulation, no external tool, state
handling and serialization enabled), replaces pythonfmu's Linux binary by
our own native bridge compiled from ``fmu_src/native`` (it embeds Python
and drives the slave class directly; see ``fmu_src/native/README.md``),
leaves out pythonfmu's Windows binary (the Python FMUs ship for linux64
only; Windows users take the native FMUs, ``--native``), and adds a
``documentation/`` folder: the model's README and reference result, and
``index.html`` rendered from them with the equations, a figure and the
variable table (:mod:`nrm.fmi.docpage`).

Use ``python build_fmu.py`` (or ``python -m nrm.fmi.build_cli``); Python code
should call :func:`build_in_subprocess`, which keeps the FMU's modules out
of the calling process (a process that imported them would run those
instead of the ones inside the FMU).

The build is reproducible and atomic. The archive's entries are sorted by
name, all carry one time stamp (``SOURCE_DATE_EPOCH`` in UTC if set, else
1980-01-01 00:00:00, the earliest a zip entry can hold), mode 0755 under
``binaries/`` and 0644 elsewhere, and are deflated at level 9; there is no
``__pycache__`` or byte code. Two builds of the same sources with the same
pythonfmu, compiler and zlib (and, for ``documentation/index.html``, the
same Markdown, latex2mathml and matplotlib) give the same bytes. The FMU is written to a
temporary file in the destination folder and moved into place with
:func:`os.replace` only once it is complete and reads back intact: a failed
build leaves the destination as it was (no partial file, an existing FMU
untouched).
"""

from dataclasses import dataclass
import hashlib
import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import time
import uuid
import warnings
import zipfile
from pathlib import Path

import fmu_src

@dataclass(frozen=True)
class FmuSpec:
    """One FMU of the project: its folder under ``fmu_src/``, its slave
    script, the further Python files it ships (relative to ``fmu_src/``)
    and the module holding its ``VARIABLES`` table."""

    name: str                 # modelIdentifier and file name
    folder: str
    script: str
    project_files: tuple
    table_module: str

    @property
    def folder_path(self):
        return SOURCE_DIR / self.folder

    @property
    def linux_binary(self):
        return f"binaries/linux64/{self.name}.so"


COMMON = "common/nrm_fmi_common.py"
#: The pythonfmu slave every FMU wraps its model in.
SLAVE = "common/nrm_fmi_slave.py"
#: The table of allowed values: every FMU takes its variables' ranges from it.
LIMITS = "common/nrm_limits.py"
LUMBAR_PHYSICS = "lumbar_extensor/nrm_lumbar_physics.py"
MODEL_IDENTIFIER = "LumbarExtensor"
FMUS = {spec.name: spec for spec in (
    FmuSpec("LumbarExtensor", "lumbar_extensor", "nrm_lumbar_extensor.py",
            (COMMON, SLAVE, LIMITS, "lumbar_extensor/nrm_lumbar_model.py",
             "lumbar_extensor/nrm_lumbar_states.py", LUMBAR_PHYSICS),
            "nrm_lumbar_model"),
    FmuSpec("TrainerDevice", "trainer_device", "nrm_trainer_device.py",
            (COMMON, SLAVE, LIMITS, "trainer_device/nrm_trainer_model.py",
             "trainer_device/nrm_trainer_physics.py"),
            "nrm_trainer_model"),
    FmuSpec("ActivationController", "activation_controller",
            "nrm_activation_controller.py",
            (COMMON, SLAVE, LIMITS, "activation_controller/nrm_controller_model.py",
             LUMBAR_PHYSICS),
            "nrm_controller_model"),
)}
#: The native bridge's C sources, relative to SOURCE_DIR (the FMI functions:
#: the slave's creation and run, values and FMU states; the Python call layer; finding and starting libpython; what every FMI 2.0
#: binary of the project shares).
BRIDGE_SOURCES = ("native/fmi2_python_bridge.c", "native/fmi2_python_values.c",
                  "native/bridge_slave.c",
                  "native/bridge_libpython.c", "native/fmi2_common.c", "native/nrm_registry.c")
LIBPYTHON_RECORD = "resources/libpython.txt"     # read by the bridge
#: Not shipped: pythonfmu's stock Windows binary imports python3.dll and the
#: MSVC runtime and has never run here; Windows users take the native FMUs
#: (nrm/fmi/native_build.py).
WINDOWS_BINARIES = ("binaries/win64/", "binaries/win32/")
SOURCE_DIR = Path(fmu_src.__file__).resolve().parent
#: The oldest glibc every linux64 binary loads on (the Python FMU's bridge
#: and the native FMUs alike): the documentation and the objdump tests read it
#: from here.
GLIBC_FLOOR = (2, 14)
#: Marks a block of an FMU README that holds for the Python FMU only:
#: ``<!-- python-fmu:KEY -->`` ... ``<!-- /python-fmu -->``. The native build
#: puts its own text for KEY there (nrm.fmi.native_build.NATIVE_DOC_BLOCKS).
PYTHON_ONLY_BLOCK = re.compile(r"<!-- python-fmu:(\w+) -->\n(.*?)<!-- /python-fmu -->\n", re.S)
ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)      # earliest time stamp a zip entry can hold
ZIP_LAST = (2107, 12, 31, 23, 59, 58)  # latest one


def spec_of(name):
    """The :class:`FmuSpec` of FMU ``name``; ValueError naming the choices."""
    try:
        return FMUS[name]
    except KeyError:
        raise ValueError(f"unknown FMU {name!r}; allowed: {', '.join(FMUS)}") from None


def source_files(name=MODEL_IDENTIFIER):
    """Every file FMU ``name`` is built from, in a fixed order."""
    spec = spec_of(name)
    files = [spec.folder_path / spec.script] + [SOURCE_DIR / f for f in spec.project_files]
    files += sorted((SOURCE_DIR / "native").glob("*.[ch]"))
    files += sorted((spec.folder_path / "documentation").glob("*"))
    return [f for f in files if f.is_file()]


def source_hash(name=MODEL_IDENTIFIER):
    """Hash of FMU ``name``'s sources and the pythonfmu version (hex, 16 chars)."""
    import pythonfmu
    digest = hashlib.sha256(f"pythonfmu {pythonfmu.__version__}\n".encode())
    for f in source_files(name):
        digest.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def c_compiler():
    for candidate in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if candidate and shutil.which(candidate):
            return shutil.which(candidate)
    return None


def _compile_bridge(out_path):
    """Compile the native bridge; return False (with a warning) if impossible.

    The flags keep the binary loadable on older glibc (fortify level 2,
    whose checked functions the bridge uses all date from glibc 2.3.4; the
    dl* functions bound to their old symbol versions in the source, libdl
    recorded as needed) and export only the fmi2 functions.
    """
    if not sys.platform.startswith("linux"):
        warnings.warn("the native bridge is built on Linux only; this FMU uses "
                      "pythonfmu's own binary and reports invalid input as "
                      "fmi2Discard", stacklevel=2)
        return False
    cc = c_compiler()
    if cc is None:
        warnings.warn("no C compiler found (set CC): the FMU is built with "
                      "pythonfmu's own Linux binary and reports invalid input as "
                      "fmi2Discard", stacklevel=2)
        return False
    import fmpy
    headers = Path(fmpy.__file__).parent / "c-code"
    multiarch = subprocess.run([cc, "-print-multiarch"], capture_output=True,
                               text=True).stdout.strip()
    cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", "-std=c99", "-fvisibility=hidden",
           "-U_FORTIFY_SOURCE", "-D_FORTIFY_SOURCE=2", f"-I{headers}"]
    if multiarch:
        cmd.append(f'-DBRIDGE_MULTIARCH="{multiarch}"')
    cmd += [str(SOURCE_DIR / f) for f in BRIDGE_SOURCES]
    cmd += ["-o", str(out_path), "-Wl,--no-as-needed"]
    # glibc >= 2.34 ships only an empty libdl.a: name libdl.so.2 itself so
    # that older glibc, where dlopen lives there, finds it.
    result = subprocess.run(cmd + ["-l:libdl.so.2"], capture_output=True, text=True)
    if result.returncode != 0:
        result = subprocess.run(cmd + ["-ldl"], capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"compiling the native bridge failed:\n{result.stderr}")
    return True


#: The native bridge's bytes compiled in this process, by
#: :func:`_bridge_inputs`: one compile for all the FMUs a process builds
#: (the binary does not depend on the model).
_BRIDGES = {}


def _bridge_inputs():
    """A digest of what the bridge's bytes depend on in this process: the
    compiler and every C file and header of ``fmu_src/native`` (fmpy's FMI
    headers stay as imported)."""
    digest = hashlib.sha256(repr((c_compiler(), sys.platform)).encode())
    for f in sorted((SOURCE_DIR / "native").glob("*.[ch]")):
        digest.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return digest.hexdigest()


def _bridge(out_path):
    """:func:`_compile_bridge` into ``out_path``, compiled once per process
    for every FMU it builds (the same bytes as a compile of its own)."""
    key = _bridge_inputs()
    if key in _BRIDGES:
        Path(out_path).write_bytes(_BRIDGES[key])
        return True
    made = _compile_bridge(out_path)
    if made:
        _BRIDGES[key] = Path(out_path).read_bytes()
    return made


def _libpython_record():
    """Absolute path of this interpreter's shared libpython, or None."""
    import sysconfig
    libdir = sysconfig.get_config_var("LIBDIR")
    for name in (sysconfig.get_config_var("INSTSONAME"),
                 sysconfig.get_config_var("LDLIBRARY")):
        if libdir and name and ".so" in name:  # not a static libpython.a
            path = Path(os.path.abspath(os.path.join(libdir, name)))
            if path.is_file():
                return str(path)
    return None


def documentation(folder, spec, readme_filter=None):
    """Copy the FMU documentation and render its self-contained
    ``index.html`` (README with MathML equations, the reference result's
    figure, the variable table; see :mod:`nrm.fmi.docpage`).

    ``readme_filter``: a function of the README text giving the text to
    ship instead (the native build's, :func:`nrm.fmi.native_build.native_readme`)."""
    import importlib
    from nrm.fmi import docpage
    # Imported in the build process only.
    VARIABLES = importlib.import_module(spec.table_module).VARIABLES
    source = spec.folder_path / "documentation"
    for f in source.glob("*"):
        if f.is_file():
            shutil.copy2(f, folder / f.name)
    readme = (source / "README.md").read_text(encoding="utf-8")
    if readme_filter is not None:
        readme = readme_filter(readme)
        (folder / "README.md").write_text(readme, encoding="utf-8")
    reference = source / "reference.csv"
    reference = reference.read_text(encoding="utf-8") if reference.is_file() else None
    (folder / "index.html").write_text(
        docpage.page(spec.name, readme, VARIABLES, reference), encoding="utf-8")


def archive_date_time():
    """Time stamp of every archive entry, as a zip ``date_time`` tuple.

    ``SOURCE_DATE_EPOCH`` (seconds since 1970, UTC; see
    reproducible-builds.org) if set, clamped to what a zip entry can hold;
    otherwise 1980-01-01 00:00:00.
    """
    value = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    if not value:
        return ZIP_EPOCH
    if not value.isdigit():
        raise ValueError(f"SOURCE_DATE_EPOCH = {value!r} must be a non-negative "
                         "integer number of seconds since 1970-01-01 UTC")
    return min(max(tuple(time.gmtime(int(value))[:6]), ZIP_EPOCH), ZIP_LAST)


def _is_bytecode(name):
    return "__pycache__" in name.split("/") or name.endswith((".pyc", ".pyo"))


def _archive_entries(raw):
    """``(name, data)`` of the files of the zip ``raw`` to ship, sorted by name."""
    with zipfile.ZipFile(raw) as z:
        names = [n for n in z.namelist() if not n.endswith("/") and not _is_bytecode(n)]
        if len(set(names)) != len(names):
            raise RuntimeError(f"duplicate entries in the FMU: "
                               f"{sorted({n for n in names if names.count(n) > 1})}")
        return [(n, z.read(n)) for n in sorted(names)]


def _zip_info(name, date_time):
    """The fixed metadata of one archive entry."""
    info = zipfile.ZipInfo(name, date_time)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.create_system = 3  # Unix, on any build machine: external_attr holds the mode
    mode = 0o755 if name.startswith("binaries/") else 0o644
    info.external_attr = (stat.S_IFREG | mode) << 16
    return info


def write_archive(entries, output):
    """Write ``entries`` as the zip ``output``, atomically.

    The archive goes to a temporary file beside ``output`` and replaces it
    only once complete and read back intact; on any error the temporary is
    removed and ``output`` (if it existed) is untouched.
    """
    date_time = archive_date_time()
    output.parent.mkdir(parents=True, exist_ok=True)
    partial = output.parent / f".{output.name}.{uuid.uuid4().hex}.tmp"
    try:
        with open(partial, "xb") as f:
            with zipfile.ZipFile(f, "w") as z:
                for name, data in entries:
                    z.writestr(_zip_info(name, date_time), data, compresslevel=9)
            f.flush()
            os.fsync(f.fileno())
        with zipfile.ZipFile(partial) as z:
            if z.testzip() is not None or z.namelist() != [n for n, _ in entries]:
                raise RuntimeError(f"the FMU written to {partial} does not read back")
        os.replace(partial, output)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise


def build(output, pythonfmu_binary=False, name=MODEL_IDENTIFIER):
    """Build FMU ``name`` into the file ``output``; return its path.

    Imports the FMU's modules into this process: call it in a process of
    its own (see :func:`build_in_subprocess`).
    """
    from pythonfmu.builder import FmuBuilder

    spec = spec_of(name)
    output = Path(output).resolve()
    archive_date_time()  # a malformed SOURCE_DATE_EPOCH fails before any work
    with tempfile.TemporaryDirectory(prefix="nrm_fmu_") as tmp:
        tmp = Path(tmp)
        docs = tmp / "documentation"
        docs.mkdir()
        for f in spec.project_files:
            folder = str((SOURCE_DIR / f).parent)
            if folder not in sys.path:
                sys.path.insert(0, folder)
        sys.path.insert(0, str(spec.folder_path))
        documentation(docs, spec)
        raw = FmuBuilder.build_FMU(
            spec.folder_path / spec.script, dest=tmp / f"{spec.name}.fmu",
            project_files=[SOURCE_DIR / f for f in spec.project_files],
            documentation_folder=docs,
            needsExecutionTool=False, canGetAndSetFMUstate=True,
            canSerializeFMUstate=True)
        bridge_path = tmp / "bridge.so"
        with_bridge = not pythonfmu_binary and _bridge(bridge_path)
        libpython = _libpython_record() if with_bridge else None
        partial = tmp / "out.fmu"
        with zipfile.ZipFile(raw) as src, zipfile.ZipFile(
                partial, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                data = src.read(item.filename)
                if item.filename.startswith(WINDOWS_BINARIES):
                    continue  # pythonfmu's win64 DLL cannot load without python3.dll
                if with_bridge and item.filename == spec.linux_binary:
                    dst.write(bridge_path, spec.linux_binary)
                elif "__pycache__" not in item.filename:
                    dst.writestr(item, data)
            if libpython:
                dst.writestr(LIBPYTHON_RECORD, libpython + "\n")
        write_archive(_archive_entries(partial), output)
    return output


def build_several_in_subprocess(outputs):
    """Build the FMUs ``{name: output file}`` one after the other in one
    fresh Python process, as ``python build_fmu.py`` builds all of them
    (the native bridge compiled once for all); return their paths."""
    for name in outputs:
        spec_of(name)
    code = ("import sys; from nrm.fmi.build import build; "
            "[build(o, name=n) for n, o in zip(sys.argv[1::2], sys.argv[2::2])]")
    args = [str(x) for name, output in outputs.items() for x in (name, output)]
    _run_build([sys.executable, "-c", code, *args], "the FMUs")
    return {name: Path(output) for name, output in outputs.items()}


def _run_build(cmd, what):
    root = str(SOURCE_DIR.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    # Run from the sources' own folder: "python -m" puts the working folder
    # first on sys.path, and another checkout there must not be built instead.
    result = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=root)
    if result.returncode != 0:
        lines = result.stderr.strip().splitlines() or ["(no message)"]
        raise RuntimeError(f"building {what} failed: {lines[-1]}")


def build_in_subprocess(output, pythonfmu_binary=False, name=MODEL_IDENTIFIER):
    """Build FMU ``name`` in a fresh Python process; return its path."""
    spec_of(name)
    cmd = [sys.executable, "-m", "nrm.fmi.build_cli", "--fmu", name, "--output", str(output)]
    if pythonfmu_binary:
        cmd.append("--pythonfmu-binary")
    _run_build(cmd, "the FMU")
    return Path(output)
