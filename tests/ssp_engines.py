"""Drive an SSP package in libcosim (libcosimpy) and Ecos (ecospy), each in
a subprocess with TMPDIR in a folder of its own: libcosim calls
std::terminate on an fmi2Error during initialisation and leaves its
extracted FMUs in TMPDIR.

``python tests/ssp_engines.py [PACKAGE.ssp ...]`` prints the table of
repetitions and set ends per parameter set per engine (default: the
packages in dist/).
"""

import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

LIBCOSIM = textwrap.dedent("""
    import gc, json, sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimLogging import log_output_level, CosimLogLevel
    from libcosimpy._internal import get_last_error_message

    spec = json.loads(sys.argv[1])
    log_output_level(CosimLogLevel.ERROR)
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
    print("RESULT " + json.dumps(dict(ok=ok, time=status.current_time / 1e9, values=values,
                                      error=get_last_error_message())), flush=True)
    del ex, obs
    gc.collect()
""")

ECOS = textwrap.dedent("""
    import json, sys
    from ecospy import EcosLib, EcosSimulation

    spec = json.loads(sys.argv[1])
    EcosLib.set_log_level("err")
    sim = EcosSimulation(step_size=spec["step"], ssp_path=spec["ssp"])
    sim.init(parameter_set=spec["parameter_set"])
    sim.step_until(spec["stop"])
    get = {"Real": sim.get_real, "Integer": sim.get_integer, "Boolean": sim.get_bool}
    values = {k: get[t](k) for k, t in spec["read"].items()}
    print("RESULT " + json.dumps(values), flush=True)
    sim.terminate()
    sim.free()
""")


def engine_error(module, probe):
    """Why ``module`` cannot run here (None if it can)."""
    if importlib.util.find_spec(module) is None:
        return f"{module} is not installed (pip install {module})"
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=120)
    if run.returncode != 0:
        return f"{module} cannot load: {(run.stderr.strip().splitlines() or ['?'])[-1]}"
    return None


def run_driver(driver, spec, folder, timeout=600):
    """The last ``RESULT`` line of ``driver`` run on ``spec`` in ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    script = folder / "driver.py"
    script.write_text(driver)
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    env["TMPDIR"] = str(folder)
    run = subprocess.run([sys.executable, str(script), json.dumps(spec)], capture_output=True,
                         text=True, timeout=timeout, env=env, cwd=folder)
    results = [line[7:] for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    assert run.returncode == 0 and results, run.stdout + run.stderr
    return json.loads(results[-1])


#: What the table reads, per package: (component, variable, type).
SET_OUTPUTS = {
    "LumbarTraining": (("controller", "reps", "Integer"), ("controller", "t_over", "Real"),
                       ("controller", "set_over", "Boolean"), ("trunk", "reps", "Integer"),
                       ("trunk", "valid", "Boolean"), ("controller", "valid", "Boolean")),
    "LumbarInverse": (("trunk", "reps", "Integer"), ("trunk", "t_exhausted", "Real"),
                      ("trunk", "exhausted", "Boolean"), ("trunk", "valid", "Boolean")),
}


def libcosim_set(package, stem, folder, stop, step):
    """``{"component.variable": value}`` of libcosim running set ``stem``
    (the package rebound to it with ``nrm ssp select``)."""
    from nrm.experiments import ssp
    rebound = Path(folder) / f"{stem}.ssp"
    Path(folder).mkdir(parents=True, exist_ok=True)
    ssp.retarget(package, rebound, name=stem)
    read = {}
    for comp, var, _ in SET_OUTPUTS[ssp.read_package(package).name]:
        read.setdefault(comp, []).append(var)
    result = run_driver(LIBCOSIM, dict(ssp=str(rebound), read=read, stop=stop, step=step),
                        Path(folder) / "libcosim")
    assert result["ok"], result
    return {f"{c}.{v}": x for c, vs in result["values"].items() for v, x in vs.items()}


def ecos_set(package, stem, folder, stop, step):
    """The same from Ecos, on the package as shipped: ``init(parameter_set=...)``
    names the set (every set of the project's packages is bound)."""
    from nrm.experiments import ssp
    Path(folder).mkdir(parents=True, exist_ok=True)
    pkg = ssp.read_package(package)
    read = {f"{c}::{v}": t for c, v, t in SET_OUTPUTS[pkg.name]}
    values = run_driver(ECOS, dict(ssp=str(package), parameter_set=pkg.parameter_sets[stem].name,
                                   read=read, step=step, stop=stop), Path(folder) / "ecos")
    return {k.replace("::", "."): x for k, x in values.items()}


def nrm_set(package, stem, stop, step):
    from nrm.experiments import ssp
    run = ssp.run_package(package, parameter_set=stem, stop_time=stop, step=step)
    return run.final()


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
        for stem in sorted(pkg.parameter_sets):
            where = folder / pkg.name / stem
            for engine, fn in (("nrm", lambda: nrm_set(path, stem, t_stop, h)),
                               ("libcosim", lambda: libcosim_set(path, stem, where, t_stop, h)),
                               ("ecos", lambda: ecos_set(path, stem, where, t_stop, h))):
                reps, end = set_result(pkg.name, fn())
                rows.append((pkg.name, stem, engine, reps, end))
    return rows


def main(argv):
    root = Path(__file__).resolve().parent.parent
    packages = argv or [str(root / "dist" / "LumbarTraining.ssp"),
                        str(root / "dist" / "LumbarInverse.ssp")]
    rows = table(packages)
    print(f"{'package':16} {'set':9} {'engine':9} {'reps':>4} {'set end [s]':>11}")
    for pkg, stem, engine, reps, end in rows:
        print(f"{pkg:16} {stem:9} {engine:9} {reps:4d} "
              f"{'-' if end is None else f'{end:.2f}':>11}")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    main(sys.argv[1:])
