"""An existing dask cluster for a batch: its address, the connection, the checks.

``tcp://HOST:PORT``, ``HOST:PORT`` or a scheduler file; a refused port, an
unknown host, a server that is not a dask scheduler and one that does not
answer are each told apart, within the scheduler timeout.
"""

import re
import time
from pathlib import Path

from nrm.frontends.batch_rows import one_line
from nrm.frontends.batch_work import describe
from nrm.limits import limit

#: Default wait for an external scheduler to answer (and to have a worker) [s]
#: (``scheduler_timeout``; at most its upper bound).
SCHEDULER_TIMEOUT = limit("scheduler_timeout").default


def unknown_host(e):
    """Whether a connection failed because the host name could not be resolved."""
    import socket
    text = str(e)
    return isinstance(e, socket.gaierror) or any(
        s in text for s in ("Name or service not known", "nodename nor servname",
                            "getaddrinfo failed", "No address associated with hostname",
                            "Temporary failure in name resolution"))


def _scheduler_address(address):
    """``tcp://HOST:PORT``, ``HOST:PORT`` or a scheduler file -> the address to
    connect to; a missing file or a port out of range is a ValueError at once."""
    import json

    if "://" not in address:
        host, sep, port = address.rpartition(":")
        if not (sep and port.isdigit()):          # not HOST:PORT: a scheduler file
            path = Path(address)
            if not path.is_file():
                raise ValueError(f"scheduler file {address} not found; allowed: "
                                 "tcp://HOST:PORT or a dask scheduler file")
            try:
                found = json.loads(path.read_text())["address"]
            except (OSError, ValueError, KeyError, TypeError):
                raise ValueError(f"scheduler file {address} is not a dask scheduler file "
                                 "(no address in it)") from None
            return _scheduler_address(str(found))
        address = "tcp://" + address
    scheme, _, rest = address.partition("://")
    if scheme in ("http", "https"):
        raise ValueError(f"scheduler = {address!r}: {scheme}:// is not a dask scheduler's "
                         "address (a dashboard's URL?); allowed: tcp://HOST:PORT (the "
                         "scheduler's port, 8786 by default) or a dask scheduler file")
    _, sep, port = rest.rpartition(":")
    if scheme in ("tcp", "tls") and not (sep and port.isdigit() and 1 <= int(port) <= 65535):
        raise ValueError(f"scheduler = {address!r}: the port is missing or out of range; "
                         "allowed: tcp://HOST:PORT with PORT in 1-65535")
    return address


def _causes(e):
    """``e`` and the exceptions it was raised from (dask wraps the socket's error)."""
    while e is not None:
        yield e
        e = e.__cause__


def _probe(address, timeout):
    """One dask handshake with the scheduler at ``address`` (``tcp://``),
    within ``timeout`` [s]: a refused port or an unknown host fails at once
    (distributed's error), a server that never answers as TimeoutError and
    one of another protocol as :class:`_NotDask`.

    Not ``distributed.comm.connect`` (distributed 2026.11): it retries every
    OSError, a refused port and a host name that does not resolve included,
    with backoff until its timeout and then says only "Timed out" (no setting
    stops it: ``distributed.comm.retry`` is for operations on a connection
    already made); and it waits for the handshake's answer without a timeout
    (a server that accepts and stays silent, such as a dashboard's port,
    would hold the Client for good). So one attempt of dask's connector and
    its handshake on that connection (one connection: a server may accept
    only one), bounded in time; in a thread of its own, as ``asyncio.run``
    needs one without a running loop (a notebook's has one)."""
    import asyncio
    import socket
    import threading

    from distributed.comm.addressing import parse_address
    from distributed.comm.registry import get_backend

    scheme, location = parse_address(address)
    accepted = []

    async def handshake():
        comm = await get_backend(scheme).get_connector().connect(location)
        accepted.append(True)
        try:
            await comm.write(comm.handshake_info())
            comm.handshake_configuration(comm.handshake_info(), await comm.read())
        except Exception:
            raise _NotDask() from None
        finally:
            comm.abort()

    outcome = []

    def attempt():
        try:
            host, _, port = location.rpartition(":")
            socket.getaddrinfo(host.strip("[]"), int(port), type=socket.SOCK_STREAM)
            asyncio.run(asyncio.wait_for(handshake(), timeout))
            outcome.append(None)
        except BaseException as e:       # handed to the caller's thread
            outcome.append(e)

    # The host name is looked up first in this daemon thread, joined for the
    # timeout (plus a second): distributed looks it up in asyncio's default
    # executor, whose threads asyncio.run and the interpreter's exit wait
    # for without a limit, so a hanging lookup there would hold the caller
    # (and its exit) well past the timeout. Left behind, this thread holds
    # no Client and does not delay the exit.
    thread = threading.Thread(target=attempt, name="nrm-batch-connect", daemon=True)
    thread.start()
    thread.join(timeout + 1.0)
    error = outcome[0] if outcome else asyncio.TimeoutError()
    if isinstance(error, asyncio.TimeoutError):
        raise TimeoutError("a server accepts the connection but does not answer; is it the "
                           "dashboard port or another service?" if accepted else
                           "nothing accepts the connection" if outcome else
                           "the host name lookup or the connection did not finish") from None
    if error is not None:
        raise error


def _socket_reason(e):
    """The operating system's words for why a connection failed ("No route to
    host"), from ``e`` or what it was raised from; None if none says."""
    for c in _causes(e):
        if isinstance(c, OSError) and c.strerror:
            return c.strerror
    return None


def _without_reprs(text):
    """``text`` without the ``in <... object at 0x...>:`` distributed puts first."""
    return re.sub(r"\bin <[^<>]* object at 0x[0-9a-fA-F]+>:\s*", "", text).strip()


class _NotDask(Exception):
    pass


def connect(address, timeout, check):
    """A Client of the scheduler at ``address`` (URL or scheduler file), checked
    by ``check(client, seconds_left)``; the probe, the Client (its
    ``timeout``) and the check share the ``timeout`` [s]."""
    from dask.distributed import Client

    given = address
    address = _scheduler_address(address)
    deadline = time.monotonic() + timeout
    advice = "start one with 'dask scheduler', or leave out the scheduler for a local cluster"
    try:
        if address.startswith("tcp://"):     # (TLS needs the user's security config)
            _probe(address, timeout)
        client = Client(address, timeout=max(deadline - time.monotonic(), 0.5))
    except _NotDask:
        raise OSError(f"the server at {given} does not speak the dask protocol (is it "
                      "the dashboard port?); give the scheduler's address, "
                      "tcp://HOST:8786 by default") from None
    except OSError as e:
        if any(isinstance(c, ConnectionRefusedError) for c in _causes(e)):
            raise OSError(f"no dask scheduler at {given}: the connection is refused; "
                          f"{advice}") from None
        if any(unknown_host(c) for c in _causes(e)):
            raise OSError(f"the host of {given} could not be resolved ({one_line(e, 120)}); give "
                          "the scheduler's host name or IP address") from None
        reason = _socket_reason(e)
        if reason and not isinstance(e, TimeoutError):
            named = "" if given == address else f" (the scheduler of {given})"
            raise OSError(f"cannot reach {address.split('://', 1)[-1]}{named}: {reason}; "
                          "check the scheduler's address and the network") from None
        raise OSError(f"no dask scheduler answers at {given} within {timeout:g} s "
                      f"({_without_reprs(one_line(e, 120)) or type(e).__name__}); "
                      f"{advice}") from None
    except Exception as e:
        raise ValueError(f"scheduler = {given!r} cannot be used: {describe(e)}; allowed: "
                         "tcp://HOST:PORT or a dask scheduler file") from None
    try:
        check(client, max(deadline - time.monotonic(), 0.1))
    except BaseException:
        client.close()
        raise
    return client
