"""FMI 3.0 and Model Exchange builds of the native (C) FMUs.

``python build_fmu.py --native`` writes, besides the FMI 2.0 co-simulation
FMUs of :mod:`nrm.fmi.native_build`:

* ``fmi3/<Model>.fmu``: FMI 3.0 co-simulation, the same C model compiled
  with the second API file ``fmu_src/native/fmi3_api.c``; its
  modelDescription.xml is the FMI 2.0 one translated (same names, value
  references, causality, variability, units, ranges, start values,
  dependencies, documentation; Real -> Float64, Integer -> Int32);
* ``me/<Model>.fmu`` (FMI 2.0) and ``fmi3/me/<Model>.fmu`` (FMI 3.0): Model
  Exchange, for the models with a Model Exchange side
  (``fmu_src/<model>/me/*.c``, :data:`ME_MODELS`): the same variables plus
  the derivatives of the continuous states (and, in FMI 3.0, one local
  variable per event indicator).

Model Exchange FMUs are separate files, not a second interface of the
co-simulation ones: the co-simulation FMUs keep exactly the description of
their Python twins (which the SSP packages and the equality tests rest
on), while Model Exchange declares extra variables (the derivatives, the
event indicators) whose meaning and dependencies differ (outputs depend
directly on the inputs there). The Model Exchange FMUs have their own
GUID (instantiation token), derived from the co-simulation one.

The state and event-indicator tables below are the one place they are
named: the C side reads them from the generated ``nrm_me_vars.h``.
"""

import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from nrm.fmi import build as _build
from nrm.fmi import native_build as _nb

SOURCE_DIR = _build.SOURCE_DIR
FMI3_SOURCES = (*_nb.BASE_SOURCES, "native/fmi3_api.c", "native/fmi3_me.c")
FMI2_ME_SOURCES = (*_nb.BASE_SOURCES, "native/nrm_me_base.c", "native/fmi2_common.c",
                   "native/fmi2_me_api.c")
FMI3_ME_SOURCES = (*_nb.BASE_SOURCES, "native/nrm_me_base.c", "native/fmi3_api.c",
                   "native/fmi3_me.c")
HEADERS = (*_nb.SHARED_HEADERS, "native/nrm_me.h", "native/nrm_me_base.h",
           "native/fmi3_instance.h")
GENERATION_TOOL = _nb.GENERATION_TOOL
#: The binaries' folders: FMI 2.0 platform names, FMI 3.0 platform tuples.
PLATFORMS = {2: ("linux64", "win64"), 3: ("x86_64-linux", "x86_64-windows")}


@dataclass(frozen=True)
class MeSpec:
    """A model's Model Exchange side: its continuous states (variable name,
    derivative's unit, nominal) and event indicators (name, what it marks)."""

    states: tuple
    indicators: tuple
    directional: bool = False


ME_MODELS = {
    "LumbarExtensor": MeSpec(
        states=(("phi", "rad/s"), ("omega", "rad/s2"), ("fit", "1/s"), ("M_meas", "N.m/s")),
        indicators=(
            ("stop_max", "mode 1: phi reaches the end stop phi_max (free), or the net "
                         "moment turns away from it (resting on it)"),
            ("stop_min", "mode 1: phi reaches the end stop phi_min (free), or the net "
                         "moment turns away from it (resting on it)"),
            ("rep_top", "mode 1: phi passes A0 + A1 - rep_tolerance (a repetition's top)"),
            ("rep_bottom", "mode 1: phi passes A0 - A1 + rep_tolerance (its bottom)"),
            ("rep_mid", "mode 1: phi passes A0 (a repetition counts rising through it)"),
            ("fv_zero", "mode 1: the force-velocity factor of eq. (8) reaches 0 (it is "
                        "limited to >= 0)"),
            ("fail_omega", "mode 1, failure criterion: omega changes sign"),
            ("fail_alpha", "mode 1, failure criterion: alpha changes sign"),
            ("fail_coast", "mode 1, failure criterion: omega^2 + 2 alpha (top - phi), "
                           "whether the trunk can coast to the top"),
            ("a_limit", "mode 3: the required activation f_fat / fit reaches 1 "
                        "(exhaustion; a is limited to [0, 1] in eq. (17))"),
            ("a_zero", "mode 3: the required f_fat reaches 0 (a is limited to >= 0)"),
            ("a_peak", "mode 3: the slope of the required activation changes sign "
                       "(its running peak)"),
        ), directional=True),
    "ActivationController": MeSpec(
        states=(("fit_est", "1/s"),),
        indicators=(
            ("saturation", "a_ff reaches 1: the set is over (stop = 1)"),
            ("command", "the unclipped command a_ff + a_fb reaches 1: the set is over"),
            ("clip_zero", "the command reaches 0 (a is limited to [0, 1])"),
            ("a_ff_peak", "the slope of a_ff changes sign (its running peak)"),
        )),
    "TrainerDevice": MeSpec(
        states=(),
        indicators=(
            ("slack", "phi passes phi_rest: the stack lands on its bottom stop (the cable "
                      "goes slack) or lifts off"),
            ("push", "the cable force m g + friction + inertia reaches 0 (a cable cannot "
                     "push)"),
        )),
}


#: SI base units of the derivatives' units the twins' descriptions may lack.
DERIVATIVE_UNITS = {"1/s": {"s": "-1"}, "N.m/s": {"kg": "1", "m": "2", "s": "-3"},
                    "rad/s": {"rad": "1", "s": "-1"}, "rad/s2": {"rad": "1", "s": "-2"}}


def _add_units(units, me):
    """Define the units of ``me``'s derivatives in the UnitDefinitions ``units``."""
    have = {u.get("name") for u in units}
    for _, unit in me.states:
        if unit not in have:
            u = ET.SubElement(units, "Unit", {"name": unit})
            ET.SubElement(u, "BaseUnit", DERIVATIVE_UNITS[unit])
            have.add(unit)


def me_guid(guid):
    """The Model Exchange FMU's GUID, derived from the co-simulation one."""
    return str(uuid.uuid5(uuid.UUID(guid), "nrm Model Exchange"))


def me_header(name):
    """The text of ``nrm_me_vars.h``: the state and indicator tables."""
    spec = ME_MODELS[name]
    lines = [f"/* nrm_me_vars.h -- GENERATED for {name} from nrm/fmi/native_fmi3.py "
             "ME_MODELS; do not edit. */", "#ifndef NRM_ME_VARS_H", "#define NRM_ME_VARS_H",
             '#include "nrm_vars.h"', "", "enum {"]
    lines += [f"    X_{s} = {i}," for i, (s, _) in enumerate(spec.states)]
    lines += [f"    NRM_N_STATES = {len(spec.states)}", "};", "enum {"]
    if not spec.states:     # no zero-length arrays in C
        lines = lines[:-1] + ["#define nrm_state_vars ((const int *)0)",
                              "#define nrm_state_names ((const char *const *)0)", "enum {"]
    lines += [f"    Z_{z} = {i}," for i, (z, _) in enumerate(spec.indicators)]
    lines += [f"    NRM_N_INDICATORS = {len(spec.indicators)}", "};", ""]
    if spec.states:
        lines.append("static const int nrm_state_vars[NRM_N_STATES] = {"
                     + ", ".join(f"V_{s}" for s, _ in spec.states) + "};")
        lines.append("static const char *const nrm_state_names[NRM_N_STATES] = {"
                     + ", ".join(f'"{s}"' for s, _ in spec.states) + "};")
    lines.append("static const char *const nrm_indicator_names[NRM_N_INDICATORS] = {"
                 + ", ".join(f'"{z}"' for z, _ in spec.indicators) + "};")
    lines.append("static const char *const nrm_indicator_docs[NRM_N_INDICATORS] = {"
                 + ", ".join(_c_string(d) for _, d in spec.indicators) + "};")
    lines += ["", "#endif", ""]
    return "\n".join(lines)


def _c_string(s):
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


# --- descriptions ------------------------------------------------------------------

_TYPES3 = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def _variables(root):
    """``[(ScalarVariable element, type element)]`` of an FMI 2.0 description."""
    out = []
    for sv in root.find("ModelVariables"):
        out.append((sv, sv[0]))
    return out


def _indent(elem):
    ET.indent(elem, space="\t")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            + ET.tostring(elem, encoding="unicode") + "\n")


def fmi3_description(xml, me=None, guid=None):
    """The FMI 3.0 modelDescription.xml of the FMI 2.0 (co-simulation) one
    ``xml``; with ``me`` (a :class:`MeSpec`), the Model Exchange one with
    instantiation token ``guid``."""
    src = ET.fromstring(xml)
    attrs = dict(src.attrib)
    token = guid or attrs.pop("guid")
    attrs.pop("guid", None)
    attrs.pop("numberOfEventIndicators", None)
    attrs["fmiVersion"] = "3.0"
    attrs["generationTool"] = GENERATION_TOOL
    root = ET.Element("fmiModelDescription")
    order = ("fmiVersion", "modelName", "instantiationToken", "description", "author",
             "version", "license", "generationTool", "variableNamingConvention")
    attrs["instantiationToken"] = token
    for key in order:
        if key in attrs:
            root.set(key, attrs[key])
    cs = src.find("CoSimulation")
    ident = cs.get("modelIdentifier")
    if me is None:
        ET.SubElement(root, "CoSimulation", {
            "modelIdentifier": ident, "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
            "canHandleVariableCommunicationStepSize": "true",
            "providesIntermediateUpdate": "false", "hasEventMode": "false"})
    else:
        ET.SubElement(root, "ModelExchange", {
            "modelIdentifier": ident, "needsExecutionTool": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false",
            "canGetAndSetFMUState": "false", "canSerializeFMUState": "false",
            "providesDirectionalDerivatives": str(me.directional).lower(),
            "needsCompletedIntegratorStep": "false"})
    units = src.find("UnitDefinitions")
    if units is not None:
        if me is not None:
            _add_units(units, me)
        root.append(units)
    cats = src.find("LogCategories")
    if cats is not None:
        root.append(cats)
    exp = src.find("DefaultExperiment")
    if exp is not None:
        root.append(exp)
    mv = ET.SubElement(root, "ModelVariables")
    variables = _variables(src)
    vr_of_index = {}
    name_vr = {}
    for i, (sv, typ) in enumerate(variables, start=1):
        kind = _TYPES3[typ.tag]
        a = {"name": sv.get("name"), "valueReference": sv.get("valueReference")}
        for key in ("description", "causality", "variability", "initial"):
            if sv.get(key) is not None:
                a[key] = sv.get(key)
        for key in ("start", "unit", "displayUnit", "min", "max", "derivative"):
            if typ.get(key) is not None:
                a[key] = typ.get(key)
        if me is not None and a.get("causality") == "input" and kind == "Float64":
            a.setdefault("variability", "continuous")
        ET.SubElement(mv, kind, a)
        vr_of_index[i] = a["valueReference"]
        name_vr[a["name"]] = a["valueReference"]
    n_vars = len(variables)
    der_vrs, z_vrs = [], []
    if me is not None:
        for j, (state, unit) in enumerate(me.states):
            vr = str(n_vars + j)
            der_vrs.append(vr)
            ET.SubElement(mv, "Float64", {
                "name": f"der({state})", "valueReference": vr,
                "description": f"Time derivative of the continuous state {state}",
                "causality": "local", "variability": "continuous", "unit": unit,
                "derivative": name_vr[state]})
        for j, (z, doc) in enumerate(me.indicators):
            vr = str(n_vars + len(me.states) + j)
            z_vrs.append(vr)
            ET.SubElement(mv, "Float64", {
                "name": f"z_{z}", "valueReference": vr,
                "description": f"Event indicator: {doc}",
                "causality": "local", "variability": "continuous"})
    time = {"name": "time", "valueReference": str(n_vars + len(der_vrs) + len(z_vrs)),
            "causality": "independent", "variability": "continuous",
            "description": "Simulation time [s]"}
    if units is not None and any(u.get("name") == "s" for u in units):
        time["unit"] = "s"
    ET.SubElement(mv, "Float64", time)
    ms = ET.SubElement(root, "ModelStructure")
    s2 = src.find("ModelStructure")
    outputs = s2.find("Outputs")
    for u in (outputs if outputs is not None else []):
        a = {"valueReference": vr_of_index[int(u.get("index"))]}
        if me is None and u.get("dependencies") is not None:
            a["dependencies"] = " ".join(vr_of_index[int(k)]
                                         for k in u.get("dependencies").split())
        ET.SubElement(ms, "Output", a)
    for vr in der_vrs:
        ET.SubElement(ms, "ContinuousStateDerivative", {"valueReference": vr})
    initial = s2.find("InitialUnknowns")
    unknowns = [vr_of_index[int(u.get("index"))] for u in
                (initial if initial is not None else [])]
    for vr in sorted(set(unknowns + der_vrs), key=int):
        ET.SubElement(ms, "InitialUnknown", {"valueReference": vr})
    for vr in z_vrs:
        ET.SubElement(ms, "EventIndicator", {"valueReference": vr})
    return _indent(root)


def fmi2_me_description(xml, me, guid):
    """The FMI 2.0 Model Exchange modelDescription.xml of the co-simulation
    one ``xml`` (same variables plus the states' derivatives)."""
    root = ET.fromstring(xml)
    root.set("guid", guid)
    root.set("generationTool", GENERATION_TOOL)
    root.set("numberOfEventIndicators", str(len(me.indicators)))
    cs = root.find("CoSimulation")
    pos = list(root).index(cs)
    root.remove(cs)
    mex = ET.Element("ModelExchange", {
        "modelIdentifier": cs.get("modelIdentifier"), "needsExecutionTool": "false",
        "completedIntegratorStepNotNeeded": "true",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true",
        "canGetAndSetFMUstate": "false", "canSerializeFMUstate": "false",
        "providesDirectionalDerivative": str(me.directional).lower()})
    root.insert(pos, mex)
    _add_units(root.find("UnitDefinitions"), me)
    mv = root.find("ModelVariables")
    index = {sv.get("name"): i for i, sv in enumerate(mv, start=1)}
    n = len(mv)
    der_index = []
    for j, (state, unit) in enumerate(me.states):
        sv = ET.SubElement(mv, "ScalarVariable", {
            "name": f"der({state})", "valueReference": str(n + j),
            "description": f"Time derivative of the continuous state {state}",
            "causality": "local", "variability": "continuous"})
        ET.SubElement(sv, "Real", {"unit": unit, "derivative": str(index[state])})
        der_index.append(n + j + 1)
    for sv in mv:
        if sv.get("causality") == "input":
            pass
    ms = root.find("ModelStructure")
    outputs = ms.find("Outputs")
    for u in outputs:
        u.attrib.pop("dependencies", None)     # outputs depend on the inputs in ME
    if der_index:
        derivs = ET.Element("Derivatives")
        for i in der_index:
            ET.SubElement(derivs, "Unknown", {"index": str(i)})
        ms.insert(list(ms).index(outputs) + 1, derivs)
    initial = ms.find("InitialUnknowns")
    old = [int(u.get("index")) for u in initial]
    for u in list(initial):
        initial.remove(u)
    for i in sorted(set(old + der_index)):
        ET.SubElement(initial, "Unknown", {"index": str(i)})
    return _indent(root)


# --- builds ------------------------------------------------------------------------

def _copy(rels, spec_sources, folder, extra_headers=()):
    names = []
    for rel in tuple(rels) + tuple(spec_sources):
        shutil.copyfile(SOURCE_DIR / rel, folder / Path(rel).name)
        names.append(Path(rel).name)
    headers = list(HEADERS) + list(extra_headers)
    for rel in spec_sources:
        headers += [p.relative_to(SOURCE_DIR).as_posix()
                    for p in (SOURCE_DIR / rel).parent.glob("*.h")]
    for rel in sorted(set(headers)):
        shutil.copyfile(SOURCE_DIR / rel, folder / Path(rel).name)
    return names + ["nrm_vars.c"]


def me_sources(spec):
    """The model's Model Exchange C files (``fmu_src/<model>/me/*.c``)."""
    return tuple(sorted(p.relative_to(SOURCE_DIR).as_posix()
                        for p in (SOURCE_DIR / spec.folder / "me").glob("*.c")))


def _read_twin(twin):
    with zipfile.ZipFile(twin) as z:
        xml = z.read("modelDescription.xml").decode("utf-8")
        docs = [(n, z.read(n)) for n in sorted(z.namelist())
                if n.startswith("documentation/") and not n.endswith("/")]
    return xml, docs


NOTE = """Native {kind} build of {name} (C99, no Python inside)

The model compiled from fmu_src/{folder}/ and the shared layer
fmu_src/native/ ({api}) of the nrm project; binaries/{linux}/{name}.so
needs only libc and libm, binaries/{windows}/{name}.dll only KERNEL32 and msvcrt.
{what}
README.md and index.html beside this file describe the model and its
variables; fmu_src/native/README.md says which FMU to use for what.
"""

_WHAT = {
    "fmi3": "FMI 3.0 co-simulation with the variables, units, ranges and behaviour of\n"
            "the FMI 2.0 FMU (Real is Float64, Integer Int32).",
    "me2": "FMI 2.0 Model Exchange: the host's solver integrates the continuous\n"
           "states and locates the events (see the event indicators in the docs).",
    "me3": "FMI 3.0 Model Exchange: the host's solver integrates the continuous\n"
           "states and locates the events (the z_* variables are the event indicators).",
}


def build_variant(spec, output, kind, twin=None):
    """Build ``spec``'s FMU of ``kind`` ("fmi3", "me2" or "me3") into ``output``."""
    output = Path(output).resolve()
    _build.archive_date_time()
    with tempfile.TemporaryDirectory(prefix="nrm_native3_") as tmp:
        tmp = Path(tmp)
        if twin is None:
            twin = _build.build_in_subprocess(tmp / f"{spec.name}.python.fmu", name=spec.name)
        xml, docs = _read_twin(twin)
        guid = _nb.guid_of(xml)
        src = tmp / "src"
        src.mkdir()
        defines = []
        if kind == "fmi3":
            guid_c = guid
            desc = fmi3_description(xml)
            api, shared, extra = "fmi3_api.c", FMI3_SOURCES, ()
        else:
            me = ME_MODELS[spec.name]
            guid_c = me_guid(guid)
            (src / "nrm_me_vars.h").write_text(me_header(spec.name), encoding="utf-8")
            extra = me_sources(spec)
            defines = ["-DNRM_WITH_ME"]
            if kind == "me2":
                desc = fmi2_me_description(xml, me, guid_c)
                api, shared = "fmi2_me_api.c", FMI2_ME_SOURCES
            else:
                desc = fmi3_description(xml, me=me, guid=guid_c)
                api, shared = "fmi3_api.c", FMI3_ME_SOURCES
        _nb.generate_sources(spec, guid_c, src)
        sources = _copy(shared, spec.sources + extra, src)
        so, dll = _nb.compile_both(src, sources, spec.name, defines=defines)
        linux, windows = PLATFORMS[3 if kind in ("fmi3", "me3") else 2]
        note = NOTE.format(kind=kind, name=spec.name, folder=spec.folder, api=api,
                           linux=linux, windows=windows, what=_WHAT[kind]).encode("utf-8")
        entries = sorted([("modelDescription.xml", desc.encode("utf-8")),
                          (f"binaries/{linux}/{spec.name}.so", so.read_bytes()),
                          (f"binaries/{windows}/{spec.name}.dll", dll.read_bytes()),
                          ("documentation/native.txt", note)] + docs)
        _build.write_archive(entries, output)
    return output


def build_all(dist, names=None, twins=None):
    """Build the FMI 3.0 co-simulation FMUs into ``dist/fmi3`` and the Model
    Exchange ones into ``dist/me`` (FMI 2.0) and ``dist/fmi3/me`` (FMI 3.0);
    returns the paths built."""
    dist = Path(dist)
    built = []
    with tempfile.TemporaryDirectory(prefix="nrm_twins_") as tmp, _nb.shared_objects():
        for name, spec in _nb.NATIVE_MODELS.items():
            if (names and name not in names) or not spec.available:
                continue
            twin = (twins or {}).get(name)
            if twin is None:
                twin = _build.build_in_subprocess(Path(tmp) / f"{name}.fmu", name=name)
            built.append(build_variant(spec, dist / "fmi3" / f"{name}.fmu", "fmi3", twin))
            if name in ME_MODELS and me_sources(spec):
                built.append(build_variant(spec, dist / "me" / f"{name}.fmu", "me2", twin))
                built.append(build_variant(spec, dist / "fmi3" / "me" / f"{name}.fmu", "me3",
                                           twin))
    return built


def build_every_kind(dist, names=None, twins=None):
    """What ``build_fmu.py --native`` builds into ``dist``: the FMI 2.0
    co-simulation FMUs (:func:`nrm.fmi.native_build.build_all`) and beside
    them the FMI 3.0 and Model Exchange ones (:func:`build_all`), all from
    one object store (each common object compiled once). Returns
    ``(built paths, skipped names)``."""
    with _nb.shared_objects():
        built, skipped = _nb.build_all(dist, names, twins)
        built += build_all(dist, names, twins)
    return built, skipped


def build_in_subprocess(dist, names=None, twins=None, every_kind=False):
    """:func:`build_all` in a fresh Python process (the generator imports the
    FMUs' Python modules); ``twins``: ``{name: Python FMU}`` already built;
    ``every_kind``: :func:`build_every_kind` instead (the FMI 2.0
    co-simulation FMUs too). Returns the paths built."""
    code = ("import sys; from pathlib import Path; from nrm.fmi import native_fmi3; "
            "names = sys.argv[2].split(',') if sys.argv[2] else None; "
            "twins = dict(a.split('=', 1) for a in sys.argv[4:]); "
            "twins = {k: Path(v) for k, v in twins.items()}; "
            "built = (native_fmi3.build_every_kind(sys.argv[1], names, twins)[0] "
            "if sys.argv[3] == '1' else native_fmi3.build_all(sys.argv[1], names, twins)); "
            "print('\\n'.join(str(p) for p in built))")
    root = str(SOURCE_DIR.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    args = [f"{k}={v}" for k, v in (twins or {}).items()]
    result = subprocess.run([sys.executable, "-c", code, str(dist), ",".join(names or []),
                             "1" if every_kind else "0", *args],
                            capture_output=True, text=True, env=env, cwd=root)
    if result.returncode != 0:
        lines = result.stderr.strip().splitlines() or ["(no message)"]
        what = "native" if every_kind else "FMI 3.0 / Model Exchange"
        raise RuntimeError(f"building the {what} FMUs failed: {lines[-1]}\n"
                           + result.stderr[-3000:])
    return [Path(p) for p in result.stdout.split()]
