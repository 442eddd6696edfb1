"""The scheduler timeout holds while a host name lookup hangs."""

import socket
import time

import pytest

from nrm.frontends import batch_remote


def test_a_hanging_host_name_lookup_is_said_within_the_scheduler_timeout(monkeypatch):
    """distributed resolves the scheduler's host in asyncio's default
    executor, which ``asyncio.run`` waits for without a limit: a resolver
    that takes 20 s must not hold ``nrm batch --scheduler`` past its 2 s
    timeout (plus the second the probe's thread is given)."""
    real = socket.getaddrinfo

    def slow(host, *args, **kwargs):
        if host == "slow-lookup.example":
            time.sleep(20)
            raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")
        return real(host, *args, **kwargs)

    monkeypatch.setattr(socket, "getaddrinfo", slow)
    start = time.monotonic()
    with pytest.raises(OSError) as error:
        batch_remote.connect("tcp://slow-lookup.example:8786", 2.0, lambda client, left: None)
    took = time.monotonic() - start
    assert took < 5.0, took
    assert "slow-lookup.example" in str(error.value) and "2 s" in str(error.value), error.value
