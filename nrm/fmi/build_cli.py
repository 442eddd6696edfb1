"""The build's command line: ``python build_fmu.py`` (or ``python -m
nrm.fmi.build_cli``) builds the Python FMUs (:mod:`nrm.fmi.build`), with
``--native`` the native C FMUs (:mod:`nrm.fmi.native_build`), with
``--ssp`` also the SSP packages. It stands above both builds, which do not
import it."""

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from nrm.fmi import native_build, native_fmi3
from nrm.fmi.build import FMUS, MODEL_IDENTIFIER, SOURCE_DIR, build, build_several_in_subprocess


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="build_fmu.py",
        description="Build the project's FMI 2.0 co-simulation FMUs "
                    f"({', '.join(FMUS)}) into dist/, or one of them with --fmu.")
    parser.add_argument("--fmu", choices=list(FMUS), default=None,
                        help="build only this FMU (default: all)")
    parser.add_argument("--output", "-o", default=None,
                        help="FMU file to write (with --fmu, or for LumbarExtensor "
                             "alone; default: dist/NAME.fmu)")
    parser.add_argument("--dist", default="dist",
                        help="folder for the FMUs when building all (default: dist)")
    parser.add_argument("--pythonfmu-binary", "--no-shim", action="store_true",
                        dest="pythonfmu_binary",
                        help="keep pythonfmu's own Linux binary instead of the "
                             "native bridge (invalid input then gives "
                             "fmi2Discard, not fmi2Error)")
    parser.add_argument("--ssp", action="store_true",
                        help="then build the SSP packages (LumbarTraining.ssp, "
                             "LumbarInverse.ssp) from the FMUs in --dist with "
                             "ssp/make_ssp.py (source checkout only)")
    parser.add_argument("--native", action="store_true",
                        help="build the native C FMUs (no Python inside; linux64 and "
                             "win64) into DIST/native/ instead, and with --ssp their "
                             "SSP packages (see nrm/fmi/native_build.py)")
    args = parser.parse_args(argv)
    if args.native:
        return main_native(Path(args.dist) / "native", args.fmu, args.ssp)
    if args.output is not None or args.fmu is not None:
        name = args.fmu or MODEL_IDENTIFIER
        output = args.output or f"{args.dist}/{name}.fmu"
        names = [(name, output)]
    else:
        names = [(name, f"{args.dist}/{name}.fmu") for name in FMUS]
    for name, output in names:
        path = build(output, pythonfmu_binary=args.pythonfmu_binary, name=name)
        print(path)
    if args.ssp:
        return _build_ssp(args.dist)
    return 0


def _build_ssp(dist):
    """Run ``ssp/make_ssp.py --dist DIST`` in a fresh process (this one has
    imported the FMUs' modules, which would shadow those inside the FMUs)."""
    script = SOURCE_DIR.parent / "ssp" / "make_ssp.py"
    if not script.is_file():
        print("build_fmu.py: error: --ssp needs the source tree (ssp/make_ssp.py)",
              file=sys.stderr)
        return 2
    return subprocess.run([sys.executable, str(script), "--dist", str(dist)]).returncode


def main_native(dist, fmu=None, ssp=False):
    """``build_fmu.py --native``: exit code 0, or 2 with one line on stderr."""
    try:
        native_build.mingw()
        names = [fmu] if fmu else None
        # The Python twins once for both builds, in one process (one compile of
        # the bridge); one compile of each native object for all.
        with tempfile.TemporaryDirectory(prefix="nrm_twins_") as tmp, \
                native_build.shared_objects():
            twins = build_several_in_subprocess({
                name: Path(tmp) / f"{name}.fmu"
                for name, spec in native_build.NATIVE_MODELS.items()
                if (not names or name in names) and spec.available})
            # FMI 2.0 co-simulation, and FMI 3.0 and Model Exchange beside them
            built, skipped = native_fmi3.build_every_kind(dist, names, twins)
    except native_build.BuildError as e:
        print(f"build_fmu.py: error: {str(e).splitlines()[0]}", file=sys.stderr)
        detail = str(e).splitlines()[1:]
        if detail:
            print("\n".join(detail), file=sys.stderr)
        return 2
    for path in built:
        print(path)
    for name in skipped:
        print(f"build_fmu.py: {name}: no C model in fmu_src/{native_build.NATIVE_MODELS[name].folder}/ "
              "yet; its native FMU is not built", file=sys.stderr)
    if ssp:
        if skipped:
            print("build_fmu.py: error: the SSP packages need all three native FMUs",
                  file=sys.stderr)
            return 2
        return _build_ssp(str(dist))
    return 0


if __name__ == "__main__":
    sys.exit(main())
