"""SSP 1.0 packages (ssp/make_ssp.py) and ``nrm ssp`` (nrm.experiments.ssp).

The packages are built from the session's FMU builds (conftest) into a
temporary folder, as ``python ssp/make_ssp.py`` builds them into dist/.
"""

import contextlib
import io
import json
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from nrm.experiments import ssp
from nrm.frontends.cli import main
from nrm.frontends.paper import TABLE1, subject_for_row
from nrm.subject import PERSON2

import ssp_packages as sp
from ssp_cli_support import (cli, fmu_map, inverse, mvc_csv, packages,  # noqa: F401
                              ssv_text, training, value_of, with_value)

PERSONS = [f"person{i}" for i in range(1, 10)]
SETS = ["default"] + PERSONS
TRAINING_LINKS = {("trainer.M_load", "trunk.M_ext"), ("trunk.phi", "trainer.phi"),
                  ("trunk.omega", "trainer.omega"), ("trunk.alpha", "trainer.alpha"),
                  ("trunk.phi", "controller.phi"), ("trunk.omega", "controller.omega"),
                  ("trainer.M_load", "controller.M_resist"), ("controller.a", "trunk.a")}
INVERSE_LINKS = {("trainer.M_load", "trunk.M_ext"), ("trunk.phi", "trainer.phi"),
                 ("trunk.omega", "trainer.omega"), ("trunk.alpha", "trainer.alpha")}


@pytest.fixture(scope="module")
def training_48s(training, tmp_path_factory):
    """``nrm ssp run`` of the training package to 48 s at the package's own
    step (10 ms), ``--json``: ``(exit code, summary, stderr)``; the same run
    two tests read."""
    out, err = io.StringIO(), io.StringIO()
    csv_path = tmp_path_factory.mktemp("training48") / "t.csv"
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["ssp", "run", str(training), "--stop-time", "48", "-o", str(csv_path),
                     "--json"])
    return code, json.loads(out.getvalue()) if code == 0 else None, err.getvalue()


# --- the packages ---------------------------------------------------------------------

def test_every_package_validates_against_the_ssp_schemas_fmpy_ships(packages):
    from fmpy.ssp.ssd import read_ssd, read_ssv
    schema_dir = Path(ssp.schema_path()).parent
    assert (schema_dir / "SystemStructureDescription.xsd").is_file()
    ssd_schema = etree.XMLSchema(file=str(schema_dir / "SystemStructureDescription.xsd"))
    ssv_schema = etree.XMLSchema(file=str(schema_dir / "SystemStructureParameterValues.xsd"))
    for name, path in packages.items():
        ssd = read_ssd(str(path), validate=True)   # also reads and validates the bound .ssv
        assert ssd.name == name and ssd.version == "1.0"
        files = sp.entries(path)
        assert ssd_schema.validate(etree.fromstring(files["SystemStructure.ssd"]))
        stems = sorted(Path(n).stem for n in files if n.endswith(".ssv"))
        assert stems == sorted(SETS)
        for stem in stems:
            read_ssv(str(path), resource=f"resources/{stem}.ssv", validate=True)
            assert ssv_schema.validate(etree.fromstring(files[f"resources/{stem}.ssv"]))


def test_fmpys_validation_rejects_a_schema_violation(training, tmp_path):
    """The check above can fail: a Connector without its required kind."""
    from fmpy.ssp.ssd import read_ssd
    bad = sp.edited(training, tmp_path / "bad.ssp",
                    ssd=lambda t: t.replace('name="phi" kind="output"', 'name="phi"', 1))
    with pytest.raises(Exception, match="kind"):
        read_ssd(str(bad), validate=True)


def test_packages_keep_to_the_engine_subset(packages, fmu_map):
    """The subset common engines accept, checked here on the XML directly
    (independently of nrm's reader)."""
    from fmpy import read_model_description
    ns = ssp.NS
    md = {m: {v.name: v for v in read_model_description(str(p)).modelVariables}
          for m, p in fmu_map.items()}
    for name, path in packages.items():
        files = sp.entries(path)
        assert "SystemStructure.ssd" in files                                     # root file
        root = etree.fromstring(files["SystemStructure.ssd"])
        assert root.get("version") == "1.0"
        for el in root.iter():                                                    # prefixes
            uri = etree.QName(el).namespace
            if uri in ssp.PREFIX_OF:
                assert el.prefix == ssp.PREFIX_OF[uri], el.tag
        components = root.findall("ssd:System/ssd:Elements/*", ns)
        assert all(c.tag == f"{{{ns['ssd']}}}Component" for c in components)
        variables, set_names, units = {}, set(), {}
        for c in components:
            model = Path(c.get("source")).stem
            variables[c.get("name")] = md[model]
            assert f"resources/{model}.fmu" == c.get("source") and c.get("source") in files
            for k in c.iterfind("ssd:Connectors/ssd:Connector", ns):
                types = [t for t in k if etree.QName(t).namespace == ns["ssc"]]
                assert len(types) == 1, k.get("name")                            # a type element
                v = md[model][k.get("name")]                                      # plain FMU name
                assert etree.QName(types[0]).localname == v.type
                assert k.get("kind") == v.causality
                if v.type == "Real":
                    assert types[0].get("unit") == v.unit and v.unit              # SI unit of the FMU
                    units[(c.get("name"), k.get("name"))] = v.unit
            bindings = c.findall("ssd:ParameterBindings/ssd:ParameterBinding", ns)
            sources = [b.get("source") for b in bindings]
            assert sources == ["resources/default.ssv"] + sorted(                # bound first,
                n for n in files if n.endswith(".ssv") and n != "resources/default.ssv")
            assert all(b.get("prefix") is None for b in bindings)                 # no prefix
            ssv = etree.fromstring(files[bindings[0].get("source")])
            set_names.add(ssv.get("name"))
        assert set_names == {"default"}                                           # one set name
        for conn in root.iterfind("ssd:System/ssd:Connections/ssd:Connection", ns):
            a = (conn.get("startElement"), conn.get("startConnector"))
            b = (conn.get("endElement"), conn.get("endConnector"))
            assert variables[a[0]][a[1]].causality == "output"
            assert variables[b[0]][b[1]].causality == "input"
            if units[a] != units[b]:
                assert conn.find("ssc:LinearTransformation", ns) is not None
        for stem in SETS:                                                         # exact types
            ssv = etree.fromstring(files[f"resources/{stem}.ssv"])
            assert ssv.get("version") == "1.0" and ssv.prefix == "ssv"
            for p in ssv.iterfind("ssv:Parameters/ssv:Parameter", ns):
                t = p[0]
                kind = etree.QName(t).localname
                have = [vs[p.get("name")] for vs in variables.values() if p.get("name") in vs]
                assert have, p.get("name")
                for v in have:
                    assert v.type == kind, (stem, p.get("name"))
                    assert v.causality in ("parameter", "input")
                    if kind == "Real":
                        assert t.get("unit") == v.unit
        assert root.find("ssd:DefaultExperiment", ns) is not None


def test_package_contents(training, inverse):
    t = ssp.read_package(training)
    i = ssp.read_package(inverse)
    assert {c: x.source for c, x in t.components.items()} == {
        "trunk": "resources/LumbarExtensor.fmu", "trainer": "resources/TrainerDevice.fmu",
        "controller": "resources/ActivationController.fmu"}
    assert list(i.components) == ["trunk", "trainer"]
    assert {(".".join(x.src), ".".join(x.dst)) for x in t.links} == TRAINING_LINKS
    assert {(".".join(x.src), ".".join(x.dst)) for x in i.links} == INVERSE_LINKS
    for p in (t, i):
        assert (p.start_time, p.stop_time, p.step) == (0.0, 60.0, 0.01)
        assert p.bound == "resources/default.ssv"
        assert sorted(p.parameter_sets) == sorted(SETS)
        for stem in SETS:
            q = p.parameter_sets[stem].parameters
            assert q["r0"].value == pytest.approx(0.22 * q["h_S"].value, rel=1e-15)
            assert q["m"].value == 0.0
            assert q["stack_inertia"].value is False and q["F_coulomb"].value == 0.0
    assert t.default_set.parameters["mode"].value == 1
    assert i.default_set.parameters["mode"].value == 3
    assert t.default_set.parameters["stop"].value == 1 and "stop" not in i.default_set.parameters


def test_parameter_sets_are_nrm_papers_subjects_between_their_10rm_and_11rm(inverse, session):
    """The stack: the midpoint of the simulated 10-RM and 11-RM where they
    differ by more than 2 ssp.STACK_MARGIN (0.2 %) of the 10-RM, else the
    10-RM less 0.5 %, rounded down to 0.01 kg."""
    from nrm.experiments.repetition_maximum import simulated_nrm
    sets = ssp.read_package(inverse).parameter_sets
    rows = [(f"person{r[0]}", subject_for_row(r)) for r in TABLE1] + [("default", PERSON2)]
    assert ssp.STACK_MARGIN == 0.002 and ssp.STACK_MARGIN_SETTLED == 0.005
    for stem, subject in rows:
        q = sets[stem].parameters
        for name in ("M_max", "T_fat", "fit_min", "T_s", "T_rec", "Theta"):
            assert q[name].value == subject.fmu_parameters()[name], (stem, name)
        assert q["h_S"].value == subject.shoulder_height and q["m_P"].value == 60.0
        m10 = simulated_nrm(subject, 10, session=session).load_kg
        m11 = simulated_nrm(subject, 11, session=session).load_kg
        split = m10 - m11 > 0.004 * m10
        target = (m10 + m11) / 2 if split else m10 * 0.995
        assert q["m_stack"].value == math.floor(target * 100 + 1e-9) / 100, stem
        assert q["m_stack"].value < m10, stem
        assert split == (stem not in ("person4", "person6", "person7", "person9")), stem
        if split:
            assert m11 < q["m_stack"].value, stem


def test_two_builds_are_byte_identical(tmp_path, fmu_map, packages):
    again = sp.build(tmp_path / "again", fmu_map)
    for name, path in packages.items():
        assert again[name].read_bytes() == path.read_bytes(), name
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
        assert [i.filename for i in infos] == sorted(i.filename for i in infos)
        assert {i.date_time for i in infos} == {(1980, 1, 1, 0, 0, 0)}
    assert sorted(p.name for p in (tmp_path / "again").iterdir()) == [
        "LumbarInverse.ssp", "LumbarTraining.ssp"]   # no temporary files left


def test_a_failed_build_leaves_nothing(tmp_path, fmu_map):
    broken = dict(fmu_map, TrainerDevice=tmp_path / "missing" / "TrainerDevice.fmu")
    with pytest.raises(ssp.SspError, match="TrainerDevice.fmu is missing"):
        sp.build(tmp_path / "out", broken, names=("LumbarInverse",))
    assert list((tmp_path / "out").iterdir()) == []
    # Written, then refused by the check: the temporary archive goes, nothing else.
    wrong = ssp.Layout("Wrong", "test: rad into rad/s", ssp.INVERSE.components,
                       (("trunk", "phi", "trainer", "omega"),), fixed=ssp.INVERSE.fixed)
    (tmp_path / "out" / "Wrong.ssp").write_bytes(b"an older package")
    with pytest.raises(ssp.SspError, match="units rad -> rad/s differ"):
        sp.make_ssp().build_package(wrong, fmu_map, tmp_path / "out" / "Wrong.ssp")
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["Wrong.ssp"]
    assert (tmp_path / "out" / "Wrong.ssp").read_bytes() == b"an older package"


# --- nrm ssp run ----------------------------------------------------------------------

def test_inverse_package_gives_the_stand_alone_trunks_answer(inverse, session, capsys, tmp_path):
    """The trainer is ideal (no friction, no inertia, a round cam): LumbarInverse
    with the default set gives the same repetitions and exhaustion time as
    LumbarExtensor alone with its own load m = m_stack."""
    code, out, err = cli(capsys, "ssp", "run", inverse, "-o", tmp_path / "r.csv", "--json")
    assert code == 0, err
    final = json.loads(out)["final"]
    m_stack = ssp.read_package(inverse).default_set.parameters["m_stack"].value
    alone = session.final(dict(PERSON2.fmu_parameters(), mode=3), 60.0,
                          ["reps", "t_exhausted", "a_peak", "fit"], inputs={"m": m_stack})
    assert alone["reps"] == 10 and 42.0 < alone["t_exhausted"] < 44.0   # between the 10- and 11-RM
    assert final["trunk.reps"] == alone["reps"]
    assert final["trunk.t_exhausted"] == pytest.approx(alone["t_exhausted"], rel=1e-12)
    assert final["trunk.a_peak"] == pytest.approx(alone["a_peak"], rel=1e-12)
    assert final["trunk.fit"] == pytest.approx(alone["fit"], rel=1e-12)
    assert final["trainer.M_load"] == pytest.approx(0.22 * 0.68 * m_stack * 9.81, rel=1e-14)


def test_training_package_runs_the_closed_loop(training, capsys, tmp_path):
    code, out, err = cli(capsys, "ssp", "run", training, "-o", tmp_path / "t.csv", "--json")
    assert code == 0, err
    s = json.loads(out)
    f = s["final"]
    assert (s["rows"], s["outputs"], s["parameter_set"]) == (6001, 35, "resources/default.ssv")
    # The stack lies between person 2's 10-RM and 11-RM: the controller saturates
    # during the 11th repetition (ssp/README.md's table).
    assert f["controller.set_over"] is True and f["controller.stop_cause"] == 1
    assert f["controller.reps"] == 10 and f["trunk.reps"] == 10
    assert 42.0 < f["controller.t_over"] < 44.0
    assert f["trunk.valid"] and f["trainer.valid"] and f["controller.valid"]


def test_csv_has_time_and_every_output_connector_with_units(inverse, tmp_path, capsys):
    out = tmp_path / "r.csv"
    code, _, err = cli(capsys, "ssp", "run", inverse, "--stop-time", "2", "--step", "0.5",
                       "-o", out)
    assert code == 0, err
    lines = out.read_text().splitlines()
    header = lines[0].split(",")
    pkg = ssp.read_package(inverse)
    expected = ["time [s]"] + [
        f"{c}.{k} [{pkg.connector((c, k)).unit or '1'}]" for c, k in pkg.outputs()]
    assert header == expected
    assert "trunk.phi [rad]" in header and "trainer.M_load [N.m]" in header
    assert "trunk.reps [1]" in header and "trunk.exhausted [1]" in header
    assert [float(r.split(",")[0]) for r in lines[1:]] == [0.0, 0.5, 1.0, 1.5, 2.0]
    row = dict(zip(header, lines[-1].split(",")))
    assert row["trunk.exhausted [1]"] == "0" and row["trunk.valid [1]"] == "1"
    assert row["trunk.reps [1]"] == "0"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv"]


def test_parameter_set_selection(inverse, tmp_path, capsys):
    """Each Table 1 person's set: the stack at the person's 10-RM gives at
    least 10 repetitions (exhaustion, if any, after 40 s: person 4's fitness
    settles within a few repetitions, so their 10-RM is lifted for good); the
    load moment is the person's 0.22 h_S m_stack g. The step is coarse: mode 3
    does not depend on it."""
    results = {}
    for stem in PERSONS:
        code, out, err = cli(capsys, "ssp", "run", inverse, "--parameter-set", stem,
                             "--step", "0.1", "-o", tmp_path / f"{stem}.csv", "--json")
        assert code == 0, err
        s = json.loads(out)
        assert s["parameter_set"] == f"resources/{stem}.ssv" and s["parameter_set_name"] == stem
        f = results[stem] = s["final"]
        text = ssv_text(inverse, stem)
        h, m = float(value_of(text, "h_S")), float(value_of(text, "m_stack"))
        assert f["trainer.M_load"] == pytest.approx(0.22 * h * m * 9.81, rel=1e-12)
        assert f["trunk.reps"] >= 10, stem
        assert f["trunk.t_exhausted"] == -1 or f["trunk.t_exhausted"] > 40.0, stem
        assert f["trunk.exhausted"] == (f["trunk.t_exhausted"] > 0)
    assert len({round(f["trunk.a_peak"], 9) for f in results.values()}) == 9
    assert len({round(f["trainer.M_load"], 9) for f in results.values()}) == 9


def test_parameter_set_file_heavier_stack_fewer_repetitions(inverse, tmp_path, capsys):
    heavy = tmp_path / "heavy.ssv"
    text = ssv_text(inverse, "default")
    m = float(value_of(text, "m_stack"))
    heavy.write_text(with_value(text, "m_stack", repr(m + 5.0)))
    code, out, err = cli(capsys, "ssp", "run", inverse, "--parameter-set-file", heavy,
                         "-o", tmp_path / "h.csv", "--json")
    assert code == 0, err
    f = json.loads(out)["final"]
    assert f["trunk.reps"] < 10
    assert f["trainer.M_load"] == pytest.approx(0.1496 * (m + 5.0) * 9.81, rel=1e-12)


def test_select_binds_another_set_with_the_same_result(inverse, tmp_path, capsys):
    code, _, err = cli(capsys, "ssp", "select", inverse, "--parameter-set", "person5",
                       "-o", tmp_path / "p5.ssp")
    assert code == 0, err
    assert ssp.read_package(tmp_path / "p5.ssp").bound == "resources/person5.ssv"
    cli(capsys, "ssp", "run", tmp_path / "p5.ssp", "-o", tmp_path / "a.csv", "--step", "0.1")
    cli(capsys, "ssp", "run", inverse, "--parameter-set", "person5", "-o", tmp_path / "b.csv",
        "--step", "0.1")
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_linear_transformation_path(fmu_map, tmp_path, capsys):
    """A test package: LumbarInverse with a 5:4 lever in the connection
    trainer.M_load -> trunk.M_ext (ssc:LinearTransformation factor 1.25, same
    unit) equals the plain package with a 1.25 times heavier stack."""
    lever = ssp.Layout("LumbarLever", "test: 5:4 lever", ssp.INVERSE.components,
                       (("trainer", "M_load", "trunk", "M_ext", 1.25, 0.0),)
                       + ssp.INVERSE.connections[1:], fixed=ssp.INVERSE.fixed)
    pkg = sp.make_ssp().build_package(lever, fmu_map, tmp_path / "LumbarLever.ssp")
    link = ssp.read_package(pkg).links[0]
    assert (link.factor, link.offset, link.transformed) == (1.25, 0.0, True)
    assert not link.suppress_unit_conversion          # same unit at both ends
    text = ssv_text(pkg, "default")
    m_stack = float(value_of(text, "m_stack"))
    heavier = tmp_path / "heavier.ssv"
    heavier.write_text(with_value(text, "m_stack", repr(1.25 * m_stack)))
    code, out, err = cli(capsys, "ssp", "run", pkg, "--json", "-o", tmp_path / "l.csv")
    assert code == 0, err
    lever_final = json.loads(out)["final"]
    plain = sp.build(tmp_path / "plain", fmu_map, names=("LumbarInverse",))["LumbarInverse"]
    code, out, err = cli(capsys, "ssp", "run", plain, "--parameter-set-file", heavier, "--json",
                         "-o", tmp_path / "p.csv")
    assert code == 0, err
    plain_final = json.loads(out)["final"]
    assert 1.25 * lever_final["trainer.M_load"] == pytest.approx(plain_final["trainer.M_load"],
                                                                 rel=1e-14)
    assert lever_final["trunk.reps"] == plain_final["trunk.reps"] < 10
    assert lever_final["trunk.t_exhausted"] == pytest.approx(plain_final["trunk.t_exhausted"],
                                                             rel=1e-12)
    assert lever_final["trunk.t_exhausted"] > 0


def test_units_that_differ_need_a_transformation_that_suppresses_conversion(inverse, tmp_path,
                                                                             capsys):
    wrong = lambda t: t.replace('startConnector="omega" endElement="trainer"',  # noqa: E731
                                'startConnector="phi" endElement="trainer"', 1)
    cases = {
        "none": (wrong, "units rad -> rad/s differ and the connection has no "
                        "ssc:LinearTransformation"),
        "no_suppress": (lambda t: _with_transformation(wrong(t), False),
                        'set suppressUnitConversion="true"'),
    }
    for label, (edit, message) in cases.items():
        bad = sp.edited(inverse, tmp_path / f"{label}.ssp", ssd=edit)
        code, out, err = cli(capsys, "ssp", "check", bad)
        assert code == 2 and message in err, err
    # rad -> rad/s are of different dimensions: no transformation makes them one.
    ok = sp.edited(inverse, tmp_path / "ok.ssp",
                   ssd=lambda t: _with_transformation(wrong(t), True))
    code, out, err = cli(capsys, "ssp", "check", ok, "--json")
    assert code == 2 and "have different dimensions" in err, err


def _with_transformation(text, suppress):
    old = ('<ssd:Connection startElement="trunk" startConnector="phi" endElement="trainer" '
           'endConnector="omega"/>')
    assert old in text
    attr = ' suppressUnitConversion="true"' if suppress else ""
    return text.replace(old, old[:-2] + f'{attr}><ssc:LinearTransformation factor="2.0"/>'
                        "</ssd:Connection>")


def test_fmpys_simulate_ssp_ignores_bindings_and_the_default_experiment(inverse, capsys,
                                                                        tmp_path):
    """Why nrm runs SSPs with its own master: fmpy applies neither the bound
    parameter set (its trainer keeps the FMU's default stack, 39 kg, not the
    set's) nor the DefaultExperiment (it stops at 1 s)."""
    from fmpy.ssp.simulation import simulate_ssp
    short = simulate_ssp(str(inverse))
    assert short["time"][-1] < 1.0 + 1e-9
    fmpy_m = simulate_ssp(str(inverse), stop_time=2.0, step_size=0.1)["trainer.M_load"][-1]
    code, out, _ = cli(capsys, "ssp", "run", inverse, "--stop-time", "2", "--step", "0.1",
                       "-o", tmp_path / "r.csv", "--json")
    ours = json.loads(out)["final"]["trainer.M_load"]
    m_set = ssp.read_package(inverse).default_set.parameters["m_stack"].value
    assert m_set != 39.0
    assert fmpy_m == pytest.approx(0.1496 * 39.0 * 9.81, rel=1e-12)
    assert ours == pytest.approx(0.1496 * m_set * 9.81, rel=1e-12)


# --- nrm ssp export --------------------------------------------------------------------

def test_export_round_trip_for_a_package(inverse, mvc_csv, tmp_path, capsys):
    from nrm.experiments.mvc import MvcRecording, fit_mvc
    out = tmp_path / "patient.ssv"
    code, text, err = cli(capsys, "ssp", "export", "--mvc", mvc_csv, "--shoulder-height", "0.68",
                          "--body-mass", "60", "--package", inverse, "-o", out, "--json")
    assert code == 0, err
    s = json.loads(text)
    fit = fit_mvc(MvcRecording.from_csv(mvc_csv))
    pset = ssp.read_parameter_set(out.read_bytes(), out.name)
    q = pset.parameters
    assert pset.name == "patient" == s["name"]
    assert (q["M_max"].value, q["T_s"].value, q["fit_min"].value, q["T_fat"].value) == fit.theta
    assert q["T_rec"].value == 10 * fit.T_fat and q["h_S"].value == 0.68
    assert q["r0"].value == pytest.approx(0.22 * 0.68) and q["m_stack"].value == s["m_stack_kg"]
    default = ssp.read_package(inverse).default_set.parameters
    assert {n: p.type for n, p in q.items()} == {n: p.type for n, p in default.items()}
    # The eq. (13) fit of a noise-free MVC is close to person 2 (bias ~0.7 %), so
    # the patient's 10-RM is close to the default stack and lifts it 10 times.
    assert abs(q["m_stack"].value - default["m_stack"].value) < 0.02 * default["m_stack"].value
    code, text, err = cli(capsys, "ssp", "run", inverse, "--parameter-set-file", out,
                          "-o", tmp_path / "r.csv", "--json", "--step", "0.1")
    assert code == 0, err
    run = json.loads(text)
    assert run["parameter_set"] == "patient.ssv" and run["final"]["trunk.reps"] == 10
    assert run["final"]["trainer.M_load"] == pytest.approx(
        0.22 * 0.68 * q["m_stack"].value * 9.81, rel=1e-12)
    # ... and through the package: bound with nrm ssp select, same CSV.
    code, _, err = cli(capsys, "ssp", "select", inverse, "--parameter-set-file", out,
                       "-o", tmp_path / "patient.ssp")
    assert code == 0, err
    cli(capsys, "ssp", "run", tmp_path / "patient.ssp", "-o", tmp_path / "s.csv", "--step", "0.1")
    assert (tmp_path / "s.csv").read_bytes() == (tmp_path / "r.csv").read_bytes()


def test_export_without_a_package_writes_a_training_set(training, inverse, mvc_csv, tmp_path,
                                                       capsys):
    out = tmp_path / "subject.ssv"
    code, text, err = cli(capsys, "ssp", "export", "--mvc", mvc_csv, "--shoulder-height", "0.7",
                          "--body-mass", "75", "--stack-mass", "30", "-o", out, "--json")
    assert code == 0, err
    q = ssp.read_parameter_set(out.read_bytes(), out.name).parameters
    assert q["mode"].value == 1 and q["m_stack"].value == 30.0 and q["m_P"].value == 75.0
    assert q["Theta"].value == pytest.approx(0.26 * 75 * 0.7 ** 2)
    code, text, err = cli(capsys, "ssp", "run", training, "--parameter-set-file", out,
                          "--stop-time", "10", "-o", tmp_path / "t.csv", "--json")
    assert code == 0, err
    assert json.loads(text)["final"]["controller.reps"] == 2
    # A LumbarTraining set names controller parameters LumbarInverse does not have.
    code, _, err = cli(capsys, "ssp", "run", inverse, "--parameter-set-file", out,
                       "-o", tmp_path / "x.csv")
    assert code == 2 and "parameter 'omega_n' matches no variable of trunk, trainer" in err
    assert not (tmp_path / "x.csv").exists()


def test_ssp_results_are_step_consistent(training, training_48s, tmp_path, capsys):
    """The closed loop at 10 ms (the package's step) and 20 ms coupling
    steps: same repetitions, the end of the set within two steps."""
    code, at_10ms, err = training_48s
    assert code == 0, err
    assert at_10ms["step_s"] == 0.01
    code, out, err = cli(capsys, "ssp", "run", training, "--step", "0.02", "--stop-time", "48",
                         "-o", tmp_path / "0.02.csv", "--json")
    assert code == 0, err
    a, b = at_10ms["final"], json.loads(out)["final"]
    assert a["controller.reps"] == b["controller.reps"] == 10
    assert abs(a["controller.t_over"] - b["controller.t_over"]) < 0.02
    assert np.isclose(a["trunk.fit"], b["trunk.fit"], atol=2e-3)


def test_training_starts_on_the_reference_and_ends_as_the_virtual_test(training, fmu_map,
                                                                     training_48s):
    """The closed loop's sets start the trunk on the reference (phi0 = A0,
    omega0 = A1 Omega, as nrm.experiments.virtual_test), so nrm ssp run
    ends the set where the virtual test with the ideal trainer does (within
    two steps)."""
    from nrm.experiments.virtual_test import VirtualBench
    pkg = ssp.read_package(training)
    for stem in SETS:
        q = pkg.parameter_sets[stem].parameters
        assert q["phi0"].value == q["A0"].value, stem
        assert q["omega0"].value == pytest.approx(q["A1"].value * q["Omega"].value,
                                                  rel=1e-15), stem
    code, ours, err = training_48s
    assert code == 0, err
    bench = VirtualBench({"trunk": fmu_map["LumbarExtensor"], "trainer": fmu_map["TrainerDevice"],
                          "controller": fmu_map["ActivationController"]})
    try:
        vt = bench.run(PERSON2, pkg.default_set.parameters["m_stack"].value, step=ours["step_s"])
    finally:
        bench.close()
    assert vt.cause == "saturation" and ours["final"]["controller.set_over"] is True
    assert ours["final"]["controller.reps"] == vt.reps == 10
    assert abs(ours["final"]["controller.t_over"] - vt.t_end) <= 2 * ours["step_s"]


def test_output_must_not_be_the_input_package(packages, tmp_path, capsys):
    """``-o`` naming the package itself would destroy it: refused, untouched."""
    import shutil
    from nrm.frontends.cli import main as cli_main
    copy = tmp_path / "mine.ssp"
    shutil.copy(packages["LumbarInverse"], copy)
    before = copy.read_bytes()
    for argv in (["ssp", "run", str(copy), "-o", str(copy)],
                 ["ssp", "select", str(copy), "--parameter-set", "person2", "-o", str(copy)]):
        assert cli_main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "is the input package" in err[0]
        assert copy.read_bytes() == before

