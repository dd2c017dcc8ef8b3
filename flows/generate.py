"""Flow: a simulated data set for one material and profile (a cache hit when nothing changed)."""

from __future__ import annotations

import os
import time

from prefect import flow

from adaptigraph.settings import data_dir
from flows.common import cached_call
from registry import resolve
from tasks.data import generate_data, reference_ok


def generation_args(material: str, profile: str, seed: int, out: str | None = None,
                    ranges: dict[str, tuple[float, float]] | None = None, effects: dict[str, float] | None = None,
                    workers: int | None = None, progress: bool = True) -> dict:
    """The arguments of the generate_data task, checked against the registry."""
    spec, effects = resolve(material, profile, ranges, effects)
    return dict(material_json=spec.model_dump_json(), profile=profile, seed=seed,
                out_dir=str(out or data_dir() / "datasets"), effects=effects,
                workers=workers or os.cpu_count() or 1, progress=progress)


@flow(name="generate")
def generate(material: str, profile: str = "quick", seed: int = 0, out: str | None = None,
             ranges: dict[str, tuple[float, float]] | None = None,
             effects: dict[str, float] | None = None, workers: int | None = None,
             progress: bool = True) -> dict:
    """Generate (or reuse) a data set; returns its reference plus `cache_hit` and `seconds`."""
    start = time.perf_counter()
    args = generation_args(material, profile, seed, out, ranges, effects, workers, progress)
    ref, cache_hit = cached_call(generate_data, reference_ok, **args)  # regenerates a deleted file
    return {**ref, "cache_hit": cache_hit, "seconds": round(time.perf_counter() - start, 3)}
