"""T_rec left at its default follows Table 2 (10 T_fat) in the LumbarExtensor
and the ActivationController, shown as the calculated parameter T_rec_eff;
an explicit T_rec wins.

References: Table 2 of the paper (T_rec = 10 T_fat) and nrm's Subject
(which sets T_rec = 10 T_fat itself); the partner's 10-RM is found by a
bisection written here over plain ``fmpy.simulate_fmu`` runs.
"""

import pytest
from fmpy import read_model_description, simulate_fmu

from nrm.experiments.repetition_maximum import simulated_nrm
from nrm.fmi.session import FmuSession
from nrm.frontends.paper import TABLE1, subject_for_row
from nrm.limits import limit


def _variables(path):
    return {v.name: v for v in read_model_description(str(path)).modelVariables}


@pytest.mark.parametrize("which", ["fmu_path", "controller_path"])
def test_t_rec_defaults_to_0_and_t_rec_eff_is_a_calculated_parameter(which, request):
    variables = _variables(request.getfixturevalue(which))
    t_rec, eff = variables["T_rec"], variables["T_rec_eff"]
    assert float(t_rec.start) == 0.0 and t_rec.causality == "parameter"
    assert float(t_rec.min) == 0.0 and "10 T_fat" in t_rec.description
    assert eff.causality == "calculatedParameter" and eff.unit == "s"
    # Appended last: the value references of all other variables stay.
    assert eff.valueReference == max(v.valueReference for v in variables.values())
    entry = limit("T_rec")
    assert entry.zero_ok and entry.default == 0.0 and entry.allowed().startswith("0 or ")


@pytest.mark.parametrize("which", ["fmu_path", "controller_path"])
def test_t_rec_eff_is_10_t_fat_unless_t_rec_is_given(which, request):
    path = request.getfixturevalue(which)
    s = FmuSession(path, instance_name="t_rec")
    try:
        s.start({"T_fat": 4.25})
        assert s.get(["T_rec_eff"])["T_rec_eff"] == pytest.approx(42.5, rel=1e-15)
        s.start({"T_fat": 4.25, "T_rec": 17.0})
        assert s.get(["T_rec_eff"])["T_rec_eff"] == 17.0
        s.start({})
        assert s.get(["T_rec_eff"])["T_rec_eff"] == pytest.approx(69.9, rel=1e-15)
    finally:
        s.close()


def test_default_t_rec_recovers_with_10_t_fat(fmu_path, session):
    """Mode 3 at a load: the FMU left at T_rec = 0 gives bit for bit what
    an explicit T_rec = 10 T_fat gives, and not what the old fixed 69.9 s
    gives (T_fat = 37.4 s, person 3)."""
    out = ["reps", "t_exhausted", "fit"]
    p = {"mode": 3, "M_max": 96.46, "T_fat": 37.4, "fit_min": 0.05}
    default = session.final(p, 60.0, out, inputs={"m": 25.0})
    explicit = session.final(dict(p, T_rec=374.0), 60.0, out, inputs={"m": 25.0})
    fixed = session.final(dict(p, T_rec=69.9), 60.0, out, inputs={"m": 25.0})
    assert default == explicit
    assert default["t_exhausted"] != fixed["t_exhausted"]


def _partner_10rm(path, start, lo=1.0, hi=80.0, tol=1e-3):
    """The heaviest load [kg] with 10 whole repetitions, by bisection over
    plain fmpy runs of mode 3 (40 s, ten 4 s repetitions)."""
    def reps(m):
        res = simulate_fmu(str(path), stop_time=40.0, output_interval=0.5,
                           start_values=dict(start, mode=3, m=m), output=["reps"])
        return int(res["reps"][-1])
    assert reps(lo) >= 10 > reps(hi)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if reps(mid) >= 10 else (lo, mid)
    return lo


@pytest.mark.parametrize("person", [3, 7])
def test_partner_with_table1_theta_gets_nrms_10rm(fmu_path, session, person):
    """A partner sets only Table 1's theta (M_max, T_fat, fit_min; T_s and
    the geometry as nrm paper's subject) and leaves T_rec alone: the 10-RM
    is nrm's (persons 3 and 7 were 3.0 % above and 2.1 % below with the
    old fixed T_rec = 69.9 s)."""
    row = next(r for r in TABLE1 if r[0] == person)
    subject = subject_for_row(row)
    start = {"M_max": subject.M_max, "T_fat": subject.T_fat, "fit_min": subject.fit_min,
             "h_S": subject.shoulder_height, "m_P": subject.body_mass}
    ours = simulated_nrm(subject, 10, tolerance=1e-4, session=session).load_kg
    theirs = _partner_10rm(fmu_path, start)
    assert theirs == pytest.approx(ours, abs=2e-3)
