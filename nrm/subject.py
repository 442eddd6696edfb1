"""A patient: MVC fatigue parameters, anthropometrics and exercise settings.

:class:`Subject` turns the four MVC parameters theta = (M_max, T_s,
fit_min, T_fat) and the anthropometrics h_S (sitting shoulder height) and
m_P (body mass) into the FMU parameters, with the constants of the seed
paper's Table 2 as defaults.
"""

import math
from dataclasses import asdict, dataclass, field, replace

from nrm.limits import LIMITS, SUBJECT_FIELDS, is_number, limit, shown, table2_parameters

#: LumbarExtensor parameters that ``overrides`` may set: the table's
#: LumbarExtensor entries except the Subject's own fields (theta, h_S, m_P)
#: and the FMU's inputs, plus the two Boolean curve switches.
OVERRIDE_BOOLEANS = ("fl_curve", "fv_curve")
#: (Subject field, its entry of the table), as ``__post_init__`` checks them.
_FIELD_LIMITS = tuple((attr, limit(key)) for attr, key in SUBJECT_FIELDS.items())
_NOT_OVERRIDES = set(SUBJECT_FIELDS.values()) | {"a", "m", "M_ext"}
OVERRIDE_KEYS = tuple(sorted(
    [name for name, e in LIMITS.items() if e.group == "lumbar" and name not in _NOT_OVERRIDES]
    + list(OVERRIDE_BOOLEANS), key=str.lower))


def check_overrides(overrides):
    """``overrides`` checked against the table: a new dict of floats and
    bools. ValueError naming an unknown key (with the allowed keys) or a
    value out of its range (with the range); 0 for Theta or r_load, which
    the FMU would replace by its own defaults' h_S and m_P, is refused."""
    if not isinstance(overrides, dict):
        raise ValueError(f"overrides = {overrides!r} must be a dict of LumbarExtensor "
                         f"parameter values; allowed keys: {', '.join(OVERRIDE_KEYS)}")
    out = {}
    for key, value in overrides.items():
        if key not in OVERRIDE_KEYS:
            hint = (f" (a Subject field: give {[k for k, v in SUBJECT_FIELDS.items() if v == key][0]}"
                    " instead)" if key in SUBJECT_FIELDS.values() else "")
            raise ValueError(f"overrides: {key!r} is not a parameter that can be "
                             f"overridden{hint}; allowed keys: {', '.join(OVERRIDE_KEYS)}")
        if key in OVERRIDE_BOOLEANS:
            if not isinstance(value, bool) and type(value).__name__ not in ("bool_", "bool"):
                raise ValueError(f"overrides[{key!r}] = {shown(value)} is not allowed; "
                                 "allowed: True or False")
            out[key] = bool(value)
            continue
        entry = limit(key)
        name = f"overrides[{key!r}]"
        if entry.zero_ok and is_number(value) and value == 0:
            raise ValueError(f"{name} = {shown(value)} is out of range; allowed: "
                             f"{entry.allowed().removeprefix('0 or ')} (0, the FMU's "
                             "derived default, is not available through a Subject)")
        out[key] = entry.check(value, name)
    return out


def plausibility_warnings(subject):
    """Warnings for values that are allowed but implausible (outside the
    table's plausible range), and for settings the closed form ignores.

    Returns a list of one-line strings (empty if all is plausible).
    """
    out = []
    for attr, entry in _FIELD_LIMITS:
        w = entry.warning(getattr(subject, attr), attr)
        if w:
            out.append(w)
    for key, value in subject.overrides.items():
        if key in OVERRIDE_BOOLEANS:
            continue
        w = limit(key).warning(value, f"overrides[{key!r}]")
        if w:
            out.append(w)
    curves = [k for k in OVERRIDE_BOOLEANS if subject.overrides.get(k)]
    if curves:
        out.append(f"{' and '.join(curves)} on: the closed form (eq. 21) assumes constant "
                   "f_fl = fl_bar and f_fv = fv_bar and ignores the curves; only the "
                   "simulated N-RM includes them")
    return out


@dataclass(frozen=True)
class Subject:
    """MVC parameters, anthropometrics and exercise constants (SI units).

    Parameters
    ----------
    M_max : float
        Maximum isometric extensor moment [N.m].
    T_fat : float
        Fatigue time constant [s].
    fit_min : float
        Minimal fitness, in (0, 1).
    T_s : float
        Time constant of the moment sensor [s] (default 0.11).
    shoulder_height : float
        Sitting shoulder height h_S, seat to shoulder [m] (default 0.68).
    body_mass : float
        Body mass m_P [kg] (default 60).
    overrides : dict
        LumbarExtensor parameters to use instead of the Table 2 values (for
        example ``{"fv_bar": 1.0}`` or ``{"T_rec": 50.0}``), SI units; keys
        from :data:`OVERRIDE_KEYS`, values within the table's ranges
        (:mod:`nrm.limits`).

    Raises
    ------
    ValueError
        A value that is not a real number (bool is not), is not finite or
        is outside the table's allowed range (the message names the field
        and the range); an unknown override key (the message lists the
        allowed ones). Values are stored as float.

    Notes
    -----
    Table 2: Theta = 0.26 m_P h_S^2, r_load = 0.22 h_S, T_rec = 10 T_fat,
    A1 = 20 deg, Omega = pi/2 rad/s, r_L = 0.065 m, f_fl = 1.0, f_fv = 0.9.
    """

    M_max: float
    T_fat: float
    fit_min: float
    T_s: float = 0.11
    shoulder_height: float = 0.68
    body_mass: float = 60.0
    overrides: dict = field(default_factory=dict)

    def __post_init__(self):
        for attr, entry in _FIELD_LIMITS:
            value = getattr(self, attr)
            # A float inside the range is what check() returns as it is: the
            # common case (a cohort's subjects) skips its type dispatch.
            if entry.integer or type(value) is not float or not entry.contains(value):
                object.__setattr__(self, attr, entry.check(value, attr))
        overrides = self.overrides     # a new dict, checked (an empty one needs nothing)
        object.__setattr__(self, "overrides", check_overrides(overrides)
                           if type(overrides) is not dict or overrides else {})

    def warnings(self):
        """Warnings for allowed but implausible values (see
        :func:`plausibility_warnings`)."""
        return plausibility_warnings(self)

    def parameter(self, name):
        """One FMU parameter of this subject (SI units), e.g. ``"Theta"``."""
        cached = self.__dict__.get("_fmu_parameters")
        return (cached if cached is not None else self.fmu_parameters())[name]

    def fmu_parameters(self):
        """FMU parameters for this subject (without ``mode``): a new dict
        each call (computed once per subject; the N-RM search asks a few
        times per subject)."""
        cached = self.__dict__.get("_fmu_parameters")
        if cached is None:
            cached = self._compute_fmu_parameters()
            object.__setattr__(self, "_fmu_parameters", cached)
        return dict(cached)

    def _compute_fmu_parameters(self):
        t2 = table2_parameters(self.T_fat, self.shoulder_height, self.body_mass)
        p = {"M_max": self.M_max, "T_fat": self.T_fat, "fit_min": self.fit_min,
             "T_s": self.T_s, **{k: t2[k] for k in ("T_rec", "Theta", "r_load", "r_L")},
             "A0": 0.0, **{k: t2[k] for k in ("A1", "Omega", "fl_bar", "fv_bar")},
             "fl_curve": False, "fv_curve": False, "g": t2["g"]}
        p.update(self.overrides)
        return p

    @property
    def repetition_time(self):
        """Duration of one repetition, 2 pi / Omega [s]."""
        return 2.0 * math.pi / self.parameter("Omega")

    def simulation_steps(self, reps):
        """Grid steps of the FMU's inverse mode over ``reps`` repetitions:
        N max(16, ceil(20 (2 pi / Omega) / min(T_fat, T_rec))), the work of
        one run of the N-RM search (bounded by the table's
        ``simulation_steps``)."""
        from nrm.limits import steps_per_repetition
        p = self.fmu_parameters()
        return int(reps) * steps_per_repetition(p["Omega"], p["T_fat"], p["T_rec"])

    def with_theta(self, M_max, T_s, fit_min, T_fat):
        """The same person with other MVC parameters."""
        return replace(self, M_max=M_max, T_s=T_s, fit_min=fit_min, T_fat=T_fat)

    def as_dict(self):
        return asdict(self)


#: Person 2 of the seed paper (Table 1, Fig. 3) with h_S = 0.68 m, m_P = 60 kg.
PERSON2 = Subject(M_max=119.82, T_fat=6.99, fit_min=0.58, T_s=0.11,
                  shoulder_height=0.68, body_mass=60.0)
