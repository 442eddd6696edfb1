"""Speed benchmark: our SSP master's steps (``nrm ssp run``) through the
prepared value-reference arrays, against the generic per-call path, in the
same run.

Run: ``python benchmarks/bench_ssp_master.py [--package P.ssp] [--repeat N]``.
Without ``--package`` the LumbarTraining package is packed with
ssp/make_ssp.py over the native FMUs of the cache. Each round runs the
package's default set over its DefaultExperiment (60 s in steps of 10 ms)
twice on the same coupled FMUs, alternately:

* ``master``: :meth:`nrm.experiments.cosim.System.run`, what ``nrm ssp run``
  steps with (:meth:`FmuSession.getter` / ``setter`` / ``stepper``);
* ``generic`` (the plain reference): the same FMI calls in the same order
  through :meth:`FmuSession.step`, :meth:`FmuSession.get` and
  :meth:`FmuSession.set` (fmpy's wrappers), as the master made them before.

Both must give the same columns bit for bit (checked every round). Beside
them, the FMUs' own time: the bare ``fmi2DoStep`` calls of a run. Prints
the median time of each [s] and the ratio generic / master.
"""

import argparse
import importlib.util
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from nrm.experiments.cosim import Connection, System  # noqa: E402
from nrm.experiments.ssp import choose_parameter_set, read_package  # noqa: E402
from nrm.fmi.cache import fmu_path  # noqa: E402

FMUS = ("LumbarExtensor", "TrainerDevice", "ActivationController")


def default_package(folder):
    spec = importlib.util.spec_from_file_location("make_ssp", ROOT / "ssp" / "make_ssp.py")
    make_ssp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_ssp)
    fmus = {name: fmu_path(name, kind="native") for name in FMUS}
    return make_ssp.build_package(make_ssp.LAYOUTS["LumbarTraining"], fmus,
                                  Path(folder) / "LumbarTraining.ssp")


def generic_run(system, stop, h, outputs):
    """The run through the generic calls: columns ``{(component, variable): array}``."""
    def propagate():
        for reads, stage in system.stages:
            got = {comp: system.sessions[comp].get(names) for comp, names in reads.items()}
            writes = {}
            for c in stage:
                writes.setdefault(c.dst[0], {})[c.dst[1]] = \
                    c.factor * got[c.src[0]][c.src[1]] + c.offset
            for comp, values in writes.items():
                system.sessions[comp].set(values)

    for name, session in system.sessions.items():
        session.enter_initialization(system.parameters.get(name, {}))
    propagate()
    for session in system.sessions.values():
        session.exit_initialization()
    propagate()
    n = round(stop / h)
    by_comp = {}
    for comp, var in outputs:
        by_comp.setdefault(comp, []).append(var)
    columns = {o: np.empty(n + 1) for o in outputs}

    def sample(i):
        for comp, names in by_comp.items():
            got = system.sessions[comp].get(names)
            for var in names:
                columns[(comp, var)][i] = got[var]
    sample(0)
    for i in range(n):
        for session in system.sessions.values():
            session.step(h)
        propagate()
        sample(i + 1)
    return columns


def bare_steps(system, stop, h):
    """Only the FMUs' fmi2DoStep calls of a run (after a fresh initialization)."""
    system.start()
    calls = [(s._fmu._functions["fmi2DoStep"], s._fmu.component)
             for s in system.sessions.values()]
    t = 0.0
    t0 = time.perf_counter()
    for i in range(round(stop / h)):
        for function, component in calls:
            function(component, t, h, 1)
        t = (i + 1) * h
    return time.perf_counter() - t0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--package", help="an SSP package (default: LumbarTraining, native)")
    parser.add_argument("--repeat", type=int, default=5, help="rounds (default 5)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_ssp_") as tmp:
        package = read_package(args.package or default_package(tmp))
        _, values = choose_parameter_set(package)
        paths = {}
        for i, c in enumerate(package.components.values()):
            paths[c.name] = Path(tmp) / f"component{i}.fmu"
            paths[c.name].write_bytes(package.entries[c.source])
        connections = [Connection(l.src, l.dst, l.factor, l.offset) for l in package.links]
        outputs = package.outputs()
        stop, h = package.stop_time, package.step
        times = {"master": [], "generic": [], "bare": []}
        with System(paths, connections, values) as system:
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                ours = system.run(stop, h, outputs)
                times["master"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                theirs = generic_run(system, stop, h, outputs)
                times["generic"].append(time.perf_counter() - t0)
                for o in outputs:
                    assert np.array_equal(ours[o], theirs[o], equal_nan=True), o
                times["bare"].append(bare_steps(system, stop, h))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{package.path.name}: {round(stop / h)} steps of {h:g} s, {len(paths)} FMUs, "
          f"{len(outputs)} outputs, {args.repeat} rounds")
    print(f"{'master s':>9} {'generic s':>10} {'bare doStep s':>14} {'generic/master':>15}")
    print(f"{med['master']:>9.3f} {med['generic']:>10.3f} {med['bare']:>14.3f} "
          f"{med['generic'] / med['master']:>15.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
