"""SSP 1.0 packages: read, check, run with our own master, write parameter sets.

An SSP package (``.ssp``) is a zip archive with ``SystemStructure.ssd`` at
its root (the components, their connectors, the connections and a
DefaultExperiment), the FMUs and the parameter sets (``.ssv``) it uses.

:func:`read_package` opens a package and checks it completely before any
FMU runs: the official SSP 1.0 schemas that fmpy ships
(:func:`schema_path`), then the subset of SSP that common engines were
found to accept (:data:`ENGINE_RULES`), then every connector, connection
and parameter against the FMUs' model descriptions. Every problem raises
:class:`SspError` (a ValueError) with one line naming the element.

:func:`run_package` runs a package with :class:`nrm.experiments.cosim.System`,
our fixed-step master over fmpy FMU instances: it applies the chosen
parameter set, the DefaultExperiment and the connections' linear
transformations (as ``Connection(factor, offset)``). fmpy's own
``fmpy.ssp.simulate_ssp`` ignores all three: it never applies the SSD's
parameter bindings (only a parameter set passed as an argument), runs from
0 to 1 s unless told otherwise, and looks for ``ssd:LinearTransformation``
where SSP 1.0 puts ``ssc:LinearTransformation``.

Parameter sets: every component has the same list of ParameterBindings,
each a ``.ssv`` file of the package; the first is the bound set (what
libcosim and a plain run apply), the others let Ecos find a set by the name
its ``init`` gives. The names in it are plain FMU variable
names; each parameter is applied to every component that has a variable of
that name (SSP 1.0: names without a matching variable are ignored), so one
file holds a whole patient, exercise and device. A run selects another
``.ssv`` of the package by its file name without extension (all bindings
then point to it), or a file from outside the package. Other engines pick
sets differently (libcosim: each component's first binding; Ecos: only the
set its ``init`` names; fmpy: none): :func:`retarget` writes a copy of a
package bound to another set for them.

The project's packages (:data:`LAYOUTS`: ``LumbarTraining``,
``LumbarInverse``) are built by ``ssp/make_ssp.py``; their layouts and
parameter values (:func:`set_values`) live here so that
:func:`export_parameter_set` can write a new patient's set without the
source tree.
"""

import io
import math
import os
import re
import tempfile
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np

from nrm.fmi.bounds import range_text
from nrm.limits import limit

SSD_NAME = "SystemStructure.ssd"
XML_DECLARATION = b'<?xml version="1.0" encoding="UTF-8"?>\n'
SSP_VERSION = "1.0"
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
}
PREFIX_OF = {uri: prefix for prefix, uri in NS.items()}
#: The Open Simulation Platform's annotation of the DefaultExperiment that
#: carries the fixed step size (libcosim reads it; SSP 1.0 has no step size).
OSP_ANNOTATION = "com.opensimulationplatform"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
FMU_MIME = "application/x-fmu-sharedlibrary"
SSV_MIME = "application/x-ssp-parameter-set"
TYPES = ("Real", "Integer", "Boolean")
SETTABLE = ("parameter", "input")

#: The subset of SSP 1.0 that libcosim, Ecos and fmpy all read the same way
#: (checked by :func:`read_package` beyond the schemas).
ENGINE_RULES = (
    'the root file is SystemStructure.ssd and its version is "1.0"',
    "the SSP namespaces carry the prefixes ssd, ssc, ssv (engines match the "
    "literal prefixed names)",
    "one system of FMU components; no sub-systems, signal dictionaries, "
    "parameter mappings or system connectors",
    "every connector has a type element (ssc:Real with a unit, ssc:Integer or "
    "ssc:Boolean) and carries its FMU variable's name, causality, type and unit",
    "every unit named is defined in ssd:Units",
    "every connection runs from an output (start) to an input (end) of the same "
    "type; where the units differ it has an ssc:LinearTransformation and "
    'suppressUnitConversion="true"',
    "every component has the same ParameterBindings, each a source .ssv in the package, "
    "no prefix, no inline values, each set once; the first is the bound set, the same "
    "ssv:ParameterSet for all",
    "parameters use plain FMU variable names and the FMU's exact types "
    "(ssv:Real, ssv:Integer, ssv:Boolean) and units",
)


class SspError(ValueError):
    """A package, parameter set or request that cannot be used (one line)."""


# --- schemas and XML ---------------------------------------------------------

_SCHEMAS = {}


def schema_path(name="SystemStructureDescription.xsd"):
    """The official SSP 1.0 schema file ``name`` as shipped with fmpy."""
    import fmpy
    return Path(fmpy.__file__).resolve().parent / "ssp" / "schema" / name


def _schema(name):
    from lxml import etree
    if name not in _SCHEMAS:
        _SCHEMAS[name] = etree.XMLSchema(file=str(schema_path(name)))
    return _SCHEMAS[name]


#: A document type declaration in any encoding lxml reads (SSP files have
#: none; it is where entity bombs and external entities live).
_DOCTYPE = tuple("<!DOCTYPE".encode(c) for c in ("ascii", "utf-16-le", "utf-16-be",
                                                  "utf-32-le", "utf-32-be"))


def _refuse_doctype(data, where):
    """Refuse an XML file that declares a DOCTYPE in its first 64 KiB (the
    parse afterwards catches one placed later)."""
    head = data[:1 << 16].upper() if isinstance(data, bytes) else b""
    if any(d in head for d in _DOCTYPE):
        raise SspError(f"{where}: a DOCTYPE declaration (DTD, entities) is not allowed "
                       "in SSP files")


def _parse_xml(data, where):
    """Parse one XML file of a package, safely: a DOCTYPE (and so any
    entity definition, internal or external) is refused before parsing,
    entities are never resolved, nothing is fetched from the network, and
    libxml2's limits on amplification and depth stay on (no huge_tree)."""
    from lxml import etree
    _refuse_doctype(data, where)
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False,
                             huge_tree=False, remove_comments=False)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as e:
        raise SspError(f"{where} is not well-formed XML: {_one_line(e)}") from None
    info = root.getroottree().docinfo
    if info.doctype or info.internalDTD is not None or info.externalDTD is not None:
        raise SspError(f"{where}: a DOCTYPE declaration (DTD, entities) is not allowed "
                       "in SSP files")
    return root


def _validate(root, schema, where):
    s = _schema(schema)
    if not s.validate(root):
        e = s.error_log[0]
        raise SspError(f"{where} does not validate against the SSP 1.0 schema "
                       f"{schema} (line {e.line}): {_one_line(e.message)}")


def _one_line(x):
    return " ".join(str(x).split())


def _q(prefix, local):
    return f"{{{NS[prefix]}}}{local}"


def _local(el):
    return el.tag.split("}", 1)[-1] if isinstance(el.tag, str) else ""


def _check_prefixes(root, where):
    for el in root.iter():
        if not isinstance(el.tag, str) or not el.tag.startswith("{"):
            continue
        uri = el.tag[1:].split("}", 1)[0]
        want = PREFIX_OF.get(uri)
        if want is not None and el.prefix != want:
            raise SspError(f"{where} line {el.sourceline}: element <{el.prefix or ''}:"
                           f"{_local(el)}> must use the prefix {want}: for {uri} "
                           "(libcosim and Ecos match the literal prefixed names)")


# --- data --------------------------------------------------------------------

@dataclass(frozen=True)
class Connector:
    name: str
    kind: str
    type: str
    unit: str = None


@dataclass
class Component:
    name: str
    source: str                      # path of the FMU inside the package
    connectors: dict                 # name -> Connector, in SSD order
    binding: str                     # path of the bound .ssv inside the package
    bindings: tuple = ()             # every binding's .ssv, the bound one first
    model_description: object = None
    variables: dict = field(default_factory=dict)

    @property
    def fmu_name(self):
        return PurePosixPath(self.source).name


@dataclass(frozen=True)
class Link:
    """A connection ``dst = factor * src + offset``; ends are ``(component, connector)``."""

    src: tuple
    dst: tuple
    factor: float = 1.0
    offset: float = 0.0
    transformed: bool = False
    suppress_unit_conversion: bool = False

    def __str__(self):
        return f"{self.src[0]}.{self.src[1]} -> {self.dst[0]}.{self.dst[1]}"


@dataclass(frozen=True)
class Parameter:
    name: str
    type: str           # Real, Integer or Boolean
    value: object       # float, int or bool
    unit: str = None


@dataclass
class ParameterSet:
    """One ``.ssv``: its ParameterSet ``name`` and ``parameters`` by name."""

    name: str
    parameters: dict
    where: str                          # file name, for messages
    description: str = None
    file: str = None                    # path inside the package, or the file's name
    units: dict = field(default_factory=dict)   # its ssv:Units, name -> base unit dict

    @property
    def stem(self):
        return PurePosixPath(self.where).stem


@dataclass
class Package:
    """A checked SSP package (see :func:`read_package`)."""

    path: Path
    name: str
    components: dict                    # name -> Component, in SSD order
    links: list
    start_time: float
    stop_time: float                    # None if the package gives none
    step: float                         # None if the package gives none
    bound: str                          # the .ssv every binding names
    parameter_sets: dict                # stem -> ParameterSet, every .ssv in the package
    units: dict                         # unit name -> base unit dict
    entries: dict = field(repr=False, default_factory=dict)   # zip name -> bytes
    ssd: object = field(repr=False, default=None)             # lxml root

    @property
    def default_set(self):
        """The parameter set the bindings name."""
        return self.parameter_sets[PurePosixPath(self.bound).stem]

    def outputs(self):
        """``(component, connector)`` of every output connector, in SSD order."""
        return [(c.name, k.name) for c in self.components.values()
                for k in c.connectors.values() if k.kind == "output"]

    def connector(self, end):
        return self.components[end[0]].connectors[end[1]]


# --- reading -----------------------------------------------------------------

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
        raise SspError(f"{path.name} is not a readable zip archive: {_one_line(e)}") from None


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
    root = _parse_xml(data, where)
    if root.tag != _q("ssv", "ParameterSet"):
        raise SspError(f"{where}: the root element is <{_local(root)}>, not ssv:ParameterSet")
    _validate(root, "SystemStructureParameterValues.xsd", where)
    _check_prefixes(root, where)
    if root.get("version") != SSP_VERSION:
        raise SspError(f"{where}: ssv:ParameterSet version={root.get('version')!r}; "
                       f'the engines accept "{SSP_VERSION}" only')
    parameters = {}
    for p in root.iterfind("ssv:Parameters/ssv:Parameter", NS):
        name = p.get("name")
        here = f"{where} line {p.sourceline}: parameter {name!r}"
        kinds = [c for c in p if isinstance(c.tag, str) and _local(c) != "Annotations"]
        kind = _local(kinds[0])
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
                       f"{_one_line(e)}") from None
    _refuse_doctype(xml, f"{where}: {component.source}: modelDescription.xml")
    try:
        md = read_model_description(io.BytesIO(data), validate=True)
    except Exception as e:
        raise SspError(f"{where}: {component.source} is not a valid FMU: {_one_line(e)}") from None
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
        raise SspError(f"{where}: {component.source} is not a readable FMU: {_one_line(e)}") \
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


EXPONENTS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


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


def unit_text(base):
    """A base unit dict as text, e.g. ``kg.m2.s-2 (factor 1, offset 0)``."""
    dims = ".".join(f"{k}{'' if base[k] == 1 else base[k]}" for k in EXPONENTS
                    if base.get(k)) or "1"
    return f"{dims} (factor {base.get('factor', 1.0)!r}, offset {base.get('offset', 0.0)!r})"


def same_unit(a, b):
    """Base unit dicts ``a`` and ``b`` define the same unit."""
    return all(int(a.get(k, 0)) == int(b.get(k, 0)) for k in EXPONENTS) and \
        math.isclose(a.get("factor", 1.0), b.get("factor", 1.0), rel_tol=1e-12) and \
        math.isclose(a.get("offset", 0.0), b.get("offset", 0.0), rel_tol=1e-12, abs_tol=1e-12)


def _check_units_against_fmus(units, components, where):
    """Every unit of ``units`` that an FMU of ``components`` also defines
    (with a BaseUnit) must be defined the same way."""
    for c in components:
        for name, base in fmu_units(c.model_description).items():
            if name in units and base and not same_unit(units[name], base):
                raise SspError(f"{where}: unit {name!r} is {unit_text(units[name])}, but "
                               f"{c.fmu_name} (component {c.name!r}) defines it as "
                               f"{unit_text(base)}")


def require_si(units, where):
    """Refuse units that are not coherent SI (base factor 1, offset 0): the
    project's packages carry SI units only."""
    for name, base in units.items():
        if base and (base.get("factor", 1.0) != 1.0 or base.get("offset", 0.0) != 0.0):
            raise SspError(f"{where}: unit {name!r} is {unit_text(base)}, not an SI unit "
                           "(base factor 1, offset 0); the project's packages carry SI "
                           "units only")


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


def _unit_dict(base):
    return {k: getattr(base, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad",
                                          "factor", "offset")}


def read_package(path):
    """Open and check the SSP package ``path``; return a :class:`Package`.

    Raises :class:`SspError` naming the element for anything that is not
    a well-formed, schema-valid package in the engine subset
    (:data:`ENGINE_RULES`) consistent with its FMUs.
    """
    path = Path(path)
    pkg = path.name
    entries = _entries(path)
    if SSD_NAME not in entries:
        others = [n for n in entries if n.endswith(".ssd")]
        hint = f" (it holds {', '.join(others)}; the engines read only {SSD_NAME})" if others else ""
        raise SspError(f"{pkg}: no {SSD_NAME} at the root of the archive{hint}")
    where = f"{pkg}: {SSD_NAME}"
    root = _parse_xml(entries[SSD_NAME], where)
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise SspError(f"{where}: the root element is <{_local(root)}>, "
                       "not ssd:SystemStructureDescription")
    _validate(root, "SystemStructureDescription.xsd", where)
    _check_prefixes(root, where)
    if root.get("version") != SSP_VERSION:
        raise SspError(f"{where}: version={root.get('version')!r}; the engines accept "
                       f'"{SSP_VERSION}" only')

    units = _read_units(root, "ssd", where)

    system = root.find("ssd:System", NS)
    for child in system:
        if _local(child) in ("Connectors", "SignalDictionaries"):
            raise SspError(f"{where} line {child.sourceline}: ssd:{_local(child)} of the "
                           "system are outside the engine subset (connect components directly)")
    components = {}
    elements = system.find("ssd:Elements", NS)
    for el in (elements if elements is not None else []):
        if not isinstance(el.tag, str):
            continue
        if el.tag != _q("ssd", "Component"):
            raise SspError(f"{where} line {el.sourceline}: <{el.prefix}:{_local(el)}> is "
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
    listed = {c.bindings for c in components.values()}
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
    if len(bound) != 1 or len(listed) != 1:
        listing = "; ".join(f"{c.name} -> {', '.join(c.bindings)}"
                            for c in components.values())
        raise SspError(f"{where}: the components' ParameterBindings name different files "
                       f"({listing}); the engine subset wants one parameter set for all")
    if len(names) != 1:
        raise SspError(f"{where}: the bound parameter sets have different names {sorted(names)}")
    order = listed.pop()
    if len(set(order)) != len(order):
        raise SspError(f"{where}: the ParameterBindings name a parameter set twice "
                       f"({', '.join(order)})")
    set_names = [sets[PurePosixPath(b).stem].name for b in order]
    if len(set(set_names)) != len(set_names):
        raise SspError(f"{where}: the bound parameter sets share a name ({set_names}); "
                       "Ecos picks a set by its name")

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
                    if _local(el) == "FixedStepAlgorithm" and el.get("baseStepSize"):
                        step = float(el.get("baseStepSize"))
    _check_experiment(start, stop, step, f"{where}: DefaultExperiment")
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


def _check_experiment(start, stop, step, where):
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
        ktype = _local(types[0])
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
    if not bindings:
        raise SspError(f"{here} has no ParameterBinding; the engine subset wants at least one")
    paths = tuple(_binding(b, where, name, entries) for b in bindings)
    return Component(name, source, connectors, paths[0], paths)


def _binding(b, where, name, entries):
    """The package path of the ``.ssv`` that ParameterBinding ``b`` names."""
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
    return binding


def _variable_unit(v):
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
    declared = _variable_unit(v)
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
    other = [x for x in el if isinstance(x.tag, str) and _local(x).endswith("Transformation")
             and _local(x) != "LinearTransformation"]
    if other:
        raise SspError(f"{here}: ssc:{_local(other[0])} is outside the engine subset")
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
            unit = _variable_unit(v)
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


# --- choosing a parameter set -------------------------------------------------

def choose_parameter_set(package, name=None, file=None):
    """The parameter set to apply: the bound one, ``name`` (a ``.ssv`` of the
    package by file name without extension) or the external ``file``."""
    if name is not None and file is not None:
        raise SspError("give either a parameter set name or a parameter set file, not both")
    if file is not None:
        file = Path(file)
        try:
            data = file.read_bytes()
        except OSError as e:
            raise SspError(f"parameter set file {file}: {e.strerror or e}") from None
        pset = read_parameter_set(data, file.name)
    elif name is not None:
        if name not in package.parameter_sets:
            raise SspError(f"{package.path.name} has no parameter set {name!r}; it has "
                           f"{', '.join(package.parameter_sets)}")
        pset = package.parameter_sets[name]
    else:
        pset = package.default_set
    return pset, check_parameter_set(package, pset, complete=True)


# --- running -----------------------------------------------------------------

@dataclass
class SspRun:
    """Result of :func:`run_package`: ``time`` [s] and one column per output connector."""

    package: str
    parameter_set: str          # the .ssv used (file name)
    parameter_set_name: str     # its ssv:ParameterSet name
    start_time: float
    stop_time: float
    step: float
    time: np.ndarray
    columns: list               # [(component, connector, type, unit, values)]

    def __getitem__(self, key):
        comp, var = key.split(".", 1) if isinstance(key, str) else key
        for c, v, _, _, values in self.columns:
            if (c, v) == (comp, var):
                return values
        raise KeyError(key)

    def final(self):
        """``{"component.connector": last value}`` (int for Integer, bool for Boolean)."""
        return {f"{c}.{v}": _typed(t, values[-1]) for c, v, t, _, values in self.columns}


def _typed(t, x):
    if t == "Real" or not math.isfinite(x):
        return float(x)
    return int(round(x)) if t == "Integer" else bool(round(x))


def _grid(start, stop, step):
    _check_experiment(start, stop if stop is not None and math.isfinite(stop) and stop > start
                      else None, None, "the experiment")
    if not (step is not None and math.isfinite(step) and step > 0):
        raise SspError(f"step = {step!r} s must be > 0")
    if not (stop is not None and math.isfinite(stop) and stop > start):
        raise SspError(f"stop time = {stop!r} s must be after the start time {start:g} s")
    longest = limit("ssp_stop_time").hi   # a run's simulated time: nrm.limits
    if stop - start > longest:
        raise SspError(f"stop time - start time = {stop - start:g} s; allowed: at most "
                       f"{longest:g} s (ssp_stop_time)")
    most = limit("ssp_steps").hi          # a run's rows: nrm.limits
    if (stop - start) / step > most:
        raise SspError(f"{stop - start:g} s in steps of {step:g} s are "
                       f"{(stop - start) / step:.6g} steps; allowed: at most {most} "
                       "(ssp_steps)")
    n = round((stop - start) / step)
    if n < 1 or abs(start + n * step - stop) > 1e-9 * max(1.0, abs(stop)):
        raise SspError(f"stop time - start time = {stop - start:g} s must be a whole multiple "
                       f"of the step {step:g} s")
    return n


def run_package(path, parameter_set=None, parameter_set_file=None, stop_time=None, step=None):
    """Run the package with our master (:class:`nrm.experiments.cosim.System`).

    ``parameter_set``: a ``.ssv`` of the package by file name without
    extension (default: the one the bindings name); ``parameter_set_file``:
    a ``.ssv`` from outside instead. ``stop_time`` and ``step`` [s] default
    to the DefaultExperiment's stopTime and its fixed-step annotation.
    """
    from nrm.experiments.cosim import Connection, System
    from nrm.fmi.session import FmuError

    package = read_package(path)
    pset, values = choose_parameter_set(package, parameter_set, parameter_set_file)
    start = package.start_time
    stop = package.stop_time if stop_time is None else float(stop_time)
    if stop is None:
        raise SspError(f"{package.path.name} has no DefaultExperiment stopTime: give the stop time")
    h = package.step if step is None else float(step)
    if h is None:
        raise SspError(f"{package.path.name} gives no step size (DefaultExperiment annotation "
                       f"{OSP_ANNOTATION}): give the step")
    _grid(start, stop, h)
    connections = [Connection(link.src, link.dst, link.factor, link.offset)
                   for link in package.links]
    outputs = package.outputs()
    with tempfile.TemporaryDirectory(prefix="nrm_ssp_") as tmp:
        paths = {}
        for i, c in enumerate(package.components.values()):
            paths[c.name] = Path(tmp) / f"component{i}.fmu"
            paths[c.name].write_bytes(package.entries[c.source])
        system = None
        try:
            system = System(paths, connections, values)
            result = system.run(stop, h, outputs, start_time=start)
        except (FmuError, RuntimeError, OSError) as e:
            culprit = next((n for n, s in (system.sessions.items() if system else ())
                            if any(str(e) in m for _, _, m in s.messages)), None)
            raise SspError(f"{package.path.name} with parameter set {pset.stem!r}: "
                           f"{culprit + ': ' if culprit else ''}{_one_line(e)}") from None
        finally:
            if system is not None:
                system.close()
    columns = []
    for comp, var in outputs:
        k = package.connector((comp, var))
        unit = (k.unit if k.unit is not None else "") if k.type == "Real" else "1"
        columns.append((comp, var, k.type, unit,   # "": the FMU declares no unit
                        np.asarray(result[(comp, var)])))
    return SspRun(package.path.name, pset.file, pset.name, start, stop, h,
                  np.asarray(result.time), columns)


def _format(t, x):
    if t == "Real":
        return repr(float(x))
    if not math.isfinite(x):
        return "nan"
    return str(int(round(x)))


def csv_header(run):
    return ["time [s]"] + [f"{c}.{v} [{u}]" for c, v, _, u, _ in run.columns]


def csv_bytes(run):
    """``run`` as CSV bytes (``name [unit]`` header; Booleans as 0/1)."""
    lines = [",".join(csv_header(run))]
    types = [t for _, _, t, _, _ in run.columns]
    data = [values for _, _, _, _, values in run.columns]
    for i, t in enumerate(run.time):
        lines.append(",".join([repr(float(t))] + [_format(ty, col[i])
                                                   for ty, col in zip(types, data)]))
    return ("\n".join(lines) + "\n").encode()


def write_csv(run, output):
    """Write ``run`` as CSV (see :func:`csv_bytes`) to ``output``, atomically."""
    write_atomic(output, csv_bytes(run))


def write_atomic(output, data):
    """Write bytes to ``output`` through a temporary file in the same folder
    and :func:`os.replace`: a failure leaves no partial file and an existing
    file untouched."""
    output = Path(output)
    folder = output.parent if str(output.parent) else Path(".")
    if not folder.is_dir():
        raise SspError(f"cannot write {output}: folder {folder} does not exist")
    partial = folder / f".{output.name}.{uuid.uuid4().hex}.tmp"
    try:
        with open(partial, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(partial, output)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise


# --- writing parameter sets and packages --------------------------------------

def _number(x):
    return repr(float(x))


def parameter_set_xml(name, parameters, units=None, description=None):
    """The bytes of a ``.ssv``: ``parameters`` is a list of :class:`Parameter`,
    ``units`` the base-unit dicts of the units they name (written as ssv:Units)."""
    from lxml import etree
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]})
    root.set("version", SSP_VERSION)
    root.set("name", name)
    if description:
        root.set("description", description)
    ps = etree.SubElement(root, _q("ssv", "Parameters"))
    used = []
    for p in parameters:
        el = etree.SubElement(etree.SubElement(ps, _q("ssv", "Parameter"), name=p.name),
                              _q("ssv", p.type))
        if p.type == "Real":
            el.set("value", _number(p.value))
            if p.unit is not None:
                el.set("unit", p.unit)
                if p.unit not in used:
                    used.append(p.unit)
        elif p.type == "Integer":
            el.set("value", str(int(p.value)))
        else:
            el.set("value", "true" if p.value else "false")
    if used and units:
        units_el = etree.SubElement(root, _q("ssv", "Units"))
        for u in used:
            unit_element(units_el, u, units[u])
    return _serialize(root)


def unit_element(parent, name, base):
    from lxml import etree
    el = etree.SubElement(parent, _q("ssc", "Unit"), name=name)
    b = etree.SubElement(el, _q("ssc", "BaseUnit"))
    for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
        if base.get(k):
            b.set(k, str(int(base[k])))
    if base.get("factor", 1.0) != 1.0:
        b.set("factor", _number(base["factor"]))
    if base.get("offset", 0.0) != 0.0:
        b.set("offset", _number(base["offset"]))
    return el


def _serialize(root):
    from lxml import etree
    etree.indent(root, space="  ")
    return XML_DECLARATION + etree.tostring(root, encoding="UTF-8", pretty_print=True)


def fmu_units(model_description):
    """``{unit name: base unit dict}`` of an FMU's UnitDefinitions."""
    return {u.name: _unit_dict(u.baseUnit) if u.baseUnit is not None else {}
            for u in model_description.unitDefinitions}


def typed_parameters(values, components):
    """:class:`Parameter` list for ``values`` ``{name: value}``, typed and
    united as the FMU variables of that name in ``components`` (a list of
    ``(name, model_description)``); a name no component has is an error."""
    out = []
    for name, value in values.items():
        found = [(c, v) for c, md in components for v in md.modelVariables if v.name == name]
        if not found:
            raise SspError(f"parameter {name!r} matches no variable of "
                           f"{', '.join(c for c, _ in components)}")
        types = {v.type for _, v in found}
        if len(types) != 1:
            raise SspError(f"parameter {name!r} has different types in "
                           f"{', '.join(f'{c} ({v.type})' for c, v in found)}")
        for c, w in found:
            check_range(f"parameter {name!r}", c, w, value)
        v = found[0][1]
        if v.type == "Real":
            out.append(Parameter(name, "Real", float(value), _variable_unit(v)))
        elif v.type == "Integer":
            out.append(Parameter(name, "Integer", int(value)))
        elif v.type == "Boolean":
            out.append(Parameter(name, "Boolean", bool(value)))
        else:
            raise SspError(f"parameter {name!r}: {v.type} is outside the engine subset")
    return out


# --- subjects ------------------------------------------------------------------

#: The parameters of a parameter set that describe the patient (the rest
#: describe the exercise, the device and the controller).
PATIENT_PARAMETERS = ("M_max", "T_fat", "fit_min", "T_s", "T_rec", "Theta", "r_load",
                      "h_S", "m_P", "r0", "m_stack")


#: The stack rule's margin: a stack for N repetitions lies at the midpoint of
#: the subject's simulated N-RM and (N+1)-RM where these differ by more than
#: twice this fraction of the N-RM, else this fraction below the N-RM.  At
#: the simulated N-RM itself the N-th repetition needs an activation of
#: 0.9997-0.99996 (a knife edge any rounding or coupling delay flips); 0.5 %
#: lighter alone can fall below the (N+1)-RM (default set: 11 repetitions).
#: The midpoint keeps the label true on both sides: the N repetitions need at
#: most 1 - STACK_ACTIVATION_MARGIN, the (N+1)-th at least 1 +
#: STACK_ACTIVATION_MARGIN (ssp/README.md, tests/test_ssp_engines.py).
STACK_MARGIN = 0.002

#: The fraction below the N-RM where the (N+1)-RM lies within twice
#: STACK_MARGIN of it (the subject's fitness settles: the load is lifted for
#: good, so only the lower side matters).
STACK_MARGIN_SETTLED = 0.005

#: The activation margin every packaged set's label keeps on both sides.
STACK_ACTIVATION_MARGIN = 0.0015


def stack_mass(subject, reps=10, session=None, margin=STACK_MARGIN):
    """The weight stack [kg] for ``subject`` and ``reps`` repetitions: the
    midpoint of the simulated ``reps``-RM and (``reps`` + 1)-RM (Table 1's
    m_sim) where these differ by more than ``2 margin`` of the ``reps``-RM,
    else the ``reps``-RM less :data:`STACK_MARGIN_SETTLED`; rounded down to
    0.01 kg.  ``margin = 0`` gives the simulated ``reps``-RM itself."""
    from nrm.experiments.repetition_maximum import simulated_nrm
    m_n = simulated_nrm(subject, reps, session=session).load_kg
    if margin == 0.0:
        load = m_n
    else:
        m_next = simulated_nrm(subject, reps + 1, session=session).load_kg
        if m_n - m_next > 2.0 * margin * m_n:
            load = 0.5 * (m_n + m_next)
        else:
            load = m_n * (1.0 - STACK_MARGIN_SETTLED)
    return math.floor(load * 100.0 + 1e-9) / 100.0


def subject_parameters(subject, m_stack):
    """FMU parameter values of ``subject`` (nrm's :class:`nrm.subject.Subject`
    mapping: Table 2) for the trunk, the trainer (r0 = 0.22 h_S, ``m_stack``
    [kg]) and the controller's nominal model; own load m = 0."""
    p = dict(subject.fmu_parameters())
    p.update(h_S=subject.shoulder_height, m_P=subject.body_mass, m=0.0,
             r0=p["r_load"], m_stack=float(m_stack))
    return p


def patient_set(template, subject, m_stack, name, units=None, description=None):
    """A parameter set for a new patient: ``template`` (a :class:`ParameterSet`,
    e.g. a package's bound set) with the patient's values
    (:data:`PATIENT_PARAMETERS`) replaced; returns the ``.ssv`` bytes."""
    values = subject_parameters(subject, m_stack)
    params = []
    for p in template.parameters.values():
        if p.name in PATIENT_PARAMETERS:
            params.append(Parameter(p.name, p.type, type(p.value)(values[p.name]), p.unit))
        else:
            params.append(p)
    return parameter_set_xml(name, params, units, description)


# --- the project's packages ----------------------------------------------------

@dataclass(frozen=True)
class Layout:
    """One package: components ``(instance, FMU model identifier)``,
    connections ``(src, output, dst, input[, factor, offset])``, the
    parameter values the package fixes (e.g. the trunk's mode), the
    DefaultExperiment and the models whose every parameter the parameter
    sets spell out (the device and the controller: the knobs a device
    engineer turns)."""

    name: str
    description: str
    components: tuple
    connections: tuple
    fixed: dict = field(default_factory=dict)
    stop_time: float = 60.0
    step: float = 0.01
    spelled_out: tuple = ("TrainerDevice", "ActivationController")
    on_reference: bool = False      # the trunk starts on the reference motion


TRAINING = Layout(
    "LumbarTraining",
    "Virtual N-RM test: the LumbarExtensor trunk (mode 1, dynamic) lifts the weight "
    "stack of a TrainerDevice, driven by the ActivationController's activation; "
    "SI units",
    (("trunk", "LumbarExtensor"), ("trainer", "TrainerDevice"),
     ("controller", "ActivationController")),
    (("trainer", "M_load", "trunk", "M_ext"),
     ("trunk", "phi", "trainer", "phi"),
     ("trunk", "omega", "trainer", "omega"),
     ("trunk", "alpha", "trainer", "alpha"),
     ("trunk", "phi", "controller", "phi"),
     ("trunk", "omega", "controller", "omega"),
     ("trainer", "M_load", "controller", "M_resist"),
     ("controller", "a", "trunk", "a")),
    fixed={"mode": 1},
    on_reference=True,
)

INVERSE = Layout(
    "LumbarInverse",
    "Required activation for the reference motion against a TrainerDevice: the "
    "LumbarExtensor trunk in mode 3 (inverse), own load 0, the device's moment "
    "through M_ext; SI units",
    (("trunk", "LumbarExtensor"), ("trainer", "TrainerDevice")),
    (("trainer", "M_load", "trunk", "M_ext"),
     ("trunk", "phi", "trainer", "phi"),
     ("trunk", "omega", "trainer", "omega"),
     ("trunk", "alpha", "trainer", "alpha")),
    fixed={"mode": 3},
)

LAYOUTS = {layout.name: layout for layout in (TRAINING, INVERSE)}
DEFAULT_SET = "default"
REPS = 10


def model_descriptions(layout, fmus):
    """``{model identifier: model description}`` of a layout's FMUs
    (``fmus``: ``{model identifier: path}``)."""
    from fmpy import read_model_description
    out = {}
    for _, model in layout.components:
        if model not in out:
            path = Path(fmus[model])
            if not path.is_file():
                raise SspError(f"{path.name} is missing from {path.parent}: build it with "
                               "python build_fmu.py")
            out[model] = read_model_description(str(path))
    return out


def _settable(md, name):
    return any(v.name == name and v.causality in SETTABLE for v in md.modelVariables)


def _start(v):
    if v.type == "Boolean":
        return str(v.start).lower() in ("true", "1")
    return int(v.start) if v.type == "Integer" else float(v.start)


def set_values(layout, mds, subject, m_stack):
    """``{name: value}`` of one parameter set, ordered by component and FMU.

    The subject's values (:func:`nrm.experiments.subject_parameters`)
    and the layout's fixed values (with ``on_reference`` also the trunk's
    initial state on the reference: phi0 = A0, omega0 = A1 Omega), then every other parameter of the
    spelled-out models at its FMU default; only names some component can
    set. A name several components share must mean the same value: where
    their FMU defaults differ, the build stops.
    """
    given = subject_parameters(subject, m_stack)
    given.update(layout.fixed)
    if layout.on_reference:
        # As the virtual test (nrm.experiments.virtual_test): phi(0) = A0 and
        # omega(0) = A1 Omega, the reference's own state at t = 0.
        given.update(phi0=given["A0"], omega0=given["A1"] * given["Omega"])
    defaults = {}
    for instance, model in layout.components:
        if model not in layout.spelled_out:
            continue
        for v in mds[model].modelVariables:
            if v.causality == "parameter" and v.name not in given:
                x = _start(v)
                if v.name in defaults and defaults[v.name][1] != x:
                    raise SspError(
                        f"parameter {v.name!r}: default {defaults[v.name][1]!r} in "
                        f"{defaults[v.name][0]} but {x!r} in {instance}; the shared parameter "
                        "set needs one value: give it in the layout")
                defaults.setdefault(v.name, (instance, x))
    for name, (instance, x) in defaults.items():
        for other, model in layout.components:
            for v in mds[model].modelVariables:
                if v.name == name and v.causality in SETTABLE and _start(v) != x:
                    raise SspError(
                        f"parameter {name!r}: default {x!r} in {instance} but {_start(v)!r} in "
                        f"{other}; the shared parameter set needs one value: give it in the "
                        "layout")
    values = dict(given)
    values.update({n: x for n, (_, x) in defaults.items()})
    ordered = {}
    for _, model in layout.components:
        for v in mds[model].modelVariables:
            if v.name in values and v.name not in ordered and _settable(mds[model], v.name):
                ordered[v.name] = values[v.name]
    return ordered



def export_parameter_set(subject, output, package=None, m_stack=None, reps=REPS, name=None):
    """Write the parameter set of a new patient ``subject`` to ``output``.

    With ``package`` (an ``.ssp``), the set is the package's bound set with
    the patient's values (:data:`PATIENT_PARAMETERS`) replaced, so that the
    package's exercise, device and controller settings carry over, and it
    is checked against the package. Without, it is a set for the
    LumbarTraining layout with the FMUs nrm finds (:func:`nrm.fmi.cache.fmu_path`).
    ``m_stack`` [kg] defaults to :func:`stack_mass` for ``reps`` (with the
    package's LumbarExtensor, or nrm's): the packages' stack rule, between
    the simulated ``reps``-RM and (``reps`` + 1)-RM.
    Returns ``(ParameterSet, m_stack)``.
    """
    pset, m_stack, data = parameter_set_data(subject, output, package=package,
                                             m_stack=m_stack, reps=reps, name=name)
    write_atomic(output, data)
    return pset, m_stack


def parameter_set_data(subject, output, package=None, m_stack=None, reps=REPS, name=None):
    """What :func:`export_parameter_set` writes, without writing it:
    ``(ParameterSet, m_stack, bytes)``; ``output`` (a ``.ssv`` name) only
    names the set and its messages."""
    from nrm.fmi.session import FmuSession, shared_session

    output = Path(output)
    if output.suffix != ".ssv":
        raise SspError(f"{output.name}: a parameter set file must end in .ssv")
    name = name or output.stem
    pkg = read_package(package) if package is not None else None
    if m_stack is None:
        trunk = None
        if pkg is not None:
            trunk = next((c for c in pkg.components.values() if
                          c.model_description.coSimulation.modelIdentifier == "LumbarExtensor"),
                         None)
        if trunk is None:
            m_stack = stack_mass(subject, reps, session=shared_session())
        else:
            with tempfile.TemporaryDirectory(prefix="nrm_ssp_") as tmp:
                fmu = Path(tmp) / trunk.fmu_name
                fmu.write_bytes(pkg.entries[trunk.source])
                session = FmuSession(fmu, instance_name="nrm_ssp_export")
                try:
                    m_stack = stack_mass(subject, reps, session=session)
                finally:
                    session.close()
    description = (f"Patient: M_max = {subject.M_max:.4g} N.m, T_s = {subject.T_s:.4g} s, "
                   f"fit_min = {subject.fit_min:.4g}, T_fat = {subject.T_fat:.4g} s, "
                   f"h_S = {subject.shoulder_height:g} m, m_P = {subject.body_mass:g} kg; "
                   f"weight stack m_stack = {m_stack:.2f} kg")
    if pkg is not None:
        data = patient_set(pkg.default_set, subject, m_stack, name, pkg.units,
                           description + f" (for {pkg.path.name})")
        pset = read_parameter_set(data, output.name)
        check_parameter_set(pkg, pset, complete=True)
    else:
        from nrm.fmi.cache import fmu_path
        layout = TRAINING
        mds = model_descriptions(layout, {m: fmu_path(m) for _, m in layout.components})
        units = {}
        for md in mds.values():
            units.update(fmu_units(md))
        params = typed_parameters(set_values(layout, mds, subject, m_stack),
                                  [(i, mds[m]) for i, m in layout.components])
        data = parameter_set_xml(name, params, units,
                                 description + f" (for {layout.name}.ssp)")
        pset = read_parameter_set(data, output.name)
    return pset, m_stack, data


def write_package(entries, output):
    """Write ``entries`` (``[(name, bytes)]``) as the SSP package ``output``:
    sorted by name with nrm's fixed zip metadata (see :mod:`nrm.fmi.build`),
    checked with :func:`read_package` before it replaces ``output``."""
    from nrm.fmi.build import _write_archive

    output = Path(output).resolve()
    if output.suffix != ".ssp":
        raise SspError(f"{output.name}: an SSP package must end in .ssp")
    if not output.parent.is_dir():
        raise SspError(f"cannot write {output.name}: its folder does not exist")
    partial = output.parent / f".{output.stem}.{uuid.uuid4().hex}.ssp"
    try:
        _write_archive(sorted(entries), partial)
        read_package(partial)
        os.replace(partial, output)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return output


def retarget(path, output, name=None, file=None):
    """Write a copy of package ``path`` whose bindings all name another
    parameter set: ``name`` (a ``.ssv`` of the package) or ``file`` (copied
    into ``resources/``). For engines that apply the bound set only."""
    from lxml import etree

    package = read_package(path)
    entries = dict(package.entries)
    if file is not None:
        pset, _ = choose_parameter_set(package, file=file)
        target = f"resources/{Path(file).stem}.ssv"
        data = Path(file).read_bytes()
        if target in entries and entries[target] != data:
            raise SspError(f"{package.path.name} already holds a different {target}; "
                           "rename the parameter set file")
        entries[target] = data
    else:
        pset, _ = choose_parameter_set(package, name=name)
        target = next(n for n in entries if n.endswith(".ssv") and PurePosixPath(n).stem == pset.stem)
    root = _parse_xml(package.entries[SSD_NAME], SSD_NAME)
    for group in root.iterfind(".//ssd:ParameterBindings", NS):
        first, *others = group.findall("ssd:ParameterBinding", NS)
        first.set("source", target)
        for b in others:        # one set left: every engine applies it
            group.remove(b)
    entries[SSD_NAME] = XML_DECLARATION + etree.tostring(root, encoding="UTF-8")
    return write_package(entries.items(), output)
