"""Every parameter set of the SSP packages gives the same repetitions and
set end in every engine: ``nrm ssp run`` (our master, connections in the
order of the declared feedthrough), libcosim (libcosimpy; hands every value
over after all FMUs stepped) and Ecos (ecospy), at the package's own step.

The expected values are the table "What each set gives" of ssp/README.md,
read from the file: the labels a device engineer reads are what is tested.
libcosim and Ecos run in subprocesses (tests/ssp_engines.py).
"""

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from nrm.experiments import ssp

import ssp_engines as engines
import ssp_packages as sp

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"),
    reason="the FMUs' Linux binary is our native bridge; elsewhere they carry pythonfmu's")

README = Path(__file__).resolve().parent.parent / "ssp" / "README.md"


def labels():
    """``{set: (m_stack [kg], repetitions, set end [s] or None)}`` from ssp/README.md."""
    text = README.read_text()
    section = text[text.index("## What each set gives"):]
    section = section[:section.index("\n## ", 3)]
    rows = re.findall(r"^\| (\w+) \| ([\d.]+) \| (\d+) \| ([\d.]+|-) \|$", section, re.M)
    return {stem: (float(m), int(n), None if end == "-" else float(end))
            for stem, m, n, end in rows}


@pytest.fixture(scope="module")
def packages(tmp_path_factory, fmu_path, trainer_path, controller_path):
    return sp.build(tmp_path_factory.mktemp("ssp"), sp.fmus(fmu_path, trainer_path,
                                                             controller_path))


def test_the_readme_labels_every_set_of_both_packages(packages):
    table = labels()
    for path in packages.values():
        sets = ssp.read_package(path).parameter_sets
        assert set(table) == set(sets)
        for stem, (m_stack, _, _) in table.items():
            assert sets[stem].parameters["m_stack"].value == m_stack, stem


@pytest.fixture(scope="module")
def nrm_runs(packages):
    """``run(package name, set)``: our master's run of a set at the package's
    own stop time and step, made once for the tests that read it."""
    runs = {}

    def run(name, stem):
        if (name, stem) not in runs:
            runs[(name, stem)] = ssp.run_package(packages[name], parameter_set=stem)
        return runs[(name, stem)]
    return run


def _at(run, t):
    """``{"component.connector": value}`` of ``run`` at time ``t`` [s]. The
    first seconds of a fixed-step run do not depend on its stop time: the
    columns of a 40 s, a 44 s and a 60 s run agree bit for bit."""
    i = int(np.flatnonzero(np.isclose(run.time, t))[0])
    return {f"{c}.{v}": values[i] for c, v, _, _, values in run.columns}


#: Our master's runs are shared by the tests below: one worker runs them.
NRM_RUNS = pytest.mark.xdist_group("test_ssp_engines.py::nrm_runs")


@NRM_RUNS
def test_the_stacks_keep_a_margin_on_both_sides_of_the_knife_edge(packages, nrm_runs):
    """Every set's label holds with ssp.STACK_ACTIVATION_MARGIN (0.15 %) on
    both sides (mode 3, LumbarInverse): the ten repetitions need at most
    1 - 0.0015 of full activation, and the eleventh at least 1 + 0.0015
    unless the set is lifted for good (persons 4, 6, 7, 9: then it needs no
    more than the first ten).  At the simulated 10-RM itself the tenth needs
    0.9997-0.99996. (Read at 40 s and 44 s of the package's run.)"""
    margin = ssp.STACK_ACTIVATION_MARGIN
    assert margin == 0.0015
    path = packages["LumbarInverse"]
    for stem in ssp.read_package(path).parameter_sets:
        run = nrm_runs("LumbarInverse", stem)
        ten, eleven = _at(run, 40.0), _at(run, 44.0)
        assert ten["trunk.valid"] and ten["trunk.reps"] == 10, stem
        assert 0.94 < ten["trunk.a_peak"] <= 1.0 - margin, (stem, ten["trunk.a_peak"])
        if stem in ("person4", "person6", "person7", "person9"):
            assert eleven["trunk.reps"] == 11, stem
            assert eleven["trunk.a_peak"] <= 1.0 - margin, (stem, eleven["trunk.a_peak"])
        else:
            assert eleven["trunk.a_peak"] >= 1.0 + margin, (stem, eleven["trunk.a_peak"])


RUNNERS = {
    "libcosim": engines.libcosim_set,
    "ecos": engines.ecos_set,
}
PROBES = {"libcosim": ("libcosimpy", "from libcosimpy.CosimExecution import CosimExecution"),
          "ecos": ("ecospy", "import ecospy")}


@pytest.mark.parametrize("engine", [pytest.param("nrm", marks=NRM_RUNS), "libcosim", "ecos"])
@pytest.mark.parametrize("name", ["LumbarTraining", "LumbarInverse"])
def test_every_set_gives_its_label_in_every_engine(packages, nrm_runs, name, engine, tmp_path):
    if engine in PROBES:
        error = engines.engine_error(*PROBES[engine])
        if error:
            pytest.skip(error)
    path = packages[name]
    package = ssp.read_package(path)
    step, stop = package.step, package.stop_time
    got = {}
    for stem, (_, reps, end) in labels().items():
        if engine == "nrm":
            final = nrm_runs(name, stem).final()
        else:
            final = RUNNERS[engine](path, stem, tmp_path / stem, stop, step)
        assert all(v is True for k, v in final.items() if k.endswith(".valid")), (stem, final)
        got[stem] = engines.set_result(name, final)
    print(f"\n{name} in {engine}: " + ", ".join(
        f"{s} {n} reps" + (f" to {e:.3f} s" if e is not None else "")
        for s, (n, e) in got.items()))
    for stem, (_, reps, end) in labels().items():
        n, t_end = got[stem]
        assert n == reps, (stem, n, reps)
        if end is None:
            assert t_end is None, (stem, t_end)
        else:
            # The label is rounded to 0.01 s: within one communication step.
            assert t_end is not None and abs(t_end - end) <= step, (stem, t_end, end)
