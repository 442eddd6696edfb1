"""Find the project's FMUs, building them into a cache when missing.

The cache is keyed by the hash of each FMU's sources and the pythonfmu
version, so an edited source tree or a new pythonfmu gives a new FMU and
``pip install`` followed by ``nrm demo`` needs no separate build step.

Environment variables
---------------------
NRM_FMU
    Path of a LumbarExtensor FMU to use instead (e.g. ``dist/LumbarExtensor.fmu``).
NRM_FMU_DIR
    A folder holding ``NAME.fmu`` for any of the FMUs (e.g. ``dist``);
    an FMU missing there is built into the cache as usual.
NRM_CACHE_DIR
    Cache folder (default: ``$XDG_CACHE_HOME/nrm`` or ``~/.cache/nrm``).
"""

import os
import uuid
from pathlib import Path

from nrm.fmi.build import MODEL_IDENTIFIER, build_in_subprocess, source_hash, spec_of


def cache_dir():
    """The folder that holds built FMUs."""
    if os.environ.get("NRM_CACHE_DIR"):
        return Path(os.environ["NRM_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "nrm"


def fmu_path(name=MODEL_IDENTIFIER):
    """Path of FMU ``name`` (default LumbarExtensor) built from the installed sources."""
    spec_of(name)
    override = os.environ.get("NRM_FMU") if name == MODEL_IDENTIFIER else None
    if override:
        path = Path(override)
        if not path.is_file():
            raise FileNotFoundError(f"NRM_FMU = {override} is not a file")
        return path
    if os.environ.get("NRM_FMU_DIR"):
        path = Path(os.environ["NRM_FMU_DIR"]) / f"{name}.fmu"
        if path.is_file():
            return path
    folder = cache_dir()
    path = folder / f"{name}-{source_hash(name)}.fmu"
    if not path.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        # Build under a unique name, then rename: concurrent builders never
        # see a half-written FMU.
        partial = folder / f".{path.name}.{uuid.uuid4().hex}.part"
        build_in_subprocess(partial, name=name)
        os.replace(partial, path)
    return path
