"""Device design study: the virtual N-RM over a grid of trainer parameters.

For every point of a grid of TrainerDevice parameters (any Real parameter
of the FMU by its name, read from its model description) the study runs
the virtual N-RM test of :mod:`nrm.experiments.virtual_test`: either the
virtual N-RM [kg] for N repetitions, or the repetitions reached at a given
load. Grid points are visited with the last parameter varying fastest; each
N-RM search starts from a prediction from the grid neighbours already
computed (see :func:`_predict`), the first from the ideal trainer's. Before any set is run,
every grid point's trainer parameters are checked by initializing the
TrainerDevice FMU with them, so a bad point fails at once. SI units.

The design parameters exclude the environment and the conventions of the
TrainerDevice (:data:`NOT_DESIGN`): ``g`` (varying gravity on the trainer
alone, not on the trunk, is meaningless), ``v_eps`` (the smoothing of the
friction law) and the angles ``phi_min``, ``phi_max``, ``phi_rest`` (the
trunk's range and the datum of the stack). Every row carries a ``status``:
``ok``; ``too weak`` (the N-RM search found no load, even 0 kg fails: the
0 is no N-RM), ``at ceiling`` (the N repetitions are reached even at the
heaviest load searched, MAX_LOAD; with ``load_kg`` given: the set reached
``max_reps``, so the count is a lower bound).
"""

import itertools
import math
import re
from dataclasses import dataclass

import numpy as np

from nrm.experiments import virtual_test as vt
from nrm.fmi.bounds import range_text
from nrm.limits import limit

MAX_COUNT = limit("device_count").hi       # values per parameter
MAX_POINTS = limit("device_points").hi     # grid points in all
#: TrainerDevice Real parameters that are not design parameters: why not.
NOT_DESIGN = {
    "g": "gravity acts on the trunk too: varying it on the trainer alone is meaningless",
    "v_eps": "it is the smoothing of the friction law, not a property of the design",
    "phi_min": "it is the trunk's range of motion (the end stops), not the trainer's design",
    "phi_max": "it is the trunk's range of motion (the end stops), not the trainer's design",
    "phi_rest": "it is the datum of the stack, not a design parameter",
}
OK, TOO_WEAK, AT_CEILING = "ok", "too weak", "at ceiling"
_VARY = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*([^:]+):([^:]+):([^:]+)\s*$")


@dataclass(frozen=True)
class StudyParameter:
    """A varied TrainerDevice parameter: FMU name, unit and grid values."""

    name: str
    unit: str
    values: tuple


@dataclass(frozen=True)
class StudyRow:
    """One grid point: ``values`` ({name: value}, SI units) and its outcome:
    ``nrm_kg`` [kg] (N-RM study) or ``reps``, ``t_end`` [s] and ``cause``
    (study at a fixed load), the virtual sets it took and ``status``
    (``ok``, ``too weak`` or ``at ceiling``, see the module docstring)."""

    values: dict
    nrm_kg: float = None
    reps: int = None
    t_end: float = None
    cause: str = None
    evaluations: int = 0
    status: str = OK


@dataclass(frozen=True)
class DeviceStudy:
    """Result of :func:`device_study`.

    ``quantity`` is ``"nrm"`` (``reps`` = N, ``rows[i].nrm_kg``) or
    ``"reps"`` (``load_kg`` given, ``rows[i].reps``). ``ideal`` is the same
    quantity with the ideal trainer (the paper's constant load moment),
    the reference line of a design review.
    """

    quantity: str
    parameters: tuple
    rows: tuple
    reps: int
    load_kg: float
    stop: str
    step: float
    trainer: dict
    ideal: float
    subject: dict = None

    def columns(self):
        names = [p.name for p in self.parameters]
        if self.quantity == "nrm":
            return names + ["nrm_kg", "evaluations", "status"]
        return names + ["reps", "t_end_s", "cause", "status"]

    def table(self):
        """Rows as lists in the order of :meth:`columns`."""
        out = []
        for r in self.rows:
            head = [r.values[p.name] for p in self.parameters]
            if self.quantity == "nrm":
                out.append(head + [r.nrm_kg, r.evaluations, r.status])
            else:
                out.append(head + [r.reps, r.t_end, r.cause, r.status])
        return out

    def as_dict(self):
        return {"quantity": self.quantity, "reps": self.reps, "load_kg": self.load_kg,
                "subject": self.subject,
                "stop": self.stop, "step": self.step, "trainer": dict(self.trainer),
                "ideal": self.ideal,
                "parameters": [{"name": p.name, "unit": p.unit, "values": list(p.values)}
                               for p in self.parameters],
                "columns": self.columns(), "rows": self.table()}


def real_parameters(bench):
    """``{name: variable}`` of the TrainerDevice's Real parameters that a
    study may vary: the design parameters (not m_stack, which is the load,
    nor those of :data:`NOT_DESIGN`)."""
    return {n: v for n, v in bench.trainer_variables.items()
            if v.type == "Real" and n != "m_stack" and n not in NOT_DESIGN}


def parse_vary(text):
    """``"NAME=START:STOP:COUNT"`` -> ``(name, values)``: COUNT values from
    START to STOP, evenly spaced (COUNT = 1: START)."""
    m = _VARY.match(text)
    if not m:
        raise ValueError(f"--vary {text!r}: expected PARAM=START:STOP:COUNT, e.g. "
                         "F_coulomb=0:20:5")
    name, start, stop, count = m.groups()
    try:
        start, stop = float(start), float(stop)
    except ValueError:
        raise ValueError(f"--vary {text!r}: START and STOP must be numbers") from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ValueError(f"--vary {text!r}: START and STOP must be finite numbers")
    try:
        count = int(count)
    except ValueError:
        raise ValueError(f"--vary {text!r}: COUNT must be a whole number "
                         f"1..{MAX_COUNT}") from None
    if not 1 <= count <= MAX_COUNT:
        raise ValueError(f"--vary {text!r}: COUNT = {count} is out of range; allowed: "
                         f"whole numbers 1..{MAX_COUNT}")
    values = np.linspace(start, stop, count) if count > 1 else np.array([start])
    return name, tuple(float(x) for x in values)


def check_grid(bench, vary, trainer=None):
    """Check the varied parameters against the TrainerDevice's model
    description; return the StudyParameters."""
    allowed = real_parameters(bench)
    trainer = dict(trainer or {})
    params, seen = [], set()
    if not vary:
        raise ValueError("give at least one --vary PARAM=START:STOP:COUNT")
    for name, values in vary:
        if name not in allowed:
            what = ("is the load (give --load or let the N-RM search find it)"
                    if name == "m_stack" else
                    f"is not a design parameter of the trainer ({NOT_DESIGN[name]})"
                    if name in NOT_DESIGN else
                    "is not a Real parameter of TrainerDevice"
                    if name in bench.trainer_variables else
                    "is not a parameter of TrainerDevice")
            raise ValueError(f"--vary {name}: {name} {what}; allowed: {', '.join(allowed)}")
        if name in seen:
            raise ValueError(f"--vary {name} is given twice")
        if name in trainer:
            raise ValueError(f"--vary {name} conflicts with a trainer option that sets "
                             f"{name} = {trainer[name]!r}")
        seen.add(name)
        var = allowed[name]
        lo = float(var.min) if var.min is not None else -math.inf
        hi = float(var.max) if var.max is not None else math.inf
        bad = [x for x in values if not lo <= x <= hi]
        if bad:
            # An open bound is declared as the nearest double inside it.
            span = range_text(None if math.isinf(lo) else lo, None if math.isinf(hi) else hi,
                              var.unit or "")
            raise ValueError(f"--vary {name}: {bad[0]:g} is out of range; allowed: {span}")
        params.append(StudyParameter(name, var.unit or "", tuple(values)))
    points = math.prod(len(p.values) for p in params)
    if points > MAX_POINTS:
        raise ValueError(f"the grid has {points} points; allowed: at most {MAX_POINTS} "
                         "(lower a COUNT)")
    return tuple(params)


def _grid(params):
    for combo in itertools.product(*(p.values for p in params)):
        yield {p.name: x for p, x in zip(params, combo)}


def _precheck(bench, subject, params, trainer, load_kg):
    """Initialize the TrainerDevice with every grid point's parameters, so
    that an inconsistent point (a cam arm that is not positive in the
    range, phi_rest above phi_max, ...) fails before any set runs."""
    session = bench.system.sessions[vt.TRAINER]
    for point in _grid(params):
        values = bench.trainer_parameters(subject, load_kg, dict(trainer, **point))
        try:
            session.start(values)
        except ValueError as e:
            where = ", ".join(f"{k} = {v:g}" for k, v in point.items())
            raise ValueError(f"grid point {where}: {e}") from None


def _predict(found, index, default):
    """First trial load [kg] for the grid point ``index`` from its computed
    neighbours: along the fastest axis a (previous point) and a2 (the one
    before), along the next slower changed axis b (same fast value) and c
    (b's previous): a + b - c if all exist, else b, else 2 a - a2, else a,
    else ``default`` (the ideal trainer's N-RM)."""
    def shifted(axis, by=1):
        j = list(index)
        j[axis] -= by
        return found.get(tuple(j)) if j[axis] >= 0 else None

    fast = len(index) - 1
    a, a2 = shifted(fast), shifted(fast, 2)
    slow = next((k for k in range(fast - 1, -1, -1) if index[k] > 0), None)
    b = shifted(slow) if slow is not None else None
    c = None
    if b is not None and index[fast] > 0:
        j = list(index)
        j[slow] -= 1
        j[fast] -= 1
        c = found.get(tuple(j))
    if a is not None and b is not None and c is not None:
        guess = a + b - c
    elif b is not None:
        guess = b
    elif a is not None and a2 is not None:
        guess = 2.0 * a - a2
    elif a is not None:
        guess = a
    else:
        guess = default
    return min(max(guess, 0.0), vt.MAX_LOAD)


def device_study(subject, vary, reps=None, load_kg=None, trainer=None, stop="saturation",
                 rom_tolerance_deg=5.0, step=vt.DEFAULT_STEP, tolerance=0.02,
                 max_reps=vt.DEFAULT_MAX_REPS, inertia="trainer", bench=None,
                 progress=None):
    """The virtual N-RM (``reps`` = N) or the repetitions at ``load_kg`` [kg]
    over a grid of TrainerDevice parameters.

    Parameters
    ----------
    subject : nrm.subject.Subject
    vary : list of (name, values)
        Real TrainerDevice parameters by FMU name and their values (SI
        units), e.g. ``[("F_coulomb", (0, 10, 20)), ("cam_slope", (-0.2, 0))]``.
    reps, load_kg
        Exactly one: N for the virtual N-RM, or the load [kg] whose
        repetitions are counted (up to ``max_reps``).
    trainer : dict, optional
        The other trainer parameters (the design's base), by FMU name.
    stop, rom_tolerance_deg, step, tolerance, inertia
        As in :func:`nrm.experiments.virtual_test.virtual_nrm`.
    progress : callable, optional
        Called with (index, count, row) after each grid point.

    Returns
    -------
    DeviceStudy
    """
    if (reps is None) == (load_kg is None):
        raise ValueError("give either reps (the virtual N-RM) or load_kg (the "
                         "repetitions at that load)")
    bench = bench or vt.shared_bench()
    trainer = dict(trainer or {})
    params = check_grid(bench, vary, trainer)
    vt.check_step(step)
    _precheck(bench, subject, params, trainer, 0.0 if load_kg is None else load_kg)
    shape = [len(p.values) for p in params]
    indices = list(itertools.product(*(range(n) for n in shape)))
    rows, found = [], {}
    if reps is not None:
        ideal = vt.virtual_nrm(subject, reps, stop, rom_tolerance_deg, None, step,
                               tolerance, None, inertia, bench=bench)
        ideal_value = ideal.load_kg
    else:
        ideal_value = vt.virtual_test(subject, load_kg, stop, rom_tolerance_deg, None, step,
                                      max_reps, inertia, bench=bench).reps
    for i, index in enumerate(indices):
        point = {p.name: p.values[j] for p, j in zip(params, index)}
        design = dict(trainer, **point)
        if reps is not None:
            r = vt.virtual_nrm(subject, reps, stop, rom_tolerance_deg, design, step,
                               tolerance, _predict(found, index, ideal_value), inertia,
                               bench=bench)
            status = (TOO_WEAK if not r.feasible else
                      AT_CEILING if r.bracket[1] is None else OK)
            row = StudyRow(dict(point), nrm_kg=r.load_kg, evaluations=r.evaluations,
                           status=status)
            if r.feasible:
                found[index] = r.load_kg
        else:
            r = vt.virtual_test(subject, load_kg, stop, rom_tolerance_deg, design, step,
                                max_reps, inertia, bench=bench)
            row = StudyRow(dict(point), reps=r.reps, t_end=r.t_end, cause=r.cause,
                           evaluations=1,
                           status=AT_CEILING if r.cause == "max_reps" else OK)
        rows.append(row)
        if progress is not None:
            progress(i, len(indices), row)
    who = {k: getattr(subject, k) for k in ("M_max", "T_s", "fit_min", "T_fat",
                                            "shoulder_height", "body_mass")}
    return DeviceStudy("nrm" if reps is not None else "reps", params, tuple(rows), reps,
                       load_kg, stop, step, trainer, ideal_value, who)
