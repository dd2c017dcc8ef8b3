"""Flow: closed-loop planning with a model, adapted to each object from a few pushes."""

from __future__ import annotations

import time
from pathlib import Path

from prefect import flow

from adaptigraph.hashing import file_sha256
from flows.common import cached_call
from tasks.planning import plan_episodes, plan_settings
from tasks.tracking import pinned_model, resolve_model


def plan_with(model: str, material: str, task: str, episodes: int, seed: int, samples: int | None = None,
              steps: int | None = None, interactions: int | None = None,
              tracking: dict | None = None) -> tuple[dict, bool]:
    """The planning task on a pinned model version -> (result with its model_uri, cache_hit)."""
    from registry import get_material

    model = pinned_model(model)  # an alias moves; the version it points at now is what gets cached
    result, hit = cached_call(plan_episodes, lambda r: Path(r["results"]).is_file(), model_uri=model,
                              model_sha256=file_sha256(resolve_model(model)),
                              material_json=get_material(material).model_dump_json(), task_name=task,
                              episodes=episodes, seed=seed, plan_config=plan_settings(samples, steps, interactions, seed),
                              tracking=tracking)
    return {**result, "model_uri": model}, hit


@flow(name="plan")
def plan(model: str, material: str, task: str, episodes: int = 20, seed: int = 0, samples: int | None = None,
         steps: int | None = None, interactions: int | None = None) -> dict:
    """`episodes` objects (seeds seed...): estimate φ, then MPC with adapted, unadapted and true φ; cached on
    the model version, the material's declaration, the task and the settings."""
    start = time.perf_counter()
    result, hit = plan_with(model, material, task, episodes, seed, samples, steps, interactions)
    return {**result, "cache_hit": hit, "seconds": round(time.perf_counter() - start, 3)}
