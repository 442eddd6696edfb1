"""A patient: MVC fatigue parameters, anthropometrics and exercise settings.

:class:`Subject` turns the four MVC parameters theta = (M_max, T_s,
fit_min, T_fat) and the anthropometrics h_S (sitting shoulder height) and
m_P (body mass) into the FMU parameters, with the constants of the seed
paper's Table 2 as defaults.
"""

import math
from dataclasses import asdict, dataclass, field, replace


def _check(name, value, lo, hi, open_lo=True, open_hi=False, unit=""):
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    if ok:
        ok = (value > lo if open_lo else value >= lo) and (value < hi if open_hi else value <= hi)
    if not ok:
        left = "(" if open_lo else "["
        right = ")" if open_hi or hi == math.inf else "]"
        hi_text = "inf" if hi == math.inf else f"{hi:g}"
        raise ValueError(f"{name} = {value!r} is out of range; allowed: "
                         f"{left}{lo:g}, {hi_text}{right}{(' ' + unit) if unit else ''}")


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
        FMU parameters to use instead of the Table 2 values (for example
        ``{"fv_bar": 1.0}`` or ``{"T_rec": 50.0}``), SI units.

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
        _check("M_max", self.M_max, 0.0, 5000.0, unit="N.m")
        _check("T_fat", self.T_fat, 0.0, math.inf, unit="s")
        _check("fit_min", self.fit_min, 0.0, 1.0, open_hi=True)
        _check("T_s", self.T_s, 0.0, math.inf, unit="s")
        _check("shoulder_height", self.shoulder_height, 0.0, 3.0, unit="m")
        _check("body_mass", self.body_mass, 0.0, 500.0, unit="kg")
        if not isinstance(self.overrides, dict):
            raise ValueError("overrides must be a dict of FMU parameter values")

    def parameter(self, name):
        """One FMU parameter of this subject (SI units), e.g. ``"Theta"``."""
        return self.fmu_parameters()[name]

    def fmu_parameters(self):
        """FMU parameters for this subject (without ``mode``)."""
        p = {"M_max": self.M_max, "T_fat": self.T_fat, "fit_min": self.fit_min,
             "T_s": self.T_s, "T_rec": 10.0 * self.T_fat,
             "Theta": 0.26 * self.body_mass * self.shoulder_height ** 2,
             "r_load": 0.22 * self.shoulder_height, "r_L": 0.065,
             "A0": 0.0, "A1": 20.0 * math.pi / 180.0, "Omega": math.pi / 2.0,
             "fl_bar": 1.0, "fv_bar": 0.9, "fl_curve": False, "fv_curve": False,
             "g": 9.81}
        p.update(self.overrides)
        return p

    @property
    def repetition_time(self):
        """Duration of one repetition, 2 pi / Omega [s]."""
        return 2.0 * math.pi / self.parameter("Omega")

    def with_theta(self, M_max, T_s, fit_min, T_fat):
        """The same person with other MVC parameters."""
        return replace(self, M_max=M_max, T_s=T_s, fit_min=fit_min, T_fat=T_fat)

    def as_dict(self):
        return asdict(self)


#: Person 2 of the seed paper (Table 1, Fig. 3) with h_S = 0.68 m, m_P = 60 kg.
PERSON2 = Subject(M_max=119.82, T_fat=6.99, fit_min=0.58, T_s=0.11,
                  shoulder_height=0.68, body_mass=60.0)
