"""Flows: train a model variant on a material's data, and evaluate it against the paper's baselines."""

from __future__ import annotations

import time

from prefect import flow
from prefect.futures import as_completed

from adaptigraph.dynamics.config import ModelInputError, joint_training_settings, training_settings
from flows.common import cached_call, refresh_requested
from registry import get_material, material_list
from flows.estimation import estimate
from flows.generate import generate
from tasks.estimation import held_out_objects
from tasks.models import describe_model, evaluate_models, pool_evaluations, train_model
from tasks.tracking import model_ok

TRAINING_SEEDS = 3  # an ordering shown at one training seed is within what a seed changes
SIDE_BY_SIDE = 2  # trainings at once: one core each on this machine
HELD_OUT_OBJECTS = 12  # test-split objects the demo estimates (a few seconds each)
ESTIMATION_PUSHES = 3  # estimate from the first three pushes, check on the last two


def dataset_ref(data: dict) -> dict:
    """The part of a data set's reference that identifies it (not whether it was a cache hit)."""
    return {k: data[k] for k in ("path", "sha256", "size", "episodes", "material", "profile", "seed")}


def warm_start_ref(model: str) -> dict:
    """{model_uri, sha256} of a model to warm-start from (an alias is pinned to its version now)."""
    from adaptigraph.hashing import file_sha256
    from tasks.tracking import pinned_model, resolve_model

    model = pinned_model(model)
    return {"model_uri": model, "sha256": file_sha256(resolve_model(model))}


def baseline_methods(datasets: list[dict]) -> dict[str, dict[str, tuple[str, list[dict]]]]:
    """The paper's baselines for these data sets: per method and material, the variant of its model and the
    data sets that model trains on. One material: Separate GNN. Several: Separate GNN (one model per
    material, no φ), Unified GNN (one over all, no material or φ), and ours trained on each material alone
    (what one model over all must match)."""
    by_material: dict[str, list[dict]] = {}
    for d in datasets:
        by_material.setdefault(d["material"], []).append(d)
    if len(by_material) == 1:
        return {"separate_gnn": {m: ("separate_gnn", datasets) for m in by_material}}
    return {"separate_gnn": {m: ("separate_gnn", ds) for m, ds in by_material.items()},
            "unified_gnn": {m: ("unified_gnn", datasets) for m in by_material},
            "ours_single_material": {m: ("ours", ds) for m, ds in by_material.items()}}


def variant_jobs(datasets: list[dict], names: list[str], train_config: dict) -> dict[str, dict]:
    """What the train stage trains for `names` (variants or `baseline_methods`) at one seed -> {name: job}:
    a variant over all the data sets; a baseline over several materials that is one model per material
    (Separate GNN, ours on each alone) as one job per material ('separate_gnn.rope')."""
    methods = baseline_methods(datasets)
    jobs = {}
    for name in names:
        per = methods.get(name, {"": (name, datasets)})
        if len({tuple(d["sha256"] for d in ds) for _, ds in per.values()}) == 1:
            variant, ds = next(iter(per.values()))
            jobs[name] = {"variant": variant, "train_config": train_config, "datasets": ds}
        else:
            for material, (variant, ds) in per.items():
                jobs[f"{name}.{material}"] = {"variant": variant, "train_config": train_config, "datasets": ds}
    return jobs


def train_jobs(jobs: list[dict], profile: str, overrides: dict, progress: bool, tracking: dict | None = None,
               side_by_side: int | None = None, init: dict | None = None) -> list[tuple[dict, bool]]:
    """Train jobs ({variant, train_config, datasets}) on the flow's task runner (threads, a core each, or
    a Dask cluster), at most `side_by_side` at once (all by default): the next starts as soon as one ends,
    a cache hit at once -> per job (ref, cache_hit), in order.

    `init`: the model "ours" jobs over all the jobs' data sets warm-start from (baselines, and ours on one
    material of several, always train from scratch)."""
    everything = {d["sha256"] for job in jobs for d in job["datasets"]}
    out: list[tuple[dict, bool] | None] = [None] * len(jobs)
    limit = side_by_side or max(1, len(jobs))
    waiting, running = list(range(len(jobs))), {}
    while waiting or running:
        while waiting and len(running) < limit:
            i = waiting.pop(0)
            job = jobs[i]
            warm = init and job["variant"] == "ours" and {d["sha256"] for d in job["datasets"]} == everything
            args = dict(datasets=job["datasets"], variant=job["variant"], profile=profile,
                        train_config=job["train_config"], overrides=overrides, progress=progress, tracking=tracking,
                        **({"init": init} if warm else {}))
            fresh = refresh_requested(train_model, args)
            future = (train_model.with_options(refresh_cache=True) if fresh else train_model).submit(**args)
            running[future] = (i, args)
        future = next(as_completed(list(running)))
        i, args = running.pop(future)
        ref, hit = future.result(), future.state.name == "Cached"
        if hit and not model_ok(ref):  # its MLflow records were deleted since: train again
            ref, hit = cached_call(train_model.with_options(refresh_cache=True), model_ok, submit=True, **args)
        out[i] = (ref, hit)
    return out


def train_variants(datasets: list[dict], variants: list[str], profile: str, train_config: dict, overrides: dict,
                   progress: bool, tracking: dict | None = None,
                   side_by_side: int | None = None) -> dict[str, tuple[dict, bool]]:
    """Train variants and baselines (`variant_jobs`), `side_by_side` at once (all by default) -> {name: (ref,
    cache_hit)}."""
    jobs = variant_jobs(datasets, variants, train_config)
    return dict(zip(jobs, train_jobs(list(jobs.values()), profile, overrides, progress, tracking, side_by_side)))


def seed_configs(train_config: dict, seeds: int) -> list[dict]:
    """The training settings at `seeds` training seeds: the given one first, then the next ones."""
    if seeds < 1:
        raise ModelInputError(f"seeds must be at least 1, not {seeds}")
    return [{**train_config, "seed": train_config["seed"] + i} for i in range(seeds)]


def _job_key(variant: str, train_config: dict, datasets: list[dict]) -> tuple:
    return variant, train_config["seed"], tuple(d["sha256"] for d in datasets)


def evaluate_over_seeds(ours: dict, datasets: list[dict], profile: str, train_config: dict, overrides: dict,
                        seeds: int, progress: bool, tracking: dict | None = None, init: dict | None = None,
                        submit: bool = False, side_by_side: int | None = SIDE_BY_SIDE) -> tuple[dict, bool]:
    """Ours (given, at train_config's seed) retrained at the other seeds, every baseline (`baseline_methods`)
    at every seed, `side_by_side` trainings at a time; per material, one held-out comparison per seed, then
    their pooling (`pool_evaluations`) -> (pooled result, cache_hit of the pooling).

    Over several materials the result is {materials: {material: pooled result}, table, seeds, models,
    run_ids, plots}: one table per material (`per_material` reads either shape)."""
    configs = seed_configs(train_config, seeds)
    methods = baseline_methods(datasets)
    jobs: dict[tuple, dict] = {}
    for i, c in enumerate(configs):
        wanted = ([("ours", datasets)] if i else []) + [job for per in methods.values() for job in per.values()]
        for variant, ds in wanted:
            jobs.setdefault(_job_key(variant, c, ds), {"variant": variant, "train_config": c, "datasets": ds})
    trained = dict(zip(jobs, train_jobs(list(jobs.values()), profile, overrides, progress, tracking, side_by_side,
                                        init)))
    models = [ours["model_uri"]] + [trained[_job_key("ours", c, datasets)][0]["model_uri"] for c in configs[1:]]
    pooled, hits = {}, []
    for material in sorted({d["material"] for d in datasets}):
        evaluations = []
        for i, c in enumerate(configs):
            mine = ours if i == 0 else trained[_job_key("ours", c, datasets)][0]
            evaluations.append(cached_call(
                evaluate_models, _plotted, submit=submit,
                ours={"model_uri": mine["model_uri"], "run_id": mine["run_id"]},
                baselines={name: trained[_job_key(per[material][0], c, per[material][1])][0]
                           for name, per in methods.items()},
                datasets=[d for d in datasets if d["material"] == material], train_config=c, tracking=tracking)[0])
        pooled[material], hit = cached_call(pool_evaluations, _plotted, submit=submit, evaluations=evaluations,
                                            seeds=[c["seed"] for c in configs], models=models,
                                            ours_run_id=ours["run_id"], tracking=tracking)
        hits.append(hit)
    if len(pooled) == 1:
        return next(iter(pooled.values())), hits[0]
    return {"materials": pooled, "seeds": [c["seed"] for c in configs], "models": models,
            "run_ids": {m: r["run_id"] for m, r in pooled.items()}, "plots": {m: r["plot"] for m, r in pooled.items()},
            "table": "\n\n".join(f"{m}:\n{r['table']}" for m, r in pooled.items())}, all(hits)


def per_material(result: dict, materials: list[str]) -> dict[str, dict]:
    """{material: pooled comparison} of an `evaluate_over_seeds` result over `materials` (one or several)."""
    return result["materials"] if "materials" in result else {materials[0]: result}


def _plotted(result: dict) -> bool:
    """A cached evaluation still holds: its plot and results file are there."""
    from pathlib import Path

    return Path(result["plot"]).is_file() and Path(result.get("results", "")).is_file()


@flow(name="train")
def train(material: str, profile: str = "quick", variant: str = "ours", seed: int = 0, epochs: int | None = None,
          progress: bool = True, init_model: str | None = None) -> dict:
    """Data (cached) then one trained, registered model; returns {model_uri, run_id, cache_hit, ...}.

    `material`: one material, or several separated by commas ("rope,box"): one model over all of them.
    `init_model`: warm-start from that model (same network; inputs matched by name), for
    `WARM_START_EPOCHS` of the profile's epochs unless `epochs` says otherwise.
    """
    start = time.perf_counter()
    materials = material_list(material)
    init = warm_start_ref(init_model) if init_model else None
    datasets = [dataset_ref(generate(material=m, profile=profile, seed=seed, progress=progress)) for m in materials]
    train_config, overrides = joint_training_settings([get_material(m) for m in materials], profile, epochs, seed,
                                                      warm=init is not None)
    if init:  # the base model's network, so its weights fit
        overrides = describe_model(init["model_uri"]).get("overrides", overrides)
    ref, hit = cached_call(train_model, model_ok, datasets=datasets, variant=variant, profile=profile,
                           train_config=train_config, overrides=overrides, progress=progress,
                           **({"init": init} if init else {}))
    return {**ref, "cache_hit": hit, "dataset": datasets[0], "datasets": datasets,
            "seconds": round(time.perf_counter() - start, 3)}


@flow(name="evaluate")
def evaluate(model: str, seeds: int = TRAINING_SEEDS, progress: bool = True) -> dict:
    """Held-out comparison of a model ('ours') with baselines trained on the same data and budget, over
    `seeds` training seeds (the model's own and the next ones: ours is retrained at those)."""
    start = time.perf_counter()
    info = describe_model(model)
    datasets = [generate(material=d["material"], profile=d["profile"], seed=d["seed"], progress=progress)
                for d in info["datasets"]]
    for old, new in zip(info["datasets"], datasets):
        if new["sha256"] != old["sha256"]:
            raise ModelInputError(f"data set {old['path']} changed since the model was trained (sha256 differs)")
    datasets = [dataset_ref(d) for d in datasets]
    result, _ = evaluate_over_seeds({"model_uri": model, "run_id": info["run_id"]}, datasets, info["profile"],
                                    info["train_config"], info["overrides"], seeds, progress, init=info.get("init"))
    return {**result, "seconds": round(time.perf_counter() - start, 3)}


@flow(name="demo")
def demo(material: str = "rope", profile: str = "quick", seed: int = 0, seeds: int = TRAINING_SEEDS,
         progress: bool = True) -> dict:
    """The main job: data, the model and its baseline trained side by side, the held-out comparison over
    `seeds` training seeds, and estimates of held-out objects' properties."""
    start = time.perf_counter()
    data = generate(material=material, profile=profile, seed=seed, progress=progress)
    train_config, overrides = training_settings(get_material(material), profile, None, seed)
    trained = train_variants([dataset_ref(data)], ["ours", "separate_gnn"], profile, train_config, overrides, progress)
    ours, hit = trained["ours"]
    evaluation = evaluate(model=ours["model_uri"], seeds=seeds, progress=progress)
    objects = held_out_objects(dataset_ref(data), train_config, HELD_OUT_OBJECTS)
    estimates = estimate(model=ours["model_uri"], measurements=objects["path"], pushes=ESTIMATION_PUSHES)
    return {"generate": data, "train": {**ours, "cache_hit": hit, "dataset": dataset_ref(data)},
            "evaluate": evaluation, "estimate": estimates, "seconds": round(time.perf_counter() - start, 3)}
