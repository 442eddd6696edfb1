"""Benchmark: restoring an FMU state, against starting a run afresh.

Run: ``python benchmarks/bench_states.py [--repeat N]``.
The N-RM search restores the state right after initialization instead of
resetting and initializing the FMU for every run. A state restored with
fmi2SetFMUstate is one the FMU made itself (fmi2GetFMUstate) or checked
when deserialized, so it is not checked again; a deserialized one is
checked like input (a fresh initialization with its values, the
integrator state against it). Prints, per mode of the LumbarExtensor, the
median time of one fmi2SetFMUstate, of one fmi2DeSerializeFMUstate and of
the plain reference, one reset + initialization (``FmuSession.start``),
measured alternately in the same run, and their ratios.
"""

import argparse
import statistics
import time

from nrm.fmi.cache import fmu_path
from nrm.fmi.session import FmuSession


def _mean_us(call, n=200):
    t0 = time.perf_counter()
    for _ in range(n):
        call()
    return (time.perf_counter() - t0) / n * 1e6


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="rounds (default 7)")
    args = parser.parse_args(argv)
    session = FmuSession(fmu_path(), instance_name="bench-states")
    try:
        print(f"{'mode':>4} {'SetFMUstate us':>15} {'DeSerialize us':>15} "
              f"{'start us':>9} {'set/start':>10} {'deser/start':>12}")
        for mode in (3, 1):
            values = {"mode": mode, "m": 30.0, **({"a": 0.3} if mode == 1 else {})}
            session.start(values)
            session.step(1.0)
            state = session.get_state()
            data = session.serialize_state(state)
            times = {"set": [], "deser": [], "start": []}
            for _ in range(args.repeat):
                times["set"].append(_mean_us(lambda: session.set_state(state)))

                def deserialize():
                    session.free_state(session.deserialize_state(data))
                times["deser"].append(_mean_us(deserialize, 50))
                times["start"].append(_mean_us(lambda: session.start(values), 50))
            med = {k: statistics.median(v) for k, v in times.items()}
            print(f"{mode:>4} {med['set']:>15.1f} {med['deser']:>15.1f} {med['start']:>9.1f} "
                  f"{med['set'] / med['start']:>10.3f} {med['deser'] / med['start']:>12.2f}")
            session.free_state(state)
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
