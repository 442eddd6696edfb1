"""A subject's load-repetition curve: the N-RM [kg] for N = 1..N_max by the
closed form (eq. 21) and, optionally, the iterative simulation through the
FMU, with eq. (22) fitted to each (the paper's Figure 6)."""

from dataclasses import dataclass

from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.formulas.analytic import closed_form_nrm
from nrm.formulas.relation import RelationFit, fit_relation


@dataclass(frozen=True)
class CurvePoint:
    """N-RM for one N [kg] by both methods (``simulated_kg`` may be None)."""

    reps: int
    closed_form_kg: float
    simulated_kg: float | None


@dataclass(frozen=True)
class LoadRepetitionCurve:
    """N-RM for N = 1..N_max and the fitted relation (eq. 22)."""

    points: list
    relation: RelationFit
    relation_simulated: RelationFit | None

    def percent_table(self):
        """Rows ``(N, closed-form %1RM, simulated %1RM or None)``."""
        cf1 = self.points[0].closed_form_kg
        sim1 = self.points[0].simulated_kg
        return [(p.reps, 100.0 * p.closed_form_kg / cf1,
                 None if p.simulated_kg is None or not sim1 else 100.0 * p.simulated_kg / sim1)
                for p in self.points]


def load_repetition_curve(subject, max_reps=12, simulate=True, session=None):
    """N-RMs for N = 1..``max_reps`` and the relation of eq. (22).

    Parameters
    ----------
    subject : nrm.subject.Subject
    max_reps : int
        Largest N (>= 3).
    simulate : bool
        Also run the iterative search for every N (one FMU search each).
    """
    if isinstance(max_reps, bool) or not isinstance(max_reps, int) or not 3 <= max_reps <= 200:
        raise ValueError(f"max_reps = {max_reps!r} is out of range; allowed: whole numbers 3..200")
    points = []
    for n in range(1, max_reps + 1):
        cf = closed_form_nrm(subject, n)
        sim = None
        if simulate:
            result = simulated_nrm(subject, n, start_kg=cf.load_kg, session=session)
            sim = result.load_kg if result.feasible else 0.0
        points.append(CurvePoint(n, cf.load_kg, sim))
    reps = [p.reps for p in points]
    relation = fit_relation(reps, [p.closed_form_kg for p in points])
    relation_sim = fit_relation(reps, [p.simulated_kg for p in points]) if simulate else None
    return LoadRepetitionCurve(points, relation, relation_sim)
