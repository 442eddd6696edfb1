"""The SSP package model: namespaces, the XML files, the data read from them.

The constants and namespaces of SSP 1.0, the safe XML parser and the
schemas (:func:`schema_path`), the dataclasses a checked package is made
of (:class:`Package`, :class:`Component`, :class:`Link`,
:class:`ParameterSet`), units as base-unit dicts (SI exponents, factor,
offset) and the writing of parameter sets (:func:`parameter_set_xml`).
Reading and checking a package: :mod:`nrm.experiments.ssp_checks`.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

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
FMU_MIME = "application/x-fmu-sharedlibrary"
SSV_MIME = "application/x-ssp-parameter-set"
TYPES = ("Real", "Integer", "Boolean")
SETTABLE = ("parameter", "input")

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


def refuse_doctype(data, where):
    """Refuse an XML file that declares a DOCTYPE in its first 64 KiB (the
    parse afterwards catches one placed later)."""
    head = data[:1 << 16].upper() if isinstance(data, bytes) else b""
    if any(d in head for d in _DOCTYPE):
        raise SspError(f"{where}: a DOCTYPE declaration (DTD, entities) is not allowed "
                       "in SSP files")


def parse_xml(data, where):
    """Parse one XML file of a package, safely: a DOCTYPE (and so any
    entity definition, internal or external) is refused before parsing,
    entities are never resolved, nothing is fetched from the network, and
    libxml2's limits on amplification and depth stay on (no huge_tree)."""
    from lxml import etree
    refuse_doctype(data, where)
    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False,
                             huge_tree=False, remove_comments=False)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as e:
        raise SspError(f"{where} is not well-formed XML: {one_line(e)}") from None
    info = root.getroottree().docinfo
    if info.doctype or info.internalDTD is not None or info.externalDTD is not None:
        raise SspError(f"{where}: a DOCTYPE declaration (DTD, entities) is not allowed "
                       "in SSP files")
    return root


def validate(root, schema, where):
    s = _schema(schema)
    if not s.validate(root):
        e = s.error_log[0]
        raise SspError(f"{where} does not validate against the SSP 1.0 schema "
                       f"{schema} (line {e.line}): {one_line(e.message)}")


def one_line(x):
    return " ".join(str(x).split())


def qname(prefix, local):
    return f"{{{NS[prefix]}}}{local}"


def local_name(el):
    return el.tag.split("}", 1)[-1] if isinstance(el.tag, str) else ""


def check_prefixes(root, where):
    for el in root.iter():
        if not isinstance(el.tag, str) or not el.tag.startswith("{"):
            continue
        uri = el.tag[1:].split("}", 1)[0]
        want = PREFIX_OF.get(uri)
        if want is not None and el.prefix != want:
            raise SspError(f"{where} line {el.sourceline}: element <{el.prefix or ''}:"
                           f"{local_name(el)}> must use the prefix {want}: for {uri} "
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
    """A checked SSP package (see :func:`nrm.experiments.ssp_checks.read_package`)."""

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

EXPONENTS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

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

def unit_dict(base):
    return {k: getattr(base, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad",
                                          "factor", "offset")}

# --- writing ---------------------------------------------------------------

def number_text(x):
    return repr(float(x))


def parameter_set_xml(name, parameters, units=None, description=None):
    """The bytes of a ``.ssv``: ``parameters`` is a list of :class:`Parameter`,
    ``units`` the base-unit dicts of the units they name (written as ssv:Units)."""
    from lxml import etree
    root = etree.Element(qname("ssv", "ParameterSet"), nsmap={"ssv": NS["ssv"], "ssc": NS["ssc"]})
    root.set("version", SSP_VERSION)
    root.set("name", name)
    if description:
        root.set("description", description)
    ps = etree.SubElement(root, qname("ssv", "Parameters"))
    used = []
    for p in parameters:
        el = etree.SubElement(etree.SubElement(ps, qname("ssv", "Parameter"), name=p.name),
                              qname("ssv", p.type))
        if p.type == "Real":
            el.set("value", number_text(p.value))
            if p.unit is not None:
                el.set("unit", p.unit)
                if p.unit not in used:
                    used.append(p.unit)
        elif p.type == "Integer":
            el.set("value", str(int(p.value)))
        else:
            el.set("value", "true" if p.value else "false")
    if used and units:
        units_el = etree.SubElement(root, qname("ssv", "Units"))
        for u in used:
            unit_element(units_el, u, units[u])
    return serialize(root)


def unit_element(parent, name, base):
    from lxml import etree
    el = etree.SubElement(parent, qname("ssc", "Unit"), name=name)
    b = etree.SubElement(el, qname("ssc", "BaseUnit"))
    for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
        if base.get(k):
            b.set(k, str(int(base[k])))
    if base.get("factor", 1.0) != 1.0:
        b.set("factor", number_text(base["factor"]))
    if base.get("offset", 0.0) != 0.0:
        b.set("offset", number_text(base["offset"]))
    return el


def serialize(root):
    from lxml import etree
    etree.indent(root, space="  ")
    return XML_DECLARATION + etree.tostring(root, encoding="UTF-8", pretty_print=True)


def fmu_units(model_description):
    """``{unit name: base unit dict}`` of an FMU's UnitDefinitions."""
    return {u.name: unit_dict(u.baseUnit) if u.baseUnit is not None else {}
            for u in model_description.unitDefinitions}
