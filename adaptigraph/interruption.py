"""A stop request that outlives a swallowed exception.

A signal handler that raises (Ctrl-C's KeyboardInterrupt, Prefect's TerminationSignal) loses its exception when
the signal lands inside a destructor: h5py frees its objects in Cython `__dealloc__`, whose exceptions Python
prints as "Exception ignored" and drops, and the interrupted work would then run to its end. The command line
records every termination signal here as well; long loops call `check()` at their safe points (after each
episode written, say), so a stop that was asked for stops them within one step.
"""

from __future__ import annotations

import threading

_requested = threading.Event()


def request() -> None:
    """Ask every loop that calls `check()` to stop (safe from a signal handler or any thread)."""
    _requested.set()


def requested() -> bool:
    return _requested.is_set()


def clear() -> None:
    """Forget a request (a new command in the same process)."""
    _requested.clear()


def check() -> None:
    """Raise KeyboardInterrupt when a stop was requested; call where stopping leaves nothing half-done."""
    if _requested.is_set():
        raise KeyboardInterrupt("stop requested")
