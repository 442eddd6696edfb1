"""Every parameter set of the SSP packages gives the same repetitions and
set end in every engine: ``nrm ssp run`` (our master, connections in the
order of the declared feedthrough), libcosim (libcosimpy; hands every value
over after all FMUs stepped) and Ecos (ecospy), at the package's own step.

The expected values are the table "What each set gives" of ssp/README.md,
read from the file: the labels a device engineer reads are what is tested.
libcosim and Ecos run in subprocesses (tests/ssp_engines.py), each engine
every set in one process.

Every set runs on the native packages (dist/native/, the product's
default; tests/test_native_fmu.py holds their FMUs equal to the Python
ones to 1e-9 of each output's range, far inside the stacks' 0.15 % margin),
and libcosim and Ecos must give there what ``nrm ssp run`` gives on the
same package: repetitions, set end, and the flags of how the set ended.
The Python FMUs run in every engine too: LumbarTraining over them (all
three Python FMUs) with its default set.
"""

import csv
import json
import re
import sys
from pathlib import Path

import pytest

from nrm.experiments import ssp

import ssp_engines as engines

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


def test_the_readme_labels_every_set_of_both_packages(native_ssp, python_ssp):
    table = labels()
    for path in (*native_ssp.values(), *python_ssp.values()):
        sets = ssp.read_package(path).parameter_sets
        assert set(table) == set(sets)
        for stem, (m_stack, _, _) in table.items():
            assert sets[stem].parameters["m_stack"].value == m_stack, stem


KINDS = {"native": "native_ssp", "python": "python_ssp"}


@pytest.fixture(scope="session")
def nrm_runs(native_ssp, python_ssp, build_once):
    """``run(kind, package name, set) -> (final values, CSV path)``: ``nrm ssp
    run --json`` on the package's own stop time and step, made once per test
    run for all workers (the engines' reference and the margin test)."""
    packages = {"native": native_ssp, "python": python_ssp}

    def run(kind, name, stem):
        package = packages[kind][name]
        pkg = ssp.read_package(package)

        def make(folder):
            final = engines.nrm_sets(package, [stem], folder, pkg.stop_time, pkg.step)[stem]
            (folder / "final.json").write_text(json.dumps(final))
        folder = build_once(f"nrm-runs/{kind}/{name}/{stem}", make)
        return json.loads((folder / "final.json").read_text()), folder / "nrm" / f"{stem}.csv"
    return run


def _at(csv_path, t):
    """``{"component.connector": value}`` of ``nrm ssp run``'s CSV at time
    ``t`` [s]. The first seconds of a fixed-step run do not depend on its
    stop time: the columns of a 40 s, a 44 s and a 60 s run agree bit for bit."""
    with open(csv_path, newline="") as f:
        rows = csv.reader(f)
        names = [name.split(" [")[0] for name in next(rows)]
        for row in rows:
            if abs(float(row[0]) - t) < 1e-9:
                return dict(zip(names, map(float, row)))
    raise AssertionError(f"no row at {t} s in {csv_path}")


def test_the_stacks_keep_a_margin_on_both_sides_of_the_knife_edge(native_ssp, nrm_runs):
    """Every set's label holds with ssp.STACK_ACTIVATION_MARGIN (0.15 %) on
    both sides (mode 3, LumbarInverse): the ten repetitions need at most
    1 - 0.0015 of full activation, and the eleventh at least 1 + 0.0015
    unless the set is lifted for good (persons 4, 6, 7, 9: then it needs no
    more than the first ten).  At the simulated 10-RM itself the tenth needs
    0.9997-0.99996. (Read at 40 s and 44 s of the package's run.)"""
    margin = ssp.STACK_ACTIVATION_MARGIN
    assert margin == 0.0015
    for stem in ssp.read_package(native_ssp["LumbarInverse"]).parameter_sets:
        _, path = nrm_runs("native", "LumbarInverse", stem)
        ten, eleven = _at(path, 40.0), _at(path, 44.0)
        assert ten["trunk.valid"] == 1 and ten["trunk.reps"] == 10, stem
        assert 0.94 < ten["trunk.a_peak"] <= 1.0 - margin, (stem, ten["trunk.a_peak"])
        if stem in ("person4", "person6", "person7", "person9"):
            assert eleven["trunk.reps"] == 11, stem
            assert eleven["trunk.a_peak"] <= 1.0 - margin, (stem, eleven["trunk.a_peak"])
        else:
            assert eleven["trunk.a_peak"] >= 1.0 + margin, (stem, eleven["trunk.a_peak"])


def _engine_finals(request, kind, name, engine, stems, folder):
    """``({set: final values}, step [s])`` of ``engine`` on the ``kind``
    package ``name``, every set in one run of the engine."""
    finals, step = _start_engine(request, kind, name, engine, stems, folder)
    return finals(), step


def _start_engine(request, kind, name, engine, stems, folder):
    """:func:`_engine_finals` with ``finals()`` to wait for: libcosim and
    Ecos run in their own process meanwhile (``nrm ssp run`` here, at once)."""
    if engine in engines.PROBES:
        error = engines.engine_error(*engines.PROBES[engine])
        if error:
            pytest.skip(error)
    path = request.getfixturevalue(KINDS[kind])[name]
    package = ssp.read_package(path)
    if engine == "nrm":
        finals = {stem: request.getfixturevalue("nrm_runs")(kind, name, stem)[0]
                  for stem in stems}
        return (lambda: finals), package.step
    return (engines.STARTERS[engine](path, stems, folder, package.stop_time, package.step),
            package.step)


def _check_labels(name, engine, finals, step):
    """Each set's repetitions and set end are its label in ssp/README.md, and
    the run is valid and ended as the label says."""
    table = labels()
    got = {stem: engines.set_result(name, final) for stem, final in finals.items()}
    print(f"\n{name} in {engine}: " + ", ".join(
        f"{s} {n} reps" + (f" to {e:.3f} s" if e is not None else "") for s, (n, e) in got.items()))
    for stem, final in finals.items():
        _, reps, end = table[stem]
        assert all(v is True for k, v in final.items() if k.endswith(".valid")), (stem, final)
        n, t_end = got[stem]
        assert n == reps, (stem, n, reps)
        if end is None:
            assert t_end is None, (stem, t_end)
        else:
            # The label is rounded to 0.01 s: within one communication step.
            assert t_end is not None and abs(t_end - end) <= step, (stem, t_end, end)
        if name == "LumbarTraining":
            # Over: the controller ended it on a failing repetition (cause 1),
            # the trunk never exhausted; through: neither.
            assert final["controller.stop_cause"] == (0 if end is None else 1), (stem, final)
            assert final["trunk.exhausted"] is False, (stem, final)


def _check_like_nrm(name, finals, ours):
    """The engine's run of each set is ``nrm ssp run``'s on the same package:
    the same repetitions (trunk and controller), flags and validity, and the
    same set end. LumbarInverse: a constant load, the same numbers to 1e-9
    relative. LumbarTraining: the engines hand the outputs over after all
    FMUs stepped, our master in the order of the feedthrough; the controller
    takes the measured motion in fmi2DoStep only, so the set ends within a
    tenth of a step (see tests/test_ssp_libcosim.py)."""
    for stem, theirs in finals.items():
        for key, value in theirs.items():
            if isinstance(value, (bool, int)):
                assert value == ours[stem][key], (stem, key, value, ours[stem][key])
        if name == "LumbarInverse":
            assert theirs["trunk.t_exhausted"] == pytest.approx(
                ours[stem]["trunk.t_exhausted"], rel=1e-9), stem
            assert theirs["trunk.fit"] == pytest.approx(ours[stem]["trunk.fit"], rel=1e-9), stem
        else:
            assert abs(theirs["controller.t_over"] - ours[stem]["controller.t_over"]) < 1e-3, \
                (stem, theirs["controller.t_over"], ours[stem]["controller.t_over"])
            assert abs(theirs["trunk.fit"] - ours[stem]["trunk.fit"]) < 1e-6, stem


ENGINES = ["nrm", "libcosim", "ecos"]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("name", ["LumbarTraining", "LumbarInverse"])
def test_every_set_gives_its_label_in_every_engine(request, name, engine, tmp_path):
    """The native packages, every set, in one process per engine: the label,
    and libcosim's and Ecos's runs equal to ``nrm ssp run``'s."""
    stems = sorted(labels())
    pending, step = _start_engine(request, "native", name, engine, stems, tmp_path)
    if engine != "nrm":    # our reference made while the engine runs
        ours = _engine_finals(request, "native", name, "nrm", stems, tmp_path)[0]
    finals = pending()
    _check_labels(name, engine, finals, step)
    if engine != "nrm":
        _check_like_nrm(name, finals, ours)


@pytest.mark.parametrize("engine", ENGINES)
def test_the_python_fmus_give_the_default_sets_label_in_every_engine(request, engine, tmp_path):
    """LumbarTraining over the three Python FMUs, its default set: the label
    in every engine, and libcosim and Ecos as ``nrm ssp run`` on it."""
    pending, step = _start_engine(request, "python", "LumbarTraining", engine, ["default"],
                                  tmp_path)
    if engine != "nrm":    # our reference made while the engine runs
        ours = _engine_finals(request, "python", "LumbarTraining", "nrm", ["default"],
                              tmp_path)[0]
    finals = pending()
    _check_labels("LumbarTraining", engine, finals, step)
    if engine != "nrm":
        _check_like_nrm("LumbarTraining", finals, ours)
