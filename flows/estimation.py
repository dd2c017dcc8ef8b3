"""Flow: estimate the physical properties of every object in a measurement file."""

from __future__ import annotations

import time
from pathlib import Path

from prefect import flow

from adaptigraph.hashing import file_sha256
from flows.common import cached_call
from tasks.estimation import estimate_properties, search_settings
from tasks.tracking import pinned_model, resolve_model


def estimate_file(model: str, measurements: str, pushes: int | None, trials: int | None, seed: int,
                  tracking: dict | None = None) -> tuple[dict, bool]:
    """The estimation task on a pinned model version and the file's content -> (result, cache_hit)."""
    model = pinned_model(model)  # an alias moves; the version it points at now is what gets cached
    ref = {"path": measurements, "sha256": file_sha256(measurements)}
    result, hit = cached_call(estimate_properties, lambda r: Path(r["results"]).is_file(), model_uri=model,
                              model_sha256=file_sha256(resolve_model(model)), measurements=ref, pushes=pushes,
                              search_config=search_settings(trials, seed), tracking=tracking)
    return {**result, "model_uri": model}, hit


@flow(name="estimate")
def estimate(model: str, measurements: str, pushes: int | None = None, trials: int | None = None,
             seed: int = 0) -> dict:
    """Few-shot estimation per episode; cached on the model version, the file's content and settings."""
    start = time.perf_counter()
    result, hit = estimate_file(model, measurements, pushes, trials, seed)
    return {**result, "cache_hit": hit, "seconds": round(time.perf_counter() - start, 3)}
