"""The embedded Prefect server: with no server configured, each command starts its own (API only)."""

from __future__ import annotations

import os
import signal
import sys
import time

from adaptigraph.settings import ServerUnreachable

_SERVER: dict = {"process": None}


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _die_with_parent() -> None:  # in the child, before exec: a SIGKILLed parent takes its server with it
    import ctypes

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def start_flows() -> None:
    """Ready the flows: with no Prefect server configured, start this run's own one (the project's
    PREFECT_HOME database, API only, like Prefect's ephemeral mode) as a subprocess and import the flow
    modules while it comes up, instead of one after the other (on 2 cores this takes ~7 s off every
    command). In a process that has already imported Prefect (tests, scripts) its own ephemeral mode
    is left to work as it does."""
    if os.environ.get("PREFECT_API_URL") or "prefect" in sys.modules:
        import flows.sweep
        return
    import fcntl

    url = f"http://127.0.0.1:{_free_port()}"
    os.makedirs(os.environ["PREFECT_HOME"], exist_ok=True)
    # Commands started together on one project: each server migrates the shared database as it starts, and
    # two migrations at once fail ("duplicate column"); a server starts only once the one before it answers
    lock = open(os.path.join(os.environ["PREFECT_HOME"], "embedded-server.lock"), "a")
    fcntl.flock(lock, fcntl.LOCK_EX)
    try:
        _start(url)
    finally:
        fcntl.flock(lock, fcntl.LOCK_UN)
        lock.close()


def _start(url: str) -> None:
    import subprocess
    import urllib.request

    log = open(os.path.join(os.environ["PREFECT_HOME"], "embedded-server.log"), "ab")
    _SERVER["process"] = subprocess.Popen(
        [sys.executable, "-m", "prefect", "server", "start", "--host", "127.0.0.1", "--port", url.rsplit(":", 1)[1],
         "--no-services", "--no-ui"], stdout=log, stderr=log, stdin=subprocess.DEVNULL,
        env={**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}, preexec_fn=_die_with_parent)
    log.close()
    import atexit

    atexit.register(stop_server)  # registered before Prefect's own exit handlers, so it runs after them
    os.environ["PREFECT_API_URL"] = f"{url}/api"  # before Prefect is imported: its settings read it then
    import flows.sweep  # noqa: F401 - prefect, mlflow and the tasks, while the server starts
    deadline = time.monotonic() + float(os.environ.get("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "90"))
    while True:
        try:
            with urllib.request.urlopen(f"{url}/api/health", timeout=2) as response:
                response.read()
            return
        except OSError:
            if _SERVER["process"].poll() is not None or time.monotonic() > deadline:
                raise ServerUnreachable(f"the embedded Prefect server did not start (log: "
                                        f"{os.environ['PREFECT_HOME']}/embedded-server.log)") from None
            time.sleep(0.2)


def stop_server() -> None:
    process, _SERVER["process"] = _SERVER["process"], None
    if process is not None and process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=10)
        except Exception:  # noqa: BLE001 - TimeoutExpired, or interrupted while waiting
            process.kill()
            process.wait()
