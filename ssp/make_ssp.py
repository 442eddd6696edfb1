"""Build the project's SSP 1.0 packages from the FMUs in dist/.

    python ssp/make_ssp.py [--dist dist] [--output-dir dist] [--package NAME]

(``python build_fmu.py --ssp`` builds the FMUs first and then runs this.)

* ``LumbarTraining.ssp``: LumbarExtensor in mode 1 (dynamic), TrainerDevice
  and ActivationController in a closed loop: trainer.M_load -> trunk.M_ext
  and controller.M_resist, trunk.phi/omega/alpha -> trainer,
  trunk.phi/omega -> controller, controller.a -> trunk.a.
* ``LumbarInverse.ssp``: LumbarExtensor in mode 3 (inverse) with own load
  m = 0 and TrainerDevice: trainer.M_load -> trunk.M_ext,
  trunk.phi/omega/alpha -> trainer.

Each package holds ``SystemStructure.ssd``, its FMUs and one parameter set
per Table 1 subject (``resources/person1.ssv`` ... ``person9.ssv``, the
subjects of ``nrm paper``: h_S calibrated so that eq. (21) gives the
published m~, m_P = 60 kg) plus ``resources/default.ssv`` (person 2 as
the FMUs' defaults: h_S = 0.68 m, m_P = 60 kg), which every component's
single ParameterBinding names. The weight stack of each set is the
subject's stack by ``ssp.stack_mass`` (through the LumbarExtensor FMU of
dist/): the midpoint of the simulated 10-RM and 11-RM (Table 1's m_sim),
or the 10-RM less 0.5 % where the two lie within 0.4 %, rounded down to
0.01 kg;
the trainer's r0 = 0.22 h_S.

Everything the packages hold is generated here from the layouts below and
the FMUs' model descriptions (connectors, units, parameter types); the
archive is written like the FMUs (entries sorted, one fixed time stamp:
``SOURCE_DATE_EPOCH`` or 1980-01-01), checked with ``nrm``'s SSP reader
and moved into place only when complete, so two builds from the same FMUs
are byte-identical and a failed build leaves nothing behind.
"""

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from nrm import __version__  # noqa: E402
from nrm.experiments import ssp  # noqa: E402

GENERATOR = f"nrm {__version__} ssp/make_ssp.py"
#: The packages this script builds (their layouts: nrm.experiments.ssp).
LAYOUTS = {layout.name: layout for layout in (ssp.TRAINING, ssp.INVERSE)}
#: The Open Simulation Platform's namespace of the DefaultExperiment's
#: annotation that carries the fixed step size (libcosim reads it).
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
AUTHOR = "nrm project"
LICENSE = "MIT"


def require_si(units, where):
    """Refuse units that are not coherent SI (base factor 1, offset 0): the
    project's packages carry SI units only."""
    for name, base in units.items():
        if base and (base.get("factor", 1.0) != 1.0 or base.get("offset", 0.0) != 0.0):
            raise ssp.SspError(f"{where}: unit {name!r} is {ssp.unit_text(base)}, not an SI unit "
                           "(base factor 1, offset 0); the project's packages carry SI "
                           "units only")


def subjects(session=None):
    """``[(stem, description, Subject)]``: default (person 2 with the FMUs'
    defaults) and Table 1's persons 1-9 as ``nrm paper`` defines them."""
    from nrm.frontends.paper import ASSUMED_BODY_MASS, TABLE1, subject_for_row
    from nrm.subject import PERSON2

    out = [(ssp.DEFAULT_SET, "Person 2 of the seed paper with the FMUs' defaults "
            "(Table 1, h_S = 0.68 m, m_P = 60 kg)", PERSON2)]
    for row in TABLE1:
        s = subject_for_row(row)
        out.append((f"person{row[0]}",
                    f"Table 1 person {row[0]}: M_max = {row[1]:g} N.m, T_fat = {row[2]:g} s, "
                    f"fit_min = {row[3]:g}; h_S = {s.shoulder_height:.4f} m chosen so that "
                    f"eq. (21) gives m~ = {row[4]:g} kg, m_P = {ASSUMED_BODY_MASS:g} kg "
                    "assumed (as nrm paper)", s))
    return out


def parameter_sets(layout, mds, session):
    """``[(stem, ssv bytes)]`` of one package, the subjects' stacks at their
    simulated 10-RM (computed with ``session``, the package's LumbarExtensor)."""
    units = {}
    for md in mds.values():
        units.update(ssp.fmu_units(md))
    components = [(i, mds[m]) for i, m in layout.components]
    out = []
    for stem, description, subject in subjects():
        m_stack = ssp.stack_mass(subject, ssp.REPS, session=session, margin=ssp.STACK_MARGIN)
        values = ssp.set_values(layout, mds, subject, m_stack)
        params = ssp.typed_parameters(values, components)
        text = (f"{description}; weight stack m_stack = {m_stack:.2f} kg, the simulated "
                f"{ssp.REPS}-RM rule of nrm.experiments.ssp.stack_mass (the midpoint of the "
                f"{ssp.REPS}- and {ssp.REPS + 1}-RM, or the {ssp.REPS}-RM less "
                f"{ssp.STACK_MARGIN_SETTLED:.1%} where they lie within {2 * ssp.STACK_MARGIN:.1%}), "
                "rounded down to 0.01 kg")
        out.append((stem, ssp.parameter_set_xml(stem, params, units, text)))
    return out


def ssd_xml(layout, mds, bound):
    """The bytes of SystemStructure.ssd for ``layout``."""
    from lxml import etree

    q = ssp.qname
    root = etree.Element(q("ssd", "SystemStructureDescription"),
                         nsmap={"ssd": ssp.NS["ssd"], "ssc": ssp.NS["ssc"],
                                "osp": OSP_NS})
    for k, v in (("version", ssp.SSP_VERSION), ("name", layout.name),
                 ("description", layout.description), ("author", AUTHOR),
                 ("license", LICENSE), ("generationTool", GENERATOR)):
        root.set(k, v)
    system = etree.SubElement(root, q("ssd", "System"), name=layout.name)
    elements = etree.SubElement(system, q("ssd", "Elements"))
    units = {}
    for instance, model in layout.components:
        md = mds[model]
        units.update(ssp.fmu_units(md))
        comp = etree.SubElement(elements, q("ssd", "Component"), name=instance,
                                source=f"resources/{model}.fmu", type=ssp.FMU_MIME,
                                implementation="CoSimulation")
        connectors = etree.SubElement(comp, q("ssd", "Connectors"))
        fed = {c[3] for c in layout.connections if c[2] == instance}
        for kind in ("input", "output"):
            for v in md.modelVariables:
                if v.causality != kind or (kind == "input" and v.name not in fed):
                    continue
                if v.type not in ssp.TYPES:
                    raise ssp.SspError(f"{model}.{v.name} is {v.type}: outside the engine subset")
                k = etree.SubElement(connectors, q("ssd", "Connector"), name=v.name, kind=kind)
                if v.description:
                    k.set("description", v.description)
                t = etree.SubElement(k, q("ssc", v.type))
                if v.type == "Real":
                    unit = ssp.variable_unit(v)
                    if unit is None:
                        raise ssp.SspError(f"{model}.{v.name} has no unit")
                    t.set("unit", unit)
        bindings = etree.SubElement(comp, q("ssd", "ParameterBindings"))
        etree.SubElement(bindings, q("ssd", "ParameterBinding"),
                         source=f"resources/{bound}.ssv")
    connections = etree.SubElement(system, q("ssd", "Connections")) if layout.connections else None
    for c in layout.connections:
        src, out, dst, inp = c[:4]
        el = etree.SubElement(connections, q("ssd", "Connection"), startElement=src,
                              startConnector=out, endElement=dst, endConnector=inp)
        if len(c) > 4:
            factor, offset = c[4], c[5] if len(c) > 5 else 0.0
            units_differ = _unit_of(layout, mds, src, out) != _unit_of(layout, mds, dst, inp)
            if units_differ:
                el.set("suppressUnitConversion", "true")
            etree.SubElement(el, q("ssc", "LinearTransformation"),
                             factor=ssp.number_text(factor), offset=ssp.number_text(offset))
    require_si(units, layout.name)
    units_el = etree.SubElement(root, q("ssd", "Units"))
    for name in sorted(units):
        ssp.unit_element(units_el, name, units[name])
    de = etree.SubElement(root, q("ssd", "DefaultExperiment"),
                          startTime=ssp.number_text(0.0), stopTime=ssp.number_text(layout.stop_time))
    a = etree.SubElement(etree.SubElement(de, q("ssd", "Annotations")), q("ssc", "Annotation"),
                         type=ssp.OSP_ANNOTATION)
    etree.SubElement(etree.SubElement(a, f"{{{OSP_NS}}}Algorithm"),
                     f"{{{OSP_NS}}}FixedStepAlgorithm", baseStepSize=ssp.number_text(layout.step))
    return ssp.serialize(root)


def _unit_of(layout, mds, instance, name):
    model = dict(layout.components)[instance]
    for v in mds[model].modelVariables:
        if v.name == name:
            return ssp.variable_unit(v)
    raise ssp.SspError(f"{layout.name}: {instance} ({model}) has no variable {name!r}")


def build_package(layout, fmus, output, sets=None, bound=ssp.DEFAULT_SET):
    """Write the package of ``layout`` to ``output`` with the FMUs ``fmus``
    (``{model identifier: path}``); ``sets`` ``[(stem, ssv bytes)]`` defaults
    to :func:`parameter_sets` (the nine subjects and default)."""
    from nrm.fmi.session import FmuSession

    mds = ssp.model_descriptions(layout, fmus)
    if sets is None:
        session = FmuSession(fmus["LumbarExtensor"], instance_name="make_ssp")
        try:
            sets = parameter_sets(layout, mds, session)
        finally:
            session.close()
    entries = [(ssp.SSD_NAME, ssd_xml(layout, mds, bound))]
    entries += [(f"resources/{model}.fmu", Path(fmus[model]).read_bytes()) for model in mds]
    entries += [(f"resources/{stem}.ssv", data) for stem, data in sets]
    return ssp.write_package(entries, output)


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="make_ssp.py", description="Build the SSP 1.0 packages "
        f"({', '.join(f'{n}.ssp' for n in LAYOUTS)}) from the FMUs in --dist.")
    parser.add_argument("--dist", default=str(ROOT / "dist"),
                        help="folder holding the FMUs (default: the project's dist/)")
    parser.add_argument("--output-dir", default=None,
                        help="folder for the packages (default: --dist)")
    parser.add_argument("--package", choices=list(LAYOUTS), action="append",
                        help="build only this package (repeatable; default: all)")
    args = parser.parse_args(argv)
    dist = Path(args.dist)
    out = Path(args.output_dir) if args.output_dir else dist
    try:
        for name in args.package or LAYOUTS:
            layout = LAYOUTS[name]
            fmus = {model: dist / f"{model}.fmu" for _, model in layout.components}
            print(build_package(layout, fmus, out / f"{name}.ssp"))
    except (ssp.SspError, OSError, RuntimeError) as e:
        print(f"make_ssp.py: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
