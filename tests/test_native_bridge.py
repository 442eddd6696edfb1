"""The FMU's Linux binary, our native bridge (``fmu_src/native``), as a host sees it.

Clean process exit, repeated instantiation and loading without growth,
unloading that really unmaps, the symbol versions it needs, the pythonfmu
inside the FMU and the FMU's private modules. The slave protocol (statuses,
messages, log categories, states, with a probe slave) is in
tests/test_bridge_slave_protocol.py.
"""

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import threading
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from nrm.fmi.session import FmuSession

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="the native bridge is the Linux binary")

BINARY = "binaries/linux64/LumbarExtensor.so"


def _subprocess_env():
    root = str(Path(__file__).resolve().parent.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


# --- process exit ------------------------------------------------------------------

EXIT_SCRIPT = """
    import shutil, sys
    from fmpy import extract, read_model_description, simulate_fmu
    from fmpy.fmi2 import FMU2Slave
    from nrm.fmi.session import FmuSession

    path, wanted = sys.argv[1], int(sys.argv[2])
    md = read_model_description(path)
    for i in range(40):                             # load, use, free, unload
        folder = extract(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1.0)
        fmu.freeInstance()
        shutil.rmtree(folder)
    result = simulate_fmu(path, stop_time=2.0, output_interval=0.5)
    assert len(result) == 5
    session = FmuSession(path)                      # left open at exit
    assert session.final({"mode": 3, "m": 39.0}, 48.0, ["reps"])["reps"] == 10
    folder = extract(path)
    held = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                     modelIdentifier=md.coSimulation.modelIdentifier, instanceName="held")
    held.instantiate()                              # never freed, library never unloaded
    held.setupExperiment(startTime=0.0)
    held.enterInitializationMode()
    held.exitInitializationMode()
    held.doStep(0.0, 1.0)
    print(session.unzip_dir)
    print(folder)
    sys.exit(wanted)
"""


def test_exit_code_is_the_one_asked_for(fmu_path, tmp_path):
    """9 processes that loaded and unloaded the FMU 40 times, ran it through
    simulate_fmu, left an FmuSession open and an instance never freed: each
    exits with the code it asked for (0, 3 and 7, three times each) and its
    session's folder is gone. (pythonfmu's wrapper aborted at exit with heap
    corruption, the more often the more loads: 8 runs in 10 after 100 loads;
    its finalizer decrements a count in memory already freed.) Every process
    checks the whole exit path; a bridge that failed one run in five would
    still pass 9 in 9 only 13 % of the time. The count was 30: pythonfmu's
    own binary of today exits cleanly here at 40 and at 100 loads alike, so
    the extra processes only repeated what one checks."""
    script = tmp_path / "use_fmu.py"
    script.write_text(textwrap.dedent(EXIT_SCRIPT))
    env = _subprocess_env()

    def run(i):
        wanted = (0, 3, 7)[i % 3]
        done = subprocess.run([sys.executable, str(script), str(fmu_path), str(wanted)],
                              capture_output=True, text=True, timeout=300, env=env)
        return wanted, done

    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        runs = list(pool.map(run, range(9)))
    bad = [(wanted, done.returncode, done.stderr[-500:]) for wanted, done in runs
           if done.returncode != wanted]
    assert not bad, bad
    for _, done in runs:
        session_dir, held_dir = done.stdout.split()[-2:]
        assert not Path(session_dir).exists()       # the open session was closed at exit
        shutil.rmtree(held_dir, ignore_errors=True)  # the script's own extraction


# --- many instances, many loads -------------------------------------------------------

CYCLES_SCRIPT = """
    import json, shutil, sys
    from pathlib import Path
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from nrm.fmi.session import FmuSession

    path = sys.argv[1]
    md = read_model_description(path)
    mi = md.coSimulation.modelIdentifier

    def rss_mb():
        with open("/proc/self/status") as f:
            return next(int(l.split()[1]) for l in f if l.startswith("VmRSS:")) / 1024

    def mappings():                         # of any library of an extracted FMU
        with open("/proc/self/maps") as f:
            return sum(1 for l in f if "/binaries/linux64/" in l)

    def use(fmu):
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.doStep(0.0, 1.0)

    def load_cycle():
        folder = extract(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=mi,
                        instanceName="cycle")
        fmu.instantiate()
        use(fmu)
        fmu.terminate()
        fmu.freeInstance()                  # fmi2FreeInstance and freeLibrary
        shutil.rmtree(folder)

    out = {}
    folder = extract(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=mi,
                    instanceName="instances")
    for i in range(20):                     # warm up: imports, caches
        fmu.instantiate(); use(fmu); fmu.fmi2FreeInstance(fmu.component)
    before = rss_mb()
    for i in range(500):
        fmu.instantiate()
        if i % 10 == 0:
            use(fmu)
        fmu.fmi2FreeInstance(fmu.component)
    out["instances_rss_growth_mb"] = rss_mb() - before
    out["mappings_while_loaded"] = mappings()
    fmu.freeLibrary()
    shutil.rmtree(folder)

    for i in range(5):
        load_cycle()
    before = rss_mb()
    for i in range(100):
        load_cycle()
    out["loads_rss_growth_mb"] = rss_mb() - before
    out["mappings_after_unloading"] = mappings()

    leftovers = []
    for i in range(20):
        s = FmuSession(path, instance_name=f"s{i}")
        s.final({"mode": 2}, 1.0, ["M_meas"])
        s.close()
        s.close()                           # idempotent
        if Path(s.unzip_dir).exists():
            leftovers.append(s.unzip_dir)
    out["session_leftovers"] = leftovers
    out["mappings_after_sessions"] = mappings()
    out["rss_mb"] = rss_mb()
    print(json.dumps(out))
"""


def test_many_instances_and_loads_leave_nothing_behind(fmu_path, tmp_path):
    script = tmp_path / "cycles.py"
    script.write_text(textwrap.dedent(CYCLES_SCRIPT))
    run = subprocess.run([sys.executable, str(script), str(fmu_path)], capture_output=True,
                         text=True, timeout=600, env=_subprocess_env())
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    print(out)
    assert out["mappings_while_loaded"] >= 1
    assert out["instances_rss_growth_mb"] < 20, out
    assert out["loads_rss_growth_mb"] < 20, out
    assert out["mappings_after_unloading"] <= 2, out
    assert out["mappings_after_sessions"] <= 2, out
    assert out["session_leftovers"] == [], out


# --- the binary itself -----------------------------------------------------------------

@pytest.fixture(scope="module")
def binary(fmu_path, tmp_path_factory):
    path = tmp_path_factory.mktemp("binary") / "LumbarExtensor.so"
    path.write_bytes(zipfile.ZipFile(fmu_path).read(BINARY))
    return path


def test_binary_needs_glibc_2_14_at_most_and_no_libpython(binary):
    """No newer GLIBC symbol version than 2.14, as the FMU's documentation
    promises (pythonfmu's own Linux binary needs 2.32), with fortify on;
    libpython is found at run time, not linked."""
    objdump = shutil.which("objdump")
    if objdump is None:
        pytest.skip("needs objdump")
    table = subprocess.run([objdump, "-T", str(binary)], capture_output=True, text=True,
                           check=True).stdout
    versions = {tuple(int(x) for x in v)
                for v in re.findall(r"\bGLIBC_(\d+)\.(\d+)(?:\.\d+)?\b", table)}
    from nrm.fmi.build import GLIBC_FLOOR
    assert GLIBC_FLOOR == (2, 14)
    assert versions and max(versions) <= GLIBC_FLOOR, sorted(versions)
    # Built with _FORTIFY_SOURCE: the checked string functions are used.
    assert "__snprintf_chk" in table and "__vsnprintf_chk" in table, table
    undefined = [line.split()[-1] for line in table.splitlines() if "*UND*" in line]
    assert not [s for s in undefined if s.startswith(("Py", "_Py"))], undefined
    dynamic = subprocess.run([objdump, "-p", str(binary)], capture_output=True, text=True,
                             check=True).stdout
    needed = re.findall(r"NEEDED\s+(\S+)", dynamic)
    assert not [n for n in needed if "python" in n], needed


def test_session_close_frees_unloads_and_deletes(fmu_path):
    s = FmuSession(fmu_path, instance_name="closing")
    folder = Path(s.unzip_dir)
    with open("/proc/self/maps") as f:
        assert str(folder / BINARY) in f.read()
    s.close()
    with open("/proc/self/maps") as f:
        assert str(folder) not in f.read()  # no library of the FMU stays mapped
    assert not folder.exists()
    s.close()


# --- the pythonfmu inside the FMU -----------------------------------------------------------

SHADOW_SCRIPT = """
    import sys
    from fmpy import simulate_fmu
    assert "pythonfmu" not in sys.modules
    result = simulate_fmu(sys.argv[1], stop_time=2.0, output_interval=1.0)
    assert len(result) == 3, result
    print("SIMULATED")
"""


def test_a_pythonfmu_on_the_hosts_path_does_not_shadow_the_fmus(fmu_path, tmp_path):
    """A Python host whose sys.path has another pythonfmu first (here a fake
    one that cannot be imported): the slave imports the one in the FMU's
    resources."""
    fake = tmp_path / "site" / "pythonfmu"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text('raise ImportError("a fake pythonfmu on the host path")\n')
    script = tmp_path / "shadow.py"
    script.write_text(textwrap.dedent(SHADOW_SCRIPT))
    env = _subprocess_env()
    env["PYTHONPATH"] = str(fake.parent) + os.pathsep + env["PYTHONPATH"]
    run = subprocess.run([sys.executable, str(script), str(fmu_path)], capture_output=True,
                         text=True, timeout=300, env=env)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert "SIMULATED" in run.stdout


# --- the FMU's modules stay private: the host's survive, loads do not race --------------

def _loader_code():
    """The bridge's loader (Python run by the C bridge), read from its source."""
    src = (Path(__file__).resolve().parents[1] / "fmu_src" / "native"
           / "fmi2_python_bridge.c").read_text()
    body = src.split("static const char loader_code[] =")[1].split(";\n")[0]
    return "".join(json.loads(s) for s in re.findall(r'^\s*(".*")\s*$', body, re.M))


def test_two_loads_at_once_keep_their_own_modules(tmp_path):
    """Two threads load two builds whose shared module differs (imports
    release the GIL): each gets its own (they swapped: {'A': 'B', 'B': 'B'})."""
    loader = {}
    exec(_loader_code(), loader)
    for tag in "AB":
        d = tmp_path / tag
        d.mkdir()
        (d / "shared_mod.py").write_text(f"import time\nWHO = '{tag}'\ntime.sleep(0.05)\n")
        (d / f"slave_{tag}.py").write_text(
            "import time\ntime.sleep(0.02)\nimport shared_mod\nWHO = shared_mod.WHO\n")
    got = {}

    def run(tag):
        got[tag] = loader["load"](str(tmp_path / tag), f"slave_{tag}").WHO
    threads = [threading.Thread(target=run, args=(tag,)) for tag in "AB"]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert got == {"A": "A", "B": "B"}
    assert "shared_mod" not in sys.modules


HOST_MODULES_SCRIPT = """
    import sys, types
    host_limits = types.ModuleType("nrm_limits")      # the host's own module
    sys.modules["nrm_limits"] = host_limits
    import pythonfmu
    host_pythonfmu = pythonfmu
    from nrm.fmi.session import FmuSession
    s = FmuSession(sys.argv[1], instance_name="host-modules")
    s.start({"mode": 3, "m": 30.0})
    s.step(1.0)
    private = [m for n, m in sys.modules.items()
               if n.startswith("_nrm_fmu_") and n.endswith(".pythonfmu")]
    assert private and private[0] is not host_pythonfmu, private
    assert sys.modules["nrm_limits"] is host_limits
    assert sys.modules["pythonfmu"] is host_pythonfmu
    assert all(not n.startswith("pythonfmu.") or sys.modules[n].__file__.startswith(
        host_pythonfmu.__path__[0]) for n in sys.modules)
    s.close()
    import pythonfmu as again
    assert again is host_pythonfmu
    print("PRIVATE")
"""


def test_the_hosts_modules_survive_an_fmu_load(fmu_path, tmp_path):
    """A host with its own nrm_limits and pythonfmu loads the FMU in its
    process: both are still its own afterwards, and the FMU ran with the
    pythonfmu in its resources (the FMU's pythonfmu used to stay in the
    host's sys.modules, pointing into the deleted extraction folder)."""
    script = tmp_path / "host_modules.py"
    script.write_text(textwrap.dedent(HOST_MODULES_SCRIPT))
    run = subprocess.run([sys.executable, str(script), str(fmu_path)], capture_output=True,
                         text=True, timeout=300, env=_subprocess_env())
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert "PRIVATE" in run.stdout
