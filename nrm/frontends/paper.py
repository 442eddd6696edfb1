"""Reproduction of the seed paper's Table 1, Figure 5 and Figure 6.

Table 1 lists each person's MVC parameters, the closed-form 10-RM m~, the
simulated 10-RM m_sim and the experimental 10-RM m, but neither the
sitting shoulder height h_S nor the body mass m_P that the prediction
needs. Assumption used here (see the reading notes): every person has
m_P = 60 kg, and h_S is chosen so that eq. (21) gives the published m~.
60 kg is the body mass for which person 2's calibrated h_S (0.68 m) also
reproduces Figure 6's relation; the inertia term it sets is small, so the
choice moves m_sim by well under 1 %. The iterative m_sim is then a
genuine prediction to compare with the paper's m_sim, and so is person 2's
load-repetition relation (Figure 6). Table 1 gives no T_s; 0.11 s (person
2's, Fig. 3) is used for all, and it does not enter the N-RM.
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from nrm.formulas.analytic import closed_form_nrm
from nrm.experiments.load_repetition import load_repetition_curve
from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.limits import limit
from nrm.subject import Subject

BODY_HEIGHTS = (limit("h_S").lo, limit("h_S").hi)   # [m], where eq. (21) is matched

#: Table 1: (person, M_max [N.m], T_fat [s], fit_min, m~ [kg], m_sim [kg], m [kg]).
TABLE1 = (
    (1, 126.87, 5.77, 0.37, 28.5, 30.0, 20.0),
    (2, 119.82, 6.99, 0.58, 38.7, 39.5, 40.0),
    (3, 96.46, 37.40, 0.05, 30.4, 31.0, 27.5),
    (4, 138.81, 3.12, 0.70, 55.6, 56.5, 47.5),
    (5, 153.51, 28.54, 0.05, 37.9, 39.0, 60.0),
    (6, 58.56, 1.80, 0.65, 22.8, 23.2, 12.5),
    (7, 96.84, 2.39, 0.38, 20.6, 21.5, 20.0),
    (8, 42.69, 13.95, 0.44, 12.5, 13.0, 12.5),
    (9, 285.06, 1.77, 0.38, 57.9, 59.2, 45.0),
)
PAPER_CORRELATION = 0.80
#: Figure 6, person 2: m(N)/m1 = 66.8 % + 50.2 % exp(-0.42 N).
PAPER_RELATION = {"b0": 66.8, "b1": 50.2, "b2": 0.42}
ASSUMED_BODY_MASS = 60.0
REPS = 10


@dataclass(frozen=True)
class PersonRow:
    """One Table 1 row, the paper's values beside ours [kg, m]."""

    person: int
    shoulder_height: float
    paper_closed_form_kg: float
    closed_form_kg: float
    paper_simulated_kg: float
    simulated_kg: float
    experimental_kg: float


@dataclass(frozen=True)
class PaperReproduction:
    rows: list
    correlation: float
    correlation_simulated: float
    relation: dict
    body_mass: float

    def as_dict(self):
        return {
            "assumptions": {
                "body_mass_kg": self.body_mass,
                "shoulder_height": "chosen per person so that eq. (21) gives Table 1's m~",
                "T_s_s": 0.11,
            },
            "table1": [row.__dict__ for row in self.rows],
            "correlation": {"paper": PAPER_CORRELATION, "ours": self.correlation,
                            "ours_simulated": self.correlation_simulated},
            "relation_person2": {"paper": PAPER_RELATION, "ours": self.relation},
        }


def subject_for_row(row, body_mass=ASSUMED_BODY_MASS):
    """The Subject of a Table 1 row, with h_S calibrated to its m~."""
    _, M_max, T_fat, fit_min, m_tilde, _, _ = row

    def mismatch(h):
        s = Subject(M_max, T_fat, fit_min, shoulder_height=h, body_mass=body_mass)
        return closed_form_nrm(s, REPS).load_kg - m_tilde

    h = brentq(mismatch, *BODY_HEIGHTS, xtol=1e-12)  # the table's h_S range
    return Subject(M_max, T_fat, fit_min, shoulder_height=h, body_mass=body_mass)


def reproduce(session=None, body_mass=ASSUMED_BODY_MASS):
    """Table 1's m~ and m_sim, the correlation with m, person 2's relation."""
    rows, subjects = [], {}
    for row in TABLE1:
        subject = subject_for_row(row, body_mass)
        subjects[row[0]] = subject
        sim = simulated_nrm(subject, REPS, session=session)
        rows.append(PersonRow(row[0], subject.shoulder_height, row[4],
                              closed_form_nrm(subject, REPS).load_kg, row[5],
                              sim.load_kg, row[6]))
    experimental = [r.experimental_kg for r in rows]
    corr = float(np.corrcoef([r.closed_form_kg for r in rows], experimental)[0, 1])
    corr_sim = float(np.corrcoef([r.simulated_kg for r in rows], experimental)[0, 1])
    curve = load_repetition_curve(subjects[2], 12, simulate=False, session=session)
    return PaperReproduction(rows, corr, corr_sim, curve.relation.as_dict(), body_mass)
