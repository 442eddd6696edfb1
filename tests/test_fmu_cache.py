"""nrm finds its FMU by itself: built into a cache keyed by the sources' hash."""

import subprocess
import sys

from nrm.fmi import cache as fmu_cache
from nrm.fmi.build import source_files, source_hash


def _cached_fmu(kind, monkeypatch):
    """``fmu_cache.fmu_path()`` of ``kind`` ("python" or the default,
    native), checked for its name and kind and that a second ask reuses it."""
    if kind == "python":
        monkeypatch.setenv("NRM_FMU_KIND", "python")
    else:
        monkeypatch.delenv("NRM_FMU_KIND", raising=False)
    path = fmu_cache.fmu_path()             # the default kind is native
    digest = source_hash() if kind == "python" else fmu_cache.native_source_hash()
    assert path.is_file() and digest in path.name and fmu_cache.fmu_kind_of(path) == kind
    stamp = path.stat().st_mtime_ns
    assert fmu_cache.fmu_path() == path and path.stat().st_mtime_ns == stamp
    # The cached FMU validates and runs in a fresh process.
    out = subprocess.run([sys.executable, "-m", "fmpy", "validate", str(path)],
                         capture_output=True, text=True)
    assert "No problems found" in out.stdout, (kind, out.stdout + out.stderr)
    return path, stamp


def test_cache_builds_once_and_reuses(tmp_path, monkeypatch):
    """One empty cache, asked for the native FMU (the default kind) and then
    for the Python one: the native FMU is built with its Python twin beside
    it (whose description it takes), and the Python kind is then that very
    twin, not built again."""
    monkeypatch.delenv("NRM_FMU", raising=False)
    monkeypatch.delenv("NRM_FMU_DIR", raising=False)   # set by conftest for the session
    cache = tmp_path / "cache"
    monkeypatch.setenv("NRM_CACHE_DIR", str(cache))
    native, _ = _cached_fmu("native", monkeypatch)
    twin = f"LumbarExtensor-{source_hash()}.fmu"
    assert sorted(p.name for p in cache.iterdir()) == sorted([twin, native.name])
    twin_stamp = (cache / twin).stat().st_mtime_ns
    python, _ = _cached_fmu("python", monkeypatch)
    assert python == cache / twin and python.stat().st_mtime_ns == twin_stamp
    assert sorted(p.name for p in cache.iterdir()) == sorted([twin, native.name])


def test_native_hash_covers_the_c_sources_and_the_twin(monkeypatch):
    before = fmu_cache.native_source_hash()
    import nrm.fmi.cache as cache_module
    monkeypatch.setattr(cache_module, "source_hash", lambda name: "other twin")
    assert fmu_cache.native_source_hash() != before


def test_hash_covers_the_sources():
    names = {f.name for f in source_files()}
    assert {"nrm_lumbar_extensor.py", "nrm_lumbar_model.py", "nrm_lumbar_physics.py",
            "fmi2_python_bridge.c", "README.md"} <= names


def test_nrm_fmu_override_must_exist(tmp_path, monkeypatch):
    monkeypatch.setenv("NRM_FMU", str(tmp_path / "missing.fmu"))
    try:
        fmu_cache.fmu_path()
    except FileNotFoundError as e:
        assert "NRM_FMU" in str(e)
    else:
        raise AssertionError("a missing NRM_FMU must be an error")
