"""``nrm ssp`` refusing what it cannot run: bad packages, bad requests,
names that would steer files, units that do not match, FMUs missing files,
experiments it cannot run (the packages: tests/ssp_cli_support.py)."""

import math
import re
import zipfile

import pytest

from nrm.experiments import ssp

import ssp_packages as sp
from ssp_cli_support import (cli, fmu_map, inverse, mvc_csv, packages,  # noqa: F401
                              ssv_text, training, value_of, with_value)


# --- bad input --------------------------------------------------------------------------

def _expect_error(capsys, tmp_path, argv, *fragments):
    """Exit 2, one line on stderr holding ``fragments``, the -o file neither
    created nor (if it existed) touched, no temporary file left beside it."""
    out = tmp_path / "out" / "result.csv"
    out.parent.mkdir(exist_ok=True)
    out.write_text("previous result\n")
    code, stdout, err = cli(capsys, *argv, "-o", out)
    assert code == 2, (stdout, err)
    assert err.startswith("nrm: error: ") and err.count("\n") == 1, err
    for f in fragments:
        assert f in err, err
    assert "Traceback" not in err
    assert out.read_text() == "previous result\n"
    assert [p.name for p in out.parent.iterdir()] == ["result.csv"]
    return err


BAD_PACKAGES = {
    "unknown_component": (
        {"ssd": lambda t: t.replace('endElement="trunk" endConnector="M_ext"',
                                    'endElement="trunc" endConnector="M_ext"')},
        ["connection trainer.M_load -> trunc.M_ext", "no component 'trunc'",
         "components: trunk, trainer"]),
    "unknown_connector": (
        {"ssd": lambda t: t.replace('startConnector="omega"', 'startConnector="omegaa"')},
        ["connection trunk.omegaa -> trainer.omega", "no connector 'omegaa'",
         "LumbarExtensor.fmu has no variable 'omegaa'"]),
    "connector_not_in_fmu": (
        {"ssd": lambda t: t.replace('<ssd:Connector name="x_stack"', '<ssd:Connector name="y_stack"')},
        ["connector trainer.y_stack", "TrainerDevice.fmu has no variable 'y_stack'"]),
    "connector_unit_not_the_fmus": (
        {"ssd": lambda t: re.sub(r'(<ssd:Connector name="M_load" kind="output"[^>]*>\s*'
                                 r'<ssc:Real unit=")N\.m', r"\1N", t, count=1)},
        ["connector trunk.M_load has unit 'N', but LumbarExtensor.fmu declares 'N.m'"]),
    "connector_without_type": (
        {"ssd": lambda t: re.sub(r'(<ssd:Connector name="fit" kind="output"[^>]*>)\s*'
                                 r'<ssc:Real unit="1"/>', r"\1", t, count=1)},
        ["connector trunk.fit has no type element"]),
    "unknown_parameter": (
        {"replace": {"resources/default.ssv": lambda t: t.replace('name="M_max"', 'name="M_maxx"')}},
        ["resources/default.ssv: parameter 'M_maxx' matches no variable of trunk, trainer"]),
    "wrong_parameter_type": (
        {"replace": {"resources/default.ssv": lambda t: t.replace(
            '<ssv:Integer value="3"/>', '<ssv:Real value="3.0"/>')}},
        ["resources/default.ssv: parameter 'mode' is ssv:Real, but trunk.mode is Integer",
         "write ssv:Integer"]),
    "boolean_as_integer": (
        {"replace": {"resources/default.ssv": lambda t: re.sub(
            r'(name="stack_inertia">\s*)<ssv:Boolean value="false"/>', r'\1<ssv:Integer value="0"/>',
            t)}},
        ["parameter 'stack_inertia' is ssv:Integer, but trainer.stack_inertia is Boolean"]),
    "parameter_unit": (
        {"replace": {"resources/default.ssv": lambda t: t.replace(
            '<ssv:Real value="6.99" unit="s"/>', '<ssv:Real value="6.99" unit="min"/>')}},
        ["parameter 'T_fat' has unit 'min', but trunk.T_fat is in 's'"]),
    "missing_fmu": (
        {"drop": ["resources/TrainerDevice.fmu"]},
        ["component 'trainer'", "its FMU resources/TrainerDevice.fmu is missing from the package"]),
    "missing_ssv": (
        {"drop": ["resources/default.ssv"]},
        ["ParameterBinding of 'trunk'", "resources/default.ssv is missing from the package"]),
    "malformed_ssd": (
        {"ssd": lambda t: t.replace("</ssd:Elements>", "</ssd:Element>", 1)},
        ["SystemStructure.ssd is not well-formed XML", "line"]),
    "malformed_ssv": (
        {"replace": {"resources/person3.ssv": lambda t: t[:-40]}},
        ["resources/person3.ssv is not well-formed XML"]),
    "schema_violation": (
        {"ssd": lambda t: t.replace('<ssd:DefaultExperiment startTime="0.0"',
                                    '<ssd:DefaultExperiment startTime="zero"', 1)},
        ["SystemStructure.ssd does not validate against the SSP 1.0 schema", "startTime"]),
    "version": (
        {"ssd": lambda t: t.replace('version="1.0" name="LumbarInverse"',
                                    'version="1.0-beta" name="LumbarInverse"', 1)},
        ["SystemStructure.ssd", "1.0-beta"]),
    "two_bindings": (
        {"ssd": lambda t: t.replace(
            '<ssd:ParameterBinding source="resources/default.ssv"/>',
            '<ssd:ParameterBinding source="resources/default.ssv"/>'
            '<ssd:ParameterBinding source="resources/person2.ssv"/>', 1)},
        ["ParameterBindings name different files",
         "trunk -> resources/default.ssv, resources/person2.ssv, resources/person1.ssv"]),
    "different_sets": (
        {"ssd": lambda t: t[::-1].replace('"vss.tluafed/secruoser"=ecruos',
                                          '"vss.2nosrep/secruoser"=ecruos', 1)[::-1]},
        ["ParameterBindings name different files", "trunk -> resources/default.ssv",
         "trainer -> resources/person2.ssv"]),
    "prefix": (
        {"ssd": lambda t: t.replace('<ssd:ParameterBinding source=',
                                    '<ssd:ParameterBinding prefix="trunk." source=', 1)},
        ["ParameterBinding of 'trunk'", "prefix='trunk.'", "plain FMU variable names"]),
    "namespace_prefix": (
        {"ssd": lambda t: t.replace('xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"',
                                    'xmlns:c="http://ssp-standard.org/SSP1/SystemStructureCommon"'
                                    ).replace("ssc:", "c:")},
        ["must use the prefix ssc:"]),
    "root_file": (
        {"drop": ["SystemStructure.ssd"],
         "add": {"LumbarInverse.ssd": b"<x/>"}},
        ["no SystemStructure.ssd at the root", "LumbarInverse.ssd"]),
}


@pytest.mark.parametrize("case", sorted(BAD_PACKAGES))
def test_bad_package(case, inverse, tmp_path, capsys):
    edits, fragments = BAD_PACKAGES[case]
    bad = sp.edited(inverse, tmp_path / "bad.ssp", **edits)
    err = _expect_error(capsys, tmp_path, ["ssp", "run", bad], "bad.ssp", *fragments)
    code, _, err2 = cli(capsys, "ssp", "check", bad)
    assert code == 2 and err2 == err


def test_not_a_zip(tmp_path, capsys):
    bad = tmp_path / "notes.ssp"
    bad.write_text("<ssd:SystemStructureDescription/>")
    _expect_error(capsys, tmp_path, ["ssp", "run", bad], "notes.ssp is not an SSP package: "
                                                        "not a zip archive")
    _expect_error(capsys, tmp_path, ["ssp", "run", tmp_path / "nowhere.ssp"], "no such file")


def test_bad_requests(inverse, training, tmp_path, capsys):
    _expect_error(capsys, tmp_path, ["ssp", "run", inverse, "--parameter-set", "person10"],
                  "LumbarInverse.ssp has no parameter set 'person10'; it has default, person1")
    _expect_error(capsys, tmp_path, ["ssp", "run", inverse, "--stop-time", "1", "--step", "0.3"],
                  "must be a whole multiple of the step 0.3 s")
    _expect_error(capsys, tmp_path, ["ssp", "run", inverse, "--parameter-set-file",
                                     tmp_path / "none.ssv"], "parameter set file", "none.ssv")
    partial = tmp_path / "partial.ssv"
    partial.write_text(re.sub(r'\s*<ssv:Parameter name="m_stack">\s*<ssv:Real[^>]*>\s*'
                              r'</ssv:Parameter>', "", ssv_text(inverse, "default")))
    _expect_error(capsys, tmp_path, ["ssp", "run", inverse, "--parameter-set-file", partial],
                  "partial.ssv does not set m_stack, which the package's resources/default.ssv "
                  "sets")


def test_a_value_the_fmu_rejects_names_the_component(inverse, tmp_path, capsys):
    """Within every declared range, but rejected by the FMU at initialization:
    the message names the package, the parameter set (by its stem, once) and
    the component."""
    bad = tmp_path / "bad.ssv"
    bad.write_text(with_value(ssv_text(inverse, "default"), "phi_min", "1.0"))
    err = _expect_error(capsys, tmp_path, ["ssp", "run", inverse, "--parameter-set-file", bad],
                        "LumbarInverse.ssp with parameter set 'bad': trunk:",
                        "phi_min = 1.0 rad must be below phi_max")
    assert err.count(".ssp") == 1 and "bad.ssv" not in err
    code, _, err = cli(capsys, "ssp", "run", inverse, "--parameter-set", "person3",
                       "--stop-time", "0.1", "-o", tmp_path / "p3.csv")
    assert code == 0, err


def test_values_outside_the_fmus_declared_range(inverse, tmp_path, capsys):
    bad = tmp_path / "bad.ssv"
    bad.write_text(with_value(ssv_text(inverse, "default"), "fit_min", "1.5"))
    _expect_error(capsys, tmp_path, ["ssp", "run", inverse, "--parameter-set-file", bad],
                  "bad.ssv: parameter 'fit_min': trunk.fit_min = 1.5 is outside the range",
                  "(0, 1) its FMU declares")
    in_package = sp.edited(inverse, tmp_path / "range.ssp", replace={
        "resources/person4.ssv": lambda t: with_value(t, "m_stack", "600.0")})
    code, _, err = cli(capsys, "ssp", "check", in_package)
    assert code == 2 and "resources/person4.ssv: parameter 'm_stack': trainer.m_stack = " \
        "600.0 is outside the range [0, 500]" in err, err


def test_export_errors(inverse, mvc_csv, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    code, _, err = cli(capsys, "ssp", "export", "--mvc", mvc_csv, "--shoulder-height", "0.68",
                       "--body-mass", "60", "-o", out / "subject.txt")
    assert code == 2 and "must end in .ssv" in err
    code, _, err = cli(capsys, "ssp", "export", "--mvc", mvc_csv, "--shoulder-height", "0.68",
                       "--body-mass", "60", "--package", tmp_path / "none.ssp",
                       "-o", out / "s.ssv")
    assert code == 2 and "none.ssp: no such file" in err
    code, _, err = cli(capsys, "ssp", "export", "--mvc", mvc_csv, "--shoulder-height", "0.68",
                       "--body-mass", "60", "-o", tmp_path / "nowhere" / "s.ssv")
    assert code == 2 and "folder" in err and "does not exist" in err and err.count("\n") == 1
    assert list(out.iterdir()) == []


# --- review findings: names, FMU files, units, experiment, outputs, start state ------

def _renamed(text, old, new):
    """SSD text with component ``old`` renamed to ``new`` (element and connections)."""
    return (text.replace(f'<ssd:Component name="{old}"', f'<ssd:Component name="{new}"')
            .replace(f'Element="{old}"', f'Element="{new}"'))


@pytest.mark.parametrize("name", ["../../x", "a/b", "a\\b", ".."])
def test_component_names_must_be_plain(name, inverse, tmp_path, capsys):
    """A component name must not steer files: it is refused by the check (and
    run_package names its temporary FMUs by index)."""
    escaped = name.replace("\\", "\\\\")
    bad = sp.edited(inverse, tmp_path / "bad.ssp", ssd=lambda t: _renamed(t, "trainer", name))
    err = _expect_error(capsys, tmp_path, ["ssp", "run", bad], "bad.ssp",
                        f"component name '{escaped}' is not a plain name")
    assert "Errno" not in err
    code, _, err2 = cli(capsys, "ssp", "check", bad)
    assert code == 2 and err2 == err


def test_component_names_must_be_unique(inverse, tmp_path, capsys):
    bad = sp.edited(inverse, tmp_path / "bad.ssp", ssd=lambda t: _renamed(t, "trainer", "trunk"))
    _expect_error(capsys, tmp_path, ["ssp", "run", bad], "bad.ssp",
                  "two components named 'trunk'")


def _fmu_without(data, entry):
    import io
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as z, zipfile.ZipFile(out, "w") as w:
        assert entry in z.namelist()
        for i in z.infolist():
            if i.filename != entry:
                w.writestr(i, z.read(i))
    return out.getvalue()


@pytest.fixture(scope="module")
def python_inverse(python_ssp):
    """The inverse package over the Python FMUs (whose model is in resources/)."""
    return python_ssp["LumbarInverse"]


@pytest.mark.parametrize("kind, entry", [("native", "binaries/linux64/TrainerDevice.so"),
                                         ("python", "binaries/linux64/TrainerDevice.so"),
                                         ("python", "resources/nrm_trainer_physics.py"),
                                         ("python", "resources/nrm_trainer_device.py")])
def test_an_fmu_missing_a_file_it_needs_fails_the_check(kind, entry, request, tmp_path, capsys):
    """A package whose FMU lacks its binary, or (the Python FMU) one of the
    model's modules, fails the check, naming the component and the entry."""
    import sys
    if entry.startswith("binaries/") and sys.platform != "linux":
        pytest.skip("the linux64 binary is required on Linux only")
    inverse = request.getfixturevalue("inverse" if kind == "native" else "python_inverse")
    fmu = _fmu_without(sp.entries(inverse)["resources/TrainerDevice.fmu"], entry)
    bad = sp.edited(inverse, tmp_path / "bad.ssp", add={"resources/TrainerDevice.fmu": fmu})
    code, _, err = cli(capsys, "ssp", "check", bad)
    assert code == 2 and "component 'trainer'" in err and \
        f"TrainerDevice.fmu lacks {entry}" in err, err


def test_system_names_the_component_it_cannot_load(tmp_path):
    from nrm.experiments.cosim import System
    broken = tmp_path / "broken.fmu"
    broken.write_bytes(b"not an FMU")
    with pytest.raises(Exception, match="component 'trainer'"):
        System({"trainer": broken}, [])


def test_ssd_units_must_match_the_fmus_definitions(inverse, tmp_path, capsys):
    bad = sp.edited(inverse, tmp_path / "bad.ssp", ssd=lambda t: t.replace(
        '<ssc:BaseUnit kg="1" m="2" s="-2"/>', '<ssc:BaseUnit kg="1" m="2" s="-2" factor="2"/>',
        1))
    _expect_error(capsys, tmp_path, ["ssp", "run", bad], "unit 'N.m' is kg.m2.s-2 (factor 2.0",
                  "defines it as kg.m2.s-2 (factor 1.0, offset 0.0)")
    bad = sp.edited(inverse, tmp_path / "dim.ssp", ssd=lambda t: t.replace(
        '<ssc:Unit name="s">\n      <ssc:BaseUnit s="1"/>',
        '<ssc:Unit name="s">\n      <ssc:BaseUnit m="1"/>', 1))
    _expect_error(capsys, tmp_path, ["ssp", "run", bad], "unit 's' is m (factor 1.0",
                  "defines it as s (factor 1.0")


def test_ssv_units_must_match_the_package_and_fmus(inverse, tmp_path, capsys):
    minutes = tmp_path / "minutes.ssv"
    minutes.write_text(ssv_text(inverse, "default").replace(
        '<ssc:BaseUnit s="1"/>', '<ssc:BaseUnit s="1" factor="60"/>', 1))
    assert minutes.read_text() != ssv_text(inverse, "default")
    _expect_error(capsys, tmp_path, ["ssp", "run", inverse, "--parameter-set-file", minutes],
                  "minutes.ssv: unit 's' is s (factor 60.0",
                  "SystemStructure.ssd defines it as s (factor 1.0")


def test_linear_transformations_across_units():
    units = {"rad": {"rad": 1, "factor": 1.0, "offset": 0.0},
             "deg": {"rad": 1, "factor": math.pi / 180, "offset": 0.0},
             "rad/s": {"rad": 1, "s": -1, "factor": 1.0, "offset": 0.0},
             "K": {"K": 1, "factor": 1.0, "offset": 0.0},
             "degC": {"K": 1, "factor": 1.0, "offset": 273.15}}
    check = ssp.check_transformation
    check("c", "deg", "rad", units, math.pi / 180, 0.0)          # a foreign package: right
    check("c", "degC", "K", units, 1.0, 273.15)
    check("c", "rad", "rad", units, 1.25, 0.0)                   # a lever within one unit
    with pytest.raises(ssp.SspError, match=r"deg -> rad needs factor 0.0174"):
        check("c", "deg", "rad", units, 1.0, 0.0)
    with pytest.raises(ssp.SspError, match="needs factor 1.0 and offset 273.15"):
        check("c", "degC", "K", units, 1.0, 0.0)
    with pytest.raises(ssp.SspError, match="different dimensions"):
        check("c", "rad", "rad/s", units, 2.0, 0.0)
    for f, o in ((math.inf, 0.0), (1.0, math.nan)):
        with pytest.raises(ssp.SspError, match="must be finite"):
            check("c", "rad", "rad", units, f, o)


def test_a_non_finite_transformation_fails_the_check(inverse, tmp_path, capsys):
    text = ('<ssd:Connection startElement="trainer" startConnector="M_load" endElement="trunk" '
            'endConnector="M_ext"/>')
    bad = sp.edited(inverse, tmp_path / "bad.ssp", ssd=lambda t: t.replace(
        text, text[:-2] + '><ssc:LinearTransformation factor="INF"/></ssd:Connection>', 1))
    assert "INF" in sp.entries(bad)["SystemStructure.ssd"].decode()
    _expect_error(capsys, tmp_path, ["ssp", "run", bad],
                  "connection trainer.M_load -> trunk.M_ext", "factor inf", "must be finite")


def test_the_packages_we_build_refuse_non_si_units(fmu_map, tmp_path, monkeypatch):
    real = ssp.fmu_units

    def with_minutes(md):
        return dict(real(md), min={"s": 1, "factor": 60.0, "offset": 0.0})
    monkeypatch.setattr(ssp, "fmu_units", with_minutes)
    with pytest.raises(ssp.SspError, match="unit 'min' is s .factor 60.0.*not an SI unit"):
        sp.make_ssp().ssd_xml(ssp.INVERSE, ssp.model_descriptions(ssp.INVERSE, fmu_map),
                              "default")


@pytest.mark.parametrize("edit, fragment", [
    (('startTime="0.0" stopTime="60.0"', 'startTime="-1.0" stopTime="60.0"'),
     "startTime = -1.0 s must be finite and >= 0"),
    (('startTime="0.0" stopTime="60.0"', 'startTime="0.0" stopTime="INF"'),
     "stopTime = inf s must be finite"),
    (('startTime="0.0" stopTime="60.0"', 'startTime="0.0" stopTime="-5.0"'),
     "stopTime = -5.0 s must be finite and after the startTime 0 s"),
    (('baseStepSize="0.01"', 'baseStepSize="1e-09"'), "6e+10 steps, more than 1e+07"),
])
def test_default_experiment_must_be_runnable(edit, fragment, inverse, tmp_path, capsys):
    bad = sp.edited(inverse, tmp_path / "bad.ssp", ssd=lambda t: t.replace(*edit, 1))
    assert edit[1] in sp.entries(bad)["SystemStructure.ssd"].decode()
    err = _expect_error(capsys, tmp_path, ["ssp", "run", bad], "DefaultExperiment", fragment)
    code, _, err2 = cli(capsys, "ssp", "check", bad)
    assert code == 2 and err2 == err


def test_a_run_of_too_many_steps_is_refused(inverse, tmp_path, capsys):
    _expect_error(capsys, tmp_path, ["ssp", "run", inverse, "--stop-time", "3000",
                                     "--step", "0.001"],
                  "3e+06 steps; allowed: at most 12000 (ssp_steps)")


def test_run_checks_the_output_path_first(inverse, tmp_path, capsys):
    folder = tmp_path / "result.csv"
    folder.mkdir()
    code, out, err = cli(capsys, "ssp", "run", inverse, "-o", folder)
    assert code == 2 and "it is a folder" in err and err.count("\n") == 1, err
    assert list(folder.iterdir()) == []
    code, out, err = cli(capsys, "ssp", "run", inverse, "-o", tmp_path / "none" / "r.csv")
    assert code == 2 and "does not exist" in err


def test_export_stack_mass_respects_the_trainers_range(inverse, mvc_csv, tmp_path, capsys):
    for package in ((), ("--package", inverse)):
        code, _, err = cli(capsys, "ssp", "export", "--mvc", mvc_csv, "--shoulder-height",
                           "0.68", "--body-mass", "60", "--stack-mass", "600", *package,
                           "-o", tmp_path / "s.ssv")
        # the option takes the TrainerDevice's m_stack range from the table
        assert code == 2 and "--stack-mass: 600 is out of range; allowed: [0, 500] kg" in err
        assert not (tmp_path / "s.ssv").exists()
