"""Prefect task: simulated data sets, content-addressed and cached on registry entry, profile, seed and code."""

from __future__ import annotations

from pathlib import Path

from prefect import task
from prefect.cache_policies import CacheKeyFnPolicy

from adaptigraph.hashing import file_sha256, value_sha256
from registry import Material, get_profile
from tasks.caching import code_digest, code_policy, simulation_digest
from tasks.progress import stage_logger

DATA_CODE = ("registry", "adaptigraph.episodes", "adaptigraph.pointcloud")  # + the material's own sim code


def dataset_name(material: Material, profile: str, seed: int, effects: dict | None) -> str:
    """File name keyed by everything that determines the bytes, the simulator's source included (its own:
    a scene added for another material changes no key)."""
    key = value_sha256([material.simulation_view(), profile, seed, effects or {}, code_digest(*DATA_CODE),
                        simulation_digest(material)])
    return f"{material.name}-{profile}-seed{seed}-{key[:16]}.h5"


def _simulation_key(context, parameters: dict) -> str:
    material = Material.model_validate_json(parameters["material_json"])
    return value_sha256([material.simulation_view(), simulation_digest(material)])


def reference_ok(ref: dict) -> bool:
    """True when the referenced file still exists with the recorded content (and size, when recorded)."""
    path = Path(ref["path"])
    return (path.is_file() and path.stat().st_size == ref.get("size", path.stat().st_size)
            and file_sha256(path) == ref["sha256"])


@task(name="generate_data",
      cache_policy=code_policy(*DATA_CODE, ignore=("material_json", "workers", "progress"))
      + CacheKeyFnPolicy(cache_key_fn=_simulation_key),
      persist_result=True, result_serializer="json")
def generate_data(material_json: str, profile: str, seed: int, out_dir: str,
                  effects: dict[str, float] | None = None, workers: int = 1, progress: bool = True) -> dict:
    """Simulate a data set into `out_dir`; returns {path, sha256, size, episodes, material, profile, seed}."""
    from sim.dataset import generate_dataset

    material = Material.model_validate_json(material_json)
    spec = get_profile(material, profile)
    path = Path(out_dir) / dataset_name(material, profile, seed, effects)
    path.parent.mkdir(parents=True, exist_ok=True)
    logger = stage_logger()
    step = max(1, spec.episodes // 10)

    def logged(done: int, total: int) -> None:
        if done % step == 0 or done == total:
            logger.info("generate %s %s seed %d: %d/%d episodes simulated", material.name, profile, seed, done, total)

    generate_dataset(material, spec, seed, path, workers=workers, effects=effects, progress=progress,
                     on_episode=logged)
    return {"path": str(path), "sha256": file_sha256(path), "size": path.stat().st_size,
            "episodes": spec.episodes, "material": material.name, "profile": profile, "seed": seed}
