"""Flows: train a model variant on a material's data, and evaluate it against the paper's baselines."""

from __future__ import annotations

import dataclasses
import time

from prefect import flow, task

from adaptigraph.dynamics.config import PROFILES, ModelInputError, warm_epochs
from flows.common import cached_call, refresh_requested
from flows.estimation import estimate
from flows.generate import generate
from tasks.estimation import held_out_objects
from tasks.models import evaluate_models, train_model
from tasks.tracking import model_ok

HELD_OUT_OBJECTS = 12  # test-split objects the demo estimates (a few seconds each)
ESTIMATION_PUSHES = 3  # estimate from the first three pushes, check on the last two


def dataset_ref(data: dict) -> dict:
    """The part of a data set's reference that identifies it (not whether it was a cache hit)."""
    return {k: data[k] for k in ("path", "sha256", "size", "episodes", "material", "profile", "seed")}


def training_settings(profile: str, epochs: int | None, seed: int, warm: bool = False) -> tuple[dict, dict]:
    """The profile's training budget and model size; `warm`: fewer epochs for a warm start."""
    config, overrides = PROFILES.get(profile, PROFILES["quick"])
    if not epochs and warm:
        epochs = warm_epochs(config.epochs)
    config = dataclasses.replace(config, seed=seed, **({"epochs": epochs} if epochs else {}))
    return dataclasses.asdict(config), dict(overrides)


def warm_start_ref(model: str) -> dict:
    """{model_uri, sha256} of a model to warm-start from (an alias is pinned to its version now)."""
    from adaptigraph.hashing import file_sha256
    from tasks.tracking import pinned_model, resolve_model

    model = pinned_model(model)
    return {"model_uri": model, "sha256": file_sha256(resolve_model(model))}


def baseline_variants(datasets: list[dict]) -> list[str]:
    """The paper's baselines for these data sets: Separate GNN, and Unified GNN when several materials."""
    return ["separate_gnn"] + (["unified_gnn"] if len({d["material"] for d in datasets}) > 1 else [])


def train_variants(datasets: list[dict], variants: list[str], profile: str, train_config: dict, overrides: dict,
                   progress: bool, tracking: dict | None = None) -> dict[str, tuple[dict, bool]]:
    """Train several variants side by side (on the flow's task runner: threads, a core each, or a Dask
    cluster) -> {variant: (ref, cache_hit)}."""
    args = dict(datasets=datasets, profile=profile, train_config=train_config, overrides=overrides, progress=progress,
                tracking=tracking)
    futures = {}
    for v in variants:
        fresh = refresh_requested(train_model, {**args, "variant": v})
        futures[v] = (train_model.with_options(refresh_cache=True) if fresh else train_model).submit(variant=v, **args)
    out = {}
    for variant, future in futures.items():
        future.wait()
        ref, hit = future.result(), future.state.name == "Cached"
        if hit and not model_ok(ref):  # its MLflow records were deleted since: train again
            ref, hit = cached_call(train_model.with_options(refresh_cache=True), model_ok, submit=True,
                                   variant=variant, **args)
        out[variant] = (ref, hit)
    return out


@flow(name="train")
def train(material: str, profile: str = "quick", variant: str = "ours", seed: int = 0, epochs: int | None = None,
          progress: bool = True, init_model: str | None = None) -> dict:
    """Data (cached) then one trained, registered model; returns {model_uri, run_id, cache_hit, ...}.

    `init_model`: warm-start from that model (same network; inputs matched by name), for
    `WARM_START_EPOCHS` of the profile's epochs unless `epochs` says otherwise.
    """
    start = time.perf_counter()
    init = warm_start_ref(init_model) if init_model else None
    data = generate(material=material, profile=profile, seed=seed, progress=progress)
    train_config, overrides = training_settings(profile, epochs, seed, warm=init is not None)
    if init:  # the base model's network, so its weights fit
        overrides = describe_model(init["model_uri"]).get("overrides", overrides)
    dataset = dataset_ref(data)
    ref, hit = cached_call(train_model, model_ok, datasets=[dataset], variant=variant, profile=profile,
                           train_config=train_config, overrides=overrides, progress=progress,
                           **({"init": init} if init else {}))
    return {**ref, "cache_hit": hit, "dataset": dataset, "seconds": round(time.perf_counter() - start, 3)}


@task(name="describe_model")
def describe_model(model: str) -> dict:
    """The provenance stored in a model file: data sets, training settings, variant, run."""
    from adaptigraph.dynamics.io import load_model
    from tasks.tracking import resolve_model

    _, extra = load_model(resolve_model(model))
    return extra


@flow(name="evaluate")
def evaluate(model: str, progress: bool = True) -> dict:
    """Held-out comparison of a model ('ours') with baselines trained on the same data and budget."""
    start = time.perf_counter()
    info = describe_model(model)
    datasets = [generate(material=d["material"], profile=d["profile"], seed=d["seed"], progress=progress)
                for d in info["datasets"]]
    for old, new in zip(info["datasets"], datasets):
        if new["sha256"] != old["sha256"]:
            raise ModelInputError(f"data set {old['path']} changed since the model was trained (sha256 differs)")
    datasets = [dataset_ref(d) for d in datasets]
    ours = {"model_uri": model, "run_id": info["run_id"]}
    trained = train_variants(datasets, baseline_variants(datasets), info["profile"], info["train_config"],
                             info["overrides"], progress)
    baselines = {variant: ref for variant, (ref, _) in trained.items()}
    result = evaluate_models(ours, baselines, datasets, info["train_config"])
    return {**result, "seconds": round(time.perf_counter() - start, 3)}



@flow(name="demo")
def demo(material: str = "rope", profile: str = "quick", seed: int = 0, progress: bool = True) -> dict:
    """The main job: data, the model and its baseline trained side by side, the held-out comparison."""
    start = time.perf_counter()
    data = generate(material=material, profile=profile, seed=seed, progress=progress)
    train_config, overrides = training_settings(profile, None, seed)
    trained = train_variants([dataset_ref(data)], ["ours", "separate_gnn"], profile, train_config, overrides, progress)
    ours, hit = trained["ours"]
    evaluation = evaluate(model=ours["model_uri"], progress=progress)
    objects = held_out_objects(dataset_ref(data), train_config, HELD_OUT_OBJECTS)
    estimates = estimate(model=ours["model_uri"], measurements=objects["path"], pushes=ESTIMATION_PUSHES)
    return {"generate": data, "train": {**ours, "cache_hit": hit, "dataset": dataset_ref(data)},
            "evaluate": evaluation, "estimate": estimates, "seconds": round(time.perf_counter() - start, 3)}
