"""Build the native (C) FMUs: ``python build_fmu.py --native``.

For every model with C sources in its ``fmu_src/<model>/`` folder
(:data:`NATIVE_MODELS`), in turn:

1. build its Python twin into a temporary folder (:func:`nrm.fmi.build.build_in_subprocess`)
   and take its ``modelDescription.xml`` and ``documentation/``: the native
   FMU has the same description (names, value references, causality,
   variability, units, ranges, start values, dependencies, GUID); only the
   implementation attribute ``generationTool`` differs. Its README.md and
   index.html are rendered again from the same sources
   (:func:`nrm.fmi.build.documentation`), with the README's Python-only
   blocks replaced by the native text (:data:`NATIVE_DOC_BLOCKS`);
2. generate ``nrm_limits.h`` and the model's ``nrm_vars.h`` / ``nrm_vars.c``
   from the Python tables (:mod:`nrm.fmi.native_gen`), so no bound or
   constant is typed twice;
3. compile the shared layer of ``fmu_src/native/`` (:data:`SHARED_SOURCES`:
   ``nrm_model_base.c``, ``nrm_registry.c``, ``nrm_fmi_base.c``,
   ``fmi2_common.c``, ``fmi2_api.c``) and the model's C files for
   ``binaries/linux64`` (the system C compiler) and ``binaries/win64``
   (``x86_64-w64-mingw32-gcc``, libgcc linked statically; the DLL imports
   KERNEL32 and msvcrt only). Each C file becomes an object once per
   compiler, defines and inputs (:class:`ObjectStore`), linked into every
   binary built from it: ``build_fmu.py --native`` compiles the shared
   layer once for all models and for their FMI 2.0, FMI 3.0 and Model
   Exchange binaries;
4. write ``<dist>/<model>.fmu`` like the Python FMUs (entries sorted, one
   time stamp, atomic), with no Python file inside.

The build is reproducible: the sources are compiled from one flat copy in
a temporary folder by relative names (no build path in the binaries), the
PE time stamp is left out, and the archive is written by
:func:`nrm.fmi.build.write_archive`. Both binaries use strict IEEE
arithmetic (``-ffp-contract=off``: no fused multiply-add), as Python does,
and call libm's ``pow`` where Python's ``**`` does (``-fno-builtin-pow``).
"""

import contextlib
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from nrm.fmi import build as _build

SOURCE_DIR = _build.SOURCE_DIR
NATIVE_DIR = SOURCE_DIR / "native"
#: The shared layer: the C mirror of ModelBase, the bookkeeping every API
#: file shares (the registry of live instances; messages, the error state
#: and FMU states of the native instance), what every FMI 2.0 binary writes
#: alike, and the FMI 2.0 API file.
BASE_SOURCES = ("native/nrm_model_base.c", "native/nrm_registry.c", "native/nrm_fmi_base.c")
SHARED_SOURCES = (*BASE_SOURCES, "native/fmi2_common.c", "native/fmi2_api.c")
SHARED_HEADERS = ("native/nrm_model.h", "native/nrm_glibc_compat.h", "native/nrm_registry.h",
                  "native/nrm_fmi_base.h", "native/fmi2_common.h")
#: Force-included in the linux64 build only: binds libm's renewed symbols
#: to their old versions (the glibc floor is nrm.fmi.build.GLIBC_FLOOR).
GLIBC_COMPAT_HEADER = "nrm_glibc_compat.h"
MINGW = "x86_64-w64-mingw32-gcc"
MINGW_PACKAGE = "gcc-mingw-w64-x86-64"
GENERATION_TOOL = "nrm native C build (fmu_src/native)"
#: -fno-builtin-pow: GCC folds pow(x, 2.0) into x * x, but Python's x ** 2 is
#: libm's pow, which differs from x * x by an ulp for about one x in a thousand.
COMMON_FLAGS = ["-O2", "-std=c99", "-Wall", "-ffp-contract=off", "-fno-fast-math",
                "-fno-builtin-pow"]


@dataclass(frozen=True)
class NativeSpec:
    """A native model: its FMU name, folder, the Python module holding its
    ``VARIABLES`` and the C sources of other folders it needs."""

    name: str
    folder: str
    table_module: str
    extra_sources: tuple = ()

    @property
    def sources(self):
        """The model's own C files (sorted) plus its extra ones."""
        own = sorted(p.relative_to(SOURCE_DIR).as_posix()
                     for p in (SOURCE_DIR / self.folder).glob("*.c"))
        return tuple(own) + tuple(s for s in self.extra_sources if s not in own)

    @property
    def available(self):
        return any((SOURCE_DIR / self.folder).glob("*.c"))


NATIVE_MODELS = {spec.name: spec for spec in (
    NativeSpec("LumbarExtensor", "lumbar_extensor", "nrm_lumbar_model"),
    NativeSpec("TrainerDevice", "trainer_device", "nrm_trainer_model"),
    NativeSpec("ActivationController", "activation_controller", "nrm_controller_model",
               ("lumbar_extensor/nrm_lumbar_physics.c",)),
)}


class BuildError(RuntimeError):
    """A native build cannot go on; the message says what to do."""


def fmi_headers():
    import fmpy
    return Path(fmpy.__file__).parent / "c-code"


def mingw():
    """The path of the mingw-w64 compiler, or BuildError naming the package."""
    path = shutil.which(os.environ.get("NRM_MINGW_CC", MINGW))
    if not path:
        raise BuildError(f"the native FMUs' Windows binaries need {MINGW}: install the "
                         f"Debian package {MINGW_PACKAGE} (apt-get install {MINGW_PACKAGE})")
    return path


def native_description(xml):
    """The Python twin's modelDescription.xml text with the native build's
    implementation attributes."""
    out, n = re.subn(r'generationTool="[^"]*"', f'generationTool="{GENERATION_TOOL}"', xml,
                     count=1)
    if n != 1:
        raise BuildError("the Python FMU's modelDescription.xml has no generationTool")
    return out


def guid_of(xml):
    m = re.search(r'<fmiModelDescription[^>]*\sguid="([^"]+)"', xml)
    if not m:
        raise BuildError("the Python FMU's modelDescription.xml has no guid")
    return m.group(1)


def generate_sources(spec, guid, folder):
    """Write the generated headers and table of ``spec`` into ``folder``."""
    from nrm.fmi import native_gen
    folder = Path(folder)
    (folder / "nrm_limits.h").write_text(native_gen.limits_header(), encoding="utf-8")
    head, body = native_gen.vars_files(spec.name, spec.table_module, guid)
    (folder / "nrm_vars.h").write_text(head, encoding="utf-8")
    (folder / "nrm_vars.c").write_text(body, encoding="utf-8")


def _copy_sources(spec, folder):
    """One flat copy of every C file and header the model is built from;
    returns the C file names in compile order."""
    names = []
    for rel in SHARED_SOURCES + spec.sources:
        shutil.copyfile(SOURCE_DIR / rel, folder / Path(rel).name)
        names.append(Path(rel).name)
    headers = list(SHARED_HEADERS)
    for rel in spec.sources:
        headers += [p.relative_to(SOURCE_DIR).as_posix()
                    for p in (SOURCE_DIR / rel).parent.glob("*.h")]
    for rel in sorted(set(headers)):
        shutil.copyfile(SOURCE_DIR / rel, folder / Path(rel).name)
    return names + ["nrm_vars.c"]


def _run(cmd, cwd, what):
    result = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if result.returncode != 0:
        raise BuildError(f"compiling {what} failed:\n{result.stderr.strip()}")


@dataclass(frozen=True)
class Toolchain:
    """One platform's compiler commands: ``compile`` + defines + ``-c SRC -o
    OBJ`` makes an object of a C file in the build folder, ``link`` +
    objects + ``-o OUT`` + ``libs`` the binary; ``forced``: the headers
    every C file includes (``-include``)."""

    platform: str
    compile: tuple
    link: tuple
    libs: tuple
    forced: tuple = ()


def linux_toolchain():
    cc = _build.c_compiler()
    if cc is None:
        raise BuildError("no C compiler found for the native Linux binaries (set CC)")
    flags = ("-shared", "-fPIC", "-fvisibility=hidden", *COMMON_FLAGS)
    return Toolchain("linux64", (cc, *flags, f"-I{fmi_headers()}", "-I.",
                                 "-include", GLIBC_COMPAT_HEADER),
                     (cc, *flags), ("-lm",), (GLIBC_COMPAT_HEADER,))


def win64_toolchain():
    cc = mingw()
    flags = ("-shared", *COMMON_FLAGS, "-D__USE_MINGW_ANSI_STDIO=1")
    return Toolchain("win64", (cc, *flags, f"-I{fmi_headers()}", "-I."), (cc, *flags),
                     ("-static-libgcc", "-Wl,--no-insert-timestamp", "-lm"))


#: An ``#include`` line: the header's name (either form of quotes).
_INCLUDE = re.compile(rb'^[ \t]*#[ \t]*include[ \t]*[<"]([^>"]+)[>"]', re.M)


def _local_inputs(folder, name, forced=()):
    """``name`` and every header of the build folder it includes, directly or
    through another (all ``#include`` lines, whatever the conditions around
    them), sorted."""
    seen, todo = set(), [name, *forced]
    while todo:
        item = todo.pop()
        if item in seen or not (folder / item).is_file():
            continue                    # a system or FMI header: the same for every build
        seen.add(item)
        todo += [m.decode() for m in _INCLUDE.findall((folder / item).read_bytes())]
    return sorted(seen)


class ObjectStore:
    """Objects compiled once each and linked into every binary built from
    them: one per toolchain, defines, C file name and the bytes of that file
    and of the build folder's headers it includes. A C file compiles from
    its relative name in its build folder, as in a one-command build, so
    the object (and every binary) has the same bytes as one compiled there
    on its own."""

    def __init__(self):
        self._tmp = tempfile.TemporaryDirectory(prefix="nrm_objects_")
        self.folder = Path(self._tmp.name)
        self._lock = threading.Lock()
        self._keys = {}
        self.compiled = 0               # how many objects were compiled

    def close(self):
        self._tmp.cleanup()

    def object(self, tool, folder, source, defines):
        """The object of ``source`` (a C file in ``folder``), compiled if new."""
        digest = hashlib.sha256(repr((tool, tuple(defines), source)).encode())
        for name in _local_inputs(folder, source, tool.forced):
            digest.update(name.encode() + b"\0" + (folder / name).read_bytes() + b"\0")
        path = self.folder / f"{digest.hexdigest()[:24]}.{tool.platform}.o"
        with self._lock:
            lock = self._keys.setdefault(path.name, threading.Lock())
        with lock:
            if not path.is_file():
                _run([*tool.compile, *defines, "-c", source, "-o", str(path)], folder,
                     f"{source} ({tool.platform})")
                with self._lock:
                    self.compiled += 1
        return path

    def binary(self, tool, folder, sources, out_name, defines=()):
        """Link ``out_name`` in ``folder`` from the objects of ``sources``
        (in their order); return its path."""
        objects = [str(self.object(tool, folder, s, defines)) for s in sources]
        _run([*tool.link, *objects, "-o", out_name, *tool.libs], folder,
             f"{out_name} ({tool.platform})")
        return folder / out_name


_STORE = [None]


@contextlib.contextmanager
def shared_objects():
    """Within this block the native builds of this process share one
    :class:`ObjectStore` (the FMI 2.0, FMI 3.0 and Model Exchange binaries
    of the models have most of their objects in common); nested blocks
    use the outer one."""
    if _STORE[0] is not None:
        yield _STORE[0]
        return
    _STORE[0] = store = ObjectStore()
    try:
        yield store
    finally:
        _STORE[0] = None
        store.close()


def compile_linux(folder, sources, out_name, defines=()):
    with shared_objects() as store:
        return store.binary(linux_toolchain(), folder, sources, out_name, defines)


def compile_win64(folder, sources, out_name, defines=()):
    with shared_objects() as store:
        return store.binary(win64_toolchain(), folder, sources, out_name, defines)


def compile_both(folder, sources, name, win64=True, defines=()):
    """``(linux64 .so, win64 .dll or None)`` of ``sources`` in ``folder``
    (compiled with ``defines``): the two compilers run side by side (each
    its own processes, its own output files), so a build takes the longer
    of the two, not their sum. A failure raises the linux64 one's error
    first, as when run in turn."""
    with shared_objects(), ThreadPoolExecutor(max_workers=2) as pool:
        so = pool.submit(compile_linux, folder, sources, f"{name}.so", defines)
        dll = (pool.submit(compile_win64, folder, sources, f"{name}.dll", defines)
               if win64 else None)
        return so.result(), dll.result() if dll is not None else None


#: Which FMU suits whom: one sentence for the native FMU's documentation.
WHICH_FMU = ("Which FMU for whom: this native FMU (C, no Python inside, linux64 and "
             "win64) for Simulink, Dymola, OpenModelica, dSPACE, real-time and "
             "locked-down hosts and for Windows; the Python FMU of the same name "
             "(`python build_fmu.py`, in `dist/`; linux64) for reading and changing "
             "the model, whose Python source it carries.")


def platform_text(name):
    """What a host needs for the native FMU ``name`` (Markdown)."""
    glibc = "%d.%d" % _build.GLIBC_FLOOR
    return (f"{WHICH_FMU}\n\nThis native FMU needs no Python: "
            f"`binaries/linux64/{name}.so` needs only libc and libm (glibc {glibc} or "
            f"newer), `binaries/win64/{name}.dll` only KERNEL32 and msvcrt (the C "
            "runtime of every Windows; libgcc is linked in statically). It has the "
            "Python FMU's modelDescription (same variables, value references, units, "
            "ranges, start values and GUID) and behaviour.\n")


#: The native build's text for each Python-only block of an FMU README
#: (nrm.fmi.build.PYTHON_ONLY_BLOCK), by key; a function of the FMU name.
NATIVE_DOC_BLOCKS = {
    "platforms": platform_text,
    "binaries": lambda name: ("Both binaries (`binaries/linux64`, `binaries/win64`) "
                              "return fmi2Error as described.\n"),
}


def native_readme(name, text):
    """The FMU README ``text`` of ``name`` as the native FMU ships it: every
    Python-only block replaced by the native build's text for its key."""
    def replace(match):
        key = match.group(1)
        if key not in NATIVE_DOC_BLOCKS:
            raise BuildError(f"{name} README: no native text for the block '{key}'")
        return NATIVE_DOC_BLOCKS[key](name)
    out, n = _build.PYTHON_ONLY_BLOCK.subn(replace, text)
    if not n:
        raise BuildError(f"{name} README has no Python-only block to replace")
    return out


NOTE = """Native build of {name} (C99, no Python inside)

This FMU holds the model compiled from fmu_src/{folder}/*.c and the shared
layer fmu_src/native/ (nrm_model_base.c, nrm_fmi_base.c, fmi2_api.c) of the nrm
project.
Its behaviour: rejected values and calls give fmi2Error with a logged
message, the instance is then invalid (Real outputs NaN) until fmi2Reset or
the restore of a state saved while valid; FMU states are checked like input
when deserialized (the native format differs from the Python FMU's, so a
state moves only between FMUs of the same kind).

{platforms}
README.md and index.html beside this file describe the model and its
variables.
"""


def build_native(spec, output, twin=None, win64=True):
    """Build the native FMU of ``spec`` into ``output``; return its path.

    ``twin``: an already built Python FMU of the same sources to take the
    description and documentation from (default: build one). ``win64``:
    False leaves the Windows binary out (nrm's own cache on this machine
    needs no mingw).
    """
    output = Path(output).resolve()
    _build.archive_date_time()
    with tempfile.TemporaryDirectory(prefix="nrm_native_") as tmp:
        tmp = Path(tmp)
        if twin is None:
            twin = _build.build_in_subprocess(tmp / f"{spec.name}.python.fmu", name=spec.name)
        with zipfile.ZipFile(twin) as z:
            xml = z.read("modelDescription.xml").decode("utf-8")
            docs = [(n, z.read(n)) for n in sorted(z.namelist())
                    if n.startswith("documentation/") and not n.endswith("/")]
        src = tmp / "src"
        src.mkdir()
        generate_sources(spec, guid_of(xml), src)
        sources = _copy_sources(spec, src)
        so, dll = compile_both(src, sources, spec.name, win64)
        binaries = [(f"binaries/linux64/{spec.name}.so", so.read_bytes())]
        if win64:
            binaries.append((f"binaries/win64/{spec.name}.dll", dll.read_bytes()))
        docs = _native_docs(spec, tmp / "documentation", docs)
        note = NOTE.format(name=spec.name, folder=spec.folder,
                           platforms=platform_text(spec.name)).encode("utf-8")
        entries = sorted([("modelDescription.xml", native_description(xml).encode("utf-8")),
                          ("documentation/native.txt", note)] + binaries + docs)
        _build.write_archive(entries, output)
    return output


def _native_docs(spec, folder, twin_docs):
    """The twin's documentation entries with README.md and index.html
    rendered for the native FMU (same sources, :func:`native_readme`)."""
    folder.mkdir()
    _build.documentation(folder, _build.spec_of(spec.name),
                          readme_filter=lambda text: native_readme(spec.name, text))
    own = {f"documentation/{f.name}": f.read_bytes() for f in folder.iterdir()}
    names = sorted(set(n for n, _ in twin_docs) | set(own))
    twin = dict(twin_docs)
    return [(n, own.get(n, twin.get(n))) for n in names]


def build_all(dist, names=None, twins=None):
    """Build the native FMUs ``names`` (default: every model with C sources)
    into ``dist``; returns ``(built paths, skipped names)``."""
    dist = Path(dist)
    built, skipped = [], []
    with shared_objects():
        for name, spec in NATIVE_MODELS.items():
            if names and name not in names:
                continue
            if not spec.available:
                skipped.append(name)
                continue
            twin = (twins or {}).get(name)
            built.append(build_native(spec, dist / f"{name}.fmu", twin=twin))
    return built, skipped


def _in_subprocess(code, args, what):
    """Run the build ``code`` with ``args`` in a fresh Python process from
    the sources' folder; its stdout, or RuntimeError with its last line."""
    root = str(SOURCE_DIR.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    result = subprocess.run([sys.executable, "-c", code, *args], capture_output=True,
                            text=True, env=env, cwd=root)
    if result.returncode != 0:
        lines = result.stderr.strip().splitlines() or ["(no message)"]
        raise RuntimeError(f"building {what} failed: {lines[-1]}")
    return result.stdout


def build_native_in_subprocess(output, name="LumbarExtensor", twin=None, win64=True):
    """Build native FMU ``name`` in a fresh Python process (the generator
    imports the FMU's Python modules); return its path. ``win64`` as for
    :func:`build_native`."""
    code = ("import sys; from pathlib import Path; "
            "from nrm.fmi.native_build import NATIVE_MODELS, build_native; "
            "twin = Path(sys.argv[3]) if sys.argv[3] else None; "
            "build_native(NATIVE_MODELS[sys.argv[1]], sys.argv[2], twin=twin, "
            "win64=sys.argv[4] == '1')")
    _in_subprocess(code, [name, str(output), str(twin) if twin else "", "1" if win64 else "0"],
                   "the native FMU")
    return Path(output)
