"""Benchmark: every command at the worst case its work limits allow.

Run: ``python benchmarks/bench_limits.py [--repeat N] [--only NAME]``.
Each case runs the ``nrm`` command line in a fresh process (the FMUs are
built into the cache first) and prints the median wall time, the peak
memory (maximum resident set size) and the ratio to the same command at
its default size, run alternately with it. The limits are the table's
work entries (``fmu_src/common/nrm_limits.py``); the figures go into
``docs/limits.md``. Aim: every allowed command under 10 s and 1 GB on a
two-core machine.
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SUBJECT = ["--m-max", "120", "--t-fat", "7", "--fit-min", "0.58",
           "--shoulder-height", "0.68", "--body-mass", "60"]
# T_fat = 0.4 s (T_rec = 4 s): 200 grid steps per repetition, so N = 1000
# is exactly the simulation_steps limit of 200000.
FAST = ["--m-max", "120", "--t-fat", "0.4", "--fit-min", "0.58",
        "--shoulder-height", "0.68", "--body-mass", "60"]
# T_fat = 3.4 s: 24 grid steps per repetition, curve --max-reps 200 is
# 482400 of the curve_steps limit 500000.
CURVE = ["--m-max", "120", "--t-fat", "3.4", "--fit-min", "0.58",
         "--shoulder-height", "0.68", "--body-mass", "60"]


def cases(tmp):
    out = str(Path(tmp) / "out.csv")
    dist = Path(tmp) / "dist"
    return {
        "predict": (["predict", *FAST, "--reps", "1000"],
                    ["predict", *SUBJECT, "--reps", "10"]),
        "invert": (["invert", *FAST, "--load", "20", "--reps", "1000", "--interval", "0.04",
                    "-o", out],
                   ["invert", *SUBJECT, "--load", "30", "-o", out]),
        "mvc emulate": (["mvc", "emulate", "--m-max", "120", "--t-fat", "7", "--fit-min",
                         "0.58", "--duration", "1000", "--rate", "100", "--noise", "1",
                         "-o", out],
                        ["mvc", "emulate", "--m-max", "120", "--t-fat", "7", "--fit-min",
                         "0.58", "-o", out]),
        "curve": (["curve", *CURVE, "--max-reps", "200"],
                  ["curve", *SUBJECT]),
        "ssp run": (["ssp", "run", str(dist / "LumbarTraining.ssp"), "--stop-time", "3000",
                     "--step", "0.25", "-o", out],
                    ["ssp", "run", str(dist / "LumbarTraining.ssp"), "-o", out]),
        "virtual-test": (["virtual-test", *SUBJECT, "--load", "10", "--max-reps", "50"],
                         ["virtual-test", *SUBJECT, "--load", "30"]),
    }


#: The command line in a child that reports its own peak memory at the end.
CHILD = ("import resource, sys\n"
         "from nrm.frontends.cli import main\n"
         "rc = main(sys.argv[1:])\n"
         "sys.stderr.write('MAXRSS %d\\n' % resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
         "sys.exit(rc)\n")


def run(argv, env):
    """Wall time [s] and peak resident memory [MB] of ``nrm argv``."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", CHILD, *argv], env=env,
                       capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"nrm {' '.join(argv)} failed: {r.stderr.strip()}")
    kb = int(r.stderr.strip().splitlines()[-1].split()[1])
    return dt, kb / 1024.0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--only", default=None)
    args = parser.parse_args(argv)
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    with tempfile.TemporaryDirectory(prefix="nrm_bench_") as tmp:
        subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--dist",
                        str(Path(tmp) / "dist"), "--ssp"], env=env, check=True,
                       capture_output=True)
        env["NRM_FMU_DIR"] = str(Path(tmp) / "dist")
        print(f"{'command':<14}{'worst [s]':>10}{'default [s]':>12}{'ratio':>7}"
              f"{'peak RSS [MB]':>15}")
        for name, (worst, default) in cases(tmp).items():
            if args.only and name != args.only:
                continue
            w, d, mem = [], [], 0.0
            for _ in range(args.repeat):
                dt, m = run(worst, env)
                w.append(dt)
                mem = max(mem, m)
                d.append(run(default, env)[0])
            mw, md = statistics.median(w), statistics.median(d)
            print(f"{name:<14}{mw:10.2f}{md:12.2f}{mw / md:7.1f}{mem:15.0f}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
