"""Model inversion: the activation a patient needs for the exercise motion.

Runs the FMU's inverse mode (``mode = 3``): for a subject, a load and the
sinusoidal reference motion phi_ref(t) = A0 + A1 sin(Omega t) it returns
the required activation a(t) (eq. 18), the fitness fit(t) (eq. 17) and the
reference angle, sampled on a regular grid.
"""

import math
from dataclasses import dataclass

import numpy as np

from nrm.fmi.session import shared_session


@dataclass(frozen=True)
class Inversion:
    """Time series of one inverse run (SI units).

    Attributes
    ----------
    load_kg : float
        The training load [kg].
    time : ndarray
        Sample times [s].
    activation : ndarray
        Required activation a(t) (dimensionless; > 1 is impossible).
    fitness : ndarray
        fit(t) (dimensionless).
    phi_ref : ndarray
        Reference extension angle [rad].
    a_peak : float
        Peak activation over the run, peaks between samples included.
    exhausted : bool
        Whether a(t) reached 1.
    t_exhausted : float or None
        Time a(t) first reached 1 [s].
    reps_completed : int
        Repetitions completed before exhaustion (or in the run).
    """

    load_kg: float
    time: np.ndarray
    activation: np.ndarray
    fitness: np.ndarray
    phi_ref: np.ndarray
    a_peak: float
    exhausted: bool
    t_exhausted: float | None
    reps_completed: int


def check_load(load_kg, name="load_kg"):
    if isinstance(load_kg, bool) or not isinstance(load_kg, (int, float)) \
            or not math.isfinite(load_kg) or not 0.0 <= load_kg <= 1000.0:
        raise ValueError(f"{name} = {load_kg!r} is out of range; allowed: [0, 1000] kg")
    return float(load_kg)


def invert(subject, load_kg, reps=12, sample_interval=0.02, session=None):
    """Required activation for ``reps`` repetitions at ``load_kg``.

    Parameters
    ----------
    subject : nrm.subject.Subject
    load_kg : float
        Training load [kg], in [0, 1000].
    reps : int
        Number of repetitions to simulate (run length reps 2 pi / Omega s).
    sample_interval : float
        Output sampling interval [s]; the FMU integrates on its own grid,
        so this only sets the resolution of the returned series.

    Returns
    -------
    Inversion
    """
    load_kg = check_load(load_kg)
    if isinstance(reps, bool) or not isinstance(reps, int) or not 1 <= reps <= 10000:
        raise ValueError(f"reps = {reps!r} is out of range; allowed: whole numbers 1..10000")
    if not (isinstance(sample_interval, (int, float)) and sample_interval > 0):
        raise ValueError(f"sample_interval = {sample_interval!r} is out of range; allowed: (0, inf) s")
    session = session or shared_session()
    duration = reps * subject.repetition_time
    n = max(1, int(math.ceil(duration / sample_interval - 1e-9)))
    traj = session.simulate(dict(subject.fmu_parameters(), mode=3), duration,
                            duration / n, ["a_req", "fit", "phi"], inputs={"m": load_kg})
    last = session.get(["a_peak", "exhausted", "t_exhausted", "reps"])
    return Inversion(load_kg=load_kg, time=traj.time, activation=traj["a_req"],
                     fitness=traj["fit"], phi_ref=traj["phi"], a_peak=last["a_peak"],
                     exhausted=last["exhausted"],
                     t_exhausted=last["t_exhausted"] if last["exhausted"] else None,
                     reps_completed=int(last["reps"]))
