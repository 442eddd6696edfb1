"""The load-repetition relation, eq. (22): m(N)/m1 = b0 + b1 exp(-b2 N).

:func:`fit_relation` fits eq. (22) to N-RMs [kg] with m1 the 1-RM, as the
paper does for its Figure 6 (the curve of a subject, by the closed form
and the simulation: :func:`nrm.experiments.load_repetition.load_repetition_curve`).
"""

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit

from nrm.formulas.analytic import load_repetition_relation


@dataclass(frozen=True)
class RelationFit:
    """Eq. (22) parameters: ``b0``, ``b1`` as fractions of the 1-RM, ``b2``
    per repetition; ``rms`` is the fit's RMS error (fraction of the 1-RM)."""

    b0: float
    b1: float
    b2: float
    rms: float

    def percent_of_1rm(self, reps):
        """m(N)/m1 in percent for ``reps`` (scalar or array)."""
        return 100.0 * load_repetition_relation(reps, self.b0, self.b1, self.b2)

    def as_dict(self):
        """``b0``, ``b1`` in percent of the 1-RM and ``b2`` per repetition."""
        return {"b0": 100.0 * self.b0, "b1": 100.0 * self.b1, "b2": self.b2,
                "rms_percent": 100.0 * self.rms}


def fit_relation(reps, loads_kg):
    """Fit eq. (22) to N-RMs ``loads_kg`` at ``reps`` (first entry: N = 1)."""
    reps = np.asarray(reps, dtype=float)
    loads = np.asarray(loads_kg, dtype=float)
    if reps.size < 3 or reps[0] != 1:
        raise ValueError("the relation needs the 1-RM and at least two more N-RMs")
    if loads[0] <= 0:
        raise ValueError("the 1-RM must be positive to normalise the relation")
    ratio = loads / loads[0]
    # Only the parameters are used: with three points (N = 1..3) scipy
    # cannot estimate their covariance and would warn on stderr about it.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OptimizeWarning)
        (b0, b1, b2), _ = curve_fit(load_repetition_relation, reps, ratio,
                                    p0=(ratio[-1], 1.0 - ratio[-1], 0.4),
                                    bounds=([0.0, 0.0, 1e-4], [2.0, 5.0, 10.0]), maxfev=20000)
    rms = float(np.sqrt(np.mean((load_repetition_relation(reps, b0, b1, b2) - ratio) ** 2)))
    return RelationFit(float(b0), float(b1), float(b2), rms)
