"""Calling a cached task: refresh on request, re-run when its cached reference no longer points at anything."""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterator

from adaptigraph.hashing import value_sha256

# Names of the tasks a sweep was asked to refresh, and the calls already refreshed in this run (so a task
# asked twice with the same inputs, e.g. a baseline trained by the train stage and again by the evaluation,
# runs once and is a cache hit the second time).
_REFRESH: contextvars.ContextVar[tuple[frozenset[str], set[str]]] = contextvars.ContextVar(
    "adaptigraph_refresh", default=(frozenset(), set()))


@contextlib.contextmanager
def refreshing(task_names: set[str]) -> Iterator[None]:
    """Within the block, the named tasks ignore their cache once per distinct set of inputs."""
    token = _REFRESH.set((frozenset(task_names), set()))
    try:
        yield
    finally:
        _REFRESH.reset(token)


def refresh_requested(task, kwargs: dict) -> bool:
    """True (once per inputs) when `task` is to be refreshed; records the call as done."""
    names, done = _REFRESH.get()
    if task.name not in names:
        return False
    key = value_sha256([task.name, {k: v for k, v in kwargs.items() if k not in ("progress", "tracking")}])
    if key in done:
        return False
    done.add(key)
    return True


def _run(task, submit: bool, kwargs: dict):
    if submit:  # on the flow's task runner (a Dask cluster, say)
        future = task.submit(**kwargs)
        future.wait()
        return future.state
    return task(**kwargs, return_state=True)


def cached_call(task, valid: Callable[[dict], bool], submit: bool = False, **kwargs) -> tuple[dict, bool]:
    """Run `task`; refresh it when asked, or on a cache hit whose result fails `valid` (file deleted, run gone).

    Returns:
        (result, cache_hit)
    """
    if refresh_requested(task, kwargs):
        task = task.with_options(refresh_cache=True)
    state = _run(task, submit, kwargs)
    result, hit = state.result(), state.name == "Cached"
    if hit and not valid(result):
        state = _run(task.with_options(refresh_cache=True), submit, kwargs)
        result, hit = state.result(), False
    return result, hit
