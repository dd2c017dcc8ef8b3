"""`adaptigraph`: parse, set the embedded defaults, run one subcommand, print its result.

Logs and progress go to stderr; with --json, stdout carries one JSON object. Bad input exits 2 with one
line naming what was wrong; Ctrl-C or `kill` unwinds (temporary files removed) and exits 130.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
import time

from adaptigraph import interruption
from adaptigraph.settings import check_servers, configure_environment
from cli.parser import build_parser
from cli.values import UsageError


def _known_errors() -> tuple[type[BaseException], ...]:
    from adaptigraph.dynamics.config import ModelInputError
    from adaptigraph.episodes import EpisodeFormatError
    from adaptigraph.experiment import SpecError
    from adaptigraph.settings import ServerUnreachable
    from registry import RegistryError

    known = [UsageError, RegistryError, EpisodeFormatError, FileNotFoundError, ModelInputError, SpecError,
             ServerUnreachable]
    # errors of modules that load torch or MLflow: only raised once their module was imported, so a
    # command that failed before needing them does not pay seconds of imports to say so
    for module, name in (("adaptigraph.dynamics.io", "ModelFileError"),
                         ("adaptigraph.dynamics.train", "TrainingDiverged"),
                         ("tasks.runs", "RunLookupError"), ("tasks.tracking", "ModelReferenceError"),
                         ("sim.replay", "UnsupportedPush"), ("adaptigraph.planning.tasks", "PlanningInputError")):
        if module in sys.modules:
            known.append(getattr(sys.modules[module], name))
    return tuple(known)


GRACE = float(os.environ.get("ADAPTIGRAPH_KILL_GRACE", "30"))  # s after Ctrl-C or kill before worker threads
# (a training, say) are cut off
# fd: where --json writes its object, once; interrupted: a SIGTERM or SIGINT arrived; unwinding: our handler raised
_RESULT = {"fd": None, "lock": threading.Lock(), "interrupted": False, "unwinding": False}


def _emit(payload: dict) -> None:
    with _RESULT["lock"]:
        if _RESULT["fd"] is not None:
            os.write(_RESULT["fd"], (json.dumps(payload, sort_keys=True) + "\n").encode())
            os.close(_RESULT["fd"])
            _RESULT["fd"] = None


def _hard_exit(code: int) -> None:
    try:
        _emit({"error": "interrupted"})
    except OSError:  # the reader has gone (its end of the pipe closed): exit all the same
        pass
    os._exit(code)


def _terminate(signum, frame):
    """Unwind like Ctrl-C (temporary files are removed); then end the process even if threads still run.

    Nothing is lost by the hard exit: every file is written atomically and training checkpoints each epoch.
    """
    interruption.request()
    if _RESULT["unwinding"]:  # Prefect re-sends SIGTERM to us after its own handler: unwind only once
        return
    _RESULT["interrupted"] = _RESULT["unwinding"] = True
    _arm_hard_exit(128 + signum)
    raise KeyboardInterrupt


def _arm_hard_exit(code: int) -> None:
    """End the process `GRACE` s from now even if worker threads still run (once)."""
    with _RESULT["lock"]:
        if _RESULT.get("timer") is not None:
            return
        _RESULT["timer"] = threading.Timer(GRACE, _hard_exit, args=(code,))
    _RESULT["timer"].daemon = True
    _RESULT["timer"].start()


def _watch_signals() -> None:
    """Arm the hard exit on SIGTERM or SIGINT whichever handler takes it: inside a flow run Prefect's own
    handler replaces ours, and its unwinding then waits for the task threads (a training) to finish.
    The interpreter writes every caught signal's number to the wakeup fd, handler or not (once per process)."""
    if _RESULT.get("watcher") is not None:
        return
    import socket

    reader, writer = socket.socketpair()
    writer.setblocking(False)
    try:
        signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    except ValueError:  # not the main thread
        reader.close()
        writer.close()
        return
    _RESULT["watcher"] = (reader, writer)

    def watch() -> None:
        while data := reader.recv(64):
            for signum in data:
                if signum in (signal.SIGTERM, signal.SIGINT):
                    _RESULT["interrupted"] = True  # not "unwinding": this thread may run before the handler
                    interruption.request()
                    _arm_hard_exit(128 + signum)

    threading.Thread(target=watch, name="signal-watcher", daemon=True).start()


def _interruptions() -> tuple[type[BaseException], ...]:
    """Ctrl-C, and Prefect's TerminationSignal (what SIGTERM becomes inside a flow run)."""
    found: list[type[BaseException]] = [KeyboardInterrupt]
    exceptions = sys.modules.get("prefect.exceptions")
    if exceptions is not None and hasattr(exceptions, "TerminationSignal"):
        found.append(exceptions.TerminationSignal)
    return tuple(found)


def main(argv: list[str] | None = None) -> int:
    started = time.perf_counter()
    args = build_parser().parse_args(argv)
    configure_environment()
    interruption.clear()
    _RESULT["interrupted"] = _RESULT["unwinding"] = False
    signal.signal(signal.SIGTERM, _terminate)  # `kill` unwinds like Ctrl-C: temporary files are removed
    signal.signal(signal.SIGINT, _terminate)
    _watch_signals()
    # In --json mode everything but the result (Prefect and taichi logs, subprocess output) goes to stderr.
    saved_stdout = None
    if args.json:
        sys.stdout.flush()
        _RESULT["fd"], saved_stdout = os.dup(1), os.dup(1)
        os.dup2(2, 1)
    code, payload = 0, None
    try:
        with contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext():
            if args.command not in ("registry", "validate"):
                check_servers()
            payload = args.fn(args)
        payload["seconds"] = round(time.perf_counter() - started, 3)
        if _RESULT["interrupted"]:  # the signal's exception was swallowed (a destructor) and the work ran on
            print(f"adaptigraph {args.command}: interrupted after its work was complete; its results were kept",
                  file=sys.stderr)
            code, payload = 130, {"error": "interrupted", "result": payload}
    except _known_errors() as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"adaptigraph {args.command}: error: {message}", file=sys.stderr)
        code, payload = 2, {"error": message}
    except BaseException as exc:
        # a library may turn the KeyboardInterrupt our signal handler raised into its own error (taichi's
        # import says "initialization failed"): after a signal, whatever unwinds is the interruption
        if not isinstance(exc, _interruptions()) and not _RESULT["interrupted"]:
            raise
        _RESULT["interrupted"] = True
        print(f"adaptigraph {args.command}: interrupted; nothing partial was kept", file=sys.stderr)
        code, payload = 130, {"error": "interrupted"}
    _emit(payload)
    if saved_stdout is not None:  # called in-process (tests, scripts): give the caller its stdout back
        sys.stdout.flush()
        os.dup2(saved_stdout, 1)
        os.close(saved_stdout)
    return code

