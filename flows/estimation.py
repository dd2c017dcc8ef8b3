"""Flow: estimate the physical properties of every object in a measurement file."""

from __future__ import annotations

import time

from prefect import flow

from adaptigraph.hashing import file_sha256
from tasks.estimation import estimate_properties, search_settings
from tasks.tracking import pinned_model, resolve_model


@flow(name="estimate")
def estimate(model: str, measurements: str, pushes: int | None = None, trials: int | None = None,
             seed: int = 0) -> dict:
    """Few-shot estimation per episode; cached on the model version, the file's content and settings."""
    start = time.perf_counter()
    model = pinned_model(model)  # an alias moves; the version it points at now is what gets cached
    ref = {"path": measurements, "sha256": file_sha256(measurements)}
    result = estimate_properties(model, file_sha256(resolve_model(model)), ref, pushes, search_settings(trials, seed))
    return {**result, "model_uri": model, "seconds": round(time.perf_counter() - start, 3)}
