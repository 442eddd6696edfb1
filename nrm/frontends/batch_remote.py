"""An existing dask cluster for a batch: its address, the connection, the checks.

``tcp://HOST:PORT``, ``HOST:PORT`` or a scheduler file; a refused port, an
unknown host, a server that is not a dask scheduler and one that does not
answer are each told apart, within the scheduler timeout.
"""

import contextlib
import threading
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


async def _probe(address, timeout):
    """One dask handshake with the scheduler at ``address``, within ``timeout``
    (distributed's own connect retries a refused port until its timeout and
    waits for the handshake's answer without one)."""
    import asyncio

    from distributed.comm.addressing import parse_address
    from distributed.comm.registry import get_backend

    scheme, loc = parse_address(address)
    connector = get_backend(scheme).get_connector()
    try:
        comm = await asyncio.wait_for(connector.connect(loc, deserialize=True), timeout)
    except asyncio.TimeoutError:
        raise TimeoutError(f"no answer in {timeout:g} s") from None
    except OSError as e:
        if "refused" in str(e).lower():
            raise ConnectionRefusedError("connection refused") from None
        raise
    try:
        await asyncio.wait_for(comm.write(comm.handshake_info()), timeout)
        answer = await asyncio.wait_for(comm.read(), timeout)
        if not isinstance(answer, dict):
            raise ValueError(answer)
    except asyncio.TimeoutError:
        raise TimeoutError("a server accepts the connection but does not answer; is it "
                           "the dashboard port or another service?") from None
    except Exception:
        raise _NotDask() from None
    finally:
        comm.abort()


class _NotDask(Exception):
    pass


def _bounded(task, seconds):
    """``task()`` in a daemon thread, waiting at most ``seconds``: returns its
    result or raises its exception; ``None, True`` if it is still running
    (its later result, a Client, is then closed)."""
    box, lock = {}, threading.Lock()

    def target():
        try:
            value, error = task(), None
        except BaseException as e:            # noqa: BLE001 - handed to the caller
            value, error = None, e
        with lock:
            if box.get("abandoned"):
                if value is not None:
                    with contextlib.suppress(Exception):
                        value.close()
                return
            box["value"], box["error"] = value, error

    thread = threading.Thread(target=target, name="nrm-batch-connect", daemon=True)
    thread.start()
    thread.join(seconds)
    with lock:
        if "error" not in box:
            box["abandoned"] = True
            return None, True
    if box["error"] is not None:
        raise box["error"]
    return box["value"], False


def connect(address, timeout, check):
    """A Client of the scheduler at ``address`` (URL or scheduler file), checked
    by ``check(client, seconds_left)``; the whole connection takes at most
    ``timeout`` (plus about a second) whatever the other side does."""
    import asyncio

    given = address
    address = _scheduler_address(address)
    deadline = time.monotonic() + timeout
    stage = ["connect"]

    def connect():
        from dask.distributed import Client
        if address.startswith("tcp://"):      # (TLS needs the user's security config)
            asyncio.run(_probe(address, timeout))
        stage[0] = "client"
        client = Client(address, timeout=max(deadline - time.monotonic(), 0.5))
        try:
            stage[0] = "check"
            check(client, max(deadline - time.monotonic(), 0.1))
        except BaseException:
            client.close()
            raise
        return client

    advice = "start one with 'dask scheduler', or leave out the scheduler for a local cluster"
    try:
        client, late = _bounded(connect, timeout + 1.0)
    except ConnectionRefusedError:
        raise OSError(f"no dask scheduler at {given}: the connection is refused; "
                      f"{advice}") from None
    except _NotDask:
        raise OSError(f"the server at {given} does not speak the dask protocol (is it "
                      "the dashboard port?); give the scheduler's address, "
                      "tcp://HOST:8786 by default") from None
    except (OSError, TimeoutError) as e:
        if unknown_host(e):
            raise OSError(f"the host of {given} could not be resolved ({one_line(e, 120)}); give "
                          "the scheduler's host name or IP address") from None
        raise OSError(f"no dask scheduler answers at {given} within {timeout:g} s "
                      f"({one_line(e, 120)}); {advice}") from None
    except (RuntimeError, ValueError):
        raise
    except Exception as e:
        raise ValueError(f"scheduler = {given!r} cannot be used: {describe(e)}; allowed: "
                         "tcp://HOST:PORT or a dask scheduler file") from None
    if late:
        if stage[0] == "check":
            raise RuntimeError(f"the dask scheduler at {given} answers, but its workers "
                               f"did not within {timeout:g} s")
        raise OSError(f"no dask scheduler answers at {given} within {timeout:g} s (a "
                      "server accepts the connection but does not answer; is it the "
                      f"dashboard port or another service?); {advice}")
    return client
