"""Reading an SSP package and checking it completely before any FMU runs.

:func:`read_package` checks, in this order: the official SSP 1.0 schemas
that fmpy ships, then the subset of SSP that libcosim, Ecos and fmpy all
read the same way (the engine subset), then every connector, connection
and parameter against the FMUs' model descriptions. Every problem raises
:class:`~nrm.experiments.ssp_model.SspError` (a ValueError) with one line
naming the element. The engine subset:

- the root file is SystemStructure.ssd and its version is "1.0";
- the SSP namespaces carry the prefixes ssd, ssc, ssv (engines match the
  literal prefixed names);
- one system of FMU components; no sub-systems, signal dictionaries,
  parameter mappings or system connectors;
- every connector has a type element (ssc:Real with a unit, ssc:Integer or
  ssc:Boolean) and carries its FMU variable's name, causality, type and
  unit;
- every unit named is defined in ssd:Units;
- every connection runs from an output (start) to an input (end) of the
  same type; where the units differ it has an ssc:LinearTransformation and
  suppressUnitConversion="true";
- exactly one ParameterBinding per component, with a source .ssv in the
  package, no prefix, no inline values; all of them name the same
  ssv:ParameterSet;
- parameters use plain FMU variable names and the FMU's exact types
  (ssv:Real, ssv:Integer, ssv:Boolean) and units.
"""

import io
import math
import re
import zipfile
from pathlib import Path, PurePosixPath

from nrm.experiments.ssp_model import (
    EXPONENTS, FMU_MIME, NS, OSP_ANNOTATION, SETTABLE, SSD_NAME, SSP_VERSION, SSV_MIME, TYPES,
    Component, Connector, Link, Package, Parameter, ParameterSet, SspError, check_prefixes,
    fmu_units, local_name, one_line, parse_xml, qname, refuse_doctype, same_unit, unit_text,
    validate,
)
from nrm.fmi.bounds import range_text

def _entries(path):
    path = Path(path)
    if not path.is_file():
        raise SspError(f"{path}: no such file")
    if not zipfile.is_zipfile(path):
        raise SspError(f"{path.name} is not an SSP package: not a zip archive")
    try:
        with zipfile.ZipFile(path) as z:
            _check_unpacked_size(z, path.name)
            return {i.filename: z.read(i) for i in z.infolist() if not i.is_dir()}
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError) as e:
        if isinstance(e, SspError):
            raise
        raise SspError(f"{path.name} is not a readable zip archive: {one_line(e)}") from None


#: The most an SSP package, or an FMU in it, may hold unpacked [bytes]; a
#: zip bomb (a small file that unpacks to gigabytes) is refused before
#: anything is unpacked. The project's packages hold a few MB.
MAX_UNPACKED_BYTES = 256 * 2 ** 20


def _check_unpacked_size(z, where):
    """Refuse the open zip ``z`` if its entries declare more than
    :data:`MAX_UNPACKED_BYTES` (zipfile never unpacks more than an entry
    declares, and checks the CRC of what it unpacks)."""
    total = sum(i.file_size for i in z.infolist())
    if total > MAX_UNPACKED_BYTES:
        raise SspError(f"{where} unpacks to {total / 2 ** 20:.0f} MiB; allowed: at most "
                       f"{MAX_UNPACKED_BYTES / 2 ** 20:.0f} MiB")


def _resource(source, where):
    """Normalized path inside the package of a relative ``source`` URI."""
    if not source or re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", source) or source.startswith("/"):
        raise SspError(f"{where}: source {source!r} must be a relative path inside the package")
    parts = []
    for part in PurePosixPath(source).parts:
        if part == "..":
            raise SspError(f"{where}: source {source!r} leaves the package")
        if part != ".":
            parts.append(part)
    return "/".join(parts)


def read_parameter_set(data, where, file=None):
    """Parse and check one ``.ssv`` (schema and subset rules, not the FMUs)."""
    root = parse_xml(data, where)
    if root.tag != qname("ssv", "ParameterSet"):
        raise SspError(f"{where}: the root element is <{local_name(root)}>, not ssv:ParameterSet")
    validate(root, "SystemStructureParameterValues.xsd", where)
    check_prefixes(root, where)
    if root.get("version") != SSP_VERSION:
        raise SspError(f"{where}: ssv:ParameterSet version={root.get('version')!r}; "
                       f'the engines accept "{SSP_VERSION}" only')
    parameters = {}
    for p in root.iterfind("ssv:Parameters/ssv:Parameter", NS):
        name = p.get("name")
        here = f"{where} line {p.sourceline}: parameter {name!r}"
        kinds = [c for c in p if isinstance(c.tag, str) and local_name(c) != "Annotations"]
        kind = local_name(kinds[0])
        if kind not in TYPES:
            raise SspError(f"{here} is ssv:{kind}; allowed: ssv:Real, ssv:Integer, ssv:Boolean")
        text = kinds[0].get("value")
        if kind == "Real":
            value = float(text)
            if not math.isfinite(value):
                raise SspError(f"{here}: value {text} is not finite")
        elif kind == "Integer":
            value = int(text)
        else:
            value = text.strip() in ("true", "1")
        if name in parameters:
            raise SspError(f"{here} is given twice")
        parameters[name] = Parameter(name, kind, value, kinds[0].get("unit"))
    units = _read_units(root, "ssv", where)
    return ParameterSet(root.get("name"), parameters, where, root.get("description"),
                        file or where, units)


def _read_fmu(component, data, where):
    from fmpy import read_model_description
    try:        # fmpy parses modelDescription.xml with lxml's defaults: refuse a DTD first
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            _check_unpacked_size(z, f"{where}: {component.source}")
            xml = (z.read("modelDescription.xml") if "modelDescription.xml" in z.namelist()
                   else b"")
    except SspError:
        raise
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        raise SspError(f"{where}: {component.source} is not a readable FMU: "
                       f"{one_line(e)}") from None
    refuse_doctype(xml, f"{where}: {component.source}: modelDescription.xml")
    try:
        md = read_model_description(io.BytesIO(data), validate=True)
    except Exception as e:
        raise SspError(f"{where}: {component.source} is not a valid FMU: {one_line(e)}") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise SspError(f"{where}: {component.source} is not an FMI 2.0 co-simulation FMU")
    _check_fmu_files(component, md, data, where)
    component.model_description = md
    component.variables = {v.name: v for v in md.modelVariables}


#: The platform folder of ``binaries/`` whose shared library this machine loads.
PLATFORM_BINARIES = {"linux": ("linux64", ".so"), "win32": ("win64", ".dll"),
                     "darwin": ("darwin64", ".dylib")}


def _check_fmu_files(component, md, data, where):
    """The files an FMU needs to run: the shared library of
    coSimulation.modelIdentifier for this platform (on a platform without
    one in :data:`PLATFORM_BINARIES`: at least one binaries/ entry), and
    for a pythonfmu FMU (``resources/slavemodule.txt``) the slave module and
    pythonfmu's runtime, for the project's FMUs every resource they are
    built with."""
    import sys
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            names = set(z.namelist())
            slave = (z.read("resources/slavemodule.txt").decode("utf-8", "replace").strip()
                     if "resources/slavemodule.txt" in names else None)
    except (zipfile.BadZipFile, OSError, ValueError) as e:
        raise SspError(f"{where}: {component.source} is not a readable FMU: {one_line(e)}") \
            from None
    ident = md.coSimulation.modelIdentifier
    fmu = component.fmu_name
    platform = PLATFORM_BINARIES.get(sys.platform)
    if platform is not None:
        binary = f"binaries/{platform[0]}/{ident}{platform[1]}"
        if binary not in names:
            raise SspError(f"{where}: {fmu} lacks {binary}, the {platform[0]} binary of its "
                           f"modelIdentifier {ident!r}")
    elif not any(n.startswith("binaries/") and not n.endswith("/") for n in names):
        raise SspError(f"{where}: {fmu} has no binaries/ entry")
    needed = []
    if slave is not None:
        needed += [f"resources/{slave}.py", "resources/pythonfmu/__init__.py",
                   "resources/pythonfmu/fmi2slave.py"]
    try:
        from nrm.fmi.build import FMUS, LIBPYTHON_RECORD
    except ImportError:                 # the reader without the build tools
        FMUS, LIBPYTHON_RECORD = {}, None
    spec = FMUS.get(ident)
    if spec is not None and slave is not None:
        needed += [f"resources/{spec.script}", LIBPYTHON_RECORD]
        needed += [f"resources/{PurePosixPath(f).name}" for f in spec.project_files]
    for entry in dict.fromkeys(needed):
        if entry not in names:
            raise SspError(f"{where}: {fmu} lacks {entry}, a resource its "
                           f"modelIdentifier {ident!r} needs to run")

def _read_units(root, prefix, where):
    """``{name: base unit dict}`` of the ``<prefix>:Units`` of an SSD or SSV."""
    units = {}
    for u in root.iterfind(f"{prefix}:Units/ssc:Unit", NS):
        b = u.find("ssc:BaseUnit", NS)
        name = u.get("name")
        base = {k: (float if k in ("factor", "offset") else int)(
            b.get(k, "1" if k == "factor" else "0")) for k in EXPONENTS + ("factor", "offset")}
        if not (math.isfinite(base["factor"]) and math.isfinite(base["offset"])
                and base["factor"] != 0.0):
            raise SspError(f"{where} line {u.sourceline}: unit {name!r} has factor "
                           f"{base['factor']!r} and offset {base['offset']!r} (finite, "
                           "factor non-zero)")
        if name in units:
            raise SspError(f"{where} line {u.sourceline}: unit {name!r} is defined twice")
        units[name] = base
    return units

def _check_units_against_fmus(units, components, where):
    """Every unit of ``units`` that an FMU of ``components`` also defines
    (with a BaseUnit) must be defined the same way."""
    for c in components:
        for name, base in fmu_units(c.model_description).items():
            if name in units and base and not same_unit(units[name], base):
                raise SspError(f"{where}: unit {name!r} is {unit_text(units[name])}, but "
                               f"{c.fmu_name} (component {c.name!r}) defines it as "
                               f"{unit_text(base)}")

def check_transformation(here, src_unit, dst_unit, units, factor, offset):
    """A LinearTransformation ``dst = factor * src + offset`` between Real
    connectors in ``src_unit`` and ``dst_unit`` (names in ``units``): finite;
    where the units differ, of the same dimension and exactly the conversion
    their base factors and offsets give (a scaling within one unit, e.g. a
    lever, is free)."""
    if not (math.isfinite(factor) and math.isfinite(offset)):
        raise SspError(f"{here}: LinearTransformation factor {factor!r}, offset {offset!r} "
                       "must be finite")
    if src_unit == dst_unit:
        return
    a, b = units[src_unit], units[dst_unit]
    if any(int(a.get(k, 0)) != int(b.get(k, 0)) for k in EXPONENTS):
        raise SspError(f"{here}: units {src_unit} = {unit_text(a)} and {dst_unit} = "
                       f"{unit_text(b)} have different dimensions; a LinearTransformation "
                       "connects units of one dimension only")
    fa, oa, fb, ob = a["factor"], a["offset"], b["factor"], b["offset"]
    want_f, want_o = fa / fb, (oa - ob) / fb
    if not (math.isclose(factor, want_f, rel_tol=1e-9)
            and math.isclose(offset, want_o, rel_tol=1e-9, abs_tol=1e-12 * max(1.0, abs(want_o)))):
        raise SspError(f"{here}: {src_unit} -> {dst_unit} needs factor {want_f!r} and offset "
                       f"{want_o!r} (from the units' base factors), not factor {factor!r}, "
                       f"offset {offset!r}")

def read_package(path):
    """Open and check the SSP package ``path``; return a :class:`Package`.

    Raises :class:`SspError` naming the element for anything that is not
    a well-formed, schema-valid package in the engine subset
    (the module notes) consistent with its FMUs.
    """
    path = Path(path)
    pkg = path.name
    entries = _entries(path)
    if SSD_NAME not in entries:
        others = [n for n in entries if n.endswith(".ssd")]
        hint = f" (it holds {', '.join(others)}; the engines read only {SSD_NAME})" if others else ""
        raise SspError(f"{pkg}: no {SSD_NAME} at the root of the archive{hint}")
    where = f"{pkg}: {SSD_NAME}"
    root = parse_xml(entries[SSD_NAME], where)
    if root.tag != qname("ssd", "SystemStructureDescription"):
        raise SspError(f"{where}: the root element is <{local_name(root)}>, "
                       "not ssd:SystemStructureDescription")
    validate(root, "SystemStructureDescription.xsd", where)
    check_prefixes(root, where)
    if root.get("version") != SSP_VERSION:
        raise SspError(f"{where}: version={root.get('version')!r}; the engines accept "
                       f'"{SSP_VERSION}" only')

    units = _read_units(root, "ssd", where)

    system = root.find("ssd:System", NS)
    for child in system:
        if local_name(child) in ("Connectors", "SignalDictionaries"):
            raise SspError(f"{where} line {child.sourceline}: ssd:{local_name(child)} of the "
                           "system are outside the engine subset (connect components directly)")
    components = {}
    elements = system.find("ssd:Elements", NS)
    for el in (elements if elements is not None else []):
        if not isinstance(el.tag, str):
            continue
        if el.tag != qname("ssd", "Component"):
            raise SspError(f"{where} line {el.sourceline}: <{el.prefix}:{local_name(el)}> is "
                           "outside the engine subset (FMU components only)")
        name = el.get("name")
        if not _plain_name(name):
            raise SspError(f"{where} line {el.sourceline}: component name {name!r} is not a "
                           "plain name (empty, or holds '/', '\\' or '..')")
        if name in components:
            raise SspError(f"{where} line {el.sourceline}: two components named {name!r} "
                           "(component names must be unique)")
        components[name] = _component(el, where, units, entries)
    if not components:
        raise SspError(f"{where}: the system has no components")

    bound = {c.binding for c in components.values()}
    stems = {}
    for name in sorted(entries):
        if name.endswith(".ssv"):
            stem = PurePosixPath(name).stem
            if stem in stems:
                raise SspError(f"{pkg}: two parameter sets named {stem!r}: "
                               f"{stems[stem]} and {name}")
            stems[stem] = name
    sets = {stem: read_parameter_set(entries[name], f"{pkg}: {name}", name)
            for stem, name in stems.items()}
    names = {sets[PurePosixPath(b).stem].name for b in bound}
    if len(bound) != 1:
        listing = ", ".join(f"{c.name} -> {c.binding}" for c in components.values())
        raise SspError(f"{where}: the components' ParameterBindings name different files "
                       f"({listing}); the engine subset wants one parameter set for all")
    if len(names) != 1:
        raise SspError(f"{where}: the bound parameter sets have different names {sorted(names)}")

    for c in components.values():
        _read_fmu(c, entries[c.source], f"{where}: component {c.name!r}")
        for k in c.connectors.values():
            _check_connector(c, k, where)

    _check_units_against_fmus(units, components.values(), where)
    links = [_link(el, where, components, units)
             for el in system.iterfind("ssd:Connections/ssd:Connection", NS)]
    fed = {}
    for link in links:
        if link.dst in fed:
            raise SspError(f"{where}: input {link.dst[0]}.{link.dst[1]} is connected twice "
                           f"({fed[link.dst]} and {link})")
        fed[link.dst] = link

    start, stop, step = 0.0, None, None
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        start = float(de.get("startTime", "0"))
        stop = float(de.get("stopTime")) if de.get("stopTime") is not None else None
        for a in de.iterfind("ssd:Annotations/ssc:Annotation", NS):
            if a.get("type") == OSP_ANNOTATION:
                for el in a.iter():
                    if local_name(el) == "FixedStepAlgorithm" and el.get("baseStepSize"):
                        step = float(el.get("baseStepSize"))
    check_experiment(start, stop, step, f"{where}: DefaultExperiment")
    package = Package(path, root.get("name"), components, links, start, stop, step,
                      bound.pop(), sets, units, entries, root)
    for pset in sets.values():
        check_parameter_set(package, pset, complete=False)
    return package


def _plain_name(name):
    return bool(name) and name.strip() == name and "/" not in name and "\\" not in name \
        and ".." not in name and "\0" not in name


#: The most communication steps a run may take (stop time / step).
MAX_STEPS = 10 ** 7


def check_experiment(start, stop, step, where):
    """startTime finite and >= 0, stopTime finite and after it, step finite
    and > 0 and at most :data:`MAX_STEPS` steps between them."""
    if not (math.isfinite(start) and start >= 0.0):
        raise SspError(f"{where}: startTime = {start!r} s must be finite and >= 0")
    if stop is not None and not (math.isfinite(stop) and stop > start):
        raise SspError(f"{where}: stopTime = {stop!r} s must be finite and after the "
                       f"startTime {start:g} s")
    if step is not None:
        if not (math.isfinite(step) and step > 0.0):
            raise SspError(f"{where}: step = {step!r} s must be finite and > 0")
        if stop is not None and (stop - start) / step > MAX_STEPS:
            raise SspError(f"{where}: {stop - start:g} s in steps of {step:g} s are "
                           f"{(stop - start) / step:.3g} steps, more than {MAX_STEPS:.0e}")


def _component(el, where, units, entries):
    name = el.get("name")
    here = f"{where} line {el.sourceline}: component {name!r}"
    if el.get("type", FMU_MIME) != FMU_MIME:
        raise SspError(f"{here}: type {el.get('type')!r}; the engine subset holds FMUs "
                       f"({FMU_MIME}) only")
    if el.get("implementation", "any") not in ("any", "CoSimulation"):
        raise SspError(f"{here}: implementation {el.get('implementation')!r}; "
                       "co-simulation FMUs only")
    source = _resource(el.get("source"), here)
    if source not in entries:
        raise SspError(f"{here}: its FMU {source} is missing from the package")
    connectors = {}
    for k in el.iterfind("ssd:Connectors/ssd:Connector", NS):
        kname, kind = k.get("name"), k.get("kind")
        khere = f"{where} line {k.sourceline}: connector {name}.{kname}"
        types = [t for t in k if isinstance(t.tag, str) and t.tag.startswith(f"{{{NS['ssc']}}}")]
        if not types:
            raise SspError(f"{khere} has no type element; the engine subset wants "
                           "ssc:Real (with a unit), ssc:Integer or ssc:Boolean on every connector")
        ktype = local_name(types[0])
        if ktype not in TYPES:
            raise SspError(f"{khere} is ssc:{ktype}; allowed: ssc:Real, ssc:Integer, ssc:Boolean")
        unit = types[0].get("unit")
        if ktype == "Real" and unit is not None and unit not in units:
            raise SspError(f"{khere}: unit {unit!r} is not defined in ssd:Units")
        if kind not in ("input", "output"):
            raise SspError(f"{khere}: kind {kind!r}; the engine subset connects inputs and "
                           "outputs only (parameters come from the parameter set)")
        if kname in connectors:
            raise SspError(f"{khere} is declared twice")
        connectors[kname] = Connector(kname, kind, ktype, unit)
    bindings = el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)
    if len(bindings) != 1:
        raise SspError(f"{here} has {len(bindings)} ParameterBindings; the engine subset "
                       "wants exactly one per component (engines disagree on which of "
                       "several applies)")
    b = bindings[0]
    bhere = f"{where} line {b.sourceline}: ParameterBinding of {name!r}"
    if b.get("prefix") is not None:
        raise SspError(f"{bhere}: prefix={b.get('prefix')!r}; use plain FMU variable names")
    if b.find("ssd:ParameterMapping", NS) is not None:
        raise SspError(f"{bhere}: ssd:ParameterMapping is outside the engine subset")
    if b.get("type", SSV_MIME) != SSV_MIME:
        raise SspError(f"{bhere}: type {b.get('type')!r}; only {SSV_MIME}")
    if b.get("sourceBase", "SSD") != "SSD":
        raise SspError(f"{bhere}: sourceBase={b.get('sourceBase')!r}; only SSD")
    if b.get("source") is None or b.find("ssd:ParameterValues", NS) is not None:
        raise SspError(f"{bhere}: give the parameter set as a .ssv file (source=...), "
                       "not inline, so that a run can choose another")
    binding = _resource(b.get("source"), bhere)
    if not binding.endswith(".ssv"):
        raise SspError(f"{bhere}: source {binding} is not a .ssv file")
    if binding not in entries:
        raise SspError(f"{bhere}: its parameter set {binding} is missing from the package")
    return Component(name, source, connectors, binding)


def variable_unit(v):
    if v.unit is not None:
        return v.unit
    return getattr(v.declaredType, "unit", None) if v.declaredType is not None else None


def _check_connector(c, k, where):
    khere = f"{where}: connector {c.name}.{k.name}"
    v = c.variables.get(k.name)
    if v is None:
        raise SspError(f"{khere}: {c.fmu_name} has no variable {k.name!r}")
    if v.causality != k.kind:
        raise SspError(f"{khere} is kind {k.kind!r}, but {c.fmu_name} declares it "
                       f"causality {v.causality!r}")
    if v.type != k.type:
        raise SspError(f"{khere} is ssc:{k.type}, but {c.fmu_name} declares it {v.type}")
    declared = variable_unit(v)
    if k.type != "Real" or declared is None:
        # An FMU that declares no unit (pythonfmu writes none): the connector
        # may name the unit the SSD means, or none; engines read it alike.
        return
    if k.unit is None:
        raise SspError(f"{khere}: ssc:Real without a unit; give the FMU variable's unit "
                       f"{declared!r}")
    if k.unit != declared:
        raise SspError(f"{khere} has unit {k.unit!r}, but {c.fmu_name} declares "
                       f"{declared!r} (connectors carry the FMU's own SI units)")


def _link(el, where, components, units):
    ends = []
    for side in ("start", "end"):
        comp, conn = el.get(f"{side}Element"), el.get(f"{side}Connector")
        ends.append((comp, conn))
    text = f"{ends[0][0]}.{ends[0][1]} -> {ends[1][0]}.{ends[1][1]}"
    here = f"{where} line {el.sourceline}: connection {text}"
    for (comp, conn), side in zip(ends, ("start", "end")):
        if comp is None:
            raise SspError(f"{here}: no {side}Element; connections to the system's own "
                           "connectors are outside the engine subset")
        if comp not in components:
            raise SspError(f"{here}: no component {comp!r} (components: "
                           f"{', '.join(components)})")
        if conn not in components[comp].connectors:
            c = components[comp]
            hint = (f"; {c.fmu_name} has a variable of that name: declare it as a connector"
                    if conn in c.variables else f"; {c.fmu_name} has no variable {conn!r}")
            raise SspError(f"{here}: component {comp!r} has no connector {conn!r}{hint}")
    a = components[ends[0][0]].connectors[ends[0][1]]
    b = components[ends[1][0]].connectors[ends[1][1]]
    if a.kind != "output" or b.kind != "input":
        raise SspError(f"{here}: runs from a(n) {a.kind} to a(n) {b.kind}; the engine subset "
                       "wants start = output, end = input")
    if a.type != b.type:
        raise SspError(f"{here}: connects ssc:{a.type} to ssc:{b.type}")
    t = el.find("ssc:LinearTransformation", NS)
    other = [x for x in el if isinstance(x.tag, str) and local_name(x).endswith("Transformation")
             and local_name(x) != "LinearTransformation"]
    if other:
        raise SspError(f"{here}: ssc:{local_name(other[0])} is outside the engine subset")
    suppress = el.get("suppressUnitConversion", "false") in ("true", "1")
    if t is not None and a.type != "Real":
        raise SspError(f"{here}: a LinearTransformation on ssc:{a.type}")
    # A connector without a unit (its FMU declares none) matches any unit.
    known = a.unit is not None and b.unit is not None
    if a.type == "Real" and known and a.unit != b.unit:
        if t is None:
            raise SspError(f"{here}: units {a.unit} -> {b.unit} differ and the connection has "
                           "no ssc:LinearTransformation (engines do not convert units)")
        if not suppress:
            raise SspError(f"{here}: units {a.unit} -> {b.unit} differ: with the "
                           'LinearTransformation set suppressUnitConversion="true", or an '
                           "engine that converts units would convert twice")
    factor = float(t.get("factor", "1")) if t is not None else 1.0
    offset = float(t.get("offset", "0")) if t is not None else 0.0
    if t is not None:
        check_transformation(here, a.unit, b.unit if known else a.unit, units, factor, offset)
    return Link(ends[0], ends[1], factor, offset, t is not None, suppress)


def variable_range(v):
    """``(min, max)`` of an FMU variable (its own or its declared type's;
    None where it declares none), as numbers."""
    out = []
    for k in ("min", "max"):
        x = getattr(v, k, None)
        if x is None and v.declaredType is not None:
            x = getattr(v.declaredType, k, None)
        out.append(None if x is None else float(x))
    return tuple(out)


def check_range(here, component, v, value):
    """``value`` within the FMU variable ``v``'s declared min/max."""
    if v.type not in ("Real", "Integer"):
        return
    lo, hi = variable_range(v)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        span = range_text(lo, hi)
        raise SspError(f"{here}: {component}.{v.name} = {value!r} is outside the range "
                       f"{span} its FMU declares")


def check_parameter_set(package, pset, complete=True):
    """Check ``pset`` against the package's FMUs; return ``{component: {var: value}}``.

    Every parameter must match a settable variable (parameter or input) of
    at least one component, with the FMU's exact type and (Real) unit; it
    is applied to every component that has it. With ``complete``, the set
    must also give every parameter of the package's bound set (a set
    replaces the bound one: what it leaves out would silently fall back to
    the FMUs' defaults).
    """
    values = {name: {} for name in package.components}
    for name, base in pset.units.items():
        if name in package.units and not same_unit(base, package.units[name]):
            raise SspError(f"{pset.where}: unit {name!r} is {unit_text(base)}, but the "
                           f"package's {SSD_NAME} defines it as "
                           f"{unit_text(package.units[name])}")
    _check_units_against_fmus(pset.units, package.components.values(), pset.where)
    for p in pset.parameters.values():
        here = f"{pset.where}: parameter {p.name!r}"
        matches = [c for c in package.components.values() if p.name in c.variables]
        if not matches:
            raise SspError(f"{here} matches no variable of "
                           f"{', '.join(package.components)}")
        for c in matches:
            v = c.variables[p.name]
            if v.causality not in SETTABLE or v.variability == "constant" \
                    or v.initial == "calculated":
                raise SspError(f"{here}: {c.name}.{p.name} is {v.causality!r} "
                               f"(initial {v.initial!r}), not a settable parameter or input")
            if v.type != p.type:
                raise SspError(f"{here} is ssv:{p.type}, but {c.name}.{p.name} is {v.type} "
                               f"(write ssv:{v.type})")
            unit = variable_unit(v)
            if p.type == "Real" and None not in (p.unit, unit) and p.unit != unit:
                raise SspError(f"{here} has unit {p.unit!r}, but {c.name}.{p.name} is in "
                               f"{unit!r} (no unit conversion: give the value in {unit})")
            check_range(here, c.name, v, p.value)
            values[c.name][p.name] = p.value
    if complete:
        missing = [n for n in package.default_set.parameters if n not in pset.parameters]
        if missing:
            raise SspError(f"{pset.where} does not set {', '.join(missing)}, which the "
                           f"package's {package.bound} sets (a parameter set replaces the "
                           "bound one; the FMUs' defaults would take over)")
    return values
