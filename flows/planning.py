"""Flow: closed-loop planning with a model, adapted to each object from a few pushes."""

from __future__ import annotations

import time
from pathlib import Path

from prefect import flow

from adaptigraph.hashing import file_sha256
from flows.common import cached_call
from tasks.planning import plan_episodes, plan_settings
from tasks.tracking import pinned_model, resolve_model


@flow(name="plan")
def plan(model: str, material: str, task: str, episodes: int = 20, seed: int = 0, samples: int | None = None,
         steps: int | None = None, interactions: int | None = None) -> dict:
    """`episodes` objects (seeds seed...): estimate φ, then MPC with adapted, unadapted and true φ; cached on
    the model version, the material's declaration, the task and the settings."""
    from registry import get_material

    start = time.perf_counter()
    model = pinned_model(model)
    result, hit = cached_call(plan_episodes, lambda r: Path(r["results"]).is_file(), model_uri=model,
                              model_sha256=file_sha256(resolve_model(model)),
                              material_json=get_material(material).model_dump_json(), task_name=task,
                              episodes=episodes, seed=seed, plan_config=plan_settings(samples, steps, interactions, seed))
    return {**result, "model_uri": model, "cache_hit": hit, "seconds": round(time.perf_counter() - start, 3)}
