"""What the tests of saved FMU states share (tests/test_fmu_state_checks.py,
tests/test_native_fmu.py, tests/test_native_trainer_controller.py): a state
saved as bytes, a round trip through those bytes, and bytes refused with the
run unchanged. ``fmu`` and ``session`` are FmuSession-like (step, get,
get_state/set_state/free_state, serialize_state/deserialize_state, time)."""

import pytest

from nrm.fmi.session import FmuError


def assert_refused(session, data, match, names, step=1.0, status=None):
    """Deserializing ``data`` fails with ``match`` (and the FMI ``status``
    where given); the run is unchanged."""
    t = session.time
    state = session.get_state()
    before = session.get(names)
    with pytest.raises(FmuError, match=match) as err:
        session.deserialize_state(data)
    if status is not None:
        assert err.value.status == status
    assert session.get(names) == before
    assert session.get(["valid"])["valid"] is True
    session.step(step)                      # still running ...
    after = session.get(names)
    session.set_state(state)                # ... exactly as without the attempt
    session.time = t
    session.step(step)
    assert session.get(names) == after
    session.set_state(state)
    session.time = t
    session.free_state(state)


def saved_bytes(fmu, h):
    """The serialized state of ``fmu`` after a step of ``h`` s (the state
    itself freed again)."""
    fmu.step(h)
    state = fmu.get_state()
    data = fmu.serialize_state(state)
    fmu.free_state(state)
    return data


def assert_round_trip(fmu, data, t, h, names):
    """``data``, saved at ``t`` s, restored: a step of ``h`` s from there
    gives exactly the values ``names`` of the same step without the detour."""
    fmu.step(h)
    want = fmu.get(names)
    state = fmu.deserialize_state(data)
    fmu.set_state(state)
    fmu.time = t
    fmu.step(h)
    assert fmu.get(names) == want
    fmu.free_state(state)
