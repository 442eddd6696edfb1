"""Helpers of the SSP tests: build packages with ssp/make_ssp.py, edit them."""

import importlib.util
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_make_ssp = None


def make_ssp():
    """ssp/make_ssp.py as a module (ssp/ is not a package)."""
    global _make_ssp
    if _make_ssp is None:
        spec = importlib.util.spec_from_file_location("make_ssp", ROOT / "ssp" / "make_ssp.py")
        _make_ssp = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(_make_ssp)
    return _make_ssp


def fmus(fmu_path, trainer_path, controller_path):
    return {"LumbarExtensor": fmu_path, "TrainerDevice": trainer_path,
            "ActivationController": controller_path}


def build(folder, fmu_map, names=("LumbarTraining", "LumbarInverse")):
    """``{name: path}`` of the project's packages built into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    builder = make_ssp()
    return {name: builder.build_package(builder.LAYOUTS[name], fmu_map, folder / f"{name}.ssp")
            for name in names}


def entries(path):
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in z.namelist()}


def edited(path, output, ssd=None, replace=None, drop=(), add=None):
    """A copy of package ``path`` at ``output`` with SystemStructure.ssd edited by
    ``ssd(text) -> text``, entries replaced (``replace``: {name: fn(text) -> text}),
    dropped or added (``add``: {name: bytes}). Written with plain zipfile: the
    result is deliberately not checked."""
    files = entries(path)
    if ssd is not None:
        files["SystemStructure.ssd"] = ssd(files["SystemStructure.ssd"].decode()).encode()
    for name, fn in (replace or {}).items():
        files[name] = fn(files[name].decode()).encode()
    for name in drop:
        del files[name]
    files.update(add or {})
    with zipfile.ZipFile(output, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            z.writestr(name, data)
    return Path(output)
