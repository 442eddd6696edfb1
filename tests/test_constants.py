"""The paper's constants, each written once in the code, against the paper.

Table 2 (seed paper) and the population formulas (READING-NOTES.md:
Epley ``1RM = w (1 + r/30)``, Brzycki ``1RM = w 36/(37 - r)``, Mayhew et
al. 1992 ``%1RM = 52.2 + 41.9 exp(-0.055 r)``): the numbers below are typed
from the paper and its notes, not from the code. Every user of Table 2
(``Subject``, the LumbarExtensor's derived parameters, the
ActivationController's defaults, the closed form over arrays) reads the one
place, so these checks pin all of them.
"""

import math

import pytest

from nrm.formulas import population
from nrm.limits import limit, table2_parameters
from nrm.subject import Subject

#: Table 2 of the seed paper for h_S [m], m_P [kg], T_fat [s].
H_S, M_P, T_FAT = 0.70, 75.0, 8.0
PAPER_TABLE2 = {"fl_bar": 1.0, "fv_bar": 0.9, "r_load": 0.22 * H_S, "T_rec": 10 * T_FAT,
                "Theta": 0.26 * M_P * H_S ** 2, "r_L": 0.065, "A1": 20 * math.pi / 180,
                "Omega": math.pi / 2}


def test_table2_is_the_papers():
    got = table2_parameters(T_FAT, H_S, M_P)
    for name, value in PAPER_TABLE2.items():
        assert got[name] == pytest.approx(value, rel=1e-15), name
    assert got["g"] == pytest.approx(9.81)


def test_the_subject_takes_table2():
    p = Subject(M_max=100.0, T_fat=T_FAT, fit_min=0.5, shoulder_height=H_S,
                body_mass=M_P).fmu_parameters()
    for name, value in PAPER_TABLE2.items():
        assert p[name] == pytest.approx(value, rel=1e-15), name


def test_the_fmus_defaults_take_table2():
    """The FMU variables' defaults (start values) of Table 2's constants and
    the derived ones at the default h_S, m_P: the models' own variables."""
    import importlib
    import sys
    from pathlib import Path

    src = Path(__file__).resolve().parent.parent / "fmu_src"
    for folder in ("common", "lumbar_extensor", "activation_controller"):
        sys.path.insert(0, str(src / folder))
    try:
        lumbar = importlib.import_module("nrm_lumbar_model")
        controller = importlib.import_module("nrm_controller_model")
    finally:
        for _ in range(3):
            sys.path.pop(0)
    h, m, t_fat = limit("h_S").default, limit("m_P").default, limit("T_fat").default
    assert limit("T_rec").default == 0.0       # 0: Table 2's 10 T_fat
    for model, expected in (
            (lumbar, {"Theta_total": 0.26 * m * h ** 2, "r_load_eff": 0.22 * h, "r_L": 0.065,
                      "A1": 20 * math.pi / 180, "Omega": math.pi / 2, "fl_bar": 1.0,
                      "fv_bar": 0.9, "T_rec_eff": 10 * t_fat}),
            (controller, {"Theta": 0.26 * m * h ** 2, "A1": 20 * math.pi / 180,
                          "Omega": math.pi / 2, "fl_bar": 1.0, "fv_bar": 0.9,
                          "T_rec_eff": 10 * t_fat})):
        starts = {v.name: v.default for v in model.VARIABLES}
        for name, value in expected.items():
            assert starts[name] == pytest.approx(value, rel=1e-15), (model.__name__, name)


@pytest.mark.parametrize("reps", [1, 5, 10, 20])
def test_population_formulas_are_the_papers(reps):
    assert population.epley_fraction(reps) == pytest.approx(1 / (1 + reps / 30), rel=1e-15)
    assert population.brzycki_fraction(reps) == pytest.approx((37 - reps) / 36, rel=1e-15)
    assert population.mayhew_fraction(reps) == pytest.approx(
        (52.2 + 41.9 * math.exp(-0.055 * reps)) / 100, rel=1e-15)


@pytest.mark.parametrize("p", [0.6, 0.75, 0.9])
def test_population_formulas_solved_for_n_are_the_papers(p):
    n = population.population_reps(p)
    assert n["epley"] == pytest.approx(30 * (1 / p - 1), rel=1e-12)
    assert n["brzycki"] == pytest.approx(37 - 36 * p, rel=1e-12)
    assert n["mayhew"] == pytest.approx(math.log(41.9 / (100 * p - 52.2)) / 0.055, rel=1e-12)
