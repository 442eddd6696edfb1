"""Speed benchmark: the iterative 10-RM for a new subject through the native
FMU against the Python FMU, in the same run.

Run: ``python benchmarks/bench_fmu_kinds.py [--quick]``. Each call is
:func:`~nrm.experiments.repetition_maximum.simulated_nrm` for a new subject
(reset, initialization, saved state and the search's runs included), the
native and the Python LumbarExtensor alternately on the same subjects, so
that both see the same machine state; every figure is a median, the
speed-up the median of the per-pair ratios. The answers must agree to
1e-6 kg (the two FMUs agree to 1e-9 of each output's range; the search
takes the same path through both).

Beside them, as the plain reference for what the Python side of the search
costs, the native FMU's bare FMI calls of one search (the same reset,
initialization, state save and runs made directly through ctypes, without
the search's logic): the difference is the search's own Python.

Targets (issue 16): <= 0.3 ms median through the native FMU and >= 5x the
Python FMU.
"""

import argparse
import ctypes
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nrm.experiments.repetition_maximum import simulated_nrm  # noqa: E402
from nrm.fmi.cache import fmu_path  # noqa: E402
from nrm.fmi.session import FmuSession  # noqa: E402
from nrm.frontends.paper import TABLE1, subject_for_row  # noqa: E402
from nrm.subject import PERSON2  # noqa: E402
from bench_speed import fresh, random_subjects  # noqa: E402  (the same subjects)

REPS = 10


def bare_calls(session, subject, loads):
    """The FMI calls of one search for ``subject`` over ``loads`` [kg], made
    directly (no search logic, no checks beyond the status): the floor the
    Python side of the search adds to."""
    f, c = session._fmu._functions, session._fmu.component
    params = dict(subject.fmu_parameters(), mode=3, m=0.0)
    reals = [(session.variables[k].valueReference, float(v)) for k, v in params.items()
             if session.variables[k].type == "Real"]
    ints = [(session.variables[k].valueReference, int(v)) for k, v in params.items()
            if session.variables[k].type != "Real"]
    vr_r = (ctypes.c_uint * len(reals))(*[r for r, _ in reals])
    val_r = (ctypes.c_double * len(reals))(*[v for _, v in reals])
    vr_i = (ctypes.c_uint * len(ints))(*[r for r, _ in ints])
    val_i = (ctypes.c_int * len(ints))(*[v for _, v in ints])
    vr_m = (ctypes.c_uint * 1)(session.variables["m"].valueReference)
    vr_a = (ctypes.c_uint * 1)(session.variables["a_peak"].valueReference)
    out = (ctypes.c_double * 1)()
    t_end = REPS * subject.repetition_time
    t0 = time.perf_counter()
    f["fmi2Reset"](c)
    f["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0)
    f["fmi2EnterInitializationMode"](c)
    f["fmi2SetReal"](c, vr_r, len(reals), val_r)
    f["fmi2SetInteger"](c, vr_i, len(ints), val_i)
    f["fmi2ExitInitializationMode"](c)
    state = ctypes.c_void_p()
    f["fmi2GetFMUstate"](c, ctypes.byref(state))
    for m in loads:
        f["fmi2SetFMUstate"](c, state)
        f["fmi2SetReal"](c, vr_m, 1, (ctypes.c_double * 1)(m))
        f["fmi2DoStep"](c, 0.0, t_end, 1)
        f["fmi2GetReal"](c, vr_a, 1, out)
    f["fmi2FreeFMUstate"](c, ctypes.byref(state))
    return time.perf_counter() - t0


def compare(subjects, repeat, native, python):
    """Native and Python alternately on new subjects: medians [s], median of
    per-pair ratios, largest |difference| [kg], mean FMU runs, median of the
    bare FMI calls [s]."""
    t_nat, t_py, ratios, bare, runs, diff = [], [], [], [], [], 0.0
    k = 0
    for _ in range(repeat):
        for subject in subjects:
            k += 1
            s = fresh(subject, k)
            t0 = time.perf_counter()
            a = simulated_nrm(s, REPS, session=native)
            t1 = time.perf_counter()
            b = simulated_nrm(s, REPS, session=python)
            t2 = time.perf_counter()
            t_nat.append(t1 - t0)
            t_py.append(t2 - t1)
            ratios.append((t2 - t1) / (t1 - t0))
            runs.append(a.evaluations)
            diff = max(diff, abs(a.load_kg - b.load_kg))
            loads = [a.load_kg * (1 + 0.01 * j) for j in range(a.evaluations)]
            bare.append(bare_calls(native, fresh(subject, -k), loads))
    return (statistics.median(t_nat), statistics.median(t_py), statistics.median(ratios),
            diff, statistics.mean(runs), statistics.median(bare))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args()
    repeat = 3 if args.quick else 15
    native = FmuSession(fmu_path(kind="native"), instance_name="bench-native")
    python = FmuSession(fmu_path(kind="python"), instance_name="bench-python")
    for s in (native, python):
        simulated_nrm(PERSON2, REPS, session=s)                # warm up
    print(f"iterative {REPS}-RM, a new subject every call, native vs Python FMU "
          "(alternately, same subjects)")
    print(f"{'subjects':<28}{'native':>10}{'Python':>11}{'speed-up':>10}{'runs':>6}"
          f"{'bare FMI':>11}{'search Py':>11}{'max |diff|':>13}")
    sets = [("person 2 (bench_nrm.py's)", [PERSON2] * 4, repeat * 5),
            ("Table 1, persons 1-9", [subject_for_row(r) for r in TABLE1], repeat),
            ("40 random, Table 1 ranges", random_subjects(40), max(1, repeat // 3))]
    results = []
    for name, subjects, rep in sets:
        t_n, t_p, ratio, diff, runs, bare = compare(subjects, rep, native, python)
        results.append((t_n, ratio))
        print(f"{name:<28}{t_n * 1e3:7.3f} ms{t_p * 1e3:8.3f} ms{ratio:9.2f}x{runs:6.2f}"
              f"{bare * 1e3:8.3f} ms{(t_n - bare) * 1e3:8.3f} ms{diff:10.2e} kg")
    t_n, ratio = results[0]
    print(f"\nperson 2: native {t_n * 1e3:.3f} ms median (target <= 0.3 ms), "
          f"{ratio:.1f}x the Python FMU (target >= 5x)")
    native.close()
    python.close()


if __name__ == "__main__":
    main()
