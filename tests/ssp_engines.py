"""Drive an SSP package in libcosim (libcosimpy) and Ecos (ecospy), each in
a subprocess with TMPDIR in a folder of its own: libcosim calls
std::terminate on an fmi2Error during initialisation and leaves its
extracted FMUs in TMPDIR.

Each engine runs every parameter set asked for in one process, one
execution after the other: libcosim applies only the set the package binds
(each set is a package rebound to it with ``nrm ssp select``), Ecos the set
``init`` names.

``python tests/ssp_engines.py [PACKAGE.ssp ...]`` prints the table of
repetitions and set ends per parameter set per engine (default: the
packages in dist/native/).
"""

import contextlib
import functools
import importlib.util
import io
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

from spawned import spawned

LIBCOSIM = textwrap.dedent("""
    import gc, json, sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimLogging import log_output_level, CosimLogLevel
    from libcosimpy._internal import get_last_error_message

    def run(spec):
        if spec["step"] is None:
            ex = CosimExecution.from_ssp_file(spec["ssp"])
        else:
            ex = CosimExecution.from_ssp_file(spec["ssp"], step_size=round(spec["step"] * 1e9))
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        ok = ex.simulate_until(target_time=round(spec["stop"] * 1e9))
        get = {0: obs.last_real_values, 1: obs.last_integer_values, 3: obs.last_boolean_values}
        values = {}
        for info in ex.slave_infos():
            name = info.name.decode()
            if name not in spec["read"]:
                continue
            variables = {v.name.decode(): v for v in ex.slave_variables(info.index)}
            values[name] = {}
            for var in spec["read"][name]:
                v = variables[var]
                values[name][var] = get[v.type](info.index, [v.reference])[0]
        status = ex.status()
        result = dict(ok=ok, time=status.current_time / 1e9, values=values,
                      error=get_last_error_message())
        # Freed here, before the next execution and while the interpreter runs.
        del ex, obs
        gc.collect()
        return result

    spec = json.loads(sys.argv[1])
    log_output_level(CosimLogLevel.ERROR)
    # {"runs": [spec, ...]}: one execution after the other in this process.
    results = [run(s) for s in spec.get("runs", [spec])]
    print("RESULT " + json.dumps(results if "runs" in spec else results[0]), flush=True)
""")

ECOS = textwrap.dedent("""
    import json, sys
    from ecospy import EcosLib, EcosSimulation

    def run(spec):
        sim = EcosSimulation(step_size=spec["step"], ssp_path=spec["ssp"])
        sim.init(parameter_set=spec["parameter_set"])
        sim.step_until(spec["stop"])
        get = {"Real": sim.get_real, "Integer": sim.get_integer, "Boolean": sim.get_bool}
        values = {k: get[t](k) for k, t in spec["read"].items()}
        sim.terminate()
        sim.free()
        return values

    spec = json.loads(sys.argv[1])
    EcosLib.set_log_level("err")
    # {"runs": [spec, ...]}: one simulation after the other in this process.
    results = [run(s) for s in spec.get("runs", [spec])]
    print("RESULT " + json.dumps(results if "runs" in spec else results[0]), flush=True)
""")


@functools.lru_cache(maxsize=None)
def engine_error(module, probe):
    """Why ``module`` cannot run here (None if it can); probed once per process."""
    if importlib.util.find_spec(module) is None:
        return f"{module} is not installed (pip install {module}; it is in the test extra)"
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=120)
    if run.returncode != 0:
        last = (run.stderr.strip().splitlines() or ["no message"])[-1]
        if "libtbb" in last:
            last += " (ecospy's binaries need the system's oneTBB: Debian's libtbb12)"
        return f"{module} cannot load: {last}"
    return None


def start_driver(driver, spec, folder, timeout=600):
    """Start ``driver`` on ``spec`` in ``folder`` (its own process, output to
    files there); ``result()`` waits for it and returns its last ``RESULT``
    line. Several can run at once, and beside work in this process."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    script = folder / "driver.py"
    script.write_text(driver)
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    env["TMPDIR"] = str(folder)
    out, err = folder / "driver.stdout", folder / "driver.stderr"
    with open(out, "w") as stdout, open(err, "w") as stderr:
        proc = spawned(subprocess.Popen([sys.executable, str(script), json.dumps(spec)],
                                        stdout=stdout, stderr=stderr, text=True, env=env,
                                        cwd=folder))

    def result():
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise
        text = out.read_text()
        results = [line[7:] for line in text.splitlines() if line.startswith("RESULT ")]
        assert proc.returncode == 0 and results, text + err.read_text()
        return json.loads(results[-1])
    return result


def run_driver(driver, spec, folder, timeout=600):
    """The last ``RESULT`` line of ``driver`` run on ``spec`` in ``folder``."""
    return start_driver(driver, spec, folder, timeout)()


#: What the table reads, per package: (component, variable, type): the
#: repetitions, the set end, and the flags that say how the set ended.
SET_OUTPUTS = {
    "LumbarTraining": (("controller", "reps", "Integer"), ("controller", "t_over", "Real"),
                       ("controller", "set_over", "Boolean"),
                       ("controller", "stop_cause", "Integer"), ("trunk", "reps", "Integer"),
                       ("trunk", "exhausted", "Boolean"), ("trunk", "fit", "Real"),
                       ("trunk", "valid", "Boolean"), ("trainer", "valid", "Boolean"),
                       ("controller", "valid", "Boolean")),
    "LumbarInverse": (("trunk", "reps", "Integer"), ("trunk", "t_exhausted", "Real"),
                      ("trunk", "exhausted", "Boolean"), ("trunk", "fit", "Real"),
                      ("trunk", "valid", "Boolean"), ("trainer", "valid", "Boolean")),
}


def libcosim_sets(package, stems, folder, stop, step):
    """``{set: {"component.variable": value}}`` of libcosim running each set
    of ``stems`` (the package rebound to it with ``nrm ssp select``), all in
    one process."""
    return start_libcosim_sets(package, stems, folder, stop, step)()


def start_libcosim_sets(package, stems, folder, stop, step):
    """:func:`libcosim_sets` started: ``finals()`` waits for its result."""
    from nrm.experiments import ssp
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    read = {}
    for comp, var, _ in SET_OUTPUTS[ssp.read_package(package).name]:
        read.setdefault(comp, []).append(var)
    runs = []
    for stem in stems:
        rebound = folder / f"{stem}.ssp"
        ssp.retarget(package, rebound, name=stem)
        runs.append(dict(ssp=str(rebound), read=read, stop=stop, step=step))
    pending = start_driver(LIBCOSIM, dict(runs=runs), folder / "libcosim")

    def finals():
        results = pending()
        out = {}
        for stem, result in zip(stems, results):
            assert result["ok"] and abs(result["time"] - stop) < 1e-9, (stem, result)
            out[stem] = {f"{c}.{v}": x for c, vs in result["values"].items()
                         for v, x in vs.items()}
        return out
    return finals


def ecos_sets(package, stems, folder, stop, step):
    """The same from Ecos, on the package as shipped: ``init(parameter_set=...)``
    names the set (every set of the project's packages is bound)."""
    return start_ecos_sets(package, stems, folder, stop, step)()


def start_ecos_sets(package, stems, folder, stop, step):
    """:func:`ecos_sets` started: ``finals()`` waits for its result."""
    from nrm.experiments import ssp
    pkg = ssp.read_package(package)
    read = {f"{c}::{v}": t for c, v, t in SET_OUTPUTS[pkg.name]}
    runs = [dict(ssp=str(package), parameter_set=pkg.parameter_sets[stem].name, read=read,
                 step=step, stop=stop) for stem in stems]
    pending = start_driver(ECOS, dict(runs=runs), Path(folder) / "ecos")

    def finals():
        return {stem: {k.replace("::", "."): x for k, x in values.items()}
                for stem, values in zip(stems, pending())}
    return finals


def nrm_sets(package, stems, folder, stop, step):
    """The same from ``nrm ssp run --json`` (our master), in this process."""
    from nrm.frontends.cli import main
    finals = {}
    for stem in stems:
        out = Path(folder) / "nrm" / f"{stem}.csv"
        out.parent.mkdir(parents=True, exist_ok=True)
        stdout = io.StringIO()
        with contextlib.redirect_stdout(stdout):
            code = main(["ssp", "run", str(package), "--parameter-set", stem, "--stop-time",
                         repr(stop), "--step", repr(step), "-o", str(out), "--json"])
        assert code == 0, stdout.getvalue()
        finals[stem] = json.loads(stdout.getvalue())["final"]
    return finals


#: ``engine: runner(package, stems, folder, stop [s], step [s]) -> {set: final}``.
RUNNERS = {"nrm": nrm_sets, "libcosim": libcosim_sets, "ecos": ecos_sets}
#: The subprocess engines started: ``start(...)() -> {set: final}``.
STARTERS = {"libcosim": start_libcosim_sets, "ecos": start_ecos_sets}
#: How to tell that an engine can run here: (module, probe code).
PROBES = {"libcosim": ("libcosimpy", "from libcosimpy.CosimExecution import CosimExecution"),
          "ecos": ("ecospy", "import ecospy")}


def set_result(package_name, final):
    """``(repetitions, set end [s] or None)`` of one run's final values."""
    if package_name == "LumbarTraining":
        end = final["controller.t_over"] if final["controller.set_over"] else None
        return final["controller.reps"], end
    end = final["trunk.t_exhausted"] if final["trunk.exhausted"] else None
    return final["trunk.reps"], end


def table(packages, stop=None, step=None, folder=None):
    """``[(package, set, engine, repetitions, set end)]`` for every set."""
    from nrm.experiments import ssp
    rows = []
    folder = Path(folder or tempfile.mkdtemp(prefix="nrm_engines_"))
    for path in packages:
        pkg = ssp.read_package(path)
        t_stop = stop if stop is not None else pkg.stop_time
        h = step if step is not None else pkg.step
        stems = sorted(pkg.parameter_sets)
        for engine, runner in RUNNERS.items():
            finals = runner(path, stems, folder / pkg.name, t_stop, h)
            rows += [(pkg.name, stem, engine, *set_result(pkg.name, finals[stem]))
                     for stem in stems]
    return sorted(rows, key=lambda row: (row[0], row[1]))


def main(argv):
    root = Path(__file__).resolve().parent.parent
    packages = argv or [str(root / "dist" / "native" / "LumbarTraining.ssp"),
                        str(root / "dist" / "native" / "LumbarInverse.ssp")]
    rows = table(packages)
    print(f"{'package':16} {'set':9} {'engine':9} {'reps':>4} {'set end [s]':>11}")
    for pkg, stem, engine, reps, end in rows:
        print(f"{pkg:16} {stem:9} {engine:9} {reps:4d} "
              f"{'-' if end is None else f'{end:.2f}':>11}")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    main(sys.argv[1:])
