"""Review checks of LumbarExtensor's Model Exchange FMUs (FMI 2.0 and 3.0).

* The description lists every output under ModelStructure/Outputs without
  a dependency list (so each depends on every state and input) and sets
  providesDirectionalDerivative: a host may ask the directional derivative
  of any Real output. Each must be given, equal to central differences.
* ``a_peak`` is the running peak of the activation: lowering the input
  ``a`` must not lower it.
"""

import pytest
from fmpy import read_model_description

from test_model_exchange import STATES, VERSIONS, LowLevel


@pytest.fixture(scope="module")
def me_paths(native3_dir):
    return {"2.0": native3_dir / "me" / "LumbarExtensor.fmu",
            "3.0": native3_dir / "fmi3" / "me" / "LumbarExtensor.fmu"}


def real_outputs(path):
    md = read_model_description(str(path))
    return [v.name for v in md.modelVariables
            if v.causality == "output" and v.type in ("Real", "Float64")]


@pytest.mark.parametrize("version", VERSIONS)
def test_every_real_output_has_directional_derivatives(me_paths, version, tmp_path):
    start = {"mode": 1, "a": 0.4, "m": 8.0, "M_ext": 3.0, "fl_curve": True,
             "fv_curve": True, "phi0": 0.1, "omega0": 0.4}
    fmu = LowLevel(me_paths[version], version, start, tmp_path / "x")
    try:
        inputs = {"a": 0.3, "m": 8.0, "M_ext": 3.0}    # a below its running peak (0.4)
        fmu.set("a", inputs["a"])
        x0 = [0.12, 0.37, 0.83, 41.0]
        fmu.states(x0)
        outputs = real_outputs(me_paths[version])
        assert {"M_load", "a_req", "a_peak", "t_exhausted"} <= set(outputs)
        for known in STATES + ("a", "m", "M_ext"):
            analytic = fmu.directional(outputs, known)
            fd = fmu.central_difference(lambda: fmu.get(outputs), known, x0, inputs)
            for name, a, f in zip(outputs, analytic, fd):
                assert abs(a - f) <= 1e-6 * max(1.0, abs(f)), (name, known, a, f)
        # the load's moment does depend on the load
        assert fmu.directional(["M_load"], "m")[0] > 0.1
    finally:
        fmu.close()


@pytest.mark.parametrize("version", VERSIONS)
def test_a_peak_does_not_fall_when_a_is_lowered(me_paths, version, tmp_path):
    fmu = LowLevel(me_paths[version], version, {"mode": 1, "a": 0.2}, tmp_path / "p")
    try:
        fmu.set("a", 0.8)
        assert fmu.get(["a_peak"])[0] == pytest.approx(0.8)
        fmu.set("a", 0.3)
        assert fmu.get(["a_peak"])[0] >= 0.8 - 1e-12
    finally:
        fmu.close()
