"""Progress lines for long stages: into Prefect's run log (the UI shows them) when inside a run."""

from __future__ import annotations

import logging


def stage_logger():
    """Prefect's run logger inside a task or flow run, else the project's module logger."""
    try:
        from prefect import get_run_logger

        return get_run_logger()
    except Exception:  # noqa: BLE001 - outside a run context (MissingContextError)
        return logging.getLogger("adaptigraph")
