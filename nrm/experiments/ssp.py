"""SSP 1.0 packages: read, check, run with our own master, write parameter sets.

An SSP package (``.ssp``) is a zip archive with ``SystemStructure.ssd`` at
its root (the components, their connectors, the connections and a
DefaultExperiment), the FMUs and the parameter sets (``.ssv``) it uses.

:func:`read_package` opens a package and checks it completely before any
FMU runs: the official SSP 1.0 schemas that fmpy ships
(:func:`schema_path`), then the subset of SSP that common engines were
found to accept (the engine subset, listed in :mod:`nrm.experiments.ssp_checks`), then every connector, connection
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

Parameter sets: every component has exactly one ParameterBinding, and all
of them name the same ``.ssv`` file. The names in it are plain FMU variable
names; each parameter is applied to every component that has a variable of
that name (SSP 1.0: names without a matching variable are ignored), so one
file holds a whole patient, exercise and device. A run selects another
``.ssv`` of the package by its file name without extension (all bindings
then point to it), or a file from outside the package. Other engines pick
sets differently (libcosim: each component's first binding; Ecos: only the
set its ``init`` names; fmpy: none): :func:`retarget` writes a copy of a
package bound to another set for them.

The project's packages (:data:`TRAINING`: ``LumbarTraining``,
:data:`INVERSE`: ``LumbarInverse``) are built by ``ssp/make_ssp.py``; their layouts and
parameter values (:func:`set_values`) live here so that
:func:`export_parameter_set` can write a new patient's set without the
source tree.

Parts: the package model (:mod:`~nrm.experiments.ssp_model`), reading and
its checks (:mod:`~nrm.experiments.ssp_checks`), the master
(:mod:`~nrm.experiments.ssp_master`); this module holds the project's
packages and the parameter sets of new patients, and offers the names of
all four.
"""

import math
import os
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from nrm.experiments.ssp_checks import (
    MAX_STEPS, MAX_UNPACKED_BYTES, check_parameter_set, check_range, check_transformation,
    read_package, read_parameter_set, variable_range, variable_unit,
)
from nrm.experiments.ssp_master import (
    SspRun, choose_parameter_set, csv_bytes, csv_header, run_package, write_atomic,
)
from nrm.experiments.ssp_model import (
    FMU_MIME, NS, OSP_ANNOTATION, PREFIX_OF, SETTABLE, SSD_NAME, SSP_VERSION, SSV_MIME, TYPES,
    XML_DECLARATION, Component, Connector, Link, Package, Parameter, ParameterSet, SspError,
    fmu_units, number_text, parameter_set_xml, parse_xml, qname, same_unit, schema_path,
    serialize, unit_element, unit_text,
)

__all__ = [
    "Component", "Connector", "DEFAULT_SET", "FMU_MIME", "INVERSE", "Layout", "Link",
    "MAX_STEPS", "MAX_UNPACKED_BYTES", "NS", "OSP_ANNOTATION", "PATIENT_PARAMETERS", "PREFIX_OF",
    "Package", "Parameter", "ParameterSet", "REPS", "SETTABLE", "SSD_NAME", "SSP_VERSION",
    "SSV_MIME", "STACK_ACTIVATION_MARGIN", "STACK_MARGIN", "STACK_MARGIN_SETTLED", "SspError",
    "SspRun", "TRAINING", "TYPES", "XML_DECLARATION", "check_parameter_set", "check_range",
    "check_transformation", "choose_parameter_set", "csv_bytes", "csv_header",
    "export_parameter_set", "fmu_units", "model_descriptions", "number_text",
    "parameter_set_data", "parameter_set_xml", "patient_set", "qname", "read_package",
    "read_parameter_set", "retarget", "run_package", "same_unit", "schema_path", "serialize",
    "set_values", "stack_mass", "subject_parameters", "typed_parameters", "unit_element",
    "unit_text", "variable_range", "variable_unit", "write_atomic", "write_package",
]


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
            out.append(Parameter(name, "Real", float(value), variable_unit(v)))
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
    from nrm.fmi.build import write_archive

    output = Path(output).resolve()
    if output.suffix != ".ssp":
        raise SspError(f"{output.name}: an SSP package must end in .ssp")
    if not output.parent.is_dir():
        raise SspError(f"cannot write {output.name}: its folder does not exist")
    partial = output.parent / f".{output.stem}.{uuid.uuid4().hex}.ssp"
    try:
        write_archive(sorted(entries), partial)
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
    root = parse_xml(package.entries[SSD_NAME], SSD_NAME)
    for b in root.iterfind(".//ssd:ParameterBinding", NS):
        b.set("source", target)
    entries[SSD_NAME] = XML_DECLARATION + etree.tostring(root, encoding="UTF-8")
    return write_package(entries.items(), output)
