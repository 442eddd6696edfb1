"""Population load-repetition formulas, for comparison with the individual N-RM.

Physiotherapists and coaches dose with statistical relations between the
load w [kg] lifted N times and the 1-RM. Written here as the load fraction
f(N) = w / 1-RM, so that ``one_rm_kg * f(N)`` is the N-RM [kg] the formula
predicts for a person whose 1-RM is ``one_rm_kg``:

* Epley: 1RM = w (1 + N/30), so f(N) = 1 / (1 + N/30), for N >= 1;
* Brzycki: 1RM = w 36 / (37 - N), so f(N) = (37 - N) / 36, for 1 <= N < 37;
* Mayhew et al.: %1RM = 52.2 + 41.9 exp(-0.055 N), so
  f(N) = 0.522 + 0.419 exp(-0.055 N), for N >= 1.

Sources: B. Epley, *Poundage Chart*, Boyd Epley Workout, Body Enterprises,
Lincoln NE, 1985. M. Brzycki, "Strength testing - predicting a one-rep max
from reps-to-fatigue", *J. Physical Education, Recreation & Dance* 64(1),
88-90, 1993. J. L. Mayhew, T. E. Ball, M. D. Arnold, J. C. Bowen,
"Relative muscular endurance performance as a predictor of bench press
strength in college men and women", *J. Applied Sport Science Research*
6(4), 200-206, 1992. All three come from free-weight exercises of healthy,
mostly young people (Mayhew et al.: college students' bench press sets to
fatigue), not from patients with low back pain; Brzycki meant his formula
for up to 10 repetitions, and all three are mostly used there
(:data:`INTENDED_MAX_REPS`); beyond it they extrapolate and drift apart.
Epley gives 96.8 % (not 100 %) at N = 1 and Mayhew 91.9 %: both describe
the N-RM of sets to fatigue, not the 1-RM test itself. Brzycki falls to
zero at N = 37 and is undefined from there on.
"""

import math

import numpy as np

from nrm.limits import is_number

#: Repetitions the formulas are meant and mostly used for (Brzycki: up to 10).
INTENDED_MAX_REPS = 10
#: Epley: 1RM = w (1 + N / EPLEY_REPS).
EPLEY_REPS = 30.0
#: Brzycki: 1RM = w BRZYCKI_SCALE / (BRZYCKI_LIMIT - N); zero load at N = 37.
BRZYCKI_LIMIT = 37.0
BRZYCKI_SCALE = 36.0
#: Mayhew et al.: %1RM = MAYHEW_FLOOR + MAYHEW_SPAN exp(-MAYHEW_RATE N) [%].
MAYHEW_FLOOR = 52.2
MAYHEW_SPAN = 41.9
MAYHEW_RATE = 0.055


def _reps(reps, upper=None):
    allowed = "[1, inf)" if upper is None else f"[1, {upper:g})"
    if np.ndim(reps) == 0:
        if not is_number(reps):
            raise ValueError(f"reps = {reps!r} is not a number; allowed: {allowed} repetitions")
    else:
        arr = np.asarray(reps)
        if arr.dtype.kind not in "iuf":
            raise ValueError(f"reps: an array of {arr.dtype} is not numbers; allowed: "
                             f"{allowed} repetitions")
    try:
        n = np.asarray(reps, dtype=float)
    except OverflowError:
        raise ValueError(f"reps is out of range; allowed: {allowed} repetitions") from None
    bad = ~np.isfinite(n) | (n < 1.0)
    if upper is not None:
        bad |= n >= upper
    if np.any(bad):
        value = float(n[bad].flat[0]) if n.ndim else float(n)
        raise ValueError(f"reps = {value!r} is out of range; allowed: {allowed} repetitions")
    return n


def _out(value, reps):
    return float(value) if np.ndim(reps) == 0 else value


def epley_fraction(reps):
    """Epley (1985): N-RM as a fraction of the 1-RM, ``1 / (1 + N/30)``.

    From ``1RM = w (1 + N/30)``, w [kg] the load lifted N times.

    Parameters
    ----------
    reps : float or array_like
        Repetitions N >= 1 (real numbers allowed, for curves).

    Returns
    -------
    float or ndarray
        w / 1-RM (dimensionless).
    """
    n = _reps(reps)
    return _out(1.0 / (1.0 + n / EPLEY_REPS), reps)


def brzycki_fraction(reps):
    """Brzycki (1993): N-RM as a fraction of the 1-RM, ``(37 - N) / 36``.

    From ``1RM = w 36 / (37 - N)``, w [kg] the load lifted N times;
    undefined for N >= 37 (ValueError).

    Parameters
    ----------
    reps : float or array_like
        Repetitions, 1 <= N < 37.

    Returns
    -------
    float or ndarray
        w / 1-RM (dimensionless).
    """
    n = _reps(reps, upper=BRZYCKI_LIMIT)
    return _out((BRZYCKI_LIMIT - n) / BRZYCKI_SCALE, reps)


def mayhew_fraction(reps):
    """Mayhew et al. (1992): ``%1RM = 52.2 + 41.9 exp(-0.055 N)`` as a fraction.

    Parameters
    ----------
    reps : float or array_like
        Repetitions N >= 1.

    Returns
    -------
    float or ndarray
        w / 1-RM = 0.522 + 0.419 exp(-0.055 N) (dimensionless).
    """
    n = _reps(reps)
    return _out((MAYHEW_FLOOR + MAYHEW_SPAN * np.exp(-MAYHEW_RATE * n)) / 100.0, reps)


#: name -> (fraction function, lowest N, highest N exclusive or None)
FORMULAS = {"epley": (epley_fraction, 1.0, None),
            "brzycki": (brzycki_fraction, 1.0, BRZYCKI_LIMIT),
            "mayhew": (mayhew_fraction, 1.0, None)}
LABELS = {"epley": "Epley (1985)", "brzycki": "Brzycki (1993)",
          "mayhew": "Mayhew et al. (1992)"}


def defined(name, reps):
    """True where formula ``name`` is defined at N = ``reps``."""
    _, lo, hi = FORMULAS[name]
    return reps >= lo and (hi is None or reps < hi)


def population_loads(one_rm_kg, reps):
    """N-RM [kg] by each formula, anchored at a 1-RM of ``one_rm_kg`` [kg].

    Parameters
    ----------
    one_rm_kg : float
        The 1-RM [kg], >= 0.
    reps : int or float
        N >= 1.

    Returns
    -------
    dict
        ``{"epley": kg, "brzycki": kg or None, "mayhew": kg}``; None where
        the formula is undefined (Brzycki for N >= 37).
    """
    if not is_number(one_rm_kg):
        raise ValueError(f"one_rm_kg = {one_rm_kg!r} is not a number; allowed: [0, inf) kg")
    try:
        ok = math.isfinite(one_rm_kg) and one_rm_kg >= 0
    except OverflowError:
        ok = False
    if not ok:
        raise ValueError(f"one_rm_kg = {one_rm_kg!r} is out of range; allowed: [0, inf) kg")
    one_rm_kg = float(one_rm_kg)
    _reps(reps)
    return {name: (float(one_rm_kg * f(reps)) if defined(name, reps) else None)
            for name, (f, _, _) in FORMULAS.items()}


def population_reps(fraction):
    """The N each formula gives for a load of ``fraction`` of the 1-RM.

    The formulas solved for N: Epley ``N = 30 (1/p - 1)``, Brzycki
    ``N = 37 - 36 p``, Mayhew et al. ``N = ln(41.9 / (100 p - 52.2)) / 0.055``
    (p = load / 1-RM).

    Parameters
    ----------
    fraction : float
        p in (0, 1] (a percentage of the 1-RM divided by 100).

    Returns
    -------
    dict
        ``{"epley": N, "brzycki": N, "mayhew": N or None}`` as real numbers
        (not rounded); None where the formula gives no N >= 1 for p (Mayhew
        never reaches 52.2 %, and gives N < 1 above 91.9 %; Epley below
        N = 1 above 96.8 %, Brzycki above 100 %), so such a value is left out.
    """
    if not is_number(fraction):
        raise ValueError(f"fraction = {fraction!r} is not a number; allowed: (0, 1]")
    p = float(fraction)
    if not (math.isfinite(p) and 0.0 < p <= 1.0):
        raise ValueError(f"fraction = {fraction!r} is out of range; allowed: (0, 1]")
    out = {"epley": EPLEY_REPS * (1.0 / p - 1.0), "brzycki": BRZYCKI_LIMIT - BRZYCKI_SCALE * p,
           "mayhew": (math.log(MAYHEW_SPAN / (100.0 * p - MAYHEW_FLOOR)) / MAYHEW_RATE
                      if 100.0 * p > MAYHEW_FLOOR else None)}
    return {k: (v if v is not None and v >= 1.0 else None) for k, v in out.items()}
