"""Find the project's FMUs, building them into a cache when missing.

Two kinds of each FMU exist (see :data:`FMU_KINDS`): the **native** one
(C, needs nothing but the C runtime; built with the system C compiler) and
the **python** one (pythonfmu, the readable reference; needs this Python).
The cache is keyed by the hash of each FMU's sources (and, for the Python
FMU, the pythonfmu version; for the native one, the compiler), so an edited
source tree gives a new FMU and ``pip install`` followed by ``nrm demo``
needs no separate build step. No fall-back between kinds: when the native
FMU cannot be built (no C compiler), the error says so in one line and
names the Python FMU as the alternative.

Environment variables
---------------------
NRM_FMU_KIND
    ``native`` (default where the native sources exist) or ``python``: the
    kind of FMU nrm uses. A command's ``--fmu-kind`` option (or an API
    call's ``fmu_kind``) takes precedence.
NRM_FMU
    Path of a LumbarExtensor FMU of either kind to use instead (e.g.
    ``dist/native/LumbarExtensor.fmu``); its kind is read from the file.
    With ``NRM_FMU_KIND`` naming the other kind it is an error; with an
    explicit ``--fmu-kind`` of the other kind it is not used.
NRM_FMU_DIR
    A folder laid out as ``build_fmu.py`` writes ``dist/``: the Python
    FMUs as ``NAME.fmu``, the native ones as ``native/NAME.fmu``. An FMU
    missing there (or of the other kind) is built into the cache as usual.
NRM_CACHE_DIR
    Cache folder (default: ``$XDG_CACHE_HOME/nrm`` or ``~/.cache/nrm``).
"""

import os
import re
import uuid
import zipfile
from pathlib import Path

from nrm.fmi.build import MODEL_IDENTIFIER, build_in_subprocess, source_hash, spec_of
from nrm.fmi.kinds import FMU_KINDS, check_kind

__all__ = ["FMU_KINDS", "build_fmu", "cache_dir", "fmu_path", "fmu_kind_of", "requested_kind",
           "select_kind", "native_available", "fmu_problem", "c_compiler"]
_selected = [None]          # the kind chosen in this process (select_kind)


def cache_dir():
    """The folder that holds built FMUs."""
    if os.environ.get("NRM_CACHE_DIR"):
        return Path(os.environ["NRM_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "nrm"


def select_kind(kind):
    """Make ``kind`` (or None: back to ``NRM_FMU_KIND``) this process's FMU
    kind, as a command's ``--fmu-kind`` does; it takes precedence over
    ``NRM_FMU_KIND``."""
    _selected[0] = None if kind is None else check_kind(kind)


def _native_module():
    from nrm.fmi import native_build
    return native_build


def native_available(name=MODEL_IDENTIFIER):
    """True if this installation has the C sources of FMU ``name``."""
    spec = _native_module().NATIVE_MODELS.get(name)
    return spec is not None and spec.available


def native_source_hash(name=MODEL_IDENTIFIER):
    """Hash of everything native FMU ``name`` is built from (hex, 16 chars):
    its Python twin's sources (the description and the generated tables
    come from them), the C sources and headers, the build and generator
    modules, and the C compiler's identity."""
    import hashlib
    from nrm.fmi.build import SOURCE_DIR, c_compiler as compiler
    native = _native_module()
    spec = native.NATIVE_MODELS[name]
    digest = hashlib.sha256(f"twin {source_hash(name)}\ncc {compiler()}\n".encode())
    files = [SOURCE_DIR / f for f in native.SHARED_SOURCES + native.SHARED_HEADERS
             + spec.sources]
    files += sorted({h for f in spec.sources for h in (SOURCE_DIR / f).parent.glob("*.h")})
    files += [Path(native.__file__), Path(native.__file__).with_name("native_gen.py")]
    for f in files:
        digest.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def requested_kind(kind=None):
    """``(kind, explicit)``: the FMU kind asked for and whether it was asked
    for explicitly (``kind``, :func:`select_kind` or ``NRM_FMU_KIND``);
    otherwise the default, native where its sources exist."""
    if kind is not None:
        return check_kind(kind), True
    if _selected[0] is not None:
        return _selected[0], True
    env = os.environ.get("NRM_FMU_KIND", "").strip()
    if env:
        return check_kind(env, "NRM_FMU_KIND"), True
    return ("native" if native_available() else "python"), False


def fmu_kind_of(path):
    """``"python"`` or ``"native"``: the kind of the FMU file ``path``.

    A Python FMU (pythonfmu) carries its model as ``resources/*.py``; a
    native one has no Python file at all.
    """
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    return "python" if any(n.endswith(".py") for n in names) else "native"


def fmu_problem(path):
    """Why the file ``path`` is not a usable FMU (one line), or None.

    An FMU is a zip archive with a readable ``modelDescription.xml``; a
    truncated download, a wrong file or a damaged archive is caught here,
    before fmpy tries to extract it.
    """
    try:
        with zipfile.ZipFile(path) as z:
            text = z.read("modelDescription.xml")
            bad = z.testzip()               # every entry's CRC (a few ms)
        if bad is not None:
            return f"its entry {bad} is damaged (CRC mismatch)"
    except KeyError:
        return "it is a zip archive without modelDescription.xml"
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:
        return f"it is not a readable zip archive ({type(e).__name__}: {e})"
    except Exception as e:  # zlib.error and the like: a damaged archive
        return f"its zip archive is damaged ({type(e).__name__}: {e})"
    if b"<fmiModelDescription" not in text:
        return "its modelDescription.xml is not an FMI model description"
    return None


def fmu_model_of(path):
    """The ``modelIdentifier`` of the (checked) FMU file ``path``, or None."""
    with zipfile.ZipFile(path) as z:
        text = z.read("modelDescription.xml").decode("utf-8", "replace")
    m = re.search(r'<CoSimulation[^>]*\smodelIdentifier="([^"]+)"', text)
    return m.group(1) if m else None


def _checked(path, origin):
    problem = fmu_problem(path)
    if problem is not None:
        raise ValueError(f"{origin} {path} is not an FMU: {problem}; give a "
                         "LumbarExtensor.fmu built by build_fmu.py, or unset it")
    return path


def _from_nrm_fmu(override, kind, explicit_arg):
    """The ``NRM_FMU`` file if it is to be used for ``kind``, else None."""
    path = Path(override)
    if not path.is_file():
        raise FileNotFoundError(f"NRM_FMU = {override} is not a file")
    _checked(path, "NRM_FMU =")
    model = fmu_model_of(path)
    if model != MODEL_IDENTIFIER:
        raise ValueError(f"NRM_FMU = {override} is a {model or 'unknown'} FMU, not a "
                         f"{MODEL_IDENTIFIER} FMU; give a {MODEL_IDENTIFIER}.fmu (native "
                         "or Python, built by build_fmu.py), or unset it")
    actual = fmu_kind_of(path)
    if kind is None or actual == kind:
        return path
    if explicit_arg:            # --fmu-kind beats the environment
        return None
    raise ValueError(f"NRM_FMU = {override} is a {actual} FMU but NRM_FMU_KIND = "
                     f"{kind}; unset one of them or make them agree")


def fmu_path(name=MODEL_IDENTIFIER, kind=None):
    """Path of FMU ``name`` (default LumbarExtensor) of ``kind`` (``"native"``
    or ``"python"``; default :func:`requested_kind`), built from the
    installed sources into the cache when missing.

    Raises
    ------
    ValueError
        An unknown name or kind; ``NRM_FMU`` not an FMU, or of another
        kind than ``NRM_FMU_KIND``.
    FileNotFoundError
        ``NRM_FMU`` names no file.
    RuntimeError
        The build failed, e.g. no C compiler for the native FMU (one line
        saying what to install, or to choose the Python FMU).
    """
    spec_of(name)
    explicit_arg = kind is not None or _selected[0] is not None
    wanted, explicit = requested_kind(kind)
    override = os.environ.get("NRM_FMU") if name == MODEL_IDENTIFIER else None
    if override:
        path = _from_nrm_fmu(override, wanted if explicit else None, explicit_arg)
        if path is not None:
            return path
    if wanted == "native" and not native_available(name):
        if name == MODEL_IDENTIFIER:
            raise RuntimeError(f"this nrm has no native {name} FMU; use the Python one "
                               "(NRM_FMU_KIND=python or --fmu-kind python)")
        wanted = "python"       # an FMU without a native twin: its Python FMU
    if os.environ.get("NRM_FMU_DIR"):
        folder = Path(os.environ["NRM_FMU_DIR"])
        path = (folder / "native" if wanted == "native" else folder) / f"{name}.fmu"
        if path.is_file() and fmu_kind_of(_checked(path, "NRM_FMU_DIR holds")) == wanted:
            return path
    return _cached(name, wanted)


def _cached(name, kind):
    folder = cache_dir()
    if kind == "native":
        path = folder / f"{name}-native-{native_source_hash(name)}.fmu"
    else:
        path = folder / f"{name}-{source_hash(name)}.fmu"
    if path.is_file() and fmu_problem(path) is not None:
        path.unlink(missing_ok=True)     # a damaged cache entry: build it again
    if not path.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        # Build under a unique name, then rename: concurrent builders never
        # see a half-written FMU.
        partial = folder / f".{path.name}.{uuid.uuid4().hex}.part"
        try:
            build_fmu(partial, name, kind)
            os.replace(partial, path)
        finally:
            partial.unlink(missing_ok=True)
    return path


def build_fmu(output, name=MODEL_IDENTIFIER, kind="python"):
    """Build FMU ``name`` of ``kind`` into the file ``output`` (in a fresh
    process); return its path. The native FMU built here has the binary of
    this machine only (``binaries/linux64``; ``build_fmu.py --native``
    builds the partners' FMUs with win64 too) and its Python twin's
    description, taken from the cached Python FMU."""
    if check_kind(kind) == "native":
        if c_compiler() is None:
            raise RuntimeError(
                f"the native {name} FMU is built on first use with the system C compiler, "
                "and none was found (cc, gcc or clang; or set CC): install one (Debian: "
                "apt install gcc) or use the Python FMU (NRM_FMU_KIND=python or "
                "--fmu-kind python)")
        twin = _cached(name, "python")
        _native_module().build_native_in_subprocess(output, name, twin=twin, win64=False)
    else:
        build_in_subprocess(output, name=name)
    return Path(output)


def c_compiler():
    """The system C compiler the native build uses (``CC``, cc, gcc or
    clang), or None."""
    from nrm.fmi.build import c_compiler as compiler
    return compiler()


def kind_key():
    """What the default FMU's location depends on in this process (for the
    shared session's cache)."""
    return (_selected[0],) + tuple(os.environ.get(n) for n in (
        "NRM_FMU_KIND", "NRM_FMU", "NRM_FMU_DIR", "NRM_CACHE_DIR"))


