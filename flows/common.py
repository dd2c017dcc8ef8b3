"""Calling a cached task and re-running it when its cached reference no longer points at anything."""

from __future__ import annotations

from collections.abc import Callable


def cached_call(task, valid: Callable[[dict], bool], **kwargs) -> tuple[dict, bool]:
    """Run `task`; on a cache hit whose result fails `valid` (file deleted, run gone), refresh it.

    Returns:
        (result, cache_hit)
    """
    state = task(**kwargs, return_state=True)
    result, hit = state.result(), state.name == "Cached"
    if hit and not valid(result):
        state = task.with_options(refresh_cache=True)(**kwargs, return_state=True)
        result, hit = state.result(), False
    return result, hit
