"""Prefect task: few-shot property estimation of every object in a measurement file, logged to MLflow."""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

import mlflow
from prefect import task

from adaptigraph.hashing import value_sha256
from adaptigraph.settings import project_home
from tasks.caching import code_digest, code_policy, file_material_policy
from tasks import figures  # the module, not its lock: tasks are pickled for Dask workers
from tasks.progress import stage_logger
from tasks.tracking import (
    flat,
    log_json,
    resolve_model,
    results_file,
    run_place,
    write_json,
)

ESTIMATION_CODE = ("adaptigraph.estimation", "adaptigraph.dynamics", "adaptigraph.episodes", "adaptigraph.metrics")


def _log_episode(adaptation, names: list[str], parent: str, experiment: str) -> None:
    from adaptigraph.estimation.plots import plot_estimate

    e = adaptation.estimate
    with mlflow.start_run(experiment_id=experiment, run_name=f"estimate {adaptation.episode}", nested=True,
                          tags={"mlflow.parentRunId": parent, "stage": "estimate", "episode": adaptation.episode}):
        for step, (_, cost) in enumerate(e.trials):
            mlflow.log_metric("trial_cost", cost, step=step)
        mlflow.log_metrics({**{f"phi.{n}": v for n, v in adaptation.properties.items()},
                            **{f"phi_normalized.{n}": float(v) for n, v in zip(names, e.phi)},
                            **{f"belief_std.{n}": float(v) for n, v in zip(names, e.std)},
                            "best_cost": e.cost, "error_before": adaptation.error_before,
                            "error_after": adaptation.error_after, "seconds": e.seconds})
        if adaptation.truth:
            mlflow.log_metrics({f"true.{n}": v for n, v in adaptation.truth.items()})
        if adaptation.error_truth is not None:
            mlflow.log_metric("error_truth", adaptation.error_truth)
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "estimate.png")
            with figures.DRAWING:
                plot_estimate(e, names, path, adaptation.truth_normalized, adaptation.cost)
            mlflow.log_artifact(path)


@task(name="estimate_properties",
      cache_policy=code_policy(*ESTIMATION_CODE, ignore=("tracking",)) + file_material_policy("measurements"),
      persist_result=True, result_serializer="json")
def estimate_properties(model_uri: str, model_sha256: str, measurements: dict, pushes: int | None,
                        search_config: dict, tracking: dict | None = None) -> dict:
    """Estimate φ of each episode (object); returns {run_id, results (JSON path), estimates}."""
    from adaptigraph.dynamics.device import pick_device
    from adaptigraph.dynamics.io import load_model
    from adaptigraph.episodes import EpisodeReader
    from adaptigraph.estimation.adapt import adapt
    from adaptigraph.estimation.search import SearchConfig
    from registry import get_material

    model, _ = load_model(resolve_model(model_uri), pick_device())  # a GPU when there is one
    config = SearchConfig(**search_config)
    estimates = {}
    experiment, parent = run_place(tracking)
    logger = stage_logger()
    with EpisodeReader(measurements["path"]) as reader, \
            mlflow.start_run(experiment_id=experiment, run_name=f"estimate {Path(measurements['path']).name}",
                             tags={**parent, "stage": "estimate"}) as run:
        material = reader.material
        names = list(model.config.material(material).properties)
        objective = get_material(material).estimation.objective()
        mlflow.log_params({"model": model_uri, "measurements": measurements["path"], "pushes": str(pushes),
                           "measurements.sha256": measurements["sha256"], **flat("search", search_config),
                           **flat("objective", objective)})
        total = len(reader.names)
        for k, episode in enumerate(reader):
            adaptation = adapt(model, episode, material, pushes, config, objective)
            estimates[episode.name] = adaptation.as_dict()
            _log_episode(adaptation, names, run.info.run_id, experiment)
            logger.info("estimate: object %d/%d (%s): %s in %.1f s", k + 1, total, episode.name,
                        ", ".join(f"{n} {v:.3g}" for n, v in adaptation.properties.items()), adaptation.estimate.seconds)
        log_json(estimates, "estimates.json")
    key = value_sha256([model_uri, model_sha256, measurements, pushes, search_config, objective,
                        code_digest(*ESTIMATION_CODE)])
    out = write_json(estimates, results_file(f"estimates-{key[:16]}.json"))
    return {"run_id": run.info.run_id, "results": str(out), "estimates": estimates}


def search_settings(trials: int | None, seed: int) -> dict:
    from adaptigraph.estimation.search import SearchConfig

    config = SearchConfig(seed=seed)
    return dataclasses.asdict(dataclasses.replace(config, **({"trials": trials} if trials else {})))


@task(name="held_out_objects", cache_policy=code_policy("adaptigraph.episodes", "adaptigraph.dynamics"),
      persist_result=True, result_serializer="json")
def held_out_objects(dataset: dict, train_config: dict, count: int) -> dict:
    """An episode file of `count` objects from the data set's test split (never trained on), truth kept."""
    from adaptigraph.dynamics.pipeline import splits, train_config_from
    from adaptigraph.episodes import EpisodeReader, EpisodeWriter
    from adaptigraph.hashing import file_sha256

    names = set(splits(dataset["path"], train_config_from(train_config))["test"][:count])
    out = project_home() / "data" / "held-out" / f"{Path(dataset['path']).stem}-test{count}.h5"
    out.parent.mkdir(parents=True, exist_ok=True)
    with EpisodeReader(dataset["path"]) as reader, EpisodeWriter(out, reader.material, reader.source) as writer:
        for episode in reader:
            if episode.name in names:
                writer.write(episode)
    return {"path": str(out), "sha256": file_sha256(out)}
